"""Exact derivatives of the motion: the mobility's configuration derivative ``C = (d mu / d r) . F``
for every model (free-draining, RPY in closed form, checked also against a closed form written
independently here; the multipole model of every order, with and without lubrication, with a
lubrication range and with beads held from rotating), against fourth-order differences; the
directional derivative; Newton's quadratic convergence on the exact Jacobian."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import DATA, REPO

from tiloop.dynamics import equilibrium, jacobian
from tiloop.model.fibre import ring
from tiloop.model.hydro import mobility
from tiloop.model.scene import parse
from tiloop.model.system import build

STATES = DATA / "paper_states"


def _system(model: str = "rpy", b: float = 5000.0, n: int = 36, **hydro):
    scene = parse(
        {
            "fibre": {"beads": n, "B": b},
            "hydrodynamics": {"model": model, **hydro},
            "run": {"t_end": 1.0},
        }
    )
    return build(scene)


def _state(name: str) -> np.ndarray:
    r = np.array(json.loads((STATES / f"{name}.json").read_text())["positions"])
    return r - r.mean(axis=0)


def rpy_derivative_by_indices(r: np.ndarray, f: np.ndarray) -> np.ndarray:
    """``C`` of RPY written from ``mu_ij,ac = a(s) delta_ac + b(s) u_a u_c`` index by index:
    ``d mu_ij,ac / d R_b = a' u_b delta_ac + b' u_b u_a u_c + (b / s) (delta_ab u_c + u_a
    delta_cb - 2 u_a u_b u_c)``, ``R = r_j - r_i``, contracted with ``f_jc``."""
    n = len(r)
    c = np.zeros((3 * n, 3 * n))
    eye = np.eye(3)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            big_r = r[j] - r[i]
            s = float(np.linalg.norm(big_r))
            u = big_r / s
            if s >= 1.0:
                a1 = -1.0 / (8 * s**2) - 3.0 / (48 * s**4)
                b0 = (1.0 - 1.0 / (2 * s**2)) / (8 * s)
                b1 = -1.0 / (8 * s**2) + 3.0 / (16 * s**4)
            else:
                a1, b0, b1 = -9.0 / 48.0, s / 16.0, 1.0 / 16.0
            d = (
                a1 * np.einsum("b,ac->acb", u, eye)
                + b1 * np.einsum("b,a,c->acb", u, u, u)
                + (b0 / s)
                * (
                    np.einsum("ab,c->acb", eye, u)
                    + np.einsum("a,cb->acb", u, eye)
                    - 2 * np.einsum("a,b,c->acb", u, u, u)
                )
            )
            g = np.einsum("acb,c->ab", d, f[j])
            c[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] += g
            c[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] -= g
    return c


def _configurations() -> dict[str, np.ndarray]:
    close = np.array([[0.0, 0.0, 0.0], [1.0001, 0.0, 0.0], [0.4, 1.3, 0.2]])
    overlapping = np.array([[0.0, 0.0, 0.0], [0.6, 0.5, 0.3], [2.1, -0.4, 0.9]])
    return {
        "tilted": _state("flat_B013501"),
        "vertical": _state("flat_B005000"),
        "frozen_rotating": _state("flat_B022497"),
        "gap_1e-4": close,
        "overlapping": overlapping,
    }


CONFIGURATIONS = _configurations()


@pytest.mark.parametrize("name", sorted(CONFIGURATIONS))
def test_rpy_derivative_is_the_fourth_order_differences(name):
    r = CONFIGURATIONS[name]
    system = _system(n=len(r))
    f = system.total_forces(r) if len(r) == 36 else np.random.default_rng(5).normal(size=r.shape)
    exact = jacobian.exact_derivative(system, r, f)
    step = 1e-4 if name == "overlapping" else None  # the default follows a (positive) gap
    differenced, _, _ = jacobian.mobility_derivative(
        system, r, f, step=step, check=False, extrapolate=True
    )
    scale = np.abs(exact).max()
    assert np.abs(exact - differenced).max() <= 1e-7 * scale, (
        f"{name}: {np.abs(exact - differenced).max() / scale:.3g} of the largest entry"
    )


@pytest.mark.parametrize("name", sorted(CONFIGURATIONS))
def test_rpy_derivative_is_the_closed_form_written_by_indices(name):
    r = CONFIGURATIONS[name]
    f = np.random.default_rng(7).standard_normal(r.shape)
    exact = mobility("rpy").configuration_derivative(r, f)
    reference = rpy_derivative_by_indices(r, f)
    assert np.abs(exact - reference).max() <= 1e-12 * np.abs(reference).max()


def test_directional_derivative_is_c_times_the_displacement():
    r = CONFIGURATIONS["tilted"]
    rng = np.random.default_rng(3)
    f, dr = rng.standard_normal(r.shape), rng.standard_normal(r.shape)
    model = mobility("rpy")
    c = model.configuration_derivative(r, f)
    np.testing.assert_allclose(
        model.linearization(r, f).jvp(dr, np.zeros_like(f)).ravel(),
        c @ dr.ravel(),
        rtol=0,
        atol=1e-14,
    )
    # and the velocity's own change along dr, to second order in the step
    h = 1e-5
    change = (model.velocities(r + h * dr, f) - model.velocities(r - h * dr, f)) / (2 * h)
    assert np.abs(change.ravel() - c @ dr.ravel()).max() < 1e-8 * np.abs(change).max()


def test_free_draining_has_a_zero_derivative():
    r = ring(3, 1.01)
    assert not np.any(mobility("free-draining").configuration_derivative(r, -np.ones_like(r)))


def test_every_model_says_it_has_an_exact_derivative():
    from tiloop.model.hydro import Mobility

    for model in (mobility("free-draining"), mobility("rpy"), mobility("multipole", order=2)):
        assert model.exact_derivative

    class Plain(Mobility):  # a model without the hook is differenced
        def _matrix(self, r):
            return np.eye(r.size) / 3.0

    assert not Plain().exact_derivative
    assert Plain().configuration_derivative(ring(3, 1.01), -np.ones((3, 3))) is None


MULTIPOLE = {
    "L1+lub": {"order": 1},
    "L2": {"order": 2, "lubrication": False},
    "L2+lub": {"order": 2},
    "L2+lub-range1.9": {"order": 2, "lubrication_range": 1.9},
    "L2+lub-held": {"order": 2, "rotation": False},
    "L2-held": {"order": 2, "lubrication": False, "rotation": False},
    "L3": {"order": 3, "lubrication": False},
    "L3+lub": {"order": 3},
}
"""Every variant of the multipole model: orders, with and without lubrication, a finite
lubrication range, beads held from rotating."""


def _wavy(n: int = 8) -> np.ndarray:
    """A bent, tilted ring of ``n`` beads with one pair 1e-4 d from contact."""
    r = ring(n, 1.01)
    r[:, 2] += 0.3 * np.cos(2 * np.arange(n) * 2 * np.pi / n)
    r[n // 2] = r[0] + (r[n // 2] - r[0]) / np.linalg.norm(r[n // 2] - r[0]) * 1.0001
    return r - r.mean(axis=0)


def _check_multipole(r: np.ndarray, options: dict, rng_seed: int = 1) -> float:
    """Largest difference of the exact ``C`` from fourth-order differences, relative to its
    largest entry."""
    model = mobility("multipole", **options)
    f = np.tile([0.0, 0.0, -1.0], (len(r), 1))
    f += 0.2 * np.random.default_rng(rng_seed).standard_normal(r.shape)
    exact = model.configuration_derivative(r, f)

    class Only:  # the system the differences take: the model and fixed forces
        mobility = model

    differenced, _, _ = jacobian.mobility_derivative(Only, r, f, check=False, extrapolate=True)
    return float(np.abs(exact - differenced).max() / np.abs(exact).max())


@pytest.mark.parametrize("name", sorted(MULTIPOLE))
def test_multipole_derivative_is_the_fourth_order_differences(name):
    """On a bent ring of 8 beads with a pair 1e-4 d from contact."""
    assert _check_multipole(_wavy(), MULTIPOLE[name]) <= 1e-7


@pytest.mark.parametrize(
    "state",
    [
        pytest.param("flat_B013501", marks=pytest.mark.slow),
        pytest.param("flat_B005000", marks=pytest.mark.slow),
        pytest.param("flat_B022497", marks=pytest.mark.slow),
    ],
)
def test_multipole_derivative_at_the_papers_states(state):
    """L = 2 + lubrication, N = 36, at the tilted, vertical and frozen rotating states."""
    assert _check_multipole(_state(state), MULTIPOLE["L2+lub"]) <= 1e-7


@pytest.mark.slow
@pytest.mark.parametrize("name", ["L2", "L3", "L3+lub"])
@pytest.mark.parametrize("state", ["flat_B013501", "flat_B005000", "flat_B022497"])
def test_multipole_derivative_at_the_papers_states_every_order(name, state):
    assert _check_multipole(_state(state), MULTIPOLE[name]) <= 1e-7


def test_multipole_pair_block_gradients_are_the_kernels_blocks_differenced():
    from tiloop.kernels import multipole as kernel
    from tiloop.model.hydro.derivative import block_gradients
    from tiloop.model.hydro.multipole import tables

    tab = tables(3)
    rng = np.random.default_rng(4)
    d = rng.standard_normal((4, 3))
    d *= rng.uniform(1.0001, 5.0, (4, 1)) / np.linalg.norm(d, axis=1)[:, None]
    grads = block_gradients(d, tab)

    def block(x):
        return kernel.galerkin_matrix(np.array([x, [0.0, 0.0, 0.0]]), tab)[: tab.size, tab.size :]

    h = 1e-6
    for p in range(len(d)):
        for c in range(3):
            e = h * np.eye(3)[c]
            differenced = (block(d[p] + e) - block(d[p] - e)) / (2 * h)
            scale = np.abs(grads[p, c]).max()
            assert np.abs(differenced - grads[p, c]).max() < 1e-7 * scale


# --- the linearization and its directional derivative -------------------------------------

JVP_MODELS = {
    "rpy": ("rpy", {}),
    "L2": ("multipole", {"order": 2, "lubrication": False}),
    "L2+lub": ("multipole", {"order": 2}),
    "L3": ("multipole", {"order": 3, "lubrication": False}),
}
"""The models whose JVP is checked at the paper's tilted state and at a near-contact pair."""


