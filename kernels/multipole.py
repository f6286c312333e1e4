"""Galerkin matrix of the multipole method: all sphere pairs in one kernel launch.

The tables come from :func:`tiloop.model.hydro.multipole.tables`. For every pair ``i < j`` with
``d = r_i - r_j`` the kernel evaluates the functions ``H_n^nu(d) = |d|^n P_n^nu(cos) e^(i nu
phi) / |d|^(2 n + 1)`` (``nu >= 0``, Condon–Shortley phase) by the standard recurrences, then
sums the sparse table: each table entry ``(a, b)``, ``a <= b``, gives the even and the odd part
in ``d``, hence both ``B[a, b]`` and ``B[b, a]`` of the pair block. The block goes to ``(i, j)``
and its transpose to ``(j, i)``, or, for a Cholesky factorisation, each value only to the
upper triangle. The table is applied to ``LANES`` pairs at once, so that each coefficient is
read once per ``LANES`` pairs.

Where a basis density goes is a ``layout``: density ``alpha`` of sphere ``i`` is row and column
``layout[alpha, 0] + i * layout[alpha, 1]`` (the identity is ``(alpha, K)``).

No ``from __future__ import annotations`` here: Taichi reads the kernel annotations at run time.
"""

import functools

import numpy as np
import taichi as ti

from tiloop.kernels import backend

backend.get()

arr1 = ti.types.ndarray(dtype=ti.f64, ndim=1)
arr2 = ti.types.ndarray(dtype=ti.f64, ndim=2)
iarr1 = ti.types.ndarray(dtype=ti.i32, ndim=1)

LANES = 8
"""Pairs evaluated together in the table sum (the table is read once per LANES pairs)."""

lanes_arr2 = ti.types.ndarray(dtype=ti.types.vector(LANES, ti.f64), ndim=2)


