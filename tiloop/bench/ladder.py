"""``tiloop bench``: what accuracy costs in time, measured on this machine.

Three tables, each printed and written as Markdown and CSV into ``--out``:

1. ``mobility``: the mobility ladder for the flat N = 36 ring (horizontal, tilted by 16
   degrees, and vertical): seconds per evaluation (median of repeats), the
   ratio to a scipy LU factorization of an 864 x 864 matrix timed right after each evaluation
   (median of the ratios), and the relative error of the mobility matrix
   and of the mean settling velocity against the most precise model measured.
2. ``integrators``: the paper's loop (N = 36, flat start at 16 degrees) at B = 5000 and
   B = 14098 over a fixed interval, each method and tolerance: mobility evaluations per time
   unit, wall seconds per 1000 time units, and the error of theta and of the centre of mass at
   the end against a tight-tolerance BDF reference.
3. ``scaling``: time per evaluation against N, with the fitted exponent.

BLAS runs on one thread while timing (as the Fortran yardstick did); Taichi uses
``TILOOP_THREADS`` (default: all cores).
"""

from __future__ import annotations

import csv
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tiloop.run.initial import circle

LU_SIZE = 864
"""Size of the yardstick LU factorization: the L = 2 multipole system of 36 spheres."""


@dataclass(frozen=True)
class Model:
    """One rung of the hydrodynamic ladder."""

    name: str
    options: dict[str, Any]

    @property
    def label(self) -> str:
        if self.name != "multipole":
            return self.name
        lub = " + lub" if self.options["lubrication"] else ""
        return f"multipole L={self.options['order']}{lub}"

    def scene_table(self) -> dict[str, Any]:
        """The scene's ``[hydrodynamics]`` table of this rung."""
        return {"model": self.name, **self.options}


RINGS = (("horizontal", 0.0), ("tilted 16", 16.0), ("vertical", 90.0))
"""Orientations of the flat N = 36 ring: name and polar angle of its normal [degrees] (the
vertical ring lies in the y-z plane; by its symmetry it settles exactly as in the x-z plane)."""


def median_time(fn: Callable[[], Any], repeats: int, budget: float = 5.0) -> float:
    """Median wall seconds of ``fn()`` over ``repeats`` calls (fewer if over ``budget`` s)."""
    fn()  # warm-up: compilation, caches
    samples = []
    start = time.perf_counter()
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
        if time.perf_counter() - start > budget and len(samples) >= 3:
            break
    return statistics.median(samples)


def lu_call() -> Callable[[], Any]:
    """The yardstick: ``scipy.linalg.lu_factor`` of a well-conditioned 864 x 864 matrix."""
    import scipy.linalg as sla

    rng = np.random.default_rng(0)
    a = rng.standard_normal((LU_SIZE, LU_SIZE)) + LU_SIZE * np.eye(LU_SIZE)
    return lambda: sla.lu_factor(a, check_finite=False)


def lu_yardstick(repeats: int = 15) -> float:
    """Median seconds of the yardstick LU factorization."""
    return median_time(lu_call(), repeats)


def paired_ratio(fn: Callable[[], Any], repeats: int, budget: float = 5.0) -> tuple[float, float]:
    """Median seconds of ``fn()`` and median of its ratio to the yardstick LU timed right after.

    Alternating the two calls makes the ratio robust to a machine whose load changes.
    """
    lu = lu_call()
    fn(), lu()
    seconds, ratios = [], []
    start = time.perf_counter()
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        t1 = time.perf_counter()
        lu()
        t2 = time.perf_counter()
        seconds.append(t1 - t0)
        ratios.append((t1 - t0) / (t2 - t1))
        if time.perf_counter() - start > budget and len(seconds) >= 3:
            break
    return statistics.median(seconds), statistics.median(ratios)


def available_ladder(max_order: int) -> list[Model]:
    """Free-draining, RPY and every multipole order up to ``max_order``, with and without
    lubrication."""
    from tiloop.model.hydro.multipole import MAX_ORDER  # heavy: only as a benchmark runs

    models = [Model("free-draining", {}), Model("rpy", {})]
    for order in range(1, min(max_order, MAX_ORDER) + 1):
        models += [
            Model("multipole", {"order": order, "lubrication": lub}) for lub in (False, True)
        ]
    return models


