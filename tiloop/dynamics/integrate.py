"""Time integration with scipy's ODE solvers, in checkpointed segments of ``block`` frames.

The default method (``auto``, :data:`tiloop.model.methods.AUTO`) is :class:`StepwiseBDF`: scipy's
BDF with the Jacobian ``mu(r) . dF/dr`` (the bonds are stiff, FENE near full extension, and an
explicit method is limited by stability to small steps), one mobility per step and one solver for
the whole run, whose state is exported into every checkpoint. The other methods
(:data:`tiloop.model.methods.RESTARTED`) are integrated by a fresh scipy ``OdeSolver`` per segment,
started from the state and step size at the end of the previous one. Either way a resumed run
performs exactly the computation of an uninterrupted one.

Each segment is integrated in a frame that follows the loop's rigid motion (:class:`MovingFrame`:
translation with the centre-of-mass velocity and rotation about the vertical), so that the
tolerances act on the loop's shape and rigidly moving modes are steady.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum
from math import comb
from typing import Any

import numpy as np
import scipy.integrate
from scipy.integrate import BDF
from scipy.integrate._ivp.bdf import (
    MAX_FACTOR,
    MAX_ORDER,
    MIN_FACTOR,
    NEWTON_MAXITER,
    change_D,
    solve_bdf_system,
)
from scipy.integrate._ivp.common import norm

from tiloop.analysis.observables import rotate_about_z
from tiloop.model.hydro import RADIUS
from tiloop.model.methods import IMPLICIT, RESTARTED, STEPWISE, Integrator
from tiloop.model.system import Failure, FrozenMobility, System

METHODS = {name: getattr(scipy.integrate, cls) for name, cls in RESTARTED.items()}
"""scipy's solver classes of the restarted methods (:data:`tiloop.model.methods.RESTARTED`)."""


class Status(IntEnum):
    """How a run ended: negative for a failure, zero for reaching ``t_end``, positive for a
    run that ended early on purpose (stored as its lower-case name in trajectories)."""

    FAILED = -1
    """The model could not be evaluated or the solver gave up; the message names time and cause."""
    FINISHED = 0
    """Reached ``t_end``."""
    INTERRUPTED = 1
    """``should_stop`` ended the run between two solver steps (a signal, a requested stop)."""
    ATTRACTOR = 2
    """Ended at a block's end because its attractor was certified (``[run] stop =
    "attractor"``, :mod:`tiloop.run.certify`); the checkpoint there is final."""

    @property
    def label(self) -> str:
        """The name written into trajectories and tables: ``finished``, ``failed``..."""
        return self.name.lower()


@dataclass
class RunResult:
    """Outcome of a run (never raised: a physical failure is a result).

    Attributes
    ----------
    status : Status
    message : str
    t : float
        Time reached [tau_b].
    frames : int
        Frames on disk.
    statistics : dict
        ``wall_seconds``, ``mobility_evaluations``, ``rhs_evaluations``,
        ``jacobian_evaluations``, ``lu_decompositions``, ``steps``, ``method``; with the
        default method also why step attempts were rejected (:class:`StepwiseBDF`):
        ``newton_failures``, ``error_rejections``, ``gap_rejections``.
    """

    status: Status
    message: str
    t: float
    frames: int
    statistics: dict[str, Any] = field(default_factory=dict)
    certificate: dict[str, Any] | None = None
    """The attractor check's outcome (:meth:`tiloop.run.certify.Certifier.record`), None
    without ``stop = "attractor"``."""

    @property
    def success(self) -> bool:
        """Reached ``t_end``, or ended there on purpose with its attractor certified."""
        return self.status in (Status.FINISHED, Status.ATTRACTOR)


def frame_times(t_end: float, output_every: float) -> np.ndarray:
    """Output times 0, dt, 2 dt, ... and t_end itself if it is not a multiple; shape (F,)."""
    count = int(np.floor(t_end / output_every * (1.0 + 1e-12)))
    times = output_every * np.arange(count + 1)
    if t_end - times[-1] > 1e-9 * output_every:
        times = np.append(times, t_end)
    return times


@dataclass
class State:
    """Integrator state at a segment boundary (what a checkpoint holds)."""

    t: float
    y: np.ndarray
    step: float | None
    frames: int
    counters: dict[str, Any]
    solver: dict[str, np.ndarray] = field(default_factory=dict)
    """The solver's own state (``StepwiseBDF.export``); empty for the restarted methods."""


@dataclass
class Schedule:
    """The accepted steps of one integration by :class:`StepwiseBDF`, to integrate again on
    the same steps.

    Empty, an integration records into it; filled, an integration replays it over its own
    span (each step the same fraction of the span, of the same order, with no error test and
    no choice of step or order). An adaptive integration's result jumps where a small change
    of its start changes a choice of step or order (at rtol 1e-9 over a period of a swinging
    loop, about 3e-7 d); on a replayed schedule the result is a smooth function of the start
    and of the span, as Newton's method on it needs.

    Attributes
    ----------
    fractions : list of float
        Each step's length over the span (they sum to 1).
    orders : list of int
        Each step's BDF order.
    """

    fractions: list[float] = field(default_factory=list)
    orders: list[int] = field(default_factory=list)

    @property
    def recorded(self) -> bool:
        return bool(self.fractions)


def _cross_z(z: np.ndarray) -> np.ndarray:
    """``e_z x z`` for every bead of a flat state (3N,)."""
    r = z.reshape(-1, 3)
    return np.stack([-r[:, 1], r[:, 0], np.zeros(len(r))], axis=1).ravel()


