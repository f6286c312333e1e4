"""Periodic orbits in the frame of the loop (rocking, swinging, flapping), found by shooting.

A periodic orbit returns to its shape after a period ``T`` up to a rigid motion the dynamics is
invariant under: ``phi_T(x0) = R_z(theta) (x0 - c0) + c0 + d``, with ``phi_T`` the flow map over
``T``, ``c0`` the centre of mass of ``x0``, ``d`` the drift per period [d] and ``theta`` the turn
about the vertical per period [rad]. Unknowns ``(x0, T, d, theta)``, 3N + 5; equations: the
closure (3N), the centre of mass of ``x0`` at the origin (3), no turn of ``x0`` against the start
(1), and a Poincare section through the start, ``<f, x0 - x_start> = 0`` with ``f`` the start's
shape velocity (its rigid part removed) (1).

:func:`shoot` first corrects the period guess along the flow (a closure that lies along the
flow is a period error), then runs Newton's method on the equations with the flow map's exact
Jacobian ``d phi_T / d x0`` (:func:`tiloop.dynamics.variational.variational`: no flow map is
differenced), each step backtracked until the closure decreases.

The flow map is :class:`tiloop.dynamics.flow.FlowMap` (the package's integrator at tight
tolerances) unless the caller passes another. The orbit's Floquet multipliers are in
:mod:`tiloop.dynamics.floquet`, the returns of a run's frames that give a period guess in
:mod:`tiloop.dynamics.recurrence`, and the orbit as the certified stop takes it (shot, sampled
over a period, its multipliers) in :mod:`tiloop.dynamics.shooting`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tiloop.analysis.modes.geometry import align_about_z
from tiloop.dynamics.equilibrium import rotation_generator
from tiloop.dynamics.flow import FlowError, FlowMap
from tiloop.dynamics.integrate import Schedule
from tiloop.dynamics.spectrum import rigid_basis
from tiloop.dynamics.variational import variational
from tiloop.model.system import System


class OrbitError(RuntimeError):
    """Shooting did not converge, or the frames show no period (a flow map that fails raises
    :class:`tiloop.dynamics.flow.FlowError`)."""


@dataclass(frozen=True)
class PeriodicOrbit:
    """A shape that recurs after ``period`` up to a drift and a turn about the vertical.

    Attributes
    ----------
    positions : ndarray, shape (N, 3), float64 [d]
        A point of the orbit, centre of mass at the origin.
    period : float [tau_b]
    drift : ndarray, shape (3,), float64 [d]
        Displacement of the centre of mass per period.
    turn : float [rad]
        Turn about the vertical per period.
    residual : float [d]
        Largest closure error ``|phi_T(x0) - R x0 - d|``.
    iterations : int
        Newton iterations.
    flows : int
        Flow-map integrations spent.
    cpu_seconds : float
    flow_jacobian : ndarray, shape (3N, 3N), float64, optional
        ``d phi_T / d x0`` at ``positions`` (the turn not removed), where shooting computed it.
    schedule : Schedule, optional
        The integrator's steps of the flow map the orbit closes on (Newton's method iterates
        on one schedule, :class:`tiloop.dynamics.integrate.Schedule`), to sample it on.
    """

    positions: np.ndarray
    period: float
    drift: np.ndarray
    turn: float
    residual: float
    iterations: int
    flows: int
    cpu_seconds: float
    flow_jacobian: np.ndarray | None = field(default=None, repr=False)
    schedule: Schedule | None = field(default=None, repr=False)


def turn_matrix(theta: float) -> np.ndarray:
    """Rotation about +z by ``theta`` [rad], shape (3, 3)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rigid_fit(x0: np.ndarray, x1: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The drift and turn about the vertical that best map shape ``x0`` onto ``x1``.

    Parameters
    ----------
    x0, x1 : ndarray, shape (N, 3), float64 [d]

    Returns
    -------
    (ndarray, float, float)
        Drift of the centre of mass (3,) [d], turn [rad], and the largest remaining distance
        of a bead [d].
    """
    a = x0 - x0.mean(axis=0)
    b = x1 - x1.mean(axis=0)
    theta = float(align_about_z(b[None], a)[0][0])
    mismatch = float(np.abs(b - a @ turn_matrix(theta).T).max())
    return x1.mean(axis=0) - x0.mean(axis=0), theta, mismatch


def shape_velocity(system: System, x: np.ndarray) -> np.ndarray:
    """The velocity of the shape at ``x`` with its rigid part removed, shape (3N,) [d / tau_b]."""
    v = system.mobility.velocities(x, system.total_forces(x)).ravel()
    rb = rigid_basis(x)
    return v - rb @ (rb.T @ v)


TURN_FREE = 1e-9
"""Largest turn per period [rad] of an orbit counted as not turning (a shot orbit's fitted
turn is zero to rounding only): its multipliers are then split by mirror parity."""

PERIOD_CORRECTIONS = 2
"""Most corrections of the period guess along the flow before Newton (one flow map each). From
a run's frame most of the closure is a period error: from the B = 40000 flapping run's frames
(rtol 1e-5) 99.4 % of it lay along the shape velocity, which one map at ``T + dT`` removes."""

NEWTON_TOL = 1e-9
"""Closure [d] at which Newton's method on the shooting equations stops."""

NEWTON_ITERATIONS = 4
"""Most Newton iterations of a shooting, one integration of the variational equations each."""

NEWTON_RCOND = 1e-9
"""Relative singular value below which a direction is left out of a Newton step: the beads'
slide along the loop, whose multiplier is 1 to about 1e-9."""

MAX_STEP = 0.1
"""Largest bead displacement [d] of one Newton step (longer steps are shortened along their
direction, as is a period change above a tenth of the period): a full step from a rough start
can stretch a bond beyond the FENE maximum, where the flow map has no value."""

HALVINGS = 4
"""Most halvings of a Newton step whose closure did not decrease (backtracking; one flow map
each)."""


def _closure(end: np.ndarray, x: np.ndarray, d: np.ndarray, theta: float) -> np.ndarray:
    """``phi_T(x) - R_z(theta) (x - c) - c - d``, shape (3N,) [d], for ``end = phi_T(x)``."""
    c = x.mean(axis=0)
    return (end - ((x - c) @ turn_matrix(theta).T + c + d)).ravel()


def _corrected(
    system: System, ref: np.ndarray, period: float, flow: FlowMap
) -> tuple[float, np.ndarray, float, np.ndarray]:
    """The period guess corrected along the flow: ``(T, d, theta, phi_T(ref))``, drift and turn
    fitted to the map, after at most :data:`PERIOD_CORRECTIONS` corrections that lower the
    closure.

    A period guess off by ``dT`` leaves a closure ``f dT`` along the flow at the return (``f``
    the shape velocity there, rigid motions removed): removed by one map at ``T + dT``.
    """

    def started(t: float):
        try:
            x1 = flow(ref, t)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError, FlowError):
            return None
        d1, theta1, _ = rigid_fit(ref, x1)
        g = _closure(x1, ref, d1, theta1)
        return (t, d1, theta1, x1, g) if np.all(np.isfinite(g)) else None

    best = started(period)
    if best is None:
        raise OrbitError("the flow map fails at the start")
    for _ in range(PERIOD_CORRECTIONS):
        t, _, _, x1, g = best
        f1 = shape_velocity(system, x1)
        dt = -float(f1 @ g) / max(float(f1 @ f1), 1e-300)
        if not abs(dt) < 0.1 * t:
            break
        better = started(t + dt)
        if better is None or not np.abs(better[4]).max() < np.abs(g).max():
            break
        best = better
    return best[:4]


