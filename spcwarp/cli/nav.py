"""``spcwarp nav``: navigation from a project's landmarks: ``solve`` (position and pointing of new images),
``score`` (against the images' truth, with figures) and ``fit`` (GM and initial state from the
trajectory). Methods and file layout: ``docs/navigation.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from spcwarp.cli.common import add_device, add_group, add_json, add_overwrite, print_json
from spcwarp.core.atomic import output_directory, output_file
from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.core.validate import add_option
from spcwarp.navigation.fit import FitSettings
from spcwarp.navigation.solve import NAV_FORMAT, NavSettings

FIGURES_FORMAT = "spcwarp-nav-figures"
"""``format`` of the ``summary.json`` that marks a ``nav score --figures`` folder."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``nav solve``, ``nav score`` and ``nav fit``."""
    ns = add_group(sub, "nav", "navigation from a project's landmarks: solve new images, score, fit GM")
    s = ns.add_parser(
        "solve",
        help="position and pointing of new images from the project's fixed landmarks (Eq. 6)",
        description="Register the project's landmark maps in each image of --images and solve the "
        "image's position and pointing (landmarks, shape and rotation fixed). Images keeping fewer "
        "than --min-landmarks landmarks are flagged and keep their nominal state.",
    )
    s.add_argument("work", help="SPC project folder (spcwarp project)")
    s.add_argument(
        "--images", required=True, help="folder of the new images (sidecars with nominal geometry)"
    )
    s.add_argument("--out", required=True, help="navigation file to write (JSON)")
    add_overwrite(s)
    add_option(s, NavSettings, "min_landmarks", metavar="N")
    add_option(s, NavSettings, "passes", metavar="N")
    add_option(s, NavSettings, "first_search_radius", metavar="R")
    s.add_argument(
        "--dynamics",
        action="store_true",
        help="tie the solved images in time: a ballistic arc in the shape's gravity (GM fitted) through "
        "their positions becomes their position prior, and they are solved again",
    )
    add_option(s, NavSettings, "icq_q", metavar="Q")
    add_device(s)
    add_json(s, "print the navigation records as JSON")
    s.set_defaults(func=_solve)

    c = ns.add_parser(
        "score",
        help="score a navigation file against the images' truth",
        description="Position, pointing and LIDAR scores of a navigation file against the sidecars' "
        "truth (synthetic campaigns); optionally figures of the trajectory and the ranges.",
    )
    c.add_argument("nav", help="navigation file (spcwarp nav solve)")
    c.add_argument("--images", required=True, help="the images folder the file was solved from")
    c.add_argument("--figures", help="folder for the figures (trajectory.png, ranges.png)")
    add_overwrite(c, "an existing --figures folder")
    add_json(c, "machine-readable output")
    c.set_defaults(func=_score)

    f = ns.add_parser(
        "fit",
        help="fit GM and the initial state to the image-derived trajectory",
        description="Fit the initial state and GM of a ballistic arc in the gravity of the project's "
        "shape (cell model, with the project's rotation) to the solved positions of a navigation file.",
    )
    f.add_argument("work", help="SPC project folder (its shape and rotation)")
    f.add_argument("nav", help="navigation file (spcwarp nav solve)")
    add_option(f, FitSettings, "icq_q", metavar="Q")
    add_json(f, "machine-readable output")
    f.set_defaults(func=_fit)


def read_nav(path: str) -> dict:
    """The content of a navigation file; InputFileError naming it when it is not one."""
    from spcwarp.io.jsonfile import read_json_object

    p = Path(path)
    if not p.is_file():
        raise InputFileError(str(p), "no such navigation file (spcwarp nav solve writes one)")
    d = read_json_object(p)
    if d is None or d.get("format") != NAV_FORMAT or not isinstance(d.get("images"), list):
        raise InputFileError(str(p), f"not a navigation file (field 'format' != {NAV_FORMAT!r})")
    return d


