"""``spcwarp dataset``: synthetic image datasets (``dataset make``) and what a dataset holds (``dataset info``)."""

from __future__ import annotations

import argparse
import sys

from spcwarp.cli.common import (
    add_choice,
    add_device,
    add_group,
    add_json,
    add_overwrite,
    add_switch,
    add_vector,
    print_json,
)
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.photometry import MODELS
from spcwarp.core.validate import add_option, field_info
from spcwarp.dataset.make import FORMATS, DatasetSettings, make_dataset, partial_directory
from spcwarp.render.raycast import DISK_TRUTH_LAYERS, RenderSettings
from spcwarp.scene.generate import KINDS

BATCH = 8
"""Default ``--batch``: views per device batch."""

QUEUE = 16
"""Default ``--queue``: rendered views waiting for the writers at most."""

WRITERS = 4
"""Default ``--writers``: writer threads."""

_RANGES = [
    ("rubble_length_m", "--rubble-length", "rubble-pile length, metres"),
    ("elongated_length_m", "--elongated-length", "elongated body length, metres"),
    ("terrain_side_m", "--terrain-side", "terrain patch side, metres"),
    ("boulders", "--boulders", "boulders of a rubble pile"),
    ("craters", "--craters", "craters of an elongated body or terrain patch"),
    ("albedo_variation", "--albedo-variation", "maximum relative albedo deviation"),
    ("incidence_deg", "--incidence", "Sun incidence at the view targets, degrees"),
    ("emission_deg", "--emission", "emission at the view targets, degrees"),
    ("fill", "--fill", "closed bodies: image fraction the body spans at the nearest range"),
    ("footprint", "--footprint", "terrain: patch fraction the image spans at the nearest range"),
    ("gain", "--gain", "sensor gain, DN"),
    ("background", "--background", "sensor background, DN"),
    ("read_noise", "--read-noise", "sensor read noise, DN rms"),
]
"""(DatasetSettings field, option, help) of the MIN,MAX options."""


