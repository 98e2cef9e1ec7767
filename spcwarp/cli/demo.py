"""``spcwarp demo``: the end-to-end L-map demo (embedded terrain scene, several maps, figures)."""

from __future__ import annotations

import argparse
import sys

from spcwarp.cli.common import (
    add_device,
    add_json,
    add_overwrite,
    add_switch,
    print_json,
    signature_default,
    user_paths,
)
from spcwarp.core.validate import add_option
from spcwarp.demo import DemoSettings, run_demo

NUMERIC = (
    "maps",
    "seed",
    "half_size",
    "scale",
    "images",
    "image_size",
    "smooth_resolution",
    "geometry_rounds",
)
"""The :class:`~spcwarp.demo.DemoSettings` fields that are options (``--half-size`` for ``half_size``)."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` command."""
    p = sub.add_parser(
        "demo",
        help="render an embedded terrain scene, build L-maps, print their errors and write figures",
    )
    out = signature_default(run_demo, "out")
    p.add_argument(
        "--out",
        default=out,
        help=f"folder for the PNG figures and demo.json (new, or an earlier demo output with --overwrite; "
        f"default ./{out})",
    )
    add_overwrite(p, "an earlier demo output folder")
    add_device(p)
    for name in NUMERIC:
        add_option(p, DemoSettings, name)
    add_switch(p, DemoSettings, "noise", "--no-noise", help="render without shot and read noise")
    add_json(p, "print the results as JSON")
    p.add_argument("--progress", action="store_true", help="show progress bars")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    settings = DemoSettings(noise=args.noise, **{name: getattr(args, name) for name in NUMERIC})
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
        print_json(summary)
    else:
        print(f"figures in {args.out}: {', '.join(summary['figures'])}")
        print(f"total {summary['timings']['total_s']:.1f} s")
    return 0
