"""Classification of a trajectory into the paper's dynamical modes, with fitted parameters.

:func:`classify` looks at one window ``t >= after`` of a trajectory (by default its second half,
:func:`default_after`; the same window as the summary of ``tiloop analyze``) and decides from
symmetries and periodicity alone -- never from B -- which attracting mode (sections 3 and 4 of
the paper) the loop is in:

=============== =============================================================================
mode            rule (tolerances in :class:`Tolerances`)
=============== =============================================================================
vertical        no rotation about z, shape fixed at the end of the window, theta constant or
                an exponential approach within ``steady_deg`` of its limit, and the end shape
                planar with two vertical mirror planes, one of them its own plane
tilted          the same with exactly one vertical mirror plane, the one through the normal
frozen_rotating shape fixed up to translation and rotation about z (labelled beads), at least
                ``min_turns`` turns about z, theta within ``vertical_deg`` of 90 and the
                horizontal centre of mass fixed (within ``fixed_position``)
tank_treading   shape fixed up to rotation about z (rotation invariants of the gyration tensor
                steady) but not for labelled beads: z - z_CM a wave travelling along the loop
flapping        shape changing periodically, non-planar, two vertical mirror planes fixed in
                space
swinging        shape changing periodically, one vertical mirror plane fixed in space
grtt            theta periodic, phi drifting (gyration about z) plus periodic
rocking         theta periodic, phi periodic without drift
irregular       none of these, statistically stationary, no period
transient       not converged, not stationary, too few periods, or a state that is none of
                the attracting modes (``ModeResult.reason`` says which)
=============== =============================================================================

Frames where the loop normal is undefined (theta or phi NaN) take no part in the rules or fits
that use the angles. Periods come from an FFT of the observables
(:func:`tiloop.analysis.fitting.dominant_frequency`) refined by least-squares fits of the paper's
fitting
forms (appendix B, :mod:`tiloop.analysis.fitting`); uncertainties are one standard deviation from
the fit
covariance. Every parameter is a field of :class:`Parameters`, documented in :data:`PARAMETERS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

import numpy as np

from tiloop.analysis import fitting, observables
from tiloop.analysis.fitting import Signal

MODES = (
    "vertical",
    "tilted",
    "rocking",
    "grtt",
    "frozen_rotating",
    "tank_treading",
    "swinging",
    "flapping",
    "irregular",
    "transient",
)
"""Names :func:`classify` may return, in the order of the paper's phase diagram."""


HARMONICS = (1, 2, 3, 4, 5, 6)
"""Harmonics fitted to the strongly non-sinusoidal signals of rocking, GRTT, swinging and
flapping (theta folds at 90 degrees, the centre of mass zigzags)."""


PARAMETERS: dict[str, tuple[str, str, str]] = {
    "theta_F": ("final polar angle of the loop normal (vertical: 90)", "deg", "θ_F"),
    "t_char": (
        "time of the exponential approach of theta to theta_F (log of the distance linear in t)",
        "τ_b",
        "t_char",
    ),
    "theta_t": ("polar angle of the quasi-tilted plateau before the mode set in", "deg", "θ_t"),
    "theta_0": ("mean polar angle of the oscillating modes", "deg", "θ_0"),
    "theta_1": ("amplitude of theta at omega_r", "deg", "θ_1"),
    "theta_2": ("amplitude of theta at 2 omega_r", "deg", "θ_2"),
    "phi_0": ("mean azimuth of the loop normal", "deg", "φ (0 in the paper's frame)"),
    "phi_1": ("amplitude of phi at omega_r", "deg", "φ_1"),
    "phi_2": ("amplitude of phi at 2 omega_r", "deg", "φ_2"),
    "theta_mean": ("mean polar angle over the window", "deg", "θ"),
    "theta_std": ("standard deviation of the polar angle over the window", "deg", "-"),
    "omega_r": ("angular frequency of the rocking oscillation", "rad/τ_b", "ω_r"),
    "T_r": ("rocking period 2 pi / omega_r", "τ_b", "T_r"),
    "omega_g": ("gyration rate about the vertical, signed (phi's drift)", "rad/τ_b", "ω_g"),
    "T_g": ("gyration period 2 pi / abs(omega_g)", "τ_b", "T_g"),
    "A_g": ("radius of the gyration of the centre of mass", "d", "A_g"),
    "v_g": ("gyration velocity A_g abs(omega_g)", "d/τ_b", "v_g"),
    "A_r_x": ("rocking: centre-of-mass amplitude along the drift, at 2 omega_r", "d", "A_r,x"),
    "A_r_y": ("rocking: centre-of-mass amplitude across the drift, at omega_r", "d", "A_r,y"),
    "A_r_z": ("vertical centre-of-mass amplitude (rocking 2 omega_r, GRTT omega_r)", "d", "A_r,z"),
    "A_r_xy": ("GRTT: horizontal amplitude of the side bands omega_r -+ omega_g", "d", "A_r,xy"),
    "omega_fr": ("rotation rate of the frozen shape about the vertical, signed", "rad/τ_b", "ω_fr"),
    "T_fr": ("frozen rotating period 2 pi / abs(omega_fr)", "τ_b", "T_fr"),
    "omega_rot": ("rotation rate of the tank-treading shape about the vertical", "rad/τ_b", "-"),
    "T_rot": (
        "period of the tank-treading shape's rotation (and of the centre-of-mass helix)",
        "τ_b",
        "T_rot",
    ),
    "r_rot": ("radius of the centre-of-mass helix", "d", "r_rot"),
    "T_tt": ("time a bead takes to go once round the loop", "τ_b", "T_tt"),
    "omega_swing": ("angular frequency of the swinging", "rad/τ_b", "-"),
    "T_swing": ("swinging period", "τ_b", "T_swing"),
    "A_swing": ("half the peak-to-peak swing of the centre of mass in its plane", "d", "-"),
    "drift_per_cycle": ("net horizontal displacement per swinging cycle", "d", "-"),
    "plane_azimuth": ("azimuth of the normal of the vertical mirror plane", "deg", "-"),
    "omega_flap": ("angular frequency of the flapping", "rad/τ_b", "-"),
    "T_flap": ("flapping period", "τ_b", "T_flap"),
    "x_c": (
        "x of the centre of mass (frozen rotating: mean; vertical, tilted: at window start)",
        "d",
        "x_c",
    ),
    "y_c": (
        "y of the centre of mass (frozen rotating: mean; vertical, tilted: at window start)",
        "d",
        "y_c",
    ),
    "v_z": ("mean sedimentation velocity, positive downwards", "d/τ_b", "v_CM,z, v_z,c, v_z,fr"),
    "v_h": ("mean lateral (horizontal drift) velocity, magnitude", "d/τ_b", "v_CM,h, v_x,c"),
    "v_z_min": (
        "smallest instantaneous sedimentation velocity in the window",
        "d/τ_b",
        "min v_CM,z",
    ),
    "v_z_max": (
        "largest instantaneous sedimentation velocity in the window",
        "d/τ_b",
        "max v_CM,z",
    ),
    "v_h_min": ("smallest instantaneous lateral speed in the window", "d/τ_b", "min v_CM,h"),
    "v_h_max": ("largest instantaneous lateral speed in the window", "d/τ_b", "max v_CM,h"),
    "A_o": ("amplitude of the theta oscillation at the end of the window", "deg", "A_o"),
    "growth_rate": ("exponential growth rate of the amplitude A_o(t)", "1/τ_b", "λ"),
}
"""Every mode parameter: name -> (meaning, unit, the paper's symbol). README's "Mode parameters"
table lists the same."""


