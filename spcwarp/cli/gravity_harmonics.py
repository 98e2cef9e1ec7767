"""``spcwarp gravity harmonics`` and ``spcwarp gravity bouguer``: spherical harmonics of a homogeneous shape
and the Bouguer anomaly map against a measured (SHADR) field.

Registered into the ``gravity`` command group by :mod:`spcwarp.cli.gravity` (``register(gsub)`` with that
group's sub-parsers). A SHAPE file with suffix .obj/.ply/.stl/.off is a closed triangle mesh, any other
file an ICQ model; ``--unit`` states its length unit (files record none; default km).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from spcwarp.core.atomic import check_output, output_directory
from spcwarp.core.errors import SpcwarpError
from spcwarp.gravity.harmonics import (
    G,
    HarmonicField,
    anomaly_figure,
    bouguer_anomaly,
    homogeneous_field,
    max_model_degree,
    mesh_coefficients,
    mesh_volume,
    read_shadr,
    write_anomaly_csv,
    write_shadr,
)
from spcwarp.shape.icq import UNITS, check_closed, is_mesh_path, read_icq, read_mesh, unit_scale

DEFAULT_UNIT = "km"
"""Unit assumed for shape files when ``--unit`` is not given (as ``spcwarp shape``)."""


RULE_HELP = (
    "triangle rule: 'auto' (default; cheaper rules until converged to 1e-15), 'exact' (exact for the "
    "polyhedron, slowest) or a polynomial degree"
)


def _rule(text: str) -> str | int:
    if text in ("auto", "exact"):
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto', 'exact' or a degree, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"rule degree must be >= 0, got {value}")
    return value


BOUGUER_FORMAT = "spcwarp-gravity-bouguer"
"""``format`` of the ``summary.json`` that marks a ``gravity bouguer`` output folder."""


def register(gsub: argparse._SubParsersAction) -> None:
    """Add ``harmonics`` and ``bouguer`` to the ``gravity`` group's sub-parsers ``gsub``."""
    unit_help = f"length unit of SHAPE (files record none; default {DEFAULT_UNIT})"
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
    ph.add_argument("--degree", type=int, required=True, help="highest degree N")
    ph.add_argument("--ref-radius", type=float, required=True, help="reference radius R, in --unit")
    ph.add_argument("--unit", choices=sorted(UNITS), default=DEFAULT_UNIT, help=unit_help)
    ph.add_argument("--density", type=float, default=None, help="bulk density, kg/m^3 (adds GM)")
    ph.add_argument("--out", default=None, help="also write a SHADR table here (needs --density)")
    ph.add_argument("--json", action="store_true", help="print JSON instead of text")
    ph.add_argument("--rule", type=_rule, default="auto", help=RULE_HELP)
    ph.add_argument("--device", default=None, help="Warp device (default: Warp's default)")
    ph.set_defaults(func=_harmonics)

    pb = gsub.add_parser(
        "bouguer",
        help="Bouguer anomaly map: measured (SHADR) minus homogeneous-shape radial gravity on a sphere",
        description=(
            "Radial gravity of a measured field (SHADR table, same body frame as SHAPE) minus that of the "
            "homogeneous shape, on a longitude/latitude grid on a sphere outside the shape's Brillouin "
            "sphere. Writes OUT/anomaly.png, OUT/anomaly.csv (mGal) and OUT/summary.json atomically."
        ),
    )
    pb.add_argument("shape", help="ICQ file or closed triangle mesh (.obj .ply .stl .off)")
    pb.add_argument("--density", type=float, required=True, help="bulk density of the model, kg/m^3")
    pb.add_argument("--field", required=True, help="measured field, SHADR text table")
    pb.add_argument("--radius", type=float, required=True, help="radius of the map sphere, in --unit")
    pb.add_argument(
        "--out", required=True, help="output folder (new, or an earlier bouguer output with --overwrite)"
    )
    pb.add_argument("--overwrite", action="store_true", help="replace an earlier gravity bouguer output")
    pb.add_argument("--unit", choices=sorted(UNITS), default=DEFAULT_UNIT, help=unit_help)
    pb.add_argument(
        "--degree",
        type=int,
        default=None,
        help="degree of both series (default: the lower of the table's degree and the model's limit)",
    )
    pb.add_argument(
        "--ref-radius",
        type=float,
        default=None,
        help="model reference radius, in --unit (default the table's)",
    )
    pb.add_argument("--step", type=float, default=2.0, help="grid spacing, degrees (default 2)")
    pb.add_argument("--json", action="store_true", help="print the summary as JSON")
    pb.add_argument("--rule", type=_rule, default="auto", help=RULE_HELP)
    pb.add_argument("--device", default=None, help="Warp device (default: Warp's default)")
    pb.set_defaults(func=_bouguer)


