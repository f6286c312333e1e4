"""Plain numpy references of the bead energies (docs/model.md), independent of the kernels.

Forces are obtained here by complex-step-free central differences of these energies only in the
tests; the closed forms below are the energies themselves, evaluated bead by bead.
"""

from __future__ import annotations

import numpy as np


def bond_lengths(r: np.ndarray, closed: bool) -> np.ndarray:
    d = np.roll(r, -1, axis=0) - r
    lengths = np.linalg.norm(d, axis=1)
    return lengths if closed else lengths[:-1]


def bend_angles(r: np.ndarray, closed: bool) -> np.ndarray:
    a = r - np.roll(r, 1, axis=0)
    b = np.roll(r, -1, axis=0) - r
    cos = np.sum(a * b, axis=1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
    beta = np.arccos(np.clip(cos, -1, 1))
    return beta if closed else beta[1:-1]


def fene_energy(r, closed, k, l0, d=1.0):
    s = (bond_lengths(r, closed) - l0) / (l0 - d)
    if np.any(np.abs(s) >= 1):
        return np.inf
    return float(-0.5 * k * (l0 - d) ** 2 * np.sum(np.log(1 - s**2)))


def harmonic_stretch_energy(r, closed, k, l0):
    return float(0.5 * k * np.sum((bond_lengths(r, closed) - l0) ** 2))


def harmonic_bend_energy(r, closed, A, l0):
    return float(A / (2 * l0) * np.sum(bend_angles(r, closed) ** 2))


def kratky_porod_energy(r, closed, A, l0):
    return float(A / l0 * np.sum(1 - np.cos(bend_angles(r, closed))))


def repulsion_energy(r, closed, strength, reach):
    n = len(r)
    total = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            if j - i == 1 or (closed and i == 0 and j == n - 1):
                continue
            dist = np.linalg.norm(r[j] - r[i])
            if dist < reach:
                total += strength * (1 - dist / reach) ** 2
    return total


def gravity_energy(r):
    return float(np.sum(r[:, 2]))


def numerical_gradient(energy, r, h=1e-6):
    """Central-difference gradient of ``energy`` at ``r``, shape like r."""
    g = np.zeros_like(r)
    for idx in np.ndindex(r.shape):
        dr = np.zeros_like(r)
        dr[idx] = h
        g[idx] = (energy(r + dr) - energy(r - dr)) / (2 * h)
    return g


def rpy_matrix(r: np.ndarray) -> np.ndarray:
    """RPY with the Zuk et al. (2014) overlap form, paper units (pi eta = 1, d = 1)."""
    n = len(r)
    mu = np.zeros((3 * n, 3 * n))
    for i in range(n):
        mu[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = np.eye(3) / 3
        for j in range(n):
            if i == j:
                continue
            x = r[j] - r[i]
            dist = np.linalg.norm(x)
            rr = np.outer(x, x) / dist**2
            if dist >= 1:
                block = ((1 + 1 / (6 * dist**2)) * np.eye(3) + (1 - 1 / (2 * dist**2)) * rr) / (
                    8 * dist
                )
            else:
                block = ((1 - 9 * dist / 16) * np.eye(3) + 3 * dist / 16 * rr) / 3
            mu[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] = block
    return mu
