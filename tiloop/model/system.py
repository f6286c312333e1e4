"""The only place that reads a scene's model choices: builds Forces, one Mobility, initial shape.

The equation of motion (docs/model.md: overdamped Stokes flow, torque-free beads) is
``dr_i/dt = sum_j mu_ij(r) . F_j(r)``. The restarted scipy methods use the Jacobian
``mu(r) . dF/dr`` (the mobility's own derivative left out: it changes the Newton iteration, not
the solution); the default integrator keeps one mobility per step, linearized
(:class:`FrozenMobility`), whose Jacobian is exact.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tiloop.model import forces as F
from tiloop.model.hydro import Mobility, mobility
from tiloop.model.scene import Scene


@dataclass
class Failure:
    """Why the right-hand side could not be evaluated at some time."""

    time: float
    cause: str


@dataclass(frozen=True)
class FrozenMobility:
    """The mobility of one configuration ``y_p``, linearized for the configurations near it.

    Over one integration step the velocities are ``v(y) = mu(y_p) F(y) + C (y - y_p)`` with
    ``C = (d mu / d r) . F`` at ``y_p`` (the mobility's configuration derivative contracted with
    the forces; None where the model neglects it). The stiffness of the bonds is in ``F``, and
    the mobility changes on the slow time scale of the shape: one mobility per step keeps the
    order of the step (the error is of the size of ``|y - y_p|^2``). ``C`` is taken for the
    non-bonded pairs only (:meth:`System.freeze`): a bonded pair's gap is held by its spring,
    whose own stiffness is in ``dF/dr``, while two non-bonded beads pushed together close
    without limit.

    Attributes
    ----------
    positions : ndarray, shape (3N,), float64 [d]
        ``y_p``.
    matrix : ndarray, shape (3N, 3N), float64 [1 / (pi eta d)]
        ``mu(y_p)``.
    derivative : ndarray, shape (3N, 3N), float64 [1 / tau_b], or None
        ``C``.
    forces : ndarray, shape (3N,), float64 [G/N]
        ``F(y_p)``, which the step's first Newton iteration needs again.
    """

    positions: np.ndarray
    matrix: np.ndarray
    derivative: np.ndarray | None
    forces: np.ndarray

    def velocities(self, y: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """``mu_p F + C (y - y_p)`` for state ``y`` (3N,) [d] and forces (3N,) [G/N]."""
        v = self.matrix @ forces
        if self.derivative is not None:
            v += self.derivative @ (y - self.positions)
        return v

    def jacobian(self, force_jacobian: np.ndarray) -> np.ndarray:
        """``mu_p dF/dr + C`` for ``dF/dr`` of shape (3N, 3N) [G/(N d)]."""
        jac = self.matrix @ force_jacobian
        if self.derivative is not None:
            jac += self.derivative
        return jac


@dataclass
class System:
    """N beads, a list of forces and one mobility.

    Attributes
    ----------
    n_beads : int
    closed : bool
    forces : list of Force
    mobility : Mobility
    last_failure : Failure or None
        Set when the right-hand side met a state outside the model (FENE range, NaN); the
        integrator then rejects the step, and reports this if it has to give up.
    non_bonded : ndarray, shape (M, 2), int32
        The bead pairs not joined by a bond.
    contact_range : float [d]
        The largest surface gap below which a force holds non-bonded beads apart (the
        forces' ``contact_range``); 0 when none does, and lubrication alone lets pressed pairs
        close without limit.
    """

    n_beads: int
    closed: bool
    forces: list[F.Force]
    mobility: Mobility
    last_failure: Failure | None = field(default=None)
    rhs_evaluations: int = 0
    jacobian_evaluations: int = 0
    non_bonded: np.ndarray = field(init=False, repr=False)
    contact_range: float = field(init=False)

    def __post_init__(self) -> None:
        self.non_bonded = F.non_bonded(self.n_beads, self.closed)
        self.contact_range = max((f.contact_range for f in self.forces), default=0.0)

    def total_forces(self, r: np.ndarray) -> np.ndarray:
        """Sum of all forces, shape (N, 3), float64 [G/N] (:func:`tiloop.model.forces.total`)."""
        return F.total(self.forces, r)

    def total_jacobian(self, r: np.ndarray) -> np.ndarray:
        """Sum of all force Jacobians dF/dr, shape (3N, 3N), float64 [G/(N d)]
        (:func:`tiloop.model.forces.total_jacobian`)."""
        return F.total_jacobian(self.forces, r)

    def energy(self, r: np.ndarray) -> float:
        """Total potential energy [(G/N) d]."""
        return float(sum(f.energy(r) for f in self.forces))

    def margins(self, y: np.ndarray) -> np.ndarray:
        """Distances to the edges of the forces' domains (:meth:`tiloop.model.forces.Force.margins`)
        at state ``y`` (3N,) [d], all forces' elements in one array, shape (K,) [d]; empty when
        no force has a domain."""
        r = y.reshape(self.n_beads, 3)
        parts = [m for m in (f.margins(r) for f in self.forces) if m is not None]
        return np.concatenate(parts) if parts else np.zeros(0)

    def _guarded(self, t: float, y: np.ndarray, evaluate: Callable, failed: Callable) -> Any:
        """``evaluate(r)`` for the beads of state ``y``, or ``failed()`` where the model is
        undefined there (a non-finite position, the FENE range, overlapping spheres in the
        multipole method, a singular matrix), :attr:`last_failure` then saying why."""
        r = y.reshape(self.n_beads, 3)
        try:
            if not np.all(np.isfinite(r)):
                raise FloatingPointError("non-finite bead position")
            return evaluate(r)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            self.last_failure = Failure(float(t), str(exc))
            return failed()

    def _undefined_velocities(self) -> np.ndarray:
        """NaN velocities (3N,): the solver rejects the step."""
        return np.full(3 * self.n_beads, np.nan)

    def _undefined_jacobian(self) -> np.ndarray:
        """A zero Jacobian (3N, 3N) for a state where the model is undefined."""
        return np.zeros((3 * self.n_beads, 3 * self.n_beads))

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """Bead velocities as a flat array, shape (3N,) [d / tau_b]; NaN where undefined."""
        self.rhs_evaluations += 1

        def velocities(r: np.ndarray) -> np.ndarray:
            v = self.mobility.velocities(r, self.total_forces(r)).ravel()
            if not np.all(np.isfinite(v)):
                raise FloatingPointError("non-finite velocity from the mobility")
            return v

        return self._guarded(t, y, velocities, self._undefined_velocities)

    def elastic_jacobian(self, t: float, y: np.ndarray) -> np.ndarray:
        """``mu(r) . dF/dr``, shape (3N, 3N) [1 / tau_b]: the part of the motion's Jacobian the
        forces carry (the stiff one), the mobility held at ``r``; zero where undefined. The
        whole Jacobian, with the mobility's change, is
        :func:`tiloop.dynamics.jacobian.jacobian`; the close pairs' part of that change,
        :meth:`tiloop.model.hydro.Mobility.close_pair_derivative`."""
        self.jacobian_evaluations += 1
        jacobian = lambda r: self.mobility.matrix(r) @ self.total_jacobian(r)  # noqa: E731
        return self._guarded(t, y, jacobian, self._undefined_jacobian)

    def freeze(self, t: float, y: np.ndarray) -> FrozenMobility | None:
        """The mobility at ``y`` and its configuration derivative, for one integration step.

        Parameters
        ----------
        t : float [tau_b]
        y : ndarray, shape (3N,), float64 [d]

        Returns
        -------
        FrozenMobility or None
            None when the mobility is undefined at ``y`` (overlapping spheres, a state outside
            the FENE range, NaN); :attr:`last_failure` then says why.
        """

        def frozen(r: np.ndarray) -> FrozenMobility:
            forces = self.total_forces(r)
            derivative = self.mobility.close_pair_derivative(r, forces, pairs=self.non_bonded)
            mu = self.mobility.matrix(r)  # evaluated on the way when derivative is not None
            return FrozenMobility(y.copy(), mu, derivative, forces.ravel())

        return self._guarded(t, y, frozen, lambda: None)

    def frozen_rhs(self, t: float, y: np.ndarray, frozen: FrozenMobility) -> np.ndarray:
        """Velocities (3N,) [d / tau_b] with the mobility linearized about ``frozen``; NaN where
        the forces are undefined."""
        self.rhs_evaluations += 1

        def velocities(r: np.ndarray) -> np.ndarray:
            if np.array_equal(y, frozen.positions):  # the attempt's first Newton iterate
                return frozen.velocities(y, frozen.forces)
            return frozen.velocities(y, self.total_forces(r).ravel())

        return self._guarded(t, y, velocities, self._undefined_velocities)

    def frozen_jacobian(self, t: float, y: np.ndarray, frozen: FrozenMobility) -> np.ndarray:
        """Jacobian (3N, 3N) [1 / tau_b] of :meth:`frozen_rhs`: ``mu_p dF/dr + C_p``."""
        self.jacobian_evaluations += 1
        jacobian = lambda r: frozen.jacobian(self.total_jacobian(r))  # noqa: E731
        return self._guarded(t, y, jacobian, self._undefined_jacobian)

    def settings(self) -> dict[str, Any]:
        return {
            "forces": [f.settings() for f in self.forces],
            "mobility": self.mobility.settings(),
        }


def build(scene: Scene) -> System:
    """Build only the forces (:data:`tiloop.model.forces.REGISTRY`) and the mobility the scene
    names."""
    fibre, effects, hydro = scene.fibre, scene.effects, scene.hydrodynamics
    forces = [cls.from_scene(fibre, effects) for cls in F.selected(effects)]
    return System(fibre.beads, fibre.closed, forces, mobility(hydro.model, **hydro.options()))