def _slot(n: int, nu: int) -> int:
    """Index of Re H_n^nu in the per-pair vector of harmonics (Im follows)."""
    return 2 * (n * (n + 1) // 2 + nu)


@ti.func
def _place(out: ti.template(), row: ti.i32, col: ti.i32, value: ti.f64, both: ti.template()):
    if ti.static(both):
        out[row, col] = value
        out[col, row] = value
    else:
        out[ti.min(row, col), ti.max(row, col)] = value


@ti.func
def _harmonics(x: ti.f64, y: ti.f64, z: ti.f64, rr: ti.f64, nmax: ti.template()):
    """``(Re, Im) H_n^nu`` of ``d = (x, y, z)``, ``rr = |d|^2``, for ``0 <= nu <= n <= nmax``
    at ``_slot(n, nu)``: ``Rb_n^nu = |d|^n P_n^nu e^(i nu phi)`` from ``Rb_nu^nu = -(2 nu - 1)
    (x + i y) Rb_{nu-1}^{nu-1}`` upward in n, then ``H = Rb / |d|^(2n+1)``."""
    harm = ti.Vector.zero(ti.f64, (nmax + 1) * (nmax + 2))  # (Re, Im) per slot
    re = 1.0
    im = 0.0
    for nu in ti.static(range(nmax + 1)):
        if ti.static(nu > 0):
            f = -(2.0 * nu - 1.0)
            re_new = f * (x * re - y * im)
            im = f * (x * im + y * re)
            re = re_new
        harm[ti.static(_slot(nu, nu))] = re
        harm[ti.static(_slot(nu, nu) + 1)] = im
        if ti.static(nu + 1 <= nmax):
            harm[ti.static(_slot(nu + 1, nu))] = (2.0 * nu + 1.0) * z * re
            harm[ti.static(_slot(nu + 1, nu) + 1)] = (2.0 * nu + 1.0) * z * im
        for deg in ti.static(range(nu + 2, nmax + 1)):
            for c in ti.static(range(2)):
                harm[ti.static(_slot(deg, nu) + c)] = (
                    (2.0 * deg - 1.0) * z * harm[ti.static(_slot(deg - 1, nu) + c)]
                    - (deg + nu - 1.0) * rr * harm[ti.static(_slot(deg - 2, nu) + c)]
                ) / (deg - nu)
    scale = 1.0 / ti.sqrt(rr)  # |d|^-(2 deg + 1)
    for deg in ti.static(range(nmax + 1)):
        for nu in ti.static(range(deg + 1)):
            for c in ti.static(range(2)):
                harm[ti.static(_slot(deg, nu) + c)] *= scale
        scale /= rr
    return harm


@ti.kernel
def _fill(
    r: arr2,
    ints: iarr1,
    floats: arr1,
    g: lanes_arr2,
    out: arr2,
    size: ti.template(),
    nmax: ti.template(),
    both: ti.template(),
):
    n = r.shape[0]
    npairs = g.shape[1] * LANES  # padded to a multiple of LANES with copies of a real pair
    nreal = n * (n - 1) // 2
    nfunc = g.shape[0]
    nentries = size * (size + 1) // 2
    # ints = [entry_a, entry_b, ptr, term_func, func_slot, func_part, func_power, pairs (P, 2),
    # layout (K, 2)]; floats = [self_block (row-major), coef]
    ptr0 = 2 * nentries
    term0 = ptr0 + 2 * nentries + 1
    slot0 = term0 + ints[ptr0 + 2 * nentries]
    part0 = slot0 + nfunc
    power0 = part0 + nfunc
    pairs0 = power0 + nfunc
    layout0 = pairs0 + 2 * npairs
    coef0 = size * size
    for i, a, b in ti.ndrange(n, size, size):
        row = ints[layout0 + 2 * a] + i * ints[layout0 + 2 * a + 1]
        col = ints[layout0 + 2 * b] + i * ints[layout0 + 2 * b + 1]
        if ti.static(both) or row <= col:
            out[row, col] = floats[a * size + b]
    # Per pair: Rb_n^nu = |d|^n P_n^nu e^(i nu phi), from Rb_nu^nu = -(2 nu - 1) (x + i y)
    # Rb_{nu-1}^{nu-1} upward in n, then H = Rb / |d|^(2n+1) and the table functions g.
    for p in range(npairs):
        i = ints[pairs0 + 2 * p]
        j = ints[pairs0 + 2 * p + 1]
        x = r[i, 0] - r[j, 0]
        y = r[i, 1] - r[j, 1]
        z = r[i, 2] - r[j, 2]
        rr = x * x + y * y + z * z
        harm = _harmonics(x, y, z, rr, nmax)
        for f in range(nfunc):
            h = harm[2 * ints[slot0 + f] + ints[part0 + f]]
            if ints[power0 + f] == 1:
                h *= rr
            g[f, p // LANES][p % LANES] = h
    # LANES pairs at a time: each table term is loaded once and applied to LANES pairs. The
    # padding lanes repeat a real pair and write its values again (harmless).
    for chunk, a in ti.ndrange(npairs // LANES if nreal > 0 else 0, size):
        p0 = chunk * LANES
        pi = ti.Vector([ints[pairs0 + 2 * (p0 + s)] for s in ti.static(range(LANES))])
        pj = ti.Vector([ints[pairs0 + 2 * (p0 + s) + 1] for s in ti.static(range(LANES))])
        row_a = ints[layout0 + 2 * a] + pi * ints[layout0 + 2 * a + 1]
        col_a = ints[layout0 + 2 * a] + pj * ints[layout0 + 2 * a + 1]
        first = a * size - a * (a - 1) // 2
        for e in range(first, first + size - a):
            b = ints[nentries + e]
            even = ti.Vector([0.0] * LANES)
            odd = ti.Vector([0.0] * LANES)
            # The term loops test a condition that never holds (f < 0): with a trip count LLVM
            # cannot compute, it vectorizes across the LANES pairs instead of gathering across
            # terms, which is several times faster.
            t = ints[ptr0 + 2 * e]
            hi = ints[ptr0 + 2 * e + 1]
            while t < hi:
                f = ints[term0 + t]
                if f < 0:
                    break
                even += floats[coef0 + t] * g[f, chunk]
                t += 1
            hi = ints[ptr0 + 2 * e + 2]
            while t < hi:
                f = ints[term0 + t]
                if f < 0:
                    break
                odd += floats[coef0 + t] * g[f, chunk]
                t += 1
            col_b = ints[layout0 + 2 * b] + pj * ints[layout0 + 2 * b + 1]
            row_b = ints[layout0 + 2 * b] + pi * ints[layout0 + 2 * b + 1]
            for s in ti.static(range(LANES)):
                _place(out, row_a[s], col_b[s], even[s] + odd[s], both)
                if a != b:
                    _place(out, row_b[s], col_a[s], even[s] - odd[s], both)


@ti.kernel
def _gradients(
    r: arr2,
    ints: iarr1,
    floats: arr1,
    out: ti.types.ndarray(dtype=ti.f64, ndim=3),
    nmax: ti.template(),
):
    # ints = [func_slot, func_part, func_power, up, same, down, conjugate (each F), pairs (P, 2)];
    # floats = [z_factor, down_factor (each F)] (tiloop.model.hydro.derivative._ladder)
    nfunc = out.shape[1]
    for p in range(out.shape[0]):
        i = ints[7 * nfunc + 2 * p]
        j = ints[7 * nfunc + 2 * p + 1]
        d = ti.Vector([r[i, 0] - r[j, 0], r[i, 1] - r[j, 1], r[i, 2] - r[j, 2]])
        rr = d.dot(d)
        harm = _harmonics(d[0], d[1], d[2], rr, nmax + 1)
        for f in range(nfunc):
            part = ints[nfunc + f]
            up = 2 * ints[3 * nfunc + f]
            down = 2 * ints[5 * nfunc + f]
            lower = floats[nfunc + f]
            # (d_x + i d_y) H and (d_x - i d_y) H, the latter conjugated for nu = 0
            plus_re = harm[up]
            plus_im = harm[up + 1]
            minus_re = lower * harm[down]
            minus_im = lower * harm[down + 1]
            if ints[6 * nfunc + f] == 1:
                minus_im = -minus_im
            grad = ti.Vector([0.0, 0.0, floats[f] * harm[2 * ints[4 * nfunc + f] + part]])
            if part == 0:
                grad[0] = 0.5 * (plus_re + minus_re)
                grad[1] = 0.5 * (plus_im - minus_im)
            else:
                grad[0] = 0.5 * (plus_im + minus_im)
                grad[1] = -0.5 * (plus_re - minus_re)
            if ints[2 * nfunc + f] == 1:  # |d|^2 H
                grad = rr * grad + 2.0 * harm[2 * ints[f] + part] * d
            for c in ti.static(range(3)):
                out[p, f, c] = grad[c]


def table_gradients(
    r: np.ndarray, ladder_ints: np.ndarray, ladder_floats: np.ndarray, nmax: int
) -> np.ndarray:
    """Gradients of the table functions ``g_f(r_i - r_j)`` of every pair ``i < j``.

    The numpy reference is :func:`tiloop.model.hydro.derivative.table_functions`.

    Parameters
    ----------
    r : ndarray, shape (N, 3), float64 [d]
        Sphere centres, no two at the same place.
    ladder_ints : ndarray, shape (7 F,), int32
        Per function ``f``: the slot of its harmonic ``H_n^nu``, its part (0: Re, 1: Im), its
        power of ``|d|^2``, the slots of ``H_(n+1)^(nu+1)``, ``H_(n+1)^nu``,
        ``H_(n+1)^|nu-1|`` and 1 where ``nu = 0`` (the last one is then conjugated), one block
        of F after the other (:func:`tiloop.model.hydro.derivative._packed_ladder`).
    ladder_floats : ndarray, shape (2 F,), float64
        The factors ``-(n - nu + 1)`` of ``d_z H`` and ``-(n - nu + 1) (n - nu + 2)`` of
        ``(d_x - i d_y) H`` (1 where ``nu = 0``).
    nmax : int
        Largest degree ``n`` of the functions (``Tables.nmax``).

    Returns
    -------
    ndarray, shape (P, F, 3), float64 [1 / d]
        ``d g_f / d d_c`` at ``[p, f, c]`` for the pairs ``(i, j)`` of ``np.triu_indices(N,
        1)``, ``P = N (N - 1) / 2``.
    """
    r = np.ascontiguousarray(r, dtype=np.float64)
    n = len(r)
    out = np.empty((n * (n - 1) // 2, len(ladder_floats) // 2, 3))
    if out.size:
        pairs = np.stack(np.triu_indices(n, 1), axis=1).astype(np.int32).ravel()
        _gradients(r, np.concatenate([ladder_ints, pairs]), ladder_floats, out, nmax)
    return out


def galerkin_matrix(
    r: np.ndarray,
    tables,
    layout: np.ndarray | None = None,
    upper_only: bool = False,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Galerkin matrix of the single-layer operator on ``V_L`` for spheres at ``r``.

    Parameters
    ----------
    r : ndarray, shape (N, 3), float64 [d]
        Sphere centres; pairs must not overlap (``|r_i - r_j| > 1``).
    tables : tiloop.model.hydro.multipole.Tables
        Coefficient tables of the order.
    layout : ndarray, shape (K, 2), int32, optional
        Row and column of basis density ``alpha`` of sphere ``i``: ``layout[alpha, 0] + i *
        layout[alpha, 1]``; default the identity ``K i + alpha``.
    upper_only : bool
        Fill only the upper triangle outside the diagonal blocks (enough for a Cholesky
        factorisation; as a Fortran-ordered array that is the lower triangle); the strict lower
        triangle then holds whatever ``out`` held.
    out : ndarray, shape (N K, N K), float64, C-contiguous, optional
        Where to write (reused between calls to spare the allocation); a new array if None.

    Returns
    -------
    ndarray, shape (N K, N K), float64 [1 / (pi eta d)]
        ``out``; symmetric unless ``upper_only``.
    """
    r = np.ascontiguousarray(r, dtype=np.float64)
    n, size = len(r), tables.size
    if layout is None:
        layout = identity_layout(size)
    if out is None:
        out = np.empty((n * size, n * size))
    ints = _packed_ints(tables, n, np.ascontiguousarray(layout, dtype=np.int32).tobytes())
    npairs = len(_padded_pairs(n))
    scratch = _scratch(len(tables.func_slot), npairs)
    _fill(r, ints, _packed_floats(tables), scratch, out, size, tables.nmax, not upper_only)
    return out


@functools.cache
def identity_layout(size: int) -> np.ndarray:
    """The layout ``K i + alpha``, shape (K, 2), int32."""
    layout = np.stack([np.arange(size), np.full(size, size)], axis=1).astype(np.int32)
    layout.flags.writeable = False
    return layout


@functools.lru_cache(maxsize=16)
def _packed_ints(tables, n: int, layout: bytes) -> np.ndarray:
    """Tables, pairs and layout as one int32 array (each kernel argument costs launch time)."""
    ints = np.concatenate(
        [
            tables.entry_a,
            tables.entry_b,
            tables.ptr,
            tables.term_func,
            tables.func_slot,
            tables.func_part,
            tables.func_power,
            _padded_pairs(n).ravel(),
            np.frombuffer(layout, dtype=np.int32),
        ]
    ).astype(np.int32)
    ints.flags.writeable = False
    return ints


@functools.cache
def _packed_floats(tables) -> np.ndarray:
    """Self block and coefficients as one float64 array."""
    floats = np.concatenate([tables.self_block.ravel(), tables.coef])
    floats.flags.writeable = False
    return floats


@functools.lru_cache(maxsize=8)
def _scratch(nfunc: int, npairs: int) -> np.ndarray:
    """Table functions of every pair, shape (F, P / LANES, LANES), float64 (overwritten by every
    launch)."""
    return np.empty((nfunc, npairs // LANES, LANES))


@functools.lru_cache(maxsize=64)
def _padded_pairs(n: int) -> np.ndarray:
    """Pairs ``i < j`` row by row, padded to a multiple of LANES (at least LANES).

    Padding repeats pair (0, 1), whose lanes then write the same values again (harmless); a
    single sphere has no pairs, its padding (0, 0) is never used.

    Returns
    -------
    ndarray, shape (P, 2), int32
    """
    pair_i, pair_j = np.triu_indices(n, 1)
    npad = max(LANES, -(-len(pair_i) // LANES) * LANES)
    pairs = np.tile(np.array([0, 1] if n > 1 else [0, 0], dtype=np.int32), (npad, 1))
    pairs[: len(pair_i), 0] = pair_i
    pairs[: len(pair_i), 1] = pair_j
    pairs.flags.writeable = False
    return pairs
