"""Lubrication-correction kernel: exact minus multipole two-sphere friction, summed over pairs.

For each pair (i, j), i < j, closer than the cutoff, the kernel evaluates the ten scalar functions
of the exact two-sphere friction (the resummed Jeffrey-Onishi series of
:mod:`tiloop.model.hydro.resistance`: five singular functions of t = 1/r and a polynomial in t) and
of the order-L two-sphere multipole friction (piecewise Chebyshev in t, Clenshaw), and keeps their
difference. A second loop, over spheres, builds the 3 x 3 blocks on the unit vector d from i to each
partner j and writes the rows of sphere i: its pair blocks once each, its self blocks summed over
the partners. Every entry of ``out`` is written by exactly one thread, so no adds are atomic and
``out`` need not be zeroed. Given a pair mask, the kernel leaves out the pairs it excludes (their
scalars are zero, as beyond the cutoff); without one (the default) it is compiled without the
test.

No ``from __future__ import annotations`` here: Taichi reads the kernel annotations at run time.
"""

import functools

import numpy as np
import taichi as ti

from tiloop.kernels import backend
from tiloop.kernels.laws import TWO_SPHERE_FUNCTIONS, TWO_SPHERE_PARITY

backend.get()

_NAMES = TWO_SPHERE_FUNCTIONS
_PARITY = [TWO_SPHERE_PARITY[name] for name in _NAMES]
_F = {name: k for k, name in enumerate(_NAMES)}
_LEVI = [
    [[int(np.linalg.det(np.eye(3)[[a, b, m]])) for m in range(3)] for b in range(3)]
    for a in range(3)
]  # eps_abm


@ti.func
def _clenshaw(consts: ti.template(), start: ti.i32, degree: ti.template(), x: ti.f64) -> ti.f64:
    """Chebyshev series sum_k consts[start + k] T_k(x), k = 0 .. degree."""
    b1 = 0.0
    b2 = 0.0
    for k in range(degree):
        b0 = 2.0 * x * b1 - b2 + consts[start + degree - k]
        b2 = b1
        b1 = b0
    return x * b1 - b2 + consts[start]


