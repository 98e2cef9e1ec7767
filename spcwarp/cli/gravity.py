"""``spcwarp gravity``: gravity of a homogeneous body (``field``, ``surface``), its spherical harmonics
(``harmonics``) and the Bouguer anomaly against a measured field (``bouguer``).

SHAPE is an ICQ file, or a closed triangle mesh (.obj .ply .stl .off; not for ``surface``), whose field
is then the exact polyhedron (Werner & Scheeres, float64 Warp kernel). Files record no length unit:
``--unit`` states it (default km); SHADR tables state theirs with ``--field-unit`` (default km, as PDS).
Field points are given in that unit; results are SI (J/kg, m/s^2, mGal), with G stated; every point is
flagged ``inside`` (strictly inside the body) and ``on_surface``. Options and messages follow
``docs/cli.md``; the methods are in ``docs/method.md``, precision, inside points and units in
``docs/gravity.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spcwarp.cli.common import (
    add_device,
    add_group,
    add_json,
    add_overwrite,
    add_unit,
    check_positive,
    format_vector,
    print_json,
    signature_default,
    user_paths,
    vector,
)
from spcwarp.core.atomic import output_directory, output_file
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.harmonicfield import HarmonicField
from spcwarp.core.shapemodel import ShapeModel, unit_scale
from spcwarp.core.validate import add_option, bounded, check_bounds, check_value, field_info
from spcwarp.gravity.cells import GravitySettings, spin_vector
from spcwarp.gravity.harmonics import (
    MAX_DEGREE,
    G,
    bouguer_anomaly,
    homogeneous_field,
    max_model_degree,
    mesh_coefficients,
    mesh_volume,
)
from spcwarp.io.gravityfiles import (
    SURFACE_FORMAT,
    read_points_csv,
    write_anomaly_csv,
    write_field_csv,
    write_surface_csv,
)
from spcwarp.io.icq import read_icq
from spcwarp.io.jsonfile import write_json
from spcwarp.io.mesh import is_mesh_path, read_mesh
from spcwarp.io.shadr import TABLE_UNITS, TruncatedTableWarning, read_shadr, write_shadr
from spcwarp.shape.icq import check_closed
from spcwarp.viz.gravity import SURFACE_MAPS, anomaly_figure, surface_figures

BOUGUER_FORMAT = "spcwarp-gravity-bouguer"
"""``format`` of the ``summary.json`` that marks a ``gravity bouguer`` output folder."""


@dataclass(frozen=True)
class HarmonicsOptions:
    """Valid ranges of the numeric options of ``gravity harmonics`` and ``gravity bouguer``.

    Attributes
    ----------
    degree : int, highest degree N, 0 .. :data:`spcwarp.gravity.harmonics.MAX_DEGREE` (the model's vertices
        may allow less: (N + 1)^2 <= vertices)
    rule_degree : int, polynomial degree of a fixed triangle rule, 0 .. MAX_DEGREE (a rule above the
        series' degree adds nothing: ``exact`` is the degree itself)
    step : float, degrees, spacing of the Bouguer map grid, 0.1 .. 90 (0.1 deg is 6.5 million cells,
        about 2 GB while evaluating both series)
    """

    degree: int | None = bounded(None, lo=0, hi=MAX_DEGREE, integer=True, doc="highest degree N")
    rule_degree: int | None = bounded(None, lo=0, hi=MAX_DEGREE, integer=True, option="--rule")
    step: float = bounded(2.0, lo=0.1, hi=90.0, doc="grid spacing", unit="deg")

    def __post_init__(self) -> None:
        check_bounds(self)


RULE_HELP = (
    "triangle rule: 'auto' (default; cheaper rules until converged to 1e-15), 'exact' (exact for the "
    f"polyhedron, slowest) or a polynomial degree 0..{MAX_DEGREE}"
)


def _rule(text: str) -> str | int:
    if text in ("auto", "exact"):
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto', 'exact' or a degree, got {text!r}") from None
    try:
        check_value(value, field_info(HarmonicsOptions, "rule_degree")[1], "--rule")
    except SpcwarpError as exc:
        raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[1]) from None
    return value


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``gravity`` command group (``field``, ``surface``, ``harmonics``, ``bouguer``)."""
    gsub = add_group(
        sub, "gravity", "gravity of a homogeneous body: field, surface slopes, harmonics, Bouguer"
    )

    def cells(q: argparse.ArgumentParser, shape: str) -> None:
        """The arguments of the ICQ cell sums (``field``, ``surface``)."""
        q.add_argument("shape", help=shape)
        q.add_argument("--density", type=float, required=True, help="bulk density, kg/m^3")
        add_unit(q, "the shape (and points) files")
        add_option(q, GravitySettings, "angle")
        add_option(q, GravitySettings, "max_depth")
        add_device(q)

    pf = gsub.add_parser(
        "field", help="potential and acceleration at points from a CSV file (columns x, y, z)"
    )
    cells(pf, "ICQ shape model file or closed triangle mesh")
    pf.add_argument(
        "--points", required=True, help="CSV file with a header naming columns x, y, z (shape unit)"
    )
    add_json(pf, "print JSON instead of a text table")
    pf.add_argument(
        "--out",
        default=None,
        help="also write the table as CSV here (columns x, y, z, potential, acceleration, inside, on_surface)",
    )
    add_overwrite(pf, "an existing --out file")
    pf.set_defaults(func=_field)

    ps = gsub.add_parser(
        "surface",
        help="potential, acceleration and slope (gravity + rotation) at every vertex: maps and tables",
    )
    cells(ps, "ICQ shape model file")
    ps.add_argument("--spin-period", type=float, required=True, help="rotation period, hours")
    axis = signature_default(spin_vector, "axis")
    ps.add_argument(
        "--spin-axis",
        type=vector(3, name="--spin-axis", nonzero=True),
        default=axis,
        metavar="X,Y,Z",
        help=f"spin axis in the body frame, not all zero (default {format_vector(axis)})",
    )
    ps.add_argument(
        "--out", required=True, help="output folder (new, or an earlier surface output with --overwrite)"
    )
    add_overwrite(ps, "an earlier gravity surface output")
    ps.set_defaults(func=_surface)

    ph = gsub.add_parser(
        "harmonics",
        help="fully normalised C_nm, S_nm of the homogeneous shape about its frame's origin",
        description=(
            "Fully normalised (4 pi, no Condon-Shortley phase) spherical-harmonic coefficients of the "
            "homogeneous shape, about the origin of its body frame (not the centre of mass), exact for "
            "the triangulated polyhedron. The degree may not exceed sqrt(vertices) - 1."
        ),
    )
    ph.add_argument("shape", help="ICQ file or closed triangle mesh (.obj .ply .stl .off)")
    add_option(ph, HarmonicsOptions, "degree", required=True)
    ph.add_argument("--ref-radius", type=float, required=True, help="reference radius R, in --unit")
    add_unit(ph, "SHAPE")
    ph.add_argument("--density", type=float, default=None, help="bulk density, kg/m^3 (adds GM)")
    ph.add_argument(
        "--out", default=None, help="also write a SHADR table here (needs --density; new, or --overwrite)"
    )
    add_overwrite(ph)
    add_json(ph)
    ph.add_argument("--rule", type=_rule, default="auto", help=RULE_HELP)
    add_device(ph)
    ph.set_defaults(func=_harmonics)

    pb = gsub.add_parser(
        "bouguer",
        help="Bouguer anomaly map: measured (SHADR) minus homogeneous-shape radial gravity on a sphere",
        description=(
            "Radial gravity of a measured field (SHADR table, same body frame as SHAPE) minus that of the "
            "homogeneous shape, on a longitude/latitude grid on a sphere outside the shape's Brillouin "
            "sphere (inside it with --allow-inside-brillouin). Writes OUT/anomaly.png, OUT/anomaly.csv (mGal) "
            "and OUT/summary.json atomically."
        ),
    )
    pb.add_argument("shape", help="ICQ file or closed triangle mesh (.obj .ply .stl .off)")
    pb.add_argument("--density", type=float, required=True, help="bulk density of the model, kg/m^3")
    pb.add_argument("--field", required=True, help="measured field, SHADR text table")
    pb.add_argument(
        "--field-unit",
        choices=sorted(TABLE_UNITS),
        default="km",
        help="unit of the table's reference radius and GM (unit^3/s^2): km as in PDS SHADR (default) or m (SI)",
    )
    pb.add_argument(
        "--allow-inside-brillouin",
        action="store_true",
        help="evaluate on a sphere inside the shape's Brillouin sphere (the series may diverge there: a "
        "warning goes to the output and to summary.json), as the paper's Fig. 10 does",
    )
    pb.add_argument(
        "--min-degree",
        type=int,
        default=0,
        help="leave out the terms of lower degree from both series (the paper's Fig. 10: 2; default 0)",
    )
    pb.add_argument(
        "--allow-truncated",
        action="store_true",
        help="accept a --field table that lacks coefficients its header announces (read as zero)",
    )
    pb.add_argument("--radius", type=float, required=True, help="radius of the map sphere, in --unit")
    pb.add_argument(
        "--out", required=True, help="output folder (new, or an earlier bouguer output with --overwrite)"
    )
    add_overwrite(pb, "an earlier gravity bouguer output")
    add_unit(pb, "SHAPE")
    add_option(
        pb,
        HarmonicsOptions,
        "degree",
        help="degree of both series (default: the lower of the table's degree and the model's limit)",
    )
    pb.add_argument(
        "--ref-radius",
        type=float,
        default=None,
        help="model reference radius, in --unit (default the table's)",
    )
    add_option(pb, HarmonicsOptions, "step")
    add_json(pb, "print the summary as JSON")
    pb.add_argument("--rule", type=_rule, default="auto", help=RULE_HELP)
    add_device(pb)
    pb.set_defaults(func=_bouguer)


def _settings(args: argparse.Namespace) -> GravitySettings:
    return GravitySettings(angle=args.angle, max_depth=args.max_depth)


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


INSIDE_DEFINITION = (
    "inside: strictly inside the closed surface (solid-angle sum 4 pi); on_surface: within 1e-9 "
    "Brillouin radii of a face, edge or vertex (ICQ: of the cells' two-triangle surface); the potential "
    "inside is that of the homogeneous body at the point (Poisson), not the exterior field continued"
)
"""What the ``inside`` and ``on_surface`` flags of ``gravity field`` mean (JSON ``inside_definition``)."""


def _field(args: argparse.Namespace) -> int:
    from spcwarp.gravity.cells import G, gravity_field
    from spcwarp.gravity.constants import FAR_FIELD_DEGREE, FAR_FIELD_RADII

    check_positive(args.density, "--density", "kg/m^3")
    settings = _settings(args)
    if not Path(args.shape).is_file():
        raise FileNotFoundError(2, "no such file", args.shape)
    pts = read_points_csv(args.points)
    s = unit_scale(args.unit)
    far = f"exterior harmonic series (degree {FAR_FIELD_DEGREE}) beyond {FAR_FIELD_RADII:g} Brillouin radii"
    with user_paths(args.out), _optional_output(args) as tmp:
        if is_mesh_path(args.shape):
            from spcwarp.gravity.polyhedron import polyhedron_field

            mesh = read_mesh(args.shape)
            check_closed(mesh, name=args.shape)
            res = polyhedron_field(
                np.asarray(mesh.vertices) * s,
                np.asarray(mesh.faces),
                pts * s,
                density=args.density,
                device=args.device,
            )
            method = f"exact polyhedron (Werner & Scheeres 1997), float64 Warp kernel; {far}"
        else:
            shape = _load_icq(args.shape, args.unit)
            res = gravity_field(
                shape, pts * s, density=args.density, settings=settings, device=args.device, flags=True
            )
            method = (
                f"ICQ bilinear cells, 2x2 Gauss, subdivision angle {settings.angle} rad, max depth "
                f"{settings.max_depth}; {far}"
            )
        U, g = res.potential, res.acceleration
        flags = [getattr(res, name, None) for name in ("inside", "on_surface")]
        inside, on = (np.zeros(len(pts), bool) if f is None else np.asarray(f, dtype=bool) for f in flags)
        if tmp is not None:
            write_field_csv(tmp, pts, U, g, inside, on, unit=args.unit)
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
            "inside_definition": INSIDE_DEFINITION,
            "points": pts.tolist(),
            "potential": U.tolist(),
            "acceleration": g.tolist(),
            "inside": inside.tolist(),
            "on_surface": on.tolist(),
        }
        print_json(out)
    else:
        print(f"# {args.shape}: {method}; G = {G} m^3 kg^-1 s^-2, density {args.density} kg/m^3")
        print(f"# {INSIDE_DEFINITION}")
        print(
            f"# x_{args.unit} y_{args.unit} z_{args.unit}  potential_J/kg  ax ay az m/s^2  inside on_surface"
        )
        for p, u, a, i, o in zip(pts, U, g, inside, on, strict=True):
            print(
                f"{p[0]:.6g} {p[1]:.6g} {p[2]:.6g}  {u:.10g}  {a[0]:.8g} {a[1]:.8g} {a[2]:.8g}  {int(i)} {int(o)}"
            )
    return 0