def _names(text: str) -> tuple[str, ...]:
    return tuple(t.strip() for t in text.split(",") if t.strip())


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``dataset make`` and ``dataset info``."""
    ds = add_group(sub, "dataset", "synthetic image datasets: many bodies and views, with an index")
    m = ds.add_parser(
        "make",
        help="generate seeded bodies and render many views of each with truth layers",
        description="Draw --bodies bodies (kinds cycled; shape, albedo, photometric model and sensor "
        "drawn from the ranges below), write each body's USD stage once (DS/bodies/BODY/scene.usda) and "
        "render --views views of it with truth layers in device batches while writer threads encode "
        "the files. Writes DS/index.jsonl (one line per view) and DS/dataset.json (options, counts, code "
        "version, a SHA-256 per file) last. DS appears only when complete; an interrupted run leaves the "
        "hidden .DS.partial, which --resume finishes. The same options give byte-identical datasets "
        "(docs/datasets.md).",
    )
    m.add_argument("--out", required=True, metavar="DS", help="output dataset folder")
    kinds = ",".join(field_info(DatasetSettings, "kinds")[0])
    m.add_argument(
        "--kinds",
        type=_names,
        default=KINDS,
        metavar="K[,K...]",
        help=f"body kinds, cycled (default {kinds})",
    )
    add_option(m, DatasetSettings, "bodies", metavar="N")
    add_option(m, DatasetSettings, "views", metavar="M")
    add_option(m, DatasetSettings, "seed", metavar="S")
    add_vector(
        m,
        DatasetSettings,
        "image_size",
        "--image-size",
        (1, 2),
        what="W[xH]",
        separators=",x",
        pad=2,
        help="image width and height, pixels",
    )
    add_device(m)
    add_option(m, DatasetSettings, "subdivisions", metavar="L")
    add_option(m, DatasetSettings, "terrain_cells", metavar="N")
    for name, flag, text in _RANGES:
        add_vector(m, DatasetSettings, name, flag, (1, 2), what="MIN[,MAX]", pad=2, help=text)
    add_option(m, DatasetSettings, "range_spread")
    models = ",".join(field_info(DatasetSettings, "photometry")[0] or MODELS)
    m.add_argument(
        "--photometry",
        type=_names,
        default=tuple(MODELS),
        metavar="M[,M...]",
        help=f"photometric models, one drawn per body (default {models})",
    )
    add_option(m, DatasetSettings, "electrons_per_dn")
    add_option(m, DatasetSettings, "bit_depth")
    add_choice(m, DatasetSettings, "format", sorted(FORMATS), help="image format")
    add_option(m, RenderSettings, "samples", metavar="N")
    add_choice(m, RenderSettings, "shading", ["flat", "smooth"], help="shading normals")
    add_switch(m, RenderSettings, "noise", "--no-noise", help="expected DN (no shot or read noise)")
    add_switch(m, RenderSettings, "shadows", "--no-shadows", help="do not cast shadow rays")
    m.add_argument(
        "--layers",
        type=_names,
        default=DISK_TRUTH_LAYERS,
        metavar="L[,L...]",
        help=f"truth layers written per view (default {','.join(DISK_TRUTH_LAYERS)}; also face, coverage, "
        "shadow_code)",
    )
    m.add_argument("--batch", type=int, default=BATCH, help=f"views per device batch (default {BATCH})")
    m.add_argument(
        "--queue", type=int, default=QUEUE, help=f"views waiting for the writers at most (default {QUEUE})"
    )
    m.add_argument("--writers", type=int, default=WRITERS, help=f"writer threads (default {WRITERS})")
    m.add_argument(
        "--no-compress", dest="compress", action="store_false", help="write TIFF/EXR truth layers without zip"
    )
    m.add_argument("--resume", action="store_true", help="finish an interrupted run (same options)")
    add_overwrite(m, "an existing dataset folder (an earlier spcwarp dataset)")
    m.add_argument("--quiet", action="store_true", help="no progress bar, no summary line")
    add_json(m, "print the run summary as JSON")
    m.set_defaults(func=_make)

    i = ds.add_parser("info", help="summarise a dataset folder")
    i.add_argument("dataset", metavar="DS")
    add_json(i)
    i.set_defaults(func=_info)


def _make(args: argparse.Namespace) -> int:
    known = (*DISK_TRUTH_LAYERS, "coverage", "shadow_code", "face")
    unknown = [name for name in args.layers if name not in known]
    if unknown:
        raise SpcwarpError(
            f"--layers: unknown truth layer(s) {', '.join(unknown)}; known: {', '.join(known)}"
        )
    render = RenderSettings(
        samples=args.samples,
        shading=args.shading,
        shadows=args.shadows,
        noise=args.noise,
        truth_layers=args.layers,
    )
    settings = DatasetSettings(
        kinds=args.kinds,
        bodies=args.bodies,
        views=args.views,
        seed=args.seed,
        image_size=args.image_size,
        subdivisions=args.subdivisions,
        terrain_cells=args.terrain_cells,
        range_spread=args.range_spread,
        photometry=args.photometry,
        electrons_per_dn=args.electrons_per_dn,
        bit_depth=args.bit_depth,
        format=args.format,
        render=render,
        **{name: getattr(args, name) for name, _, _ in _RANGES},
    )
    try:
        report = make_dataset(
            args.out,
            settings,
            device=args.device,
            resume=args.resume,
            overwrite=args.overwrite,
            batch=args.batch,
            queue_depth=args.queue,
            writers=args.writers,
            compress=args.compress,
            progress=not (args.quiet or args.json),
        )
    except KeyboardInterrupt as exc:
        part = partial_directory(args.out)
        if part.is_dir() and not part.is_symlink():
            exc.note = f"finished views kept in {part} (rerun with --resume)"
        raise
    summary = {
        "dataset": str(report.path),
        "bodies": report.bodies,
        "views": report.views,
        "rendered": report.rendered,
        "seconds": report.seconds,
        "views_per_second": report.views_per_second,
        "device": report.device,
        **report.render.to_dict(),
        "encode_write_s": report.encode_write_s,
        "generate_s": report.generate_s,
    }
    if args.json:
        print_json(summary)
    elif not args.quiet:
        print(
            f"dataset {report.path}: {report.bodies} bodies, {report.views} views "
            f"({report.rendered} rendered, {report.views_per_second:.3g} views/s on {report.device})"
        )
    return 0


def _info(args: argparse.Namespace) -> int:
    from spcwarp.dataset.loader import open as open_dataset

    data = open_dataset(args.dataset, layers=())
    m = data.manifest
    info = {
        "dataset": str(data.root),
        "code_version": m.get("code_version"),
        "device": m.get("device"),
        "counts": m.get("counts"),
        "options": m.get("options"),
        "files": len(m.get("files", {})),
    }
    if args.json:
        print_json(info)
        return 0
    c = info["counts"] or {}
    kinds = ", ".join(f"{k} {n}" for k, n in (c.get("views_by_kind") or {}).items())
    sys.stdout.write(
        f"{data.root}: {c.get('bodies')} bodies, {c.get('views')} views ({kinds}); "
        f"{info['files']} files; made on {info['device']} by spcwarp {info['code_version']}\n"
    )
    return 0
