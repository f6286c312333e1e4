"""A run that ends once its attractor is certified (``[run] stop = "attractor"``).

Every ``certify_every`` [tau_b] (at the end of the first block past each multiple) the run asks
whether its last frame sits at a stable relative equilibrium: a shape that translates (vertical,
tilted) or also turns about the vertical (frozen rotating). The check, in order of cost:

1. **Screen** (no evaluation): the shape of the block's last frame, of the frame half a block
   before and of the first frame, each centred and turned about z onto the last (bead by bead),
   must differ by at most ``certify_tolerance`` [d] over the half block. A shape that still moves
   more is no steady state yet. A shape within the tolerance of an equilibrium already found
   unstable (or within the margin) is not solved again: the answer would be the same.
2. **Newton** (:func:`tiloop.dynamics.equilibrium.solve`, kind ``auto``): the relative
   equilibrium nearest to the last frame, its exact velocity and rotation rate, and the full
   Jacobian there (mobility derivative included).
3. **Spectrum** (:func:`tiloop.dynamics.spectrum.of_equilibrium`): the co-moving eigenvalues with
   the rigid modes (three translations, the turn about z) removed.

The run ends, with :data:`~tiloop.dynamics.integrate.Status.ATTRACTOR`, when the refined equilibrium
is within ``certify_tolerance`` of the last frame (largest bead distance after centring and
turning about z) and every eigenvalue has a real part below ``-certify_margin``
[1 / tau_b]. The beads' slide along the loop
(:meth:`tiloop.dynamics.spectrum.Spectrum.quasi_neutral`, a symmetry of a continuous ring
broken only by the beads' discreteness, eigenvalue ~1e-8 at N = 36) moves no shape: it is
reported and only required not to grow faster than the margin.
An equilibrium with an eigenvalue above ``-certify_margin`` never ends a run however settled
the run looks.

**Periodic orbits** (rocking, swinging, flapping: a shape that recurs after a period ``T`` up
to a drift and a turn about the vertical). A run whose shape still changes is screened, at no
evaluation, on the frames the check keeps (one per :data:`HISTORY_STRIDE` of the last
:data:`HISTORY_CHECKS` intervals, in its saved state): their returns to the section through
the last kept frame normal to its velocity (:func:`tiloop.dynamics.recurrence.recurrence`, cubic
splines through the frames). Only if the shape returns at least twice, the last return within
``certify_tolerance`` of the last frame, the intervals equal to 1 % and the oscillation's
amplitude neither decaying nor growing by more than :data:`DECAY_RATIO` a period (a focus
spirals into its steady state or out of it; near a stable orbit the amplitude settles), and
all this at two successive checks with the same period to 1 % (a transient passing an orbit
recurs for a few periods and leaves it: the flat run at B = 20000 recurs with period 452 at
t = 3500 while its shape changes by 7 d over half a block, and spent 26 flow maps on it), is
the orbit looked for, and first about a steady state:

4. **Focus** (:meth:`Certifier._focus`): Newton from the oscillation's mean shape over its
   last period. An oscillation that stays within :data:`LINEAR_BOUND` of the relative
   equilibrium found there is that equilibrium's linear dynamics: a weakly damped one is
   waited for (and certified as a steady state, by the tolerance or its linear decay), a
   weakly unstable one is left at its eigenvalue's rate; neither has a periodic orbit within
   reach, and neither is shot. An oscillation reaching farther, or no equilibrium near its
   mean, is shot. (Before the two successive checks and this step, the flat runs at 20000,
   32733, 33746 and the non-planar ones at 13012 .. 13169 spent 16 .. 91 flow maps each on
   shootings that found no orbit; with them they shoot nothing and end certified at the same
   times, or one check later, for a fifth to a half of the CPU.)

5. **Shooting** (:func:`tiloop.dynamics.orbit.shoot`) from the last kept frame with the
   frames' period (:func:`tiloop.dynamics.shooting.linearized_orbit`), on flow maps of the
   package's own integrator (:class:`tiloop.dynamics.flow.FlowMap`): the period guess
   corrected along the flow (:data:`tiloop.dynamics.orbit.PERIOD_CORRECTIONS`), then Newton's
   method with the flow map's exact Jacobian (the variational equations); the corrected point
   is kept when it
   closes to within ``certify_tolerance``, so that its multipliers say whether the orbit
   there can end the run at all (a point that closes worse cannot be certified by the bound
   below, and an orbit near it would be shot again and again). Measured on the swinging run
   at B = 37244 (L = 2 + lubrication, rtol 1e-5): its frames close to 3.2e-4 d after the
   period's correction (in the mirror-symmetric subspace, multiplier 0.759), above the 1e-4 d
   kept before, so eight shootings failed over 65536 tau_b; kept, the orbit shows a leading
   multiplier 1.00265, antisymmetric about its mirror plane.
6. **Floquet multipliers** (:func:`tiloop.dynamics.floquet.floquet` of the monodromy matrix
   of the variational equations, :func:`tiloop.dynamics.floquet.monodromy`, per parity
   block), the rigid and the phase multipliers (1) removed; the
   beads' slide along the loop is identified by its Ritz vector's overlap with the slide
   direction (:meth:`tiloop.dynamics.floquet.Floquet.quasi_neutral`), reported and only
   required not to grow (``|mu| < exp(+margin T)``).

The margin applies to a multiplier as to the eigenvalue it stands for, ``mu = exp(lambda T)``:
the run ends when every other multiplier, its Arnoldi residual added, has
``|mu| + error < exp(-certify_margin T)`` (the default margin 1e-5 / tau_b gives 0.99839 for
the flapping period 160.93) and the converged orbit's point on the section through the run's
frame is within ``certify_tolerance`` of that frame. A stable orbit not reached yet is checked
again after the wait its leading multiplier needs. An orbit with a multiplier at or above the
bound never ends a run, and is not solved again while the run stays within
:data:`LINEAR_BOUND` of its path (:func:`path_distance`, at any phase). The shot point
need not close exactly: where the return map contracts by ``q = |mu| + error`` of the
leading multiplier, a point that returns to within ``epsilon`` of itself has the
orbit within ``epsilon / (1 - q)`` (the contraction mapping bound), and the run is certified
when that bound plus the shot point's distance from the run's frame is within
``certify_tolerance``. Quasi-periodic motions (GRTT's two periods) and irregular ones do not
return to their shape within the tolerance and so run to ``t_end`` without a shooting. The
certificate gives the converged orbit's period, drift per period, turn, the velocities and
rotation rate they imply (drift / T, turn / T), the polar angle's mean and range over the
orbit, the closure residual and the bound ``orbit_within``, the leading multipliers with
their Arnoldi residuals, and the flow maps spent.

**Cost while the run moves.** A Newton solve or a shooting that fails (or an orbit found
unstable) closes a gate: the next attempt of that kind waits until the screen's residual has
dropped by :data:`GATE_FACTOR`, each refused check doubling the backoff, so a run that
visibly moves pays only the screen (no evaluation of the model).

A stable equilibrium that the run has not reached yet (distance above the tolerance) can
still be certified by its **linear decay**, at no extra evaluation: if the run is within
:data:`LINEAR_BOUND` of it, the next check is one e-fold of the leading eigenvalue later,
``1 / |Re lambda|`` (rounded up to whole periods ``2 pi / |Im lambda|`` of a complex pair,
whose frames are compared at equal phase). There the run's distance to the same equilibrium
must have shrunk at the predicted rate, ``|ln(d_1 / d_2) / (|Re lambda| Delta t) - 1| <=``
:data:`RATE_TOL`, and still be within the bound: the run is then observed in the linear
regime of a stable equilibrium, which it does not leave. The certificate says which criterion
ended the run (``criterion``: ``tolerance`` or ``linear_decay``, the latter with the two
distances, times and rates) and reports the same converged state either way, so a verdict
and its parameters do not depend on the criterion, only the time the run stops. Where the
rate does not match (faster modes not decayed yet, a nonlinear approach) the check goes on as
before: Newton at the next check, and the wait the slowest eigenvalue needs to bring the run
within the tolerance.

The check reads frames and evaluates the model at configurations of its own; the integrator's
state is not touched, so the frames are those of a run without it up to the stop. Its
schedule and what it learnt (the next check, the last equilibrium and orbit found, the gates,
the kept frames, counts and cost) are kept in the checkpoint's counters (key ``certify``), so
a resumed run checks at the same times and decides the same.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from tiloop.analysis.modes.geometry import aligned as aligned_onto
from tiloop.analysis.modes.geometry import path_distance, shape_distance
from tiloop.dynamics import equilibrium, orbit, shooting, spectrum
from tiloop.dynamics.flow import FlowError, FlowMap
from tiloop.dynamics.recurrence import Recurrence, recurrence
from tiloop.model.system import System
from tiloop.run.certificate import equilibrium_outcome, moving, orbit_outcome, summary

KEY = "certify"
"""Key of the check's own state in a run's counters (and so in its checkpoint)."""

WAIT_LIMIT = 20
"""Longest wait for a stable equilibrium that is not reached yet, in ``certify_every``."""

BACKOFF_LIMIT = 16
"""Longest interval after failed Newton solves, in ``certify_every``."""

NEWTON_TOL = 1e-10
"""Newton's convergence: largest co-moving velocity residual [d / tau_b]."""

