"""Checkpoints: the state a run continues from, bit for bit, after a kill or past its end.

A checkpoint holds the integrator state at the end of the last complete block (time, positions,
next step size, frames, counters, the resolved scene, and the solver's own state under the
prefix :data:`SOLVER`), so that ``--resume`` restarts from exactly that state and discards
frames written after it.

- During a run it is ``RUN.h5.ckpt`` (:func:`checkpoint_path`), an ``.npz`` written to a
  temporary file, synced and renamed over the old one (:func:`save_checkpoint`): a kill or a
  full disk never leaves half a checkpoint.
- When the run finishes, the final checkpoint is stored in the trajectory itself
  (``/checkpoint``: arrays as datasets, strings as attributes; :func:`embed_checkpoint`) and
  ``RUN.h5.ckpt`` is deleted (:func:`discard_checkpoint`).
- :func:`load_checkpoint` reads either, so a finished run can be recognised, and continued from
  its exact final state, with nothing but its ``.h5``.

Layer 2, below :mod:`tiloop.io.trajectory` (imports :mod:`tiloop.io.files`).

Examples
--------
>>> import tempfile, pathlib
>>> run = pathlib.Path(tempfile.mkdtemp()) / "run.h5"
>>> save_checkpoint(run, t=2.5, frames=3, solver_D=np.zeros(2), scene="{}")
>>> state = load_checkpoint(run)
>>> float(state["t"]), int(state["frames"]), solver_state(state)["D"].shape
(2.5, 3, (2,))
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from tiloop.io.files import StorageError, TrajectoryError, open_for_reading, reason

GROUP = "checkpoint"
"""Group of a finished run's trajectory that holds its final checkpoint."""

SOLVER = "solver_"
"""Prefix of the integrator's own state in a checkpoint."""


def checkpoint_path(path: str | os.PathLike) -> Path:
    """Where the checkpoint of a running trajectory ``path`` lives: ``<path>.ckpt``."""
    return Path(f"{os.fspath(path)}.ckpt")


def save_checkpoint(path: str | os.PathLike, **state: Any) -> None:
    """Atomically write the checkpoint of trajectory ``path`` (temp file, fsync, rename).

    Values are numbers, strings or numeric arrays.

    Raises
    ------
    StorageError
        When it cannot be written; the previous checkpoint is then intact and no temporary
        file is left.
    """
    target = checkpoint_path(path)
    tmp = target.with_name(target.name + ".tmp")
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **{k: np.asarray(v) for k, v in state.items()})
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        raise StorageError(f"{target}: writing the checkpoint failed ({reason(exc)})") from None
    finally:
        tmp.unlink(missing_ok=True)


def discard_checkpoint(path: str | os.PathLike) -> None:
    """Delete the checkpoint file of trajectory ``path`` (if any)."""
    checkpoint_path(path).unlink(missing_ok=True)


def embed_checkpoint(f: h5py.File, state: dict[str, Any]) -> None:
    """Store ``state`` as ``/checkpoint`` of the open trajectory ``f`` (replacing one there).

    Arrays and numbers become datasets, strings attributes.
    """
    if GROUP in f:
        del f[GROUP]
    group = f.create_group(GROUP)
    for key, value in state.items():
        value = np.asarray(value)
        if value.dtype.kind in "US":
            group.attrs[key] = str(value)
        else:
            group.create_dataset(key, data=value)


def _embedded_checkpoint(path: str | os.PathLike) -> dict[str, np.ndarray] | None:
    try:
        with open_for_reading(Path(path)) as f:
            group = f.get(GROUP)
            if not isinstance(group, h5py.Group):
                return None
            state = {key: np.asarray(group[key][()]) for key in group}
            state.update({key: np.asarray(str(value)) for key, value in group.attrs.items()})
            return state
    except (TrajectoryError, OSError, KeyError):
        return None


def load_checkpoint(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The checkpoint of trajectory ``path``: ``<path>.ckpt``, else the one stored in the file.

    Raises
    ------
    TrajectoryError
        If there is none, or it cannot be read.
    """
    target = checkpoint_path(path)
    if target.is_file():
        try:
            with np.load(target) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise TrajectoryError(f"{target}: not a readable checkpoint ({exc})") from None
    embedded = _embedded_checkpoint(path)
    if embedded is None:
        raise TrajectoryError(f"{target}: no checkpoint to resume from")
    return embedded


def solver_state(checkpoint: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The solver's own state stored in a checkpoint (keys without the :data:`SOLVER` prefix)."""
    return {k.removeprefix(SOLVER): v for k, v in checkpoint.items() if k.startswith(SOLVER)}
