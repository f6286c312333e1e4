"""Eigenvalues of the co-moving linearization of a relative equilibrium, rigid modes removed.

In the frame that translates with the centre of mass and turns at ``omega`` about the vertical,
a perturbation ``x`` (3N) [d] of the shape obeys ``dx/dt = L x`` with
``L = J - omega d/dr [e_z x (r_i - r_cm)]``, ``J`` the full Jacobian of the velocities
(:mod:`tiloop.dynamics.jacobian`). The rigid motions the dynamics is invariant under (three
translations, the rotation about the vertical) span a subspace ``R`` that ``L`` maps into
itself: translations to zero, the rotation to the translation ``e_z x U``. With ``Q`` an
orthonormal basis of the orthogonal complement of ``R``, ``Q^T L Q`` carries every other
eigenvalue (``L`` is block triangular in ``(R, Q)``). Where the shape has vertical mirror
planes (:mod:`tiloop.dynamics.symmetry`) the complement is split into symmetric and
antisymmetric subspaces first, and each block is solved on its own, so every eigenvalue comes
with the parity of its subspace rather than one guessed from an eigenvector.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg as sla

from tiloop.analysis.observables import shape_normal
from tiloop.dynamics import equilibrium, symmetry
from tiloop.dynamics.equilibrium import RelativeEquilibrium, rotation_generator, rotation_matrix
from tiloop.io import sources
from tiloop.model.system import build


@dataclass(frozen=True)
class Spectrum:
    """Eigenvalues of the co-moving linearization with the rigid modes removed.

    Attributes
    ----------
    eigenvalues : ndarray, shape (3N - 4,), complex128 [1 / tau_b]
        Sorted by real part, largest first.
    parities : list of str or None
        For each eigenvalue, ``symmetric`` or ``antisymmetric`` about the first mirror plane
        (:func:`tiloop.dynamics.symmetry.mirror_planes`), None without one.
    signs : list of tuple of int
        For each eigenvalue its sign (+1, -1) about every commuting mirror used.
    vectors : ndarray, shape (3N, 3N - 4), complex128 [d]
        Unit eigenvectors, columns in the order of ``eigenvalues``, orthogonal to the rigid
        modes.
    rigid : ndarray, shape (4,), float64 [1 / tau_b]
        How far ``L`` is from mapping the rigid modes as it must: ``|L t|`` for the unit x, y,
        z translations ``t`` (zero), and for the unit turn ``g`` about the vertical the part of
        ``L g`` outside the translations (``L g = e_z x U``). Zero up to the Jacobian's error.
    mirrors : list of Mirror
        The commuting vertical mirror planes used to split the spectrum.
    symmetry_error : float
        ``max |S L - L S| / max |L|`` over the mirrors used (0 without one): how well the
        state and its Jacobian keep the mirror.
    operator : ndarray, shape (3N, 3N), float64 [1 / tau_b]
        ``L``.
    slide : ndarray, shape (3N - 4,), float64, dimensionless
        For each eigenvalue, the overlap ``|<e, v>|`` of its eigenvector ``v`` with the unit
        rotation ``e`` of the shape about its own normal (the loop's plane turning in itself):
        close to 1 for the quasi-neutral mode of a loop of identical beads, whose beads slide
        along the loop (a symmetry of a continuous ring, broken only by the beads'
        discreteness; its eigenvalue is of order 1e-8 / tau_b at N = 36).
    """

    eigenvalues: np.ndarray
    parities: list[str | None]
    signs: list[tuple[int, ...]]
    vectors: np.ndarray
    rigid: np.ndarray
    mirrors: list[symmetry.Mirror] = field(default_factory=list)
    symmetry_error: float = 0.0
    operator: np.ndarray | None = None
    slide: np.ndarray | None = None

    def quasi_neutral(self) -> np.ndarray:
        """Which eigenvalue belongs to the slide of the beads along the loop, shape (K,), bool:
        of those whose eigenvector overlaps the slide above :data:`SLIDE_OVERLAP`, the one
        nearest zero (the slide is quasi-neutral). Near a branch point, eigenvectors of other
        modes tilt towards the slide too: on the frozen rotating branch at B = 12032 (L = 2 +
        lubrication) two unstable real eigenvalues, 3.5e-3 and 2.3e-4, overlap it by 0.87 and
        0.97 beside the slide's own -2.3e-7, and must not be taken for it."""
        flags = np.zeros(len(self.eigenvalues), dtype=bool)
        if self.slide is None:
            return flags
        candidates = np.flatnonzero(self.slide > SLIDE_OVERLAP)
        if len(candidates):
            flags[candidates[np.argmin(np.abs(self.eigenvalues[candidates]))]] = True
        return flags

    def leading_index(self) -> int:
        """Index of the eigenvalue of largest real part that is not the beads' slide."""
        candidates = np.flatnonzero(~self.quasi_neutral())
        return int(candidates[0]) if len(candidates) else 0

    def leading(self) -> complex:
        """The eigenvalue of largest real part that is not the beads' slide [1 / tau_b]."""
        return complex(self.eigenvalues[self.leading_index()])

    def upper_leading_index(self) -> int:
        """:meth:`leading_index`, of a complex pair the member with ``Im >= 0`` (the pair is
        stored as consecutive conjugates)."""
        k = self.leading_index()
        return k + 1 if self.eigenvalues[k].imag < 0 else k

    def coordinates(self, perturbation: np.ndarray) -> np.ndarray:
        """Modal amplitudes of a perturbation: ``c`` with ``P x = sum_k c_k v_k``, ``P`` the
        projection out of the rigid modes.

        Parameters
        ----------
        perturbation : ndarray, shape (N, 3) or (3N,), float64 [d]

        Returns
        -------
        ndarray, shape (3N - 4,), complex128 [d]
            Under the linearized dynamics ``c_k(t) = c_k(0) exp(lambda_k t)``.
        """
        x = np.asarray(perturbation, dtype=np.float64).ravel()
        return np.linalg.lstsq(self.vectors, x.astype(complex), rcond=None)[0]

    def table(self, count: int = 8) -> list[dict]:
        """The first ``count`` eigenvalues as ``{"re", "im", "parity", "slide"}``
        [1 / tau_b]; ``slide`` is true for the quasi-neutral slide of the beads."""
        flags = self.quasi_neutral()
        return [
            {"re": float(v.real), "im": float(v.imag), "parity": p, "slide": bool(q)}
            for v, p, q in zip(
                self.eigenvalues[:count], self.parities[:count], flags[:count], strict=True
            )
        ]


SLIDE_OVERLAP = 0.8
"""Overlap with the shape's rotation about its own normal above which a mode counts as the
beads' slide along the loop."""


def rigid_basis(positions: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the rigid motions: x, y, z translations and the turn about z.

    Parameters
    ----------
    positions : ndarray, shape (N, 3), float64 [d]

    Returns
    -------
    ndarray, shape (3N, 4), float64
    """
    r = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n = len(r)
    cols = [np.tile(e, n) / np.sqrt(n) for e in np.eye(3)]
    g = rotation_generator(r).ravel()
    cols.append(g / np.linalg.norm(g))
    return np.stack(cols, axis=1)


def comoving_operator(jacobian: np.ndarray, positions: np.ndarray, omega: float) -> np.ndarray:
    """``L = J - omega d/dr [e_z x (r_i - r_cm)]``, shape (3N, 3N), float64 [1 / tau_b].

    Parameters
    ----------
    jacobian : ndarray, shape (3N, 3N), float64 [1 / tau_b]
    positions : ndarray, shape (N, 3), float64 [d]
    omega : float [1 / tau_b]
    """
    if omega == 0.0:
        return np.array(jacobian, dtype=np.float64)
    return jacobian - omega * rotation_matrix(np.asarray(positions).reshape(-1, 3))


def _parity(signs: tuple[int, ...]) -> str | None:
    if not signs:
        return None
    return "symmetric" if signs[0] > 0 else "antisymmetric"


def spectrum(
    jacobian: np.ndarray,
    positions: np.ndarray,
    omega: float = 0.0,
    mirror_tol: float = symmetry.DEFAULT_TOL,
) -> Spectrum:
    """The spectrum of the co-moving linearization, rigid modes removed, split by parity.

    Parameters
    ----------
    jacobian : ndarray, shape (3N, 3N), float64 [1 / tau_b]
        Full Jacobian of the velocities at ``positions``.
    positions : ndarray, shape (N, 3), float64 [d]
        The relative equilibrium.
    omega : float [1 / tau_b]
        Its rotation rate about the vertical (a turning shape has no vertical mirror plane,
        so then no parity).
    mirror_tol : float [d]
        Tolerance of the mirror planes (:func:`tiloop.dynamics.symmetry.mirror_planes`).

    Returns
    -------
    Spectrum
    """
    r = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    op = comoving_operator(jacobian, r, omega)
    rb = rigid_basis(r)
    images = op @ rb
    translations = rb[:, :3]
    images[:, 3] -= translations @ (translations.T @ images[:, 3])
    rigid = np.linalg.norm(images, axis=0)
    q = sla.null_space(rb.T)
    mirrors = symmetry.commuting(symmetry.mirror_planes(r, mirror_tol)) if omega == 0.0 else []
    scale = max(float(np.abs(op).max()), 1e-300)
    sym_error = 0.0
    for m in mirrors:
        s = m.matrix()
        sym_error = max(sym_error, float(np.abs(s @ op - op @ s).max()) / scale)
    values, vectors, signs = [], [], []
    for basis, sign in symmetry.symmetry_blocks(q, mirrors):
        w, v = np.linalg.eig(basis.T @ op @ basis)
        values.append(w)
        vectors.append(basis @ v)
        signs.extend([sign] * len(w))
    w = np.concatenate(values)
    v = np.concatenate(vectors, axis=1)
    order = np.lexsort((-w.imag, -w.real))
    v = v[:, order] / np.linalg.norm(v[:, order], axis=0)
    signs = [signs[k] for k in order]
    turn = np.cross(shape_normal(r), r - r.mean(axis=0)).ravel()
    turn = q @ (q.T @ turn)  # its part outside the rigid modes
    length = np.linalg.norm(turn)
    slide = np.abs(turn.conj() @ v) / length if length > 1e-9 * np.abs(r).max() else None
    return Spectrum(
        eigenvalues=w[order],
        parities=[_parity(s) for s in signs],
        signs=signs,
        vectors=v,
        rigid=rigid,
        mirrors=mirrors,
        symmetry_error=sym_error,
        operator=op,
        slide=slide,
    )


def of_equilibrium(
    state: RelativeEquilibrium, mirror_tol: float = symmetry.DEFAULT_TOL
) -> Spectrum:
    """:func:`spectrum` of a relative equilibrium with its own full Jacobian.

    Parameters
    ----------
    state : RelativeEquilibrium
    mirror_tol : float [d]
    """
    return spectrum(state.jacobian.matrix, state.positions, state.omega, mirror_tol)


@dataclass(frozen=True)
class LeadingMode:
    """A steady state near a stored state, its spectrum and its leading eigenvalue.

    Attributes
    ----------
    scene : Scene
        The state's scene, with the requested changes.
    state : RelativeEquilibrium
    spectrum : Spectrum
    index : int
        The leading eigenvalue's index; of a complex pair, the member with ``Im >= 0``.
    """

    scene: Any
    state: RelativeEquilibrium
    spectrum: Spectrum
    index: int

    @property
    def eigenvalue(self) -> complex:
        """The leading eigenvalue [1 / tau_b]."""
        return complex(self.spectrum.eigenvalues[self.index])

    @property
    def vector(self) -> np.ndarray:
        """Its eigenvector, shape (3N,), complex128."""
        return self.spectrum.vectors[:, self.index]


def leading_mode(
    path: str | Path, b: float | None = None, assignments: Sequence[str] = ()
) -> LeadingMode:
    """Newton from a trajectory's last frame or a state file (:func:`tiloop.io.sources.load`),
    the spectrum there and its leading eigenvalue.

    Parameters
    ----------
    path : path-like
    b : float, optional
        Elasto-gravitation number instead of the recorded one.
    assignments : sequence of str
        ``SECTION.KEY=VALUE`` changes of the recorded scene.
    """
    src = sources.load(path, b=b, assignments=list(assignments))
    state = equilibrium.solve(build(src.scene), src.positions)
    spec = of_equilibrium(state)
    return LeadingMode(src.scene, state, spec, spec.upper_leading_index())