def mobility_ladder(models: list[Model], repeats: int) -> list[dict[str, Any]]:
    """Rows of table 1; the reference is the last (most precise) model of ``models``."""
    import tiloop  # heavy: only as a benchmark runs

    rows = []
    for orientation, tilt in RINGS:
        r = circle(36, 1.01, tilt)
        forces = np.tile([0.0, 0.0, -1.0], (len(r), 1))
        results = []
        for model in models:
            mob = tiloop.mobility(model.name, **model.options)
            seconds, ratio = paired_ratio(lambda m=mob, r=r: m._matrix(r), repeats)
            mu = mob.matrix(r)
            results.append((model, seconds, ratio, mu, -(mu @ forces.ravel())[2::3].mean()))
        _, _, _, mu_ref, v_ref = results[-1]
        for model, seconds, ratio, mu, v in results:
            rows.append(
                {
                    "ring": orientation,
                    "model": model.label,
                    "s_per_eval": seconds,
                    "ratio_to_lu864": ratio,
                    "settling_velocity": v,
                    "rel_err_velocity": abs(v - v_ref) / abs(v_ref),
                    "rel_err_matrix": np.linalg.norm(mu - mu_ref) / np.linalg.norm(mu_ref),
                }
            )
    return rows


def _run(model: Model, B: float, t_end: float, method: str, rtol: float):
    """One run in memory; its result, and theta and the centre of mass at the end."""
    from tiloop.analysis import observables  # heavy: only as a benchmark runs
    from tiloop.model.scene import from_tables  # heavy: only as a benchmark runs
    from tiloop.run.simulation import Simulation  # heavy: only as a benchmark runs
    from tiloop.run.writers import Memory  # heavy: only as a benchmark runs

    scene = from_tables(
        {
            "title": f"bench: B = {B:g}, {model.label}, {method} rtol {rtol:g}",
            "fibre": {"beads": 36, "B": B},
            "initial": {"tilt_deg": 16},
            "hydrodynamics": model.scene_table(),
            "run": {
                "t_end": t_end,
                "output_every": t_end,
                "method": method,
                "rtol": rtol,
                "atol": rtol * 1e-2,
            },
        }
    )
    frames = Memory()
    result = Simulation.from_scene(scene, [frames]).run()
    obs = observables.compute(frames.times, frames.positions)
    return result, obs["theta"][-1], obs["com"][-1]


def integrator_ladder(
    model: Model, Bs: tuple[float, ...], t_end: float, ladder: list[tuple[str, float]]
) -> list[dict[str, Any]]:
    """Rows of table 2, each against BDF at rtol 1e-10 over the same interval."""
    rows = []
    for B in Bs:
        _, theta_ref, com_ref = _run(model, B, t_end, "bdf", 1e-10)
        for method, rtol in ladder:
            result, theta, com = _run(model, B, t_end, method, rtol)
            stats = result.statistics
            rows.append(
                {
                    "B": B,
                    "model": model.label,
                    "method": method,
                    "rtol": rtol,
                    "status": result.message,
                    "mobility_evals_per_time": stats["mobility_evaluations"] / t_end,
                    "wall_s_per_1000": stats["wall_seconds"] * 1000.0 / t_end,
                    "theta_error_deg": abs(theta - theta_ref),
                    "com_error": float(np.linalg.norm(com - com_ref)),
                }
            )
    return rows


def scaling(model: Model, sizes: list[int], repeats: int) -> list[dict[str, Any]]:
    """Rows of table 3 for one model; the last row holds the fitted exponent."""
    import tiloop  # heavy: only as a benchmark runs

    mob = tiloop.mobility(model.name, **model.options)
    rows = []
    for n in sizes:
        r = circle(n, 1.01)
        seconds = median_time(lambda r=r: mob._matrix(r), repeats, budget=10.0)
        rows.append({"model": model.label, "N": n, "s_per_eval": seconds, "exponent": ""})
    if len(rows) >= 2:
        logn = np.log([row["N"] for row in rows])
        logt = np.log([row["s_per_eval"] for row in rows])
        slope = np.polyfit(logn[-3:], logt[-3:], 1)[0]
        rows[-1]["exponent"] = f"{slope:.2f} (fit of the last 3 sizes)"
    return rows


def write_table(rows: list[dict[str, Any]], out: Path, name: str, header: str) -> str:
    """Write ``name.md`` and ``name.csv`` in ``out``; return the Markdown text."""
    out.mkdir(parents=True, exist_ok=True)
    keys = list(rows[0])
    with open(out / f"{name}.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    lines = [f"## {header}", "", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(_cell(row[k]) for k in keys) + " |" for row in rows]
    text = "\n".join(lines) + "\n"
    (out / f"{name}.md").write_text(text)
    return text


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.0f}" if value.is_integer() and abs(value) < 1e7 else f"{value:.4g}"
    return str(value)


