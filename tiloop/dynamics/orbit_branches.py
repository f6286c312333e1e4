"""The loop's periodic orbits as a continuation problem in B
(:mod:`tiloop.dynamics.continuation`): rocking, swinging, flapping followed as branches, with
their Floquet multipliers.

An orbit of period ``T`` that drifts at ``v`` and turns at ``omega`` about the vertical is a
zero of

``G(u, p) = [phi_T(x0) - R_z(omega T) (x0 - c0) - c0 - v T - sigma s(x0);  c0;
g_ref . (x0 - x_ref);  f_ref . (x0 - x_ref);  s_ref . (x0 - x_ref)]``

with ``u = (x0, T / T_SCALE, v, omega, sigma)`` (3N + 6 unknowns: a point of the orbit [d],
the period [tau_b] scaled, the drift velocity [d / tau_b], the turning rate [1 / tau_b], the
slide per period [rad]), ``c0`` the centre of ``x0``, ``x_ref`` the branch's reference point,
``g_ref`` its turn about the vertical, ``f_ref`` its shape velocity (the no-turn and section
conditions of :func:`tiloop.dynamics.orbit.shoot`), ``s`` the beads' slide along the loop with
its phase condition and unfolding ``sigma`` as for the steady states
(:mod:`tiloop.dynamics.branches`: the slide's multiplier is 1 to about 1e-9), and
``p = ln B``. Its exact derivatives come from one
integration of the variational equations (:func:`tiloop.dynamics.variational.variational`):
``d phi_T / d x0`` and, forced by ``dF/dp = -F_el``, ``d phi_T / dp``. The stability of a
point is its Floquet multipliers (:func:`tiloop.dynamics.floquet.floquet` of that monodromy),
per parity block about a mirror plane of ``x0`` where it has one, the slide left out.

:func:`hopf_start` is the branch switch at a Hopf point of a steady branch: the point
``x0 = r_c + eps Re(q)`` (``q`` the critical eigenvector, its largest bead displacement
``eps``), ``T = 2 pi / omega_H``, the steady state's drift and turn, and the tangent along
``Re(q)``: Newton in the hyperplane normal to it finds the small orbit at whichever side of
``B_c`` it lives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tiloop.analysis.observables import polar_angle
from tiloop.dynamics import floquet as fl
from tiloop.dynamics import symmetry
from tiloop.dynamics.branches import ELASTIC, SteadyStates, elasto_gravitation
from tiloop.dynamics.continuation import POOLED, Problem
from tiloop.dynamics.critical import system_at
from tiloop.dynamics.equilibrium import rotation_generator
from tiloop.dynamics.flow import FlowError, FlowMap
from tiloop.dynamics.integrate import Schedule
from tiloop.dynamics.orbit import PeriodicOrbit, shape_velocity, turn_matrix
from tiloop.dynamics.variational import Variation, variational
from tiloop.model import forces as F
from tiloop.model.scene import Scene
from tiloop.model.system import System

T_SCALE = 100.0
"""The period's scale in ``u`` [tau_b]: the unknown is ``T / T_SCALE``, of the size of the bead
positions' changes along a branch."""

SCHEDULE_REACH = 1e-2
"""Largest bead displacement [d], and change of ``ln B``, from the start where the flow maps'
steps were recorded at which they are replayed (:class:`tiloop.dynamics.integrate.Schedule`):
Newton's corrections of one point stay within it, on one smooth map; the next point's
predictor leaves it and records anew."""


def elastic_force_derivative(system: System, r: np.ndarray) -> np.ndarray:
    """``B dF/dB = -F_el(r)`` at shape ``r`` (N, 3) [d], shape (N, 3) [G/N]: the elastic
    forces scale with ``1 / B`` (:data:`tiloop.dynamics.branches.ELASTIC`), the mobility not
    at all."""
    elastic = [force for force in system.forces if force.effect in ELASTIC]
    if not elastic:
        return np.zeros_like(r)
    return -F.total(elastic, r)


