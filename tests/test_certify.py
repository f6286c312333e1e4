"""The certified stop (``[run] stop = "attractor"``, tiloop.run.certify): scene keys, the
decision on stable, unstable and marginal states, the linear-decay criterion, the trajectory
left unchanged, resumption."""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest
from conftest import DATA

from tiloop.analysis import report
from tiloop.dynamics import equilibrium, orbit, spectrum
from tiloop.dynamics import floquet as floquet_module
from tiloop.dynamics.flow import FlowMap
from tiloop.dynamics.integrate import State, Status
from tiloop.dynamics.recurrence import recurrence
from tiloop.model import scene as scenes
from tiloop.model.system import build
from tiloop.run.certify import (
    KEY,
    LINEAR_BOUND,
    RATE_TOL,
    Certifier,
    amplitude_ratio,
    efold,
    shape_distance,
)
from tiloop.run.simulation import Simulation, integrator_of, times_of
from tiloop.run.writers import Memory

STATES = DATA / "paper_states"
"""States and rows of the paper study's long runs (tests/data/README.md)."""

BASE = """
[fibre]
beads = 6
B = 100
[hydrodynamics]
model = "free-draining"
[run]
"""


def _scene(run_keys: str) -> scenes.Scene:
    end = "" if "t_end" in run_keys else "t_end = 2.0\n"
    return scenes.loads(BASE + end + run_keys)


# ---------------------------------------------------------------------------------------------
# scene keys


def test_defaults_leave_the_run_as_it_was():
    run = _scene("").run
    assert run.stop == "t_end"
    assert run.certify_every is None and run.certify_margin is None
    run = _scene('stop = "attractor"\n').run
    assert (run.certify_every, run.certify_margin, run.certify_tolerance) == (500.0, 1e-5, 1e-3)


@pytest.mark.parametrize(
    ("keys", "match"),
    [
        ('stop = "never"\n', r"run\.stop = 'never': allowed values are 't_end', 'attractor'"),
        ("stop = 1\n", r"run\.stop = 1: must be a string"),
        ("certify_every = 100.0\n", r'run\.certify_every: has no effect.*stop = "attractor"'),
        ("certify_margin = 1e-4\n", r"run\.certify_margin: has no effect"),
        ("certify_tolerance = 1e-2\n", r"run\.certify_tolerance: has no effect"),
        ('stop = "attractor"\ncertify_every = 0.0\n', r"run\.certify_every = 0\.0: must be"),
        ('stop = "attractor"\ncertify_margin = -1e-5\n', r"run\.certify_margin = -1e-05"),
        ('stop = "attractor"\ncertify_tolerance = 2.0\n', r"run\.certify_tolerance = 2\.0"),
        ('stop = "attractor"\ncertify_evry = 5.0\n', r"did you mean 'run\.certify_every'"),
    ],
)
def test_bad_keys_name_themselves(keys, match):
    with pytest.raises(scenes.SceneError, match=match):
        _scene(keys)


def test_shape_distance_ignores_rigid_motions():
    rng = np.random.default_rng(0)
    r = rng.standard_normal((8, 3))
    a = 0.7
    turn = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])
    assert shape_distance(r @ turn.T + [3.0, -2.0, 40.0], r) < 1e-12
    bent = r.copy()
    bent[0, 2] += 1e-3
    assert shape_distance(bent, r) == pytest.approx(1e-3, rel=0.2)


# ---------------------------------------------------------------------------------------------
# decisions


def _decaying(rate: float, lead: complex, d0: float = 0.02):
    """A certifier one e-fold after a stable equilibrium ``e`` was found at t = 0, 0.02 d
    away, and frames that leave ``e`` as ``d0 exp(-rate t) cos(Im(lead) t)`` along one
    bead's z."""
    scene = _scene('stop = "attractor"\n')
    certifier = Certifier.of_scene(scene, build(scene))
    e = np.random.default_rng(1).standard_normal((6, 3))
    mode = np.zeros_like(e)
    mode[0, 2] = 1.0
    leading = {"re": lead.real, "im": lead.imag, "parity": None}
    certifier.known = {"positions": e.tolist(), "stable": True}
    certifier.found = {"mode": "tilted", "leading": leading, "distance": d0, "certified": False}
    span = efold(leading)
    distance = shape_distance(e + d0 * mode, e)
    certifier.approach = {"t": 0.0, "distance": distance, "span": span}
    times = np.arange(np.floor(span) - 20.0, np.floor(span) + 21.0)
    amplitude = d0 * np.exp(-rate * times) * np.cos(lead.imag * times)
    frames = e[None] + amplitude[:, None, None] * mode[None]
    return certifier, times, frames


