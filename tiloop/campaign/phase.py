"""``tiloop phase-diagram``: B -> dynamical mode from sweep folders, as a table and a figure.

Every trajectory of one or more sweep folders (``tiloop sweep``) is classified by
:func:`tiloop.analysis.modes.classify`; the table of B, mode and key parameters is printed as
Markdown
and written as ``OUT.md`` and ``OUT.csv``, and ``OUT.png`` shows the modes against B for each
initial shape (the paper's figures for the flat start, section 3.6, and the non-planar start,
section 4) with the key angle and periods. Where the data allow, the critical values of B are
fitted as the paper does:

- t_char = t0 |B - B_crit|^-p on the vertical and on the tilted side (section 3.2);
- the rocking amplitude theta_2 vanishing linearly at B_crit (section 3.3);
- the gyration period T_g ~ |B - B_crit|^-chi diverging at B_crit (section 3.3, appendix C);
- the growth rate lambda of the theta oscillation amplitude (``growth_rate`` of
  :class:`tiloop.analysis.modes.Parameters`), linear in B, vanishing at B_crit (section 4:
  A_o(t) ~ exp(lambda t)).

A study folder (``--study DIR``) keeps what the sweeps produced, small enough to commit:
``results.csv`` (one row per run and model: :data:`RESULT_COLUMNS`, the mode's parameters in
the names of :data:`tiloop.analysis.modes.PARAMETERS`), merged run by run each time sweeps are
collected; ``paper.csv``, the paper's values (``start, B, quantity, paper, note``; a quantity is
``mode``, a parameter name or ``fit:<fit>:<value>``). From these two files alone
``tiloop phase-diagram DIR`` draws ``phase_<model>.png``, fits ``fits.json`` and writes the
side-by-side table, the fits and the list of runs into ``DIR/README.md`` between
:data:`BEGIN` and :data:`END`.
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

from tiloop.analysis import fitting, modes
from tiloop.analysis.modes import PARAMETERS, jsonable
from tiloop.campaign import chain
from tiloop.campaign.sweep import MANIFEST, done_path
from tiloop.io.trajectory import TrajectoryError
from tiloop.model import scene as scene_module
from tiloop.model.schema import SceneError

COLUMNS = (
    "name",
    "B",
    "initial",
    "mode",
    "theta",
    "theta_2",
    "phi_1",
    "t_char",
    "period",
    "period_name",
    "T_g",
    "T_tt",
    "v_z",
    "lambda",
    "run_status",
)
"""Columns of the table: ``theta`` is theta_F (vertical, tilted), theta_0 (rocking, GRTT) or the
mean; ``period`` is the mode's main period (T_r, T_fr, T_rot, T_swing or T_flap)."""

MAIN_PERIOD = {
    "rocking": "T_r",
    "grtt": "T_r",
    "frozen_rotating": "T_fr",
    "tank_treading": "T_rot",
    "swinging": "T_swing",
    "flapping": "T_flap",
}

RESULTS = "results.csv"
"""The study's table of runs."""

PAPER = "paper.csv"
"""The paper's values, beside the results (``start, B, quantity, paper, note``)."""

BEGIN = "<!-- begin: written by tiloop phase-diagram -->"
END = "<!-- end: written by tiloop phase-diagram -->"
"""Markers of the part of the study's README.md that ``tiloop phase-diagram`` writes."""

RESULT_EXTRAS = (
    "reached_at",
    "window_note",
    "attractor",
    "t_target",
    "status",
    "perturbation",
    "evaluations_per_time",
    "wall_hours",
    "reason",
    "name",
)
"""Columns of ``results.csv`` after the mode parameters: the time the mode was reached
[tau_b], where the classified window starts and why (``ModeResult.start``), whether the window
holds an attracting mode (``yes``/``no``: transient), the t_end the
run is meant to reach, its status (``finished``, ``running``, ``interrupted``, ``to continue``,
``failed``), the seeded perturbation [d], mobility evaluations per time unit and wall hours of
its finished segments, why it is transient or cut short, and the run's name."""

MODELS = ("L2+lub", "rpy", "L3+lub")
"""Models the side-by-side table always shows, beside the paper's values (``not run yet``
where a model has no row); every other model of ``results.csv`` follows them
(:func:`study_models`)."""

NOT_RUN = "not run yet"

SETTLED = ("finished", "certified")
"""Statuses of a run that reached its end: its t_end, or a certified attractor."""

ORBIT_PERIODS = {
    "rocking": ("omega_r", "T_r"),
    "swinging": ("omega_swing", "T_swing"),
    "flapping": ("omega_flap", "T_flap"),
}
"""The frequency and period columns a certified periodic orbit of each mode fills."""

