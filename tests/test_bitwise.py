"""Short runs whose trajectories must stay bit for bit the same through refactoring.

The hashes are the sha256 of the positions array (frames, N, 3), float64, C order, as read
back from the trajectory. They were recorded at commit 267111b on the cpu backend with one
Taichi and one BLAS thread (the settings of this suite). A change of the physics, the
integrator or the order of floating-point operations changes them: record new ones only when
that change is intended, and say why in the commit.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from tiloop import runner, scene
from tiloop.simulation import Simulation
from tiloop.trajectory import read
from tiloop.writers import Memory

SCENE = """
title = "fingerprint"
[fibre]
beads = 12
B = 300
[initial]
tilt_deg = 30
[hydrodynamics]
{hydrodynamics}
[run]
t_end = {t_end}
output_every = 1.0
block = 16
method = "{method}"
"""

CASES = {
    "rpy-auto": ('model = "rpy"', 50.0, "auto"),
    "rpy-bdf": ('model = "rpy"', 50.0, "bdf"),
    "multipole-L2-lubrication": (
        'model = "multipole"\norder = 2\nlubrication = true',
        5.0,
        "auto",
    ),
}

FINGERPRINTS = {
    "rpy-auto": (39, "a7f6abcbb26ab4fcb79a8907745b6f86b4d3b6258240b6a43cc2fc94ae39f8cb"),
    "rpy-bdf": (133, "d8df0e095d3b9ff1dd0a4783783102de9366e19b59a4d5fd666b7804acd9dd10"),
    "multipole-L2-lubrication": (
        17,
        "0b568d4c28f23c411a05c60d8e92cb7ad08d27b35ee6cd25e6220c65b2329407",
    ),
}
"""Per case: mobility evaluations and the sha256 of the positions (recorded at 267111b; the
multipole case again when the configuration derivative was restricted to non-bonded pairs)."""


def scene_text(case: str) -> str:
    hydrodynamics, t_end, method = CASES[case]
    return SCENE.format(hydrodynamics=hydrodynamics, t_end=t_end, method=method)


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
    result = runner.run(scene, tmp_path / "run.h5")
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
