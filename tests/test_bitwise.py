"""Short runs whose trajectories must stay bit for bit the same through refactoring.

The last bits of a dense solve depend on the CPU (which of OpenBLAS's kernels it selects, the
code generated for it), so a hash recorded on one machine is not reproduced on another. The
guard therefore has two parts:

- **Bitwise, on this machine, against a named base commit.** Each case runs in a fresh process
  with the code of this checkout and again with the code of ``BASE`` (extracted from git into a
  temporary folder, never checked out), on the cpu backend with one Taichi and one BLAS thread,
  and the two trajectories must hash the same, with the same number of mobility evaluations. A
  refactoring keeps them equal; a change of the physics, the integrator or the order of
  floating-point operations does not: when that change is intended, move ``BASE`` to the commit
  that makes it and say why in its message. ``TILOOP_BITWISE_BASE=<commit>`` compares with any
  other commit. Where git or the commit is not at hand (an archive, a shallow clone) these tests
  skip and say why.
- **Across machines, to a stated tolerance.** The same runs against the trajectories recorded in
  ``tests/data/bitwise_reference.npz`` (provenance in tests/data/README.md): the same number of
  evaluations, positions within ``ACROSS_MACHINES`` of the recorded ones.

A run through the scene file and the same run in memory must agree bitwise in one process.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from conftest import DATA, REPO, small_loop

from tiloop.bench.trees import IMPORT_FROM

CASES = {
    "rpy-auto": ({"model": "rpy"}, 50.0, "auto"),
    "rpy-bdf": ({"model": "rpy"}, 50.0, "bdf"),
    "multipole-L2-lubrication": (
        {"model": "multipole", "order": 2, "lubrication": True},
        5.0,
        "auto",
    ),
}

BASE = "d2c9503ae8a84a7facbd6a712e4c4f6b41d66a86"
"""The commit whose trajectories this checkout must reproduce bit for bit on the same machine:
the last one that changed them on purpose (or any later one)."""

ACROSS_MACHINES = 1e-9
"""Largest distance [d] allowed between a bead here and in the recorded trajectory (measured
between OpenBLAS's Haswell, SkylakeX, Zen and Sandybridge kernels on one machine: at most
2.2e-13 d, with the same evaluations)."""

PINNED = {
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "TILOOP_THREADS": "1",
    "TILOOP_ARCH": "cpu",
}
"""The environment each case runs in: one thread everywhere, OpenBLAS and NumPy held to the
AVX2 level where the CPU has it (a CPU without it ignores the pin)."""


def scene_text(case: str) -> str:
    hydrodynamics, t_end, method = CASES[case]
    run = {"t_end": t_end, "output_every": 1.0, "block": 16, "method": method}
    return small_loop(title="fingerprint", hydrodynamics=hydrodynamics, run=run)


def fingerprint(positions: np.ndarray) -> str:
    """sha256 of a positions array, shape (F, N, 3), float64 [d]."""
    data = np.ascontiguousarray(positions, dtype=np.float64)
    return hashlib.sha256(data.tobytes()).hexdigest()


def _run(args: list[str]) -> dict:
    done = subprocess.run(
        [sys.executable, *args],
        env={**os.environ, **PINNED},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@cache
def this_checkout(case: str) -> dict:
    """``case`` run in a fresh process with this checkout's code."""
    return _run([__file__, case])


@cache
def base_folder(commit: str) -> Path:
    """The package, kernels, viz and tests of ``commit``, extracted from git into a temporary
    folder; skips where git or the commit is not at hand."""
    folder = Path(tempfile.mkdtemp(prefix="tiloop-base-"))
    archive = folder / "base.tar"
    try:
        subprocess.run(
            ["git", "-C", str(REPO), "archive", "-o", str(archive), commit]
            + ["tiloop", "kernels", "viz", "tests"],
            check=True,
            capture_output=True,
            timeout=120,
        )
    except (OSError, subprocess.CalledProcessError) as error:
        pytest.skip(f"the base commit {commit[:12]} is not at hand in git here: {error}")
    with tarfile.open(archive) as tar:
        tar.extractall(folder, filter="data")
    return folder