@dataclass
class Parameters:
    """Values (or one-sigma uncertainties) of the mode parameters; None where not defined.

    Each field is described in :data:`PARAMETERS` (meaning, unit, paper symbol). Angles are in
    degrees, times in [tau_b], rates in [rad / tau_b], lengths in [d], velocities in [d / tau_b].
    """

    theta_F: float | None = None
    t_char: float | None = None
    theta_t: float | None = None
    theta_0: float | None = None
    theta_1: float | None = None
    theta_2: float | None = None
    phi_0: float | None = None
    phi_1: float | None = None
    phi_2: float | None = None
    theta_mean: float | None = None
    theta_std: float | None = None
    omega_r: float | None = None
    T_r: float | None = None
    omega_g: float | None = None
    T_g: float | None = None
    A_g: float | None = None
    v_g: float | None = None
    A_r_x: float | None = None
    A_r_y: float | None = None
    A_r_z: float | None = None
    A_r_xy: float | None = None
    omega_fr: float | None = None
    T_fr: float | None = None
    omega_rot: float | None = None
    T_rot: float | None = None
    r_rot: float | None = None
    T_tt: float | None = None
    omega_swing: float | None = None
    T_swing: float | None = None
    A_swing: float | None = None
    drift_per_cycle: float | None = None
    plane_azimuth: float | None = None
    omega_flap: float | None = None
    T_flap: float | None = None
    x_c: float | None = None
    y_c: float | None = None
    v_z: float | None = None
    v_h: float | None = None
    v_z_min: float | None = None
    v_z_max: float | None = None
    v_h_min: float | None = None
    v_h_max: float | None = None
    A_o: float | None = None
    growth_rate: float | None = None

    def set(self, **values: float | None) -> None:
        """Set fields by name; NaN and infinities become None."""
        for name, value in values.items():
            if not hasattr(self, name):
                raise AttributeError(f"no mode parameter {name!r}")
            value = None if value is None else float(value)
            setattr(self, name, value if value is not None and math.isfinite(value) else None)

    def defined(self) -> dict[str, float]:
        """The fields that are set, in declaration order."""
        return {f.name: v for f in fields(self) if (v := getattr(self, f.name)) is not None}


@dataclass
class ModeResult:
    """What :func:`classify` finds.

    Attributes
    ----------
    mode : str
        One of :data:`MODES`.
    window : tuple of float [tau_b]
        First and last time of the analysed frames.
    reason : str
        Why the run is ``transient`` (empty otherwise).
    reached_at : float or None [tau_b]
        Time from which the run stays in the mode (theta within the mode's band).
    parameters : Parameters
    uncertainties : Parameters
        One standard deviation where a fit gives one.
    diagnostics : dict of str -> float
        The symmetry, periodicity and fit measures the decision used.
    """

    mode: str
    window: tuple[float, float]
    reason: str = ""
    reached_at: float | None = None
    parameters: Parameters = field(default_factory=Parameters)
    uncertainties: Parameters = field(default_factory=Parameters)
    diagnostics: dict[str, Any] = field(default_factory=dict)


def jsonable(value: Any) -> Any:
    """Plain JSON values: dataclasses as dicts, numpy scalars and arrays unpacked, NaN and
    infinities as None.

    Examples
    --------
    >>> jsonable({"a": np.float64("nan"), "b": np.arange(2)})
    {'a': None, 'b': [0, 1]}
    """
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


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


# ---------------------------------------------------------------------------------------------
# shape descriptors


def planarity(gyration: np.ndarray) -> np.ndarray:
    """Out-of-plane extent sqrt(lambda_min / lambda_mid) of the gyration tensor, per frame.

    Parameters
    ----------
    gyration : ndarray, shape (F, 3, 3), float64 [d^2]

    Returns
    -------
    ndarray, shape (F,), float64, dimensionless: 0 for a flat loop.
    """
    eig = np.clip(np.linalg.eigvalsh(gyration), 0.0, None)
    return np.sqrt(eig[:, 0] / np.where(eig[:, 1] > 0, eig[:, 1], 1.0))


def z_invariants(gyration: np.ndarray) -> np.ndarray:
    """Invariants of the gyration tensor under rotations about z, all in [d^2].

    Parameters
    ----------
    gyration : ndarray, shape (F, 3, 3), float64 [d^2]

    Returns
    -------
    ndarray, shape (F, 4), float64 [d^2]: S_zz, S_xx + S_yy, sqrt(det of the horizontal
    block), sqrt(S_xz^2 + S_yz^2).
    """
    sxx, syy, szz = gyration[:, 0, 0], gyration[:, 1, 1], gyration[:, 2, 2]
    sxy, sxz, syz = gyration[:, 0, 1], gyration[:, 0, 2], gyration[:, 1, 2]
    det = np.sqrt(np.clip(sxx * syy - sxy**2, 0.0, None))
    return np.stack([szz, sxx + syy, det, np.sqrt(sxz**2 + syz**2)], axis=1)


