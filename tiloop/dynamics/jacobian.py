"""The Jacobian of the full dynamics ``v(r) = mu(r) F(r)``, the mobility's own derivative included.

``J = mu dF/dr + C`` with ``C[3 i + a, 3 k + b] = sum_j,c (d mu_ij,ac / d r_kb) F_jc``. The forces'
Jacobian is analytic (:meth:`tiloop.model.system.System.total_jacobian`). ``mu`` and ``C`` come
from one linearization of the mobility (:meth:`tiloop.model.hydro.Mobility.linearization`:
free-draining, RPY in closed form, the multipole model by :mod:`tiloop.model.hydro.derivative`),
one mobility evaluation whose factorization the derivative reuses. A model without it would
be differenced, and :func:`mobility_derivative` is how
the exact one is checked and the baseline it is measured against: ``C`` taken by
differences of ``mu(r) . F`` at fixed forces along each of the 3N coordinates, for every pair
(far field and lubrication alike): central differences with steps ``h`` and ``2 h``, combined
by Richardson extrapolation into a fourth-order estimate (4 mobility evaluations a
coordinate), its error checked on the columns of the closest bead (:func:`mobility_derivative`).

The step: the mobility varies on the scale of the smallest surface gap (0.01 d between bonded
beads at rest, 0.003 d where a bond is compressed), so the truncation error of a central
difference is of order ``(h / gap)^2`` and that of the extrapolated one ``(h / gap)^4``, while
rounding gives about ``1e-14 / h``. Measured with L = 2 + lubrication, N = 36, at the tilted
B = 15000 state (gap 0.0026 d, largest entry of ``C`` 0.07 / tau_b): plain central differences
with ``h = 5e-5`` err by 5e-6 / tau_b on the closest bead's columns, the extrapolated ones by
4e-9; :func:`default_step` takes ``h = min(5e-5, gap / 50)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from tiloop.model.system import System

DEFAULT_STEP = 5e-5
"""Largest central-difference step of the mobility's configuration derivative [d]."""

GAP_FRACTION = 0.02
"""The step is at most this fraction of the smallest surface gap."""


@dataclass(frozen=True)
class Jacobian:
    """The Jacobian of the velocities at one configuration and what it cost.

    Attributes
    ----------
    matrix : ndarray, shape (3N, 3N), float64 [1 / tau_b]
        ``J = mu dF/dr + C``, flat index ``3 i + a`` (row: velocity, column: position).
    derivative : ndarray, shape (3N, 3N), float64 [1 / tau_b]
        ``C = (d mu / d r) . F``, the mobility's part.
    step : float [d]
        Central-difference step of ``C``; 0 where ``C`` is exact.
    step_error : float [1 / tau_b]
        Estimated error of ``C`` (largest change of the closest bead's columns when the step
        is halved), NaN where unchecked, 0 where ``C`` is exact.
    mobility_evaluations : int
        Mobility evaluations spent (differences: ``12 N + 1``, plus 12 for the check; exact:
        1, the linearization's, which ``mu`` and ``C`` share).
    cpu_seconds : float
        Process CPU time spent [s].
    method : str
        ``exact`` (the mobility's closed form) or ``differences``.
    mobility : ndarray, shape (3N, 3N), float64 [d / tau_b per G/N]
        ``mu`` at the configuration (velocities of other forces held there are ``mu @ f``
        without another evaluation).
    """

    matrix: np.ndarray
    derivative: np.ndarray
    step: float
    step_error: float
    mobility_evaluations: int
    cpu_seconds: float
    method: str = "differences"
    mobility: np.ndarray | None = None


def _column(system: System, r: np.ndarray, f: np.ndarray, k: int, h: float) -> np.ndarray:
    """Central difference of ``mu(r) . f`` along coordinate ``k``, shape (3N,) [1 / tau_b]."""
    x = r.ravel().copy()
    x[k] += h
    plus = system.mobility.matrix(x.reshape(r.shape)) @ f
    x[k] -= 2.0 * h
    minus = system.mobility.matrix(x.reshape(r.shape)) @ f
    return (plus - minus) / (2.0 * h)


def default_step(r: np.ndarray) -> float:
    """``min(DEFAULT_STEP, GAP_FRACTION * smallest surface gap)`` [d].

    Parameters
    ----------
    r : ndarray, shape (N, 3), float64 [d]
    """
    i, j = closest_pair(r)
    gap = float(np.linalg.norm(r[i] - r[j])) - 1.0
    return min(DEFAULT_STEP, GAP_FRACTION * max(gap, 1e-12))


def _extrapolated(system: System, r: np.ndarray, f: np.ndarray, k: int, h: float) -> np.ndarray:
    """Richardson extrapolation of the central differences with ``h`` and ``2 h``."""
    return (4.0 * _column(system, r, f, k, h) - _column(system, r, f, k, 2.0 * h)) / 3.0


def closest_pair(r: np.ndarray) -> tuple[int, int]:
    """The two beads with the smallest centre distance.

    Parameters
    ----------
    r : ndarray, shape (N, 3), float64 [d]
    """
    dist = np.linalg.norm(r[:, None, :] - r[None, :, :], axis=-1)
    dist[np.diag_indices_from(dist)] = np.inf
    i, j = np.unravel_index(int(np.argmin(dist)), dist.shape)
    return int(i), int(j)


