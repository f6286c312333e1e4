"""The paper's grid with the certified stop, against the t = 88000 study (``results.csv``).

    python studies/paper/certified.py run     # run (or continue) both sweeps, one row at a time
    python studies/paper/certified.py run flat 40000 35993   # some rows of one sweep
    python studies/paper/certified.py table   # certified.csv and certified.md from what ran
    python studies/paper/certified.py tolerance flat 8000   # a row with the tolerance criterion
                                                            # only, for the comparison table

``run`` executes the rows of ``sweep_paper_flat_certified.toml`` and
``sweep_paper_nonplanar_certified.toml`` one after another in this process, as a one-worker
``tiloop sweep`` would (the same output and state folders: ``tiloop sweep FILE --out DIR --state
STATE`` continues them as well), and adds the process CPU time of each row to
``runs/certified_cpu.json`` (a killed row's time is lost with it; its rerun resumes from the
checkpoint). ``table`` reads each row's trajectory: its status, the certificate's mode and exact
parameters where it was certified, else the t = 88000 verdict is not compared.
"""

from __future__ import annotations

import csv
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
SWEEPS = {
    "flat": ROOT / "tiloop/scenes/sweep_paper_flat_certified.toml",
    "nonplanar": ROOT / "tiloop/scenes/sweep_paper_nonplanar_certified.toml",
}
RUNS = HERE / "runs"
LEDGER = RUNS / "certified_cpu.json"
TOLERANCE_ONLY = RUNS / "tolerance_only" / "rows.json"
"""Rows run with the tolerance criterion only (``tolerance`` command; the rows B = 1000, 3000,
5000 were run so by the sweep before the linear-decay criterion existed)."""
STEADY = ("vertical", "tilted", "frozen_rotating")
PERIODIC = ("rocking", "swinging", "flapping")
"""t = 88000 verdicts that are attractors the check can certify: steady states and periodic
orbits (GRTT's two periods, tank-treading and irregular runs go to t_end)."""
PERIOD_OF = {
    "frozen_rotating": "T_fr",
    "rocking": "T_r",
    "swinging": "T_swing",
    "flapping": "T_flap",
}


def _folders(start: str) -> tuple[Path, Path]:
    return RUNS / f"{start}_certified", HERE / "state" / f"{start}_certified"


def _ledger() -> dict:
    try:
        return json.loads(LEDGER.read_text())
    except (OSError, ValueError):
        return {}


def run(starts: list[str], only: list[float] | None = None) -> None:
    """Run the rows not complete yet; those whose t = 88000 verdict is a steady mode first, then
    the periodic ones (an order only: every row runs, each to its certificate or to t_end)."""
    from tiloop.campaign import chain, sweep

    RUNS.mkdir(exist_ok=True)
    reference = _reference()
    pending = []
    for start in starts:
        out, state = _folders(start)
        for task in sweep.prepare(sweep.load(SWEEPS[start]), out, state=state):
            if only and task.b not in only:
                continue
            mode = reference.get((start, task.b), {}).get("mode", "")
            pending.append((0 if mode in STEADY else 1 if mode in PERIODIC else 2, task))
    pending.sort(key=lambda item: item[0])
    for _, task in pending:
        if chain.complete(task, sweep.read_done(task)):
            continue
        cpu = time.process_time()
        outcome = sweep.run_task(task)
        used = time.process_time() - cpu
        ledger = _ledger()
        ledger[task.name] = ledger.get(task.name, 0.0) + used
        LEDGER.write_text(json.dumps(ledger, indent=1) + "\n")
        print(f"{task.name}: {outcome['status']} {outcome['message']} ({used:.1f} CPU s)")
        sys.stdout.flush()
        if outcome["status"] == 1:  # interrupted (SIGINT / SIGTERM): stop here, resumable
            break


def tolerance_only(start: str, values: list[float]) -> None:
    """Run rows of the certified sweep with the tolerance criterion only (no trajectory): the
    certified time, process CPU and mobility evaluations into :data:`TOLERANCE_ONLY`."""
    from tiloop.campaign import sweep
    from tiloop.model import scene as scenes
    from tiloop.run.certify import Certifier
    from tiloop.run.simulation import Simulation

    out, state = _folders(start)
    for task in sweep.tasks(sweep.load(SWEEPS[start]), out, state=state):
        if task.b not in values:
            continue
        scene = scenes.load(task.scene)
        sim = Simulation.from_scene(scene)
        run = scene.run
        sim.certifier = Certifier(
            sim.system,
            run.certify_every,
            run.certify_margin,
            run.certify_tolerance,
            linear=False,
        )
        cpu = time.process_time()
        result = sim.run()
        used = time.process_time() - cpu
        cert = result.certificate or {}
        rows = _tolerance_rows()  # as it is now: other rows may have been added meanwhile
        rows[task.name] = {
            "t": result.t,
            "status": int(result.status),
            "mode": cert.get("mode") if cert.get("certified") else None,
            "v_z": cert.get("v_z"),
            "cpu_s": used,
            "evaluations": int(result.statistics.get("mobility_evaluations", 0)),
            "newton_solves": cert.get("newton_solves"),
        }
        TOLERANCE_ONLY.parent.mkdir(parents=True, exist_ok=True)
        TOLERANCE_ONLY.write_text(json.dumps(rows, indent=1) + "\n")
        print(f"{task.name}: tolerance only, t = {result.t:g}, {used:.1f} CPU s")