def machine() -> str:
    """One line describing this machine and the backend."""
    from tiloop.kernels import backend  # heavy: only as a benchmark runs

    info = backend.get()
    try:
        cpu = next(
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        )
    except (OSError, StopIteration):
        cpu = platform.processor() or "unknown CPU"
    import os

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (
        f"{cpu}, {cores} cores, Python {platform.python_version()}, numpy {np.__version__}, "
        f"Taichi {info.taichi_version} on {info.arch} ({info.threads} threads), "
        f"BLAS {info.blas_threads} thread(s)"
    )


TABLES = ("mobility", "integrators", "modes", "scaling")
"""The tables :func:`report` can measure."""


def report(out: Path, tables: tuple[str, ...] = TABLES, quick: bool = False) -> str:
    """Measure ``tables`` on this machine, write them to ``out`` and return the report (markdown).

    ``quick`` measures a subset that takes a few minutes.
    """
    from threadpoolctl import threadpool_limits

    texts = [f"# tiloop bench{' --quick' if quick else ''}", "", f"Machine: {machine()}", ""]
    with threadpool_limits(limits=1, user_api="blas"):
        lu = lu_yardstick()
        texts.append(f"Yardstick: scipy LU of {LU_SIZE} x {LU_SIZE}: {lu * 1e3:.2f} ms (median)\n")
        ladder = available_ladder(max_order=3 if quick else 6)
        precise = next(
            (
                m
                for m in reversed(ladder)
                if m.options.get("order") == 2 and m.options.get("lubrication")
            ),
            Model("rpy", {}),
        )
        if "mobility" in tables:
            rows = mobility_ladder(ladder, repeats=5 if quick else 15)
            texts.append(write_table(rows, out, "mobility", "Mobility ladder, N = 36 flat ring"))
        if "integrators" in tables:
            if quick:
                t_end, Bs = 200.0, (5000.0,)
                quick_ladder = [
                    ("bdf", 1e-4),
                    ("bdf-step", 1e-4),
                    ("bdf-step", 1e-6),
                    ("lsoda", 1e-6),
                    ("rk45", 1e-6),
                ]
                ladders = [(Model("rpy", {}), quick_ladder)]
            else:
                # implicit methods with the paper's model; explicit ones need ~100 evaluations
                # per time unit whatever the mobility, so they are measured with RPY
                t_end, Bs = 500.0, (5000.0, 14098.0)
                implicit = [
                    (m, tol)
                    for m in ("bdf-step", "bdf", "radau", "lsoda")
                    for tol in (1e-4, 1e-6, 1e-8)
                ]
                explicit = [("bdf", 1e-6), ("rk45", 1e-6), ("dop853", 1e-6)]
                ladders = [(precise, implicit), (Model("rpy", {}), explicit)]
            rows = [
                row
                for model, ladder in ladders
                for row in integrator_ladder(model, Bs, t_end, ladder)
            ]
            texts.append(
                write_table(rows, out, "integrators", f"Integrator ladder, t in [0, {t_end:g}]")
            )
        if "modes" in tables:
            from tiloop.bench import modes as bench_modes  # heavy: only as a benchmark runs

            t_window = 200.0 if quick else 1000.0
            cases = bench_modes.CASES[:1] if quick else bench_modes.CASES
            ladder = (("bdf", 1e-4), ("bdf-step", 1e-5)) if quick else bench_modes.LADDER
            rows = bench_modes.ladder_rows(t_window, cases, ladder)
            header = f"Modes, L = 2 + lubrication, t in [0, {t_window:g}] from the attractor"
            texts.append(write_table(rows, out, "modes", header))
            bench_modes.write_pareto(rows, out / "accuracy_cost.png")
            texts.append("Accuracy against cost: accuracy_cost.png\n")
        if "scaling" in tables:
            rows = scaling(Model("rpy", {}), [36, 100, 300] if quick else [36, 100, 300, 1000], 5)
            l2 = Model("multipole", {"order": 2, "lubrication": precise.name == "multipole"})
            rows += scaling(l2, [36, 72] if quick else [36, 72, 144, 300], 3)
            texts.append(write_table(rows, out, "scaling", "Scaling with N (flat ring)"))
    text = "\n".join(texts)
    (out / ("bench_quick.md" if quick else "bench.md")).write_text(text)
    return text
