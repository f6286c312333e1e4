"""The paper's grid with the certified stop, against the t = 88000 study (``results.csv``).

    python studies/paper/certified.py run     # run (or continue) both sweeps, one row at a time
    python studies/paper/certified.py table   # certified.csv and certified.md from what ran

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
STEADY = ("vertical", "tilted", "frozen_rotating")


def _folders(start: str) -> tuple[Path, Path]:
    return RUNS / f"{start}_certified", HERE / "state" / f"{start}_certified"


def _ledger() -> dict:
    try:
        return json.loads(LEDGER.read_text())
    except (OSError, ValueError):
        return {}


def run(starts: list[str]) -> None:
    """Run the rows not complete yet; those whose t = 88000 verdict is a steady mode first (an
    order only: every row runs, each to its certificate or to t_end)."""
    from tiloop.campaign import chain, sweep

    RUNS.mkdir(exist_ok=True)
    reference = _reference()
    pending = []
    for start in starts:
        out, state = _folders(start)
        for task in sweep.prepare(sweep.load(SWEEPS[start]), out, state=state):
            mode = reference.get((start, task.b), {}).get("mode", "")
            pending.append((mode not in STEADY, task))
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
    for start in SWEEPS:
        out, state = _folders(start)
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
            elif ref_mode in STEADY:
                agree = "yes" if verdict == ref_mode else "NO"
            else:
                agree = f"t = 88000: {ref_mode or '-'}"
            row = {
                "start": start,
                "B": task.b,
                "status": status,
                "t": float(traj.times[-1]),
                "certified_mode": verdict,
                "t_88000_mode": ref_mode,
                "agree": agree,
                "v_z": cert["v_z"] if cert else None,
                "v_z_88000": _number(ref.get("v_z")),
                "v_h": cert["v_h"] if cert else None,
                "v_h_88000": _number(ref.get("v_h")),
                "theta": cert["theta"] if cert else None,
                "theta_88000": _number(ref.get("theta_F") or ref.get("theta_mean")),
                "T_fr": cert["period"] if cert else None,
                "T_fr_88000": _number(ref.get("T_fr")),
                "leading_re": cert["leading"]["re"] if cert else None,
                "leading_im": cert["leading"]["im"] if cert else None,
                "check_cpu_s": cert["cpu_seconds"] if cert else None,
                "cpu_s": ledger.get(task.name),
                "reason": "" if cert else _reason(params),
            }
            out_rows.append(row)
    if not out_rows:
        print("nothing ran yet")
        return
    with open(HERE / "certified.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(out_rows[0]))
        writer.writeheader()
        for row in out_rows:
            writer.writerow({k: _fmt(v) for k, v in row.items()})
    _markdown(out_rows)


def _reason(params: dict) -> str:
    cert = params.get("certificate") or {}
    return str(cert.get("reason", ""))[:90]


def _fmt(v: object) -> object:
    return f"{v:.7g}" if isinstance(v, float) else ("" if v is None else v)


def _markdown(rows: list[dict]) -> None:
    cpu = [r["cpu_s"] for r in rows if r["cpu_s"] is not None]
    done = [r for r in rows if r["status"] in ("attractor", "finished", "failed")]
    lines = [
        "# The paper's grid with the certified stop",
        "",
        "Written by `python studies/paper/certified.py table` from the runs of",
        "`tiloop/scenes/sweep_paper_flat_certified.toml` and",
        "`sweep_paper_nonplanar_certified.toml`",
        '(the t = 88000 sweeps with `[run] stop = "attractor"`; certify_every 500, margin 1e-5,',
        "tolerance 1e-3 d), one row at a time on one core shared with other work. `agree` compares",
        "the certified mode with the t = 88000 verdict of `results.csv` where that one is a steady",
        "attractor; the certified velocities, angle and period are those of the converged",
        "equilibrium (Newton), the t = 88000 ones fitted over the second half of that run.",
        "",
        f"Rows with a trajectory: {len(rows)}; ended: {len(done)} "
        f"({sum(r['status'] == 'attractor' for r in rows)} certified); CPU time of the rows "
        f"here: {sum(cpu) / 60:.1f} min.",
        "",
        "| start | B | status | t | certified | t = 88000 | agree | v_z (88000) | theta (88000) "
        "| T_fr (88000) | leading eigenvalue | CPU s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def cpu_text(v: float | None) -> str:
        return "-" if v is None else f"{v:.0f}"

    def pair(a: object, b: object, digits: int = 6) -> str:
        fa = "-" if a is None else f"{a:.{digits}g}"
        fb = "-" if b is None else f"{b:.{digits}g}"
        return f"{fa} ({fb})"

    for r in rows:
        lead = "-" if r["leading_re"] is None else f"{r['leading_re']:.3g} {r['leading_im']:+.3g}i"
        lines.append(
            f"| {r['start']} | {r['B']:g} | {r['status']} | {r['t']:g} | "
            f"{r['certified_mode'] or '-'} | {r['t_88000_mode'] or '-'} | {r['agree']} | "
            f"{pair(r['v_z'], r['v_z_88000'], 7)} | {pair(r['theta'], r['theta_88000'])} | "
            f"{pair(r['T_fr'], r['T_fr_88000'])} | {lead} | "
            f"{cpu_text(r['cpu_s'])} |"
        )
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
        run(sys.argv[2:] or list(SWEEPS))
    else:
        table()
