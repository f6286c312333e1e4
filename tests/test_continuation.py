"""The continuation engine and its bifurcations on toy systems with closed-form answers
(tiloop.dynamics.continuation, tiloop.dynamics.bifurcation).

Every special point is located to LOCATE = 1e-6 in the parameter; the periodic orbits are
shot with the variational equations of the toy's analytic Jacobian (:class:`Shooting`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tiloop.dynamics import bifurcation as bif
from tiloop.dynamics import continuation as cont

LOCATE = 1e-6
"""Tolerance of every location (the engine's default ``locate_tol``)."""

ORBIT_DETECTORS = (bif.Fold(), bif.UnitCircle(trivial=1))
"""The detectors of an orbit branch whose multipliers include the trivial one."""

STEADY_DETECTORS = (bif.Fold(), bif.Hopf(), bif.Pitchfork())


class Shooting:
    """Periodic orbits of ``x' = f(x, p)`` in R^n as zeros of a square system in
    ``u = (x0, T)``: ``(phi_T(x0) - x0, x0[section])``, the section ``x[section] = 0``.

    One integration (DOP853, rtol 1e-11) of the flow with its variational equations
    ``Phi' = f_x Phi`` and ``psi' = f_x psi + f_p`` gives the residual, its exact Jacobian
    ``[[Phi - I, f(x_T)], [e_section, 0]]``, its parameter derivative ``(psi, 0)`` and the
    monodromy ``Phi``, cached for the last ``(u, p)``.

    ``stability`` returns the eigenvalues of ``Phi`` (the trivial multiplier 1 among them),
    or with ``project`` those of the Poincare map's ``(I - f e_s^T / f_s) Phi`` (the trivial
    one sent to 0), per block of coordinates where ``blocks`` is given.
    """

    def __init__(self, f, f_x, f_p, n, section=1, blocks=None, project=False):
        self.f, self.f_x, self.f_p, self.n = f, f_x, f_p, n
        self.section, self.blocks, self.project = section, blocks, project
        self.integrations = 0
        self._key = None

    def _flow(self, u, p):
        key = (u.tobytes(), float(p))
        if key == self._key:
            return self._sol
        n = self.n

        def rhs(t, z):
            x = z[:n]
            a = self.f_x(x, p)
            phi = z[n : n + n * n].reshape(n, n)
            return np.concatenate(
                [self.f(x, p), (a @ phi).ravel(), a @ z[n + n * n :] + self.f_p(x, p)]
            )

        z0 = np.concatenate([u[:n], np.eye(n).ravel(), np.zeros(n)])
        sol = solve_ivp(
            rhs, (0.0, u[n]), z0, method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True
        )
        assert sol.success, sol.message
        self.integrations += 1
        self._key, self._sol = key, sol
        return sol

    def _end(self, u, p):
        z = self._flow(u, p).y[:, -1]
        n = self.n
        return z[:n], z[n : n + n * n].reshape(n, n), z[n + n * n :]

    def residual(self, u, p):
        x_t, _, _ = self._end(u, p)
        return np.append(x_t - u[: self.n], u[self.section])

    def jacobian(self, u, p):
        n = self.n
        x_t, phi, _ = self._end(u, p)
        out = np.zeros((n + 1, n + 1))
        out[:n, :n] = phi - np.eye(n)
        out[:n, n] = self.f(x_t, p)
        out[n, self.section] = 1.0
        return out

    def parameter_derivative(self, u, p):
        return np.append(self._end(u, p)[2], 0.0)

    def stability(self, u, p):
        x_t, phi, _ = self._end(u, p)
        if self.project:
            flow = self.f(x_t, p)
            phi = (
                np.eye(self.n) - np.outer(flow, np.eye(self.n)[self.section]) / flow[self.section]
            ) @ phi
        if self.blocks is None:
            return np.linalg.eigvals(phi)
        return {name: np.linalg.eigvals(phi[np.ix_(idx, idx)]) for name, idx in self.blocks.items()}

    def samples(self, u, p, count=32):
        """The orbit at ``count`` evenly spaced times over its period, shape (count, n)."""
        times = np.arange(count) * (u[self.n] / count)
        return self._flow(u, p).sol(times)[: self.n].T

    def problem(self, observables=None):
        return cont.Problem(
            self.residual, self.jacobian, self.parameter_derivative, self.stability, observables
        )


def steady(f, f_x, f_p, stability=None):
    """The problem ``f(u, p) = 0`` with the eigenvalues of ``f_x`` as its stability."""
    return cont.Problem(f, f_x, f_p, stability or (lambda u, p: np.linalg.eigvals(f_x(u, p))))


def kinds(branch):
    return [s.kind for s in branch.specials]


# (a) folds of a steady branch: the S-curve p = u - u^3


def s_curve():
    return steady(
        lambda u, p: np.array([p - u[0] + u[0] ** 3, u[1] - u[0] ** 2]),
        lambda u, p: np.array([[3.0 * u[0] ** 2 - 1.0, 0.0], [-2.0 * u[0], 1.0]]),
        lambda u, p: np.array([1.0, 0.0]),
    )


def s_curve_start(options):
    root = np.roots([1.0, 0.0, -1.0, -1.0])  # u^3 - u - 1 = 0: u - u^3 = -1
    u1 = float(root[np.abs(root.imag) < 1e-12].real[0])
    detectors = (bif.Fold(), bif.Hopf())
    return cont.start(s_curve(), np.array([u1, u1**2]), -1.0, options, detectors=detectors)


def test_folds_of_the_s_curve_are_passed_and_located():
    """Both folds of p = u - u^3 (at p = +-2/(3 sqrt 3), u = +-1/sqrt 3) are passed and
    located to LOCATE in p; the branch ends on its third sheet at p_max."""
    options = cont.Options(step=0.1, max_step=0.2, p_min=-1.5, p_max=1.0)
    branch = cont.extend(s_curve(), s_curve_start(options))
    assert branch.status == cont.AT_BOUND
    assert kinds(branch) == ["fold", "fold"]
    p_fold = 2.0 / (3.0 * math.sqrt(3.0))
    for special, sign in zip(branch.specials, (1.0, -1.0), strict=True):
        assert special.located
        assert abs(special.p - sign * p_fold) < LOCATE
        assert abs(special.u[0] - sign / math.sqrt(3.0)) < 10 * LOCATE
        assert abs(special.tangent[-1]) < LOCATE
    assert branch.points[-1].u[0] < -1.0 and branch.points[-1].p > 0.8
    residuals = [np.abs(s_curve().residual(pt.u, pt.p)).max() for pt in branch.points]
    assert max(residuals) <= options.tol
    assert branch.counters["residual"] < 200 and branch.counters["stability"] < 60


# (b) Hopf normal form, super- and subcritical


def hopf_field(s, omega=1.0, quadratic=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)):
    """``x' = p x - omega y + q1(x, y) + s x r^2``, ``y' = omega x + p y + q2(x, y) + s y r^2``
    with ``q1 = a1 x^2 + a2 x y + a3 y^2``, ``q2 = b1 x^2 + b2 x y + b3 y^2``: its field, its
    Jacobian, its parameter derivative and the multilinear forms B, C at the origin."""
    a1, a2, a3, b1, b2, b3 = quadratic

    def f(x, p):
        r2 = x[0] ** 2 + x[1] ** 2
        return np.array(
            [
                p * x[0] - omega * x[1] + a1 * x[0] ** 2 + a2 * x[0] * x[1] + a3 * x[1] ** 2
                + s * x[0] * r2,
                omega * x[0] + p * x[1] + b1 * x[0] ** 2 + b2 * x[0] * x[1] + b3 * x[1] ** 2
                + s * x[1] * r2,
            ]
        )  # fmt: skip

    def f_x(x, p):
        u, v = x
        return np.array(
            [
                [p + 2 * a1 * u + a2 * v + s * (3 * u * u + v * v),
                 -omega + a2 * u + 2 * a3 * v + 2 * s * u * v],
                [omega + 2 * b1 * u + b2 * v + 2 * s * u * v,
                 p + b2 * u + 2 * b3 * v + s * (u * u + 3 * v * v)],
            ]
        )  # fmt: skip

    def f_p(x, p):
        return np.array(x, dtype=float)

    def quadratic_form(x, y):
        return np.array(
            [
                2 * a1 * x[0] * y[0] + a2 * (x[0] * y[1] + x[1] * y[0]) + 2 * a3 * x[1] * y[1],
                2 * b1 * x[0] * y[0] + b2 * (x[0] * y[1] + x[1] * y[0]) + 2 * b3 * x[1] * y[1],
            ]
        )

    def cubic_form(x, y, z):
        return 2 * s * (x * (y @ z) + y * (x @ z) + z * (x @ y))

    return f, f_x, f_p, quadratic_form, cubic_form