def align_about_z(relative: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best rotation about z of each frame onto a reference shape (labelled beads).

    Parameters
    ----------
    relative : ndarray, shape (F, N, 3), float64 [d], positions relative to the centre of mass
    reference : ndarray, shape (N, 3), float64 [d]

    Returns
    -------
    angle : ndarray, shape (F,), float64 [rad]
        Rotation of the reference onto each frame (counter-clockwise about +z).
    rmsd : ndarray, shape (F,), float64 [d]
        RMS bead distance after rotating each frame back by ``angle``.
    """
    x, y = relative[..., 0], relative[..., 1]
    xr, yr = reference[:, 0], reference[:, 1]
    angle = np.arctan2((xr * y - yr * x).sum(axis=1), (xr * x + yr * y).sum(axis=1))
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    xb, yb = c * x + s * y, -s * x + c * y
    d2 = (xb - xr) ** 2 + (yb - yr) ** 2 + (relative[..., 2] - reference[:, 2]) ** 2
    return angle, np.sqrt(d2.mean(axis=1))


def orientation_about_z(relative: np.ndarray) -> tuple[np.ndarray, float]:
    """Azimuth of the shape itself (not of labelled beads), unwrapped, per frame.

    The shape's azimuthal moments ``mean_i w_i^m`` and ``mean_i (z_i w_i^m)`` with
    ``w = x + i y`` do not depend on which bead is where along the shape, and turn by
    ``m psi`` when the shape turns by ``psi`` about z. The moment with the largest median
    normalised magnitude gives the azimuth; beads moving along a fixed shape (tank-treading)
    leave it unchanged.

    Parameters
    ----------
    relative : ndarray, shape (F, N, 3), float64 [d], positions relative to the centre of mass

    Returns
    -------
    angle : ndarray, shape (F,), float64 [rad], zero where no moment is clear
    strength : float, dimensionless, in [0, 1]: normalised magnitude of the moment used
    """
    w = relative[..., 0] + 1j * relative[..., 1]
    z = relative[..., 2]
    rho = np.abs(w)
    best_strength, best, best_m = 0.0, None, 1
    for weight in (None, z):
        for m in (1, 2, 3, 4):
            if weight is None and m == 1:
                continue  # zero about the centre of mass
            if weight is None:
                moment, scale = (w**m).mean(axis=1), (rho**m).mean(axis=1)
            else:
                moment, scale = (weight * w**m).mean(axis=1), (np.abs(weight) * rho**m).mean(axis=1)
            strength = float(np.median(np.abs(moment) / np.maximum(scale, 1e-300)))
            if strength > best_strength + 1e-9:
                best_strength, best, best_m = strength, moment, m
    if best is None or best_strength < 0.02:
        return np.zeros(len(relative)), best_strength
    return np.unwrap(np.angle(best)) / best_m, best_strength


def _distance_to_polyline(points: np.ndarray, curve: np.ndarray) -> np.ndarray:
    """Distance of each point (P, 3) to the closed polyline through ``curve`` (N, 3)."""
    a = curve
    ab = np.roll(curve, -1, axis=0) - a
    ap = points[:, None, :] - a[None, :, :]
    u = np.clip((ap * ab).sum(axis=2) / np.maximum((ab * ab).sum(axis=1), 1e-300), 0.0, 1.0)
    closest = a[None] + u[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2).min(axis=1)


def mirror_errors(relative: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Misfit of the shape with its mirror image in vertical planes through the centre of mass.

    Parameters
    ----------
    relative : ndarray, shape (N, 3), float64 [d], positions relative to the centre of mass
    angles : ndarray, shape (A,), float64 [rad], azimuth of each plane's horizontal normal

    Returns
    -------
    ndarray, shape (A,), float64, dimensionless: RMS distance of the mirrored beads from the
    loop's polyline, relative to the radius of gyration.
    """
    rg = math.sqrt(float((relative**2).sum(axis=1).mean()))
    out = np.empty(len(angles))
    for k, a in enumerate(angles):
        normal = np.array([math.cos(a), math.sin(a), 0.0])
        mirrored = relative - 2.0 * (relative @ normal)[:, None] * normal
        out[k] = math.sqrt(float(np.mean(_distance_to_polyline(mirrored, relative) ** 2))) / rg
    return out


def fixed_symmetry_planes(
    relative: np.ndarray, tolerance: float, samples: int = 8
) -> tuple[list[float], float]:
    """Vertical symmetry planes through the centre of mass that persist over all frames.

    Parameters
    ----------
    relative : ndarray, shape (F, N, 3), float64 [d], positions relative to the centre of mass
    tolerance : float
        Largest :func:`mirror_errors` value of a symmetry plane.
    samples : int
        Number of frames, evenly spread, that are checked.

    Returns
    -------
    planes : list of float [degrees]
        Azimuths in [0, 180) of the normals of the planes that are symmetry planes in every
        sampled frame.
    best : float, dimensionless
        Smallest worst-frame misfit over all planes.
    """
    frames = np.unique(np.linspace(0, len(relative) - 1, samples).round().astype(int))
    angles = np.radians(np.arange(0.0, 180.0, 1.0))
    worst = np.max([mirror_errors(relative[k], angles) for k in frames], axis=0)
    planes: list[float] = []
    for k in np.argsort(worst):
        if worst[k] > tolerance:
            break
        deg = float(np.degrees(angles[k]))
        if all(min(abs(deg - p), 180 - abs(deg - p)) > 10.0 for p in planes):
            planes.append(deg)
    return planes, float(worst.min())


def travelling_wave(times: np.ndarray, z_rel: np.ndarray) -> tuple[int, float, float, float, float]:
    """Wave of z - z_CM travelling along the loop: the beads moving along the shape.

    The Fourier coefficient ``c_m(t) = sum_i z_rel(t, i) exp(-2 pi i m i / N)`` of the
    strongest bead wavenumber m turns at a constant rate when the profile z_rel(bead) moves
    along the loop; a bead goes once round the loop in ``T_tt = 2 pi m / |rate|`` (the paper's
    tank-treading period, sections 3.3 and 3.5). This works for windows shorter than T_tt.

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    z_rel : ndarray, shape (F, N), float64 [d]

    Returns
    -------
    m : int
    rate : float [rad / tau_b], signed
    rate_error : float [rad / tau_b]
    r2 : float, linearity of the unwrapped phase
    amplitude : float [d], mean amplitude of the profile's mode m
    """
    n = z_rel.shape[1]
    coefficients = np.fft.rfft(z_rel, axis=1) * (2.0 / n)
    magnitude = np.abs(coefficients[:, 1:]).mean(axis=0)
    m = int(np.argmax(magnitude)) + 1
    line = fitting.fit_trend(times, np.unwrap(np.angle(coefficients[:, m])))
    return m, line.values["v"], line.errors["v"], line.r2[0], float(magnitude[m - 1])


# ---------------------------------------------------------------------------------------------
# evolution of theta over the whole run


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
    >>> bool(np.allclose(a, 2, atol=1e-3))
    True
    """
    from scipy.signal import find_peaks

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


# ---------------------------------------------------------------------------------------------
# small fits


def _line(t: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float]:
    """Slope, its error, intercept (at t[0]) and R^2 of a straight line fit."""
    fit = fitting.fit_trend(t, y)
    return fit.values["v"], fit.errors["v"], fit.values["c"], fit.r2[0]


def _period(omega: float, sigma: float) -> tuple[float, float]:
    omega = abs(omega)
    if omega == 0:
        return math.inf, math.nan
    return 2 * math.pi / omega, 2 * math.pi * sigma / omega**2


def _stationary(t: np.ndarray, y: np.ndarray, tolerance: float, ratio: float) -> bool:
    """No trend beyond ``tolerance`` or half the fluctuation, and the same spread in both halves
    (within a factor ``ratio``) unless both are below a tenth of ``tolerance``."""
    slope, _, intercept, _ = _line(t, y)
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


def _best_harmonic_fit(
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


# ---------------------------------------------------------------------------------------------
# classification


@dataclass
class _Window:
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
        slope, err, _, _ = _line(self.t, self.obs["com"][:, k])
        return slope, err


@dataclass
class _Run:
    """Whole-run series: times (F,) [tau_b], theta (F,) [degrees] and the polar angle of the
    sign-continuous normal (F,) [degrees, 0..180], both NaN where the normal is undefined."""

    times: np.ndarray
    theta: np.ndarray
    theta_signed: np.ndarray


def _transient(win: _Window, reason: str, diag: dict, p: Parameters | None = None) -> ModeResult:
    return ModeResult(
        "transient", win.span, reason=reason, parameters=p or Parameters(), diagnostics=diag
    )


def classify(
    traj: Any, after: float | None = None, tolerances: Tolerances | None = None
) -> ModeResult:
    """Dynamical mode of a trajectory and the parameters of the paper's fitting forms.

    Parameters
    ----------
    traj : tiloop.io.trajectory.Trajectory
        ``times`` shape (F,) [tau_b], ``positions`` shape (F, N, 3) [d], ``closed``.
    after : float, optional [tau_b]
        Start of the analysed window; default :func:`default_after` (the middle of the run).
        The approach to a steady mode (t_char), the quasi-tilted plateau (theta_t), the
        amplitude growth and the time the mode is reached use the whole run.
    tolerances : Tolerances, optional

    Returns
    -------
    ModeResult
    """
    tol = tolerances or Tolerances()
    times = np.asarray(traj.times, dtype=np.float64)
    positions = np.asarray(traj.positions, dtype=np.float64)
    if len(times) == 0:
        return ModeResult("transient", (math.nan, math.nan), reason="empty trajectory")
    start = default_after(times) if after is None else float(after)
    mask = times >= start
    if mask.sum() < tol.min_frames:
        return ModeResult(
            "transient",
            (start, float(times[-1])),
            reason=f"only {int(mask.sum())} frames after t = {start:g}",
        )
    obs_all = observables.compute(times, positions, traj.closed)
    per_frame = {
        k: v
        for k, v in obs_all.items()
        if isinstance(v, np.ndarray) and v.ndim >= 1 and len(v) == len(times)
    }
    obs = {k: v[mask] for k, v in per_frame.items()}
    normal_z = np.clip(obs_all["normal"][:, 2], -1.0, 1.0)
    run = _Run(times, np.asarray(obs_all["theta"], float), np.degrees(np.arccos(normal_z)))
    defined = np.isfinite(obs["theta"])
    angles = defined & np.isfinite(obs["phi"])
    win = _Window(times[mask], obs, positions[mask] - obs["com"][:, None, :], defined, angles)
    result = _decide(win, run, tol)
    _complete(result, win, run, tol)
    return result


def _decide(win: _Window, run: _Run, tol: Tolerances) -> ModeResult:
    t, obs, relative = win.t, win.obs, win.relative
    gyr = obs["gyration"]
    rg2 = float(np.trace(gyr, axis1=1, axis2=2).mean())
    _, rmsd = align_about_z(relative, relative[-1])
    rigid_error = float(rmsd.max() / math.sqrt(rg2))
    end = t >= t[-1] - 0.2 * win.duration
    _, rmsd_end = align_about_z(relative[end], relative[-1])
    invariant_error = float(z_invariants(gyr).std(axis=0).max() / rg2)
    rotation, strength = orientation_about_z(relative)
    rot_slope, rot_err, _, rot_r2 = _line(t, rotation)
    turns = abs(rot_slope) * win.duration / (2 * math.pi)
    angles_ok = int(win.defined.sum()) >= tol.min_frames
    diag: dict[str, Any] = {
        "rigid_error": rigid_error,
        "end_rigid_error": float(rmsd_end.max() / math.sqrt(rg2)),
        "invariant_error": invariant_error,
        "planarity": float(np.median(planarity(gyr))),
        "turns_about_z": turns,
        "orientation_strength": strength,
        "theta_frames": float(win.defined.mean()),
        "phi_frames": float(win.angles.mean()),
    }
    theta_amplitude = 0.0
    if angles_ok:
        ta, theta = win.theta()
        slope, _, intercept, _ = _line(ta, theta)
        residual = theta - (slope * (ta - ta[0]) + intercept)
        theta_amplitude = float(0.5 * (np.percentile(residual, 99) - np.percentile(residual, 1)))
        diag.update(
            theta_mean=float(theta.mean()),
            theta_amplitude=theta_amplitude,
            theta_drift=float(slope * (ta[-1] - ta[0])),
        )
    rotating = turns * 4 >= 1 and rot_r2 > 0.9

    if angles_ok and not rotating and diag["end_rigid_error"] < tol.rigid:
        approach = fitting.fit_approach(ta, theta)
        diag["approach_rms"] = approach.values["rms"]
        if approach.values["rms"] < tol.approach_deg:
            return _steady(win, run, approach, tol, diag)
    shape_steady = invariant_error < tol.invariant and theta_amplitude < tol.oscillation_deg
    if shape_steady and rotating and rigid_error < tol.rigid:
        return _frozen_rotating(win, rot_slope, rot_err, turns, tol, diag)
    wave = travelling_wave(t, obs["z_rel"])
    diag.update({"wave_m": wave[0], "wave_rate": wave[1], "wave_r2": wave[3]})
    tank_treading = (
        abs(wave[1]) * win.duration > 0.5 and wave[3] > 0.9 and wave[4] > 0.02 * math.sqrt(rg2)
    )
    if shape_steady and tank_treading:
        if turns < tol.min_turns:
            return _transient(win, f"only {turns:.2f} turns about z", diag)
        return _tank_treading(win, rot_slope, rot_err, wave, diag)
    if angles_ok and abs(diag["theta_drift"]) > max(tol.steady_deg, 2 * theta_amplitude):
        reason = f"theta not converged (drift {diag['theta_drift']:.3g} deg over the window)"
        return _transient(win, reason, diag)
    planes, mirror = fixed_symmetry_planes(relative, tol.symmetry)
    diag.update({"symmetry_planes": len(planes), "mirror_error": mirror})
    if diag["planarity"] > tol.planar and len(planes) >= 2:
        return _flapping(win, tol, diag)
    if len(planes) == 1:
        return _swinging(win, tol, planes[0], diag)
    if win.angles.sum() >= tol.min_frames and theta_amplitude >= tol.oscillation_deg:
        phi = np.radians(obs["phi"][win.angles])
        gyrating = abs(_line(t[win.angles], phi)[0]) * win.duration >= math.pi / 2
        periodic = (
            _grtt(win, tol, tank_treading, wave, diag) if gyrating else _rocking(win, tol, diag)
        )
        if periodic is not None:
            return periodic
    return _irregular(win, tol, diag)


UNRESOLVED_T_CHAR = 10.0
"""A window fit with t_char above this many window durations has not resolved the approach."""


def _steady(
    win: _Window, run: _Run, approach: fitting.FitResult, tol: Tolerances, diag: dict
) -> ModeResult:
    """Vertical or tilted: theta constant or an exponential approach (section 3.2), told apart
    by the vertical mirror planes of the shape at the end of the window."""
    end = win.t >= win.t[-1] - 0.1 * win.duration
    planes, mirror = fixed_symmetry_planes(win.relative[end], tol.symmetry, samples=4)
    diag.update({"symmetry_planes": len(planes), "mirror_error": mirror})
    phi = win.obs["phi"][end & win.angles]
    phi_end = float(np.mean(phi)) if len(phi) else math.nan
    own = [p for p in planes if _azimuth_distance(p, phi_end) < 5.0]
    across = [p for p in planes if _azimuth_distance(p, phi_end + 90.0) < 5.0]
    planar = float(np.median(planarity(win.obs["gyration"][end]))) < tol.planar
    if planar and len(planes) >= 2 and own:
        mode, theta_f, theta_f_err = "vertical", 90.0, 0.0
    else:
        # the tilted loop's one mirror plane holds its normal and the vertical
        mode = "tilted" if len(planes) == 1 and across else ""
        theta_f, theta_f_err = approach.values["theta_F"], approach.errors["theta_F"]
        drift = abs(diag.get("theta_drift", math.inf))
        if approach.values["t_char"] > UNRESOLVED_T_CHAR * win.duration and drift < (
            0.2 * tol.steady_deg
        ):
            # an approach far slower than the window fixes only a slope: its limit is not
            # measured, and theta has stopped moving to within the drift over the window
            theta_f = float(np.mean(win.theta()[1][-max(len(win.t) // 10, 1) :]))
            theta_f_err = drift
    p, e = Parameters(), Parameters()
    p.set(theta_F=theta_f, phi_0=phi_end)
    e.set(theta_F=theta_f_err)
    good = np.isfinite(run.theta)
    floor = max(1e-3, 3.0 * approach.values["rms"])
    log_fit = fitting.fit_log_approach(run.times[good], run.theta[good], theta_f, floor)
    if log_fit is not None:
        diag["t_char_r2"] = log_fit.r2[0]
        if log_fit.r2[0] >= 0.9:
            p.set(t_char=log_fit.values["t_char"])
            e.set(t_char=log_fit.errors["t_char"])
    diag["window_t_char"] = approach.values["t_char"]
    vx, vx_err = win.velocity(0)
    vy, vy_err = win.velocity(1)
    vz, vz_err = win.velocity(2)
    com = win.obs["com"]
    p.set(v_z=-vz, v_h=math.hypot(vx, vy), x_c=com[0, 0], y_c=com[0, 1])
    e.set(v_z=vz_err, v_h=math.hypot(vx_err, vy_err))
    theta_end = float(win.theta()[1][-1])
    distance = abs(theta_end - theta_f)
    diag["distance_to_theta_F"] = distance
    if distance > tol.steady_deg:
        reason = f"theta still approaching theta_F = {theta_f:.4g} ({distance:.3g} deg away)"
        return ModeResult("transient", win.span, reason, None, p, e, diag)
    if not mode:
        reason = (
            f"steady shape with {len(planes)} vertical mirror planes ({len(own)} its own plane, "
            f"{len(across)} across it): not vertical or tilted"
        )
        return ModeResult("transient", win.span, reason, None, p, e, diag)
    band = (theta_f - tol.steady_deg, theta_f + tol.steady_deg)
    return ModeResult(mode, win.span, "", reached_at(run.times, run.theta, *band), p, e, diag)


def _azimuth_distance(a: float, b: float) -> float:
    """Distance [degrees] of two plane-normal azimuths, modulo 180 (NaN: inf)."""
    if not (math.isfinite(a) and math.isfinite(b)):
        return math.inf
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


def _frozen_rotating(
    win: _Window, omega: float, omega_err: float, turns: float, tol: Tolerances, diag: dict
) -> ModeResult:
    """theta = 90, phi = omega_fr t, x_c and y_c constant, z = -v_z t (section 3.4)."""
    if turns < tol.min_turns:
        return _transient(win, f"only {turns:.2f} turns about z", diag)
    theta = win.theta()[1]
    theta_mean = float(theta.mean()) if len(theta) else math.nan
    com = win.obs["com"][:, :2]
    excursion = float(np.linalg.norm(com - com.mean(axis=0), axis=1).max())
    diag["com_excursion"] = excursion
    p, e = Parameters(), Parameters()
    period, period_err = _period(omega, omega_err)
    vz, vz_err = win.velocity(2)
    p.set(omega_fr=omega, T_fr=period, v_z=-vz, theta_mean=theta_mean, x_c=com[:, 0].mean())
    p.set(y_c=com[:, 1].mean(), theta_std=float(theta.std()) if len(theta) else None)
    e.set(omega_fr=omega_err, T_fr=period_err, v_z=vz_err)
    if not abs(theta_mean - 90.0) <= tol.vertical_deg:
        reason = (
            f"rigid rotation about z at theta = {theta_mean:.3g} deg, not 90: not frozen rotating"
        )
        return _transient(win, reason, diag, p)
    if excursion > tol.fixed_position:
        reason = (
            f"rigid rotation about z with the centre of mass moving {excursion:.3g} d "
            "horizontally: not frozen rotating"
        )
        return _transient(win, reason, diag, p)
    return ModeResult("frozen_rotating", win.span, parameters=p, uncertainties=e, diagnostics=diag)


def _tank_treading(
    win: _Window, omega_rot: float, omega_rot_err: float, wave: tuple, diag: dict
) -> ModeResult:
    """Fixed shape rotating about z (T_rot, the shape's own azimuth), beads moving along it
    (T_tt), the centre of mass on a helix of radius r_rot (section 3.5)."""
    m, rate, rate_err, _, _ = wave
    com = win.obs["com"]
    helix = fitting.fit_harmonics(
        win.t,
        [Signal("x", com[:, 0], (1,), True), Signal("y", com[:, 1], (1,), True)],
        abs(omega_rot),
    )
    diag["helix_omega"] = helix.values["omega"]
    p, e = Parameters(), Parameters()
    t_rot, t_rot_err = _period(omega_rot, omega_rot_err)
    t_tt, t_tt_err = _period(rate / m, rate_err / m)
    vz, vz_err = win.velocity(2)
    theta = win.theta()[1]
    p.set(omega_rot=omega_rot, T_rot=t_rot, T_tt=t_tt, v_z=-vz)
    p.set(r_rot=0.5 * (helix.values["x_A1"] + helix.values["y_A1"]))
    p.set(theta_mean=float(theta.mean()) if len(theta) else None)
    e.set(omega_rot=omega_rot_err, T_rot=t_rot_err, T_tt=t_tt_err, v_z=vz_err)
    e.set(r_rot=0.5 * math.hypot(helix.errors["x_A1"], helix.errors["y_A1"]))
    return ModeResult("tank_treading", win.span, parameters=p, uncertainties=e, diagnostics=diag)


def _periodic_check(
    win: _Window, t: np.ndarray, signal: np.ndarray, omega: float, tol: Tolerances, diag: dict
) -> str:
    """Why a periodic fit is not a mode (too few periods, not stationary), or ''."""
    periods = abs(omega) * win.duration / (2 * math.pi)
    diag["periods_in_window"] = periods
    if periods < tol.min_periods:
        return f"only {periods:.1f} periods in the window"
    if not _stationary(t, signal, tol.steady_deg, tol.spread_ratio):
        return "oscillation not stationary (trend or growing amplitude)"
    return ""


def _shape_fundamental(t: np.ndarray, signals: list[np.ndarray]) -> float:
    """Lowest of the dominant FFT frequencies of signals that do oscillate."""
    omegas = []
    for s in signals:
        if np.ptp(s) > 1e-9 * (1 + np.abs(s).max()):
            omega, _ = fitting.dominant_frequency(t, s)
            if omega > 0:
                omegas.append(omega)
    return min(omegas) if omegas else 0.0


def _flapping(win: _Window, tol: Tolerances, diag: dict) -> ModeResult:
    """Periodic shape with two vertical symmetry planes (section 3.5); the period is fitted to
    S_zz and to z - z_CM of bead 0 together."""
    szz = win.obs["gyration"][:, 2, 2]
    bead = win.obs["z_rel"][:, 0]
    omega0 = _shape_fundamental(win.t, [szz, bead])
    if omega0 <= 0:
        return _transient(win, "flapping shape not oscillating", diag)
    fit = _best_harmonic_fit(
        win.t, [Signal("szz", szz, HARMONICS), Signal("bead", bead, HARMONICS)], [omega0]
    )
    diag["fit_r2"] = min(fit.r2)
    failed = _periodic_check(win, win.t, szz, fit.values["omega"], tol, diag)
    if failed or min(fit.r2) < tol.periodic_r2:
        return _transient(win, failed or "flapping not periodic", diag)
    p, e = Parameters(), Parameters()
    period, period_err = _period(fit.values["omega"], fit.errors["omega"])
    p.set(T_flap=period, omega_flap=fit.values["omega"])
    e.set(T_flap=period_err, omega_flap=fit.errors["omega"])
    return ModeResult("flapping", win.span, parameters=p, uncertainties=e, diagnostics=diag)


def _swinging(win: _Window, tol: Tolerances, plane_deg: float, diag: dict) -> ModeResult:
    """Periodic shape with one vertical symmetry plane; the CM swings in it (section 3.5)."""
    a = math.radians(plane_deg)
    along = np.array([-math.sin(a), math.cos(a)])
    x = win.obs["com"][:, :2] @ along
    szz = win.obs["gyration"][:, 2, 2]
    omega0 = _shape_fundamental(win.t, [x, szz, win.obs["z_rel"][:, 0]])
    if omega0 <= 0:
        return _transient(win, "swinging shape not oscillating", diag)
    fit = _best_harmonic_fit(
        win.t,
        [Signal("x", x, HARMONICS, True), Signal("szz", szz, HARMONICS)],
        [omega0, 2 * omega0],
    )
    diag["fit_r2"] = min(fit.r2)
    omega, drift = fit.values["omega"], fit.values["x_v"]
    t = win.t - win.t[0]
    failed = _periodic_check(win, win.t, x - drift * t, omega, tol, diag)
    if failed or min(fit.r2) < tol.periodic_r2:
        return _transient(win, failed or "swinging not periodic", diag)
    period, period_err = _period(omega, fit.errors["omega"])
    p, e = Parameters(), Parameters()
    p.set(T_swing=period, omega_swing=omega, plane_azimuth=plane_deg)
    p.set(A_swing=0.5 * np.ptp(x - fit.values["x_c"] - drift * t))
    p.set(drift_per_cycle=abs(drift) * period)
    e.set(T_swing=period_err, omega_swing=fit.errors["omega"])
    e.set(drift_per_cycle=fit.errors["x_v"] * period)
    return ModeResult("swinging", win.span, parameters=p, uncertainties=e, diagnostics=diag)


def _drift_frame(com: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal CM coordinates rotated so that the mean drift points along +x'."""
    vx, vy = _line(t, com[:, 0])[0], _line(t, com[:, 1])[0]
    angle = math.atan2(vy, vx) if math.hypot(vx, vy) > 0 else 0.0
    c, s = math.cos(angle), math.sin(angle)
    return c * com[:, 0] + s * com[:, 1], -s * com[:, 0] + c * com[:, 1]


def _rocking(win: _Window, tol: Tolerances, diag: dict) -> ModeResult | None:
    """theta = theta_0 + theta_2 sin(2 omega_r t + psi), phi = phi_1 sin(omega_r t + psi')
    and the rocking centre-of-mass form (section 3.3, appendix B). None when not periodic.

    Periodicity is judged by a Fourier series in omega_r (:data:`HARMONICS`): large rocking
    oscillations are far from sinusoidal. theta_2 and phi_1 are the coefficients of the paper's
    harmonics (2 omega_r, omega_r) in that series; the R^2 of the paper's two-term form alone is
    ``paper_form_r2`` in the diagnostics."""
    t = win.t[win.angles]
    theta, phi = win.obs["theta"][win.angles], win.obs["phi"][win.angles]
    w_theta, _ = fitting.dominant_frequency(t, theta)
    w_phi, _ = fitting.dominant_frequency(t, phi)
    fit = _best_harmonic_fit(
        t,
        [Signal("theta", theta, HARMONICS), Signal("phi", phi, HARMONICS)],
        [w_theta, w_phi, w_theta / 2],
    )
    diag["fit_r2"] = min(fit.r2)
    if min(fit.r2) < tol.periodic_r2:
        return None
    omega = fit.values["omega"]
    paper = fitting.fit_harmonics(
        t, [Signal("theta", theta, (2,)), Signal("phi", phi, (1,))], omega
    )
    diag["paper_form_r2"] = min(paper.r2)
    failed = _periodic_check(win, t, theta, 2 * omega, tol, diag)
    if failed:
        return _transient(win, failed, diag)
    xp, yp = _drift_frame(win.obs["com"], win.t)
    cm = fitting.fit_harmonics(
        win.t,
        [
            Signal("x", xp, HARMONICS, True),
            Signal("y", yp, HARMONICS),
            Signal("z", win.obs["com"][:, 2], HARMONICS, True),
        ],
        omega,
    )
    period, period_err = _period(omega, fit.errors["omega"])
    v, r, c, ce = fit.values, fit.errors, cm.values, cm.errors
    p, e = Parameters(), Parameters()
    p.set(theta_0=v["theta_c"], theta_2=v["theta_A2"], phi_0=v["phi_c"], phi_1=v["phi_A1"])
    p.set(omega_r=omega, T_r=period, v_h=abs(c["x_v"]), v_z=-c["z_v"])
    p.set(A_r_x=c["x_A2"], A_r_y=c["y_A1"], A_r_z=c["z_A2"])
    e.set(theta_0=r["theta_c"], theta_2=r["theta_A2"], phi_0=r["phi_c"], phi_1=r["phi_A1"])
    e.set(omega_r=r["omega"], T_r=period_err, v_h=ce["x_v"], v_z=ce["z_v"])
    e.set(A_r_x=ce["x_A2"], A_r_y=ce["y_A1"], A_r_z=ce["z_A2"])
    return ModeResult("rocking", win.span, parameters=p, uncertainties=e, diagnostics=diag)


def _grtt(
    win: _Window, tol: Tolerances, tank_treading: bool, wave: tuple, diag: dict
) -> ModeResult | None:
    """GRTT angles (harmonics of omega_r, phi drifting at omega_g) and centre of mass
    (gyration omega_g plus side bands omega_r -+ omega_g), section 3.3 and appendix B.

    As for rocking, the angles are fitted by a Fourier series in omega_r whose first two
    harmonics are the paper's theta_1, theta_2, phi_1, phi_2."""
    t = win.t[win.angles]
    theta, phi = win.obs["theta"][win.angles], win.obs["phi"][win.angles]
    phi_detrended = phi - np.polyval(np.polyfit(t - t[0], phi, 1), t - t[0])
    w_theta, _ = fitting.dominant_frequency(t, theta)
    w_phi, _ = fitting.dominant_frequency(t, phi_detrended)
    fit = _best_harmonic_fit(
        t,
        [Signal("theta", theta, HARMONICS), Signal("phi", np.radians(phi), HARMONICS, True)],
        [w_theta, w_phi, w_theta / 2, w_phi / 2],
    )
    diag["fit_r2"] = min(fit.r2)
    if min(fit.r2) < tol.periodic_r2:
        return None
    omega_r = fit.values["omega"]
    failed = _periodic_check(win, t, theta, omega_r, tol, diag)
    if failed:
        return _transient(win, failed, diag)
    omega_g, omega_g_err = fit.values["phi_v"], fit.errors["phi_v"]
    com = win.obs["com"]
    cm = fitting.fit_grtt_centre_of_mass(win.t, com[:, 0], com[:, 1], omega_g, omega_r)
    z = fitting.fit_harmonics(win.t, [Signal("z", com[:, 2], (1,), True)], omega_r)
    t_r, t_r_err = _period(omega_r, fit.errors["omega"])
    t_g, t_g_err = _period(cm.values["omega_g"], cm.errors["omega_g"])
    a_g, a_g_err, w_g = cm.values["A_g"], cm.errors["A_g"], abs(cm.values["omega_g"])
    v, r, deg = fit.values, fit.errors, math.degrees
    p, e = Parameters(), Parameters()
    p.set(theta_0=v["theta_c"], theta_1=v["theta_A1"], theta_2=v["theta_A2"])
    p.set(phi_1=deg(v["phi_A1"]), phi_2=deg(v["phi_A2"]), omega_r=omega_r, T_r=t_r)
    p.set(omega_g=omega_g, T_g=t_g, A_g=a_g, v_g=a_g * w_g, A_r_xy=cm.values["A_r"])
    p.set(v_z=-z.values["z_v"], A_r_z=z.values["z_A1"])
    e.set(theta_0=r["theta_c"], theta_1=r["theta_A1"], theta_2=r["theta_A2"])
    e.set(phi_1=deg(r["phi_A1"]), phi_2=deg(r["phi_A2"]), omega_r=r["omega"], T_r=t_r_err)
    e.set(omega_g=omega_g_err, T_g=t_g_err, A_g=a_g_err, A_r_xy=cm.errors["A_r"])
    e.set(v_g=math.hypot(a_g_err * w_g, a_g * cm.errors["omega_g"]), v_z=z.errors["z_v"])
    e.set(A_r_z=z.errors["z_A1"])
    if tank_treading:
        m, rate, rate_err, _, _ = wave
        t_tt, t_tt_err = _period(rate / m, rate_err / m)
        p.set(T_tt=t_tt)
        e.set(T_tt=t_tt_err)
    return ModeResult("grtt", win.span, parameters=p, uncertainties=e, diagnostics=diag)


def _steady_rotation(t: np.ndarray, phi: np.ndarray, tol: Tolerances) -> bool:
    """phi [degrees] turns at the same mean rate in both halves of the window (within 10 degrees
    or a quarter of the turning) and its fluctuation about that is stationary."""
    half = len(t) // 2
    turned = [
        _line(t[k], phi[k])[0] * (t[k][-1] - t[k][0]) for k in (slice(0, half), slice(half, None))
    ]
    if abs(turned[0] - turned[1]) > max(10.0, 0.25 * (abs(turned[0]) + abs(turned[1]))):
        return False
    slope, _, intercept, _ = _line(t, phi)
    residual = phi - (slope * (t - t[0]) + intercept)
    return _stationary(t, residual, tol.steady_deg, tol.spread_ratio)


def _irregular(win: _Window, tol: Tolerances, diag: dict) -> ModeResult:
    """No period and no symmetry: irregular if theta, S_zz and phi (less its mean rotation) are
    stationary, else still transient (a symmetry-breaking oscillation growing, a new mode
    forming)."""
    szz = win.obs["gyration"][:, 2, 2]
    scale = float(np.trace(win.obs["gyration"], axis1=1, axis2=2).mean())
    stationary = _stationary(win.t, szz / scale, 0.02, tol.spread_ratio)
    p = Parameters()
    if win.defined.sum() >= tol.min_frames:
        t, theta = win.theta()
        stationary = stationary and _stationary(t, theta, tol.steady_deg, tol.spread_ratio)
        # phi is meaningful only for a clearly inclined normal
        if theta.mean() > 20.0 and win.angles.sum() >= tol.min_frames:
            phi = win.obs["phi"][win.angles]
            stationary = stationary and _steady_rotation(win.t[win.angles], phi, tol)
        p.set(theta_mean=float(theta.mean()), theta_std=float(theta.std()))
    if not stationary:
        return _transient(win, "no period, not stationary", diag, p)
    return ModeResult("irregular", win.span, parameters=p, diagnostics=diag)


DEFORMING = ("rocking", "grtt", "tank_treading", "swinging", "flapping", "irregular")
"""Modes whose shape or orientation changes in time: their velocity ranges are reported."""


def _complete(result: ModeResult, win: _Window, run: _Run, tol: Tolerances) -> None:
    """What every mode reports: mean velocities where the mode's fit gave none, velocity ranges
    (deforming modes), the theta oscillation amplitude and its growth, the time the mode is
    reached and the quasi-tilted plateau before it (rocking, GRTT, transient)."""
    p, e = result.parameters, result.uncertainties
    if p.v_z is None:
        vz, vz_err = win.velocity(2)
        p.set(v_z=-vz)
        e.set(v_z=vz_err)
    if p.v_h is None:
        (vx, vx_err), (vy, vy_err) = win.velocity(0), win.velocity(1)
        p.set(v_h=math.hypot(vx, vy))
        e.set(v_h=math.hypot(vx_err, vy_err))
    if result.mode in DEFORMING:
        velocity = win.obs["com_velocity"]
        v_z = -velocity[:, 2]
        v_h = np.hypot(velocity[:, 0], velocity[:, 1])
        p.set(v_z_min=np.nanmin(v_z), v_z_max=np.nanmax(v_z))
        p.set(v_h_min=np.nanmin(v_h), v_h_max=np.nanmax(v_h))
    amp_t, amplitude = oscillation_amplitude(run.times, run.theta_signed)
    in_window = amp_t >= win.t[0]
    if in_window.any():
        p.set(A_o=amplitude[in_window][-1])
    rate, rate_err, count = oscillation_growth_rate(run.times, run.theta_signed)
    if count >= 4 and rate > 0:
        p.set(growth_rate=rate)
        e.set(growth_rate=rate_err)
        result.diagnostics["growth_points"] = count
    if result.reached_at is None and result.mode != "transient":
        result.reached_at = _mode_reached(result.mode, win, run, amp_t, amplitude, tol)
    if result.mode in ("rocking", "grtt", "transient"):
        end = result.reached_at if result.reached_at is not None else win.t[-1]
        plateau = tilted_plateau(run.times, run.theta, end, tol.steady_deg)
        if plateau is not None:
            p.set(theta_t=plateau[0])
            result.diagnostics["plateau"] = [plateau[1], plateau[2]]


def _mode_reached(
    mode: str,
    win: _Window,
    run: _Run,
    amp_t: np.ndarray,
    amplitude: np.ndarray,
    tol: Tolerances,
) -> float | None:
    """Oscillating angles: from when the theta oscillation amplitude stays within the window's
    range (a fifth either side); otherwise from when theta stays within the window's band."""
    in_window = amp_t >= win.t[0]
    if mode in ("rocking", "grtt") and in_window.sum() >= 4:
        low, high = amplitude[in_window].min(), amplitude[in_window].max()
        return reached_at(amp_t, amplitude, 0.8 * low, 1.25 * high)
    theta = win.theta()[1]
    if len(theta) < tol.min_frames:
        return None
    margin = max(0.1 * float(np.ptp(theta)), tol.oscillation_deg)
    return reached_at(run.times, run.theta, theta.min() - margin, theta.max() + margin)
