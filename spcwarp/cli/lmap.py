"""``spcwarp lmap build`` and ``spcwarp lmap score``: one L-map from a rendered campaign, and its errors.

``build`` reads the scene (for the global shape only: it is smoothed to ``--smooth-resolution`` metres
and used as the constraining shape and as the occluder of the visibility/shadow rays; the truth at
full resolution is not used), the images and their JSON sidecars in ``--images`` (geometry from the
sidecars), creates an L-map at the surface point nearest to ``--center``, runs the outer iteration
and writes the L-map atomically. ``score`` compares a saved L-map with the scene's truth mesh.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from spcwarp.core.errors import SpcwarpError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``lmap`` command group (``build``, ``score``)."""
    p = sub.add_parser("lmap", help="build and score landmark maps (L-maps)")
    lsub = p.add_subparsers(dest="lmap_command", metavar="SUBCOMMAND")

    b = lsub.add_parser("build", help="build one L-map from a rendered campaign")
    b.add_argument("--scene", required=True, help="USD scene (its body mesh, smoothed, is the global shape)")
    b.add_argument("--images", required=True, help="folder of images with JSON sidecars")
    b.add_argument("--center", required=True, help="X,Y,Z body-frame point near the map centre, metres")
    b.add_argument(
        "--scale", type=float, default=None, help="map scale s, m/pixel (default: median image GSD)"
    )
    b.add_argument("--half-size", type=int, default=49, help="Q: the map has (2Q+1)^2 pixels (default 49)")
    b.add_argument(
        "--constraint-sigma",
        type=float,
        default=None,
        help="uncertainty of the constraining heights, metres (sets w_c; default: w_c = 1e-3)",
    )
    b.add_argument(
        "--smooth-resolution",
        type=float,
        default=None,
        help="smoothing length of the global shape, metres (default: 8 s)",
    )
    b.add_argument("--iterations", type=int, default=8, help="maximum outer iterations (default 8)")
    b.add_argument("--integration", choices=["multigrid", "jacobi"], default="multigrid")
    b.add_argument("--device", default=None, help="Warp device (default: Warp's default)")
    b.add_argument("--out", required=True, help="L-map file to write")
    b.add_argument("--json", action="store_true", help="print the iteration history as JSON")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=_build)

    s = lsub.add_parser("score", help="errors of an L-map against the scene's truth")
    s.add_argument("file", help="L-map file")
    s.add_argument("--scene", required=True, help="USD scene with the truth body mesh")
    s.add_argument("--json", action="store_true", help="JSON output")
    s.set_defaults(func=_score)

    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def parse_vector(text: str, *, name: str) -> np.ndarray:
    """``"X,Y,Z"`` -> (3,) float64; raises ``SpcwarpError`` naming the option on bad input."""
    try:
        vals = [float(v) for v in text.replace(" ", "").split(",")]
    except ValueError:
        raise SpcwarpError(f"{name}: expected three numbers X,Y,Z, got {text!r}") from None
    if len(vals) != 3 or not all(np.isfinite(vals)):
        raise SpcwarpError(f"{name}: expected three finite numbers X,Y,Z, got {text!r}")
    return np.array(vals, dtype=np.float64)


def _build(args: argparse.Namespace) -> int:
    from spcwarp.lmap.mapping import MappingSettings, build_lmap_from_campaign

    center = parse_vector(args.center, name="--center")
    if args.scale is not None and not args.scale > 0:
        raise SpcwarpError(f"--scale must be positive metres per pixel (got {args.scale})")
    if args.half_size < 2:
        raise SpcwarpError(f"--half-size must be >= 2 (got {args.half_size})")
    if args.smooth_resolution is not None and not args.smooth_resolution > 0:
        raise SpcwarpError(f"--smooth-resolution must be positive metres (got {args.smooth_resolution})")
    if args.iterations < 1:
        raise SpcwarpError(f"--iterations must be >= 1 (got {args.iterations})")
    settings = MappingSettings(
        max_iterations=args.iterations,
        integration=args.integration,
        constraint_sigma=args.constraint_sigma,
    )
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
    )
    lmap.save(args.out)
    summary = {"out": str(args.out), **info, "history": history.to_dict()}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        last = history.iterations[-1]
        print(
            f"wrote {args.out}: {2 * args.half_size + 1}^2 pixels at {info['scale_m']:.4g} m, "
            f"{len(history.selected)} images, {len(history.iterations)} iterations "
            f"({'converged' if history.converged else 'not converged'}), residual {last.residual_rms:.3g} sigma, "
            f"constraint smoothed to {info['smooth_resolution_m']:.4g} m",
            file=sys.stdout,
        )
    return 0


def _score(args: argparse.Namespace) -> int:
    from spcwarp.io.usd import read_scene
    from spcwarp.lmap.grid import LMap
    from spcwarp.lmap.truth import score_lmap

    lmap = LMap.load(args.file)
    scene = read_scene(args.scene)
    score = score_lmap(lmap, scene.body).to_dict()
    if args.json:
        print(json.dumps(score, indent=2))
    else:
        print(
            f"{args.file}: height RMS {score['height_rms_gsd']:.3f} s ({score['height_rms_m']:.4g} m), "
            f"albedo RMS {100 * score['albedo_rms']:.2f} %, valid {100 * score['valid_fraction']:.1f} %"
        )
    return 0
