"""Nothing lost, no traceback: existing files, bad paths and variables, signals, full disks,
files read while a run writes them.

Every user error is one line on stderr and exit status 2, found before anything is built or
Taichi starts (``build`` and ``backend.get`` are made to fail in those tests to prove it).
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
from conftest import small_loop

import tiloop
from tiloop.campaign import sweep
from tiloop.cli import main
from tiloop.dynamics.integrate import Status
from tiloop.io.checkpoint import checkpoint_path, load_checkpoint
from tiloop.io.trajectory import StorageError, TrajectoryError, TrajectoryWriter, read
from tiloop.model.scene import SceneError
from tiloop.run import runner

ENV = {
    **os.environ,
    "TILOOP_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "TILOOP_PROGRESS": "0",
}


def scene_file(folder: Path, t_end: float = 20.0, output_every: float = 2.0, name="s") -> Path:
    path = folder / f"{name}.toml"
    run = {"t_end": t_end, "output_every": output_every, "block": 4}
    path.write_text(small_loop(title="fault", run=run))
    return path


@pytest.fixture
def nothing_starts(monkeypatch):
    """Fail the test if the system is built or Taichi is asked for."""
    from tiloop.kernels import backend
    from tiloop.model import system

    def refuse(*args, **kwargs):
        raise AssertionError("started building before the input was checked")

    monkeypatch.setattr(system, "build", refuse)
    monkeypatch.setattr(backend, "get", refuse)


def one_line_error(capsys, *needles: str) -> str:
    lines = capsys.readouterr().err.splitlines()
    err = [x for x in lines if " -> " not in x and not x.startswith("run: ")]  # not progress
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    for needle in needles:
        assert needle in err[0]
    return err[0]


def stop_after(monkeypatch, checks: int) -> None:
    """Make the run's stop flag say "stop" from its ``checks``-th question on (a fake signal)."""
    asked = []

    def should_stop(self) -> bool:
        asked.append(1)
        if len(asked) >= checks and self.received is None:
            self.received = signal.SIGTERM
        return self.received is not None

    monkeypatch.setattr(runner._StopOnSignal, "__call__", should_stop)


# ---------------------------------------------------------------------------------------------
# existing trajectories


def test_existing_trajectory_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "other.h5"
    assert main(["run", str(scene_file(tmp_path, name="first")), "-o", str(out)]) == 0
    before = out.read_bytes()
    other = scene_file(tmp_path, t_end=10.0, name="second")
    capsys.readouterr()
    assert main(["run", str(other), "-o", str(out)]) == 2
    one_line_error(capsys, "--overwrite")
    assert out.read_bytes() == before
    assert main(["run", str(other), "-o", str(out), "--overwrite"]) == 0
    assert read(out).times[-1] == 10.0


def test_rerun_over_an_interrupted_run_says_resume(tmp_path, capsys, monkeypatch):
    scene, out = scene_file(tmp_path), tmp_path / "run.h5"
    stop_after(monkeypatch, 3)
    assert runner.run_file(scene, out).status == Status.INTERRUPTED
    monkeypatch.undo()
    frames = read(out).positions.shape[0]
    assert main(["run", str(scene), "-o", str(out)]) == 2
    one_line_error(capsys, "interrupted run of this scene", "--resume")
    assert read(out).positions.shape[0] == frames  # untouched
    assert main(["run", str(scene), "-o", str(out), "--resume"]) == 0
    assert read(out).positions.shape[0] == 11


# ---------------------------------------------------------------------------------------------
# paths, variables and sizes: checked before anything is built


@pytest.mark.parametrize(
    ("where", "needle"),
    [
        (["-o", "{tmp}/missing/run.h5"], "no such directory"),
        (["-o", "{tmp}"], "is a directory"),
        (["-o", "{tmp}/run.h5", "--rrd", "{tmp}/missing/run.rrd"], "--rrd"),
        (["-o", "{tmp}/run.h5", "--rrd", "{tmp}/run.h5"], "trajectory file itself"),
    ],
)
def test_bad_output_paths_exit_2_before_anything_starts(
    tmp_path, capsys, nothing_starts, where, needle
):
    args = [a.format(tmp=tmp_path) for a in where]
    assert main(["run", str(scene_file(tmp_path)), *args]) == 2
    one_line_error(capsys, needle)


