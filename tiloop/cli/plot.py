"""``tiloop plot``: matplotlib PNG figures of a trajectory's observables."""

from __future__ import annotations

import argparse
import sys

from tiloop.cli import arguments
from tiloop.viz.plot import plot


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``tiloop plot``."""
    arguments.trajectory_and_output(
        parser, "folder for the figures (default: <trajectory name>_figures next to it)"
    )
    parser.add_argument(
        "--beads",
        type=int,
        nargs=2,
        metavar=("I", "J"),
        default=None,
        help="beads whose local curvature is plotted (default 0 and N/2)",
    )
    parser.add_argument(
        "--times",
        type=float,
        nargs="+",
        metavar="T",
        default=None,
        help="times of the 3D snapshots [tau_b] (default: first, middle and last frame)",
    )
    parser.add_argument("--dpi", type=int, default=120, help="resolution of the PNGs (default 120)")
    parser.add_argument(
        "--format",
        choices=("png", "pdf", "svg"),
        default="png",
        help="file format of the figures (default png)",
    )


def execute(args: argparse.Namespace) -> int:
    """Run ``tiloop plot``; prints the files written and returns the exit status."""
    from tiloop.io.trajectory import read  # loaded when the command runs, not to build the parser

    output = args.output or args.trajectory.with_name(args.trajectory.stem + "_figures")
    if output.exists() and not output.is_dir():
        print(f"tiloop plot: -o {output}: is a file; name a folder for the PNGs", file=sys.stderr)
        return 2
    trajectory = read(args.trajectory)
    _warn_outside(args.times, trajectory.times)
    try:
        paths = plot(
            trajectory, output, beads=args.beads, times=args.times, dpi=args.dpi, fmt=args.format
        )
    except ValueError as exc:
        print(f"tiloop plot: {args.trajectory}: {exc}", file=sys.stderr)
        return 2
    for path in paths:
        print(path)
    return 0


def _warn_outside(wanted: list[float] | None, times) -> None:
    """A warning on stderr for each ``--times`` value outside the run (its nearest frame, the
    first or the last, is drawn instead)."""
    if not wanted or len(times) == 0:
        return
    first, last = float(times[0]), float(times[-1])
    for t in wanted:
        if t > last or t < first:
            side, shown = ("after the end", last) if t > last else ("before the start", first)
            print(
                f"tiloop plot: warning: --times {t:g} is {side} of the run (t = {first:g} .. "
                f"{last:g}); its frame at t = {shown:g} is drawn",
                file=sys.stderr,
            )
