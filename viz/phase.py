"""The phase diagram's figure: modes, angles and periods against B (matplotlib, Agg backend).

Drawn by :func:`tiloop.campaign.phase.write_diagram` and :func:`tiloop.campaign.phase.render`
from their rows; kept here, beside the other figures, so that the campaign layer does not
import matplotlib.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from tiloop.analysis.fitting import RELIABLE_R2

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
"""Colour of each mode in the figure."""


def figure(
    rows: list[dict[str, Any]], fits: dict[str, Any], path: str | Path, title: str = ""
) -> None:
    """Modes against B per initial shape (coloured bands); theta and the periods against B for
    the settled (not transient) runs, or a note where there are none; dashed lines at the
    fitted critical B of fits with R^2 >=
    :data:`tiloop.analysis.fitting.RELIABLE_R2`. The format follows the suffix of
    ``path`` (png, pdf, svg).

    Parameters
    ----------
    rows : list of dict
        Rows of :data:`tiloop.campaign.phase.COLUMNS` (B, initial, mode, theta, theta_2,
        period, T_g, T_tt, t_char, ...).
    fits : dict
        :func:`tiloop.campaign.phase.critical_fits`.
    path : path-like
    title : str
    """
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
    ax.set_title(f"{title}: dynamical mode against B" if title else "dynamical mode against B")
    present = [m for m in COLOURS if any(r["mode"] == m for r in rows)]
    ax.legend(
        handles=[Patch(color=COLOURS[m], label=m) for m in present],
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=8,
    )
    ax = axes[1]
    settled = [r for r in rows if r["mode"] not in ("transient", "missing")]
    if not settled:
        for a in axes[1:]:
            a.set_yticks([])
        axes[1].text(
            0.5,
            0.5,
            "no run in an attracting mode yet:\nevery run is transient or cut short",
            transform=axes[1].transAxes,
            ha="center",
            va="center",
            fontsize=12,
            color="0.3",
        )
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
        if fit["r2"] < RELIABLE_R2:  # not a divergence or a clear zero: no line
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
