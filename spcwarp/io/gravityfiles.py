"""Gravity files (docs/formats.md, "Gravity outputs"): the points CSV that ``gravity field`` reads and the
one it writes (``--out``), the ``vertices.csv`` of ``gravity surface`` and the ``anomaly.csv`` of
``gravity bouguer``.

The numbers come from :mod:`spcwarp.gravity` (:class:`~spcwarp.gravity.cells.SurfaceGravity`,
:class:`~spcwarp.gravity.harmonics.AnomalyMap`); the PNG maps from :mod:`spcwarp.viz.gravity`; each
folder's ``summary.json`` is written by :func:`spcwarp.io.jsonfile.write_json`. The writers take the
stage's results by their attributes (this layer imports no stage). Every writer is atomic.

Examples
--------
>>> import tempfile, pathlib
>>> from spcwarp.io.gravityfiles import read_points_csv
>>> path = pathlib.Path(tempfile.mkdtemp()) / "points.csv"
>>> _ = path.write_text("x,y,z\\n1,2,3\\n")
>>> read_points_csv(path).tolist()
[[1.0, 2.0, 3.0]]
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from spcwarp.core.atomic import write_text
from spcwarp.core.errors import InputFileError
from spcwarp.core.harmonicfield import MGAL
from spcwarp.core.shapemodel import unit_scale

SURFACE_FORMAT = "spcwarp-gravity-surface"
"""``format`` of the ``summary.json`` that marks a ``gravity surface`` output folder."""

SURFACE_COLUMNS = (
    "x_{unit}",
    "y_{unit}",
    "z_{unit}",
    "lon_deg",
    "lat_deg",
    "potential_J_per_kg",
    "gravity_potential_J_per_kg",
    "ax_m_per_s2",
    "ay_m_per_s2",
    "az_m_per_s2",
    "slope_deg",
)
"""Columns of ``vertices.csv`` (``{unit}``: the length unit of the positions)."""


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

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.io.gravityfiles import read_points_csv
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "points.csv"
    >>> _ = path.write_text("name,z,y,x\\n# a comment\\nP1,0,0,3000\\nP2,2500,0,0\\n")
    >>> read_points_csv(path).tolist()  # (x, y, z) whatever the column order
    [[3000.0, 0.0, 0.0], [0.0, 0.0, 2500.0]]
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


def write_surface_csv(
    path: str | os.PathLike, surface: Any, lon: np.ndarray, lat: np.ndarray, *, unit: str = "m"
) -> None:
    """Write ``vertices.csv``: one row per distinct vertex, columns :data:`SURFACE_COLUMNS`, atomically.

    Parameters
    ----------
    path : the CSV file
    surface : SurfaceGravity (:func:`spcwarp.gravity.cells.surface_gravity`): ``vertices`` (n, 3) metres,
        ``potential`` and ``gravity_potential`` (n,) J/kg, ``acceleration`` (n, 3) m/s^2 (total),
        ``slope`` (n,) degrees
    lon, lat : (n,) float, degrees, of the vertex directions
        (:func:`spcwarp.gravity.cells.surface_lonlat`)
    unit : ``"m"`` or ``"km"``, keyword-only, length unit of the positions written

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.cells import surface_gravity, surface_lonlat
    >>> from spcwarp.io.gravityfiles import write_surface_csv
    >>> model = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> surface = surface_gravity(model, density=2000.0, device="cpu")
    >>> lon, lat = surface_lonlat(surface)
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "vertices.csv"
    >>> write_surface_csv(path, surface, lon, lat, unit="km")
    >>> lines = path.read_text().splitlines()
    >>> lines[0]
    'x_km,y_km,z_km,lon_deg,lat_deg,potential_J_per_kg,...,slope_deg'
    >>> len(lines) - 1  # one row per distinct vertex, 6 q^2 + 2
    98
    """
    pos = np.asarray(surface.vertices, dtype=np.float64) / unit_scale(unit)
    rows = np.column_stack(
        [pos, lon, lat, surface.potential, surface.gravity_potential, surface.acceleration, surface.slope]
    )
    header = ",".join(c.format(unit=unit) for c in SURFACE_COLUMNS)
    with io.StringIO() as buf:
        np.savetxt(buf, rows, delimiter=",", header=header, comments="", fmt="%.10g")
        write_text(path, buf.getvalue())


FIELD_COLUMNS = (
    "x_{unit}",
    "y_{unit}",
    "z_{unit}",
    "potential_J_per_kg",
    "ax_m_per_s2",
    "ay_m_per_s2",
    "az_m_per_s2",
    "inside",
    "on_surface",
)
"""Columns of the ``gravity field --out`` CSV (``inside``, ``on_surface``: 0 or 1)."""


def write_field_csv(
    path: str | os.PathLike,
    points: np.ndarray,
    potential: np.ndarray,
    acceleration: np.ndarray,
    inside: np.ndarray,
    on_surface: np.ndarray,
    *,
    unit: str = "m",
) -> None:
    """Write the ``gravity field`` table as CSV, columns :data:`FIELD_COLUMNS`, one row per point, atomically.

    Parameters
    ----------
    path : the CSV file
    points : (n, 3) float, in ``unit``
    potential : (n,) float, J/kg; acceleration : (n, 3) float, m/s^2
    inside, on_surface : (n,) bool, written as 0 or 1
    unit : ``"m"`` or ``"km"``, keyword-only, the unit of ``points`` (named in the header)

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.io.gravityfiles import read_points_csv, write_field_csv
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "field.csv"
    >>> write_field_csv(path, np.array([[1.0, 2.0, 3.0]]), np.array([-0.5]), np.zeros((1, 3)),
    ...                 np.array([True]), np.array([False]), unit="km")
    >>> path.read_text().splitlines()
    ['x_km,y_km,z_km,potential_J_per_kg,ax_m_per_s2,ay_m_per_s2,az_m_per_s2,inside,on_surface', '1,2,3,-0.5,0,0,0,1,0']
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    acc = np.asarray(acceleration, dtype=np.float64).reshape(-1, 3)
    lines = [",".join(c.format(unit=unit) for c in FIELD_COLUMNS)]
    for p, u, a, i, o in zip(pts, np.asarray(potential), acc, inside, on_surface, strict=True):
        nums = [*p, u, *a]
        lines.append(",".join(f"{v:.17g}" for v in nums) + f",{int(bool(i))},{int(bool(o))}")
    write_text(path, "\n".join(lines) + "\n")