@pytest.mark.parametrize("lead", [-2e-3 + 0j, -2e-3 + 0.03j])
def test_linear_decay_at_the_predicted_rate_certifies(lead):
    certifier, times, frames = _decaying(2e-3, lead)
    outcome = certifier._linear_decay(float(times[-1]), times, frames)
    assert outcome is not None and outcome["certified"]
    assert outcome["criterion"] == "linear_decay" and outcome["mode"] == "tilted"
    assert outcome["decay"]["rate"] == pytest.approx(2e-3, rel=1e-3)
    assert certifier.approach is None


@pytest.mark.parametrize(
    ("rate", "d0"), [(1.5e-3, 0.02), (3e-3, 0.02), (2e-3, 2 * LINEAR_BOUND / np.exp(-1.0))]
)
def test_linear_decay_off_the_rate_or_too_far_does_not_certify(rate, d0):
    certifier, times, frames = _decaying(rate, -2e-3 + 0j, d0)
    assert certifier._linear_decay(float(times[-1]), times, frames) is None


def test_the_record_keeps_the_last_equilibrium_after_a_moving_check():
    scene = _scene('stop = "attractor"\n')
    certifier = Certifier.of_scene(scene, build(scene))
    found = {"t": 100.0, "kind": "translating", "mode": "tilted", "stable": False}
    certifier.found = {**found, "reason": "tilted: unstable or marginal", "certified": False}
    certifier.last = {"certified": False, "t": 600.0, "reason": "shape still changing"}
    record = certifier.record()
    assert record["reason"] == "shape still changing" and "kind" not in record
    assert record["equilibrium"]["mode"] == "tilted" and record["equilibrium"]["stable"] is False
    assert (
        Certifier(certifier.system, 500.0, 1e-5, 1e-3, certifier.saved()).found == certifier.found
    )


def test_the_report_says_which_criterion_certified():
    base = {
        "t": 10.0,
        "kind": "translating",
        "mode": "vertical",
        "residual": 1e-12,
        "distance": 5e-3,
        "velocity": [0.0, 0.0, -1.6],
        "v_z": 1.6,
        "v_h": 0.0,
        "theta": 90.0,
        "period": None,
        "leading": {"re": -4e-4, "im": 0.0, "parity": "antisymmetric"},
        "certified": True,
    }
    decay = {
        "t_first": 1.0,
        "distance_first": 0.02,
        "t_second": 10.0,
        "distance_second": 5e-3,
        "rate": 4.01e-4,
        "predicted_rate": 4e-4,
    }
    lines = report.certificate_lines({**base, "criterion": "linear_decay", "decay": decay})
    assert "by its linear decay: 0.02 d at t = 1, 0.005 d at t = 10" in "\n".join(lines)
    lines = report.certificate_lines({**base, "criterion": "tolerance"})
    assert "within the tolerance of the run" in "\n".join(lines)


def test_a_neutral_state_never_ends_the_run():
    """A free-draining ring settles as a rigid body in any orientation: its tilt is neutral
    (eigenvalue 0), so the run goes to t_end however settled it is."""
    scene = _scene('stop = "attractor"\ncertify_every = 1.0\nt_end = 40.0\nblock = 8\n')
    sim = Simulation.from_scene(scene)
    result = sim.run()
    assert result.status == Status.FINISHED and result.t == 40.0
    cert = result.certificate
    assert cert["certified"] is False and cert["kind"] == "translating"
    assert abs(cert["leading"]["re"]) < 1e-5 and "not below" in cert["reason"]
    assert result.statistics[KEY]["solves"] == 1  # not solved again at the same state


