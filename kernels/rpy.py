"""Rotne-Prager-Yamakawa mobility kernel, including the overlap form (Zuk et al. 2014).

No ``from __future__ import annotations`` here: Taichi reads the kernel annotations at run time.
"""

import numpy as np
import taichi as ti

from tiloop.kernels import backend

backend.get()


@ti.kernel
def _fill(r: ti.types.ndarray(dtype=ti.f64, ndim=2), mu: ti.types.ndarray(dtype=ti.f64, ndim=2)):
    n = r.shape[0]
    for i, j in ti.ndrange(n, n):
        dx = ti.Vector([r[j, 0] - r[i, 0], r[j, 1] - r[i, 1], r[j, 2] - r[i, 2]])
        dist = dx.norm()
        a = 0.0  # coefficient of I
        b = 0.0  # coefficient of rr/r^2
        if i == j:
            a = 1.0 / 3.0
        elif dist >= 1.0:
            a = (1.0 + 1.0 / (6.0 * dist * dist)) / (8.0 * dist)
            b = (1.0 - 1.0 / (2.0 * dist * dist)) / (8.0 * dist)
        else:
            a = (1.0 - 9.0 * dist / 16.0) / 3.0
            b = (3.0 * dist / 16.0) / 3.0
        for p, q in ti.static(ti.ndrange(3, 3)):
            e = a if p == q else 0.0
            if i != j and dist > 0.0:
                e += b * dx[p] * dx[q] / (dist * dist)
            mu[3 * i + p, 3 * j + q] = e


def matrix(r: np.ndarray) -> np.ndarray:
    """RPY mobility of beads at ``r``.

    Parameters
    ----------
    r : ndarray, shape (N, 3), float64 [d]

    Returns
    -------
    ndarray, shape (3N, 3N), float64 [1 / (pi eta d)]
    """
    mu = np.empty((3 * len(r), 3 * len(r)))
    _fill(np.ascontiguousarray(r, dtype=np.float64), mu)
    return mu


@ti.kernel
def _derivative(
    rf: ti.types.ndarray(dtype=ti.f64, ndim=2),
    c: ti.types.ndarray(dtype=ti.f64, ndim=2),
):
    # rf = [r; f] (2N, 3): one argument fewer (each costs launch time). Pair block mu_ij =
    # a(s) I + b(s) u u^T of R = r_j - r_i, s = |R|, u = R / s. Its product with f_j
    # differentiated along R:
    #   G = a' f u^T + b' (u . f) u u^T + (b / s) [(u . f) (I - u u^T) + u f^T (I - u u^T)],
    # which enters C at column block j with +G and at column block i with -G. Parallel over i
    # only: each row block is summed by one thread, so the result does not depend on threads.
    n = rf.shape[0] // 2
    for i in range(n):
        diagonal = ti.Matrix.zero(ti.f64, 3, 3)  # the column block i, summed over j
        for j in range(n):
            if j != i:
                dx = ti.Vector([rf[j, 0] - rf[i, 0], rf[j, 1] - rf[i, 1], rf[j, 2] - rf[i, 2]])
                s = dx.norm()
                u = dx / s
                fj = ti.Vector([rf[n + j, 0], rf[n + j, 1], rf[n + j, 2]])
                da = 0.0
                db = 0.0
                b_over_s = 0.0
                if s >= 1.0:
                    s2 = s * s
                    da = -1.0 / (8.0 * s2) - 1.0 / (16.0 * s2 * s2)
                    db = -1.0 / (8.0 * s2) + 3.0 / (16.0 * s2 * s2)
                    b_over_s = (1.0 - 1.0 / (2.0 * s2)) / (8.0 * s2)
                else:
                    da = -3.0 / 16.0
                    db = 1.0 / 16.0
                    b_over_s = 1.0 / 16.0
                uf = u.dot(fj)
                for p, q in ti.static(ti.ndrange(3, 3)):
                    transverse = (1.0 if p == q else 0.0) - u[p] * u[q]
                    fu = fj[q] - uf * u[q]  # (f^T (I - u u^T))_q
                    g = da * fj[p] * u[q] + db * uf * u[p] * u[q]
                    g += b_over_s * (uf * transverse + u[p] * fu)
                    c[3 * i + p, 3 * j + q] = g
                    diagonal[p, q] -= g
        for p, q in ti.static(ti.ndrange(3, 3)):
            c[3 * i + p, 3 * i + q] = diagonal[p, q]


def derivative(r: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The configuration derivative ``C = (d mu / d r) . f`` of the RPY mobility, exact.

    Parameters
    ----------
    r : ndarray, shape (N, 3), float64 [d]
    f : ndarray, shape (N, 3), float64 [G/N]

    Returns
    -------
    ndarray, shape (3N, 3N), float64 [1 / tau_b]
        ``C[3 i + a, 3 k + b] = sum_j,c d mu_ij,ac / d r_kb f_jc``.
    """
    c = np.empty((3 * len(r), 3 * len(r)))  # the kernel writes every entry
    _derivative(np.concatenate([r, f]).astype(np.float64, copy=False), c)
    return c