def hopf_point(f, f_x, f_p):
    """The Hopf point of the origin's branch, p from -0.5 to 0.5."""
    options = cont.Options(step=0.1, max_step=0.3, p_min=-0.5, p_max=0.5)
    branch = cont.start(steady(f, f_x, f_p), np.zeros(2), -0.5, options, detectors=STEADY_DETECTORS)
    cont.extend(steady(f, f_x, f_p), branch)
    assert kinds(branch) == ["hopf"]
    return branch.specials[0]


@pytest.mark.parametrize("s", [-1.0, 1.0], ids=["supercritical", "subcritical"])
def test_hopf_normal_form(s):
    """x' = p x - y + s x r^2, y' = x + p y + s y r^2: the Hopf point p = 0, frequency 1
    (to LOCATE); l1 = 2 s in Kuznetsov's normalization (conj(q).q = 1, conj(p).q = 1), to
    1e-12; the orbits switched on there have r^2 = -p/s, so their squared amplitude
    |<p, x>|^2 = r^2/2 fits a slope -1/(2 s) in p (to 1e-6 relative), whose l1 is 2 s again
    and whose criticality is the sign of s."""
    f, f_x, f_p, b, c = hopf_field(s)
    hopf = hopf_point(f, f_x, f_p)
    assert hopf.located and abs(hopf.p) < LOCATE and abs(hopf.frequency - 1.0) < LOCATE
    matrix = f_x(hopf.u, hopf.p)
    l1 = bif.first_lyapunov(matrix, hopf.frequency, b, c)
    assert abs(l1 - 2.0 * s) < 1e-12

    shooting = Shooting(f, f_x, f_p, 2, section=1)
    _, adjoint = bif.hopf_vectors(matrix, hopf.frequency)
    problem = shooting.problem(
        lambda u, p: {"a2": bif.hopf_amplitude(shooting.samples(u, p), hopf.u, adjoint)}
    )
    guess = bif.hopf_orbit_guess(hopf, matrix, amplitude=0.05)
    on_section = np.array([(math.pi / 2 - np.angle(guess.eigenvector[1])) / guess.frequency])
    if guess.states(on_section)[0, 0] < 0.0:
        on_section += math.pi / guess.frequency
    u0 = np.append(guess.states(on_section)[0], guess.period)
    tangent = np.append(guess.direction(on_section)[0], [0.0, 0.0])
    options = cont.Options(step=0.02, max_step=0.05, p_min=-0.06, p_max=0.06, tol=1e-9)
    orbits = cont.start(problem, u0, hopf.p, options, tangent=tangent, name="orbits")
    cont.extend(problem, orbits)
    assert orbits.status == cont.AT_BOUND and len(orbits.points) >= 4
    p = orbits.parameters()
    r2 = orbits.states()[:, 0] ** 2
    assert np.abs(r2 + p / s).max() < 1e-8
    assert np.abs(orbits.states()[:, 2] - 2 * math.pi).max() < 1e-8
    fit = bif.fit_amplitude(p, np.array([pt.observables["a2"] for pt in orbits.points]), hopf.p)
    assert abs(fit.slope * (-2.0 * s) - 1.0) < 1e-6
    assert abs(fit.lyapunov(growth_slope=1.0, frequency=hopf.frequency) - 2.0 * s) < 1e-5
    assert fit.criticality(growth_slope=1.0) == ("supercritical" if s < 0 else "subcritical")


