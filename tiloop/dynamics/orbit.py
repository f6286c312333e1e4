"""Periodic orbits in the frame of the loop (rocking, swinging, flapping) and their Floquet
multipliers.

A periodic orbit returns to its shape after a period ``T`` up to a rigid motion the dynamics is
invariant under: ``phi_T(x0) = R_z(theta) (x0 - c0) + c0 + d``, with ``phi_T`` the flow map over
``T``, ``c0`` the centre of mass of ``x0``, ``d`` the drift per period [d] and ``theta`` the turn
about the vertical per period [rad]. Unknowns ``(x0, T, d, theta)``, 3N + 5; equations: the
closure (3N), the centre of mass of ``x0`` at the origin (3), no turn of ``x0`` against the start
(1), and a Poincare section through the start, ``<f, x0 - x_start> = 0`` with ``f`` the start's
shape velocity (its rigid part removed) (1). Newton's method with GMRES on finite differences of
the flow map (matrix free, one integration per product; the fast modes contract strongly over a
period, so few products are needed).

The flow map integrates ``system.rhs`` with :func:`scipy.integrate.solve_ivp` (BDF with the
Jacobian ``mu dF/dr``, tight tolerances); a caller may pass its own ``flow`` (for instance the
package's own integrator) instead.

Floquet multipliers: the eigenvalues of ``M = R_z(-theta) D phi_T(x0)`` on the complement of
the rigid modes and of the flow direction (whose multipliers are 1), by Arnoldi on finite
differences of the flow map; where ``x0`` has a vertical mirror plane, separately in its
symmetric and antisymmetric subspaces (``M`` maps each to itself), so each multiplier comes with
its parity. A multiplier leaving the unit circle at -1 is a flip (period doubling), at +1 a
fold (or a pitchfork where it breaks a mirror), as a complex pair a torus (Neimark-Sacker)
bifurcation.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline
from scipy.sparse.linalg import LinearOperator, gmres

from tiloop.dynamics import symmetry
from tiloop.dynamics.equilibrium import rotation_generator
from tiloop.dynamics.spectrum import DRIFT_OVERLAP, loop_normal, rigid_basis
from tiloop.model.system import System

Flow = Callable[[np.ndarray, float], np.ndarray]
"""``flow(x (N, 3) [d], t [tau_b]) -> x(t) (N, 3) [d]``."""


class OrbitError(RuntimeError):
    """Shooting did not converge, or the frames show no period."""


@dataclass(frozen=True)
class PeriodicOrbit:
    """A shape that recurs after ``period`` up to a drift and a turn about the vertical.

    Attributes
    ----------
    positions : ndarray, shape (N, 3), float64 [d]
        A point of the orbit, centre of mass at the origin.
    period : float [tau_b]
    drift : ndarray, shape (3,), float64 [d]
        Displacement of the centre of mass per period.
    turn : float [rad]
        Turn about the vertical per period.
    residual : float [d]
        Largest closure error ``|phi_T(x0) - R x0 - d|``.
    iterations : int
        Newton iterations.
    flows : int
        Flow-map integrations spent.
    cpu_seconds : float
    """

    positions: np.ndarray
    period: float
    drift: np.ndarray
    turn: float
    residual: float
    iterations: int
    flows: int
    cpu_seconds: float


@dataclass(frozen=True)
class Floquet:
    """Leading Floquet multipliers of a periodic orbit, rigid and phase ones removed.

    Attributes
    ----------
    multipliers : ndarray, shape (K,), complex128, dimensionless
        Sorted by modulus, largest first.
    parities : list of str or None
        ``symmetric``/``antisymmetric`` about the first mirror plane of the orbit's point,
        None without one.
    flows : int
        Flow-map integrations spent.
    drift : ndarray, shape (K,), float64, optional
        Overlap (0 .. 1) of each multiplier's Ritz vector with the beads' drift along the loop
        (the turn of the bead chain about the loop's normal, outside the rigid and phase
        modes); None where the orbit's point has no defined normal.
    errors : ndarray, shape (K,), float64, optional
        Arnoldi residual ``|M y - mu y|`` of each Ritz pair (unit ``y``), dimensionless: how
        well the multiplier is converged.
    """

    multipliers: np.ndarray
    parities: list[str | None]
    flows: int
    drift: np.ndarray | None = None
    errors: np.ndarray | None = None

    def quasi_neutral(self) -> np.ndarray:
        """Which multipliers belong to the beads' drift along the loop, shape (K,), bool
        (overlap above :data:`tiloop.dynamics.spectrum.DRIFT_OVERLAP`, as for eigenvalues)."""
        if self.drift is None:
            return np.zeros(len(self.multipliers), dtype=bool)
        return self.drift > DRIFT_OVERLAP

    def leading_index(self) -> int:
        """Index of the multiplier of largest modulus that is not the beads' drift."""
        candidates = np.flatnonzero(~self.quasi_neutral())
        return int(candidates[0]) if len(candidates) else 0

    def table(self, count: int = 8) -> list[dict]:
        """The first ``count`` multipliers as ``{"abs", "arg", "parity"}`` (arg in rad)."""
        return [
            {"abs": float(abs(m)), "arg": float(np.angle(m)), "parity": p}
            for m, p in zip(self.multipliers[:count], self.parities[:count], strict=True)
        ]

    def rows(self, count: int = 8) -> list[dict]:
        """:meth:`table` with ``drift`` (true for the beads' quasi-neutral drift) and
        ``error`` (the Arnoldi residual, NaN where unknown)."""
        flags = self.quasi_neutral()
        errors = self.errors if self.errors is not None else np.full(len(flags), np.nan)
        return [
            {**row, "drift": bool(q), "error": float(e)}
            for row, q, e in zip(self.table(count), flags[:count], errors[:count], strict=True)
        ]