RERUNS = {"kicked": "flat"}
"""Starts that continue another start's run: ``kicked`` is the tilted state the flat start
ends in, displaced 1e-3 d along its unstable eigenvector (above the integrator's tolerances,
which hold a sub-atol seed there). Its settled row stands in for the flat row of the same
model and B in the second count of :func:`mode_agreement`."""


def _result_columns() -> tuple[str, ...]:
    head = ("B", "start", "model", "t_end", "window_start", "mode")
    return head + tuple(PARAMETERS) + RESULT_EXTRAS


RESULT_COLUMNS = _result_columns()
"""Columns of ``results.csv``: ``B, start, model, t_end`` (the time the run reached [tau_b]),
``window_start`` (of the classified window [tau_b]), ``mode``, the mode parameters
(:data:`tiloop.analysis.modes.PARAMETERS`, empty where not defined), then :data:`RESULT_EXTRAS`."""

TEXT_COLUMNS = ("start", "model", "mode", "window_note", "attractor", "status", "reason", "name")


def runs_of(folder: Path) -> list[dict[str, Any]]:
    """Runs of a sweep folder, from its ``sweep.json``.

    Returns
    -------
    list of dict
        ``name``, ``B``, ``initial``, ``trajectory`` (Path), ``done`` (recorded outcome or None).

    Raises
    ------
    SceneError
        If the folder is not a sweep folder (no ``sweep.json``).
    """
    manifest = folder / MANIFEST
    if not manifest.is_file():
        raise SceneError(
            f"{folder}: not a sweep folder (no {MANIFEST}); give the output folder of "
            f"tiloop sweep, or a study folder with {RESULTS}"
        )
    runs = [
        {**run, "trajectory": folder / run["trajectory"]}
        for run in json.loads(manifest.read_text())["runs"]
    ]
    for run in runs:
        try:
            run["done"] = json.loads(done_path(run["trajectory"]).read_text())
        except (OSError, ValueError):
            run["done"] = None
    return sorted(runs, key=lambda r: (r["initial"], r["B"]))


def recorded_scene(traj: Any) -> dict[str, Any]:
    """The settings a run used, every default filled in, as its trajectory records them.

    The run's resolved scene (``settings.scene`` of ``/parameters``); for a file without it,
    its recorded scene text validated again (:func:`tiloop.model.scene.loads`), so that B and
    the model never come from defaults of this module.

    Parameters
    ----------
    traj : tiloop.io.trajectory.Record
    """
    settings = traj.parameters.get("settings")
    if isinstance(settings, dict) and isinstance(settings.get("scene"), dict):
        return settings["scene"]
    return scene_module.loads(str(traj.parameters.get("scene") or "")).resolved()


def model_title(label: str) -> str:
    """Column title of a model label (:func:`model_label`) in the study's tables.

    Examples
    --------
    >>> model_title("L2+lub"), model_title("L2"), model_title("rpy")
    ('tiloop L = 2 + lubrication', 'tiloop L = 2, no lubrication', 'tiloop RPY')
    >>> model_title("L3+lub<1.5-rot")
    'tiloop L = 3 + lubrication cut at 1.5 d, beads not rotating'
    """
    if label == "rpy":
        return "tiloop RPY"
    multipole = re.fullmatch(r"L(\d+)(\+lub)?(?:<([^-]+))?(-rot)?", label)
    if multipole is None:
        return f"tiloop {label}"
    order, lubricated, reach, held = multipole.groups()
    title = f"tiloop L = {order}" + (" + lubrication" if lubricated else ", no lubrication")
    if reach:
        title += f" cut at {reach} d"
    if held:
        title += ", beads not rotating"
    return title


def study_models(rows: list[dict[str, Any]]) -> list[str]:
    """The models of the study's tables: :data:`MODELS`, then every other model of the rows
    (sorted)."""
    present = {r["model"] for r in rows}
    return list(MODELS) + sorted(present - set(MODELS))


def model_label(scene: dict[str, Any]) -> str:
    """Short name of a resolved scene's hydrodynamic model (:func:`recorded_scene`):
    ``free-draining``, ``rpy``, ``L2+lub``, ``L2+lub<1.9`` (the correction cut off beyond
    1.9 d), ``L2-rot`` (beads held from rotating), ..."""
    hydro = scene["hydrodynamics"]
    if hydro["model"] != "multipole":
        return str(hydro["model"])
    label = f"L{hydro['order']}" + ("+lub" if hydro["lubrication"] else "")
    reach = hydro.get("lubrication_range")
    if hydro["lubrication"] and reach is not None and math.isfinite(reach):
        label += f"<{reach:g}"
    if hydro.get("rotation") is False:
        label += "-rot"
    return label


