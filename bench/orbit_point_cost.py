"""CPU of one point of a branch of periodic orbits (``tiloop bifurcation``), on one core.

Each row continues a committed branch of the paper study (``studies/paper/bifurcation/``) by
one point from a stored point, in a fresh process on a copy of its folder: the predictor, the
Newton corrections (one integration of the variational equations each), the point's
multipliers and observables, and the location of any crossing the step brackets. Reported:
the CPU, the variational integrations and the flow maps' integrations (paths) it took, the
point reached (B, period) and its leading multiplier, so that a faster code is seen to give
the same point. With ``--base TREE`` (a worktree of an older commit, ``git worktree add
/tmp/base <commit>``) every row is run with that tree's code too, in the same run of this
script. Writes ``bench/results/orbit_point_cost.md``.

    python bench/orbit_point_cost.py --base /tmp/base [--rows L2+lub:s1+.hopf0:8 ...]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

for _name in ("TILOOP_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")  # one core

REPO = Path(__file__).resolve().parents[1]
STUDY = REPO / "studies" / "paper"
RESULTS = REPO / "bench" / "results" / "orbit_point_cost.md"
MODELS = {"L2+lub": [], "L2": ["hydrodynamics.lubrication=false"]}
ROWS = ("L2+lub:s1+.hopf0:8", "L2+lub:o0+:0", "L2+lub:o1+:0")
"""``model:branch:point``: a rocking orbit (period 306), the swinging orbit at B = 37244
(327) and the flapping orbit at 40000 (161), each continued from its stored point."""


def measure(model: str, name: str, index: int) -> dict[str, object]:
    """One continuation step of branch ``name`` of ``model`` from its point ``index``, with
    the tiloop imported here."""
    import math

    import numpy as np

    from tiloop.dynamics import continuation as ct
    from tiloop.dynamics import floquet, flow, orbit, orbit_branches, variational
    from tiloop.dynamics.bifurcation_diagram import Diagram
    from tiloop.io import sources

    counts = {"variational": 0, "paths": 0}
    exact, integrated = variational.variational, flow.FlowMap._integrated

    def counted_variational(*a, **kw):
        counts["variational"] += 1
        return exact(*a, **kw)

    def counted_path(self, *a, **kw):
        counts["paths"] += 1
        return integrated(self, *a, **kw)

    for module in (floquet, orbit, orbit_branches):  # they call it by name
        module.variational = counted_variational
    flow.FlowMap._integrated = counted_path

    src = sources.load(STUDY / "state" / "flat" / "flat_B005000.json", assignments=MODELS[model])
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "d"
        shutil.copytree(STUDY / "bifurcation" / model, folder)
        diagram = Diagram(src.scene, folder, (1000.0, 40000.0))
        branch = diagram.branches[name]
        del branch.points[index + 1 :]
        branch.specials = [s for s in branch.specials if s.index <= index]
        branch.status = ct.RUNNING
        problem = diagram.problem(name).problem()
        cpu = time.process_time()
        ct.extend(problem, branch, steps=1)
        used = time.process_time() - cpu
    point = branch.points[-1]
    values = np.concatenate([np.asarray(v) for v in point.stability.values()])
    return {
        "cpu": used,
        "variational": counts["variational"],
        "paths": counts["paths"],
        "B": math.exp(point.p),
        "period": float(point.observables.get("period", math.nan)),
        "leading": float(np.abs(values).max()) if values.size else math.nan,
        "iterations": int(point.iterations),
        "new": len(branch.points) - 1 - index,
    }


HEADER = (
    "| row | code | CPU s | variational integrations | paths | Newton iterations "
    "| B reached | period | leading abs(multiplier) |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
)


def line(row: str, code: str, m: dict[str, object]) -> str:
    return (
        f"| {row} | {code} | {m['cpu']:.1f} | {m['variational']} | {m['paths']} "
        f"| {m['iterations']} | {m['B']:.6f} | {m['period']:.9g} | {m['leading']:.9f} |\n"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, help="tree of the baseline commit")
    parser.add_argument("--base-note", default="", help="what the base tree is, for the table")
    parser.add_argument("--rows", nargs="*", default=list(ROWS), metavar="MODEL:BRANCH:POINT")
    parser.add_argument("--row", help=argparse.SUPPRESS)  # a child: one row, as JSON
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    if args.row:
        model, name, index = args.row.split(":")
        print(json.dumps(measure(model, name, int(index))))
        return
    from tiloop.bench import trees  # the parent only: a base tree's child has none

    for row in args.rows:
        parts = row.split(":")
        if len(parts) != 3 or parts[0] not in MODELS or not parts[2].isdigit():
            parser.error(f"--rows: {row!r} is not MODEL:BRANCH:POINT, MODEL one of {list(MODELS)}")
    load = os.getloadavg()
    lines = []
    for row in args.rows:
        for tree, code in trees.labelled(args.base).items():
            lines.append(line(row, code, trees.measured(tree, __file__, "--row", row)))
            print(lines[-1], end="", flush=True)
    text = (
        "## One point of a branch of periodic orbits\n\n"
        f"`python bench/orbit_point_cost.py{' --base <tree>' if args.base else ''}`: "
        f"{trees.machine(load)}), one thread, every row in a fresh process; {trees.LABELS}. "
        "A row continues the branch from "
        "its stored point by one step (the corrections, the multipliers, the observables)."
        + (f" Base: {args.base_note}" if args.base_note else "")
        + "\n\n"
        + HEADER
        + "".join(lines)
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