def test_bad_rrd_path_leaves_the_existing_trajectory_whole(tmp_path, capsys):
    out = tmp_path / "run.h5"
    assert main(["run", str(scene_file(tmp_path)), "-o", str(out)]) == 0
    before = out.read_bytes()
    bad = ["--rrd", str(tmp_path / "missing" / "x.rrd"), "--overwrite"]
    assert main(["run", str(scene_file(tmp_path)), "-o", str(out), *bad]) == 2
    assert out.read_bytes() == before


def test_render_into_a_directory_and_plot_into_a_file_exit_2(tmp_path, capsys):
    out = tmp_path / "run.h5"
    assert main(["run", str(scene_file(tmp_path)), "-o", str(out)]) == 0
    capsys.readouterr()
    assert main(["render", str(out), "-o", str(tmp_path)]) == 2
    one_line_error(capsys, "is a directory")
    assert main(["plot", str(out), "-o", str(out)]) == 2
    one_line_error(capsys, "is a file")


@pytest.mark.parametrize(
    ("variable", "value"),
    [
        ("TILOOP_THREADS", "abc"),
        ("TILOOP_THREADS", "0"),
        ("TILOOP_BLAS_THREADS", "-2"),
        ("TILOOP_ARCH", "gpu"),
    ],
)
def test_bad_environment_variables_exit_2(
    tmp_path, capsys, monkeypatch, nothing_starts, variable, value
):
    monkeypatch.setenv(variable, value)
    assert main(["run", str(scene_file(tmp_path)), "-o", str(tmp_path / "run.h5")]) == 2
    one_line_error(capsys, variable)
    assert main(["analyze", str(tmp_path / "none.h5")]) == 2
    one_line_error(capsys, variable)


def test_too_many_frames_is_a_scene_error_with_the_count(tmp_path, capsys, nothing_starts):
    scene = scene_file(tmp_path, t_end=1e12, output_every=1e-3)
    assert main(["run", str(scene), "-o", str(tmp_path / "big.h5")]) == 2
    one_line_error(capsys, "run.output_every", "1e+15 frames")
    with pytest.raises(SceneError, match="frames"):
        runner.run_file(scene, tmp_path / "big.h5")


def test_too_many_beads_is_a_scene_error(tmp_path, nothing_starts):
    path = tmp_path / "huge.toml"
    path.write_text(scene_file(tmp_path).read_text().replace("beads = 12", "beads = 10000000"))
    with pytest.raises(SceneError, match="fibre.beads = 10000000"):
        runner.run_file(path, tmp_path / "huge.h5")


