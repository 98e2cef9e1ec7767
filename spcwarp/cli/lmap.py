"""``spcwarp lmap build``, ``score`` and ``export``: one L-map from a rendered campaign, its errors, its files.

``build`` reads the scene (for the global shape only: it is smoothed to ``--smooth-resolution`` metres
and used as the constraining shape and as the occluder of the visibility/shadow rays; the truth at
full resolution is not used), the images and their JSON sidecars in ``--images`` (geometry from the
sidecars), creates an L-map at the surface point nearest to ``--center``, runs the outer iteration
and writes the L-map atomically. ``score`` compares a saved L-map with the scene's truth mesh. ``export``
writes a map as a GeoTIFF DEM (:mod:`spcwarp.io.geotiff`) or a PNG figure.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spcwarp.cli.common import (
    add_choice,
    add_device,
    add_group,
    add_json,
    add_overwrite,
    print_json,
    user_paths,
    vector,
)
from spcwarp.core.validate import add_option, bounded, check_bounds


@dataclass(frozen=True)
class BuildOptions:
    """Valid ranges of the map geometry options of ``lmap build`` (the iteration's are on
    :class:`spcwarp.lmap.mapping.MappingSettings`).

    Attributes
    ----------
    half_size : int, Q, 2 .. 500: the map has (2 Q + 1)^2 pixels (at Q = 500 a million, and every
        image's samples of them are held at once: about 25 MB per image)
    scale : float or None, metres per map pixel, (0, 1e6]; None: the median image GSD
    smooth_resolution : float or None, metres, (0, 1e7]; None: 8 scale
    """

    half_size: int = bounded(49, lo=2, hi=500, integer=True, doc="Q: the map has (2Q+1)^2 pixels")
    scale: float | None = bounded(
        None, lo=0.0, lo_open=True, hi=1e6, doc="map scale s, m/pixel (default: median image GSD)"
    )
    smooth_resolution: float | None = bounded(
        None,
        lo=0.0,
        lo_open=True,
        hi=1e7,
        doc="smoothing length of the global shape, metres (default: 8 s)",
    )

    def __post_init__(self) -> None:
        check_bounds(self)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``lmap`` command group (``build``, ``score``, ``export``)."""
    from spcwarp.lmap.mapping import MappingSettings

    lsub = add_group(sub, "lmap", "build and score landmark maps (L-maps)")

    b = lsub.add_parser("build", help="build one L-map from a rendered campaign")
    b.add_argument("--scene", required=True, help="USD scene (its body mesh, smoothed, is the global shape)")
    b.add_argument("--images", required=True, help="folder of images with JSON sidecars")
    b.add_argument(
        "--center",
        type=vector(3, name="--center"),
        required=True,
        metavar="X,Y,Z",
        help="body-frame point near the map centre, metres",
    )
    add_option(b, BuildOptions, "scale")
    add_option(b, BuildOptions, "half_size")
    add_option(b, MappingSettings, "constraint_sigma")
    add_option(b, BuildOptions, "smooth_resolution")
    add_option(b, MappingSettings, "max_iterations", "--iterations")
    add_choice(b, MappingSettings, "integration", ["multigrid", "jacobi"], help="height integrator")
    add_device(b)
    b.add_argument("--out", required=True, help="L-map file to write (new, or --overwrite; never an input)")
    add_overwrite(b)
    b.add_argument(
        "--skip-bad",
        action="store_true",
        help="leave out sidecars that cannot be read (a warning each; the count is recorded in the map) "
        "instead of failing",
    )
    add_json(b, "print the iteration history as JSON")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=_build)

    s = lsub.add_parser("score", help="errors of an L-map against the scene's truth")
    s.add_argument("file", help="L-map file")
    s.add_argument("--scene", required=True, help="USD scene with the truth body mesh")
    add_json(s)
    s.set_defaults(func=_score)

    e = lsub.add_parser(
        "export",
        help="an L-map as a GeoTIFF DEM (heights, local tangent-plane frame in tags) or a PNG figure",
    )
    e.add_argument("file", help="L-map file (.lmap / .npz)")
    e.add_argument(
        "--format", choices=["geotiff", "png"], required=True, help="geotiff (.tif DEM) or png (figure)"
    )
    e.add_argument("--out", default=None, help="file to write (default: the map's name with .tif or .png)")
    add_overwrite(e)
    e.set_defaults(func=_export)