def _statistics(segments: list[dict[str, Any]]) -> tuple[float | None, float | None]:
    """Mobility evaluations per time unit and wall hours of the finished segments."""
    evaluations = wall = duration = 0.0
    for segment in segments:
        stats = segment.get("run_statistics")
        if isinstance(stats, dict) and segment.get("duration"):
            evaluations += stats.get("mobility_evaluations", 0)
            wall += stats.get("wall_seconds", 0.0)
            duration += segment["duration"]
    return (evaluations / duration, wall / 3600) if duration > 0 else (None, None)


def result_row(folder: Path, run: dict[str, Any], after: float | None) -> dict[str, Any] | None:
    """Classify one run of a sweep folder (all its segments,
    :func:`tiloop.campaign.chain.read_run`).

    Returns
    -------
    dict or None
        The :data:`RESULT_COLUMNS` of the run, plus ``classification`` (the ModeResult);
        None if the run has no trajectory here.
    """
    try:
        traj = chain.read_run(folder, run["name"])
    except TrajectoryError:
        return None
    scene = recorded_scene(traj)
    result = modes.classify(traj, after)
    row: dict[str, Any] = dict.fromkeys(RESULT_COLUMNS)
    row.update(result.parameters.defined())
    target = float(run.get("t_end") or scene["run"]["t_end"])
    done = run["done"]
    t_end = float(traj.times[-1])
    if done is not None and done["status"] < 0:
        status = "failed"
    elif chain.reached(t_end, target):
        status = "finished"
    elif done is not None and traj.parameters["segments"][-1]["status"] != "running":
        status = "to continue"  # finished below a raised t_end
    else:  # running, interrupted, or killed (still marked running)
        status = str(traj.parameters["segments"][-1]["status"] or "running")
    reason = result.reason
    ended = traj.parameters["segments"][-1]["status"]
    certificate = traj.parameters.get("certificate") if ended == "attractor" else None
    if isinstance(certificate, dict) and certificate.get("certified"):
        # ended on purpose at a certified stable equilibrium: its mode, not the window's
        status, reason = "certified", f"certified at t = {certificate['t']:g}"
        result = replace(result, mode=certificate["mode"], reason="")
        row.update(certified_values(certificate))  # the converged state's, not the window's
    elif status != "finished":
        reason = "; ".join(filter(None, [f"cut short at t = {t_end:g} ({status})", reason]))
    per_time, hours = _statistics(traj.parameters["segments"])
    row.update(
        B=float(scene["fibre"]["B"]),
        start=run["initial"] or scene["initial"]["shape"],
        model=model_label(scene),
        t_end=t_end,
        window_start=result.window[0],
        mode=result.mode,
        reached_at=result.reached_at,
        window_note=result.start,
        attractor="yes" if result.mode != "transient" else "no",
        t_target=target,
        status=status,
        perturbation=float(scene["initial"]["perturbation"]),
        evaluations_per_time=per_time,
        wall_hours=hours,
        reason=reason,
        name=run["name"],
        classification=result,
    )
    return row


def certified_values(certificate: dict[str, Any]) -> dict[str, float]:
    """The results columns a certificate gives exactly: v_z, v_h, and theta_F (translating),
    omega_fr and T_fr (rotating), or theta_mean and the mode's period and frequency
    (:data:`ORBIT_PERIODS`; periodic)."""
    out = {"v_z": certificate["v_z"], "v_h": certificate["v_h"]}
    period = certificate.get("period")
    if certificate["kind"] == "rotating":
        out.update(omega_fr=certificate["omega"], T_fr=period)
    elif certificate["kind"] == "periodic":
        out["theta_mean"] = certificate["theta"]
        if certificate["mode"] in ORBIT_PERIODS:
            omega, name = ORBIT_PERIODS[certificate["mode"]]
            out.update({name: period, omega: 2 * math.pi / period})
    else:
        out["theta_F"] = certificate["theta"]
    return out


def display_row(result: dict[str, Any]) -> dict[str, Any]:
    """A results row (:data:`RESULT_COLUMNS`) as a row of the table and figure (:data:`COLUMNS`)."""
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update(name=result.get("name"), B=result["B"], initial=result.get("start", ""))
    row["mode"] = result["mode"]
    # theta lies in [0, 90]: a value outside (an old extrapolated theta_F) is no result
    row["theta"] = next(
        (
            result.get(k)
            for k in ("theta_F", "theta_0", "theta_mean")
            if result.get(k) is not None and -0.5 <= result[k] <= 90.5
        ),
        None,
    )
    for key in ("theta_2", "phi_1", "t_char", "T_g", "T_tt", "v_z"):
        row[key] = result.get(key)
    if result["mode"] in MAIN_PERIOD:
        row["period_name"] = MAIN_PERIOD[result["mode"]]
        row["period"] = result.get(row["period_name"])
    row["lambda"] = result.get("growth_rate")
    row["run_status"] = result.get("status")
    if "classification" in result:
        row["classification"] = result["classification"]
    return row


