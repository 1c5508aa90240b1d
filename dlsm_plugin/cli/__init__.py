"""Command line: ``dlsm run | vws | validate | bench | plot``. Thin over the library.

Each command lives in its own module ``cli/<name>.py`` with ``add_parser(subparsers)`` and
``run(args) -> int``; errors in user input (:class:`SceneError`) print one line and exit 2, a run
that went wrong (:class:`~dlsm_plugin.errors.RunFailed`, e.g. inside ``dlsm validate``) exits 3.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from dlsm_plugin import __version__
from dlsm_plugin.ranks import launched_size
from dlsm_plugin.errors import RunFailed, SceneError

COMMANDS = ("run", "vws", "validate", "bench", "plot")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dlsm", description="Distinct Lattice Spring Model for stress waves in jointed rock"
    )
    parser.add_argument("--version", action="version", version=f"dlsm-plugin {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log more")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"dlsm_plugin.cli.{name}")
        except ModuleNotFoundError as exc:  # a command still being written
            if exc.name != f"dlsm_plugin.cli.{name}":
                raise
            continue
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    try:
        mod = importlib.import_module(f"dlsm_plugin.cli.{args.command}")
        return int(mod.run(args) or 0)
    except SceneError as exc:
        return _fail(f"error: {exc}", 2)
    except RunFailed as exc:
        return _fail(f"error: {exc}", 3)
    except BaseException:
        if launched_size() > 1:  # under mpiexec: a rank that stops alone would strand the others
            import traceback

            traceback.print_exc()
            _abort(1)
        raise


def _fail(message: str, code: int) -> int:
    """Print an error; under mpiexec stop every rank with ``code`` (a rank that stops alone would
    strand the others in their next exchange)."""
    if launched_size() <= 1:
        print(message, file=sys.stderr)
        return code
    from mpi4py import MPI

    print(f"rank {MPI.COMM_WORLD.rank}: {message}", file=sys.stderr)
    sys.stderr.flush()
    _abort(code)
    return code


def _abort(code: int) -> None:
    """MPI_Abort: every rank of the run stops (what mpiexec then returns)."""
    from mpi4py import MPI

    MPI.COMM_WORLD.Abort(code)


__all__ = ["COMMANDS", "build_parser", "main"]
