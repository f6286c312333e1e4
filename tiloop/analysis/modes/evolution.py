"""The evolution over the whole run: the oscillation amplitude A_o(t) of theta and its growth
rate, when the oscillation set in, the time a band is reached for good, the quasi-tilted plateau
before a mode, and the run's last change (a mirror plane lost, theta leaving for good the band
it ends in, the oscillation setting in) with the time the run settles after it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tiloop.analysis import fitting
from tiloop.analysis.modes.geometry import mirror_candidates, mirror_errors
from tiloop.analysis.modes.tolerances import Tolerances, default_after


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
    t, y = extrema(times, theta, smallest)
    if len(y) < 2:
        return np.empty(0), np.empty(0)
    return 0.5 * (t[1:] + t[:-1]), 0.5 * np.abs(np.diff(y))


def extrema(
    times: np.ndarray, theta: np.ndarray, smallest: float = 1e-3
) -> tuple[np.ndarray, np.ndarray]:
    """The maxima and minima of theta in time order (NaN frames skipped, extrema less prominent
    than ``smallest`` ignored).

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    theta : ndarray, shape (F,), float64 [degrees]
    smallest : float [degrees]

    Returns
    -------
    t : ndarray, shape (E,), float64 [tau_b]
    value : ndarray, shape (E,), float64 [degrees]
    """
    from scipy.signal import find_peaks  # scipy.signal's import costs 0.4 s: used here only

    good = np.isfinite(theta)
    t, y = np.asarray(times, float)[good], np.asarray(theta, float)[good]
    if len(y) < 3:
        return np.empty(0), np.empty(0)
    peaks = np.concatenate(
        [find_peaks(y, prominence=smallest)[0], find_peaks(-y, prominence=smallest)[0]]
    )
    peaks.sort()
    return t[peaks], y[peaks]


ONSET_FRACTION = 0.1
"""An oscillation has set in once its half swings stay above this fraction of the smallest
amplitude it keeps at the end of the run."""


def oscillation_onset(
    times: np.ndarray, theta: np.ndarray, final: float, smallest: float = 1e-3
) -> float | None:
    """When the oscillation the run ends in set in: the extremum that ends the last half swing
    smaller than :data:`ONSET_FRACTION` of ``final`` (the first extremum where there is none).

    A slow drift of theta before the oscillation (a loop tilting from its start) is no part of
    it, however much of the oscillation's range it crosses.

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    theta : ndarray, shape (F,), float64 [degrees]
    final : float [degrees], the smallest amplitude A_o over the end of the run
    smallest : float [degrees]

    Returns
    -------
    float [tau_b], or None where theta has no extremum.

    Examples
    --------
    A tilt from 16 to 55 degrees with a ripple of 0.5, then a swing of 30 from t = 1000: the
    swing sets in at the ripple's last extremum before it.

    >>> t = np.arange(0.0, 3000.0)
    >>> tilt = 16.0 + 39.0 * (1.0 - np.exp(-t / 300.0))
    >>> theta = tilt + np.where(t < 1000.0, 0.5, 30.0) * np.sin(t / 50.0)
    >>> round(oscillation_onset(t, theta, 30.0))
    811
    """
    t, y = extrema(times, theta, smallest)
    if len(t) == 0:
        return None
    small = np.nonzero(0.5 * np.abs(np.diff(y)) < ONSET_FRACTION * final)[0]
    return float(t[small[-1] + 1] if len(small) else t[0])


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


CHUNKS = 64
"""Stretches of equal length the run is cut into to follow its mirror plane."""

SAMPLES = 8
"""Frames checked per stretch."""

REFINED = 256
"""Most frames checked to time a change of the mirror within the two stretches around it."""

END_STRETCH = 0.2
"""The end of the run whose theta range a settled theta keeps, as a fraction of the shortest
window (so that a change within the shortest window is seen)."""


@dataclass(frozen=True)
class Change:
    """The run's last change and when it settled.

    Attributes
    ----------
    time : float [tau_b]
        When it happened.
    what : str
        Which change: ``"the mirror broke"``, ``"theta settled"`` or ``"the oscillation set
        in"``.
    settled : float [tau_b]
        From when the theta oscillation amplitude stays within the range it ends in (the
        change's time where the run ends without an oscillation).
    """

    time: float
    what: str
    settled: float


def _plane_misfit(relative: np.ndarray, frames: np.ndarray, azimuth: float) -> np.ndarray:
    """:func:`mirror_errors` of the plane of normal azimuth ``azimuth`` [rad] in each frame."""
    angle = np.array([azimuth])
    return np.array([mirror_errors(relative[k], angle)[0] for k in frames])


def mirror_change(times: np.ndarray, relative: np.ndarray, tol: Tolerances) -> float | None:
    """The last time the run loses a vertical mirror plane fixed in space.

    The run is cut into :data:`CHUNKS` stretches; in each, the planes that may be mirror planes
    of its first frame (:func:`mirror_candidates`) and the plane the stretch before kept best
    are checked on :data:`SAMPLES` frames, and the stretch's misfit is the smallest over those
    planes of the largest :func:`mirror_errors`. The mirror counts as kept until that misfit
    exceeds ``tol.symmetry``, and as lost until it falls below ``tol.mirror_noise``: between
    the two it stays as it was, so that noise about either level, or a plane swinging a little
    while the shape stays asymmetric, is no change. The last loss is then timed, frame by
    frame, as the first frame where the plane the stretch before kept is beyond
    ``tol.symmetry``. A plane regained (a decaying asymmetry) is an approach, not a change.

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    relative : ndarray, shape (F, N, 3), float64 [d], positions relative to the centre of mass
    tol : Tolerances

    Returns
    -------
    float [tau_b], or None where the run never loses a mirror plane it had.
    """
    frames = len(times)
    chunks = min(CHUNKS, frames // SAMPLES)
    if chunks < 2:
        return None
    edges = np.linspace(0, frames, chunks + 1).round().astype(int)
    misfit, plane = np.empty(chunks), np.zeros(chunks)
    for k in range(chunks):
        sampled = np.unique(np.linspace(edges[k], edges[k + 1] - 1, SAMPLES).round().astype(int))
        misfit[k] = math.inf
        if k > 0:
            misfit[k] = float(_plane_misfit(relative, sampled, plane[k - 1]).max())
            plane[k] = plane[k - 1]
        if misfit[k] < tol.mirror_noise:
            continue  # the plane held: no other can do better than noise
        for azimuth in mirror_candidates(relative[sampled[0]], tol.symmetry):
            worst = float(_plane_misfit(relative, sampled, float(azimuth)).max())
            if worst < misfit[k]:
                misfit[k], plane[k] = worst, azimuth
    kept, lost = bool(misfit[0] <= tol.symmetry), None
    for k in range(1, chunks):
        if kept and misfit[k] > tol.symmetry:
            kept, lost = False, k
        elif not kept and misfit[k] < tol.mirror_noise:
            kept = True
    if lost is None:
        return None
    region = np.arange(edges[lost - 1], edges[lost + 1])
    region = region[:: max(1, math.ceil(len(region) / REFINED))]
    beyond = _plane_misfit(relative, region, plane[lost - 1]) > tol.symmetry
    return float(times[region[np.argmax(beyond)] if beyond.any() else edges[lost]])


def last_change(
    times: np.ndarray,
    relative: np.ndarray,
    theta: np.ndarray,
    theta_signed: np.ndarray,
    tol: Tolerances,
) -> Change | None:
    """The run's last change: a mirror plane lost (:func:`mirror_change`), theta
    leaving for the last time the range it keeps over the end of the run (the last
    :data:`END_STRETCH` of ``tol.min_window``), widened by ``tol.settled_deg`` either side, or,
    for a run that ends oscillating, the oscillation setting in (:func:`oscillation_onset`: a
    swing wider than the drift before it covers that drift in its range); and from when the run
    settled after it.

    Settled is from when the amplitude of the theta oscillation (:func:`oscillation_amplitude`
    of ``theta_signed``) stays within the range it has over the run's last ``tol.min_window``
    (from 0.8 times its smallest to 1.25 times its largest); where the run ends without an
    oscillation (amplitude below ``tol.oscillation_deg``), the change's own time, or, for a
    change after the middle of the run (where the window would start at it), from when theta
    stays within ``tol.steady_deg`` of the range it keeps over the end of the run.

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    relative : ndarray, shape (F, N, 3), float64 [d], positions relative to the centre of mass
    theta : ndarray, shape (F,), float64 [degrees], NaN where undefined
    theta_signed : ndarray, shape (F,), float64 [degrees, 0..180], the polar angle of the
        sign-continuous normal, NaN where undefined
    tol : Tolerances

    Returns
    -------
    Change or None where neither the mirror nor theta changes.
    """
    changes = []
    mirror = mirror_change(times, relative, tol)
    if mirror is not None:
        changes.append((mirror, "the mirror broke"))
    duration = times[-1] - times[0]
    tail = times >= times[-1] - tol.min_window * duration
    end = times >= times[-1] - END_STRETCH * tol.min_window * duration
    good = np.isfinite(theta)
    final_range = None
    if (end & good).sum() >= 2:
        final_range = float(theta[end & good].min()), float(theta[end & good].max())
        low, high = final_range[0] - tol.settled_deg, final_range[1] + tol.settled_deg
        entered = reached_at(times, theta, low, high)
        if entered is not None and entered > times[good][0]:
            changes.append((entered, "theta settled"))
    amp_t, amplitude = oscillation_amplitude(times, theta_signed)
    final = amplitude[amp_t >= times[tail][0]]
    if len(final) and final.max() >= tol.oscillation_deg:
        onset = oscillation_onset(times, theta_signed, float(final.min()))
        if onset is not None and onset > times[good][0]:
            changes.append((onset, "the oscillation set in"))
    if not changes:
        return None
    time, what = max(changes)
    settled = time
    after = amp_t >= time
    if len(final) and final.max() >= tol.oscillation_deg and after.any():
        band = reached_at(amp_t[after], amplitude[after], 0.8 * final.min(), 1.25 * final.max())
        settled = max(time, band if band is not None else float(times[-1]))
    elif final_range is not None and time > default_after(times):
        # a late change and no oscillation at the end: settled once theta is within steady_deg
        # of where it ends (the approach after the change is not yet the steady mode)
        late = times >= time
        band = reached_at(
            times[late],
            theta[late],
            final_range[0] - tol.steady_deg,
            final_range[1] + tol.steady_deg,
        )
        settled = max(time, band if band is not None else time)
    return Change(time, what, settled)
