"""The loop's relative equilibria as a continuation problem in B
(:mod:`tiloop.dynamics.continuation`).

A relative equilibrium (:mod:`tiloop.dynamics.equilibrium`) is a zero of

``G(u, p) = [v(r; B) - U - omega g(r) - sigma s(r);  r_cm;  g(r_ref) . (r - r_ref);
s(r_ref) . (r - r_ref)]``

with ``u = (r, U, omega, sigma)`` (3N + 5 unknowns: the bead positions [d], the translation
velocity [d / tau_b], the rotation rate about the vertical [1 / tau_b], the slide rate
[1 / tau_b]), ``g(r) = e_z x (r - r_cm)`` the turn about the vertical, ``s(r)`` the
beads' slide along the loop (:func:`tiloop.dynamics.symmetry.slide`: each bead moved along
the chain) and ``r_ref`` the branch's first shape. The phase conditions fix the
turn the dynamics is invariant under and the slide, a symmetry of the continuous ring that the
beads' discreteness breaks only at the level of 1e-8 / tau_b: its eigenvalue crosses zero here
and there along a branch (on the vertical branch without lubrication near B = 8256), where the
continuation would otherwise wander off along it. ``sigma`` is the unfolding of that phase
condition: zero for a continuous ring, and of the size of the slide's eigenvalue times the
slide's offset from the nearest discrete equilibrium for the beads (reported as the observable
``slide``). The parameter is ``p = ln B``: B spans decades, and ``dG/dp = B dv/dB =
-mu(r) F_el(r)`` exactly, ``F_el`` the elastic forces (stretching and
bending), the ones that depend on B: both scale with the bending stiffness ``A = N^3 / B``
(the spring constant is ``k = 16 A / l0``), gravity and contact do not. Translating
(vertical, tilted) and rotating (frozen rotating) states are zeros of the same system,
``omega = 0`` on a mirror-symmetric shape: the rotating states branch off the translating ones
where a real eigenvalue antisymmetric about the mirror crosses zero.

``G_u`` is the bordered matrix of :func:`tiloop.dynamics.equilibrium.solve` with the exact
Jacobian of the velocities (:func:`tiloop.dynamics.jacobian.jacobian`). A point's stability is
the co-moving spectrum with the rigid modes removed (:func:`tiloop.dynamics.spectrum.spectrum`)
per parity block about the shape's mirror plane (``symmetric``, ``antisymmetric``; ``all`` for a
shape without one), the beads' quasi-neutral slide along the loop left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tiloop.analysis.observables import polar_angle
from tiloop.dynamics import jacobian as jac
from tiloop.dynamics import spectrum as sp
from tiloop.dynamics import symmetry
from tiloop.dynamics.continuation import POOLED, Problem
from tiloop.dynamics.critical import system_at
from tiloop.dynamics.equilibrium import rotation_generator, rotation_matrix
from tiloop.model import forces as F
from tiloop.model.scene import Scene
from tiloop.model.system import System


def parameter(b: float) -> float:
    """``p = ln B`` of an elasto-gravitation number ``b`` (dimensionless, positive)."""
    if not b > 0:
        raise ValueError(f"B must be positive, got {b}")
    return math.log(b)


def elasto_gravitation(p: float) -> float:
    """``B = exp(p)``, the elasto-gravitation number of the continuation parameter ``p``."""
    return math.exp(p)


@dataclass
class SteadyStates:
    """The relative equilibria of ``scene`` in B, as :class:`Problem` callables.

    Parameters
    ----------
    scene : Scene
        Its B is replaced by ``exp(p)`` at each point; everything else is kept.
    reference : ndarray, shape (N, 3), float64 [d]
        The shape of the turn's phase condition (a start of the branch), centred here.

    Examples
    --------
    >>> from tiloop.model.scene import parse
    >>> from tiloop.model.fibre import ring
    >>> scene = parse({"fibre": {"beads": 6, "B": 100.0}, "hydrodynamics": {"model": "rpy"},
    ...                "run": {"t_end": 1.0}})
    >>> states = SteadyStates(scene, ring(6, 1.01))
    >>> u = states.pack(ring(6, 1.01), np.array([0.0, 0.0, -1.0]), 0.0)
    >>> states.residual(u, parameter(100.0)).shape
    (23,)
    """

    scene: Scene
    reference: np.ndarray
    _systems: dict[float, System] = field(default_factory=dict, init=False, repr=False)
    _jacobians: dict[tuple[bytes, float], np.ndarray] = field(
        default_factory=dict, init=False, repr=False
    )

    def __post_init__(self) -> None:
        r = np.array(self.reference, dtype=np.float64).reshape(-1, 3)
        if len(r) != self.scene.fibre.beads:
            raise ValueError(f"reference: {len(r)} beads, the scene has {self.scene.fibre.beads}")
        self.reference = r - r.mean(axis=0)
        self._phase = rotation_generator(self.reference).ravel()
        self._slide_phase = symmetry.slide(self.reference).ravel()

    @property
    def beads(self) -> int:
        """N."""
        return len(self.reference)

    def system(self, p: float) -> System:
        """The scene's system at ``B = exp(p)``, all of them sharing one mobility (the last
        few kept)."""
        if p not in self._systems:
            shared = next(iter(self._systems.values())).mobility if self._systems else None
            if len(self._systems) > 8:
                self._systems.pop(next(iter(self._systems)))
            self._systems[p] = system_at(self.scene, elasto_gravitation(p), shared)
        return self._systems[p]

    def pack(
        self, r: np.ndarray, velocity: np.ndarray, omega: float, slide: float = 0.0
    ) -> np.ndarray:
        """``u = (r, U, omega, sigma)``, shape (3N + 5,), from positions (N, 3) [d], the
        velocity (3,) [d / tau_b], the rotation rate and the slide rate [1 / tau_b]."""
        return np.concatenate([np.ravel(r), np.ravel(velocity), [float(omega), float(slide)]])

    def unpack(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(r (N, 3) [d], U (3,) [d / tau_b], omega [1 / tau_b])`` of ``u``."""
        n3 = 3 * self.beads
        return u[:n3].reshape(-1, 3), u[n3 : n3 + 3], float(u[n3 + 3])

    def slide(self, u: np.ndarray) -> float:
        """``sigma`` [1 / tau_b] of ``u``."""
        return float(u[3 * self.beads + 4])

    def residual(self, u: np.ndarray, p: float) -> np.ndarray:
        """``G(u, p)``, shape (3N + 4,): velocities [d / tau_b], centre [d], phase [d^2]; NaN
        where the model is undefined at ``u``'s shape (a bond beyond its FENE range,
        overlapping spheres), which the continuation takes as a failed step."""
        r, velocity, omega = self.unpack(u)
        system = self.system(p)
        try:
            v = system.mobility.velocities(r, system.total_forces(r))
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            return np.full(len(u), np.nan)
        sigma = self.slide(u)
        moving = v - velocity - omega * rotation_generator(r) - sigma * symmetry.slide(r)
        dr = (r - self.reference).ravel()
        return np.concatenate(
            [moving.ravel(), r.mean(axis=0), [self._phase @ dr], [self._slide_phase @ dr]]
        )

    def velocity_jacobian(self, u: np.ndarray, p: float) -> np.ndarray:
        """The exact Jacobian of the bead velocities at ``u``'s shape, shape (3N, 3N)
        [1 / tau_b] (kept for the point's other calls)."""
        key = (u[: 3 * self.beads].tobytes(), float(p))
        if key not in self._jacobians:
            if len(self._jacobians) > 4:
                self._jacobians.pop(next(iter(self._jacobians)))
            r = self.unpack(u)[0]
            self._jacobians[key] = jac.jacobian(self.system(p), r, check=False).matrix
        return self._jacobians[key]

    def jacobian(self, u: np.ndarray, p: float) -> np.ndarray:
        """``G_u``, shape (3N + 5, 3N + 5)."""
        r, _, omega = self.unpack(u)
        n, n3 = self.beads, 3 * self.beads
        m = np.zeros((n3 + 5, n3 + 5))
        m[:n3, :n3] = (
            self.velocity_jacobian(u, p)
            - omega * rotation_matrix(r)
            - self.slide(u) * symmetry.slide_operator(n)
        )
        m[:n3, n3 : n3 + 3] = -np.tile(np.eye(3), (n, 1))
        m[:n3, n3 + 3] = -rotation_generator(r).ravel()
        m[:n3, n3 + 4] = -symmetry.slide(r).ravel()
        m[n3 : n3 + 3, :n3] = np.tile(np.eye(3), n) / n
        m[n3 + 3, :n3] = self._phase
        m[n3 + 4, :n3] = self._slide_phase
        return m

    def parameter_derivative(self, u: np.ndarray, p: float) -> np.ndarray:
        """``G_p = B dG/dB``, shape (3N + 4,): ``-mu(r) F_el(r)`` in the velocity rows."""
        r = self.unpack(u)[0]
        system = self.system(p)
        elastic = [force for force in system.forces if force.effect in ELASTIC]
        out = np.zeros(3 * self.beads + 5)
        if elastic:
            out[: 3 * self.beads] = -system.mobility.velocities(r, F.total(elastic, r)).ravel()
        return out

    def spectrum(self, u: np.ndarray, p: float) -> sp.Spectrum:
        """The co-moving spectrum at ``u`` (:func:`tiloop.dynamics.spectrum.spectrum`)."""
        r, _, omega = self.unpack(u)
        return sp.spectrum(self.velocity_jacobian(u, p), r, omega if abs(omega) > ROTATING else 0.0)

    def stability(self, u: np.ndarray, p: float) -> dict[str, np.ndarray]:
        """Eigenvalues [1 / tau_b] per block, the slide left out: ``symmetric`` (even about
        every mirror plane of the shape), ``antisymmetric`` (odd about one at least), or
        :data:`~tiloop.dynamics.continuation.POOLED` for a shape without a mirror plane."""
        found = self.spectrum(u, p)
        keep = ~found.quasi_neutral()
        blocks: dict[str, list[complex]] = {}
        for value, signs, kept in zip(found.eigenvalues, found.signs, keep, strict=True):
            if kept:
                name = POOLED if not signs else "symmetric" if min(signs) > 0 else "antisymmetric"
                blocks.setdefault(name, []).append(complex(value))
        return {k: np.array(v, dtype=np.complex128) for k, v in blocks.items()}

    def observables(self, u: np.ndarray, p: float) -> dict[str, float]:
        """``B``, ``theta`` [degrees], ``v_z``, ``v_h`` [d / tau_b], ``omega`` [1 / tau_b], the
        rotation period ``period`` [tau_b] (NaN for a translating state) and the slide rate
        ``slide`` [1 / tau_b]."""
        r, velocity, omega = self.unpack(u)
        return {
            "B": elasto_gravitation(p),
            "theta": polar_angle(r),
            "v_z": float(velocity[2]),
            "v_h": float(math.hypot(velocity[0], velocity[1])),
            "omega": omega,
            "period": 2.0 * math.pi / abs(omega) if abs(omega) > ROTATING else math.nan,
            "slide": self.slide(u),
        }

    def problem(self) -> Problem:
        """The continuation problem of these states."""
        return Problem.of(self)


ELASTIC = ("stretching", "bending")
"""Effects whose forces scale with ``A = N^3 / B`` (the fibre's bending stiffness and spring
constant, :class:`tiloop.model.fibre.Fibre`)."""

ROTATING = 1e-7
"""``|omega|`` [1 / tau_b] above which a point of a branch counts as rotating (as
:data:`tiloop.dynamics.equilibrium.ROTATION_TOL`)."""
