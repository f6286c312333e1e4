"""The paper's bifurcation diagram, computed: every branch of steady states through the flat
runs' vertical (B = 5000), tilted (13501) and frozen rotating (22497) states, continued over
B = 1000 .. 40000 with ``tiloop bifurcation`` (pseudo-arclength, exact Jacobians), the branches
switched onto at their pitchforks, and the orbits born where a branch loses its stability at a
Hopf point; for the stated model (multipole L = 2 + lubrication) and the variant that
reproduces the paper's numbers (L = 2 without lubrication).

    python studies/paper/bifurcation.py            # compute (resumable) and write the tables
    python studies/paper/bifurcation.py --render   # the tables from what is computed

Each model's branches go to ``bifurcation/<model>/`` (``branches.csv``, ``points.csv``, its
figure; the branch files themselves are not committed, a rerun recomputes them in minutes for
the steady branches). ``bifurcation.csv`` and ``bifurcation.md`` beside this file hold one row
for every boundary the paper names: the paper's B, and for each model the bifurcation computed
there (kind, B, frequency), or where the flat start's choice is between coexisting attractors,
the range over which they coexist and which one the committed runs (``results.csv``) reach;
``bifurcation.png`` draws both models' branches beside the paper's boundaries and the runs'
modes. Nothing is fitted: every number is the model's own.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
from pathlib import Path

from readme_table import into_readme, write_csv

HERE = Path(__file__).resolve().parent
STATES = HERE / "state" / "flat"
STARTS = ("flat_B005000.json", "flat_B013501.json", "flat_B022497.json")
"""The flat runs' end states the branches start from: vertical, tilted, frozen rotating."""

ORBIT_STARTS = {
    "L2+lub": (("flat/flat_B037244.json", 326.787), ("flat/flat_B040000.json", 160.927)),
    "L2": (
        ("nolub/flat_B035993.json", 301.758),
        ("nolub_rest/flat_B040000.json", 157.425),
        ("nolub/flat_B037244.json", 306.616),
    ),
}
"""Each model's swinging and flapping runs' end states (``state/``) that branches of orbits
start from (``--orbit``: ``o0`` the swinging, ``o1`` the flapping, and for the variant ``o2``
its asymmetric swinging at 37244, which drifts 1.7 d sideways a period: swinging.csv), with
the runs' periods (results.csv, ``T_swing`` and ``T_flap``) as the guesses."""

MODELS = {
    "L2+lub": (),
    "L2": ("hydrodynamics.lubrication=false",),
}
"""The models (as results.csv names them) and the changes of the study's scene that make them."""

B_RANGE = (1000.0, 40000.0)

PAPER = [
    ("vertical -> tilted", 6366.0, "pitchfork of the vertical branch"),
    ("tilted -> rocking", 13877.0, "Hopf point of the tilted branch"),
    ("rocking -> GRTT", 14218.0, "torus bifurcation of the rocking orbits"),
    ("GRTT -> frozen rotating", 17450.0, "frozen rotating stable from its lower Hopf point"),
    ("frozen rotating -> irregular (18622 .. 19634)", 18622.0, "frozen rotating still stable"),
    ("frozen rotating -> irregular (33746)", 33746.0, "frozen rotating still stable"),
    ("irregular -> tank-treading", 34843.0, "no steady state or orbit computed"),
    ("tank-treading -> swinging", 35993.0, "the swinging run's orbit continued; swinging.csv"),
    ("swinging -> flapping", 40000.0, "the flapping run's orbit continued"),
    ("non-planar start: tilted -> frozen rotating", 13167.0, "frozen rotating's lower Hopf point"),
]
"""(boundary, the paper's B, where in the computed diagram to look): the paper's B is its
boundary (between its last B of one mode and the first of the next where it gives none)."""


def read(path: Path) -> list[dict]:
    with open(path) as fh:
        return list(csv.DictReader(fh))


