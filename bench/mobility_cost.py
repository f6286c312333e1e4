"""Cost of one mobility evaluation of the paper's model, split into its parts, old code vs new.

The paper's model is the multipole method at L = 2 with the lubrication correction, for the flat
N = 36 ring tilted by 16 degrees. Per evaluation this prints and writes to
``bench/results/mobility_cost.md`` (``mobility_cost_cpu.md`` with ``--clock cpu``): the Galerkin
fill (Taichi kernel), the factorization of the 864 x 864 Galerkin matrix, the lubrication
correction (Taichi kernel), the rest (the 216 x 216 algebra, Python) and the total of
``Mobility.matrix``, each in milliseconds and as a ratio to a scipy LU factorization of an
864 x 864 matrix timed right after it (median of the ratios, which keeps them meaningful on a
loaded machine).

The old code is the package at ``--baseline`` (default: the commit before the rewrite of the
fill and factorization), read from the git history into private modules, so both run in the
same process on the same machine, interleaved.

Usage (from the repository root)::

    python bench/mobility_cost.py                 # 40 repeats, wall clock
    python bench/mobility_cost.py --clock cpu     # process CPU time instead of wall time
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("TILOOP_THREADS", "1")  # a run uses one core

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BASELINE = "c93dfa3"
"""The last commit with the old fill (sorted (a, b) table, lower triangle, cho_factor)."""

N, ORDER, TILT = 36, 2, 16.0
PARTS = ("fill", "factorization", "lubrication", "rest", "total")


def load_baseline(commit: str, folder: Path) -> Any:
    """The old multipole and lubrication modules (and their kernels) at ``commit``.

    Returns
    -------
    module
        The old ``tiloop.multipole``, whose kernels and lubrication are the old ones too.
    """
    sources = {
        "old_kernel_multipole": "kernels/multipole.py",
        "old_kernel_lubrication": "kernels/lubrication.py",
        "old_multipole": "tiloop/multipole.py",
        "old_lubrication": "tiloop/lubrication.py",
    }
    renames = {
        "from tiloop.kernels import multipole as kernel": "import old_kernel_multipole as kernel",
        "import tiloop.kernels.multipole as kernel_module": "import old_kernel_multipole as "
        "kernel_module",
        "from tiloop.kernels import lubrication as kernel": "import old_kernel_lubrication as "
        "kernel",
        "import tiloop.multipole as multipole_module": "import old_multipole as multipole_module",
        "from tiloop.multipole import": "from old_multipole import",
        "from tiloop import lubrication": "import old_lubrication as lubrication",
        # names the package has moved since
        "from tiloop.scene import MAX_MULTIPOLE_ORDER": "MAX_MULTIPOLE_ORDER = 6",
        "from tiloop import resistance": "from tiloop.model.hydro import resistance",
    }
    for name, path in sources.items():
        text = subprocess.run(
            ["git", "-C", str(REPO), "show", f"{commit}:{path}"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        for old, new in renames.items():
            text = text.replace(old, new)
        (folder / f"{name}.py").write_text(text)
    sys.path.insert(0, str(folder))
    spec = importlib.util.spec_from_file_location("old_multipole", folder / "old_multipole.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["old_multipole"] = module
    spec.loader.exec_module(module)
    return module


def old_parts(old: Any, r: np.ndarray) -> dict[str, Callable[[], Any]]:
    """Timed calls of the old code: fill and factorization run back to back."""
    import old_kernel_multipole as kernel
    import old_lubrication
    import scipy.linalg as sla

    model = old.Multipole(ORDER, lubrication=True)
    tab = old.tables(ORDER)
    perm = old._rigid_last(N, tab.size)
    return {
        "fill": lambda: kernel.galerkin_matrix(r, tab, perm, lower_only=True),
        "factorization": lambda m: sla.cho_factor(
            m.T, lower=False, overwrite_a=True, check_finite=False
        ),
        "lubrication": lambda: old_lubrication.friction_correction(r, ORDER),
        "total": model,
    }


def new_parts(r: np.ndarray) -> dict[str, Callable[[], Any]]:
    """Timed calls of the current code: fill and factorization run back to back."""
    from scipy.linalg import lapack

    import tiloop
    from tiloop.kernels import multipole as kernel
    from tiloop.model.hydro import lubrication, multipole

    model = tiloop.mobility("multipole", order=ORDER, lubrication=True)
    tab = multipole.tables(ORDER)
    layout = multipole._rigid_last(N, tab.size)
    buffer = np.empty((N * tab.size, N * tab.size))
    return {
        "fill": lambda: kernel.galerkin_matrix(r, tab, layout, upper_only=True, out=buffer),
        "factorization": lambda m: lapack.dpotrf(m.T, lower=1, overwrite_a=1, clean=0),
        "lubrication": lambda: lubrication.friction_correction(r, ORDER),
        "total": model,
    }


def measure(
    parts: dict[str, Any], configurations: list[np.ndarray], lu: Callable[[], Any], clock
) -> dict[str, tuple[float, float]]:
    """One repeat: every part, each followed by the yardstick LU; seconds and ratios."""
    out = {}
    t0 = clock()
    m = parts["fill"]()
    t1 = clock()
    parts["factorization"](m)
    t2 = clock()
    lu()
    t3 = clock()
    out["fill"] = (t1 - t0, (t1 - t0) / (t3 - t2))
    out["factorization"] = (t2 - t1, (t2 - t1) / (t3 - t2))
    t0 = clock()
    parts["lubrication"]()
    t1 = clock()
    lu()
    t2 = clock()
    out["lubrication"] = (t1 - t0, (t1 - t0) / (t2 - t1))
    model = parts["total"]
    r = configurations[model.evaluations % len(configurations)]  # never a cache hit
    t0 = clock()
    model.matrix(r)
    t1 = clock()
    lu()
    t2 = clock()
    out["total"] = (t1 - t0, (t1 - t0) / (t2 - t1))
    return out


def run(repeats: int, clock_name: str, baseline: str) -> tuple[str, list[dict[str, Any]]]:
    """Interleave old and new for ``repeats`` rounds; the Markdown table and its rows."""
    from tiloop.bench.ladder import LU_SIZE, lu_call, machine
    from tiloop.kernels import backend
    from tiloop.run.initial import circle

    backend.get()
    load = os.getloadavg()[0]
    clock = time.process_time if clock_name == "cpu" else time.perf_counter
    base = circle(N, 1.01, TILT)
    turn = np.array([[np.cos(1e-3), -np.sin(1e-3), 0], [np.sin(1e-3), np.cos(1e-3), 0], [0, 0, 1]])
    configurations = [base, base @ turn.T]
    with tempfile.TemporaryDirectory() as tmp:
        old = load_baseline(baseline, Path(tmp))
        variants = {f"old ({baseline})": old_parts(old, base), "new": new_parts(base)}
        check = np.max(
            np.abs(
                variants["new"]["total"].matrix(base)
                - old.Multipole(ORDER, lubrication=True).matrix(base)
            )
        )
        scale = np.max(np.abs(variants["new"]["total"].matrix(base)))
        lu = lu_call()
        samples: dict[str, list[dict[str, tuple[float, float]]]] = {k: [] for k in variants}
        for parts in variants.values():  # warm-up: compilation, tables, caches
            measure(parts, configurations, lu, clock)
        lu_alone = []
        for _ in range(repeats):
            for name, parts in variants.items():
                samples[name].append(measure(parts, configurations, lu, clock))
            t0 = clock()
            lu()
            lu_alone.append(clock() - t0)
    rows = []
    for name, runs in samples.items():
        row: dict[str, Any] = {"code": name}
        for part in ("fill", "factorization", "lubrication", "total"):
            row[part] = (
                statistics.median(s[part][0] for s in runs),
                statistics.median(s[part][1] for s in runs),
            )
        rest = [
            s["total"][0] - s["fill"][0] - s["factorization"][0] - s["lubrication"][0] for s in runs
        ]
        rest_ratio = [
            s["total"][1] - s["fill"][1] - s["factorization"][1] - s["lubrication"][1] for s in runs
        ]
        row["rest"] = (statistics.median(rest), statistics.median(rest_ratio))
        rows.append(row)
    lines = [
        f"# Cost of one mobility evaluation: multipole L = {ORDER} + lubrication, N = {N}",
        "",
        f"Machine: {machine()}; load average {load:.1f} at the start; clock: "
        f"{clock_name}; {repeats} repeats, old and new interleaved.",
        f"Yardstick: scipy LU of {LU_SIZE} x {LU_SIZE}, median "
        f"{statistics.median(lu_alone) * 1e3:.2f} ms; each ratio is the median of (part / the "
        "LU timed right after it).",
        f"New vs old translational mobility: max |difference| / max |entry| = {check / scale:.1e}.",
        "",
        "| code | "
        + " | ".join(f"{p} ms" for p in PARTS)
        + " | "
        + " | ".join(f"{p} / LU" for p in PARTS)
        + " |",
        "| --- " * (1 + 2 * len(PARTS)) + "|",
    ]
    for row in rows:
        ms = " | ".join(f"{row[p][0] * 1e3:.2f}" for p in PARTS)
        ratio = " | ".join(f"{row[p][1]:.3f}" for p in PARTS)
        lines.append(f"| {row['code']} | {ms} | {ratio} |")
    lines += [
        "",
        "fill: Galerkin matrix kernel; factorization: Cholesky of the 864 x 864 Galerkin "
        "matrix; lubrication: the correction kernel with its Python wrapper; rest: total minus "
        "those (the 216 x 216 algebra, overlap check, Python); total: `Mobility.matrix` at a "
        "configuration not cached.",
    ]
    return "\n".join(lines) + "\n", rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=40)
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    parser.add_argument("--baseline", default=BASELINE, help="git commit of the old code")
    parser.add_argument("--out", type=Path, default=REPO / "bench" / "results")
    args = parser.parse_args()
    text, _ = run(args.repeats, args.clock, args.baseline)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    name = "mobility_cost.md" if args.clock == "wall" else "mobility_cost_cpu.md"
    (args.out / name).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