def test_unreachable_scheduler_is_one_line(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(sweep, "SCHEDULER_TIMEOUT", 1.0)
    (tmp_path / "base.toml").write_text(scene_file(tmp_path).read_text())
    path = tmp_path / "sweep.toml"
    path.write_text('scene = "base.toml"\nB = [300]\n')
    start = time.monotonic()
    assert main(["sweep", str(path), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    one_line_error(capsys, "--scheduler tcp://127.0.0.1:1", "cannot connect")
    assert time.monotonic() - start < 20


def test_sweep_out_that_is_a_file_is_one_line(tmp_path, capsys):
    (tmp_path / "base.toml").write_text(scene_file(tmp_path).read_text())
    path = tmp_path / "sweep.toml"
    path.write_text('scene = "base.toml"\nB = [300]\n')
    assert main(["sweep", str(path), "--out", str(path)]) == 2
    one_line_error(capsys, "--out")


def interrupted_run(scene_path, output_path, resume=False):
    """A sweep runner that is interrupted (as by Ctrl-C in the sweep's terminal)."""
    Path(output_path).write_bytes(b"")
    return SimpleNamespace(status=Status.INTERRUPTED, message="interrupted by SIGINT")


def test_interrupted_sweep_run_is_resumed_next_time(tmp_path):
    task = sweep.Task(
        "B300",
        300.0,
        "",
        str(tmp_path / "B300.toml"),
        str(tmp_path / "B300.h5"),
        runner="test_faults:interrupted_run",
    )
    outcome = sweep.run_task(task)
    assert outcome["status"] == Status.INTERRUPTED
    assert sweep.read_done(task) is None  # no .done: the next sweep runs it again


def test_mobility_option_of_another_model_is_named():
    with pytest.raises(ValueError, match="'rpy' has no option 'order'"):
        tiloop.mobility("rpy", order=2)
    with pytest.raises(ValueError, match="'ordr'.*order"):
        tiloop.mobility("multipole", ordr=2)


# ---------------------------------------------------------------------------------------------
# resume


def test_resume_with_a_checkpoint_but_no_trajectory_exits_2(tmp_path, capsys, monkeypatch):
    scene, out = scene_file(tmp_path), tmp_path / "gone.h5"
    stop_after(monkeypatch, 3)
    assert runner.run_file(scene, out).status == Status.INTERRUPTED
    monkeypatch.undo()
    out.unlink()
    assert main(["run", str(scene), "-o", str(out), "--resume"]) == 2
    one_line_error(capsys, "gone.h5: missing", "without --resume")
    assert not out.exists()


def test_finished_run_keeps_its_checkpoint_inside_the_trajectory(tmp_path):
    scene, out = scene_file(tmp_path), tmp_path / "done.h5"
    assert runner.run_file(scene, out).success
    assert not checkpoint_path(out).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["done.h5", "s.toml"]
    final = load_checkpoint(out)
    assert bool(final["finished"]) and float(final["t"]) == 20.0 and int(final["frames"]) == 11
    np.testing.assert_array_equal(final["y"].reshape(-1, 3), read(out).positions[-1])
    assert runner.run_file(scene, out, resume=True).message == "already finished"
    assert read(out).parameters["status"] == "finished"


def test_gitignore_lists_checkpoints():
    ignored = (Path(__file__).resolve().parents[1] / ".gitignore").read_text().split()
    assert "*.ckpt" in ignored


# ---------------------------------------------------------------------------------------------
# signals


def test_sigint_stops_after_the_current_step_marked_interrupted(tmp_path, monkeypatch):
    scene, out = scene_file(tmp_path, t_end=40.0), tmp_path / "int.h5"
    appended = []
    append = TrajectoryWriter.append

    def append_then_interrupt(self, *args):
        append(self, *args)
        appended.append(1)
        if len(appended) == 3:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(TrajectoryWriter, "append", append_then_interrupt)
    handler = signal.getsignal(signal.SIGINT)
    result = runner.run_file(scene, out)
    assert result.status == Status.INTERRUPTED
    assert "SIGINT" in result.message and f"-o {out} --resume" in result.message
    assert signal.getsignal(signal.SIGINT) is handler  # restored
    traj = read(out)
    assert traj.parameters["status"] == "interrupted"
    assert 3 <= traj.positions.shape[0] < 21
    monkeypatch.undo()
    assert runner.run_file(scene, out, resume=True).success
    assert read(out).positions.shape[0] == 21


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tiloop.cli", *args],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_frames(out: Path, proc: subprocess.Popen, frames: int) -> int:
    deadline = time.monotonic() + 60
    have = 0
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            have = int(load_checkpoint(out)["frames"])
        except (TrajectoryError, OSError, KeyError, ValueError):
            have = 0
        if have >= frames:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before the test could act on it"
    return have


@pytest.mark.slow
def test_sigterm_prints_the_resume_command_and_resume_gives_the_same_run(tmp_path):
    scene = scene_file(tmp_path, t_end=600.0)
    reference = tmp_path / "reference.h5"
    assert runner.run_file(scene, reference).success
    out = tmp_path / "term.h5"
    proc = _start(["run", str(scene), "-o", str(out)])
    _wait_for_frames(out, proc, 20)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr  # 128 + SIGTERM
    assert "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert "interrupted by SIGTERM at t = " in last
    assert last.endswith(f"tiloop run {scene} -o {out} --resume")
    traj = read(out)
    assert traj.parameters["status"] == "interrupted"
    assert main(["run", str(scene), "-o", str(out), "--resume"]) == 0
    a, b = read(reference), read(out)
    np.testing.assert_array_equal(a.times, b.times)
    np.testing.assert_array_equal(a.positions, b.positions)


# ---------------------------------------------------------------------------------------------
# readers


@pytest.mark.slow
def test_analyze_while_a_run_appends(tmp_path, capsys):
    scene, out = scene_file(tmp_path, t_end=100000.0), tmp_path / "live.h5"
    proc = _start(["run", str(scene), "-o", str(out)])
    try:
        _wait_for_frames(out, proc, 8)
        seen = []
        for _ in range(5):
            assert main(["analyze", str(out), "--json"]) == 0
            seen.append(json.loads(capsys.readouterr().out)["summary"]["frames"])
            traj = read(out)
            assert np.all(np.diff(traj.steps) == 1) and np.all(np.isfinite(traj.positions))
            time.sleep(0.2)
        assert proc.poll() is None
        assert seen == sorted(seen) and seen[-1] > seen[0]  # it grew while being read
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=60)
    assert read(out).parameters["status"] == "interrupted"


def test_analyze_bad_inputs_exit_2(tmp_path, capsys):
    no_time = tmp_path / "no_time.h5"
    with h5py.File(no_time, "w") as f:
        f["particles/fibre/position/value"] = np.zeros((3, 4, 3))
        f["particles/fibre/position/step"] = np.arange(3)
    assert main(["analyze", str(no_time)]) == 2
    one_line_error(capsys, "no /particles/fibre/position/time")
    assert main(["analyze", str(tmp_path)]) == 2
    one_line_error(capsys, "is a directory")
    out = tmp_path / "run.h5"
    assert main(["run", str(scene_file(tmp_path)), "-o", str(out)]) == 0
    capsys.readouterr()
    assert main(["analyze", str(out), "--after", "500"]) == 2
    one_line_error(capsys, "--after 500", "t = 0 .. 20")


# ---------------------------------------------------------------------------------------------
# storage faults


def _no_space(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_full_disk_at_the_writer_is_one_line_and_keeps_the_last_block(
    tmp_path, capsys, monkeypatch
):
    scene, out = scene_file(tmp_path, t_end=40.0), tmp_path / "full.h5"
    flushes = []
    flush = h5py.File.flush

    def flush_until_full(self):
        flushes.append(1)
        if len(flushes) > 12:  # frame 0 and three blocks, three datasets each
            _no_space()
        flush(self)

    monkeypatch.setattr(h5py.File, "flush", flush_until_full)
    assert main(["run", str(scene), "-o", str(out)]) == 1
    line = one_line_error(capsys, "No space left on device", "--resume")
    assert "kept: 13 frames to t = 24 and their checkpoint" in line
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full.h5", "full.h5.ckpt", "s.toml"]
    assert read(out).positions.shape[0] >= 13
    assert int(load_checkpoint(out)["frames"]) == 13
    assert main(["run", str(scene), "-o", str(out), "--resume"]) == 0
    assert read(out).positions.shape[0] == 21


def test_failed_checkpoint_write_leaves_no_temporary_file(tmp_path, monkeypatch):
    scene, out = scene_file(tmp_path, t_end=40.0), tmp_path / "ckpt.h5"
    saves = []
    savez = np.savez

    def savez_until_full(*args, **kwargs):
        saves.append(1)
        if len(saves) > 2:
            _no_space()
        savez(*args, **kwargs)

    monkeypatch.setattr(np, "savez", savez_until_full)
    with pytest.raises(StorageError, match="checkpoint failed .No space left on device"):
        runner.run_file(scene, out)
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt.h5", "ckpt.h5.ckpt", "s.toml"]
    assert int(load_checkpoint(out)["frames"]) == 5
    assert read(out).positions.shape[0] >= 5


def _mount_tmpfs(folder: Path, size: str) -> bool:
    folder.mkdir()
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return False
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], capture_output=True
    )
    return done.returncode == 0


@pytest.mark.slow
def test_full_disk_for_real_on_a_small_tmpfs(tmp_path):
    disk = tmp_path / "disk"
    if not _mount_tmpfs(disk, "200k"):
        pytest.skip("needs root to mount a small tmpfs")
    try:
        scene = scene_file(tmp_path, t_end=1200.0)  # 601 frames: three chunks of positions
        out = disk / "run.h5"
        proc = _start(["run", str(scene), "-o", str(out)])
        stdout, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 1, stderr
        assert "Traceback" not in stderr
        lines = [x for x in stderr.splitlines() if x.startswith("tiloop run: ") and "->" not in x]
        assert len(lines) == 1 and "No space left on device" in lines[0], stderr
        assert lines[0].endswith(f"-o {out} --resume")
        assert sorted(p.name for p in disk.iterdir()) == ["run.h5", "run.h5.ckpt"]
        kept = int(load_checkpoint(out)["frames"])
        traj = read(out)
        assert 1 < kept <= traj.positions.shape[0] < 601
        assert np.all(np.isfinite(traj.positions))
        assert main(["analyze", str(out), "--json"]) == 0  # the partial file reads
        assert read(out).positions.shape == traj.positions.shape  # and is still readable
        subprocess.run(["mount", "-o", "remount,size=4m", str(disk)], check=True)
        assert main(["run", str(scene), "-o", str(out), "--resume"]) == 0
        reference = tmp_path / "reference.h5"
        assert runner.run_file(scene, reference).success
        np.testing.assert_array_equal(read(out).positions, read(reference).positions)
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


# ---------------------------------------------------------------------------------------------
# progress in logs


def test_progress_without_a_terminal_is_the_first_and_the_last_line(tmp_path, capsys):
    """A short run logs its first block and its end (lines in between come at most every
    LINE_INTERVAL of wall time)."""
    out = tmp_path / "log.h5"
    assert main(["run", str(scene_file(tmp_path)), "-o", str(out)]) == 0
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("run: ")]
    assert len(lines) == 2  # of three blocks of 4 frames after frame 0
    assert "t = 20," in lines[-1] and "11 frames" in lines[-1]
    assert "mobility evaluations" in lines[-1] and "100.0%" in lines[-1]


