"""Slow, independent reference for the multipole Galerkin matrix: direct surface quadrature.

The kernels of :mod:`tiloop.kernels.multipole` build the Galerkin matrix of the single-layer
(Oseen) operator from Papkovich–Neuber potentials and the addition theorem of solid harmonics.
This module computes the same matrix elements

    M[i alpha, j beta] = int_{S_i} int_{S_j} phi_alpha(x) . G(x - y) . phi_beta(y) dS_y dS_x,
    G(r) = (I / |r| + r r / |r|^3) / (8 pi eta),  pi eta = 1,

by brute force: Gauss product rules on both spheres for a pair of distinct spheres, and, for a
sphere with itself, a rule in polar coordinates centred on each target point (the Jacobian
``sin theta'`` cancels the ``1 / |x - y|`` singularity, so Gauss–Legendre in ``theta'``
converges spectrally). The basis densities come from :func:`scipy.special.sph_harm_y` and its
derivatives, not from the solid harmonics of the package. Pure numpy; seconds per call.
"""

from __future__ import annotations

import numpy as np
from scipy.special import sph_harm_y

RADIUS = 0.5
OSEEN = 1.0 / 8.0  # 1 / (8 pi eta) with pi eta = 1


def basis(normals: np.ndarray, order: int) -> np.ndarray:
    """Basis densities of ``V_L`` in the order of
    :func:`tiloop.model.hydro.multipole.basis_densities`.

    Parameters
    ----------
    normals : ndarray, shape (P, 3), float64
        Unit normals, none on the z axis (the tangential gradient uses 1 / sin theta).
    order : int

    Returns
    -------
    ndarray, shape (P, 3 L (L + 2), 3), float64 [force / d^2]
    """
    a = RADIUS
    theta = np.arccos(np.clip(normals[:, 2], -1, 1))
    phi = np.arctan2(normals[:, 1], normals[:, 0])
    e_theta = np.stack(
        [np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi), -np.sin(theta)], 1
    )
    e_phi = np.stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)], 1)
    eye = np.eye(3)
    area = 4 * np.pi * a * a
    cols = [np.broadcast_to(eye[k] / area, normals.shape) for k in range(3)]
    cols += [3 * np.cross(eye[k], a * normals) / (8 * np.pi * a**4) for k in range(3)]
    cols += [(3 * normals * normals[:, k : k + 1] - eye[k]) / area for k in range(3)]
    for l in range(2, order + 1):
        racah = np.sqrt(4 * np.pi / (2 * l + 1))
        for m in range(-l, l + 1):
            value, grad = sph_harm_y(l, abs(m), theta, phi, diff_n=1)
            value, d_theta, d_phi = racah * value, racah * grad[..., 0], racah * grad[..., 1]
            pick = np.imag if m < 0 else np.real
            factor = 1.0 if m == 0 else np.sqrt(2)
            y = factor * pick(value)
            gs = factor * (
                pick(d_theta)[:, None] * e_theta + (pick(d_phi) / np.sin(theta))[:, None] * e_phi
            )
            gs /= np.sqrt(l * (l + 1))
            scale = np.sqrt(2 * l + 1) / area
            cols += [scale * y[:, None] * normals, scale * gs, scale * np.cross(normals, gs)]
    return np.stack(cols, axis=1)


