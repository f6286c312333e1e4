"""What a Jacobian of the motion and a directional derivative cost, against differences.

At the tilted state of the paper study at B = 13501 (N = 36), for multipole L = 2, 3, 4 with and
without lubrication and for RPY, on one core, in one run, each model's rows:

- the Jacobian with ``C = (d mu / d r) . F`` by Richardson differences (``exact=False``, the
  baseline: the code before); at L = 4 (about a second an evaluation) it is computed once for
  the comparison and its time given as its evaluations times one evaluation;
- the full Jacobian ``J = mu dF/dr + C`` with ``mu`` and ``C`` from one linearization of the
  mobility (:func:`tiloop.dynamics.jacobian.jacobian`), with the largest difference from the
  differenced one relative to the largest entry of ``J``, and the share of the forces' ``F``
  and ``dF/dr`` (:mod:`tiloop.model.forces`) in its time;
- the linearization alone (:meth:`tiloop.model.hydro.Mobility.linearization`: one evaluation,
  what it computed kept);
- the directional derivative ``dv = mu dF + C dr`` along one random direction, matrix-free
  (:meth:`tiloop.model.hydro.models.Linearization.jvp`, the linearization given), with the largest
  difference of its part ``C dr`` from ``C`` formed times ``dr``, relative to the largest
  entry of the latter.

The unit is the CPU time of one mobility evaluation (``Mobility.matrix``) of the same model,
timed just before each timed call: the evaluation-equivalents are the median over ``--repeat``
such pairs of their ratio (the JVP: the mean of 10 consecutive calls, against the evaluation
before them). Every timed call but the JVP's is made at a configuration of its own (the
positions moved by 1e-12 d), so that no mobility comes from the cache. It prints the table
and writes ``bench/results/jacobian_cost.md`` and ``.json``.

    python bench/jacobian_cost.py [--quick] [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("TILOOP_THREADS", "1")

import numpy as np  # noqa: E402

from tiloop.dynamics import jacobian  # noqa: E402
from tiloop.io import sources  # noqa: E402
from tiloop.model.hydro import mobility  # noqa: E402
from tiloop.model.system import build  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STATE = ROOT / "tests" / "data" / "paper_states" / "flat_B013501.json"
MODELS = {
    "rpy": ("rpy", {}),
    "L2": ("multipole", {"order": 2, "lubrication": False}),
    "L2+lub": ("multipole", {"order": 2}),
    "L3": ("multipole", {"order": 3, "lubrication": False}),
    "L3+lub": ("multipole", {"order": 3}),
    "L4": ("multipole", {"order": 4, "lubrication": False}),
    "L4+lub": ("multipole", {"order": 4}),
}
"""The models measured: ``tiloop.mobility`` arguments."""
QUICK = ("rpy", "L2", "L2+lub")


def cpu(call, times: int = 1) -> float:
    """Process CPU time [s] of ``call()``, the mean over ``times`` consecutive calls."""
    start = time.process_time()
    for _ in range(times):
        call()
    return (time.process_time() - start) / times


def against(call, evaluate, repeat: int, times: int = 1) -> tuple[float, float, float]:
    """``repeat`` times one mobility evaluation, then ``call`` (the mean of ``times``
    consecutive calls): the medians of the evaluation's CPU time [s], of the call's [s] and of
    their ratio (the evaluation-equivalents, each call against the evaluation just before it,
    so that a change of the machine's load between them cancels)."""
    units, spent = [], []
    for _ in range(repeat):
        units.append(cpu(evaluate))
        spent.append(cpu(call, times))
    ratio = np.array(spent) / np.array(units)
    return float(np.median(units)), float(np.median(spent)), float(np.median(ratio))


def measure(name: str, repeat: int, time_differences: bool = True) -> list[dict]:
    """The rows of one model: differenced Jacobian (its time measured, or estimated as its
    evaluations times one evaluation), exact Jacobian, linearization, directional derivative."""
    src = sources.load(STATE)
    system = build(src.scene)
    model, options = MODELS[name]
    system.mobility = mobility(model, **options)
    r = src.positions - src.positions.mean(axis=0)
    f = system.total_forces(r)
    rng = np.random.default_rng(0)
    dr = rng.standard_normal(r.shape)
    df = (system.total_jacobian(r) @ dr.ravel()).reshape(r.shape)
    shift = [0]

    def moved() -> np.ndarray:  # a new configuration each time: no cache hit
        shift[0] += 1
        return r + 1e-12 * shift[0]

    def evaluate() -> None:
        system.mobility.matrix(moved())

    def forces() -> None:  # what the Jacobian asks of the forces
        x = moved()
        system.total_forces(x)
        system.total_jacobian(x)

    evaluate()
    exact = jacobian.jacobian(system, r)
    linear = system.mobility.linearization(r, f)
    linear.jvp(dr, df)
    unit, t_exact, e_exact = against(lambda: jacobian.jacobian(system, moved()), evaluate, repeat)
    _, _, e_forces = against(forces, evaluate, repeat)
    _, t_linear, e_linear = against(
        lambda: system.mobility.linearization(moved(), f), evaluate, repeat
    )
    _, t_jvp, e_jvp = against(lambda: linear.jvp(dr, df), evaluate, repeat, times=10)
    want = linear.derivative() @ dr.ravel()  # the mobility's part, C dr, with C formed
    got = linear.jvp(dr, np.zeros_like(df)).ravel()
    jvp_gap = np.abs(got - want).max() / np.abs(want).max()
    before, start = system.mobility.evaluations, time.process_time()
    differenced = jacobian.jacobian(system, r, exact=False)
    spent = system.mobility.evaluations - before
    t_diff = time.process_time() - start
    if not time_differences:
        t_diff = spent * unit
    gap = float(np.abs(exact.matrix - differenced.matrix).max() / np.abs(exact.matrix).max())
    row = {"model": name, "evaluation_ms": 1e3 * unit}
    return [
        {
            **row,
            "what": "Jacobian, C by differences (before)"
            + ("" if time_differences else ", time estimated: evaluations x one"),
            "ms": 1e3 * t_diff,
            "evaluations": spent,
            "equivalents": t_diff / unit,
            "forces": "",
            "check": "",
        },
        {
            **row,
            "what": "Jacobian mu dF/dr + C, one linearization",
            "ms": 1e3 * t_exact,
            "evaluations": exact.mobility_evaluations,
            "equivalents": e_exact,
            "forces": f"{e_forces:.2f}",
            "check": f"{gap:.1e} (vs differences)",
        },
        {
            **row,
            "what": "linearization (one evaluation, kept)",
            "ms": 1e3 * t_linear,
            "evaluations": 1,
            "equivalents": e_linear,
            "forces": "",
            "check": "",
        },
        {
            **row,
            "what": "JVP mu dF + C dr, one direction, matrix-free",
            "ms": 1e3 * t_jvp,
            "evaluations": 0,
            "equivalents": e_jvp,
            "forces": "",
            "check": f"{jvp_gap:.1e} (C dr vs C formed)",
        },
    ]


def table(rows: list[dict]) -> str:
    lines = [
        "| model | one evaluation [ms] | what | CPU [ms] | mobility evaluations "
        "| evaluation-equivalents | of which the forces | check |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['evaluation_ms']:.2f} | {r['what']} | {r['ms']:.2f} "
            f"| {r['evaluations']} | {r['equivalents']:.3f} | {r['forces']} | {r['check']} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="RPY and L = 2 only")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    names = QUICK if args.quick else tuple(MODELS)
    rows = [
        row
        for name in names
        for row in measure(name, args.repeat, time_differences=not name.startswith("L4"))
    ]
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    text = (
        "# Jacobian cost\n\n"
        f"`python bench/jacobian_cost.py{' --quick' if args.quick else ''}` at {commit} on "
        f"{platform.processor() or platform.machine()}, one core, N = 36, the tilted state at "
        "B = 13501 (tests/data/paper_states/flat_B013501.json). Evaluation-equivalents: CPU time "
        "over that of one mobility evaluation of the same model timed just before it, the "
        f"median of {args.repeat} such ratios (the JVP: the mean of 10 consecutive calls; the "
        "differenced Jacobian: one call, against the median evaluation), each timed call but "
        "the JVP's at positions of its own (no cached mobility). 'Of which "
        "the forces': the forces' F and dF/dr in the Jacobian, in evaluation-equivalents. "
        "'Check': largest entry of the difference over the largest entry of the reference "
        "(the differenced Jacobian; C formed, times dr).\n\n" + table(rows) + "\n"
    )
    print(text)
    out = ROOT / "bench" / "results" / "jacobian_cost.md"
    out.write_text(text)
    (out.with_suffix(".json")).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
