"""When and how fast the flat start leaves its mirror symmetry: the growth of the symmetry-breaking
part of each flat-start run of the study.

The circle tilted about the x axis is symmetric under the mirror y -> -y, which maps bead i to a
bead sigma(i); every state the equations reach from it keeps a vertical mirror plane through the
centre of mass (turned about the vertical, the equations being invariant under such turns), and
the seeded perturbation (1e-6 d) is the only asymmetry. Its mirror-breaking part is measured by

    A(t)^2 = min over vertical planes P of (1/N) sum_i |M_P r'_i - r'_sigma(i)|^2     [d^2]

(r' relative to the centre of mass, M_P the mirror in P; the minimum over the plane's azimuth
has a closed form). For each run this script reports:

- ``growth_rate``: the slope of ``ln A`` against t while ``1e-5 < A < 1e-2`` d, just before
  the symmetry breaks: the growth of the asymmetric perturbation on the symmetric state
  [1 / tau_b];
- ``t_break``: the first time ``A > 0.1`` d (none: the run kept its mirror plane);
- ``A_start``, ``A_max``: ``A`` at t = 0 and its largest value over the run [d].

With the rate, the time a smaller seed needs is ``t_break + ln(seed ratio) / growth_rate``: the
seed's size decides *when* the symmetric state is left, and so which mode a run of fixed length
ends in wherever that time approaches t_end.

Run from the repository root once the trajectories are in ``runs/`` (flat, boundary,
perturbation and symmetric sweeps)::

    python studies/paper/symmetry.py

It writes ``symmetry.csv`` beside this file and the same table into ``README.md`` between its
``symmetry.py`` markers.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from readme_table import into_readme, write_csv

from tiloop.io.trajectory import read

HERE = Path(__file__).resolve().parent
FOLDERS = ("flat", "boundary", "perturbation", "symmetric")
LOW, HIGH, BROKEN = 1e-5, 1e-2, 0.1
"""``A`` [d]: the window of exponential growth (above the seed's own level, ~1e-6, below the
nonlinear saturation) and the level that counts as broken."""
EVERY = 10
"""Frame stride of the read [frames]."""


def mirror_pairs(relative: np.ndarray) -> np.ndarray:
    """``sigma``: the bead each bead of a frame symmetric under y -> -y is mirrored onto.

    Parameters
    ----------
    relative : ndarray, shape (N, 3), float64 [d], positions relative to the centre of mass

    Returns
    -------
    ndarray, shape (N,), int
    """
    mirrored = relative * np.array([1.0, -1.0, 1.0])
    return np.linalg.norm(mirrored[:, None] - relative[None], axis=2).argmin(axis=1)


def asymmetry(positions: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``A`` of every frame (see the module docstring).

    Parameters
    ----------
    positions : ndarray, shape (F, N, 3), float64 [d]
    sigma : ndarray, shape (N,), int, from :func:`mirror_pairs`

    Returns
    -------
    ndarray, shape (F,), float64 [d]
    """
    rel = positions - positions.mean(axis=1, keepdims=True)
    p, q = rel[..., :2], rel[:, sigma, :2]
    # sum_i q_i . R p_i for the reflection R across a vertical plane, maximised over its azimuth
    c = (q[..., 0] * p[..., 0] - q[..., 1] * p[..., 1]).sum(axis=1)
    s = (q[..., 0] * p[..., 1] + q[..., 1] * p[..., 0]).sum(axis=1)
    horizontal = (p**2).sum(axis=(1, 2)) + (q**2).sum(axis=(1, 2)) - 2.0 * np.hypot(c, s)
    vertical = ((rel[..., 2] - rel[:, sigma, 2]) ** 2).sum(axis=1)
    return np.sqrt(np.maximum(horizontal + vertical, 0.0) / positions.shape[1])


def breaking(path: Path) -> dict[str, Any]:
    """Growth rate [1 / tau_b], time of breaking [tau_b] and ``A`` [d] of one run."""
    traj = read(path)
    times = traj.times[::EVERY]
    positions = traj.positions[::EVERY]
    sigma = mirror_pairs(positions[0] - positions[0].mean(axis=0))
    a = asymmetry(positions, sigma)
    broken = np.flatnonzero(a > BROKEN)
    rate = None
    if len(broken):
        before = np.flatnonzero(a[: broken[0]] <= LOW)
        first = int(before[-1]) + 1 if len(before) else 0
        window = first + np.flatnonzero(a[first : broken[0]] < HIGH)
        if len(window) >= 5:
            rate = float(np.polyfit(times[window], np.log(a[window]), 1)[0])
    return {
        "growth_rate": rate,
        "t_break": float(times[broken[0]]) if len(broken) else None,
        "A_start": float(a[0]),
        "A_max": float(a.max()),
        "t_end": float(times[-1]),
    }


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown table of the rows."""
    header = (
        "run",
        "B",
        "growth rate [1/tau_b]",
        "t_break",
        "delay of a 1e6 times smaller seed, ln(1e6) / rate",
        "A at t = 0 [d]",
        "largest A [d]",
        "run to",
    )
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    rows = sorted(rows, key=lambda r: (r["B"], str(r["run"])))
    for r in rows:
        rate = r["growth_rate"]
        cells = [
            str(r["run"]),
            f"{r['B']:g}",
            "-" if rate is None else f"{rate:.3g}",
            "kept the mirror" if r["t_break"] is None else f"{r['t_break']:g}",
            "-" if rate is None or rate <= 0 else f"{math.log(1e6) / rate:.0f}",
            f"{r['A_start']:.2g}",
            f"{r['A_max']:.2g}",
            f"{r['t_end']:g}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    rows = []
    for folder in FOLDERS:
        for path in sorted((HERE / "runs" / folder).glob("*_B??????.h5")):
            b = float(path.stem.split("_B")[1])
            rows.append({"run": f"{folder}/{path.stem}", "B": b, **breaking(path)})
    write_csv(HERE / "symmetry.csv", rows)
    text = table(rows)
    into_readme({"symmetry.py": text})
    print(text)


if __name__ == "__main__":
    main()
