"""``spcwarp shape info`` and ``spcwarp shape convert``: ICQ models and triangle meshes (OBJ, PLY, STL, OFF).

A file whose suffix is .obj/.ply/.stl/.off is a triangle mesh; any other file is an ICQ file. Neither
format records a length unit: ``--unit`` states it, default km (the unit of published Gaskell ICQ
models and of most small-body meshes); every printed number is in that unit.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from spcwarp.cli.common import (
    add_device,
    add_group,
    add_json,
    add_overwrite,
    add_unit,
    print_json,
    user_paths,
    vector,
)
from spcwarp.core.atomic import output_file
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.shapemodel import UNITS, ShapeModel
from spcwarp.core.validate import add_option
from spcwarp.io.icq import read_icq, write_icq
from spcwarp.io.mesh import is_mesh_path, read_mesh, write_mesh
from spcwarp.shape.icq import ImportSettings, check_closed, import_mesh, recover_icq
from spcwarp.shape.properties import Properties, mesh_properties, properties


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``shape`` command group (``info``, ``convert``)."""
    ssub = add_group(sub, "shape", "ICQ shape models and triangle meshes: properties, conversion")
    pi = ssub.add_parser(
        "info", help="q, counts, volume, area, centre of mass, principal moments per unit mass"
    )
    pi.add_argument("file", help="ICQ file, or a closed triangle mesh (.obj .ply .stl .off)")
    add_unit(pi)
    add_json(pi)
    add_device(pi, help="Warp device for ICQ properties (default Warp's default device)")
    pi.set_defaults(func=_info)

    pc = ssub.add_parser(
        "convert",
        help="ICQ <-> OBJ/PLY/STL/OFF; --q resamples by radial ray casting",
    )
    pc.add_argument("input", help="ICQ file or closed triangle mesh")
    pc.add_argument(
        "output",
        help="output file: .obj/.ply/.stl/.off writes a triangle mesh, else ICQ (new, or --overwrite); "
        "never the input",
    )
    add_overwrite(pc, "an existing output file")
    add_option(pc, ImportSettings, "q", default=None)
    add_unit(pc, "the input")
    add_unit(pc, "the output", "--out-unit", default=None)
    pc.add_argument(
        "--center",
        type=vector(3, name="--center"),
        metavar="X,Y,Z",
        default=None,
        help="ray-casting centre for resampling, in --unit (default: volume centroid of a mesh, "
        "origin of an ICQ model)",
    )
    pc.add_argument(
        "--resample",
        action="store_true",
        help="ray-cast even when a mesh is an ICQ model written as triangles (by default such a mesh "
        "is relabelled exactly when --q is absent or equals its q)",
    )
    add_device(pc, help="Warp device for ray casting (default Warp's default device)")
    pc.set_defaults(func=_convert)


def _info(args: argparse.Namespace) -> int:
    path = args.file
    if is_mesh_path(path):
        mesh = read_mesh(path)
        check_closed(mesh, name=path)
        props = mesh_properties(mesh.vertices, mesh.faces, unit=args.unit)
        counts = {
            "q": None,
            "vertices": int(len(mesh.vertices)),
            "facets": int(len(mesh.faces)),
            "triangles": int(len(mesh.faces)),
        }
        fmt = "triangle mesh"
        seams = None
    else:
        model, report = read_icq(path, unit=args.unit, return_report=True)
        props = properties(model, device=args.device)
        counts = {
            "q": model.q,
            "vertices": model.n_vertices,
            "facets": model.n_facets,
            "triangles": model.n_triangles,
        }
        fmt = "ICQ"
        seams = report
        if not report.ok:
            print(f"spcwarp: warning: {path}: {report.summary()}", file=sys.stderr)
    if args.json:
        out = {"file": str(path), "format": fmt, **counts, **props.to_dict()}
        if seams is not None:
            out["seam_mismatches"] = len(seams.mismatches)
            out["seam_max_difference"] = seams.max_difference
        print_json(out)
        return 0
    print(_info_text(path, fmt, counts, props, seams))
    return 0


