"""The figure of a bifurcation diagram (``tiloop bifurcation``): the polar angle theta and the
settling velocity v_z of every branch against B, stable stretches solid and unstable ones
dashed, every special point marked and labelled with its kind and B."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

MARKERS = {
    "fold": "s",
    "pitchfork": "D",
    "hopf": "o",
    "fold_of_cycles": "s",
    "period_doubling": "v",
    "torus": "*",
    "symmetry_breaking": "^",
}
"""Marker of each kind of special point."""


def _stretches(rows: list[dict]) -> list[list[dict]]:
    """The rows of one branch cut where their stability changes (each stretch shares its
    end point with the next, so the curve stays continuous)."""
    out: list[list[dict]] = []
    for row in rows:
        if out and out[-1][-1]["stable"] == row["stable"]:
            out[-1].append(row)
        else:
            if out:
                out[-1].append(row)
            out.append([row])
    return out


def figure(
    rows: list[dict],
    points: list[dict],
    png: Path,
    title: str = "",
    boundaries: dict[str, float] | None = None,
    modes: list[tuple[float, str]] | None = None,
) -> Path:
    """Draw theta [degrees] and v_z [d / tau_b] against B from ``branches.csv``'s rows
    (``rows``) and ``points.csv``'s (``points``) into ``png``.

    Parameters
    ----------
    rows : list of dict
        ``B``, ``branch``, ``stable``, ``theta``, ``v_z`` each.
    points : list of dict
        ``B``, ``kind``, ``branch`` each.
    png : Path
    title : str
    boundaries : dict of str to float, optional
        Boundaries to draw as dotted vertical lines, by label (a paper's).
    modes : list of (float, str), optional
        The mode a run reached at each B (a phase diagram), drawn as a strip of labelled
        markers along the top of the theta axes.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(10, 8), sharex=True, layout="constrained")
    names = list(dict.fromkeys(row["branch"] for row in rows))
    colours = plt.cm.tab10(np.arange(len(names)) % 10)
    for name, colour in zip(names, colours, strict=True):
        mine = [row for row in rows if row["branch"] == name]
        mine.sort(key=lambda row: row.get("index", 0))
        for ax, key in zip(axes, ("theta", "v_z"), strict=True):
            for k, stretch in enumerate(_stretches(mine)):
                ax.plot(
                    [r["B"] for r in stretch],
                    [r[key] for r in stretch],
                    "-" if stretch[0]["stable"] else "--",
                    color=colour,
                    lw=1.8,
                    label=name if (key == "theta" and k == 0) else None,
                )
    for point in points:
        on = [row for row in rows if row["branch"] == point["branch"]]
        if not on:
            continue
        nearest = min(on, key=lambda row: abs(math.log(row["B"] / point["B"])))
        for ax, key in zip(axes, ("theta", "v_z"), strict=True):
            ax.plot(point["B"], nearest[key], MARKERS.get(point["kind"], "x"), color="k", ms=6)
            ax.annotate(
                f"{point['kind']} {point['B']:.5g}",
                (point["B"], nearest[key]),
                textcoords="offset points",
                xytext=(4, 6),
                fontsize=7,
                rotation=30,
            )
    for label, b in (boundaries or {}).items():
        for ax in axes:
            ax.axvline(b, color="0.4", ls=":", lw=1)
        axes[0].annotate(
            label,
            (b, 1.0),
            xycoords=("data", "axes fraction"),
            fontsize=6,
            rotation=90,
            va="top",
            ha="right",
            color="0.3",
        )
    if modes:
        names = sorted({mode for _, mode in modes})
        palette = dict(zip(names, plt.cm.Set2(np.arange(len(names)) % 8), strict=True))
        top = axes[0].get_ylim()[1]
        for name in names:
            bs = [b for b, mode in modes if mode == name]
            axes[0].plot(
                bs,
                [top] * len(bs),
                "|",
                ms=14,
                mew=3,
                color=palette[name],
                label=f"run: {name}",
                clip_on=False,
            )
    axes[0].set_ylabel("theta [degrees]")
    axes[1].set_ylabel("v_z [d / tau_b]")
    axes[1].set_xlabel("B")
    axes[0].legend(fontsize=7, ncol=3, title="solid: stable, dashed: unstable", title_fontsize=7)
    if title:
        axes[0].set_title(title)
    png = Path(png)
    fig.savefig(png, dpi=130)
    plt.close(fig)
    return png