def _paper_state(name: str, run_keys: str, perturbation: float = 0.0, seed: int = 3):
    state = json.loads((STATES / f"{name}.json").read_text())
    text = state["scene"]
    for key in re.findall(r"^(\w+) =", run_keys, flags=re.M):  # the given keys replace the state's
        if key != "t_end":
            text = re.sub(rf"^{key} = .*\n", "", text, flags=re.M)
    text = re.sub(r"t_end = .*", run_keys, text)
    scene = scenes.loads(text)
    r = np.array(state["positions"])
    r = r - r.mean(axis=0)
    if perturbation:
        r = r + perturbation * np.random.default_rng(seed).standard_normal(r.shape)
    return scene, r


def _simulation(scene, r, memory=None, certify=True):
    system = build(scene)
    certifier = Certifier.of_scene(scene, system) if certify else None
    state = State(0.0, r.ravel(), None, 0, {})
    writers = [memory] if memory is not None else []
    return Simulation(system, integrator_of(scene), times_of(scene), state, writers, certifier)


def _long_run(b: int) -> dict[str, str]:
    with open(STATES / "long_runs.csv") as f:
        for row in csv.DictReader(f):
            if row["start"] == "flat" and row["model"] == "L2+lub" and float(row["B"]) == b:
                return row
    raise KeyError(b)


@pytest.mark.slow
def test_stable_tilted_state_is_certified_with_its_long_run_parameters():
    """Started 1e-3 d off the tilted state of the study's B = 13501 run (t = 88000): the run
    ends certified, with the long run's mode, v_z, v_h and theta_F to 1e-4, and every frame
    up to the stop equal to those of the same run without the check."""
    keys = 't_end = 3000.0\nstop = "attractor"\ncertify_every = 200.0\nblock = 128'
    scene, r = _paper_state("flat_B013501", keys, perturbation=1e-3)
    memory = Memory()
    result = _simulation(scene, r, memory).run()
    assert result.status == Status.ATTRACTOR and result.success
    assert result.t < 3000.0
    cert = result.certificate
    long = _long_run(13501)
    assert cert["certified"] and cert["mode"] == long["mode"] == "tilted"
    assert cert["kind"] == "translating" and cert["period"] is None
    assert cert["distance"] <= 1e-3 and cert["residual"] < 1e-9
    assert cert["criterion"] == "tolerance"
    assert cert["leading"]["re"] < -1e-5
    for ours, theirs in (("v_z", "v_z"), ("v_h", "v_h"), ("theta", "theta_F")):
        assert cert[ours] == pytest.approx(float(long[theirs]), rel=1e-4), ours
    # the check does not change the trajectory
    plain = Memory()
    scene_plain, _ = _paper_state("flat_B013501", "t_end = 3000.0\nblock = 128", 1e-3)
    _simulation(scene_plain, r, plain, certify=False).run()
    frames = len(memory.times)
    assert np.array_equal(plain.times[:frames], memory.times)
    assert np.array_equal(plain.positions[:frames], memory.positions)


@pytest.mark.slow
def test_a_resumed_run_decides_as_an_uninterrupted_one():
    """Cut after its first block and continued from that state (the checkpoint's content),
    the run stops at the same time with the same certificate."""
    keys = 't_end = 3000.0\nstop = "attractor"\ncertify_every = 100.0\nblock = 128'
    scene, r = _paper_state("flat_B013501", keys, perturbation=1e-3)
    whole = _simulation(scene, r).run()
    assert whole.status == Status.ATTRACTOR
    first = _simulation(scene, r)

    def after_one_block() -> bool:
        return first.frames > 128 and first.state.frames > 1

    first.run(should_stop=after_one_block)
    saved = first.state
    assert saved.frames == 129 and KEY in saved.counters
    system = build(scene)
    again = Simulation(
        system,
        integrator_of(scene),
        times_of(scene),
        saved,
        (),
        Certifier.of_scene(scene, system, saved.counters[KEY]),
    ).run()
    assert again.status == Status.ATTRACTOR and again.t == whole.t
    assert again.certificate["velocity"] == pytest.approx(whole.certificate["velocity"], 1e-9)


