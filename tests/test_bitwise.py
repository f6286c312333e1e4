"""Short runs whose trajectories must stay bit for bit the same through refactoring.

The hashes are the sha256 of the positions array (frames, N, 3), float64, C order, as read
back from the trajectory. A change of the physics, the integrator or the order of
floating-point operations changes them: record new ones only when that change is intended, and
say why in the commit.

The last bits of a dense solve depend on which of OpenBLAS's kernels the CPU selects (on one
machine the multipole case gives three different hashes with three kernels). So each case runs
in a fresh process with OpenBLAS held to its Haswell kernels and NumPy's SIMD loops to the
AVX2 level, on the cpu backend with one Taichi and one BLAS thread: every x86-64 CPU with AVX2
and FMA reproduces the hashes, whatever its newest instructions. Elsewhere the tests skip.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from conftest import small_loop

CASES = {
    "rpy-auto": ({"model": "rpy"}, 50.0, "auto"),
    "rpy-bdf": ({"model": "rpy"}, 50.0, "bdf"),
    "multipole-L2-lubrication": (
        {"model": "multipole", "order": 2, "lubrication": True},
        5.0,
        "auto",
    ),
}

FINGERPRINTS = {
    "rpy-auto": (39, "4f835f84e35a4080c6768e0120230a215b4d8d7608f0a07d5922b9424973eb85"),
    "rpy-bdf": (133, "b9c11a6d2d6acdf819c394052b05c78c6e01bc19ec1cf6db4a34bc9af07a345b"),
    "multipole-L2-lubrication": (
        17,
        "d931cea81752fa0f88ee870977b6c8fe1b5f8009f84f262660fa3aae64b7a00f",
    ),
}
"""Per case: mobility evaluations and the sha256 of the positions (recorded at 267111b; the
multipole case again when the configuration derivative was restricted to non-bonded pairs; all
again when the bead forces came to be summed inside their kernels, which rounds the last bit of
some forces differently; the multipole case again when the kernels were pinned, the earlier
hash having come from a machine whose OpenBLAS chose wider kernels)."""

PINNED_KERNELS = {
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "TILOOP_THREADS": "1",
    "TILOOP_ARCH": "cpu",
}
"""The environment each case runs in (OpenBLAS and NumPy read it when they load)."""


def scene_text(case: str) -> str:
    hydrodynamics, t_end, method = CASES[case]
    run = {"t_end": t_end, "output_every": 1.0, "block": 16, "method": method}
    return small_loop(title="fingerprint", hydrodynamics=hydrodynamics, run=run)


def fingerprint(positions: np.ndarray) -> str:
    """sha256 of a positions array, shape (F, N, 3), float64 [d]."""
    data = np.ascontiguousarray(positions, dtype=np.float64)
    return hashlib.sha256(data.tobytes()).hexdigest()


def runs_pinned_kernels() -> bool:
    """Whether this CPU runs OpenBLAS's Haswell kernels: x86-64 with AVX2 and FMA."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    try:
        flags = Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return False
    return "avx2" in flags and "fma" in flags


@cache
def pinned_run(case: str) -> dict:
    """Run ``case`` through the scene file and in memory in a fresh process with the pinned
    kernels; its fingerprints and the BLAS kernels it loaded."""
    if not runs_pinned_kernels():
        pytest.skip("the fingerprints hold for OpenBLAS's Haswell kernels: x86-64 with AVX2")
    done = subprocess.run(
        [sys.executable, __file__, case],
        env={**os.environ, **PINNED_KERNELS},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("case", sorted(CASES))
def test_run_trajectory_is_bitwise_unchanged(case: str) -> None:
    run = pinned_run(case)
    assert set(run["blas"]) == {"haswell"}, run["blas"]
    assert run["file"]["message"] == "finished"
    assert (run["file"]["evaluations"], run["file"]["digest"]) == FINGERPRINTS[case]


@pytest.mark.parametrize("case", sorted(CASES))
def test_in_memory_simulation_gives_the_same_trajectory(case: str) -> None:
    run = pinned_run(case)
    assert run["memory"]["message"] == "finished"
    assert (run["memory"]["evaluations"], run["memory"]["digest"]) == FINGERPRINTS[case]
    assert run["memory"]["last_frame_is_state"]


def fingerprints_of(case: str) -> dict:
    """The fingerprints of ``case`` in this process: through the scene file (the trajectory read
    back) and in memory."""
    import tempfile

    from threadpoolctl import threadpool_info

    from tiloop.io.trajectory import read
    from tiloop.model import scene
    from tiloop.run import runner
    from tiloop.run.simulation import Simulation
    from tiloop.run.writers import Memory

    out: dict = {}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "scene.toml"
        path.write_text(scene_text(case))
        result = runner.run_file(path, Path(folder) / "run.h5")
        positions = read(Path(folder) / "run.h5").positions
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
    out["blas"] = sorted(
        {
            str(lib.get("architecture", "")).lower()
            for lib in threadpool_info()
            if lib.get("internal_api") == "openblas"
        }
    )
    return out


if __name__ == "__main__":
    print(json.dumps(fingerprints_of(sys.argv[1])))