def scipy_flow(system: System, rtol: float = 1e-9, atol: float = 1e-11) -> Flow:
    """A flow map by :func:`scipy.integrate.solve_ivp` (BDF, Jacobian ``mu dF/dr``).

    Parameters
    ----------
    system : System
    rtol : float
    atol : float [d]
        Absolute tolerance; the shape is integrated about its centre of mass (the drift is
        added back), so ``atol`` acts on the shape.
    """

    def flow(x: np.ndarray, t: float) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        c = x.mean(axis=0)
        sol = solve_ivp(
            system.rhs,
            (0.0, float(t)),
            (x - c).ravel(),
            method="BDF",
            jac=system.jacobian,
            rtol=rtol,
            atol=atol,
        )
        if not sol.success:
            raise OrbitError(f"the flow map failed at t = {sol.t[-1]:.6g}: {sol.message}")
        return sol.y[:, -1].reshape(-1, 3) + c

    return flow


def turn_matrix(theta: float) -> np.ndarray:
    """Rotation about +z by ``theta`` [rad], shape (3, 3)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rigid_fit(x0: np.ndarray, x1: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The drift and turn about the vertical that best map shape ``x0`` onto ``x1``.

    Parameters
    ----------
    x0, x1 : ndarray, shape (N, 3), float64 [d]

    Returns
    -------
    (ndarray, float, float)
        Drift of the centre of mass (3,) [d], turn [rad], and the largest remaining distance
        of a bead [d].
    """
    a = x0 - x0.mean(axis=0)
    b = x1 - x1.mean(axis=0)
    theta = float(
        np.arctan2(
            np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]),
            np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]),
        )
    )
    mismatch = float(np.abs(b - a @ turn_matrix(theta).T).max())
    return x1.mean(axis=0) - x0.mean(axis=0), theta, mismatch


def period_guess(frames: np.ndarray, times: np.ndarray) -> float:
    """The first recurrence of the shape of ``frames[0]`` (up to drift and turn) [tau_b].

    Parameters
    ----------
    frames : ndarray, shape (F, N, 3), float64 [d]
    times : ndarray, shape (F,), float64 [tau_b]

    Raises
    ------
    OrbitError
        When the frames show no recurrence.
    """
    d = np.array([rigid_fit(frames[0], f)[2] for f in frames])
    if len(d) < 5:
        raise OrbitError("too few frames to find a period")
    far = 0.5 * d.max()
    size = float(np.abs(frames[0] - frames[0].mean(axis=0)).max())
    left = np.flatnonzero(d > far)
    if d.max() < 1e-8 * max(size, 1.0) or not len(left):
        raise OrbitError("the frames do not change shape: a steady state, not an orbit")
    k0 = left[0]
    rest = d[k0:]
    back = np.flatnonzero(rest < 0.25 * far)
    if not len(back):
        raise OrbitError("the shape of the first frame does not come back within the frames")
    start = k0 + back[0]
    stop = start
    while stop + 1 < len(d) and d[stop + 1] < d[stop]:
        stop += 1
    k = stop
    if 0 < k < len(d) - 1:  # parabola through the minimum and its neighbours
        y0, y1, y2 = d[k - 1], d[k], d[k + 1]
        denom = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / denom if denom > 0 else 0.0
        return float(times[k] - times[0] + shift * (times[k + 1] - times[k]))
    return float(times[k] - times[0])


