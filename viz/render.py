"""``tiloop render``: a trajectory's shapes and observables as a rerun recording (``.rrd``).

The file opens in the rerun viewer (``rerun RUN.rrd``) with a default layout: the 3D loop (one
colour per bead, bead 0 black, radius 0.35 d, closed backbone) next to time series of theta, phi,
v_CM,z and v_CM,h over the whole run, on the timeline ``t [τ_b]`` (see :mod:`tiloop.viz.recorder`).
Nothing is spawned and nothing goes over the network.

The default frame is ``com``, as in the paper's movies: in the ``lab`` frame a loop sinks by about
1.6 d per tau_b, so over a long run the viewer's automatic camera shows it as a dot.

Examples
--------
Shell::

    tiloop render RUN.h5 -o RUN.rrd --frame corotating --every 10
"""

from __future__ import annotations

import os
from typing import Any

from tiloop.io.progress import ProgressBar

BLOCK = 8192
"""Frames logged per ``send_columns`` call when rendering a file."""


def render(
    trajectory: Any,
    path: str | os.PathLike,
    frame: str = "com",
    every: int = 1,
    show_progress: bool = True,
) -> int:
    """Write a trajectory to a rerun recording through :class:`RerunRecorder`.

    Parameters
    ----------
    trajectory : tiloop.io.trajectory.Record
    path : path-like
        Output ``.rrd`` file (overwritten).
    frame : {"lab", "com", "corotating"}
        Reference frame of the shapes (:mod:`tiloop.viz.frames`).
    every : int
        Keep one frame in ``every`` (velocities are then differences over the kept frames).
    show_progress : bool
        Draw a progress bar on stderr when it is a terminal.

    Returns
    -------
    int
        Number of frames written.
    """
    from .recorder import RerunRecorder  # rerun-sdk, imported only to record

    if every < 1:
        raise ValueError(f"every must be a positive integer, got {every}")
    times = trajectory.times[::every]
    positions = trajectory.positions[::every]
    bar = ProgressBar(len(times), "render", enabled=None if show_progress else False)
    with RerunRecorder(
        path,
        trajectory.n_beads,
        trajectory.closed,
        frame=frame,
        title=trajectory.title,
    ) as recorder:
        for start in range(0, len(times), BLOCK):
            stop = min(start + BLOCK, len(times))
            recorder.append(times[start:stop], positions[start:stop])
            bar.update(stop, extra=f"t = {times[stop - 1]:.1f}")
    bar.close()
    return recorder.frames_logged
