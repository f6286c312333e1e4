"""The periodic orbit through a run's frame as the certified stop takes it: shot from the
frame with its period guess (:func:`tiloop.dynamics.orbit.shoot`), sampled over one period, and
its Floquet multipliers (:func:`tiloop.dynamics.floquet.floquet`), on the package's own flow
maps (:class:`tiloop.dynamics.flow.FlowMap`); and the paper's name of such an orbit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tiloop.analysis.modes import classify
from tiloop.dynamics import floquet, orbit
from tiloop.dynamics.flow import FlowMap
from tiloop.dynamics.orbit import PeriodicOrbit, turn_matrix
from tiloop.model.system import System

ORBIT_SAMPLES = 64
"""Frames of the converged orbit over one period, for its mean angle and amplitudes."""


@dataclass(frozen=True)
class LinearizedOrbit:
    """A periodic orbit found by shooting, its path over one period and its multipliers.

    Attributes
    ----------
    orbit : PeriodicOrbit
        The shot point (its ``residual`` the closure it reached [d]).
    samples : ndarray, shape (S,), float64 [tau_b]
        Times from the shot point, over one period.
    path : ndarray, shape (S, N, 3), float64 [d]
        The orbit's shapes at ``samples`` (lab frame from the shot point).
    multipliers : Floquet
        The leading Floquet multipliers, rigid and phase ones removed.
    """

    orbit: PeriodicOrbit
    samples: np.ndarray
    path: np.ndarray
    multipliers: floquet.Floquet


def linearized_orbit(
    system: System,
    start: np.ndarray,
    period: float,
    accept: float,
    flow: FlowMap | None = None,
    count: int = 8,
    log: Callable[[str], None] | None = None,
) -> LinearizedOrbit:
    """The periodic orbit through (near) ``start`` and its Floquet multipliers, as the
    certified stop takes them (:mod:`tiloop.run.certify`, steps 5 and 6): shooting on
    :class:`~tiloop.dynamics.flow.FlowMap` maps (:func:`tiloop.dynamics.orbit.shoot`: the
    period corrected along the flow, then Newton's method with the flow map's exact Jacobian),
    the path sampled at :data:`ORBIT_SAMPLES` steps on the map it closes on, and the
    multipliers from the monodromy matrix of the converged orbit's own variational equations
    (:func:`tiloop.dynamics.floquet.monodromy`), split by parity.

    Parameters
    ----------
    system : System
    start : ndarray, shape (N, 3), float64 [d]
    period : float [tau_b]
        Period guess.
    accept : float [d]
        Largest closure of a shot point kept.
    flow : FlowMap, optional
        The flow maps (its ``maps`` count what was spent, also where this raises).
    count : int
        Multipliers wanted.
    log : callable, optional
        Shooting's progress lines.

    Raises
    ------
    OrbitError
        No point closing to within ``accept``.
    FlowError
        A flow map that fails.
    """
    flow = flow or FlowMap(system)
    found = orbit.shoot(system, start, period, flow=flow, accept=accept, log=log)
    samples = np.linspace(0.0, found.period, ORBIT_SAMPLES + 1)
    path = flow.path(found.positions, samples, found.schedule)
    multipliers = floquet.floquet(system, found, count=count, flow=flow)
    return LinearizedOrbit(found, samples, path, multipliers)


def orbit_mode(found: PeriodicOrbit, samples: np.ndarray, path: np.ndarray) -> str:
    """The paper's name of the orbit (the analysis's classifier on six periods of the
    converged orbit, its drift and turn applied period by period), ``periodic`` if it
    names no oscillating mode."""
    periods = 6
    frames, times = [], []
    turn = turn_matrix(found.turn)
    x = path[:-1]
    for k in range(periods):
        c = x.mean(axis=1, keepdims=True)
        frames.append(x)
        times.append(samples[:-1] + k * found.period)
        x = (x - c) @ turn.T + c + found.drift
    record = _Frames(np.concatenate(times), np.concatenate(frames))
    try:
        mode = classify(record, after=0.0).mode
    except (ValueError, FloatingPointError, np.linalg.LinAlgError):
        return "periodic"
    return mode if mode in OSCILLATING else "periodic"


OSCILLATING = ("rocking", "swinging", "flapping", "tank_treading", "grtt")
"""Names of the paper's oscillating modes a certified orbit may take."""


class _Frames:
    """The three attributes of a trajectory :func:`tiloop.analysis.modes.classify` reads."""

    def __init__(self, times: np.ndarray, positions: np.ndarray) -> None:
        self.times, self.positions, self.closed = times, positions, True
