"""Pairwise lubrication correction of the multipole friction (Cichocki et al. 1994, 1999).

For every pair of spheres the correction is the exact two-sphere friction (Jeffrey & Onishi
1984, :mod:`tiloop.model.hydro.resistance`) minus the two-sphere friction of the multipole method
truncated at the same order L, both at the pair's separation and orientation. Added to the N-sphere
multipole friction it makes two spheres exact at every L and carries the near-contact
singularities (1/gap, log gap) into the many-sphere problem, pair by pair.

How the two parts are evaluated
-------------------------------
- The exact part comes from the packaged twin-multipole series of
  :mod:`tiloop.model.hydro.resistance`.
- The two-sphere multipole part, ten scalar functions of r like the exact ones, is computed once
  per L from :class:`tiloop.model.hydro.multipole.Multipole` for two spheres on the z axis, at
  Chebyshev nodes of ``PIECES`` equal intervals of ``t = 1 / r`` in [0, 1], and stored as piecewise
  Chebyshev coefficients. It is analytic in t (no contact singularity), so the interpolant is
  smooth; its error against the direct evaluation is 1e-14 for L <= 3 and 8e-13 for L = 4 next to
  contact (measured; ``tests/test_lubrication.py`` asserts 5e-12). The table is computed on first
  use and cached on disk (see :func:`cache_dir`) under a key that hashes the multipole source files,
  so a change of the multipole code can never be corrected with a stale table; it is not packaged
  because it belongs to that other code, and rebuilding it takes seconds.
- Both are evaluated for all pairs inside one Taichi kernel (:mod:`tiloop.kernels.lubrication`).

Pairs
-----
By default (``lubrication_pairs = "all"``) every pair is corrected. ``"non-bonded"`` leaves out
the bonded neighbours of a closed loop, (i, i + 1) and (N - 1, 0) (:func:`loop_bonds`), whose
gaps (0.003 .. 0.018 d in the paper's FENE range) are where the correction is largest: a reading
of how a code might have applied it, offered as a model choice. The pairs left out get no
correction in the friction and none in any of its derivatives (:func:`correction_slopes`,
:func:`close_pair_derivative`); the kernel skips them (a pair mask), so the friction is the
multipole friction plus exactly the other pairs' corrections.

Range
-----
The correction decays like ``C_L r^-(2L+2)`` (measured: slopes -4.00, -6.00, -8.00, -10.00 for
L = 1..4 between r = 8 and 64, the X^A functions decaying slowest). It is continuous and
analytic in r for all r > 1; a pair is dropped only beyond :func:`cutoff`, the distance where
the largest of its ten scalar corrections falls below the float64 round-off ``2^-52`` of the
single-sphere friction, so dropping it changes nothing representable: no jump at any L.
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from tiloop.model.hydro import resistance
from tiloop.model.hydro.derivative import PairSlopes
from tiloop.model.hydro.models import as_positions
from tiloop.model.hydro.multipole import Multipole, check_order, check_separated

PIECES = 16
"""Number of equal intervals of t = 1/r in [0, 1] of the multipole table."""

DEGREE = 15
"""Chebyshev degree on each interval."""

ROUND_OFF = 2.0**-52
"""Relative float64 resolution; the correction is dropped where it is below this."""

_DECAY_PROBE = 8.0
"""Centre distance [d] where the decay amplitude C_L of the correction is measured."""

_FORMAT = "lubrication-multipole-table-v1"

PAIRS = Multipole.options["lubrication_pairs"].choices
"""Values of ``lubrication_pairs``, ``("all", "non-bonded")``: which pairs carry the correction
(module docstring)."""


class LubricatedMultipole(Multipole):
    """The multipole method of order ``L`` with the pairwise lubrication correction.

    The friction is the N-sphere multipole friction plus :func:`friction_correction`; the
    mobility is its inverse, computed without inverting a friction matrix explicitly
    (:class:`tiloop.model.hydro.multipole.Multipole` does the linear algebra).

    Parameters
    ----------
    order : int
        Multipole order ``L``, ``1 <= L <= MAX_ORDER``.
    lubrication_range : float [d]
        Centre distance beyond which the correction is dropped. The default, infinity, keeps it
        wherever it is representable (:func:`cutoff`), so the friction is continuous in the
        positions. A finite range switches it off abruptly there, as some multipole codes do
        (HYDROLIB: 2.0, 1.9, 1.5, 1.3 d for L = 1 .. 4): a model choice to compare with, not an
        approximation to prefer.
    rotation : bool
        Beads free to rotate (the default); False holds them from rotating
        (:class:`~tiloop.model.hydro.multipole.Multipole`).
    lubrication_pairs : {"all", "non-bonded"}
        Which pairs carry the correction: every pair (the default), or all but the bonded
        neighbours of a closed loop of the N beads given, (i, i + 1) and (N - 1, 0)
        (:func:`loop_bonds`); the friction and every derivative leave out the same pairs.

    Examples
    --------
    >>> model = LubricatedMultipole(order=2)
    >>> model.settings()
    {'model': 'multipole', 'order': 2, 'lubrication': True}
    >>> LubricatedMultipole(order=2, lubrication_range=1.9).settings()["lubrication_range"]
    1.9
    >>> LubricatedMultipole(order=2, lubrication_pairs="non-bonded").settings()["lubrication_pairs"]
    'non-bonded'
    """

    lubrication = True

    def __init__(
        self,
        order: int = 2,
        lubrication_range: float = math.inf,
        rotation: bool = True,
        lubrication_pairs: str = "all",
    ) -> None:
        super().__init__(order, rotation=rotation)
        if not isinstance(lubrication_pairs, str) or lubrication_pairs not in PAIRS:
            allowed = ", ".join(repr(p) for p in PAIRS)
            raise ValueError(
                f"lubrication_pairs must be one of {allowed}, got {lubrication_pairs!r}"
            )
        self.lubrication_pairs = lubrication_pairs
        if isinstance(lubrication_range, bool) or not isinstance(
            lubrication_range, (int, float, np.integer, np.floating)
        ):
            raise ValueError(f"lubrication_range must be a number > 1, got {lubrication_range!r}")
        if not lubrication_range > 1.0:
            raise ValueError(
                f"lubrication_range must be a centre distance > 1 d, got {lubrication_range}"
            )
        self.lubrication_range = float(lubrication_range)

    def settings(self) -> dict[str, Any]:
        """Options that define this model; ``lubrication_range`` only when it is finite,
        ``lubrication_pairs`` only when it is not ``"all"``."""
        out = super().settings()
        if math.isfinite(self.lubrication_range):
            out["lubrication_range"] = self.lubrication_range
        if self.lubrication_pairs != "all":
            out["lubrication_pairs"] = self.lubrication_pairs
        return out

    def _excluded(self, n: int) -> np.ndarray | None:
        """The pairs that carry no correction, shape (M, 2), int32, or None (every pair does)."""
        return loop_bonds(n) if self.lubrication_pairs == "non-bonded" else None

    def _friction_correction(self, r: np.ndarray) -> np.ndarray:
        # r is validated and checked by Multipole
        return _correction(r, self.order, self.lubrication_range, self._excluded(len(r)))

    def _correction_slopes(self, r: np.ndarray, w: np.ndarray) -> PairSlopes | None:
        """Every corrected pair within the correction's reach (:func:`correction_slopes`)."""
        excluded = self._excluded(len(r))
        return correction_slopes(r, w, self.order, self.lubrication_range, excluded)

    def _close_pair_derivative(
        self, r: np.ndarray, f: np.ndarray, pairs: np.ndarray | None
    ) -> np.ndarray | None:
        """The close pairs' lubrication term, :func:`close_pair_derivative`."""

        def full_mobility(x: np.ndarray) -> np.ndarray:
            mob = self.mobility_6n(x)
            self._remember(x, mob[: 3 * len(x), : 3 * len(x)])
            return mob

        # beyond the range the correction, and with it its derivative, is zero
        gap = min(CLOSE_GAP, self.lubrication_range - 1.0)
        excluded = self._excluded(len(r))
        if excluded is not None:  # the pairs without correction have no such term either
            if pairs is None:
                pairs = np.stack(np.triu_indices(len(r), k=1), axis=1)
            pairs = np.sort(np.asarray(pairs), axis=1)
            pairs = pairs[_pair_mask(len(r), excluded)[pairs[:, 0], pairs[:, 1]] != 0]
        return close_pair_derivative(r, f, self.order, full_mobility, gap=gap, among=pairs)


