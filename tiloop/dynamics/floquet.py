"""Floquet multipliers of a periodic orbit (:class:`tiloop.dynamics.orbit.PeriodicOrbit`).

The eigenvalues of ``M = R_z(-theta) D phi_T(x0)`` on the complement of the rigid modes and of
the flow direction (whose multipliers are 1), ``M`` the monodromy matrix of the variational
equations along the orbit (:func:`monodromy`, the exact Jacobian of the motion: no flow map
is differenced); where ``x0`` has a vertical mirror plane, separately in its symmetric and
antisymmetric subspaces (``M`` maps each to itself), so each multiplier comes with its
parity. A multiplier leaving the unit circle at -1 is a flip (period doubling), at +1 a fold
(or a pitchfork where it breaks a mirror), as a complex pair a torus (Neimark-Sacker)
bifurcation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from tiloop.analysis.observables import shape_normal
from tiloop.dynamics import symmetry
from tiloop.dynamics.flow import FlowMap
from tiloop.dynamics.orbit import TURN_FREE, PeriodicOrbit, shape_velocity, turn_matrix
from tiloop.dynamics.spectrum import SLIDE_OVERLAP, rigid_basis
from tiloop.dynamics.variational import variational
from tiloop.model.system import System


@dataclass(frozen=True)
class Floquet:
    """Leading Floquet multipliers of a periodic orbit, rigid and phase ones removed.

    Attributes
    ----------
    multipliers : ndarray, shape (K,), complex128, dimensionless
        Sorted by modulus, largest first.
    parities : list of str or None
        ``symmetric``/``antisymmetric`` about the first mirror plane of the orbit's point,
        None without one.
    flows : int
        Flow-map integrations spent.
    slide : ndarray, shape (K,), float64, optional
        Overlap (0 .. 1) of each multiplier's eigenvector with the beads' slide along the loop
        (the turn of the bead chain about the loop's normal, outside the rigid and phase
        modes); None where the orbit's point has no defined normal.
    errors : ndarray, shape (K,), float64, optional
        Residual ``|M y - mu y|`` of each eigenpair on its block (unit ``y``), dimensionless:
        rounding only, the matrix being the monodromy itself.
    """

    multipliers: np.ndarray
    parities: list[str | None]
    flows: int
    slide: np.ndarray | None = None
    errors: np.ndarray | None = None

    def quasi_neutral(self) -> np.ndarray:
        """Which multiplier belongs to the beads' slide along the loop, shape (K,), bool: of
        those whose eigenvector overlaps the slide above
        :data:`tiloop.dynamics.spectrum.SLIDE_OVERLAP`, the one nearest 1 (the slide is
        quasi-neutral; a non-normal monodromy can tilt another eigenvector towards it, as the
        growing one, 3.43, of the swing at B = 20000, RPY, at some points of the orbit)."""
        flags = np.zeros(len(self.multipliers), dtype=bool)
        if self.slide is None:
            return flags
        candidates = np.flatnonzero(self.slide > SLIDE_OVERLAP)
        if len(candidates):
            nearest = np.argmin(np.abs(np.abs(self.multipliers[candidates]) - 1.0))
            flags[candidates[nearest]] = True
        return flags

    def leading_index(self) -> int:
        """Index of the multiplier of largest modulus that is not the beads' slide."""
        candidates = np.flatnonzero(~self.quasi_neutral())
        return int(candidates[0]) if len(candidates) else 0

    def table(self, count: int = 8) -> list[dict]:
        """The first ``count`` multipliers as ``{"abs", "arg", "parity"}`` (arg in rad)."""
        return [
            {"abs": float(abs(m)), "arg": float(np.angle(m)), "parity": p}
            for m, p in zip(self.multipliers[:count], self.parities[:count], strict=True)
        ]

    def rows(self, count: int = 8) -> list[dict]:
        """:meth:`table` with ``slide`` (true for the beads' quasi-neutral slide) and
        ``error`` (the Arnoldi residual, NaN where unknown)."""
        flags = self.quasi_neutral()
        errors = self.errors if self.errors is not None else np.full(len(flags), np.nan)
        return [
            {**row, "slide": bool(q), "error": float(e)}
            for row, q, e in zip(self.table(count), flags[:count], errors[:count], strict=True)
        ]


