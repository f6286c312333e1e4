"""What one mobility evaluation of the paper's model costs outside the 864 x 864 factorization,
old code against new, interleaved in one run.

The scene is the paper's (N = 36 loop, multipole L = 2 + lubrication, FENE, harmonic bending,
gravity, the contact floor, rtol 1e-5) at the committed final state of the flat start at
B = 40000 (flapping, ``studies/paper/state/flat/flat_B040000.json``). Two measurements, both in
process CPU time on one thread, old and new alternating:

* the parts, per call: ``Mobility.matrix`` at a configuration not cached, split into the
  Galerkin fill with the 864 x 864 Cholesky (``_schur_factor``), the lubrication kernel
  (``_friction_correction``), the 216 x 216 algebra with the numpy around it (``_mobility_rows``
  with those two parts handed in precomputed), and the Python rest; ``System.total_forces``;
  ``System.total_jacobian``;
* the run: one default-integrator solver (``bdf-step``) per code from the same state, advanced
  in chunks of steps, old chunk then new chunk; CPU per step and per mobility evaluation, split
  into the parts above by the counts of each per chunk (the rest is scipy's BDF and the system's
  glue). The two solvers must stay bit for bit on the same trajectory (checked after every
  chunk), so they do the same work.

The old code is the package at ``--baseline`` (default: the commit before the bead forces came
from one kernel launch), read from the git history into private modules: its forces, force
kernels, system, multipole and lubrication models.

Usage (from the repository root)::

    python bench/overhead_cost.py [--repeats 15] [--chunks 12] [--steps 25]

It prints the tables and writes them to ``bench/results/overhead_cost.md``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

os.environ.setdefault("TILOOP_THREADS", "1")  # a run uses one core

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BASELINE = "1704ebd"
"""The last commit with one kernel launch per force and ``np.add.at`` in the Jacobian."""
STATE = REPO / "studies" / "paper" / "state" / "flat" / "flat_B040000.json"
ORDER = 2

SOURCES = {
    "old_kernel_forces": "kernels/forces.py",
    "old_forces": "tiloop/model/forces.py",
    "old_system": "tiloop/model/system.py",
    "old_multipole": "tiloop/model/hydro/multipole.py",
    "old_lubrication": "tiloop/model/hydro/lubrication.py",
}
RENAMES = {
    "from tiloop.kernels import forces as kern": "import old_kernel_forces as kern",
    "from tiloop.model import forces as F": "import old_forces as F",
    "from tiloop.model.hydro.multipole import": "from old_multipole import",
}


def load_baseline(commit: str, folder: Path) -> dict[str, ModuleType]:
    """The old modules at ``commit`` (see :data:`SOURCES`), imported from ``folder``."""
    import importlib

    for name, path in SOURCES.items():
        text = subprocess.run(
            ["git", "-C", str(REPO), "show", f"{commit}:{path}"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        for old, new in RENAMES.items():
            text = text.replace(old, new)
        (folder / f"{name}.py").write_text(text)
    sys.path.insert(0, str(folder))
    return {name: importlib.import_module(name) for name in SOURCES}


def systems(old: dict[str, ModuleType]) -> tuple[Any, dict[str, Any]]:
    """The scene, and the system of each code built from it: ``{"old": ..., "new": ...}``."""
    from tiloop.io.state import load_state
    from tiloop.model import scene as scenes
    from tiloop.model import system as new_system

    state = load_state(STATE)
    scene = scenes.loads(state["scene"])
    old_sys = old["old_system"].build(scene)
    old_sys.mobility = old["old_lubrication"].LubricatedMultipole(order=ORDER)
    return (scene, np.array(state["positions"], dtype=np.float64)), {
        "old": old_sys,
        "new": new_system.build(scene),
    }


def part_calls(system: Any, configurations: list[np.ndarray]) -> dict[str, Callable[[], Any]]:
    """The timed calls of one code: the parts of an evaluation, the forces, the Jacobian."""
    model = system.mobility
    r = configurations[0]
    l_pp = model._schur_factor(r)
    dzeta = model._friction_correction(r)
    rows = 3 * len(r)
    given = type(model)(order=ORDER)  # the rest of an evaluation alone: its inputs handed in
    given._schur_factor = lambda x: l_pp
    given._friction_correction = lambda x: dzeta.copy()  # overwritten by the algebra

    def matrix() -> Any:  # a configuration not cached: the two alternate
        return model.matrix(configurations[model.evaluations % len(configurations)])

    def light() -> Any:  # the same with the fill, Cholesky and lubrication handed in
        return given.matrix(configurations[given.evaluations % len(configurations)])

    from scipy.linalg import lapack

    from tiloop.kernels import multipole as kernel
    from tiloop.model.hydro import multipole

    tab = multipole.tables(ORDER)  # both codes: the same kernel and tables
    layout = multipole._rigid_last(len(r), tab.size)
    buffer = np.empty((len(r) * tab.size, len(r) * tab.size))

    def fill_and_factor(clock: Callable[[], float]) -> tuple[float, float]:
        t0 = clock()
        m = kernel.galerkin_matrix(r, tab, layout, upper_only=True, out=buffer)
        t1 = clock()
        lapack.dpotrf(m.T, lower=1, overwrite_a=1, clean=0)
        return t1 - t0, clock() - t1

    return {
        "matrix": matrix,
        "schur": lambda: model._schur_factor(r),
        "fill_and_factor": fill_and_factor,
        "lubrication": lambda: model._friction_correction(r),
        "light": light,
        "algebra": lambda: given._mobility_rows(r, rows),
        "copy": dzeta.copy,
        "forces": lambda: system.total_forces(r),
        "jacobian": lambda: system.total_jacobian(r),
    }


CALLS = {
    "matrix": 2,
    "schur": 2,
    "fill_and_factor": 2,
    "lubrication": 5,
    "light": 5,
    "algebra": 5,
    "copy": 5,
}
"""Calls per repeat of each part (the others: 20)."""


def time_parts(calls: dict[str, Callable[[], Any]], clock: Callable[[], float]) -> dict[str, float]:
    """One repeat of every call of :func:`part_calls`, seconds per call; and the parts of an
    evaluation derived from them (``algebra`` less the copy of its input, ``python``: the
    evaluation with its inputs handed in less the algebra)."""
    out = {}
    for name, call in calls.items():
        times = CALLS.get(name, 20)
        if name == "fill_and_factor":
            split = [call(clock) for _ in range(times)]
            out["fill"] = sum(t[0] for t in split) / times
            out["cholesky"] = sum(t[1] for t in split) / times
            continue
        t0 = clock()
        for _ in range(times):
            call()
        out[name] = (clock() - t0) / times
    out["around"] = out["schur"] - out["fill"] - out["cholesky"]
    out["algebra"] -= out["copy"]
    out["python"] = out["light"] - out["copy"] - out["algebra"]
    return out


def solver(system: Any, positions: np.ndarray, rtol: float, atol: float) -> Any:
    """The default integrator's solver from ``positions`` at t = 0."""
    from tiloop.run.integrate import MovingFrame, StepwiseBDF

    y = positions.ravel()
    frame = MovingFrame.at(system, 0.0, y)
    return StepwiseBDF(system, frame, 0.0, frame.local(y), 1e9, rtol, atol)