def shoot(
    system: System,
    start: np.ndarray,
    period: float,
    flow: FlowMap | None = None,
    accept: float = 1e-4,
    iterations: int = NEWTON_ITERATIONS,
    tol: float = NEWTON_TOL,
    log: Callable[[str], None] | None = None,
) -> PeriodicOrbit:
    """The periodic orbit through (near) ``start``: the period guess corrected along the flow,
    then Newton's method with the flow map's exact Jacobian.

    Each Newton iteration solves the bordered system of the closure, the centre of mass, no
    turn and the section (in ``(x0, T, d, theta)``) with ``Phi = d phi_T / d x0`` of the
    variational equations (:func:`tiloop.dynamics.variational.variational`, one integration
    that also gives the map); the beads' slide along the loop (a multiplier near 1) is left out
    by the least-squares cutoff :data:`NEWTON_RCOND`. Every map after the first replays the
    first one's steps (:class:`tiloop.dynamics.integrate.Schedule`): an adaptive map jumps by
    up to its global error (about 3e-7 d over a swinging loop's period at rtol 1e-9) where a
    step changes, which stalled the closure there; on one schedule it closes to 1e-11 d in
    two iterations. A step is limited to :data:`MAX_STEP` and halved (at most
    :data:`HALVINGS` times, a flow map each) until the closure decreases; where no halving
    does, the best point is kept.

    Parameters
    ----------
    system : System
    start : ndarray, shape (N, 3), float64 [d]
        A frame on (or near) the orbit.
    period : float [tau_b]
        Period guess.
    flow : FlowMap, optional
        Flow maps (default :class:`tiloop.dynamics.flow.FlowMap`); its ``maps`` count what
        was spent, also where this raises.
    accept : float [d]
        Largest closure of the period-corrected start that Newton is started from.
    iterations : int
        Most Newton iterations (0: the period's corrections only, no Jacobian computed).
    tol : float [d]
        Closure at which Newton stops.
    log : callable, optional
        Called with a line per iteration.

    Returns
    -------
    PeriodicOrbit
        Its ``residual`` the closure reached [d], ``iterations`` the Newton iterations,
        ``flow_jacobian`` ``Phi`` at its point (None with ``iterations = 0``).

    Raises
    ------
    OrbitError
        The flow map fails at the start, or the corrected start closes worse than ``accept``.
    FlowError
        A variational integration that fails.
    """
    t0 = time.process_time()
    flow = flow or FlowMap(system)
    maps = flow.maps
    ref = np.asarray(start, dtype=np.float64).reshape(-1, 3)
    ref = ref - ref.mean(axis=0)
    t, d, theta, end = _corrected(system, ref, period, flow)
    norm = float(np.abs(_closure(end, ref, d, theta)).max())
    if log is not None:
        log(f"shooting: closure {norm:.3g} d after the period's corrections, period {t:.9g}")
    if not norm < accept:
        raise OrbitError(
            f"shooting: the period corrected along the flow closes to {norm:.3g} d > {accept:g}"
            " d, too far for Newton's method: a start nearer the orbit, such as a later frame "
            "of the run, closes better"
        )
    x, phi, done = ref, None, 0
    plan = Schedule()
    if iterations > 0:
        found = variational(system, x, t, flow, schedule=plan)
        end, phi = found.end, found.phi
    n, n3 = len(ref), ref.size
    g_ref = rotation_generator(ref).ravel()
    g_ref /= np.linalg.norm(g_ref)
    f_ref = shape_velocity(system, ref)
    f_ref /= max(np.linalg.norm(f_ref), 1e-300)
    centring = np.kron(np.full((n, n), 1.0 / n), np.eye(3))
    for iteration in range(1, iterations + 1):
        if norm < tol:
            break
        rotate = np.kron(np.eye(n), turn_matrix(theta))
        turned = (x - x.mean(axis=0)) @ turn_matrix(theta).T
        m = np.zeros((n3 + 5, n3 + 5))
        m[:n3, :n3] = phi - rotate @ (np.eye(n3) - centring) - centring
        m[:n3, n3] = system.mobility.velocities(end, system.total_forces(end)).ravel()
        m[:n3, n3 + 1 : n3 + 4] = -np.tile(np.eye(3), (n, 1))
        m[:n3, n3 + 4] = -rotation_generator(turned).ravel()
        m[n3 : n3 + 3, :n3] = np.tile(np.eye(3), n) / n
        m[n3 + 3, :n3], m[n3 + 4, :n3] = g_ref, f_ref
        dx = (x - ref).ravel()
        rhs = -np.concatenate(
            [_closure(end, x, d, theta), x.mean(axis=0), [g_ref @ dx, f_ref @ dx]]
        )
        delta = np.linalg.lstsq(m, rhs, rcond=NEWTON_RCOND)[0]
        longest = float(np.linalg.norm(delta[:n3].reshape(-1, 3), axis=1).max())
        delta *= min(1.0, MAX_STEP / max(longest, 1e-300), 0.1 * t / max(abs(delta[n3]), 1e-300))
        trial = None
        for halving in range(HALVINGS + 1):
            xn = x + delta[:n3].reshape(-1, 3)
            tn, dn, thn = t + delta[n3], d + delta[n3 + 1 : n3 + 4], theta + delta[n3 + 4]
            try:
                if halving == 0:
                    found = variational(system, xn, tn, flow, schedule=plan)
                    endn, phin = found.end, found.phi
                else:  # a flow map only, the Jacobian taken once a halving is kept
                    endn, phin = flow(xn, tn, plan), None
                gn = float(np.abs(_closure(endn, xn, dn, thn)).max())
            except (ValueError, FloatingPointError, np.linalg.LinAlgError, FlowError):
                gn = np.inf
            if gn < norm:
                trial = (xn, tn, dn, thn, endn, phin, gn)
                break
            delta = 0.5 * delta
        if trial is None:
            if log is not None:
                log(f"shooting Newton iteration {iteration}: no step lowers the closure")
            break
        x, t, d, theta, end, phi, norm = trial
        if phi is None:
            found = variational(system, x, t, flow, schedule=plan)
            end, phi = found.end, found.phi
        done = iteration
        if log is not None:
            log(f"shooting Newton iteration {iteration}: closure {norm:.3g} d, period {t:.9g}")
    return PeriodicOrbit(
        positions=x - x.mean(axis=0),
        period=float(t),
        drift=np.asarray(d, dtype=np.float64),
        turn=float(theta),
        residual=norm,
        iterations=done,
        flows=flow.maps - maps,
        cpu_seconds=time.process_time() - t0,
        flow_jacobian=phi,
        schedule=plan if plan.recorded else None,
    )