def _surface(args: argparse.Namespace) -> int:
    from spcwarp.gravity.cells import G, surface_gravity, surface_lonlat, surface_summary

    check_positive(args.density, "--density", "kg/m^3")
    check_positive(args.spin_period, "--spin-period", "hours")
    axis = np.asarray(args.spin_axis, dtype=np.float64)
    settings = _settings(args)
    with (
        user_paths(args.out),
        output_directory(
            args.out,
            kind=SURFACE_FORMAT,
            marker="summary.json",
            inputs=[args.shape],
            overwrite=args.overwrite,
            expect=["vertices.csv", *SURFACE_MAPS],
        ) as tmp,
    ):
        shape = _load_icq(args.shape, args.unit)
        w = spin_vector(args.spin_period, axis)
        surf = surface_gravity(shape, density=args.density, spin=w, settings=settings, device=args.device)
        meta = {
            "shape": str(args.shape),
            "q": shape.q,
            "G": G,
            "density_kg_per_m3": args.density,
            "spin_period_hours": args.spin_period,
            "spin_axis": (axis / np.linalg.norm(axis)).tolist(),
            "angle_rad": settings.angle,
            "max_depth": settings.max_depth,
            "slope_definition": "angle between the total (gravity + centrifugal) acceleration and the inward normal",
        }
        lon, lat = surface_lonlat(surf)
        write_surface_csv(tmp / "vertices.csv", surf, lon, lat, unit=args.unit)
        write_json(tmp / "summary.json", {"format": SURFACE_FORMAT, **meta, **surface_summary(surf)})
        files = ["vertices.csv", "summary.json"]
        files += surface_figures(tmp, surf, lon, lat, title=f"{Path(args.shape).name}: ")
    summ = surface_summary(surf)
    print(
        f"{args.out}: {', '.join(files)}; {summ['vertices']} vertices, potential "
        f"{summ['potential_J_per_kg']['min']:.6g} .. {summ['potential_J_per_kg']['max']:.6g} J/kg, slope "
        f"{summ['slope_deg']['min']:.3g} .. {summ['slope_deg']['max']:.3g} deg (mean {summ['slope_deg']['mean']:.3g})",
        file=sys.stdout,
    )
    return 0


