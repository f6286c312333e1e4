"""The loop's branches in B (tiloop.dynamics.branches, tiloop.dynamics.bifurcation_diagram) and
``tiloop bifurcation``: the continuation problem's derivatives against central differences,
the Hopf point of a branch against the independent regula falsi of tiloop.dynamics.critical, a
fold passed, and a resumed diagram equal to an uninterrupted one."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import DATA

from tiloop.dynamics import branches as br
from tiloop.dynamics import continuation as ct
from tiloop.dynamics import equilibrium
from tiloop.dynamics.bifurcation import Fold
from tiloop.dynamics.bifurcation_diagram import Diagram
from tiloop.io import sources

TILTED = DATA / "paper_states" / "flat_B013501.json"

RPY = ("hydrodynamics.model=rpy", "hydrodynamics.order=", "hydrodynamics.lubrication=")
"""The changes that make the study's scene RPY's (as studies/paper/critical.py's variant)."""


def _states(*changes: str) -> tuple[br.SteadyStates, np.ndarray, float]:
    src = sources.load(TILTED, assignments=list(changes))
    states = br.SteadyStates(src.scene, src.positions)
    p = br.parameter(src.scene.fibre.B)
    found = equilibrium.solve(states.system(p), src.positions)
    return states, states.pack(found.positions, found.velocity, found.omega), p


@pytest.mark.parametrize(
    "changes",
    [RPY, ()],
    ids=["rpy", "L2+lub"],
)
def test_derivatives_are_the_central_differences(changes):
    """G_u and G_p = B dG/dB (the elastic forces scale with 1/B) against central differences
    of the residual (their error falls as h^2; the stiff bonds' third derivatives need the
    smaller step in u): to 1e-7 and 1e-6 of the largest entry."""
    states, u, p = _states(*changes)
    u[-1] = 1e-3  # a slide rate, so that its terms count
    h = 1e-5
    g_p = (states.residual(u, p + h) - states.residual(u, p - h)) / (2 * h)
    exact_p = states.parameter_derivative(u, p)
    assert np.abs(g_p - exact_p).max() < 1e-7 * np.abs(exact_p).max()
    direction = np.random.default_rng(1).standard_normal(u.size)
    h = 1e-6
    g_u = (states.residual(u + h * direction, p) - states.residual(u - h * direction, p)) / (2 * h)
    exact_u = states.jacobian(u, p) @ direction
    assert np.abs(g_u - exact_u).max() < 1e-6 * np.abs(exact_u).max()


def test_orbit_derivatives_are_the_central_differences():
    """The orbit equations' G_p (the variational equations forced by B dF/dB = -F_el) and G_u
    (the flow map's exact Jacobian) against central differences, on RPY's tilted state turned
    by 0.1 rad about x and taken as an orbit of 20 tau_b (its shape relaxing under gravity
    over the span). G_p: against differences of tight flow maps (rtol 1e-12, Richardson in
    the step), converging with the Radau steps (8e-6 at 64, 1.2e-7 at 256, of the largest
    entry); G_u: against differences of the residual (its maps replay one step schedule, so
    they are smooth in u), to the default steps' truncation error."""
    from tiloop.dynamics.flow import FlowMap
    from tiloop.dynamics.orbit_branches import PeriodicOrbits, elastic_force_derivative
    from tiloop.dynamics.variational import variational

    states, u_s, p = _states(*RPY)
    r, velocity, omega = states.unpack(u_s)
    c, a = r.mean(axis=0), 0.1
    tilt = np.array(
        [[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]]
    )
    x0, span = (r - c) @ tilt.T + c, 20.0
    orbits = PeriodicOrbits(states.scene, r, math.exp(p))
    u = orbits.pack(x0, span, velocity, omega)

    def difference(h: float) -> np.ndarray:
        ends = [FlowMap(orbits.system(q), rtol=1e-12, atol=1e-14)(x0, span) for q in (p + h, p - h)]
        return ((ends[0] - ends[1]) / (2 * h)).ravel()

    reference = (4 * difference(1e-3) - difference(2e-3)) / 3
    system = orbits.system(p)
    errors = []
    for steps in (64, 256):
        found = variational(
            system, x0, span, steps=steps, forcing=lambda x: elastic_force_derivative(system, x)
        )
        errors.append(np.abs(found.phi[:, -1] - reference).max() / np.abs(reference).max())
    assert errors[1] < 3e-7 and errors[0] > 20 * errors[1], errors
    exact_p = orbits.parameter_derivative(u, p)[: x0.size]
    assert np.abs(exact_p - reference).max() < 2e-5 * np.abs(reference).max()

    direction = np.random.default_rng(2).standard_normal(u.size) * 1e-2
    h = 1e-4
    g_u = (orbits.residual(u + h * direction, p) - orbits.residual(u - h * direction, p)) / (2 * h)
    exact_u = orbits.jacobian(u, p) @ direction
    assert np.abs(g_u - exact_u).max() < 1e-5 * np.abs(exact_u).max()  # 1.4e-6 measured


def test_orbit_equations_are_regular_where_the_shape_lies_flat():
    """At a point whose best-plane normal is vertical (the packaged flapping shape at
    B = 40000 turned so, as the flapping orbit's point lies), the turn about that normal is
    the turn about the vertical, so a slide taken as that turn would duplicate the turning
    rate's column; the slide along the chain does not, and G_u is regular there."""
    from importlib.resources import files

    from scipy.spatial.transform import Rotation

    from tiloop.analysis.observables import shape_normal
    from tiloop.dynamics.equilibrium import rotation_generator
    from tiloop.dynamics.orbit_branches import PeriodicOrbits
    from tiloop.dynamics.symmetry import slide

    states, u_s, p = _states(*RPY)
    _, velocity, omega = states.unpack(u_s)
    r = np.load(files("tiloop.data") / "start_B40000_flapping.npy")
    r = r - r.mean(axis=0)
    n = shape_normal(r)
    turn, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [n])
    flat = turn.apply(r)
    assert abs(shape_normal(flat)[2]) == pytest.approx(1.0, abs=1e-12)
    normal_turn = np.cross(shape_normal(flat), flat).ravel()
    vertical_turn = rotation_generator(flat).ravel()
    assert abs(normal_turn @ vertical_turn) == pytest.approx(
        np.linalg.norm(normal_turn) * np.linalg.norm(vertical_turn), rel=1e-12
    )
    along = slide(flat).ravel()
    cosine = abs(along @ vertical_turn) / (np.linalg.norm(along) * np.linalg.norm(vertical_turn))
    assert cosine < 0.99
    orbits = PeriodicOrbits(states.scene, flat, math.exp(p))
    u = orbits.pack(flat, 20.0, velocity, omega)
    values = np.linalg.svd(orbits.jacobian(u, p), compute_uv=False)
    assert values[-1] > 1e-6 * values[0], values[-3:]