@pytest.mark.slow
def test_unstable_tilted_state_never_ends_the_run():
    """The tilted state of the study's B = 15000 run is above its Hopf point (leading pair
    with positive real part): however settled the run looks, it goes to t_end."""
    keys = 't_end = 1200.0\nstop = "attractor"\ncertify_every = 100.0\nblock = 128'
    scene, r = _paper_state("flat_B015000", keys)
    result = _simulation(scene, r).run()
    assert result.status == Status.FINISHED and result.t == 1200.0
    cert = result.certificate
    assert cert["certified"] is False and cert["mode"] == "tilted"
    assert cert["leading"]["re"] > 0 and abs(cert["leading"]["im"]) > 0.01
    assert result.statistics[KEY]["solves"] == 1


@pytest.mark.slow
def test_frozen_rotating_state_is_certified_with_its_period():
    """Started 1e-4 d off the frozen rotating state of the study's B = 22497 run (1e-3 d
    breaks a FENE bond there): certified at the first check, with the long run's mode, T_fr,
    omega_fr and v_z to 1e-4, and a complex leading pair below the margin."""
    keys = 't_end = 3000.0\nstop = "attractor"\ncertify_every = 200.0\nblock = 128'
    scene, r = _paper_state("flat_B022497", keys, perturbation=1e-4)
    result = _simulation(scene, r).run()
    assert result.status == Status.ATTRACTOR and result.t < 3000.0
    cert = result.certificate
    long = _long_run(22497)
    assert cert["mode"] == long["mode"] == "frozen_rotating" and cert["kind"] == "rotating"
    assert cert["certified"] and cert["criterion"] == "tolerance" and cert["distance"] <= 1e-3
    assert abs(cert["omega"]) == pytest.approx(abs(float(long["omega_fr"])), rel=1e-4)
    assert cert["period"] == pytest.approx(float(long["T_fr"]), rel=1e-4)
    assert cert["v_z"] == pytest.approx(float(long["v_z"]), rel=1e-4)
    assert cert["leading"]["re"] < -1e-5 and abs(cert["leading"]["im"]) > 0.0


@pytest.mark.slow
def test_linear_decay_certifies_earlier_with_the_same_state():
    """Started 0.03 d along the slowest eigenvector of the vertical state at B = 5000
    (eigenvalue -4.06e-4): the linear-decay criterion ends the run one e-fold after the
    first converged Newton solve, the tolerance criterion alone later, both with the same
    converged state; the measured rate is the predicted one to RATE_TOL."""
    keys = 't_end = 20000.0\nstop = "attractor"\ncertify_every = 500.0\nblock = 256'
    scene, r = _paper_state("flat_B005000", keys)
    system = build(scene)
    state = equilibrium.solve(system, r)
    spec = spectrum.of_equilibrium(state)
    mode = spec.vectors[:, spec.leading_index()].real.reshape(-1, 3)
    start = state.positions + 0.03 * mode / np.linalg.norm(mode, axis=1).max()
    results = {}
    for linear in (True, False):
        system = build(scene)
        certifier = Certifier(system, 500.0, 1e-5, 1e-3, linear=linear)
        initial = State(0.0, start.ravel(), None, 0, {})
        sim = Simulation(system, integrator_of(scene), times_of(scene), initial, (), certifier)
        results[linear] = sim.run()
    fast, slow = results[True], results[False]
    assert fast.status == slow.status == Status.ATTRACTOR
    assert fast.t < 0.6 * slow.t
    a, b = fast.certificate, slow.certificate
    assert (a["criterion"], b["criterion"]) == ("linear_decay", "tolerance")
    assert a["mode"] == b["mode"] == "vertical"
    assert a["v_z"] == pytest.approx(b["v_z"], rel=1e-9)
    assert a["v_z"] == pytest.approx(-state.velocity[2], rel=1e-9)
    assert 1e-3 < a["distance"] <= LINEAR_BOUND and b["distance"] <= 1e-3
    decay = a["decay"]
    assert decay["t_second"] - decay["t_first"] >= efold(a["leading"])
    assert decay["rate"] == pytest.approx(decay["predicted_rate"], rel=RATE_TOL)


