"""Initial shapes: a seeded random perturbation and the tilt of a shape read from a file."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tiloop.analysis import observables
from tiloop.io.trajectory import TrajectoryWriter
from tiloop.model import scene as S
from tiloop.run.initial import circle, initial_positions

BASE = {
    "fibre": {"beads": 36, "B": 5000},
    "initial": {"shape": "circle", "tilt_deg": 16},
    "run": {"t_end": 10.0},
}


def _scene(**initial) -> S.Scene:
    return S.parse({**BASE, "initial": {**BASE["initial"], **initial}})


def _theta(r: np.ndarray) -> float:
    return float(observables.compute(np.zeros(1), r[None])["theta"][0])


def test_no_perturbation_by_default():
    r = initial_positions(_scene())
    np.testing.assert_array_equal(r, circle(36, 1.01, 16.0))


def test_perturbation_is_reproducible_and_of_the_given_size():
    a = initial_positions(_scene(perturbation=1e-3, seed=7))
    b = initial_positions(_scene(perturbation=1e-3, seed=7))
    c = initial_positions(_scene(perturbation=1e-3, seed=8))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    shift = a - circle(36, 1.01, 16.0)
    assert np.abs(a.mean(axis=0)).max() < 1e-15
    assert 0.5e-3 < shift.std() < 1.5e-3


def test_seed_without_perturbation_and_too_large_perturbation_are_errors():
    with pytest.raises(S.SceneError, match=r"initial\.seed: has no effect"):
        _scene(seed=3)
    with pytest.raises(S.SceneError, match=r"initial\.perturbation"):
        _scene(perturbation=0.5)
    with pytest.raises(S.SceneError, match=r"initial\.perturbation = 0\.05: bond \d+"):
        initial_positions(_scene(perturbation=0.05, seed=1))


def test_rotate_deg_lays_a_vertical_shape_flat(tmp_path):
    # the paper's appendix: the vertical-mode shape restarted horizontally
    vertical = circle(36, 1.01, 90.0) + np.array([3.0, 1.0, -50.0])
    vertical[:, 2] *= 1.1  # not a circle: the shape must survive the rotation
    path = tmp_path / "vertical.h5"
    writer = TrajectoryWriter(path, 36, True, {"scene": ""})
    writer.append(np.arange(1), np.zeros(1), vertical[None])
    writer.close()
    data = {**BASE, "initial": {"shape": "file", "file": str(path), "rotate_deg": 90.0}}
    r = initial_positions(S.parse(data))
    assert _theta(vertical) == pytest.approx(90.0, abs=1e-9)
    assert _theta(r) == pytest.approx(0.0, abs=1e-6)
    assert np.abs(r.mean(axis=0)).max() < 1e-12
    pairwise = np.linalg.norm(r[:, None] - r[None], axis=2)
    reference = np.linalg.norm(vertical[:, None] - vertical[None], axis=2)
    np.testing.assert_allclose(pairwise, reference, atol=1e-12)
    data["initial"]["rotate_deg"] = 30.0
    assert _theta(initial_positions(S.parse(data))) == pytest.approx(60.0, abs=1e-6)


def test_rotate_deg_only_for_a_file():
    with pytest.raises(S.SceneError, match=r"initial\.rotate_deg: has no effect"):
        _scene(rotate_deg=10.0)
    assert math.isclose(_scene().initial.perturbation, 0.0)
