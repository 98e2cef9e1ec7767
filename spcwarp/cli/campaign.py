"""``spcwarp campaign``: work on rendered campaigns (``campaign perturb``: nominal geometry with seeded errors;
``campaign from-spice``: a campaign whose geometry comes from SPICE kernels; ``campaign to-spice``: the SPICE
kernels of a campaign)."""

from __future__ import annotations

import argparse
import sys

from spcwarp.cli.common import add_choice, add_group, add_overwrite, add_unit, signature_default, user_paths
from spcwarp.core.validate import add_option
from spcwarp.geometry.perturb import PerturbSettings
from spcwarp.project.perturb import perturb_campaign
from spcwarp.project.spicecampaign import SpiceCampaignSettings, campaign_from_spice, campaign_to_spice


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``campaign perturb``, ``campaign from-spice`` and ``campaign to-spice``."""
    cs = add_group(
        sub, "campaign", "campaigns: nominal geometry with seeded errors, geometry from and to SPICE kernels"
    )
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
    _register_spice(cs)


def _register_spice(cs: argparse._SubParsersAction) -> None:
    p = cs.add_parser(
        "from-spice",
        help="a campaign whose sidecars carry the geometry of SPICE kernels at the image times",
        description="Read the time of each image of DIR (spcwarp images with sidecars: the FITS DATE-OBS of "
        "a .fits image, else --epoch + time_s; FITS files without sidecars: DATE-OBS), compute its "
        "geometry from the kernels of METAKERNEL (spacecraft position and camera axes in the body-fixed "
        "frame, Sun direction, camera intrinsics from the instrument kernel) and write a campaign folder "
        "OUT with that geometry in its sidecars. Images are hard-linked or copied unchanged (FITS files "
        "without sidecars are written as NAME.tif). OUT appears only when complete (docs/spice-fits.md).",
    )
    p.add_argument("metakernel", metavar="METAKERNEL", help="a SPICE meta-kernel (KPL/MK)")
    p.add_argument("--images", required=True, metavar="DIR", help="folder of images")
    p.add_argument("--instrument", required=True, metavar="NAME", help="NAIF name or code of the camera")
    p.add_argument("--body", required=True, metavar="NAME", help="NAIF name or code of the target body")
    p.add_argument("--body-frame", metavar="FRAME", default=None,
                   help="body-fixed frame (default: the body's own frame)")  # fmt: skip
    p.add_argument("--observer", metavar="NAME", default=None,
                   help="the spacecraft (default: the instrument code // 1000)")  # fmt: skip
    p.add_argument("--abcorr", metavar="CORR", default=SpiceCampaignSettings.abcorr,
                   help=f"SPICE aberration correction: NONE, LT, LT+S, ... (default {SpiceCampaignSettings.abcorr})")  # fmt: skip
    p.add_argument("--epoch", metavar="UTC", default=SpiceCampaignSettings.epoch_utc,
                   help=f"UTC of time_s = 0 of sidecar images (default {SpiceCampaignSettings.epoch_utc})")  # fmt: skip
    add_choice(p, SpiceCampaignSettings, "pixel_size_unit", ("um", "mm"),
               help="unit of the IK's PIXEL_SIZE")  # fmt: skip
    p.add_argument(
        "--out", required=True, metavar="DIR", help="output directory (a new folder or a campaign)"
    )
    add_overwrite(p, "an existing output directory (an earlier spcwarp campaign)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_run_from_spice)

    p = cs.add_parser(
        "to-spice",
        help="write the SPICE kernels (SPK, CK, FK, IK, PCK, SCLK, LSK, optional DSK) of a campaign",
        description="Write the geometry of a campaign (its sidecars; the rotation of its manifest or "
        "scene) as SPICE kernels in DIR with the meta-kernel DIR/campaign.tm: the spacecraft and the Sun "
        "relative to the body (SPK type 9), the attitude (CK type 3), frames, camera, rotation (PCK), clock "
        "(SCLK) and the leapseconds kernel; with --shape the body as a DSK type 2. time_s counts from "
        "--epoch. DIR appears only when complete (docs/spice-fits.md).",
    )
    p.add_argument("campaign", metavar="CAMPAIGN", help="a campaign folder (spcwarp render --out)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory for the kernels")
    p.add_argument("--epoch", metavar="UTC", default=signature_default(campaign_to_spice, "epoch_utc"),
                   help="UTC of time_s = 0 (default %(default)s)")  # fmt: skip
    p.add_argument("--shape", metavar="FILE", default=None,
                   help="also write this shape (ICQ or mesh file) as body.bds, a DSK type 2")  # fmt: skip
    add_unit(p, "the --shape file")
    add_overwrite(p, "an existing output directory (an earlier spcwarp kernel folder)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_run_to_spice)


def _warn(line: str) -> None:
    print(f"spcwarp: warning: {line}", file=sys.stderr, flush=True)


def _run_from_spice(args: argparse.Namespace) -> int:
    settings = SpiceCampaignSettings(
        instrument=args.instrument,
        body=args.body,
        body_frame=args.body_frame,
        observer=args.observer,
        abcorr=args.abcorr,
        epoch_utc=args.epoch,
        pixel_size_unit=args.pixel_size_unit,
    )
    with user_paths(args.out):
        out = campaign_from_spice(args.metakernel, args.images, args.out, settings, overwrite=args.overwrite)
    if not args.quiet:
        print(f"wrote {out}")
    return 0


def _run_to_spice(args: argparse.Namespace) -> int:
    shape = None
    if args.shape is not None:
        from spcwarp.io.mesh import is_mesh_path, read_mesh

        if is_mesh_path(args.shape):
            mesh = read_mesh(args.shape)
            scale = 1000.0 if args.unit == "km" else 1.0
            shape = (mesh.vertices * scale, mesh.faces)
        else:
            from spcwarp.io.icq import read_icq

            shape = read_icq(args.shape, unit=args.unit)
    with user_paths(args.out):
        out = campaign_to_spice(
            args.campaign, args.out, epoch_utc=args.epoch, shape=shape, overwrite=args.overwrite, warn=_warn
        )
    if not args.quiet:
        print(f"wrote {out} (meta-kernel {out / 'campaign.tm'})")
    return 0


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