def _read_shape(path: str, unit: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, triangles) of a shape file, vertices in ``unit``."""
    if is_mesh_path(path):
        mesh = read_mesh(path)
        check_closed(mesh, name=path)
        return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    model = read_icq(path, unit=unit)
    vertices, _ = model.distinct_vertices()
    return vertices, model.triangles()


REF_RADIUS_FACTOR = 1e3
"""``--ref-radius`` must lie within this factor of the shape's largest radius (coefficients of degree n
scale as (r_max / R)^n: far outside, they over- or underflow)."""


def _check_ref_radius(ref: float, vertices: np.ndarray, unit: str, option: str = "--ref-radius") -> None:
    r_max = float(np.linalg.norm(vertices, axis=1).max())
    if not (r_max / REF_RADIUS_FACTOR <= ref <= r_max * REF_RADIUS_FACTOR):
        raise SpcwarpError(
            f"{option} {ref:g} {unit} is not within a factor {REF_RADIUS_FACTOR:g} of the shape's largest "
            f"radius {r_max:.6g} {unit} (check --unit)"
        )


def _ragged(a: np.ndarray) -> list[list[float]]:
    return [[float(a[n, m]) for m in range(n + 1)] for n in range(a.shape[0])]


def _harmonics(args: argparse.Namespace) -> int:
    check_positive(args.ref_radius, "--ref-radius")
    check_positive(args.density, "--density", "kg/m^3")
    if args.out is not None and args.density is None:
        raise SpcwarpError("--out writes a SHADR table, which records GM: give --density too")
    with user_paths(args.out), _optional_output(args) as tmp:
        out, c, s = _harmonics_compute(args)
        if tmp is not None:
            scale = unit_scale(args.unit)
            write_shadr(tmp, HarmonicField(gm=out["GM"], ref_radius=args.ref_radius * scale, C=c, S=s))
    if args.json:
        print_json(out)
        return 0
    u = args.unit
    volume, com = out["volume"], out["center_of_mass"]
    lines = [
        f"{args.shape}: degree {args.degree}, reference radius {args.ref_radius:g} {u}, "
        "about the frame origin",
        f"  volume {volume:.10g} {u}^3" + (f", GM {out['GM']:.10g} m^3/s^2" if "GM" in out else ""),
    ]
    if com is not None:
        lines.append("  centre of mass (from degree 1) " + " ".join(f"{x:.6g}" for x in com) + f" {u}")
    lines.append("      n     m                      C                      S")
    for n in range(args.degree + 1):
        for m in range(n + 1):
            lines.append(f"  {n:5d} {m:5d} {c[n, m]: .15e} {s[n, m]: .15e}")
    if args.out is not None:
        lines.append(f"  wrote {args.out}")
    print("\n".join(lines))
    return 0


def _optional_output(args: argparse.Namespace):
    """``output_file`` for ``--out`` (checked and locked before the work), or a no-op yielding None."""
    if args.out is None:
        return contextlib.nullcontext(None)
    return output_file(args.out, inputs=[args.shape], overwrite=args.overwrite)


def _harmonics_compute(args: argparse.Namespace) -> tuple[dict, np.ndarray, np.ndarray]:
    vertices, triangles = _read_shape(args.shape, args.unit)
    _check_ref_radius(args.ref_radius, vertices, args.unit)
    with np.errstate(over="ignore", invalid="ignore"):  # overflow shows as non-finite coefficients
        c, s = mesh_coefficients(
            (vertices, triangles), args.degree, ref_radius=args.ref_radius, device=args.device, rule=args.rule
        )
    volume = mesh_volume(vertices, triangles)
    r3 = np.sqrt(3.0) * args.ref_radius
    com = [float(r3 * c[1, 1]), float(r3 * s[1, 1]), float(r3 * c[1, 0])] if args.degree >= 1 else None
    out = {
        "shape": str(args.shape),
        "unit": args.unit,
        "degree": int(args.degree),
        "ref_radius": float(args.ref_radius),
        "normalisation": "fully normalised (4 pi), no Condon-Shortley phase",
        "origin": "body-frame origin",
        "volume": volume,
        "rule": args.rule,
        "center_of_mass": com,
        "C": _ragged(c),
        "S": _ragged(s),
    }
    if args.density is not None:
        scale = unit_scale(args.unit)
        out["GM"] = G * args.density * volume * scale**3
        out["density"] = args.density
    return out, c, s


def _read_field(
    args: argparse.Namespace, body_radius: float | None = None, body_volume: float | None = None
) -> HarmonicField:
    """The --field table in --field-unit, checked against the shape (largest radius m, volume m^3); a
    truncated one only with --allow-truncated, and then one warning line."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedTableWarning)
        field = read_shadr(
            args.field,
            unit=args.field_unit,
            allow_truncated=args.allow_truncated,
            body_radius=body_radius,
            body_volume=body_volume,
        )
    for w in caught:
        if issubclass(w.category, TruncatedTableWarning):
            print(f"spcwarp: warning: {w.message} (--allow-truncated)", file=sys.stderr)
    return field


