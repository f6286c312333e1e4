"""Rerun recordings (``.rrd``) of a loop's shape and observables, written in blocks of frames.

:class:`RerunRecorder` is the one way tiloop logs to rerun: ``tiloop run --rrd`` feeds it each block
of frames as the simulation produces them, and ``tiloop render`` streams a finished trajectory
through it. Logging is columnar (``send_columns``), one call per entity and block.

Contents of a recording (entity paths)::

    shape/beads         Points3D, one colour per bead (bead 0 black), radius 0.35 d
    shape/backbone      LineStrips3D through the beads, closed for a loop
    plots/theta         polar angle of the loop normal [deg]
    plots/phi           unwrapped azimuth of the loop normal [deg]
    plots/v_cm_z        vertical velocity of the centre of mass [d/tau_b] (negative: sinking)
    plots/v_cm_h        horizontal speed of the centre of mass [d/tau_b]

Timelines: ``t [τ_b]`` is the simulated time as a sequence in units of tau_b (or of 0.1, 0.01
or 0.001 tau_b where the frames' times need it, named so, e.g. ``t [0.01 τ_b]``; see
:func:`time_unit`), played back at 100 tau_b per second by default; ``frame`` is the frame index.
The time series show the whole run. theta and phi have gaps where the loop normal or its
azimuth is undefined (NaN, see :mod:`tiloop.analysis.observables`).

The layout is stored twice: a provisional one when the file is opened (so that a recording cut
short still opens with it), and at :meth:`RerunRecorder.close` the final one, which knows the
whole run: each plot's vertical range covers its series with a least span (so rounding noise is
not blown up into curves) and the 3D eye frames the loop over the whole run.
Shapes are shown in the chosen reference frame (:mod:`tiloop.viz.frames`); the observables are
always those of the lab frame. Velocities are second-order finite differences in time
(``observables.velocity``); to compute them with central differences the recorder logs each
frame once the next one has arrived, so the last frame of a block appears with the next block
or at :meth:`RerunRecorder.close`.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from tiloop.analysis import observables

from . import frames

SERIES = (
    ("theta", "θ [deg]", (31, 119, 180), None),
    ("phi", "φ [deg]", (255, 127, 14), 10.0),
    ("v_cm_z", "v_CM,z [d/τ_b]", (44, 160, 44), 0.02),
    ("v_cm_h", "v_CM,h [d/τ_b]", (214, 39, 40), 0.02),
)
"""Time series of a recording: entity name under ``plots/``, display name, RGB colour, and the
least span of its vertical axis (None: the fixed range :data:`THETA_RANGE`)."""

THETA_RANGE = (0.0, 90.0)
"""Vertical range of the theta plot [deg]: all of theta's values."""

PLAYBACK_SPEED = 100.0
"""Default playback speed of the viewer: 100 tau_b of simulated time per second."""

TIME_UNITS = (1.0, 0.1, 0.01, 0.001)
"""Candidate units of the ``t`` timeline [tau_b], coarsest first."""

FIELD_OF_VIEW = 40.0
"""Narrowest angle [deg] of the 3D view that the framing of the loop allows for (the viewer's
vertical field of view, narrowed horizontally in a pane taller than wide)."""

EYE_DIRECTION = (0.55, -1.0, 0.4)
"""Direction from the look target to the eye: from the front-right, a little above."""


def time_unit(times: np.ndarray) -> float:
    """The coarsest of :data:`TIME_UNITS` of which every time is a whole multiple.

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]

    Returns
    -------
    float [tau_b]; the finest unit if none fits (times are then rounded to it).

    Examples
    --------
    >>> time_unit(np.array([0.0, 1.0, 2.0])), time_unit(np.array([0.0, 0.25, 0.5]))
    (1.0, 0.01)
    """
    times = np.asarray(times, dtype=np.float64)
    for unit in TIME_UNITS:
        ticks = times / unit
        if np.all(np.abs(ticks - np.round(ticks)) < 1e-6):
            return unit
    return TIME_UNITS[-1]


def timeline_name(unit: float) -> str:
    """Name of the time timeline, with its unit: ``t [τ_b]`` or e.g. ``t [0.01 τ_b]``."""
    return "t [τ_b]" if unit == 1.0 else f"t [{unit:g} τ_b]"


