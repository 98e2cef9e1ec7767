"""``spcwarp spc``: Gaskell SPC working files (info, import, export); docs/spc-files.md."""

from __future__ import annotations

import argparse

from spcwarp.cli.common import add_group, add_json, add_overwrite, print_json, user_paths


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``spc info|import|export``."""
    ps = add_group(sub, "spc", "SPC working files: SUM, NOM, LMK and MAP files, SPC folders in and out")

    p = ps.add_parser("info", help="what one SUM, NOM, LMK or MAP file holds (in the file's units)")
    p.add_argument("file", metavar="FILE", help="a .SUM, .NOM, .LMK or .MAP file")
    add_json(p)
    p.set_defaults(func=_info)

    p = ps.add_parser("import", help="make a project folder from an SPC folder (images optional)")
    p.add_argument(
        "spcdir", metavar="SPCDIR", help="SPC folder: SUMFILES/, NOMINALS/, LMKFILES/, MAPFILES/, ..."
    )
    p.add_argument("work", metavar="WORK", help="the new project folder")
    p.add_argument(
        "--images", metavar="DIR", help="campaign folder with the images (spcwarp images with sidecars)"
    )
    add_overwrite(p, "an earlier import at WORK")
    add_json(p)
    p.set_defaults(func=_import)

    p = ps.add_parser("export", help="write a project's current state as an SPC folder")
    p.add_argument("work", metavar="WORK", help="a project folder")
    p.add_argument("spcdir", metavar="SPCDIR", help="the SPC folder to write")
    add_overwrite(p, "an earlier export at SPCDIR")
    add_json(p)
    p.set_defaults(func=_export)


def _summary(value) -> str:
    if isinstance(value, list) and value and isinstance(value[0], list) and len(value) > 6:
        inner = len(value[0])
        return f"{len(value)} x {inner} values" if not isinstance(value[0][0], str) else f"{len(value)} rows"
    if isinstance(value, list) and len(value) > 6:
        return f"{len(value)} rows"
    return str(value)


def _info(args: argparse.Namespace) -> int:
    from spcwarp.io.spc import spc_info

    info = spc_info(args.file)
    if args.json:
        print_json(info)
    else:
        for key, value in info.items():
            print(f"{key}: {_summary(value)}")
    return 0


def _import(args: argparse.Namespace) -> int:
    from spcwarp.project.spcfiles import import_spc

    with user_paths(args.work):
        out = import_spc(args.spcdir, args.work, images=args.images, overwrite=args.overwrite)
    if args.json:
        print_json(out)
    else:
        print(
            f"project {out['work']}: {out['images']} images, {out['landmarks']} landmarks, "
            f"{out['observations']} observations" + (", shape" if out["shape"] else "")
        )
    return 0


def _export(args: argparse.Namespace) -> int:
    from spcwarp.project.spcfiles import export_spc

    with user_paths(args.spcdir):
        out = export_spc(args.work, args.spcdir, overwrite=args.overwrite)
    if args.json:
        print_json(out)
    else:
        print(
            f"wrote {out['spcdir']}: {out['images']} SUMFILEs, {out['landmarks']} landmarks "
            f"({out['maps_kept']} maps as imported, {out['maps_written']} from their L-maps)"
        )
    return 0