def _info_text(path, fmt: str, counts: dict, p: Properties, seams) -> str:
    u = p.unit
    q = "" if counts["q"] is None else f", q = {counts['q']}"
    lines = [
        f"{path}: {fmt}{q}, unit {u}",
        f"  vertices {counts['vertices']}, facets {counts['facets']}, triangles {counts['triangles']}",
        f"  volume                     {p.volume:.10g} {u}^3",
        f"  area                       {p.area:.10g} {u}^2",
        "  centre of mass             " + " ".join(f"{x:.6g}" for x in p.center_of_mass) + f" {u}",
        "  principal moments / mass   "
        + " ".join(f"{x:.8g}" for x in p.principal_moments_per_mass)
        + f" {u}^2",
    ]
    for k in range(3):
        ax = p.principal_axes[:, k]
        lines.append(f"  principal axis {k + 1}           " + " ".join(f"{x:+.6f}" for x in ax))
    if p.cell_area is not None:
        lines.append(
            f"  cell sums (Eq. 13-14)      area {p.cell_area:.10g} {u}^2, volume {p.cell_volume:.10g} {u}^3"
        )
    if seams is not None:
        lines.append(f"  {seams.summary()}")
    return "\n".join(lines)


def _convert(args: argparse.Namespace) -> int:
    src, dst = args.input, args.output
    with user_paths(dst), output_file(dst, inputs=[src], overwrite=args.overwrite, option="OUTPUT") as tmp:
        what, note = _convert_into(args, src, dst, tmp)
    print(f"wrote {dst}: {what}, unit {args.out_unit or args.unit}{note}")
    return 0


def _convert_into(args: argparse.Namespace, src: str, dst: str, tmp) -> tuple[str, str]:
    """Read ``src``, convert, write the result to ``tmp`` (format from ``dst``); (description, note)."""
    out_unit = args.out_unit or args.unit
    note = ""
    if is_mesh_path(src):
        mesh = read_mesh(src)
        check_closed(mesh, name=src)
        shape = mesh
        recovered = None
        if not args.resample and (args.q is not None or not is_mesh_path(dst)):
            recovered = recover_icq(mesh, unit=args.unit)
            if recovered is not None and args.q not in (None, recovered.q):
                recovered = None
        if recovered is not None:
            shape = recovered
            note = "; ICQ grid recovered exactly from the mesh topology (no resampling)"
        elif args.q is not None:
            shape, rep = import_mesh(
                mesh, args.q, unit=args.unit, center=args.center, device=args.device, return_report=True
            )
            note = _import_note(rep)
        elif out_unit != args.unit:
            shape = mesh.copy()
            shape.vertices = np.asarray(mesh.vertices) * (UNITS[args.unit] / UNITS[out_unit])
    else:
        shape = read_icq(src, unit=args.unit)
        if args.q is not None:
            center = np.zeros(3) if args.center is None else args.center
            shape, rep = import_mesh(
                shape.to_trimesh(),
                args.q,
                unit=args.unit,
                center=center,
                device=args.device,
                return_report=True,
            )
            note = _import_note(rep)
    if isinstance(shape, ShapeModel):
        shape = shape.in_unit(out_unit)
        if is_mesh_path(dst):
            write_mesh(shape, tmp)
            what = f"triangle mesh of ICQ q = {shape.q} ({shape.n_vertices} vertices, {shape.n_triangles} triangles)"
        else:
            write_icq(shape, tmp)
            what = f"ICQ q = {shape.q} ({6 * (shape.q + 1) ** 2} vectors)"
    else:
        if not is_mesh_path(dst):
            raise SpcwarpError(
                f"{src}: not an ICQ model written as triangles; give --q to resample it into ICQ form"
            )
        write_mesh(shape, tmp)
        what = f"triangle mesh ({len(shape.vertices)} vertices, {len(shape.faces)} triangles)"
    return what, note


def _import_note(rep) -> str:
    if rep.n_multiple == 0:
        return ""
    return (
        f"; {rep.n_multiple} of {rep.n_rays} radial lines cross the surface more than once "
        f"(overhangs filled, outer surface kept; largest gap {rep.max_gap:.4g})"
    )