def axis_range(low: float, high: float, least_span: float) -> tuple[float, float]:
    """Vertical range of a plot: ``[low, high]`` widened to at least ``least_span``, plus 5 %.

    Parameters
    ----------
    low, high : float
        Smallest and largest finite value of the series (NaN if it has none).
    least_span : float
        Smallest range shown, centred on the values.

    Returns
    -------
    tuple of float
    """
    if not (np.isfinite(low) and np.isfinite(high)):
        low, high = 0.0, 0.0
    centre = 0.5 * (low + high)
    half = 0.5 * max(high - low, least_span) * 1.05
    return centre - half, centre + half


class Extent:
    """What a recording shows over its whole run, gathered block by block for the final layout.

    Attributes
    ----------
    low, high : dict of str to float
        Smallest and largest finite value of each series of :data:`SERIES` (NaN: none yet).
    centre_low, centre_high : ndarray, shape (3,), float64 [d]
        Corners of the box around the shown centre of mass.
    reach : float [d]
        Largest distance of a bead from the centre of mass.
    """

    def __init__(self) -> None:
        self.low = {key: np.nan for key, *_ in SERIES}
        self.high = {key: np.nan for key, *_ in SERIES}
        self.centre_low = np.full(3, np.inf)
        self.centre_high = np.full(3, -np.inf)
        self.reach = 0.0

    def add(self, values: dict[str, np.ndarray], shown: np.ndarray) -> None:
        """Take in a block of series values (each shape (B,)) and shown shapes (B, N, 3) [d]."""
        for key, series in values.items():
            finite = series[np.isfinite(series)]
            if finite.size:
                self.low[key] = np.fmin(self.low[key], finite.min())
                self.high[key] = np.fmax(self.high[key], finite.max())
        centre = shown.mean(axis=1)
        self.centre_low = np.minimum(self.centre_low, centre.min(axis=0))
        self.centre_high = np.maximum(self.centre_high, centre.max(axis=0))
        distance = np.linalg.norm(shown - centre[:, None, :], axis=2)
        self.reach = max(self.reach, float(distance.max(initial=0.0)))

    def ranges(self) -> dict[str, tuple[float, float]]:
        """Vertical range of each plot (:func:`axis_range`; theta: :data:`THETA_RANGE`)."""
        return {
            key: THETA_RANGE if least is None else axis_range(self.low[key], self.high[key], least)
            for key, _, _, least in SERIES
        }

    def eye(self) -> tuple[np.ndarray, np.ndarray]:
        """Eye position and look target [d] that keep every shown bead of the run in view.

        The beads lie in a sphere of radius ``reach`` plus half the diagonal of the box of
        the shown centre of mass; the eye sits at the distance where that sphere fills the
        narrowest angle :data:`FIELD_OF_VIEW`.
        """
        if not np.all(np.isfinite(self.centre_low)):
            return np.array(EYE_DIRECTION) * 10.0, np.zeros(3)
        target = 0.5 * (self.centre_low + self.centre_high)
        radius = max(self.reach + 0.5 * np.linalg.norm(self.centre_high - self.centre_low), 1.0)
        distance = radius / np.sin(np.radians(FIELD_OF_VIEW / 2))
        direction = np.array(EYE_DIRECTION) / np.linalg.norm(EYE_DIRECTION)
        return target + distance * direction, target


