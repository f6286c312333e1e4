"""The flow map over a time span and its exact Jacobian, by the variational equations.

Along the path ``x(t)`` of the motion from ``x0``, the Jacobian of the flow map,
``Phi(t) = d phi_t / d x0``, solves ``dPhi/dt = J(x(t)) Phi`` with ``Phi(0) = I``, ``J`` the
exact Jacobian of the bead velocities (:func:`tiloop.dynamics.jacobian.jacobian`, the
mobility's configuration derivative in closed form). Newton shooting for periodic orbits
(:func:`tiloop.dynamics.orbit.shoot`) and the Floquet multipliers
(:func:`tiloop.dynamics.floquet.monodromy`) take ``Phi`` from here: no flow map is
differenced, so ``Phi`` is as smooth in ``x0`` as the path, whatever the integrator's steps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tiloop.dynamics import jacobian
from tiloop.dynamics.flow import FlowMap
from tiloop.dynamics.integrate import Schedule
from tiloop.model.system import System

VARIATIONAL_STEPS = 64
"""Fewest steps of :func:`variational` over a span (three-stage Radau IIA, fifth order)."""

VARIATIONAL_STEP = 2.0
"""Longest step [tau_b] of :func:`variational`: fifth order in a step small against the
orbits' own time scales (rotation and shape change at 0.02-0.04 / tau_b)."""


def default_steps(span: float) -> int:
    """Steps of :func:`variational` over ``span`` [tau_b]: at least
    :data:`VARIATIONAL_STEPS`, none longer than :data:`VARIATIONAL_STEP`.

    Examples
    --------
    >>> default_steps(100.0), default_steps(315.0)
    (64, 158)
    """
    return max(VARIATIONAL_STEPS, math.ceil(span / VARIATIONAL_STEP))


_RADAU_C = np.array([(4.0 - np.sqrt(6.0)) / 10.0, (4.0 + np.sqrt(6.0)) / 10.0, 1.0])
_RADAU_A = np.array(
    [
        [(88.0 - 7.0 * np.sqrt(6.0)) / 360.0, (296.0 - 169.0 * np.sqrt(6.0)) / 1800.0,
         (-2.0 + 3.0 * np.sqrt(6.0)) / 225.0],
        [(296.0 + 169.0 * np.sqrt(6.0)) / 1800.0, (88.0 + 7.0 * np.sqrt(6.0)) / 360.0,
         (-2.0 - 3.0 * np.sqrt(6.0)) / 225.0],
        [(16.0 - np.sqrt(6.0)) / 36.0, (16.0 + np.sqrt(6.0)) / 36.0, 1.0 / 9.0],
    ]
)  # fmt: skip
"""Butcher tableau of the three-stage Radau IIA method (stiffly accurate: its last row is the
weights)."""


@dataclass(frozen=True)
class Variation:
    """The flow map over a span with its exact Jacobian, and the path they were taken along.

    Attributes
    ----------
    end : ndarray, shape (N, 3), float64 [d]
        ``phi_span(x0)``.
    phi : ndarray, shape (3N, 3N) or (3N, 3N + 1), float64
        ``d phi_span / d x0`` (dimensionless), with the parameter sensitivity ``S`` [d per
        unit of p] as a last column where forced.
    times : ndarray, shape (3 steps,), float64 [tau_b]
        The Radau stage times of the steps, the last the span.
    path : ndarray, shape (3 steps, N, 3), float64 [d]
        The shapes at ``times``.
    weights : ndarray, shape (3 steps,), float64 [tau_b]
        The method's quadrature weights at ``times`` (``h b_i``): ``weights @ f(path)`` is
        the integral of ``f`` over the span to fifth order.
    """

    end: np.ndarray
    phi: np.ndarray
    times: np.ndarray
    path: np.ndarray
    weights: np.ndarray


def variational(
    system: System,
    x0: np.ndarray,
    span: float,
    flow: FlowMap | None = None,
    steps: int | None = None,
    forcing: Callable[[np.ndarray], np.ndarray] | None = None,
    schedule: Schedule | None = None,
) -> Variation:
    """The flow map ``phi_span(x0)`` and its exact Jacobian ``d phi_span / d x0``, with the
    map's derivative in a parameter where ``forcing`` gives the forces' derivative.

    ``J`` is evaluated at the shapes of the path from ``x0`` (by ``flow``, one integration) at
    the stage times of ``steps`` equal steps, and the linear equations are integrated by the
    three-stage Radau IIA method: L-stable, so the stiff bonds' modes are damped as they are
    (their multipliers near 0, not near 1), fifth order on the slow ones. With ``forcing``
    (``x -> dF/dp`` at shape ``x``, the forces' derivative in a parameter that the mobility
    does not depend on), the sensitivity ``S = d phi_t / dp`` solves
    ``dS/dt = J S + mu dF/dp``, ``S(0) = 0``, on the same steps (``mu`` the one the
    Jacobian's linearization evaluated).

    Parameters
    ----------
    system : System
    x0 : ndarray, shape (N, 3), float64 [d]
    span : float [tau_b]
        Positive.
    flow : FlowMap, optional
        The path's integrator (default :class:`tiloop.dynamics.flow.FlowMap` of ``system``).
    steps : int, optional
        Default :func:`default_steps` of ``span``.
    forcing : callable, optional
        ``dF/dp`` at a shape (N, 3) [d], shape (N, 3) or (3N,) [G/N per unit of p].
    schedule : Schedule, optional
        The path's integrator steps, recorded or replayed (:meth:`FlowMap.path`).

    Returns
    -------
    Variation
        ``end = phi_span(x0)`` (the last stage time is the last step's end), ``phi =
        d phi_span / d x0`` (with ``forcing``, shape (3N, 3N + 1), its last column ``S``), and
        the path at the stage times.

    Raises
    ------
    ValueError
        For a span that is not positive.
    FlowError
        Where the path's integration fails.
    """
    if not span > 0:
        raise ValueError(f"the span must be a positive time [tau_b], got {span}")
    x0 = np.asarray(x0, dtype=np.float64).reshape(-1, 3)
    flow = flow or FlowMap(system)
    steps = default_steps(span) if steps is None else int(steps)
    h = span / steps
    times = ((np.arange(steps)[:, None] + _RADAU_C[None, :]) * h).ravel()
    path = flow.path(x0, np.concatenate([[0.0], times]), schedule)[1:]
    n3 = x0.size
    phi = np.eye(n3) if forcing is None else np.eye(n3, n3 + 1)
    for k in range(steps):
        shapes = path[3 * k : 3 * k + 3]
        linear = [jacobian.jacobian(system, x, check=False) for x in shapes]
        jac = [lin.matrix for lin in linear]
        # stages K_i = J_i (Phi + h sum_j a_ij K_j) + F_i: (I - h [a_ij J_i]) K = [J_i Phi + F_i]
        big = np.eye(3 * n3)
        for a in range(3):
            for b in range(3):
                big[a * n3 : (a + 1) * n3, b * n3 : (b + 1) * n3] -= h * _RADAU_A[a, b] * jac[a]
        rhs = [j @ phi for j in jac]
        if forcing is not None:
            for i, (x, lin) in enumerate(zip(shapes, linear, strict=True)):
                rhs[i][:, -1] += lin.mobility @ np.ravel(forcing(x))
        stages = np.linalg.solve(big, np.concatenate(rhs))
        phi = phi + h * sum(_RADAU_A[2, i] * stages[i * n3 : (i + 1) * n3] for i in range(3))
    weights = np.tile(h * _RADAU_A[2], steps)
    return Variation(end=path[-1], phi=phi, times=times, path=path, weights=weights)