def _jvp_gap(model, r: np.ndarray, seed: int = 11) -> float:
    """Largest difference of ``jvp(dr, dF)`` from ``C dr + mu dF`` with ``C`` formed, over the
    largest entry of either term, for random forces, ``dr`` and ``dF``."""
    rng = np.random.default_rng(seed)
    f, dr, df = (rng.standard_normal(r.shape) for _ in range(3))
    linear = model.linearization(r, f)
    moved = linear.derivative() @ dr.ravel()
    pushed = linear.matrix @ df.ravel()
    got = linear.jvp(dr, df).ravel()
    scale = max(np.abs(moved).max(), np.abs(pushed).max())
    return float(np.abs(got - moved - pushed).max() / scale)


@pytest.mark.parametrize("where", ["tilted", "gap_1e-4"])
@pytest.mark.parametrize("name", sorted(JVP_MODELS))
def test_jvp_is_c_times_the_displacement_plus_mu_times_the_force_change(name, where):
    """The matrix-free JVP equals ``C dr + mu dF`` to rounding at the tilted state (N = 36) and
    at a pair 1e-4 d from contact."""
    model, options = JVP_MODELS[name]
    assert _jvp_gap(mobility(model, **options), CONFIGURATIONS[where]) <= 1e-12


@pytest.mark.parametrize("name", sorted(MULTIPOLE))
def test_multipole_jvp_of_every_variant(name):
    """Every multipole variant (held beads, a lubrication range) on the bent ring with a pair
    1e-4 d from contact."""
    assert _jvp_gap(mobility("multipole", **MULTIPOLE[name]), _wavy()) <= 1e-12


