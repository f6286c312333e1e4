"""``tiloop stability``: the steady state (or periodic orbit) a state is near, its spectrum, and
where it loses stability in B (:mod:`tiloop.dynamics`)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from tiloop.dynamics import critical, equilibrium, shooting, spectrum
from tiloop.dynamics.critical import ContinuationError
from tiloop.dynamics.equilibrium import NewtonError
from tiloop.dynamics.flow import FlowError
from tiloop.dynamics.orbit import OrbitError
from tiloop.dynamics.recurrence import recurrence
from tiloop.io import sources
from tiloop.model.scene import SCHEMA
from tiloop.model.system import build
from tiloop.run.certificate import orbit_outcome

CLOSURE = SCHEMA["run"]["certify_tolerance"].default
"""Largest closure [d] of a shot periodic orbit that is reported (the certified stop's default
``certify_tolerance``); the printed residual says how well it closes."""

START_CLOSURE = 10.0 * CLOSURE
"""Largest closure [d] of the period-corrected start from which Newton's method
(:func:`tiloop.dynamics.orbit.shoot`) is tried: a frame of a run near the orbit closes to
a few 1e-3 d (a swing at B = 20000, RPY, at t = 2000: 4.5e-3 d)."""

MARGIN = SCHEMA["run"]["certify_margin"].default
"""Decay rate [1 / tau_b] a periodic orbit's leading multiplier must beat to be called stable,
``|mu| < exp(-MARGIN T)``, as the certified stop judges it."""

NEUTRAL = 1e-9
"""``|Re lambda|`` [1 / tau_b] below which the printed verdict is neutral (free-draining loops
have neutral orientations; the differenced Jacobian is good to about 1e-9)."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("state", help="a trajectory (.h5) or a sweep state file (.json)")
    parser.add_argument(
        "--frame", type=int, default=-1, help="trajectory frame to start from (default: last)"
    )
    parser.add_argument("--B", type=float, default=None, help="elasto-gravitation number to use")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="change the recorded scene (repeatable), e.g. hydrodynamics.order=3",
    )
    parser.add_argument("--scene", help="scene TOML, for a state file that records none")
    parser.add_argument(
        "--kind",
        choices=("auto", "translating", "rotating", "periodic"),
        default="auto",
        help="what to look for (default: a steady state, rotating if the state turns)",
    )
    parser.add_argument(
        "--period", type=float, default=None, help="with --kind periodic: a period guess [tau_b]"
    )
    parser.add_argument(
        "--critical",
        nargs="+",
        type=float,
        metavar="B",
        help="find where the state loses stability: B_LO B_HI, in this bracket; or one B0, "
        "walking along the branch from it (down in B where unstable, up where stable)",
    )
    parser.add_argument(
        "--step",
        type=float,
        default=None,
        help=f"with --critical B0: first relative step of the walk (default "
        f"{critical.FIRST_STEP:g}, doubled after each point up to {critical.LARGEST_STEP:g})",
    )
    parser.add_argument(
        "--continue",
        dest="branch",
        nargs=3,
        type=float,
        metavar=("B_LO", "B_HI", "POINTS"),
        help="continue the state over POINTS values of B from B_LO to B_HI (a table)",
    )
    parser.add_argument(
        "--count", type=int, default=12, help="eigenvalues to print (default 12, at least 8)"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    figures = parser.add_argument_group("figures")
    figures.add_argument(
        "--png",
        help="a steady state: draw its leading mode at four phases; with --continue: the "
        "branch's leading eigenvalues against B",
    )
    figures.add_argument(
        "--rrd", help="a steady state: record it moving with its leading mode (rerun file)"
    )
    figures.add_argument(
        "--amplitude",
        type=float,
        default=0.5,
        help="largest bead displacement of the drawn mode [d] (default 0.5)",
    )
    figures.add_argument(
        "--periods",
        type=float,
        default=3.0,
        help="periods of the mode the recording spans (default 3)",
    )


def _log(args: argparse.Namespace):
    if getattr(args, "verbosity", 0) < 0 or args.json:  # -q: no progress lines
        return None
    return lambda line: print(f"tiloop stability: {line}", file=sys.stderr)


def _eigen_text(rows: list[dict]) -> str:
    lines = []
    for row in rows:
        if "abs" in row:
            lines.append(f"  |mu| {row['abs']:.8f}  arg {row['arg']:+.6f}  {row['parity'] or ''}")
        else:
            extra = "  (beads' slide along the loop)" if row.get("slide") else ""
            lines.append(f"  {row['re']:+.6e} {row['im']:+.6e}i  {row['parity'] or '-'}{extra}")
    return "\n".join(lines)


def execute(args: argparse.Namespace) -> int:

    start = time.process_time()
    if args.count < 8:
        raise ValueError(f"--count {args.count}: must be at least 8")
    if args.critical is not None and args.branch is not None:
        raise ValueError("--critical and --continue: give one of them")
    if args.step is not None and args.critical is None:
        raise ValueError("--step: only with --critical B0")
    periodic = args.kind == "periodic"
    if args.period is not None and not periodic:
        raise ValueError("--period: only with --kind periodic")
    if (args.png or args.rrd) and (periodic or args.critical is not None):
        raise ValueError("--png, --rrd: a steady state's mode, or with --continue its branch")
    if args.rrd and args.branch is not None:
        raise ValueError("--rrd: a steady state's mode, not a branch (--png draws the branch)")
    src = sources.load(
        args.state,
        frame=args.frame,
        b=args.B,
        assignments=args.set,
        scene_path=args.scene,
        all_frames=periodic,
    )
    kind = "auto" if periodic else args.kind

    try:
        if args.critical is not None:
            out = _critical(args, src, kind, start)
        elif args.branch is not None:
            out = _branch(args, src, kind, start)
        elif periodic:
            out = _orbit(args, src, start)
        else:
            out = _steady(args, src, kind, start)
    except (
        NewtonError,
        ContinuationError,
        OrbitError,
        FlowError,
    ) as exc:  # numerical, not bad input
        print(f"tiloop stability: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(out, allow_nan=False))
    return 0


def _steady(args: argparse.Namespace, src, kind: str, start: float) -> dict:

    system = build(src.scene)
    state = equilibrium.solve(system, src.positions, kind=kind)
    spec = spectrum.of_equilibrium(state)
    out = {
        "kind": state.kind,
        "residual": state.residual,
        "velocity": state.velocity.tolist(),
        "omega": state.omega,
        "period": state.period,
        "B": src.scene.fibre.B,
        "eigenvalues": spec.table(args.count),
        "rigid_residual": float(spec.rigid.max()),
        "mirror_planes": [m.normal.tolist() for m in spec.mirrors],
        "jacobian_step_error": state.jacobian.step_error,
        "newton_residuals": list(state.residuals),
        "derivative": {
            "method": state.jacobian.method,
            "mobility_evaluations": state.jacobian.mobility_evaluations,
            "cpu_seconds": state.jacobian.cpu_seconds,
        },
        "mobility_evaluations": system.mobility.evaluations,
        "cpu_seconds": time.process_time() - start,
    }
    if not args.json:
        lead = spec.leading()
        verdict = (
            "unstable"
            if lead.real > NEUTRAL
            else "stable"
            if lead.real < -NEUTRAL
            else f"neutral to {NEUTRAL:g} / tau_b"
        )
        v = state.velocity
        text = (
            f"{state.kind} state at B = {src.scene.fibre.B:g}: residual {state.residual:.2g}, "
            f"velocity ({v[0]:+.6f}, {v[1]:+.6f}, {v[2]:+.6f})"
        )
        if state.kind == "rotating":
            text += f", omega {state.omega:+.6e} (period {state.period:.6g})"
        print(text)
        print(
            f"{len(spec.mirrors)} vertical mirror plane(s); {verdict}: leading eigenvalue "
            f"{lead.real:+.6e} {lead.imag:+.6e}i"
        )
        print(_eigen_text(out["eigenvalues"]))
        print(
            f"{out['cpu_seconds']:.1f} CPU s, {out['mobility_evaluations']} mobility evaluations "
            f"({state.iterations} Newton iterations; the Jacobian's mobility derivative "
            f"{state.jacobian.method}, {state.jacobian.mobility_evaluations} evaluations)"
        )
    _mode_figures(args, src.scene, state, spec)
    return out


def _mode_figures(args: argparse.Namespace, scene, state, spec) -> None:
    """The figures ``--png`` and ``--rrd`` ask for, of a steady state's leading mode."""
    from tiloop.viz import stability as figures  # matplotlib and rerun only when asked for

    k = spec.upper_leading_index()
    if args.png:
        title = f"B = {scene.fibre.B:g}, {state.kind}"
        figures.mode_figure(state, spec, k, args.amplitude, Path(args.png), title)
        if not args.json:
            print(f"wrote {args.png}")
    if args.rrd:
        figures.mode_recording(scene, state, spec, k, args.amplitude, args.periods, Path(args.rrd))
        if not args.json:
            print(f"wrote {args.rrd}")


def _critical(args: argparse.Namespace, src, kind: str, start: float) -> dict:

    if len(args.critical) == 2:
        if args.step is not None:
            raise ValueError("--step: only with --critical B0 (a walk), not with a bracket")
        lo, hi = args.critical
        res = critical.critical(src.scene, src.positions, lo, hi, kind=kind, log=_log(args))
    elif len(args.critical) == 1:
        step = critical.FIRST_STEP if args.step is None else args.step
        res = critical.walk(
            src.scene, src.positions, args.critical[0], step=step, kind=kind, log=_log(args)
        )
    else:
        raise ValueError("--critical: give B_LO B_HI (a bracket) or one B0 (a walk from it)")
    out = {
        "B_critical": res.b_critical,
        "kind": res.kind,
        "frequency": res.frequency,
        "period": 2.0 * np.pi / res.frequency if res.frequency else None,
        "eigenvalue": {"re": res.eigenvalue.real, "im": res.eigenvalue.imag},
        "parity": res.parity,
        "eigenvalues_at_bracket": [
            {"B": p.b, "eigenvalues": p.spectrum.table(args.count)} for p in res.bracket
        ],
        "points": len(res.points),
        "cpu_seconds": time.process_time() - start,
    }
    if not args.json:
        text = f"{res.kind} at B = {res.b_critical:.6g}"
        if res.frequency:
            text += f", frequency {res.frequency:.6e} (period {out['period']:.5g})"
        print(f"{text}; crossing eigenvalue {res.parity or 'no parity'}")
        for p in res.bracket:
            side = "unstable" if p.spectrum.leading().real > 0 else "stable"
            print(f"B = {p.b:.10g} ({side} side of the crossing):")
            print(_eigen_text(p.spectrum.table(args.count)))
        print(f"{len(res.points)} states, {out['cpu_seconds']:.1f} CPU s")
    return out


def _branch(args: argparse.Namespace, src, kind: str, start: float) -> dict:

    lo, hi, count = args.branch
    if count < 2 or count != int(count) or not 0 < lo < hi:
        raise ValueError("--continue B_LO B_HI POINTS: need 0 < B_LO < B_HI and POINTS >= 2")
    values = np.linspace(lo, hi, int(count))
    points = critical.continuation(src.scene, src.positions, values, kind=kind, log=_log(args))
    rows = critical.table(points, args.count)
    out = {"branch": rows, "cpu_seconds": time.process_time() - start}
    if not args.json:
        print(f"{'B':>10} {'kind':>12} {'leading re':>14} {'leading im':>14} parity")
        for p in points:
            lead = p.spectrum.leading()
            k = p.spectrum.leading_index()
            print(
                f"{p.b:10.6g} {p.state.kind:>12} {lead.real:+14.6e} {lead.imag:+14.6e} "
                f"{p.spectrum.parities[k] or '-'}"
            )
    if args.png:
        from tiloop.viz.stability import branch_figure  # matplotlib only when asked for

        branch_figure(rows, Path(args.png))
        if not args.json:
            print(f"wrote {args.png}")
    return out


def _orbit(args: argparse.Namespace, src, start: float) -> dict:

    system = build(src.scene)
    guess = args.period
    if guess is None:
        if src.frames is None:
            raise ValueError(f"{args.state}: a state file; give a period guess with --period")
        try:
            guess = recurrence(src.times, src.frames).period
        except OrbitError as exc:
            raise ValueError(
                f"{args.state}: no period from the {len(src.frames)} frames up to t = "
                f"{src.time:g} ({exc}); give a period guess with --period"
            ) from None
    shot = shooting.linearized_orbit(
        system, src.positions, guess, START_CLOSURE, count=args.count, log=_log(args)
    )
    found = shot.orbit
    if found.residual > CLOSURE:
        raise OrbitError(
            f"shooting from t = {src.time:g} closed to {found.residual:.3g} d only (> {CLOSURE:g}"
            " d after Newton's iterations): a start nearer the orbit, a later frame, closes better"
        )
    judged = orbit_outcome(src.time, shot, src.positions, MARGIN)
    out = {
        "kind": "periodic",
        "residual": found.residual,
        "velocity": (found.drift / found.period).tolist(),
        "omega": found.turn / found.period,
        "period": found.period,
        "B": src.scene.fibre.B,
        "stable": judged["stable"],
        "why": judged["why"],
        "margin": MARGIN,
        "leading": judged["leading"],
        "mode": judged["mode"],
        "eigenvalues": shot.multipliers.rows(args.count),
        "flow_maps": found.flows + shot.multipliers.flows + 1,
        "cpu_seconds": time.process_time() - start,
    }
    if not args.json:
        lead = judged["leading"]
        verdict = "stable" if judged["stable"] else f"unstable ({judged['why']})"
        print(
            f"periodic orbit at B = {src.scene.fibre.B:g}: period {found.period:.6g}, residual "
            f"{found.residual:.2g}, drift per period {np.round(found.drift, 6).tolist()}, "
            f"turn per period {found.turn:+.6g} rad"
        )
        print(
            f"{verdict}: leading multiplier |mu| {lead['abs']:.6f} "
            f"{lead['parity'] or '(no mirror plane)'}, growth rate {lead['re']:+.3e} / tau_b; "
            f"the run's mode there: {judged['mode']}"
        )
        print("Floquet multipliers (rigid ones removed):")
        print(_eigen_text(out["eigenvalues"]))
        print(f"{out['cpu_seconds']:.1f} CPU s")
    return out
