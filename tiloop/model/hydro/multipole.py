"""Multipole method of order L for N equal rigid spheres.

The lubrication correction is built on top of this model, in :mod:`tiloop.model.hydro.lubrication`
(:class:`~tiloop.model.hydro.lubrication.LubricatedMultipole`); this module knows nothing of it.

The method of Cichocki, Felderhof, Hinsen, Wajnryb and Bławzdziewicz, J. Chem. Phys. 100, 3780
(1994) truncates the induced force density on every sphere at force multipoles of order
``l = 1 .. L`` with three families each, ``3 L (L + 2)`` unknowns per sphere. This module
implements it as what it is mathematically: a Galerkin projection of the single-layer (Oseen)
boundary-integral operator

    (S f)(x) = sum_j  int_{S_j} G(x - y) . f(y) dS_y,   G(r) = (I / r + r r / r^3) / (8 pi eta)

onto the space ``V_L`` of surface vector fields built on every sphere from the scalar spherical
harmonics of degree 1 .. L (the types ``n Y_lm``, ``grad_s Y_lm``, ``n x grad_s Y_lm``), with the
same space for the test functions. The uniform normal density (degree 0) makes no flow and is
left out. The Galerkin matrix ``M`` (size ``N K``, ``K = 3 L (L + 2)``) is symmetric positive
definite. On each sphere the first six basis densities carry unit force and unit torque and all
others carry neither, so that

    friction  = (M^-1)_PP,     mobility  = M_PP - M_PQ M_QQ^-1 M_QP,

with ``P`` the force and torque rows and ``Q`` the rest. The truncated equations depend only
on the subspace ``V_L``, not on the basis: they reproduce the two-sphere HYDROLIB reference to
its own precision, about 1e-11 (its coefficient files carry 10 to 15 digits; see
``tests/test_multipole.py``), and so do clusters of six spheres in arbitrary orientation
compared with a scratch build of HYDROLIB at L = 1 .. 4.

How the blocks are computed, exactly (no quadrature of singular or near-singular integrals):

* The single-layer velocity of a density ``f`` on sphere j is written in Papkovich–Neuber form,
  ``u = grad(x . Phi + chi) - 2 Phi`` about the centre of j, with the harmonic potentials
  ``Phi = -1/(8 pi eta) int f(y) / |x - y| dS_y`` and ``chi = 1/(8 pi eta) int (y . f(y)) / |x - y|
  dS_y``: Laplace single layers, finite sums of irregular solid harmonics because ``f`` is a
  polynomial on the sphere.
* Moving the origin by ``d`` keeps ``Phi`` and turns ``chi`` into ``chi + d . Phi``; the
  irregular harmonics are re-expanded about sphere i with the addition theorem of solid
  harmonics, then ``u`` is projected on the test functions of sphere i.
* All surface integrals of polynomials are done with a Gauss product rule that is exact for
  them. What is left depends on the pair vector ``d`` only through the functions
  ``I_n^nu(d)`` and ``|d|^2 I_n^nu(d)`` (irregular solid harmonics), so every pair block is a
  fixed sparse linear combination of those: the coefficient table built here once per order and
  evaluated for all pairs in one Taichi kernel (:mod:`tiloop.kernels.multipole`).
* The self block is known in closed form (:func:`self_block`).

Units: paper units, bead diameter ``d = 1`` (sphere radius ``a = 1/2``), ``pi eta = 1``. A lone
sphere has translational mobility 1/3 and rotational mobility 1; friction 3 and 1.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from fractions import Fraction
from math import comb, factorial, inf, isqrt, sqrt
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from tiloop.model.hydro.models import RADIUS, Linearization, Mobility, as_positions
from tiloop.model.schema import Key

if TYPE_CHECKING:
    from tiloop.model.hydro.derivative import PairSlopes

MAX_ORDER = 6
"""Largest multipole order ``L`` accepted (scenes validate against this value)."""

_OSEEN = 1.0 / 8.0
"""Prefactor ``1 / (8 pi eta)`` of the Oseen tensor with ``pi eta = 1``."""

_SOURCE_MARGIN = 1
"""Source degrees beyond ``L`` kept in the Laplace single layers (density components reach L+1)."""
_TARGET_MARGIN = 3
"""Local degrees beyond ``L`` kept on the target sphere (``x_k grad Phi_k`` lowers degree by 2)."""
_DROP = 1e-14
"""Relative size below which a table term is a structural zero (rounding noise of the build)."""


def _lm_index(lmax: int) -> list[tuple[int, int]]:
    """All (l, m) with ``0 <= l <= lmax``, ``|m| <= l``, in the flat order ``l^2 + l + m``."""
    return [(l, m) for l in range(lmax + 1) for m in range(-l, l + 1)]


def solid_harmonics(x: np.ndarray, lmax: int) -> tuple[np.ndarray, np.ndarray]:
    """Regular solid harmonics in Racah normalisation and their gradients.

    ``R_l^m(x) = sqrt(4 pi / (2 l + 1)) |x|^l Y_l^m(x / |x|)`` with the Condon–Shortley phase,
    from the explicit polynomial form ``R_l^m = sqrt((l+m)! (l-m)!) S_l^m``,
    ``S_l^m = sum (-(x + i y)/2)^p / p! ((x - i y)/2)^q / q! z^s / s!`` over ``p - q = m``,
    ``p + q + s = l``, whose derivatives are again ``S`` of degree ``l - 1``.

    Parameters
    ----------
    x : ndarray, shape (P, 3), float64
    lmax : int

    Returns
    -------
    r : ndarray, shape (P, (lmax + 1)^2), complex128
        ``R_l^m(x)`` at flat index ``l^2 + l + m``.
    grad : ndarray, shape (P, (lmax + 1)^2, 3), complex128
    """
    u = x[:, 0] + 1j * x[:, 1]
    v = x[:, 0] - 1j * x[:, 1]
    z = x[:, 2].astype(complex)
    npts, nlm = len(x), (lmax + 1) ** 2
    s = np.zeros((npts, nlm), complex)
    for l, m in _lm_index(lmax):
        acc = np.zeros(npts, complex)
        for q in range(l + 1):
            p, rest = q + m, l - 2 * q - m
            if p >= 0 and rest >= 0:
                acc += (
                    (-u / 2) ** p / factorial(p) * (v / 2) ** q / factorial(q) * z**rest
                ) / factorial(rest)
        s[:, l * l + l + m] = acc
    grad = np.zeros((npts, nlm, 3), complex)
    for l, m in _lm_index(lmax):
        if l == 0:
            continue
        lower = {
            mm: s[:, (l - 1) ** 2 + (l - 1) + mm] if abs(mm) <= l - 1 else 0.0
            for mm in (m - 1, m, m + 1)
        }
        k = l * l + l + m
        grad[:, k, 0] = (-lower[m - 1] + lower[m + 1]) / 2
        grad[:, k, 1] = 1j * (-lower[m - 1] - lower[m + 1]) / 2
        grad[:, k, 2] = lower[m]
    norm = np.array([sqrt(factorial(l + m) * factorial(l - m)) for l, m in _lm_index(lmax)])
    return s * norm, grad * norm[:, None]


def clebsch_gordan(j1: int, m1: int, j2: int, m2: int, j: int, m: int) -> float:
    """Clebsch–Gordan coefficient <j1 m1; j2 m2 | j m> (Racah's formula, exact rationals)."""
    if (
        m1 + m2 != m
        or abs(m1) > j1
        or abs(m2) > j2
        or abs(m) > j
        or not abs(j1 - j2) <= j <= j1 + j2
    ):
        return 0.0
    f = factorial
    square = Fraction(
        (2 * j + 1) * f(j + j1 - j2) * f(j - j1 + j2) * f(j1 + j2 - j),
        f(j1 + j2 + j + 1),
    ) * (f(j + m) * f(j - m) * f(j1 - m1) * f(j1 + m1) * f(j2 - m2) * f(j2 + m2))
    total = Fraction(0)
    for k in range(j1 + j2 + 1):
        args = (k, j1 + j2 - j - k, j1 - m1 - k, j2 + m2 - k, j - j2 + m1 + k, j - j1 - m2 + k)
        if min(args) >= 0:
            den = 1
            for t in args:
                den *= f(t)
            total += Fraction((-1) ** k, den)
    value = square * total * total
    root = sqrt(value.numerator) / sqrt(value.denominator)
    if (
        isqrt(value.numerator) ** 2 == value.numerator
        and isqrt(value.denominator) ** 2 == value.denominator
    ):
        root = isqrt(value.numerator) / isqrt(value.denominator)
    return root if total >= 0 else -root


def _sphere_quadrature(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre in cos(theta) times a uniform rule in phi on the unit sphere.

    Exact for polynomials of degree ``2 n - 1`` restricted to the sphere.

    Returns
    -------
    normals : ndarray, shape (2 n^2, 3), float64
    weights : ndarray, shape (2 n^2,), float64 (sum 4 pi)
    """
    t, wt = np.polynomial.legendre.leggauss(n)
    nphi = 2 * n
    phi = 2 * np.pi * np.arange(nphi) / nphi
    ct, ph = np.meshgrid(t, phi, indexing="ij")
    st = np.sqrt(1 - ct**2)
    normals = np.stack([st * np.cos(ph), st * np.sin(ph), ct], axis=-1).reshape(-1, 3)
    weights = np.outer(wt, np.full(nphi, 2 * np.pi / nphi)).ravel()
    return normals, weights


def basis_densities(normals: np.ndarray, order: int) -> np.ndarray:
    """The basis of ``V_L`` on one sphere, as force densities on its surface.

    Order of the ``K = 3 L (L + 2)`` functions: unit force ``e_k / (4 pi a^2)`` (k = x, y, z),
    unit torque ``3 e_k x (a n) / (8 pi a^4)``, the force- and torque-free degree-1 field
    ``(3 n n_k - e_k) / (4 pi a^2)``; then for l = 2 .. L and real ``Y_lm`` (m = -l .. l)
    the triple ``n Y``, ``grad_s Y / sqrt(l (l + 1))``, ``n x grad_s Y / sqrt(l (l + 1))``, each
    scaled by ``sqrt(2 l + 1) / (4 pi a^2)`` (real Y from the Racah-normalised ``R_l^m``:
    ``sqrt 2 Re R_l^m`` for m > 0, ``sqrt 2 Im R_l^|m|`` for m < 0).

    Parameters
    ----------
    normals : ndarray, shape (P, 3), float64
        Unit outward normals of the surface points ``x = a n``.
    order : int

    Returns
    -------
    ndarray, shape (P, K, 3), float64 [force / d^2]
    """
    a = RADIUS
    npts = len(normals)
    eye = np.eye(3)
    cols = [np.broadcast_to(eye[k] / (4 * np.pi * a * a), (npts, 3)) for k in range(3)]
    cols += [3 * np.cross(eye[k], a * normals) / (8 * np.pi * a**4) for k in range(3)]
    cols += [(3 * normals * normals[:, k : k + 1] - eye[k]) / (4 * np.pi * a * a) for k in range(3)]
    rl, grad = solid_harmonics(normals, order)
    for l in range(2, order + 1):
        scale = sqrt(2 * l + 1) / (4 * np.pi * a * a)
        for m in range(-l, l + 1):
            k = l * l + l + abs(m)
            if m == 0:
                y, g = rl[:, k].real, grad[:, k].real
            elif m > 0:
                y, g = sqrt(2) * rl[:, k].real, sqrt(2) * grad[:, k].real
            else:
                y, g = sqrt(2) * rl[:, k].imag, sqrt(2) * grad[:, k].imag
            gs = (g - l * y[:, None] * normals) / sqrt(l * (l + 1))  # grad R = grad_s Y + l Y n
            cols += [scale * y[:, None] * normals, scale * gs, scale * np.cross(normals, gs)]
    return np.stack(cols, axis=1)


@dataclass(frozen=True, eq=False)
class Tables:
    """Order-dependent coefficient tables of the Galerkin matrix (built once per order).

    A pair block ``B(d)`` (test sphere i, source sphere j, ``d = r_i - r_j``) is a sparse
    linear combination of the functions ``g[f](d) = (Re or Im, func_part[f]) H_n^nu(d) *
    |d|^(2 func_power[f])`` with ``H_n^nu = |d|^n P_n^nu(cos theta) e^(i nu phi) / |d|^(2 n + 1)``
    (``nu >= 0``, Condon–Shortley phase), ``func_slot[f] = n (n + 1) / 2 + nu``. Each ``g[f]``
    has the parity ``(-1)^n`` under ``d -> -d``, and the symmetry of ``M`` gives ``B(-d) =
    B(d)^T``; so one list of terms serves the two entries ``(a, b)`` and ``(b, a)``: with
    ``even = sum coef[t] g[term_func[t]]`` over ``t`` in ``[ptr[2 e], ptr[2 e + 1])`` (even n)
    and ``odd`` the same over ``[ptr[2 e + 1], ptr[2 e + 2])`` (odd n), ``B[a, b] = even + odd``
    and ``B[b, a] = even - odd`` for the entry ``e`` with ``(entry_a[e], entry_b[e]) = (a, b)``,
    ``a <= b`` (on the diagonal the odd part vanishes).

    Attributes
    ----------
    order : int
    size : int
        ``K = 3 L (L + 2)``, unknowns per sphere.
    self_block : ndarray, shape (K, K), float64 [1 / (pi eta d)]
    entry_a, entry_b : ndarray, shape (K (K + 1) / 2,), int32
        The entries ``a <= b`` of a block, ordered by ``a`` then ``b``.
    ptr : ndarray, shape (K (K + 1) + 1,), int32
    term_func : ndarray, shape (T,), int32
    coef : ndarray, shape (T,), float64
    func_slot, func_part, func_power : ndarray, shape (F,), int32
    nmax : int
        Largest harmonic degree ``n`` used.
    """

    order: int
    size: int
    self_block: np.ndarray
    entry_a: np.ndarray
    entry_b: np.ndarray
    ptr: np.ndarray
    term_func: np.ndarray
    coef: np.ndarray
    func_slot: np.ndarray
    func_part: np.ndarray
    func_power: np.ndarray
    nmax: int


@functools.cache
def tables(order: int) -> Tables:
    """Build (once per order) the self block and the pair coefficient table.

    Parameters
    ----------
    order : int
        Multipole order ``L``.

    Returns
    -------
    Tables
    """
    a, pre = RADIUS, _OSEEN
    lsrc, ltgt = order + _SOURCE_MARGIN, order + _TARGET_MARGIN
    normals, weights = _sphere_quadrature(order + ltgt + 4)
    x, w = a * normals, a * a * weights
    dens = basis_densities(normals, order)
    size = dens.shape[1]
    rl, grad = solid_harmonics(x, max(lsrc, ltgt))
    src_lm, tgt_lm = _lm_index(lsrc), _lm_index(ltgt)
    nsrc, ntgt = len(src_lm), len(tgt_lm)

    # Laplace single layers: int g(y) / |x - y| dS_y = sum_lm [int g R_l^m* dS] I_l^m(x), |x| > a.
    proj = (w[:, None] * rl[:, :nsrc].conj()).T  # (nsrc, P)
    src_phi = np.stack([-pre * proj @ dens[:, :, k] for k in range(3)])  # (3, nsrc, K)
    src_chi = pre * proj @ np.einsum("pk,pbk->pb", x, dens)  # (nsrc, K)

    # Test projections of u = -Phi + x_k grad Phi_k + grad chi for Phi_k, chi = R_lambda^mu.
    dot_grad = np.einsum("pak,plk->pal", dens, grad[:, :ntgt])  # phi_alpha . grad R
    eval_phi = np.stack(
        [
            np.einsum("p,pa,pl->al", w, -dens[:, :, k], rl[:, :ntgt])
            + np.einsum("p,pal,p->al", w, dot_grad, x[:, k])
            for k in range(3)
        ]
    )  # (3, K, ntgt)
    eval_chi = np.einsum("p,pal->al", w, dot_grad)  # (K, ntgt)

    # Pair blocks: I_l^m(x' + d) = sum sqrt(C(2l+2lam+1, 2lam)) <lam mu; l+lam, m-mu | l m>
    # R_lam^mu(x') I_{l+lam}^{m-mu}(d) (addition theorem, |x'| < |d|); chi_i = chi + d . Phi.
    groups: dict[tuple[int, int], list[tuple[int, int, float]]] = {}
    for b, (lam, mu) in enumerate(tgt_lm):
        for s, (l, m) in enumerate(src_lm):
            c = sqrt(comb(2 * l + 2 * lam + 1, 2 * lam)) * clebsch_gordan(
                lam, mu, l + lam, m - mu, l, m
            )
            if c != 0.0:
                groups.setdefault((l + lam, m - mu), []).append((b, s, c))
    nfull = lsrc + ltgt + 1
    terms: dict[tuple[int, int, int], np.ndarray] = {}  # (n, nu, power) -> complex (K, K)
    dk_rules = _coordinate_products(nfull)
    for (n, nu), members in groups.items():
        b_idx = np.array([t[0] for t in members])
        s_idx = np.array([t[1] for t in members])
        c = np.array([t[2] for t in members])
        plain = sum(eval_phi[k][:, b_idx] @ (c[:, None] * src_phi[k][s_idx]) for k in range(3))
        plain = plain + eval_chi[:, b_idx] @ (c[:, None] * src_chi[s_idx])
        terms[(n, nu, 0)] = terms.get((n, nu, 0), 0) + plain
        for k in range(3):  # d_k I_n^nu = sum c1 |d|^2 I_{n+1}^nu' + c2 I_{n-1}^nu'
            shifted = eval_chi[:, b_idx] @ (c[:, None] * src_phi[k][s_idx])
            for (n2, nu2, power), factor in dk_rules[(k, n, nu)].items():
                terms[(n2, nu2, power)] = terms.get((n2, nu2, power), 0) + factor * shifted
    return _sparse_table(order, size, self_block(order), terms)


def _coordinate_products(
    nmax: int,
) -> dict[tuple[int, int, int], dict[tuple[int, int, int], complex]]:
    """Rules ``x_k I_n^nu(x) = sum c |x|^(2 power) I_n'^nu'(x)`` with ``n' = n +- 1``.

    On the unit sphere ``n_k R_n^nu`` splits into degrees ``n + 1`` and ``n - 1``; since
    ``I_n = R_n / |x|^(2n+1)``, the degree ``n + 1`` part comes with ``|x|^2`` (power 1).
    Coefficients are exact projections with ``int |R_l^m|^2 dOmega = 4 pi / (2 l + 1)``.

    Returns
    -------
    dict keyed by (k, n, nu) of dicts keyed by (n', nu', power) of complex coefficients.
    """
    normals, weights = _sphere_quadrature(nmax + 3)
    rl, _ = solid_harmonics(normals, nmax + 1)
    rules: dict[tuple[int, int, int], dict[tuple[int, int, int], complex]] = {}
    for k in range(3):
        for n, nu in _lm_index(nmax):
            f = normals[:, k] * rl[:, n * n + n + nu] * weights
            out: dict[tuple[int, int, int], complex] = {}
            for n2, power in ((n + 1, 1), (n - 1, 0)):
                if n2 < 0:
                    continue
                for nu2 in (nu - 1, nu, nu + 1):
                    if abs(nu2) > n2:
                        continue
                    val = np.sum(f * rl[:, n2 * n2 + n2 + nu2].conj()) * (2 * n2 + 1) / (4 * np.pi)
                    if abs(val) > 1e-13:
                        out[(n2, nu2, power)] = complex(val)
            rules[(k, n, nu)] = out
    return rules


def self_block(order: int) -> np.ndarray:
    """Galerkin block of one sphere with itself, in closed form.

    The single-layer operator of a sphere is diagonal in the vector spherical harmonics
    (Lamb's solution inside and outside the sphere, matched across the force layer). With the
    normalisation of :func:`basis_densities` and ``pi eta = 1``, ``a = 1/2``:
    unit force 1/3, unit torque 1, the force- and torque-free degree-1 density 1/15; for
    ``l >= 2`` and each m, toroidal ``1 / (2 (2l + 1))`` and, with
    ``c = 1 / (2 (2l - 1) (2l + 1) (2l + 3))``, the normal/tangential pair
    ``[[2 l (l + 1) c, 3 sqrt(l (l + 1)) c], [3 sqrt(l (l + 1)) c, (2 l^2 + 2 l + 3) c]]``.
    These values agree with the single-layer integral evaluated by singularity-free polar
    quadrature (``tests/reference_multipole.py``) and with the Papkovich–Neuber form of the
    exterior field taken onto the surface, to rounding.

    Parameters
    ----------
    order : int

    Returns
    -------
    ndarray, shape (K, K), float64 [1 / (pi eta d)]
    """
    size = 3 * order * (order + 2)
    block = np.zeros((size, size))
    block[np.arange(9), np.arange(9)] = [1 / 3] * 3 + [1.0] * 3 + [1 / 15] * 3
    k = 9
    for l in range(2, order + 1):
        c = 1.0 / (2 * (2 * l - 1) * (2 * l + 1) * (2 * l + 3))
        for _ in range(2 * l + 1):
            block[k, k] = 2 * l * (l + 1) * c
            block[k + 1, k + 1] = (2 * l * l + 2 * l + 3) * c
            block[k, k + 1] = block[k + 1, k] = 3 * sqrt(l * (l + 1)) * c
            block[k + 2, k + 2] = 1.0 / (2 * (2 * l + 1))
            k += 3
    return block


def _sparse_table(
    order: int, size: int, block: np.ndarray, terms: dict[tuple[int, int, int], Any]
) -> Tables:
    """Turn complex coefficient matrices of ``I_n^nu`` into the real sparse :class:`Tables`.

    With ``I_n^nu = N H_n^nu`` (``N = sqrt((n - nu)! / (n + nu)!)``) and ``I_n^-nu = (-1)^nu
    conj(I_n^nu)``, the pair ``nu, -nu`` contributes ``Re H N (A_nu + (-1)^nu A_-nu)`` and
    ``Im H i N (A_nu - (-1)^nu A_-nu)``, both real.
    """
    real_terms: list[tuple[int, int, int, np.ndarray, float]] = []  # slot, part, power, coef, scale
    degrees = sorted({key[0] for key in terms})
    for n in degrees:
        for nu in range(n + 1):
            norm = sqrt(factorial(n - nu) / factorial(n + nu))
            size_h = 1.0 / norm  # |H_n^nu| on the unit sphere is at most about this
            for power in (0, 1):
                plus = terms.get((n, nu, power))
                minus = terms.get((n, -nu, power))
                if plus is None and minus is None:
                    continue
                plus = 0 if plus is None else plus
                minus = 0 if minus is None else minus
                slot = n * (n + 1) // 2 + nu
                if nu == 0:
                    parts = [(0, norm * plus)]
                else:
                    sign = (-1) ** nu
                    parts = [
                        (0, norm * (plus + sign * minus)),
                        (1, 1j * norm * (plus - sign * minus)),
                    ]
                for part, mat in parts:
                    mat = np.asarray(mat, dtype=complex) * np.ones((size, size))
                    if np.max(np.abs(mat.imag)) > 1e-10 * max(1.0, np.max(np.abs(mat))):
                        raise RuntimeError(
                            "pair table is not real: harmonic tables are inconsistent"
                        )
                    real_terms.append((slot, part, power, mat.real, size_h))
    mags = np.array([np.abs(t[3]) * t[4] for t in real_terms])  # (T, K, K)
    keep = mags > _DROP * mags.max(axis=0, keepdims=True)
    del mags
    slots = np.array([t[0] for t in real_terms])
    odd = _degree(slots) % 2 == 1
    # B(-d) = B(d)^T and g(-d) = (-1)^n g(d): the (b, a) coefficients are (-1)^n times the
    # (a, b) ones, to rounding; average the two (either may have been dropped as zero).
    coefs = np.array([t[3] for t in real_terms])  # (T, K, K)
    coefs *= keep
    coefs += np.where(odd, -1.0, 1.0)[:, None, None] * coefs.transpose(0, 2, 1)
    counted = keep.astype(np.int8) + keep.transpose(0, 2, 1)
    coefs /= np.maximum(counted, 1)
    entry_a, entry_b = np.triu_indices(size)
    present = counted[:, entry_a, entry_b] > 0  # (T, E)
    present &= ~(odd[:, None] & (entry_a == entry_b)[None, :])  # the diagonal is even in d
    used = np.nonzero(present.any(axis=1))[0]
    entry, func = np.nonzero(present[used].T)  # func indexes ``used``
    parity = odd[used][func].astype(int)
    order_terms = np.lexsort((func, parity, entry))
    entry, func, parity = entry[order_terms], func[order_terms], parity[order_terms]
    counts = np.bincount(2 * entry + parity, minlength=2 * len(entry_a))
    return Tables(
        order=order,
        size=size,
        self_block=np.ascontiguousarray(block),
        entry_a=entry_a.astype(np.int32),
        entry_b=entry_b.astype(np.int32),
        ptr=np.concatenate([[0], np.cumsum(counts)]).astype(np.int32),
        term_func=func.astype(np.int32),
        coef=np.ascontiguousarray(coefs[used[func], entry_a[entry], entry_b[entry]]),
        func_slot=slots[used].astype(np.int32),
        func_part=np.array([real_terms[t][1] for t in used], dtype=np.int32),
        func_power=np.array([real_terms[t][2] for t in used], dtype=np.int32),
        nmax=int(_degree(slots[used]).max()),
    )


def _degree(slots: np.ndarray) -> np.ndarray:
    """Harmonic degree ``n`` of flat slots ``n (n + 1) / 2 + nu``, shape like ``slots``, int."""
    return np.array([(isqrt(8 * int(s) + 1) - 1) // 2 for s in np.ravel(slots)], dtype=int).reshape(
        np.shape(slots)
    )


ORDER = Key(
    int,
    default=2,
    check=lambda n: 1 <= n <= MAX_ORDER,
    rule=f"an integer in 1..{MAX_ORDER}",
)
"""The multipole order ``L``: its type, default and range, for scenes and constructors alike."""


def check_order(order: Any) -> int:
    """``order`` as an int if :data:`ORDER` allows it.

    Raises
    ------
    ValueError
        For a value that is not an integer in 1..MAX_ORDER (a bool or a float included).
    """
    if (
        isinstance(order, bool)
        or not isinstance(order, (int, np.integer))
        or not ORDER.check(order)
    ):
        raise ValueError(f"order must be {ORDER.rule}, got {order!r}")
    return int(order)


class Multipole(Mobility):
    """Multipole method of order ``L`` (Cichocki et al. 1994).

    Subclasses may add a correction to the friction through :meth:`_friction_correction`
    (the lubricated model, :class:`tiloop.model.hydro.lubrication.LubricatedMultipole`, does).

    Parameters
    ----------
    order : int
        Multipole order ``L``, ``1 <= L <= MAX_ORDER``; ``3 L (L + 2)`` unknowns per sphere.
    rotation : bool
        True (the default): torque-free beads, free to rotate. False: beads held from rotating,
        the translational mobility ``(zeta_tt)^-1`` (a model variant, not the paper's).

    Examples
    --------
    >>> mp = Multipole(order=2)
    >>> mp.settings()
    {'model': 'multipole', 'order': 2, 'lubrication': False}
    >>> float(self_block(2)[0, 0])  # a lone sphere under unit force moves at 1/3
    0.3333333333333333
    """

    name = "multipole"
    options = {
        "order": ORDER,
        "lubrication": Key(bool, default=True),
        "lubrication_range": Key(
            float,
            default=inf,
            check=lambda x: x > 1.0,
            rule="a centre distance > 1 d (inf, the default: no cutoff)",
        ),
        "rotation": Key(bool, default=True),
        "lubrication_pairs": Key(
            str,
            default="all",
            choices=("all", "non-bonded"),
            when=lambda s: s["lubrication"] is True,
            when_rule="lubrication = true",
        ),
    }
    """``order``: ``L``; ``lubrication``: build the lubricated model
    (:class:`~tiloop.model.hydro.lubrication.LubricatedMultipole`; the default, in a scene and in
    :func:`tiloop.model.hydro.mobility` alike); ``lubrication_range``: the lubricated model's
    abrupt cutoff [d], only with ``lubrication = true``; ``rotation``: the beads are free to
    rotate (torque-free, the default and the paper's model); ``false`` holds them from rotating,
    so that the mobility is the inverse of the translational block of the friction alone (a
    model variant for comparisons); ``lubrication_pairs``: which pairs the lubricated model
    corrects, ``"all"`` (the default) or ``"non-bonded"`` (all but a closed loop's bonded
    neighbours), only with ``lubrication = true``."""
    lubrication: ClassVar[bool] = False
    """Whether the friction carries the pairwise lubrication correction (set by subclasses)."""

    def __init__(self, order: int = 2, rotation: bool = True) -> None:
        super().__init__()
        self.order = check_order(order)
        if not isinstance(rotation, (bool, np.bool_)):
            raise ValueError(f"rotation must be True or False, got {rotation!r}")
        self.rotation = bool(rotation)
        self._buffer: np.ndarray | None = None  # the Galerkin matrix, factored in place

    def settings(self) -> dict[str, Any]:
        """Options that define this model, for the trajectory metadata (``rotation`` only
        when the beads are held from rotating)."""
        out = {"model": self.name, "order": self.order, "lubrication": self.lubrication}
        if not self.rotation:
            out["rotation"] = False
        return out

    def galerkin(self, positions: Any) -> np.ndarray:
        """Galerkin matrix ``M`` of the multipole equations (no correction).

        Parameters
        ----------
        positions : array_like, shape (N, 3), float64 [d]

        Returns
        -------
        ndarray, shape (N K, N K), float64 [1 / (pi eta d)]
            Index ``K i + alpha``; on each sphere alpha = 0..2 carry unit force, 3..5 unit
            torque, the others neither (see :func:`basis_densities`).
        """
        from tiloop.kernels import multipole as kernel  # Taichi: compiled on first use

        r = as_positions(positions)
        check_separated(r)
        return kernel.galerkin_matrix(r, tables(self.order))

    def friction(self, positions: Any) -> np.ndarray:
        """Friction of the spheres, translations of all beads first, then rotations.

        Parameters
        ----------
        positions : array_like, shape (N, 3), float64 [d]

        Returns
        -------
        ndarray, shape (6N, 6N), float64 [pi eta d, pi eta d^2, pi eta d^3]
            Maps ``(U_1 .. U_N, W_1 .. W_N)`` to ``(F_1 .. F_N, T_1 .. T_N)``; a lone sphere has
            3 (translation) and 1 (rotation).
        """
        r = as_positions(positions)
        return _friction(self._schur_factor(r), self._friction_correction(r))

    def mobility_6n(self, positions: Any) -> np.ndarray:
        """Full translation-rotation mobility, translations of all beads first, then rotations.

        Parameters
        ----------
        positions : array_like, shape (N, 3), float64 [d]

        Returns
        -------
        ndarray, shape (6N, 6N), float64 [1 / (pi eta d), 1 / (pi eta d^2), 1 / (pi eta d^3)]
            Maps ``(F, T)`` to ``(U, W)``; a lone sphere has 1/3 and 1. With ``rotation =
            False`` the beads do not rotate: the translational block is the inverse of the
            friction's translational block, and the rotational blocks are zero (``W = 0``).
        """
        r = as_positions(positions)
        if not self.rotation:
            n = len(r)
            out = np.zeros((6 * n, 6 * n))
            out[: 3 * n, : 3 * n] = self._held_mobility(r)
            return out
        return self._mobility_rows(r, None)

    def _matrix(self, r: np.ndarray) -> np.ndarray:
        if not self.rotation:
            return self._held_mobility(r)
        return self._mobility_rows(r, 3 * len(r))

    def _held_mobility(self, r: np.ndarray) -> np.ndarray:
        """Translational mobility of beads held from rotating: ``(zeta_tt)^-1``, the inverse of
        the translational block of the friction (:meth:`friction`, correction included)."""
        return _held(self.friction(r), len(r))

    def _friction_correction(self, r: np.ndarray) -> np.ndarray | None:
        """Correction added to the multipole friction, or None (this class: none).

        Parameters
        ----------
        r : ndarray, shape (N, 3), float64 [d]
            Validated positions, no two spheres touching.

        Returns
        -------
        ndarray, shape (6N, 6N), float64 [pi eta d, pi eta d^2, pi eta d^3], or None
            Symmetric positive semi-definite, in the index order of :meth:`friction`; a new
            array at every call, which the caller may overwrite.
        """
        return None

    def _mobility_rows(self, r: np.ndarray, rows: int | None) -> np.ndarray:
        """Leading ``rows`` x ``rows`` block of the 6N mobility (all of it for None).

        Without a correction the mobility is the Schur complement ``L_PP L_PP^T``. With one,
        the friction is ``zeta_M + dzeta`` with ``zeta_M = L_PP^-T L_PP^-1``, hence
        ``mu = L_PP (I + L_PP^T dzeta L_PP)^-1 L_PP^T = X^T X`` with ``X = T^-1 L_PP^T`` and
        ``T T^T = I + L_PP^T dzeta L_PP`` (:func:`_rows_factor`): no friction matrix is ever
        inverted explicitly, and only the ``rows`` columns of ``X`` are solved for.
        """
        x, _ = _rows_factor(self._schur_factor(r), self._friction_correction(r), rows)
        return x.T @ x

    def _schur_factor(self, r: np.ndarray) -> np.ndarray:
        """Lower-triangular ``L_PP`` with ``M_PP - M_PQ M_QQ^-1 M_QP = L_PP L_PP^T``: the
        trailing ``P`` block of the Galerkin matrix's factor (:meth:`_galerkin_factor`).

        Returns
        -------
        ndarray, shape (6N, 6N), float64, Fortran-ordered
            Only the lower triangle is ``L_PP``; the strict upper one holds leftovers.
        """
        p = 6 * len(r)
        return np.asfortranarray(self._galerkin_factor(r)[-p:, -p:])

    def _galerkin_factor(self, r: np.ndarray) -> np.ndarray:
        """The lower Cholesky factor ``L`` of the Galerkin matrix, ``M = L L^T``.

        The kernel writes ``M`` with the higher multipoles ``Q`` first and the force and torque
        rows ``P`` last, in the order (F_1 .. F_N, T_1 .. T_N) (:func:`_rigid_last`), into the
        upper triangle of a C-ordered buffer kept between calls. Read in Fortran order that is
        the lower triangle, which LAPACK factors in place.

        Returns
        -------
        ndarray, shape (N K, N K), float64, Fortran-ordered
            A view of the buffer (overwritten by the next evaluation): only the lower triangle
            is ``L``; the strict upper one holds leftovers.
        """
        from scipy.linalg import lapack

        from tiloop.kernels import multipole as kernel  # Taichi: compiled on first use

        check_separated(r)
        tab = tables(self.order)
        n = len(r)
        if self._buffer is None or len(self._buffer) != n * tab.size:
            self._buffer = np.empty((n * tab.size, n * tab.size))
        m = kernel.galerkin_matrix(
            r, tab, _rigid_last(n, tab.size), upper_only=True, out=self._buffer
        )
        factor, info = lapack.dpotrf(m.T, lower=1, overwrite_a=1, clean=0)
        _check_factor(info, "the Galerkin matrix")
        return factor

    def _linearization(self, r: np.ndarray, f: np.ndarray) -> Linearization:
        """The exact linearization (:mod:`tiloop.model.hydro.derivative`) from one fill and
        factor of the Galerkin matrix, counted as one evaluation: the mobility is computed
        from that factor as :meth:`matrix` computes it, and the factor is kept."""
        from tiloop.model.hydro import derivative  # scipy: only when a derivative is asked for

        n = len(r)
        tab = tables(self.order)
        factor = self._galerkin_factor(r)
        self._buffer = None  # the linearization keeps the factor: the next fill takes a new one
        schur = np.asfortranarray(factor[-6 * n :, -6 * n :])
        correction = self._friction_correction(r)
        inner = None
        if self.rotation:
            x, inner = _rows_factor(schur, correction, 3 * n)
            mu = x.T @ x
        else:
            mu = _held(_friction(schur, correction), n)
        self._remember(r, mu)
        return derivative.MultipoleLinearization(
            r,
            f,
            mu,
            tab,
            _rigid_last(n, tab.size),
            factor,
            schur,
            inner,
            self.rotation,
            lambda w: self._correction_slopes(r, w),
        )

    def _correction_slopes(self, r: np.ndarray, w: np.ndarray) -> PairSlopes | None:
        """The friction correction's pairs and ``d (Delta_p W_p) / d (r_j - r_i)`` at fixed
        velocities ``W`` (6N,) (:data:`tiloop.model.hydro.derivative.PairSlopes`), or None
        (this class: no correction)."""
        return None


def _friction(schur: np.ndarray, correction: np.ndarray | None) -> np.ndarray:
    """The friction ``L_PP^-T L_PP^-1 + correction`` (6N, 6N) from ``L_PP`` (lower triangle)."""
    import scipy.linalg as sla

    l_inv = sla.solve_triangular(schur, np.eye(len(schur)), lower=True, check_finite=False)
    zeta = l_inv.T @ l_inv  # = (M^-1)_PP, the inverse of the Schur complement
    if correction is not None:
        zeta += correction
    return zeta


def _held(zeta: np.ndarray, n: int) -> np.ndarray:
    """``(zeta_tt)^-1`` (3N, 3N), symmetrized, from the friction ``zeta`` (6N, 6N)."""
    import scipy.linalg as sla

    factor = sla.cho_factor(zeta[: 3 * n, : 3 * n], lower=True, check_finite=False)
    mu = sla.cho_solve(factor, np.eye(3 * n), check_finite=False)
    return 0.5 * (mu + mu.T)


def _rows_factor(
    schur: np.ndarray, dzeta: np.ndarray | None, rows: int | None
) -> tuple[np.ndarray, np.ndarray | None]:
    """``X`` with ``mu_6 = X^T X`` restricted to its leading ``rows`` columns (all for None),
    and the lower Cholesky factor ``T`` of ``I + L_PP^T dzeta L_PP`` (None without a
    correction), from ``L_PP`` (Fortran-ordered lower triangle): ``X = T^-1 L_PP^T``
    (:meth:`Multipole._mobility_rows`); ``dzeta`` is overwritten.

    Returns
    -------
    x : ndarray, shape (6N, rows), float64, Fortran-ordered
    t : ndarray, shape (6N, 6N), float64, Fortran-ordered (lower triangle), or None
    """
    from scipy.linalg import blas, lapack

    p = len(schur)
    x = np.zeros((p, p if rows is None else rows), order="F")  # as LAPACK takes it
    upper = _upper_triangle(*x.shape)
    np.copyto(x, schur.T[:, : x.shape[1]], where=upper)  # the needed columns of L_PP^T
    if dzeta is None:
        return x, None
    # dzeta is symmetric: its C-ordered buffer read as Fortran-ordered is dzeta too
    b = blas.dtrmm(1.0, schur, dzeta.T, side=1, lower=1, overwrite_b=1)
    b = blas.dtrmm(1.0, schur, b, lower=1, trans_a=1, overwrite_b=1)
    diagonal = np.einsum("ii->i", b)  # a view
    diagonal += 1.0
    c, info = lapack.dpotrf(b, lower=1, overwrite_a=1, clean=0)
    _check_factor(info, "I + L^T dzeta L")
    return blas.dtrsm(1.0, c, x, lower=1, overwrite_b=1), c


@functools.cache
def _upper_triangle(rows: int, columns: int) -> np.ndarray:
    """True on and above the diagonal, shape (rows, columns), bool (read-only)."""
    mask = ~np.tri(rows, columns, -1, dtype=bool)
    mask.flags.writeable = False
    return mask


def _check_factor(info: int, what: str) -> None:
    """Raise LinAlgError when LAPACK's Cholesky reports ``info != 0``."""
    if info > 0:
        raise np.linalg.LinAlgError(f"{what} is not positive definite (leading minor {info})")
    if info < 0:
        raise ValueError(f"Cholesky of {what}: illegal argument {-info}")


@functools.cache
def _rigid_last(n: int, size: int) -> np.ndarray:
    """Layout putting the higher multipoles first and (F_1..F_N, T_1..T_N) last.

    Returns
    -------
    ndarray, shape (K, 2), int32
        Basis density ``alpha`` of sphere ``i`` goes to row and column ``[alpha, 0] + i
        [alpha, 1]`` (see :func:`tiloop.kernels.multipole.galerkin_matrix`).
    """
    higher = size - 6
    layout = np.empty((size, 2), dtype=np.int32)
    layout[6:, 0] = np.arange(higher)
    layout[6:, 1] = higher
    layout[:3, 0] = n * higher + np.arange(3)
    layout[3:6, 0] = n * higher + 3 * n + np.arange(3)
    layout[:6, 1] = 3
    layout.flags.writeable = False
    return layout


def check_separated(r: np.ndarray) -> None:
    """Raise ValueError unless every two spheres are apart, ``|r_i - r_j| > d``.

    The multipole expansions and the lubrication correction both need a positive gap.

    Parameters
    ----------
    r : ndarray, shape (N, 3), float64 [d]
    """
    if len(r) < 2:
        return
    from scipy.spatial.distance import pdist

    dist = pdist(r)
    k = int(np.argmin(dist))
    if dist[k] <= 2 * RADIUS:
        i, j = (int(index[k]) for index in np.triu_indices(len(r), 1))
        raise ValueError(
            f"positions: spheres {i} and {j} touch or overlap (distance {dist[k]:.6g} <= 1); "
            "the multipole method and its lubrication correction need a positive gap"
        )
