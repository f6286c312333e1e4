"""The exact linearization of the multipole mobility: ``C = (d mu / d r) . F`` and ``C dr``.

Three steps, each exact to rounding (no difference step anywhere):

1. **The pair blocks' gradients.** A pair block of the Galerkin matrix is a fixed sparse
   combination of the functions ``g_f(d)`` of the pair vector ``d = r_i - r_j``
   (:class:`tiloop.model.hydro.multipole.Tables`): irregular solid harmonics ``H_n^nu`` and
   ``|d|^2 H_n^nu``. The gradient of ``H_n^nu`` is a combination of the harmonics of degree
   ``n + 1`` (the ladder relations of :func:`table_functions`), so the gradients of all ``g_f``
   come from one evaluation of the harmonics one degree higher, in a Taichi kernel
   (:func:`tiloop.kernels.multipole.table_gradients`). Contracted with a multipole
   solution ``z`` the table gives ``[dM / d r_k] z`` without forming a block's gradient:
   ``(dM[dr] z)_i = sum_j,f (grad g_f(d_ij) . (dr_i - dr_j)) W_jf`` with ``W_jf = sum_b
   A[:, b, f] z_jb`` (:func:`block_gradients` forms the blocks' gradients themselves).
2. **The Schur complement's derivative.** The 6N mobility is ``S = M_PP - M_PQ M_QQ^-1 M_QP``
   (force and torque rows ``P``, higher multipoles ``Q``). For a 6N vector ``s`` let ``z = (s,
   -M_QQ^-1 M_QP s)``, the multipole solution it induces; then ``dS s = [dM z]_P - M_PQ M_QQ^-1
   [dM z]_Q = L_PP w_P`` with ``w = L^-1 dM z``, one triangular solve with the Cholesky factor
   ``L`` of ``M`` that the evaluation computed (``z = L^-T (0, L_PP^T s)`` likewise).
3. **The friction and its inverse.** The friction is ``zeta = S^-1 + Delta`` (``Delta`` the
   pairwise lubrication correction, zero without it) and the velocities ``W = mu_6 (F, 0)``, so
   ``dU = -A (d zeta) W`` with ``d zeta = -S^-1 dS S^-1 + d Delta`` and ``A`` the translational
   rows of ``mu_6``; with ``s = S^-1 W`` that is ``dU = [mu_6 (L_PP^-T w_P - d Delta W)]_t``.
   ``mu_6 = L_PP (T T^T)^-1 L_PP^T`` with ``T T^T = I + L_PP^T Delta L_PP``
   (:meth:`tiloop.model.hydro.multipole.Multipole._mobility_rows`), so without a correction
   ``dU = [L_PP w_P]_t``. Held beads (``rotation = false``) take ``A = (zeta_tt)^-1`` and ``W =
   (U, 0)``. ``d Delta W`` is the pairs' analytic derivative
   (:func:`tiloop.model.hydro.lubrication.correction_slopes`) for every pair within the
   correction's range.

:class:`MultipoleLinearization` keeps what one evaluation computed (the factors ``L``, ``L_PP``,
``T``) and what depends only on the configuration and the forces (``z``, ``W_jf``, the
gradients), so that ``C dr`` along one direction costs two matrix products of the size of the
pair table, one triangular solve with ``L`` and a few with the 6N blocks, and ``C`` the same
with 3N right-hand sides.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache, cached_property
from typing import NamedTuple

import numpy as np
from scipy import sparse
from scipy.linalg import blas

from tiloop.model.hydro.models import Linearization


def _slot(n: int, nu: int) -> int:
    """Flat index of ``H_n^nu`` among the harmonics of degree 0 .. n (``nu >= 0``)."""
    return n * (n + 1) // 2 + nu


def _harmonics(d: np.ndarray, nmax: int) -> np.ndarray:
    """``H_n^nu(d) = |d|^n P_n^nu(cos theta) e^(i nu phi) / |d|^(2 n + 1)`` for ``0 <= nu <=
    n <= nmax`` (Condon–Shortley phase), by the recurrences of the Galerkin kernel.

    Parameters
    ----------
    d : ndarray, shape (P, 3), float64 [d]

    Returns
    -------
    ndarray, shape (S, P), complex128
        At slot ``n (n + 1) / 2 + nu``.
    """
    x, y, z = d.T
    rr = np.einsum("pc,pc->p", d, d)
    out = np.empty((_slot(nmax, nmax) + 1, len(d)), dtype=complex)
    top = np.ones(len(d), dtype=complex)  # |d|^nu P_nu^nu e^(i nu phi)
    xy = x + 1j * y
    for nu in range(nmax + 1):
        if nu > 0:
            top = -(2.0 * nu - 1.0) * xy * top
        out[_slot(nu, nu)] = top
        if nu + 1 <= nmax:
            out[_slot(nu + 1, nu)] = (2.0 * nu + 1.0) * z * top
        for deg in range(nu + 2, nmax + 1):
            out[_slot(deg, nu)] = (
                (2.0 * deg - 1.0) * z * out[_slot(deg - 1, nu)]
                - (deg + nu - 1.0) * rr * out[_slot(deg - 2, nu)]
            ) / (deg - nu)
    for deg in range(nmax + 1):
        out[_slot(deg, 0) : _slot(deg, deg) + 1] *= rr ** -(deg + 0.5)
    return out


@cache
def _ladder(tables) -> tuple[np.ndarray, ...]:
    """Where the gradients of the table's harmonics come from: for each function ``f`` with
    ``H_n^nu``, the slots of ``H_(n+1)^(nu+1)``, ``H_(n+1)^nu``, ``H_(n+1)^|nu-1|`` and the
    factors ``-(n - nu + 1)`` and ``-(n - nu + 1) (n - nu + 2)`` (or, for ``nu = 0``, the
    flag to conjugate ``H_(n+1)^1`` instead)."""
    slot = tables.func_slot.astype(int)
    n = ((np.sqrt(8 * slot + 1) - 1) // 2).astype(int)
    nu = slot - n * (n + 1) // 2
    up = (n + 1) * (n + 2) // 2 + nu + 1
    same = up - 1
    down = (n + 1) * (n + 2) // 2 + np.abs(nu - 1)
    z_factor = -(n - nu + 1.0)
    down_factor = np.where(nu > 0, -(n - nu + 1.0) * (n - nu + 2.0), 1.0)
    return slot, up, same, down, z_factor, down_factor, nu == 0, n % 2 == 1


@cache
def _packed_ladder(tables) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_ladder` with the table's slots, parts and powers as the Taichi kernel takes it
    (:func:`tiloop.kernels.multipole.table_gradients`): int32 (7 F,) and float64 (2 F,)."""
    slot, up, same, down, z_factor, down_factor, conjugate, _ = _ladder(tables)
    ints = np.concatenate(
        [slot, tables.func_part, tables.func_power, up, same, down, conjugate]
    ).astype(np.int32)
    floats = np.concatenate([z_factor, down_factor])
    ints.flags.writeable = False
    floats.flags.writeable = False
    return ints, floats