def _shape_velocity(system: System, x: np.ndarray) -> np.ndarray:
    v = system.mobility.velocities(x, system.total_forces(x)).ravel()
    rb = rigid_basis(x)
    return v - rb @ (rb.T @ v)


MAX_STEP = 0.1
"""Largest bead displacement [d] of one shooting step (longer steps are shortened along their
direction): a full Newton step from a rough start can stretch a bond beyond the FENE
maximum, where the flow map has no value."""

HALVINGS = 4
"""Most halvings of a shooting step whose closure did not decrease (backtracking)."""

TURN_FREE = 1e-9
"""Largest turn per period [rad] of an orbit counted as not turning (a shot orbit's fitted
turn is zero to rounding only): its multipliers are then split by mirror parity."""

PERIOD_CORRECTIONS = 2
"""Most corrections of the period guess along the flow before Newton (one flow map each).
Newton-Krylov resolves a closure along the flow direction poorly: from the B = 40000 run's
frames (rtol 1e-5) 99.4 % of the closure lay along the shape velocity, and three Newton
iterations of eight Krylov vectors each took it only from 4.70e-4 to 4.61e-4 d."""


def shoot(
    system: System,
    start: np.ndarray,
    period: float,
    flow: Flow | None = None,
    tol: float = 1e-8,
    max_iterations: int = 8,
    krylov: int = 30,
    log: Callable[[str], None] | None = None,
    accept: float = 1e-4,
    max_step: float = MAX_STEP,
    budget: int | None = None,
    gmres_tol: float = 1e-4,
    difference: float | None = None,
) -> PeriodicOrbit:
    """Newton-Krylov shooting for a periodic orbit through (near) ``start``.

    Each step is limited to ``max_step`` (largest bead displacement, and a tenth of the period)
    and backtracked: halved (at most :data:`HALVINGS` times) until the largest residual of the
    equations decreases; a trial whose flow map fails (a bond beyond its maximum extension,
    a non-finite state) counts as no decrease.

    Parameters
    ----------
    system : System
    start : ndarray, shape (N, 3), float64 [d]
        A frame on (or near) the orbit.
    period : float [tau_b]
        Period guess.
    flow : callable, optional
        Flow map (default :func:`scipy_flow`).
    tol : float [d]
        Convergence: largest closure error.
    max_iterations : int
    krylov : int
        GMRES vectors per Newton iteration (one flow map each).
    log : callable, optional
    accept : float [d]
        After ``max_iterations`` without reaching ``tol``, or where no step decreases the
        residual, the orbit is still returned (its ``residual`` says how well it closes) when
        the closure is below this.
    max_step : float [d]
        Longest bead displacement of one step.
    budget : int, optional
        Most flow maps to spend; reaching it raises :class:`OrbitError`.
    gmres_tol : float
        Relative residual at which GMRES stops early.
    difference : float [d], optional
        Norm of the differenced perturbation of the Jacobian-vector products; default 1e-7
        of the unknowns' norm, right for a flow map smooth to rounding. An adaptive
        integrator's map is smooth only for perturbations that keep its step sequence: give
        it a step well above its global error (see :data:`tiloop.run.certify.ORBIT_STEP`).

    Raises
    ------
    OrbitError
        When Newton does not bring the closure below ``accept``, no step decreases the
        residual, or the budget is spent.
    """
    t0 = time.process_time()
    flow = flow or scipy_flow(system)
    ref = np.asarray(start, dtype=np.float64).reshape(-1, 3)
    ref = ref - ref.mean(axis=0)
    n3 = ref.size
    g_ref = rotation_generator(ref).ravel()
    g_ref /= np.linalg.norm(g_ref)
    f_ref = _shape_velocity(system, ref)
    f_ref /= max(np.linalg.norm(f_ref), 1e-300)
    count = [0]

    def unpack(z):
        return z[:n3].reshape(-1, 3), z[n3], z[n3 + 1 : n3 + 4], z[n3 + 4]

    def mapped(x: np.ndarray, t: float) -> np.ndarray:
        if budget is not None and count[0] >= budget:
            raise OrbitError(f"shooting spent its budget of {budget} flow maps")
        count[0] += 1
        return flow(x, t)

    def residual(z, x1):
        """The equations at ``z`` given the flow map ``x1`` of its shape over its period."""
        x, t, d, theta = unpack(z)
        c = x.mean(axis=0)
        closure = x1 - ((x - c) @ turn_matrix(theta).T + c + d)
        dx = (x - ref).ravel()
        return np.concatenate([closure.ravel(), c, [g_ref @ dx, f_ref @ dx]])

    def equations(z):
        x, t = unpack(z)[:2]
        return residual(z, mapped(x, t))

    def trial(z):
        """The equations at ``z``, None where the flow map fails there."""
        if not (z[n3] > 0.0 and np.all(np.isfinite(z))):
            return None
        try:
            g = equations(z)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            return None
        except OrbitError as exc:
            if "budget" in str(exc):
                raise
            return None
        return g if np.all(np.isfinite(g)) else None

    def started(t):
        """The unknowns with shape ``ref`` and period ``t``, drift and turn fitted to its flow
        map, and their equations; None where the map fails."""
        try:
            x1 = mapped(ref, t)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            return None
        d1, theta1, _ = rigid_fit(ref, x1)
        z1 = np.concatenate([ref.ravel(), [t], d1, [theta1]])
        g1 = residual(z1, x1)
        return (z1, g1, x1) if np.all(np.isfinite(g1)) else None

    first = started(period)
    if first is None:
        raise OrbitError("the flow map fails at the start")
    z, g, x1 = first
    for _ in range(PERIOD_CORRECTIONS):
        # A period guess off by dT leaves a closure f dT along the flow at the return (the
        # shape velocity f, rigid motions removed): removed by one map at T + dT.
        f1 = _shape_velocity(system, x1)
        dt = -float(f1 @ g[:n3]) / max(float(f1 @ f1), 1e-300)
        if not abs(dt) < 0.1 * z[n3]:
            break
        better = started(z[n3] + dt)
        if better is None or not np.abs(better[1][:n3]).max() < np.abs(g[:n3]).max():
            break
        z, g, x1 = better
    norm = float(np.abs(g[:n3]).max())
    its = 0
    for its in range(1, max_iterations + 1):
        if log is not None:
            log(f"shooting iteration {its - 1}: closure {norm:.3g} d, period {z[n3]:.6g}")
        if norm < tol:
            its -= 1
            break
        scale = max(np.linalg.norm(z[:n3]), 1.0)
        size = 1e-7 * scale if difference is None else difference

        def product(v, z=z, g=g, size=size):
            h = size / max(np.linalg.norm(v), 1e-300)
            return (equations(z + h * v) - g) / h

        op = LinearOperator((len(z), len(z)), matvec=product, dtype=np.float64)
        step, _ = gmres(op, -g, rtol=gmres_tol, restart=krylov, maxiter=1)
        longest = float(np.linalg.norm(step[:n3].reshape(-1, 3), axis=1).max())
        shrink = min(1.0, max_step / max(longest, 1e-300), 0.1 * z[n3] / max(abs(step[n3]), 1e-300))
        step = shrink * step
        merit = float(np.abs(g).max())
        for _ in range(HALVINGS + 1):
            g_new = trial(z + step)
            if g_new is not None and float(np.abs(g_new).max()) < merit:
                break
            step = 0.5 * step
        else:
            if norm < accept:
                break
            raise OrbitError(
                f"no shooting step decreases the residual {merit:.3g} d (iteration {its})"
            )
        z, g = z + step, g_new
        norm = float(np.abs(g[:n3]).max())
    else:
        if not norm < accept:
            raise OrbitError(
                f"shooting reached closure {norm:.3g} d > {accept:g} d after {its} iterations"
            )
    x, t, d, theta = unpack(z)
    return PeriodicOrbit(
        positions=x - x.mean(axis=0),
        period=float(t),
        drift=np.asarray(d, dtype=np.float64),
        turn=float(theta),
        residual=norm,
        iterations=its,
        flows=count[0],
        cpu_seconds=time.process_time() - t0,
    )