@cache
def loop_bonds(n: int) -> np.ndarray:
    """The bonded neighbours of a closed loop of ``n`` beads: (i, i + 1) and (0, n - 1).

    Parameters
    ----------
    n : int
        Number of beads.

    Returns
    -------
    ndarray, shape (M, 2), int32 (read-only)
        ``(i, j)`` with ``i < j``; ``M = n`` for ``n >= 3``.

    Examples
    --------
    >>> loop_bonds(4).tolist()
    [[0, 1], [1, 2], [2, 3], [0, 3]]
    """
    pairs = [(i, i + 1) for i in range(n - 1)]
    if n >= 3:
        pairs.append((0, n - 1))
    out = np.array(pairs, dtype=np.int32).reshape(-1, 2)
    out.flags.writeable = False
    return out


def _pair_mask(n: int, excluded: np.ndarray | None) -> np.ndarray | None:
    """Symmetric ``(n, n)`` int32 mask, 0 at the ``excluded`` pairs (M, 2) and 1 elsewhere;
    None for no exclusion (every pair corrected)."""
    if excluded is None:
        return None
    excluded = np.asarray(excluded)
    if excluded.ndim != 2 or excluded.shape[1] != 2:
        raise ValueError(f"excluded must have shape (M, 2), got {excluded.shape}")
    if len(excluded) and (excluded.min() < 0 or excluded.max() >= n):
        raise ValueError(f"excluded: bead indices must be in 0..{n - 1}")
    keep = np.ones((n, n), dtype=np.int32)
    keep[excluded[:, 0], excluded[:, 1]] = 0
    keep[excluded[:, 1], excluded[:, 0]] = 0
    return keep


