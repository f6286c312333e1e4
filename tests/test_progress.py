"""The stderr progress bar (tiloop.io.progress)."""

from __future__ import annotations

import io

from tiloop.io.progress import ProgressBar


class FakeTerminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_off_when_not_a_terminal():
    stream = io.StringIO()
    bar = ProgressBar(10, "run", stream=stream)
    bar.update(5)
    bar.close()
    assert not bar.enabled and stream.getvalue() == ""


def test_off_when_switched_off_by_environment(monkeypatch):
    monkeypatch.setenv("TILOOP_PROGRESS", "0")
    stream = FakeTerminal()
    bar = ProgressBar(10, "run", stream=stream)
    bar.update(5)
    bar.close()
    assert not bar.enabled and stream.getvalue() == ""


def test_on_for_a_terminal_shows_fraction_extra_and_wall_time(monkeypatch):
    monkeypatch.delenv("TILOOP_PROGRESS", raising=False)
    stream = FakeTerminal()
    bar = ProgressBar(200.0, "run", stream=stream)
    assert bar.enabled
    bar.update(50.0, extra="t = 50.0")
    text = stream.getvalue()
    assert text.startswith("\rrun [") and " 25.0%" in text and "t = 50.0" in text
    assert "wall 0:00" in text
    bar.close()
    last_line = stream.getvalue().split("\r")[-1]
    assert last_line.endswith("\n") and " 25.0%" in last_line


def test_rate_limited_and_close_is_idempotent():
    stream = io.StringIO()
    bar = ProgressBar(10_000, "render", stream=stream, enabled=True, min_interval=60.0)
    for done in range(10_000):
        bar.update(done)
    assert bar.draws == 1
    bar.close()
    bar.close()
    assert bar.draws == 2 and stream.getvalue().count("\n") == 1


def test_zero_total_counts_as_done():
    bar = ProgressBar(0, "sweep", stream=io.StringIO(), enabled=True)
    assert "100.0%" in bar.line()
