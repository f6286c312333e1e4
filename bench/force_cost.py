"""Cost of one bead-force evaluation, summed in the kernel against the old scatter in numpy.

Each right-hand side of a run asks every selected force for its bead forces (N, 3). The forces
add their elements' terms inside one kernel launch (``Force.forces``); before, one kernel wrote
per-element gradients and numpy mapped them onto the beads (``einsum`` with the constant
local-vector matrix, then ``np.add.at``). The old path is rebuilt here from the per-element
terms that :meth:`tiloop.model.forces.Force._terms` still provides (they serve the energy and the
Jacobian), so both run in one process, interleaved. The loop is the packaged flapping shape
(N = 36, B = 40000; bonds within 0.007 d of contact, FENE far from linear).

Usage (from the repository root)::

    python bench/force_cost.py [--repeats 30] [--out bench/results/force_cost.md]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("TILOOP_THREADS", "1")  # a run uses one core

import numpy as np  # noqa: E402


def scatter_from_terms(force, r: np.ndarray) -> np.ndarray:
    """The old bead forces (N, 3) [G/N]: per-element gradients mapped in numpy."""
    _, grad, _ = force._terms(r, False)
    per_bead = np.einsum("vp,eva->epa", force.local, grad)
    out = np.zeros((force.n_beads, 3))
    np.add.at(out, force.elements, -per_bead)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--calls", type=int, default=200, help="calls per timed repeat")
    parser.add_argument("--out", default="bench/results/force_cost.md")
    args = parser.parse_args()

    from tiloop.bench.ladder import machine
    from tiloop.bench.modes import CASES
    from tiloop.model.scene import from_tables
    from tiloop.model.system import build

    case = CASES[0]
    r = case.positions()
    scene = from_tables(
        {
            "fibre": {"beads": 36, "B": case.B},
            "effects": {"contact": True, "contact_strength": 1.0, "contact_range": 1e-4},
            "run": {"t_end": 1.0},
        }
    )
    chosen = [force for force in build(scene).forces if len(getattr(force, "elements", ()))]
    rows = []
    for force in chosen:
        paths = {"numpy scatter (old)": lambda f=force: scatter_from_terms(f, r)}
        paths["in-kernel sum (new)"] = lambda f=force: f.forces(r)
        old, new = (path() for path in paths.values())
        difference = float(np.abs(old - new).max() / max(np.abs(old).max(), 1e-300))
        times: dict[str, list[float]] = {name: [] for name in paths}
        for _ in range(args.repeats):
            for name, path in paths.items():
                start = time.perf_counter()
                for _ in range(args.calls):
                    path()
                times[name].append((time.perf_counter() - start) / args.calls * 1e6)
        base = statistics.median(times["numpy scatter (old)"])
        for name, samples in times.items():
            cost = statistics.median(samples)
            rows.append(
                f"| {force.name} | {len(force.elements)} | {name} | {cost:.1f} | "
                f"{cost / base:.2f} | {difference:.1e} |"
            )
    text = "\n".join(
        [
            "# Cost of one bead-force evaluation (N = 36, the flapping shape at B = 40000)",
            "",
            f"Machine: {machine()}; median of {args.repeats} repeats of {args.calls} calls, "
            "wall clock, old and new interleaved.",
            "",
            "| force | elements | path | us per call | ratio to old | max difference / max |",
            "| --- | --- | --- | --- | --- | --- |",
            *rows,
            "",
        ]
    )
    print(text)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
