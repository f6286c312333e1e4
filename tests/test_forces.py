"""Force kernels against plain numpy energies, finite differences and closed-form values."""

from __future__ import annotations

import numpy as np
import pytest
import reference_forces as ref
from conftest import ring

from tiloop.model import forces as F

N = 8
K, L0, A = 250.0, 1.01, 3.0


def perturbed(closed: bool, seed: int = 1, scale: float = 0.002) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if closed:
        r = ring(N)
    else:
        angle = 0.15 * np.arange(N)  # an arc at bond length L0
        radius = L0 / (2 * np.sin(0.075))
        r = np.stack([radius * np.sin(angle), radius * (1 - np.cos(angle)), np.zeros(N)], axis=1)
    return r + rng.normal(scale=scale, size=r.shape)


CASES = [
    ("fene", lambda c: F.FENE(N, c, K, L0), lambda r, c: ref.fene_energy(r, c, K, L0)),
    (
        "harmonic",
        lambda c: F.HarmonicStretching(N, c, K, L0),
        lambda r, c: ref.harmonic_stretch_energy(r, c, K, L0),
    ),
    (
        "harmonic-bending",
        lambda c: F.HarmonicBending(N, c, A, L0),
        lambda r, c: ref.harmonic_bend_energy(r, c, A, L0),
    ),
    (
        "kratky-porod",
        lambda c: F.KratkyPorod(N, c, A, L0),
        lambda r, c: ref.kratky_porod_energy(r, c, A, L0),
    ),
    (
        "repulsion",
        lambda c: F.SoftRepulsion(N, c, 5.0, 2.4),
        lambda r, c: ref.repulsion_energy(r, c, 5.0, 2.4),
    ),
    ("gravity", lambda c: F.Gravity(N), lambda r, c: ref.gravity_energy(r)),
]
IDS = [c[0] for c in CASES]


@pytest.mark.parametrize("closed", [True, False])
@pytest.mark.parametrize(("name", "make", "energy"), CASES, ids=IDS)
def test_energy_matches_numpy_reference(name, make, energy, closed, arch):
    r = perturbed(closed)
    assert make(closed).energy(r) == pytest.approx(energy(r, closed), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("closed", [True, False])
@pytest.mark.parametrize(("name", "make", "energy"), CASES, ids=IDS)
def test_forces_are_minus_gradient_of_reference_energy(name, make, energy, closed):
    r = perturbed(closed)
    force = make(closed).forces(r)
    assert force.dtype == np.float64 and force.shape == (N, 3)
    expected = -ref.numerical_gradient(lambda x: energy(x, closed), r, h=1e-7)
    scale = max(1.0, np.abs(expected).max())
    np.testing.assert_allclose(force, expected, atol=2e-6 * scale)


@pytest.mark.parametrize("closed", [True, False])
@pytest.mark.parametrize(("name", "make", "energy"), CASES, ids=IDS)
def test_jacobian_is_derivative_of_forces(name, make, energy, closed):
    force = make(closed)
    r = perturbed(closed)
    jac = force.jacobian(r)
    assert jac.shape == (3 * N, 3 * N) and jac.dtype == np.float64
    np.testing.assert_allclose(jac, jac.T, atol=1e-9 * max(1.0, np.abs(jac).max()))
    h = 1e-6
    numeric = np.zeros_like(jac)
    for k in range(3 * N):
        dr = np.zeros(3 * N)
        dr[k] = h
        dr = dr.reshape(N, 3)
        numeric[:, k] = ((force.forces(r + dr) - force.forces(r - dr)) / (2 * h)).ravel()
    np.testing.assert_allclose(jac, numeric, atol=1e-5 * max(1.0, np.abs(jac).max()))


@pytest.mark.parametrize(
    "make",
    [
        lambda: F.FENE(N, True, K, L0),
        lambda: F.HarmonicStretching(N, True, K, L0),
    ],
)
def test_stretching_zero_at_rest_length(make):
    r = np.stack([L0 * np.arange(N), np.zeros(N), np.zeros(N)], axis=1)
    f = make()
    f_open = type(f)(N, False, K, L0)
    assert np.abs(f_open.forces(r)).max() < 1e-12
    assert f_open.energy(r) == pytest.approx(0.0, abs=1e-14)


def test_bending_zero_for_straight_fibre_and_finite_jacobian():
    r = np.stack([L0 * np.arange(N), np.zeros(N), np.zeros(N)], axis=1)
    for cls in (F.HarmonicBending, F.KratkyPorod):
        f = cls(N, False, A, L0)
        assert np.abs(f.forces(r)).max() < 1e-12
        jac = f.jacobian(r)
        assert np.all(np.isfinite(jac))


def test_small_angle_series_matches_exact_branch():
    """The beta < 1e-3 series of the harmonic bending Hessian joins the exact formula."""
    f = F.HarmonicBending(3, False, A, L0)
    jacs = []
    for beta in (1e-3 * (1 - 1e-6), 1e-3 * (1 + 1e-6)):
        r = np.array([[-L0, 0, 0], [0, 0, 0], [L0 * np.cos(beta), L0 * np.sin(beta), 0]])
        jacs.append(f.jacobian(r))
    np.testing.assert_allclose(jacs[0], jacs[1], rtol=1e-5, atol=1e-9)


def test_fene_outside_range_raises_naming_bond():
    f = F.FENE(N, True, K, L0)
    r = ring(N)
    r[3] += [0.5, 0.0, 0.0]
    with pytest.raises(F.FENERangeError, match=r"FENE bond [23] has length"):
        f.forces(r)
    assert f.energy(r) == np.inf


def test_gravity_is_unit_force_down():
    np.testing.assert_array_equal(F.Gravity(3).forces(np.zeros((3, 3))), [[0, 0, -1]] * 3)


def test_wrong_shape_is_rejected():
    with pytest.raises(ValueError, match="positions"):
        F.Gravity(3).forces(np.zeros((4, 3)))
