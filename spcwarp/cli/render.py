"""``spcwarp render``: render a USD campaign (one image per view) to images, sidecars and truth layers."""

from __future__ import annotations

import argparse

from spcwarp.cli.common import add_choice, add_device, add_overwrite, add_switch, signature_default
from spcwarp.core.validate import add_option
from spcwarp.render.raycast import RenderSettings, partial_directory, render_campaign


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``render`` command."""
    p = sub.add_parser(
        "render",
        help="ray-cast every view of a USD scene into images with truth layers",
        description="Render a USD scene (body mesh, DistantLight Sun, cameras; one image per time code) "
        "with Warp ray casting. Writes DIR/NAME.EXT (DN), NAME.json (metadata sidecar), "
        "NAME.truth.LAYER.* (range, incidence, emission, phase, normal, point, shadow, visible, albedo, "
        "radiance) and manifest.json. DIR appears only when every requested frame is done; an "
        "interrupted run leaves the hidden .DIR.partial, which --resume continues. An existing DIR is "
        "replaced (--overwrite) or extended (--resume) only when it is an earlier spcwarp campaign; one "
        "render at a time may write DIR.",
    )
    p.add_argument("scene", metavar="SCENE", help="USD stage (.usda/.usdc/.usd)")
    p.add_argument(
        "--out", required=True, metavar="DIR", help="output directory (a new folder or a campaign)"
    )
    add_device(p)
    p.add_argument("--frames", help="views to render, e.g. 0,2,5-9 (default all)")
    add_option(p, RenderSettings, "samples", metavar="N")
    fmt = signature_default(render_campaign, "format")
    p.add_argument(
        "--format",
        default=fmt,
        choices=["png", "tiff", "tif", "exr", "fits"],
        help=f"image format: png/tiff 16-bit DN, exr float32 DN, fits (default {fmt})",
    )
    add_choice(p, RenderSettings, "shading", ["flat", "smooth"], help="shading normals")
    add_switch(p, RenderSettings, "noise", "--no-noise", help="expected DN (no shot or read noise)")
    add_switch(p, RenderSettings, "shadows", "--no-shadows", help="do not cast shadow rays")
    p.add_argument("--resume", action="store_true", help="continue an interrupted (or extend a finished) run")
    add_overwrite(p, "an existing output directory (an earlier campaign)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    settings = RenderSettings(
        samples=args.samples, shading=args.shading, shadows=args.shadows, noise=args.noise
    )
    try:
        out = render_campaign(
            args.scene,
            args.out,
            frames=args.frames,
            settings=settings,
            device=args.device,
            format=args.format,
            resume=args.resume,
            overwrite=args.overwrite,
            progress=not args.quiet,
        )
    except KeyboardInterrupt as exc:  # SIGINT / SIGTERM: main() prints the one "interrupted" line
        part = partial_directory(args.out) if args.out else None
        if part is not None and part.is_dir() and not part.is_symlink():
            exc.note = f"finished frames kept in {part} (rerun with --resume)"
        raise
    if not args.quiet:
        print(f"rendered {out}")
    return 0
