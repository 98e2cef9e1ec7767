"""``spcwarp`` entry point: builds the argument parser from the command-group modules and runs one.

Each command-group module in :mod:`spcwarp.cli` has ``register(subparsers)``, which adds its parser(s)
and sets ``func`` (taking the parsed ``argparse.Namespace``, returning an exit code).

Errors (``docs/cli.md``): bad input (:class:`spcwarp.core.errors.SpcwarpError`, an :class:`OSError` on a
user's path, a bad option) prints one line ``spcwarp: error: ...`` and exits with status 2; any other
exception is a bug: one line saying so and exit status 1, the traceback with ``--debug`` or
``SPCWARP_DEBUG=1``. SIGINT and SIGTERM run the same clean-up as an error and exit 130 / 143.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
from typing import NoReturn

from spcwarp import __version__
from spcwarp.core.errors import Interrupted, SpcwarpError

COMMAND_GROUPS = [
    "shape",
    "scene",
    "render",
    "campaign",
    "lmap",
    "project",
    "gtm",
    "hrtm",
    "spc",
    "nav",
    "gravity",
    "dataset",
    "demo",
    "bench",
]
"""Modules of :mod:`spcwarp.cli` that register sub-commands, in the order of ``--help``."""


class _UsageError(Exception):
    """An argparse error, carried to :func:`main` so that it prints one line."""


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line (``spcwarp: error: PROG: MESSAGE``), not a usage block."""

    def error(self, message: str) -> NoReturn:
        raise _UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


def build_parser() -> argparse.ArgumentParser:
    """The full ``spcwarp`` parser with every command group that is installed."""
    parser = Parser(
        prog="spcwarp",
        description="Stereophotoclinometry with NVIDIA Warp: shape models, rendering, L-maps, gravity.",
    )
    parser.add_argument("--version", action="version", version=f"spcwarp {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="show the traceback of internal errors (or SPCWARP_DEBUG=1)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_GROUPS:
        try:
            mod = importlib.import_module(f"spcwarp.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"spcwarp.cli.{name}":
                continue
            raise
        mod.register(sub)
    return parser


def _os_message(exc: OSError) -> str:
    what = exc.strerror or str(exc)
    if isinstance(exc, FileNotFoundError):
        what = "no such file or folder"
    if exc.filename is not None and exc.filename2 is not None:
        return f"{exc.filename} -> {exc.filename2}: {what}"
    if exc.filename is not None:
        return f"{exc.filename}: {what}"
    return what


def _error(msg: str) -> None:
    print(f"spcwarp: error: {' '.join(str(msg).split())}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the process exit code (0 success, 2 bad input, 1 internal failure, 130/143 signal)."""
    from spcwarp.core.atomic import install_signal_handlers

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = os.environ.get("SPCWARP_DEBUG", "") not in ("", "0") or "--debug" in argv
    install_signal_handlers()
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except _UsageError as exc:
            _error(str(exc))
            return 2
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        return int(args.func(args) or 0)
    except _UsageError as exc:  # a sub-parser used by a command at run time
        _error(str(exc))
        return 2
    except SpcwarpError as exc:
        if debug:
            traceback.print_exc()
        _error(str(exc))
        return 2
    except OSError as exc:
        if debug:
            traceback.print_exc()
        _error(_os_message(exc))
        return 2
    except MemoryError:
        if debug:
            traceback.print_exc()
        _error("out of memory; use smaller sizes")
        return 2
    except KeyboardInterrupt as exc:
        sig = exc.signum if isinstance(exc, Interrupted) else 2
        name = "SIGTERM" if sig == 15 else "SIGINT"
        extra = getattr(exc, "note", "")
        print(f"spcwarp: interrupted ({name}){'; ' + extra if extra else ''}", file=sys.stderr)
        return 128 + sig
    except Exception as exc:  # a bug
        if debug:
            traceback.print_exc()
        where = ""
        tb = traceback.extract_tb(exc.__traceback__)
        if tb:
            where = f" at {os.path.basename(tb[-1].filename)}:{tb[-1].lineno}"
        _error(
            f"internal error (a bug in spcwarp, please report it): {type(exc).__name__}: {exc}{where}; "
            "rerun with --debug for the traceback"
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
