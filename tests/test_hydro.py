"""Free-draining and RPY mobilities: closed forms, the numpy reference, the ring check values."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import reference_forces as ref
from conftest import ring

import tiloop
from tiloop.model.hydro import RPY, FreeDraining, Mobility


@pytest.mark.parametrize("model", ["free-draining", "rpy"])
def test_isolated_bead_moves_at_one_third(model):
    u = tiloop.mobility(model).velocities([[1.0, 2.0, 3.0]], [[0.0, 0.0, -1.0]])
    np.testing.assert_allclose(u, [[0.0, 0.0, -1.0 / 3.0]], rtol=0, atol=1e-15)


def test_rpy_matches_numpy_reference_including_overlaps(arch):
    rng = np.random.default_rng(3)
    r = rng.uniform(-1.5, 1.5, size=(12, 3))  # many overlapping pairs (r < d) among them
    mu = tiloop.mobility("rpy").matrix(r)
    assert mu.dtype == np.float64 and mu.shape == (36, 36)
    np.testing.assert_allclose(mu, ref.rpy_matrix(r), rtol=1e-12, atol=1e-14)


def test_rpy_is_symmetric_positive_definite_and_continuous_at_contact():
    r = ring(36) + np.random.default_rng(0).normal(scale=0.2, size=(36, 3))
    mu = tiloop.mobility("rpy").matrix(r)
    np.testing.assert_allclose(mu, mu.T, atol=1e-15)
    assert np.linalg.eigvalsh(mu).min() > 0
    below = RPY().matrix([[0, 0, 0], [0, 0, 1 - 1e-12]])
    above = RPY().matrix([[0, 0, 0], [0, 0, 1 + 1e-12]])
    np.testing.assert_allclose(below, above, atol=1e-11)


@pytest.mark.parametrize(("plane", "expected"), [("xy", 1.2992), ("xz", 1.6842)])
def test_rpy_ring_settling_velocity(plane, expected):
    """Flat N = 36 ring at spacing 1.01, unit force down on each bead."""
    forces = np.tile([0.0, 0.0, -1.0], (36, 1))
    u = tiloop.mobility("rpy").velocities(ring(36, plane=plane), forces)
    assert -u[:, 2].mean() == pytest.approx(expected, abs=5e-5)


def test_free_draining_is_diagonal():
    mu = FreeDraining().matrix(ring(5))
    np.testing.assert_array_equal(mu, np.eye(15) / 3)


def test_cache_counts_distinct_evaluations_only():
    mob = RPY()
    r = ring(6)
    mob.matrix(r)
    mob.velocities(r, np.zeros((6, 3)))
    assert mob.evaluations == 1
    mob.matrix(r + 1e-9)
    assert mob.evaluations == 2


def test_unknown_model_and_bad_shapes_are_rejected():
    with pytest.raises(ValueError, match="unknown mobility model 'stokesian'"):
        tiloop.mobility("stokesian")
    with pytest.raises(ValueError, match="positions must have shape"):
        RPY().matrix(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="forces must have shape"):
        RPY().velocities(np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="NaN"):
        RPY().matrix([[0.0, np.nan, 0.0]])


def test_every_model_honours_the_contract():
    """STYLE rule 1: no subclass overrides the public methods of the base."""
    for cls in (FreeDraining, RPY):
        for method in ("matrix", "velocities"):
            assert getattr(cls, method) is getattr(Mobility, method)


def test_cheap_models_do_not_import_expensive_code():
    """A free-draining or RPY computation never imports the multipole or lubrication code."""
    code = (
        "import sys, numpy as np, tiloop\n"
        "tiloop.mobility('rpy').matrix(np.eye(3))\n"
        "tiloop.mobility('free-draining').matrix(np.eye(3))\n"
        "bad = [m for m in sys.modules if 'multipole' in m or 'lubrication' in m"
        " or 'resistance' in m]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
