"""FITS images with their headers through astropy (extra ``fits``): time, exposure, instrument, target
and the image geometry (docs/spice-fits.md).

This sits beside the OpenImageIO path of :mod:`spcwarp.io.images` (which reads and writes the pixels of
``.fits`` images with JSON sidecars but no header keywords); here the header is the metadata.

Row order
---------
spcwarp arrays are ``[line, sample]`` with row 0 at the top (:mod:`spcwarp.core.camera`). The FITS
convention puts the first stored row (NAXIS2 index 1) at the bottom, and this is what OpenImageIO
assumes, so by default :func:`write_fits` stores ``np.flipud(image)`` and :func:`read_fits` flips back.
The keyword ``ROWORDER`` (``'BOTTOM-UP'`` or ``'TOP-DOWN'``, the convention of camera-control software)
says which order a file uses: it is always written, and a file without it is read as ``BOTTOM-UP``.
``row_order`` on either function overrides it.

Header keywords
---------------
============ ===========================================================================================
``DATE-OBS`` UTC of the image (ISO 8601, ``YYYY-MM-DDThh:mm:ss[.fff...]``)
``EXPTIME``  exposure time, seconds
``INSTRUME`` instrument name
``TARGET``   target body name (``OBJECT`` is read when ``TARGET`` is absent)
``BODYFRM``  name of the body-fixed frame the geometry below is in
``SC_POS_X`` spacecraft position W in the body frame, metres (also ``SC_POS_Y``, ``SC_POS_Z``)
``CAMQUAT0`` quaternion (``CAMQUAT0`` scalar, then ``CAMQUAT1`` .. ``CAMQUAT3``) of the body-to-camera
             rotation whose rows are the camera axes c1, c2, c3, in the SPICE convention (``m2q``)
``SUN_DIRX`` unit vector body -> Sun in the body frame (also ``SUN_DIRY``, ``SUN_DIRZ``)
``FOCALLEN`` focal length, metres
``PIXPITCH`` pixel pitch, metres (square pixels)
``PPSAMPLE`` principal point, spcwarp continuous pixels (0 = the left edge), also ``PPLINE``
``ROWORDER`` ``'BOTTOM-UP'`` or ``'TOP-DOWN'``
============ ===========================================================================================

Other cards are kept in :attr:`FitsHeader.extra`. Header floats are written by astropy with 16
significant digits, so geometry comes back to ~1e-16 relative.

Examples
--------
>>> import pathlib, tempfile
>>> import numpy as np
>>> from spcwarp.io.fits import FitsHeader, read_fits, write_fits
>>> path = pathlib.Path(tempfile.mkdtemp()) / "img.fits"
>>> image = np.arange(12, dtype=np.uint16).reshape(3, 4)
>>> _ = write_fits(path, image, FitsHeader(date_obs="2025-01-01T00:00:00", exposure_s=0.5))
>>> back, header = read_fits(path)
>>> bool(np.array_equal(back, image)), back.dtype, header.exposure_s, header.row_order
(True, dtype('uint16'), 0.5, 'bottom-up')
"""

from __future__ import annotations

import datetime
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spcwarp.core.atomic import atomic_path
from spcwarp.core.camera import Camera
from spcwarp.core.errors import InputFileError, SpcwarpError

__all__ = ["ROW_ORDERS", "FITS_DTYPES", "FitsHeader", "read_fits", "write_fits", "quaternion_to_matrix",
           "matrix_to_quaternion"]  # fmt: skip

ROW_ORDERS = {"bottom-up": "BOTTOM-UP", "top-down": "TOP-DOWN"}
"""``row_order`` values and the ``ROWORDER`` keyword value each writes."""

FITS_DTYPES = ("uint8", "int16", "uint16", "int32", "uint32", "float32", "float64")
"""Pixel dtypes that :func:`write_fits` stores losslessly (unsigned via ``BZERO`` as FITS does)."""

_OWN = (
    "DATE-OBS", "EXPTIME", "INSTRUME", "TARGET", "BODYFRM", "SC_POS_X", "SC_POS_Y", "SC_POS_Z",
    "CAMQUAT0", "CAMQUAT1", "CAMQUAT2", "CAMQUAT3", "SUN_DIRX", "SUN_DIRY", "SUN_DIRZ", "FOCALLEN",
    "PIXPITCH", "PPSAMPLE", "PPLINE", "ROWORDER",
)  # fmt: skip
_STRUCTURAL = ("SIMPLE", "BITPIX", "NAXIS", "NAXIS1", "NAXIS2", "EXTEND", "BZERO", "BSCALE", "XTENSION",
               "PCOUNT", "GCOUNT", "COMMENT", "HISTORY", "")  # fmt: skip


