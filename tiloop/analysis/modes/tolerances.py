"""The thresholds of the decision (:class:`Tolerances`) and the default analysis window."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def default_after(times: np.ndarray) -> float:
    """Start of the default analysis window: the middle of the run [tau_b].

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    """
    return float(times[0] + 0.5 * (times[-1] - times[0]))


@dataclass(frozen=True)
class Tolerances:
    """Thresholds of the classification rules.

    Attributes
    ----------
    min_frames : int
        Fewer frames in the window: transient.
    steady_deg : float [degrees]
        Largest distance of the last theta from theta_F for a converged steady (vertical or
        tilted) mode; largest drift of theta over the window of an oscillating mode.
    approach_deg : float [degrees]
        Largest RMS residual of the exponential approach fit for theta to count as a steady
        approach (no oscillation).
    oscillation_deg : float [degrees]
        Amplitude of theta oscillations below which they count as constant.
    vertical_deg : float [degrees]
        Distance of theta from 90 within which a frozen rotating loop stands vertically.
    fixed_position : float [d]
        Largest horizontal excursion of the centre of mass of the frozen rotating mode.
    rigid : float, dimensionless
        RMS change of the labelled shape (after removing translation and the best rotation
        about z), relative to the radius of gyration, for a fixed shape.
    invariant : float, dimensionless
        Standard deviation of the rotation-about-z invariants of the gyration tensor,
        relative to the mean squared radius of gyration, for a shape fixed up to rotation.
    symmetry : float, dimensionless
        RMS distance of the mirrored beads from the loop's polyline, relative to the radius
        of gyration, for a vertical symmetry plane.
    planar : float, dimensionless
        sqrt(smallest / middle eigenvalue of the gyration tensor) below which the loop is planar.
    min_turns : float
        Turns about z within the window that make a rotating mode.
    min_periods : float
        Periods within the window needed to fit a periodic mode.
    periodic_r2 : float
        Coefficient of determination of the harmonic fit above which a signal is periodic.
    spread_ratio : float
        Largest ratio of the fluctuations in the two halves of the window of a stationary
        signal (a growing or decaying oscillation exceeds it: transient).
    mirror_noise : float, dimensionless
        Misfit (as ``symmetry``) below which a lost mirror plane counts as regained; a kept
        plane counts as lost above ``symmetry``.
    settled_deg : float [degrees]
        Distance beyond the range theta keeps over the last ``min_window`` of the run that
        counts as a change of the run (a slow approach to a steady theta within it does not).
    min_window : float, dimensionless
        Shortest default window, as a fraction of the run, however late the run's last change.
    """

    min_frames: int = 32
    steady_deg: float = 0.5
    approach_deg: float = 0.1
    oscillation_deg: float = 0.2
    vertical_deg: float = 1.0
    fixed_position: float = 0.05
    rigid: float = 0.02
    invariant: float = 0.01
    symmetry: float = 0.03
    planar: float = 0.15
    min_turns: float = 1.0
    min_periods: float = 3.0
    periodic_r2: float = 0.9
    spread_ratio: float = 1.6
    mirror_noise: float = 1e-3
    settled_deg: float = 5.0
    min_window: float = 0.25