# ---------------------------------------------------------------------------------------------
# cost on a moving run, and periodic orbits


def _blocks(shapes, every: float = 500.0, block: int = 128, start: float = 0.0):
    """Blocks of ``block`` frames 1 apart, a check due at the end of each (``every``)."""
    t = start
    for shape_of in shapes:
        times = t + np.arange(1.0, block + 1.0) * every / block
        yield times, np.array([shape_of(s) for s in times])
        t = float(times[-1])


def _ring(n: int = 6) -> np.ndarray:
    a = 2 * np.pi * np.arange(n) / n
    return 1.6 * np.stack([np.cos(a), np.sin(a), 0.0 * a], axis=1)


def test_a_moving_run_spends_no_evaluation_on_its_checks(monkeypatch):
    """A shape oscillating with a growing amplitude (no steady state, no recurrence within the
    tolerance) is screened without a single mobility evaluation, Newton solve or shooting."""
    scene = _scene('stop = "attractor"\n')
    certifier = Certifier.of_scene(scene, build(scene))
    ring, mode, other = _ring(), np.zeros((6, 3)), np.zeros((6, 3))
    mode[0, 2], mode[3, 2], other[1, 2], other[4, 2] = 1.0, -1.0, 1.0, -1.0

    def growing(t):
        phase = 2 * np.pi * t / 97.0
        return ring + 0.05 * np.exp(t / 800.0) * (np.sin(phase) * mode + np.cos(phase) * other)

    def refuse(*args, **kwargs):
        raise AssertionError("a moving run must not reach Newton or shooting")

    monkeypatch.setattr(equilibrium, "solve", refuse)
    monkeypatch.setattr(orbit, "shoot", refuse)
    for times, frames in _blocks([growing] * 6, every=500.0, block=256):
        assert certifier.after_block(times, frames) is None
    assert certifier.checks == 6 and certifier.evaluations == 0
    assert certifier.solves == 0 and certifier.shootings == 0
    rec = certifier.last["recurrence"]
    assert rec["residual"] > 1e-3 and rec["period"] == pytest.approx(97.0, rel=1e-2)


@pytest.mark.parametrize(
    ("stable", "size", "rate", "shot"),
    [(True, 0.02, 2.4e-4, False), (False, 0.02, -2.4e-4, False), (True, 0.3, 0.0, True)],
)
def test_an_oscillation_about_an_equilibrium_is_not_shot(monkeypatch, stable, size, rate, shot):
    """A shape oscillating with period 125 about a relative equilibrium, its amplitude changing
    by 3 % a period (a weakly damped or growing focus: the screen passes): Newton from the
    oscillation's mean shape finds the equilibrium, and an oscillation within the linear bound
    of it is not shot, stable or not (the unstable one not solved again); one reaching 0.3 d
    is."""
    scene = _scene('stop = "attractor"\n')
    certifier = Certifier.of_scene(scene, build(scene))
    ring, mode, other = _ring(), np.zeros((6, 3)), np.zeros((6, 3))
    mode[0, 2], mode[3, 2], other[1, 2], other[4, 2] = 1.0, -1.0, 1.0, -1.0
    guesses, shootings = [], []

    def solve(self, t, guess, last):
        guesses.append(shape_distance(guess, ring))
        self.solves += 1
        self.known = {"positions": ring.tolist(), "stable": stable}
        lead = {"re": -2e-3 if stable else 1e-4, "im": 0.05, "parity": None}
        return {
            "t": t,
            "kind": "translating",
            "mode": "tilted",
            "distance": shape_distance(ring, last),
            "leading": lead,
            "stable": stable,
            "certified": False,
            "reason": "stable" if stable else "tilted: unstable or marginal",
        }

    def shoot(*args, **kwargs):
        shootings.append(1)
        raise orbit.OrbitError("no orbit")

    monkeypatch.setattr(Certifier, "_solve", solve)
    monkeypatch.setattr(orbit, "shoot", shoot)

    def oscillating(t):
        phase = 2 * np.pi * t / 125.0
        return ring + size * np.exp(-rate * t) * (np.sin(phase) * mode + np.cos(phase) * other)

    for times, frames in _blocks([oscillating] * 3, every=500.0, block=256):
        certifier.after_block(times, frames)
    assert certifier.solves == 1 and max(guesses) < 1e-2 * size
    assert bool(shootings) == shot and bool(certifier.shootings) == shot
    if not shot:
        assert ("stable" if stable else "no orbit there") in certifier.last["reason"]


