"""``spcwarp`` entry point: builds the argument parser from the command-group modules and runs one.

Each command-group module in :mod:`spcwarp.cli` has ``register(subparsers)``, which adds its parser(s)
and sets ``func`` (taking the parsed ``argparse.Namespace``, returning an exit code).
User errors (:class:`spcwarp.errors.SpcwarpError`, bad files, bad values) print one line
``spcwarp: error: ...`` and exit 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from spcwarp import __version__
from spcwarp.errors import SpcwarpError

COMMAND_GROUPS = ["shape", "scene", "render", "lmap", "gravity", "demo", "bench"]
"""Modules of :mod:`spcwarp.cli` that register sub-commands, in the order of ``--help``."""


def build_parser() -> argparse.ArgumentParser:
    """The full ``spcwarp`` parser with every command group that is installed."""
    parser = argparse.ArgumentParser(
        prog="spcwarp",
        description="Stereophotoclinometry with NVIDIA Warp: shape models, rendering, L-maps, gravity.",
    )
    parser.add_argument("--version", action="version", version=f"spcwarp {__version__}")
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


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the process exit code (0 success, 2 user error, 1 internal failure)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (SpcwarpError, FileNotFoundError, IsADirectoryError, PermissionError, ValueError, KeyError) as exc:
        msg = str(exc) if not isinstance(exc, KeyError) else f"missing field {exc}"
        if isinstance(exc, FileNotFoundError) and exc.filename:
            msg = f"{exc.filename}: no such file"
        print(f"spcwarp: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("spcwarp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
