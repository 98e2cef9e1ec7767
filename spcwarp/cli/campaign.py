"""``spcwarp campaign``: work on rendered campaigns (``campaign perturb``: nominal geometry with seeded errors)."""

from __future__ import annotations

import argparse
import sys

from spcwarp.cli.common import add_group, add_overwrite, user_paths
from spcwarp.core.validate import add_option
from spcwarp.geometry.perturb import PerturbSettings
from spcwarp.project.perturb import perturb_campaign


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``campaign perturb``."""
    cs = add_group(sub, "campaign", "synthetic campaigns: nominal geometry with seeded errors")
    p = cs.add_parser(
        "perturb",
        help="copy a rendered campaign with nominal (perturbed) geometry in its sidecars",
        description="Copy a rendered campaign (images and truth layers unchanged, hard-linked or copied) "
        "into DIR and write NOMINAL geometry into its sidecars: per image a random rotation of the "
        "camera axes of RMS angle P mrad and a position error of RMS F times the range at the image "
        "centre, optionally a pole error of exactly D degrees (closed bodies: the spin comes from the "
        "scene the campaign's manifest names) and a LIDAR-like range at the principal point. The true "
        "geometry is kept for scoring (meta.truth in each sidecar, truth.rotation in manifest.json). "
        "Seeded: the same seed gives the same campaign. DIR appears only when complete; an existing DIR "
        "is replaced (--overwrite) only when it is a spcwarp campaign.",
    )
    p.add_argument("renders", metavar="RENDERS", help="a rendered campaign folder (spcwarp render --out)")
    p.add_argument(
        "--out", required=True, metavar="DIR", help="output directory (a new folder or a campaign)"
    )
    add_option(p, PerturbSettings, "pointing_mrad", metavar="P", default=None, required=True)
    add_option(p, PerturbSettings, "position_frac", metavar="F", default=None, required=True)
    add_option(p, PerturbSettings, "pole_deg", metavar="D")
    add_option(p, PerturbSettings, "seed", metavar="N")
    add_option(p, PerturbSettings, "lidar_sigma_m", "--lidar-sigma", metavar="M")
    add_overwrite(p, "an existing output directory (an earlier spcwarp campaign)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    settings = PerturbSettings(
        pointing_mrad=args.pointing_mrad,
        position_frac=args.position_frac,
        pole_deg=args.pole_deg,
        seed=args.seed,
        lidar_sigma_m=args.lidar_sigma,
    )

    def warn(line: str) -> None:
        print(f"spcwarp: warning: {line}", file=sys.stderr, flush=True)

    with user_paths(args.out):
        out = perturb_campaign(args.renders, args.out, settings, overwrite=args.overwrite, warn=warn)
    if not args.quiet:
        print(f"wrote {out}")
    return 0
