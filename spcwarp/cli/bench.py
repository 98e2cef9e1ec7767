"""``spcwarp bench``: run the kernel benchmarks and print (or write) JSON records."""

from __future__ import annotations

import argparse
import json

from spcwarp.bench.runner import CASE_MODULES, run_benchmarks, to_json, to_markdown
from spcwarp.core.atomic import write_text
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.runtime import devices, resolve_device


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``bench`` command."""
    p = sub.add_parser("bench", help="benchmark the kernels (JSON output, device named)")
    p.add_argument("cases", nargs="*", help=f"case modules to run (default all: {', '.join(CASE_MODULES)})")
    p.add_argument("--device", action="append", help="Warp device (repeatable; default: every device)")
    p.add_argument("--quick", action="store_true", help="small sizes only (a smoke run)")
    p.add_argument(
        "--size",
        action="append",
        metavar="KEY=VALUE",
        help="override a benchmark size (repeatable), e.g. --size iteration_maps=64,1024 "
        "--size baseline_maps=64 (lmap: see spcwarp.bench.lmap.SIZES)",
    )
    p.add_argument("--out", help="write the JSON here instead of standard output")
    p.add_argument(
        "--markdown", metavar="JSON", help="print an earlier run's JSON file as a Markdown table and exit"
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.markdown:
        try:
            with open(args.markdown) as f:
                result = json.load(f)
        except json.JSONDecodeError as exc:
            raise SpcwarpError(f"{args.markdown}: not a benchmark JSON file ({exc})") from exc
        if "records" not in result:
            raise SpcwarpError(f"{args.markdown}: not a benchmark JSON file (no 'records')")
        print(to_markdown(result))
        return 0
    devs = [resolve_device(d) for d in args.device] if args.device else devices()
    sizes = {}
    for item in args.size or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SpcwarpError(f"--size: expected KEY=VALUE, got {item!r}")
        sizes[key.strip()] = value.strip()
    result = run_benchmarks(
        devs, only=args.cases or None, quick=args.quick, progress=bool(args.out), sizes=sizes or None
    )
    text = to_json(result)
    if args.out:
        write_text(args.out, text + "\n")
    else:
        print(text)
    return 0
