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

The run ends, with :data:`~tiloop.run.integrate.Status.ATTRACTOR`, when the refined equilibrium
is within ``certify_tolerance`` of the last frame (largest bead distance after centring and
turning about z) and every eigenvalue has a real part below ``-certify_margin``
[1 / tau_b]. The beads' drift along the loop
(:meth:`tiloop.dynamics.spectrum.Spectrum.quasi_neutral`, a symmetry of a continuous ring
broken only by the beads' discreteness, eigenvalue ~1e-8 at N = 36) moves no shape: it is
reported and only required not to grow faster than the margin.
An equilibrium with an eigenvalue above ``-certify_margin`` never ends a run however settled
the run looks. Shapes that keep changing (periodic, quasi-periodic, irregular modes) run to
``t_end``.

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
schedule and what it learnt (the next check, the last equilibrium found, counts and cost) are
kept in the checkpoint's counters (key ``certify``), so a resumed run checks at the same times
and decides the same.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from tiloop.dynamics import equilibrium, spectrum
from tiloop.model.system import System

KEY = "certify"
"""Key of the check's own state in a run's counters (and so in its checkpoint)."""

WAIT_LIMIT = 20
"""Longest wait for a stable equilibrium that is not reached yet, in ``certify_every``."""

BACKOFF_LIMIT = 16
"""Longest interval after failed Newton solves, in ``certify_every``."""

VERTICAL_DEG = 1.0
"""A translating state whose normal is within this [degrees] of horizontal is ``vertical``."""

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


def shape_distance(shape: np.ndarray, reference: np.ndarray) -> float:
    """Largest bead distance [d] between two shapes after centring and the best turn about z.

    Parameters
    ----------
    shape, reference : ndarray, shape (N, 3), float64 [d]

    Examples
    --------
    >>> r = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 2.0, 1.0]])
    >>> turned = r @ np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    >>> round(shape_distance(turned + 5.0, r), 12)
    0.0
    """
    a = np.asarray(shape, dtype=np.float64) - np.mean(shape, axis=0)
    b = np.asarray(reference, dtype=np.float64) - np.mean(reference, axis=0)
    angle = math.atan2(
        float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])),
        float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])),
    )
    c, s = math.cos(angle), math.sin(angle)
    turned = np.stack([c * a[:, 0] - s * a[:, 1], s * a[:, 0] + c * a[:, 1], a[:, 2]], axis=1)
    return float(np.linalg.norm(turned - b, axis=1).max())


def mode_of(state: equilibrium.RelativeEquilibrium) -> str:
    """The paper's name of a relative equilibrium: ``frozen_rotating`` (turning about z),
    ``vertical`` (translating, normal horizontal, no lateral drift) or ``tilted``."""
    if state.kind == "rotating":
        return "frozen_rotating"
    theta = polar_angle(state.positions)
    return "vertical" if abs(theta - 90.0) <= VERTICAL_DEG else "tilted"