def test_residual_is_nan_where_the_model_is_undefined():
    """A shape with a bond beyond the FENE range gives NaN, the continuation's failed step."""
    states, u, p = _states(*RPY)
    stretched = u.copy()
    stretched[:3] += [0.5, 0.0, 0.0]
    assert np.all(np.isnan(states.residual(stretched, p)))


def _diagram(folder, points=None, orbits=False) -> Diagram:
    src = sources.load(TILTED, assignments=list(RPY))
    diagram = Diagram(src.scene, folder, (13000.0, 15000.0), orbits=orbits)
    diagram.add_start("s0", src.positions, src.scene.fibre.B)
    diagram.run(points)
    return diagram


def test_hopf_point_is_located_where_regula_falsi_finds_it(tmp_path):
    """RPY's tilted branch loses stability to an antisymmetric complex pair at B = 14336.14
    (studies/paper/critical.csv, regula falsi on Re lambda(B) along Newton's natural
    continuation): pseudo-arclength with the Hopf test function locates it to 1e-6, with its
    frequency 0.0209195."""
    diagram = _diagram(tmp_path / "d")
    hopf = [p for p in diagram.points() if p["kind"] == "hopf" and "antisym" in p["block"]]
    assert len(hopf) == 1, diagram.points()
    assert hopf[0]["B"] == pytest.approx(14336.14, rel=1e-6)
    assert hopf[0]["frequency"] == pytest.approx(0.0209195, rel=1e-5)
    rows = diagram.rows()
    below = [r for r in rows if r["B"] < 14300.0]
    above = [r for r in rows if r["B"] > 14400.0]
    assert below and above and all(r["stable"] for r in below)
    assert not any(r["stable"] for r in above)