def _astropy_fits() -> Any:
    try:
        from astropy.io import fits
    except ImportError:  # pragma: no cover - the extra is part of dev
        raise SpcwarpError("FITS headers need astropy: pip install 'spcwarp[fits]'") from None
    return fits


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a unit quaternion (scalar first), as SPICE ``q2m`` makes it.

    Parameters
    ----------
    q : (4,) float, (c, s1, s2, s3); normalised here

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.io.fits import quaternion_to_matrix
    >>> h = np.sqrt(0.5)
    >>> np.round(quaternion_to_matrix([h, 0.0, 0.0, h]), 12) + 0.0  # 90 degrees about +z
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    c, s1, s2, s3 = np.asarray(q, dtype=np.float64).reshape(4) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (s2 * s2 + s3 * s3), 2 * (s1 * s2 - c * s3), 2 * (s1 * s3 + c * s2)],
            [2 * (s1 * s2 + c * s3), 1 - 2 * (s1 * s1 + s3 * s3), 2 * (s2 * s3 - c * s1)],
            [2 * (s1 * s3 - c * s2), 2 * (s2 * s3 + c * s1), 1 - 2 * (s1 * s1 + s2 * s2)],
        ]
    )


def matrix_to_quaternion(m: np.ndarray) -> np.ndarray:
    """Unit quaternion (scalar first, scalar >= 0) of a rotation matrix: the inverse of
    :func:`quaternion_to_matrix` (SPICE ``m2q``).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.io.fits import matrix_to_quaternion, quaternion_to_matrix
    >>> m = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    >>> bool(np.allclose(quaternion_to_matrix(matrix_to_quaternion(m)), m, atol=1e-15))
    True
    """
    m = np.asarray(m, dtype=np.float64).reshape(3, 3)
    tr = np.trace(m)
    cands = np.array([1 + tr, 1 + 2 * m[0, 0] - tr, 1 + 2 * m[1, 1] - tr, 1 + 2 * m[2, 2] - tr])
    k = int(np.argmax(cands))
    q = np.empty(4)
    r = 2.0 * math.sqrt(max(cands[k], 0.0))
    if k == 0:
        q[:] = (0.25 * r, (m[2, 1] - m[1, 2]) / r, (m[0, 2] - m[2, 0]) / r, (m[1, 0] - m[0, 1]) / r)
    elif k == 1:
        q[:] = ((m[2, 1] - m[1, 2]) / r, 0.25 * r, (m[0, 1] + m[1, 0]) / r, (m[0, 2] + m[2, 0]) / r)
    elif k == 2:
        q[:] = ((m[0, 2] - m[2, 0]) / r, (m[0, 1] + m[1, 0]) / r, 0.25 * r, (m[1, 2] + m[2, 1]) / r)
    else:
        q[:] = ((m[1, 0] - m[0, 1]) / r, (m[0, 2] + m[2, 0]) / r, (m[1, 2] + m[2, 1]) / r, 0.25 * r)
    if q[0] < 0:
        q = -q
    return q / np.linalg.norm(q)


def _vec(values: Any, n: int, what: str) -> np.ndarray | None:
    if values is None:
        return None
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.size != n or not np.all(np.isfinite(v)):
        raise SpcwarpError(f"FITS header field {what}: expected {n} finite numbers, got {values!r}")
    return v


def _check_utc(text: str | None, where: str) -> str | None:
    if text is None:
        return None
    s = str(text).strip()
    try:
        datetime.datetime.fromisoformat(s.replace("Z", ""))
    except ValueError:
        raise SpcwarpError(f"{where}: DATE-OBS {text!r} is not an ISO 8601 UTC time") from None
    return s


