"""``spcwarp demo``: the end-to-end L-map demo (embedded terrain scene, several maps, figures)."""

from __future__ import annotations

import argparse
import sys

from spcwarp.cli._outputs import user_paths
from spcwarp.core import jsonsafe
from spcwarp.core.validate import add_option
from spcwarp.demo import DemoSettings


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` command."""
    p = sub.add_parser(
        "demo",
        help="render an embedded terrain scene, build L-maps, print their errors and write figures",
    )
    p.add_argument(
        "--out",
        default="spcwarp-demo",
        help="folder for the PNG figures and demo.json (default ./spcwarp-demo; new, or an earlier demo "
        "output with --overwrite)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an earlier demo output folder")
    p.add_argument("--device", default=None, help="Warp device (default: Warp's default)")
    add_option(p, DemoSettings, "maps")
    add_option(p, DemoSettings, "seed")
    add_option(p, DemoSettings, "half_size")
    p.add_argument("--no-noise", action="store_true", help="render without shot and read noise")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--progress", action="store_true", help="show progress bars")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from spcwarp.demo import run_demo

    settings = DemoSettings(maps=args.maps, seed=args.seed, half_size=args.half_size, noise=not args.no_noise)
    log = None if args.json else (lambda msg: print(msg, file=sys.stdout, flush=True))
    with user_paths(args.out):
        summary = run_demo(
            args.out,
            settings=settings,
            device=args.device,
            progress=args.progress,
            log=log,
            overwrite=args.overwrite,
        )
    if args.json:
        for m in summary["maps"]:
            m.pop("history", None)
        print(jsonsafe.dumps(summary, indent=2))
    else:
        print(f"figures in {args.out}: {', '.join(summary['figures'])}")
        print(f"total {summary['timings']['total_s']:.1f} s")
    return 0