@dataclass
class PeriodicOrbits:
    """The periodic orbits of ``scene`` in B, as :class:`Problem` callables.

    Parameters
    ----------
    scene : Scene
    reference : ndarray, shape (N, 3), float64 [d]
        The point of the phase conditions (a start of the branch).
    b : float
        The B at which the reference's shape velocity (the section's normal) is taken.
    """

    scene: Scene
    reference: np.ndarray
    b: float
    _systems: dict[float, tuple[System, FlowMap]] = field(default_factory=dict, repr=False)
    _maps: dict[tuple[bytes, float], Variation] = field(default_factory=dict, repr=False)
    _schedule: Schedule = field(default_factory=Schedule, repr=False)
    _recorded_at: tuple[np.ndarray, float] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        r = np.array(self.reference, dtype=np.float64).reshape(-1, 3)
        self.reference = r - r.mean(axis=0)
        g = rotation_generator(self.reference).ravel()
        self._turn = g / np.linalg.norm(g)
        s = symmetry.slide(self.reference).ravel()
        self._slide = s / np.linalg.norm(s)
        f = shape_velocity(self.system(math.log(self.b)), self.reference)
        self._section = f / max(np.linalg.norm(f), 1e-300)

    @property
    def beads(self) -> int:
        """N."""
        return len(self.reference)

    def system(self, p: float) -> System:
        """The scene's system at ``B = exp(p)`` (the last few kept, one mobility shared)."""
        return self._at(p)[0]

    def _at(self, p: float) -> tuple[System, FlowMap]:
        if p not in self._systems:
            shared = next(iter(self._systems.values()))[0].mobility if self._systems else None
            if len(self._systems) > 4:
                self._systems.pop(next(iter(self._systems)))
            system = system_at(self.scene, elasto_gravitation(p), shared)
            self._systems[p] = (system, FlowMap(system))
        return self._systems[p]

    def pack(
        self, x0: np.ndarray, period: float, velocity: np.ndarray, omega: float, slide: float = 0.0
    ) -> np.ndarray:
        """``u`` of a point (N, 3) [d], the period [tau_b], drift velocity (3,) [d / tau_b],
        turning rate [1 / tau_b] and slide per period [rad]."""
        return np.concatenate(
            [np.ravel(x0), [period / T_SCALE], np.ravel(velocity), [omega, slide]]
        )

    def unpack(self, u: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, float]:
        """``(x0 (N, 3) [d], T [tau_b], v (3,) [d / tau_b], omega [1 / tau_b])`` of ``u``."""
        n3 = 3 * self.beads
        return u[:n3].reshape(-1, 3), float(u[n3]) * T_SCALE, u[n3 + 1 : n3 + 4], float(u[n3 + 4])

    def _plan(self, x0: np.ndarray, p: float) -> Schedule:
        """The steps of the maps from ``x0`` at ``p``: those recorded within
        :data:`SCHEDULE_REACH`, else an empty schedule that the coming map records."""
        if self._recorded_at is not None and self._schedule.recorded:
            x_rec, p_rec = self._recorded_at
            if np.abs(x0 - x_rec).max() <= SCHEDULE_REACH and abs(p - p_rec) <= SCHEDULE_REACH:
                return self._schedule
        self._schedule, self._recorded_at = Schedule(), (np.array(x0, dtype=np.float64), p)
        return self._schedule

    def _map(self, u: np.ndarray, p: float) -> Variation | None:
        """``phi_T(x0)``, ``[d phi_T / d x0 | d phi_T / dp]`` and the path over the period, one
        variational integration (kept for the point's other calls); None where the flow map
        fails."""
        key = (u.tobytes(), float(p))
        if key not in self._maps:
            x0, period, _, _ = self.unpack(u)
            if not period > 0:
                return None
            system, flow = self._at(p)
            try:
                found = variational(
                    system,
                    x0,
                    period,
                    flow,
                    forcing=lambda x: elastic_force_derivative(system, x),
                    schedule=self._plan(x0, p),
                )
            except (FlowError, ValueError, FloatingPointError, np.linalg.LinAlgError):
                return None
            if len(self._maps) > 4:
                self._maps.pop(next(iter(self._maps)))
            self._maps[key] = found
        return self._maps[key]

    def residual(self, u: np.ndarray, p: float) -> np.ndarray:
        """``G(u, p)``, shape (3N + 6,) [d]; NaN where the flow map fails."""
        found = self._map(u, p)
        if found is None:
            return np.full(len(u), np.nan)
        x0, period, velocity, omega = self.unpack(u)
        c = x0.mean(axis=0)
        turned = (x0 - c) @ turn_matrix(omega * period).T
        sigma = float(u[-1])
        closure = found.end - turned - c - velocity * period - sigma * symmetry.slide(x0)
        dx = (x0 - self.reference).ravel()
        phases = [self._turn @ dx, self._section @ dx, self._slide @ dx]
        return np.concatenate([closure.ravel(), c, phases])

    def jacobian(self, u: np.ndarray, p: float) -> np.ndarray:
        """``G_u``, shape (3N + 6, 3N + 6)."""
        found = self._map(u, p)
        if found is None:
            return np.full((len(u), len(u)), np.nan)
        end, phi = found.end, found.phi
        x0, period, velocity, omega = self.unpack(u)
        n, n3 = self.beads, 3 * self.beads
        system = self.system(p)
        turned = (x0 - x0.mean(axis=0)) @ turn_matrix(omega * period).T
        centring = np.kron(np.full((n, n), 1.0 / n), np.eye(3))
        rotate = np.kron(np.eye(n), turn_matrix(omega * period))
        g = rotation_generator(turned).ravel()
        m = np.zeros((n3 + 6, n3 + 6))
        m[:n3, :n3] = (
            phi[:, :n3]
            - rotate @ (np.eye(n3) - centring)
            - centring
            - float(u[-1]) * symmetry.slide_operator(n)
        )
        v_end = system.mobility.velocities(end, system.total_forces(end)).ravel()
        m[:n3, n3] = T_SCALE * (v_end - np.tile(velocity, n) - omega * g)
        m[:n3, n3 + 1 : n3 + 4] = -period * np.tile(np.eye(3), (n, 1))
        m[:n3, n3 + 4] = -period * g
        m[:n3, n3 + 5] = -symmetry.slide(x0).ravel()
        m[n3 : n3 + 3, :n3] = np.tile(np.eye(3), n) / n
        m[n3 + 3, :n3], m[n3 + 4, :n3], m[n3 + 5, :n3] = self._turn, self._section, self._slide
        return m

    def parameter_derivative(self, u: np.ndarray, p: float) -> np.ndarray:
        """``G_p = d phi_T / dp`` in the closure rows, shape (3N + 6,) [d]."""
        found = self._map(u, p)
        if found is None:
            return np.full(len(u), np.nan)
        out = np.zeros(len(u))
        out[: 3 * self.beads] = found.phi[:, -1]
        return out

    def orbit(self, u: np.ndarray, p: float) -> PeriodicOrbit:
        """The point as a :class:`~tiloop.dynamics.orbit.PeriodicOrbit` with its
        ``flow_jacobian``."""
        found = self._map(u, p)
        x0, period, velocity, omega = self.unpack(u)
        closure = float(np.abs(self.residual(u, p)[: 3 * self.beads]).max())
        return PeriodicOrbit(
            positions=x0 - x0.mean(axis=0),
            period=period,
            drift=velocity * period,
            turn=omega * period,
            residual=closure,
            iterations=0,
            flows=0,
            cpu_seconds=0.0,
            flow_jacobian=None if found is None else found.phi[:, : 3 * self.beads],
        )

    def stability(self, u: np.ndarray, p: float) -> dict[str, np.ndarray]:
        """Floquet multipliers per parity block (``symmetric``, ``antisymmetric`` about the
        point's mirror plane, or :data:`~tiloop.dynamics.continuation.POOLED`), the rigid and
        phase multipliers removed and the slide left out."""
        found = fl.floquet(self.system(p), self.orbit(u, p), count=3 * self.beads)
        keep = ~found.quasi_neutral()
        blocks: dict[str, list[complex]] = {}
        for value, parity, kept in zip(found.multipliers, found.parities, keep, strict=True):
            if kept:
                blocks.setdefault(parity or POOLED, []).append(complex(value))
        return {k: np.array(v, dtype=np.complex128) for k, v in blocks.items()}

    def observables(self, u: np.ndarray, p: float) -> dict[str, float]:
        """``B``; ``period`` [tau_b]; ``v_z``, ``v_h`` [d / tau_b]; ``omega`` [1 / tau_b];
        ``theta`` (the polar angle's time average over the orbit) and ``theta_range``
        [degrees]; ``amplitude``, the root mean square over the period of the beads' distance
        from the orbit's mean shape [d]. Taken on the path of the point's variational
        integration (its stage times, averaged with the method's quadrature weights): no
        further flow map."""
        x0, period, velocity, omega = self.unpack(u)
        theta = theta_range = amplitude = math.nan
        found = self._map(u, p)
        if found is not None:
            shapes = found.path - found.path.mean(axis=1, keepdims=True)
            undo = np.array([turn_matrix(-omega * t) for t in found.times])
            shapes = np.einsum("sij,snj->sni", undo, shapes)
            w = found.weights / found.weights.sum()
            angles = np.array([polar_angle(s) for s in shapes])
            theta, theta_range = float(w @ angles), float(angles.max() - angles.min())
            mean_shape = np.einsum("s,sni->ni", w, shapes)
            spread = np.mean(np.sum((shapes - mean_shape) ** 2, axis=2), axis=1)
            amplitude = float(np.sqrt(w @ spread))
        return {
            "B": elasto_gravitation(p),
            "period": period,
            "v_z": float(velocity[2]),
            "v_h": float(math.hypot(velocity[0], velocity[1])),
            "omega": omega,
            "theta": theta,
            "theta_range": theta_range,
            "amplitude": amplitude,
            "slide": float(u[-1]),
        }

    def problem(self) -> Problem:
        """The continuation problem of these orbits."""
        return Problem.of(self)


