"""What trajectory and checkpoint files share: their two errors, the cause of an OS error in a
few words, and opening an HDF5 file that another process may hold open for writing just now.

Layer 2, below :mod:`tiloop.io.checkpoint` and :mod:`tiloop.io.trajectory` (imports only h5py).
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Callable
from errno import EAGAIN
from pathlib import Path
from typing import TypeVar

import h5py

T = TypeVar("T")

READ_WAIT = 2.0
"""Seconds a reader waits for a file that is open for ordinary writing elsewhere."""

POLL = 0.05
"""Seconds between two tries to open a busy file."""


class TrajectoryError(ValueError):
    """A file that is not a tiloop trajectory, or one that cannot be resumed."""


class StorageError(OSError):
    """Writing a trajectory or its checkpoint failed (a full disk, an I/O error)."""


def reason(exc: BaseException) -> str:
    """The cause of an OS or HDF5 error in a few words, e.g. ``No space left on device``."""
    errno = getattr(exc, "errno", None)
    found = re.search(r"errno = (\d+)", str(exc))
    if errno is None and found:
        errno = int(found.group(1))
    if errno == EAGAIN:
        return "locked by a process that is writing it"
    if errno:
        return os.strerror(errno)
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if "signature not found" in text:
        return "not an HDF5 file"
    if "already open for" in text or "not already open for SWMR" in text:
        return "open for writing elsewhere, or its writer was killed before it closed the file"
    return text.removeprefix("Unable to synchronously ")


def busy(exc: OSError) -> bool:
    """True for the errors of a file that another process has open for writing just now."""
    return isinstance(exc, BlockingIOError) or "already open for" in str(exc)


def while_busy(open_file: Callable[[], T], wait: float) -> T:
    """``open_file()``, tried again for up to ``wait`` seconds while the file is :func:`busy`.

    A run stores its final status, and ``analyze`` its results, with an ordinary (non-SWMR)
    HDF5 write that holds the file for milliseconds; whoever opens it then waits it out.

    Raises
    ------
    OSError
        At once for an error that is not :func:`busy`; the last one when ``wait`` is over.
    """
    deadline = time.monotonic() + wait
    while True:
        try:
            return open_file()
        except OSError as exc:
            if not busy(exc) or time.monotonic() > deadline:
                raise
        time.sleep(POLL)


def _open_read_only(path: Path) -> h5py.File:
    try:
        return h5py.File(path, "r", swmr=True, locking=False)
    except OSError:
        pass  # not written in SWMR mode: an older file, or one open for ordinary writing
    return h5py.File(path, "r", locking=False)


def open_for_reading(path: Path) -> h5py.File:
    """Open a trajectory read-only, also while a run appends to it (SWMR), without locks.

    A file that another process holds open for ordinary (non-SWMR) writing is waited for up to
    :data:`READ_WAIT` seconds (:func:`while_busy`).

    Raises
    ------
    TrajectoryError
        If ``path`` is missing, a directory, or not a readable HDF5 file.
    """
    if path.is_dir():
        raise TrajectoryError(f"{path}: is a directory, not a trajectory file")
    if not path.is_file():
        raise TrajectoryError(f"{path}: no such file")
    try:
        return while_busy(lambda: _open_read_only(path), READ_WAIT)
    except OSError as exc:
        raise TrajectoryError(f"{path}: not a readable HDF5 file ({reason(exc)})") from None
