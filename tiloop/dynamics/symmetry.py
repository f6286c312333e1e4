"""Vertical mirror planes of a shape, found numerically, and the operators they define.

Gravity is vertical, so a reflection in a vertical plane through the centre of mass maps
solutions to solutions. A shape is mirror symmetric when the reflection maps the set of bead
positions onto itself; the bead permutation comes out of the matching. The reflection then acts
on perturbations as ``(S x)_i = M x_p(i)`` with ``M = I - 2 n n^T``, commutes with the
linearization, and splits it into a symmetric (``S x = x``) and an antisymmetric (``S x = -x``)
block (:mod:`tiloop.dynamics.spectrum`).

Candidate planes: the normal of a plane that maps bead 0 onto bead j is the horizontal part of
``r_0 - r_j``; a plane through bead 0 is normal to the horizontal part of ``r_0 - r_cm``. Each
is checked by matching the reflected beads with the beads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_TOL = 1e-6
"""Largest distance [d] of a reflected bead from its partner for a plane to count."""


@dataclass(frozen=True)
class Mirror:
    """A vertical mirror plane through the centre of mass.

    Attributes
    ----------
    normal : ndarray, shape (3,), float64, dimensionless
        Horizontal unit normal, ``normal[0] >= 0`` (``normal[1] > 0`` when that is 0).
    permutation : ndarray, shape (N,), int64
        ``S r_i = r_permutation[i]`` for the reflection ``S``.
    error : float [d]
        Largest distance of a reflected bead from its partner.
    """

    normal: np.ndarray
    permutation: np.ndarray
    error: float

    def matrix(self) -> np.ndarray:
        """The reflection of perturbations, ``(S x)_i = M x_permutation[i]``.

        Returns
        -------
        ndarray, shape (3N, 3N), float64, dimensionless
            Orthogonal and an involution.
        """
        n = len(self.permutation)
        m = np.eye(3) - 2.0 * np.outer(self.normal, self.normal)
        out = np.zeros((3 * n, 3 * n))
        for i, j in enumerate(self.permutation):
            out[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] = m
        return out


def _canonical(normal: np.ndarray) -> np.ndarray:
    n = normal / np.linalg.norm(normal)
    if n[0] < -1e-12 or (abs(n[0]) <= 1e-12 and n[1] < 0):
        n = -n
    return n


def _match(r: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, float]:
    """Reflect ``r`` (centred) in the plane of ``normal``; the partner of each bead and the
    largest distance to it."""
    reflected = r - 2.0 * np.outer(r @ normal, normal)
    dist = np.linalg.norm(reflected[:, None, :] - r[None, :, :], axis=-1)
    partner = np.argmin(dist, axis=1)
    return partner, float(dist[np.arange(len(r)), partner].max())


def mirror_planes(positions: np.ndarray, tol: float = DEFAULT_TOL) -> list[Mirror]:
    """The vertical mirror planes of a shape.

    Parameters
    ----------
    positions : ndarray, shape (N, 3), float64 [d]
    tol : float [d]
        Largest distance of a reflected bead from its partner.

    Returns
    -------
    list of Mirror
        Distinct planes, each with a bijective bead permutation, the one holding the most
        beads first (for a planar vertical loop its own plane); empty when there is none.

    Examples
    --------
    >>> from tiloop.model.fibre import ring
    >>> [(m.normal.round(6) + 0.0).tolist() for m in mirror_planes(ring(8, 1.0, normal="y"))]
    [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]
    """
    r = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    r = r - r.mean(axis=0)
    scale = max(float(np.abs(r[:, :2]).max()), 1e-300)
    candidates = []
    for j in range(1, len(r)):
        h = (r[0] - r[j]) * [1.0, 1.0, 0.0]
        if np.linalg.norm(h) > 1e-9 * scale:
            candidates.append(h)
    for bead in r:  # planes through a bead and the vertical axis
        h = bead * [1.0, 1.0, 0.0]
        if np.linalg.norm(h) > 1e-9 * scale:
            candidates.append(np.cross([0.0, 0.0, 1.0], h))
    found: list[Mirror] = []
    for c in candidates:
        normal = _canonical(c)
        if any(abs(float(normal @ m.normal)) > 1.0 - 1e-12 for m in found):
            continue
        partner, error = _match(r, normal)
        if error > tol or len(set(partner.tolist())) != len(r):
            continue
        found.append(Mirror(normal, partner.astype(np.int64), error))
    # the plane that holds the most beads first (a planar loop's own plane), then by normal
    found.sort(key=lambda m: (-fixed_beads(m), -m.normal[1], m.normal[0]))
    return found


def fixed_beads(mirror: Mirror) -> int:
    """How many beads the reflection maps onto themselves (those in the plane)."""
    return int(np.sum(mirror.permutation == np.arange(len(mirror.permutation))))


def commuting(mirrors: list[Mirror]) -> list[Mirror]:
    """At most two planes whose reflections commute (the first, and one perpendicular to it).

    Parameters
    ----------
    mirrors : list of Mirror
    """
    if not mirrors:
        return []
    first = mirrors[0]
    for m in mirrors[1:]:
        if abs(float(m.normal @ first.normal)) < 1e-6:
            return [first, m]
    return [first]


def symmetry_blocks(
    basis: np.ndarray, mirrors: list[Mirror]
) -> list[tuple[np.ndarray, tuple[int, ...]]]:
    """Split the span of ``basis`` into the joint eigenspaces of commuting reflections.

    Parameters
    ----------
    basis : ndarray, shape (3N, K), float64
        Orthonormal columns spanning a subspace every reflection maps onto itself.
    mirrors : list of Mirror
        Commuting reflections (:func:`commuting`).

    Returns
    -------
    list of (ndarray, tuple of int)
        Orthonormal bases, shape (3N, K_s), of the subspaces and their signs (+1 symmetric,
        -1 antisymmetric) for each mirror in order; the whole basis with ``()`` for no mirror.
    """
    blocks: list[tuple[np.ndarray, tuple[int, ...]]] = [(basis, ())]
    for mirror in mirrors:
        s = mirror.matrix()
        split = []
        for q, signs in blocks:
            sq = q.T @ s @ q
            values, vectors = np.linalg.eigh(0.5 * (sq + sq.T))
            for sign in (1, -1):
                keep = vectors[:, (values > 0) if sign > 0 else (values < 0)]
                if keep.shape[1]:
                    split.append((q @ keep, (*signs, sign)))
        blocks = split
    return blocks


SYMMETRIZE_TOL = 1e-4
"""Mirror tolerance [d] within which a start is made exactly symmetric before Newton."""


def symmetrize(
    positions: np.ndarray, tol: float = SYMMETRIZE_TOL
) -> tuple[np.ndarray, list[Mirror]]:
    """Make a nearly mirror-symmetric shape exactly symmetric about its commuting planes.

    A run keeps a mirror only to its tolerance (and a seeded one to its seed, 1e-6 d), and a
    loop of identical beads has a quasi-neutral mode, the beads' slide along the loop, which
    Newton's method does not pin down: starting from the symmetric average keeps the solution
    on the symmetric branch to rounding.

    Parameters
    ----------
    positions : ndarray, shape (N, 3), float64 [d]
    tol : float [d]
        Planes are looked for with this tolerance (:func:`mirror_planes`).

    Returns
    -------
    (ndarray, list of Mirror)
        The symmetric shape, shape (N, 3), float64 [d], centred, and the planes used (empty:
        the shape returned centred and unchanged).
    """
    r = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    r = r - r.mean(axis=0)
    planes = commuting(mirror_planes(r, tol))
    for mirror in planes:
        m = np.eye(3) - 2.0 * np.outer(mirror.normal, mirror.normal)
        r = 0.5 * (r + r[mirror.permutation] @ m.T)
    return r, planes


def slide(positions: np.ndarray) -> np.ndarray:
    """The beads' slide along the loop at ``positions``: each bead moved along the chain,
    ``s_i = (r_(i+1) - r_(i-1)) / (2 sin(2 pi / N))``, shape (N, 3), float64 [d].

    A continuous ring is unchanged when its material slides along it; the beads break that
    symmetry only by their spacing (a shift of the labels by one is exact): the direction of
    the slide's unfolding in the continuation problems (:mod:`tiloop.dynamics.branches`,
    :mod:`tiloop.dynamics.orbit_branches`). On a regular polygon in a plane it is the turn
    ``n x (r_i - r_c)`` about the plane's normal ``n``; unlike that turn it stays apart from
    the turn about the vertical on a shape whose best plane is horizontal. Linear in the
    positions (:func:`slide_operator`) and of zero sum.

    Examples
    --------
    >>> from tiloop.model.fibre import ring
    >>> r = ring(6, 1.0)
    >>> s = slide(r)
    >>> bool(np.allclose(s, np.cross([0.0, 0.0, 1.0], r - r.mean(axis=0))))
    True
    """
    r = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    return (np.roll(r, -1, axis=0) - np.roll(r, 1, axis=0)) / (2.0 * np.sin(2.0 * np.pi / len(r)))


def slide_operator(beads: int) -> np.ndarray:
    """``K`` with ``slide(r).ravel() = K @ r.ravel()``, shape (3N, 3N), float64."""
    d = (np.roll(np.eye(beads), 1, axis=1) - np.roll(np.eye(beads), -1, axis=1)) / (
        2.0 * np.sin(2.0 * np.pi / beads)
    )
    return np.kron(d, np.eye(3))
