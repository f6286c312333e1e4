"""Trajectories are H5MD files other tools read as they are: MDAnalysis loads positions and
times equal to tiloop's own reader, and the unit system follows the H5MD units module."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from conftest import small_loop

from tiloop.io.checkpoint import load_checkpoint
from tiloop.io.trajectory import UNIT_SYMBOLS, UNIT_SYSTEM, TrajectoryWriter, read
from tiloop.run import runner

SCENE = small_loop(
    title="h5md", fibre={"beads": 10}, run={"t_end": 6.0, "output_every": 1.5, "block": 2}
)


@pytest.fixture(scope="module")
def trajectory(tmp_path_factory):
    """A short trajectory written by ``tiloop run`` (finished, its checkpoint inside)."""
    folder = tmp_path_factory.mktemp("h5md")
    scene = folder / "h5md.toml"
    scene.write_text(SCENE)
    out = folder / "h5md.h5"
    assert runner.run_file(scene, out).success
    return out


def unit_strings(f: h5py.File) -> dict[str, str]:
    """Every ``unit`` attribute in the file, by the path of its dataset."""
    found: dict[str, str] = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and "unit" in obj.attrs:
            value = obj.attrs["unit"]
            found[name] = value.decode() if isinstance(value, bytes) else str(value)

    f.visititems(visit)
    return found


@pytest.mark.filterwarnings("ignore:there is no reference attributes")  # no names: nothing to guess
def test_mdanalysis_reads_positions_and_times_as_tiloop_does(trajectory):
    mda = pytest.importorskip("MDAnalysis")
    before = trajectory.read_bytes()
    ours = read(trajectory)
    # no topology file: MDAnalysis' minimal topology, told the number of particles; reduced
    # units have no conversion to angstrom and picoseconds, so none is asked for
    universe = mda.Universe(
        str(trajectory),
        format="H5MD",
        topology_format="MINIMAL",
        n_atoms=ours.n_beads,
        convert_units=False,
    )
    reader = universe.trajectory
    assert reader.n_frames == len(ours.times) == 5
    assert universe.atoms.n_atoms == ours.n_beads == 10
    times, positions = [], []
    for ts in reader:
        times.append(ts.time)
        positions.append(universe.atoms.positions.copy())
    np.testing.assert_allclose(times, ours.times, rtol=0, atol=0)
    # MDAnalysis keeps positions in float32
    np.testing.assert_allclose(np.array(positions), ours.positions, rtol=1e-6, atol=1e-6)
    assert reader.units["length"] is None and reader.units["time"] is None
    reader.close()
    assert trajectory.read_bytes() == before  # read as it is, not edited


def test_units_module_declares_the_reduced_system(trajectory):
    with h5py.File(trajectory, "r") as f:
        units = f["h5md/modules/units"]
        assert tuple(units.attrs["version"]) == (1, 0)
        system = units.attrs["system"]
        # scalar, fixed-length ASCII strings, as the units module asks
        assert isinstance(system, bytes) and system.decode() == UNIT_SYSTEM == "reduced"
        assert units.attrs.get_id("system").get_type().is_variable_str() is False
        assert {k: units.attrs[k].decode() for k in UNIT_SYMBOLS} == UNIT_SYMBOLS
        # positions [d] and times [tau_b] are in the system's base units: no unit attribute
        assert unit_strings(f) == {}
        box = f["particles/fibre/box"].attrs
        assert box["dimension"] == 3 and [b.decode() for b in box["boundary"]] == ["none"] * 3
        assert "name" in f["h5md/author"].attrs and f["h5md/creator"].attrs["name"] == "tiloop"


def test_tiloop_still_reads_and_resumes_the_file(trajectory):
    ours = read(trajectory)
    assert ours.positions.shape == (5, 10, 3) and ours.parameters["status"] == "finished"
    assert bool(load_checkpoint(trajectory)["finished"])


def test_resumed_older_file_is_declared_and_loses_units_outside_the_grammar(tmp_path):
    path = tmp_path / "old.h5"
    w = TrajectoryWriter(path, n_beads=3, closed=True, parameters={"scene": "title = 'x'"})
    w.append([0, 1], [0.0, 1.0], np.zeros((2, 3, 3)))
    w.close(parameters={"status": "interrupted"})
    with h5py.File(path, "a") as f:  # as tiloop wrote it before following the units module
        del f["h5md/modules"]
        f["particles/fibre/position/time"].attrs["unit"] = "tau_b"
        f["particles/fibre/position/value"].attrs["unit"] = "d"
    w = TrajectoryWriter(path, n_beads=3, closed=True, parameters={}, resume_frames=2)
    w.append([2], [2.0], np.ones((1, 3, 3)))
    w.close(parameters={"status": "finished"})
    with h5py.File(path, "r") as f:
        assert f["h5md/modules/units"].attrs["system"] == b"reduced"
        assert unit_strings(f) == {}
    assert read(path).times.tolist() == [0.0, 1.0, 2.0]
