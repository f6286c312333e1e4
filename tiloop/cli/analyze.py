"""``tiloop analyze``: observables and dynamical mode of a trajectory (:mod:`tiloop.analysis`)."""

from __future__ import annotations

import argparse
import json

from tiloop import analysis, modes


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("trajectory", help="trajectory HDF5 file written by tiloop run")
    parser.add_argument(
        "--after",
        type=float,
        default=None,
        help="analyse t >= AFTER, summary and mode alike (default: the second half of the run)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print summary, mode and parameters as JSON"
    )
    parser.add_argument(
        "--series", action="store_true", help="with --json: include the per-frame series"
    )


def execute(args: argparse.Namespace) -> int:
    report = analysis.analyze(args.trajectory, after=args.after, series=args.series)
    if args.json:
        print(json.dumps(modes.jsonable(report), allow_nan=False))
    else:
        print(analysis.text(report, default_window=args.after is None))
    return 0
