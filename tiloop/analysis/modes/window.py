"""The analysed frames (:class:`Window`) and where they start (:func:`window_start`), the
whole-run series (:class:`Run`) and the small fits every mode's fit uses (straight lines,
periods, stationarity, harmonic series)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tiloop.analysis import fitting
from tiloop.analysis.fitting import Signal
from tiloop.analysis.modes.evolution import Change
from tiloop.analysis.modes.parameters import ModeResult, Parameters
from tiloop.analysis.modes.tolerances import Tolerances, default_after

HARMONICS = (1, 2, 3, 4, 5, 6)
"""Harmonics fitted to the strongly non-sinusoidal signals of rocking, GRTT, swinging and
flapping (theta folds at 90 degrees, the centre of mass zigzags)."""


@dataclass
class Window:
    """The analysed frames: times (F,), observables, positions relative to the centre of mass
    (F, N, 3), ``defined`` (F,) true where theta is defined and ``angles`` (F,) true where
    theta and phi are."""

    t: np.ndarray
    obs: dict[str, np.ndarray]
    relative: np.ndarray
    defined: np.ndarray
    angles: np.ndarray

    def theta(self) -> tuple[np.ndarray, np.ndarray]:
        """Times (K,) [tau_b] and theta (K,) [degrees] of the frames where theta is defined."""
        return self.t[self.defined], self.obs["theta"][self.defined]

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def span(self) -> tuple[float, float]:
        return float(self.t[0]), float(self.t[-1])

    def velocity(self, k: int) -> tuple[float, float]:
        """Mean centre-of-mass velocity component k and its error [d / tau_b]."""
        slope, err, _, _ = line_fit(self.t, self.obs["com"][:, k])
        return slope, err


@dataclass
class Run:
    """Whole-run series: times (F,) [tau_b], theta (F,) [degrees] and the polar angle of the
    sign-continuous normal (F,) [degrees, 0..180], both NaN where the normal is undefined;
    ``changed``, the time of the run's last change [tau_b] (None: none)."""

    times: np.ndarray
    theta: np.ndarray
    theta_signed: np.ndarray
    changed: float | None = None


SECOND_HALF = "the second half of the run"
"""How :func:`window_start` begins the words of a default window that is the run's second
half."""


def window_start(
    times: np.ndarray, change: Change | None, after: float | None, tol: Tolerances
) -> tuple[float, str]:
    """Start of the analysed window and how it was chosen, in words for the report.

    ``after`` where given; otherwise the middle of the run (:func:`default_after`), or the
    time the run settled after its last change (:func:`tiloop.analysis.modes.evolution.
    last_change`) where that is later, but no later than leaving ``tol.min_window`` of the run.

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    change : Change or None
    after : float or None [tau_b]
    tol : Tolerances

    Returns
    -------
    (start [tau_b], how)
    """
    last = "" if change is None else f"{change.what} at t = {change.time:g}"
    if change is not None and change.settled > change.time:
        last += f" (theta steady from t = {change.settled:g})"
    if after is not None:
        return float(after), "--after" + (f"; the run's last change: {last}" if last else "")
    middle = default_after(times)
    latest = float(times[-1] - tol.min_window * (times[-1] - times[0]))
    if change is None:
        return middle, f"{SECOND_HALF}: no change of its mirror or theta"
    if change.settled <= middle:
        return middle, f"{SECOND_HALF}; its last change, {last}, is earlier"
    if change.settled <= latest:
        return change.settled, f"after the run's last change: {last}"
    return latest, (
        f"the last {tol.min_window:.0%} of the run, the shortest window: its last change, "
        f"{last}, is later"
    )


def line_fit(t: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float]:
    """Slope, its error, intercept (at t[0]) and R^2 of a straight line fit."""
    fit = fitting.fit_trend(t, y)
    return fit.values["v"], fit.errors["v"], fit.values["c"], fit.r2[0]


def period_of(omega: float, sigma: float) -> tuple[float, float]:
    omega = abs(omega)
    if omega == 0:
        return math.inf, math.nan
    return 2 * math.pi / omega, 2 * math.pi * sigma / omega**2


def is_stationary(t: np.ndarray, y: np.ndarray, tolerance: float, ratio: float) -> bool:
    """No trend beyond ``tolerance`` or half the fluctuation, and the same spread in both halves
    (within a factor ``ratio``) unless both are below a tenth of ``tolerance``."""
    slope, _, intercept, _ = line_fit(t, y)
    drift = abs(slope * (t[-1] - t[0]))
    residual = y - (slope * (t - t[0]) + intercept)
    spread = float(residual.std())
    if drift > max(tolerance, 0.5 * spread):
        return False
    half = len(y) // 2
    s1, s2 = residual[:half].std(), residual[half:].std()
    if max(s1, s2) < 0.1 * tolerance:  # flat in both halves
        return True
    return 1.0 / ratio < (s1 + 1e-300) / (s2 + 1e-300) < ratio


def best_harmonic_fit(
    t: np.ndarray, signals: list[Signal], candidates: list[float]
) -> fitting.FitResult:
    """Fit the signals from each start frequency, highest first; a lower one replaces the fit
    only if it lowers the sum of 1 - R^2 by a fifth (and 1e-3), so a sub-harmonic with its extra
    freedom does not halve a period."""
    best, best_cost = None, math.inf
    for omega0 in sorted({c for c in candidates if c > 0}, reverse=True):
        fit = fitting.fit_harmonics(t, signals, omega0)
        cost = sum(1.0 - r for r in fit.r2)
        if best is None or cost < 0.8 * best_cost - 1e-3:
            best, best_cost = fit, cost
    if best is None:
        raise ValueError("no positive start frequency")
    return best


def as_transient(win: Window, reason: str, diag: dict, p: Parameters | None = None) -> ModeResult:
    return ModeResult(
        "transient", win.span, reason=reason, parameters=p or Parameters(), diagnostics=diag
    )