def test_first_lyapunov_with_quadratic_terms():
    """With quadratic terms and omega = 2, Kuznetsov's l1 is 2 a / omega, a the coefficient
    of Guckenheimer and Holmes (eq. 3.4.11) for the same system in its standard form
    (both closed forms), to 1e-12."""
    omega, s = 2.0, -0.7
    quadratic = (0.3, -1.1, 0.5, 0.9, 0.4, -0.6)
    a1, a2, a3, b1, b2, b3 = quadratic
    f, f_x, f_p, b, c = hopf_field(s, omega, quadratic)
    fxx, fxy, fyy, gxx, gxy, gyy = 2 * a1, a2, 2 * a3, 2 * b1, b2, 2 * b3
    a = (16 * s + (fxy * (fxx + fyy) - gxy * (gxx + gyy) - fxx * gxx + fyy * gyy) / omega) / 16
    l1 = bif.first_lyapunov(f_x(np.zeros(2), 0.0), omega, b, c)
    assert abs(l1 - 2.0 * a / omega) < 1e-12


# (c), (d) period doubling and torus of a cycle with a turning transverse plane


def cycle_with_plane(transverse, transverse_x, transverse_p):
    """``x' = x (1 - r^2) - y``, ``y' = y (1 - r^2) + x`` (the cycle r = 1, period 2 pi) and
    a transverse plane ``v' = transverse(x, v, p)``; its field, Jacobian, parameter
    derivative. ``transverse_x(x, v, p)`` is ``(d/d(x, y), d/dv)``, shapes (2, 2) each."""

    def f(z, p):
        x, y, v = z[0], z[1], z[2:]
        g = 1.0 - x * x - y * y
        return np.concatenate([[x * g - y, y * g + x], transverse(z[:2], v, p)])

    def f_x(z, p):
        x, y, v = z[0], z[1], z[2:]
        out = np.zeros((4, 4))
        out[:2, :2] = [
            [1 - 3 * x * x - y * y, -2 * x * y - 1],
            [1 - 2 * x * y, 1 - x * x - 3 * y * y],
        ]
        out[2:, :2], out[2:, 2:] = transverse_x(z[:2], v, p)
        return out

    def f_p(z, p):
        return np.concatenate([[0.0, 0.0], transverse_p(z[:2], z[2:], p)])

    return f, f_x, f_p


