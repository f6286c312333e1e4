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
