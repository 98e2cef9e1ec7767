"""``spcwarp demo``: the end-to-end L-map demo (embedded terrain scene, several maps, figures)."""

from __future__ import annotations

import argparse
import json
import sys

from spcwarp.core.errors import SpcwarpError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` command."""
    p = sub.add_parser(
        "demo",
        help="render an embedded terrain scene, build L-maps, print their errors and write figures",
    )
    p.add_argument(
        "--out", default="spcwarp-demo", help="folder for the PNG figures (default ./spcwarp-demo)"
    )
    p.add_argument("--device", default=None, help="Warp device (default: Warp's default)")
    p.add_argument("--maps", type=int, default=4, help="number of L-maps (default 4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the terrain and the campaign (default 0)")
    p.add_argument("--half-size", type=int, default=49, help="Q of each map (default 49: 99 x 99)")
    p.add_argument("--no-noise", action="store_true", help="render without shot and read noise")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--progress", action="store_true", help="show progress bars")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from spcwarp.demo import DemoSettings, run_demo

    if args.maps < 1 or args.maps > 64:
        raise SpcwarpError(f"--maps must be 1..64 (got {args.maps})")
    if args.half_size < 4:
        raise SpcwarpError(f"--half-size must be >= 4 (got {args.half_size})")
    settings = DemoSettings(maps=args.maps, seed=args.seed, half_size=args.half_size, noise=not args.no_noise)
    log = None if args.json else (lambda msg: print(msg, file=sys.stdout, flush=True))
    summary = run_demo(args.out, settings=settings, device=args.device, progress=args.progress, log=log)
    if args.json:
        for m in summary["maps"]:
            m.pop("history", None)
        print(json.dumps(summary, indent=2))
    else:
        print(f"figures in {args.out}: {', '.join(summary['figures'])}")
        print(f"total {summary['timings']['total_s']:.1f} s")
    return 0