def table_functions(d: np.ndarray, tables) -> tuple[np.ndarray, np.ndarray]:
    """The table functions ``g_f`` of every pair vector and their gradients.

    The gradients come from the ladder relations of the irregular harmonics:
    ``(d_x + i d_y) H_n^nu = H_(n+1)^(nu+1)``, ``d_z H_n^nu = -(n - nu + 1) H_(n+1)^nu`` and
    ``(d_x - i d_y) H_n^nu = -(n - nu + 1) (n - nu + 2) H_(n+1)^(nu-1)`` (for ``nu = 0``, the
    conjugate of the first).

    Parameters
    ----------
    d : ndarray, shape (P, 3), float64 [d]
        Pair vectors ``r_i - r_j``, ``|d| > 0``.
    tables : Tables
        The order's coefficient tables (:func:`tiloop.model.hydro.multipole.tables`).

    Returns
    -------
    g : ndarray, shape (P, F), float64
    grad : ndarray, shape (P, 3, F), float64 [1 / d]
        ``d g_f / d d_c`` at ``[:, c, f]``.
    """
    d = np.asarray(d, dtype=np.float64)
    slot, up, same, down, z_factor, down_factor, conjugate, _ = _ladder(tables)
    harm = _harmonics(d, tables.nmax + 1).view(np.float64)  # (S, 2 P): Re, Im interleaved
    real = tables.func_part == 0
    # d_x and d_y from (d_x + i d_y) H_n^nu and (d_x - i d_y) H_n^nu, by real and imaginary part
    raised = harm[up].reshape(len(slot), -1, 2)
    lowered = (harm[down] * down_factor[:, None]).reshape(len(slot), -1, 2)
    lowered[conjugate, :, 1] *= -1.0
    value = np.where(real[:, None], harm[slot, 0::2], harm[slot, 1::2])  # (F, P)
    dz = z_factor[:, None] * np.where(real[:, None], harm[same, 0::2], harm[same, 1::2])
    plus, minus = raised + lowered, raised - lowered
    dx = 0.5 * np.where(real[:, None], plus[:, :, 0], plus[:, :, 1])
    dy = 0.5 * np.where(real[:, None], minus[:, :, 1], -minus[:, :, 0])
    grad = np.stack([dx, dy, dz])  # (3, F, P)
    power = tables.func_power == 1
    if power.any():
        rr = np.einsum("pc,pc->p", d, d)
        scale = np.where(power[:, None], rr[None, :], 1.0)  # (F, P)
        grad *= scale
        grad += 2.0 * d.T[:, None, :] * np.where(power[:, None], value, 0.0)
        value *= scale
    return value.T, grad.transpose(2, 0, 1)