@pytest.mark.slow
def test_sigterm_to_a_local_sweep_stops_its_workers_and_starts_no_queued_run(tmp_path):
    """The parent of a process-pool sweep passes SIGTERM on: the running run stops after its
    step with its checkpoint, the queued ones never start, and the next sweep resumes."""
    (tmp_path / "base.toml").write_text(
        '[fibre]\nbeads = 12\nB = 300\n[hydrodynamics]\nmodel = "rpy"\n'
        '[run]\nt_end = 400000.0\noutput_every = 1.0\nmethod = "rk45"\n'
    )
    (tmp_path / "s.toml").write_text('scene = "base.toml"\nB = [300, 400, 500]\n')
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent)}
    command = [sys.executable, "-m", "tiloop.cli", "sweep", str(tmp_path / "s.toml")]
    proc = subprocess.Popen(
        [*command, "--out", str(out), "--workers", "1"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = next(iter(sorted(out.glob("*.h5"))), None) if out.exists() else None
        deadline = time.monotonic() + 120
        while first is None or first.stat().st_size < 50_000:
            assert time.monotonic() < deadline, "the first run never started"
            time.sleep(0.5)
            first = next(iter(sorted(out.glob("*.h5"))), None) if out.exists() else None
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, err  # 128 + SIGTERM
    assert "Traceback" not in err
    assert [p.name for p in out.glob("*.h5")] == [first.name]  # nothing queued started
    assert checkpoint_path(first).exists()


def test_a_kernel_that_does_not_translate_names_its_source_line():
    """Taichi's error for a kernel it cannot translate keeps the file, line and source line
    with the backend's plain source positions."""
    import taichi as ti

    from tiloop.kernels import backend

    backend.get()

    @ti.kernel
    def broken():
        value = undefined_name  # noqa: F821, F841

    with pytest.raises(ti.TaichiCompilationError) as raised:
        broken()
    text = str(raised.value)
    assert f'File "{__file__}"' in text
    assert "value = undefined_name" in text
