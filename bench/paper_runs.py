"""Cost of the paper's runs: the paper's model from the flat start, the new default against the
old scheme, in one run of this script.

Each row integrates the paper's loop (N = 36, flat circle tilted 16 degrees, multipole
L = 2 + lubrication) over [0, t_end] and reports mobility evaluations, right-hand sides and
steps per time unit and the CPU time of this process per time unit (one thread), and what
``tiloop analyze`` calls the run. The baseline rows are ``method = "bdf"`` at rtol 1e-4, the
default before ``bdf-step``.

Usage::

    python bench/paper_runs.py [--t-end 2000] [--out bench/results/paper_runs.md]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

ROWS = (
    (40000.0, "bdf", 1e-4, 1.0),
    (40000.0, "auto", 1e-5, 1.0),
    (34843.0, "bdf", 1e-4, 1.0),
    (34843.0, "auto", 1e-5, 1.0),
    (5000.0, "bdf", 1e-4, 1.0),
    (5000.0, "auto", 1e-5, 1.0),
    (5000.0, "auto", 1e-5, 20.0),
)
"""(B, method, rtol, output_every)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-end", type=float, default=2000.0)
    parser.add_argument("--out", default="bench/results/paper_runs.md")
    args = parser.parse_args()

    from threadpoolctl import threadpool_limits

    from tiloop.analysis import modes
    from tiloop.bench.ladder import machine
    from tiloop.io.trajectory import read
    from tiloop.model.schema import dumps
    from tiloop.run import runner

    header = (
        "| B | method | rtol | output_every | mobility / time | rhs / step | steps / time "
        "| CPU ms / time | mode (second half) |\n|---|---|---|---|---|---|---|---|---|"
    )
    lines = [f"# Paper runs over [0, {args.t_end:g}]", "", f"Machine: {machine()}", "", header]
    print("\n".join(lines), flush=True)
    with tempfile.TemporaryDirectory() as tmp, threadpool_limits(limits=1, user_api="blas"):
        for k, (B, method, rtol, every) in enumerate(ROWS):
            path = Path(tmp) / f"run{k}.toml"
            scene = {
                "title": f"paper run B = {B:g}, {method} rtol {rtol:g}",
                "fibre": {"beads": 36, "B": B},
                "initial": {"tilt_deg": 16},
                "hydrodynamics": {"model": "multipole", "order": 2, "lubrication": True},
                "run": {"t_end": args.t_end, "output_every": every, "method": method, "rtol": rtol},
            }
            path.write_text(dumps(scene))
            cpu = time.process_time()
            result = runner.run_file(path, path.with_suffix(".h5"))
            cpu = time.process_time() - cpu
            stats = result.statistics
            traj = read(path.with_suffix(".h5"))
            found = modes.classify(traj).mode if len(traj.times) > 20 else "-"
            row = (
                f"| {B:g} | {stats['method']} | {rtol:g} | {every:g} "
                f"| {stats['mobility_evaluations'] / args.t_end:.3f} "
                f"| {stats['rhs_evaluations'] / max(stats['steps'], 1):.2f} "
                f"| {stats['steps'] / args.t_end:.3f} | {1e3 * cpu / args.t_end:.2f} | {found} |"
            )
            lines.append(row)
            print(row, flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