def test_a_failed_attempt_waits_for_the_residual_to_drop_and_resumes_so(monkeypatch):
    """After Newton fails on a shape changing by 6e-4 d per half block, the next checks at the
    same change solve nothing; once the change is below a quarter of it, Newton runs again. A
    certifier rebuilt from ``saved()`` after the failure decides the same."""
    scene = _scene('stop = "attractor"\n')
    calls = []

    def fail(system, positions, **kwargs):
        calls.append(1)
        raise equilibrium.NewtonError("no convergence")

    monkeypatch.setattr(equilibrium, "solve", fail)
    ring, mode = _ring(), np.zeros((6, 3))
    mode[1, 2] = 1.0

    def creeping(size):
        return lambda t: ring + size * (t % 500.0) / 250.0 * mode

    shapes = [creeping(6e-4)] * 4 + [creeping(1e-4)]
    first = Certifier.of_scene(scene, build(scene))
    blocks = list(_blocks(shapes, every=500.0))
    first.after_block(*blocks[0])
    assert len(calls) == 1 and 1e-4 < first.gate["steady"] < 6e-4 / 4
    again = Certifier(first.system, 500.0, 1e-5, 1e-3, json.loads(json.dumps(first.saved())))
    for c in (first, again):
        for times, frames in blocks[1:4]:
            c.after_block(times, frames)
    assert len(calls) == 1
    assert {**first.saved(), "cpu_seconds": 0} == {**again.saved(), "cpu_seconds": 0}
    assert "not yet below" in first.last["reason"] and first.evaluations == 0
    first.after_block(*blocks[4])
    assert len(calls) == 2


def test_recurrence_reads_the_period_from_the_frames():
    """Returns to the section through the last frame of a shape that oscillates, drifts down
    and turns about z: the period to 1e-6 from frames 2 apart, the recurrence residual tiny;
    a second incommensurate frequency makes the shape return no better than its amplitude."""
    ring, mode, other = _ring(8), np.zeros((8, 3)), np.zeros((8, 3))
    mode[::2, 2], mode[1::2, 0], other[:4, 2] = 1.0, 0.5, 1.0
    t = np.arange(0.0, 700.0, 2.0)

    def frames(second: float):
        out = []
        for s in t:
            shape = ring + 0.3 * np.sin(2 * np.pi * s / 161.3) * mode
            shape = shape + second * np.sin(s / 37.1) * other
            out.append(shape @ orbit.turn_matrix(1e-3 * s).T + [0.0, 0.0, -1.5 * s])
        return np.array(out)

    rec = recurrence(t, frames(0.0))
    assert rec.period == pytest.approx(161.3, rel=1e-6) and rec.residual < 1e-5
    assert len(rec.times) >= 4
    assert recurrence(t, frames(0.05)).residual > 1e-3


def _section_period(times: np.ndarray, positions: np.ndarray, skip: float) -> tuple[float, int]:
    """Mean interval [tau_b] of a run's returns to the section through its last frame after
    ``skip``, and how many (the long run's period)."""
    keep = times >= skip
    rec = recurrence(times[keep], positions[keep])
    return float(np.mean(np.diff(rec.times))), len(rec.times) - 1