LINEAR_BOUND = 0.1
"""Largest distance [d] of the run from a stable equilibrium at which its linear decay may
certify it. Measured on the flat-start vertical run at B = 5000 (L = 2 + lubrication,
leading eigenvalue -4.06e-4): its distance to the converged state decays at the leading rate
to within 1 % over one e-fold from 1 d down (2.5 % from 2 d), so 0.1 d is well inside the
linear regime there; nearer a bifurcation the regime is smaller, which the rate test sees.
Newton's method (:func:`tiloop.dynamics.equilibrium.solve`) converged from the same run at
0.029 d and stalled at 0.055 d."""

RATE_TOL = 0.05
"""Largest relative difference between the measured decay rate of the run's distance over one
e-fold and ``|Re lambda|`` of the leading eigenvalue, for the linear-decay criterion. The
B = 5000 run above matches to 0.3 % below 0.03 d."""


GATE_FACTOR = 4.0
"""After a Newton solve or a shooting that failed (or an orbit found unstable) at a screen
residual ``rho``, the next attempt of the same kind waits until the residual is below
``rho / GATE_FACTOR`` (or the backoff has reached :data:`BACKOFF_LIMIT`): a run that is
visibly still moving spends no evaluation on it."""

HISTORY_CHECKS = 3
"""Span of the frames the check keeps for the orbit screen, in ``certify_every``."""