def orbit_branch(field, detectors, p_range=(-0.3, 0.3), blocks=None):
    shooting = Shooting(*field, 4, section=1, blocks=blocks)
    options = cont.Options(step=0.1, max_step=0.2, p_min=p_range[0], p_max=p_range[1], tol=1e-9)
    u0 = np.array([1.0, 0.0, 0.0, 0.0, 2.0 * math.pi])
    branch = cont.start(shooting.problem(), u0, p_range[0], options, detectors=detectors)
    return cont.extend(shooting.problem(), branch), shooting


def test_period_doubling():
    """The plane v = R(theta/2) w with w' = diag(p, -1) w, theta the cycle's phase: it turns
    by half a turn per period, v' = (R(theta/2) diag(p, -1) R(-theta/2) + J/2) v (single-valued
    in theta), so the multipliers are 1, exp(-4 pi), -exp(2 pi p), -exp(-2 pi): one period
    doubling at p = 0 (to LOCATE), multiplier -1 (to LOCATE), nothing else, in under 40
    integrations."""
    b = -1.0
    half = np.array([[0.0, -0.5], [0.5, 0.0]])

    def plane(xy, p):  # R(theta/2) diag(p, b) R(-theta/2) + J/2, with (cos, sin) = (x, y)
        s = np.array([[xy[0], xy[1]], [xy[1], -xy[0]]])
        return 0.5 * (p + b) * np.eye(2) + 0.5 * (p - b) * s + half

    def transverse_x(xy, v, p):
        return 0.5 * (p - b) * np.column_stack([[v[0], -v[1]], [v[1], v[0]]]), plane(xy, p)

    field = cycle_with_plane(
        lambda xy, v, p: plane(xy, p) @ v,
        transverse_x,
        lambda xy, v, p: 0.5 * (np.eye(2) + np.array([[xy[0], xy[1]], [xy[1], -xy[0]]])) @ v,
    )
    branch, shooting = orbit_branch(field, ORBIT_DETECTORS)
    assert kinds(branch) == ["period_doubling"]
    flip = branch.specials[0]
    assert flip.located and abs(flip.p) < LOCATE and abs(flip.multiplier + 1.0) < LOCATE
    assert shooting.integrations < 40


