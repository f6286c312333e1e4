"""``tiloop phase-diagram``: table and figure of B -> mode from sweep folders
(tiloop.campaign.phase)."""

from __future__ import annotations

import argparse
from pathlib import Path

from tiloop.campaign import phase


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "folders",
        type=Path,
        nargs="+",
        metavar="SWEEP_DIR",
        help="sweep output folder(s) from tiloop sweep (e.g. a flat and a non-planar start), "
        "or one study folder (with results.csv) to render again",
    )
    parser.add_argument(
        "--study",
        type=Path,
        default=None,
        metavar="DIR",
        help="merge the sweeps' runs into DIR/results.csv and render the study there",
    )
    parser.add_argument(
        "-o",
        "--out",
        type=Path,
        default=None,
        help="output stem for .md, .csv, .json, .png (default: first SWEEP_DIR/phase)",
    )
    parser.add_argument(
        "--after", type=float, default=None, help="start of the analysed window [tau_b]"
    )


def execute(args: argparse.Namespace) -> int:
    if args.study is not None:
        phase.collect(args.folders, args.study, args.after)
        print(f"updated {args.study / phase.RESULTS}")
        return _render(args.study)
    if len(args.folders) == 1 and phase.is_study(args.folders[0]):
        return _render(args.folders[0])
    text, stem = phase.write_diagram(args.folders, args.out, args.after)
    print(text, end="")
    print(f"wrote {stem}.md, {stem}.csv, {stem}.json, {stem}.png")
    return 0


def _render(study: Path) -> int:
    out = phase.render(study)
    for line in out["agreement"]:
        print(line)
    names = ", ".join(p.name for p in out["figures"])
    print(f"wrote {study}: README.md (tables), fits.json, {names}")
    return 0