def written(model: str) -> Path:
    """``branches.csv`` and ``points.csv`` of ``model``'s folder from its branch files as they
    stand (a computation still running or stopped included); the folder."""
    from tiloop.dynamics.bifurcation_diagram import Diagram
    from tiloop.io import sources

    out = HERE / "bifurcation" / model
    scene = sources.load(STATES / STARTS[0], assignments=list(MODELS[model])).scene
    Diagram(scene, out, B_RANGE).write()
    return out


def compute(model: str) -> Path:
    """Run (or resume) ``tiloop bifurcation`` for ``model``; its output folder."""
    from tiloop.cli import main

    out = HERE / "bifurcation" / model
    argv = ["bifurcation", *[str(STATES / s) for s in STARTS]]
    for state, period in ORBIT_STARTS[model]:
        argv += ["--orbit", str(HERE / "state" / state), str(period)]
    for change in MODELS[model]:
        argv += ["--set", change]
    argv += ["--B", *(str(b) for b in B_RANGE), "-o", str(out)]
    code = main(argv)
    if code:
        raise SystemExit(f"tiloop bifurcation for {model} exited with {code}")
    return out


def _float(value: str) -> float:
    return float(value) if value not in ("", None) else math.nan


def runs(model: str) -> list[tuple[float, str]]:
    """``(B, mode)`` of the flat-start runs of ``model`` in results.csv."""
    rows = read(HERE / "results.csv")
    return [
        (float(r["B"]), r["mode"]) for r in rows if r["model"] == model and r["start"] == "flat"
    ]


def stable_stretch(rows: list[dict], prefix: str, kind: str, b0: float) -> tuple[float, float]:
    """The stretch of B around ``b0`` over which the points of ``kind`` on the branches whose
    names start with ``prefix`` are all stable: from the last unstable point below (or the
    lowest point) to the first unstable one above (or the highest), as (lo, hi)."""
    mine = sorted(
        (float(r["B"]), r["stable"] == "True")
        for r in rows
        if r["branch"].startswith(prefix) and r["kind"] == kind
    )
    below = [b for b, ok in mine if b <= b0 and not ok]
    above = [b for b, ok in mine if b >= b0 and not ok]
    lo = max(below) if below else mine[0][0]
    hi = min(above) if above else mine[-1][0]
    return lo, hi


def first(points: list[dict], kind: str, branch_prefix: str) -> dict | None:
    """The special point of ``kind`` on the branches starting with ``branch_prefix`` at which
    the branch loses its stability first (lowest B for the vertical and tilted branches)."""
    found = [p for p in points if p["kind"] == kind and p["branch"].startswith(branch_prefix)]
    return min(found, key=lambda p: float(p["B"])) if found else None


def describe(point: dict | None) -> str:
    if point is None:
        return "not found"
    text = f"{point['kind']} at {float(point['B']):.6g}"
    if point.get("frequency"):
        text += f" (Im lambda {float(point['frequency']):.5g})"
    if point.get("multiplier"):
        text += f" (|mu| {float(point['multiplier']):.6g})"
    return text


def mode_range(model: str, mode: str) -> str:
    bs = [b for b, m in runs(model) if m == mode]
    return f"{min(bs):g} .. {max(bs):g}" if bs else "none"


def orbit_family(rows: list[dict], points: list[dict], prefix: str, name: str) -> str:
    """The branches of orbits started from a run (``prefix`` ``o0``, ``o1``, ``o2``): the range of
    B computed, where their orbits are stable, their special points; or that none is yet."""
    mine = [r for r in rows if r["branch"].startswith(prefix)]
    if not mine:
        return f"{name} orbits: not computed yet (a resumed run continues them)"
    bs = [float(r["B"]) for r in mine]
    stable = [float(r["B"]) for r in mine if r["stable"] == "True"]
    text = f"{name} orbits computed {min(bs):.6g} .. {max(bs):.6g}"
    text += f", stable {min(stable):.6g} .. {max(stable):.6g}" if stable else ", all unstable"
    specials = [p for p in points if p["branch"].startswith(prefix)]
    if specials:
        text += "; " + ", ".join(describe(p) for p in sorted(specials, key=lambda p: p["B"]))
    return text