def _inputs(args: argparse.Namespace) -> list[str]:
    """The scene, the images folder and every file in it: ``--out`` may be none of them."""
    found = [args.scene, args.images]
    folder = Path(args.images)
    if folder.is_dir():
        found += [str(p) for p in folder.iterdir()]
    return found


def _build(args: argparse.Namespace) -> int:
    from spcwarp.core.atomic import output_file
    from spcwarp.io.lmapfile import write_lmap
    from spcwarp.io.usd import load_usd
    from spcwarp.lmap.mapping import MappingSettings
    from spcwarp.project.campaign import build_lmap_from_campaign

    load_usd()

    center = np.asarray(args.center, dtype=np.float64)
    settings = MappingSettings(
        max_iterations=args.iterations,
        integration=args.integration,
        constraint_sigma=args.constraint_sigma,
    )

    def warn(line: str) -> None:
        print(f"spcwarp: warning: {line}", file=sys.stderr, flush=True)

    with (
        user_paths(args.out),
        output_file(args.out, inputs=_inputs(args), overwrite=args.overwrite) as tmp,
    ):
        lmap, history, info = build_lmap_from_campaign(
            args.scene,
            args.images,
            center,
            scale=args.scale,
            half_size=args.half_size,
            smooth_resolution=args.smooth_resolution,
            settings=settings,
            device=args.device,
            progress=not args.no_progress,
            skip_bad=args.skip_bad,
            warn=warn,
        )
        write_lmap(tmp, lmap)
    summary = {"out": str(args.out), **info, "history": history.to_dict()}
    if args.json:
        print_json(summary)
    else:
        last = history.iterations[-1]
        skipped = info["skipped_sidecars"]
        print(
            f"wrote {args.out}: {2 * args.half_size + 1}^2 pixels at {info['scale_m']:.4g} m, "
            f"{len(history.selected)} images, {len(history.iterations)} iterations "
            f"({'converged' if history.converged else 'not converged'}), residual {last.residual_rms:.3g} sigma, "
            f"constraint smoothed to {info['smooth_resolution_m']:.4g} m"
            + (f"; {skipped} bad sidecar{'s' if skipped != 1 else ''} skipped" if skipped else ""),
            file=sys.stdout,
        )
    return 0


def _score(args: argparse.Namespace) -> int:
    from spcwarp.io.lmapfile import read_lmap
    from spcwarp.io.usd import read_scene
    from spcwarp.lmap.truth import score_lmap

    lmap = read_lmap(args.file)
    scene = read_scene(args.scene)
    score = score_lmap(lmap, scene.body).to_dict()
    if args.json:
        print_json(score)
    else:
        print(
            f"{args.file}: height RMS {score['height_rms_gsd']:.3f} s ({score['height_rms_m']:.4g} m), "
            f"albedo RMS {100 * score['albedo_rms']:.2f} %, valid {100 * score['valid_fraction']:.1f} %"
        )
    return 0


EXPORT_SUFFIX = {"geotiff": ".tif", "png": ".png"}
"""Default suffix of each ``lmap export --format``."""


def _export(args: argparse.Namespace) -> int:
    from spcwarp.core.atomic import output_file
    from spcwarp.io.lmapfile import read_lmap

    lmap = read_lmap(args.file)
    out = args.out if args.out is not None else str(Path(args.file).with_suffix(EXPORT_SUFFIX[args.format]))
    with user_paths(out), output_file(out, inputs=[args.file], overwrite=args.overwrite) as tmp:
        if args.format == "geotiff":
            from spcwarp.io.geotiff import write_geotiff

            write_geotiff(tmp, lmap)
        else:
            from spcwarp.viz.figures import lmap_figure

            lmap_figure(
                tmp, lmap.heights, lmap.albedo, scale=lmap.scale, valid=lmap.valid,
                title=f"{lmap.name or Path(args.file).stem}: heights (m) and albedo",
            )  # fmt: skip
    print(f"wrote {out}: {lmap.size}^2 pixels at {lmap.scale:.4g} m ({args.format})")
    return 0