HISTORY_STRIDE = 1.0 / 128.0
"""Spacing of the kept frames, in ``certify_every`` (at least the output spacing)."""

DECAY_RATIO = 0.9
"""An oscillation whose amplitude over its last period is below this fraction of the period
before is the approach to a stable steady state (a focus: the frozen rotating shape spirals
in by a factor exp(Re lambda T) ~ 0.6 a period), not an orbit, and is not shot: its returns
can pass the screen once its amplitude is near the tolerance. One growing by more than its
inverse a period (a run leaving an unstable focus) has not reached an orbit yet. A stable
orbit the run is near changes its amplitude by at most the screen's residual (1e-3 d against
amplitudes of 0.1 .. 5 d)."""


class Certifier:
    """The attractor check of one run (see the module docstring).

    Parameters
    ----------
    system : System
    every : float [tau_b]
        ``run.certify_every``: time between two checks.
    margin : float [1 / tau_b]
        ``run.certify_margin``: every eigenvalue's real part must be below ``-margin``.
    tolerance : float [d]
        ``run.certify_tolerance``: the refined equilibrium's largest bead distance from the
        run's frame, and the screen's bound on the shape's change over half a block.
    saved : dict, optional
        The check's state from a checkpoint's counters (:data:`KEY`), to continue a run.
    linear : bool
        Whether the linear decay may certify a run not yet within ``tolerance`` (module
        docstring); False keeps the tolerance criterion only.

    Examples
    --------
    >>> from tiloop.model.scene import loads
    >>> from tiloop.model.system import build
    >>> scene = loads('[fibre]\\nbeads = 6\\nB = 100\\n[hydrodynamics]\\nmodel = "free-draining"'
    ...               '\\n[run]\\nt_end = 2.0\\nstop = "attractor"\\n')
    >>> Certifier.of_scene(scene, build(scene)).every
    500.0
    """

    def __init__(
        self,
        system: System,
        every: float,
        margin: float,
        tolerance: float,
        saved: dict[str, Any] | None = None,
        linear: bool = True,
    ) -> None:
        self.system = system
        self.linear = bool(linear)
        self.every, self.margin, self.tolerance = float(every), float(margin), float(tolerance)
        saved = dict(saved or {})
        self.next = float(saved.get("next", self.every))
        self.backoff = float(saved.get("backoff", self.every))
        self.checks = int(saved.get("checks", 0))
        self.solves = int(saved.get("solves", 0))
        self.cpu_seconds = float(saved.get("cpu_seconds", 0.0))
        self.evaluations = int(saved.get("mobility_evaluations", 0))
        self.known = saved.get("known")
        self.last: dict[str, Any] | None = saved.get("last")
        self.found: dict[str, Any] | None = saved.get("found")  # the last solved equilibrium
        self.certified = bool(saved.get("certified", False))
        self.approach: dict[str, float] | None = saved.get("approach")
        self.gate: dict[str, float] = dict(saved.get("gate") or {})
        self.orbit_known: dict[str, Any] | None = saved.get("orbit_known")
        self.shootings = int(saved.get("shootings", 0))
        self.recurring: float | None = saved.get("recurring")  # the last check's passing period
        self.flows = int(saved.get("flows", 0))
        history = saved.get("history") or {"times": [], "positions": []}
        self.history_times: list[float] = [float(x) for x in history["times"]]
        self.history_positions: list[list] = list(history["positions"])
        self._derivative: np.ndarray | None = None

    @classmethod
    def of_scene(
        cls, scene: Any, system: System, saved: dict[str, Any] | None = None
    ) -> Certifier | None:
        """The check a scene's ``[run]`` asks for; None with ``stop = "t_end"``."""
        run = scene.run
        if getattr(run, "stop", "t_end") != "attractor":
            return None
        return cls(system, run.certify_every, run.certify_margin, run.certify_tolerance, saved)

    # -----------------------------------------------------------------------------------------

    def saved(self) -> dict[str, Any]:
        """The check's state, JSON-ready (kept in the run's counters and checkpoint)."""
        return {
            "next": self.next,
            "backoff": self.backoff,
            "checks": self.checks,
            "solves": self.solves,
            "cpu_seconds": self.cpu_seconds,
            "mobility_evaluations": self.evaluations,
            "known": self.known,
            "last": self.last,
            "found": self.found,
            "certified": self.certified,
            "approach": self.approach,
            "gate": dict(self.gate),
            "orbit_known": self.orbit_known,
            "shootings": self.shootings,
            "flows": self.flows,
            "recurring": self.recurring,
            "history": {
                "times": list(self.history_times),
                "positions": list(self.history_positions),
            },
        }

    def record(self) -> dict[str, Any] | None:
        """The certificate stored in the trajectory: the last check's outcome with the
        settings and the check's total cost, and (key ``equilibrium``) the last equilibrium
        solved when the last check solved none; None before the first check."""
        if self.last is None:
            return None
        extra = {}
        if "kind" not in self.last and self.found is not None:
            keys = ("t", "kind", "mode", "distance", "leading", "stable", "reason")
            extra["equilibrium"] = {k: self.found.get(k) for k in keys}
        return {
            **self.last,
            **extra,
            "settings": {
                "certify_every": self.every,
                "certify_margin": self.margin,
                "certify_tolerance": self.tolerance,
                "linear_decay": self.linear,
                "linear_bound": LINEAR_BOUND,
                "rate_tol": RATE_TOL,
            },
            "checks": self.checks,
            "newton_solves": self.solves,
            "shootings": self.shootings,
            "flow_maps": self.flows,
            "cpu_seconds": self.cpu_seconds,
            "mobility_evaluations": self.evaluations,
        }

    def after_block(self, times: np.ndarray, positions: np.ndarray) -> str | None:
        """Check at the end of a block if one is due; a message when the run may end here.

        Parameters
        ----------
        times : ndarray, shape (B,), float64 [tau_b]
        positions : ndarray, shape (B, N, 3), float64 [d], lab frame
        """
        if self.certified or not len(times):
            return None
        self._remember(np.asarray(times), np.asarray(positions))
        if float(times[-1]) < self.next * (1 - 1e-12):
            return None
        t = float(times[-1])
        failure = self.system.last_failure  # the check's own trials must not name a cause
        cpu, evaluations = time.process_time(), self.system.mobility.evaluations
        try:
            outcome = self._check(t, np.asarray(times), np.asarray(positions))
        finally:
            self.system.last_failure = failure
            self.cpu_seconds += time.process_time() - cpu
            self.evaluations += self.system.mobility.evaluations - evaluations
        self.checks += 1
        if outcome is not None:
            self.last = outcome
            if "kind" in outcome:
                self.found = outcome
        if self.last is not None and self.last.get("certified"):
            self.certified = True
            return summary(self.last)
        return None

    # -----------------------------------------------------------------------------------------

    def _check(self, t: float, times: np.ndarray, positions: np.ndarray) -> dict[str, Any] | None:
        """One check at time ``t``: the outcome to record, None to keep the last one."""
        last = positions[-1]
        self.next = t + self.every
        previous, self.recurring = self.recurring, None
        if self.approach is not None:
            decayed = self._linear_decay(t, times, positions)
            if decayed is not None:
                return decayed
        middle = positions[len(positions) // 2]
        change = max(shape_distance(middle, last), shape_distance(positions[0], middle))
        if change > self.tolerance or len(positions) < 3:
            still = moving(t, change, float(times[-1] - times[len(times) // 2]))
            return self._orbit_check(t, still, previous)
        if self.known is not None:
            near = shape_distance(last, np.array(self.known["positions"]))
            if near <= self.tolerance and not self.known["stable"]:
                return None  # still at the equilibrium that failed: the same answer
        if not self._open("steady", change):
            self.backoff = min(2.0 * self.backoff, BACKOFF_LIMIT * self.every)
            return {
                "certified": False,
                "t": t,
                "reason": (
                    f"shape change {change:.3g} d not yet below {self.gate['steady']:.3g} d "
                    "since Newton last failed"
                ),
            }
        outcome = self._solve(t, last, last)
        if outcome is None:
            self._close("steady", change, t)
            return {
                "certified": False,
                "t": t,
                "reason": "no relative equilibrium near the run (Newton did not converge)",
            }
        self.backoff = self.every
        self.gate.pop("steady", None)
        return outcome

    def _solve(self, t: float, guess: np.ndarray, last: np.ndarray) -> dict[str, Any] | None:
        """Newton from ``guess`` and the spectrum of the equilibrium it finds, judged against
        the run's frame ``last``: the outcome (certified, stable but not reached, or unstable),
        None where Newton does not converge."""
        self.solves += 1
        try:
            state = equilibrium.solve(
                self.system,
                guess,
                kind="auto",
                tol=NEWTON_TOL,
                derivative=self._derivative_near(guess),
            )
        except (equilibrium.NewtonError, ValueError, FloatingPointError, np.linalg.LinAlgError):
            return None
        self._derivative = state.jacobian.derivative
        spec = spectrum.of_equilibrium(state)
        outcome = equilibrium_outcome(t, state, spec, shape_distance(state.positions, last))
        lead = outcome["leading"]["re"]
        slide_re = max((d["re"] for d in outcome["slide"]), default=-math.inf)
        stable = lead < -self.margin and slide_re < self.margin
        self.known = {"positions": state.positions.tolist(), "stable": stable}
        outcome["stable"] = stable
        if not stable:
            why = (
                f"leading eigenvalue {lead:.3g} is not below -{self.margin:g}"
                if lead >= -self.margin
                else f"the beads' slide along the loop grows at {slide_re:.3g}"
            )
            outcome.update(
                certified=False, reason=f"{outcome['mode']}: unstable or marginal, {why}"
            )
            return outcome
        if outcome["distance"] > self.tolerance:
            self._wait(t, outcome["distance"], -lead)
            if self.linear and outcome["distance"] <= LINEAR_BOUND:
                span = efold(outcome["leading"])
                if t + span < self.next:  # the rate is measured before the tolerance is met
                    self.next = t + span
                    self.approach = {"t": t, "distance": outcome["distance"], "span": span}
            return self._not_reached(outcome, "stable")
        outcome.update(certified=True, reason="", criterion="tolerance")
        return outcome

    def _wait(self, t: float, distance: float, rate: float) -> None:
        """The next check after finding a stable attractor ``distance`` [d] from the run: when
        a decay at ``rate`` [1 / tau_b] brings it within the tolerance (from one interval to
        :data:`WAIT_LIMIT`)."""
        wait = math.log(distance / self.tolerance) / rate
        self.next = t + min(max(1.05 * wait, self.every), WAIT_LIMIT * self.every)

    def _not_reached(self, outcome: dict[str, Any], what: str) -> dict[str, Any]:
        """``outcome`` of a stable attractor not within the tolerance yet, with its reason."""
        outcome.update(
            certified=False,
            reason=(
                f"{outcome['mode']}: {what}, {outcome['distance']:.3g} d from the run "
                f"(tolerance {self.tolerance:g}); checked again at t = {self.next:.6g}"
            ),
        )
        return outcome

    def _open(self, kind: str, residual: float) -> bool:
        """Whether an attempt of ``kind`` (``steady``, ``orbit``) may run at this screen
        residual [d]: below the gate a failure left, or the backoff at its limit (each check
        the gate refuses doubles the backoff, so a residual that stalls above the gate is
        tried again after a few checks, then every :data:`BACKOFF_LIMIT` intervals)."""
        bound = self.gate.get(kind)
        return bound is None or residual <= bound or self.backoff >= BACKOFF_LIMIT * self.every

    def _close(self, kind: str, residual: float, t: float) -> None:
        """After a failed attempt of ``kind`` at screen residual ``residual`` [d]: the gate
        (:data:`GATE_FACTOR`) and the next check, the backoff doubled."""
        self.gate[kind] = residual / GATE_FACTOR
        self.next = t + self.backoff
        self.backoff = min(2.0 * self.backoff, BACKOFF_LIMIT * self.every)

    def _remember(self, times: np.ndarray, positions: np.ndarray) -> None:
        """Keep the block's frames for the orbit screen, one per :data:`HISTORY_STRIDE`, over
        the last :data:`HISTORY_CHECKS` intervals."""
        stride = HISTORY_STRIDE * self.every
        for t, x in zip(times, positions, strict=True):
            t = float(t)
            if self.history_times and t < self.history_times[-1] + stride * (1 - 1e-9):
                continue
            self.history_times.append(t)
            self.history_positions.append(np.asarray(x, dtype=np.float64).tolist())
        start = float(times[-1]) - HISTORY_CHECKS * self.every
        while self.history_times and self.history_times[0] < start:
            self.history_times.pop(0)
            self.history_positions.pop(0)

    def _orbit_check(
        self, t: float, still: dict[str, Any], previous: float | None
    ) -> dict[str, Any]:
        """The periodic-orbit check of a run whose shape still changes: the screen on the
        kept frames (their returns to a section through the last frame, no evaluation), then
        the focus, shooting and the Floquet multipliers (module docstring). ``previous``: the
        period with which the screen passed at the check before, if it did."""
        times = np.array(self.history_times)
        frames = np.array(self.history_positions)
        try:
            rec = recurrence(times, frames)
        except orbit.OrbitError as exc:
            still["reason"] += f"; no recurrence ({exc})"
            return still
        screen = {"period": rec.period, "residual": rec.residual, "returns": len(rec.times) - 1}
        still["recurrence"] = screen
        if rec.residual > self.tolerance or rec.spread > 1e-2 * rec.period:
            still["reason"] += (
                f"; the shape returns after {rec.period:.5g} tau_b to {rec.residual:.3g} d "
                f"(tolerance {self.tolerance:g})"
            )
            return still
        ratio = amplitude_ratio(times, frames, rec.times[-1], rec.period)
        if ratio < DECAY_RATIO:
            still["reason"] += (
                f"; the oscillation decays ({ratio:.3g} of its amplitude a period before): "
                "the approach to a steady state"
            )
            return still
        if ratio > 1.0 / DECAY_RATIO:
            still["reason"] += (
                f"; the oscillation grows ({ratio:.3g} times its amplitude a period before): "
                "no orbit reached yet"
            )
            return still
        self.recurring = rec.period
        if previous is None or abs(previous - rec.period) > 1e-2 * rec.period:
            still["reason"] += (
                f"; the shape returns after {rec.period:.5g} tau_b to {rec.residual:.3g} d: "
                "looked at again at the next check"
            )
            return still
        last = frames[-1]
        if self.orbit_known is not None and not self.orbit_known["stable"]:
            # a checkpoint of an earlier version kept the shot point only
            path = self.orbit_known.get("path") or [self.orbit_known["positions"]]
            if path_distance(last, np.array(path)) <= LINEAR_BOUND:
                return None  # still in the linear reach of the orbit found unstable
        if not self._open("orbit", rec.residual):
            self.backoff = min(2.0 * self.backoff, BACKOFF_LIMIT * self.every)
            still["reason"] += (
                f"; recurrence {rec.residual:.3g} d not yet below {self.gate['orbit']:.3g} d "
                "since shooting last failed"
            )
            return still
        focus = self._focus(t, times, frames, rec)
        if focus is not None:
            focus["recurrence"] = screen
            return focus
        self.shootings += 1
        flow = FlowMap(self.system)
        try:
            shot = shooting.linearized_orbit(
                self.system, last, rec.period, self.tolerance, flow=flow
            )
        except (
            orbit.OrbitError,
            FlowError,
            ValueError,
            FloatingPointError,
            np.linalg.LinAlgError,
        ) as exc:
            self.flows += flow.maps
            self._close("orbit", rec.residual, t)
            return {
                "certified": False,
                "t": t,
                "reason": f"no periodic orbit near the run ({exc})",
                "recurrence": screen,
            }
        self.flows += flow.maps
        self.backoff = self.every
        self.gate.pop("orbit", None)
        found, path = shot.orbit, shot.path
        outcome = orbit_outcome(t, shot, last, self.margin)
        outcome["recurrence"] = screen
        outcome["flow_maps"] = flow.maps
        stable = outcome["stable"]
        self.orbit_known = {"path": path.tolist(), "stable": stable}
        if not stable:
            outcome.update(certified=False, reason=f"{outcome['mode']}: {outcome['why']}")
            return outcome
        lead = outcome["leading"]
        reach = found.residual / (1.0 - (lead["abs"] + lead["error"]))  # contraction bound
        outcome["orbit_within"] = reach
        if reach > self.tolerance:
            self.gate["orbit"] = rec.residual / GATE_FACTOR
            outcome.update(
                certified=False,
                reason=(
                    f"the shot point closes to {found.residual:.3g} d only: the orbit is within "
                    f"{reach:.3g} d of it (above the tolerance {self.tolerance:g})"
                ),
            )
            return outcome
        if outcome["distance"] + reach > self.tolerance:
            self._wait(t, outcome["distance"], -outcome["leading"]["re"])
            return self._not_reached(outcome, "stable orbit")
        outcome.update(certified=True, reason="", criterion="tolerance")
        return outcome

    def _focus(
        self, t: float, times: np.ndarray, frames: np.ndarray, rec: Recurrence
    ) -> dict[str, Any] | None:
        """Whether the oscillation is the linear dynamics about a relative equilibrium (the
        module docstring's focus): the outcome of that equilibrium, or None to shoot.

        The equilibrium is solved from the oscillation's mean shape over its last period (the
        frames turned about z onto the last one), unless the one known already lies within
        :data:`LINEAR_BOUND` of it. Every frame of that period within :data:`LINEAR_BOUND` of
        the equilibrium means the run oscillates inside its linear regime: a stable one is
        approached (its wait, its linear decay), an unstable one is left at its eigenvalue's
        rate, and no periodic orbit lies there to shoot for. An oscillation that reaches
        farther, or no equilibrium near its mean, is shot."""
        last = frames[-1]
        last_period = (times > rec.times[-1] - rec.period) & (times <= rec.times[-1])
        mean = np.mean([aligned_onto(f, last) for f in frames[last_period]], axis=0) + last.mean(
            axis=0
        )
        known = None if self.known is None else np.array(self.known["positions"])
        if known is not None and shape_distance(mean, known) <= LINEAR_BOUND:
            reach = max(shape_distance(f, known) for f in frames[last_period])
            if reach > LINEAR_BOUND:
                return None
            if not self.known["stable"]:
                return {
                    "certified": False,
                    "t": t,
                    "reason": (
                        f"oscillating within {reach:.3g} d of the unstable equilibrium found "
                        "before: its linear growth, no orbit there"
                    ),
                }
            if self.found is not None and self.found.get("kind") != "periodic":
                outcome = dict(self.found)
                outcome.update(t=t, distance=shape_distance(known, last))
                self._wait(t, max(outcome["distance"], self.tolerance), -outcome["leading"]["re"])
                return self._not_reached(outcome, "stable, its oscillating approach")
        outcome = self._solve(t, mean, last)
        if outcome is None:
            return None
        state = np.array(self.known["positions"])
        reach = max(shape_distance(f, state) for f in frames[last_period])
        if reach > LINEAR_BOUND:
            return None
        if outcome.get("certified") or outcome["stable"]:
            return outcome
        outcome["reason"] += f"; the run oscillates within {reach:.3g} d of it: no orbit there"
        return outcome

    def _linear_decay(
        self, t: float, times: np.ndarray, positions: np.ndarray
    ) -> dict[str, Any] | None:
        """The linear-decay test one e-fold after a stable equilibrium was found (module
        docstring): the certified outcome, or None to go on with the usual check."""
        start, self.approach = self.approach, None
        if self.known is None or not self.known["stable"] or self.found is None:
            return None
        state = np.array(self.known["positions"])
        target = start["t"] + start["span"]
        lead = self.found["leading"]
        k = len(times) - 1
        if abs(lead["im"]) > 0.0:  # a complex pair: the frame at whole periods, equal phase
            k = int(np.argmin(np.abs(times - target)))
        span = float(times[k]) - start["t"]
        d_then, d_now = start["distance"], shape_distance(positions[k], state)
        d_last = shape_distance(positions[-1], state)
        if span <= 0.0 or d_now <= 0.0:
            return None
        rate = math.log(d_then / d_now) / span
        ratio = rate / -lead["re"]
        if abs(ratio - 1.0) > RATE_TOL or max(d_now, d_last) > LINEAR_BOUND:
            return None
        outcome = dict(self.found)
        outcome.update(
            t=t,
            distance=d_last,
            certified=True,
            reason="",
            criterion="linear_decay",
            decay={
                "t_first": start["t"],
                "distance_first": d_then,
                "t_second": float(times[k]),
                "distance_second": d_now,
                "rate": rate,
                "predicted_rate": -lead["re"],
            },
        )
        return outcome

    def _derivative_near(self, positions: np.ndarray) -> np.ndarray | None:
        """The mobility derivative of the last solve as Newton's chord, if it was taken at a
        shape near ``positions`` (the final Jacobian is always computed afresh)."""
        if self._derivative is None or self.known is None:
            return None
        if shape_distance(positions, np.array(self.known["positions"])) > 1e3 * self.tolerance:
            return None
        return self._derivative


def amplitude_ratio(times: np.ndarray, frames: np.ndarray, end: float, period: float) -> float:
    """The amplitude of the shape's oscillation over the period before ``end``, over that of
    the period before it (1.0 where a period has fewer than two frames).

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    frames : ndarray, shape (F, N, 3), float64 [d]
    end, period : float [tau_b]

    Returns
    -------
    float
        The largest :func:`shape_distance` of a period's frames from its last frame, the last
        period's over the one before.
    """

    def amplitude(lo: float, hi: float) -> float | None:
        inside = frames[(times > lo) & (times <= hi)]
        if len(inside) < 2:
            return None
        return max(shape_distance(f, inside[-1]) for f in inside)

    last, before = amplitude(end - period, end), amplitude(end - 2 * period, end - period)
    if last is None or not before:
        return 1.0
    return last / before


def efold(leading: dict[str, float]) -> float:
    """One e-fold ``1 / |Re lambda|`` [tau_b] of the leading eigenvalue, rounded up to whole
    periods ``2 pi / |Im lambda|`` of a complex pair.

    Examples
    --------
    >>> efold({"re": -1e-3, "im": 0.0})
    1000.0
    >>> round(efold({"re": -1e-3, "im": 0.01}), 6)  # two periods of 628.3
    1256.637061
    """
    span = 1.0 / -leading["re"]
    if abs(leading["im"]) > 0.0:
        period = 2.0 * math.pi / abs(leading["im"])
        span = period * math.ceil(span / period)
    return span
