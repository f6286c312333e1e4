"""Movies (rerun .rrd), figures (PNG) and reference frames of tiloop.viz."""

from __future__ import annotations

import importlib.util
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tiloop.analysis import observables
from tiloop.cli import main
from tiloop.io.trajectory import TrajectoryError, TrajectoryWriter, read
from tiloop.model.fibre import ring
from tiloop.viz import frames
from tiloop.viz import recorder as R
from tiloop.viz.recorder import RerunRecorder

BENCH = Path(__file__).resolve().parents[1] / "bench"

N_BEADS = 12
N_FRAMES = 40
OMEGA = 0.3  # rotation rate of the rigid ring about the vertical axis [rad / tau_b]
DRIFT = np.array([0.2, -0.1, -1.6])  # centre-of-mass velocity [d / tau_b]


def rigid_ring(n_frames: int = N_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """A flat ring tilted by 30 degrees, rotating about z through its centre and drifting.

    Returns
    -------
    times : ndarray, shape (F,), float64 [tau_b]
    positions : ndarray, shape (F, N, 3), float64 [d]
    """
    times = np.linspace(0.0, 20.0, n_frames)
    flat = ring(N_BEADS, 1.0)
    tilt = np.radians(30.0)
    about_x = np.array(
        [[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]]
    )
    tilted = flat @ about_x.T
    turned = frames.rotate_about_z(
        np.broadcast_to(tilted, (n_frames, N_BEADS, 3)), np.degrees(OMEGA * times)
    )
    return times, turned + (np.array([1.0, 2.0, 3.0]) + times[:, None] * DRIFT)[:, None, :]


@pytest.fixture
def ring_file(tmp_path):
    path = tmp_path / "ring.h5"
    times, positions = rigid_ring()
    writer = TrajectoryWriter(
        path, N_BEADS, closed=True, parameters={"scene": 'title = "rigid test ring"'}
    )
    writer.append(np.arange(N_FRAMES), times, positions)
    writer.close()
    return path


def verify_rrd(path) -> None:
    """Run ``rerun rrd verify`` on a recording; fail with its output if it rejects the file."""
    rerun = shutil.which("rerun")
    if rerun is None:
        pytest.skip("the rerun CLI is not on PATH")
    result = subprocess.run(
        [rerun, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stdout + result.stderr


def png_size(path) -> tuple[int, int]:
    """Width and height from a PNG file's IHDR chunk; fails if it is not a PNG."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


# --- reference frames ------------------------------------------------------------------------


def test_com_frame_has_no_centre_of_mass_motion():
    _, positions = rigid_ring()
    shown = frames.transform(positions, "com")
    np.testing.assert_allclose(shown.mean(axis=1), 0.0, atol=1e-12)
    # the shape itself is untouched: distances between beads are those of the lab frame
    np.testing.assert_allclose(
        np.linalg.norm(shown[:, 1] - shown[:, 0], axis=1),
        np.linalg.norm(positions[:, 1] - positions[:, 0], axis=1),
        rtol=1e-12,
    )


def test_corotating_frame_removes_rigid_rotation():
    times, positions = rigid_ring()
    phi = observables.compute(times, positions)["phi"]
    np.testing.assert_allclose(np.radians(phi - phi[0]), OMEGA * times, atol=1e-9)
    shown = frames.transform(positions, "corotating", phi=phi)
    np.testing.assert_allclose(shown, np.broadcast_to(shown[0], shown.shape), atol=1e-10)
    np.testing.assert_allclose(shown.mean(axis=1), 0.0, atol=1e-12)


def test_rotate_about_z_turns_x_into_y():
    vectors = np.array([[[1.0, 0.0, 0.5]]])
    np.testing.assert_allclose(
        frames.rotate_about_z(vectors, np.array([90.0])), [[[0.0, 1.0, 0.5]]], atol=1e-15
    )


def test_unknown_frame_and_missing_phi_raise():
    _, positions = rigid_ring(3)
    with pytest.raises(ValueError, match="frame must be one of"):
        frames.transform(positions, "rotating")
    with pytest.raises(ValueError, match="needs phi"):
        frames.transform(positions, "corotating")


def test_hold_angle_keeps_the_last_defined_azimuth():
    phi = np.array([np.nan, np.nan, 5.0, np.nan, 7.0, np.nan])
    np.testing.assert_array_equal(frames.hold_angle(phi), [5, 5, 5, 5, 7, 7])
    np.testing.assert_array_equal(frames.hold_angle(phi, before=-3.0), [-3, -3, 5, 5, 7, 7])
    np.testing.assert_array_equal(frames.hold_angle(np.full(3, np.nan)), [0, 0, 0])


def test_bead_colors_distinct_with_black_first():
    colors = frames.bead_colors(36)
    assert colors.shape == (36, 3) and colors.dtype == np.uint8
    assert (colors[0] == 0).all()
    assert len({tuple(c) for c in colors}) == 36


# --- recorder --------------------------------------------------------------------------------


class CapturingRecorder(RerunRecorder):
    """Keeps what it logs, to compare logging in blocks with logging all at once."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.logged: list[tuple[dict, np.ndarray]] = []

    def _log_frames(self, block, velocity):
        self.logged.append((block, velocity))
        super()._log_frames(block, velocity)

    def series(self, key: str) -> np.ndarray:
        if key == "velocity":
            return np.concatenate([velocity for _, velocity in self.logged])
        return np.concatenate([block[key] for block, _ in self.logged])


def test_recorder_in_blocks_matches_whole_trajectory(tmp_path):
    times, positions = rigid_ring()
    whole = observables.compute(times, positions)
    recorders = []
    for name, cuts in (("one", [0, N_FRAMES]), ("many", [0, 1, 2, 7, 8, 30, N_FRAMES])):
        recorder = CapturingRecorder(tmp_path / f"{name}.rrd", N_BEADS, True, frame="corotating")
        for start, stop in zip(cuts[:-1], cuts[1:], strict=True):
            recorder.append(times[start:stop], positions[start:stop])
        recorder.close()
        assert recorder.frames_logged == N_FRAMES
        recorders.append(recorder)
    for recorder in recorders:
        np.testing.assert_allclose(recorder.series("times"), times)
        np.testing.assert_allclose(recorder.series("theta"), whole["theta"], atol=1e-9)
        np.testing.assert_allclose(recorder.series("phi"), whole["phi"], atol=1e-9)
        np.testing.assert_allclose(recorder.series("velocity"), whole["com_velocity"], atol=1e-9)
    verify_rrd(tmp_path / "many.rrd")


def folded_gap(times: np.ndarray, positions: np.ndarray, gap: slice) -> np.ndarray:
    """The rigid ring with the frames in ``gap`` replaced by a folded shape (no normal)."""
    s = 2 * np.pi * np.arange(N_BEADS) / N_BEADS
    fold = np.stack([2.0 * np.cos(s), np.sin(2 * s), np.cos(2 * s)], axis=1)
    positions = positions.copy()
    positions[gap] = fold + positions[gap].mean(axis=1, keepdims=True)
    return positions


def test_recorder_leaves_gaps_where_the_normal_is_undefined(tmp_path):
    """Folded frames: theta and phi are NaN there in blocks as in the whole trajectory, the
    normal's sign and phi continue across the gap, and the corotating shapes stay finite."""
    times, positions = rigid_ring()
    gap = slice(12, 19)
    positions = folded_gap(times, positions, gap)
    whole = observables.compute(times, positions)
    assert np.isnan(whole["theta"][gap]).all()
    recorder = CapturingRecorder(tmp_path / "gap.rrd", N_BEADS, True, frame="corotating")
    for start, stop in ((0, 10), (10, 15), (15, 16), (16, N_FRAMES)):
        recorder.append(times[start:stop], positions[start:stop])
    recorder.close()
    np.testing.assert_allclose(recorder.series("theta"), whole["theta"], atol=1e-9)
    np.testing.assert_allclose(recorder.series("phi"), whole["phi"], atol=1e-9)
    kept = whole["normal_defined"]
    np.testing.assert_allclose(
        np.radians(whole["phi"][kept] - whole["phi"][0]), OMEGA * times[kept]
    )
    turn = recorder.series("turn")
    assert np.all(np.isfinite(turn)) and np.all(turn[gap] == turn[gap.start - 1])
    verify_rrd(tmp_path / "gap.rrd")


def test_time_unit_of_the_timeline():
    assert R.time_unit(np.array([0.0, 2.0, 5.0])) == 1.0
    assert R.time_unit(np.array([0.0, 0.5, 1.0])) == 0.1
    assert R.time_unit(np.array([0.0, 1 / 3])) == 0.001
    assert R.timeline_name(1.0) == "t [τ_b]" and R.timeline_name(0.01) == "t [0.01 τ_b]"


def test_axis_range_has_a_least_span():
    low, high = R.axis_range(-1.6 - 1e-13, -1.6 + 1e-13, 0.02)
    assert high - low == pytest.approx(0.021) and 0.5 * (low + high) == pytest.approx(-1.6)
    low, high = R.axis_range(0.0, 3.0, 0.02)
    assert low < 0.0 and high > 3.0 and high - low == pytest.approx(3.15)


def test_final_layout_covers_the_run_and_frames_every_bead(tmp_path):
    times, positions = rigid_ring()
    recorder = CapturingRecorder(tmp_path / "ring.rrd", N_BEADS, True, frame="lab")
    recorder.append(times, positions)
    recorder.close()
    extent = recorder._extent
    ranges = extent.ranges()
    assert ranges["theta"] == R.THETA_RANGE
    for key, values in (
        ("phi", recorder.series("phi")),
        ("v_cm_z", recorder.series("velocity")[:, 2]),
    ):
        low, high = ranges[key]
        assert low < values.min() and values.max() < high
    eye, target = extent.eye()
    shown = np.concatenate([block["positions"] for block, _ in recorder.logged]).reshape(-1, 3)
    to_beads = shown - eye
    to_target = (target - eye) / np.linalg.norm(target - eye)
    angle = np.degrees(np.arccos(to_beads @ to_target / np.linalg.norm(to_beads, axis=1)))
    assert angle.max() < R.FIELD_OF_VIEW / 2
    layout = R.default_blueprint("lab", "ring", 1.0, extent)
    right = layout.root_container.contents[1].contents
    assert len(right) == len(R.SERIES)
    for view, (key, *_) in zip(right, R.SERIES, strict=True):
        whole_run = view.properties["TimeAxis"].view_range.as_arrow_array()
        assert whole_run.to_pylist() == [{"start": None, "end": None}]  # both ends infinite
        axis = view.properties["ScalarAxis"].range.as_arrow_array().to_pylist()
        np.testing.assert_allclose(axis, [ranges[key]])


def test_recorder_open_fibre(tmp_path):
    times, positions = rigid_ring(5)
    with RerunRecorder(tmp_path / "fibre.rrd", N_BEADS, closed=False, blueprint=False) as rec:
        rec.append(times, positions)
    assert rec.frames_logged == 5
    verify_rrd(tmp_path / "fibre.rrd")


def test_recorder_rejects_wrong_shapes(tmp_path):
    recorder = RerunRecorder(tmp_path / "x.rrd", N_BEADS, True)
    with pytest.raises(ValueError, match="shape"):
        recorder.append(np.zeros(2), np.zeros((2, N_BEADS + 1, 3)))
    recorder.close()
    with pytest.raises(ValueError, match="after close"):
        recorder.append(np.zeros(1), np.zeros((1, N_BEADS, 3)))


# --- command line ----------------------------------------------------------------------------


@pytest.mark.parametrize("frame", frames.FRAMES)
def test_render_each_frame_writes_a_valid_recording(ring_file, tmp_path, capsys, frame):
    output = tmp_path / f"ring_{frame}.rrd"
    assert main(["render", str(ring_file), "-o", str(output), "--frame", frame]) == 0
    assert f"{N_FRAMES} frames" in capsys.readouterr().out
    assert output.stat().st_size > 1000
    verify_rrd(output)


def test_render_every_keeps_one_frame_in_k(ring_file, tmp_path, capsys):
    output = tmp_path / "sparse.rrd"
    assert main(["render", str(ring_file), "-o", str(output), "--every", "3"]) == 0
    assert f"({len(range(0, N_FRAMES, 3))} frames" in capsys.readouterr().out


@pytest.mark.parametrize("command", ["render", "plot"])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, command):
    assert main([command, str(tmp_path / "missing.h5"), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such file" in err
    foreign = tmp_path / "foreign.h5"
    foreign.write_text("not hdf5")
    assert main([command, str(foreign), "-o", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    with pytest.raises(TrajectoryError):
        read(foreign)


def test_plot_writes_readable_pngs(ring_file, tmp_path, capsys):
    from matplotlib.image import imread

    outdir = tmp_path / "figures"
    argv = ["plot", str(ring_file), "-o", str(outdir), "--beads", "0", "6", "--times", "0", "20"]
    assert main(argv) == 0
    printed = capsys.readouterr().out.split()
    names = ["theta", "phi", "com_xy", "velocity", "curvature", "shapes"]
    assert printed == [str(outdir / f"{name}.png") for name in names]
    for name in names:
        path = outdir / f"{name}.png"
        width, height = png_size(path)
        assert width > 300 and height > 200, (name, width, height)
        pixels = imread(path)
        assert pixels.std() > 0.02, f"{name}.png looks blank"


def test_plot_bead_out_of_range_is_exit_2(ring_file, tmp_path, capsys):
    assert main(["plot", str(ring_file), "-o", str(tmp_path), "--beads", "0", "99"]) == 2
    assert "bead 99 out of range" in capsys.readouterr().err


# --- the real viewer -------------------------------------------------------------------------


@pytest.mark.slow
def test_recording_in_the_web_viewer(tmp_path):
    """Serve a recording with gaps in Rerun's web viewer and check a headless-Chromium shot."""
    spec = importlib.util.spec_from_file_location("viewer_check", BENCH / "viewer_check.py")
    viewer_check = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(viewer_check)
    try:
        viewer_check.programs()
    except viewer_check.Unavailable as reason:
        pytest.skip(f"no real-viewer check here: {reason}")
    times, positions = rigid_ring(200)
    positions = folded_gap(times, positions, slice(80, 100))
    with RerunRecorder(tmp_path / "ring.rrd", N_BEADS, True, title="rigid ring") as rec:
        rec.append(times, positions)
    pixels = viewer_check.screenshot(tmp_path / "ring.rrd", tmp_path / "ring.png", settle=3.0)
    failed = [(n, m) for n, ok, m in viewer_check.check(pixels) if not ok]
    assert not failed, failed


@pytest.mark.parametrize("fmt", ["svg", "pdf"])
def test_plot_format_option(ring_file, tmp_path, capsys, fmt):
    outdir = tmp_path / fmt
    assert main(["plot", str(ring_file), "-o", str(outdir), "--format", fmt]) == 0
    printed = capsys.readouterr().out.split()
    assert [Path(p).suffix for p in printed] == [f".{fmt}"] * 6
    head = (outdir / f"theta.{fmt}").read_bytes()[:200]
    assert (b"<svg" in head or b"<?xml" in head) if fmt == "svg" else head.startswith(b"%PDF")


def test_plot_marks_window_and_fit_and_speaks_the_settling_convention(tmp_path):
    """theta.png shades the analysis window and, for a vertical approach, adds the
    log-distance panel; velocity.png plots the settling speed -v_z (positive downwards)."""
    from tiloop.viz import plot as P

    times = np.arange(0.0, 3001.0, 5.0)
    theta = 90.0 - 74.0 * np.exp(-times / 300.0)
    positions = []
    flat = ring(N_BEADS, 1.0)
    for k, th in enumerate(np.radians(theta)):
        c, s = np.cos(th), np.sin(th)
        tilted = flat @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]).T
        positions.append(tilted + [0.0, 0.0, -1.6 * times[k]])
    path = tmp_path / "approach.h5"
    writer = TrajectoryWriter(path, N_BEADS, closed=True, parameters={"scene": 'title = "t"'})
    writer.append(np.arange(len(times)), times, np.array(positions))
    writer.close()
    traj = read(path)
    from tiloop.analysis import modes

    mode = modes.classify(traj)
    fig = P._theta_figure(
        traj.times, observables.compute(traj.times, traj.positions)["theta"], mode, None
    )
    top, bottom = fig.axes
    assert top.patches and bottom.get_yscale() == "log"  # the window, the log panel
    assert any("t_{char}" in t.get_label() for t in bottom.get_lines())
    P.plot(traj, tmp_path / "figs")
    assert (tmp_path / "figs" / "velocity.png").stat().st_size > 10_000
    assert "settling speed" in P.SETTLING_LABEL


def test_phase_figure_without_settled_runs_says_so(tmp_path):
    from tiloop.viz import phase as V

    rows = [
        {
            "B": b,
            "initial": "flat",
            "mode": "transient",
            "theta": None,
            "theta_2": None,
            "period": None,
            "T_g": None,
            "T_tt": None,
            "t_char": None,
        }
        for b in (5000.0, 8000.0)
    ]
    texts = []
    import matplotlib.axes

    original = matplotlib.axes.Axes.text

    def spy(self, *args, **kwargs):
        texts.append(args[2])
        return original(self, *args, **kwargs)

    matplotlib.axes.Axes.text = spy
    try:
        V.figure(rows, {}, tmp_path / "phase.png")
    finally:
        matplotlib.axes.Axes.text = original
    assert any("no run in an attracting mode" in t for t in texts)
    assert (tmp_path / "phase.png").stat().st_size > 5_000


def _extent(artist, renderer):
    return artist.get_window_extent(renderer)


def _swing_mode():
    """A mode result as analyze gives it for a swing through the vertical reached at 1386."""
    from tiloop.analysis import modes

    return modes.ModeResult("swinging", (1500.0, 3000.0), reached_at=1386.0)


def test_theta_figure_names_its_marks_in_a_legend_clear_of_the_curve():
    """theta.png: the window, the time the mode is reached and theta_F are named in a legend
    outside the axes, in a readable size, inside the figure (none clipped); no text drawn over
    the curve, whose peaks at 90 stay below the top of the axes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from tiloop.analysis import modes
    from tiloop.viz import plot as P

    t = np.arange(0.0, 3001.0)
    swing = np.where(t < 1200.0, 16.0 + 0.032 * t, 60.0 + 30.0 * np.sin(t / 57.0))
    approach = 90.0 - 74.0 * np.exp(-t / 2000.0)
    vertical = modes.ModeResult("vertical", (1500.0, 3000.0), reached_at=2900.0)
    vertical.parameters.set(theta_F=90.0)
    for theta, mode in ((swing, _swing_mode()), (approach, vertical)):
        fig = P._theta_figure(t, theta, mode, "a title")
        renderer = FigureCanvasAgg(fig).get_renderer()
        fig.draw(renderer)
        top = fig.axes[0]
        assert len(top.texts) == 0
        assert top.get_ylim()[1] > 90.0
        (legend,) = fig.legends
        labels = [text.get_text() for text in legend.get_texts()]
        assert f"mode reached, t = {mode.reached_at:.0f}" in labels
        assert "analysis window" in labels
        assert (r"$\theta_F$ = 90" in labels) == (mode.parameters.theta_F is not None)
        assert min(text.get_fontsize() for text in legend.get_texts()) >= 10
        box, figure = _extent(legend, renderer), fig.bbox
        assert not box.overlaps(_extent(fig.axes[-1], renderer))
        assert figure.x0 <= box.x0 and box.x1 <= figure.x1 and figure.y0 <= box.y0


def test_com_figure_is_at_equal_scales_with_time_dots():
    """com_xy.png of a straight drift: equal scales (one d is as long on x as on y) and dots
    coloured by time along the path, not only a thin coloured line."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from tiloop.viz import plot as P

    t = np.arange(0.0, 12001.0)
    com = np.stack([0.056 * t, 1e-3 * np.sin(t / 300.0), -1.6 * t], axis=1)
    fig = P._com_figure(t, com, None)
    ax = fig.axes[0]
    FigureCanvasAgg(fig).draw()
    box = ax.get_window_extent()
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert box.width / (x1 - x0) == pytest.approx(box.height / (y1 - y0), rel=1e-3)
    dots = [c for c in ax.collections if c.get_offsets().shape[0] > 20]
    assert dots and len(np.unique(dots[0].get_array())) > 20


def test_phi_figure_of_a_planar_run_says_phi_is_constant():
    """phi.png of a run whose normal keeps to one vertical plane: a note says so, over a
    plain range of 20 degrees (not +-0.04 degrees of rounding noise)."""
    from tiloop.viz import plot as P

    t = np.arange(0.0, 3001.0)
    fig = P._phi_figure(t, 1e-12 * np.sin(t), None)
    ax = fig.axes[0]
    low, high = ax.get_ylim()
    assert high - low == pytest.approx(20.0)
    assert any("one vertical plane" in text.get_text() for text in ax.texts)
    fig = P._phi_figure(t, 5.0 * np.sin(t / 100.0), None)
    assert len(fig.axes[0].texts) == 0


def test_curvature_figure_plots_the_chosen_beads_against_time():
    """curvature.png: the beads of --beads have their curvature drawn against time, one
    labelled line each, above the map of every bead."""
    from tiloop.viz import plot as P

    t = np.arange(0.0, 500.0)
    curvature = 0.17 + 0.01 * np.sin(t[:, None] / 50.0 + np.arange(36)[None, :])
    fig = P._curvature_figure(t, curvature, (3, 20), None)
    top = fig.axes[0]
    lines = {line.get_label(): line for line in top.get_lines()}
    assert set(lines) == {"bead 3", "bead 20"}
    np.testing.assert_array_equal(lines["bead 20"].get_ydata(), curvature[:, 20])
    assert any(ax.images for ax in fig.axes)  # the map is kept below


def test_shapes_figure_tick_labels_do_not_overlap():
    """shapes.png: on the side views no two tick labels overlap; the foreshortened 3D axes,
    whose labels' extents matplotlib does not report, carry at most three ticks a side (five
    labels ran into each other there: -5.0-2.5 0.0 2.5 5.0)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from tiloop.io.trajectory import Record
    from tiloop.model.forces import bonds
    from tiloop.viz import plot as P

    n = 36
    flat = ring(n, 1.01)
    times = np.array([0.0, 1500.0, 3000.0])
    positions = np.stack([flat, flat[:, [0, 2, 1]], flat * [1.0, 0.3, 1.0]])
    traj = Record(times, np.arange(3), positions, bonds(n, True), True)
    fig = P._shapes_figure(traj, [0, 1, 2], "shapes", frames)
    fig.set_dpi(120)  # as tiloop plot saves it
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    for ax in fig.axes:
        if hasattr(ax, "zaxis"):
            for axis, (low, high) in zip(
                (ax.xaxis, ax.yaxis, ax.zaxis),
                (ax.get_xlim(), ax.get_ylim(), ax.get_zlim()),
                strict=True,
            ):
                shown = [v for v in axis.get_majorticklocs() if low <= v <= high]
                assert len(shown) <= 3, shown
            continue
        for axis in (ax.xaxis, ax.yaxis):
            labels = [t for t in axis.get_ticklabels() if t.get_visible() and t.get_text()]
            boxes = [t.get_window_extent(renderer) for t in labels]
            for i, a in enumerate(boxes):
                for b in boxes[i + 1 :]:
                    assert not a.overlaps(b), [t.get_text() for t in labels]
