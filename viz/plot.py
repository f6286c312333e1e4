"""``tiloop plot``: PNG figures of a trajectory's observables (matplotlib, Agg backend).

Figures written to the output folder, in paper units (t [tau_b], lengths [d], angles [deg],
velocities [d/tau_b])::

    theta.png        polar angle of the loop normal, theta(t)
    phi.png          unwrapped azimuth of the loop normal, phi(t)
    com_xy.png       horizontal projection of the centre-of-mass path, y_CM against x_CM
    velocity.png     v_CM,z(t) and v_CM,h(t)
    curvature.png    local curvature at two beads against t
    shapes.png       3D shapes at chosen times, centre of mass subtracted

theta and phi have gaps where they are undefined (NaN, see :mod:`tiloop.analysis.observables`).

Examples
--------
Shell::

    tiloop plot RUN.h5 -o figures --beads 0 18 --times 0 4000 88000
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

T_LABEL = r"$t$ [$\tau_b$]"
FONT = {
    "font.size": 12,
    "axes.titlesize": 13,
    "axes.labelsize": 12,
    "legend.fontsize": 11,
    "figure.dpi": 100,
}


def nearest_frames(times: np.ndarray, wanted: list[float]) -> list[int]:
    """Indices of the frames closest in time to each wanted time.

    Parameters
    ----------
    times : ndarray, shape (F,), float64 [tau_b]
    wanted : list of float [tau_b]

    Returns
    -------
    list of int, one per wanted time
    """
    return [int(np.argmin(np.abs(times - t))) for t in wanted]


def _figure(title: str | None, layout: str | None = "constrained", **kwargs: Any) -> Any:
    from matplotlib.figure import Figure

    fig = Figure(layout=layout, **kwargs)
    if title:
        fig.suptitle(title)
    return fig


def _time_axes(ax: Any, values: np.ndarray) -> None:
    """Grid, plain tick labels, and a visible range around a (nearly) constant series."""
    ax.grid(alpha=0.3)
    ax.ticklabel_format(axis="y", useOffset=False)
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return
    low, high = float(finite.min()), float(finite.max())
    centre = 0.5 * (low + high)
    least_span = 1e-3 * max(abs(centre), 1.0)
    if high - low < least_span:
        ax.set_ylim(centre - 50 * least_span, centre + 50 * least_span)


def _save(fig: Any, path: Path, dpi: int) -> Path:
    fig.savefig(path, dpi=dpi)
    return path


def plot(
    trajectory: Any,
    outdir: str | Path,
    beads: tuple[int, int] | None = None,
    times: list[float] | None = None,
    dpi: int = 120,
) -> list[Path]:
    """Write the figures of a trajectory as PNG files.

    Parameters
    ----------
    trajectory : tiloop.io.trajectory.Trajectory
    outdir : path-like
        Folder for the figures (created if missing).
    beads : pair of int, optional
        Beads whose local curvature is plotted (default 0 and N // 2).
    times : list of float, optional
        Times of the 3D snapshots [tau_b], each shown at the nearest frame (default: first,
        middle and last frame).
    dpi : int
        Resolution of the PNG files.

    Returns
    -------
    list of Path
        The files written, in the order of the module docstring.

    Raises
    ------
    ValueError
        If a bead index is out of range or the trajectory has no frames.
    """
    import matplotlib

    matplotlib.use("Agg")
    from tiloop.analysis import observables

    from . import frames

    n_frames, n_beads = trajectory.positions.shape[:2]
    if n_frames == 0:
        raise ValueError("the trajectory has no frames")
    beads = (0, n_beads // 2) if beads is None else tuple(beads)
    for bead in beads:
        if not 0 <= bead < n_beads:
            raise ValueError(f"bead {bead} out of range (the loop has beads 0..{n_beads - 1})")
    snapshot_frames = (
        [0, n_frames // 2, n_frames - 1]
        if times is None
        else nearest_frames(trajectory.times, times)
    )
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    title = trajectory.title
    t = trajectory.times
    obs = observables.compute(t, trajectory.positions, trajectory.closed)
    written = []
    with matplotlib.rc_context(FONT):
        for key, label in (("theta", r"$\theta$ [deg]"), ("phi", r"$\varphi$ [deg]")):
            fig = _figure(title, figsize=(7, 4))
            ax = fig.add_subplot()
            ax.plot(t, obs[key], lw=1.2)
            ax.set(xlabel=T_LABEL, ylabel=label, title=f"{label.split(' ')[0]} of the loop normal")
            _time_axes(ax, obs[key])
            if key == "theta":
                ax.set(ylim=(0.0, 90.0), yticks=np.arange(0.0, 91.0, 15.0))
            written.append(_save(fig, outdir / f"{key}.png", dpi))

        fig = _figure(title, figsize=(6, 6))
        ax = fig.add_subplot()
        com = obs["com"]
        ax.plot(com[:, 0], com[:, 1], lw=1.0, color="0.3")
        ax.plot(com[0, 0], com[0, 1], "o", color="tab:green", label=f"t = {t[0]:g}")
        ax.plot(com[-1, 0], com[-1, 1], "s", color="tab:red", label=f"t = {t[-1]:g}")
        ax.set(
            xlabel=r"$x_{CM}$ [$d$]",
            ylabel=r"$y_{CM}$ [$d$]",
            title="centre of mass, horizontal projection",
        )
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend()
        ax.grid(alpha=0.3)
        written.append(_save(fig, outdir / "com_xy.png", dpi))

        velocity = obs["com_velocity"]
        fig = _figure(title, figsize=(7, 6))
        top, bottom = fig.subplots(2, 1, sharex=True)
        speed_h = np.hypot(velocity[:, 0], velocity[:, 1])
        top.plot(t, velocity[:, 2], lw=1.2, color="tab:green")
        top.set(ylabel=r"$v_{CM,z}$ [$d/\tau_b$]", title="centre-of-mass velocity")
        bottom.plot(t, speed_h, lw=1.2, color="tab:red")
        bottom.set(xlabel=T_LABEL, ylabel=r"$v_{CM,h}$ [$d/\tau_b$]")
        _time_axes(top, velocity[:, 2])
        _time_axes(bottom, speed_h)
        written.append(_save(fig, outdir / "velocity.png", dpi))

        fig = _figure(title, figsize=(7, 4))
        ax = fig.add_subplot()
        for bead, style in zip(beads, ("-", "--"), strict=True):
            ax.plot(t, obs["curvature"][:, bead], style, lw=1.2, label=f"bead {bead}")
        ax.set(xlabel=T_LABEL, ylabel=r"$\kappa$ [$1/d$]", title="local curvature")
        ax.legend()
        _time_axes(ax, obs["curvature"][:, list(beads)].ravel())
        written.append(_save(fig, outdir / "curvature.png", dpi))

        written.append(
            _save(
                _shapes_figure(trajectory, snapshot_frames, title, frames),
                outdir / "shapes.png",
                dpi,
            )
        )
    return written


def _shapes_figure(
    trajectory: Any, snapshot_frames: list[int], title: str | None, frames: Any
) -> Any:
    """3D shapes at the given frames, centre of mass subtracted, on common equal axes."""
    shapes = frames.to_com(trajectory.positions[snapshot_frames])
    colors = frames.bead_colors(trajectory.n_beads) / 255.0
    half = max(float(np.abs(shapes).max()), 0.5) * 1.1
    # Constrained layout does not account for 3D axis labels: place the axes by hand.
    fig = _figure(title, layout=None, figsize=(4.8 * len(snapshot_frames), 5.4))
    fig.subplots_adjust(left=0.0, right=0.95, bottom=0.04, top=0.86, wspace=0.12)
    for k, (index, shape) in enumerate(zip(snapshot_frames, shapes, strict=True)):
        ax = fig.add_subplot(1, len(snapshot_frames), k + 1, projection="3d")
        line = np.concatenate([shape, shape[:1]]) if trajectory.closed else shape
        ax.plot(line[:, 0], line[:, 1], line[:, 2], color="0.5", lw=1.0)
        ax.scatter(shape[:, 0], shape[:, 1], shape[:, 2], c=colors, s=40, depthshade=False)
        ax.set(xlim=(-half, half), ylim=(-half, half), zlim=(-half, half))
        ax.set_box_aspect((1, 1, 1), zoom=0.82)
        ax.set_xlabel(r"$x - x_{CM}$ [$d$]", labelpad=6)
        ax.set_ylabel(r"$y - y_{CM}$ [$d$]", labelpad=6)
        ax.set_zlabel(r"$z - z_{CM}$ [$d$]", labelpad=6)
        ax.set_title(f"t = {trajectory.times[index]:g} " + r"$\tau_b$")
    return fig
