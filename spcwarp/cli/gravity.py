"""``spcwarp gravity field`` and ``spcwarp gravity surface``: homogeneous-density gravity of a shape model.

SHAPE is an ICQ file, or (``field`` only) a closed triangle mesh (.obj .ply .stl .off), whose field is
then the exact polyhedron (Werner & Scheeres). Files record no length unit: ``--unit`` states it
(default km). Field points are given in that unit; results are SI (J/kg, m/s^2), with G stated.
``spcwarp gravity harmonics`` is added by :mod:`spcwarp.cli.gravity_harmonics` when installed.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import sys
from pathlib import Path

import numpy as np

from spcwarp.cli._outputs import user_paths
from spcwarp.core import jsonsafe
from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.core.validate import add_option
from spcwarp.gravity.cells import GravitySettings
from spcwarp.shape.icq import UNITS, ShapeModel, is_mesh_path, read_icq, unit_scale

DEFAULT_UNIT = "km"
"""Unit assumed for shape and point files when ``--unit`` is not given."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``gravity`` command group (``field``, ``surface``; ``harmonics`` from its own module)."""
    p = sub.add_parser(
        "gravity", help="gravity of a homogeneous body: field at points, surface potential/slopes"
    )
    gsub = p.add_subparsers(dest="gravity_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])
    unit_help = f"length unit of the shape (and points) files (default {DEFAULT_UNIT})"

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument("shape", help="ICQ shape model file" + (" or closed triangle mesh" if q is pf else ""))
        q.add_argument("--density", type=float, required=True, help="bulk density, kg/m^3")
        q.add_argument("--unit", choices=sorted(UNITS), default=DEFAULT_UNIT, help=unit_help)
        add_option(q, GravitySettings, "angle")
        add_option(q, GravitySettings, "max_depth")
        q.add_argument("--device", default=None, help="Warp device (default: Warp's default)")

    pf = gsub.add_parser(
        "field", help="potential and acceleration at points from a CSV file (columns x, y, z)"
    )
    common(pf)
    pf.add_argument(
        "--points", required=True, help="CSV file with a header naming columns x, y, z (shape unit)"
    )
    pf.add_argument("--json", action="store_true", help="print JSON instead of a text table")
    pf.set_defaults(func=_field)

    ps = gsub.add_parser(
        "surface",
        help="potential, acceleration and slope (gravity + rotation) at every vertex: maps and tables",
    )
    common(ps)
    ps.add_argument("--spin-period", type=float, required=True, help="rotation period, hours")
    ps.add_argument("--spin-axis", default="0,0,1", help="spin axis x,y,z in the body frame (default 0,0,1)")
    ps.add_argument(
        "--out", required=True, help="output folder (new, or an earlier surface output with --overwrite)"
    )
    ps.add_argument("--overwrite", action="store_true", help="replace an earlier gravity surface output")
    ps.set_defaults(func=_surface)

    try:
        from spcwarp.cli import gravity_harmonics
    except ModuleNotFoundError as exc:
        if exc.name != "spcwarp.cli.gravity_harmonics":
            raise
    else:
        gravity_harmonics.register(gsub)


def _settings(args: argparse.Namespace) -> GravitySettings:
    return GravitySettings(angle=args.angle, max_depth=args.max_depth)


def _check_density(rho: float) -> None:
    if not (rho > 0 and math.isfinite(rho)):
        raise SpcwarpError(f"--density must be a positive number of kg/m^3, got {rho}")


def _read_rows(path: Path, reader) -> tuple[list[int] | None, list[list[float]]]:
    """(column indices of x, y, z or None when no header was found, points) of a points CSV reader."""
    header = None
    pts = []
    for row in reader:
        line = reader.line_num
        if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if header is None:
            names = [c.strip().lower() for c in row]
            missing = [c for c in ("x", "y", "z") if c not in names]
            if missing:
                raise InputFileError(
                    path,
                    f"header must name columns x, y, z; missing {', '.join(missing)} (got {row})",
                    line,
                )
            header = [names.index(c) for c in ("x", "y", "z")]
            continue
        if len(row) <= max(header):
            raise InputFileError(path, f"expected at least {max(header) + 1} columns, got {len(row)}", line)
        try:
            p = [float(row[k]) for k in header]
        except ValueError:
            raise InputFileError(
                path, f"x, y, z must be numbers, got {[row[k] for k in header]}", line
            ) from None
        if not all(math.isfinite(v) for v in p):
            raise InputFileError(path, "x, y, z must be finite numbers", line)
        pts.append(p)
    return header, pts


def read_points_csv(path: str | Path) -> np.ndarray:
    """Points from a CSV file whose header names columns x, y, z (any order, other columns ignored).

    Returns
    -------
    (n, 3) float64, in the file's unit

    Raises
    ------
    InputFileError naming the file and line for a missing column, a short row or a non-number.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such file", str(path))
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(path, f"not a text (UTF-8) CSV file (byte {exc.start})") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header, pts = _read_rows(path, reader)
    except csv.Error as exc:
        raise InputFileError(path, f"not a CSV file ({exc})", reader.line_num) from None
    if header is None:
        raise InputFileError(path, "empty file: expected a header with columns x, y, z")
    if not pts:
        raise InputFileError(path, "no points after the header")
    return np.asarray(pts, dtype=np.float64)


def _load_icq(path: str, unit: str) -> ShapeModel:
    if is_mesh_path(path):
        raise SpcwarpError(
            f"{path}: this command needs an ICQ model; convert the mesh first (spcwarp shape convert MESH OUT --q N)"
        )
    if not Path(path).is_file():
        raise FileNotFoundError(2, "no such file", path)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # seam disagreements: averaged by the cell model
        return read_icq(path, unit=unit)


def _field(args: argparse.Namespace) -> int:
    from spcwarp.gravity.cells import G, gravity_field

    _check_density(args.density)
    settings = _settings(args)
    if not Path(args.shape).is_file():
        raise FileNotFoundError(2, "no such file", args.shape)
    pts = read_points_csv(args.points)
    s = unit_scale(args.unit)
    if is_mesh_path(args.shape):
        from spcwarp.gravity.polyhedron import polyhedron_field
        from spcwarp.shape.icq import check_closed, read_mesh

        mesh = read_mesh(args.shape)
        check_closed(mesh, name=args.shape)
        res = polyhedron_field(
            np.asarray(mesh.vertices) * s, np.asarray(mesh.faces), pts * s, density=args.density
        )
        method = "exact polyhedron (Werner & Scheeres 1997), float64"
        U, g = res.potential, res.acceleration
    else:
        shape = _load_icq(args.shape, args.unit)
        res = gravity_field(shape, pts * s, density=args.density, settings=settings, device=args.device)
        method = f"ICQ bilinear cells, 2x2 Gauss, subdivision angle {settings.angle} rad, max depth {settings.max_depth}"
        U, g = res.potential, res.acceleration
    if args.json:
        out = {
            "shape": str(args.shape),
            "method": method,
            "G": G,
            "G_unit": "m^3 kg^-1 s^-2",
            "density": args.density,
            "density_unit": "kg/m^3",
            "points_unit": args.unit,
            "potential_unit": "J/kg",
            "acceleration_unit": "m/s^2",
            "points": pts.tolist(),
            "potential": U.tolist(),
            "acceleration": g.tolist(),
        }
        print(jsonsafe.dumps(out, indent=2))
    else:
        print(f"# {args.shape}: {method}; G = {G} m^3 kg^-1 s^-2, density {args.density} kg/m^3")
        print(f"# x_{args.unit} y_{args.unit} z_{args.unit}  potential_J/kg  ax ay az m/s^2")
        for p, u, a in zip(pts, U, g, strict=True):
            print(f"{p[0]:.6g} {p[1]:.6g} {p[2]:.6g}  {u:.10g}  {a[0]:.8g} {a[1]:.8g} {a[2]:.8g}")
    return 0


def _parse_axis(text: str) -> np.ndarray:
    try:
        ax = np.array([float(t) for t in text.split(",")])
    except ValueError:
        raise SpcwarpError(f"--spin-axis must be three numbers x,y,z, got {text!r}") from None
    if ax.shape != (3,) or not np.all(np.isfinite(ax)) or not np.linalg.norm(ax) > 0:
        raise SpcwarpError(f"--spin-axis must be three numbers x,y,z, not all zero, got {text!r}")
    return ax


def _surface(args: argparse.Namespace) -> int:
    from spcwarp.core.atomic import output_directory
    from spcwarp.gravity.cells import (
        SURFACE_FORMAT,
        G,
        spin_vector,
        surface_gravity,
        surface_summary,
        write_surface_products,
    )

    _check_density(args.density)
    if not (args.spin_period > 0 and math.isfinite(args.spin_period)):
        raise SpcwarpError(f"--spin-period must be a positive number of hours, got {args.spin_period}")
    axis = _parse_axis(args.spin_axis)
    settings = _settings(args)
    with (
        user_paths(args.out),
        output_directory(
            args.out,
            kind=SURFACE_FORMAT,
            marker="summary.json",
            inputs=[args.shape],
            overwrite=args.overwrite,
            expect=["vertices.csv", "potential.png", "slope.png"],
        ) as tmp,
    ):
        shape = _load_icq(args.shape, args.unit)
        w = spin_vector(args.spin_period, axis)
        surf = surface_gravity(shape, density=args.density, spin=w, settings=settings, device=args.device)
        files = write_surface_products(
            surf,
            tmp,
            unit=args.unit,
            title=f"{Path(args.shape).name}: ",
            meta={
                "shape": str(args.shape),
                "q": shape.q,
                "G": G,
                "density_kg_per_m3": args.density,
                "spin_period_hours": args.spin_period,
                "spin_axis": (axis / np.linalg.norm(axis)).tolist(),
                "angle_rad": settings.angle,
                "max_depth": settings.max_depth,
                "slope_definition": "angle between the total (gravity + centrifugal) acceleration and the inward normal",
            },
        )
    summ = surface_summary(surf)
    print(
        f"{args.out}: {', '.join(files)}; {summ['vertices']} vertices, potential "
        f"{summ['potential_J_per_kg']['min']:.6g} .. {summ['potential_J_per_kg']['max']:.6g} J/kg, slope "
        f"{summ['slope_deg']['min']:.3g} .. {summ['slope_deg']['max']:.3g} deg (mean {summ['slope_deg']['mean']:.3g})",
        file=sys.stdout,
    )
    return 0
