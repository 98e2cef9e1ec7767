"""GeoTIFF DEMs of L-maps and HRTMs (rasterio, the optional extra ``geotiff``): :func:`write_geotiff`,
:func:`read_geotiff`.

File layout (docs/gtm.md, "GeoTIFF DEMs")
-----------------------------------------
- One float64 band: heights in metres along the map's u3 above the plane through its centre V;
  pixels that are not valid hold NaN, the band's nodata value. Rows are written north up: file row 0
  is map row ``N - 1`` (the largest x2), so the file looks like the map seen from above.
- The pixel-to-map affine transform takes (column, row) of the file, pixel corners, to map
  coordinates (x1, x2) in metres: ``x1 = -(Q + 1/2) s + col s``, ``x2 = (Q + 1/2) s - row s``; the
  centre of file pixel (Q, Q) is the map centre.
- No CRS (a local tangent-plane frame of a small body has none in the EPSG registry); the frame is in
  the tags: ``SPCWARP_FORMAT`` = ``spcwarp-dem``, ``SPCWARP_VERSION`` = 1, ``SPCWARP_NAME``,
  ``SPCWARP_CENTER_M`` (V, body frame, JSON list of 3 floats, repr precision), ``SPCWARP_AXES`` (rows
  u1 u2 u3, JSON 3 x 3), ``SPCWARP_SCALE_M``, ``SPCWARP_HALF_SIZE``, ``SPCWARP_HEIGHT_UNIT`` = ``m``,
  ``SPCWARP_METADATA`` (JSON object) -- so a DEM read back is the same L-map geometry exactly.

Examples
--------
>>> import pathlib, tempfile
>>> import numpy as np
>>> from spcwarp.core.lmaptype import LMap
>>> from spcwarp.io.geotiff import read_geotiff, write_geotiff
>>> m = LMap([0.0, 0.0, 1000.0], np.eye(3), 2.0, 3, heights=np.arange(49.0).reshape(7, 7), name="L1")
>>> path = pathlib.Path(tempfile.mkdtemp()) / "L1.tif"
>>> write_geotiff(path, m)
>>> dem = read_geotiff(path)
>>> bool(np.array_equal(dem.lmap.heights, m.heights)), dem.lmap.name, dem.transform[:3]
(True, 'L1', (2.0, 0.0, -7.0))
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spcwarp.core.atomic import atomic_path
from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.core.lmaptype import LMap

FORMAT_NAME = "spcwarp-dem"
"""``SPCWARP_FORMAT`` tag of a DEM written here."""

FORMAT_VERSION = 1
"""``SPCWARP_VERSION`` tag of the DEMs this module writes and reads."""


def _rasterio():
    try:
        import rasterio
    except ImportError:  # pragma: no cover - the extra is installed in development
        raise SpcwarpError("GeoTIFF needs rasterio: pip install 'spcwarp[geotiff]'") from None
    return rasterio


def dem_transform(lmap: LMap) -> tuple[float, float, float, float, float, float]:
    """The pixel-to-map affine transform (a, b, c, d, e, f) of a north-up DEM of ``lmap``:
    x1 = a col + b row + c, x2 = d col + e row + f (metres, pixel corners).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.io.geotiff import dem_transform
    >>> dem_transform(LMap(np.zeros(3), np.eye(3), 0.5, 2))
    (0.5, 0.0, -1.25, 0.0, -0.5, 1.25)
    """
    s = float(lmap.scale)
    e = (lmap.half_size + 0.5) * s
    return (s, 0.0, -e, 0.0, -s, e)


@dataclass(frozen=True)
class GeoTiffDEM:
    """A DEM read by :func:`read_geotiff`.

    Attributes
    ----------
    lmap : LMap, the geometry (centre, axes, scale, half-size), heights (0 where not valid) and valid
    transform : (6,) tuple, the file's pixel-to-map affine (a, b, c, d, e, f), metres
    tags : dict of str, every tag of the file
    """

    lmap: LMap
    transform: tuple[float, float, float, float, float, float]
    tags: dict


def write_geotiff(path: str | os.PathLike, lmap: LMap) -> None:
    """Write an L-map or HRTM as a GeoTIFF DEM (float64 heights, NaN where not valid), atomically.

    Parameters
    ----------
    path : file to write (``.tif``)
    lmap : LMap (metres)
    """
    rasterio = _rasterio()
    from rasterio.transform import Affine

    heights = np.where(lmap.valid, lmap.heights, np.nan)[::-1]
    tags = {
        "SPCWARP_FORMAT": FORMAT_NAME,
        "SPCWARP_VERSION": str(FORMAT_VERSION),
        "SPCWARP_NAME": lmap.name,
        "SPCWARP_CENTER_M": json.dumps([float(v) for v in lmap.center]),
        "SPCWARP_AXES": json.dumps([[float(v) for v in row] for row in lmap.axes]),
        "SPCWARP_SCALE_M": repr(float(lmap.scale)),
        "SPCWARP_HALF_SIZE": str(int(lmap.half_size)),
        "SPCWARP_HEIGHT_UNIT": "m",
        "SPCWARP_METADATA": json.dumps(lmap.metadata, allow_nan=False, default=str),
    }
    n = lmap.size
    with atomic_path(path) as tmp:
        with rasterio.open(
            tmp, "w", driver="GTiff", width=n, height=n, count=1, dtype="float64", nodata=np.nan,
            transform=Affine(*dem_transform(lmap)), compress="deflate", predictor=3,
        ) as dst:  # fmt: skip
            dst.write(np.ascontiguousarray(heights), 1)
            dst.update_tags(**tags)
            dst.set_band_description(1, "height along u3 above the plane through the centre, m")


def read_geotiff(path: str | os.PathLike) -> GeoTiffDEM:
    """Read a DEM written by :func:`write_geotiff`.

    Raises
    ------
    InputFileError
        When the file cannot be opened, lacks the spcwarp tags, or its size, transform or tags
        disagree.
    """
    rasterio = _rasterio()
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such file", str(path))
    try:
        with rasterio.open(path) as src:
            tags = src.tags()
            band = src.read(1).astype(np.float64)
            transform = tuple(float(v) for v in tuple(src.transform)[:6])
    except rasterio.errors.RasterioError as exc:
        raise InputFileError(str(path), f"cannot read as a GeoTIFF: {exc}") from None
    if tags.get("SPCWARP_FORMAT") != FORMAT_NAME:
        raise InputFileError(
            str(path), f"not an spcwarp DEM (tag SPCWARP_FORMAT is {tags.get('SPCWARP_FORMAT')!r})"
        )
    if tags.get("SPCWARP_VERSION") != str(FORMAT_VERSION):
        raise InputFileError(str(path), f"unsupported DEM version {tags.get('SPCWARP_VERSION')!r}")
    try:
        center = json.loads(tags["SPCWARP_CENTER_M"])
        axes = json.loads(tags["SPCWARP_AXES"])
        scale = float(tags["SPCWARP_SCALE_M"])
        half = int(tags["SPCWARP_HALF_SIZE"])
        meta = json.loads(tags.get("SPCWARP_METADATA", "{}"))
    except (KeyError, ValueError) as exc:
        raise InputFileError(str(path), f"bad spcwarp tag: {exc}") from None
    if band.shape != (2 * half + 1, 2 * half + 1):
        raise InputFileError(str(path), f"raster {band.shape} does not match SPCWARP_HALF_SIZE {half}")
    heights = band[::-1]
    valid = np.isfinite(heights)
    try:
        lmap = LMap(
            center=center, axes=axes, scale=scale, half_size=half, heights=np.where(valid, heights, 0.0),
            valid=valid, name=tags.get("SPCWARP_NAME", ""), metadata=meta,
        )  # fmt: skip
    except SpcwarpError as exc:
        raise InputFileError(str(path), str(exc)) from None
    if not np.allclose(transform, dem_transform(lmap), rtol=1e-12, atol=0):
        raise InputFileError(str(path), f"pixel-to-map transform {transform} disagrees with the tags")
    return GeoTiffDEM(lmap=lmap, transform=transform, tags=dict(tags))