@cache
def _entry_map(tables) -> sparse.csr_matrix:
    """The table as one sparse map from the functions to the entries of a block, shape
    (K K, F): row ``K a + b`` gives ``B[a, b]`` (even plus odd part for ``a <= b``, even minus
    odd for the transposed entry)."""
    size = tables.size
    rows, cols, values = [], [], []
    for e, (a, b) in enumerate(zip(tables.entry_a, tables.entry_b, strict=True)):
        lo, mid, hi = tables.ptr[2 * e], tables.ptr[2 * e + 1], tables.ptr[2 * e + 2]
        funcs, coef = tables.term_func[lo:hi], tables.coef[lo:hi]
        sign = np.where(np.arange(lo, hi) < mid, 1.0, -1.0)  # even, then odd terms
        rows += [np.full(hi - lo, size * a + b)]
        cols += [funcs]
        values += [coef]
        if a != b:
            rows += [np.full(hi - lo, size * b + a)]
            cols += [funcs]
            values += [sign * coef]
    return sparse.csr_matrix(
        (np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))),
        shape=(size * size, len(tables.func_slot)),
    )


@cache
def _contraction_map(tables) -> sparse.csr_matrix:
    """The table arranged to contract a block with a source vector, shape (F K, K): row
    ``K f + a``, column ``b`` holds the coefficient of ``g_f`` in ``B[a, b]``."""
    entries = _entry_map(tables).tocoo()
    size = tables.size
    a, b = np.divmod(entries.row, size)
    return sparse.csr_matrix(
        (entries.data, (size * entries.col + a, b)),
        shape=(size * len(tables.func_slot), size),
    )


def block_gradients(d: np.ndarray, tables) -> np.ndarray:
    """``d B / d d_c`` of the pair blocks (test sphere i, source j, ``d = r_i - r_j``).

    Parameters
    ----------
    d : ndarray, shape (P, 3), float64 [d]
    tables : Tables

    Returns
    -------
    ndarray, shape (P, 3, K, K), float64 [1 / (pi eta d^2)]
    """
    _, dg = table_functions(d, tables)
    size = tables.size
    entries = _entry_map(tables) @ dg.reshape(-1, dg.shape[-1]).T  # (K K, P 3)
    return entries.T.reshape(len(d), 3, size, size)


class PairSlopes(NamedTuple):
    """The friction correction's pairs, as
    :func:`tiloop.model.hydro.lubrication.correction_slopes` gives them.

    Attributes
    ----------
    pairs : ndarray, shape (M, 2), int
        Bead pairs ``(i, j)``, ``i < j``.
    rows : ndarray, shape (M, 12), int
        Their 12 rows of a 6N vector.
    slopes : ndarray, shape (M, 12, 3), float64
        ``d (Delta_p W_p) / d (r_j - r_i)_c``.
    """

    pairs: np.ndarray
    rows: np.ndarray
    slopes: np.ndarray


