"""``tiloop bifurcation START... --B B_LO B_HI [-o DIR]``: the bifurcation diagram in B.

Each START (a trajectory, its last frame or ``--frame K``, or a sweep state file, as for
``tiloop stability``) is refined to the relative equilibrium nearest it at its own B, and the
branch through it is continued both ways in B by pseudo-arclength (folds are passed) within
``[B_LO, B_HI]``, with the exact Jacobian; folds, Hopf points and pitchforks are located on the
way (per parity block about the state's mirror plane). The new branch at every pitchfork is
continued in turn, and at every Hopf point where a branch loses its stability the branch of
periodic orbits born there (shooting with the variational equations,
:mod:`tiloop.dynamics.orbit_branches`), whose Floquet multipliers locate its folds of cycles,
period doublings, torus bifurcations and symmetry breakings
(:mod:`tiloop.dynamics.bifurcation_diagram`). ``--orbit START [PERIOD]`` (repeatable) starts
a branch of periodic orbits from a frame on one (a swinging or flapping run's): shot with the
period guess PERIOD [tau_b], or for a trajectory without it the period of the frames' returns
up to the frame. Every START must share one fibre (apart from B), effects and hydrodynamics
(their ``[initial]`` and ``[run]`` sections do not enter the diagram).

DIR (default ``bifurcation``) receives ``branches.csv`` (one row a point: B, branch, kind
``translating|rotating|periodic``, stable, theta [degrees], v_z, v_h [d / tau_b], omega
[1 / tau_b], period [tau_b], an orbit's amplitude [d], the leading eigenvalue [1 / tau_b] or
Floquet multiplier, real and imaginary parts), ``points.csv`` (B, kind, branch, parity
block, frequency [1 / tau_b], multiplier; at a Hopf point with its orbits their criticality
and ``a^2 / (B - B_c)`` [d^2]; the Lyapunov coefficient's column, left empty: its normal form
needs second and third derivatives the package does not compute exactly; located) and
``bifurcation.png`` (theta and v_z against B, stable solid, unstable dashed, every point
labelled), and the branches themselves (``branches/*.npz``, ``diagram.json``): a second call
on the same DIR goes on from where the first stopped. ``--json`` prints the special points.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from tiloop.dynamics.bifurcation_diagram import Diagram, missing
from tiloop.dynamics.equilibrium import NewtonError
from tiloop.dynamics.flow import FlowError
from tiloop.dynamics.orbit import OrbitError
from tiloop.dynamics.recurrence import recurrence
from tiloop.io import sources
from tiloop.model.scene import Scene


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "starts", nargs="+", metavar="START", help="trajectories (.h5) or sweep state files (.json)"
    )
    parser.add_argument(
        "--B",
        dest="b_range",
        nargs=2,
        type=float,
        required=True,
        metavar=("B_LO", "B_HI"),
        help="the range of B to continue over",
    )
    parser.add_argument(
        "--frame", type=int, default=-1, help="trajectory frame to start from (default: last)"
    )
    parser.add_argument(
        "--orbit",
        dest="orbits",
        action="append",
        nargs="+",
        default=[],
        metavar=("START", "PERIOD"),
        help="start a branch of periodic orbits from START's frame, with a period guess "
        "[tau_b] (default for a trajectory: the period of its frames' returns); repeatable",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="change the recorded scene (repeatable), e.g. hydrodynamics.lubrication=false",
    )
    parser.add_argument("-o", "--out", default="bifurcation", help="output folder (resumable)")
    parser.add_argument(
        "--steady-only",
        action="store_true",
        help="no branches of periodic orbits from the Hopf points (minutes instead of hours)",
    )
    parser.add_argument("--json", action="store_true", help="print the special points as JSON")


def _log(args: argparse.Namespace):
    if getattr(args, "verbosity", 0) < 0 or args.json:
        return None
    return lambda line: print(f"tiloop bifurcation: {line}", file=sys.stderr)


def _physics(scene: Scene, b: float) -> tuple:
    """What the starts must share: ``scene``'s fibre at ``B = b``, its effects and its
    hydrodynamics (their initial shapes and run settings do not enter the diagram)."""
    return (dataclasses.replace(scene.fibre, B=b), scene.effects, scene.hydrodynamics)


def _orbit_starts(args: argparse.Namespace) -> list[tuple[str, object, float]]:
    """``(path, source, period guess)`` of every ``--orbit``."""
    out = []
    for given in args.orbits:
        if len(given) > 2:
            raise ValueError(f"--orbit {' '.join(given)}: START and at most one PERIOD")
        path = given[0]
        src = sources.load(path, frame=args.frame, assignments=args.set)
        if len(given) == 2:
            try:
                period = float(given[1])
            except ValueError:
                raise ValueError(f"--orbit {path} {given[1]}: PERIOD is not a number") from None
            if not period > 0:
                raise ValueError(f"--orbit {path} {given[1]}: PERIOD must be positive [tau_b]")
        elif src.frames is None:
            raise ValueError(f"--orbit {path}: a state file; give its period guess after it")
        else:
            try:
                period = recurrence(src.times, src.frames).period
            except OrbitError as exc:
                raise ValueError(
                    f"--orbit {path}: no period from its frames ({exc}); give one after it"
                ) from None
        out.append((path, src, period))
    return out


def execute(args: argparse.Namespace) -> int:
    start = time.process_time()
    loaded = [sources.load(path, frame=args.frame, assignments=args.set) for path in args.starts]
    orbit_starts = _orbit_starts(args)
    scene = loaded[0].scene
    others = list(zip(args.starts[1:], loaded[1:], strict=True))
    for path, src in others + [(path, src) for path, src, _ in orbit_starts]:
        if _physics(src.scene, scene.fibre.B) != _physics(scene, scene.fibre.B):
            raise ValueError(
                f"{path}: its fibre, effects or hydrodynamics differ from {args.starts[0]}'s "
                "other than in B"
            )
    out = Path(args.out)
    diagram = Diagram(scene, out, tuple(args.b_range), log=_log(args), orbits=not args.steady_only)
    for k, src in enumerate(loaded):
        try:
            diagram.add_start(f"s{k}", src.positions, src.scene.fibre.B)
        except NewtonError as exc:
            print(f"tiloop bifurcation: {args.starts[k]}: {exc}", file=sys.stderr)
            return 1
    for k, (path, src, period) in enumerate(orbit_starts):
        try:
            diagram.add_orbit_start(f"o{k}", src.positions, src.scene.fibre.B, period)
        except (OrbitError, FlowError) as exc:
            print(f"tiloop bifurcation: --orbit {path}: {exc}", file=sys.stderr)
            return 1
    diagram.run()
    diagram.write()
    from tiloop.viz.bifurcation import figure  # matplotlib, only now

    rows, points = diagram.rows(), diagram.points()
    figure(rows, points, out / "bifurcation.png", title=scene.title)
    if args.json:
        cleaned = [{k: (None if missing(v) else v) for k, v in p.items()} for p in points]
        print(json.dumps({"points": cleaned, "cpu_seconds": time.process_time() - start}))
    elif getattr(args, "verbosity", 0) >= 0:
        for p in points:
            extra = f", frequency {p['frequency']:.6g}" if not missing(p["frequency"]) else ""
            print(f"{p['kind']:>10} at B = {p['B']:.6g} on {p['branch']} ({p['block']}){extra}")
        print(f"{len(rows)} points on {len(diagram.branches)} branches in {out}")
    return 0