def rocking_end(torus: dict | None, points: list[dict], rocking: list[dict]) -> str:
    """Where the rocking orbits lose their stability: a torus point, or a multiplier leaving
    the unit circle near +1 (``fold_of_cycles`` on the pooled block), which is no fold where
    the branch goes on increasing in B through it, or nothing yet."""
    if torus:
        return describe(torus)
    crossing = first(points, "fold_of_cycles", "s1")
    if crossing is None:
        return "no torus point or multiplier through +1 on the rocking orbits computed"
    b = float(crossing["B"])
    below = [float(r["B"]) for r in rocking if float(r["B"]) < b]
    above = [float(r["B"]) for r in rocking if float(r["B"]) > b]
    if below and above:
        mu = float(crossing["multiplier"]) if crossing.get("multiplier") else math.nan
        return (
            f"the rocking orbits lose their stability at {b:.6g}: a real multiplier passes +1 "
            f"({mu:.6g} at the located point: it meets the multipliers 1 of the drift and "
            "turn there), no complex pair left the circle before it (no torus), and the branch "
            f"goes on in B through it ({max(below):.6g} to {min(above):.6g}): not a fold; the "
            "orbits beyond are unstable"
        )
    return describe(crossing)


def grtt(model: str) -> str:
    """What the unstable rocking orbit past the crossing turns into (``grtt_onset.csv``, by
    ``grtt_onset.py``), beside the runs' GRTT rows; empty where not computed."""
    path = HERE / "grtt_onset.csv"
    row = next((r for r in read(path) if r["model"] == model), None) if path.exists() else None
    if row is None:
        return ""
    return (
        f"; pushed off its unstable orbit at {float(row['B']):.6g} along the unstable vector "
        f"(multiplier {float(row['unstable_multiplier']):.6g}), the loop's horizontal drift "
        f"turns at a steady {float(row['turn_per_period_run']):.4g} rad a period after "
        f"{row['periods_run']} periods (gyration period {float(row['gyration_period_run']):.6g}"
        f"; runs: GRTT {mode_range(model, 'grtt')}); Newton's method on the orbit equations "
        f"from there: {row['closure_from_the_run']} (grtt_onset.md)"
    )


def model_cells(model: str, folder: Path) -> dict[str, str]:
    """The computed answer for every boundary of :data:`PAPER`, for one model."""
    rows, points = read(folder / "branches.csv"), read(folder / "points.csv")
    pitchfork = first(points, "pitchfork", "s0")
    tilted_hopf = first([p for p in points if "antisym" in p["block"]], "hopf", "s1")
    fr_hopfs = [p for p in points if p["kind"] == "hopf" and p["branch"].startswith("s2")]
    fr_lower = max(fr_hopfs, key=lambda p: float(p["B"])) if fr_hopfs else None
    fr_lo, fr_hi = stable_stretch(rows, "s2", "rotating", 22497.0)
    torus = first(points, "torus", "s1")
    rocking = [r for r in rows if r["kind"] == "periodic" and r["branch"].startswith("s1")]
    lower = f"{float(fr_lower['B']):.6g}" if fr_lower else f"{fr_lo:.6g}"
    fr_text = f"stable from {lower} up to {fr_hi:.6g} (its last point below 40000)"
    rocking_text = ""
    if rocking:
        stable = [float(r["B"]) for r in rocking if r["stable"] == "True"]
        rocking_text = (
            f"; rocking orbits computed {min(float(r['B']) for r in rocking):.6g} .. "
            f"{max(float(r['B']) for r in rocking):.6g}"
            + (f", stable {min(stable):.6g} .. {max(stable):.6g}" if stable else ", unstable")
        )
    runs_fr = mode_range(model, "frozen_rotating")
    return {
        "vertical -> tilted": describe(pitchfork),
        "tilted -> rocking": describe(tilted_hopf) + rocking_text,
        "rocking -> GRTT": rocking_end(torus, points, rocking) + rocking_text + grtt(model),
        "GRTT -> frozen rotating": (
            f"frozen rotating {fr_text} (lower end: {describe(fr_lower)}); coexists with the "
            f"rocking/GRTT attractor there; runs: GRTT {mode_range(model, 'grtt')}, frozen "
            f"rotating {runs_fr}"
        ),
        "frozen rotating -> irregular (18622 .. 19634)": f"frozen rotating {fr_text}; runs: "
        f"frozen rotating {runs_fr}, irregular {mode_range(model, 'irregular')}, rocking "
        f"{mode_range(model, 'rocking')}",
        "frozen rotating -> irregular (33746)": f"frozen rotating {fr_text}; runs: "
        f"transient (folded into self-contact) {mode_range(model, 'transient')}",
        "irregular -> tank-treading": f"frozen rotating {fr_text}; the tank-treading is not "
        "a steady state or an orbit continued here",
        "tank-treading -> swinging": orbit_family(rows, points, "o0", "swinging")
        + (
            "; " + orbit_family(rows, points, "o2", "asymmetric swinging")
            if len(ORBIT_STARTS[model]) > 2
            else ""
        )
        + f"; frozen rotating {fr_text}; runs: swinging "
        f"{mode_range(model, 'swinging')} (symmetric swings unstable to mirror breaking, "
        "swinging.csv)",
        "swinging -> flapping": orbit_family(rows, points, "o1", "flapping")
        + f"; runs: flapping {mode_range(model, 'flapping')}",
        "non-planar start: tilted -> frozen rotating": f"frozen rotating's lower end: "
        f"{describe(fr_lower)}",
    }


