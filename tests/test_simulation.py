"""Simulation and writers: the writer contract, in-memory runs, the order writers are called in."""

from __future__ import annotations

import numpy as np
import pytest

from tiloop.io.trajectory import StorageError
from tiloop.model import scene
from tiloop.run.simulation import Simulation
from tiloop.run.writers import Block, Memory, Writer

SCENE = """
[fibre]
beads = 8
B = 200
[hydrodynamics]
model = "free-draining"
[run]
t_end = 6.0
output_every = 1.0
block = 2
"""


class Log(Writer):
    """Records every call it gets, with the block's first frame and size."""

    def __init__(self, calls: list, name: str, fail_at: int | None = None) -> None:
        super().__init__()
        self.calls, self.name, self.fail_at = calls, name, fail_at

    def _write(self, block: Block) -> None:
        if block.first == self.fail_at:
            raise StorageError("disk full")
        self.calls.append((self.name, "write", block.first, len(block.times)))

    def _close(self, result) -> None:
        self.calls.append((self.name, "close", None if result is None else result.status, 0))


def test_writers_get_every_frame_once_in_order_then_close():
    calls: list = []
    memory = Memory()
    sim = Simulation.from_scene(scene.loads(SCENE), [Log(calls, "a"), memory, Log(calls, "b")])
    result = sim.run()
    sim.close(result)
    writes = [c for c in calls if c[0] == "a" and c[1] == "write"]
    assert [(first, count) for *_, first, count in writes] == [(0, 1), (1, 2), (3, 2), (5, 2)]
    assert calls[-2:] == [("a", "close", 0, 0), ("b", "close", 0, 0)]
    np.testing.assert_array_equal(memory.times, np.arange(7.0))
    assert memory.positions.shape == (7, 8, 3)
    np.testing.assert_array_equal(sim.positions, memory.positions[-1])
    assert sim.time == 6.0 and sim.state.frames == 7


def test_a_storage_error_abandons_every_writer_and_propagates():
    calls: list = []
    sim = Simulation.from_scene(scene.loads(SCENE), [Log(calls, "a", fail_at=3), Log(calls, "b")])
    with pytest.raises(StorageError, match="disk full"):
        sim.run()
    assert ("a", "close", None, 0) in calls and ("b", "close", None, 0) in calls
    assert sim.frames == 3  # blocks 0 and 1..2 went through


def test_writer_contract_refuses_writes_after_close_and_closes_once():
    calls: list = []
    writer = Log(calls, "w")
    writer.close()
    writer.close()
    assert calls == [("w", "close", None, 0)]
    with pytest.raises(ValueError, match="after close"):
        writer.write(Block(0, np.zeros(1), np.zeros((1, 2, 3)), None))


def test_no_writer_overrides_the_public_methods():
    """STYLE rule 1 for every writer class."""
    from tiloop.run import writers

    classes = [c for c in vars(writers).values() if isinstance(c, type) and issubclass(c, Writer)]
    assert len(classes) >= 6
    for cls in classes:
        for method in ("write", "flush", "close"):
            assert getattr(cls, method) is getattr(Writer, method), (cls, method)


def test_readme_in_memory_example_runs(capsys):
    from conftest import REPO

    text = (REPO / "README.md").read_text()
    example = text.split("From Python, a run in memory")[1].split("```python")[1].split("```")[0]
    exec(compile(example, "README.md", "exec"), {})
    lines = capsys.readouterr().out.splitlines()
    assert lines[-2:] == ["finished 200.0 (36, 3)", "(201, 36, 3)"]
