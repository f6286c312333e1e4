"""What the rocking orbits become where they lose their stability: the computed diagram's
unstable rocking orbit just past the crossing, pushed along its unstable Floquet vector and
followed until the turn of its horizontal drift per period is steady (GRTT: the rocking motion
with its drift turning about the vertical, the centre of mass on a helix), for both models.

    python studies/paper/grtt_onset.py [--only L2] [--periods 400]

For each model (``bifurcation/<model>/``, the rocking branch ``s1+.hopf*``): the first point
of the branch past its crossing of +1, its leading multiplier and eigenvector; the run from
that orbit displaced by :data:`SEED` [d] along it (flow maps at rtol 1e-8), one period of the
rocking orbit at a time, the horizontal drift's angle per period, until that angle is steady
to :data:`STEADY` over :data:`WINDOW` periods: the gyration period ``2 pi T / |turn|``. Then
Newton's method on the orbit equations of
:class:`tiloop.dynamics.orbit_branches.PeriodicOrbits` (drift, turn and the beads' slide along
the loop per period as unknowns) from the run's last frame, its period corrected along the
flow first: whether it closes on a turning orbit or comes back to the rocking one. The run's
last frame goes to ``state/grtt/<model>_B<B>.json`` (and with its turns to ``..._run.json``,
from which a second call goes on). Writes ``grtt_onset.csv`` and ``grtt_onset.md``, the runs'
gyration periods (``results.csv``, ``T_g``) beside them. Nothing is fitted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time
from pathlib import Path

for _name in ("TILOOP_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")  # one core

import numpy as np  # noqa: E402
from readme_table import write_csv  # noqa: E402

HERE = Path(__file__).resolve().parent
SCENES = {"L2+lub": "flat/flat_B013501.json", "L2": "nolub/flat_B035993.json"}
"""A state file of each model whose scene the diagram was computed with (B aside)."""

SEED = 1e-3
"""Displacement [d] along the unstable Floquet vector (the flow maps' global error over a
period is about 1e-7 d at rtol 1e-8)."""

STEADY = 1e-3
"""Largest relative change of the drift's turn per period over :data:`WINDOW` periods at
which the run has settled."""

WINDOW = 10
"""Periods over which the turn per period must be steady."""

CLOSURE = 1e-8
"""Closure [d] of the turning orbit's equations at which Newton's method stops."""

MAX_STEP = 0.05
"""Longest bead displacement [d] of one Newton step."""

PERIOD_CORRECTIONS = 3
"""Corrections of the period along the flow before Newton's method (a flow map each)."""


def rocking_past_crossing(model: str):
    """The diagram's rocking branch of ``model``: its problem, the first point past the
    multiplier's crossing of +1 and the crossing's B."""
    from tiloop.dynamics.bifurcation_diagram import Diagram
    from tiloop.dynamics.branches import elasto_gravitation
    from tiloop.io import sources

    sets = ["hydrodynamics.lubrication=false"] if model == "L2" else []
    src = sources.load(HERE / "state" / "flat" / "flat_B013501.json", assignments=sets)
    diagram = Diagram(src.scene, HERE / "bifurcation" / model, (1000.0, 40000.0))
    name = next(n for n in diagram.branches if n.startswith("s1+.hopf"))
    branch = diagram.branches[name]
    crossing = next(s for s in branch.specials if s.kind == "fold_of_cycles")
    point = branch.points[crossing.index + 1]
    return diagram.problem(name), point, elasto_gravitation(crossing.p)


def drift_angle(step: np.ndarray) -> float:
    """The horizontal drift's direction [rad] of a centre-of-mass step (3,) [d]."""
    return math.atan2(float(step[1]), float(step[0]))


