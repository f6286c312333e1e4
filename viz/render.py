"""``tiloop render``: a trajectory's shapes and observables as a rerun recording (``.rrd``).

The file opens in the rerun viewer (``rerun RUN.rrd``) with a default layout: the 3D loop (one
colour per bead, bead 0 black, radius 0.35 d, closed backbone) next to time series of theta, phi,
v_CM,z and v_CM,h over the whole run, on the timeline ``t [τ_b]`` (see :mod:`tiloop.viz.recorder`).
Nothing is spawned and nothing goes over the network.

The default frame is ``com``, as in the paper's movies: in the ``lab`` frame a loop sinks by about
1.6 d per tau_b, so over a long run the viewer's automatic camera shows it as a dot.

Examples
--------
Shell::

    tiloop render RUN.h5 -o RUN.rrd --frame corotating --every 10
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

BLOCK = 8192
"""Frames logged per ``send_columns`` call when rendering a file."""


def render(
    trajectory: Any,
    path: str | os.PathLike,
    frame: str = "com",
    every: int = 1,
    show_progress: bool = True,
) -> int:
    """Write a trajectory to a rerun recording through :class:`RerunRecorder`.

    Parameters
    ----------
    trajectory : tiloop.trajectory.Trajectory
    path : path-like
        Output ``.rrd`` file (overwritten).
    frame : {"lab", "com", "corotating"}
        Reference frame of the shapes (:mod:`tiloop.viz.frames`).
    every : int
        Keep one frame in ``every`` (velocities are then differences over the kept frames).
    show_progress : bool
        Draw a progress bar on stderr when it is a terminal.

    Returns
    -------
    int
        Number of frames written.
    """
    from tiloop.progress import Progress

    from .recorder import RerunRecorder

    if every < 1:
        raise ValueError(f"every must be a positive integer, got {every}")
    times = trajectory.times[::every]
    positions = trajectory.positions[::every]
    bar = Progress(len(times), "render", enabled=None if show_progress else False)
    with RerunRecorder(
        path,
        trajectory.n_beads,
        trajectory.closed,
        frame=frame,
        title=trajectory.title,
    ) as recorder:
        for start in range(0, len(times), BLOCK):
            stop = min(start + BLOCK, len(times))
            recorder.append(times[start:stop], positions[start:stop])
            bar.update(stop, extra=f"t = {times[stop - 1]:.1f}")
    bar.close()
    return recorder.frames_logged


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``tiloop render``."""
    from .frames import FRAMES

    parser.add_argument("trajectory", type=Path, help="trajectory file (HDF5, H5MD layout)")
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="recording to write (default: the trajectory's name with suffix .rrd)",
    )
    parser.add_argument(
        "--frame",
        choices=FRAMES,
        default="com",
        help="reference frame of the shapes: lab, com (centre of mass subtracted, default) or "
        "corotating (also rotated about z by -phi(t) of the loop normal)",
    )
    parser.add_argument(
        "--every", type=int, default=1, metavar="K", help="keep one frame in K (default 1)"
    )


def execute(args: argparse.Namespace) -> int:
    """Run ``tiloop render``; returns the exit status."""
    from tiloop.trajectory import TrajectoryError, read

    output = args.output or args.trajectory.with_suffix(".rrd")
    if args.every < 1:
        print(
            f"tiloop render: --every must be a positive integer, got {args.every}", file=sys.stderr
        )
        return 2
    if not output.parent.is_dir():
        print(f"tiloop render: {output.parent}: no such directory", file=sys.stderr)
        return 2
    if output.is_dir():
        print(f"tiloop render: -o {output}: is a directory; name a .rrd file", file=sys.stderr)
        return 2
    start = time.perf_counter()
    trajectory = read(args.trajectory)
    if len(trajectory.times) == 0:
        raise TrajectoryError(f"{args.trajectory}: has no frames")
    if not np.all(np.isfinite(trajectory.positions)):
        raise TrajectoryError(f"{args.trajectory}: positions contain NaN or infinity")
    count = render(trajectory, output, frame=args.frame, every=args.every)
    elapsed = time.perf_counter() - start
    print(f"{output} ({count} frames, {args.frame} frame, {elapsed:.1f} s)")
    return 0