def counts(system: Any) -> dict[str, int]:
    """Mobility evaluations, force sums (``total_forces``) and Jacobians so far."""
    return {
        "evaluations": system.mobility.evaluations,
        "forces": system.forces[0].evaluations["forces"],
        "jacobians": system.jacobian_evaluations,
    }


def chunk(run: Any, steps: int, clock: Callable[[], float]) -> tuple[float, dict[str, int]]:
    """Seconds of ``steps`` solver steps and what they counted."""
    before = counts(run.system)
    t0 = clock()
    for _ in range(steps):
        run.step()
    seconds = clock() - t0
    after = counts(run.system)
    return seconds, {key: after[key] - before[key] for key in after}


def measure(
    repeats: int, chunks: int, steps: int, baseline: str
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Interleave old and new: the parts, then the run; medians and totals per code."""
    from tiloop.bench.ladder import lu_call

    clock = time.process_time
    lu = lu_call()
    with tempfile.TemporaryDirectory() as tmp:
        old = load_baseline(baseline, Path(tmp))
        (scene, positions), codes = systems(old)
        turn = np.array(
            [[np.cos(1e-4), -np.sin(1e-4), 0], [np.sin(1e-4), np.cos(1e-4), 0], [0, 0, 1]]
        )
        configurations = [positions, positions @ turn.T]
        calls = {code: part_calls(system, configurations) for code, system in codes.items()}
        same = {
            "matrix": np.array_equal(
                codes["old"].mobility.matrix(positions), codes["new"].mobility.matrix(positions)
            ),
            "forces": np.array_equal(
                codes["old"].total_forces(positions), codes["new"].total_forces(positions)
            ),
            "jacobian": np.array_equal(
                codes["old"].total_jacobian(positions), codes["new"].total_jacobian(positions)
            ),
        }
        for code in codes:  # warm-up: kernels compiled, caches filled
            time_parts(calls[code], clock)
        parts: dict[str, list[dict[str, float]]] = {code: [] for code in codes}
        lu_times = []
        for _ in range(repeats):
            for code in codes:
                parts[code].append(time_parts(calls[code], clock))
            t0 = clock()
            lu()
            lu_times.append(clock() - t0)
        rtol, atol = scene.run.rtol, scene.run.atol
        runs = {code: solver(system, positions, rtol, atol) for code, system in codes.items()}
        for code in codes:  # warm-up: the solver's first steps are short and of order 1
            chunk(runs[code], steps, clock)
        totals = {code: {"seconds": 0.0, "steps": 0} for code in codes}
        per_eval: dict[str, list[float]] = {code: [] for code in codes}
        identical = True
        for _ in range(chunks):
            for code in codes:
                seconds, counted = chunk(runs[code], steps, clock)
                per_eval[code].append(seconds / counted["evaluations"])
                totals[code]["seconds"] += seconds
                totals[code]["steps"] += steps
                for key, value in counted.items():
                    totals[code][key] = totals[code].get(key, 0) + value
            identical &= runs["old"].y.tobytes() == runs["new"].y.tobytes()
    part_medians = {
        code: {name: statistics.median(s[name] for s in samples) for name in samples[0]}
        for code, samples in parts.items()
    }
    part_medians["ratio"] = {
        name: statistics.median(
            n[name] / o[name] for o, n in zip(parts["old"], parts["new"], strict=True)
        )
        for name in parts["old"][0]
    }
    summary = {
        "lu": statistics.median(lu_times),
        "same": same,
        "identical": identical,
        "t": float(runs["new"].t),
        "per_evaluation": {code: statistics.median(v) for code, v in per_eval.items()},
        "ratio": statistics.median(
            n / o for o, n in zip(per_eval["old"], per_eval["new"], strict=True)
        ),
    }
    return part_medians, {"totals": totals, **summary}


PARTS = {
    "Galerkin fill kernel": "fill",
    "864 x 864 Cholesky": "cholesky",
    "Python around them": "around",
    "lubrication kernel": "lubrication",
    "216 x 216 algebra": "algebra",
    "Python rest": "python",
    "Mobility.matrix": "matrix",
    "System.total_forces": "forces",
    "System.total_jacobian": "jacobian",
}
"""Rows of the per-call table and the measurements they show."""


def tables(parts: dict[str, Any], run: dict[str, Any], args: argparse.Namespace) -> str:
    """The Markdown report of :func:`measure`."""
    from tiloop.bench.ladder import machine

    lu = run["lu"]
    same = run["same"]
    lines = [
        "# Overhead of one mobility evaluation: multipole L = 2 + lubrication, N = 36, B = 40000",
        "",
        f"Machine: {machine()}; load average {os.getloadavg()[0]:.1f} at the end; process CPU "
        f"time, one thread; old = {args.baseline}, new = the working tree, interleaved.",
        f"Yardstick: scipy LU of 864 x 864, median {lu * 1e3:.2f} ms.",
        f"Old and new give the same numbers bit for bit: mobility {same['matrix']}, forces "
        f"{same['forces']}, Jacobian {same['jacobian']}; the two runs below stay on the same "
        f"state bit for bit: {run['identical']}.",
        "",
        f"## Per call (median of {args.repeats} repeats)",
        "",
        "| part | old ms | new ms | new / old | old / LU | new / LU |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for label, key in PARTS.items():
        o, n = parts["old"][key], parts["new"][key]
        lines.append(
            f"| {label} | {o * 1e3:.3f} | {n * 1e3:.3f} | {parts['ratio'][key]:.2f} | "
            f"{o / lu:.3f} | {n / lu:.3f} |"
        )
    lines += [
        "",
        "Galerkin fill kernel and 864 x 864 Cholesky: the two calls of `_schur_factor` timed "
        "alone, back to back; Python around them: `_schur_factor` (overlap check, the two, "
        "copy of L_PP) less the two; lubrication kernel: `_friction_correction`; 216 x 216 "
        "algebra: `_mobility_rows` with those two handed in (two triangular products, a 216 x "
        "216 Cholesky, a triangular solve, X^T X, and the numpy around them); Python rest: "
        "`Mobility.matrix` with those two handed in, less the algebra (validation, cache). "
        "new / old: median of the ratios of the repeats.",
        "",
        f"## The run: {args.chunks} chunks of {args.steps} steps per code, after {args.steps} "
        f"steps of warm-up (t = {run['t']:.1f} at the end)",
        "",
        "| per mobility evaluation | old ms | new ms | new / old | old / LU | new / LU |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    spread = {}
    for code, total in run["totals"].items():
        e, p = total["evaluations"], parts[code]
        forces = total["forces"] / e * p["forces"]
        jacobian = total["jacobians"] / e * p["jacobian"]
        whole = total["seconds"] / e
        spread[code] = {
            "Galerkin fill kernel": p["fill"],
            "864 x 864 Cholesky": p["cholesky"],
            "Python around them": p["around"],
            "lubrication kernel": p["lubrication"],
            "216 x 216 algebra": p["algebra"],
            "mobility's Python rest": p["python"],
            "bead forces": forces,
            "force Jacobian": jacobian,
            "BDF and system (rest)": whole - p["matrix"] - forces - jacobian,
            "total": whole,
        }
    for name in spread["old"]:
        o, n = spread["old"][name], spread["new"][name]
        lines.append(
            f"| {name} | {o * 1e3:.3f} | {n * 1e3:.3f} | {n / o:.2f} | {o / lu:.3f} | "
            f"{n / lu:.3f} |"
        )
    o, n = run["per_evaluation"]["old"], run["per_evaluation"]["new"]
    lines += [
        f"| total, median chunk | {o * 1e3:.3f} | {n * 1e3:.3f} | {run['ratio']:.2f} | "
        f"{o / lu:.3f} | {n / lu:.3f} |",
        "",
        "| run | old | new |",
        "| --- | --- | --- |",
    ]
    for key, label in (
        ("steps", "steps"),
        ("evaluations", "mobility evaluations"),
        ("forces", "force sums"),
        ("jacobians", "force Jacobians"),
    ):
        lines.append(f"| {label} | {run['totals']['old'][key]} | {run['totals']['new'][key]} |")
    lines += [
        "",
        "Per evaluation: the mobility's parts as measured per call; bead forces and force "
        "Jacobian: their cost per call times the calls per evaluation in the run; BDF and "
        "system: the run's CPU per evaluation less all those (scipy's BDF: Newton iterations, "
        "108 x 108 LU and solves; the system's and the solver's Python); total: the run's CPU "
        "over its evaluations; total, median chunk: the median over chunks (its new / old: the "
        "median of the ratios of the chunks, old and new run back to back).",
    ]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=15, help="repeats of the per-call parts")
    parser.add_argument("--chunks", type=int, default=12, help="timed chunks of the run per code")
    parser.add_argument("--steps", type=int, default=25, help="solver steps per chunk")
    parser.add_argument("--baseline", default=BASELINE, help="git commit of the old code")
    parser.add_argument("--out", type=Path, default=REPO / "bench" / "results")
    args = parser.parse_args()
    parts, run = measure(args.repeats, args.chunks, args.steps, args.baseline)
    text = tables(parts, run, args)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "overhead_cost.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
