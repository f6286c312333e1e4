"""Reference frames for movies and snapshots, and the bead colours shared by movies and figures.

Three frames (the paper's appendix A uses the last two):

``lab``
    Positions as simulated; gravity along -z.
``com``
    Translating with the centre of mass: ``r - r_CM(t)``.
``corotating``
    The ``com`` frame, also rotated about the vertical axis through the centre of mass by
    ``-phi(t)``, the unwrapped azimuth of the loop normal (docs/model.md). The horizontal projection
    of the normal then always points along +x: a frozen-rotating loop stands still, and a loop that
    tank-treads or gyrates shows only the motion relative to the rotating shape (beads travelling
    along the loop). Where the azimuth is undefined (NaN: the loop nearly horizontal or its normal
    ill-defined, see :mod:`tiloop.analysis.observables`) the frame keeps the last defined angle
    (:func:`hold_angle`). The ``phi`` oscillation of the rocking mode is removed by this frame, its
    ``theta`` oscillation is not -- use ``com`` to see rocking in full.
"""

from __future__ import annotations

import colorsys

import numpy as np

from tiloop.analysis.observables import rotate_about_z

__all__ = [
    "FRAMES",
    "rotate_about_z",
    "hold_angle",
    "to_com",
    "to_corotating",
    "transform",
    "bead_colors",
]

FRAMES = ("lab", "com", "corotating")
"""Names of the reference frames, as accepted by :func:`transform`."""


def to_com(positions: np.ndarray, com: np.ndarray | None = None) -> np.ndarray:
    """Positions relative to the centre of mass.

    Parameters
    ----------
    positions : ndarray, shape (F, N, 3), float64 [d]
    com : ndarray, shape (F, 3), float64 [d], optional
        Centre of mass of each frame; computed from ``positions`` when omitted.

    Returns
    -------
    ndarray, shape (F, N, 3), float64 [d]; the mean over beads is zero in every frame.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if com is None:
        com = positions.mean(axis=1)
    return positions - np.asarray(com, dtype=np.float64)[:, None, :]


def hold_angle(phi: np.ndarray, before: float | None = None) -> np.ndarray:
    """The azimuth with each undefined (NaN) value replaced by the last defined one before it.

    Parameters
    ----------
    phi : ndarray, shape (F,), float64 [degrees], NaN where undefined
    before : float, optional
        Angle [degrees] held before the first defined value (for a trajectory in blocks); by
        default the first defined value, or 0 if there is none.

    Returns
    -------
    ndarray, shape (F,), float64 [degrees], finite

    Examples
    --------
    >>> hold_angle(np.array([np.nan, 10.0, np.nan, np.nan, 30.0])).tolist()
    [10.0, 10.0, 10.0, 10.0, 30.0]
    """
    phi = np.asarray(phi, dtype=np.float64)
    defined = np.isfinite(phi)
    if before is None:
        before = float(phi[defined][0]) if defined.any() else 0.0
    # index of the last defined value at or before each frame (-1: none yet)
    last = np.maximum.accumulate(np.where(defined, np.arange(len(phi)), -1))
    return np.where(last >= 0, phi[np.maximum(last, 0)], before)


def to_corotating(
    positions: np.ndarray, phi: np.ndarray, com: np.ndarray | None = None
) -> np.ndarray:
    """Positions in the frame translating with the centre of mass and rotating with the normal.

    Parameters
    ----------
    positions : ndarray, shape (F, N, 3), float64 [d]
    phi : ndarray, shape (F,), float64 [degrees]
        Unwrapped azimuth of the loop normal (``observables.compute(...)["phi"]``); NaN values
        are held at the last defined angle (:func:`hold_angle`).
    com : ndarray, shape (F, 3), float64 [d], optional

    Returns
    -------
    ndarray, shape (F, N, 3), float64 [d]; each frame is ``R_z(-phi) (r - r_CM)``.
    """
    return rotate_about_z(to_com(positions, com), -hold_angle(phi))


def transform(
    positions: np.ndarray,
    frame: str,
    com: np.ndarray | None = None,
    phi: np.ndarray | None = None,
) -> np.ndarray:
    """Positions in the named reference frame.

    Parameters
    ----------
    positions : ndarray, shape (F, N, 3), float64 [d]
    frame : {"lab", "com", "corotating"}
    com : ndarray, shape (F, 3), float64 [d], optional
    phi : ndarray, shape (F,), float64 [degrees]
        Required for ``corotating``.

    Returns
    -------
    ndarray, shape (F, N, 3), float64 [d]
    """
    if frame == "lab":
        return np.asarray(positions, dtype=np.float64)
    if frame == "com":
        return to_com(positions, com)
    if frame == "corotating":
        if phi is None:
            raise ValueError("frame 'corotating' needs phi, the azimuth of the loop normal")
        return to_corotating(positions, phi, com)
    raise ValueError(f"frame must be one of {', '.join(FRAMES)}, got {frame!r}")


def bead_colors(n_beads: int) -> np.ndarray:
    """One colour per bead: bead 0 black, the others a hue wheel around the chain.

    The black bead marks a material point (the paper's movies follow one to show tank-treading),
    and the hue gradient shows the beads' order along the loop.

    Parameters
    ----------
    n_beads : int

    Returns
    -------
    ndarray, shape (N, 3), uint8, RGB
    """
    rgb = [colorsys.hsv_to_rgb(i / n_beads, 0.85, 0.92) for i in range(n_beads)]
    colors = np.round(255 * np.array(rgb, dtype=np.float64).reshape(n_beads, 3)).astype(np.uint8)
    if n_beads:
        colors[0] = 0
    return colors