def _row(folder: Path, run: dict[str, Any], after: float | None) -> dict[str, Any]:
    result = result_row(folder, run, after)
    if result is not None:
        return {**display_row(result), "initial": run["initial"]}
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update(name=run["name"], B=float(run["B"]), initial=run["initial"], mode="missing")
    row["run_status"] = "not run" if run["done"] is None else "failed"
    return row


def table(folder: str | Path, after: float | None = None) -> list[dict[str, Any]]:
    """Classify every run of a sweep folder; one row (dict of :data:`COLUMNS`) per run.

    Raises
    ------
    SceneError
        If the folder is not a sweep folder or none of its runs has a trajectory.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise SceneError(f"{folder}: no such sweep folder")
    rows = [_row(folder, run, after) for run in runs_of(folder)]
    if not any(r["mode"] != "missing" for r in rows):
        raise SceneError(f"{folder}: no run of this sweep has a trajectory yet (tiloop sweep)")
    return rows


def _fmt(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def markdown(rows: list[dict[str, Any]], fits: dict[str, Any]) -> str:
    """Markdown table of the rows and a list of the critical-B fits."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_fmt(r[c]) for c in COLUMNS) + " |" for r in rows]
    if fits:
        lines += ["", "Critical values of B:", ""]
        for name, fit in fits.items():
            if fit["r2"] < fitting.RELIABLE_R2:
                values = f"unreliable (R^2 < {fitting.RELIABLE_R2:g}): no value given"
            else:
                values = ", ".join(
                    _fit_value(k, v, fit["errors"].get(k), "+-") for k, v in fit["values"].items()
                )
            lines.append(f"- {name} ({fit['points']} points, R^2 = {fit['r2']:.3f}): {values}")
    return "\n".join(lines) + "\n"


def _fit_value(name: str, value: float, error: float | None, sign: str) -> str:
    """``name = value +- error``; the error left out where there is none (two points fix a
    line), the value where the error is larger (not resolved)."""
    if error is None or not math.isfinite(error):
        return f"{name} = {_fmt(value)}"
    if error >= abs(value):
        return f"{name} not resolved (uncertainty above the value)"
    return f"{name} = {_fmt(value)} {sign} {_fmt(error)}"


def csv_text(rows: list[dict[str, Any]]) -> str:
    """CSV of the rows (columns :data:`COLUMNS`)."""
    lines = [",".join(COLUMNS)]
    lines += [",".join(_fmt(r[c]).replace(",", ";") for c in COLUMNS) for r in rows]
    return "\n".join(lines) + "\n"


def _side(rows: list[dict[str, Any]], mode: str, key: str) -> tuple[list[float], list[float]]:
    chosen = [r for r in rows if r["mode"] == mode and r[key] is not None and r[key] > 0]
    return [r["B"] for r in chosen], [r[key] for r in chosen]


def _diverging_branch(
    b: list[float], y: list[float], toward: float
) -> tuple[list[float], list[float]]:
    """The points of one side of a boundary from the side's minimum of ``y`` to the point
    nearest the boundary ``toward``: where a divergence ``|B - B_crit|^(-p)`` can hold
    (``y`` rising towards B_crit). Farther from the boundary ``y`` may rise again (t_char of the
    tilted state near the next transition), which that law does not describe.

    Returns
    -------
    (B, y)
        Sorted by distance from ``toward``, nearest first.
    """
    order = sorted(range(len(b)), key=lambda k: abs(b[k] - toward))
    b, y = [b[k] for k in order], [y[k] for k in order]
    if not y:
        return b, y
    lowest = min(range(len(y)), key=y.__getitem__)
    return b[: lowest + 1], y[: lowest + 1]