def _bouguer(args: argparse.Namespace) -> int:
    check_positive(args.density, "--density", "kg/m^3")
    check_positive(args.radius, "--radius")
    check_positive(args.ref_radius, "--ref-radius")
    with (
        user_paths(args.out),
        output_directory(
            args.out,
            kind=BOUGUER_FORMAT,
            marker="summary.json",
            inputs=[args.shape, args.field],
            overwrite=args.overwrite,
            expect=["anomaly.png", "anomaly.csv"],
        ) as tmp,
    ):
        summary = _bouguer_compute(args)
        amap = summary.pop("_map")
        anomaly_figure(tmp / "anomaly.png", amap)
        write_anomaly_csv(tmp / "anomaly.csv", amap)
        write_json(tmp / "summary.json", summary)
    for text in summary.get("warnings", []):
        print(f"spcwarp: warning: {text}", file=sys.stderr)
    if args.json:
        print_json(summary)
    else:
        print(
            f"{args.out}: Bouguer anomaly at r = {args.radius:g} {args.unit}, degree {summary['degree']}: "
            f"{summary['anomaly_min_mgal']:.6g} .. {summary['anomaly_max_mgal']:.6g} mGal "
            f"(rms {summary['anomaly_rms_mgal']:.6g}); wrote anomaly.png, anomaly.csv, summary.json"
        )
    return 0


