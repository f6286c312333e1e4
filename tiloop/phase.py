"""``tiloop phase-diagram``: B -> dynamical mode from sweep folders, as a table and a figure.

Every trajectory of one or more sweep folders (``tiloop sweep``) is classified by
:func:`tiloop.modes.classify`; the table of B, mode and key parameters is printed as Markdown
and written as ``OUT.md`` and ``OUT.csv``, and ``OUT.png`` shows the modes against B for each
initial shape (the paper's figures for the flat start, section 3.6, and the non-planar start,
section 4) with the key angle and periods. Where the data allow, the critical values of B are
fitted as the paper does:

- t_char = t0 |B - B_crit|^-p on the vertical and on the tilted side (section 3.2);
- the rocking amplitude theta_2 vanishing linearly at B_crit (section 3.3);
- the gyration period T_g ~ |B - B_crit|^-chi diverging at B_crit (section 3.3, appendix C);
- the growth rate lambda of the theta oscillation amplitude (``growth_rate`` of
  :class:`tiloop.modes.Parameters`), linear in B, vanishing at B_crit (section 4:
  A_o(t) ~ exp(lambda t)).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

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

COLOURS = {
    "vertical": "#1f77b4",
    "tilted": "#ff7f0e",
    "rocking": "#2ca02c",
    "grtt": "#d62728",
    "frozen_rotating": "#9467bd",
    "tank_treading": "#8c564b",
    "swinging": "#e377c2",
    "flapping": "#17becf",
    "irregular": "#7f7f7f",
    "transient": "#bcbd22",
}


def _scene_error(message: str) -> Exception:
    from tiloop.scene import SceneError

    return SceneError(message)


def runs_of(folder: Path) -> list[dict[str, Any]]:
    """Runs of a sweep folder: from ``sweep.json``, else from the scene files with a trajectory.

    Returns
    -------
    list of dict
        ``name``, ``B``, ``initial``, ``trajectory`` (Path), ``done`` (recorded outcome or None).
    """
    manifest = folder / "sweep.json"
    runs = []
    if manifest.is_file():
        for run in json.loads(manifest.read_text())["runs"]:
            runs.append({**run, "trajectory": folder / run["trajectory"]})
    else:
        for scene in sorted(folder.glob("*.toml")):
            try:
                b = float(tomllib.loads(scene.read_text())["fibre"]["B"])
            except (KeyError, ValueError, tomllib.TOMLDecodeError):
                continue
            runs.append(
                {"name": scene.stem, "B": b, "initial": "", "trajectory": scene.with_suffix(".h5")}
            )
    for run in runs:
        try:
            run["done"] = json.loads(run["trajectory"].with_suffix(".done").read_text())
        except (OSError, ValueError):
            run["done"] = None
    return sorted(runs, key=lambda r: (r["initial"], r["B"]))


def _row(run: dict[str, Any], after: float | None) -> dict[str, Any]:
    from tiloop import modes
    from tiloop.trajectory import TrajectoryError, read

    row: dict[str, Any] = {c: None for c in COLUMNS}
    row.update(name=run["name"], B=float(run["B"]), initial=run["initial"])
    done = run["done"]
    row["run_status"] = (
        "not run" if done is None else ("finished" if done["status"] == 0 else "failed")
    )
    try:
        traj = read(run["trajectory"])
    except TrajectoryError:
        row["mode"] = "missing"
        return row
    result = modes.classify(traj, after)
    p = result.parameters
    row["mode"] = result.mode
    row["theta"] = next((v for v in (p.theta_F, p.theta_0, p.theta_mean) if v is not None), None)
    for key in ("theta_2", "phi_1", "t_char", "T_g", "T_tt", "v_z"):
        row[key] = getattr(p, key)
    if result.mode in MAIN_PERIOD:
        row["period_name"] = MAIN_PERIOD[result.mode]
        row["period"] = getattr(p, row["period_name"])
    row["lambda"] = p.growth_rate
    row["classification"] = result
    return row


def table(folder: str | Path, after: float | None = None) -> list[dict[str, Any]]:
    """Classify every run of a sweep folder; one row (dict of :data:`COLUMNS`) per run.

    Raises
    ------
    SceneError
        If the folder holds no runs.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise _scene_error(f"{folder}: no such sweep folder")
    runs = runs_of(folder)
    if not runs:
        raise _scene_error(f"{folder}: no sweep.json and no scene files with B")
    return [_row(run, after) for run in runs]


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
            values = ", ".join(
                f"{k} = {_fmt(v)} +- {_fmt(fit['errors'].get(k))}" for k, v in fit["values"].items()
            )
            lines.append(f"- {name} ({fit['points']} points, R^2 = {fit['r2']:.3f}): {values}")
    return "\n".join(lines) + "\n"


def csv_text(rows: list[dict[str, Any]]) -> str:
    """CSV of the rows (columns :data:`COLUMNS`)."""
    lines = [",".join(COLUMNS)]
    lines += [",".join(_fmt(r[c]).replace(",", ";") for c in COLUMNS) for r in rows]
    return "\n".join(lines) + "\n"


def _side(rows: list[dict[str, Any]], mode: str, key: str) -> tuple[list[float], list[float]]:
    chosen = [r for r in rows if r["mode"] == mode and r[key] is not None and r[key] > 0]
    return [r["B"] for r in chosen], [r[key] for r in chosen]