def onset(model: str, periods: int) -> dict:
    """The row of ``model`` (module docstring)."""
    from tiloop.campaign.chain import write_state
    from tiloop.dynamics.branches import elasto_gravitation
    from tiloop.dynamics.flow import FlowMap

    orbits, point, b_cross = rocking_past_crossing(model)
    x0, period, _, _ = orbits.unpack(point.u)
    b = elasto_gravitation(point.p)
    system = orbits.system(point.p)
    monodromy = orbits.orbit(point.u, point.p).flow_jacobian
    values, vectors = np.linalg.eig(monodromy)
    k = int(np.argmax(np.abs(values)))
    push = np.real(vectors[:, k]).reshape(-1, 3)
    push -= push.mean(axis=0)
    push /= np.abs(push).max()
    flow = FlowMap(system, 1e-8, 1e-10)
    x = x0 + SEED * push
    cpu = time.process_time()
    turns, angle = [], None
    settled = HERE / "state" / "grtt" / f"{model}_B{b:.1f}_run.json"
    if settled.exists():  # the run of an earlier call, settled in its turn
        kept = json.loads(settled.read_text())
        x, turns = np.array(kept["positions"]), kept["turns"]
    while not steady(turns) and len(turns) < periods:
        start = x.mean(axis=0)
        x = flow(x, period)
        a = drift_angle(x.mean(axis=0) - start)
        if angle is not None:
            turns.append(math.remainder(a - angle, 2 * math.pi))
        angle = a
    if not steady(turns):
        raise RuntimeError(f"{model}: the drift's turn not steady within {periods} periods")
    settled.parent.mkdir(parents=True, exist_ok=True)
    settled.write_text(json.dumps({"positions": x.tolist(), "turns": turns}) + "\n")
    run_cpu = time.process_time() - cpu
    turn_run = float(np.mean(turns[-WINDOW:]))
    found = closed(orbits, x, period, point.p, flow)
    closure_cpu = time.process_time() - cpu - run_cpu
    if found is None:
        verdict, t_orbit, omega, lead = "not closed", math.nan, math.nan, math.nan
    else:
        u, turn_orbits = found
        blocks = turn_orbits.stability(u, point.p)
        lead = float(abs(max(np.concatenate(list(blocks.values())), key=abs)))
        _, t_orbit, _, omega = turn_orbits.unpack(u)
        turning = abs(omega * t_orbit) > 0.5 * abs(turn_run)
        verdict = "a turning orbit" if turning else "back to the rocking orbit"
    state = write_state(
        HERE / "state" / "grtt",
        f"{model}_B{b:.1f}",
        b,
        len(turns) * period,
        x,
        len(turns) * period,
        re.sub(r"(?m)^B = .*$", f"B = {b!r}", sources_scene(model), count=1),
        "finished",
    )
    return {
        "model": model,
        "B_crossing": round(b_cross, 2),
        "B": round(b, 2),
        "rocking_period": round(period, 3),
        "unstable_multiplier": round(float(abs(values[k])), 6),
        "periods_run": len(turns) + 1,
        "turn_per_period_run": round(turn_run, 6),
        "gyration_period_run": round(2 * math.pi * period / abs(turn_run), 1),
        "run_cpu_s": round(run_cpu, 1),
        "closure_from_the_run": verdict,
        "closed_period": round(t_orbit, 4),
        "closed_turn_per_period": round(omega * t_orbit, 6),
        "closed_leading_multiplier": round(lead, 6),
        "closure_cpu_s": round(closure_cpu, 1),
        "state": str(state.relative_to(HERE)),
    }


def steady(turns: list[float]) -> bool:
    """Whether the drift's turn per period [rad] is steady to :data:`STEADY` over the last
    :data:`WINDOW` periods (and not zero)."""
    recent = np.array(turns[-WINDOW:])
    if len(recent) < WINDOW or not abs(recent.mean()) > 1e-6:
        return False
    return bool(np.ptp(recent) <= STEADY * abs(recent.mean()))


