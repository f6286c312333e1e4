"""Flow maps of the loop's motion: the package's own integrator at tight tolerances.

A flow map ``phi_t(x)`` is the state at time ``t`` of the run started from ``x``. Shooting and
Floquet multipliers difference such maps, so they need maps far smoother than a run's
tolerances (:data:`RTOL`, :data:`ATOL`); the integrator's moving frame
(:class:`tiloop.dynamics.integrate.MovingFrame`) makes them cheap for orbits that drift and turn.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from tiloop.dynamics.integrate import Schedule, State, integrate
from tiloop.model.methods import Integrator
from tiloop.model.system import System

Flow = Callable[[np.ndarray, float], np.ndarray]
"""``flow(x (N, 3) [d], t [tau_b]) -> x(t) (N, 3) [d]``."""

RTOL, ATOL = 1e-9, 1e-11
"""Default tolerances [-, d] of a flow map: their finite differences need maps far smoother
than a run's."""


class FlowError(RuntimeError):
    """A flow map whose integration failed; the message names the integrator's cause."""


class FlowMap:
    """Flow maps of ``system`` by the package's integrator (``auto``: the stepwise BDF).

    Parameters
    ----------
    system : System
    rtol : float
    atol : float [d]
        Tolerances, acting on the shape in the frame moving with the loop.

    Examples
    --------
    >>> from tiloop.model.scene import loads
    >>> from tiloop.model.system import build
    >>> scene = loads('[fibre]\\nbeads = 6\\nB = 100\\n[hydrodynamics]\\nmodel = "free-draining"'
    ...               '\\n[run]\\nt_end = 1.0\\n')
    >>> from tiloop.run.initial import initial_positions
    >>> flow = FlowMap(build(scene))
    >>> x1 = flow(initial_positions(scene), 1.0)
    >>> x1.shape, flow.maps
    ((6, 3), 1)
    """

    def __init__(self, system: System, rtol: float = RTOL, atol: float = ATOL) -> None:
        self.system = system
        self.integrator = Integrator("auto", float(rtol), float(atol), 1 << 20)
        self.maps = 0
        """Integrations started so far (a flow map or a path each)."""

    def path(
        self, x: np.ndarray, times: np.ndarray, schedule: Schedule | None = None
    ) -> np.ndarray:
        """The states at ``times`` of the run started from ``x``.

        Parameters
        ----------
        x : ndarray, shape (N, 3), float64 [d]
        times : ndarray, shape (S,), float64 [tau_b], increasing from 0
        schedule : Schedule, optional
            The integrator's steps over ``times[-1]``: recorded into an empty one, replayed from
            a filled one (the path then a smooth function of ``x`` and of ``times[-1]``). Where
            the replay fails (a step's Newton iteration that does not converge from this start:
            a replayed step cannot be shortened), the path is integrated with steps of its own,
            recorded into ``schedule`` in place of the old ones.

        Returns
        -------
        ndarray, shape (S, N, 3), float64 [d]

        Raises
        ------
        FlowError
            Where the integration fails.
        """
        x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        if schedule is not None and schedule.recorded:
            try:
                return self._integrated(x, times, schedule)
            except FlowError:
                schedule.fractions.clear()
                schedule.orders.clear()
        return self._integrated(x, times, schedule)

    def _integrated(
        self, x: np.ndarray, times: np.ndarray, schedule: Schedule | None
    ) -> np.ndarray:
        self.maps += 1
        frames: list[np.ndarray] = [x]

        def keep(block_times: np.ndarray, positions: np.ndarray, state: State | None) -> None:
            frames.extend(np.array(positions, dtype=np.float64))

        start = State(0.0, x.ravel().copy(), None, 1, {})
        result = integrate(
            self.system, self.integrator, start, np.asarray(times), keep, schedule=schedule
        )
        if not result.success or len(frames) != len(times):
            raise FlowError(f"the flow map failed: {result.message}")
        return np.array(frames)

    def __call__(self, x: np.ndarray, span: float, schedule: Schedule | None = None) -> np.ndarray:
        """``phi_span(x)``, shape (N, 3) [d] (``schedule`` as for :meth:`path`)."""
        return self.path(x, np.array([0.0, float(span)]), schedule)[-1]