def cache_dir() -> Path:
    """Directory of the on-disk tables: ``$TILOOP_CACHE_DIR``, else ``$XDG_CACHE_HOME/tiloop``,
    else ``~/.cache/tiloop``."""
    env = os.environ.get("TILOOP_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tiloop"


def multipole_pair_scalars(order: int, r: np.ndarray) -> np.ndarray:
    """The ten two-sphere functions of the multipole method at order L, computed directly.

    Parameters
    ----------
    order : int
        Multipole order L.
    r : ndarray, shape (M,), float64 [d]
        Centre distances, all > 1.

    Returns
    -------
    ndarray, shape (10, M), float64, dimensionless
        In the order of :data:`tiloop.model.hydro.resistance.NAMES`, normalised like the exact
        functions.
    """
    model = Multipole(order=order)
    out = np.empty((len(resistance.NAMES), len(r)))
    for k, dist in enumerate(np.asarray(r, dtype=np.float64)):
        zeta = model.friction(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, dist]]))
        out[:, k] = scalars_from_friction(zeta)
    return out


def scalars_from_friction(zeta: np.ndarray) -> np.ndarray:
    """Read the ten JO scalars off a (12, 12) two-sphere friction with d along +z.

    Parameters
    ----------
    zeta : ndarray, shape (12, 12), float64, paper units
        Index order [U1, U2, W1, W2].

    Returns
    -------
    ndarray, shape (10,), float64, dimensionless, in the order of
    :data:`tiloop.model.hydro.resistance.NAMES`
    """
    a_norm = 3.0  # 6 pi eta a with pi eta = 1, a = 1/2; B and C norms are 1
    return np.array(
        [
            zeta[2, 2] / a_norm,  # XA11
            zeta[2, 5] / a_norm,  # XA12
            zeta[0, 0] / a_norm,  # YA11
            zeta[0, 3] / a_norm,  # YA12
            zeta[6, 1],  # YB11: T1x from U1y, eps_xyz d_z = 1
            zeta[6, 4],  # YB12: T1x from U2y
            zeta[8, 8],  # XC11
            zeta[8, 11],  # XC12
            zeta[6, 6],  # YC11
            zeta[6, 9],  # YC12
        ]
    )


def _source_key(order: int) -> str:
    """Hash of everything the multipole table depends on."""
    import tiloop.kernels.multipole as kernel_module  # its source is hashed; starts Taichi
    import tiloop.model.hydro.multipole as multipole_module  # its source is hashed

    digest = hashlib.sha256()
    for module in (multipole_module, kernel_module):
        digest.update(Path(module.__file__).read_bytes())
    digest.update(f"{_FORMAT},{order},{PIECES},{DEGREE},{_DECAY_PROBE}".encode())
    return digest.hexdigest()[:16]