def test_torus():
    """v' = (p I + rho J) v, rho = (sqrt 5 - 1)/2: multipliers exp(2 pi p) exp(+-2 pi i rho):
    one torus (Neimark-Sacker) bifurcation at p = 0 (to LOCATE), |mu| = 1 and
    arg mu = 2 pi (1 - rho) (to LOCATE), nothing else."""
    rho = (math.sqrt(5.0) - 1.0) / 2.0
    turn = np.array([[0.0, -rho], [rho, 0.0]])
    field = cycle_with_plane(
        lambda xy, v, p: (p * np.eye(2) + turn) @ v,
        lambda xy, v, p: (np.zeros((2, 2)), p * np.eye(2) + turn),
        lambda xy, v, p: v.copy(),
    )
    branch, _ = orbit_branch(field, ORBIT_DETECTORS)
    assert kinds(branch) == ["torus"]
    torus = branch.specials[0]
    assert torus.located and abs(torus.p) < LOCATE
    assert abs(abs(torus.multiplier) - 1.0) < LOCATE
    assert abs(np.angle(torus.multiplier) - 2 * math.pi * (1.0 - rho)) < LOCATE


def test_symmetry_breaking_of_an_orbit_and_the_switch():
    """v1' = p v1 - v1^3, v2' = -v2 beside the cycle, symmetric under v -> -v: the symmetric
    orbit's antisymmetric multiplier exp(2 pi p) passes +1 at p = 0 (to LOCATE); the switch
    along the orbit problem's null vector finds the broken orbits v1^2 = p (to 1e-8)."""
    field = cycle_with_plane(
        lambda xy, v, p: np.array([p * v[0] - v[0] ** 3, -v[1]]),
        lambda xy, v, p: (np.zeros((2, 2)), np.diag([p - 3 * v[0] ** 2, -1.0])),
        lambda xy, v, p: np.array([v[0], 0.0]),
    )
    blocks = {"symmetric": [0, 1], "antisymmetric": [2, 3]}
    detectors = (
        bif.UnitCircle(block="antisymmetric", positive="symmetry_breaking"),
        bif.UnitCircle(block="symmetric", trivial=1),
    )
    branch, shooting = orbit_branch(field, detectors, blocks=blocks)
    assert kinds(branch) == ["symmetry_breaking"]
    broken = branch.specials[0]
    assert broken.located and abs(broken.p) < LOCATE and abs(broken.multiplier - 1.0) < LOCATE
    problem = shooting.problem()
    options = cont.Options(step=0.05, max_step=0.1, p_max=0.2, tol=1e-9)
    other = bif.switch_branch(problem, broken, 0.1, options)
    assert other.name == "0.symmetry_breaking" + str(broken.index)
    cont.extend(problem, other, steps=4)
    assert len(other.points) == 5
    for point in other.points:
        assert abs(point.u[2] ** 2 - point.p) < 1e-8 and point.p > 0.0
    assert abs(other.points[0].u[2] - 0.1) < 1e-8


@pytest.mark.slow
def test_fold_of_cycles():
    """r' = r (p + 2 r^2 - r^4), theta' = 1: orbits r^2 = 1 +- sqrt(1 + p) meet at p = -1;
    continued from the outer one through the fold onto the inner one, the fold (tangent) and
    the fold of cycles (radial multiplier through +1, the trivial one projected out) are both
    located at p = -1 (to LOCATE), multiplier 1 (to LOCATE)."""

    def f(x, p):
        g = p + 2 * (x @ x) - (x @ x) ** 2
        return np.array([x[0] * g - x[1], x[1] * g + x[0]])

    def f_x(x, p):
        r2 = x @ x
        g = p + 2 * r2 - r2**2
        dg = 4.0 * (1.0 - r2) * x
        return np.array(
            [[g + x[0] * dg[0], x[0] * dg[1] - 1.0], [x[1] * dg[0] + 1.0, g + x[1] * dg[1]]]
        )

    shooting = Shooting(f, f_x, lambda x, p: x.copy(), 2, section=1, project=True)
    problem = shooting.problem()
    detectors = (bif.Fold(), bif.UnitCircle())
    options = cont.Options(step=0.05, max_step=0.2, p_max=-0.6, tol=1e-9)
    r0 = math.sqrt(1.0 + math.sqrt(0.4))
    u0 = np.array([r0, 0.0, 2 * math.pi])
    branch = cont.start(problem, u0, -0.6, options, detectors=detectors, direction=-1)
    cont.extend(problem, branch)
    assert branch.status == cont.AT_BOUND
    assert sorted(kinds(branch)) == ["fold", "fold_of_cycles"]
    for special in branch.specials:
        assert special.located and abs(special.p + 1.0) < LOCATE
    assert abs(branch.specials[1].multiplier - 1.0) < LOCATE
    inner = branch.points[-1]
    assert abs(inner.u[0] ** 2 - (1.0 - math.sqrt(1.0 + inner.p))) < 1e-8


