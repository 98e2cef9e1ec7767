"""``spcwarp project``: the SPC project folder (init, tile, iterate, status, score)."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

from spcwarp.cli.common import add_device, add_group, add_json, print_json
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.validate import add_option
from spcwarp.lmap.extract import SelectionSettings
from spcwarp.project.spc import IterateSettings
from spcwarp.project.tile import TileSettings


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``project init|tile|iterate|status|score``."""
    ps = add_group(
        sub, "project", "SPC projects: landmarks, registration and geometry from nominal navigation"
    )

    p = ps.add_parser("init", help="create a project folder from a campaign and a starting shape")
    p.add_argument("work", metavar="WORK", help="a new project folder")
    p.add_argument("--images", required=True, metavar="DIR", help="campaign folder (images with sidecars)")
    p.add_argument("--shape", required=True, metavar="START", help="starting shape: ICQ model or a mesh")
    p.add_argument("--unit", choices=("m", "km"), default="m", help="unit of the shape file (default m)")
    add_json(p)
    p.set_defaults(func=_init)

    p = ps.add_parser("tile", help="seed overlapping landmark maps over the surface the images see")
    p.add_argument("work", metavar="WORK")
    add_option(p, TileSettings, "scale", metavar="S", default=None, required=True)
    add_option(p, TileSettings, "half_size", metavar="Q")
    add_option(p, TileSettings, "overlap", metavar="F")
    add_option(p, TileSettings, "max_maps", metavar="N")
    p.add_argument(
        "--add",
        action="store_true",
        help="add landmarks between the existing ones (a denser lattice on the current shape, usually with "
        "a larger --overlap); once per finished round",
    )
    p.add_argument(
        "--min-distance",
        type=float,
        metavar="D",
        default=None,
        help="with --add: no new map within D metres of an existing landmark (default half the new spacing)",
    )
    add_device(p)
    add_json(p)
    p.set_defaults(func=_tile)

    p = ps.add_parser("iterate", help="rounds of maps, registration, geometry solve and updates")
    p.add_argument("work", metavar="WORK")
    add_option(p, IterateSettings, "rounds", metavar="N")
    add_option(p, IterateSettings, "map_iterations", metavar="N")
    add_option(p, IterateSettings, "folds", metavar="K")
    add_option(p, IterateSettings, "group_size", metavar="G")
    add_option(p, IterateSettings, "update_step", metavar="F")
    sel = SelectionSettings()
    p.add_argument(
        "--max-emission",
        type=float,
        metavar="DEG",
        help="images used for a map (building and registration) see it at most this far from its normal; "
        f"valid (0, 90] (default {sel.max_emission_deg:g}); lower it on closed bodies (docs/method.md section 6)",
    )
    p.add_argument(
        "--register-max-emission",
        type=float,
        metavar="DEG",
        help="register the maps also in images up to this emission (default: the building limit, "
        "--max-emission); valid (0, 90]",
    )
    p.add_argument(
        "--max-incidence",
        type=float,
        metavar="DEG",
        help=f"the Sun at most this far from a map's normal; valid (0, 90] (default {sel.max_incidence_deg:g})",
    )
    p.add_argument(
        "--fill-unsolved",
        type=int,
        metavar="R",
        help="unsolved map pixels take the mean slope of the solved ones within R pixels, 0 keeps the "
        f"slopes of the current heights; 0..8 (default {IterateSettings().mapping.fill_unsolved})",
    )
    p.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="who runs the per-landmark work: local (this process, default) or ray (actors, docs/scale-out.md)",
    )
    p.add_argument(
        "--address", metavar="ADDR", help="ray: join this running cluster (default: start a local one)"
    )
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="ray: actors (default: one per GPU Ray sees; 2 CPU workers without GPUs)",
    )
    add_device(p)
    add_json(p)
    p.set_defaults(func=_iterate)

    p = ps.add_parser("status", help="counts and the last round of a project")
    p.add_argument("work", metavar="WORK")
    add_json(p)
    p.set_defaults(func=_status)

    p = ps.add_parser("score", help="score the solution against the synthetic truth of its scene")
    p.add_argument("work", metavar="WORK")
    p.add_argument("--scene", required=True, metavar="SCENE", help="the scene the campaign was rendered from")
    p.add_argument("--figures", metavar="DIR", help="write figures (residuals, landmarks, convergence) here")
    add_device(p)
    add_json(p)
    p.set_defaults(func=_score)


def _init(args: argparse.Namespace) -> int:
    from spcwarp.project.work import init_project

    st = init_project(args.work, args.images, args.shape, unit=args.unit)
    if args.json:
        print_json(st)
    else:
        print(f"project {st['work']}: {st.get('images', 0)} images")
    return 0


