"""Run a script with the tiloop of another tree (an older commit's worktree or archive), for
the baseline rows that benches measure beside this checkout and the bitwise fingerprints of
the suite, and name a tree's commit."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

IMPORT_FROM = """
import importlib.abc, importlib.machinery, importlib.util, runpy, sys
roots = {"tiloop": "tiloop", "tiloop.kernels": "kernels", "tiloop.viz": "viz"}
base, sys.argv = sys.argv[1], sys.argv[2:]
class FromBase(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name in roots:
            folder = f"{base}/{roots[name]}"
            return importlib.util.spec_from_file_location(
                name, f"{folder}/__init__.py", submodule_search_locations=[folder])
        if name.startswith("tiloop."):
            return importlib.machinery.PathFinder.find_spec(name, path)
        return None
sys.meta_path.insert(0, FromBase())
sys.path.insert(0, str(__import__("pathlib").Path(sys.argv[0]).parent))
runpy.run_path(sys.argv[0], run_name="__main__")
import tiloop.kernels, tiloop.viz
for module in (tiloop, tiloop.kernels, tiloop.viz):
    assert module.__file__.startswith(base), f"{module.__name__} from {module.__file__}"
"""
"""For ``python -c``: runs a script (argv[2], its further arguments after it, its folder on the
path) with every ``tiloop`` module taken from the tree argv[1], and fails where one came from
elsewhere."""


def run_in(tree: Path, script: str | Path, *args: str) -> str:
    """The standard output of ``script args`` in a fresh process with tiloop imported from
    ``tree``, on the CPU unless ``TILOOP_ARCH`` says otherwise.

    Raises
    ------
    subprocess.CalledProcessError
        Where the script fails (its standard error in the exception's ``stderr``).
    """
    out = subprocess.run(
        [sys.executable, "-c", IMPORT_FROM, str(tree), str(script), *args],
        capture_output=True,
        text=True,
        check=True,
        cwd=REPO,
        env={**os.environ, "TILOOP_ARCH": os.environ.get("TILOOP_ARCH", "cpu")},
    )
    return out.stdout


def commit(tree: Path) -> str:
    """``tree``'s short commit, with ``+`` where tiloop/ or kernels/ have uncommitted
    changes; ``?`` where it is not a git tree."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=tree,
            check=True,
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "tiloop", "kernels"],
            capture_output=True,
            text=True,
            cwd=tree,
            check=True,
        )
        return out.stdout.strip() + ("+" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "?"


def labelled(base: Path | None) -> dict[Path, str]:
    """The trees a bench measures, the baseline ``base`` first where given, then this
    checkout, with the labels its table shows (``base <commit>``, ``this <commit>``)."""
    trees = {REPO: f"this {commit(REPO)}"}
    return trees if base is None else {base: f"base {commit(base)}", **trees}


def measured(tree: Path, script: str | Path, *args: str) -> dict:
    """The JSON object that ``script args`` prints last, run by :func:`run_in` in ``tree``."""
    import json

    return json.loads(run_in(tree, script, *args).strip().splitlines()[-1])


LABELS = (
    "'base' is the tree given, 'this' the checkout ('+': uncommitted changes in tiloop/ or "
    "kernels/)"
)
"""What a bench's table says of its :func:`labelled` trees."""


def machine(load: tuple[float, ...]) -> str:
    """``cpu, K cores shared with other jobs (load average a at the start, b at the end)`` for a
    bench's table, ``load`` the load averages taken at its start."""
    import platform

    return (
        f"{platform.processor() or 'cpu'}, {os.cpu_count()} cores shared with other jobs (load "
        f"average {load[0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    )
