"""``tiloop --version``: what a bug report needs, found without starting Taichi.

The versions of tiloop, Python and the libraries it runs on (read from the installed packages'
metadata, nothing imported), the backend a run would start on
(:func:`tiloop.kernels.backend.choice`) and, when tiloop runs from a git checkout, its commit.
"""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path

DEPENDENCIES = ("numpy", "scipy", "taichi", "h5py", "rerun-sdk")
"""Distributions whose versions ``--version`` lists, after tiloop and Python."""


def _version(distribution: str) -> str:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return "not installed"


def _backend(arch: str | None) -> str:
    from tiloop.kernels import backend  # loaded when the command runs, not to build the parser

    try:
        chosen = backend.choice(arch)
    except backend.BackendError as exc:
        return f"unknown ({exc})"
    if arch or backend._env_arch():
        how = "--arch" if arch else "TILOOP_ARCH"
        return f"{chosen} (from {how})"
    return f"{chosen} (auto: CUDA if a device is found, else CPU)"


def commit(root: Path | None = None) -> str | None:
    """The checkout's commit (``abcdef123456``, ``+dirty`` with uncommitted changes to tracked
    files) when tiloop runs from a git checkout, else None."""
    root = root or Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        if head.returncode != 0:
            return None
        changed = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    dirty = "+dirty" if changed.returncode == 0 and changed.stdout.strip() else ""
    return head.stdout.strip() + dirty


def text(arch: str | None = None) -> str:
    """The lines ``tiloop --version`` prints; ``arch`` is a ``--arch`` given before it."""
    from tiloop import __version__  # loaded when the command runs, not to build the parser

    first = f"tiloop {__version__}"
    where = commit()
    if where is not None:
        first += f" (git {where}, {Path(__file__).resolve().parents[2]})"
    lines = [first, f"python {platform.python_version()}"]
    lines += [f"{name} {_version(name)}" for name in DEPENDENCIES]
    lines.append(f"backend {_backend(arch)}")
    return "\n".join(lines)