def _tile(args: argparse.Namespace) -> int:
    from spcwarp.project.work import add_tiles, tile_project

    kw = {
        k: getattr(args, k)
        for k in ("scale", "half_size", "overlap", "max_maps")
        if getattr(args, k) is not None
    }
    if args.add:
        if args.min_distance is not None and not (
            math.isfinite(args.min_distance) and args.min_distance >= 0
        ):
            raise SpcwarpError(f"--min-distance: must be a number >= 0, got {args.min_distance}")
        out = add_tiles(args.work, TileSettings(**kw), min_distance=args.min_distance, device=args.device)
        if args.json:
            print_json(out)
        elif out["created"]:
            print(f"{out['added']} landmarks added after round {out['round']} ({out['landmarks']} in all)")
        else:
            print(f"landmarks already added after round {out['round']} ({out['landmarks']} in all)")
        return 0
    if args.min_distance is not None:
        raise SpcwarpError("--min-distance: only with --add")
    out = tile_project(args.work, TileSettings(**kw), device=args.device)
    for w in out.get("warnings", []):
        print(f"spcwarp: warning: {w}", file=sys.stderr)
    if args.json:
        print_json(out)
    else:
        word = "seeded" if out["created"] else "already seeded"
        print(f"{out['landmarks']} landmarks {word}")
    return 0


def _line(s: dict) -> str:
    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    return (
        f"round {s['round']}: {s['maps']} maps, {s['accepted']}/{s['pairs']} registrations, "
        f"{s['rejected']} rejected, residual {f(s.get('rms_px'), '.3f')} px, cameras moved "
        f"{f(s.get('camera_shift_px'), '.3f')} px, landmarks moved {f(s.get('landmark_shift_m'), '.3f')} m"
    )


def _iterate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from spcwarp.project.executor import make_executor
    from spcwarp.project.work import check_project, iterate_project

    keys = ("rounds", "map_iterations", "folds", "group_size", "update_step")
    kw = {k: getattr(args, k) for k in keys if getattr(args, k) is not None}
    limits = {}
    for opt, key in (("max_emission", "max_emission_deg"), ("max_incidence", "max_incidence_deg")):
        v = getattr(args, opt)
        if v is not None:
            if not (math.isfinite(v) and 0 < v <= 90):
                raise SpcwarpError(f"--{opt.replace('_', '-')}: must be in (0, 90] degrees, got {v:g}")
            limits[key] = v
    reg_emission = args.register_max_emission
    if reg_emission is not None and not (math.isfinite(reg_emission) and 0 < reg_emission <= 90):
        raise SpcwarpError(f"--register-max-emission: must be in (0, 90] degrees, got {reg_emission:g}")
    sel = dataclasses.replace(SelectionSettings(), **limits)
    mapping = {}
    if limits:  # one selection for building the maps and (unless said) for registering them
        kw["selection"] = sel
        mapping["selection"] = sel
    if args.fill_unsolved is not None:
        mapping["fill_unsolved"] = args.fill_unsolved
    if mapping:
        kw["mapping"] = dataclasses.replace(IterateSettings().mapping, **mapping)
    if reg_emission is not None:
        kw["register_selection"] = dataclasses.replace(sel, max_emission_deg=reg_emission)
    settings = IterateSettings(**kw)
    check_project(args.work).close()  # bad input is reported before a cluster starts
    bar = tqdm(
        total=settings.rounds, desc="rounds", unit="round", disable=args.json or not sys.stderr.isatty()
    )

    def progress(summary: dict) -> None:
        bar.update(1)
        if not args.json:
            bar.write(_line(summary))

    try:
        with make_executor(
            args.executor, device=args.device, address=args.address, workers=args.workers
        ) as executor:
            out = iterate_project(
                args.work, settings, device=args.device, progress=progress, executor=executor
            )
    finally:
        bar.close()
    if args.json:
        print_json(out)
    return 0


def _status(args: argparse.Namespace) -> int:
    from spcwarp.project.work import project_status

    st = project_status(args.work)
    if args.json:
        print_json(st)
    else:
        for k, v in st.items():
            print(f"{k}: {v}")
    return 0


def _score(args: argparse.Namespace) -> int:
    from spcwarp.project.work import score_project

    sc = score_project(args.work, args.scene, device=args.device, figures=args.figures)
    if args.json:
        print_json(sc)
    else:
        for k, v in sc.items():
            print(f"{k}: {v}")
    return 0
