"""The evolution of theta over the whole run: the oscillation amplitude A_o(t) and its growth
rate, the time a band is reached for good, and the quasi-tilted plateau before a mode."""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import find_peaks

from tiloop.analysis import fitting


def oscillation_amplitude(
    times: np.ndarray, theta: np.ndarray, smallest: float = 1e-3
) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude A_o(t) of the oscillations of theta: half the change between successive extrema.

    Frames where theta is NaN are skipped. Extrema less prominent than ``smallest`` (noise)
    are ignored. Section 4 of the paper follows A_o(t) as a mode destabilises.

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    theta : ndarray, shape (F,), float64 [degrees]
    smallest : float [degrees]

    Returns
    -------
    t : ndarray, shape (K,), float64 [tau_b], midpoints between successive extrema
    amplitude : ndarray, shape (K,), float64 [degrees]

    Examples
    --------
    >>> t = np.arange(0.0, 1000.0)
    >>> _, a = oscillation_amplitude(t, 50 + 2 * np.sin(t / 10))
    >>> bool(np.allclose(a, 2, atol=1e-2))
    True
    """
    good = np.isfinite(theta)
    t, y = np.asarray(times, float)[good], np.asarray(theta, float)[good]
    if len(y) < 3:
        return np.empty(0), np.empty(0)
    peaks = np.concatenate(
        [find_peaks(y, prominence=smallest)[0], find_peaks(-y, prominence=smallest)[0]]
    )
    peaks.sort()
    if len(peaks) < 2:
        return np.empty(0), np.empty(0)
    return 0.5 * (t[peaks[1:]] + t[peaks[:-1]]), 0.5 * np.abs(np.diff(y[peaks]))


def oscillation_growth_rate(
    times: np.ndarray, theta: np.ndarray, smallest: float = 1e-3
) -> tuple[float, float, int]:
    """Exponential growth rate lambda of A_o(t) ~ exp(lambda t) (section 4 of the paper).

    ``ln A_o`` (:func:`oscillation_amplitude`) is fitted by a straight line from the first
    amplitude above ``smallest`` to the first that reaches a quarter of the largest (before the
    oscillation saturates).

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    theta : ndarray, shape (F,), float64 [degrees]
    smallest : float [degrees]

    Returns
    -------
    rate : float [1/tau_b], NaN with fewer than 4 amplitudes in the growth
    error : float [1/tau_b]
    count : int, amplitudes used
    """
    t, amplitude = oscillation_amplitude(times, theta, smallest)
    keep = amplitude >= smallest
    t, amplitude = t[keep], amplitude[keep]
    if len(amplitude) < 4:
        return math.nan, math.nan, int(len(amplitude))
    stop = int(np.nonzero(amplitude >= 0.25 * amplitude.max())[0][0]) + 1
    if stop < 4:
        return math.nan, math.nan, stop
    line = fitting.fit_trend(t[:stop], np.log(amplitude[:stop]))
    return line.values["v"], line.errors["v"], stop


def reached_at(times: np.ndarray, signal: np.ndarray, low: float, high: float) -> float | None:
    """Time from which ``signal`` stays within [low, high] to the end (NaN frames ignored).

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    signal : ndarray, shape (F,), float64

    Returns
    -------
    float [tau_b], or None when the last valid frame is outside.
    """
    good = np.isfinite(signal)
    t, y = times[good], signal[good]
    if len(y) == 0 or not low <= y[-1] <= high:
        return None
    outside = np.nonzero((y < low) | (y > high))[0]
    return float(t[0] if len(outside) == 0 else t[outside[-1] + 1])


def tilted_plateau(
    times: np.ndarray, theta: np.ndarray, end: float, tolerance: float
) -> tuple[float, float, float] | None:
    """The quasi-tilted stage before a mode sets in: the longest stretch before ``end`` where
    theta stays within ``tolerance`` of its median, made of at least three of fifty chunks of
    the run.

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    theta : ndarray, shape (F,), float64 [degrees]
    end : float [tau_b]
    tolerance : float [degrees]

    Returns
    -------
    (theta_t [degrees], start [tau_b], stop [tau_b]) or None
    """
    good = np.isfinite(theta) & (times < end)
    t, y = times[good], theta[good]
    chunk = (times[-1] - times[0]) / 50.0
    if len(t) < 30 or chunk <= 0:
        return None
    index = ((t - times[0]) // chunk).astype(int)
    labels = np.unique(index)
    medians = {k: float(np.median(y[index == k])) for k in labels}
    flat = {k for k in labels if np.ptp(y[index == k]) < tolerance}
    best: tuple[int, int] | None = None
    k = 0
    ordered = list(labels)
    while k < len(ordered):
        if ordered[k] not in flat:
            k += 1
            continue
        j = k
        while (
            j + 1 < len(ordered)
            and ordered[j + 1] == ordered[j] + 1
            and ordered[j + 1] in flat
            and abs(medians[ordered[j + 1]] - medians[ordered[k]]) < tolerance
        ):
            j += 1
        if best is None or j - k > best[1] - best[0]:
            best = (k, j)
        k = j + 1
    if best is None or best[1] - best[0] < 2:
        return None
    chosen = np.isin(index, ordered[best[0] : best[1] + 1])
    return float(np.median(y[chosen])), float(t[chosen][0]), float(t[chosen][-1])