def monodromy(
    system: System,
    orbit: PeriodicOrbit,
    flow: FlowMap | None = None,
    steps: int | None = None,
) -> np.ndarray:
    """The monodromy matrix of ``orbit``, the turn removed: ``M = R_z(-theta) Phi(T)``, with
    ``Phi`` the orbit's own (``orbit.flow_jacobian``, from its Newton shooting) or of the
    variational equations at its point (:func:`tiloop.dynamics.variational.variational`).

    Parameters
    ----------
    system : System
    orbit : PeriodicOrbit
    flow : FlowMap, optional
    steps : int, optional
        Steps of the variational equations (their default where None).

    Returns
    -------
    ndarray, shape (3N, 3N), float64, dimensionless
    """
    phi = orbit.flow_jacobian
    if phi is None or steps is not None:
        phi = variational(system, orbit.positions, orbit.period, flow, steps).phi
    back = np.kron(np.eye(len(orbit.positions)), turn_matrix(-orbit.turn))
    return back @ phi


def floquet(
    system: System,
    orbit: PeriodicOrbit,
    count: int = 12,
    flow: FlowMap | None = None,
    matrix: np.ndarray | None = None,
) -> Floquet:
    """The leading Floquet multipliers of ``orbit``, rigid and phase multipliers removed.

    The multiplier of the beads' slide along the loop (near 1: exactly neutral for a
    continuous ring) is identified by the overlap of its eigenvector with the slide direction
    (:attr:`Floquet.slide`, :meth:`Floquet.quasi_neutral`), as
    :meth:`tiloop.dynamics.spectrum.Spectrum.quasi_neutral` does for eigenvalues; it stays in
    the list, flagged.

    Parameters
    ----------
    system : System
    orbit : PeriodicOrbit
    count : int
        Multipliers wanted.
    flow : FlowMap, optional
        The flow maps that give the orbit's path (for :func:`monodromy`).
    matrix : ndarray, shape (3N, 3N), float64, optional
        The monodromy matrix, the turn removed (default :func:`monodromy` of the orbit).
    """
    x0 = orbit.positions
    flows = 0
    if matrix is None:
        flow = flow or FlowMap(system)
        before = flow.maps
        matrix = monodromy(system, orbit, flow)
        flows = flow.maps - before
    phase = shape_velocity(system, x0)
    cols = [rigid_basis(x0)]
    if np.linalg.norm(phase) > 1e-12:
        cols.append((phase / np.linalg.norm(phase))[:, None])
    q = sla.null_space(np.concatenate(cols, axis=1).T)
    turning = abs(orbit.turn) > TURN_FREE  # a mirror plane commutes with no turn about z
    mirrors = [] if turning else symmetry.commuting(symmetry.mirror_planes(x0))[:1]
    values, vectors, errors, parities = [], [], [], []
    for basis, signs in symmetry.symmetry_blocks(q, mirrors):
        # M maps the rigid and phase modes into themselves: on the quotient its eigenvalues are
        # those of the block's compression
        w, y = np.linalg.eig(basis.T @ matrix @ basis)
        y = y / np.linalg.norm(y, axis=0)
        full = basis @ y
        values.append(w)
        vectors.append(full)
        errors.append(np.linalg.norm(basis.T @ (matrix @ full) - y * w, axis=0))
        word = None if not signs else ("symmetric" if signs[0] > 0 else "antisymmetric")
        parities += [word] * len(w)
    w = np.concatenate(values)
    v = np.concatenate(vectors, axis=1)
    order = np.argsort(-np.abs(w), kind="stable")[:count]
    slide = np.cross(shape_normal(x0), x0 - x0.mean(axis=0)).ravel()
    slide = q @ (q.T @ slide)  # its part outside the rigid and phase modes
    length = float(np.linalg.norm(slide))
    overlap = None
    if length > 1e-9 * float(np.abs(x0).max()):
        overlap = np.abs(slide @ v[:, order].conj()) / (
            length * np.linalg.norm(v[:, order], axis=0)
        )
    return Floquet(
        w[order],
        [parities[k] for k in order],
        flows,
        slide=overlap,
        errors=np.concatenate(errors)[order],
    )