def _build_table(order: int) -> dict[str, np.ndarray]:
    """Chebyshev coefficients of the multipole functions and the cutoff, for one order."""
    nodes = np.cos(np.pi * (np.arange(DEGREE + 1) + 0.5) / (DEGREE + 1))  # in (-1, 1)
    vander = np.polynomial.chebyshev.chebvander(nodes, DEGREE)
    edges = np.linspace(0.0, 1.0, PIECES + 1)
    coeffs = np.empty((len(resistance.NAMES), PIECES, DEGREE + 1))
    for p in range(PIECES):
        t = edges[p] + (edges[p + 1] - edges[p]) * (nodes + 1.0) / 2.0
        values = multipole_pair_scalars(order, 1.0 / t)  # (10, DEGREE + 1)
        coeffs[:, p, :] = np.linalg.solve(vander, values.T).T
    probe = np.array([_DECAY_PROBE])
    exact = np.array([v for v in resistance.scalars(probe).values()])[:, 0]
    amplitude = np.max(np.abs(exact - multipole_pair_scalars(order, probe)[:, 0]))
    r_cut = _DECAY_PROBE * (amplitude / ROUND_OFF) ** (1.0 / (2 * order + 2))
    return {"coeffs": coeffs, "r_cut": np.array(max(r_cut, _DECAY_PROBE))}


@cache
def multipole_table(order: int) -> dict[str, np.ndarray]:
    """The two-sphere multipole table of order L, from the disk cache or built now.

    Returns
    -------
    dict
        ``coeffs``: ndarray, shape (10, PIECES, DEGREE + 1), float64, Chebyshev coefficients on
        the intervals ``[p / PIECES, (p + 1) / PIECES]`` of t = 1/r; ``r_cut``: float [d].
    """
    path = cache_dir() / f"lubrication_L{order}_{_source_key(order)}.npz"
    if path.is_file():
        with np.load(path) as data:
            return {"coeffs": data["coeffs"], "r_cut": float(data["r_cut"])}
    table = _build_table(order)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npz", delete=False) as tmp:
            np.savez(tmp, **table)
        os.replace(tmp.name, path)  # atomic: concurrent builders never see half a file
    except OSError:
        pass  # read-only cache: keep the table in memory only
    return {"coeffs": table["coeffs"], "r_cut": float(table["r_cut"])}


def cutoff(order: int) -> float:
    """Centre distance [d] beyond which the correction is below round-off and pairs are skipped."""
    return multipole_table(check_order(order))["r_cut"]


