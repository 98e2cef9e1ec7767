"""Gravity files (docs/formats.md, "Gravity outputs"): the points CSV that ``gravity field`` reads, the
``vertices.csv`` of ``gravity surface`` and the ``anomaly.csv`` of ``gravity bouguer``.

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
    """
    pos = np.asarray(surface.vertices, dtype=np.float64) / unit_scale(unit)
    rows = np.column_stack(
        [pos, lon, lat, surface.potential, surface.gravity_potential, surface.acceleration, surface.slope]
    )
    header = ",".join(c.format(unit=unit) for c in SURFACE_COLUMNS)
    with io.StringIO() as buf:
        np.savetxt(buf, rows, delimiter=",", header=header, comments="", fmt="%.10g")
        write_text(path, buf.getvalue())


def write_anomaly_csv(path: str | os.PathLike, amap: Any) -> None:
    """CSV ``lon_deg, lat_deg, measured_mgal, model_mgal, anomaly_mgal`` (one row per cell), atomically.

    Parameters
    ----------
    path : the CSV file
    amap : AnomalyMap (:func:`spcwarp.gravity.harmonics.bouguer_anomaly`): ``lon`` (nlon,) and ``lat``
        (nlat,) degrees, ``measured``, ``model`` and ``anomaly`` (nlat, nlon) m/s^2
    """
    lo, la = np.meshgrid(amap.lon, amap.lat)
    cols = [lo, la, amap.measured / MGAL, amap.model / MGAL, amap.anomaly / MGAL]
    rows = np.stack([c.ravel() for c in cols], axis=1)
    lines = ["lon_deg,lat_deg,measured_mgal,model_mgal,anomaly_mgal"]
    lines += [",".join(f"{v:.10g}" for v in r) for r in rows]
    write_text(path, "\n".join(lines) + "\n")
