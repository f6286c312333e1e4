"""Time ``tiloop render`` on a paper-length trajectory (88000 frames x 36 beads).

A synthetic loop (a tilted ring sinking, drifting and turning about the vertical with the
frozen-rotating period 205) is written with the trajectory writer, then rendered in each frame
mode; the table is printed and written to ``bench/results/render_long.md``.

    python bench/render_long.py [--frames 88000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from tiloop.io.trajectory import TrajectoryWriter, read
from tiloop.viz.render import render


def synthetic(path: Path, frames: int, n: int = 36) -> None:
    t = np.linspace(0.0, float(frames), frames)
    a = 2 * np.pi * np.arange(n) / n
    radius = 1.01 / (2 * np.sin(np.pi / n))
    ring = np.stack(
        [radius * np.cos(a), radius * np.sin(a) * np.cos(0.87), radius * np.sin(a) * np.sin(0.87)],
        axis=1,
    )
    w = 2 * np.pi / 205 * t
    c, s = np.cos(w)[:, None], np.sin(w)[:, None]
    pos = np.stack(
        [
            c * ring[:, 0] - s * ring[:, 1] + 0.15 * t[:, None],
            s * ring[:, 0] + c * ring[:, 1],
            ring[:, 2] - 1.5 * t[:, None],
        ],
        axis=-1,
    )
    writer = TrajectoryWriter(path, n, True, {"scene": 'title = "synthetic ring"'})
    writer.append(np.arange(frames), t, pos)
    writer.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=88000)
    parser.add_argument("--out", default="bench/results")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        h5 = Path(tmp) / "long.h5"
        synthetic(h5, args.frames)
        for frame in ("lab", "com", "corotating"):
            t0 = time.perf_counter()
            render(read(h5), Path(tmp) / f"{frame}.rrd", frame=frame, show_progress=False)
            rows.append((frame, time.perf_counter() - t0))
    lines = [
        f"## tiloop render, {args.frames} frames x 36 beads",
        "",
        "| frame | seconds (read + observables + rerun columns) |",
        "|---|---|",
    ] + [f"| {frame} | {seconds:.2f} |" for frame, seconds in rows]
    text = "\n".join(lines) + "\n"
    print(text)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "render_long.md").write_text(text)


if __name__ == "__main__":
    main()