HOPF_AMPLITUDE = 0.02
"""Largest bead displacement [d] of the first orbit guessed at a Hopf point."""


def hopf_start(
    steady: SteadyStates, u_c: np.ndarray, p_c: float, frequency: float, eps: float = HOPF_AMPLITUDE
) -> tuple[PeriodicOrbits, np.ndarray, np.ndarray]:
    """The orbit problem, the guess ``u`` and the tangent ``(du, dp)`` of the branch of
    periodic orbits born at a Hopf point of a steady branch.

    Parameters
    ----------
    steady : SteadyStates
        The steady branch's problem.
    u_c : ndarray, shape (3N + 5,), float64
        The steady state at the Hopf point.
    p_c : float
        ``ln B`` there.
    frequency : float [1 / tau_b]
        ``Im lambda`` of the crossing pair.
    eps : float [d]
        Largest bead displacement of the guess.
    """
    r_c, velocity, omega = steady.unpack(u_c)
    found = steady.spectrum(u_c, p_c)
    k = int(np.argmin(np.abs(found.eigenvalues - 1j * abs(frequency))))
    mode = found.vectors[:, k]
    mode = mode * np.exp(-1j * np.angle(mode[np.argmax(np.abs(mode))]))  # largest part real
    shift = np.real(mode).reshape(-1, 3)
    shift = shift - shift.mean(axis=0)
    shift /= np.abs(shift).max()
    x0 = r_c + eps * shift
    orbits = PeriodicOrbits(steady.scene, x0, elasto_gravitation(p_c))
    u = orbits.pack(x0, 2.0 * math.pi / abs(frequency), velocity, omega)
    tangent = np.zeros(len(u) + 1)
    tangent[: shift.size] = shift.ravel() / np.linalg.norm(shift)
    return orbits, u, tangent
