"""``tiloop bench``: measure what accuracy costs in time on this machine
(:mod:`tiloop.bench.ladder`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from tiloop.bench import ladder


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="a subset that takes under 3 minutes")
    parser.add_argument("--out", default="bench/results", help="folder for the tables")
    parser.add_argument(
        "--only",
        choices=ladder.TABLES,
        action="append",
        help="run only these tables (repeatable)",
    )


def execute(args: argparse.Namespace) -> int:
    out = Path(args.out)
    print(ladder.report(out, tuple(args.only or ladder.TABLES), quick=args.quick))
    print(f"wrote {out}")
    return 0
