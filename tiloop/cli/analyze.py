"""``tiloop analyze``: observables and dynamical mode of a trajectory
(:mod:`tiloop.analysis.report`)."""

from __future__ import annotations

import argparse
import json
import sys

from tiloop.analysis import modes, report


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("trajectory", help="trajectory HDF5 file written by tiloop run")
    parser.add_argument(
        "--after",
        type=float,
        default=None,
        help="analyse t >= AFTER, summary and mode alike (default: the second half of the run, "
        "or from where the run settled after its last change if later; the report says which)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print summary, mode and parameters as JSON"
    )
    parser.add_argument(
        "--series", action="store_true", help="with --json: include the per-frame series"
    )
    parser.add_argument(
        "--save",
        nargs="?",
        const=True,
        default=None,
        metavar="FILE",
        help="also write the observables to a side file (default FILE: <trajectory "
        "name>.observables.h5); the trajectory itself is never modified",
    )


def execute(args: argparse.Namespace) -> int:
    if args.series and not args.json:
        print(
            "tiloop analyze: warning: --series has no effect without --json (the text report "
            "has no per-frame series)",
            file=sys.stderr,
        )
    result = report.analyze(args.trajectory, after=args.after, series=args.series, save=args.save)
    if args.json:
        print(json.dumps(modes.jsonable(result), allow_nan=False))
    else:
        print(report.text(result, default_window=args.after is None))
    return 0