def critical_fits(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Fits for the critical B of each initial shape, where there are enough points.

    Returns
    -------
    dict
        ``"<initial>: <fit>"`` -> ``{"values", "errors", "points", "r2"}``; fits are
        ``t_char vertical side`` / ``t_char tilted side`` (power law, >= 3 points each side,
        from the boundary to the side's minimum of t_char: :func:`_diverging_branch`),
        ``rocking theta_2 -> 0`` (line, >= 2 points), ``T_g divergence`` (power law, >= 3
        points), ``growth rate lambda -> 0`` (line, >= 2 points).
    """
    out: dict[str, Any] = {}

    def keep(label: str, fit: fitting.FitResult, points: int) -> None:
        if all(math.isfinite(v) for v in fit.values.values()):
            out[label] = {
                "values": fit.values,
                "errors": fit.errors,
                "points": points,
                "r2": fit.r2[0],
            }

    def power_law(label: str, b: list, y: list, guess: float, between: tuple) -> None:
        try:
            keep(label, fitting.fit_power_law(b, y, guess, between), len(b))
        except (RuntimeError, ValueError):
            pass

    for initial in sorted({r["initial"] for r in rows}):
        group = [r for r in rows if r["initial"] == initial]
        prefix = f"{initial}: " if initial else ""
        bv, tv = _side(group, "vertical", "t_char")
        bt, tt = _side(group, "tilted", "t_char")
        if bv and bt and max(bv) < min(bt):
            # B_crit lies between the last vertical and the first tilted run
            between = (max(bv), min(bt))
            guess = 0.5 * (max(bv) + min(bt))
            for label, b, t in (("vertical", bv, tv), ("tilted", bt, tt)):
                b, t = _diverging_branch(b, t, toward=guess)
                if len(b) >= 3:
                    power_law(f"{prefix}t_char {label} side", b, t, guess, between)
        b, a = _side(group, "rocking", "theta_2")
        if len(b) >= 2:
            keep(f"{prefix}rocking theta_2 -> 0", fitting.fit_line(b, a), len(b))
        b, tg = _side(group, "grtt", "T_g")
        if len(b) >= 3:
            # B_crit lies below the first GRTT run, above the last rocking run if there is one
            below = [r["B"] for r in group if r["mode"] == "rocking" and r["B"] < min(b)]
            low = max(below) if below else min(b) - 2 * (max(b) - min(b))
            power_law(f"{prefix}T_g divergence", b, tg, 0.5 * (low + min(b)), (low, min(b)))
        chosen = [r for r in group if r["lambda"] is not None]
        if len(chosen) >= 2:
            fit = fitting.fit_line([r["B"] for r in chosen], [r["lambda"] for r in chosen])
            keep(f"{prefix}growth rate lambda -> 0", fit, len(chosen))
    return out


def figure(
    rows: list[dict[str, Any]], fits: dict[str, Any], path: str | Path, title: str = ""
) -> None:
    """The figure of the rows (:func:`tiloop.viz.phase.figure`)."""
    from tiloop.viz import phase as phase_figure  # matplotlib: only when a figure is drawn

    phase_figure.figure(rows, fits, path, title)


def write_diagram(
    folders: list[Path], stem: Path | None = None, after: float | None = None
) -> tuple[str, Path]:
    """Table, critical-B fits and figure of B -> mode from sweep folders.

    Writes ``STEM.md``, ``.csv``, ``.json`` and ``.png`` (``stem`` defaults to
    ``folders[0] / "phase"``); with several folders each gets its own row of the figure.

    Returns
    -------
    (str, Path)
        The markdown table and the stem written.
    """
    rows = []
    for folder in folders:
        part = table(folder, after)
        if len(folders) > 1:  # one row of the figure per folder and initial shape
            for row in part:
                row["initial"] = (
                    f"{folder.name}: {row['initial']}" if row["initial"] else folder.name
                )
        rows += part
    fits = critical_fits(rows)
    stem = stem if stem is not None else folders[0] / "phase"
    stem.parent.mkdir(parents=True, exist_ok=True)
    text = markdown(rows, fits)
    Path(f"{stem}.md").write_text(text)
    Path(f"{stem}.csv").write_text(csv_text(rows))
    Path(f"{stem}.json").write_text(
        json.dumps(jsonable({"rows": rows, "fits": fits}), indent=1, default=str) + "\n"
    )
    figure(rows, fits, f"{stem}.png")
    return text, stem


# ---------------------------------------------------------------------------------------------
# study folder: results.csv + paper.csv -> figures, fits, README tables


def is_study(folder: Path) -> bool:
    """A study folder holds ``results.csv`` and is not a sweep folder."""
    return (folder / RESULTS).is_file() and not (folder / MANIFEST).is_file()


def read_results(path: Path) -> list[dict[str, Any]]:
    """Rows of a ``results.csv``: numbers as float, empty cells as None.

    Raises
    ------
    SceneError
        If the file lacks a column of :data:`RESULT_COLUMNS` before ``mode``.
    """
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in RESULT_COLUMNS[:6] if c not in (reader.fieldnames or [])]
        if missing:
            raise SceneError(f"{path}: missing columns {', '.join(missing)}")
        rows = []
        for raw in reader:
            row: dict[str, Any] = dict.fromkeys(RESULT_COLUMNS)
            for key, value in raw.items():
                if value in ("", None):
                    row[key] = None
                elif key in TEXT_COLUMNS:
                    row[key] = value
                else:
                    row[key] = float(value)
            rows.append(row)
    return rows


def _key(row: dict[str, Any]) -> tuple[str, str, float]:
    return (row["model"], row["start"], float(row["B"]))


def write_results(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write ``results.csv`` (sorted by model, start, B; floats to 7 significant digits)."""

    def cell(value: Any) -> str:
        if value is None:
            return ""
        if isinstance(value, float):
            return f"{value:.7g}"
        return str(value)

    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(RESULT_COLUMNS)
        for row in sorted(rows, key=_key):
            writer.writerow([cell(row.get(c)) for c in RESULT_COLUMNS])


def collect(folders: list[Path], study: Path, after: float | None = None) -> list[dict]:
    """Classify every run with a trajectory in the sweep folders and merge the rows into
    ``study/results.csv`` (a run's row replaces the one of the same model, start and B).

    Returns
    -------
    list of dict
        All rows of the merged file.
    """
    rows = {}
    path = study / RESULTS
    if path.is_file():
        rows = {_key(r): r for r in read_results(path)}
    for folder in folders:
        if not folder.is_dir():
            raise SceneError(f"{folder}: no such sweep folder")
        for run in runs_of(folder):
            row = result_row(folder, run, after)
            if row is not None:
                rows[_key(row)] = row
    study.mkdir(parents=True, exist_ok=True)
    write_results(path, list(rows.values()))
    return list(rows.values())


def read_paper(path: Path) -> list[dict[str, Any]]:
    """Rows of ``paper.csv`` (``start``, ``B`` (None for fits), ``quantity``, ``paper``,
    ``note``); none if the file is absent."""
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:
        row["B"] = float(row["B"]) if row.get("B") else None
    return rows


def study_fits(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """:func:`critical_fits` of each model and start, labelled ``"<model>, <start>: <fit>"``."""
    out = {}
    for model in sorted({r["model"] for r in rows}):
        shown = [{**display_row(r), "initial": r["start"]} for r in rows if r["model"] == model]
        for label, fit in critical_fits(shown).items():
            out[f"{model}, {label}"] = fit
    return out


def _short(value: float) -> str:
    return f"{value:.4g}"


def _cell(row: dict[str, Any] | None, quantity: str, fits: dict[str, Any], label: str) -> str:
    """One tiloop cell of the side-by-side table."""
    if quantity.startswith("fit:"):
        _, name, key = quantity.split(":")
        fit = fits.get(f"{label}: {name}")
        if fit is None:
            return NOT_RUN if row is None else "no fit"
        quality = f"{fit['points']} points, R² {fit['r2']:.2f}"
        if fit["r2"] < fitting.RELIABLE_R2:
            return f"unreliable fit ({quality})"
        value, error = fit["values"][key], fit["errors"].get(key)
        if error is not None and math.isfinite(error) and error >= abs(value):
            return f"not resolved ({quality})"
        spread = f" ± {_short(error)}" if error is not None and math.isfinite(error) else ""
        return f"{_short(value)}{spread} ({quality})"
    if row is None:
        return NOT_RUN
    mark = "" if row["status"] == "finished" else f" (t = {row['t_end']:g}, {row['status']})"
    if quantity == "mode":
        return f"{row['mode']}{mark}"
    value = row.get(quantity)
    if value is None:
        return f"– ({row['mode']})"
    return f"{_short(value)}{mark}"


def reproduced(
    paper: list[dict[str, Any]], rows: list[dict[str, Any]], model: str, source: str | None = None
) -> tuple[int, int]:
    """How many of the paper's mode assignments a model reproduces.

    Parameters
    ----------
    paper, rows : list of dict
        Rows of ``paper.csv`` and of ``results.csv``.
    model : str
    source : str, optional
        Only the assignments of this ``source`` of ``paper.csv`` (``text``: the B the paper
        names in its text; ``range``: filled in from a range of B), default all.

    Returns
    -------
    (reproduced, ran)
        Of the assignments the model has a run for (``ran``), those whose run reached its end
        (:data:`SETTLED`) in the paper's mode.
    """
    by_key = {_key(r): r for r in rows}
    same = ran = 0
    for entry in paper:
        if entry["quantity"] != "mode" or entry["B"] is None:
            continue
        if source is not None and entry.get("source") != source:
            continue
        row = by_key.get((model, entry["start"], entry["B"]))
        if row is None:
            continue
        ran += 1
        same += row["status"] in SETTLED and row["mode"] == entry["paper"]
    return same, ran


def comparison(
    paper: list[dict[str, Any]],
    rows: list[dict[str, Any]],
    fits: dict,
    models: list[str] | None = None,
) -> str:
    """Markdown side-by-side table: each paper value and tiloop's for every model (default
    :func:`study_models`; ``not run yet`` where there is no row), after two rows counting the
    paper's mode assignments each model reproduces (:func:`reproduced`): over every B it ran,
    and over the B the paper names in its text."""
    models = study_models(rows) if models is None else models
    by_key = {_key(r): r for r in rows}
    head = ["quantity", "start", "B", "paper"] + [model_title(m) for m in models]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    assignments = [e for e in paper if e["quantity"] == "mode" and e["B"] is not None]
    for source, which in ((None, "every B it ran"), ("text", "the B named in the text")):
        count = sum(1 for e in assignments if source is None or e.get("source") == source)
        cells = ["modes reproduced", "", which, f"{count} modes"]
        for model in models:
            same, ran = reproduced(paper, rows, model, source)
            cells.append(f"{same} of {ran}" if ran else NOT_RUN)
        lines.append("| " + " | ".join(cells) + " |")
    for entry in paper:
        b = entry["B"]
        cells = [entry["quantity"], entry["start"], "" if b is None else f"{b:g}"]
        cells.append(entry["paper"] + (f" ({entry['note']})" if entry.get("note") else ""))
        for model in models:
            label = f"{model}, {entry['start']}"
            if b is None:
                group = [r for r in rows if r["model"] == model and r["start"] == entry["start"]]
                cells.append(_cell(group[0] if group else None, entry["quantity"], fits, label))
            else:
                row = by_key.get((model, entry["start"], b))
                cells.append(_cell(row, entry["quantity"], fits, label))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def mode_agreement(paper: list[dict[str, Any]], rows: list[dict[str, Any]], model: str) -> str:
    """One line: how many of the paper's mode assignments the model's settled runs
    (:data:`SETTLED`) reproduce, over all and over the B named in the paper's text."""
    by_key = {_key(r): r for r in rows}
    same, other, unsettled, short, absent = [], [], [], [], 0
    for entry in paper:
        if entry["quantity"] != "mode" or entry["B"] is None:
            continue
        row = by_key.get((model, entry["start"], entry["B"]))
        if row is None:
            absent += 1
        elif row["status"] not in SETTLED:
            short.append(row)
        elif row["mode"] == entry["paper"]:
            same.append(row)
        elif row["mode"] == "transient":
            unsettled.append(row)
        else:
            other.append(row)
    differing = ", ".join(f"{r['start']} {r['B']:g} ({r['mode']})" for r in other) or "none"
    counted = len(same) + len(other)
    named, ran = reproduced(paper, rows, model, "text")
    line = (
        f"{model}: {len(same)} of {counted} finished runs in an attracting mode reach the "
        f"paper's mode ({named} of the {ran} runs at a B named in the paper's text); "
        f"differing: {differing}; {len(unsettled)} finished but transient, "
        f"{len(short)} cut short, {absent} {NOT_RUN}"
    )
    resolved, replaced = with_reruns(rows, model)
    if not replaced:
        return line
    every, of_every = reproduced(paper, resolved, model)
    named, of_named = reproduced(paper, resolved, model, "text")
    changes = ", ".join(
        f"{r['B']:g} {old} -> {r['mode']}" for r, old in sorted(replaced, key=lambda x: x[0]["B"])
    )
    return (
        f"{line}. With the reruns from the flat start's end state (start `kicked`) in place of "
        f"{len(replaced)} flat rows: {every} of {of_every} ({named} of {of_named} named "
        f"in the text); the rows: {changes}"
    )


def with_reruns(
    rows: list[dict[str, Any]], model: str
) -> tuple[list[dict[str, Any]], list[tuple[dict[str, Any], str]]]:
    """The model's rows with each settled row of a rerun start (:data:`RERUNS`) in place of
    the row it continues (same model and B), or added where that start has no row.

    Returns
    -------
    (rows, replaced)
        The rows (the reruns under the start they continue), and each substituted row with
        the mode of the row it replaced (:data:`NOT_RUN` where there was none).
    """
    by_key = {_key(r): r for r in rows}
    out = {k: r for k, r in by_key.items() if k[0] == model}
    replaced = []
    for (m, start, b), row in by_key.items():
        target = RERUNS.get(start)
        if m != model or target is None or row["status"] not in SETTLED:
            continue
        old = out.get((m, target, b))
        out[(m, target, b)] = moved = {**row, "start": target}
        replaced.append((moved, NOT_RUN if old is None else old["mode"]))
    return list(out.values()), replaced


def _num(row: dict[str, Any], key: str, digits: str) -> str:
    return "" if row.get(key) is None else format(row[key], digits)


def runs_table(rows: list[dict[str, Any]]) -> str:
    """Markdown list of the runs: model, start, B, mode, how far and why (and why the window
    starts where it does, where that is not the second half of the run)."""
    head = ["model", "start", "perturbation", "B", "mode", "t_end", "window", "reached_at"]
    head += ["status", "evals / t", "wall h", "note"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in sorted(rows, key=_key):
        cells = [r["model"], r["start"], _num(r, "perturbation", "g"), _num(r, "B", "g")]
        cells += [r["mode"], _num(r, "t_end", "g"), _num(r, "window_start", "g")]
        cells += [_num(r, "reached_at", ".0f"), r["status"] or ""]
        cells += [_num(r, "evaluations_per_time", ".3g"), _num(r, "wall_hours", ".2g")]
        note = r.get("reason") or ""
        if r.get("window_note") and not r["window_note"].startswith(modes.SECOND_HALF):
            note = "; ".join(filter(None, [note, f"window {r['window_note']}"]))
        cells.append(note.replace("|", "/"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def perturbation_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table of the runs of one model and B started from the same shape with seeded
    perturbations of different sizes (starts ``flat``, ``flat-p1e-8``, ...): mode, theta,
    main period and the time the mode was reached, one column per size. Empty if none."""
    groups: dict[tuple[str, float], dict[float, dict[str, Any]]] = {}
    for r in rows:
        if r.get("perturbation") is not None and r["start"].split("-p")[0] == "flat":
            groups.setdefault((r["model"], r["B"]), {})[r["perturbation"]] = r
    groups = {k: v for k, v in groups.items() if len(v) > 1}
    if not groups:
        return ""
    sizes = sorted({size for group in groups.values() for size in group})
    head = ["model", "B"] + [f"perturbation {size:g} d" for size in sizes]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (model, b), group in sorted(groups.items()):
        cells = [model, f"{b:g}"]
        for size in sizes:
            r = group.get(size)
            if r is None:
                cells.append(NOT_RUN)
                continue
            shown = display_row(r)
            parts = [r["mode"]]
            if shown["theta"] is not None:
                parts.append(f"theta {shown['theta']:.4g}")
            if shown["period"] is not None:
                parts.append(f"{shown['period_name']} {shown['period']:.4g}")
            if r.get("reached_at") is not None:
                parts.append(f"from t = {r['reached_at']:.0f}")
            if r["status"] != "finished":
                parts.append(f"t = {r['t_end']:g}, {r['status']}")
            cells.append(", ".join(parts))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _fit_lines(fits: dict[str, Any]) -> str:
    if not fits:
        return "No critical-B fit yet (too few runs on either side of a boundary).\n"
    return markdown([], fits).split("Critical values of B:\n\n", 1)[1]


def _file_label(model: str) -> str:
    return model.replace("+", "-")


def render(study: Path) -> dict[str, Any]:
    """Figures, fits and README tables of a study folder, from its results.csv and paper.csv.

    Writes ``phase_<model>.png`` per model, ``fits.json``, and the part of ``README.md``
    between :data:`BEGIN` and :data:`END` (appended if the markers are absent).

    Returns
    -------
    dict
        ``rows``, ``fits``, ``figures`` (paths), ``agreement`` (one line per model).
    """
    rows = read_results(study / RESULTS)
    paper = read_paper(study / PAPER)
    fits = study_fits(rows)
    figures = []
    for model in sorted({r["model"] for r in rows}):
        shown = [{**display_row(r), "initial": r["start"]} for r in rows if r["model"] == model]
        mine = {k: v for k, v in fits.items() if k.startswith(f"{model}, ")}
        path = study / f"phase_{_file_label(model)}.png"
        figure(shown, mine, path, title=model_title(model))
        figures.append(path)
    (study / "fits.json").write_text(json.dumps(jsonable(fits), indent=1) + "\n")
    agreement = [mode_agreement(paper, rows, model) for model in study_models(rows)]
    block = "\n".join(
        [
            BEGIN,
            "",
            "### Paper and tiloop side by side",
            "",
            "A cell of tiloop is the value in the classified window of the run at that B; "
            "`– (mode)` means tiloop's run is in a mode without that parameter; "
            "`(t = ..., status)` marks a run that has not reached its t_end. The first two "
            "rows count the paper's mode assignments each model's runs reproduce (run to "
            "their end in the paper's mode), of those it ran: at every B, and at the B the "
            "paper names in its text (`paper.csv` `source`; the others are filled in from "
            "its ranges of B).",
            "",
            comparison(paper, rows, fits),
            "### Mode assignments",
            "",
            *[f"- {line}" for line in agreement],
            "",
            "### Perturbation size",
            "",
            perturbation_table(rows) or "No run of the perturbation-size check yet.\n",
            "### Critical values of B",
            "",
            _fit_lines(fits),
            "### Runs",
            "",
            runs_table(rows),
            "Figures: " + ", ".join(f"[{p.name}]({p.name})" for p in figures),
            "",
            END,
        ]
    )
    readme = study / "README.md"
    text = readme.read_text() if readme.is_file() else ""
    if BEGIN in text and END in text:
        before, rest = text.split(BEGIN, 1)
        text = before + block + rest.split(END, 1)[1]
    else:
        text = text + ("\n" if text else "") + block + "\n"
    readme.write_text(text)
    return {"rows": rows, "fits": fits, "figures": figures, "agreement": agreement}
