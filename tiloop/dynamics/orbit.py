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
from scipy.sparse.linalg import LinearOperator, gmres

from tiloop.dynamics import symmetry
from tiloop.dynamics.equilibrium import rotation_generator
from tiloop.dynamics.spectrum import rigid_basis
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
    """

    multipliers: np.ndarray
    parities: list[str | None]
    flows: int

    def table(self, count: int = 8) -> list[dict]:
        """The first ``count`` multipliers as ``{"abs", "arg", "parity"}`` (arg in rad)."""
        return [
            {"abs": float(abs(m)), "arg": float(np.angle(m)), "parity": p}
            for m, p in zip(self.multipliers[:count], self.parities[:count], strict=True)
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
) -> PeriodicOrbit:
    """Newton-Krylov shooting for a periodic orbit through (near) ``start``.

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
        GMRES vectors per Newton iteration.
    log : callable, optional
    accept : float [d]
        After ``max_iterations`` without reaching ``tol``, the orbit is still returned (its
        ``residual`` says how well it closes) when the closure is below this.

    Raises
    ------
    OrbitError
        When Newton does not bring the closure below ``accept``.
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

    def equations(z):
        x, t, d, theta = unpack(z)
        x1 = flow(x, t)
        count[0] += 1
        c = x.mean(axis=0)
        closure = x1 - ((x - c) @ turn_matrix(theta).T + c + d)
        dx = (x - ref).ravel()
        return np.concatenate([closure.ravel(), c, [g_ref @ dx, f_ref @ dx]])

    x1 = flow(ref, period)
    count[0] += 1
    d0, theta0, _ = rigid_fit(ref, x1)
    z = np.concatenate([ref.ravel(), [period], d0, [theta0]])
    g = equations(z)
    norm = float(np.abs(g[:n3]).max())
    its = 0
    for its in range(1, max_iterations + 1):
        if log is not None:
            log(f"shooting iteration {its - 1}: closure {norm:.3g} d, period {z[n3]:.6g}")
        if norm < tol:
            its -= 1
            break
        scale = max(np.linalg.norm(z[:n3]), 1.0)

        def product(v, z=z, g=g, scale=scale):
            h = 1e-7 * scale / max(np.linalg.norm(v), 1e-300)
            return (equations(z + h * v) - g) / h

        op = LinearOperator((len(z), len(z)), matvec=product, dtype=np.float64)
        step, _ = gmres(op, -g, rtol=1e-4, restart=krylov, maxiter=1)
        z = z + step
        g = equations(z)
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


def from_frames(
    system: System,
    frames: np.ndarray,
    times: np.ndarray,
    period: float | None = None,
    flow: Flow | None = None,
    log: Callable[[str], None] | None = None,
    **options,
) -> PeriodicOrbit:
    """Shooting from the first of a run's frames, the period guessed from the frames.

    Parameters
    ----------
    system : System
    frames : ndarray, shape (F, N, 3), float64 [d]
    times : ndarray, shape (F,), float64 [tau_b]
    period : float [tau_b], optional
        Guess; default :func:`period_guess`.
    flow : callable, optional
    log : callable, optional
    **options
        For :func:`shoot`.
    """
    guess = period_guess(frames, times) if period is None else float(period)
    return shoot(system, frames[0], guess, flow=flow, log=log, **options)


def _arnoldi(apply: Callable[[np.ndarray], np.ndarray], basis: np.ndarray, m: int, seed: int):
    """Ritz values of ``basis^T A basis`` from ``m`` Arnoldi steps (``A`` maps the span of
    ``basis`` into itself up to rounding)."""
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
    return np.linalg.eigvals(h[:steps, :steps])


def floquet(
    system: System,
    orbit: PeriodicOrbit,
    count: int = 12,
    flow: Flow | None = None,
    krylov: int | None = None,
    step: float = 1e-6,
    seed: int = 0,
) -> Floquet:
    """The leading Floquet multipliers of ``orbit``, rigid and phase multipliers removed.

    Parameters
    ----------
    system : System
    orbit : PeriodicOrbit
    count : int
        Multipliers wanted.
    flow : callable, optional
    krylov : int, optional
        Arnoldi steps per parity block (default ``count + 8``).
    step : float [d]
        Size of the differenced perturbation.
    seed : int
        Of the Arnoldi start vector.
    """
    flow = flow or scipy_flow(system)
    x0 = orbit.positions
    x1 = flow(x0, orbit.period)
    flows = [1]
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
    mirrors = symmetry.commuting(symmetry.mirror_planes(x0))[:1] if orbit.turn == 0.0 else []
    m = krylov or count + 8
    values, parities = [], []
    for basis, signs in symmetry.symmetry_blocks(q, mirrors):
        ritz = _arnoldi(apply, basis, m, seed)
        values.append(ritz)
        word = None if not signs else ("symmetric" if signs[0] > 0 else "antisymmetric")
        parities += [word] * len(ritz)
    w = np.concatenate(values)
    order = np.argsort(-np.abs(w), kind="stable")
    return Floquet(w[order][:count], [parities[k] for k in order][:count], flows[0])
