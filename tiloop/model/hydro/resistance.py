"""Exact resistance functions of two equal rigid spheres in Stokes flow.

The ten scalar functions of the translation/rotation problem, X^A_11, X^A_12, Y^A_11, Y^A_12,
Y^B_11, Y^B_12, X^C_11, X^C_12, Y^C_11, Y^C_12, in the convention of Jeffrey & Onishi,
J. Fluid Mech. 139, 261 (1984), "JO": with the unit vector ``d`` from sphere 1 to sphere 2,

- ``A_ij = 6 pi eta a [X^A_ij dd + Y^A_ij (I - dd)]`` (force on i from translation of j),
- ``B_ij = 4 pi eta a^2 Y^B_ij eps.d`` (torque on i from translation of j),
- ``C_ij = 8 pi eta a^3 [X^C_ij dd + Y^C_ij (I - dd)]`` (torque on i from rotation of j),

and for equal spheres ``X_22 = X_11``, ``X_21 = X_12`` and ``Y^B_22 = -Y^B_11``,
``Y^B_21 = -Y^B_12`` (JO 1.10-1.12).

How they are evaluated
----------------------
Each function is the twin-multipole series of JO in ``t = 2 / s = 1 / r`` (``s = 2 r / (a1 + a2)``
with ``a1 = a2 = 1/2``), even or odd in t, whose coefficients come from the JO recurrences up to
t^400 (see ``tiloop/data/make_resistance_table.py``, which writes the packaged table
``resistance_series.npz``). The series converges for every separation but slowly near contact,
so the JO near-contact forms ``h1 / xi + h2 ln(1/xi) + A + h3 xi ln(1/xi)`` (``xi = gap / a``,
JO 3.17, 4.15-4.16, 5.6, 7.9-7.10 with the corrections of Townsend, Phys. Fluids 35, 127126,
2023; X^C from the exact torsion solution) are carried by closed-form functions ``S1, S2, S3`` of
t with exactly those singularities; for X^C two fitted higher singular terms ``S4, S5`` carry
the tail of the series beyond t^400:

``F(t) = sum_{j=1..5} h_j S_j(t) + sum_{m <= 400} d_m t^m``.

This one expression is smooth (analytic for t < 1) from infinite separation to contact, tends to
the JO near-contact form as ``xi -> 0`` and to the series at large r, with no switch between
regimes.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from tiloop.kernels.laws import TWO_SPHERE_FUNCTIONS, TWO_SPHERE_PARITY
from tiloop.model.hydro.models import RADIUS

NAMES = TWO_SPHERE_FUNCTIONS
"""The ten scalar functions, in the order used by :func:`scalars` and the lubrication kernel."""

PARITY = TWO_SPHERE_PARITY
"""0 where the series has only even powers of t, 1 where only odd."""

TABLE_PATH = Path(__file__).parents[2] / "data" / "resistance_series.npz"


@cache
def table() -> dict[str, Any]:
    """The packaged series table.

    Returns
    -------
    dict
        ``order`` (int, the highest power K), ``h`` (ndarray, shape (10, 5), float64: the
        amplitudes of S1..S5 per function, in :data:`NAMES` order) and ``d`` (ndarray,
        shape (10, K + 1), float64: the remainder coefficients of t^0..t^K).
    """
    with np.load(TABLE_PATH) as data:
        order = int(data["order"])
        h = np.array([data[f"{name}_h"] for name in NAMES])
        d = np.array([data[f"{name}_d"] for name in NAMES])
    return {"order": order, "h": h, "d": d}


def singular_basis(r: np.ndarray) -> np.ndarray:
    """The five singular functions ``S_j`` of each parity at centre distance ``r``.

    For spheres of diameter 1, ``t = 2 / s = 1 / r``, ``eps = 1 - t``, and ``P`` takes the even
    or odd part in t: ``S1 = P[1/(1-t)]``, ``S2 = 2 P[-ln(1-t)]``, ``S3 = 4 P[-(1-t) ln(1-t)]``,
    ``S4 = P[-(1-t)^2 ln(1-t)]``, ``S5 = P[-(1-t)^3 ln(1-t)]``. Near contact
    ``S1 ~ 1/xi``, ``S2 ~ ln(1/xi)``, ``S3 ~ xi ln(1/xi)``, the JO singular terms.

    Parameters
    ----------
    r : ndarray, shape (M,), float64 [d], all > 1

    Returns
    -------
    ndarray, shape (2, 5, M), float64, dimensionless
        ``[parity, j - 1, i]``.
    """
    t = 1.0 / r
    eps = (r - 1.0) / r  # 1 - t without cancellation
    log_eps = np.log(eps)
    log_1pt = np.log1p(t)
    s1 = 1.0 / (eps * (1.0 + t))
    s2_even = -log_eps - log_1pt
    s2_odd = log_1pt - log_eps
    psi_plus = [-(eps**k) * log_eps for k in (1, 2, 3)]  # -(1 - t)^k ln(1 - t)
    psi_minus = [-((1.0 + t) ** k) * log_1pt for k in (1, 2, 3)]  # the same at -t
    even = [s1, s2_even, 2.0 * (psi_plus[0] + psi_minus[0])]
    odd = [t * s1, s2_odd, 2.0 * (psi_plus[0] - psi_minus[0])]
    for k in (1, 2):
        even.append(0.5 * (psi_plus[k] + psi_minus[k]))
        odd.append(0.5 * (psi_plus[k] - psi_minus[k]))
    return np.array([even, odd])


def scalars(r: Any) -> dict[str, np.ndarray]:
    """Exact two-sphere resistance functions of equal spheres of diameter 1.

    Parameters
    ----------
    r : array_like, any shape, float64 [d]
        Centre distances, all > 1 (non-overlapping, not touching).

    Returns
    -------
    dict of str -> ndarray, same shape as ``r``, float64, dimensionless
        The functions of :data:`NAMES`, normalised as in JO by 6 pi eta a (A), 4 pi eta a^2 (B)
        and 8 pi eta a^3 (C).

    Examples
    --------
    >>> round(float(scalars(10.0)["XA12"]), 10)  # far field -3/(2 s) - ..., s = 2 r
    -0.0753006871
    """
    return _series(r, derivative=False)


def singular_basis_derivative(r: np.ndarray) -> np.ndarray:
    """Derivatives ``dS_j / dr`` of :func:`singular_basis`, same layout.

    With ``dt/dr = -t^2`` and, written without cancellation near contact (``1 - t = eps``),
    ``d/dt P[1/(1-t)] = P[1/(1-t)^2]`` (even part ``2t / (eps (1+t))^2``, odd part
    ``(1 + t^2) / (eps (1+t))^2``), ``d/dt [-ln(1-t)] = 1/(1-t)`` and
    ``d/dt [-(1-t)^k ln(1-t)] = (1-t)^(k-1) (k ln(1-t) + 1)``.

    Parameters
    ----------
    r : ndarray, shape (M,), float64 [d], all > 1

    Returns
    -------
    ndarray, shape (2, 5, M), float64 [1/d]
    """
    t = 1.0 / r
    eps = (r - 1.0) / r
    log_eps = np.log(eps)
    log_1pt = np.log1p(t)
    square = (eps * (1.0 + t)) ** 2
    ds1_even = 2.0 * t / square
    ds1_odd = (1.0 + t * t) / square
    ds2_even = 1.0 / eps - 1.0 / (1.0 + t)
    ds2_odd = 1.0 / eps + 1.0 / (1.0 + t)
    # d/dt of psi_plus_k(t) = -(1-t)^k ln(1-t) and of psi_minus_k(t) = psi_plus_k(-t)
    dpsi_plus = [eps ** (k - 1) * (k * log_eps + 1.0) for k in (1, 2, 3)]
    dpsi_minus = [-((1.0 + t) ** (k - 1)) * (k * log_1pt + 1.0) for k in (1, 2, 3)]
    even = [ds1_even, ds2_even, 2.0 * (dpsi_plus[0] + dpsi_minus[0])]
    odd = [ds1_odd, ds2_odd, 2.0 * (dpsi_plus[0] - dpsi_minus[0])]
    for k in (1, 2):
        even.append(0.5 * (dpsi_plus[k] + dpsi_minus[k]))
        odd.append(0.5 * (dpsi_plus[k] - dpsi_minus[k]))
    return -(t * t) * np.array([even, odd])


def derivatives(r: Any) -> dict[str, np.ndarray]:
    """Derivatives ``dX/dr`` of the exact two-sphere functions of :func:`scalars`.

    Parameters
    ----------
    r : array_like, any shape, float64 [d]
        Centre distances, all > 1.

    Returns
    -------
    dict of str -> ndarray, same shape as ``r``, float64 [1/d]
        Keyed by :data:`NAMES`; near contact X^A_11 ~ 1/(4 xi) gives ``-1/(8 (r - 1)^2)``.

    Examples
    --------
    >>> h = 1e-6
    >>> numeric = (scalars(2.0 + h)["XA11"] - scalars(2.0 - h)["XA11"]) / (2 * h)
    >>> bool(abs(derivatives(2.0)["XA11"] - numeric) < 1e-8)
    True
    """
    return _series(r, derivative=True)


def _series(r: Any, derivative: bool) -> dict[str, np.ndarray]:
    """:func:`scalars` (``F = sum_j h_j S_j(t) + sum_m d_m t^m``) or, with ``derivative``,
    :func:`derivatives` (``dF/dr``, with ``dt/dr = -t^2``)."""
    r_arr = np.asarray(r, dtype=np.float64)
    flat = r_arr.ravel()
    if not np.all(np.isfinite(flat)) or np.any(flat <= 1.0):
        raise ValueError("r must be finite centre distances > 1 (spheres of diameter 1)")
    tab = table()
    t = 1.0 / flat
    if derivative:
        basis = singular_basis_derivative(flat)
        order = tab["order"]
        powers = np.vander(t, order, increasing=True)  # t^0 .. t^(K-1), (M, K)
        d_regular = (tab["d"][:, 1:] * np.arange(1, order + 1)) @ powers.T  # d/dt, (10, M)
        regular = -(t * t) * d_regular
    else:
        basis = singular_basis(flat)
        powers = np.vander(t, tab["order"] + 1, increasing=True)  # (M, K + 1)
        regular = tab["d"] @ powers.T  # (10, M)
    out = {}
    for i, name in enumerate(NAMES):
        value = tab["h"][i] @ basis[PARITY[name]] + regular[i]
        out[name] = value.reshape(r_arr.shape)
    return out


def pair_friction(r_vec: Any) -> np.ndarray:
    """Exact friction matrix of two equal spheres free in an unbounded fluid.

    Parameters
    ----------
    r_vec : array_like, shape (3,), float64 [d]
        Centre of sphere 2 minus centre of sphere 1, ``|r_vec| > 1``.

    Returns
    -------
    ndarray, shape (12, 12), float64, paper units (pi eta = 1, d = 1)
        Maps ``[U1, U2, W1, W2]`` (translational [d / tau_b] then angular velocities) to
        ``[F1, F2, T1, T2]``, the forces and torques the spheres exert on the fluid. An isolated
        sphere has translational friction ``3`` and rotational friction ``1``.

    Examples
    --------
    >>> z = pair_friction([0.0, 0.0, 100.0])
    >>> round(float(z[2, 2]), 6), round(float(z[8, 8]), 6)
    (3.000169, 1.0)
    """
    vec = np.asarray(r_vec, dtype=np.float64)
    if vec.shape != (3,):
        raise ValueError(f"r_vec must have shape (3,), got {vec.shape}")
    r = float(np.linalg.norm(vec))
    f = {name: float(v) for name, v in scalars(r).items()}
    return _assemble(vec / r, f)


def _assemble(d: np.ndarray, f: dict[str, float]) -> np.ndarray:
    """Assemble the (12, 12) friction from unit vector ``d`` and the scalar functions ``f``."""
    dd = np.outer(d, d)
    perp = np.eye(3) - dd
    eps_d = np.array([[0.0, d[2], -d[1]], [-d[2], 0.0, d[0]], [d[1], -d[0], 0.0]])  # eps_ijk d_k
    a_norm = 6.0 * np.pi * RADIUS / np.pi  # 6 pi eta a with pi eta = 1
    b_norm = 4.0 * np.pi * RADIUS**2 / np.pi
    c_norm = 8.0 * np.pi * RADIUS**3 / np.pi
    a11 = a_norm * (f["XA11"] * dd + f["YA11"] * perp)
    a12 = a_norm * (f["XA12"] * dd + f["YA12"] * perp)
    c11 = c_norm * (f["XC11"] * dd + f["YC11"] * perp)
    c12 = c_norm * (f["XC12"] * dd + f["YC12"] * perp)
    b11 = b_norm * f["YB11"] * eps_d
    b12 = b_norm * f["YB12"] * eps_d
    b22, b21 = -b11, -b12  # JO (1.12): Y^B_22 = -Y^B_11, Y^B_21 = -Y^B_12 for equal spheres
    a_blk = np.block([[a11, a12], [a12, a11]])
    b_blk = np.block([[b11, b12], [b21, b22]])  # torque on i from translation of j
    c_blk = np.block([[c11, c12], [c12, c11]])
    return np.block([[a_blk, b_blk.T], [b_blk, c_blk]])