def _tolerance_rows() -> dict:
    try:
        return json.loads(TOLERANCE_ONLY.read_text())
    except (OSError, ValueError):
        return {}


def _reference() -> dict[tuple[str, float], dict]:
    rows = {}
    with open(HERE / "results.csv") as f:
        for row in csv.DictReader(f):
            if row["start"] in ("flat", "nonplanar") and row["model"] == "L2+lub":
                rows[(row["start"], float(row["B"]))] = row
    return rows


def _number(text: str) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def table() -> None:
    from tiloop.campaign import chain, sweep
    from tiloop.io.trajectory import TrajectoryError

    reference = _reference()
    ledger = _ledger()
    out_rows = []
    grid: dict[str, float] = {}  # the t = 88000 grid's mobility evaluations, the same rows
    waiting: dict[tuple[str, float], tuple[float, bool]] = {}  # rows with no trajectory yet
    for start in SWEEPS:
        out, state = _folders(start)
        for task in sweep.tasks(sweep.load(SWEEPS[start]), out, state=state):
            ref = reference.get((start, task.b), {})
            per_time = _number(ref.get("evaluations_per_time")) or 0.0
            evaluations = per_time * float(ref.get("t_end") or 0.0)
            grid[start] = grid.get(start, 0.0) + evaluations
            waiting[(start, task.b)] = (evaluations, ref.get("mode", "") in STEADY + PERIODIC)
        if not out.is_dir():
            continue
        for task in sweep.tasks(sweep.load(SWEEPS[start]), out, state=state):
            try:
                traj = chain.read_run(out, task.name)
            except TrajectoryError:
                continue
            last = traj.parameters["segments"][-1]
            status = last.get("status") or "running"
            params = traj.parameters
            cert = params.get("certificate") if status == "attractor" else None
            ref = reference.get((start, task.b), {})
            ref_mode = ref.get("mode", "")
            verdict = cert["mode"] if cert else ""
            if cert is None:
                agree = "not certified"
            elif ref_mode in STEADY + PERIODIC:
                agree = "yes" if verdict == ref_mode else "NO"
            else:
                agree = f"t = 88000: {ref_mode or '-'}"
            evaluations = sum(
                int((seg.get("run_statistics") or {}).get("mobility_evaluations") or 0)
                for seg in params["segments"]
            )
            ref_evaluations = _number(ref.get("evaluations_per_time"))
            if ref_evaluations is not None:
                ref_evaluations *= float(ref.get("t_end") or 88000.0)
            ref_wall = _number(ref.get("wall_hours"))
            row = {
                "start": start,
                "B": task.b,
                "status": status,
                "t": float(traj.times[-1]),
                "criterion": (cert.get("criterion") or "tolerance") if cert else "",
                "certified_mode": verdict,
                "t_88000_mode": ref_mode,
                "agree": agree,
                "v_z": cert["v_z"] if cert else None,
                "v_z_88000": _number(ref.get("v_z")),
                "v_h": cert["v_h"] if cert else None,
                "v_h_88000": _number(ref.get("v_h")),
                "theta": cert["theta"] if cert else None,
                "theta_88000": _number(ref.get("theta_F") or ref.get("theta_mean")),
                "period": cert["period"] if cert else None,
                "period_88000": _number(ref.get(PERIOD_OF.get(ref_mode, "T_fr"))),
                "leading_re": cert["leading"]["re"] if cert else None,
                "leading_im": cert["leading"]["im"] if cert else None,
                "check_cpu_s": cert["cpu_seconds"] if cert else None,
                "cpu_s": ledger.get(task.name),
                "evaluations": evaluations,
                "evaluations_88000": ref_evaluations,
                "wall_s_88000": None if ref_wall is None else 3600.0 * ref_wall,
                "reason": "" if cert else _reason(params),
            }
            out_rows.append(row)
            waiting.pop((start, task.b), None)
    if not out_rows:
        print("nothing ran yet")
        return
    with open(HERE / "certified.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(out_rows[0]))
        writer.writeheader()
        for row in out_rows:
            writer.writerow({k: _fmt(v) for k, v in row.items()})
    _markdown(out_rows, grid, waiting)


def _uncertified_lines(done: list[dict]) -> list[str]:
    """Rows that ended without a certificate: why (the last check's outcome) and their cost."""
    rows = [r for r in done if r["status"] != "attractor"]
    if not rows:
        return []
    lines = [
        "",
        "## Rows that ended without a certificate",
        "",
        "They ran to t_end = 88000 as in the t = 88000 study (the check found no stable",
        "relative equilibrium and no stable periodic orbit near the run), at about the cost of",
        "that run plus the checks.",
        "",
        "| start | B | t = 88000 | last check | CPU s | evaluations (88000) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        cpu = "-" if r["cpu_s"] is None else f"{r['cpu_s']:.0f}"
        theirs = "-" if r["evaluations_88000"] is None else f"{r['evaluations_88000']:.0f}"
        lines.append(
            f"| {r['start']} | {r['B']:g} | {r['t_88000_mode'] or '-'} | {r['reason'] or '-'} | "
            f"{cpu} | {r['evaluations']} ({theirs}) |"
        )
    return lines


def _criterion_lines(rows: list[dict]) -> list[str]:
    """The same rows certified with the tolerance criterion only (``tolerance`` command)."""
    old = _tolerance_rows()
    pairs = [
        (r, old.get(f"{r['start']}_B{int(r['B']):06d}", {}))
        for r in rows
        if r["status"] == "attractor"
    ]
    pairs = [(r, o) for r, o in pairs if o.get("mode")]
    if not pairs:
        return []
    lines = [
        "",
        "## The linear-decay criterion against the tolerance criterion alone",
        "",
        "The same rows certified with the tolerance criterion only (`certified.py tolerance`;",
        "B = 1000, 3000, 5000 by the sweep before the linear-decay criterion existed). Both",
        "report the same converged state, so mode and v_z agree to Newton's precision; CPU is",
        "process CPU time on the shared core, evaluations are mobility evaluations.",
        "",
        "| start | B | mode | t certified: linear decay (tolerance only) | CPU s | "
        "evaluations | v_z: linear decay (tolerance only) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r, o in pairs:
        cpu = "-" if r["cpu_s"] is None else f"{r['cpu_s']:.0f}"
        lines.append(
            f"| {r['start']} | {r['B']:g} | {r['certified_mode']} | {r['t']:g} ({o['t']:g}) | "
            f"{cpu} ({o['cpu_s']:.0f}) | {r['evaluations']} ({o['evaluations']}) | "
            f"{r['v_z']:.10g} ({o['v_z']:.10g}) |"
        )
    return lines


def _reason(params: dict) -> str:
    cert = params.get("certificate") or {}
    text = str(cert.get("reason", ""))
    found = cert.get("equilibrium")
    if found:
        text += f"; at t = {found['t']:g}: {found.get('reason') or found.get('mode')}"
    else:  # a run written before the record kept it: the check's own state says
        stats = (params["segments"][-1].get("run_statistics") or {}).get("certify") or {}
        known = stats.get("known") or {}
        if known.get("stable") is False:
            text += "; the equilibrium it solved is unstable or marginal"
    return text[:160].replace("|", "/")


def _fmt(v: object) -> object:
    return f"{v:.7g}" if isinstance(v, float) else ("" if v is None else v)


def _markdown(
    rows: list[dict], grid: dict[str, float], waiting: dict[tuple[str, float], tuple[float, bool]]
) -> None:
    cpu = [r["cpu_s"] for r in rows if r["cpu_s"] is not None]
    done = [r for r in rows if r["status"] in ("attractor", "finished", "failed")]
    ended = [r for r in done if r["cpu_s"] is not None and r["evaluations_88000"]]
    ours = sum(r["evaluations"] for r in ended)
    theirs = sum(r["evaluations_88000"] for r in ended)
    ratio = f"{ours / theirs:.3f}" if theirs else "-"
    lines = [
        "# The paper's grid with the certified stop",
        "",
        "Written by `python studies/paper/certified.py table` from the runs of",
        "`tiloop/scenes/sweep_paper_flat_certified.toml` and",
        "`sweep_paper_nonplanar_certified.toml`",
        '(the t = 88000 sweeps with `[run] stop = "attractor"`; certify_every 500, margin 1e-5,',
        "tolerance 1e-3 d, the linear-decay criterion on: tiloop/run/certify.py), one row at a",
        "time per process (`certified.py run flat` and `run nonplanar` side by side on the",
        "machine's two cores, with other work at times: process CPU time is what counts).",
        "`agree` compares the certified mode with the t = 88000 verdict of `results.csv` where",
        "that one is an attractor the check can certify (a steady state or a periodic orbit);",
        "the certified velocities, angle and period are those of the converged equilibrium",
        "(Newton) or orbit (shooting: its period, drift / period, mean polar angle), the",
        "t = 88000 ones fitted over the analysis window of that run (`period`: T_fr, T_r,",
        "T_swing or T_flap). `how`: `tolerance` (the converged state within 1e-3 d of the run)",
        "or `linear decay` (within 0.1 d, the distance observed shrinking at the leading",
        "eigenvalue's rate over one e-fold); `leading`: the eigenvalue, or for an orbit",
        "ln|mu| / T + i arg(mu) / T of its leading Floquet multiplier mu.",
        "",
        "Cost. `CPU s`: process CPU time of the row in this process (integration and checks).",
        "`evaluations`: mobility evaluations of the certified run, the checks' Newton solves and",
        "Jacobians included, against those of the t = 88000 run of the same row",
        "(`evaluations_per_time` x 88000 in results.csv). results.csv records only the wall time",
        "of the t = 88000 runs (`wall s (88000)`, on a machine shared by parallel workers), not",
        "their CPU time, so CPU is compared through evaluations, which cost the same in both.",
        "",
        f"Rows with a trajectory: {len(rows)}; ended: {len(done)} "
        f"({sum(r['status'] == 'attractor' for r in rows)} certified); CPU time of the rows "
        f"here: {sum(cpu) / 60:.1f} min. Ended rows: {ours} mobility evaluations against "
        f"{theirs:.0f} for the same rows run to t = 88000 (ratio {ratio}); the t = 88000 runs",
        "of these sweeps' rows took "
        + " + ".join(f"{v:.0f} ({k})" for k, v in grid.items())
        + " evaluations in all.",
        f"Rows not run yet: {len(waiting)}; their t = 88000 runs took "
        f"{sum(e for e, _ in waiting.values()):.0f} evaluations, "
        f"{sum(e for e, steady in waiting.values() if not steady):.0f} of them in the "
        f"{sum(not steady for _, steady in waiting.values())} rows whose t = 88000 verdict is "
        "neither a steady mode nor a periodic orbit (these run to t_end here as there).",
        "",
        "| start | B | status | t | how | certified | t = 88000 | agree | v_z (88000) "
        "| theta (88000) | period (88000) | leading eigenvalue | CPU s | evaluations (88000) "
        "| wall s (88000) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def cpu_text(v: float | None) -> str:
        return "-" if v is None else f"{v:.0f}"

    def pair(a: object, b: object, digits: int = 6) -> str:
        fa = "-" if a is None else f"{a:.{digits}g}"
        fb = "-" if b is None else f"{b:.{digits}g}"
        return f"{fa} ({fb})"

    for r in rows:
        lead = "-" if r["leading_re"] is None else f"{r['leading_re']:.3g} {r['leading_im']:+.3g}i"
        evaluations = pair(float(r["evaluations"]), r["evaluations_88000"], 6)
        lines.append(
            f"| {r['start']} | {r['B']:g} | {r['status']} | {r['t']:g} | "
            f"{r['criterion'].replace('_', ' ') or '-'} | "
            f"{r['certified_mode'] or '-'} | {r['t_88000_mode'] or '-'} | {r['agree']} | "
            f"{pair(r['v_z'], r['v_z_88000'], 7)} | {pair(r['theta'], r['theta_88000'])} | "
            f"{pair(r['period'], r['period_88000'])} | {lead} | "
            f"{cpu_text(r['cpu_s'])} | {evaluations} | {cpu_text(r['wall_s_88000'])} |"
        )
    lines += _uncertified_lines(done)
    lines += _criterion_lines(rows)
    lines += [
        "",
        "Rows not listed have not run yet. Continue (resumes killed rows from their checkpoints,",
        "skips complete ones), then write this table again:",
        "",
        "```sh",
        "OMP_NUM_THREADS=1 python studies/paper/certified.py run",
        "python studies/paper/certified.py table",
        "```",
        "",
        "or, without the per-row CPU ledger,",
        "`tiloop sweep tiloop/scenes/sweep_paper_flat_certified.toml",
        "--out studies/paper/runs/flat_certified --state studies/paper/state/flat_certified",
        "--workers 1` (and the same with `nonplanar`).",
        "",
    ]
    (HERE / "certified.md").write_text("\n".join(lines))


if __name__ == "__main__":
    for variable in (
        "OMP_NUM_THREADS",
        "OPENBLAS_NUM_THREADS",
        "MKL_NUM_THREADS",
        "TILOOP_THREADS",
    ):
        os.environ[variable] = "1"
    command = sys.argv[1] if len(sys.argv) > 1 else "table"
    if command == "run":
        names = [a for a in sys.argv[2:] if a in SWEEPS] or list(SWEEPS)
        values = [float(a) for a in sys.argv[2:] if a not in SWEEPS]
        run(names, values or None)
    elif command == "tolerance":
        tolerance_only(sys.argv[2], [float(b) for b in sys.argv[3:]])
    else:
        table()