@dataclass(frozen=True)
class FitsHeader:
    """What spcwarp reads from and writes to a FITS header (keywords in the module docstring).

    Attributes
    ----------
    date_obs : str or None, UTC (ISO 8601)
    exposure_s : float or None, seconds
    instrument, target, body_frame : str or None
    spacecraft_position_m : (3,) float64 or None, metres, body frame
    quaternion : (4,) float64 or None, body-to-camera rotation (rows c1, c2, c3), SPICE convention
    sun_direction : (3,) float64 or None, unit vector, body frame
    focal_length_m, pixel_pitch_m : float or None, metres
    principal_point : (2,) float or None, spcwarp continuous pixels
    row_order : ``"bottom-up"`` or ``"top-down"``; the order of the file read (on writing, the order
        used unless :func:`write_fits` is given one)
    extra : dict, other header cards (keyword -> value)
    """

    date_obs: str | None = None
    exposure_s: float | None = None
    instrument: str | None = None
    target: str | None = None
    body_frame: str | None = None
    spacecraft_position_m: np.ndarray | None = None
    quaternion: np.ndarray | None = None
    sun_direction: np.ndarray | None = None
    focal_length_m: float | None = None
    pixel_pitch_m: float | None = None
    principal_point: tuple[float, float] | None = None
    row_order: str = "bottom-up"
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "date_obs", _check_utc(self.date_obs, "FITS header"))
        object.__setattr__(self, "spacecraft_position_m", _vec(self.spacecraft_position_m, 3, "SC_POS"))
        q = _vec(self.quaternion, 4, "CAMQUAT")
        if q is not None:
            if abs(np.linalg.norm(q) - 1.0) > 1e-9:
                raise SpcwarpError(f"FITS header field CAMQUAT: not a unit quaternion {q.tolist()}")
        object.__setattr__(self, "quaternion", q)
        s = _vec(self.sun_direction, 3, "SUN_DIR")
        if s is not None and abs(np.linalg.norm(s) - 1.0) > 1e-9:
            raise SpcwarpError(f"FITS header field SUN_DIR: not a unit vector {s.tolist()}")
        object.__setattr__(self, "sun_direction", s)
        for name in ("exposure_s", "focal_length_m", "pixel_pitch_m"):
            v = getattr(self, name)
            if v is not None:
                v = float(v)
                if not math.isfinite(v) or v < 0 or (name != "exposure_s" and v == 0):
                    raise SpcwarpError(f"FITS header field {name}: must be a positive number, got {v}")
                object.__setattr__(self, name, v)
        if self.principal_point is not None:
            pp = _vec(self.principal_point, 2, "PPSAMPLE/PPLINE")
            object.__setattr__(self, "principal_point", (float(pp[0]), float(pp[1])))
        if self.row_order not in ROW_ORDERS:
            raise SpcwarpError(f"row_order must be one of {sorted(ROW_ORDERS)}, got {self.row_order!r}")
        object.__setattr__(self, "extra", dict(self.extra))

    @classmethod
    def from_camera(
        cls, camera: Camera, sun_direction: np.ndarray | None = None, **fields: Any
    ) -> FitsHeader:
        """A header holding ``camera`` (pose and intrinsics) and the Sun direction, plus ``fields``.

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.core.camera import Camera
        >>> from spcwarp.io.fits import FitsHeader
        >>> cam = Camera.look_at([1000.0, 0.0, 0.0], [0.0, 0.0, 0.0], focal_length=0.1,
        ...                      pixel_pitch=1e-5, width=8, height=6)
        >>> back = FitsHeader.from_camera(cam, [0.0, 0.0, 1.0]).camera(8, 6)
        >>> bool(np.allclose(back.axes, cam.axes, atol=1e-15)), back.position.tolist()
        (True, [1000.0, 0.0, 0.0])
        """
        return cls(
            spacecraft_position_m=camera.position,
            quaternion=matrix_to_quaternion(camera.axes),
            sun_direction=sun_direction,
            focal_length_m=camera.focal_length,
            pixel_pitch_m=camera.pixel_pitch,
            principal_point=camera.principal_point,
            **fields,
        )

    def camera(self, width: int, height: int) -> Camera | None:
        """The :class:`~spcwarp.core.camera.Camera` the header describes (None without a full geometry)."""
        parts = (self.spacecraft_position_m, self.quaternion, self.focal_length_m, self.pixel_pitch_m)
        if any(p is None for p in parts):
            return None
        pp = self.principal_point if self.principal_point is not None else (math.nan, math.nan)
        return Camera(
            self.spacecraft_position_m,
            quaternion_to_matrix(self.quaternion),
            self.focal_length_m,
            self.pixel_pitch_m,
            int(width),
            int(height),
            pp,
        )


