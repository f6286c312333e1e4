"""When and how fast the flat start leaves its mirror plane: the growth of the symmetry-breaking
part of each flat-start run of the study.

The circle tilted about the x axis is symmetric under the mirror y -> -y, and so is every state
the equations reach from it; the seeded perturbation (1e-6 d) is the only asymmetry. Its part
that breaks the mirror shows in the centre of mass leaving the plane y = 0. For each run this
script reads ``y_CM(t)`` from the trajectory and reports:

- ``growth_rate``: the slope of ``ln |y_CM|`` against t while ``1e-4 < |y_CM| < 0.3`` d, the
  exponential growth of the asymmetric perturbation on the symmetric state [1 / tau_b];
- ``t_break``: the first time ``|y_CM| > 0.3`` d (none: the run kept its mirror plane);
- ``y_start``, ``y_end``: ``|y_CM|`` at t = 10 and at the end [d].

With the rate, the time a smaller seed needs is ``t_break + ln(seed ratio) / growth_rate``: the
seed's size decides *when* the symmetric state is left, and so which mode a run of fixed length
ends in wherever that time approaches t_end.

Run from the repository root once the flat sweep's trajectories are in ``runs/flat``::

    python studies/paper/symmetry.py

It writes ``symmetry.csv`` beside this file and the same table into ``README.md`` between its
``symmetry.py`` markers.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from tiloop.trajectory import read

HERE = Path(__file__).resolve().parent
LOW, HIGH = 1e-4, 0.3
"""The window of ``|y_CM|`` [d] in which the growth is exponential: above the seed's own
displacement of the centre of mass, below the nonlinear saturation."""
EVERY = 10
"""Frame stride of the read [frames]."""


def breaking(path: Path) -> dict[str, float | None]:
    """Growth rate [1 / tau_b], time of breaking [tau_b] and |y_CM| [d] of one run."""
    traj = read(path)
    times = traj.times[::EVERY]
    offset = np.abs(traj.positions[::EVERY, :, 1].mean(axis=1))
    grow = (offset > LOW) & (offset < HIGH)
    broken = np.flatnonzero(offset > HIGH)
    end = int(broken[0]) if len(broken) else len(times)
    window = np.flatnonzero(grow[:end])
    rate = None
    if len(window) >= 5:
        rate = float(np.polyfit(times[window], np.log(offset[window]), 1)[0])
    return {
        "growth_rate": rate,
        "t_break": float(times[broken[0]]) if len(broken) else None,
        "y_start": float(offset[1]),
        "y_end": float(offset[-1]),
        "t_end": float(times[-1]),
    }


def table(rows: list[dict[str, float | None]]) -> str:
    """Markdown table of the rows."""
    header = (
        "B",
        "growth rate [1/tau_b]",
        "t_break",
        "delay of a 1e6 times smaller seed, ln(1e6) / rate",
        "abs(y_CM) at t = 10 [d]",
        "at the end [d]",
        "run to",
    )
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        rate = r["growth_rate"]
        cells = [
            f"{r['B']:g}",
            "-" if rate is None else f"{rate:.3g}",
            "kept the mirror" if r["t_break"] is None else f"{r['t_break']:g}",
            "-" if rate is None or rate <= 0 else f"{math.log(1e6) / rate:.0f}",
            f"{r['y_start']:.2g}",
            f"{r['y_end']:.2g}",
            f"{r['t_end']:g}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    rows = []
    for path in sorted((HERE / "runs" / "flat").glob("flat_B??????.h5")):
        rows.append({"B": float(path.stem.split("_B")[1]), **breaking(path)})
    with open(HERE / "symmetry.csv", "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    text = table(rows)
    readme = HERE / "README.md"
    begin, end = "<!-- begin: written by symmetry.py -->", "<!-- end: written by symmetry.py -->"
    old = readme.read_text()
    if begin in old and end in old:
        head, rest = old.split(begin, 1)
        readme.write_text(head + begin + "\n" + text + end + rest.split(end, 1)[1])
    print(text)


if __name__ == "__main__":
    main()
