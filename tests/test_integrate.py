"""The integration frame: exact for any translation and rotation about the vertical."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import small_loop
from scipy.integrate import solve_ivp

from tiloop.dynamics.integrate import MovingFrame, StepwiseBDF
from tiloop.model import scene as S
from tiloop.model.system import build
from tiloop.run.initial import initial_positions

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def loop():
    scene = S.loads(small_loop(run={"t_end": 20.0}))
    return build(scene), initial_positions(scene).ravel()


def integrate_in(frame: MovingFrame, y0: np.ndarray, t_end: float) -> np.ndarray:
    sol = solve_ivp(
        frame.rhs,
        (frame.t0, t_end),
        frame.local(y0),
        method="BDF",
        jac=frame.jacobian,
        rtol=1e-11,
        atol=1e-13,
    )
    assert sol.success
    return frame.lab(t_end, sol.y[:, -1])


@pytest.mark.parametrize(("omega", "shift"), [(0.0, 3.0), (0.05, 3.0), (-0.2, -1.0)])
def test_any_screw_frame_gives_the_same_lab_trajectory(loop, omega, shift):
    system, y0 = loop
    base = MovingFrame.at(system, 0.0, y0)
    assert base.omega == 0.0  # a tilted flat start does not turn about the vertical
    velocity = base.velocity.copy()
    if omega:
        velocity.reshape(-1, 3)[:, :2] = 0.0  # a turning frame translates along its axis only
    frame = MovingFrame(system, 0.0, base.axis + shift, velocity, omega)
    np.testing.assert_allclose(
        integrate_in(frame, y0, 20.0), integrate_in(base, y0, 20.0), rtol=0, atol=1e-8
    )


def test_frame_jacobian_is_derivative_of_frame_rhs(loop):
    system, y0 = loop
    base = MovingFrame.at(system, 0.0, y0)
    frame = MovingFrame(system, 0.0, base.axis, base.velocity * 0, 0.3)
    z = frame.local(y0)
    jac = frame.jacobian(0.0, z)
    h = 1e-7
    for k in (0, 1, 5, 16):
        dz = np.zeros_like(z)
        dz[k] = h
        column = (frame.rhs(0.0, z + dz) - frame.rhs(0.0, z - dz)) / (2 * h)
        # mu(r) dF/dr neglects dmu/dr . F: compare only the frame's own term exactly
        exact_part = column - (system.rhs(0.0, z + dz) - system.rhs(0.0, z - dz)) / (2 * h)
        model_part = jac[:, k] - system.elastic_jacobian(0.0, z)[:, k]
        np.testing.assert_allclose(model_part, exact_part, atol=1e-6)


def test_rigidly_turning_loop_gets_a_turning_frame(loop):
    """A loop rotating about a vertical axis is at rest in the frame the integrator picks."""
    system, y0 = loop

    class Turning:
        n_beads = system.n_beads

        def rhs(self, t, y):
            # axis 1 d in x and 0.5 d in y from the centre of mass, omega = 0.1
            r = y.reshape(-1, 3)
            r = r - r.mean(axis=0) - [1.0, 0.5, 0.0]
            return (0.1 * np.stack([-r[:, 1], r[:, 0], 0 * r[:, 0]], axis=1) + [0, 0, -1.5]).ravel()

        def jacobian(self, t, y):
            return np.zeros((len(y), len(y)))

    frame = MovingFrame.at(Turning(), 0.0, y0)
    assert frame.omega == pytest.approx(0.1)
    np.testing.assert_allclose(frame.axis.reshape(-1, 3)[0, :2], [1.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(frame.rhs(0.0, frame.local(y0)), 0.0, atol=1e-12)


def solve_stepwise(system, y0, t_end, rtol, atol=1e-10):
    """Lab state at ``t_end`` from one StepwiseBDF, and the solver."""
    frame = MovingFrame.at(system, 0.0, y0)
    solver = StepwiseBDF(system, frame, 0.0, frame.local(y0), t_end, rtol, atol)
    while solver.status == "running":
        solver.step()
    assert solver.status == "finished"
    return solver.frame.lab(solver.t, solver.y), solver


@pytest.fixture(scope="module")
def reference(loop):
    """The small loop at t = 20 from scipy's BDF with the exact right-hand side, rtol 1e-11."""
    system, y0 = loop
    return integrate_in(MovingFrame.at(system, 0.0, y0), y0, 20.0)


def test_stepwise_bdf_converges_with_the_tolerance(loop, reference):
    """One mobility per step keeps the method consistent: the error follows rtol."""
    system, y0 = loop
    errors = [
        np.abs(solve_stepwise(system, y0, 20.0, tol)[0] - reference).max() for tol in (1e-5, 1e-7)
    ]
    assert errors[0] < 1e-3
    assert errors[1] < errors[0] / 10