def _arnoldi(apply: Callable[[np.ndarray], np.ndarray], basis: np.ndarray, m: int, seed: int):
    """Ritz pairs of ``basis^T A basis`` from ``m`` Arnoldi steps (``A`` maps the span of
    ``basis`` into itself up to rounding): values (m,), unit vectors in full coordinates
    (3N, m) and the residual norms ``|A y - mu y|`` (m,)."""
    k = basis.shape[1]
    m = min(m, k)
    rng = np.random.default_rng(seed)
    q = np.zeros((k, m + 1))
    h = np.zeros((m + 1, m))
    v = rng.standard_normal(k)
    q[:, 0] = v / np.linalg.norm(v)
    steps = m
    for j in range(m):
        w = basis.T @ apply(basis @ q[:, j])
        for i in range(j + 1):  # modified Gram-Schmidt, twice
            h[i, j] = q[:, i] @ w
            w -= h[i, j] * q[:, i]
        for i in range(j + 1):
            c = q[:, i] @ w
            h[i, j] += c
            w -= c * q[:, i]
        h[j + 1, j] = np.linalg.norm(w)
        if h[j + 1, j] < 1e-14:
            steps = j + 1
            break
        q[:, j + 1] = w / h[j + 1, j]
    values, y = np.linalg.eig(h[:steps, :steps])
    y = y / np.linalg.norm(y, axis=0)
    errors = np.abs(h[steps, steps - 1] * y[-1, :]) if steps < h.shape[0] else np.zeros(steps)
    return values, basis @ (q[:, :steps] @ y), errors


