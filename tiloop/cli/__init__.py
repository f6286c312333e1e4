"""Command-line interface: ``tiloop <command> ...``.

Each command lives in its own module of this package (argparse lives only here), which exposes
``configure(parser)`` (add the command's arguments) and ``execute(args) -> int`` (exit status)
and calls the library for the work.
Bad input -- a scene error, a missing or foreign file, a bad path or environment variable --
prints one line on stderr and exits with status 2, never a traceback. A full disk or an I/O
error while writing prints one line (what failed, what is kept) and exits with status 1.
"""

from __future__ import annotations

import argparse
import importlib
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
}


EXIT_USAGE = 2
EXIT_STORAGE = 1


def _parser() -> argparse.ArgumentParser:
    from tiloop import __version__

    parser = argparse.ArgumentParser(prog="tiloop", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"tiloop {__version__}")
    parser.add_argument(
        "--arch",
        choices=("cpu", "cuda", "auto"),
        default=None,
        help="Taichi backend (default: $TILOOP_ARCH, else CUDA if present, else CPU)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, summary) in COMMANDS.items():
        cmd = sub.add_parser(name, help=summary, description=summary)
        cmd.set_defaults(_module=module)
        importlib.import_module(module).configure(cmd)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tiloop`` console script; returns the exit status."""
    from tiloop.io.trajectory import StorageError
    from tiloop.kernels.backend import BackendError

    args = _parser().parse_args(argv)
    from tiloop.kernels import backend

    try:
        backend.check_environment()
        backend.request(args.arch)
        return int(importlib.import_module(args._module).execute(args) or 0)
    except StorageError as exc:
        print(f"tiloop {args.command}: {exc}", file=sys.stderr)
        return EXIT_STORAGE
    except BrokenPipeError:  # output piped into head and the like
        sys.stderr.close()
        return 0
    except (ValueError, BackendError, OSError) as exc:  # SceneError, TrajectoryError, bad paths
        print(f"tiloop {args.command}: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"tiloop {args.command}: interrupted", file=sys.stderr)
        return 130


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__