@dataclass(frozen=True)
class MovingFrame:
    """A frame that follows the loop's rigid motion at a segment's start: a screw motion.

    The dynamics are invariant under translations and under rotations about the vertical
    (gravity is along z), so with ``r = p + V (t - t0) + R_z(Omega (t - t0)) z`` the equation
    ``dz/dt = v(z) - V - Omega e_z x z`` is exact for any constant ``p``, ``V``, ``Omega``.
    They are taken from the loop at ``t0``: the centre-of-mass velocity and the angular
    velocity about the vertical (least squares). When the loop turns, ``p`` is on its screw axis
    and ``V`` is vertical; otherwise ``Omega = 0`` and ``p`` is the centre of mass. The
    integrated coordinates stay of the size of the loop, so that ``rtol * |z|`` controls its
    shape, not a position thousands of diameters down the settling path; and a loop that
    settles and turns as a rigid body (frozen rotating, tilted, vertical modes) is at rest in
    this frame, where the steps can grow without bound.
    """

    system: System
    t0: float
    axis: np.ndarray
    velocity: np.ndarray
    omega: float = 0.0

    @classmethod
    def at(cls, system: System, t: float, y: np.ndarray) -> MovingFrame | None:
        """The frame at lab state ``y`` (3N,) [d]; None if the velocities are not finite."""
        n = system.n_beads
        centre = y.reshape(n, 3).mean(axis=0)
        rel = y.reshape(n, 3) - centre
        v = system.rhs(t, rel.ravel())  # = local(y) when Omega = 0: the solver reuses it
        if not np.all(np.isfinite(v)):
            return None
        return cls.fit(system, t, y, v)

    @classmethod
    def fit(cls, system: System, t: float, y: np.ndarray, v: np.ndarray) -> MovingFrame:
        """The frame of lab state ``y`` (3N,) [d] with lab velocities ``v`` (3N,) [d / tau_b]."""
        n = system.n_beads
        centre = y.reshape(n, 3).mean(axis=0)
        rel = y.reshape(n, 3) - centre
        v = v.reshape(n, 3)
        mean_v = v.mean(axis=0)
        dv = v - mean_v
        spread = np.sum(rel[:, 0] ** 2 + rel[:, 1] ** 2)
        omega = float(np.sum(rel[:, 0] * dv[:, 1] - rel[:, 1] * dv[:, 0]) / spread)
        lateral = np.array([mean_v[0], mean_v[1], 0.0])
        radius = np.sqrt(spread / n)
        if omega != 0.0 and np.linalg.norm(lateral) < abs(omega) * radius:
            # screw axis: the point p with V_h = Omega e_z x (c - p), within the loop
            axis = centre + np.array([-lateral[1], lateral[0], 0.0]) / omega
            velocity = np.array([0.0, 0.0, mean_v[2]])
            return cls(system, t, np.tile(axis, n), np.tile(velocity, n), omega)
        return cls(system, t, np.tile(centre, n), np.tile(mean_v, n))

    def local(self, y: np.ndarray) -> np.ndarray:
        """Lab-frame state (3N,) [d] at t0 -> frame state."""
        return y - self.axis

    def lab(self, t: float, z: np.ndarray) -> np.ndarray:
        """Frame state at time t -> lab-frame state (3N,) [d]."""
        if self.omega:
            angle = np.degrees(self.omega * (t - self.t0))
            z = rotate_about_z(z.reshape(1, -1, 3), np.array([angle])).ravel()
        return z + self.axis + self.velocity * (t - self.t0)

    def local_at(self, t: float, y: np.ndarray) -> np.ndarray:
        """Lab-frame state (3N,) [d] at time t -> frame state (the inverse of :meth:`lab`)."""
        z = y - self.axis - self.velocity * (t - self.t0)
        if self.omega:
            angle = -np.degrees(self.omega * (t - self.t0))
            z = rotate_about_z(z.reshape(1, -1, 3), np.array([angle])).ravel()
        return z

    def lab_velocity(self, t: float, z: np.ndarray, dz: np.ndarray) -> np.ndarray:
        """Lab velocities (3N,) [d / tau_b] of frame state ``z`` moving at ``dz`` in the frame."""
        v = dz + self.omega * _cross_z(z) if self.omega else dz
        if self.omega:
            angle = np.degrees(self.omega * (t - self.t0))
            v = rotate_about_z(v.reshape(1, -1, 3), np.array([angle])).ravel()
        return v + self.velocity

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        """Velocities in the frame, shape (3N,) [d / tau_b]."""
        v = self.system.rhs(t, z) - self.velocity
        return v - self.omega * _cross_z(z) if self.omega else v

    def jacobian(self, t: float, z: np.ndarray) -> np.ndarray:
        """``mu(z) . dF/dz - Omega [e_z x]``, shape (3N, 3N) [1 / tau_b]."""
        jac = self.system.elastic_jacobian(t, z)
        _add_turning(jac, self.omega)
        return jac