@pytest.mark.slow
def test_flapping_orbit_is_certified_with_the_long_runs_period():
    """From the study's B = 40000 state (flapping, t = 88000), run at rtol 1e-7, atol 1e-9:
    the run ends certified as a stable periodic orbit, its period equal to 1e-6 to the mean
    interval of the same run's returns to a section over five periods without the check, a
    multiplier flagged as the beads' slide (if any) within 1e-3 of 1 and left out, the leading
    multiplier the known 0.932 pair, and the frames up to the stop those of the run without
    the check."""
    tight = "rtol = 1e-7\natol = 1e-9\nblock = 128"
    keys = f't_end = 1700.0\nstop = "attractor"\ncertify_every = 200.0\n{tight}'
    scene, r = _paper_state("flat_B040000", keys)
    memory = Memory()
    result = _simulation(scene, r, memory).run()
    assert result.status == Status.ATTRACTOR and result.t < 1000.0
    cert = result.certificate
    assert cert["certified"] and cert["kind"] == "periodic"
    assert cert["mode"] == _long_run(40000)["mode"] == "flapping"
    assert cert["distance"] <= 1e-3 and cert["residual"] <= 1e-5
    lead = cert["leading"]
    assert lead["abs"] + lead["error"] < cert["bound"] == pytest.approx(np.exp(-1e-5 * 160.93))
    assert lead["abs"] == pytest.approx(0.932, abs=0.01) and abs(lead["arg"]) > 0.03
    assert all(abs(row["abs"] - 1.0) < 1e-3 for row in cert["slide"])
    assert cert["flow_maps"] <= 40 and result.statistics[KEY]["shootings"] == 1
    assert cert["v_z"] == pytest.approx(-cert["drift_per_period"][2] / cert["period"])
    plain_scene, _ = _paper_state("flat_B040000", f"t_end = 1000.0\n{tight}")
    plain = Memory()
    _simulation(plain_scene, r, plain, certify=False).run()
    frames = len(memory.times)
    assert np.array_equal(plain.positions[:frames], memory.positions)
    period, returns = _section_period(np.asarray(plain.times), np.asarray(plain.positions), 100.0)
    assert returns >= 5
    assert cert["period"] == pytest.approx(period, rel=1e-6)
    assert cert["v_z"] == pytest.approx(float(_long_run(40000)["v_z"]), rel=1e-4)


class _Oscillator:
    """A stand-in for a system and its flow map with a known limit cycle: two saddle modes of
    a six-bead ring follow a Hopf normal form (radius 1, period 7), every other shape
    coordinate decays as exp(-t), the centre sinks at 1.5 d / tau_b; beyond radius 1.3 the
    map has no value (as a bond beyond its FENE maximum)."""

    omega, growth = 2 * np.pi / 7.0, 0.05

    def __init__(self) -> None:
        self.ring = _ring(6)
        angle = 2 * np.pi * np.arange(6) / 6
        self.modes = np.zeros((2, 6, 3))
        self.modes[0, :, 2], self.modes[1, :, 2] = np.cos(2 * angle), np.sin(2 * angle)
        self.modes /= np.linalg.norm(self.modes[0])
        self.mobility = self
        self.maps = 0

    def split(self, x):
        y = x - x.mean(axis=0)
        a, b = (float(np.sum((y - self.ring) * m)) for m in self.modes)
        return x.mean(axis=0), a, b, y - self.ring - a * self.modes[0] - b * self.modes[1]

    def total_forces(self, x):
        return x

    def velocities(self, x, forces):
        _, a, b, rest = self.split(np.asarray(x).reshape(-1, 3))
        s = self.growth * (1 - a * a - b * b)
        da, db = s * a - self.omega * b, s * b + self.omega * a
        return da * self.modes[0] + db * self.modes[1] - rest + [0.0, 0.0, -1.5]

    def __call__(self, x, t):
        self.maps += 1
        c, a, b, rest = self.split(np.asarray(x, dtype=np.float64).reshape(-1, 3))
        r0, phase = np.hypot(a, b), np.arctan2(b, a) + self.omega * t
        if r0 > 1.3:
            return np.full_like(x, np.nan)
        r = r0 / np.sqrt(r0 * r0 + (1 - r0 * r0) * np.exp(-2 * self.growth * t))
        shape = self.ring + r * (np.cos(phase) * self.modes[0] + np.sin(phase) * self.modes[1])
        return shape + np.exp(-t) * rest + c + [0.0, 0.0, -1.5 * t]