def floquet(
    system: System,
    orbit: PeriodicOrbit,
    count: int = 12,
    flow: Flow | None = None,
    krylov: int | None = None,
    step: float = 1e-6,
    seed: int = 0,
    base: np.ndarray | None = None,
) -> Floquet:
    """The leading Floquet multipliers of ``orbit``, rigid and phase multipliers removed.

    The multiplier of the beads' drift along the loop (near 1: exactly neutral for a
    continuous ring) is identified by the overlap of its Ritz vector with the drift direction
    (:attr:`Floquet.drift`, :meth:`Floquet.quasi_neutral`), as
    :meth:`tiloop.dynamics.spectrum.Spectrum.quasi_neutral` does for eigenvalues; it stays in
    the list, flagged.

    Parameters
    ----------
    system : System
    orbit : PeriodicOrbit
    count : int
        Multipliers wanted.
    flow : callable, optional
    krylov : int, optional
        Arnoldi steps per parity block (default ``count + 8``), one flow map each.
    step : float [d]
        Size of the differenced perturbation.
    seed : int
        Of the Arnoldi start vector.
    base : ndarray, shape (N, 3), float64 [d], optional
        ``flow(orbit.positions, orbit.period)`` where the caller has it (saves a flow map).
    """
    flow = flow or scipy_flow(system)
    x0 = orbit.positions
    flows = [0]
    if base is None:
        x1 = flow(x0, orbit.period)
        flows[0] += 1
    else:
        x1 = np.asarray(base, dtype=np.float64).reshape(-1, 3)
    back = turn_matrix(-orbit.turn)

    def apply(v: np.ndarray) -> np.ndarray:
        flows[0] += 1
        moved = flow(x0 + step * v.reshape(-1, 3), orbit.period)
        return ((moved - x1) @ back.T).ravel() / step

    phase = _shape_velocity(system, x0)
    cols = [rigid_basis(x0)]
    if np.linalg.norm(phase) > 1e-12:
        cols.append((phase / np.linalg.norm(phase))[:, None])
    q = sla.null_space(np.concatenate(cols, axis=1).T)
    turning = abs(orbit.turn) > TURN_FREE  # a mirror plane commutes with no turn about z
    mirrors = [] if turning else symmetry.commuting(symmetry.mirror_planes(x0))[:1]
    m = krylov or count + 8
    values, vectors, errors, parities = [], [], [], []
    for basis, signs in symmetry.symmetry_blocks(q, mirrors):
        ritz, vec, err = _arnoldi(apply, basis, m, seed)
        values.append(ritz)
        vectors.append(vec)
        errors.append(err)
        word = None if not signs else ("symmetric" if signs[0] > 0 else "antisymmetric")
        parities += [word] * len(ritz)
    w = np.concatenate(values)
    v = np.concatenate(vectors, axis=1)
    order = np.argsort(-np.abs(w), kind="stable")[:count]
    slide = np.cross(loop_normal(x0), x0 - x0.mean(axis=0)).ravel()
    slide = q @ (q.T @ slide)  # its part outside the rigid and phase modes
    length = float(np.linalg.norm(slide))
    drift = None
    if length > 1e-9 * float(np.abs(x0).max()):
        drift = np.abs(slide @ v[:, order].conj()) / (length * np.linalg.norm(v[:, order], axis=0))
    return Floquet(
        w[order],
        [parities[k] for k in order],
        flows[0],
        drift=drift,
        errors=np.concatenate(errors)[order],
    )


