"""Time the self-contact case: B = 34843, L = 2 + lubrication, 100 time units from one frame.

The case (``tests/data/self_contact_B34843.toml``) brings the non-bonded beads 11 and 33 of the
loop to a lubricated near-contact about 54 time units in. The script integrates it once, on one
core, with the integrator of this checkout, stops it after ``--cap`` wall seconds if it has not
finished, and appends one row to ``bench/results/self_contact.md``: wall time, time reached,
mobility and right-hand-side evaluations, steps and the smallest non-bonded gap met (at the
output frames, and over every state whose forces were evaluated, trial states of the solver
included).

    python bench/self_contact.py [--cap 120] [--method bdf] [--label "what changed"]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("TILOOP_THREADS", "1")

import numpy as np  # noqa: E402

from tiloop import scene as scenes  # noqa: E402
from tiloop.forces import non_bonded  # noqa: E402
from tiloop.integrate import State, frame_times, resolve_method, run_segments  # noqa: E402
from tiloop.system import build, initial_positions  # noqa: E402

CASE = Path(__file__).resolve().parents[1] / "tests" / "data" / "self_contact_B34843.toml"
HEADER = (
    "| commit | label | method | status | t reached | wall [s] | mobility evaluations "
    "| rhs evaluations | steps | smallest gap, frames [d] | smallest gap, evaluated [d] | pair |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
)


class GapWatch:
    """Smallest non-bonded gap over the states whose forces a system evaluates."""

    def __init__(self, n_beads: int, closed: bool) -> None:
        self.pairs = non_bonded(n_beads, closed)
        self.gap = np.inf
        self.pair = (-1, -1)

    def gaps(self, r: np.ndarray) -> np.ndarray:
        """Surface gaps of the non-bonded pairs, shape (M,), float64 [d]."""
        return np.linalg.norm(r[self.pairs[:, 1]] - r[self.pairs[:, 0]], axis=1) - 1.0

    def record(self, r: np.ndarray) -> None:
        g = self.gaps(r)
        k = int(np.argmin(g))
        if g[k] < self.gap:
            self.gap, self.pair = float(g[k]), tuple(int(b) for b in self.pairs[k])


def run_case(cap: float, method: str | None) -> dict[str, object]:
    """Integrate the case for at most ``cap`` wall seconds; returns the table's values."""
    scene = scenes.load(CASE)
    system = build(scene)
    watch = GapWatch(scene.fibre.beads, scene.fibre.closed)
    plain_forces = system.total_forces

    def watched_forces(r: np.ndarray) -> np.ndarray:
        f = plain_forces(r)  # raises outside the model (FENE range): such states are not met
        watch.record(r)
        return f

    system.total_forces = watched_forces  # every right-hand side of every scheme calls it
    frames: list[np.ndarray] = []

    def on_block(times: np.ndarray, positions: np.ndarray, state: State | None) -> None:
        frames.extend(positions)

    run = scene.run
    chosen = resolve_method(method or run.method)
    start = time.perf_counter()
    result = run_segments(
        system,
        State(0.0, initial_positions(scene).ravel(), None, 1, {}),
        frame_times(run.t_end, run.output_every),
        chosen,
        run.rtol,
        run.atol,
        run.block,
        on_block,
        should_stop=lambda: time.perf_counter() - start > cap,
    )
    wall = time.perf_counter() - start
    frame_gap = min((float(watch.gaps(r).min()) for r in frames), default=float("nan"))
    return {
        "method": chosen,
        "status": result.message,
        "t": result.t,
        "wall": wall,
        "mobility": result.statistics.get("mobility_evaluations", system.mobility.evaluations),
        "rhs": result.statistics.get("rhs_evaluations", system.rhs_evaluations),
        "steps": result.statistics.get("steps", "-"),
        "frame_gap": frame_gap,
        "gap": watch.gap,
        "pair": watch.pair,
    }


def commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=CASE.parent,
            check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cap", type=float, default=120.0, help="wall-time cap [s]")
    parser.add_argument("--label", default="", help="what this row measures")
    parser.add_argument("--method", help="integration method (default: the scene's run.method)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args()
    row = run_case(args.cap, args.method)
    line = (
        f"| {commit()} | {args.label} | {row['method']} | {row['status']} | {row['t']:.4g} "
        f"| {row['wall']:.1f} "
        f"| {row['mobility']} | {row['rhs']} | {row['steps']} | {row['frame_gap']:.3g} "
        f"| {row['gap']:.3g} | {row['pair'][0]}-{row['pair'][1]} |\n"
    )
    print(HEADER + line, end="")
    path = Path(args.out) / "self_contact.md"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(
            "## Self-contact case: B = 34843, L = 2 + lubrication, 100 time units\n\n"
            f"`python bench/self_contact.py`, one core ({platform.processor() or 'cpu'}, "
            f"{os.cpu_count()} cores); rows appended, newest last. A run is stopped at its "
            "wall-time cap; 't reached' is then the solver's time at the cap.\n\n" + HEADER
        )
    with path.open("a") as fh:
        fh.write(line)
    print(f"appended to {path}")


if __name__ == "__main__":
    main()