def critical_fits(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Fits for the critical B of each initial shape, where there are enough points.

    Returns
    -------
    dict
        ``"<initial>: <fit>"`` -> ``{"values", "errors", "points", "r2"}``; fits are
        ``t_char vertical side`` / ``t_char tilted side`` (power law, >= 3 points each side),
        ``rocking theta_2 -> 0`` (line, >= 2 points), ``T_g divergence`` (power law, >= 3
        points), ``growth rate lambda -> 0`` (line, >= 2 points).
    """
    from tiloop import fitting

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


def figure(rows: list[dict[str, Any]], fits: dict[str, Any], path: str | Path) -> None:
    """PNG: modes against B per initial shape (coloured bands); theta and the periods against B
    for the settled (not transient) runs; dashed lines at the fitted critical B with R^2 >= 0.8."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    bs = [r["B"] for r in rows]
    log = min(bs) > 0 and max(bs) / min(bs) > 5
    initials = sorted({r["initial"] for r in rows})
    fig, axes = plt.subplots(
        3, 1, figsize=(10, 9), sharex=True, height_ratios=[1, 2, 2], layout="constrained"
    )
    ax = axes[0]
    for k, initial in enumerate(initials):
        group = sorted((r for r in rows if r["initial"] == initial), key=lambda r: r["B"])
        edges = [g["B"] for g in group]
        for j, r in enumerate(group):
            lo = edges[j] if j == 0 else _mid(edges[j - 1], edges[j], log)
            hi = edges[j] if j == len(group) - 1 else _mid(edges[j], edges[j + 1], log)
            colour = COLOURS.get(r["mode"], "white")
            ax.fill_between([lo, hi], k - 0.35, k + 0.35, color=colour, alpha=0.35, lw=0)
            ax.plot(r["B"], k, "o", color=colour, mec="k", ms=7)
    ax.set_yticks(range(len(initials)), [i or "sweep" for i in initials])
    ax.set_ylim(-0.6, len(initials) - 0.4)
    ax.set_title("dynamical mode against B")
    present = [m for m in COLOURS if any(r["mode"] == m for r in rows)]
    ax.legend(
        handles=[Patch(color=COLOURS[m], label=m) for m in present],
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=8,
    )
    ax = axes[1]
    settled = [r for r in rows if r["mode"] != "transient"]
    for r in settled:
        if r["theta"] is None:
            continue
        spread = r["theta_2"] or 0.0
        ax.errorbar(
            r["B"], r["theta"], yerr=spread, fmt="o", color=COLOURS.get(r["mode"], "k"), mec="k"
        )
    ax.set_ylabel(r"$\theta_F$, $\theta_0 \pm \theta_2$ [deg]")
    ax = axes[2]
    markers = {"period": "o", "T_g": "s", "T_tt": "^", "t_char": "x"}
    for key, marker in markers.items():
        points = [(r["B"], r[key], r["mode"]) for r in settled if r[key] is not None and r[key] > 0]
        if points:
            style = {"edgecolors": "k"} if marker != "x" else {}
            ax.scatter(
                [p[0] for p in points],
                [p[1] for p in points],
                c=[COLOURS.get(p[2], "k") for p in points],
                marker=marker,
                label=key if key != "period" else "main period",
                **style,
            )
    times = [r[k] for r in settled for k in markers if r[k] is not None and r[k] > 0]
    if times:
        if max(times) / min(times) > 10:
            ax.set_yscale("log")
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_ylabel(r"time [$\tau_b$]")
    ax.set_xlabel("B")
    if log:
        ax.set_xscale("log")
    for fit in fits.values():
        if fit["r2"] < 0.8:  # not a divergence or a clear zero: no line
            continue
        b_crit = fit["values"].get("B_crit")
        if b_crit is not None and min(bs) <= b_crit <= max(bs):
            for a in axes:
                a.axvline(b_crit, color="k", ls="--", lw=0.8)
            # the fit's name is in the Markdown table; here only its value
            axes[0].text(
                b_crit,
                1.0,
                f" {b_crit:.0f}",
                transform=axes[0].get_xaxis_transform(),
                fontsize=7,
                va="bottom",
                ha="center",
            )
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _mid(a: float, b: float, log: bool) -> float:
    return math.sqrt(a * b) if log else 0.5 * (a + b)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "folders",
        type=Path,
        nargs="+",
        metavar="SWEEP_DIR",
        help="sweep output folder(s) from tiloop sweep (e.g. a flat and a non-planar start)",
    )
    parser.add_argument(
        "-o",
        "--out",
        type=Path,
        default=None,
        help="output stem for .md, .csv, .json, .png (default: first SWEEP_DIR/phase)",
    )
    parser.add_argument(
        "--after", type=float, default=None, help="start of the analysed window [tau_b]"
    )


def execute(args: argparse.Namespace) -> int:
    rows = []
    for folder in args.folders:
        part = table(folder, args.after)
        if len(args.folders) > 1:  # one row of the figure per folder and initial shape
            for row in part:
                row["initial"] = (
                    f"{folder.name}: {row['initial']}" if row["initial"] else folder.name
                )
        rows += part
    fits = critical_fits(rows)
    stem = args.out if args.out is not None else args.folders[0] / "phase"
    stem.parent.mkdir(parents=True, exist_ok=True)
    text = markdown(rows, fits)
    print(text, end="")
    Path(f"{stem}.md").write_text(text)
    Path(f"{stem}.csv").write_text(csv_text(rows))
    from tiloop.modes import jsonable

    Path(f"{stem}.json").write_text(
        json.dumps(jsonable({"rows": rows, "fits": fits}), indent=1, default=str) + "\n"
    )
    figure(rows, fits, f"{stem}.png")
    print(f"wrote {stem}.md, {stem}.csv, {stem}.json, {stem}.png")
    return 0