def default_blueprint(
    frame: str,
    title: str | None = None,
    unit: float = 1.0,
    extent: Extent | None = None,
) -> Any:
    """The viewer layout: the 3D shape on the left, the four time series stacked on the right.

    Every time series shows the whole run on the ``t`` timeline. Without ``extent`` (the
    provisional layout) only theta has a fixed vertical range and the viewer places the eye;
    with it, every plot's range and the eye come from the whole run (:class:`Extent`).

    Parameters
    ----------
    frame : str
        Name of the reference frame, shown in the 3D view's title.
    title : str, optional
        Scene title, prefixed to the 3D view's title.
    unit : float
        Unit of the ``t`` timeline [tau_b] (:func:`time_unit`).
    extent : Extent, optional
        The whole run's ranges and reach.

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    import rerun as rr
    import rerun.blueprint as rrb

    name = f"{title} — {frame} frame" if title else f"shape ({frame} frame)"
    ranges = {"theta": THETA_RANGE} if extent is None else extent.ranges()
    whole_run = rrb.TimeAxis(
        view_range=rr.TimeRange(
            start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
        )
    )
    series = [
        rrb.TimeSeriesView(
            origin=f"/plots/{key}",
            name=label,
            axis_x=whole_run,
            axis_y=rrb.ScalarAxis(range=ranges[key]) if key in ranges else None,
            plot_legend=rrb.PlotLegend(visible=False),
        )
        for key, label, _, _ in SERIES
    ]
    eye = None
    if extent is not None:
        position, target = extent.eye()
        eye = rrb.EyeControls3D(position=position, look_target=target, eye_up=(0.0, 0.0, 1.0))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/shape", name=name, eye_controls=eye),
            rrb.Vertical(*series, row_shares=[3, 2, 2, 2]),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=timeline_name(unit), fps=PLAYBACK_SPEED / unit),
    )


class RerunRecorder:
    """Write a rerun recording of a trajectory, one block of frames at a time.

    Parameters
    ----------
    path : path-like
        The ``.rrd`` file to write (overwritten).
    n_beads : int
    closed : bool
        A loop (backbone drawn closed) or an open fibre.
    blueprint : bool
        Store the default viewer layout (:func:`default_blueprint`) in the file.
    frame : {"lab", "com", "corotating"}
        Reference frame of the shapes (:mod:`tiloop.viz.frames`).
    title : str, optional
        Scene title, shown in the 3D view's title.
    bead_radius : float
        Radius of the drawn beads [d]; smaller than the physical 0.5 so that motion shows.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "ring.rrd"
    >>> ring = np.stack([np.cos(np.arange(6)), np.sin(np.arange(6)), np.zeros(6)], axis=1)
    >>> rec = RerunRecorder(path, n_beads=6, closed=True)
    >>> rec.append(np.array([0.0, 1.0, 2.0]), np.array([ring, ring - 1.0, ring - 2.0]))
    >>> rec.close()
    >>> rec.frames_logged
    3
    """

    def __init__(
        self,
        path: str | os.PathLike,
        n_beads: int,
        closed: bool,
        blueprint: bool = True,
        frame: str = "com",
        title: str | None = None,
        bead_radius: float = 0.35,
    ) -> None:
        import rerun as rr

        if frame not in frames.FRAMES:
            raise ValueError(f"frame must be one of {', '.join(frames.FRAMES)}, got {frame!r}")
        if n_beads < 1:
            raise ValueError(f"n_beads must be positive, got {n_beads}")
        self.path = Path(path)
        self.n_beads = int(n_beads)
        self.closed = bool(closed)
        self.frame = frame
        self.title = title
        self.frames_logged = 0
        self._rr = rr
        self._rec = rr.RecordingStream("tiloop", recording_id=uuid.uuid4())
        self._blueprint = blueprint
        # The file is opened at the first block, whose times fix the timeline's unit.
        self._unit: float | None = None
        self._extent = Extent()
        self._log_static(bead_radius)
        # Frames received but not all logged: the last two logged ones stay as context for the
        # finite differences, the newest one waits for its successor.
        self._buffer: dict[str, np.ndarray] | None = None
        self._n_context = 0
        self._last_normal: np.ndarray | None = None
        self._last_phi: float | None = None
        self._closed = False

    def _open(self, unit: float) -> None:
        """Write the file from here on, with the provisional layout for timeline unit ``unit``."""
        self._unit = unit
        layout = default_blueprint(self.frame, self.title, unit) if self._blueprint else None
        self._rec.save(self.path, default_blueprint=layout)

    def _log_static(self, bead_radius: float) -> None:
        rr = self._rr
        rec = self._rec
        rec.log("shape", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(
            "shape/beads",
            rr.Points3D.from_fields(colors=frames.bead_colors(self.n_beads), radii=bead_radius),
            static=True,
        )
        rec.log(
            "shape/backbone",
            rr.LineStrips3D.from_fields(colors=(120, 120, 120), radii=0.04),
            static=True,
        )
        for key, label, color, _ in SERIES:
            rec.log(
                f"plots/{key}", rr.SeriesLines(names=label, colors=color, widths=1.5), static=True
            )

    def append(self, times: np.ndarray, positions: np.ndarray) -> None:
        """Add a block of frames, in time order, after those already appended.

        Parameters
        ----------
        times : ndarray, shape (B,), float64 [tau_b]
        positions : ndarray, shape (B, N, 3), float64 [d], lab frame
        """
        if self._closed:
            raise ValueError("append() after close()")
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != (len(times), self.n_beads, 3):
            raise ValueError(
                f"positions must have shape (B, {self.n_beads}, 3) with B = len(times) = "
                f"{len(times)}, got {positions.shape}"
            )
        if len(times) == 0:
            return
        if self._unit is None:
            self._open(time_unit(times))
        normal = observables.loop_normal(
            observables.gyration_tensor(positions), previous=self._last_normal
        )
        theta, phi = observables.polar_angles(normal)
        defined = np.flatnonzero(np.isfinite(phi))
        if defined.size and self._last_phi is not None:
            phi = phi + 360.0 * np.round((self._last_phi - phi[defined[0]]) / 360.0)
        turn = frames.hold_angle(phi, before=self._last_phi)
        if defined.size:
            self._last_phi = float(phi[defined[-1]])
        known = np.flatnonzero(np.isfinite(normal[:, 0]))
        if known.size:
            self._last_normal = normal[known[-1]]
        block = {
            "times": times,
            "positions": positions,
            "com": observables.centre_of_mass(positions),
            "theta": theta,
            "phi": phi,
            "turn": turn,
        }
        if self._buffer is None:
            self._buffer = block
        else:
            self._buffer = {k: np.concatenate([self._buffer[k], v]) for k, v in block.items()}
        self._flush(final=False)

    def _flush(self, final: bool) -> None:
        """Log the buffered frames whose velocities are known; keep the context for the rest."""
        buffer = self._buffer
        if buffer is None:
            return
        total = len(buffer["times"])
        # The first frame's one-sided difference uses frames 0, 1, 2: wait until they are here.
        if not final and self.frames_logged == 0 and total < 3:
            return
        stop = total if final else total - 1
        if stop > self._n_context:
            velocity = observables.velocity(buffer["times"], buffer["com"])
            ready = slice(self._n_context, stop)
            self._log_frames({k: v[ready] for k, v in buffer.items()}, velocity[ready])
        keep = min(total, 3)
        self._buffer = {k: v[total - keep :] for k, v in buffer.items()}
        self._n_context = keep - (total - stop)

    def _log_frames(self, block: dict[str, np.ndarray], velocity: np.ndarray) -> None:
        rr = self._rr
        count = len(block["times"])
        shown = frames.transform(block["positions"], self.frame, block["com"], block["turn"])
        strip = np.concatenate([shown, shown[:, :1]], axis=1) if self.closed else shown
        index = [
            rr.TimeColumn(
                timeline_name(self._unit), sequence=np.round(block["times"] / self._unit)
            ),
            rr.TimeColumn("frame", sequence=np.arange(count) + self.frames_logged),
        ]
        send = self._rec.send_columns
        send(
            "shape/beads",
            indexes=index,
            columns=rr.Points3D.columns(positions=shown.reshape(-1, 3)).partition(
                np.full(count, self.n_beads)
            ),
        )
        send(
            "shape/backbone",
            indexes=index,
            columns=rr.LineStrips3D.columns(strips=strip).partition(np.ones(count, dtype=int)),
        )
        values = {
            "theta": block["theta"],
            "phi": block["phi"],
            "v_cm_z": velocity[:, 2],
            "v_cm_h": np.hypot(velocity[:, 0], velocity[:, 1]),
        }
        for key, *_ in SERIES:
            send(f"plots/{key}", indexes=index, columns=rr.Scalars.columns(scalars=values[key]))
        self._extent.add(values, shown)
        self.frames_logged += count

    def close(self) -> None:
        """Log the frames still held back and finish the file (idempotent)."""
        if self._closed:
            return
        if self._unit is None:
            self._open(TIME_UNITS[0])
        self._flush(final=True)
        self._buffer = None
        self._closed = True
        if self._blueprint:
            layout = default_blueprint(self.frame, self.title, self._unit, self._extent)
            self._rec.send_blueprint(layout, make_active=True, make_default=True)
        self._rec.flush()
        self._rec.disconnect()

    def __enter__(self) -> RerunRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
