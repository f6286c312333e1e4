"""Arguments several commands share, declared once."""

from __future__ import annotations

import argparse
from pathlib import Path


def trajectory_and_output(parser: argparse.ArgumentParser, output: str) -> None:
    """The positional ``trajectory`` (an H5MD file) and ``-o/--output``, described by
    ``output``; both parsed as paths, the output None when not given."""
    parser.add_argument("trajectory", type=Path, help="trajectory file (HDF5, H5MD layout)")
    parser.add_argument("-o", "--output", type=Path, default=None, help=output)