def test_a_resumed_diagram_has_the_points_of_an_uninterrupted_one(tmp_path):
    """Stopped after 5 points and continued from its folder by a new Diagram, the diagram has
    the same points and special points, bit for bit."""
    whole = _diagram(tmp_path / "whole")
    _diagram(tmp_path / "part", points=5)
    resumed = _diagram(tmp_path / "part")
    np.testing.assert_equal(resumed.rows(), whole.rows())  # NaN periods equal too
    np.testing.assert_equal(resumed.points(), whole.points())
    # the CPU account counts every point once, across the interruption
    steps = {name: n for name, (_, n) in whole.cost().items()}
    assert steps == {name: n for name, (_, n) in resumed.cost().items()}
    assert sum(steps.values()) > 5 and all(cpu > 0 for cpu, _ in resumed.cost().values())


@pytest.mark.slow
def test_a_fold_is_passed_and_located():
    """RPY's vertical branch from B = 5000 turns back in B near 35360 (and again near 15367:
    an S): pseudo-arclength follows it through the fold (B rises, then falls) and locates the
    fold between the two points around the turn, where the tangent's B component vanishes,
    beyond every point of the branch."""
    src = sources.load(DATA / "paper_states" / "flat_B005000.json", assignments=list(RPY))
    states = br.SteadyStates(src.scene, src.positions)
    problem = states.problem()
    p0 = br.parameter(src.scene.fibre.B)
    found = equilibrium.solve(states.system(p0), src.positions)
    u = states.pack(found.positions, found.velocity, found.omega)
    options = ct.Options(step=0.05, max_step=1.0, max_points=55, tol=1e-9, locate_tol=1e-10)
    branch = ct.start(problem, u, p0, options, detectors=(Fold(),), direction=1)
    ct.extend(problem, branch)
    folds = [s for s in branch.specials if s.kind == "fold"]
    assert len(folds) == 1, [math.exp(s.p) for s in folds]
    fold, k = math.exp(folds[0].p), folds[0].index
    assert folds[0].located and b_of(branch)[k] < fold and b_of(branch)[k + 1] < fold
    assert b_of(branch).max() <= fold * (1 + 1e-12)  # no point of the branch beyond it
    assert b_of(branch)[-1] < b_of(branch)[k + 1]  # and it goes on, back down in B
    assert abs(folds[0].tangent[-1]) < 1e-9
    assert fold == pytest.approx(35360.49, rel=1e-6)


def b_of(branch: ct.Branch) -> np.ndarray:
    """B at the branch's points."""
    return np.exp(branch.parameters())


