"""``spcwarp gtm``: the global topography model of an SPC project (``build``, Eq. 12) and its maps
(``maps``: slope and gravity figures, stereo pair and anaglyph).

``build`` reads the project's current L-maps and its current model (the newest GTM stored in
``WORK/gtm/``, else the starting shape), runs the densify chain up to ``--q`` and writes the GTM to
``--out`` (ICQ, or OBJ/PLY by suffix) in ``--unit``; ``--store`` also keeps it in ``WORK/gtm/`` (metres)
so that the project loop can take it as the shape of its next round. Method: docs/gtm.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from spcwarp.cli.common import (
    add_device,
    add_group,
    add_json,
    add_overwrite,
    add_unit,
    check_positive,
    print_json,
    user_paths,
    vector,
)
from spcwarp.core.validate import add_option
from spcwarp.gtm.build import GTMSettings


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``gtm`` command group (``build``, ``score``, ``maps``)."""
    gsub = add_group(sub, "gtm", "global topography model (GTM, ICQ) from a project's L-maps, and its maps")
    b = gsub.add_parser(
        "build",
        help="build the GTM of a project from its L-maps (Eq. 12) along the densify chain to --q",
        description=(
            "Every ICQ vector moves along the current model's normal to the sigma-weighted height of the "
            "L-maps that cover it, the vectors are redistributed evenly over each face, and the chain "
            "q0 -> 2 q0 -> ... -> Q samples the maps again at every stage. Cells no map covers keep the "
            "previous model and are counted as uncovered."
        ),
    )
    b.add_argument("work", help="SPC project folder")
    b.add_argument("--q", type=int, required=True, help="ICQ resolution of the GTM (1..1024)")
    b.add_argument("--out", required=True, help="GTM file: .icq, or .obj / .ply (new, or --overwrite)")
    add_unit(b, "the written GTM")
    add_option(b, GTMSettings, "start_q")
    add_option(b, GTMSettings, "passes")
    add_option(b, GTMSettings, "max_offset")
    b.add_argument(
        "--store",
        action="store_true",
        help="also keep the GTM in WORK/gtm/ (metres), where the project loop takes its next shape from",
    )
    add_overwrite(b)
    add_json(b, "print the stages as JSON")
    add_device(b)
    b.set_defaults(func=_build)

    sc = gsub.add_parser(
        "score",
        help="score a GTM against the true body of a synthetic scene (radial RMS, volume, seams)",
        description=(
            "Radial error of every distinct ICQ vector against the outermost surface of the scene's true "
            "body along its direction, volume against the truth resampled at the same q, and the count "
            "of distinct vectors (6 q^2 + 2 when the seams agree). With --work the GTM is first carried "
            "by the similarity that project score fits from the estimated to the true landmarks (the "
            "gauge of the project's body frame), and --scale defaults to the project's map scale."
        ),
    )
    sc.add_argument("model", help="GTM: ICQ file")
    add_unit(sc, "MODEL")
    sc.add_argument("--scene", required=True, help="the synthetic scene (USD) whose body is the truth")
    sc.add_argument("--work", default=None, help="SPC project the GTM was built from (removes its gauge)")
    sc.add_argument(
        "--scale", type=float, default=None, help="L-map scale, metres (radial RMS in map pixels)"
    )
    add_json(sc, "print the scores as JSON")
    add_device(sc)
    sc.set_defaults(func=_score)

    m = gsub.add_parser(
        "maps", help="slope and gravity maps, stereo pair and anaglyph of a GTM (PNG figures)"
    )
    m.add_argument("model", help="GTM: ICQ file")
    add_unit(m, "MODEL")
    m.add_argument("--density", type=float, required=True, help="bulk density, kg/m^3")
    m.add_argument("--spin-period", type=float, default=None, help="rotation period, hours (default none)")
    m.add_argument(
        "--spin-axis", type=vector(3, name="--spin-axis", nonzero=True), default=(0.0, 0.0, 1.0),
        metavar="X,Y,Z", help="spin axis, body frame (default 0,0,1)",
    )  # fmt: skip
    m.add_argument("--stereo", action="store_true", help="also render left.png, right.png and anaglyph.png")
    m.add_argument(
        "--out", required=True, help="output folder (new, or an earlier gtm maps output with --overwrite)"
    )
    add_overwrite(m, "an earlier gtm maps output")
    add_device(m)
    m.set_defaults(func=_maps)


def _write_model(path: Path, model) -> None:
    from spcwarp.io.icq import write_icq
    from spcwarp.io.mesh import is_mesh_path, write_mesh

    if is_mesh_path(path):
        write_mesh(model, path)
    else:
        write_icq(model, path)


def _build(args: argparse.Namespace) -> int:
    from spcwarp.core.atomic import output_file
    from spcwarp.core.errors import SpcwarpError
    from spcwarp.gtm.work import build_project_gtm, store_gtm

    settings = GTMSettings(start_q=args.start_q, passes=args.passes, max_offset=args.max_offset)
    out = Path(args.out)
    if out.suffix.lower() not in (".icq", ".obj", ".ply"):
        raise SpcwarpError(f"{args.out}: --out must end in .icq, .obj or .ply")
    with user_paths(args.out), output_file(args.out, overwrite=args.overwrite) as tmp:
        res, last = build_project_gtm(args.work, q=args.q, settings=settings, device=args.device)
        _write_model(tmp, res.model.in_unit(args.unit))
    stored = str(store_gtm(args.work, res.model, last)) if args.store else None
    summary = {
        "out": str(args.out),
        "unit": args.unit,
        "q": res.model.q,
        "vectors": res.model.n_vertices,
        "uncovered_labels": int(res.uncovered.sum()),
        "covered_fraction": res.covered_fraction,
        "stored": stored,
        "round": last,
        "stages": [vars(s) for s in res.stages],
    }
    if args.json:
        print_json(summary)
    else:
        chain = " -> ".join(str(s.q) for s in res.stages)
        last_stage = res.stages[-1]
        print(
            f"wrote {args.out}: GTM q = {res.model.q} ({res.model.n_vertices} vectors, {args.unit}), chain {chain}; "
            f"{100 * res.covered_fraction:.1f} % covered by L-maps ({int(res.uncovered.sum())} labels kept from the "
            f"previous model); last stage moved RMS {last_stage.rms_offset_m:.3g} m, maps disagree RMS "
            f"{last_stage.rms_spread_m:.3g} m" + (f"; stored {stored}" if stored else ""),
            file=sys.stdout,
        )
    return 0


