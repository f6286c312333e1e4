"""Generate ``resistance_series.npz``: twin-multipole series of the two-sphere resistance functions.

Run ``python tiloop/data/make_resistance_table.py`` (3 to 10 minutes, 1.6 GB of memory at the
default order 400) to rebuild the table that :mod:`tiloop.model.hydro.resistance` reads. It is
written for two equal spheres (size ratio lambda = 1) in the convention of Jeffrey & Onishi, J.
Fluid Mech. 139, 261 (1984), "JO" below.

What is computed
----------------
With ``t = 2 / s = (a1 + a2) / r = 1 / r`` (``s = 2 r / (a1 + a2)``, ``a1 = a2 = 1/2``, r in
units of d), each function
is a power series ``F(t) = sum_m b_m t^m`` over even or odd m, ``b_m = f_m / 4^m`` with the
``f_k`` of JO (3.15) at lambda = 1:

- X^A, Y^A, Y^B, Y^C: the coefficients ``f_k`` from the JO recurrences for ``P_npq``, ``V_npq``,
  ``Q_npq`` (X^A: JO section 3 as corrected by Townsend, Phys. Fluids 35, 127126 (2023),
  eqs. (5)-(9); Y^A and Y^B: JO (4.6)-(4.11); Y^C: JO (7.3)-(7.5); Townsend eq. (18) for V).
- X^C: the exact bispherical-coordinate solution of the torsion problem (Jeffery 1915; JO
  section 6), ``X^C_11 = sinh^3(alpha) sum_{m odd} csch^3(m alpha)``, ``X^C_12 = -sinh^3(alpha)
  sum_{m even} csch^3(m alpha)``, ``cosh(alpha) = r / (2 a)``, expanded here as a power series in t.

The near-contact behaviour ``F = h1 / xi + h2 ln(1/xi) + A + h3 xi ln(1/xi) + O(xi)`` (``xi = s - 2
= gap / a``; JO 3.17, 4.15-4.16, 5.6, 7.9-7.10 with Townsend's corrections) is subtracted from the
series with closed-form functions ``S1, S2, S3`` of t that have exactly these singularities and
known Taylor coefficients ``beta_jm`` (see :mod:`tiloop.model.hydro.resistance`). The remainder
coefficients ``c_m = b_m - h1 beta1_m - h2 beta2_m - h3 beta3_m`` then decay like ``m^-3`` (with an
oscillating factor except for X^C, see :data:`TAIL_FUNCTIONS`). For X^C two further singular terms
``eps^2 ln eps`` and ``eps^3 ln eps`` (``eps = 1 - t``), with amplitudes fitted to the last
coefficients, carry the tail beyond the computed order. The table stores, per function, ``h`` (the
five amplitudes) and ``d_m = c_m - h4 beta4_m - h5 beta5_m``, m = 0..K, so that ``F(t) = sum_j h_j
S_j(t) + sum_m d_m t^m`` exactly reproduces the truncated series plus the fitted tail.
"""

from __future__ import annotations

import argparse
from math import comb
from pathlib import Path

import numpy as np

ORDER = 400
"""Highest power of t computed from the recurrences."""

NAMES = ("XA11", "XA12", "YA11", "YA12", "YB11", "YB12", "XC11", "XC12", "YC11", "YC12")