@pytest.mark.slow
def test_command_writes_the_tables_and_the_figure(tmp_path):
    """``tiloop bifurcation START --B B_LO B_HI -o DIR --json``: branches.csv, points.csv, the
    figure, and the points as JSON; a second call on DIR computes nothing new."""
    out = tmp_path / "bif"
    cmd = [
        sys.executable,
        "-m",
        "tiloop",
        "bifurcation",
        str(TILTED),
        *[item for change in RPY for item in ("--set", change)],
        "--B",
        "13000",
        "15000",
        "-o",
        str(out),
        "--steady-only",
        "--json",
    ]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    points = json.loads(first.stdout)["points"]
    assert any(p["kind"] == "hopf" for p in points)
    with open(out / "branches.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {"B", "branch", "kind", "stable", "theta", "v_z"} <= set(rows[0])
    assert (out / "bifurcation.png").stat().st_size > 10_000
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and json.loads(again.stdout)["points"] == points


@pytest.mark.parametrize(
    ("orbit", "said"),
    [
        ([str(TILTED)], "a state file; give its period guess after it"),
        ([str(TILTED), "long"], "PERIOD is not a number"),
        ([str(TILTED), "-3"], "PERIOD must be positive"),
        ([str(TILTED), "300", str(TILTED)], "START and at most one PERIOD"),
    ],
)
def test_an_orbit_start_without_a_usable_period_is_an_input_error(tmp_path, capsys, orbit, said):
    from tiloop.cli import main

    argv = ["bifurcation", str(TILTED), "--B", "13000", "15000", "-o", str(tmp_path / "d")]
    assert main([*argv, "--orbit", *orbit]) == 2
    assert said in capsys.readouterr().err
    assert not (tmp_path / "d").exists()  # nothing computed, nothing written


def test_starts_of_other_physics_are_an_input_error_and_other_run_settings_are_not(
    tmp_path, capsys
):
    """Starts must share the fibre (apart from B), effects and hydrodynamics: another
    hydrodynamic model is refused before anything is computed; another run section is not
    (a certified run's state beside a t = 88000 run's)."""
    from tiloop.cli import main

    state = json.loads(TILTED.read_text())
    other = dict(state, scene=state["scene"].replace("lubrication = true", "lubrication = false"))
    assert other["scene"] != state["scene"]
    (tmp_path / "other.json").write_text(json.dumps(other))
    argv = ["bifurcation", str(TILTED), str(tmp_path / "other.json"), "--B", "13000", "15000"]
    assert main([*argv, "-o", str(tmp_path / "d")]) == 2
    assert "fibre, effects or hydrodynamics differ" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
    settled = dict(
        state,
        scene=state["scene"].replace('method = "auto"', 'method = "auto"\nstop = "attractor"'),
    )
    assert settled["scene"] != state["scene"]
    (tmp_path / "settled.json").write_text(json.dumps(settled))
    from tiloop.cli.bifurcation import _physics

    a = sources.load(TILTED).scene
    b = sources.load(tmp_path / "settled.json").scene
    assert a.run != b.run and _physics(a, 1.0) == _physics(b, 1.0)


@pytest.fixture(scope="module")
def rpy_orbits(tmp_path_factory):
    """RPY's diagram over B = 13000 .. 15000 with the rocking orbits born at its Hopf point."""
    return _diagram(tmp_path_factory.mktemp("orbits") / "d", orbits=True)


@pytest.mark.slow
def test_orbits_born_at_the_hopf_point_grow_as_the_square_root_of_the_distance(rpy_orbits):
    """Switched onto at RPY's Hopf point (B_c = 14336.14), the branch of rocking orbits lies
    on the side where the tilted state is unstable, its orbits stable (a supercritical
    Hopf bifurcation), their squared amplitude linear in B - B_c near it: a^2 / (B - B_c)
    constant to 2 % over the first points, the period 2 pi / omega_H at B_c (on RPY's branch a
    real multiplier passes +1 near 14799, beyond the points tested, the branch going on)."""
    diagram = rpy_orbits
    rows = [r for r in diagram.rows() if r["kind"] == "periodic"]
    assert len(rows) >= 4, [r["B"] for r in diagram.rows()]
    assert {r["branch"] for r in rows} == {"s0+.hopf1"}  # the symmetric pair's Hopf point at
    # 14475 is on the unstable branch: no orbit branch from there
    hopf = next(p for p in diagram.points() if p["kind"] == "hopf" and "antisym" in p["block"])
    assert hopf["B"] == pytest.approx(14336.14, rel=1e-6)
    near = [r for r in rows if 0 < r["B"] - hopf["B"] < 60.0]
    assert len(near) >= 3
    slopes = np.array([r["amplitude"] ** 2 / (r["B"] - hopf["B"]) for r in near])
    assert slopes.max() < 1.02 * slopes.min(), slopes
    assert all(r["stable"] for r in near)
    assert hopf["criticality"] == "supercritical"
    assert hopf["amplitude_slope"] == pytest.approx(np.median(slopes[:3]), rel=1e-12)
    nearest = min(near, key=lambda r: r["B"])
    assert nearest["period"] == pytest.approx(2 * math.pi / hopf["frequency"], rel=1e-2)


@pytest.mark.slow
def test_leading_multiplier_of_an_unstable_orbit_is_a_perturbations_growth(rpy_orbits):
    """Beyond 14799 a real multiplier above 1 makes the rocking orbits unstable (located
    as the pooled block's ``fold_of_cycles``; the fold test does not fire: no fold in B). On
    the last orbit computed, a 1e-5 d displacement along that multiplier's eigenvector returns
    one period later in a tight run (rtol 1e-10), the orbit's drift and turn undone, grown by
    mu - 1 to 1 % of mu - 1."""
    from tiloop.dynamics.floquet import monodromy
    from tiloop.dynamics.flow import FlowMap
    from tiloop.dynamics.orbit import turn_matrix

    diagram = rpy_orbits
    crossing = [p for p in diagram.points() if p["kind"] == "fold_of_cycles"]
    assert len(crossing) == 1, diagram.points()
    assert crossing[0]["B"] == pytest.approx(14798.54, abs=0.05)
    assert not any(p["kind"] == "fold" for p in diagram.points() if p["branch"] == "s0+.hopf1")
    branch = diagram.branches["s0+.hopf1"]
    point = branch.points[-1]
    orbits = diagram.problem("s0+.hopf1")
    found = orbits.orbit(point.u, point.p)
    system = orbits.system(point.p)
    m = monodromy(system, found)
    values, vectors = np.linalg.eig(m)
    real = np.flatnonzero(np.abs(values.imag) < 1e-9)
    k = real[np.argmax(values[real].real)]
    mu = float(values[k].real)
    assert mu > 1.01, values[real][:4]
    v = np.real(vectors[:, k]).reshape(-1, 3)
    v = v - v.mean(axis=0)
    v *= 1e-5 / np.abs(v).max()
    flow = FlowMap(system, rtol=1e-10, atol=1e-12)
    base = flow(found.positions, found.period)
    moved = flow(found.positions + v, found.period)
    back = (moved - base) @ turn_matrix(-found.turn).T
    growth = float(back.ravel() @ v.ravel() / (v.ravel() @ v.ravel()))
    assert growth - 1.0 == pytest.approx(mu - 1.0, rel=1e-2)


@pytest.mark.slow
def test_an_orbit_branch_starts_from_a_frame_on_the_orbit(rpy_orbits, tmp_path):
    """A branch of orbits started from a point of the rocking branch (as a run's frame would
    be, its period 1 % off) shoots the same orbit: the first point of each direction has that
    orbit's B and its period to 1e-7, and its multipliers' verdict."""
    branch = rpy_orbits.branches["s0+.hopf1"]
    point = branch.points[2]
    orbits = rpy_orbits.problem("s0+.hopf1")
    x0, period, _, _ = orbits.unpack(point.u)
    b = math.exp(point.p)
    src = sources.load(TILTED, assignments=list(RPY))
    diagram = Diagram(src.scene, tmp_path / "d", (13000.0, 15000.0))
    names = diagram.add_orbit_start("o0", x0, b, 1.01 * period)
    rows: dict[str, dict] = {}
    for r in diagram.rows():
        rows.setdefault(r["branch"], r)  # each branch's first point
    assert set(rows) == set(names) == {"o0+", "o0-"}
    first = [diagram.branches[name].points[0] for name in names]
    for start in first:
        assert math.exp(start.p) == pytest.approx(b, rel=1e-9)
        assert orbits.unpack(start.u)[1] == pytest.approx(period, rel=1e-7)
    source = [r for r in rpy_orbits.rows() if r["branch"] == "s0+.hopf1"][2]
    assert source["B"] == pytest.approx(b, rel=1e-12)
    assert rows["o0+"]["stable"] == rows["o0-"]["stable"] == source["stable"]
