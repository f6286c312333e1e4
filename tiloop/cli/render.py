"""``tiloop render``: record a trajectory's 3D shapes as a rerun ``.rrd`` file."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from tiloop.cli import arguments
from tiloop.viz.frames import FRAMES
from tiloop.viz.render import render


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``tiloop render``."""
    arguments.trajectory_and_output(
        parser, "recording to write (default: the trajectory's name with suffix .rrd)"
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
    from tiloop.io.trajectory import (  # loaded when the command runs, not to build the parser
        TrajectoryError,
        read,
    )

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