def _solve(args: argparse.Namespace) -> int:
    from spcwarp.io.images import read_campaign, read_campaign_rotation
    from spcwarp.io.jsonfile import write_json
    from spcwarp.navigation.solve import load_mapped_body, navigate

    settings = NavSettings(
        min_landmarks=args.min_landmarks,
        passes=args.passes,
        first_search_radius=args.first_search_radius,
        dynamics=args.dynamics,
        icq_q=args.icq_q,
    )
    images_dir = Path(args.images)
    if not images_dir.is_dir():
        raise InputFileError(str(images_dir), "no such images folder (--images)")
    with output_file(args.out, inputs=[args.work, args.images], overwrite=args.overwrite) as tmp:
        body = load_mapped_body(args.work)
        images = read_campaign(images_dir)
        if not images:
            raise InputFileError(str(images_dir), "no images with sidecars (--images)")
        records = navigate(
            images,
            body,
            nominal_rotation=read_campaign_rotation(images_dir),
            settings=settings,
            device=args.device,
        )
        doc = {
            "format": NAV_FORMAT,
            "work": str(Path(args.work).absolute()),
            "images_dir": str(images_dir.absolute()),
            "rotation": None if body.rotation is None else body.rotation.to_dict(),
            "n_landmarks": len(body.lmaps),
            "settings": {
                "min_landmarks": settings.min_landmarks,
                "passes": settings.passes,
                "first_search_radius": settings.first_search_radius,
                "dynamics": settings.dynamics,
                "icq_q": settings.icq_q,
            },
            "images": records,
        }
        write_json(tmp, doc, indent=1)
    if args.json:
        print_json(records)
        return 0
    solved = [r for r in records if r["solved"]]
    print(f"{args.out}: {len(solved)} of {len(records)} images solved from {len(body.lmaps)} landmarks")
    print(
        f"  {'name':<16} {'time_s':>10} {'lm':>3} {'rms_px':>7} {'sigma_m':>8} {'lidar_m':>9} {'pred_m':>9}"
    )
    for r in records:
        if not r["solved"]:
            print(
                f"  {r['name']:<16} {r['time_s']:>10.1f} {r['n_landmarks']:>3}  flagged: {', '.join(r['flags'])}"
            )
            continue
        lidar = "-" if r["lidar_range_m"] is None else f"{r['lidar_range_m']:.2f}"
        pred = "-" if r["predicted_range_m"] is None else f"{r['predicted_range_m']:.2f}"
        print(
            f"  {r['name']:<16} {r['time_s']:>10.1f} {r['n_landmarks']:>3} {r['residual_rms_px']:>7.3f} "
            f"{r['sigma_position_m']:>8.3f} {lidar:>9} {pred:>9}"
        )
    return 0


_SCORE_KEYS = (
    "position_rms_m",
    "position_rms_frac",
    "pointing_rms_px",
    "lidar_rms_m",
    "n_solved",
    "n_flagged",
)


def _score(args: argparse.Namespace) -> int:
    from spcwarp.io.jsonfile import write_json
    from spcwarp.navigation.score import score_navigation

    nav = read_nav(args.nav)
    if args.figures is not None:
        with output_directory(
            args.figures,
            kind=FIGURES_FORMAT,
            marker="summary.json",
            inputs=[args.nav, args.images],
            overwrite=args.overwrite,
        ) as tmp:
            scores = score_navigation(nav, args.images)
            from spcwarp.viz.navigation import ranges_figure, trajectory_figure

            trajectory_figure(tmp / "trajectory.png", nav, scores)
            ranges_figure(tmp / "ranges.png", nav, scores)
            write_json(tmp / "summary.json", {"format": FIGURES_FORMAT, **scores})
    else:
        scores = score_navigation(nav, args.images)
    if args.json:
        print_json(scores)
        return 0
    for key in _SCORE_KEYS:
        v = scores[key]
        print(f"{key:<20} {'-' if v is None else (f'{v:.6g}' if isinstance(v, float) else v)}")
    return 0


def _fit(args: argparse.Namespace) -> int:
    from spcwarp.navigation.fit import fit_trajectory, unit_field
    from spcwarp.navigation.solve import load_mapped_body

    settings = FitSettings(icq_q=args.icq_q)
    nav = read_nav(args.nav)
    recs = [r for r in nav["images"] if r.get("solved") and r.get("covariance") is not None]
    if len(recs) < 3:
        raise SpcwarpError(f"{args.nav}: {len(recs)} solved images; the gravity fit needs at least 3")
    recs.sort(key=lambda r: r["time_s"])
    body = load_mapped_body(args.work)
    field = unit_field(body.shape, q=settings.icq_q)
    cov = np.array([np.asarray(r["covariance"], dtype=np.float64)[:3, :3] for r in recs])
    out = fit_trajectory(
        np.array([r["time_s"] for r in recs], dtype=np.float64),
        np.array([r["position_m"] for r in recs], dtype=np.float64),
        cov,
        field,
        body.rotation,
        settings=settings,
    )
    out["images"] = [r["name"] for r in recs]
    if args.json:
        print_json(out)
        return 0
    print(
        f"GM {out['gm_m3_s2']:.6g} +- {out['gm_sigma_m3_s2']:.2g} m^3/s^2, density {out['density_kg_m3']:.1f} "
        f"+- {out['density_sigma_kg_m3']:.1f} kg/m^3 (GTM volume {out['volume_m3']:.6g} m^3)"
    )
    print(
        f"{out['n_images']} positions, residual RMS {out['residual_rms_m']:.3f} m, chi2/dof {out['chi2']:.2f}/{out['dof']}"
    )
    return 0