def test_stepwise_bdf_evaluates_one_mobility_per_step_attempt(loop):
    system, y0 = loop
    frame = MovingFrame.at(system, 0.0, y0)
    before = system.mobility.evaluations
    solver = StepwiseBDF(system, frame, 0.0, frame.local(y0), 20.0, 1e-6, 1e-10)
    steps = 0
    while solver.status == "running":
        solver.step()
        steps += 1
    evaluations = system.mobility.evaluations - before
    assert solver.nfev > 1.5 * evaluations  # Newton iterations reuse the step's mobility
    # the start, the initial step's probe, one per step and a few rejected attempts
    assert evaluations <= 2 + 1.2 * steps


def test_moving_the_frame_keeps_the_solution(loop):
    """The history moved into another screw frame continues the same trajectory."""
    system, y0 = loop
    frame = MovingFrame.at(system, 0.0, y0)
    runs = []
    for move in (False, True):
        solver = StepwiseBDF(system, frame, 0.0, frame.local(y0), 20.0, 1e-9, 1e-11)
        while solver.t < 8.0:
            solver.step()
        if move:
            other = MovingFrame(system, solver.t, frame.axis + 2.0, frame.velocity * 0.5, omega=0.0)
            lab = solver.frame.lab(solver.t, solver.y)
            solver.move_frame(other)
            np.testing.assert_allclose(other.lab(solver.t, solver.y), lab, atol=1e-12)
        while solver.status == "running":
            solver.step()
        runs.append(solver.frame.lab(solver.t, solver.y))
    np.testing.assert_allclose(runs[1], runs[0], atol=1e-7)


def test_moving_into_a_turning_frame_keeps_the_solution(loop, reference):
    system, y0 = loop
    frame = MovingFrame.at(system, 0.0, y0)
    solver = StepwiseBDF(system, frame, 0.0, frame.local(y0), 20.0, 1e-9, 1e-11)
    while solver.t < 8.0:
        solver.step()
    velocity = frame.velocity.copy()
    velocity.reshape(-1, 3)[:, :2] = 0.0
    solver.move_frame(MovingFrame(system, solver.t, frame.axis, velocity, omega=0.05))
    while solver.status == "running":
        solver.step()
    np.testing.assert_allclose(solver.frame.lab(solver.t, solver.y), reference, atol=1e-6)


def test_export_and_restore_continue_bit_for_bit(loop):
    system, y0 = loop
    frame = MovingFrame.at(system, 0.0, y0)
    solver = StepwiseBDF(system, frame, 0.0, frame.local(y0), 20.0, 1e-6, 1e-8)
    for _ in range(12):
        solver.step()
    state = solver.export()
    twin = StepwiseBDF.restore(system, state, 20.0, 1e-6, 1e-8)
    for _ in range(12):
        solver.step()
        twin.step()
    assert twin.t == solver.t
    np.testing.assert_array_equal(twin.y, solver.y)
    np.testing.assert_array_equal(
        twin.dense_output()(solver.t - 0.1), solver.dense_output()(solver.t - 0.1)
    )
    for name in ("newton_failures", "error_rejections", "gap_rejections"):
        assert getattr(twin, name) == getattr(solver, name)
    older = {k: v for k, v in state.items() if k not in ("newton_failures", "error_rejections")}
    assert StepwiseBDF.restore(system, older, 20.0, 1e-6, 1e-8).newton_failures == 0


def test_step_is_scipys_bdf_step_bit_for_bit(loop):
    """Away from contact StepwiseBDF's own step (which counts what limits it) performs scipy's
    ``BDF._step_impl`` operation for operation: the same states, steps and evaluations."""
    import types

    from scipy.integrate._ivp import bdf

    system, y0 = loop
    frame = MovingFrame.at(system, 0.0, y0)
    ours = StepwiseBDF(system, frame, 0.0, frame.local(y0), 20.0, 1e-6, 1e-8)
    scipys = StepwiseBDF(system, frame, 0.0, frame.local(y0), 20.0, 1e-6, 1e-8)
    scipys._step_impl = types.MethodType(bdf.BDF._step_impl, scipys)
    while ours.status == "running":
        ours.step()
        scipys.step()
        assert ours.t == scipys.t and ours.order == scipys.order
        np.testing.assert_array_equal(ours.y, scipys.y)
    assert (ours.nfev, ours.njev, ours.nlu) == (scipys.nfev, scipys.njev, scipys.nlu)
    assert ours.newton_failures + ours.error_rejections > 0  # the counters saw the rejections