# (e) pitchfork with Z2 symmetry


def test_pitchfork_and_the_switch():
    """G = (p x - x^3, x^2 - y), symmetric under x -> -x: the trivial branch's antisymmetric
    eigenvalue p crosses 0 at p = 0 (located to LOCATE), no fold, no Hopf; the switch along
    the null vector x finds the broken branch x^2 = p, y = p (to 1e-10) on either side."""

    def g_u(u, p):
        return np.array([[p - 3 * u[0] ** 2, 0.0], [2 * u[0], -1.0]])

    problem = steady(
        lambda u, p: np.array([p * u[0] - u[0] ** 3, u[0] ** 2 - u[1]]),
        g_u,
        lambda u, p: np.array([u[0], 0.0]),
        lambda u, p: {"symmetric": [g_u(u, p)[1, 1]], "antisymmetric": [g_u(u, p)[0, 0]]},
    )
    options = cont.Options(step=0.1, max_step=0.2, p_min=-0.5, p_max=0.5)
    branch = cont.start(problem, np.zeros(2), -0.5, options, detectors=STEADY_DETECTORS)
    cont.extend(problem, branch)
    assert kinds(branch) == ["pitchfork"]
    pitchfork = branch.specials[0]
    assert pitchfork.located and abs(pitchfork.p) < LOCATE
    for side in (1.0, -1.0):
        broken = bif.switch_branch(problem, pitchfork, side * 0.1, options)
        assert abs(broken.points[0].u[0] - side * 0.1) < 1e-12
        cont.extend(problem, broken, steps=5)
        assert len(broken.points) == 6
        for point in broken.points:
            assert abs(point.u[0] ** 2 - point.p) < 1e-10 and abs(point.u[1] - point.p) < 1e-10
        assert np.all(np.diff(broken.parameters()) > 0.0)


# (f) a resumed branch is the uninterrupted one


def test_resume_gives_the_uninterrupted_branch(tmp_path):
    """20 steps, against 10 steps, save, load, 10 more: the same points, special points,
    step and counters, bit for bit (a fold in each half); the save leaves no temporary file."""
    options = cont.Options(step=0.1, max_step=0.3, p_min=-1.5, p_max=1.0)
    whole = cont.extend(s_curve(), s_curve_start(options), steps=20)
    half = cont.extend(s_curve(), s_curve_start(options), steps=10)
    path = tmp_path / "branch.npz"
    half.save(path)
    half.save(path)  # over the old one
    assert [p.name for p in tmp_path.iterdir()] == ["branch.npz"]
    resumed = cont.Branch.load(path)
    assert resumed.detectors == half.detectors and resumed.options == options
    cont.extend(s_curve(), resumed, steps=10)
    assert len(whole.points) == len(resumed.points) == 21
    assert kinds(whole) == kinds(resumed) == ["fold", "fold"]
    assert [s.index for s in resumed.specials] == [9, 19]
    for a, b in zip(whole.points, resumed.points, strict=True):
        assert np.array_equal(a.x, b.x) and np.array_equal(a.tangent, b.tangent)
        assert a.tests.keys() == b.tests.keys() and a.counts == b.counts
        assert np.array_equal(list(a.tests.values()), list(b.tests.values()), equal_nan=True)
        assert a.iterations == b.iterations
        assert np.array_equal(a.stability["all"], b.stability["all"])
    for a, b in zip(whole.specials, resumed.specials, strict=True):
        assert (a.p, a.value, a.index, a.label) == (b.p, b.value, b.index, b.label)
        assert np.array_equal(a.u, b.u)
    assert whole.step == resumed.step and whole.counters == resumed.counters
    again = cont.Branch.load(path)
    assert again.specials[0].frequency is None and len(again.points) == 11


# the detectors' contract and misuse


