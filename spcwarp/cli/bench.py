"""``spcwarp bench``: run the kernel benchmarks and print (or write) JSON records."""

from __future__ import annotations

import argparse

from spcwarp.atomic import write_text
from spcwarp.bench import CASE_MODULES, run_benchmarks, to_json
from spcwarp.runtime import devices, resolve_device


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``bench`` command."""
    p = sub.add_parser("bench", help="benchmark the kernels (JSON output, device named)")
    p.add_argument("cases", nargs="*", help=f"case modules to run (default all: {', '.join(CASE_MODULES)})")
    p.add_argument("--device", action="append", help="Warp device (repeatable; default: every device)")
    p.add_argument("--quick", action="store_true", help="small sizes only (a smoke run)")
    p.add_argument("--out", help="write the JSON here instead of standard output")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    devs = [resolve_device(d) for d in args.device] if args.device else devices()
    result = run_benchmarks(devs, only=args.cases or None, quick=args.quick, progress=bool(args.out))
    text = to_json(result)
    if args.out:
        write_text(args.out, text + "\n")
    else:
        print(text)
    return 0