def exact_derivative(
    system: System, positions: np.ndarray, forces: np.ndarray | None = None
) -> np.ndarray | None:
    """``C = (d mu / d r) . F`` in the mobility's closed form, or None where it has none.

    The mobility at ``positions`` is evaluated on the way and cached, so that
    :func:`force_part` at the same positions takes it from the cache.

    Parameters
    ----------
    system : System
    positions : ndarray, shape (N, 3), float64 [d]
    forces : ndarray, shape (N, 3) or (3N,), float64 [G/N], optional
        Default ``system.total_forces(positions)``.

    Returns
    -------
    ndarray, shape (3N, 3N), float64 [1 / tau_b], or None
    """
    r = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    f = system.total_forces(r) if forces is None else np.asarray(forces, np.float64)
    return system.mobility.configuration_derivative(r, f.reshape(r.shape))


def mobility_derivative(
    system: System,
    positions: np.ndarray,
    forces: np.ndarray | None = None,
    step: float | None = None,
    check: bool = True,
    extrapolate: bool = True,
) -> tuple[np.ndarray, float, int]:
    """``C = (d mu / d r) . F`` at fixed forces, by extrapolated central differences over all
    3N coordinates (the check of :func:`exact_derivative`, and ``C`` of the models that have
    no closed form).

    Parameters
    ----------
    system : System
    positions : ndarray, shape (N, 3), float64 [d]
        Best centred at the origin: the mobility depends on differences, and far from the
        origin their rounding enters ``C``.
    forces : ndarray, shape (N, 3) or (3N,), float64 [G/N], optional
        Default ``system.total_forces(positions)``.
    step : float [d], optional
        Central-difference step ``h`` (default :func:`default_step`).
    check : bool
        Also difference the three columns of the closest bead with ``h / 2`` and take the
        largest change as the error estimate (12 more mobility evaluations).
    extrapolate : bool
        Richardson extrapolation (fourth order, 4 evaluations a coordinate); False: plain
        central differences (second order, 2 a coordinate, enough for a Newton matrix).

    Returns
    -------
    (ndarray, float, int)
        ``C`` of shape (3N, 3N), float64 [1 / tau_b]; the estimated error of its entries
        [1 / tau_b] (NaN without ``check``); the mobility evaluations spent.

    Raises
    ------
    ValueError
        For a non-positive step, or where the mobility is undefined (overlapping spheres).
    """
    r = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    h = default_step(r) if step is None else float(step)
    if not h > 0:
        raise ValueError(f"step must be a positive length [d], got {step}")
    f = (system.total_forces(r) if forces is None else np.asarray(forces, np.float64)).ravel()
    n3 = r.size
    out = np.empty((n3, n3))
    difference = _extrapolated if extrapolate else _column
    for k in range(n3):
        out[:, k] = difference(system, r, f, k, h)
    evaluations = (4 if extrapolate else 2) * n3
    error = float("nan")
    if check:
        bead = closest_pair(r)[0]
        error = 0.0
        for k in range(3 * bead, 3 * bead + 3):
            finer = difference(system, r, f, k, 0.5 * h)
            error = max(error, float(np.abs(finer - out[:, k]).max()))
        evaluations += 6 * (2 if extrapolate else 1)
    return out, error, evaluations


def jacobian(
    system: System,
    positions: np.ndarray,
    step: float | None = None,
    check: bool = True,
    exact: bool = True,
) -> Jacobian:
    """The full Jacobian ``J = mu dF/dr + (d mu / d r) F`` of the bead velocities.

    Parameters
    ----------
    system : System
    positions : ndarray, shape (N, 3), float64 [d]
    step : float [d], optional
        Central-difference step of the mobility's derivative (:func:`mobility_derivative`),
        where it is not exact.
    check : bool
        Estimate the step's truncation error.
    exact : bool
        Take ``mu`` and ``C`` from the mobility's linearization where it has one (its closed
        form, :func:`exact_derivative`); False takes differences whatever the model (the
        baseline it is checked against).

    Returns
    -------
    Jacobian

    Examples
    --------
    >>> from tiloop.model.system import build
    >>> from tiloop.model.scene import parse
    >>> scene = parse({"fibre": {"beads": 6, "B": 100.0}, "hydrodynamics": {"model": "rpy"},
    ...                "run": {"t_end": 1.0}})
    >>> from tiloop.model.fibre import ring
    >>> jac = jacobian(build(scene), ring(6, 1.01))
    >>> jac.matrix.shape
    (18, 18)
    """
    start, counted = time.process_time(), system.mobility.evaluations
    r = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    linear = system.mobility.linearization(r, system.total_forces(r)) if exact else None
    if linear is not None:
        derivative, mu = linear.derivative(), linear.matrix
        h, error, method = 0.0, 0.0, "exact"
    else:
        h = default_step(r) if step is None else float(step)
        derivative, error, _ = mobility_derivative(system, r, step=h, check=check)
        mu, method = system.mobility.matrix(r), "differences"
    matrix = mu @ system.total_jacobian(r) + derivative
    return Jacobian(
        matrix=matrix,
        derivative=derivative,
        step=h,
        step_error=error,
        mobility_evaluations=system.mobility.evaluations - counted,
        cpu_seconds=time.process_time() - start,
        method=method,
        mobility=mu,
    )


def force_part(system: System, positions: np.ndarray) -> np.ndarray:
    """``mu dF/dr`` alone (one mobility evaluation), shape (3N, 3N), float64 [1 / tau_b].

    Parameters
    ----------
    system : System
    positions : ndarray, shape (N, 3), float64 [d]
    """
    r = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    return system.mobility.matrix(r) @ system.total_jacobian(r)