def polar_angle(positions: np.ndarray) -> float:
    """Polar angle [degrees, 0 .. 90] of the loop's normal from +z."""
    n = spectrum.loop_normal(positions)
    return float(np.degrees(np.arccos(min(1.0, abs(float(n[2]))))))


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
        if self.certified or not len(times) or float(times[-1]) < self.next * (1 - 1e-12):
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
            c = self.last
            lead = c["leading"]
            return (
                f"attractor certified at t = {t:.6g}: {c['mode']} ({c['kind']}), leading "
                f"eigenvalue {lead['re']:.3g}{lead['im']:+.3g}i, {c['distance']:.2g} d from "
                f"the run ({c.get('criterion', 'tolerance').replace('_', ' ')})"
            )
        return None

    # -----------------------------------------------------------------------------------------

    def _check(self, t: float, times: np.ndarray, positions: np.ndarray) -> dict[str, Any] | None:
        """One check at time ``t``: the outcome to record, None to keep the last one."""
        last = positions[-1]
        self.next = t + self.every
        if self.approach is not None:
            decayed = self._linear_decay(t, times, positions)
            if decayed is not None:
                return decayed
        middle = positions[len(positions) // 2]
        drift = max(shape_distance(middle, last), shape_distance(positions[0], middle))
        if drift > self.tolerance or len(positions) < 3:
            return _moving(t, drift, float(times[-1] - times[len(times) // 2]))
        if self.known is not None:
            near = shape_distance(last, np.array(self.known["positions"]))
            if near <= self.tolerance and not self.known["stable"]:
                return None  # still at the equilibrium that failed: the same answer
        self.solves += 1
        try:
            state = equilibrium.solve(
                self.system,
                last,
                kind="auto",
                tol=NEWTON_TOL,
                derivative=self._derivative_near(last),
            )
        except (equilibrium.NewtonError, ValueError, FloatingPointError, np.linalg.LinAlgError):
            self.next = t + self.backoff
            self.backoff = min(2.0 * self.backoff, BACKOFF_LIMIT * self.every)
            return {
                "certified": False,
                "t": t,
                "reason": "no relative equilibrium near the run (Newton did not converge)",
            }
        self.backoff = self.every
        self._derivative = state.jacobian.derivative
        spec = spectrum.of_equilibrium(state)
        outcome = _outcome(t, state, spec, shape_distance(state.positions, last))
        lead = outcome["leading"]["re"]
        drift_re = max((d["re"] for d in outcome["drift"]), default=-math.inf)
        stable = lead < -self.margin and drift_re < self.margin
        self.known = {"positions": state.positions.tolist(), "stable": stable}
        outcome["stable"] = stable
        if not stable:
            why = (
                f"leading eigenvalue {lead:.3g} is not below -{self.margin:g}"
                if lead >= -self.margin
                else f"the beads' drift along the loop grows at {drift_re:.3g}"
            )
            outcome.update(
                certified=False, reason=f"{outcome['mode']}: unstable or marginal, {why}"
            )
            return outcome
        if outcome["distance"] > self.tolerance:
            wait = math.log(outcome["distance"] / self.tolerance) / -lead
            self.next = t + min(max(1.05 * wait, self.every), WAIT_LIMIT * self.every)
            if self.linear and outcome["distance"] <= LINEAR_BOUND:
                span = efold(outcome["leading"])
                if t + span < self.next:  # the rate is measured before the tolerance is met
                    self.next = t + span
                    self.approach = {"t": t, "distance": outcome["distance"], "span": span}
            outcome.update(
                certified=False,
                reason=(
                    f"{outcome['mode']}: stable, {outcome['distance']:.3g} d from the run "
                    f"(tolerance {self.tolerance:g}); checked again at t = {self.next:.6g}"
                ),
            )
            return outcome
        outcome.update(certified=True, reason="", criterion="tolerance")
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


def _moving(t: float, drift: float, span: float) -> dict[str, Any]:
    return {
        "certified": False,
        "t": t,
        "reason": f"shape still changing: {drift:.3g} d over {span:.4g} tau_b",
    }


def _outcome(
    t: float, state: equilibrium.RelativeEquilibrium, spec: spectrum.Spectrum, distance: float
) -> dict[str, Any]:
    """The certificate's fields of a solved equilibrium and its spectrum (JSON-ready)."""
    flags = spec.quasi_neutral()
    values = spec.eigenvalues
    keep = np.flatnonzero(~flags)
    lead = int(keep[0]) if len(keep) else 0
    parity = spec.parities
    rows = [
        {"re": float(values[k].real), "im": float(values[k].imag), "parity": parity[k]}
        for k in keep[:8]
    ]
    drift = [
        {"re": float(values[k].real), "im": float(values[k].imag)} for k in np.flatnonzero(flags)
    ]
    v = state.velocity
    return {
        "t": t,
        "kind": state.kind,
        "mode": mode_of(state),
        "residual": float(state.residual),
        "distance": float(distance),
        "velocity": [float(x) for x in v],
        "v_z": float(-v[2]),
        "v_h": float(math.hypot(v[0], v[1])),
        "omega": float(state.omega),
        "period": state.period,
        "theta": polar_angle(state.positions),
        "leading": {
            "re": float(values[lead].real),
            "im": float(values[lead].imag),
            "parity": parity[lead],
        },
        "eigenvalues": rows,
        "drift": drift,
        "newton_iterations": int(state.iterations),
    }