def _cards(header: FitsHeader, order: str) -> list[tuple[str, Any, str]]:
    cards: list[tuple[str, Any, str]] = [("ROWORDER", ROW_ORDERS[order], "order of the stored rows")]
    if header.date_obs is not None:
        cards.append(("DATE-OBS", header.date_obs, "UTC of the image"))
    if header.exposure_s is not None:
        cards.append(("EXPTIME", header.exposure_s, "[s] exposure time"))
    for key, value, note in (
        ("INSTRUME", header.instrument, "instrument"),
        ("TARGET", header.target, "target body"),
        ("BODYFRM", header.body_frame, "body-fixed frame of the geometry"),
    ):
        if value is not None:
            cards.append((key, str(value), note))
    if header.spacecraft_position_m is not None:
        for k, v in zip("XYZ", header.spacecraft_position_m, strict=True):
            cards.append((f"SC_POS_{k}", float(v), "[m] spacecraft position, body frame"))
    if header.quaternion is not None:
        for k, v in enumerate(header.quaternion):
            cards.append((f"CAMQUAT{k}", float(v), "body-to-camera quaternion (SPICE)"))
    if header.sun_direction is not None:
        for k, v in zip("XYZ", header.sun_direction, strict=True):
            cards.append((f"SUN_DIR{k}", float(v), "unit vector to the Sun, body frame"))
    if header.focal_length_m is not None:
        cards.append(("FOCALLEN", header.focal_length_m, "[m] focal length"))
    if header.pixel_pitch_m is not None:
        cards.append(("PIXPITCH", header.pixel_pitch_m, "[m] pixel pitch"))
    if header.principal_point is not None:
        cards.append(("PPSAMPLE", header.principal_point[0], "[px] principal point sample"))
        cards.append(("PPLINE", header.principal_point[1], "[px] principal point line"))
    return cards


def write_fits(
    path: str | os.PathLike,
    image: np.ndarray,
    header: FitsHeader | None = None,
    *,
    row_order: str | None = None,
) -> Path:
    """Write a 2-D image and its header as a FITS file (primary HDU), atomically.

    Parameters
    ----------
    path : the ``.fits`` file
    image : (H, W) array, ``[line, sample]``, row 0 at the top; a dtype of :data:`FITS_DTYPES`
    header : FitsHeader, optional
    row_order : ``"bottom-up"`` (FITS convention) or ``"top-down"``, keyword-only; default
        ``header.row_order``

    Returns
    -------
    Path of the file

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from astropy.io import fits
    >>> from spcwarp.io.fits import write_fits
    >>> image = np.array([[1.0, 2.0], [3.0, 4.0]], np.float32)  # row 0 at the top
    >>> path = write_fits(pathlib.Path(tempfile.mkdtemp()) / "a.fits", image)
    >>> fits.getdata(path).tolist(), fits.getheader(path)["ROWORDER"]  # stored bottom row first
    ([[3.0, 4.0], [1.0, 2.0]], 'BOTTOM-UP')
    """
    fits = _astropy_fits()
    header = header or FitsHeader()
    order = header.row_order if row_order is None else row_order
    if order not in ROW_ORDERS:
        raise SpcwarpError(f"row_order must be one of {sorted(ROW_ORDERS)}, got {order!r}")
    arr = np.asarray(image)
    path = Path(path)
    if arr.ndim != 2:
        raise SpcwarpError(f"{path}: a FITS image must be 2-D (H, W), got shape {arr.shape}")
    if str(arr.dtype) not in FITS_DTYPES:
        raise SpcwarpError(f"{path}: FITS stores {', '.join(FITS_DTYPES)} losslessly, not {arr.dtype}")
    stored = np.ascontiguousarray(np.flipud(arr) if order == "bottom-up" else arr)
    hdu = fits.PrimaryHDU(stored)
    for key, value in header.extra.items():
        k = str(key).upper()
        if k in _OWN or k in _STRUCTURAL:
            continue
        hdu.header[k if len(k) <= 8 else f"HIERARCH {k}"] = value
    for key, value, note in _cards(header, order):
        hdu.header[key] = (value, note)
    with atomic_path(path) as tmp:
        hdu.writeto(tmp, output_verify="exception")
    return path


def _get(hdr: Any, key: str) -> Any:
    try:
        return hdr[key] if key in hdr else None
    except (ValueError, _astropy_fits().VerifyError):  # a card astropy cannot parse
        raise SpcwarpError(f"unparsable header card {key}") from None