def write_anomaly_csv(path: str | os.PathLike, amap: Any) -> None:
    """CSV ``lon_deg, lat_deg, measured_mgal, model_mgal, anomaly_mgal`` (one row per cell), atomically.

    Parameters
    ----------
    path : the CSV file
    amap : AnomalyMap (:func:`spcwarp.gravity.harmonics.bouguer_anomaly`): ``lon`` (nlon,) and ``lat``
        (nlat,) degrees, ``measured``, ``model`` and ``anomaly`` (nlat, nlon) m/s^2

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.harmonicfield import HarmonicField
    >>> from spcwarp.gravity.harmonics import bouguer_anomaly
    >>> from spcwarp.io.gravityfiles import write_anomaly_csv
    >>> C = np.zeros((3, 3))
    >>> C[0, 0], C[2, 0] = 1.0, -0.05
    >>> measured = HarmonicField(gm=2.4, ref_radius=300.0, C=C, S=np.zeros((3, 3)))
    >>> model = HarmonicField(gm=2.4, ref_radius=300.0, C=np.eye(1), S=np.zeros((1, 1)))
    >>> amap = bouguer_anomaly(measured, model, radius=600.0, step_deg=30.0, degree=0, device="cpu")
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "anomaly.csv"
    >>> write_anomaly_csv(path, amap)
    >>> lines = path.read_text().splitlines()
    >>> lines[0], len(lines) - 1  # one row per cell of the 12 x 6 grid
    ('lon_deg,lat_deg,measured_mgal,model_mgal,anomaly_mgal', 72)
    """
    lo, la = np.meshgrid(amap.lon, amap.lat)
    cols = [lo, la, amap.measured / MGAL, amap.model / MGAL, amap.anomaly / MGAL]
    rows = np.stack([c.ravel() for c in cols], axis=1)
    lines = ["lon_deg,lat_deg,measured_mgal,model_mgal,anomaly_mgal"]
    lines += [",".join(f"{v:.10g}" for v in r) for r in rows]
    write_text(path, "\n".join(lines) + "\n")