@ti.kernel
def _fill(
    pos: ti.types.ndarray(dtype=ti.f64, ndim=2),
    consts: ti.types.ndarray(dtype=ti.f64, ndim=1),
    delta: ti.types.ndarray(dtype=ti.types.vector(10, ti.f64), ndim=2),
    out: ti.types.ndarray(dtype=ti.f64, ndim=2),
    keep: ti.types.ndarray(dtype=ti.i32, ndim=2),
    top: ti.template(),
    pieces: ti.template(),
    degree: ti.template(),
    masked: ti.template(),
):
    # consts = [r_cut, h (10, 5), series (10, top + 1), cheb (10, pieces, degree + 1)]
    n = pos.shape[0]
    r_cut = consts[0]
    series0 = 1 + 10 * 5
    cheb0 = series0 + 10 * (top + 1)
    for i, j in ti.ndrange(n, n):
        dv = ti.Vector([pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2]])
        r = dv.norm()
        if i < j:
            value = ti.Vector.zero(ti.f64, 10)
            inside = r < r_cut
            if ti.static(masked):
                if keep[i, j] == 0:
                    inside = False
            if inside:
                t = 1.0 / r
                eps = (r - 1.0) / r  # 1 - t without cancellation
                log_eps = ti.log(eps)
                log_1pt = ti.log(1.0 + t)
                # the singular functions S1..S5 of resistance.singular_basis, even and odd
                pp1 = -eps * log_eps
                pm1 = -(1.0 + t) * log_1pt
                pp2 = -eps * eps * log_eps
                pm2 = -(1.0 + t) * (1.0 + t) * log_1pt
                pp3 = -eps * eps * eps * log_eps
                pm3 = -(1.0 + t) * (1.0 + t) * (1.0 + t) * log_1pt
                s1 = 1.0 / (eps * (1.0 + t))
                even = ti.Vector(
                    [
                        s1,
                        -log_eps - log_1pt,
                        2.0 * (pp1 + pm1),
                        0.5 * (pp2 + pm2),
                        0.5 * (pp3 + pm3),
                    ]
                )
                odd = ti.Vector(
                    [
                        t * s1,
                        log_1pt - log_eps,
                        2.0 * (pp1 - pm1),
                        0.5 * (pp2 - pm2),
                        0.5 * (pp3 - pm3),
                    ]
                )
                # sum_m series[f, m] t^m for all ten f at once, stopped once t^m < 1e-19: the
                # coefficients beyond m = 50 are below 2e-4, the rest is < 1e-21
                poly = ti.Vector.zero(ti.f64, 10)
                power = 1.0
                for m in range(top + 1):
                    for f in ti.static(range(10)):
                        poly[f] += consts[series0 + f * (top + 1) + m] * power
                    power *= t
                    if power < 1e-19:
                        break
                piece = ti.min(ti.cast(t * pieces, ti.i32), pieces - 1)
                x = 2.0 * (t * pieces - piece) - 1.0
                for f in ti.static(range(10)):
                    singular = 0.0
                    for k in ti.static(range(5)):
                        if ti.static(_PARITY[f] == 0):
                            singular += consts[1 + 5 * f + k] * even[k]
                        else:
                            singular += consts[1 + 5 * f + k] * odd[k]
                    start = cheb0 + (f * pieces + piece) * (degree + 1)
                    value[f] = singular + poly[f] - _clenshaw(consts, start, degree, x)
            delta[i, j] = value
            delta[j, i] = value
    # rows of sphere i: pair blocks written once, self blocks summed over the partners
    for i in range(n):
        ui = 3 * i
        wi = 3 * n + 3 * i
        a11 = ti.Matrix.zero(ti.f64, 3, 3)  # self blocks, summed over the partners
        b11 = ti.Matrix.zero(ti.f64, 3, 3)  # torque on i from translation of i
        c11 = ti.Matrix.zero(ti.f64, 3, 3)
        for j in range(n):
            if j != i:
                dv = ti.Vector(
                    [pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2]]
                )
                d = dv / dv.norm()
                dl = delta[i, j]
                uj = 3 * j
                wj = 3 * n + 3 * j
                for a, b in ti.static(ti.ndrange(3, 3)):
                    dd = d[a] * d[b]
                    perp = (1.0 if a == b else 0.0) - dd
                    eps_d = 0.0  # eps_abm d_m
                    for m in ti.static(range(3)):
                        if ti.static(_LEVI[a][b][m] != 0):
                            eps_d += _LEVI[a][b][m] * d[m]
                    # normalisations 6 pi eta a = 3, 4 pi eta a^2 = 1, 8 pi eta a^3 = 1
                    a11[a, b] += 3.0 * (dl[_F["XA11"]] * dd + dl[_F["YA11"]] * perp)
                    c11[a, b] += dl[_F["XC11"]] * dd + dl[_F["YC11"]] * perp
                    b11[a, b] += dl[_F["YB11"]] * eps_d
                    # d points from i to j, so B_21 = -B_12 (JO 1.12) is read as seen from i;
                    # forces from rotation are the transposed torque blocks
                    b12 = dl[_F["YB12"]] * eps_d  # torque on i from translation of j
                    out[ui + a, uj + b] = 3.0 * (dl[_F["XA12"]] * dd + dl[_F["YA12"]] * perp)
                    out[wi + a, wj + b] = dl[_F["XC12"]] * dd + dl[_F["YC12"]] * perp
                    out[wi + a, uj + b] = b12
                    out[ui + b, wj + a] = -b12
        for a, b in ti.static(ti.ndrange(3, 3)):
            out[ui + a, ui + b] = a11[a, b]
            out[wi + a, wi + b] = c11[a, b]
            out[wi + a, ui + b] = b11[a, b]
            out[ui + b, wi + a] = b11[a, b]