# Near-contact coefficients (h1, h2, h3) of 1/xi, ln(1/xi), xi ln(1/xi) at lambda = 1, with the
# function's own sign: JO (3.17) (g1, g2, g3 of X^A), (4.15)-(4.16) (Y^A), (5.6) (Y^B), (7.10)
# (Y^C), with Townsend (2023) eqs. (10)-(12), (16)-(34) for the corrected forms; X^C from its
# expansion 7 zeta(3) / 8 -+ xi ln(1/xi) / 8 (Townsend eqs. 26-27).
_G_XA = (1.0 / 4.0, 9.0 / 40.0, 3.0 / 112.0)
_G_YA = (0.0, 1.0 / 6.0, 0.0)
_G_YB = (0.0, -1.0 / 4.0, -1.0 / 8.0)
_G_YC11 = (0.0, 1.0 / 5.0, 47.0 / 250.0)
_G_YC12 = (0.0, 1.0 / 20.0, 31.0 / 500.0)
CONTACT = {
    "XA11": _G_XA,
    "XA12": tuple(-g for g in _G_XA),
    "YA11": _G_YA,
    "YA12": tuple(-g for g in _G_YA),
    "YB11": _G_YB,
    "YB12": tuple(-g for g in _G_YB),
    "XC11": (0.0, 0.0, -1.0 / 8.0),
    "XC12": (0.0, 0.0, 1.0 / 8.0),
    "YC11": _G_YC11,
    "YC12": _G_YC12,
}
PARITY = {name: (0 if name in ("XA11", "YA11", "YB12", "XC11", "YC11") else 1) for name in NAMES}
"""0: the series has only even powers of t, 1: only odd powers."""


_PAD = 2
"""Index offset in p and q so that the shifted indices of the recurrences (down to -2) hit zeros."""