def test_scipy_is_a_tested_release_with_the_bdf_internals_stepwise_uses():
    """StepwiseBDF subclasses scipy's BDF and uses its private state (``D``, ``order``,
    ``n_equal_steps``, ``h_abs``, ``LU``, ``J``) and ``change_D``: a scipy outside the range
    pyproject.toml pins fails here, loudly, rather than integrating wrongly."""
    import scipy
    from scipy.integrate._ivp import bdf

    pin = re.search(r'"scipy>=([\d.]+),<([\d.]+)"', (REPO / "pyproject.toml").read_text())
    assert pin, "pyproject.toml must pin scipy to a tested range"

    def version(text: str) -> tuple[int, ...]:
        return tuple(int(x) for x in re.findall(r"\d+", text)[:2])

    low, high = version(pin.group(1)), version(pin.group(2))
    assert low <= version(scipy.__version__) < high, (
        f"scipy {scipy.__version__} is outside the tested range {pin.group(0)}: "
        "check StepwiseBDF against its BDF before widening the pin"
    )
    assert list(inspect.signature(bdf.change_D).parameters) == ["D", "order", "factor"]
    assert list(inspect.signature(bdf.solve_bdf_system).parameters) == [
        "fun", "t_new", "y_predict", "c", "psi", "LU", "solve_lu", "scale", "tol"
    ]  # fmt: skip
    assert (bdf.MAX_ORDER, bdf.NEWTON_MAXITER) == (5, 4)
    assert StepwiseBDF.__mro__[1] is bdf.BDF
    solver = bdf.BDF(lambda t, y: -y, 0.0, np.ones(2), 1.0)
    solver.step()
    names = ("D", "order", "n_equal_steps", "h_abs", "LU", "J", "newton_tol", "alpha", "gamma")
    for name in (*names, "error_const", "I", "lu", "solve_lu", "max_step", "TOO_SMALL_STEP"):
        assert hasattr(solver, name), f"scipy's BDF has no {name} any more"


def test_scipy_bdf_state_has_the_layout_stepwise_rewrites():
    """What StepwiseBDF.move_frame, export and restore rely on, beyond the names: ``D`` holds
    ``MAX_ORDER + 3`` rows of the state's size, row 0 the state (to rounding); its first
    ``order + 1`` rows are the backward differences of the solution at the equally spaced
    times ``t - j h`` (turned back into values by the binomial transform, they are BDF's own
    interpolant there);
    ``LU`` is None or scipy.linalg.lu_factor's pair (LU of shape (n, n), pivots (n,)); and
    ``change_D`` rescales the differences to a new step as the interpolant does."""
    from scipy.integrate._ivp import bdf

    from tiloop.dynamics.integrate import _binomial_transform

    def rhs(t, y):
        return np.array([np.cos(t) - 50.0 * (y[0] - np.sin(t)), -y[1]])

    solver = bdf.BDF(rhs, 0.0, np.array([0.0, 1.0]), 10.0, rtol=1e-8, atol=1e-10)
    factored = []
    for _ in range(60):
        solver.step()
        assert solver.D.shape == (bdf.MAX_ORDER + 3, 2)
        np.testing.assert_allclose(solver.D[0], solver.y, rtol=1e-14, atol=1e-300)
        if solver.LU is not None:
            lu, piv = solver.LU
            assert lu.shape == (2, 2) and piv.shape == (2,) and piv.dtype.kind == "i"
            factored.append(solver.t)
    assert factored, "scipy's BDF kept no LU factor over 60 steps"
    order, h = solver.order, solver.h_abs * solver.direction
    interpolant = solver.dense_output()
    values = _binomial_transform(order) @ solver.D[: order + 1]
    for j, value in enumerate(values):
        np.testing.assert_allclose(value, interpolant(solver.t - j * h), rtol=0, atol=1e-12)
    before = _binomial_transform(order) @ solver.D[: order + 1]
    D = solver.D.copy()
    bdf.change_D(D, order, 0.5)
    halved = _binomial_transform(order) @ D[: order + 1]
    np.testing.assert_allclose(halved[0], before[0], rtol=0, atol=1e-14)
    for j in range(1, order + 1):
        np.testing.assert_allclose(halved[j], interpolant(solver.t - 0.5 * j * h), atol=1e-10)