def read_fits(
    path: str | os.PathLike, *, hdu: int | str | None = None, row_order: str | None = None
) -> tuple[np.ndarray, FitsHeader]:
    """Read a 2-D FITS image and its header.

    Parameters
    ----------
    path : the FITS file
    hdu : int or str, optional, keyword-only; the HDU (default: the first with a 2-D image)
    row_order : ``"bottom-up"`` or ``"top-down"``, optional, keyword-only; overrides ``ROWORDER``
        (default: the keyword, else ``"bottom-up"``, the FITS convention)

    Returns
    -------
    image : (H, W) array in the stored dtype (``BZERO``/``BSCALE`` applied by astropy), native byte
        order, ``[line, sample]`` with row 0 at the top
    header : FitsHeader (``row_order`` the order the file used)

    Raises
    ------
    InputFileError
        For a missing file, one that is not FITS, no 2-D image, a bad ``ROWORDER`` or header value.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from astropy.io import fits
    >>> from spcwarp.io.fits import read_fits
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "plain.fits"
    >>> fits.PrimaryHDU(np.array([[3, 4], [1, 2]], np.int16)).writeto(path)  # no ROWORDER
    >>> image, header = read_fits(path)
    >>> image.tolist(), header.row_order  # the FITS convention: first stored row at the bottom
    ([[1, 2], [3, 4]], 'bottom-up')
    >>> read_fits(path, row_order="top-down")[0].tolist()
    [[3, 4], [1, 2]]
    """
    fits = _astropy_fits()
    p = Path(path)
    if not p.is_file():
        raise InputFileError(str(p), "no such file (a FITS image)")
    try:
        with fits.open(p, memmap=False) as hdul:
            if hdu is not None:
                try:
                    chosen = hdul[hdu]
                except (KeyError, IndexError):
                    raise InputFileError(str(p), f"has no HDU {hdu!r}") from None
            else:
                chosen = next((h for h in hdul if h.data is not None and np.ndim(h.data) == 2), None)
                if chosen is None:
                    raise InputFileError(str(p), "holds no 2-D image")
            data = chosen.data
            if data is None or data.ndim != 2:
                raise InputFileError(str(p), f"HDU {hdu!r} is not a 2-D image")
            hdr = chosen.header.copy()
            data = np.array(data)
    except OSError as exc:
        raise InputFileError(str(p), f"not a readable FITS file ({exc})") from None
    if data.dtype.byteorder not in ("=", "|"):
        data = data.astype(data.dtype.newbyteorder("="))
    text = _get(hdr, "ROWORDER")
    order = row_order
    if order is None:
        if text is None:
            order = "bottom-up"
        else:
            by_value = {v: k for k, v in ROW_ORDERS.items()}
            order = by_value.get(str(text).strip().upper())
            if order is None:
                raise InputFileError(str(p), f"ROWORDER {text!r}: expected 'BOTTOM-UP' or 'TOP-DOWN'")
    elif order not in ROW_ORDERS:
        raise SpcwarpError(f"row_order must be one of {sorted(ROW_ORDERS)}, got {order!r}")
    image = np.ascontiguousarray(np.flipud(data) if order == "bottom-up" else data)

    def vec(keys: tuple[str, ...]) -> list | None:
        vals = [_get(hdr, k) for k in keys]
        return None if any(v is None for v in vals) else [float(v) for v in vals]

    pp = vec(("PPSAMPLE", "PPLINE"))
    extra = {}
    for card in hdr.cards:  # cards another writer left unparsable (an empty DATE) are passed over
        key = card.keyword
        if key in _OWN or key in _STRUCTURAL or key.startswith("NAXIS"):
            continue
        try:
            extra[key] = card.value
        except (ValueError, fits.VerifyError):
            continue
    target = _get(hdr, "TARGET")
    try:
        header = FitsHeader(
            date_obs=_get(hdr, "DATE-OBS"),
            exposure_s=_get(hdr, "EXPTIME"),
            instrument=_get(hdr, "INSTRUME"),
            target=target if target is not None else _get(hdr, "OBJECT"),
            body_frame=_get(hdr, "BODYFRM"),
            spacecraft_position_m=vec(("SC_POS_X", "SC_POS_Y", "SC_POS_Z")),
            quaternion=vec(("CAMQUAT0", "CAMQUAT1", "CAMQUAT2", "CAMQUAT3")),
            sun_direction=vec(("SUN_DIRX", "SUN_DIRY", "SUN_DIRZ")),
            focal_length_m=_get(hdr, "FOCALLEN"),
            pixel_pitch_m=_get(hdr, "PIXPITCH"),
            principal_point=tuple(pp) if pp is not None else None,
            row_order=order,
            extra=extra,
        )
    except (SpcwarpError, TypeError, ValueError) as exc:
        raise InputFileError(str(p), f"bad header value: {exc}") from None
    return image, header