def integrate(
    system: System,
    integrator: Integrator,
    state: State,
    times: np.ndarray,
    on_block: Callable[[np.ndarray, np.ndarray, State | None], None],
    should_stop: Callable[[], bool] | None = None,
    schedule: Schedule | None = None,
) -> RunResult:
    """Integrate from ``state`` through all output ``times`` not yet written.

    One driver for every method: blocks of ``block`` frames, each handed to ``on_block`` with
    the state a checkpoint needs. How a solver lives across blocks is the method's policy
    (:class:`_Stepwise`: one :class:`StepwiseBDF` for the whole run; :class:`_Restarted`: a new
    scipy solver per block, started from the last state and step size).

    Parameters
    ----------
    system : System
    integrator : Integrator
        The method (:data:`STEPWISE` or a key of :data:`METHODS`), its tolerances and the
        frames per segment (``block``).
    state : State
        ``state.frames`` frames (``times[:frames]``) are on disk, the last one at ``state.t``.
    times : ndarray, shape (F,), float64 [tau_b]
    on_block : callable
        ``on_block(times (B,), positions (B, N, 3), state)`` after each segment: writes the
        frames and the checkpoint. A message it returns ends the run there, checkpoint
        written, as :data:`Status.ATTRACTOR` (the attractor was certified).
    should_stop : callable, optional
        Asked before every solver step; when it returns True the frames of the unfinished
        segment are handed to ``on_block`` (state None: no checkpoint) and the result is
        :data:`Status.INTERRUPTED`, at the solver's time.
    schedule : Schedule, optional
        The stepwise BDF's steps from ``state.t`` to ``times[-1]``: recorded into an empty one,
        replayed from a filled one (ValueError for another method).
    """
    method, rtol, atol, block = (
        integrator.method,
        integrator.rtol,
        integrator.atol,
        integrator.block,
    )
    policy: _Stepwise | _Restarted
    if method == STEPWISE:
        policy = _Stepwise(system, rtol, atol, float(times[-1]), schedule)
    elif schedule is not None:
        raise ValueError(f"a step schedule is the stepwise BDF's, not {method!r}'s")
    else:
        policy = _Restarted(system, method, rtol, atol)
    counters = dict(state.counters)
    wall0 = time.perf_counter() - counters.get("wall_seconds", 0.0)
    mob0 = system.mobility.evaluations - counters.get("mobility_evaluations", 0)
    frames, n = state.frames, system.n_beads

    def snapshot() -> dict[str, Any]:
        return {
            **counters,
            "wall_seconds": time.perf_counter() - wall0,
            "mobility_evaluations": system.mobility.evaluations - mob0,
            "method": method,
        }

    policy.start(state)
    while frames < len(times):
        last = min(frames + block, len(times)) - 1
        pending = times[frames : last + 1]
        out: list[np.ndarray] = []
        if not policy.begin_block(float(times[last])):
            cause = system.last_failure.cause if system.last_failure else "non-finite velocities"
            message = f"cannot go on at t = {policy.t:.6g}: {cause}"
            return RunResult(Status.FAILED, message, policy.t, frames, snapshot())
        solver = policy.solver
        if policy.collects_first:
            _collect_due(solver, policy.frame, pending, out)  # a step may pass several blocks
        while len(out) < len(pending):
            stopping, message = _advance(solver, should_stop, counters)
            if stopping or solver.status == "failed":
                policy.count(counters)
                _write_partial(on_block, pending[: len(out)], out, n)
                cause = None if stopping else message
                return _cut_short(system, solver, cause, frames + len(out), snapshot())
            _collect_due(solver, policy.frame, pending, out)
        frames = last + 1
        policy.count(counters)
        end = policy.end_block(frames, snapshot)
        if stop := on_block(pending, np.asarray(out).reshape(-1, n, 3), end):
            t_stop = float(times[frames - 1])  # the last frame, where the state was certified
            return RunResult(Status.ATTRACTOR, str(stop), t_stop, frames, snapshot())
    return RunResult(Status.FINISHED, "finished", policy.t, frames, snapshot())


class _Restarted:
    """A fresh scipy ``OdeSolver`` per block, in a frame fitted at the block's start, started
    with the step size the last one ended with; its counters are added per block."""

    collects_first = False

    def __init__(self, system: System, method: str, rtol: float, atol: float) -> None:
        self.system, self.solver_cls = system, METHODS[method]
        self.options: dict[str, Any] = {"rtol": rtol, "atol": atol}
        self.implicit = method in IMPLICIT
        self.solver: Any = None

    def start(self, state: State) -> None:
        self.t, self.y, self.step = state.t, state.y.copy(), state.step

    def begin_block(self, t_bound: float) -> bool:
        frame = MovingFrame.at(self.system, self.t, self.y)
        if frame is None:
            return False
        first = None if self.step is None else min(self.step, t_bound - self.t)
        if self.implicit:
            self.options["jac"] = frame.jacobian
        self.frame = frame
        self.solver = self.solver_cls(
            frame.rhs, self.t, frame.local(self.y), t_bound, first_step=first, **self.options
        )
        return True

    def count(self, counters: dict[str, Any]) -> None:
        solver = self.solver
        counters["rhs_evaluations"] = counters.get("rhs_evaluations", 0) + int(solver.nfev)
        counters["jacobian_evaluations"] = counters.get("jacobian_evaluations", 0) + int(
            solver.njev
        )
        counters["lu_decompositions"] = counters.get("lu_decompositions", 0) + int(solver.nlu)

    def end_block(self, frames: int, snapshot: Callable[[], dict[str, Any]]) -> State:
        solver = self.solver
        self.t, self.y = float(solver.t), self.frame.lab(solver.t, solver.y)
        self.step = float(getattr(solver, "h_abs", None) or solver.step_size or 0.0) or None
        return State(self.t, self.y, self.step, frames, snapshot())