def test_an_undefined_state_gives_nan_velocities_a_zero_jacobian_and_its_cause(loop):
    """Outside the FENE range the right-hand side is NaN (the step is rejected), its Jacobian
    zero of the full shape, and ``last_failure`` names the time and the bond."""
    system, y0 = loop
    y = y0.copy().reshape(-1, 3)
    y[1] += 5.0  # bonds 0 and 1 far beyond the FENE bound
    y = y.ravel()
    n3 = 3 * system.n_beads
    v = system.rhs(7.0, y)
    assert v.shape == (n3,) and np.all(np.isnan(v))
    assert system.last_failure.time == 7.0 and "bond" in system.last_failure.cause
    for jac in (
        system.elastic_jacobian(8.0, y),
        system.frozen_jacobian(8.0, y, system.freeze(0.0, y0)),
    ):
        assert jac.shape == (n3, n3) and not jac.any()
    assert system.freeze(9.0, y) is None and system.last_failure.time == 9.0


def test_a_replayed_schedule_repeats_the_map_and_is_smooth_in_the_start_and_the_span(loop):
    """A flow map recorded into a schedule and replayed from the same start gives the same
    state to rounding; replayed from nearby starts its central differences at steps 1e-5 and
    1e-7 d agree (a smooth function: an adaptive map's differences at 1e-7 d are its step
    choices' jumps), and its derivative in the span is the velocity at the end."""
    from tiloop.dynamics.flow import FlowMap
    from tiloop.dynamics.integrate import Schedule

    system, y0 = loop
    x = y0.reshape(-1, 3)
    flow, plan, span = FlowMap(system), Schedule(), 20.0
    end = flow(x, span, plan)
    assert plan.recorded and sum(plan.fractions) == pytest.approx(1.0, rel=1e-12)
    assert len(plan.fractions) == len(plan.orders) > 10
    assert np.abs(flow(x, span, plan) - end).max() < 1e-13 * np.abs(end).max()
    d = np.random.default_rng(3).standard_normal(x.shape)
    d /= np.abs(d).max()
    slopes = [
        (flow(x + e * d, span, plan) - flow(x - e * d, span, plan)) / (2 * e) for e in (1e-5, 1e-7)
    ]
    assert np.abs(slopes[0] - slopes[1]).max() < 1e-6 * np.abs(slopes[0]).max()
    e = 1e-6 * span
    in_span = (flow(x, span + e, plan) - flow(x, span - e, plan)) / (2 * e)
    velocity = system.mobility.velocities(end, system.total_forces(end))
    assert np.abs(in_span - velocity).max() < 1e-6 * np.abs(velocity).max()


def test_a_schedule_is_the_stepwise_bdfs_only(loop):
    from tiloop.dynamics.integrate import Schedule, State, integrate
    from tiloop.model.methods import Integrator

    system, y0 = loop
    with pytest.raises(ValueError, match="stepwise BDF's, not 'radau'"):
        integrate(
            system,
            Integrator("radau", 1e-6, 1e-8, 4),
            State(0.0, y0.copy(), None, 1, {}),
            np.array([0.0, 1.0]),
            lambda *a: None,
            schedule=Schedule(),
        )


@pytest.mark.parametrize("contact", [True, False], ids=["contact", "lubrication-only"])
def test_a_step_into_touching_beads_is_shortened_not_a_failure(loop, contact, monkeypatch):
    """A step that ends with two non-bonded beads touching, where none was within the
    watched gap at its start (a fold closing in one step) or with a contact model (whose force
    diverges there: the step overshot), is rejected and retried shorter, counted as a gap
    rejection; the run goes on."""
    from tiloop.dynamics import integrate as integ

    effects = {"contact": True, "contact_strength": 1.0, "contact_range": 1e-4}
    text = small_loop(run={"t_end": 20.0}, effects=effects if contact else {})
    system = build(S.loads(text))
    y0 = initial_positions(S.loads(text)).ravel()
    frame = MovingFrame.at(system, 0.0, y0)
    solver = StepwiseBDF(system, frame, 0.0, frame.local(y0), 20.0, 1e-6, 1e-8)
    solver.step()
    real, calls = solver._bdf_step, []

    def overshooting(in_contact: bool):
        calls.append(solver.h_abs)
        success, message = real(in_contact)
        if len(calls) == 1:  # bead 6 laid onto bead 0 (a non-bonded pair of the ring)
            r = solver.y.reshape(-1, 3).copy()
            r[6] = r[0] + [2.0 * integ.RADIUS - 1e-9, 0.0, 0.0]
            solver.y = r.ravel()
        return success, message

    monkeypatch.setattr(solver, "_bdf_step", overshooting)
    assert solver._gaps(solver.y).min() > integ.GAP_WATCH
    success, message = solver._step_impl()
    assert success, message
    assert solver.gap_rejections == 1 and len(calls) == 2
    assert calls[1] == pytest.approx(0.45 * calls[0], rel=1e-12)
    assert solver._gaps(solver.y).min() > integ.GAP_FLOOR