def closed(orbits, x: np.ndarray, period: float, p: float, flow, iterations: int = 16):
    """Newton's method on the orbit equations of :class:`PeriodicOrbits` (the drift, the
    turn and the beads' slide along the loop per period as unknowns, the phase conditions
    about ``x`` itself) from the run's frame ``x`` (N, 3) [d] with the period guess
    [tau_b]: ``(u, problem)`` once the closure is below :data:`CLOSURE`, None
    where it does not get there (steps limited to :data:`MAX_STEP` [d])."""
    from tiloop.dynamics.branches import elasto_gravitation
    from tiloop.dynamics.orbit import rigid_fit, shape_velocity, turn_matrix
    from tiloop.dynamics.orbit_branches import PeriodicOrbits

    problem = PeriodicOrbits(orbits.scene, x, elasto_gravitation(p))
    system = problem.system(p)
    for _ in range(PERIOD_CORRECTIONS):  # the period along the flow first, as shooting does
        end = flow(x, period)
        drift, turn, _ = rigid_fit(x, end)
        c = x.mean(axis=0)
        gap = (end - ((x - c) @ turn_matrix(turn).T + c + drift)).ravel()
        f = shape_velocity(system, end)
        period -= float(f @ gap) / float(f @ f)
        print(f"  period {period:.6g}: closure {np.abs(gap).max():.3g} d", flush=True)
    drift, turn, _ = rigid_fit(x, flow(x, period))
    u = problem.pack(problem.reference, period, drift / period, turn / period, 0.0)
    n3 = x.size
    for k in range(iterations):
        g = problem.residual(u, p)
        norm = float(np.abs(g[:n3]).max())
        print(f"  Newton {k}: closure {norm:.3g} d", flush=True)
        if not np.isfinite(norm):
            return None
        if norm < CLOSURE:
            return u, problem
        step = np.linalg.lstsq(problem.jacobian(u, p), -g, rcond=1e-9)[0]
        longest = float(np.linalg.norm(step[:n3].reshape(-1, 3), axis=1).max())
        u = u + step * min(1.0, MAX_STEP / max(longest, 1e-300))
    return None


def sources_scene(model: str) -> str:
    """The scene text of :data:`SCENES`' state file of ``model``."""
    from tiloop.io.state import load_state

    return load_state(HERE / "state" / SCENES[model])["scene"]


def runs_gyration() -> dict[str, list[tuple[float, float]]]:
    """The committed runs' ``(B, T_g)`` of GRTT rows, per model (``results.csv``)."""
    import csv

    out: dict[str, list[tuple[float, float]]] = {}
    with open(HERE / "results.csv") as fh:
        for row in csv.DictReader(fh):
            if row.get("mode") == "grtt" and row.get("T_g"):
                try:
                    b, t_g = float(row["B"]), float(row["T_g"])
                except ValueError:
                    continue
                seen = out.setdefault(row.get("model", ""), [])
                if all(b != known for known, _ in seen):  # a B's first run
                    seen.append((b, t_g))
    return {model: sorted(pairs) for model, pairs in out.items()}


def markdown(rows: list[dict]) -> str:
    runs = runs_gyration()
    lines = [
        "# What the rocking orbits become past their crossing of +1",
        "",
        "Written by `python studies/paper/grtt_onset.py`: the unstable rocking orbit just past",
        f"the crossing, displaced by {SEED:g} d along its unstable Floquet vector and run period",
        "by period until the turn of its horizontal drift per period is steady; the gyration",
        "period is `2 pi T / |turn|`. Then Newton's method on the relative orbit equations",
        "(drift, turn and slide per period as unknowns) from the run's last frame: where it",
        "comes back to the rocking orbit, the turning motion is no relative periodic orbit",
        "within its reach. The runs' gyration periods `T_g` (results.csv) beside.",
        "",
        "| model | crossing B | B | unstable multiplier | periods run | turn per period [rad] "
        "| gyration period | Newton from the run | runs' T_g (B) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        seen = ", ".join(f"{t:g} ({b:g})" for b, t in runs.get(r["model"], [])) or "none"
        lines.append(
            f"| {r['model']} | {r['B_crossing']} | {r['B']} | {r['unstable_multiplier']} | "
            f"{r['periods_run']} | {r['turn_per_period_run']} | {r['gyration_period_run']} | "
            f"{r['closure_from_the_run']} (period {r['closed_period']}, turn "
            f"{r['closed_turn_per_period']}, leading multiplier "
            f"{r['closed_leading_multiplier']}) | {seen} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", choices=list(SCENES), default=list(SCENES))
    parser.add_argument("--periods", type=int, default=400, help="most periods run")
    args = parser.parse_args(argv)
    computed = []
    for model in args.only:
        computed.append(onset(model, args.periods))
        print(computed[-1], flush=True)
    out = HERE / "grtt_onset.csv"
    rows = []
    if out.exists():  # the other models' rows, as they stand now
        import csv

        with open(out) as fh:
            rows = [r for r in csv.DictReader(fh) if r["model"] not in args.only]
    rows = sorted(rows + computed, key=lambda r: r["model"])
    write_csv(out, rows)
    (HERE / "grtt_onset.md").write_text(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