CROSSINGS = {
    "fold": ({}, {}, 0.1, -0.1),
    "hopf": ({"all": [-0.1 + 1j, -0.1 - 1j, -2.0]}, {"all": [0.1 + 1j, 0.1 - 1j, -2.0]}, 1, 1),
    "pitchfork": ({"antisymmetric": [-0.2], "symmetric": [0.5]},
                  {"antisymmetric": [0.2], "symmetric": [0.5]}, 1, 1),
    "multiplier": ({"all": [0.9, 0.1, -3.0]}, {"all": [1.1, 0.1, -3.0]}, 1, 1),
}  # fmt: skip
"""Per detector kind: stability before and after a crossing, and the tangent's p component at
each."""


@pytest.mark.parametrize("kind", sorted(bif.DETECTORS))
def test_every_detector_reads_its_crossing(kind):
    """Each registered detector: its count changes across a crossing of its kind and its
    value changes sign there; it survives its spec; its label starts with its kind."""
    assert set(CROSSINGS) == set(bif.DETECTORS)
    detector = bif.DETECTORS[kind]()
    before, after, t0, t1 = CROSSINGS[kind]
    readings = [detector.evaluate(stability_point(s, tp)) for s, tp in ((before, t0), (after, t1))]
    assert readings[0].count != readings[1].count
    assert readings[0].value * readings[1].value < 0.0
    assert cont.detector_from_spec(detector.spec()) == detector
    assert detector.label.startswith(kind)


def stability_point(stability, tp=1.0):
    """A point with the given stability blocks and the tangent's p component ``tp``."""
    return cont.Point(
        np.zeros(1),
        0.0,
        np.array([math.sqrt(1 - tp**2), tp]),
        stability={k: np.array(v, dtype=complex) for k, v in stability.items()},
    )


MULTIPLIER_CROSSINGS = {
    "fold_of_cycles": ("all", [0.9, 0.1], [1.1, 0.1], 1),
    "period_doubling": ("all", [-0.9, 0.1], [-1.1, 0.1], 1),
    "torus": ("all", [0.6 + 0.7j, 0.6 - 0.7j], [0.7 + 0.8j, 0.7 - 0.8j], 2),
    "symmetry_breaking": ("antisymmetric", [0.9], [1.1], 1),
}  # fmt: skip
"""Per kind: the block, its multipliers before and after the crossing, the change of count."""


@pytest.mark.parametrize("kind", sorted(MULTIPLIER_CROSSINGS))
def test_the_crossing_multiplier_names_the_point(kind):
    """UnitCircle: the count changes by the multipliers that leave the circle (two for a
    pair), the value changes sign, and the crossing multiplier gives the kind."""
    block, before, after, change = MULTIPLIER_CROSSINGS[kind]
    positive = "symmetry_breaking" if block == "antisymmetric" else "fold_of_cycles"
    detector = bif.UnitCircle(block=block, positive=positive)
    lo, hi = (detector.evaluate(stability_point({block: v})) for v in (before, after))
    assert hi.count - lo.count == change and lo.value * hi.value < 0.0
    assert detector.kind_of(lo.eigenvalue) == detector.kind_of(hi.eigenvalue) == kind


def test_a_pair_meeting_the_real_axis_changes_no_count():
    """Two multipliers outside the circle stay two when the complex pair they were becomes
    two real ones (a test by type saw a pair vanish and real ones appear there)."""
    detector = bif.UnitCircle()
    pair = detector.evaluate(stability_point({"all": [1.01 + 0.01j, 1.01 - 0.01j, 0.5]}))
    real = detector.evaluate(stability_point({"all": [1.03, 1.005, 0.5]}))
    assert pair.count == real.count == 2
    with pytest.raises(ValueError, match="positive must be"):
        bif.UnitCircle(positive="torus")


def pair_turning_real(q):
    """The cycle with the plane ``v' = A(p) v``, ``A = [[p, 1], [p - q, p]]``: multipliers
    ``exp(2 pi (p +- sqrt(p - q)))``, a complex pair for ``p < q``, two real ones beyond."""

    def plane(p):
        return np.array([[p, 1.0], [p - q, p]])

    return cycle_with_plane(
        lambda xy, v, p: plane(p) @ v,
        lambda xy, v, p: (np.zeros((2, 2)), plane(p)),
        lambda xy, v, p: np.array([v[0], v[0] + v[1]]),
    )