def _bouguer_compute(args: argparse.Namespace) -> dict:
    """The summary of the Bouguer map (the map itself under ``"_map"``)."""
    scale = unit_scale(args.unit)
    vertices, triangles = _read_shape(args.shape, args.unit)
    brillouin = float(np.linalg.norm(vertices, axis=1).max())
    volume = mesh_volume(vertices, triangles) * scale**3
    measured = _read_field(args, body_radius=brillouin * scale, body_volume=volume)
    warnings_out = []
    if args.radius <= brillouin:
        text = (
            f"--radius {args.radius:g} {args.unit} is inside the shape's Brillouin sphere "
            f"({brillouin:.6g} {args.unit}); the series may diverge there"
        )
        if not args.allow_inside_brillouin:
            raise SpcwarpError(f"{text} (--allow-inside-brillouin evaluates it anyway)")
        warnings_out.append(f"{text}: evaluated anyway (--allow-inside-brillouin)")
    limit = max_model_degree(len(vertices))
    degree = min(measured.degree, limit) if args.degree is None else args.degree
    if degree > measured.degree:
        raise SpcwarpError(f"--degree {degree} exceeds the table's degree {measured.degree} ({args.field})")
    if not 0 <= args.min_degree <= degree:
        raise SpcwarpError(f"--min-degree {args.min_degree} outside 0..{degree} (the degree)")
    ref = measured.ref_radius / scale if args.ref_radius is None else args.ref_radius
    _check_ref_radius(
        ref, vertices, args.unit, "--ref-radius" if args.ref_radius is not None else "the table's R"
    )
    model = homogeneous_field(
        (vertices, triangles),
        degree,
        ref_radius=ref,
        density=args.density,
        unit=args.unit,
        device=args.device,
        rule=args.rule,
    )
    amap = bouguer_anomaly(
        measured,
        model,
        radius=args.radius * scale,
        step_deg=args.step,
        min_degree=args.min_degree,
        device=args.device,
    )
    return {
        "format": BOUGUER_FORMAT,
        "shape": str(args.shape),
        "field": str(args.field),
        "field_unit": args.field_unit,
        "density": args.density,
        "GM_model": model.gm,
        "GM_measured": measured.gm,
        "radius": args.radius,
        "unit": args.unit,
        "brillouin_radius": brillouin,
        "inside_brillouin": bool(args.radius <= brillouin),
        "min_degree": args.min_degree,
        "step_deg": args.step,
        **amap.summary(),
        "warnings": warnings_out,
        "_map": amap,
    }