class _Stepwise:
    """One :class:`StepwiseBDF` for the whole run (restored from a checkpoint if it holds one).

    At the end of every block the frame is re-fitted to the loop's motion at that time (its
    velocities from the solver's history, no extra evaluation) and the solver's history is
    moved into it; the checkpoint then holds the solver as it continues.
    """

    collects_first = True

    def __init__(
        self,
        system: System,
        rtol: float,
        atol: float,
        t_end: float,
        schedule: Schedule | None = None,
    ) -> None:
        self.system, self.rtol, self.atol, self.t_end = system, rtol, atol, t_end
        self.schedule = schedule
        self.solver: StepwiseBDF | None = None

    @property
    def t(self) -> float:
        return self._t if self.solver is None else float(self.solver.t)

    @property
    def frame(self) -> MovingFrame:
        return self.solver.frame

    def start(self, state: State) -> None:
        self._t = state.t
        if state.solver:
            self.solver = StepwiseBDF.restore(
                self.system, state.solver, self.t_end, self.rtol, self.atol
            )
            return
        frame = MovingFrame.at(self.system, state.t, state.y)
        if frame is not None:
            first = None if state.step is None else min(state.step, self.t_end - state.t)
            self.solver = StepwiseBDF(
                self.system,
                frame,
                state.t,
                frame.local(state.y),
                self.t_end,
                self.rtol,
                self.atol,
                first,
                self.schedule,
            )

    def begin_block(self, t_bound: float) -> bool:
        return self.solver is not None

    def count(self, counters: dict[str, Any]) -> None:
        solver = self.solver
        counters["gap_rejections"] = int(solver.gap_rejections)
        counters["newton_failures"] = int(solver.newton_failures)
        counters["error_rejections"] = int(solver.error_rejections)
        counters["rhs_evaluations"] = int(solver.nfev)
        counters["jacobian_evaluations"] = int(solver.njev)
        counters["lu_decompositions"] = int(solver.nlu)

    def end_block(self, frames: int, snapshot: Callable[[], dict[str, Any]]) -> State:
        solver = self.solver
        if solver.status == "running":
            _refit_frame(solver)
        y = solver.frame.lab(solver.t, solver.y)
        return State(float(solver.t), y, float(solver.h_abs), frames, snapshot(), solver.export())


def _advance(
    solver: Any, should_stop: Callable[[], bool] | None, counters: dict[str, Any]
) -> tuple[bool, str | None]:
    """One step of ``solver`` unless a stop is asked for: ``(stopping, the step's message)``."""
    if should_stop is not None and should_stop():
        return True, None
    with np.errstate(invalid="ignore", over="ignore"):  # NaN steps are rejected
        message = solver.step()
    counters["steps"] = counters.get("steps", 0) + 1
    return False, message


def _collect_due(solver: Any, frame: MovingFrame, pending: np.ndarray, out: list) -> None:
    """Append to ``out`` the lab-frame states (3N,) [d] of the ``pending`` output times
    [tau_b] that the solver has now passed (a step may pass several)."""
    due = pending[len(out) :]
    due = due[due <= solver.t]
    if len(due):
        dense = solver.dense_output()
        out.extend(frame.lab(tk, solver.y if tk == solver.t else dense(tk)) for tk in due)


def _refit_frame(solver: StepwiseBDF) -> None:
    """Move ``solver`` into the frame that follows the loop's rigid motion now."""
    frame, t, z = solver.frame, solver.t, solver.y
    v = frame.lab_velocity(t, z, solver.derivative())
    solver.move_frame(MovingFrame.fit(solver.system, t, frame.lab(t, z), v))


def _cut_short(
    system: System, solver: Any, message: str | None, frames: int, statistics: dict[str, Any]
) -> RunResult:
    """The result of a run ended inside a segment with ``frames`` on disk: asked to stop
    (``message`` None), or its solver failed with ``message`` (the cause the system recorded
    first)."""
    t = float(solver.t)
    if message is None:
        return RunResult(Status.INTERRUPTED, f"stopped at t = {t:.6g}", t, frames, statistics)
    cause = system.last_failure
    why = f"{cause.cause} (at t = {cause.time:.6g})" if cause else message
    why = why if message in why else f"{why}; {message}"
    return RunResult(
        Status.FAILED, f"integration stopped at t = {t:.6g}: {why}", t, frames, statistics
    )


def _write_partial(on_block, times: np.ndarray, frames: list[np.ndarray], n: int) -> None:
    """Keep the frames of a failed or stopped segment readable (no checkpoint: resume redoes it)."""
    if frames:
        on_block(times, np.asarray(frames).reshape(-1, n, 3), None)


def _binomial_transform(order: int) -> np.ndarray:
    """``B[j, i] = (-1)^i C(j, i)``, shape (order + 1, order + 1): backward differences
    ``nabla^i y_n`` -> values ``y_(n-j)``, and (being its own inverse) back."""
    j = np.arange(order + 1)
    binom = np.array([[comb(int(a), int(b)) for b in j] for a in j], dtype=np.float64)
    return binom * (-1.0) ** j[None, :]


