"""Observables on trajectories with known answers (rigid rings moved and turned)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ring

from tiloop.analysis import observables as O


def rotation_y(deg: float) -> np.ndarray:
    t = np.radians(deg)
    return np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])


def rotation_z(deg: float) -> np.ndarray:
    t = np.radians(deg)
    return np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])


def test_tilted_ring_sinking_and_turning():
    times = np.linspace(0, 100, 201)
    omega = 3.0  # degrees per time unit, about z
    base = ring(36) @ rotation_y(40).T
    pos = np.stack([base @ rotation_z(omega * t).T + [0.1 * t, 0, -1.5 * t] for t in times])
    obs = O.compute(times, pos)
    np.testing.assert_allclose(obs["theta"], 40, atol=1e-9)
    np.testing.assert_allclose(obs["phi"] - obs["phi"][0], omega * times, atol=1e-9)
    np.testing.assert_allclose(obs["com_velocity"], np.tile([0.1, 0, -1.5], (201, 1)), atol=1e-9)
    radius = 1.01 / (2 * np.sin(np.pi / 36))
    np.testing.assert_allclose(obs["curvature"], 1 / radius, rtol=1e-12)
    np.testing.assert_allclose(np.trace(obs["gyration"], axis1=1, axis2=2), radius**2, rtol=1e-12)
    assert obs["z_rel"].shape == (201, 36)
    np.testing.assert_allclose(obs["z_rel"].sum(axis=1), 0, atol=1e-9)


def test_normal_sign_is_continuous_through_vertical():
    """A ring turning about x through theta = 90 keeps a continuous normal; theta <= 90."""
    times = np.linspace(0, 1, 50)
    angles = np.linspace(60, 120, 50)
    pos = []
    for a in angles:
        t = np.radians(a)
        rx = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
        pos.append(ring(12) @ rx.T)
    obs = O.compute(times, np.array(pos))
    n = obs["normal"]
    assert np.all(np.sum(n[1:] * n[:-1], axis=1) > 0.99)
    assert obs["theta"].max() <= 90.0
    np.testing.assert_allclose(obs["theta"], 90 - np.abs(90 - angles), atol=1e-9)
    assert np.ptp(obs["phi"]) < 1e-6


def test_open_fibre_curvature_undefined_at_ends():
    line = np.stack([np.arange(5.0), np.zeros(5), np.zeros(5)], axis=1)
    kappa = O.curvature(line[None], closed=False)
    assert np.isnan(kappa[0, 0]) and np.isnan(kappa[0, -1])
    np.testing.assert_allclose(kappa[0, 1:-1], 0, atol=1e-15)


def test_shape_mismatch_is_rejected():
    with pytest.raises(ValueError, match="positions must have shape"):
        O.compute(np.zeros(3), np.zeros((4, 5, 3)))


def folded(beads: int, radius: float, width: float) -> np.ndarray:
    """A closed curve with rms extents radius/sqrt(2) along x and width/sqrt(2) along y and z."""
    s = 2 * np.pi * np.arange(beads) / beads
    return np.stack([radius * np.cos(s), width * np.sin(2 * s), width * np.cos(2 * s)], axis=1)


def test_eigenvalue_gap_of_flat_and_folded_loops():
    gyration = O.gyration_tensor(np.stack([ring(36), folded(36, 5.0, 2.0)]))
    gap = O.eigenvalue_gap(gyration)
    np.testing.assert_allclose(gap, [1.0, 0.0], atol=1e-12)
    assert O.normal_defined(gyration).tolist() == [True, False]


def test_folded_frames_have_no_normal_and_sign_survives_the_gap():
    """A ring turning about x, with a gap of folded frames, keeps its normal sign either side."""
    angles = np.linspace(60, 120, 40)
    pos = []
    for a in angles:
        t = np.radians(a)
        rx = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
        pos.append(ring(12) @ rx.T)
    pos = np.array(pos)
    gap = slice(15, 22)
    pos[gap] = folded(12, 2.0, 1.0)
    obs = O.compute(np.linspace(0, 1, 40), pos)
    assert not obs["normal_defined"][gap].any() and obs["normal_defined"].sum() == 33
    assert np.isnan(obs["theta"][gap]).all() and np.isnan(obs["phi"][gap]).all()
    assert np.isnan(obs["normal"][gap]).all()
    n = obs["normal"][obs["normal_defined"]]
    assert np.all(np.sum(n[1:] * n[:-1], axis=1) > 0.9)
    kept = obs["normal_defined"]
    np.testing.assert_allclose(obs["theta"][kept], 90 - np.abs(90 - angles[kept]), atol=1e-9)
    assert np.ptp(obs["phi"][kept]) < 1e-6


def test_phi_is_undefined_for_a_horizontal_loop():
    times = np.linspace(0, 10, 11)
    tilts = np.array([0.0, 0.3, 0.9, 1.1, 5.0, 0.0, 0.0, 2.0, 3.0, 0.5, 20.0])
    pos = np.stack([ring(24) @ rotation_y(t).T for t in tilts])
    obs = O.compute(times, pos)
    np.testing.assert_allclose(obs["theta"], tilts, atol=1e-6)
    assert np.array_equal(np.isnan(obs["phi"]), tilts < O.THETA_MIN_FOR_PHI)
    np.testing.assert_allclose(obs["phi"][tilts >= O.THETA_MIN_FOR_PHI], 0.0, atol=1e-6)


def test_blocks_continue_the_normal_sign():
    """loop_normal on a second block with ``previous`` gives the normal of the whole run."""
    angles = np.linspace(0, 170, 30)
    pos = np.stack([ring(18) @ rotation_y(a).T for a in angles])
    gyration = O.gyration_tensor(pos)
    whole = O.loop_normal(gyration)
    first = O.loop_normal(gyration[:17])
    second = O.loop_normal(gyration[17:], previous=first[-1])
    np.testing.assert_allclose(np.concatenate([first, second]), whole, atol=1e-12)
    assert whole[-1, 2] < 0  # continued through the vertical, not flipped back up
