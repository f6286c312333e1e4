"""The Jacobian of the full dynamics ``v(r) = mu(r) F(r)``, the mobility's own derivative included.

``J = mu dF/dr + C`` with ``C[3 i + a, 3 k + b] = sum_j,c (d mu_ij,ac / d r_kb) F_jc``. The forces'
Jacobian is analytic (:meth:`tiloop.model.system.System.total_jacobian`); ``C`` is taken by
central differences of ``mu(r) . F`` at fixed forces along each of the 3N coordinates, for every
pair (far field and lubrication alike), with a step whose truncation error is estimated on the
columns of the closest pair (:func:`mobility_derivative`).

The step: the mobility is smooth on the scale of the smallest surface gap (about 0.01 d between
bonded beads at l0 = 1.01 d), so the truncation error of a central difference is of order
``(h / gap)^2`` and the rounding error of order ``eps_mu / h``. With L = 2 + lubrication and
N = 36 the two balance near ``h = 3e-5 d`` at about ``3e-10 / tau_b`` per entry (largest entry
0.07 / tau_b); :data:`DEFAULT_STEP` is there.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from tiloop.model.system import System

DEFAULT_STEP = 5e-5
"""Central-difference step of the mobility's configuration derivative [d]."""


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
        Central-difference step of ``C``.
    step_error : float [1 / tau_b]
        Estimated truncation error of ``C`` (largest entry over the checked columns, from the
        steps ``h`` and ``2 h``: ``|C_h - C_2h| / 3``), or NaN where unchecked.
    mobility_evaluations : int
        Mobility evaluations spent (``6 N``, plus 6 for the check).
    cpu_seconds : float
        Process CPU time spent [s].
    """

    matrix: np.ndarray
    derivative: np.ndarray
    step: float
    step_error: float
    mobility_evaluations: int
    cpu_seconds: float


def _column(system: System, r: np.ndarray, f: np.ndarray, k: int, h: float) -> np.ndarray:
    """Central difference of ``mu(r) . f`` along coordinate ``k``, shape (3N,) [1 / tau_b]."""
    x = r.ravel().copy()
    x[k] += h
    plus = system.mobility.matrix(x.reshape(r.shape)) @ f
    x[k] -= 2.0 * h
    minus = system.mobility.matrix(x.reshape(r.shape)) @ f
    return (plus - minus) / (2.0 * h)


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


def mobility_derivative(
    system: System,
    positions: np.ndarray,
    forces: np.ndarray | None = None,
    step: float = DEFAULT_STEP,
    check: bool = True,
) -> tuple[np.ndarray, float, int]:
    """``C = (d mu / d r) . F`` at fixed forces, by central differences over all 3N coordinates.

    Parameters
    ----------
    system : System
    positions : ndarray, shape (N, 3), float64 [d]
        Best centred at the origin: the mobility depends on differences, and far from the
        origin their rounding enters ``C``.
    forces : ndarray, shape (N, 3) or (3N,), float64 [G/N], optional
        Default ``system.total_forces(positions)``.
    step : float [d]
        Central-difference step ``h``.
    check : bool
        Also difference the three columns of the closest bead with ``2 h`` and estimate the
        truncation error from the two (6 more mobility evaluations).

    Returns
    -------
    (ndarray, float, int)
        ``C`` of shape (3N, 3N), float64 [1 / tau_b]; the estimated truncation error of its
        entries [1 / tau_b] (NaN without ``check``); the mobility evaluations spent.

    Raises
    ------
    ValueError
        For a non-positive step, or where the mobility is undefined (overlapping spheres).
    """
    if not step > 0:
        raise ValueError(f"step must be a positive length [d], got {step}")
    r = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    f = (system.total_forces(r) if forces is None else np.asarray(forces, np.float64)).ravel()
    n3 = r.size
    out = np.empty((n3, n3))
    for k in range(n3):
        out[:, k] = _column(system, r, f, k, step)
    evaluations = 2 * n3
    error = float("nan")
    if check:
        bead = closest_pair(r)[0]
        worst = 0.0
        for k in range(3 * bead, 3 * bead + 3):
            coarse = _column(system, r, f, k, 2.0 * step)
            worst = max(worst, float(np.abs(coarse - out[:, k]).max()) / 3.0)
        error = worst
        evaluations += 6
    return out, error, evaluations


def jacobian(
    system: System, positions: np.ndarray, step: float = DEFAULT_STEP, check: bool = True
) -> Jacobian:
    """The full Jacobian ``J = mu dF/dr + (d mu / d r) F`` of the bead velocities.

    Parameters
    ----------
    system : System
    positions : ndarray, shape (N, 3), float64 [d]
    step : float [d]
        Central-difference step of the mobility's derivative (:func:`mobility_derivative`).
    check : bool
        Estimate the step's truncation error.

    Returns
    -------
    Jacobian

    Examples
    --------
    >>> from tiloop.model.system import build
    >>> from tiloop.model.scene import parse
    >>> scene = parse({"fibre": {"beads": 6, "B": 100.0}, "hydrodynamics": {"model": "rpy"},
    ...                "run": {"t_end": 1.0}})
    >>> from tiloop.dynamics.equilibrium import ring
    >>> jac = jacobian(build(scene), ring(6, 1.01))
    >>> jac.matrix.shape
    (18, 18)
    """
    start = time.process_time()
    r = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
    derivative, error, evaluations = mobility_derivative(system, r, step=step, check=check)
    matrix = system.mobility.matrix(r) @ system.total_jacobian(r) + derivative
    return Jacobian(
        matrix=matrix,
        derivative=derivative,
        step=float(step),
        step_error=error,
        mobility_evaluations=evaluations + 1,
        cpu_seconds=time.process_time() - start,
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