class MultipoleLinearization(Linearization):
    """The linearization of the multipole mobility about one configuration (module docstring).

    Built by :meth:`tiloop.model.hydro.models.Mobility.linearization` of the multipole model
    from what its one evaluation computed.

    Parameters
    ----------
    positions : ndarray, shape (N, 3), float64 [d]
    forces : ndarray, shape (N, 3), float64 [G/N]
    matrix : ndarray, shape (3N, 3N), float64 [1 / (pi eta d)]
        ``mu``, the evaluation's translational mobility.
    tables : Tables
        The order's coefficient tables.
    layout : ndarray, shape (K, 2), int32
        Where basis density ``alpha`` of sphere ``i`` sits in the factor: ``layout[alpha, 0] +
        i layout[alpha, 1]`` (higher multipoles first, then ``(F_1 .. F_N, T_1 .. T_N)``).
    factor : ndarray, shape (N K, N K), float64, Fortran-ordered
        Lower Cholesky factor ``L`` of the Galerkin matrix in ``layout`` (kept, not copied;
        only its lower triangle is read).
    schur : ndarray, shape (6N, 6N), float64, Fortran-ordered
        ``L_PP``, its trailing block (lower triangle).
    inner : ndarray, shape (6N, 6N), float64, Fortran-ordered, or None
        Beads free to rotate with a friction correction: the lower Cholesky factor ``T`` of
        ``I + L_PP^T Delta L_PP``; None otherwise.
    rotation : bool
        Whether the beads are free to rotate (torque-free) or held from rotating.
    slopes : callable
        ``W (6N,) -> PairSlopes or None``: the friction correction's pairs and their
        derivatives at fixed velocities ``W`` (None without a correction).
    """

    def __init__(
        self,
        positions: np.ndarray,
        forces: np.ndarray,
        matrix: np.ndarray,
        tables,
        layout: np.ndarray,
        factor: np.ndarray,
        schur: np.ndarray,
        inner: np.ndarray | None,
        rotation: bool,
        slopes: Callable[[np.ndarray], PairSlopes | None],
    ) -> None:
        super().__init__(positions, forces, matrix)
        n, size = len(positions), tables.size
        self._n, self._size, self._tables = n, size, tables
        self._factor, self._schur, self._inner, self._rotation = factor, schur, inner, rotation
        self._rows = (layout[:, 0][None, :] + np.arange(n)[:, None] * layout[:, 1][None, :]).ravel()
        p = 6 * n
        load = np.zeros(p)
        load[: 3 * n] = forces.ravel()
        if rotation and inner is None:  # mu_6 = S: W = S (F, 0), s = S^-1 W = (F, 0)
            w, s = None, load
        elif rotation:  # W = L_PP v, s = L_PP^-T v with v = (T T^T)^-1 L_PP^T (F, 0)
            v = self._inner_solve(blas.dtrmv(schur, load, lower=1, trans=1))
            w = blas.dtrmv(schur, v, lower=1)
            s = blas.dtrsv(schur, v, lower=1, trans=1)
        else:  # W = (U, 0), s = S^-1 W
            w = np.zeros(p)
            w[: 3 * n] = matrix @ forces.ravel()
            s = blas.dtrsv(schur, blas.dtrsv(schur, w, lower=1), lower=1, trans=1)
        self._pairs = None if w is None else slopes(w)
        # the multipole solution induced by s: z = L^-T (0, L_PP^T s), identity order (N, K)
        top = np.zeros(n * size)
        top[-p:] = blas.dtrmv(schur, s, lower=1, trans=1)
        z = blas.dtrsv(factor, top, lower=1, trans=1, overwrite_x=1)[self._rows]
        # W_jf = sum_b A[:, b, f] z_jb, as rows (j, f) of shape (N F, K)
        nfunc = len(tables.func_slot)
        contracted = _contraction_map(tables) @ z.reshape(n, size).T  # (F K, N)
        self._contracted = np.ascontiguousarray(
            contracted.reshape(nfunc, size, n).transpose(2, 0, 1)
        ).reshape(n * nfunc, size)

    @cached_property
    def _gradients(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The pairs ``i < j`` (P,) twice, the gradients ``grad g_f(r_i - r_j)`` (P, F, 3)
        and the parities ``(-1)^n`` of the functions (F,)."""
        from tiloop.kernels import multipole as kernel  # Taichi: compiled on first use

        i, j = np.triu_indices(self._n, 1)
        tab = self._tables
        grad = kernel.table_gradients(self.positions, *_packed_ladder(tab), tab.nmax)
        return i, j, grad, np.where(_ladder(tab)[-1], -1.0, 1.0)

    @cached_property
    def _along(self) -> np.ndarray:
        """Scratch of the products ``grad g_f(r_i - r_j) . (dr_i - dr_j)``, shape (N, N, F),
        zero for ``i = j``."""
        return np.zeros((self._n, self._n, len(self._tables.func_slot)))

    def _inner_solve(self, x: np.ndarray) -> np.ndarray:
        """``(T T^T)^-1 x`` for a vector (6N,) or the columns of a Fortran-ordered matrix."""
        if x.ndim == 1:
            x = blas.dtrsv(self._inner, x, lower=1, overwrite_x=1)
            return blas.dtrsv(self._inner, x, lower=1, trans=1, overwrite_x=1)
        x = blas.dtrsm(1.0, self._inner, x, lower=1, overwrite_b=1)
        return blas.dtrsm(1.0, self._inner, x, lower=1, trans_a=1, overwrite_b=1)

    def _velocity_change(self, w_p: np.ndarray, lubricated: np.ndarray | None) -> np.ndarray:
        """``dU`` (3N,) or (3N, 3N) from ``w_P`` (6N,) or (6N, 3N) and ``d Delta W`` of the same
        shape or None (module docstring, step 3); matrices Fortran-ordered."""
        n3, schur = 3 * self._n, self._schur
        if self._rotation:
            if self._inner is not None:
                t = w_p - _multiply(schur, lubricated, True) if lubricated is not None else w_p
                w_p = self._inner_solve(np.asfortranarray(t))
            return _multiply(schur, w_p, False)[:n3]
        t = _solve(schur, w_p, trans=True)
        if lubricated is not None:
            t -= lubricated
        return self.matrix @ t[:n3]

    def _derivative(self) -> np.ndarray:
        n, size, n3 = self._n, self._size, 3 * self._n
        i, j, grad, parity = self._gradients
        nfunc = grad.shape[1]
        # G[source j, target i, c, f] = d g_f(r_i - r_j) / d d_c; g_f(-d) = (-1)^n g_f(d)
        by_source = np.zeros((n, n, 3, nfunc))
        by_source[j, i] = grad.transpose(0, 2, 1)
        by_source[i, j] = -parity * grad.transpose(0, 2, 1)
        contracted = self._contracted.reshape(n, nfunc, size)
        moved = np.matmul(by_source.reshape(n, 3 * n, nfunc), contracted)  # [j, (i, c), a]
        moved = moved.reshape(n, n, 3, size)
        change = -moved.transpose(1, 3, 0, 2)  # [i, a, j, c]: d (dM z)_ia / d r_jc, j != i
        own = moved.sum(axis=0).transpose(0, 2, 1)  # [i, a, c]
        change[np.arange(n), :, np.arange(n), :] = own
        columns = np.empty((n * size, n3), order="F")
        columns[self._rows] = change.reshape(n * size, n3)
        w = blas.dtrsm(1.0, self._factor, columns, lower=1, overwrite_b=1)
        w_p = np.asfortranarray(w[-6 * n :])
        lubricated = None
        if self._pairs is not None:
            pairs, rows, slope = self._pairs
            lubricated = np.zeros((6 * n, n, 3))
            np.add.at(lubricated, (rows[:, :, None], pairs[:, 1, None, None], np.arange(3)), slope)
            np.add.at(lubricated, (rows[:, :, None], pairs[:, 0, None, None], np.arange(3)), -slope)
            lubricated = np.asfortranarray(lubricated.reshape(6 * n, n3))
        return self._velocity_change(w_p, lubricated)

    def _derivative_product(self, dr: np.ndarray) -> np.ndarray:
        n, size = self._n, self._size
        i, j, grad, parity = self._gradients
        delta = dr[i] - dr[j]  # the change of d = r_i - r_j
        along = np.matmul(grad, delta[:, :, None])[:, :, 0]  # (P, F): grad g_f . delta
        full = self._along  # its diagonal blocks stay zero
        full[i, j] = along
        full[j, i] = along * parity
        x = np.zeros(n * size)
        x[self._rows] = (full.reshape(n, -1) @ self._contracted).ravel()  # dM[dr] z
        w_p = blas.dtrsv(self._factor, x, lower=1, overwrite_x=1)[-6 * n :]
        lubricated = None
        if self._pairs is not None:
            pairs, rows, slope = self._pairs
            moved = np.einsum("pac,pc->pa", slope, dr[pairs[:, 1]] - dr[pairs[:, 0]])
            lubricated = np.bincount(rows.ravel(), moved.ravel(), minlength=6 * n)
        return self._velocity_change(w_p, lubricated)


def _multiply(a: np.ndarray, x: np.ndarray, trans: bool) -> np.ndarray:
    """``a x`` (or ``a^T x``) for lower-triangular, Fortran-ordered ``a`` and a vector or
    Fortran-ordered matrix ``x``."""
    if x.ndim == 1:
        return blas.dtrmv(a, x, lower=1, trans=int(trans))
    return blas.dtrmm(1.0, a, x, lower=1, trans_a=int(trans))


def _solve(a: np.ndarray, x: np.ndarray, trans: bool) -> np.ndarray:
    """``a^-1 x`` (or ``a^-T x``) for lower-triangular, Fortran-ordered ``a``."""
    if x.ndim == 1:
        return blas.dtrsv(a, x, lower=1, trans=int(trans))
    return blas.dtrsm(1.0, a, np.asfortranarray(x), lower=1, trans_a=int(trans))
