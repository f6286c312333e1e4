"""Lubricated contacts: the mobility's configuration derivative and the rough-contact force.

Near contact the Jacobian of the right-hand side ``mu(r) F(r)`` is not ``mu dF/dr``: the
lubrication friction of a close pair changes on the scale of its gap, and ``(d mu / d r) . F``
(:meth:`tiloop.model.hydro.Mobility.close_pair_derivative`) takes over. These tests compare
``mu dF/dr + C`` with central finite differences of the full right-hand side, for two spheres
pushed together and for a folding loop near self-contact (``tests/data``); errors are stated
relative to the largest entry of the finite-difference Jacobian. Then the rough-contact force,
its domain margins and its stiffness in the integrator's Jacobian, and the cost of integrating
a loop held folded by lasting contact.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import reference_forces as ref

from tiloop.model import forces as F
from tiloop.model import scene as scenes
from tiloop.model.hydro import lubrication, mobility, resistance
from tiloop.model.system import build

DATA = Path(__file__).parent / "data"
CASE = DATA / "self_contact_B34843.toml"
AXIS = np.array([0.6, 0.0, 0.8])
"""Line of centres of the two-sphere tests: tilted, so gravity has a tangential component."""


def relative_error(approx: np.ndarray, exact: np.ndarray) -> float:
    """Largest entry of the difference over the largest entry of ``exact``."""
    return float(np.abs(approx - exact).max() / np.abs(exact).max())


def fd_jacobian(rhs, r: np.ndarray, h: float) -> np.ndarray:
    """Central-difference Jacobian (3N, 3N) of ``rhs(r) -> (3N,)`` at ``r`` (N, 3)."""
    n3 = r.size
    out = np.zeros((n3, n3))
    for k in range(n3):
        step = np.zeros(n3)
        step[k] = h
        step = step.reshape(r.shape)
        out[:, k] = (rhs(r + step) - rhs(r - step)) / (2 * h)
    return out


# The two-sphere functions and the pair block


@pytest.mark.parametrize("r", [1 + 1e-6, 1.01, 1.5, 3.0, 10.0])
def test_exact_function_derivatives_match_differences(r):
    h = 1e-4 * (r - 1)
    slopes = resistance.derivatives(r)
    up, down = resistance.scalars(r + h), resistance.scalars(r - h)
    numeric = {name: (up[name] - down[name]) / (2 * h) for name in resistance.NAMES}
    scale = max(abs(v) for v in numeric.values())
    for name in resistance.NAMES:
        assert abs(slopes[name] - numeric[name]) < 1e-6 * scale, name


@pytest.mark.parametrize("r", [1 + 1e-6, 1.01, 1.5, 3.0])
def test_correction_derivatives_match_differences(r):
    h = 1e-4 * (r - 1)
    slopes = lubrication.correction_derivatives([r], 2)
    up = lubrication.correction_scalars([r + h], 2)
    down = lubrication.correction_scalars([r - h], 2)
    numeric = {name: (up[name] - down[name]) / (2 * h) for name in resistance.NAMES}
    scale = max(abs(float(v[0])) for v in numeric.values())
    for name in resistance.NAMES:
        assert abs(slopes[name][0] - numeric[name][0]) < 1e-6 * scale, name


@pytest.mark.parametrize("gap", [1e-6, 3e-3, 0.4])
def test_pair_correction_is_the_kernel_block_and_its_derivative(gap):
    direction = np.array([0.3, -0.2, 0.9])
    vec = (1 + gap) * direction / np.linalg.norm(direction)
    block, derivative = lubrication.pair_correction([vec], 2)
    kernel = lubrication.friction_correction(np.array([np.zeros(3), vec]), 2)
    np.testing.assert_allclose(block[0], kernel, atol=1e-13 * np.abs(kernel).max())
    h = 1e-4 * gap
    numeric = np.stack(
        [
            (
                lubrication.pair_correction([vec + h * e], 2)[0][0]
                - lubrication.pair_correction([vec - h * e], 2)[0][0]
            )
            / (2 * h)
            for e in np.eye(3)
        ]
    )
    assert relative_error(derivative[0], numeric) < 1e-6


# Mobility.close_pair_derivative: the contract


@pytest.mark.parametrize(
    ("model", "options"),
    [("free-draining", {}), ("rpy", {}), ("multipole", {"order": 2, "lubrication": False})],
)
def test_models_without_lubrication_neglect_the_derivative(model, options):
    r = np.array([np.zeros(3), 1.001 * AXIS])
    assert mobility(model, **options).close_pair_derivative(r, -np.ones((2, 3))) is None


def test_no_close_pair_means_no_term_and_no_evaluation():
    model = mobility("multipole", order=2, lubrication=True)
    r = np.array([np.zeros(3), (1 + 2 * lubrication.CLOSE_GAP) * AXIS])
    assert model.close_pair_derivative(r, -np.ones((2, 3))) is None
    assert model.evaluations == 0


def test_close_pair_derivative_evaluates_the_mobility_once_for_matrix_too():
    model = mobility("multipole", order=2, lubrication=True)
    r = np.array([np.zeros(3), 1.001 * AXIS])
    c = model.close_pair_derivative(r, -np.ones((2, 3)))
    assert c.shape == (6, 6) and c.dtype == np.float64
    model.matrix(r)
    assert model.evaluations == 1


def test_close_pair_derivative_takes_only_the_pairs_asked_for():
    model = mobility("multipole", order=2, lubrication=True)
    r = np.array([np.zeros(3), 1.001 * AXIS, 2.002 * AXIS])  # two close pairs: 0-1, 1-2
    f = -np.ones((3, 3))
    both = model.close_pair_derivative(r, f)
    one = model.close_pair_derivative(r, f, pairs=[[0, 1]])
    other = model.close_pair_derivative(r, f, pairs=[[1, 2]])
    np.testing.assert_allclose(one + other, both, rtol=0, atol=1e-12 * np.abs(both).max())
    assert np.abs(one - both).max() > 1e-3 * np.abs(both).max()
    assert model.close_pair_derivative(r, f, pairs=np.zeros((0, 2), dtype=int)) is None
    with pytest.raises(ValueError, match="pairs must name beads"):
        model.close_pair_derivative(r, f, pairs=[[0, 3]])


def test_close_pair_derivative_rejects_forces_of_another_shape():
    model = mobility("multipole", order=2, lubrication=True)
    with pytest.raises(ValueError, match="forces must have shape"):
        model.close_pair_derivative(np.array([np.zeros(3), 1.001 * AXIS]), np.ones(6))


# Two spheres pushed together


def two_sphere_system():
    """Two lubricated spheres pulled together by a spring of rest length 0.5 under gravity."""
    forces = [F.HarmonicStretching(2, False, 1.0, 0.5), F.Gravity(2)]
    model = mobility("multipole", order=2, lubrication=True)

    def total(r):
        return sum(f.forces(r) for f in forces)

    def force_jacobian(r):
        return sum(f.jacobian(r) for f in forces)

    def rhs(r):
        return model.velocities(r, total(r)).ravel()

    return model, total, force_jacobian, rhs


# Largest error of mu dF/dr + C relative to the largest entry, per gap: the term leaves out the
# derivative of the smooth multipole friction, which is of order one while the singular part
# grows like 1/gap (the tangential friction's log); below 1e-6 the rest is difference noise.
TWO_SPHERE_TOLERANCE = {1e-2: 0.35, 1e-4: 0.07, 1e-6: 3e-3, 1e-8: 3e-3}


@pytest.mark.parametrize("gap", sorted(TWO_SPHERE_TOLERANCE, reverse=True))
def test_two_spheres_pushed_together_jacobian(gap):
    model, total, force_jacobian, rhs = two_sphere_system()
    r = np.array([np.zeros(3), (1 + gap) * AXIS])
    numeric = fd_jacobian(rhs, r, 1e-2 * gap)
    without = model.matrix(r) @ force_jacobian(r)
    with_c = without + model.close_pair_derivative(r, total(r))
    assert relative_error(with_c, numeric) < TWO_SPHERE_TOLERANCE[gap]
    assert relative_error(without, numeric) > 0.9  # mu dF/dr alone misses it entirely


@pytest.mark.parametrize("gap", [1e-4, 1e-6, 1e-8])
def test_pushed_pair_closes_exponentially_at_rate_8p_over_3(gap):
    """With lubrication alone a pair pressed with P closes as h' = -(8 P / 3) h near contact
    (squeeze friction 3 pi eta a^2 / (2 h) each way): no contact in finite time."""
    model, total, _, rhs = two_sphere_system()
    r = np.array([np.zeros(3), (1 + gap) * AXIS])
    push = 1.0 * (np.linalg.norm(r[1] - r[0]) - 0.5)  # the spring's tension P
    v = rhs(r).reshape(2, 3)
    rate = (v[1] - v[0]) @ AXIS / gap
    assert rate == pytest.approx(-8 * push / 3, rel=10 * gap * np.log(1 / gap) + 1e-6)


# A folding loop near self-contact


def near_contact_states() -> tuple[np.ndarray, np.ndarray]:
    with np.load(DATA / "self_contact_B34843_near.npz") as data:
        return data["times"], data["positions"]


def loop_check(index: int) -> tuple[float, float, float]:
    """Gap of beads 11-33 and errors of mu dF/dr + C and of mu dF/dr alone at one state."""
    system = build(scenes.load(CASE))
    _, states = near_contact_states()
    r = states[index]
    gap = float(np.linalg.norm(r[33] - r[11]) - 1.0)

    def rhs(x):
        return system.mobility.velocities(x, system.total_forces(x)).ravel()

    numeric = fd_jacobian(rhs, r, 1e-2 * gap)
    c = system.mobility.close_pair_derivative(r, system.total_forces(r))
    without = system.mobility.matrix(r) @ system.total_jacobian(r)
    return gap, relative_error(without + c, numeric), relative_error(without, numeric)


def test_folding_loop_at_gap_1e_6_jacobian():
    """Beads 11 and 33 at 1.1e-6 d: mu dF/dr alone is off by all of the largest entry (measured
    0.997); with C the rest is the smooth multipole derivative (measured 1.0e-3)."""
    gap, with_c, without = loop_check(1)
    assert gap < 2e-6
    assert with_c < 5e-3
    assert without > 0.9


@pytest.mark.slow
def test_folding_loop_at_gap_7e_3_jacobian():
    """At 7.5e-3 d the bonds' stiffness still dominates: errors measured 0.039 without C and
    0.006 with it."""
    gap, with_c, without = loop_check(0)
    assert 5e-3 < gap < 1e-2
    assert with_c < 0.015 < without


# The rough-contact force

N = 10
STRENGTH, REACH = 2.0, 0.05


def folded_chain(seed: int = 4) -> np.ndarray:
    """A chain of 10 folded into a hairpin: non-bonded neighbours across the fold at gaps
    about 0.02 d (inside the contact range), shape (10, 3) [d]."""
    x = 1.01 * np.arange(N // 2)
    arm = np.stack([x, np.zeros(N // 2), np.zeros(N // 2)], axis=1)
    other = np.stack([x[::-1], np.full(N // 2, 1.02), np.zeros(N // 2)], axis=1)
    r = np.concatenate([arm, other])
    return r + np.random.default_rng(seed).normal(scale=0.002, size=r.shape)


def contact_energy_reference(r: np.ndarray, closed: bool) -> float:
    total = 0.0
    for i, j in F.non_bonded(len(r), closed):
        h = np.linalg.norm(r[j] - r[i]) - 1.0
        if h < REACH:
            total += STRENGTH * (REACH**2 / h - 2 * REACH * np.log(REACH / h) - h)
    return total


@pytest.mark.parametrize("closed", [False, True])
def test_contact_energy_forces_jacobian(closed, arch):
    r = folded_chain()
    force = F.Contact(N, closed, STRENGTH, REACH)
    gaps = [np.linalg.norm(r[j] - r[i]) - 1 for i, j in F.non_bonded(N, closed)]
    assert sum(g < REACH for g in gaps) >= 3  # the check is not vacuous
    assert force.energy(r) == pytest.approx(contact_energy_reference(r, closed), rel=1e-12)
    expected = -ref.numerical_gradient(lambda x: contact_energy_reference(x, closed), r, h=1e-7)
    np.testing.assert_allclose(force.forces(r), expected, atol=2e-6 * np.abs(expected).max())
    jac = force.jacobian(r)
    np.testing.assert_allclose(jac, jac.T, atol=1e-9 * np.abs(jac).max())
    h = 1e-6
    numeric = np.zeros_like(jac)
    for k in range(3 * N):
        step = np.zeros(3 * N)
        step[k] = h
        step = step.reshape(N, 3)
        numeric[:, k] = ((force.forces(r + step) - force.forces(r - step)) / (2 * h)).ravel()
    np.testing.assert_allclose(jac, numeric, atol=1e-5 * np.abs(jac).max())


@pytest.mark.parametrize("push", [0.1, 1.0, 10.0])
def test_contact_balances_a_push_at_the_closed_form_gap(push):
    """F0 (delta / h - 1)^2 = P at h = delta / (1 + sqrt(P / F0)): the pair stops there."""
    gap = REACH / (1 + np.sqrt(push / STRENGTH))
    r = np.array([np.zeros(3), [5.0, 0, 0], (1 + gap) * AXIS, [5.0, 0, 1.5]])
    f = F.Contact(4, False, STRENGTH, REACH).forces(r)  # non-bonded: (0, 2), (0, 3), (1, 3)
    assert f[2] @ AXIS == pytest.approx(push, rel=1e-12)
    np.testing.assert_allclose(f[0], -f[2], rtol=1e-14)


def test_contact_is_zero_with_zero_slope_at_its_range():
    force = F.Contact(3, False, STRENGTH, REACH)
    for gap in (REACH, REACH * (1 + 1e-9)):
        r = np.array([np.zeros(3), [0.0, 0.0, 5.0], (1 + gap) * AXIS])
        assert force.energy(r) == pytest.approx(0.0, abs=1e-15)
        assert np.abs(force.forces(r)).max() < 1e-15
    r = np.array([np.zeros(3), [0.0, 0.0, 5.0], (1 + REACH * (1 - 1e-6)) * AXIS])
    assert np.abs(force.jacobian(r)).max() < 1e-4 * STRENGTH / REACH


def test_contact_overlap_is_an_error_naming_the_beads():
    force = F.Contact(3, False, STRENGTH, REACH)
    r = np.array([np.zeros(3), [0.0, 0.0, 5.0], 0.999 * AXIS])
    with pytest.raises(ValueError, match="beads 0 and 2 touch or overlap"):
        force.forces(r)
    assert force.energy(r) == np.inf


def test_scene_contact_keys_build_the_force():
    text = CASE.read_text().replace(
        "gravity = true", "gravity = true\ncontact = true\ncontact_range = 0.002"
    )
    scene = scenes.loads(text, source=CASE)
    assert scene.effects.contact_strength == 1.0 and scene.effects.contact_range == 0.002
    contact = [f for f in build(scene).forces if f.name == "contact"]
    assert len(contact) == 1 and contact[0].settings()["reach"] == 0.002
    assert not any(f.name == "contact" for f in build(scenes.load(CASE)).forces)


@pytest.mark.parametrize(
    ("extra", "key"),
    [
        ("contact_range = 0.01", "effects.contact_range"),
        ("contact = true\ncontact_range = 0.7", "effects.contact_range"),
        ("contact = true\ncontact_strength = -1.0", "effects.contact_strength"),
    ],
)
def test_scene_contact_errors_name_the_key(extra, key):
    text = CASE.read_text().replace("gravity = true", f"gravity = true\n{extra}")
    with pytest.raises(scenes.SceneError, match=key):
        scenes.loads(text, source=CASE)


# Running through a contact


def contact_run(tmp_path: Path, t_end: float, extra: str = ""):
    """The self-contact case from its start frame, optionally with a contact model."""
    from tiloop.io.trajectory import read
    from tiloop.run import runner

    text = CASE.read_text().replace(
        'file = "self_contact_B34843_start.h5"', f'file = "{DATA / "self_contact_B34843_start.h5"}"'
    )
    text = text.replace("t_end = 100.0", f"t_end = {t_end}")
    text = text.replace("[effects]", "[effects]\n" + extra)
    scene = tmp_path / "case.toml"
    scene.write_text(text)
    result = runner.run_file(scene, tmp_path / "case.h5")
    return result, read(tmp_path / "case.h5")


def smallest_gap(positions: np.ndarray) -> float:
    """Smallest surface gap [d] of non-bonded beads over frames (F, N, 3) of a closed loop."""
    pairs = F.non_bonded(positions.shape[1], True)
    d = np.linalg.norm(positions[:, pairs[:, 1]] - positions[:, pairs[:, 0]], axis=2)
    return float(d.min() - 1.0)


@pytest.mark.slow
def test_lubrication_alone_stops_at_the_gap_floor_with_a_message(tmp_path):
    """The paper's model has no floor: pressed pairs close to gaps of 1e-9 .. 1e-6 d, and one
    falls further until the positions cannot resolve it; the run says so instead of crawling or
    overlapping. Which pair and when depends on the last bits of the dense solves (the gaps
    pass through 1e-9 d), so the stop is bracketed, not pinned."""
    result, traj = contact_run(tmp_path, 150.0)
    assert not result.success
    assert "closed to a gap" in result.message and "contact = true" in result.message
    assert 50.0 < result.t < 150.0  # measured 72.6 (beads 12 and 32) and 92.5 (11 and 32)
    assert result.statistics["mobility_evaluations"] < 5000  # measured 1590 and 2561
    assert smallest_gap(traj.positions) > 0.0


@pytest.mark.slow
def test_contact_model_runs_through_the_contact(tmp_path):
    result, traj = contact_run(tmp_path, 100.0, "contact = true\ncontact_range = 1e-3")
    assert result.success, result.message
    assert result.statistics["mobility_evaluations"] < 800  # measured 330
    gap = smallest_gap(traj.positions)
    assert 0.0 < gap < 1e-3  # the pair came into the contact model's range and stayed apart


# Lasting contact: what the integrator takes into account and what it costs


def folded_system(closed: bool = True):
    """The folded chain of :func:`folded_chain` with FENE bonds (range (1, 1.1) d: the fold's
    turn is 1.02 d long), bending and the contact force, RPY hydrodynamics."""
    forces = [
        F.FENE(N, closed, k=20.0, l0=1.05),
        F.HarmonicBending(N, closed, A=1.0, l0=1.05),
        F.Gravity(N),
        F.Contact(N, closed, STRENGTH, REACH),
    ]
    from tiloop.model.system import System

    return System(N, closed, forces, mobility("rpy"))


def test_margins_are_the_distances_to_the_edges_of_the_domains():
    r = folded_chain()
    system = folded_system(closed=False)
    fene, _, gravity, contact = system.forces
    lengths = np.linalg.norm(np.diff(r, axis=0), axis=1)
    np.testing.assert_allclose(fene.margins(r), np.minimum(lengths - 1, 1.1 - lengths), rtol=1e-13)
    gaps = [np.linalg.norm(r[j] - r[i]) - 1 for i, j in F.non_bonded(N, False)]
    np.testing.assert_allclose(contact.margins(r), gaps, rtol=1e-14)
    assert gravity.margins(r) is None
    margins = system.margins(r.ravel())
    assert margins.shape == (N - 1 + len(gaps),) and margins.dtype == np.float64
    assert system.contact_range == REACH and contact.contact_range == REACH
    assert fene.contact_range == 0.0


def test_contact_stiffness_is_in_the_integrators_jacobian():
    """The step's Jacobian ``mu_p dF/dr`` (frozen mobility, :meth:`System.frozen_jacobian`) is
    the derivative of its right-hand side with the pairs inside the contact range: the contact
    force's Hessian, its largest part, is in it."""
    system = folded_system()
    r = folded_chain()
    y = r.ravel()
    frozen = system.freeze(0.0, y)
    jac = system.frozen_jacobian(0.0, y, frozen)
    h = 1e-7
    numeric = np.zeros_like(jac)
    for k in range(len(y)):
        step = np.zeros_like(y)
        step[k] = h
        up, down = (
            system.frozen_rhs(0.0, y + step, frozen),
            system.frozen_rhs(0.0, y - step, frozen),
        )
        numeric[:, k] = (up - down) / (2 * h)
    assert relative_error(jac, numeric) < 1e-6
    without = [f for f in system.forces if f.name != "contact"]
    rest = system.mobility.matrix(r) @ F.total_jacobian(without, r)
    assert relative_error(rest, numeric) > 0.5  # the contact force's stiffness dominates


