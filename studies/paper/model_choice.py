"""Which model choice moves tiloop's numbers towards the paper's: the reference rows of the study
restarted from their L = 2 + lubrication attractor with other hydrodynamic models.

Each row starts from the committed state (last frame, t = 88000) of the flat-start run at its B
(``state/flat/``), runs ``T_RUN`` time units with each model, and reads the row's quantity off the
second half of the run (``tiloop analyze``'s default window). The models: the paper's L = 2 +
lubrication (tiloop's continuous correction), the same with the correction switched off abruptly
beyond 1.9 d (as HYDROLIB does at L = 2), L = 3 + lubrication (continuous, and cut off beyond
1.5 d), L = 4 + lubrication, and RPY. Nothing is fitted: every value is what that model does.

Run from the repository root (resumable; a finished run is only analysed again)::

    OMP_NUM_THREADS=1 python studies/paper/model_choice.py

It writes ``model_choice.csv`` (one row per run) and ``model_choice.md`` beside this file, and
the same table into ``README.md`` between its ``model_choice.py`` markers; the trajectories go to
``runs/models/`` (not committed).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import tomllib
from readme_table import into_readme, write_csv

from tiloop.analysis import report
from tiloop.campaign import chain
from tiloop.campaign.sweep import dumps
from tiloop.io.state import load_state
from tiloop.run import runner

HERE = Path(__file__).resolve().parent
RUNS = HERE / "runs" / "models"
T_RUN = 4000.0
"""Time units each model runs from the restart [tau_b]; the second half is analysed."""


@dataclass(frozen=True)
class Row:
    """A reference row: its B, what the paper reports there and the state it restarts from."""

    B: int
    mode: str
    quantities: tuple[str, ...]
    paper: tuple[str, ...]


ROWS = (
    Row(5000, "vertical", ("v_z",), ("1.631 .. 1.635",)),
    Row(13501, "tilted", ("theta_F", "v_z"), ("53.37", "")),
    Row(22497, "frozen_rotating", ("T_fr", "v_z"), ("205", "1.660 .. 1.664")),
    Row(37244, "swinging", ("T_swing", "v_z"), ("308", "")),
)

MODELS = {
    "L2+lub": {"model": "multipole", "order": 2, "lubrication": True},
    "L2+lub, cut at 1.9 d": {
        "model": "multipole",
        "order": 2,
        "lubrication": True,
        "lubrication_range": 1.9,
    },
    "L3+lub": {"model": "multipole", "order": 3, "lubrication": True},
    "L3+lub, cut at 1.5 d": {
        "model": "multipole",
        "order": 3,
        "lubrication": True,
        "lubrication_range": 1.5,
    },
    "L4+lub": {"model": "multipole", "order": 4, "lubrication": True},
    "rpy": {"model": "rpy"},
}


def _slug(name: str) -> str:
    return name.replace("+", "").replace(", cut at ", "_cut").replace(" d", "").replace(".", "")


def _scene(row: Row, model: str, start: Path) -> str:
    """The row's flat-run scene, restarted from ``start`` with ``model`` for ``T_RUN``."""
    state = load_state(HERE / "state" / "flat" / f"flat_B{row.B:06d}.json")
    data = tomllib.loads(state["scene"])
    data["title"] = f"B = {row.B} restarted at t = {state['t']:g} with {model}"
    data["initial"] = {"shape": "file", "file": start.name}
    data["hydrodynamics"] = dict(MODELS[model])
    data["run"]["t_end"] = T_RUN
    return dumps(data)


def run_one(row: Row, model: str) -> dict[str, object]:
    """Run (or resume, or only analyse) one row with one model; its CSV row."""
    RUNS.mkdir(parents=True, exist_ok=True)
    start = RUNS / f"start_B{row.B:06d}.h5"
    if not start.is_file():
        state = load_state(HERE / "state" / "flat" / f"flat_B{row.B:06d}.json")
        chain.write_start(state, start)
    stem = f"B{row.B:06d}_{_slug(model)}"
    scene, out = RUNS / f"{stem}.toml", RUNS / f"{stem}.h5"
    scene.write_text(_scene(row, model, start))
    clock = time.process_time()
    result = runner.run_file(scene, out, resume=out.is_file())
    cpu = time.process_time() - clock
    result = report.analyze(out)
    found = result.mode.parameters.defined()
    record: dict[str, object] = {
        "B": row.B,
        "model": model,
        "t_run": T_RUN,
        "mode": result.mode.mode,
        "status": result.message,
        "evaluations": result.statistics.get("mobility_evaluations"),
        "cpu_s_this_call": round(cpu, 1),
    }
    for name in row.quantities:
        record[name] = found.get(name)
    return record


def table(records: list[dict[str, object]]) -> str:
    """Markdown: one line per (row, quantity), one column per model, the paper's value first."""
    header = ["B", "quantity", "paper"] + list(MODELS)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    by_key = {(r["B"], r["model"]): r for r in records}
    for row in ROWS:
        for quantity, paper in zip(
            ("mode",) + row.quantities, (row.mode,) + row.paper, strict=True
        ):
            cells = [str(row.B), quantity, paper or "-"]
            for model in MODELS:
                record = by_key.get((row.B, model))
                value = None if record is None else record.get(quantity)
                if value is None:
                    cells.append("not run" if record is None else "-")
                elif isinstance(value, float):
                    cells.append(
                        f"{value:.4g}" if not quantity.startswith("T_") else f"{value:.1f}"
                    )
                else:
                    cells.append(str(value))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    records = []
    for row in ROWS:
        for model in MODELS:
            records.append(run_one(row, model))
            print(json.dumps(records[-1]), flush=True)
            _write(records)


def _write(records: list[dict[str, object]]) -> None:
    names = sorted({key for r in records for key in r}, key=lambda k: (k not in records[0], k))
    write_csv(HERE / "model_choice.csv", records, names)
    text = table(records)
    (HERE / "model_choice.md").write_text(text)
    into_readme({"model_choice.py": text})


if __name__ == "__main__":
    main()