class _Coefficients:
    """Dense storage of one coefficient family X_npq (n >= 1, 0 <= p, q <= K), zero elsewhere."""

    def __init__(self, order: int) -> None:
        self.data = np.zeros((order + 2, order + 1 + _PAD, order + 1 + _PAD))

    def __getitem__(self, index: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
        """X[n, p, q] for broadcast integer arrays with p, q >= -2."""
        n, p, q = index
        return self.data[n, p + _PAD, q + _PAD]

    def set_column(self, nmax: int, p: int, q: int, values: np.ndarray) -> None:
        """X[1..nmax, p, q] = values."""
        self.data[1 : nmax + 1, p + _PAD, q + _PAD] = values

    def diagonal_sums(self, order: int) -> np.ndarray:
        """``sum_q X_1(k-q)q / 2^k`` for k = 0..order: the JO f_k divided by 4^k (lambda = 1)."""
        d = self.data[1, _PAD:, _PAD:]
        return np.array(
            [np.trace(np.fliplr(d[: k + 1, : k + 1])) / 2.0**k for k in range(order + 1)]
        )


def _binom_table(order: int) -> np.ndarray:
    """Binomial coefficients C(i, j) for 0 <= i, j <= 2 order + 2, float64."""
    size = 2 * order + 3
    table = np.zeros((size, size))
    for i in range(size):
        for j in range(i + 1):
            table[i, j] = float(comb(i, j))
    return table


def _index_grids(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Float grids ``n[i, j] = i``, ``s[i, j] = j``, shape (order + 2, order + 2), 0 set to 1."""
    i = np.maximum(np.arange(order + 2, dtype=np.float64), 1.0)
    return i[:, None] * np.ones((1, order + 2)), np.ones((order + 2, 1)) * i[None, :]


def xa_series(order: int = ORDER) -> np.ndarray:
    """Coefficients ``b_k = f_k / 4^k`` of X^A at lambda = 1 (JO section 3; Townsend eqs. 5-9).

    Returns
    -------
    ndarray, shape (order + 1,), float64
        ``X^A_11 = sum_{k even} b_k t^k`` and ``X^A_12 = -sum_{k odd} b_k t^k``.
    """
    binom = _binom_table(order)
    n, s = _index_grids(order)
    ni, si = n.astype(int), s.astype(int)
    c = binom[ni + si, ni]  # C(n + s, n)
    # Townsend (2023) eq. (5), JO section 3 with corrected signs: the three weights of P_npq
    w1 = c * n * (2 * n + 1) * (2 * n * s - n - s + 2) / (2 * (n + 1) * (2 * s - 1) * (n + s))
    w2 = -c * n * (2 * n - 1) / (2 * (n + 1))
    w3 = -c * n * (4 * n**2 - 1) / (2 * (n + 1) * (2 * s + 1))
    # Townsend (2023) eq. (6): V_npq = P_npq + w4 sum_s C(n+s, n) P_s(q-s)(p-n-1)
    w4 = -c * 2 * n / ((n + 1) * (2 * n + 3))
    P, V = _Coefficients(order), _Coefficients(order)
    P.set_column(1, 0, 0, 1.0)  # P_n00 = V_n00 = delta_1n (Townsend (2023) eqs. 7-8)
    V.set_column(1, 0, 0, 1.0)
    for k in range(1, order + 1):
        for p in range(k + 1):
            q = k - p
            nmax = min(p + 1, order - k + 1)  # entries with n + k > order + 1 never reach f_k
            if nmax < 1 or q < 1:
                continue
            nn, ss = ni[1 : nmax + 1, 1 : q + 1], si[1 : nmax + 1, 1 : q + 1]
            cut = np.s_[1 : nmax + 1, 1 : q + 1]
            low = P[ss, q - ss, p - nn - 1]
            pv = np.sum(
                w1[cut] * P[ss, q - ss, p - nn + 1]
                + w2[cut] * low
                + w3[cut] * V[ss, q - ss - 2, p - nn + 1],
                axis=1,
            )
            P.set_column(nmax, p, q, pv)
            V.set_column(nmax, p, q, pv + np.sum(w4[cut] * low, axis=1))
    return P.diagonal_sums(order)  # f_k = 2^k sum_q P_1(k-q)q, JO (3.15), Townsend eq. (9)


def y_series(order: int = ORDER) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coefficients of Y^A, Y^B and Y^C at lambda = 1 (JO 4.6-4.11 and 7.3-7.5, Townsend eq. 18).

    Returns
    -------
    (ya, yb, yc) : three ndarrays, shape (order + 1,), float64
        ``Y^A_11 = sum_{even} ya_k t^k``, ``Y^A_12 = -sum_{odd} ya_k t^k``;
        ``Y^B_11 = sum_{odd} yb_k t^k``, ``Y^B_12 = -sum_{even} yb_k t^k``;
        ``Y^C_11 = sum_{even} yc_k t^k``, ``Y^C_12 = sum_{odd} yc_k t^k``.
    """
    binom = _binom_table(order)
    n, s = _index_grids(order)
    ni, si = n.astype(int), s.astype(int)
    c = binom[ni + si, ni + 1]  # C(n + s, n + 1)
    # JO (4.6) / (7.3): the four weights of P_npq
    w1 = c * (
        (2 * n + 1)
        / (2 * (n + 1))
        * (3 * (n + s) - (n * s + 1) * (2 * n * s - s - n + 2))
        / (s * (n + s) * (2 * s - 1))
    )
    w2 = c * n * (2 * n - 1) / (2 * (n + 1))
    w3 = c * n * (4 * n**2 - 1) / (2 * (n + 1) * (2 * s + 1))
    w4 = -c * 2 * (4 * n**2 - 1) / (3 * (n + 1))
    # JO (4.7) / (7.4) with Townsend (2023) eq. (18): V_npq = P_npq + w5 sum_s ...
    w5 = c * 2 * n / ((n + 1) * (2 * n + 3))
    # JO (4.8) / (7.5): the two weights of Q_npq
    w6 = c * s / (n + 1)
    w7 = -c * 3.0 / (2 * n * s * (n + 1))
    out = []
    for problem in ("A", "C"):
        P, V, Q = _Coefficients(order), _Coefficients(order), _Coefficients(order)
        if problem == "A":  # translation: P_100 = V_100 = 1, Q_100 = 0 (JO 4.10)
            P.set_column(1, 0, 0, 1.0)
            V.set_column(1, 0, 0, 1.0)
        else:  # rotation: P_100 = V_100 = 0, Q_100 = 1 (JO 7.3, 7.5)
            Q.set_column(1, 0, 0, 1.0)
        for k in range(1, order + 1):
            for p in range(k + 1):
                q = k - p
                nmax = min(p + 1, order - k + 1)
                if nmax < 1 or q < 1:
                    continue
                nn, ss = ni[1 : nmax + 1, 1 : q + 1], si[1 : nmax + 1, 1 : q + 1]
                cut = np.s_[1 : nmax + 1, 1 : q + 1]
                low = P[ss, q - ss, p - nn - 1]
                pv = np.sum(
                    w1[cut] * P[ss, q - ss, p - nn + 1]
                    + w2[cut] * low
                    + w3[cut] * V[ss, q - ss - 2, p - nn + 1]
                    + w4[cut] * Q[ss, q - ss - 1, p - nn + 1],
                    axis=1,
                )
                qv = np.sum(
                    w6[cut] * Q[ss, q - ss - 1, p - nn] + w7[cut] * P[ss, q - ss, p - nn], axis=1
                )
                P.set_column(nmax, p, q, pv)
                V.set_column(nmax, p, q, pv + np.sum(w5[cut] * low, axis=1))
                Q.set_column(nmax, p, q, qv)
        if problem == "A":
            # Y^A: f_k = 2^k sum_q P_1(k-q)q (JO 3.15); Y^B: 2^(k+1) sum_q Q_1(k-q)q (Townsend 21)
            out.append(P.diagonal_sums(order))
            out.append(2.0 * Q.diagonal_sums(order))
        else:
            # Y^C: f_k = 2^k sum_q Q_1(k-q)q (Townsend eq. 29)
            out.append(Q.diagonal_sums(order))
    return out[0], out[1], out[2]


def _series_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Product of two power series truncated to the length of ``a``."""
    return np.convolve(a, b)[: len(a)]


def xc_series(order: int = ORDER) -> tuple[np.ndarray, np.ndarray]:
    """Power-series coefficients in t of the exact torsion functions X^C_11 and X^C_12.

    With ``q = exp(-alpha) = t / (1 + sqrt(1 - t^2))`` and ``sinh(alpha) = sqrt(1 - t^2) / t``,
    ``sinh^3(alpha) csch^3(m alpha) = 8 (q/t)^3 (1 - t^2)^(3/2) q^(3(m-1)) / (1 - q^(2m))^3``.

    Returns
    -------
    (xc11, xc12) : two ndarrays, shape (order + 1,), float64
        ``X^C_11 = sum_{even} xc11_k t^k``, ``X^C_12 = sum_{odd} xc12_k t^k``.
    """
    length = order + 1
    even = np.arange(0, length, 2)
    # (1 - t^2)^(3/2) and q / t = (1 - sqrt(1 - t^2)) / t^2 = -sum_{j>=1} C(1/2, j) (-t^2)^(j-1)
    pow_1mt2 = np.zeros(length)
    pow_1mt2[even] = [_binom_real(1.5, j // 2) * (-1.0) ** (j // 2) for j in even]
    q_over_t = np.zeros(length)
    q_over_t[even] = [-_binom_real(0.5, j // 2 + 1) * (-1.0) ** (j // 2 + 1) for j in even]
    q_series = np.concatenate(([0.0], q_over_t[:-1]))  # q = t (q / t)
    prefactor = 8.0 * _series_mul(_series_mul(_series_mul(q_over_t, q_over_t), q_over_t), pow_1mt2)
    results = []
    for parity in (1, 0):  # m odd -> X^C_11, m even -> X^C_12
        s_of_q = np.zeros(length)  # sum_m q^(3(m-1)) (1 - q^(2m))^-3 as a series in q
        for m in range(2 - parity, length + 2, 2):
            for j in range(length):
                e = 3 * (m - 1) + 2 * m * j
                if e >= length:
                    break
                s_of_q[e] += (j + 1) * (j + 2) / 2.0
        composed = np.zeros(length)  # Horner: S(q(t))
        for coeff in s_of_q[::-1]:
            composed = _series_mul(composed, q_series)
            composed[0] += coeff
        results.append(_series_mul(prefactor, composed))
    return results[0], -results[1]


def _binom_real(x: float, j: int) -> float:
    """Generalised binomial coefficient C(x, j) for real x."""
    out = 1.0
    for i in range(j):
        out *= (x - i) / (i + 1)
    return out


def singular_coefficients(order: int, parity: int) -> np.ndarray:
    """Taylor coefficients of the five singular basis functions of
    :mod:`tiloop.model.hydro.resistance`.

    ``S1 = P[1 / (1 - t)]``, ``S2 = 2 P[-ln(1 - t)]``, ``S3 = 4 P[-(1 - t) ln(1 - t)]``,
    ``S4 = P[-(1 - t)^2 ln(1 - t)]``, ``S5 = P[-(1 - t)^3 ln(1 - t)]``, where P takes the even
    (parity 0) or odd (parity 1) part. Near contact (``xi = 2 (1 - t) / t``) they behave as
    ``1/xi``, ``ln(1/xi)``, ``xi ln(1/xi)`` plus regular terms, so subtracting
    ``h1 S1 + h2 S2 + h3 S3`` removes the JO singularities.

    Returns
    -------
    ndarray, shape (5, order + 1), float64
    """
    m = np.arange(order + 1, dtype=np.float64)
    log_series = np.zeros(order + 1)  # -ln(1 - t) = sum t^m / m
    log_series[1:] = 1.0 / m[1:]
    basis = [np.ones(order + 1), 2.0 * log_series]
    for power, scale in ((1, 4.0), (2, 1.0), (3, 1.0)):
        poly = np.array([comb(power, i) * (-1.0) ** i for i in range(power + 1)])
        basis.append(scale * np.convolve(log_series, poly)[: order + 1])
    out = np.array(basis)
    out[:, (np.arange(order + 1) % 2) != parity] = 0.0
    return out


TAIL_FIT = (0.5, 1.0)
"""Fraction of the order over which the two tail amplitudes are fitted by least squares."""

TAIL_FUNCTIONS = ("XC11", "XC12")
"""Functions whose series tail is fitted with S4, S5. Only X^C qualifies: its exact solution is
singular at t = +-1 alone, so its remainder coefficients decay smoothly like m^-3. The others
carry oscillating remainders (c_m m^3 changes sign with a period growing like m: complex
exponents from the complex zeros of the bispherical denominators, e.g. of
4 sinh^2((n+1/2) alpha) - (2n+1)^2 sinh^2(alpha) in the Stimson-Jeffery solution for X^A), which
no real power-log tail fits; fitting one there was measured to worsen X^A near contact
tenfold, so their series is simply truncated at ORDER."""


def build(order: int = ORDER) -> dict[str, np.ndarray]:
    """All ten series, their contact subtraction and tail fit, as arrays for the npz file."""
    xa = xa_series(order)
    ya, yb, yc = y_series(order)
    xc11, xc12 = xc_series(order)
    raw = {
        "XA11": xa,
        "XA12": -xa,
        "YA11": ya,
        "YA12": -ya,
        "YB11": yb,
        "YB12": -yb,
        "XC11": xc11,
        "XC12": xc12,
        "YC11": yc,
        "YC12": yc,
    }
    table: dict[str, np.ndarray] = {"order": np.array(order)}
    for name in NAMES:
        parity = PARITY[name]
        b = raw[name].copy()
        b[(np.arange(order + 1) % 2) != parity] = 0.0
        basis = singular_coefficients(order, parity)
        h = np.array(CONTACT[name])
        c = b - h @ basis[:3]
        tail = np.zeros(2)
        if name in TAIL_FUNCTIONS:
            lo, hi = int(TAIL_FIT[0] * order), int(TAIL_FIT[1] * order)
            rows = np.arange(lo, hi + 1)
            rows = rows[rows % 2 == parity]
            tail, *_ = np.linalg.lstsq(basis[3:, rows].T, c[rows], rcond=None)
        table[f"{name}_d"] = c - tail @ basis[3:]
        table[f"{name}_h"] = np.concatenate([h, tail])
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--order", type=int, default=ORDER)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).with_name("resistance_series.npz")
    )
    args = parser.parse_args()
    np.savez(args.out, **build(args.order))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
