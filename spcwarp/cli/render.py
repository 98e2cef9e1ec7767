"""``spcwarp render``: render a USD campaign (one image per view) to images, sidecars and truth layers."""

from __future__ import annotations

import argparse
import sys

from spcwarp.render.raycast import RenderSettings, partial_directory, render_campaign


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``render`` command."""
    d = RenderSettings()
    p = sub.add_parser(
        "render",
        help="ray-cast every view of a USD scene into images with truth layers",
        description="Render a USD scene (body mesh, DistantLight Sun, cameras; one image per time code) "
        "with Warp ray casting. Writes DIR/NAME.EXT (DN), NAME.json (metadata sidecar), "
        "NAME.truth.LAYER.* (range, incidence, emission, phase, normal, point, shadow, visible, albedo, "
        "radiance) and manifest.json. DIR appears only when every frame is done; an interrupted run "
        "leaves the hidden .DIR.partial, which --resume continues.",
    )
    p.add_argument("scene", metavar="SCENE", help="USD stage (.usda/.usdc/.usd)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--device", help="Warp device (cpu, cuda, cuda:0 ...; default Warp's default)")
    p.add_argument("--frames", help="views to render, e.g. 0,2,5-9 (default all)")
    p.add_argument(
        "--samples",
        type=int,
        default=d.samples,
        metavar="N",
        help=f"N x N stratified rays per pixel (default {d.samples})",
    )
    p.add_argument(
        "--format",
        default="png",
        choices=["png", "tiff", "tif", "exr", "fits"],
        help="image format: png/tiff 16-bit DN, exr float32 DN, fits (default png)",
    )
    p.add_argument(
        "--shading", default=d.shading, choices=["flat", "smooth"], help="shading normals (default flat)"
    )
    p.add_argument("--no-noise", action="store_true", help="expected DN (no shot or read noise)")
    p.add_argument("--no-shadows", action="store_true", help="do not cast shadow rays")
    p.add_argument("--resume", action="store_true", help="continue an interrupted (or extend a finished) run")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    settings = RenderSettings(
        samples=args.samples,
        shading=args.shading,
        shadows=not args.no_shadows,
        noise=not args.no_noise,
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
    except KeyboardInterrupt:
        part = partial_directory(args.out)
        if part.exists():
            print(
                f"spcwarp: interrupted; finished frames kept in {part} (rerun with --resume)", file=sys.stderr
            )
        raise
    if not args.quiet:
        print(f"rendered {out}")
    return 0
