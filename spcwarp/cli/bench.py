"""``spcwarp bench``: run the kernel benchmarks and print (or write) JSON records."""

from __future__ import annotations

import argparse

from spcwarp.bench.runner import CASE_MODULES, load_result, run_benchmarks, to_json, to_markdown
from spcwarp.cli.common import add_device, add_overwrite, user_paths
from spcwarp.core.atomic import output_file
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.runtime import devices


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``bench`` command."""
    p = sub.add_parser("bench", help="benchmark the kernels (JSON output, device named)")
    p.add_argument("cases", nargs="*", help=f"case modules to run (default all: {', '.join(CASE_MODULES)})")
    add_device(p, repeat=True, help="Warp device (cpu, cuda, cuda:N; repeatable; default every device)")
    p.add_argument("--quick", action="store_true", help="small sizes only (a smoke run)")
    p.add_argument(
        "--size",
        action="append",
        metavar="KEY=VALUE",
        help="override a benchmark size (repeatable), e.g. --size iteration_maps=64,1024 "
        "--size baseline_maps=64 (lmap: see spcwarp.bench.lmap.SIZES)",
    )
    p.add_argument("--maps", type=int, metavar="N", help="bench scale: landmarks (same as --size maps=N)")
    p.add_argument("--images", type=int, metavar="K", help="bench scale: images (same as --size images=K)")
    p.add_argument(
        "--out",
        help="write the JSON here instead of standard output (new, or --overwrite; checked before the run)",
    )
    add_overwrite(p)
    p.add_argument(
        "--markdown", metavar="JSON", help="print an earlier run's JSON file as a Markdown table and exit"
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.markdown is not None:
        print(to_markdown(load_result(args.markdown)))
        return 0
    devs = args.device or devices()
    sizes = {}
    for item in args.size or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SpcwarpError(f"--size: expected KEY=VALUE, got {item!r}")
        sizes[key.strip()] = value.strip()
    for key in ("maps", "images"):
        value = getattr(args, key)
        if value is not None:
            if value <= 0:
                raise SpcwarpError(f"--{key} must be a positive integer, got {value}")
            sizes[key] = str(value)
    kw = dict(only=args.cases or None, quick=args.quick, sizes=sizes or None)
    if args.out is None:
        print(to_json(run_benchmarks(devs, progress=False, **kw)))
        return 0
    # the output is checked and locked before the benchmarks run (they take minutes)
    with user_paths(args.out), output_file(args.out, overwrite=args.overwrite) as tmp:
        result = run_benchmarks(devs, progress=True, **kw)
        tmp.write_text(to_json(result) + "\n")
    return 0