@ti.kernel
def _slopes(
    pos: ti.types.ndarray(dtype=ti.f64, ndim=2),
    pairs: ti.types.ndarray(dtype=ti.i32, ndim=2),
    consts: ti.types.ndarray(dtype=ti.f64, ndim=1),
    out: ti.types.ndarray(dtype=ti.f64, ndim=2),
    top: ti.template(),
    pieces: ti.template(),
    degree: ti.template(),
):
    # consts = [h (10, 5), series (10, top + 1), cheb (10, pieces, degree + 1), its derivative
    # in x (10, pieces, degree)]
    series0 = 10 * 5
    cheb0 = series0 + 10 * (top + 1)
    slope0 = cheb0 + 10 * pieces * (degree + 1)
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        dv = ti.Vector([pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2]])
        r = dv.norm()
        t = 1.0 / r
        eps = (r - 1.0) / r  # 1 - t without cancellation
        log_eps = ti.log(eps)
        log_1pt = ti.log(1.0 + t)
        # the singular functions S1..S5 (resistance.singular_basis) and their t-derivatives
        # (resistance.singular_basis_derivative), even and odd
        pp1 = -eps * log_eps
        pm1 = -(1.0 + t) * log_1pt
        pp2 = -eps * eps * log_eps
        pm2 = -(1.0 + t) * (1.0 + t) * log_1pt
        pp3 = -eps * eps * eps * log_eps
        pm3 = -(1.0 + t) * (1.0 + t) * (1.0 + t) * log_1pt
        s1 = 1.0 / (eps * (1.0 + t))
        even = ti.Vector(
            [s1, -log_eps - log_1pt, 2.0 * (pp1 + pm1), 0.5 * (pp2 + pm2), 0.5 * (pp3 + pm3)]
        )
        odd = ti.Vector(
            [t * s1, log_1pt - log_eps, 2.0 * (pp1 - pm1), 0.5 * (pp2 - pm2), 0.5 * (pp3 - pm3)]
        )
        dpp1 = log_eps + 1.0
        dpm1 = -(log_1pt + 1.0)
        dpp2 = eps * (2.0 * log_eps + 1.0)
        dpm2 = -(1.0 + t) * (2.0 * log_1pt + 1.0)
        dpp3 = eps * eps * (3.0 * log_eps + 1.0)
        dpm3 = -(1.0 + t) * (1.0 + t) * (3.0 * log_1pt + 1.0)
        square = s1 * s1
        d_even = ti.Vector(
            [
                2.0 * t * square,
                1.0 / eps - 1.0 / (1.0 + t),
                2.0 * (dpp1 + dpm1),
                0.5 * (dpp2 + dpm2),
                0.5 * (dpp3 + dpm3),
            ]
        )
        d_odd = ti.Vector(
            [
                (1.0 + t * t) * square,
                1.0 / eps + 1.0 / (1.0 + t),
                2.0 * (dpp1 - dpm1),
                0.5 * (dpp2 - dpm2),
                0.5 * (dpp3 - dpm3),
            ]
        )
        # sum_m series[f, m] t^m and sum_m m series[f, m] t^(m-1), stopped once t^m < 1e-19
        poly = ti.Vector.zero(ti.f64, 10)
        d_poly = ti.Vector.zero(ti.f64, 10)
        power = 1.0
        lower = 0.0  # t^(m-1)
        for m in range(top + 1):
            for f in ti.static(range(10)):
                coefficient = consts[series0 + f * (top + 1) + m]
                poly[f] += coefficient * power
                d_poly[f] += m * coefficient * lower
            lower = power
            power *= t
            if power < 1e-19:
                break
        piece = ti.min(ti.cast(t * pieces, ti.i32), pieces - 1)
        x = 2.0 * (t * pieces - piece) - 1.0
        for f in ti.static(range(10)):
            singular = 0.0
            d_singular = 0.0
            for k in ti.static(range(5)):
                if ti.static(_PARITY[f] == 0):
                    singular += consts[5 * f + k] * even[k]
                    d_singular += consts[5 * f + k] * d_even[k]
                else:
                    singular += consts[5 * f + k] * odd[k]
                    d_singular += consts[5 * f + k] * d_odd[k]
            start = cheb0 + (f * pieces + piece) * (degree + 1)
            d_start = slope0 + (f * pieces + piece) * degree
            multipole = _clenshaw(consts, start, degree, x)
            d_multipole = 2.0 * pieces * _clenshaw(consts, d_start, degree - 1, x)
            out[p, f] = singular + poly[f] - multipole
            out[p, 10 + f] = -t * t * (d_singular + d_poly[f] - d_multipole)


