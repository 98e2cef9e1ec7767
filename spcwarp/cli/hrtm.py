"""``spcwarp hrtm build``: a regional high-resolution topography map (HRTM) from a project's L-maps.

Every L-map that covers the region is sampled on the HRTM grid (a local tangent-plane frame at
``--center``: u3 the mean up of the maps, u1 east, u2 north); heights and slopes are averaged with the
maps' height sigmas, one height in ``--constraint-stride``^2 pixels is kept, and the slopes are integrated
by multigrid (Eq. 5). ``--out`` is a GeoTIFF DEM (.tif: the frame in its tags) or an L-map file
(.lmap/.npz). ``--figures DIR`` also writes ``heights.png``, ``laplacian.png`` and ``summary.json``. Method: docs/gtm.md.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

import numpy as np

from spcwarp.cli.common import add_device, add_group, add_json, add_overwrite, print_json, user_paths, vector
from spcwarp.core.validate import add_option
from spcwarp.gtm.hrtm import HRTMSettings

OUT_SUFFIXES = (".tif", ".tiff", ".lmap", ".npz")
"""Suffixes ``hrtm build --out`` accepts."""

FIGURES_FORMAT = "spcwarp-hrtm-figures"
"""``format`` of the ``summary.json`` of an ``hrtm build --figures`` folder."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``hrtm`` command group (``build``)."""
    hsub = add_group(sub, "hrtm", "regional high-resolution topography maps (HRTM) from a project's L-maps")
    b = hsub.add_parser("build", help="average the L-maps on a regional grid and integrate their slopes")
    b.add_argument("work", help="SPC project folder")
    b.add_argument(
        "--center", type=vector(3, name="--center"), required=True, metavar="X,Y,Z",
        help="centre of the region, body frame, metres",
    )  # fmt: skip
    b.add_argument("--scale", type=float, required=True, help="metres per HRTM pixel")
    b.add_argument("--size", type=int, required=True, help="pixels a side, odd (3 .. 8193; e.g. 1025, 4097)")
    b.add_argument(
        "--out", required=True, help="HRTM file: .tif (GeoTIFF DEM) or .lmap (new, or --overwrite)"
    )
    add_option(b, HRTMSettings, "constraint_stride")
    add_option(b, HRTMSettings, "constraint_weight")
    add_option(b, HRTMSettings, "tol")
    b.add_argument(
        "--figures", default=None, help="also write heights.png and laplacian.png into this new folder"
    )
    add_overwrite(b)
    add_json(b, "print the summary as JSON")
    add_device(b)
    b.set_defaults(func=_build)


def _build(args: argparse.Namespace) -> int:
    from spcwarp.cli.common import check_positive
    from spcwarp.core.atomic import output_directory, output_file
    from spcwarp.core.errors import SpcwarpError
    from spcwarp.gtm.hrtm import build_hrtm
    from spcwarp.gtm.products import laplacian
    from spcwarp.gtm.work import project_lmaps

    check_positive(args.scale, "--scale", "metres per pixel")
    if Path(args.out).suffix.lower() not in OUT_SUFFIXES:
        raise SpcwarpError(f"{args.out}: --out must end in {', '.join(OUT_SUFFIXES)}")
    settings = HRTMSettings(
        constraint_stride=args.constraint_stride, constraint_weight=args.constraint_weight, tol=args.tol
    )
    with contextlib.ExitStack() as stack:  # both outputs are checked and locked before the work
        stack.enter_context(user_paths(args.out))
        tmp = stack.enter_context(output_file(args.out, overwrite=args.overwrite))
        figs = None
        if args.figures is not None:
            figs = stack.enter_context(
                output_directory(
                    args.figures, kind=FIGURES_FORMAT, marker="summary.json", overwrite=args.overwrite,
                    expect=["heights.png", "laplacian.png"], option="--figures",
                )
            )  # fmt: skip
        lmaps, _ = project_lmaps(args.work)
        res = build_hrtm(
            lmaps, center=np.asarray(args.center, dtype=np.float64), scale=args.scale, size=args.size,
            settings=settings, name=Path(args.out).stem, device=args.device,
        )  # fmt: skip
        if tmp.suffix.lower() in (".tif", ".tiff"):
            from spcwarp.io.geotiff import write_geotiff

            write_geotiff(tmp, res.hrtm)
        else:
            from spcwarp.io.lmapfile import write_lmap

            write_lmap(tmp, res.hrtm)
        if figs is not None:
            from spcwarp.io.jsonfile import write_json
            from spcwarp.viz.products import dem_figures

            lap, ok = laplacian(res.hrtm.heights, scale=res.hrtm.scale, valid=res.hrtm.valid)
            dem_figures(figs, res.hrtm, lap, ok, title=Path(args.out).name)
            write_json(
                figs / "summary.json", {"format": FIGURES_FORMAT, "hrtm": str(args.out), **res.hrtm.metadata}
            )
    summary = {"out": str(args.out), "size": res.hrtm.size, "scale_m": res.hrtm.scale, **res.hrtm.metadata}
    if args.json:
        print_json(summary)
    else:
        print(
            f"wrote {args.out}: HRTM {res.hrtm.size}^2 at {res.hrtm.scale:.4g} m from {res.maps_used} L-maps, "
            f"{100 * res.hrtm.valid.mean():.1f} % covered, {res.constraints} height constraints, "
            f"{res.cycles} V-cycles (residual {res.residual:.2g})",
            file=sys.stdout,
        )
    return 0