def table(cells: dict[str, dict[str, str]]) -> list[dict]:
    out = []
    for name, b, where in PAPER:
        row = {"boundary": name, "paper_B": b, "where": where}
        for model in MODELS:
            row[model] = cells[model][name]
        out.append(row)
    return out


def markdown(rows: list[dict]) -> str:
    lines = [
        "| boundary (paper's B) | " + " | ".join(MODELS) + " |",
        "|---|" + "---|" * len(MODELS),
    ]
    for r in rows:
        lines.append(
            f"| {r['boundary']} ({r['paper_B']:g}) | " + " | ".join(r[m] for m in MODELS) + " |"
        )
    return "\n".join(lines) + "\n"


def figure(folders: dict[str, Path]) -> None:
    from tiloop.viz.bifurcation import figure as draw

    boundaries = {f"paper: {name} {b:g}": b for name, b, _ in PAPER[:4]}
    for model, folder in folders.items():
        rows = [
            {
                **r,
                "B": float(r["B"]),
                "stable": r["stable"] == "True",
                "theta": _float(r["theta"]),
                "v_z": _float(r["v_z"]),
            }
            for r in read(folder / "branches.csv")
        ]
        points = [{**p, "B": float(p["B"])} for p in read(folder / "points.csv")]
        draw(
            rows,
            points,
            HERE / f"bifurcation_{model}.png",
            title=f"{model}: branches in B (solid stable, dashed unstable), the paper's "
            "boundaries, the flat runs' modes",
            boundaries=boundaries,
            modes=runs(model),
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--render", action="store_true", help="only the tables and figures")
    parser.add_argument("--only", nargs="*", choices=list(MODELS), help="models to compute")
    args = parser.parse_args(argv)
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "TILOOP_THREADS"):
        os.environ.setdefault(name, "1")
    folders = {model: HERE / "bifurcation" / model for model in MODELS}
    if not args.render:
        for model in args.only or MODELS:
            compute(model)
    missing = [m for m, f in folders.items() if not (f / "diagram.json").exists()]
    if missing:
        print(f"not computed yet: {', '.join(missing)}", file=sys.stderr)
        return 1
    for model in MODELS:
        written(model)
    cells = {model: model_cells(model, folder) for model, folder in folders.items()}
    rows = table(cells)
    write_csv(HERE / "bifurcation.csv", rows)
    text = markdown(rows)
    (HERE / "bifurcation.md").write_text(
        "# The paper's boundaries in the computed bifurcation diagram\n\n"
        "Written by `python studies/paper/bifurcation.py` from `bifurcation/<model>/`.\n\n" + text
    )
    into_readme({"bifurcation.py": text})
    figure(folders)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