def sphere_rule(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre in cos(theta) times the trapezoid rule in phi (2 n points) on the unit sphere.

    Returns
    -------
    normals : ndarray, shape (2 n^2, 3)
    weights : ndarray, shape (2 n^2,), sum 4 pi
    """
    t, wt = np.polynomial.legendre.leggauss(n)
    phi = (np.arange(2 * n) + 0.5) * np.pi / n
    ct, ph = np.meshgrid(t, phi, indexing="ij")
    st = np.sqrt(1 - ct**2)
    normals = np.stack([st * np.cos(ph), st * np.sin(ph), ct], -1).reshape(-1, 3)
    return normals, np.outer(wt, np.full(2 * n, np.pi / n)).ravel()


def oseen(r: np.ndarray) -> np.ndarray:
    """Oseen tensor for separations ``r`` of shape (..., 3): shape (..., 3, 3) [1 / (pi eta d)]."""
    dist = np.linalg.norm(r, axis=-1)[..., None, None]
    return OSEEN * (np.eye(3) / dist + r[..., :, None] * r[..., None, :] / dist**3)


def pair_block(d: np.ndarray, order: int, n: int = 24) -> np.ndarray:
    """Galerkin block between sphere i at ``d`` (test) and sphere j at the origin (source).

    Parameters
    ----------
    d : ndarray, shape (3,), float64 [d]
        ``r_i - r_j``; use ``|d| >= 1.5`` for full double precision with the default rule.
    order : int
    n : int
        Gauss points in cos(theta) on each sphere.

    Returns
    -------
    ndarray, shape (K, K), float64 [1 / (pi eta d)]
    """
    normals, weights = sphere_rule(n)
    dens = basis(normals, order) * (RADIUS**2 * weights)[:, None, None]
    x = np.asarray(d, dtype=np.float64) + RADIUS * normals
    y = RADIUS * normals
    size = dens.shape[1]
    flat = dens.reshape(len(y), size, 3).transpose(0, 2, 1).reshape(3 * len(y), size)
    block = np.zeros((size, size))
    for start in range(0, len(x), 256):
        g = oseen(x[start : start + 256, None, :] - y[None, :, :])  # (p, q, 3, 3)
        g = g.transpose(0, 2, 1, 3).reshape(3 * len(g), 3 * len(y))
        u = (g @ flat).reshape(-1, 3, size)  # velocity at x_p of each source density
        block += np.einsum("pia,paj->ij", dens[start : start + 256], u)
    return block


def self_block(order: int, n_outer: int | None = None, n_polar: int = 40) -> np.ndarray:
    """Galerkin block of one sphere with itself.

    Parameters
    ----------
    order : int
    n_outer : int, optional
        Gauss points in cos(theta) for the test integral (default ``order + 4``).
    n_polar : int
        Gauss points in the polar angle about each target point.

    Returns
    -------
    ndarray, shape (K, K), float64 [1 / (pi eta d)]
    """
    a = RADIUS
    normals, weights = sphere_rule(n_outer or order + 4)
    t, wt = np.polynomial.legendre.leggauss(n_polar)
    theta = np.pi * (t + 1) / 2
    wtheta = np.pi / 2 * wt * np.sin(theta)
    nphi = 2 * order + 10
    phi = (np.arange(nphi) + 0.5) * 2 * np.pi / nphi
    test = basis(normals, order) * (a * a * weights)[:, None, None]
    helper = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    e1 = np.cross(normals, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(normals, e1)
    st, ct = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    cp, sp = np.cos(phi)[None, :, None], np.sin(phi)[None, :, None]
    # source points about every target point p: (P, n_polar, nphi, 3)
    local = st * (cp * e1[:, None, None, :] + sp * e2[:, None, None, :])
    local = local + ct * normals[:, None, None, :]
    local = local.reshape(len(normals), -1, 3)
    w = (wtheta[:, None] * np.full(nphi, 2 * np.pi / nphi)).ravel() * a * a
    dens = basis(local.reshape(-1, 3), order).reshape(len(normals), local.shape[1], -1, 3)
    g = oseen(a * normals[:, None, :] - a * local) * w[None, :, None, None]  # (P, q, 3, 3)
    npts, nq, size = len(normals), local.shape[1], dens.shape[2]
    g = g.transpose(0, 2, 1, 3).reshape(npts, 3, 3 * nq)
    u = g @ dens.transpose(0, 1, 3, 2).reshape(npts, 3 * nq, size)  # (P, 3, K)
    return np.einsum("pia,paj->ij", test, u)
