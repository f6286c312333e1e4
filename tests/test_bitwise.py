"""Short runs whose trajectories must stay bit for bit the same through refactoring.

The hashes are the sha256 of the positions array (frames, N, 3), float64, C order, as read
back from the trajectory. They were recorded on the cpu backend with one
Taichi and one BLAS thread (the settings of this suite). A change of the physics, the
integrator or the order of floating-point operations changes them: record new ones only when
that change is intended, and say why in the commit.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from conftest import small_loop

from tiloop.io.trajectory import read
from tiloop.model import scene
from tiloop.run import runner
from tiloop.run.simulation import Simulation
from tiloop.run.writers import Memory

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
        "50794d0d2b936ad456002f37c3a2d382ed21d3b38ca3ccec29bbfada6ee19ccc",
    ),
}
"""Per case: mobility evaluations and the sha256 of the positions (recorded at 267111b; the
multipole case again when the configuration derivative was restricted to non-bonded pairs; all
again when the bead forces came to be summed inside their kernels, which rounds the last bit of
some forces differently)."""


def scene_text(case: str) -> str:
    hydrodynamics, t_end, method = CASES[case]
    run = {"t_end": t_end, "output_every": 1.0, "block": 16, "method": method}
    return small_loop(title="fingerprint", hydrodynamics=hydrodynamics, run=run)


def fingerprint(positions: np.ndarray) -> str:
    """sha256 of a positions array, shape (F, N, 3), float64 [d]."""
    data = np.ascontiguousarray(positions, dtype=np.float64)
    return hashlib.sha256(data.tobytes()).hexdigest()


@pytest.mark.parametrize("case", sorted(CASES))
def test_run_trajectory_is_bitwise_unchanged(tmp_path: Path, case: str, arch: str) -> None:
    if arch != "cpu":
        pytest.skip("the fingerprints were recorded on the cpu backend")
    scene = tmp_path / "scene.toml"
    scene.write_text(scene_text(case))
    result = runner.run_file(scene, tmp_path / "run.h5")
    assert result.success, result.message
    evaluations, digest = FINGERPRINTS[case]
    assert result.statistics["mobility_evaluations"] == evaluations
    assert fingerprint(read(tmp_path / "run.h5").positions) == digest


@pytest.mark.parametrize("case", sorted(CASES))
def test_in_memory_simulation_gives_the_same_trajectory(case: str, arch: str) -> None:
    if arch != "cpu":
        pytest.skip("the fingerprints were recorded on the cpu backend")
    memory = Memory()
    sim = Simulation.from_scene(scene.loads(scene_text(case)), [memory])
    result = sim.run()
    sim.close(result)
    evaluations, digest = FINGERPRINTS[case]
    assert result.success and result.statistics["mobility_evaluations"] == evaluations
    assert fingerprint(memory.positions) == digest
    np.testing.assert_array_equal(sim.positions, memory.positions[-1])