@dataclass(frozen=True)
class Recurrence:
    """Returns of a run's frames to a Poincare section through their last frame.

    Attributes
    ----------
    times : ndarray, shape (C,), float64 [tau_b]
        Crossing times of the section (same direction as the last frame), last one the last
        frame's time.
    points : ndarray, shape (C, N, 3), float64 [d]
        The shapes there, centred and turned about z onto the last frame.
    period : float [tau_b]
        Mean interval of the last ``min(C - 1, 3)`` crossings.
    spread : float [tau_b]
        Largest difference of those intervals from ``period``.
    residual : float [d]
        Largest bead distance between the last two section points: how well the shape
        recurs after one period.
    """

    times: np.ndarray
    points: np.ndarray
    period: float
    spread: float
    residual: float


def recurrence(times: np.ndarray, frames: np.ndarray, near: float = 0.25) -> Recurrence:
    """The returns of ``frames`` to the section through their last frame.

    The frames are centred and turned about z onto the last one; the section is the
    hyperplane through it normal to its velocity (a centred difference of the cubic spline
    through the frames). Crossings in the same direction whose shape is within
    ``near`` of the largest excursion from the last frame count as returns; their times and
    shapes come from the cubic spline (no evaluation of the model).

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    frames : ndarray, shape (F, N, 3), float64 [d]
    near : float
        Fraction of the largest excursion.

    Raises
    ------
    OrbitError
        When the frames cross the section fewer than three times (two periods).

    Examples
    --------
    >>> t = np.arange(0.0, 120.0, 1.0)
    >>> ring = np.array([[np.cos(a), np.sin(a), 0.0] for a in np.linspace(0, 6, 8)])
    >>> frames = ring[None] + 0.1 * np.sin(2 * np.pi * t / 37.5)[:, None, None] * ring[None]
    >>> round(recurrence(t, frames).period, 4)
    37.5
    """
    t = np.asarray(times, dtype=np.float64)
    x = np.asarray(frames, dtype=np.float64)
    if len(t) < 8:
        raise OrbitError("too few frames to find a period")
    ref = x[-1] - x[-1].mean(axis=0)
    aligned = np.empty_like(x)
    for k, f in enumerate(x):
        _, theta, _ = rigid_fit(f, ref)
        aligned[k] = (f - f.mean(axis=0)) @ turn_matrix(theta).T
    flat = aligned.reshape(len(t), -1)
    spline = CubicSpline(t, flat)
    normal = spline(t[-1], 1)
    speed = float(np.linalg.norm(normal))
    excursion = np.abs(flat - flat[-1]).max(axis=1).reshape(-1)
    if speed == 0.0 or excursion.max() == 0.0:
        raise OrbitError("the frames do not change shape: a steady state, not an orbit")
    normal = normal / speed
    s = (flat - flat[-1]) @ normal
    found = []
    for k in np.flatnonzero((s[:-2] < 0.0) & (s[1:-1] >= 0.0)):
        lo, hi = t[k], t[k + 1]
        for _ in range(60):  # bisection on the spline
            mid = 0.5 * (lo + hi)
            if (spline(mid) - flat[-1]) @ normal < 0.0:
                lo = mid
            else:
                hi = mid
        tc = 0.5 * (lo + hi)
        point = spline(tc)
        if np.abs(point - flat[-1]).max() <= near * excursion.max():
            found.append((tc, point))
    found.append((float(t[-1]), flat[-1]))
    if len(found) < 3:
        raise OrbitError(f"the frames return to their last shape {len(found) - 1} times")
    crossing = np.array([c for c, _ in found])
    points = np.array([p for _, p in found]).reshape(len(found), -1, 3)
    intervals = np.diff(crossing)[-3:]
    period = float(intervals.mean())
    residual = float(np.linalg.norm(points[-1] - points[-2], axis=1).max())
    return Recurrence(crossing, points, period, float(np.abs(intervals - period).max()), residual)