class StepwiseBDF(BDF):
    """scipy's BDF with the mobility evaluated once per step, in a moving frame, resumable.

    Each step attempt at a new time ``t_new`` evaluates the mobility at the first point its
    Newton iteration visits (the step's predictor ``y_p``) and keeps it, linearized
    (:class:`tiloop.model.system.FrozenMobility`), for all the Newton iterations of that attempt and
    for the Jacobian. The Newton iteration then solves its own equations exactly with that
    Jacobian, the step's error estimate still measures the BDF truncation error, and the
    mobility's change within a step enters at second order in ``|y - y_p|``. A rejected step
    evaluates again at its new predictor. The solver lives for the whole run: its history
    moves with the frame (:meth:`move_frame`) instead of being restarted, and
    :meth:`export` / :meth:`restore` carry it through checkpoints bit for bit.

    The step is scipy's (``scipy.integrate.BDF``, 1.17), with counters of what limits it, and,
    in contact (a force holds non-bonded gaps apart, :attr:`System.contact_range`, and some
    pair is within :data:`GAP_WATCH`), a Newton iteration that starts and stays inside the
    forces' domains (:meth:`_contact_start`, :meth:`_contact_newton`) and steps shortened
    before they are tried rather than rejected by the gap control (:meth:`_limit_shrink`).

    Parameters
    ----------
    system : System
    frame : MovingFrame
    t0 : float [tau_b]
    z0 : ndarray, shape (3N,), float64 [d]
        Frame state at ``t0``.
    t_bound : float [tau_b]
    rtol, atol : float
    first_step : float, optional [tau_b]
    schedule : Schedule, optional
        Steps to record (empty) or to replay (filled) between ``t0`` and ``t_bound``.

    Attributes
    ----------
    gap_rejections : int
        Steps rejected by the gap control (:meth:`_step_impl`).
    newton_failures : int
        Step attempts whose Newton iteration did not converge (each halves the step).
    error_rejections : int
        Step attempts rejected by the error estimate.
    """

    def __init__(
        self,
        system: System,
        frame: MovingFrame,
        t0: float,
        z0: np.ndarray,
        t_bound: float,
        rtol: float,
        atol: float,
        first_step: float | None = None,
        schedule: Schedule | None = None,
    ) -> None:
        self.system = system
        self.frame = frame
        self.schedule = schedule
        self._replaying = schedule is not None and schedule.recorded
        self._span = t_bound - t0
        self._replayed = 0
        self._frozen_t: float | None = None
        self._frozen: FrozenMobility | None = None
        self._pairs = system.non_bonded
        self.gap_rejections = 0
        self.newton_failures = 0
        self.error_rejections = 0
        super().__init__(
            self._rhs, t0, z0, t_bound, rtol=rtol, atol=atol, jac=self._jac, first_step=first_step
        )

    def _freeze(self, t: float, z: np.ndarray) -> FrozenMobility | None:
        """The step attempt's mobility: every attempt is at a new time ``t_new``, and the first
        call there (right-hand side or Jacobian) is at the attempt's first Newton iterate."""
        if t != self._frozen_t:
            self._frozen_t, self._frozen = t, self.system.freeze(t, z)
        return self._frozen

    def _rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        frozen = self._freeze(t, z)
        if frozen is None:
            return np.full_like(z, np.nan)
        v = self.system.frozen_rhs(t, z, frozen) - self.frame.velocity
        return v - self.frame.omega * _cross_z(z) if self.frame.omega else v

    def _jac(self, t: float, z: np.ndarray) -> np.ndarray:
        frozen = self._freeze(t, z)
        if frozen is None:
            return np.zeros((len(z), len(z)))
        jac = self.system.frozen_jacobian(t, z, frozen)
        _add_turning(jac, self.frame.omega)
        return jac

    def _gaps(self, z: np.ndarray) -> np.ndarray:
        """Surface gaps of the non-bonded pairs, shape (M,) [d]."""
        r = z.reshape(-1, 3)
        return np.linalg.norm(r[self._pairs[:, 1]] - r[self._pairs[:, 0]], axis=1) - 2 * RADIUS

    def _step_impl(self) -> tuple[bool, str | None]:
        """One step: of the schedule replayed, or chosen by the error estimate (and recorded
        into an empty schedule)."""
        if self._replaying:
            return self._replayed_step()
        t, order = self.t, self.order
        success, message = self._adaptive_step()
        if success and self.schedule is not None:
            self.schedule.fractions.append(float((self.t - t) / self._span))
            self.schedule.orders.append(int(order))
        return success, message

    def _replayed_step(self) -> tuple[bool, str | None]:
        """The schedule's next step (:class:`Schedule`): its length and order as recorded,
        scaled to this span, accepted without an error test; where its Newton iteration does
        not converge, on from its last iterate with a Jacobian there, up to
        :data:`REPLAY_NEWTON_ROUNDS` rounds, then a failure (a replayed step cannot be
        shortened)."""
        k, schedule = self._replayed, self.schedule
        if k >= len(schedule.fractions):
            return False, "the replayed step schedule ended before the span's end"
        last = k == len(schedule.fractions) - 1
        h_abs = abs(self.t_bound - self.t) if last else schedule.fractions[k] * abs(self._span)
        order = schedule.orders[k]
        if order != self.order or h_abs != self.h_abs:
            change_D(self.D, order, h_abs / self.h_abs)
            self.order, self.h_abs, self.LU = order, h_abs, None
        t_new = self.t_bound if last else self.t + self.direction * h_abs
        D, alpha, gamma = self.D, self.alpha, self.gamma
        y_predict = np.sum(D[: order + 1], axis=0)
        scale = self.atol + self.rtol * np.abs(y_predict)
        psi = np.dot(D[1 : order + 1].T, gamma[1 : order + 1]) / alpha[order]
        c = (t_new - self.t) / alpha[order]
        start, converged = y_predict, False
        for rounds in range(REPLAY_NEWTON_ROUNDS):
            if rounds:  # on from where the last round stopped, with the Jacobian there
                self.J, self.LU = self.jac(t_new, start), None
            if self.LU is None:
                self.LU = self.lu(self.I - c * self.J)
            shift = start - y_predict
            converged, _, y_new, d = solve_bdf_system(
                self.fun, t_new, start, c, psi + shift, self.LU, self.solve_lu, scale,
                self.newton_tol,
            )  # fmt: skip
            d = d + shift
            if converged:
                break
            if np.all(np.isfinite(y_new)):
                start = y_new
        if not converged:
            self.newton_failures += 1
            return False, f"the Newton iteration of replayed step {k} did not converge"
        self.t, self.y = t_new, y_new
        D[order + 2] = d - D[order + 1]
        D[order + 1] = d
        for i in reversed(range(order + 1)):
            D[i] += D[i + 1]
        self._replayed += 1
        return True, None

    def _adaptive_step(self) -> tuple[bool, str | None]:
        """One BDF step, rejected and retried with a smaller step while it would close a
        non-bonded gap by more than :data:`GAP_SHRINK`; a failure once a gap is below
        :data:`GAP_FLOOR`.

        Lubrication lets two pushed-together spheres approach exponentially, without limit
        (the gap e-folds at a rate of order the force pressing them), with gaps far below
        ``atol``, where the error estimate cannot see them: the relative change of each close
        gap per step is what is controlled here. Below :data:`GAP_FLOOR` the positions no
        longer resolve the gap and the model has no floor of its own: the run stops and says
        so. A contact model (``[effects] contact``) sets a physical floor: inside its range the
        gap is held by the contact force, whose stiffness is in the Jacobian, and only the
        approach down to that range is controlled (the shrink of ``max(gap, contact_range)``).

        A step that ends with a gap below :data:`GAP_FLOOR` where no pair was within
        :data:`GAP_WATCH` (a pair that went from beyond it to touching in one step), or with a
        contact model at all (its force diverges at touching: such a gap is the step
        overshooting the contact, as the certified row at B = 33746 did at t = 7567), is
        rejected and shortened, not taken for an approach the model cannot resolve.
        """
        gaps = self._gaps(self.y)
        close = gaps < GAP_WATCH
        watched = bool(np.any(close))
        floor = self.system.contact_range
        contact = floor > 0.0 and watched
        held = np.maximum(gaps[close], floor) if floor > 0.0 else gaps[close]
        saved = self._save()
        while True:
            if contact:
                self._limit_shrink(close, held, floor)
            success, message = self._bdf_step(contact)
            if not success:
                return success, message
            new = self._gaps(self.y)
            touching = bool(new.size) and np.min(new) < GAP_FLOOR
            if not watched and not touching:
                return success, message
            if not watched or (touching and floor > 0.0):
                shrink = 0.0
            elif floor > 0.0:
                shrink = np.min(np.maximum(new[close], floor) / held)
            else:
                shrink = np.min(new[close] / held)
            if shrink >= GAP_SHRINK and not touching:
                return success, message
            if shrink >= GAP_SHRINK:
                k = int(np.argmin(new))
                i, j = self._pairs[k]
                why = (
                    f"non-bonded beads {i} and {j} closed to a gap of {new[k]:.3g} d, below "
                    f"{GAP_FLOOR:g} d, which the positions no longer resolve; lubrication alone "
                    "sets no floor: a contact model ([effects] contact = true) does"
                )
                self._restore(saved)
                self.system.last_failure = Failure(float(self.t), why)
                return False, why
            self.gap_rejections += 1
            self._restore(saved)
            factor = max(0.1, 0.9 * (1.0 - GAP_SHRINK) / (1.0 - shrink))
            self.h_abs *= factor
            change_D(self.D, self.order, factor)
            self.n_equal_steps = 0
            self.LU = None
            saved = self._save()

    def _limit_shrink(self, close: np.ndarray, held: np.ndarray, floor: float) -> None:
        """Shorten the coming step until its predictor closes no watched gap (``close``, (M,)
        bool) by more than :data:`GAP_SHRINK` of ``held``, its ``max(gap, floor)`` [d] now
        (:meth:`_step_impl`): in contact, pairs just outside the range approach all the time,
        and a step the gap control rejects costs a mobility evaluation, a predictor none."""
        for _ in range(PREDICTED_SHRINK_TRIES):
            predicted = self._gaps(np.sum(self.D[: self.order + 1], axis=0))
            shrink = np.min(np.maximum(predicted[close], floor) / held)
            if shrink >= GAP_SHRINK:
                return
            factor = max(0.1, 0.9 * (1.0 - GAP_SHRINK) / (1.0 - shrink))
            self.h_abs *= factor
            change_D(self.D, self.order, factor)
            self.n_equal_steps = 0
            self.LU = None

    def _bdf_step(self, contact: bool) -> tuple[bool, str | None]:
        """scipy's BDF step (``BDF._step_impl``: the same operations in the same order),
        counting Newton failures and error rejections; in ``contact``, the Newton iteration of
        :meth:`_contact_newton` instead of a fresh Jacobian and another simplified one."""
        t = self.t
        D = self.D

        max_step = self.max_step
        min_step = 10 * np.abs(np.nextafter(t, self.direction * np.inf) - t)
        if self.h_abs > max_step:
            h_abs = max_step
            change_D(D, self.order, max_step / self.h_abs)
            self.n_equal_steps = 0
        elif self.h_abs < min_step:
            h_abs = min_step
            change_D(D, self.order, min_step / self.h_abs)
            self.n_equal_steps = 0
        else:
            h_abs = self.h_abs

        atol, rtol, order = self.atol, self.rtol, self.order
        alpha, gamma, error_const = self.alpha, self.gamma, self.error_const

        J = self.J
        LU = self.LU
        current_jac = self.jac is None

        step_accepted = False
        while not step_accepted:
            if h_abs < min_step:
                return False, self.TOO_SMALL_STEP

            h = h_abs * self.direction
            t_new = t + h

            if self.direction * (t_new - self.t_bound) > 0:
                t_new = self.t_bound
                change_D(D, order, np.abs(t_new - t) / h_abs)
                self.n_equal_steps = 0
                LU = None

            h = t_new - t
            h_abs = np.abs(h)

            y_predict = np.sum(D[: order + 1], axis=0)

            scale = atol + rtol * np.abs(y_predict)
            psi = np.dot(D[1 : order + 1].T, gamma[1 : order + 1]) / alpha[order]

            converged = False
            c = h / alpha[order]
            start = self._contact_start(y_predict) if contact else y_predict
            while not converged:
                if LU is None:
                    LU = self.lu(self.I - c * J)

                if start is y_predict:
                    converged, n_iter, y_new, d = solve_bdf_system(
                        self.fun,
                        t_new,
                        y_predict,
                        c,
                        psi,
                        LU,
                        self.solve_lu,
                        scale,
                        self.newton_tol,
                    )
                else:  # the same iteration from another start: d counts from the predictor
                    shift = start - y_predict
                    converged, n_iter, y_new, d = solve_bdf_system(
                        self.fun,
                        t_new,
                        start,
                        c,
                        psi + shift,
                        LU,
                        self.solve_lu,
                        scale,
                        self.newton_tol,
                    )
                    d = d + shift

                if not converged and contact:
                    converged, n_iter, y_new, d, J, LU = self._contact_newton(
                        t_new, y_predict, start, c, psi, scale
                    )
                    n_iter = min(n_iter, NEWTON_MAXITER)  # the safety factor's range
                    current_jac = True
                    break

                if not converged:
                    if current_jac:
                        break
                    J = self.jac(t_new, y_predict)
                    LU = None
                    current_jac = True

            if not converged:
                self.newton_failures += 1
                factor = 0.5
                h_abs *= factor
                change_D(D, order, factor)
                self.n_equal_steps = 0
                LU = None
                continue

            safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)

            scale = atol + rtol * np.abs(y_new)
            error = error_const[order] * d
            error_norm = norm(error / scale)

            if error_norm > 1:
                self.error_rejections += 1
                factor = max(MIN_FACTOR, safety * error_norm ** (-1 / (order + 1)))
                h_abs *= factor
                change_D(D, order, factor)
                self.n_equal_steps = 0
            else:
                step_accepted = True

        self.n_equal_steps += 1

        self.t = t_new
        self.y = y_new

        self.h_abs = h_abs
        self.J = J
        self.LU = LU

        # the backward differences of the new interpolating polynomial (d = D^{k+1} y_n)
        D[order + 2] = d - D[order + 1]
        D[order + 1] = d
        for i in reversed(range(order + 1)):
            D[i] += D[i + 1]

        if self.n_equal_steps < order + 1:
            return True, None

        if order > 1:
            error_m = error_const[order - 1] * D[order]
            error_m_norm = norm(error_m / scale)
        else:
            error_m_norm = np.inf

        if order < MAX_ORDER:
            error_p = error_const[order + 1] * D[order + 2]
            error_p_norm = norm(error_p / scale)
        else:
            error_p_norm = np.inf

        error_norms = np.array([error_m_norm, error_norm, error_p_norm])
        with np.errstate(divide="ignore"):
            factors = error_norms ** (-1 / np.arange(order, order + 3))

        delta_order = np.argmax(factors) - 1
        order += delta_order
        self.order = order

        factor = min(MAX_FACTOR, safety * np.max(factors))
        self.h_abs *= factor
        change_D(D, order, factor)
        self.n_equal_steps = 0
        self.LU = None

        return True, None

    def _inside(self, z: np.ndarray, dz: np.ndarray) -> float:
        """The largest of 1, 1/2, 1/4, ... for which no element of the forces moves from ``z``
        toward ``z + dz`` (3N,) [d] by more than :data:`MARGIN_SHRINK` of its distance to the
        edge of its domain (:meth:`System.margins`); 0 if none of :data:`DAMPING_HALVINGS` does."""
        floor = MARGIN_SHRINK * self.system.margins(z)
        fraction = 1.0
        for _ in range(DAMPING_HALVINGS):
            if np.all(self.system.margins(z + fraction * dz) >= floor):
                return fraction
            fraction *= 0.5
        return 0.0

    def _contact_start(self, y_predict: np.ndarray) -> np.ndarray:
        """Where a contact step's Newton iteration starts: the predictor, or, where it would
        press a pair (or stretch a bond) past the edge of its force's domain, the point toward
        it from the last state that keeps every margin (:meth:`_inside`).

        A pair that has just come into contact arrived at the speed of its approach, which the
        history still holds: the predictor carries it on into overlap, where nothing is defined.
        """
        fraction = self._inside(self.y, y_predict - self.y)
        if fraction == 1.0:
            return y_predict
        return self.y + fraction * (y_predict - self.y)

    def _contact_newton(
        self,
        t_new: float,
        y_predict: np.ndarray,
        start: np.ndarray,
        c: float,
        psi: np.ndarray,
        scale: np.ndarray,
    ) -> tuple[bool, int, np.ndarray, np.ndarray, np.ndarray, Any]:
        """Newton's method on the step's BDF equations with the Jacobian at every iterate,
        each increment shortened to stay inside the forces' domains (:meth:`_inside`), at most
        :data:`CONTACT_NEWTON_MAXITER` iterations.

        The contact force's stiffness changes on the scale of the gap itself, as does FENE's
        near full extension or compression, while the tolerances let a step's predictor miss
        by about ``rtol * |z|``: the gaps of 5e-5 d that a contact range of 1e-4 d holds.
        From such a start the simplified iteration (one Jacobian for the attempt) converges
        slowly or not at all, and an undamped increment overshoots into overlap.

        Returns
        -------
        converged, iterations, y_new, d, J, LU
            ``d = y_new - y_predict``; ``J`` and ``LU`` those of the last iterate.
        """
        y = start.copy()
        d = y - y_predict
        J, LU = self.J, None
        previous = None
        for k in range(CONTACT_NEWTON_MAXITER):
            f = self.fun(t_new, y)
            if not np.all(np.isfinite(f)):
                return False, k + 1, y, d, J, LU
            J = self.jac(t_new, y)
            LU = self.lu(self.I - c * J)
            dy = self.solve_lu(LU, c * f - psi - d)
            dy_norm = norm(dy / scale)
            fraction = self._inside(y, dy)
            if fraction == 0.0:
                return False, k + 1, y, d, J, LU
            y += fraction * dy
            d += fraction * dy
            if fraction < 1.0:
                previous = None
                continue
            if dy_norm == 0:
                return True, k + 1, y, d, J, LU
            if previous is not None:
                rate = dy_norm / previous
                if rate >= 1:
                    return False, k + 1, y, d, J, LU
                if rate / (1 - rate) * dy_norm < self.newton_tol:
                    return True, k + 1, y, d, J, LU
            previous = dy_norm
        return False, CONTACT_NEWTON_MAXITER, y, d, J, LU

    def _save(self) -> tuple:
        return (
            self.t,
            self.y,
            self.D.copy(),
            self.order,
            self.h_abs,
            self.n_equal_steps,
            self.J,
            self.LU,
        )

    def _restore(self, saved: tuple) -> None:
        self.t, self.y, D, self.order, self.h_abs, self.n_equal_steps, self.J, self.LU = saved
        self.D = D.copy()

    def derivative(self) -> np.ndarray:
        """``dz/dt`` at the current time from the solver's history, shape (3N,) [d / tau_b]."""
        h = self.h_abs * self.direction
        i = np.arange(1, self.order + 1)
        return np.dot(1.0 / i, self.D[1 : self.order + 1]) / h

    def move_frame(self, new: MovingFrame) -> None:
        """Express the solver's state and history in frame ``new`` (anchored at the current time).

        The history of BDF is the solution at the equally spaced past times ``t - j h``: those
        points are mapped to the lab and into the new frame, and differenced again; the
        Jacobian is turned with the frames' relative rotation at ``t``.
        """
        old, order, t = self.frame, self.order, self.t
        h = self.h_abs * self.direction
        transform = _binomial_transform(order)
        values = transform @ self.D[: order + 1]
        moved = np.array(
            [new.local_at(t - j * h, old.lab(t - j * h, v)) for j, v in enumerate(values)]
        )
        self.D[: order + 1] = transform @ moved
        angle = old.omega * (t - old.t0) - new.omega * (t - new.t0)
        turn = _block_rotation(angle, self.system.n_beads)
        self.D[order + 1 : order + 3] = self.D[order + 1 : order + 3] @ turn.T
        with np.errstate(invalid="ignore", over="ignore"):  # a failed Jacobian is redone anyway
            jac = turn @ self.J @ turn.T
        _add_turning(jac, new.omega - old.omega)
        self.J, self.LU = jac, None
        self.y = self.D[0].copy()
        self.frame = new
        self._frozen_t = self._frozen = None

    _SCALARS = (
        "t",
        "t_old",
        "order",
        "h_abs",
        "n_equal_steps",
        "nfev",
        "njev",
        "nlu",
        "gap_rejections",
        "newton_failures",
        "error_rejections",
    )

    def export(self) -> dict[str, np.ndarray]:
        """Everything the next step depends on, as arrays (for a checkpoint)."""
        f = self.frame
        state = {name: np.asarray(getattr(self, name)) for name in self._SCALARS}
        state.update(y=self.y, D=self.D, J=self.J)
        if self.LU is not None:
            state.update(lu=self.LU[0], piv=self.LU[1])
        state.update(frame_t0=f.t0, frame_axis=f.axis, frame_velocity=f.velocity)
        state.update(frame_omega=np.asarray(f.omega))
        return {k: np.array(v, copy=True) for k, v in state.items()}

    @classmethod
    def restore(
        cls, system: System, state: dict[str, np.ndarray], t_bound: float, rtol: float, atol: float
    ) -> StepwiseBDF:
        """The solver :meth:`export` saved, continuing to ``t_bound``."""
        frame = MovingFrame(
            system,
            float(state["frame_t0"]),
            np.array(state["frame_axis"]),
            np.array(state["frame_velocity"]),
            float(state["frame_omega"]),
        )
        y = np.array(state["y"], dtype=np.float64)
        t = float(state["t"])
        solver = cls(system, frame, t, y, t_bound, rtol, atol, float(state["h_abs"]))
        solver.order = int(state["order"])
        solver.n_equal_steps = int(state["n_equal_steps"])
        solver.h_abs = float(state["h_abs"])
        solver.t_old = float(state["t_old"])
        for name in ("nfev", "njev", "nlu"):
            setattr(solver, name, int(state[name]))
        for name in ("gap_rejections", "newton_failures", "error_rejections"):
            setattr(solver, name, int(state.get(name, 0)))
        solver.D = np.array(state["D"], dtype=np.float64)
        solver.J = np.array(state["J"], dtype=np.float64)
        solver.LU = (np.array(state["lu"]), np.array(state["piv"])) if "lu" in state else None
        return solver