def test_contact_step_starts_and_iterates_inside_the_domains():
    """A Newton increment (or a predictor) that would press a pair into overlap is shortened so
    that every gap keeps at least MARGIN_SHRINK of itself."""
    from tiloop.dynamics import integrate as I

    system = folded_system()
    r = folded_chain()
    frame = I.MovingFrame.at(system, 0.0, r.ravel())
    solver = I.StepwiseBDF(system, frame, 0.0, frame.local(r.ravel()), 1.0, 1e-5, 1e-6)
    z = solver.y
    i, j = 1, 8  # across the fold, about 0.02 d apart
    push = np.zeros_like(z).reshape(N, 3)
    push[j] = -(r[j] - r[i])  # would move bead j through bead i
    fraction = solver._inside(z, push.ravel())
    assert 0.0 < fraction < 1.0
    before, after = system.margins(z), system.margins(z + fraction * push.ravel())
    assert np.all(after >= I.MARGIN_SHRINK * before)
    assert solver._inside(z, 1e-9 * push.ravel()) == 1.0


def fold_run(span: float):
    """The variant without lubrication (multipole L = 2, contact 1 G/N and 1e-4 d) from its fold
    state (``tests/data/fold_nolub_B34843.json``) for ``span`` time units."""
    from tiloop.dynamics.integrate import State, frame_times, integrate
    from tiloop.io.state import load_state
    from tiloop.model.methods import Integrator

    state = load_state(DATA / "fold_nolub_B34843.json")
    scene = scenes.loads(state["scene"])
    system = build(scene)
    t0 = float(state["t"])
    times = t0 + frame_times(span, 1.0)
    frames = []
    result = integrate(
        system,
        Integrator("auto", scene.run.rtol, scene.run.atol, len(times)),
        State(t0, np.asarray(state["positions"], dtype=np.float64).ravel(), None, 1, {}),
        times,
        lambda t, positions, checkpoint: frames.append(positions),
    )
    return result, np.concatenate(frames)


def test_lasting_contact_without_lubrication_has_a_step_budget():
    """The loop folded and held by lasting contact (8 pairs within the 1e-4 d range, pairs
    arriving at 0.03 .. 0.06 d / tau_b): 3 time units took 131 steps and 245 step attempts (one
    mobility evaluation each) when the contact force's stiffness made the Newton iteration fail
    from predictors a few 1e-5 d off (88 failures in 2 time units); measured now 53 steps and 56
    evaluations."""
    result, frames = fold_run(3.0)
    assert result.success, result.message
    stats = result.statistics
    assert stats["steps"] <= 80
    assert stats["mobility_evaluations"] <= 90
    assert stats["newton_failures"] <= 10 and stats["gap_rejections"] <= 10
    assert 0.0 < smallest_gap(frames) < 1e-4  # still in contact, and apart