def _table_coordinates(r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``t = 1/r``, the table piece of each ``t`` and the Chebyshev variable ``x`` in [-1, 1]
    within it, each of the shape of ``r`` (M,)."""
    t = 1.0 / r
    piece = np.minimum((t * PIECES).astype(int), PIECES - 1)
    return t, piece, 2.0 * (t * PIECES - piece) - 1.0


def correction_scalars(r: Any, order: int) -> dict[str, np.ndarray]:
    """Exact minus order-L multipole two-sphere functions, evaluated with numpy (the reference
    of the kernel; zero beyond :func:`cutoff`).

    Parameters
    ----------
    r : array_like, shape (M,), float64 [d]
        Centre distances, all > 1.
    order : int
        Multipole order L.

    Returns
    -------
    dict of str -> ndarray, shape (M,), float64, dimensionless
    """
    return _correction_functions(r, order, derivative=False)


def correction_derivatives(r: Any, order: int) -> dict[str, np.ndarray]:
    """Derivatives by r of :func:`correction_scalars`: the exact functions' closed forms
    (:func:`tiloop.model.hydro.resistance.derivatives`) minus the derivative of the Chebyshev table.

    Parameters
    ----------
    r : array_like, shape (M,), float64 [d]
        Centre distances, all > 1.
    order : int
        Multipole order L.

    Returns
    -------
    dict of str -> ndarray, shape (M,), float64 [1/d]
        Zero beyond :func:`cutoff`.
    """
    return _correction_functions(r, order, derivative=True)


def _correction_functions(r: Any, order: int, derivative: bool) -> dict[str, np.ndarray]:
    """Exact minus order-L multipole two-sphere functions, or with ``derivative`` their
    derivatives by r; zero beyond :func:`cutoff`."""
    table = multipole_table(check_order(order))
    r = np.atleast_1d(np.asarray(r, dtype=np.float64))
    t, piece, x = _table_coordinates(r)
    if derivative:
        exact = resistance.derivatives(r)
        coeffs = _chebyshev_derivative(order)
    else:
        exact = resistance.scalars(r)
        coeffs = table["coeffs"]
    out = {}
    for i, name in enumerate(resistance.NAMES):
        mp = _clenshaw_rows(x, coeffs[i, piece])  # (M,) from (M, DEGREE + 1)
        if derivative:
            mp = mp * (2.0 * PIECES) * -(t * t)  # dx/dt = 2 PIECES, dt/dr = -t^2
        out[name] = np.where(r < table["r_cut"], exact[name] - mp, 0.0)
    return out


def friction_correction(
    positions: Any, order: int, reach: float = math.inf, excluded: Any = None
) -> np.ndarray:
    """Lubrication correction to the N-sphere multipole friction of order L.

    Parameters
    ----------
    positions : array_like, shape (N, 3), float64 [d]
        Sphere centres, pairwise distances > 1.
    order : int
        Multipole order L, as in :class:`tiloop.model.hydro.multipole.Multipole`.
    reach : float [d]
        Pairs farther apart than this get no correction (default: those beyond :func:`cutoff`).
    excluded : array_like, shape (M, 2), int, optional
        Pairs ``(i, j)`` that get no correction (``"non-bonded"``: :func:`loop_bonds`); default
        none.

    Returns
    -------
    ndarray, shape (6N, 6N), float64 [pi eta d, pi eta d^2, pi eta d^3]
        Symmetric; index order (U_1 .. U_N, W_1 .. W_N) -> (F_1 .. F_N, T_1 .. T_N) like
        ``Multipole.friction``. Sum over pairs of (exact - multipole) two-sphere friction,
        placed into the self blocks of both spheres and their pair blocks.

    Examples
    --------
    >>> dz = friction_correction([[0.0, 0.0, 0.0], [0.0, 0.0, 1.01]], order=2)
    >>> dz.shape, bool(dz[2, 2] > 30)  # the 1/gap squeeze mode along the line of centres
    ((12, 12), True)
    """
    r = as_positions(positions)
    order = check_order(order)
    check_separated(r)
    return _correction(r, order, reach, excluded)


def _correction(
    r: np.ndarray, order: int, reach: float = math.inf, excluded: Any = None
) -> np.ndarray:
    """:func:`friction_correction` for validated, separated positions ``r`` (N, 3) [d]."""
    from tiloop.kernels import lubrication as kernel  # Taichi: compiled on first use

    n = len(r)
    out = np.empty((6 * n, 6 * n))  # the kernel writes every entry
    table = multipole_table(order)
    series = resistance.table()
    r_cut = min(table["r_cut"], reach)
    keep = _pair_mask(n, excluded)
    kernel.fill(r, series["h"], series["d"], table["coeffs"], r_cut, out, keep)
    return out


CLOSE_GAP = 0.5
"""Surface gap [d] below which a pair enters :func:`close_pair_derivative`.

At this gap (L = 2) the largest derivative of the correction, 0.12, is 14 % of that of the
exact two-sphere functions (0.86), most of which is the multipole part the term leaves out; at
0.1 d it is 78 %, at 1 d 3 %. Bonded neighbours (gap below 0.02 d in the FENE range) are always
in. In the folding loop of ``tests/test_contact.py`` taking every pair instead changes the
error against a finite-difference Jacobian by less than 1e-4 of its largest entry."""

_A_NORM = 3.0
"""6 pi eta a with pi eta = 1, a = 1/2; the B and C functions have norm 1."""

# Where each scalar's tensor goes in the (12, 12) pair block [U_i, U_j, W_i, W_j]: function
# index in resistance.NAMES -> (structure, [(row block, column block, sign)]); the structures
# are dd, P = I - dd and E = eps.d (E_ab = eps_abm d_m); B blocks also go transposed.
_U1, _U2, _W1, _W2 = 0, 1, 2, 3
_PLACES = {
    "XA11": ("dd", [(_U1, _U1, _A_NORM), (_U2, _U2, _A_NORM)]),
    "XA12": ("dd", [(_U1, _U2, _A_NORM), (_U2, _U1, _A_NORM)]),
    "YA11": ("P", [(_U1, _U1, _A_NORM), (_U2, _U2, _A_NORM)]),
    "YA12": ("P", [(_U1, _U2, _A_NORM), (_U2, _U1, _A_NORM)]),
    "YB11": ("E", [(_W1, _U1, 1.0), (_W2, _U2, -1.0)]),  # B_22 = -B_11
    "YB12": ("E", [(_W1, _U2, 1.0), (_W2, _U1, -1.0)]),  # B_21 = -B_12
    "XC11": ("dd", [(_W1, _W1, 1.0), (_W2, _W2, 1.0)]),
    "XC12": ("dd", [(_W1, _W2, 1.0), (_W2, _W1, 1.0)]),
    "YC11": ("P", [(_W1, _W1, 1.0), (_W2, _W2, 1.0)]),
    "YC12": ("P", [(_W1, _W2, 1.0), (_W2, _W1, 1.0)]),
}
_LEVI = np.zeros((3, 3, 3))
_LEVI[0, 1, 2] = _LEVI[1, 2, 0] = _LEVI[2, 0, 1] = 1.0
_LEVI[0, 2, 1] = _LEVI[2, 1, 0] = _LEVI[1, 0, 2] = -1.0


def _unit_tensors(r_vec: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The tensors dd, P = I - dd and E = eps.d of each pair and their derivatives.

    Parameters
    ----------
    r_vec : ndarray, shape (M, 3), float64 [d]
        ``r_j - r_i`` of each pair.

    Returns
    -------
    dict of str -> (ndarray, shape (M, 3, 3), ndarray, shape (M, 3, 3, 3))
        Each tensor ``T[p, a, b]`` and ``d T[p, a, b] / d r_vec[p, c]`` at ``[p, c, a, b]``
        (with ``d d_a / d r_c = P_ac / r``) [1/d].
    """
    dist = np.linalg.norm(r_vec, axis=1)
    d = r_vec / dist[:, None]
    dd = d[:, :, None] * d[:, None, :]
    perp = np.eye(3) - dd
    d_dd = (np.einsum("pac,pb->pcab", perp, d) + np.einsum("pa,pbc->pcab", d, perp)) / dist[
        :, None, None, None
    ]
    eps_d = np.einsum("abm,pm->pab", _LEVI, d)
    d_eps_d = np.einsum("abm,pmc->pcab", _LEVI, perp) / dist[:, None, None, None]
    return {"dd": (dd, d_dd), "P": (perp, -d_dd), "E": (eps_d, d_eps_d)}


def pair_correction(r_vec: Any, order: int) -> tuple[np.ndarray, np.ndarray]:
    """The lubrication correction of isolated pairs and its derivative by the pair vector.

    Parameters
    ----------
    r_vec : array_like, shape (M, 3), float64 [d]
        ``r_j - r_i`` of each pair, ``|r_vec| > 1``.
    order : int
        Multipole order L.

    Returns
    -------
    block : ndarray, shape (M, 12, 12), float64, paper units
        Index order [U_i, U_j, W_i, W_j] -> [F_i, F_j, T_i, T_j]: the pair's share of
        :func:`friction_correction`.
    derivative : ndarray, shape (M, 3, 12, 12), float64, paper units per d
        ``d block / d r_vec_c`` at ``[:, c]``; the derivative by ``r_j`` is this, by ``r_i``
        minus this.

    Examples
    --------
    >>> block, deriv = pair_correction([[0.0, 0.0, 1.01]], order=2)
    >>> bool(deriv[0, 2, 2, 2] < -1000)  # the squeeze friction falls steeply with the gap
    True
    """
    vec = np.atleast_2d(np.asarray(r_vec, dtype=np.float64))
    if vec.ndim != 2 or vec.shape[1] != 3:
        raise ValueError(f"r_vec must have shape (M, 3), got {vec.shape}")
    dist = np.linalg.norm(vec, axis=1)
    values = correction_scalars(dist, order)
    slopes = correction_derivatives(dist, order)
    unit = vec / dist[:, None]
    tensors = _unit_tensors(vec)
    m = len(vec)
    block = np.zeros((m, 4, 3, 4, 3))
    derivative = np.zeros((m, 3, 4, 3, 4, 3))
    for name in resistance.NAMES:
        kind, places = _PLACES[name]
        tensor, d_tensor = tensors[kind]
        f, df = values[name][:, None, None], slopes[name][:, None, None, None]
        sub = f * tensor  # (M, 3, 3)
        d_sub = df * unit[:, :, None, None] * tensor[:, None] + f[:, None] * d_tensor
        for row, col, sign in places:
            block[:, row, :, col, :] += sign * sub
            derivative[:, :, row, :, col, :] += sign * d_sub
            if kind == "E":  # the forces from rotation are the transposed torque blocks
                block[:, col, :, row, :] += sign * np.swapaxes(sub, -1, -2)
                derivative[:, :, col, :, row, :] += sign * np.swapaxes(d_sub, -1, -2)
    return block.reshape(m, 12, 12), derivative.reshape(m, 3, 12, 12)


def close_pairs(
    positions: Any, gap: float = CLOSE_GAP, among: np.ndarray | None = None
) -> np.ndarray:
    """Pairs of spheres whose surface gap is below ``gap``.

    Parameters
    ----------
    positions : array_like, shape (N, 3), float64 [d]
    gap : float [d]
    among : ndarray, shape (P, 2), int, optional
        Candidate pairs ``(i, j)``, ``i < j``; default every pair, bonded neighbours included.

    Returns
    -------
    ndarray, shape (M, 2), int32
        ``(i, j)`` with ``i < j``.
    """
    r = as_positions(positions)
    if among is None:
        i, j = np.triu_indices(len(r), k=1)
    else:
        i, j = np.sort(np.asarray(among), axis=1).T
    dist = np.linalg.norm(r[j] - r[i], axis=1)
    keep = dist - 1.0 < gap
    return np.stack([i[keep], j[keep]], axis=1).astype(np.int32)


def close_pair_derivative(
    positions: Any,
    forces: Any,
    order: int,
    mobility_6n: Callable[[np.ndarray], np.ndarray],
    gap: float = CLOSE_GAP,
    among: np.ndarray | None = None,
) -> np.ndarray | None:
    """The close pairs' part of ``(d mu / d r) . F``: how the torque-free velocities change
    with the positions through the lubrication correction, at fixed forces.

    With the full mobility ``M = (zeta_L + dzeta)^-1`` and the velocities ``W = (U, Omega) =
    M (F, 0)``, ``dU / dr_k = -M_t (d zeta / d r_k) W``. Only the pairs closer than ``gap``
    enter, through ``d dzeta / d r_k`` (:func:`pair_correction`); the multipole friction's own
    derivative, smooth on the scale of the bead size, is left out.

    Parameters
    ----------
    positions : array_like, shape (N, 3), float64 [d]
    forces : array_like, shape (N, 3), float64 [G/N]
    order : int
        Multipole order L.
    mobility_6n : callable
        ``positions (N, 3) -> (6N, 6N)`` full mobility of :meth:`Multipole.mobility_6n`;
        called only when a pair is close.
    gap : float [d]
        Surface gap below which a pair counts (:data:`CLOSE_GAP`).
    among : ndarray, shape (P, 2), int, optional
        The pairs that may count (default every pair).

    Returns
    -------
    ndarray, shape (3N, 3N), float64 [1 / tau_b], or None
        ``C[3 i + a, 3 k + b] = sum_j (d mu_ij / d r_kb) . F_j`` (flat index ``3 i + a``);
        None when no pair is close (the term is then negligible).
    """
    r = as_positions(positions)
    f = np.asarray(forces, dtype=np.float64).reshape(-1)
    pairs = close_pairs(r, gap, among)
    if len(pairs) == 0:
        return None
    n = len(r)
    mob = mobility_6n(r)
    w = mob[:, : 3 * n] @ f  # (U, Omega) [d / tau_b, 1 / tau_b]
    _, derivative = pair_correction(r[pairs[:, 1]] - r[pairs[:, 0]], order)
    beads = pairs[:, [0, 1, 0, 1]] + np.array([0, 0, n, n])  # U_i, U_j, W_i, W_j
    idx = (3 * beads[:, :, None] + np.arange(3)).reshape(len(pairs), 12)
    change = np.einsum("pcij,pj->pic", derivative, w[idx])  # d (F, T) / d r_vec_c at fixed W
    columns = -np.einsum("tpi,pic->tpc", mob[: 3 * n][:, idx], change)  # (3N, M, 3): dU / d r_vec
    out = np.zeros((3 * n, n, 3))
    np.add.at(out, (slice(None), pairs[:, 1]), columns)
    np.add.at(out, (slice(None), pairs[:, 0]), -columns)
    return out.reshape(3 * n, 3 * n)


def correction_slopes(
    positions: Any,
    velocities: Any,
    order: int,
    reach: float = math.inf,
    excluded: Any = None,
) -> PairSlopes | None:
    """How each pair's friction correction changes its forces and torques with the pair
    vector at fixed velocities: ``d (Delta_p W_p) / d (r_j - r_i)`` for every pair within
    ``min(cutoff(order), reach)`` but the ``excluded`` ones (analytic, as
    :func:`pair_correction`, without forming the blocks' derivatives; the scalars and their
    derivatives from a Taichi kernel, :func:`tiloop.kernels.lubrication.slopes`).

    A block is ``sum X(s) T(u) w`` over the ten scalars of :func:`correction_scalars`, with
    ``T`` one of ``u u``, ``I - u u`` and ``eps . u`` (``s = |r_j - r_i|``, ``u`` its
    direction), so its change is ``X' (T w) u^T + X (dT w)`` with ``d(u u w) = ((u . w) P + u
    (P w)^T) / s``, ``d(eps . u w) = [w]_x P / s``, ``P = I - u u``.

    Parameters
    ----------
    positions : array_like, shape (N, 3), float64 [d]
    velocities : array_like, shape (6N,), float64
        ``W = (U_1 .. U_N, Omega_1 .. Omega_N)`` [d / tau_b, 1 / tau_b].
    order : int
        Multipole order L.
    reach : float [d]
        The model's ``lubrication_range``.
    excluded : array_like, shape (M, 2), int, optional
        Pairs without correction, as in :func:`friction_correction`.

    Returns
    -------
    (ndarray, ndarray, ndarray) or None
        The pairs ``(i, j)``, ``i < j``, shape (M, 2), int; their rows ``(U_i, U_j, Omega_i,
        Omega_j)`` in ``W``, shape (M, 12), int; and ``d (F, T)_p / d (r_j - r_i)_c`` at
        ``[p, :, c]``, shape (M, 12, 3), float64; None when no pair is within reach.
    """
    r = as_positions(positions)
    w = np.asarray(velocities, dtype=np.float64).reshape(-1)
    n = len(r)
    i, j = np.triu_indices(n, k=1)
    vec = r[j] - r[i]
    dist = np.linalg.norm(vec, axis=1)
    keep = dist < min(cutoff(order), reach)
    mask = _pair_mask(n, excluded)
    if mask is not None:
        keep &= mask[i, j] != 0
    if not keep.any():
        return None
    from tiloop.kernels import lubrication as kernel  # Taichi: compiled on first use

    i, j, vec, dist = i[keep], j[keep], vec[keep], dist[keep]
    pairs = np.stack([i, j], axis=1)
    series = resistance.table()
    both = kernel.slopes(
        r,
        pairs,
        series["h"],
        series["d"],
        multipole_table(order)["coeffs"],
        _chebyshev_derivative(order),
    )
    beads = np.stack([i, j, i + n, j + n], axis=1)  # U_i, U_j, W_i, W_j
    rows = (3 * beads[:, :, None] + np.arange(3)).reshape(len(i), 12)
    u = vec / dist[:, None]
    perp = np.eye(3) - u[:, :, None] * u[:, None, :]
    blocks = w[rows].reshape(-1, 4, 3)  # the four velocity blocks of each pair
    along = np.einsum("pc,pkc->pk", u, blocks)
    across = blocks - along[:, :, None] * u[:, None, :]  # P w
    scale = 1.0 / dist[:, None, None, None]
    d_dd = along[:, :, None, None] * perp[:, None] + u[:, None, :, None] * across[:, :, None, :]
    d_eps = np.cross(blocks[:, :, None, :], perp[:, None, :, :]).swapaxes(2, 3)  # [w]_x P
    moved = {"dd": along[:, :, None] * u[:, None, :], "P": across}
    moved["E"] = np.cross(blocks, u[:, None, :])
    actions = {  # (T w) u^T and d(T w) / d r_vec, both (M, 4, 3, 3)
        kind: (value[:, :, :, None] * u[:, None, None, :], slope)
        for kind, value, slope in (
            ("dd", moved["dd"], scale * d_dd),
            ("P", moved["P"], -scale * d_dd),
            ("E", moved["E"], scale * d_eps),
        )
    }
    change = np.zeros((len(i), 4, 3, 3))
    for k, name in enumerate(resistance.NAMES):
        kind, places = _PLACES[name]
        outer, d_moved = actions[kind]
        x, dx = both[:, k, None, None, None], both[:, 10 + k, None, None, None]
        term = dx * outer + x * d_moved  # (M, 4, 3, 3): d (X T w_block) / d r_vec per block
        for row, col, sign in places:
            change[:, row] += sign * term[:, col]
            if kind == "E":  # the forces from rotation: E^T w = -(E w)
                change[:, col] -= sign * term[:, row]
    return PairSlopes(pairs, rows, change.reshape(len(i), 12, 3))


@cache
def _chebyshev_derivative(order: int) -> np.ndarray:
    """Coefficients of d/dx of the multipole table, shape (10, PIECES, DEGREE), float64."""
    coeffs = multipole_table(order)["coeffs"]
    return np.polynomial.chebyshev.chebder(coeffs, axis=2)


def _clenshaw_rows(x: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
    """``sum_k coeffs[i, k] T_k(x[i])`` for every i: shapes (M,) and (M, D + 1) -> (M,)."""
    b1 = np.zeros_like(x)
    b2 = np.zeros_like(x)
    for k in range(coeffs.shape[1] - 1, 0, -1):
        b1, b2 = 2.0 * x * b1 - b2 + coeffs[:, k], b1
    return x * b1 - b2 + coeffs[:, 0]