def slopes(
    r: np.ndarray,
    pairs: np.ndarray,
    h: np.ndarray,
    series: np.ndarray,
    cheb: np.ndarray,
    cheb_slope: np.ndarray,
) -> np.ndarray:
    """The ten correction scalars of the given pairs and their derivatives by the distance.

    The numpy references are :func:`tiloop.model.hydro.lubrication.correction_scalars` and
    :func:`tiloop.model.hydro.lubrication.correction_derivatives`.

    Parameters
    ----------
    r : ndarray, shape (N, 3), float64 [d]
        Sphere centres.
    pairs : ndarray, shape (M, 2), int
        Pairs ``(i, j)``, each at a distance > 1 within the table's cutoff (chosen by the
        caller).
    h, series, cheb : ndarray
        As in :func:`fill`.
    cheb_slope : ndarray, shape (10, P, D), float64
        The Chebyshev coefficients of ``d/dx`` of ``cheb`` on each interval.

    Returns
    -------
    ndarray, shape (M, 20), float64
        The scalars (dimensionless) in the order of
        :data:`tiloop.kernels.laws.TWO_SPHERE_FUNCTIONS`, then their derivatives [1/d].
    """
    consts = _packed_slopes(_Same(h), _Same(series), _Same(cheb), _Same(cheb_slope))
    pairs = np.ascontiguousarray(pairs, dtype=np.int32)
    out = np.empty((len(pairs), 20))
    if len(pairs):
        top, pieces, degree = series.shape[1] - 1, cheb.shape[1], cheb.shape[2] - 1
        _slopes(np.ascontiguousarray(r, dtype=np.float64), pairs, consts, out, top, pieces, degree)
    return out


def fill(
    r: np.ndarray,
    h: np.ndarray,
    series: np.ndarray,
    cheb: np.ndarray,
    r_cut: float,
    out: np.ndarray,
    keep: np.ndarray | None = None,
) -> None:
    """Write the lubrication correction of all pairs of ``r`` into ``out``, or of the pairs
    ``keep`` marks.

    Parameters
    ----------
    r : ndarray, shape (N, 3), float64 [d]
        Sphere centres, pairwise distances > 1 (checked by the caller).
    h : ndarray, shape (10, 5), float64
        Amplitudes of the singular functions (``tiloop.model.hydro.resistance.table()["h"]``).
    series : ndarray, shape (10, K + 1), float64
        Remainder series coefficients (``tiloop.model.hydro.resistance.table()["d"]``).
    cheb : ndarray, shape (10, P, D + 1), float64
        Chebyshev coefficients of the two-sphere multipole functions on P equal intervals of
        t = 1/r in [0, 1].
    r_cut : float [d]
        Pairs at or beyond this distance are skipped.
    out : ndarray, shape (6N, 6N), float64, paper units
        Overwritten (every entry is written).
    keep : ndarray, shape (N, N), int32, optional
        Nonzero at ``[i, j]`` (``i < j`` is read) for a pair that carries the correction; a pair
        left out contributes nothing, to its pair blocks or to the self blocks. Default: every
        pair within ``r_cut`` (compiled without the test).
    """
    r = np.ascontiguousarray(r, dtype=np.float64)
    consts = _packed(_Same(h), _Same(series), _Same(cheb), float(r_cut))
    masked = keep is not None
    if masked:
        keep = np.ascontiguousarray(keep, dtype=np.int32)
        if keep.shape != (len(r), len(r)):
            raise ValueError(f"keep must have shape {(len(r), len(r))}, got {keep.shape}")
    else:
        keep = _NO_MASK
    top, pieces, degree = series.shape[1] - 1, cheb.shape[1], cheb.shape[2] - 1
    _fill(r, consts, _scratch(len(r)), out, keep, top, pieces, degree, masked)


_NO_MASK = np.ones((1, 1), dtype=np.int32)
"""Stand-in for the mask where there is none (the unmasked kernel never reads it)."""


class _Same:
    """Hashable handle of an array by identity (the tables are built once and cached)."""

    def __init__(self, array: np.ndarray) -> None:
        self.array = array

    def __hash__(self) -> int:
        return id(self.array)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Same) and other.array is self.array


@functools.lru_cache(maxsize=8)
def _packed(h: _Same, series: _Same, cheb: _Same, r_cut: float) -> np.ndarray:
    """The constants of the kernel as one array (fewer kernel arguments, cheaper launch)."""
    parts = [np.array([r_cut]), h.array, series.array, cheb.array]
    return np.concatenate([np.ravel(np.asarray(p, dtype=np.float64)) for p in parts])


@functools.lru_cache(maxsize=8)
def _packed_slopes(h: _Same, series: _Same, cheb: _Same, cheb_slope: _Same) -> np.ndarray:
    """The constants of :func:`slopes` as one array."""
    parts = [h.array, series.array, cheb.array, cheb_slope.array]
    return np.concatenate([np.ravel(np.asarray(p, dtype=np.float64)) for p in parts])


@functools.lru_cache(maxsize=8)
def _scratch(n: int) -> np.ndarray:
    """Pair scalars of every ordered pair, shape (N, N, 10), float64 (rewritten every call)."""
    return np.zeros((n, n, 10))