@cache
def base_commit(case: str) -> dict:
    """``case`` run in a fresh process with the code of the base commit."""
    commit = os.environ.get("TILOOP_BITWISE_BASE", BASE)
    folder = base_folder(commit)
    script = folder / "tests" / "test_bitwise.py"
    return _run(["-c", IMPORT_FROM, str(folder), str(script), case])


@pytest.mark.parametrize("case", sorted(CASES))
def test_trajectory_is_bitwise_that_of_the_base_commit(case: str) -> None:
    here, base = this_checkout(case), base_commit(case)
    assert here["package"] == str(REPO / "tiloop")
    for way in ("file", "memory"):
        assert here[way]["message"] == "finished"
        assert (here[way]["evaluations"], here[way]["digest"]) == (
            base[way]["evaluations"],
            base[way]["digest"],
        ), f"{way}: this checkout differs from {os.environ.get('TILOOP_BITWISE_BASE', BASE)}"


@pytest.mark.parametrize("case", sorted(CASES))
def test_in_memory_simulation_gives_the_trajectory_of_the_file(case: str) -> None:
    run = this_checkout(case)
    assert run["memory"]["message"] == "finished"
    assert run["memory"]["digest"] == run["file"]["digest"]
    assert run["memory"]["evaluations"] == run["file"]["evaluations"]
    assert run["memory"]["last_frame_is_state"]


@pytest.mark.parametrize("case", sorted(CASES))
def test_trajectory_is_the_recorded_one_to_the_tolerance(case: str) -> None:
    run = this_checkout(case)
    recorded = np.load(DATA / "bitwise_reference.npz")
    positions = np.load(run["positions"])
    assert run["file"]["evaluations"] == int(recorded[f"{case}/evaluations"])
    assert positions.shape == recorded[f"{case}/positions"].shape
    distance = np.linalg.norm(positions - recorded[f"{case}/positions"], axis=-1).max()
    assert distance <= ACROSS_MACHINES, f"{case}: {distance:.3e} d from the recorded trajectory"


def fingerprints_of(case: str) -> dict:
    """The fingerprints of ``case`` in this process: through the scene file (the trajectory read
    back) and in memory; the file's positions saved beside, for the comparison to tolerance."""
    import tiloop
    from tiloop.io.trajectory import read
    from tiloop.model import scene
    from tiloop.run import runner
    from tiloop.run.simulation import Simulation
    from tiloop.run.writers import Memory

    out: dict = {"package": str(Path(tiloop.__file__).resolve().parent)}
    folder = Path(tempfile.mkdtemp(prefix="tiloop-bitwise-"))
    path = folder / "scene.toml"
    path.write_text(scene_text(case))
    result = runner.run_file(path, folder / "run.h5")
    positions = read(folder / "run.h5").positions
    np.save(folder / "positions.npy", positions)
    out["positions"] = str(folder / "positions.npy")
    out["file"] = {
        "message": result.message,
        "evaluations": result.statistics["mobility_evaluations"],
        "digest": fingerprint(positions),
    }
    memory = Memory()
    sim = Simulation.from_scene(scene.loads(scene_text(case)), [memory])
    result = sim.run()
    sim.close(result)
    out["memory"] = {
        "message": result.message,
        "evaluations": result.statistics["mobility_evaluations"],
        "digest": fingerprint(memory.positions),
        "last_frame_is_state": bool(np.array_equal(sim.positions, memory.positions[-1])),
    }
    return out


def record(target: Path) -> None:
    """Write every case's evaluations and positions, run in fresh processes, to ``target``."""
    arrays = {}
    for case in sorted(CASES):
        run = _run([__file__, case])
        arrays[f"{case}/evaluations"] = np.array(run["file"]["evaluations"])
        arrays[f"{case}/positions"] = np.load(run["positions"])
    np.savez_compressed(target, **arrays)


if __name__ == "__main__":
    if sys.argv[1] == "--record":
        record(Path(sys.argv[2]))
    else:
        print(json.dumps(fingerprints_of(sys.argv[1])))
