"""The one place where Taichi is initialised.

The architecture is chosen once per process, in this order: an explicit ``arch`` argument
(``--arch`` on the command line), then the ``TILOOP_ARCH`` environment variable, then CUDA if it
initialises, else the CPU. Precision is always float64. ``ti.gpu`` is never used: on a headless
machine without a GPU it can crash the process instead of falling back.

Thread counts are set here too, deliberately: Taichi's CPU threads (``TILOOP_THREADS``, default
all cores) and the BLAS threads of numpy/scipy (``TILOOP_BLAS_THREADS``, default 1). The dense
solves and the kernels alternate; a multi-threaded OpenBLAS next to Taichi's thread pool on a
small machine made an 864 x 864 Cholesky 20 to 50 times slower than on one thread.

Taichi stays quiet: its start-up banner (``[Taichi] version ...``, printed when it is imported),
its ``Starting on arch=...`` line and its log below warnings are shown only after
:func:`show_taichi_log` (``tiloop -v``), or when ``ENABLE_TAICHI_HEADER_PRINT`` or
``TI_LOG_LEVEL`` are set in the environment.

A kernel's first use in a process costs its translation from Python: Taichi 1.7 draws, for
every node of the kernel's syntax tree, the source line with a caret underline wrapped to 80
columns, kept for an error message. That drawing was half of the translation (1.1 of 2.3
CPU-s of a cold ``tiloop stability``); :func:`_plain_source_positions` keeps the file, line,
function and source line of each node and drops the underline.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from dataclasses import dataclass

ARCHES = ("cpu", "cuda", "auto")

# before anything imports Taichi (its kernels modules import it before this module's init runs,
# but the command line and the runner import this module first, and the sweep's workers inherit
# the environment)
_HEADER = "ENABLE_TAICHI_HEADER_PRINT"
_HEADER_SET_BY_USER = _HEADER in os.environ
os.environ.setdefault(_HEADER, "false")


class BackendError(RuntimeError):
    """The requested architecture cannot be used (no CUDA device, or a switch after start)."""


@dataclass(frozen=True)
class Backend:
    """The initialised Taichi backend.

    Attributes
    ----------
    arch : str
        ``"cpu"`` or ``"cuda"``.
    taichi_version : str
    precision : str
        Always ``"float64"``.
    threads : int
        CPU threads Taichi may use (0 for CUDA).
    blas_threads : int
        Threads of the BLAS behind numpy and scipy.
    """

    arch: str
    taichi_version: str
    precision: str
    threads: int
    blas_threads: int


_backend: Backend | None = None
_requested: str | None = None
_show_log = False


def show_taichi_log(show: bool) -> None:
    """Show Taichi's banner, its ``Starting on arch`` line and its log at level info (True), or
    only its warnings and errors (False, the default); effective before Taichi starts.
    Variables the user set (``ENABLE_TAICHI_HEADER_PRINT``, ``TI_LOG_LEVEL``) are kept."""
    global _show_log
    _show_log = show
    if not _HEADER_SET_BY_USER and "taichi" not in sys.modules:
        os.environ[_HEADER] = "true" if show else "false"


def started() -> Backend | None:
    """The backend if Taichi has started in this process, else None (starts nothing)."""
    return _backend


def choice(arch: str | None = None) -> str:
    """The architecture that :func:`get` would start, found without starting Taichi: ``arch``,
    else ``TILOOP_ARCH``, else ``"cuda"`` when the CUDA driver finds a device, else ``"cpu"``.

    Raises
    ------
    BackendError
        ``TILOOP_ARCH`` is malformed.
    """
    if _backend is not None:
        return _backend.arch
    wanted = arch or _requested or _env_arch() or "auto"
    if wanted != "auto":
        return wanted
    return "cuda" if _cuda_devices() > 0 else "cpu"


def _cuda_devices() -> int:
    """Number of CUDA devices the driver reports (0 without a driver); starts no context."""
    import ctypes

    try:
        cuda = ctypes.CDLL("libcuda.so.1")
        count = ctypes.c_int(0)
        if cuda.cuInit(0) != 0 or cuda.cuDeviceGetCount(ctypes.byref(count)) != 0:
            return 0
    except (OSError, AttributeError):
        return 0
    return count.value


def request(arch: str | None) -> None:
    """Record the architecture to use when Taichi is first needed (does not start Taichi).

    Parameters
    ----------
    arch : {"cpu", "cuda", "auto"} or None
        None leaves the choice to ``TILOOP_ARCH`` and then to auto-detection.
    """
    global _requested
    if arch is not None and arch not in ARCHES:
        raise ValueError(f"arch must be one of {ARCHES}, got {arch!r}")
    if _backend is not None and arch not in (None, "auto", _backend.arch):
        raise BackendError(f"Taichi already runs on {_backend.arch}; cannot switch to {arch}")
    _requested = arch


def _env_count(variable: str) -> int | None:
    """A positive integer from the environment, None when unset; BackendError if malformed."""
    env = os.environ.get(variable, "").strip()
    if not env:
        return None
    if not env.isdigit() or int(env) < 1:
        raise BackendError(f"{variable}={env!r}: must be a positive integer (a thread count)")
    return int(env)


def _env_arch() -> str | None:
    choice = os.environ.get("TILOOP_ARCH") or None
    if choice is not None and choice not in ARCHES:
        raise BackendError(f"TILOOP_ARCH must be one of {ARCHES}, got {choice!r}")
    return choice


def check_environment() -> None:
    """Validate the variables read here (``TILOOP_ARCH``, ``TILOOP_THREADS``,
    ``TILOOP_BLAS_THREADS``) before anything is built; BackendError names the bad one."""
    _env_arch()
    _cpu_threads()
    _blas_threads()


def _cpu_threads() -> int:
    count = _env_count("TILOOP_THREADS")
    if count is not None:
        return count
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1)


def _blas_threads() -> int:
    return _env_count("TILOOP_BLAS_THREADS") or 1


def _cuda_driver_present() -> bool:
    """True when the CUDA driver library loads (cheap check before asking Taichi)."""
    import ctypes

    try:
        ctypes.CDLL("libcuda.so.1")
    except OSError:
        return False
    return True


def get() -> Backend:
    """Initialise Taichi on first call and return the backend in use."""
    global _backend
    if _backend is not None:
        return _backend
    # Taichi's banners must not pollute stdout; without show_taichi_log they go nowhere
    target = sys.stderr if _show_log else io.StringIO()
    with contextlib.redirect_stdout(target):
        return _init()


def _plain_source_positions() -> None:
    """Taichi's position of a syntax-tree node for its error messages, without the underline
    drawn beneath the source line (see the module's docstring); Taichi's own where its
    translator is not the one this replaces."""
    from taichi.lang.ast import ast_transformer_utils

    context = getattr(ast_transformer_utils, "ASTTransformerContext", None)
    if context is None or not hasattr(context, "get_pos_info"):
        return

    def position(self, node) -> str:
        line = node.lineno + self.lineno_offset
        where = f'File "{self.file}", line {line}, in {self.func.func.__name__}:\n'
        return where + self.src[node.lineno - 1] + "\n"

    context.get_pos_info = position


def _init() -> Backend:
    global _backend
    os.environ.setdefault("TI_LOG_LEVEL", "info" if _show_log else "warn")
    import taichi as ti

    _plain_source_positions()

    choice = _requested or _env_arch() or "auto"
    threads = _cpu_threads()
    arch = None
    if choice == "cuda" or (choice == "auto" and _cuda_driver_present()):
        try:
            ti.init(arch=ti.cuda, default_fp=ti.f64, default_ip=ti.i32)
            if ti.lang.impl.current_cfg().arch == ti.cuda:
                arch = "cuda"
            else:
                ti.reset()
        except Exception:  # no CUDA driver or device: fall back below
            arch = None
        if arch is None and choice == "cuda":
            raise BackendError("arch 'cuda' was requested but no CUDA device initialises")
    if arch is None:
        ti.init(
            arch=ti.cpu,
            default_fp=ti.f64,
            default_ip=ti.i32,
            cpu_max_num_threads=threads,
        )
        arch = "cpu"
    from threadpoolctl import threadpool_limits

    blas_threads = _blas_threads()
    threadpool_limits(limits=blas_threads, user_api="blas")  # stays in force for the process
    _backend = Backend(
        arch=arch,
        taichi_version=".".join(str(v) for v in ti.__version__),
        precision="float64",
        threads=threads if arch == "cpu" else 0,
        blas_threads=blas_threads,
    )
    return _backend
