"""Lubrication correction (tiloop.model.hydro.lubrication and its kernel) and
LubricatedMultipole."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

from tiloop.model.hydro import lubrication, multipole, resistance

ORDERS = (1, 2, 3, 4)


def correction_reference(positions: np.ndarray, order: int) -> np.ndarray:
    """Plain numpy version of the kernel: pair by pair, blocks from ``resistance._assemble``."""
    n = len(positions)
    out = np.zeros((6 * n, 6 * n))
    for i in range(n):
        for j in range(i + 1, n):
            vec = positions[j] - positions[i]
            dist = np.linalg.norm(vec)
            scal = {k: float(v[0]) for k, v in lubrication.correction_scalars(dist, order).items()}
            block = resistance._assemble(vec / dist, scal)
            idx = np.r_[3 * i : 3 * i + 3, 3 * j : 3 * j + 3]
            idx = np.r_[idx, 3 * n + idx]
            out[np.ix_(idx, idx)] += block
    return out


def random_cluster(n: int, rng: np.random.Generator, min_gap: float) -> np.ndarray:
    """``n`` sphere centres in a small box, all gaps >= ``min_gap``, shape (n, 3) [d]."""
    points = [np.zeros(3)]
    while len(points) < n:
        base = points[rng.integers(len(points))]
        direction = rng.normal(size=3)
        candidate = base + (1.0 + min_gap + rng.uniform(0, 0.3)) * direction / np.linalg.norm(
            direction
        )
        if all(np.linalg.norm(candidate - p) >= 1.0 + min_gap for p in points):
            points.append(candidate)
    return np.array(points)


def two_sphere_mobility(order: int, r: float, direction: np.ndarray) -> np.ndarray:
    model = lubrication.LubricatedMultipole(order=order)
    return model.mobility_6n(np.array([np.zeros(3), r * direction]))


def test_docstring_examples(arch):
    import tiloop.kernels.lubrication  # noqa: F401  (Taichi's banner before the doctest)

    result = doctest.testmod(lubrication, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted > 0


@pytest.mark.parametrize("order", [1, 2])
def test_kernel_matches_numpy_reference(order, arch):
    rng = np.random.default_rng(3)
    pos = random_cluster(6, rng, min_gap=1e-3)
    got = lubrication.friction_correction(pos, order)
    want = correction_reference(pos, order)
    assert got.dtype == np.float64 and got.shape == (36, 36)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    np.testing.assert_allclose(got, got.T, rtol=0, atol=1e-13 * np.abs(want).max())


@pytest.mark.parametrize("order", ORDERS)
def test_two_spheres_become_exact(order):
    """Multipole + correction of two spheres is the exact friction, any orientation."""
    rng = np.random.default_rng(order)
    model = lubrication.LubricatedMultipole(order=order)
    for r in (1.0001, 1.05, 1.5, 3.0):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        pos = np.array([[0.2, -0.1, 0.4], [0.2, -0.1, 0.4] + r * direction])
        exact = resistance.pair_friction(pos[1] - pos[0])
        np.testing.assert_allclose(model.friction(pos), exact, atol=1e-12 * np.abs(exact).max())


def test_matches_hydrolib_lubricated_rows(reference_data):
    """L = 2, r <= 1.9: friction and mobility against HYDROLIB's lub = 1 rows.

    Measured deviation, relative to the largest element: friction 5.9e-6, mobility 4.5e-6. The
    residual is HYDROLIB's own two-sphere functions (Y^B, Y^C_12 off by up to 8e-5 of
    themselves, see tests/test_resistance.py), not the multipole part.
    """
    with np.load(reference_data / "two_spheres.npz") as ref:
        r, positions, zeta, mu = ref["r"], ref["positions"], ref["zeta"], ref["mu"]
    model = lubrication.LubricatedMultipole(order=2)
    for i in np.flatnonzero(r <= 1.9):
        want_zeta = zeta[1, 1, i] / np.pi  # eta = 1 there; paper units have pi eta = 1
        want_mu = mu[1, 1, i] * np.pi
        got_zeta = model.friction(positions[i])
        got_mu = model.mobility_6n(positions[i])
        np.testing.assert_allclose(got_zeta, want_zeta, atol=1e-5 * np.abs(want_zeta).max())
        np.testing.assert_allclose(got_mu, want_mu, atol=1e-5 * np.abs(want_mu).max())


@pytest.mark.parametrize("order", ORDERS)
def test_mobility_continuous_and_smooth_in_distance(order):
    """No jump, smooth derivative: in particular none at HYDROLIB's switch-off distances.

    (HYDROLIB drops the correction at r = 2.0, 1.9, 1.5, 1.3 for L = 1..4, a jump of about 0.2 %
    of the single-sphere mobility.) Two checks on the 12 x 12 two-sphere mobility: across each
    of those distances, and over the whole range on a grid in log(gap), where the second
    differences of a smooth function shrink four-fold when the step is halved while a jump or
    a kink keeps them large.
    """
    direction = np.array([0.48, 0.6, 0.64])
    for r0 in (1.3, 1.5, 1.9, 2.0):
        below = two_sphere_mobility(order, r0 - 1e-7, direction)
        above = two_sphere_mobility(order, r0 + 1e-7, direction)
        assert np.max(np.abs(above - below)) < 1e-6  # a 0.2 % jump would be 6.7e-4
    log_gap = np.linspace(np.log(0.05), np.log(1.6), 65)  # straddles 1.3, 1.5, 1.9, 2.0
    mob = np.array([two_sphere_mobility(order, 1.0 + np.exp(u), direction) for u in log_gap])
    assert np.all(np.isfinite(mob))
    fine = np.max(np.abs(np.diff(mob, 2, axis=0)))
    coarse = np.max(np.abs(np.diff(mob[::2], 2, axis=0)))
    assert 3.0 < coarse / fine < 5.0


@pytest.mark.parametrize("order", ORDERS)
def test_correction_below_round_off_at_cutoff(order):
    """Dropping pairs beyond the cutoff changes nothing representable.

    Just inside, the true correction is below 2^-52; what is computed there is the evaluation
    noise of exact and multipole functions of size 1 (a few units in the last place).
    """
    r_cut = lubrication.cutoff(order)
    inside = lubrication.correction_scalars(np.array([0.999999 * r_cut]), order)
    assert max(abs(float(v[0])) for v in inside.values()) < 10 * lubrication.ROUND_OFF
    outside = lubrication.correction_scalars(np.array([1.000001 * r_cut]), order)
    assert all(float(v[0]) == 0.0 for v in outside.values())


@pytest.mark.parametrize("order", ORDERS)
def test_correction_decays_like_r_to_minus_2l_minus_2(order):
    """The measured decay behind the cutoff: slope -(2L + 2) of the largest scalar correction."""
    r = np.array([6.0, 12.0])
    exact = resistance.scalars(r)
    exact = np.array([exact[name] for name in resistance.NAMES])
    delta = np.max(np.abs(exact - lubrication.multipole_pair_scalars(order, r)), axis=0)
    slope = np.log(delta[1] / delta[0]) / np.log(r[1] / r[0])
    assert slope == pytest.approx(-(2 * order + 2), abs=0.1)


def test_interpolated_multipole_functions_match_direct_evaluation():
    """Chebyshev table vs the multipole method itself, off the nodes (measured <= 8e-13, L = 4)."""
    r = np.array([1.0007, 1.013, 1.2, 1.77, 3.3, 11.0, 150.0])
    for order in ORDERS:
        direct = lubrication.multipole_pair_scalars(order, r)
        exact = resistance.scalars(r)
        delta = lubrication.correction_scalars(r, order)
        for k, name in enumerate(resistance.NAMES):
            table_value = np.where(r < lubrication.cutoff(order), exact[name] - delta[name], 0.0)
            mask = r < lubrication.cutoff(order)
            np.testing.assert_allclose(table_value[mask], direct[k][mask], rtol=0, atol=5e-12)


def check_mobility(mob: np.ndarray, record_property, label: str) -> float:
    assert np.all(np.isfinite(mob)), label
    np.testing.assert_allclose(mob, mob.T, rtol=0, atol=1e-12 * np.abs(mob).max())
    eig = np.linalg.eigvalsh(mob)
    assert eig.min() > 0, label
    condition = float(eig.max() / eig.min())
    record_property(f"condition {label}", condition)
    print(f"{label}: condition number {condition:.3e}")
    return condition


@pytest.mark.parametrize("gap", [1e-2, 1e-4, 1e-6, 1e-8])
def test_bonded_beads_at_tiny_gaps(gap, record_property):
    """A bent three-bead chain with both bonds at ``gap``, highest order: SPD, finite, no NaN."""
    pos = np.array([[0.0, 0.0, 0.0], [1.0 + gap, 0.0, 0.0], [1.0 + gap, 1.0 + gap, 0.0]])
    model = lubrication.LubricatedMultipole(order=4)
    mob = model.mobility_6n(pos)
    condition = check_mobility(mob, record_property, f"chain gap {gap:g}")
    assert condition < 10.0 / gap  # the squeeze mode: mobility ~ gap, condition ~ 1/gap
    # relative velocity of beads 0 and 1 along their line of centres under equal and opposite
    # forces: the exact two-sphere value to leading order 2 gap / (3 pi eta d g1 ...) ~ gap
    f = np.zeros(18)
    f[0], f[3] = -1.0, 1.0
    u = mob @ f
    assert 0.0 < u[3] - u[0] < 10.0 * gap


def icosahedral_cluster(gap: float) -> np.ndarray:
    """A centre sphere and 12 spheres at centre distance 1 + gap on an icosahedron, (13, 3)."""
    golden = (1.0 + np.sqrt(5.0)) / 2.0
    verts = []
    for a in (-1.0, 1.0):
        for b in (-golden, golden):
            verts += [[0.0, a, b], [a, b, 0.0], [b, 0.0, a]]
    verts = np.array(verts)
    shell = verts / np.linalg.norm(verts, axis=1)[:, None] * (1.0 + gap)
    return np.vstack([np.zeros(3), shell])


@pytest.mark.parametrize("order", [4, pytest.param(multipole.MAX_ORDER, marks=pytest.mark.slow)])
def test_compact_cluster_with_many_near_contacts(order, record_property):
    """Centre sphere and an icosahedral shell at gap 1e-5 (12 near contacts)."""
    pos = icosahedral_cluster(1e-5)
    model = lubrication.LubricatedMultipole(order=order)
    mob = model.mobility_6n(pos)
    check_mobility(mob, record_property, f"icosahedral cluster gap 1e-5, L = {order}")
    # lubrication acts: under gravity the centre and each shell sphere hardly move apart or
    # together along their line of centres (relative normal velocity ~ gap)
    u = (mob[:39, :39] @ np.tile([0.0, 0.0, -1.0], 13)).reshape(13, 3)
    normal = np.einsum("ij,ij->i", u[1:] - u[0], pos[1:] / np.linalg.norm(pos[1:], axis=1)[:, None])
    assert np.all(np.isfinite(u))
    assert np.max(np.abs(normal)) < 1e-3 * np.abs(u[:, 2]).mean()


@pytest.mark.slow
def test_bonded_beads_at_the_highest_order(record_property):
    """The three-bead chain at gap 1e-8 with L = MAX_ORDER."""
    gap = 1e-8
    pos = np.array([[0.0, 0.0, 0.0], [1.0 + gap, 0.0, 0.0], [1.0 + gap, 1.0 + gap, 0.0]])
    model = lubrication.LubricatedMultipole(order=multipole.MAX_ORDER)
    check_mobility(model.mobility_6n(pos), record_property, f"chain gap 1e-8, L = {model.order}")


def test_bad_input_raises():
    with pytest.raises(ValueError, match="touch or overlap"):
        lubrication.friction_correction([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]], 2)
    with pytest.raises(ValueError, match="order"):
        lubrication.friction_correction([[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]], 0)
    with pytest.raises(ValueError, match="order must be an integer in 1..6, got 2.0"):
        lubrication.friction_correction([[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]], 2.0)
    single = lubrication.friction_correction([[0.0, 0.0, 0.0]], 2)
    assert single.shape == (6, 6) and not single.any()


def test_finite_range_cuts_the_correction_off_abruptly():
    """``lubrication_range`` (the switch-off of some multipole codes): pairs closer than it get
    the continuous correction unchanged, pairs beyond it none, so the two-sphere mobility
    jumps there; the scene takes it only with lubrication, the model records it."""
    import tiloop
    from tiloop.model import scene

    chain = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.8], [0.0, 1.2, 3.4]])  # r = 1.8, 2.0, 3.4
    full = lubrication.friction_correction(chain, 2)
    cut = lubrication.friction_correction(chain, 2, reach=1.9)
    near = lubrication.friction_correction(chain[:2], 2)
    # only the pair (0, 1) is inside 1.9 d: its blocks are those of the isolated pair
    index = np.r_[0:6, 9:12, 12:15]  # U_0, U_1, W_0, W_1
    np.testing.assert_array_equal(cut[np.ix_(index, index)], near)
    assert np.abs(full - cut).max() > 1e-4 * np.abs(full).max()
    assert np.count_nonzero(np.abs(cut) > 0) == np.count_nonzero(np.abs(near) > 0)

    model = tiloop.mobility("multipole", order=2, lubrication=True, lubrication_range=1.9)
    assert model.settings()["lubrication_range"] == 1.9
    direction = np.array([0.48, 0.6, 0.64])
    jump = model.matrix(np.array([[0.0, 0.0, 0.0], 1.9000001 * direction]))
    jump -= model.matrix(np.array([[0.0, 0.0, 0.0], 1.8999999 * direction]))
    assert np.abs(jump).max() > 1e-4  # continuous it would be ~1e-8

    with pytest.raises(ValueError, match="needs lubrication"):
        tiloop.mobility("multipole", order=2, lubrication=False, lubrication_range=1.9)
    base = "[fibre]\nbeads = 6\nB = 100\n[run]\nt_end = 1.0\n[hydrodynamics]\n"
    with pytest.raises(scene.SceneError, match="> 1 d"):
        scene.loads(base + 'model = "multipole"\nlubrication_range = 0.9\n')
    with pytest.raises(scene.SceneError, match="lubrication_range"):
        scene.loads(base + 'model = "rpy"\nlubrication_range = 1.9\n')
    assert scene.loads(base + 'model = "multipole"\nlubrication_range = 1.9\n')