REPLAY_NEWTON_ROUNDS = 6
"""Most rounds of the Newton iteration of a replayed step (:meth:`StepwiseBDF._replayed_step`),
each of scipy's iterations with a Jacobian at the round's start: a replayed step cannot be
shortened where its start moved the iteration's first guess away."""

GAP_WATCH = 0.1
"""Non-bonded pairs with a surface gap below this [d] have their gap change watched per step."""

GAP_SHRINK = 0.5
"""Smallest factor by which one step may close a watched gap (dimensionless)."""

GAP_FLOOR = 1e-10
"""Smallest surface gap [d] a run goes through: about 1e5 times the resolution of positions
of the size of the loop in float64."""

MARGIN_SHRINK = 0.5
"""In contact, the fraction of its distance to the edge of its force's domain (a gap, a bond's
distance to FENE's ends) that one Newton increment, or a step's start, keeps (dimensionless)."""

PREDICTED_SHRINK_TRIES = 5
"""Most shortenings of a contact step by :meth:`StepwiseBDF._limit_shrink`."""

DAMPING_HALVINGS = 30
"""Most halvings of a Newton increment that :meth:`StepwiseBDF._inside` tries."""

CONTACT_NEWTON_MAXITER = 10
"""Most iterations of the Newton iteration of a step in contact
(:meth:`StepwiseBDF._contact_newton`); each costs a force Jacobian and an LU factorization,
a small part of the step's mobility evaluation."""


def _add_turning(jac: np.ndarray, omega: float) -> None:
    """Add the Jacobian of ``-omega e_z x z`` to ``jac`` (3N, 3N) in place."""
    if omega:
        i = np.arange(0, len(jac), 3)
        jac[i, i + 1] += omega
        jac[i + 1, i] -= omega


def _block_rotation(angle: float, n: int) -> np.ndarray:
    """Rotation by ``angle`` [rad] about z of every bead, shape (3N, 3N)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.kron(np.eye(n), np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
