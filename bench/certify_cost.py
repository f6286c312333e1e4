"""What the certified stop's checks cost against the integration they check, row by row.

Rows of the paper's certified sweeps (``tiloop/scenes/sweep_paper_flat_certified.toml`` and
``..._nonplanar_certified.toml``: multipole L = 2 + lubrication, ``stop = "attractor"``), each
run from its start in a fresh process on one core, without trajectory files, to its
certificate (or to ``--t-max``): the run's CPU, the checks' CPU (``Certifier.cpu_seconds``:
Newton's method for the steady state or the shooting of the orbit, its spectrum or
multipliers), their share, the checks made, the mobility evaluations, the time and the mode
certified. With ``--base TREE`` (a worktree of an older commit, e.g. ``git worktree add
/tmp/base <commit>``) every row is run with that tree's code too, in the same run of this
script. Writes ``bench/results/certify_cost.md``.

    python bench/certify_cost.py --base /tmp/base [--rows flat:13501 nonplanar:18622 ...]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("TILOOP_THREADS", "1")


REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "bench" / "results" / "certify_cost.md"
SWEEPS = {
    "flat": REPO / "tiloop" / "scenes" / "sweep_paper_flat_certified.toml",
    "nonplanar": REPO / "tiloop" / "scenes" / "sweep_paper_nonplanar_certified.toml",
}
ROWS = (
    "flat:1000",
    "flat:13501",
    "flat:14211",
    "flat:22497",
    "flat:33746",
    "flat:40000",
    "nonplanar:13169",
    "nonplanar:18622",
)
"""The default rows: a slowly certified vertical state, tilted states below and at the
paper's rocking boundary, frozen rotating states (the non-planar start's certify within 512
time units, where a check is most of the run), the flapping orbit; ``start:B``."""


def measure(start: str, b: float, t_max: float | None) -> dict[str, object]:
    """Run row ``start:b`` with the tiloop imported here; its costs."""
    from tiloop.campaign import sweep
    from tiloop.model import scene as scenes
    from tiloop.run.simulation import Simulation

    with tempfile.TemporaryDirectory() as tmp:
        task = next(t for t in sweep.prepare(sweep.load(SWEEPS[start]), Path(tmp)) if t.b == b)
        scene = scenes.load(task.scene)
        if t_max is not None:
            scene = replace(scene, run=replace(scene.run, t_end=min(scene.run.t_end, t_max)))
        simulation = Simulation.from_scene(scene)
        cpu = time.process_time()
        result = simulation.run()
        used = time.process_time() - cpu
    certifier = simulation.certifier
    cert = result.certificate or {}
    return {
        "t": float(result.t),
        "mode": cert.get("mode") if cert.get("certified") else "not certified",
        "cpu": used,
        "checks_cpu": float(certifier.cpu_seconds),
        "checks": int(certifier.checks),
        "evaluations": int(result.statistics.get("mobility_evaluations", 0)),
    }


HEADER = (
    "| row | code | t reached | mode | CPU s | checks | checks' CPU s | checks' share "
    "| of the integration | evaluations |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
)


def line(name: str, code: str, m: dict[str, object]) -> str:
    checks, total = float(m["checks_cpu"]), float(m["cpu"])
    return (
        f"| {name} | {code} | {m['t']:g} | {m['mode']} | {total:.1f} | {m['checks']} "
        f"| {checks:.2f} | {checks / total:.1%} | {checks / max(total - checks, 1e-9):.1%} "
        f"| {m['evaluations']} |\n"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, help="tree of the baseline commit")
    parser.add_argument("--base-note", default="", help="what the base tree is, for the table")
    parser.add_argument("--rows", nargs="*", default=list(ROWS), metavar="START:B")
    parser.add_argument("--t-max", type=float, help="end every row by this time [tau_b]")
    parser.add_argument("--row", help=argparse.SUPPRESS)  # a child: one row, as JSON
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    if args.row:
        start, b = args.row.split(":")
        print(json.dumps(measure(start, float(b), args.t_max)))
        return
    from tiloop.bench import trees  # the parent only: a base tree's child has none

    for row in args.rows:
        start, _, b = row.partition(":")
        if start not in SWEEPS or not b.replace(".", "", 1).isdigit():
            parser.error(f"--rows: {row!r} is not START:B with START one of {sorted(SWEEPS)}")
    extra = ["--t-max", repr(args.t_max)] if args.t_max is not None else []
    load = os.getloadavg()
    lines = []
    for row in args.rows:
        for tree, code in trees.labelled(args.base).items():
            lines.append(line(row, code, trees.measured(tree, __file__, "--row", row, *extra)))
            print(lines[-1], end="", flush=True)
    text = (
        "## The certified stop's checks against the integration they check\n\n"
        f"`python bench/certify_cost.py{' --base <tree>' if args.base else ''}`: "
        f"{trees.machine(load)}), one thread, every row in a fresh process (its kernels' "
        f"first use included); {trees.LABELS}."
        " The share is of the whole run's CPU; 'of the integration' divides by the rest."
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