def test_shooting_corrects_the_period_along_the_flow():
    """On the cycle with a period guess 0.7 % long, the closure lies along the flow; the
    period's corrections alone (no Newton iteration) bring it from 2e-2 to below 1e-6 d, for
    three flow maps."""
    osc = _Oscillator()
    start = osc.ring + osc.modes[0]
    found = orbit.shoot(osc, start, 7.05, flow=osc, iterations=0, accept=1e-6)
    assert osc.maps == 1 + orbit.PERIOD_CORRECTIONS and found.iterations == 0
    assert found.flow_jacobian is None
    assert found.period == pytest.approx(7.0, rel=1e-6) and found.residual < 1e-6
    first = osc(start, 7.05) - (start + [0.0, 0.0, -1.5 * 7.05])
    assert np.abs(first).max() > 2e-2
    # a closure the period's corrections cannot reach says what would
    with pytest.raises(orbit.OrbitError, match="too far for Newton's method: .*later frame"):
        again = _Oscillator()
        off = again.ring + 1.2 * again.modes[0]  # 0.2 off the cycle
        orbit.shoot(again, off, 7.05, flow=again, accept=1e-6)


def test_an_orbit_found_unstable_is_not_shot_again_while_the_run_stays_near_it(monkeypatch):
    """A shape on a 0.3 d oscillation of period 130 (no equilibrium near it): the check shoots
    once, keeps a shot point that closes to no better than the tolerance, finds a multiplier
    above 1 and does not end the run; at the later checks, each at another phase of the
    orbit, the run is within the linear bound of the orbit's path and nothing is shot again."""
    scene = _scene('stop = "attractor"\n')
    certifier = Certifier.of_scene(scene, build(scene))
    ring, mode, other = _ring(), np.zeros((6, 3)), np.zeros((6, 3))
    mode[0, 2], mode[3, 2], other[1, 2], other[4, 2] = 1.0, -1.0, 1.0, -1.0
    period = 130.0

    def on_orbit(t):
        phase = 2 * np.pi * t / period
        return ring + 0.3 * (np.sin(phase) * mode + np.cos(phase) * other)

    accepts = []

    def shoot(system, start, guess, **kwargs):
        accepts.append(kwargs["accept"])
        return orbit.PeriodicOrbit(start, guess, np.zeros(3), 0.0, 5e-4, 0, 3, 0.0)

    def path(self, x, times, schedule=None):
        return np.array([on_orbit(s) for s in times])

    def floquet(*args, **kwargs):
        return floquet_module.Floquet(np.array([1.003, 0.5]), [None, None], 16)

    monkeypatch.setattr(Certifier, "_solve", lambda self, t, guess, last: None)
    monkeypatch.setattr(orbit, "shoot", shoot)
    monkeypatch.setattr(floquet_module, "floquet", floquet)
    monkeypatch.setattr(FlowMap, "path", path)
    for times, frames in _blocks([on_orbit] * 8, every=500.0, block=256):
        certifier.after_block(times, frames)
    assert accepts == [certifier.tolerance] and certifier.shootings == 1
    assert not certifier.certified and certifier.last["kind"] == "periodic"
    assert "not below" in certifier.last["reason"] and certifier.checks == 8


@pytest.mark.parametrize(("rate", "expected"), [(0.0, 1.0), (4e-3, np.exp(-4e-3 * 125.0))])
def test_a_decaying_oscillation_is_told_from_an_orbit(rate, expected):
    """A ring whose shape oscillates with period 125 (the frozen rotating focus at 28000) and
    an amplitude decaying at ``rate``: the amplitude ratio over successive periods is
    exp(-rate T), 1 for a steady oscillation; the check shoots only above DECAY_RATIO."""
    from tiloop.run.certify import DECAY_RATIO

    ring = _ring(12)
    mode = np.zeros_like(ring)
    mode[:, 2] = np.cos(2 * np.arctan2(ring[:, 1], ring[:, 0]))
    t = np.arange(0.0, 500.0, 1.0)
    amplitude = 0.05 * np.exp(-rate * t) * np.cos(2 * np.pi * t / 125.0)
    frames = ring[None] + amplitude[:, None, None] * mode[None]
    ratio = amplitude_ratio(t, frames, 499.0, 125.0)
    assert ratio == pytest.approx(expected, rel=0.02)
    assert (ratio < DECAY_RATIO) == (rate > 0)