def _score(args: argparse.Namespace) -> int:
    import math

    from spcwarp.core.errors import InputFileError, SpcwarpError
    from spcwarp.core.mesh import TriangleMesh
    from spcwarp.gtm.score import score_gtm
    from spcwarp.io.icq import read_icq
    from spcwarp.io.usd import read_scene

    if args.scale is not None and not (math.isfinite(args.scale) and args.scale > 0):
        raise SpcwarpError(f"--scale: must be a positive number of metres, got {args.scale!r}")
    model = read_icq(args.model, unit=args.unit)
    body = read_scene(args.scene).body
    r_model = float(np.median(np.linalg.norm(model.in_unit("m").vectors.reshape(-1, 3), axis=1)))
    r_body = float(np.median(np.linalg.norm(np.asarray(body.vertices, dtype=np.float64), axis=1)))
    if r_body > 0 and not 0.1 < r_model / r_body < 10.0:  # a km model read as m is 1000 times off
        raise InputFileError(
            str(args.model),
            f"its median radius, read as --unit {args.unit}, is {r_model:.4g} m, {r_model / r_body:.4g} times "
            f"that of the scene's body ({r_body:.4g} m): is --unit right?",
        )
    similarity, scale = None, args.scale
    if args.work:
        from spcwarp.gtm.work import project_lmaps
        from spcwarp.project.work import score_project

        sim = score_project(args.work, args.scene, device=args.device)["similarity"]
        similarity = (sim["scale"], np.asarray(sim["rotation"]), np.asarray(sim["translation_m"]))
        if scale is None:
            scale = float(np.median([lm.scale for lm in project_lmaps(args.work)[0]]))
    res = score_gtm(
        model, TriangleMesh(body.vertices, body.triangles), similarity=similarity, scale=scale,
        device=args.device,
    )  # fmt: skip
    out = dict(res.to_dict(), model=str(args.model), scene=str(args.scene), work=args.work, scale_m=scale)
    if args.work:
        out["similarity"] = {"scale": similarity[0], "translation_m": similarity[2].tolist()}
    if args.json:
        print_json(out)
    else:
        per = "" if scale is None else f" ({res.radial_rms_over_scale:.3g} of the {scale:g} m map scale)"
        print(
            f"{args.model}: q = {res.q}, radial RMS {res.radial_rms_m:.4g} m{per}, mean {res.radial_mean_m:+.3g} m, "
            f"|error| p50 / p90 / p99 {res.radial_abs_p50_m:.3g} / {res.radial_abs_p90_m:.3g} / "
            f"{res.radial_abs_p99_m:.3g} m; {100 * res.grazing_fraction:.1f} % of the directions graze the surface "
            f"(radial RMS {res.radial_rms_m_not_grazing or 0.0:.4g} m without them, normal RMS {res.normal_rms_m:.4g} m); volume {100 * res.volume_rel_error:+.3f} % against the truth at "
            f"q = {res.q}; {res.vectors_distinct} distinct vectors of {res.vectors_expected}"
            + ("" if res.seams_ok else " (seams disagree)")
            + (f"; {res.missed} directions miss the truth" if res.missed else ""),
            file=sys.stdout,
        )
    return 0


def _maps(args: argparse.Namespace) -> int:
    from spcwarp.core.atomic import output_directory
    from spcwarp.gtm.products import gtm_surface
    from spcwarp.io.icq import read_icq
    from spcwarp.io.jsonfile import write_json
    from spcwarp.viz.products import gtm_figures

    check_positive(args.density, "--density", "kg/m^3")
    check_positive(args.spin_period, "--spin-period", "hours")
    expect = ["summary.json", "slope.png", "potential.png"] + (
        ["left.png", "right.png", "anaglyph.png"] if args.stereo else []
    )
    with (
        user_paths(args.out),
        output_directory(
            args.out, kind="spcwarp-gtm-maps", marker="summary.json", inputs=[args.model],
            overwrite=args.overwrite, expect=expect,
        ) as tmp,
    ):  # fmt: skip
        model = read_icq(args.model, unit=args.unit)
        surf = gtm_surface(
            model, density=args.density, spin_period_h=args.spin_period,
            spin_axis=np.asarray(args.spin_axis, dtype=np.float64), device=args.device,
        )  # fmt: skip
        files = gtm_figures(tmp, surf, title=f"{Path(args.model).name}: ")
        if args.stereo:
            from spcwarp.viz.stereo import stereo_figures

            files += stereo_figures(tmp, model, device=args.device)
        summ = {"format": "spcwarp-gtm-maps", "model": str(args.model), "q": model.q, **surf.summary()}
        write_json(tmp / "summary.json", summ)
    print(f"{args.out}: {', '.join(files + ['summary.json'])}; slope {summ['slope_deg']['min']:.3g} .. "
          f"{summ['slope_deg']['max']:.3g} deg")  # fmt: skip
    return 0
