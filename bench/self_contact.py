"""Cost of lasting self-contact, per model: this checkout against a base tree, in one run.

Each case integrates one state for a fixed span with the default integrator
(:class:`tiloop.dynamics.integrate.StepwiseBDF`, the scene's tolerances, one solver in the frame
fitted at the start, as ``tiloop run`` between two frame refits), on one core, once with the
code of this checkout and once with the code of ``--base`` (a tree of an older commit, e.g.
``git worktree add /tmp/base_contact <commit>``; tiloop is imported from it by a meta-path
finder, as ``tests/test_bitwise.py`` does), each in a fresh process. The cases:

- in lasting contact: the stated model (multipole L = 2 + lubrication) at B = 34843 from the
  certified run's state at t = 19497 (the double ring); the same state with only the non-bonded
  pairs lubricated (``lubrication_pairs = "non-bonded"``); the variant without lubrication from
  its three fold states (B = 32733, 33746, 34843), all with the rough-contact force of the
  paper study's sweeps (1 G/N, 1e-4 d);
- in free motion, for comparison: the same three models at B = 35993 from the swinging end
  states of the study's runs (the stated model's and the variant's; the non-bonded variant from
  the variant's), no non-bonded gap below 0.93 d, where both codes take the same steps.

Each row gives mobility evaluations and CPU seconds per time unit, steps, the median accepted
step and the mean order, Jacobians, Newton failures (attempts halved because the Newton
iteration did not converge), error rejections, gap rejections and the smallest non-bonded gap
at the accepted steps. The base tree's integrator has no Newton-failure counter: there a
failure is a Newton iteration that does not converge with a Jacobian evaluated in the same step
(scipy halves the step then), counted by wrapping scipy's step, Newton solver and Jacobian, and
the error rejections are the remaining rejected attempts (each attempt at a new time). The
table goes to ``bench/results/self_contact.md`` (what follows its heading "Earlier
measurements" is kept).

    python bench/self_contact.py --base /tmp/base_contact [--scale 1.0]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("TILOOP_THREADS", "1")


REPO = Path(__file__).resolve().parents[1]
STATES = REPO / "studies" / "paper" / "state"
RESULTS = REPO / "bench" / "results" / "self_contact.md"

NON_BONDED = {"lubrication = true": 'lubrication = true\nlubrication_pairs = "non-bonded"'}
LUBRICATED_NON_BONDED = {
    "lubrication = false": 'lubrication = true\nlubrication_pairs = "non-bonded"'
}


@dataclass(frozen=True)
class Case:
    """One state integrated for ``span`` time units [tau_b], its scene edited by ``edits``
    (text replacements of the state's scene TOML)."""

    name: str
    model: str
    state: str
    span: float
    contact: bool
    edits: dict[str, str] = field(default_factory=dict)


CASES = (
    Case("stated 34843", "L2+lub", "flat_certified/flat_B034843.json", 40.0, True),
    Case(
        "non-bonded 34843",
        "L2+lub non-bonded",
        "flat_certified/flat_B034843.json",
        40.0,
        True,
        NON_BONDED,
    ),
    Case("variant 32733", "L2 no-lub", "nolub_rest/flat_B032733.json", 20.0, True),
    Case("variant 33746", "L2 no-lub", "nolub/flat_B033746.json", 20.0, True),
    Case("variant 34843", "L2 no-lub", "nolub/flat_B034843.json", 20.0, True),
    Case("stated free", "L2+lub", "flat/flat_B035993.json", 200.0, False),
    Case(
        "non-bonded free",
        "L2+lub non-bonded",
        "nolub/flat_B035993.json",
        200.0,
        False,
        LUBRICATED_NON_BONDED,
    ),
    Case("variant free", "L2 no-lub", "nolub/flat_B035993.json", 200.0, False),
)


def measure(case: Case, scale: float) -> dict[str, object]:
    """Integrate ``case`` for ``scale`` times its span with the tiloop that is imported here."""
    import numpy as np
    import scipy.integrate._ivp.bdf as scipy_bdf
    from scipy.integrate import BDF

    import tiloop
    from tiloop.dynamics.integrate import MovingFrame, StepwiseBDF
    from tiloop.io.state import load_state
    from tiloop.model import scene as scenes
    from tiloop.model.system import build

    state = load_state(STATES / case.state)
    text = state["scene"]
    for old, new in case.edits.items():
        if old not in text:
            raise ValueError(f"{case.name}: {old!r} is not in the state's scene")
        text = text.replace(old, new, 1)
    scene = scenes.loads(text)
    system = build(scene)
    y0 = np.asarray(state["positions"], dtype=np.float64).ravel()
    t0, span = float(state["t"]), case.span * scale
    frame = MovingFrame.at(system, t0, y0)
    solver = StepwiseBDF(
        system, frame, t0, frame.local(y0), t0 + span, scene.run.rtol, scene.run.atol
    )
    counted = hasattr(solver, "newton_failures")
    failures = {"newton": 0, "fresh": False}
    if not counted:  # the base tree's step is scipy's: it halves on a failure with a fresh Jacobian
        scipy_step, solve, jac = BDF._step_impl, scipy_bdf.solve_bdf_system, solver.jac

        def counting_step(self):
            failures["fresh"] = False  # scipy's current_jac
            return scipy_step(self)

        def counting_solve(*args, **kwargs):
            out = solve(*args, **kwargs)
            failures["newton"] += int(not out[0] and failures["fresh"])
            return out

        def counting_jac(t, y):
            failures["fresh"] = True
            return jac(t, y)

        BDF._step_impl, scipy_bdf.solve_bdf_system, solver.jac = (
            counting_step,
            counting_solve,
            counting_jac,
        )
    attempts, freeze = [0], solver._freeze

    def counting_freeze(t, z):
        attempts[0] += int(t != solver._frozen_t)  # every attempt is at a new time
        return freeze(t, z)

    solver._freeze = counting_freeze
    pairs = system.non_bonded
    steps, orders, smallest = [], [], np.inf
    evaluations0 = system.mobility.evaluations
    cpu0 = time.process_time()
    while solver.status == "running":
        t_old = solver.t
        solver.step()
        if solver.status == "failed":
            break
        steps.append(solver.t - t_old)
        orders.append(solver.order)
        r = solver.y.reshape(-1, 3)
        gaps = np.linalg.norm(r[pairs[:, 1]] - r[pairs[:, 0]], axis=1) - 1.0
        smallest = min(smallest, float(gaps.min()))
    cpu = time.process_time() - cpu0
    evaluations = system.mobility.evaluations - evaluations0
    reached = float(solver.t) - t0
    rejected = attempts[0] - len(steps) - solver.gap_rejections
    newton = solver.newton_failures if counted else failures["newton"]
    return {
        "tiloop": str(Path(tiloop.__file__).parents[1]),
        "status": solver.status,
        "span": reached,
        "evaluations": evaluations,
        "per_time": evaluations / reached,
        "cpu_per_time": cpu / reached,
        "steps": len(steps),
        "attempts": attempts[0],
        "median_step": float(np.median(steps)),
        "mean_order": float(np.mean(orders)),
        "jacobians": int(solver.njev),
        "newton_failures": int(newton),
        "error_rejections": int(solver.error_rejections if counted else rejected - newton),
        "gap_rejections": int(solver.gap_rejections),
        "smallest_gap": smallest,
    }


def run_in(tree: Path, case: Case, scale: float) -> dict[str, object]:
    """:func:`measure` in a fresh process with tiloop imported from ``tree``."""
    from tiloop.bench import trees

    return trees.measured(tree, __file__, "--case", case.name, "--scale", repr(scale))


EARLIER = "## Earlier measurements"
"""The heading under which the file keeps what earlier versions of this script measured."""

HEADER = (
    "| case | model | state | code | time units | evaluations | evaluations / tau_b "
    "| CPU s / tau_b | steps | median step [tau_b] | mean order | Jacobians "
    "| Newton failures | error rejections | gap rejections | smallest gap [d] |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- "
    "| --- | --- |\n"
)


def row(case: Case, code: str, m: dict[str, object]) -> str:
    state = case.state.split("/")[0] + f"/{Path(case.state).stem}"
    return (
        f"| {case.name} | {case.model} | {state} | {code} | {m['span']:.4g} | {m['evaluations']} "
        f"| {m['per_time']:.3g} | {m['cpu_per_time']:.3g} | {m['steps']} "
        f"| {m['median_step']:.3g} | {m['mean_order']:.2f} | {m['jacobians']} "
        f"| {m['newton_failures']} | {m['error_rejections']} | {m['gap_rejections']} "
        f"| {m['smallest_gap']:.3g} |\n"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, help="tree of the baseline commit")
    parser.add_argument("--base-note", default="", help="what the base tree is, for the table")
    parser.add_argument("--scale", type=float, default=1.0, help="multiplies every span")
    parser.add_argument("--case", help=argparse.SUPPRESS)  # a child: one measurement, as JSON
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    if args.case:
        case = next(c for c in CASES if c.name == args.case)
        print(json.dumps(measure(case, args.scale)))
        return
    from tiloop.bench import trees  # the parent only: a base tree's child has none

    if args.base is None:
        parser.error("--base is required")
    load = os.getloadavg()
    lines, free, contact = [], {}, []
    for case in CASES:
        for tree, code in trees.labelled(args.base).items():
            m = run_in(tree, case, args.scale)
            lines.append(row(case, code, m))
            print(lines[-1], end="", flush=True)
        if case.contact:
            contact.append((case, m))
        else:
            free[case.model] = m["per_time"]
    ratios = "".join(
        f"| {case.name} | {m['per_time']:.3g} | {free[case.model]:.3g} "
        f"| {m['per_time'] / free[case.model]:.3g} | {1.0 / m['cpu_per_time']:.3g} |\n"
        for case, m in contact
    )
    text = (
        "## Lasting self-contact: mobility evaluations per time unit, per model\n\n"
        f"`python bench/self_contact.py --base <tree>`: {trees.machine(load)}: CPU seconds "
        "are indicative, the counts are not), one thread, every case in a fresh process; "
        f"{trees.LABELS}. The cases and "
        "the counters are described in the script's docstring."
        + (f" Base: {args.base_note}" if args.base_note else "")
        + "\n\n"
        + HEADER
        + "".join(lines)
        + "\n### In contact against free motion of the same model (this checkout)\n\n"
        "| case | evaluations / tau_b | free motion | ratio | time units per CPU second |\n"
        "| --- | --- | --- | --- | --- |\n" + ratios
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.out.is_file() and EARLIER in (old := args.out.read_text()):
        text += "\n" + old[old.index(EARLIER) :]
    args.out.write_text(text)
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