def _read_shape(path: str, unit: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, triangles) of a shape file, vertices in ``unit``."""
    if is_mesh_path(path):
        mesh = read_mesh(path)
        check_closed(mesh, name=path)
        return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    model = read_icq(path, unit=unit)
    vertices, _ = model.distinct_vertices()
    return vertices, model.triangles()


def _positive(value: float | None, name: str) -> None:
    if value is not None and not (np.isfinite(value) and value > 0):
        raise SpcwarpError(f"{name} must be positive, got {value}")


def _ragged(a: np.ndarray) -> list[list[float]]:
    return [[float(a[n, m]) for m in range(n + 1)] for n in range(a.shape[0])]


def _harmonics(args: argparse.Namespace) -> int:
    _positive(args.ref_radius, "--ref-radius")
    _positive(args.density, "--density")
    if args.out is not None and args.density is None:
        raise SpcwarpError("--out writes a SHADR table, which records GM: give --density too")
    vertices, triangles = _read_shape(args.shape, args.unit)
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
        gm = G * args.density * volume * scale**3
        out["GM"] = gm
        out["density"] = args.density
        if args.out is not None:
            write_shadr(args.out, HarmonicField(gm=gm, ref_radius=args.ref_radius * scale, C=c, S=s))
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    u = args.unit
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


def _bouguer(args: argparse.Namespace) -> int:
    _positive(args.density, "--density")
    _positive(args.radius, "--radius")
    _positive(args.ref_radius, "--ref-radius")
    _positive(args.step, "--step")
    check_output(
        args.out,
        inputs=[args.shape, args.field],
        overwrite=args.overwrite,
        directory=True,
        marker="summary.json",
        kind=BOUGUER_FORMAT,
    )
    scale = unit_scale(args.unit)
    measured = read_shadr(args.field)
    vertices, triangles = _read_shape(args.shape, args.unit)
    brillouin = float(np.linalg.norm(vertices, axis=1).max())
    if args.radius <= brillouin:
        raise SpcwarpError(
            f"--radius {args.radius:g} {args.unit} is inside the shape's Brillouin sphere "
            f"({brillouin:.6g} {args.unit}); the series diverge there"
        )
    limit = max_model_degree(len(vertices))
    degree = min(measured.degree, limit) if args.degree is None else args.degree
    if degree > measured.degree:
        raise SpcwarpError(f"--degree {degree} exceeds the table's degree {measured.degree} ({args.field})")
    ref = measured.ref_radius / scale if args.ref_radius is None else args.ref_radius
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
        measured, model, radius=args.radius * scale, step_deg=args.step, device=args.device
    )
    summary = {
        "format": BOUGUER_FORMAT,
        "shape": str(args.shape),
        "field": str(args.field),
        "density": args.density,
        "GM_model": model.gm,
        "GM_measured": measured.gm,
        "radius": args.radius,
        "unit": args.unit,
        "step_deg": args.step,
        **amap.summary(),
    }
    out = Path(args.out)
    with output_directory(
        out,
        kind=BOUGUER_FORMAT,
        marker="summary.json",
        inputs=[args.shape, args.field],
        overwrite=args.overwrite,
        expect=["anomaly.png", "anomaly.csv"],
    ) as tmp:
        anomaly_figure(tmp / "anomaly.png", amap)
        write_anomaly_csv(tmp / "anomaly.csv", amap)
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"{out}: Bouguer anomaly at r = {args.radius:g} {args.unit}, degree {degree}: "
            f"{summary['anomaly_min_mgal']:.6g} .. {summary['anomaly_max_mgal']:.6g} mGal "
            f"(rms {summary['anomaly_rms_mgal']:.6g}); wrote anomaly.png, anomaly.csv, summary.json"
        )
    return 0


__all__ = ["BOUGUER_FORMAT", "DEFAULT_UNIT", "register"]