@pytest.mark.parametrize("name", ["rpy", "L2", "L2+lub", "L2+lub-held"])
def test_linearization_is_one_evaluation_and_its_matrix_is_the_mobility(name):
    """The linearization evaluates the mobility once, its matrix is that of ``matrix()`` bit for
    bit, and ``matrix()`` at the same positions is then a cache hit."""
    model, options = ("rpy", {}) if name == "rpy" else ("multipole", MULTIPOLE[name])
    r = _wavy()
    f = np.random.default_rng(2).standard_normal(r.shape)
    fresh = mobility(model, **options)
    linear = fresh.linearization(r, f)
    assert fresh.evaluations == 1
    assert fresh.matrix(r) is linear.matrix and fresh.evaluations == 1
    assert np.array_equal(linear.matrix, mobility(model, **options).matrix(r))
    assert np.array_equal(linear.derivative(), fresh.configuration_derivative(r, f))


def test_jvp_rejects_a_displacement_of_another_shape():
    r = ring(3, 1.01)
    linear = mobility("rpy").linearization(r, -np.ones_like(r))
    with pytest.raises(ValueError, match="displacement"):
        linear.jvp(np.ones(9), np.zeros_like(r))
    with pytest.raises(ValueError, match="force_change"):
        linear.jvp(np.zeros_like(r), np.ones((2, 3)))


