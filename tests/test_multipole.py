"""Multipole method of order L: reference data, exact limits, symmetries, kernel vs reference."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import reference_multipole as reference

import tiloop
from tiloop.model.hydro import multipole

REF_DIR = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="module")
def two_spheres() -> dict[str, np.ndarray]:
    """HYDROLIB two-sphere table, converted to paper units (``pi eta = 1``)."""
    data = np.load(REF_DIR / "two_spheres.npz")
    return {
        "r": data["r"],
        "positions": data["positions"],
        "zeta": data["zeta"][0] / np.pi,  # lub = 0 rows: [L - 1, r, 12, 12]
        "mu": data["mu"][0] * np.pi,
    }


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Proper rotation matrix about ``axis`` by ``angle`` [rad], shape (3, 3)."""
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


def rotate_6n(matrix: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Rotate a (6N, 6N) friction or mobility: each 3-block (U or W of a bead) turns by ``rot``."""
    big = np.kron(np.eye(len(matrix) // 3), rot)
    return big @ matrix @ big.T


def random_cluster(n: int, seed: int, min_gap: float = 0.05) -> np.ndarray:
    """``n`` non-overlapping spheres (centre distance > 1 + min_gap), shape (n, 3) [d]."""
    rng = np.random.default_rng(seed)
    points = [np.zeros(3)]
    while len(points) < n:
        step = rng.normal(size=3)
        trial = points[rng.integers(len(points))] + step / np.linalg.norm(step) * rng.uniform(
            1.1, 1.6
        )
        if min(np.linalg.norm(trial - p) for p in points) > 1 + min_gap:
            points.append(trial)
    return np.array(points)


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """Largest deviation relative to the largest entry of ``b``."""
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


# Measured against HYDROLIB: mobility agrees to 1.3e-11 and friction to 2.6e-10 (r = 1.01, L = 4)
# relative to the largest entry. The reference's own isolated rotational mobility is off 1/pi
# by 3.3e-11, so that is its precision, not ours.
MU_TOL, ZETA_TOL = 5e-11, 5e-10


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_two_spheres_along_z_match_hydrolib(two_spheres, order):
    model = multipole.Multipole(order)
    for k, pos in enumerate(two_spheres["positions"]):
        mu = model.mobility_6n(pos)
        zeta = model.friction(pos)
        assert mu.dtype == np.float64 and mu.shape == (12, 12)
        assert rel_err(mu, two_spheres["mu"][order - 1, k]) < MU_TOL
        assert rel_err(zeta, two_spheres["zeta"][order - 1, k]) < ZETA_TOL


@pytest.mark.parametrize(
    "axis, angle",
    [((0, 1, 0), np.pi / 2), ((1, 0, 0), -np.pi / 2), ((0.3, -0.8, 0.5), 1.234)],
    ids=["x", "y", "random"],
)
def test_two_spheres_along_other_axes(two_spheres, axis, angle):
    rot = rotation(np.array(axis), angle)
    for order in (2, 3):
        model = multipole.Multipole(order)
        for k in (0, 3, 5):  # r = 1.01, 1.5, 4
            pos = two_spheres["positions"][k] @ rot.T
            ref_mu = rotate_6n(two_spheres["mu"][order - 1, k], rot)
            ref_zeta = rotate_6n(two_spheres["zeta"][order - 1, k], rot)
            assert rel_err(model.mobility_6n(pos), ref_mu) < MU_TOL
            assert rel_err(model.friction(pos), ref_zeta) < ZETA_TOL


def test_isolated_sphere_is_exact():
    for order in (1, 2, 4):
        model = multipole.Multipole(order)
        one = np.zeros((1, 3))
        assert model.matrix(one)[0, 0] == 1 / 3
        np.testing.assert_allclose(
            model.mobility_6n(one), np.diag([1 / 3] * 3 + [1] * 3), atol=1e-15
        )
        np.testing.assert_allclose(model.friction(one), np.diag([3.0] * 3 + [1] * 3), atol=1e-14)


@pytest.mark.parametrize("order", [2, 3])
def test_cluster_symmetric_positive_definite(order):
    pos = random_cluster(6, seed=order)
    model = multipole.Multipole(order)
    mu, zeta = model.mobility_6n(pos), model.friction(pos)
    for mat in (mu, zeta, model.matrix(pos), model.galerkin(pos)):
        np.testing.assert_array_equal(mat, mat.T)
        assert np.linalg.eigvalsh(mat).min() > 0
    np.testing.assert_allclose(mu @ zeta, np.eye(36), atol=1e-11)


def test_cluster_rotation_and_translation_invariance():
    pos = random_cluster(5, seed=7)
    model = multipole.Multipole(3)
    mu = model.mobility_6n(pos)
    rot = rotation(np.array([1.0, 2.0, -0.5]), 2.1)
    moved = pos @ rot.T + np.array([3.7, -11.2, 0.4])
    assert rel_err(model.mobility_6n(moved), rotate_6n(mu, rot)) < 1e-13
    assert rel_err(model.mobility_6n(pos + 100.0), mu) < 1e-12


def test_l1_two_spheres_vs_rpy():
    """What holds: at L = 1 the pair block of the torque-free mobility is RPY exactly (the
    double surface average of the Oseen tensor), while the self block picks up the reflection
    through the torque and the degree-1 force-free multipole, ``-1/(960 r^6)`` along the line
    of centres and ``-1/(3840 r^6)`` across it."""
    model, rpy = multipole.Multipole(1), tiloop.mobility("rpy")
    rot = rotation(np.array([0.2, 0.9, -0.4]), 0.8)
    for r in (1.01, 1.1, 2.0, 5.0):
        pos = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, r]])
        diff = model.matrix(pos @ rot.T) - rpy.matrix(pos @ rot.T)
        np.testing.assert_allclose(diff[:3, 3:], 0.0, atol=1e-14)
        expected = rot @ np.diag([-1 / 3840, -1 / 3840, -1 / 960]) @ rot.T / r**6
        np.testing.assert_allclose(diff[:3, :3], expected, atol=1e-14)


def test_monotone_convergence_in_order():
    """Nested Galerkin spaces: friction grows and mobility shrinks (Loewner order) with L."""
    pos = random_cluster(4, seed=11)
    zetas = [multipole.Multipole(order).friction(pos) for order in (1, 2, 3, 4)]
    for lower, higher in zip(zetas[:-1], zetas[1:], strict=True):
        gain = np.linalg.eigvalsh(higher - lower)
        assert gain.min() > -1e-10 * np.abs(higher).max()
    steps = [np.abs(b - a).max() for a, b in zip(zetas[:-1], zetas[1:], strict=True)]
    assert steps[0] > steps[1] > steps[2]


def test_friction_is_a_lower_bound_of_the_exact_two_sphere_friction(two_spheres):
    """Galerkin on nested spaces: ``zeta_exact - zeta_L`` is positive definite and shrinks with L.

    The lubricated HYDROLIB rows at L = 4 and r <= 1.3 are the exact two-sphere friction."""
    exact = np.load(REF_DIR / "two_spheres.npz")["zeta"][1, 3] / np.pi
    for k in (0, 1, 2):  # r = 1.01, 1.05, 1.1
        gaps = [
            exact[k] - multipole.Multipole(order).friction(two_spheres["positions"][k])
            for order in (1, 2, 3, 4)
        ]
        for gap, smaller in zip(gaps[:-1], gaps[1:], strict=True):
            assert np.linalg.eigvalsh(smaller).min() > 0
            assert np.linalg.eigvalsh(gap - smaller).min() > -1e-9


@pytest.mark.parametrize("order", [1, 2, 3])
def test_kernel_matches_quadrature_reference(arch, order):
    rng = np.random.default_rng(100 + order)
    model = multipole.Multipole(order)
    size = multipole.tables(order).size
    ref_self = reference.self_block(order, n_polar=30)
    assert rel_err(multipole.self_block(order), ref_self) < 1e-13
    d = rng.normal(size=3)
    d *= rng.uniform(2.0, 3.0) / np.linalg.norm(d)
    m = model.galerkin(np.array([d, np.zeros(3)]))
    assert m.dtype == np.float64
    assert rel_err(m[:size, :size], ref_self) < 1e-13
    assert rel_err(m[:size, size:], reference.pair_block(d, order, n=16)) < 1e-12
    assert rel_err(m[size:, :size], m[:size, size:].T) == 0.0


@pytest.mark.parametrize("order", [1, 2])
def test_factored_path_matches_the_full_matrix(arch, order):
    """The Cholesky path (upper triangle only, higher multipoles first, forces and torques last,
    factored in place) gives the Schur complement of the plain symmetric Galerkin matrix."""
    from tiloop.kernels import multipole as kernel

    pos = random_cluster(5, seed=order)
    model, tab = multipole.Multipole(order), multipole.tables(order)
    full = model.galerkin(pos)
    assert np.array_equal(full, full.T)
    layout = multipole._rigid_last(len(pos), tab.size)
    upper = kernel.galerkin_matrix(pos, tab, layout, upper_only=True)
    alpha = np.arange(tab.size)
    where = (layout[:, 0][None, :] + np.arange(len(pos))[:, None] * layout[:, 1][None, :]).ravel()
    assert sorted(where) == list(range(len(where)))  # a permutation
    permuted = np.empty_like(full)
    permuted[np.ix_(where, where)] = full
    rows, cols = np.triu_indices(len(full))
    assert np.max(np.abs(upper[rows, cols] - permuted[rows, cols])) < 1e-14 * np.abs(full).max()
    p, q = 6 * len(pos), np.nonzero(alpha >= 6)[0]
    rigid = (tab.size * np.arange(len(pos))[:, None] + alpha[None, :6]).reshape(-1, 2, 3)
    rigid = rigid.transpose(1, 0, 2).ravel()  # (F_1 .. F_N, T_1 .. T_N)
    higher = (tab.size * np.arange(len(pos))[:, None] + q[None, :]).ravel()
    schur = full[np.ix_(rigid, rigid)] - full[np.ix_(rigid, higher)] @ np.linalg.solve(
        full[np.ix_(higher, higher)], full[np.ix_(higher, rigid)]
    )
    factor = np.tril(model._schur_factor(pos))
    assert factor.shape == (p, p)
    assert rel_err(factor @ factor.T, schur) < 1e-13
    np.testing.assert_allclose(model.mobility_6n(pos), schur, rtol=0, atol=1e-13)


@pytest.mark.slow
@pytest.mark.parametrize("order", [5, 6])
def test_high_orders_match_quadrature_reference(order):
    rng = np.random.default_rng(200 + order)
    model = multipole.Multipole(order)
    size = multipole.tables(order).size
    assert rel_err(multipole.self_block(order), reference.self_block(order, n_polar=30)) < 1e-13
    d = rng.normal(size=3)
    d *= 2.5 / np.linalg.norm(d)
    m = model.galerkin(np.array([d, np.zeros(3)]))
    assert rel_err(m[:size, size:], reference.pair_block(d, order, n=18)) < 1e-12
    pos = random_cluster(3, seed=order)
    gain = np.linalg.eigvalsh(model.friction(pos) - multipole.Multipole(order - 1).friction(pos))
    assert gain.min() > -1e-10


def test_order_and_options_are_validated():
    with pytest.raises(ValueError, match="order"):
        multipole.Multipole(0)
    with pytest.raises(ValueError, match="order"):
        multipole.Multipole(multipole.MAX_ORDER + 1)
    with pytest.raises(ValueError, match="order"):
        multipole.Multipole(2.0)
    with pytest.raises(ValueError, match="lubrication"):
        tiloop.mobility("multipole", order=2, lubrication="yes")
    with pytest.raises(ValueError, match="overlap"):
        multipole.Multipole(1).matrix([[0, 0, 0], [0, 0, 0.99]])
    model = tiloop.mobility("multipole", order=3, lubrication=False)
    assert type(model) is multipole.Multipole
    assert model.settings() == {"model": "multipole", "order": 3, "lubrication": False}
    # without the option, the model is lubricated, as in a scene
    assert tiloop.mobility("multipole", order=3).settings()["lubrication"] is True


def test_registry_builds_the_lubricated_model_on_top():
    from tiloop.model.hydro.lubrication import LubricatedMultipole

    model = tiloop.mobility("multipole", order=2, lubrication=True)
    assert type(model) is LubricatedMultipole and isinstance(model, multipole.Multipole)
    assert model.settings() == {"model": "multipole", "order": 2, "lubrication": True}
    assert type(tiloop.mobility("multipole", order=2, lubrication=False)) is multipole.Multipole


class _Corrected(multipole.Multipole):
    """The multipole method with a fixed positive definite friction correction."""

    def __init__(self, order: int, correction: np.ndarray) -> None:
        super().__init__(order)
        self.correction = correction

    def _friction_correction(self, r: np.ndarray) -> np.ndarray:
        return self.correction.copy()  # the caller may overwrite it


def test_friction_correction_hook_is_added_to_friction():
    pos = random_cluster(3, seed=5)
    rng = np.random.default_rng(0)
    a = rng.normal(size=(18, 18))
    correction = 0.1 * a @ a.T
    plain, corrected = multipole.Multipole(2), _Corrected(2, correction)
    zeta = plain.friction(pos) + correction
    np.testing.assert_allclose(corrected.friction(pos), zeta, rtol=1e-13)
    mu = corrected.mobility_6n(pos)
    np.testing.assert_array_equal(mu, mu.T)
    np.testing.assert_allclose(mu @ zeta, np.eye(18), atol=1e-12)
    np.testing.assert_allclose(corrected.matrix(pos), mu[:9, :9], rtol=1e-14)


def test_multipole_does_not_import_lubrication():
    """The dependency is one way: the lubricated model builds on the multipole method."""
    code = (
        "import sys, numpy as np, tiloop.model.hydro.multipole as m\n"
        "m.Multipole(2).matrix(np.array([[0.0, 0, 0], [0, 0, 2.0]]))\n"
        "print('tiloop.model.hydro.lubrication' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split()[-1] == "False"  # last line: after Taichi's banner


def test_hydro_does_not_import_multipole():
    code = (
        "import sys, tiloop, tiloop.model.hydro; "
        "print('tiloop.model.hydro.multipole' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