def test_a_torus_just_before_the_pair_turns_real():
    """v' = A(p) v, A = [[p, 1], [p - q, p]] beside the cycle (q = 0.01): multipliers
    exp(2 pi (p +- sqrt(p - q))). The complex pair leaves the circle at p = 0 (a torus,
    arg mu = 2 pi sqrt(q)), meets the real axis outside it at p = q, and the smaller real
    multiplier comes back through +1 at p = (1 - sqrt(1 - 4 q)) / 2: two crossings in one
    step of the branch, both located (to LOCATE), the first named a torus."""
    q = 0.01
    field = pair_turning_real(q)
    branch, _ = orbit_branch(field, ORBIT_DETECTORS)
    assert kinds(branch) == ["torus", "fold_of_cycles"], kinds(branch)
    torus, back = branch.specials
    assert torus.located and abs(torus.p) < LOCATE
    assert abs(abs(torus.multiplier) - 1.0) < LOCATE
    assert abs(abs(np.angle(torus.multiplier)) - 2 * math.pi * math.sqrt(q)) < 1e-5
    assert back.located and abs(back.p - (1 - math.sqrt(1 - 4 * q)) / 2) < LOCATE
    assert abs(back.multiplier - 1.0) < LOCATE


def test_redetect_locates_what_new_test_functions_see():
    """A branch continued with the fold test only, then watched by UnitCircle: the torus of
    the toy above is located between its stored points as if it had been watched all along."""
    q = 0.01
    field = pair_turning_real(q)
    branch, shooting = orbit_branch(field, (bif.Fold(),))
    assert not branch.specials
    cont.redetect(shooting.problem(), branch, ORBIT_DETECTORS)
    assert kinds(branch) == ["torus", "fold_of_cycles"]
    assert abs(branch.specials[0].p) < LOCATE
    assert all("multiplier" in point.counts for point in branch.points)


def test_misuse_raises():
    bad = cont.Problem(lambda u, p: np.zeros(3), lambda u, p: np.eye(2), lambda u, p: np.zeros(2))
    with pytest.raises(ValueError, match="residual returned shape"):
        cont.start(bad, np.zeros(2), 0.0)
    with pytest.raises(ValueError, match="min_step"):
        cont.Options(step=1e-9, min_step=1e-8)
    with pytest.raises(ValueError, match="needs the problem's stability"):
        no_stability = cont.Problem(
            lambda u, p: u - p, lambda u, p: np.eye(1), lambda u, p: -np.ones(1)
        )
        cont.start(no_stability, np.zeros(1), 0.0, detectors=(bif.Hopf(),))
    with pytest.raises(ValueError, match="share a label"):
        cont.start(s_curve(), np.zeros(2), 0.0, detectors=(bif.Fold(), bif.Fold()))
    with pytest.raises(ValueError, match="not a Detector"):
        cont.detector_from_spec({"class": "tiloop.dynamics.continuation.Options"})


def test_a_start_off_the_branch_is_a_result():
    """No solution of u^2 + 1 = p near p = 0: the branch has no point and a negative status;
    extending it raises."""
    problem = cont.Problem(
        lambda u, p: np.array([u[0] ** 2 + 1.0 - p]),
        lambda u, p: np.array([[2.0 * u[0]]]),
        lambda u, p: np.array([-1.0]),
    )
    branch = cont.start(problem, np.array([0.3]), 0.0)
    assert branch.status == cont.NOT_STARTED and not branch.points
    with pytest.raises(ValueError, match="no point"):
        cont.extend(problem, branch)


def test_a_pair_split_at_plus_one_is_a_real_crossing():
    """A crossing multiplier within ``resonance_tol`` of 1 is named as a real one through +1
    (the split pair of a real multiplier meeting the trivial one), a pair farther out a
    torus."""
    assert bif.UnitCircle().kind_of(0.99999977 - 6.8e-4j) == "fold_of_cycles"
    broken = bif.UnitCircle(block="antisymmetric", positive="symmetry_breaking")
    assert broken.kind_of(1.0 + 6.8e-4j) == "symmetry_breaking"
    assert bif.UnitCircle().kind_of(np.exp(0.05j)) == "torus"