def test_models_without_a_closed_form_have_no_linearization():
    from tiloop.model.hydro import Mobility

    class Plain(Mobility):
        def _matrix(self, r):
            return np.eye(r.size) / 3.0

    assert Plain().linearization(ring(3, 1.01), -np.ones((3, 3))) is None


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_table_gradient_kernel_matches_the_numpy_ladder(order, arch):
    """The Taichi kernel of the table functions' gradients against the numpy reference."""
    from tiloop.kernels import multipole as kernel
    from tiloop.model.hydro import derivative
    from tiloop.model.hydro.multipole import tables

    tab = tables(order)
    r = _wavy(10)
    i, j = np.triu_indices(len(r), 1)
    got = kernel.table_gradients(r, *derivative._packed_ladder(tab), tab.nmax)
    _, want = derivative.table_functions(r[i] - r[j], tab)
    assert got.dtype == np.float64 and got.shape == (len(i), len(tab.func_slot), 3)
    scale = np.abs(want).max()
    np.testing.assert_allclose(got, want.transpose(0, 2, 1), rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("order", [1, 2, 4])
def test_lubrication_slope_kernel_matches_the_numpy_scalars(order, arch):
    """The correction's ten scalars and their derivatives from the Taichi kernel against
    :func:`correction_scalars` and :func:`correction_derivatives`, from 1e-6 d to the cutoff."""
    from tiloop.kernels import lubrication as kernel
    from tiloop.model.hydro import lubrication, resistance

    dist = np.concatenate(
        [1.0 + np.logspace(-6, 0, 13), np.linspace(2.0, 0.999 * lubrication.cutoff(order), 9)]
    )
    r = np.zeros((len(dist) + 1, 3))
    r[1:, 2] = dist
    pairs = np.stack([np.zeros(len(dist), dtype=int), np.arange(1, len(dist) + 1)], axis=1)
    series = resistance.table()
    got = kernel.slopes(
        r,
        pairs,
        series["h"],
        series["d"],
        lubrication.multipole_table(order)["coeffs"],
        lubrication._chebyshev_derivative(order),
    )
    assert got.dtype == np.float64 and got.shape == (len(dist), 20)
    values = lubrication.correction_scalars(dist, order)
    slopes = lubrication.correction_derivatives(dist, order)
    for k, name in enumerate(resistance.NAMES):
        for column, want in ((k, values[name]), (10 + k, slopes[name])):
            scale = np.abs(want).max()
            assert np.abs(got[:, column] - want).max() <= 1e-12 * scale, (name, column)


def test_correction_slopes_are_the_pair_blocks_derivatives_times_the_velocities():
    """:func:`correction_slopes` against :func:`pair_correction`'s derivative blocks contracted
    with the velocities, on the bent ring with a pair 1e-4 d from contact."""
    from tiloop.model.hydro import lubrication

    r = _wavy()
    n = len(r)
    w = np.random.default_rng(9).standard_normal(6 * n)
    pairs, rows, change = lubrication.correction_slopes(r, w, 2)
    assert len(pairs) == n * (n - 1) // 2  # every pair is within the cutoff here
    _, derivative = lubrication.pair_correction(r[pairs[:, 1]] - r[pairs[:, 0]], 2)
    want = np.einsum("pcab,pb->pac", derivative, w[rows])
    assert np.abs(change - want).max() <= 1e-12 * np.abs(want).max()


def test_multipole_jacobian_costs_one_evaluation():
    """The Jacobian of the motion takes the mobility and ``C`` from one fill and factor."""
    r = ring(8, 1.01)
    system = _system("multipole", b=5000.0, n=len(r), order=2)
    before = system.mobility.evaluations
    exact = jacobian.jacobian(system, r)
    assert exact.method == "exact" and system.mobility.evaluations - before == 1
    assert exact.mobility_evaluations == 1


def test_exact_jacobian_costs_one_evaluation_and_equals_the_differenced_one():
    r = CONFIGURATIONS["tilted"]
    system = _system(b=13501.0)
    before = system.mobility.evaluations
    exact = jacobian.jacobian(system, r)
    assert (
        exact.method == "exact"
        and system.mobility.evaluations - before == 1 == exact.mobility_evaluations
    )
    differenced = jacobian.jacobian(system, r, exact=False)
    assert differenced.method == "differences" and differenced.mobility_evaluations > 400
    scale = np.abs(exact.matrix).max()
    assert np.abs(exact.matrix - differenced.matrix).max() < 1e-7 * scale


def test_newton_converges_quadratically_from_a_visibly_moving_start():
    """From the vertical state of B = 5000 displaced by 0.3 d along a slow, mirror-breaking
    shape change (a tilt of 3 degrees and a bend), Newton on the exact Jacobian reaches 1e-10:
    its last residuals fall quadratically."""
    system = _system(b=5000.0)
    state = equilibrium.solve(system, ring(36, 1.01, "y"))
    r = state.positions
    tilt = np.radians(3.0)
    turn = np.array(
        [[1.0, 0.0, 0.0], [0.0, np.cos(tilt), -np.sin(tilt)], [0.0, np.sin(tilt), np.cos(tilt)]]
    )
    bend = np.zeros_like(r)
    bend[:, 1] = 0.05 * np.cos(2 * np.arctan2(r[:, 2], r[:, 0]))
    start = r @ turn.T + bend
    found = equilibrium.solve(system, start)
    history = " ".join(f"{x:.2e}" for x in found.residuals)
    assert found.residual < 1e-10, history
    assert np.abs(found.positions - r).max() < 1e-6, history
    e1, e2, e3 = found.residuals[-3:]
    assert e1 > e2 > e3, history
    # the order of convergence of the last steps: 2 for Newton, 1 for a chord
    order = np.log(e3 / e2) / np.log(e2 / e1)
    assert order > 1.6, f"order {order:.2f}: {history}"
    assert found.iterations <= 12, history


@pytest.mark.slow
def test_stability_of_the_default_run_converges(tmp_path):
    """``tiloop run`` on the packaged scene (still 0.26 degrees from vertical at its end), then
    ``tiloop stability`` of its trajectory: the vertical state, stable, its leading eigenvalue
    that of the run's own approach."""
    env = {"TILOOP_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    import os

    env = {**os.environ, **env}
    run = subprocess.run(
        [sys.executable, "-m", "tiloop", "run", "-q", "-o", str(tmp_path / "default.h5")],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    done = subprocess.run(
        [sys.executable, "-m", "tiloop", "stability", str(tmp_path / "default.h5"), "--json"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["kind"] == "translating" and out["residual"] < 1e-10
    assert out["derivative"]["method"] == "exact"
    leading = next(e for e in out["eigenvalues"] if not e["slide"])
    assert -6e-4 < leading["re"] < -3e-4  # the run's own settling time, about 2100


@pytest.fixture(scope="module")
def rpy_flapping():
    """The flapping orbit of RPY at B = 40000 (N = 36): 800 time units from the packaged
    flapping shape at rtol 1e-8, then shot from the last frame with the period of the
    frames' returns."""
    from tiloop.dynamics import shooting
    from tiloop.dynamics.integrate import State, frame_times, integrate
    from tiloop.dynamics.recurrence import recurrence
    from tiloop.model.methods import Integrator

    system = _system("rpy", b=40000.0)
    r0 = np.load(REPO / "tiloop" / "data" / "start_B40000_flapping.npy")
    times = frame_times(800.0, 1.0)
    frames = [r0 - r0.mean(axis=0)]

    def keep(t, positions, state):
        frames.extend(np.array(positions))

    start = State(0.0, frames[0].ravel(), None, 1, {})
    assert integrate(system, Integrator("auto", 1e-8, 1e-10, len(times)), start, times, keep)
    late = np.array(frames[-400:])
    period = recurrence(times[-400:], late).period
    lines: list[str] = []
    shot = shooting.linearized_orbit(system, late[-1], period, 1e-2, log=lines.append)
    return system, shot, lines


@pytest.mark.slow
def test_newton_shooting_closes_the_orbit_to_1e_9(rpy_flapping):
    """Newton on the shooting equations with the flow map's exact Jacobian (the variational
    equations), every map on the first one's steps, closes the flapping orbit to 1e-9 d from
    the run's frame, each iteration at least squaring the closure's ratio to 1e-2 d."""
    import re

    from tiloop.dynamics.orbit import NEWTON_ITERATIONS

    _, shot, lines = rpy_flapping
    history = "\n".join(lines)
    assert shot.orbit.residual < 1e-9, history
    assert 1 <= shot.orbit.iterations <= NEWTON_ITERATIONS, history
    closures = [float(m) for m in re.findall(r"closure ([0-9.e+-]+) d", history)]
    for before, after in zip(closures, closures[1:], strict=False):
        assert after <= max(1e-10, 1e-2 * (before / 1e-2) ** 2), history


@pytest.mark.slow
def test_leading_multiplier_is_the_decay_of_its_eigenvector_in_a_tight_run(rpy_flapping):
    """The orbit's point displaced by 1e-4 d along the leading Floquet eigenvector returns,
    one period later in a tight run (rtol 1e-10) and with the orbit's turn undone, displaced
    by |mu| times as much, to 1 %."""
    from tiloop.dynamics.floquet import monodromy
    from tiloop.dynamics.flow import FlowMap
    from tiloop.dynamics.orbit import turn_matrix

    system, shot, _ = rpy_flapping
    found = shot.orbit
    leading = next(row for row in shot.multipliers.rows(8) if not row["slide"])
    m = monodromy(system, found)
    values, vectors = np.linalg.eig(m)
    k = int(np.argmin(np.abs(values - leading["abs"] * np.exp(1j * leading["arg"]))))
    v = np.real(vectors[:, k]).reshape(-1, 3)
    v = v - v.mean(axis=0)  # no translation
    v *= 1e-4 / np.abs(v).max()
    flow = FlowMap(system, rtol=1e-10, atol=1e-12)
    base = flow(found.positions, found.period)
    moved = flow(found.positions + v, found.period)
    back = (moved - base) @ turn_matrix(-found.turn).T
    back -= back.mean(axis=0)
    ratio = np.linalg.norm(back) / np.linalg.norm(v)
    assert ratio == pytest.approx(leading["abs"], rel=1e-2)
