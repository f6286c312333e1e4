"""The mirror-symmetric swinging orbits of the study's model (L = 2 + lubrication) and of its
closest variant (L = 2 without lubrication) and their Floquet multipliers, split by parity
about the mirror plane.

    python studies/paper/swinging.py            # every row (about 2 CPU-minutes each)
    python studies/paper/swinging.py 37244      # the rows at one B
    python studies/paper/swinging.py 35993 L2   # the rows at one B of one model

The paper's swinging at 35993 has no net drift per cycle and the one at 37244 about 2 d per
cycle; the study model's swinging runs keep their mirror plane (to 4e-4 d), so their
half-cycles are mirror images and they drift 0.001 d per cycle. Whether the symmetric orbit
is an attractor at all decides which of the two is the model's answer. For each row the last
frame of its state file is made exactly mirror symmetric (the half sum of the frame and its
reflection in the plane the run kept), the orbit through it is shot with the period of its
run's analysis, and its multipliers are taken in the symmetric and the antisymmetric block,
both as the certified stop takes them (:func:`tiloop.dynamics.shooting.linearized_orbit`: flow
maps at rtol 1e-9, the period corrected along the flow, the multipliers from the monodromy
matrix of the variational equations with the exact Jacobian). A
multiplier ``mu`` stands for the growth rate ``ln|mu| / T``.

It writes ``swinging.csv`` beside this file and the table into ``README.md`` between its
``swinging.py`` markers.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from readme_table import into_readme, write_csv

from tiloop.dynamics import symmetry
from tiloop.dynamics.flow import FlowMap
from tiloop.dynamics.shooting import linearized_orbit
from tiloop.model import scene as scenes
from tiloop.model.scene import SCHEMA
from tiloop.model.system import build

HERE = Path(__file__).resolve().parent
ROWS = {
    (35993, "L2+lub"): ("state/symmetric/flat-p0_B035993.json", "flat-p0", "unseeded flat start"),
    (37244, "L2+lub"): ("state/flat_certified/flat_B037244.json", "flat", "seeded flat start"),
    (35993, "L2"): ("state/nolub/flat_B035993.json", "flat", "seeded flat start"),
    (37244, "L2"): ("state/nolub/flat_B037244.json", "flat", "seeded flat start"),
}
"""(B, model as results.csv names it): the state file, the results.csv start whose T_swing
is the period guess, and the run the state comes from."""

ASYMMETRIC = {(37244, "L2")}
"""Rows whose run swings asymmetrically, drifting about 2 d a cycle as the paper's loop does
at 37244: the orbit is shot from the frame as it is, not made symmetric first (its multipliers
are still split about the mirror plane its point has, the loop's own plane)."""


def symmetrized(positions: np.ndarray) -> tuple[np.ndarray, float]:
    """The shape made exactly symmetric about its best vertical mirror plane, and the largest
    bead distance [d] from its mirror image before (shape (N, 3) [d], centred)."""
    r = positions - positions.mean(axis=0)
    planes = symmetry.mirror_planes(r, tol=0.1)
    if not planes:
        raise ValueError("the frame has no mirror plane within 0.1 d")
    reflect = planes[0].matrix()
    return 0.5 * (r.ravel() + reflect @ r.ravel()).reshape(-1, 3), planes[0].error


def period_guess(b: int, model: str, start: str) -> float:
    with open(HERE / "results.csv") as f:
        for row in csv.DictReader(f):
            if row["start"] == start and row["model"] == model and float(row["B"]) == b:
                return float(row["T_swing"])
    raise KeyError(f"no {start} row of {model} at B = {b} in results.csv")


def row(b: int, model: str) -> dict:
    """The orbit and its leading multipliers of one row (one flow map about 25 CPU s)."""
    path, start, origin = ROWS[b, model]
    state = json.loads((HERE / path).read_text())
    system = build(scenes.loads(state["scene"]))
    if (b, model) in ASYMMETRIC:
        shape = np.array(state["positions"]) - np.mean(state["positions"], axis=0)
        asymmetry = float("nan")
    else:
        shape, asymmetry = symmetrized(np.array(state["positions"]))
    cpu = time.process_time()
    flow = FlowMap(system)
    accept = 10 * SCHEMA["run"]["certify_tolerance"].default  # as tiloop stability starts Newton
    shot = linearized_orbit(
        system, shape, period_guess(b, model, start), accept, flow=flow, count=6
    )
    found, multipliers = shot.orbit, shot.multipliers
    rows = multipliers.rows(6)
    leading = {
        parity: next((r for r in rows if r["parity"] == parity and not r["slide"]), None)
        for parity in ("symmetric", "antisymmetric", None)
    }
    if leading["antisymmetric"] is None:  # no mirror plane: the leading multiplier, unsplit
        leading["antisymmetric"] = leading["symmetric"] = leading[None]
    anti = leading["antisymmetric"]["abs"]
    return {
        "B": b,
        "model": model,
        "frame": f"{origin}, t = {state['t']:g}",
        "asymmetry": asymmetry,
        "period": found.period,
        "closure": found.residual,
        "drift_per_period": float(math.hypot(*found.drift[:2])),
        "mu_symmetric": leading["symmetric"]["abs"],
        "mu_antisymmetric": anti,
        "arg_antisymmetric": leading["antisymmetric"]["arg"],
        "growth_antisymmetric": math.log(anti) / found.period,
        "error_max": max(r["error"] for r in rows),
        "flow_maps": flow.maps,
        "cpu_seconds": time.process_time() - cpu,
    }


def table(rows: list[dict]) -> str:
    lines = [
        "| B | model | frame | mirror asymmetry before [d] | period | closure [d] "
        "| drift per period [d] | leading mu, symmetric | leading mu, antisymmetric (arg) "
        "| its growth [1/tau_b] "
        "| flow maps | CPU s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['B']} | {r['model']} | {r['frame']} | "
            f"{'-' if math.isnan(r['asymmetry']) else format(r['asymmetry'], '.1e')} | "
            f"{r['period']:.6g} | "
            f"{r['closure']:.1e} | {r['drift_per_period']:.2g} | {r['mu_symmetric']:.5f} | "
            f"{r['mu_antisymmetric']:.5f} ({r['arg_antisymmetric']:+.3g}) | "
            f"{r['growth_antisymmetric']:+.2e} | {r['flow_maps']} | {r['cpu_seconds']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def write(kept: dict[tuple[int, str], dict]) -> str:
    """``swinging.csv`` and the README table from the rows computed so far; the table."""
    rows = [dict(r) for _, r in sorted(kept.items())]
    for r in rows:
        for k, v in r.items():
            r[k] = int(v) if k in ("B", "flow_maps") else v if k in ("model", "frame") else float(v)
    write_csv(HERE / "swinging.csv", rows)
    text = table(rows)
    into_readme({"swinging.py": text})
    return text


def main(argv: list[str]) -> None:
    kept = {}
    if (HERE / "swinging.csv").exists():
        with open(HERE / "swinging.csv") as f:
            kept = {(int(r["B"]), r["model"]): r for r in csv.DictReader(f)}
    chosen_b = {int(a) for a in argv if a.isdigit()}
    chosen_model = {a for a in argv if not a.isdigit()}
    unknown = sorted(chosen_model - {model for _, model in ROWS})
    unknown += sorted(str(b) for b in chosen_b - {b for b, _ in ROWS})
    if unknown:
        known = ", ".join(f"{b} {model}" for b, model in sorted(ROWS))
        sys.exit(f"swinging.py: no row for {', '.join(unknown)}; the rows: {known}")
    for b, model in sorted(ROWS):
        if (not chosen_b or b in chosen_b) and (not chosen_model or model in chosen_model):
            kept[b, model] = row(b, model)
            print(write(kept))  # after each row: a killed run keeps the rows before


if __name__ == "__main__":
    main(sys.argv[1:])
