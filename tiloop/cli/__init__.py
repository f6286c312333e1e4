"""Command-line interface: ``tiloop <command> ...``.

Each command lives in its own module of this package (argparse lives only here), which exposes
``configure(parser)`` (add the command's arguments) and ``execute(args) -> int`` (exit status)
and calls the library for the work.
Bad input -- a scene error, a missing or foreign file, a bad path or environment variable --
prints one line on stderr (a scene: one line per bad key) and exits with status 2, never a
traceback. A full disk or an I/O error while writing prints one line (what failed, what is kept)
and exits with status 1. SIGINT exits 130 and SIGTERM 143 (128 + the signal), as a shell reports.

The global options (``--arch``, ``-q``, ``-v``) go before or after the command.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("tiloop.cli.run", "run a simulation from a scene file (default: the packaged scene)"),
    "analyze": ("tiloop.cli.analyze", "observables and dynamical mode of a trajectory"),
    "render": ("tiloop.cli.render", "record a trajectory's 3D shapes as a rerun .rrd file"),
    "plot": ("tiloop.cli.plot", "matplotlib PNG figures of a trajectory's observables"),
    "bench": ("tiloop.cli.bench", "measure what accuracy costs in time on this machine"),
    "sweep": ("tiloop.cli.sweep", "run one scene over a range of B, in parallel, resumable"),
    "phase-diagram": (
        "tiloop.cli.phase_diagram",
        "table and figure of B -> mode from a sweep folder",
    ),
    "stability": (
        "tiloop.cli.stability",
        "steady state or periodic orbit of a state, its spectrum, and its critical B",
    ),
    "bifurcation": (
        "tiloop.cli.bifurcation",
        "branches of steady states in B, their folds, Hopf points and pitchforks (resumable)",
    ),
}


EXIT_USAGE = 2
EXIT_STORAGE = 1


def _global_options(parser: argparse.ArgumentParser, *, defaults: bool) -> None:
    """``--arch``, ``-q`` and ``-v``; on the main parser with their defaults, on every command
    without (so that one given before the command stays when none is given after it). A
    command's own option of the same name wins over the global one."""
    absent = {} if defaults else {"default": argparse.SUPPRESS}
    taken = parser._option_string_actions  # a command's own options (an argument group's too)

    def add(*names: str, **kwargs: object) -> None:
        free = [name for name in names if name not in taken]
        if free:
            parser.add_argument(*free, **kwargs, **absent)

    add(
        "--arch",
        choices=("cpu", "cuda", "auto"),
        help="Taichi backend (default: $TILOOP_ARCH, else CUDA if present, else CPU)",
        **({"default": None} if defaults else {}),
    )
    add(
        "-q",
        "--quiet",
        dest="verbosity",
        action="store_const",
        const=-1,
        help="no progress line and no informational lines (results, warnings and errors stay)",
        **({"default": 0} if defaults else {}),
    )
    add(
        "-v",
        "--verbose",
        dest="verbosity",
        action="store_const",
        const=1,
        help="also Taichi's banner and log, and the backend a run used",
        **({"default": 0} if defaults else {}),
    )


class _Version(argparse.Action):
    """``--version``: tiloop, its dependencies, the backend and the git commit (see
    :func:`tiloop.cli.version.text`)."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        from tiloop.cli.version import text  # loaded when the command runs, not to build the parser

        print(text(getattr(namespace, "arch", None)))
        parser.exit()


DESCRIPTION = (
    "Elastic loops settling under gravity in a viscous fluid: simulate, analyse, plot and sweep. "
    "Run 'tiloop COMMAND --help' for a command's options."
)
"""The main help's description, plain text (the module docstring is reStructuredText)."""

EPILOG = (
    "Exit statuses: 0 done; 1 a run that failed physically, or a full disk or I/O error; 2 bad "
    "input; 130 Ctrl-C; 143 SIGTERM."
)
"""The main help's closing line (the exit statuses of the module docstring, plain)."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tiloop", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument(
        "--version",
        action=_Version,
        help="print the versions of tiloop and its dependencies, the backend and the commit",
    )
    _global_options(parser, defaults=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, summary) in COMMANDS.items():
        cmd = sub.add_parser(name, help=summary, description=summary)
        cmd.set_defaults(_module=module)
        importlib.import_module(module).configure(cmd)
        _global_options(cmd.add_argument_group("global options"), defaults=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tiloop`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    # h5py and Taichi: loaded once a command runs, not to build the parser or print --help
    from tiloop.io.trajectory import StorageError  # (h5py)
    from tiloop.kernels import backend  # (Taichi)
    from tiloop.kernels.backend import BackendError  # (Taichi)

    backend.show_taichi_log(args.verbosity > 0)
    try:
        backend.check_environment()
        backend.request(args.arch)
        status = int(importlib.import_module(args._module).execute(args) or 0)
    except StorageError as exc:
        print(f"tiloop {args.command}: {exc}", file=sys.stderr)
        return EXIT_STORAGE
    except BrokenPipeError:  # output piped into head and the like
        sys.stderr.close()
        return 0
    except (ValueError, BackendError, OSError) as exc:  # SceneError, TrajectoryError, bad paths
        for line in _lines(exc):
            print(f"tiloop {args.command}: {line}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as exc:  # a second signal during a run; a signal to a sweep
        signum = getattr(exc, "signum", signal.SIGINT)
        name = signal.Signals(signum).name
        print(f"tiloop {args.command}: interrupted by {name}", file=sys.stderr)
        return 128 + signum
    if args.verbosity > 0 and backend.started() is not None:
        info = backend.started()
        print(
            f"tiloop {args.command}: backend {info.arch}, Taichi {info.taichi_version}, "
            f"{info.precision}, {info.threads} CPU threads, {info.blas_threads} BLAS threads",
            file=sys.stderr,
        )
    return status


def _lines(exc: BaseException) -> list[str]:
    """The message of ``exc`` as lines to print: one per error of a scene, else one."""
    errors = getattr(exc, "errors", None)
    if isinstance(errors, tuple) and len(errors) > 1:
        return [_one_line(line) for line in errors]
    return [_one_line(exc)]


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__
