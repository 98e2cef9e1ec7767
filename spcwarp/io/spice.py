"""SPICE geometry through spiceypy (extra ``spice``): image geometry from kernels, DSK type 2 shapes, and
a synthetic campaign written as SPICE kernels (docs/spice-fits.md).

Every use of spiceypy in spcwarp is in this module. SPICE keeps one global kernel pool; spcwarp owns it
for the duration of each call: :func:`spice_pool` clears it (``kclear``) before loading and again on
exit, also on errors, so nothing leaks into later calls (do not mix these functions with your own
loaded spiceypy kernels). A SPICE error becomes one :class:`~spcwarp.core.errors.SpcwarpError` line
naming the file and the SPICE message.

Conventions
-----------
* Lengths in SPICE are km; everything spcwarp returns is in metres (DSK vertices optionally km).
* Times: a UTC string (parsed by ``str2et`` with the leapseconds kernel, :func:`leapseconds_kernel`)
  or a float: ephemeris time, TDB seconds past J2000.
* Instrument frame: +X along increasing sample, +Y along increasing line, +Z the boresight, so the
  rows of ``pxform(body_frame, instrument_frame, et)`` are the camera axes c1, c2, c3 of
  :class:`spcwarp.core.camera.Camera`. Other conventions are mapped with ``axes``: a (3, 3) rotation
  whose rows are c1, c2, c3 in instrument-frame coordinates (camera axes = ``axes @ pxform``).
* Instrument kernel keywords read (``ID`` = the instrument's NAIF code, e.g. ``INS-999100_...``):
  ``FOCAL_LENGTH`` (mm, required); ``PIXEL_PITCH`` (mm, ISIS style) or else ``PIXEL_SIZE``
  (micrometres by default, ``pixel_size_unit``; one value or two equal ones: square pixels);
  ``PIXEL_SAMPLES`` and ``PIXEL_LINES`` (else the image size must be given); ``CCD_CENTER``
  (sample, line) with pixel centres at integers 0 .. N-1 (NAIF style), so the spcwarp principal point
  is ``CCD_CENTER + 0.5`` (default: the image centre); ``FOV_FRAME`` names the instrument frame
  (else the frame named as the instrument).

The synthetic kernels (:func:`write_campaign_kernels`)
--------------------------------------------------------
The stage frame of a scene is taken as J2000. The body frame is a PCK frame with the IAU model
(pole right ascension and declination, prime meridian ``W = W0 + W1 d``) of the
:class:`spcwarp.core.spin.Spin` (a static body when there is none); the spacecraft and the Sun are
SPK type 9 (Lagrange) segments relative to the body centre in J2000, whose nodes are the image times
(plus one node a second before the first and after the last), so the states are reproduced there; the attitude is a CK type 3 segment of the spacecraft frame with
one record per image, and the instrument frame is a TK frame equal to it; an SCLK type 1 kernel
(TDB, 65536 ticks per second) gives the CK its clock; the IK holds the camera. Names and NAIF codes
are those of :class:`SpiceNames`.

Examples
--------
>>> from spcwarp.io.spice import leapseconds_kernel
>>> leapseconds_kernel().name
'naif0012.tls'
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import shutil
import threading
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spcwarp.core.atomic import atomic_path, write_text
from spcwarp.core.camera import Camera
from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.core.spin import Spin

__all__ = [
    "KERNELS_FORMAT",
    "KERNELS_MARKER",
    "DEFAULT_EPOCH_UTC",
    "SpiceNames",
    "SpiceInstrument",
    "SpiceView",
    "leapseconds_kernel",
    "utc_to_et",
    "spice_pool",
    "metakernel_files",
    "read_spice_geometry",
    "read_dsk_shape",
    "write_dsk",
    "write_campaign_kernels",
]

KERNELS_FORMAT = "spcwarp-spice-kernels"
"""The ``format`` of ``kernels.json``, the marker of a folder written by :func:`write_campaign_kernels`."""

KERNELS_MARKER = "kernels.json"
"""The marker file of a kernel folder: names, files, epoch and the image times (docs/spice-fits.md)."""

DEFAULT_EPOCH_UTC = "2025-01-01T00:00:00"
"""UTC of a scene's time 0 when a campaign is written as (or read from) SPICE kernels without one."""

AU_KM = 149597870.7
"""The astronomical unit, km."""

PAD_S = 1.0
"""Seconds by which the synthetic SPK and CK extend before the first and after the last image."""

TICKS_PER_SECOND = 65536
"""Clock ticks per second of the synthetic SCLK (two fields: seconds, 1/65536 s)."""

_POOL_LOCK = threading.Lock()


def _spice() -> Any:
    try:
        import spiceypy
    except ImportError:  # pragma: no cover - the extra is part of dev
        raise SpcwarpError("SPICE support needs spiceypy: pip install 'spcwarp[spice]'") from None
    return spiceypy


def leapseconds_kernel() -> Path:
    """The leapseconds kernel shipped with spcwarp (the public NAIF ``naif0012.tls`` table).

    Returns
    -------
    Path of ``spcwarp/data/naif0012.tls``
    """
    return Path(__file__).resolve().parent.parent / "data" / "naif0012.tls"


def _one_line(exc: BaseException) -> str:
    short = getattr(exc, "short", "") or ""
    long = getattr(exc, "long", "") or ""
    text = f"{short} {long}".strip() or str(exc)
    text = re.sub(r"\s+", " ", text)
    return text if len(text) <= 400 else text[:397] + "..."


@contextlib.contextmanager
def _spice_errors(where: str) -> Iterator[None]:
    sp = _spice()
    try:
        yield
    except sp.exceptions.SpiceyError as exc:
        raise SpcwarpError(f"{where}: SPICE: {_one_line(exc)}") from None


@contextlib.contextmanager
def spice_pool(kernels: Iterable[str | os.PathLike] = ()) -> Iterator[Any]:
    """Load ``kernels`` into a cleared SPICE pool for the body of the ``with``; clear it again on exit.

    Parameters
    ----------
    kernels : iterable of paths (text or binary kernels, loaded with ``furnsh`` in order)

    Yields
    ------
    the ``spiceypy`` module

    Raises
    ------
    SpcwarpError
        When another thread uses the pool, or a kernel cannot be loaded (one line).

    Examples
    --------
    >>> from spcwarp.io.spice import leapseconds_kernel, spice_pool
    >>> with spice_pool([leapseconds_kernel()]) as sp:
    ...     abs(round(float(sp.str2et("2000-01-01T11:58:55.816")), 3))  # J2000 in UTC
    0.0
    >>> with spice_pool() as sp:
    ...     sp.ktotal("ALL")  # nothing leaks from the earlier call
    0
    """
    sp = _spice()
    if not _POOL_LOCK.acquire(blocking=False):
        raise SpcwarpError(
            "the SPICE kernel pool is in use by another spcwarp call (SPICE is not thread-safe)"
        )
    try:
        sp.kclear()
        for k in kernels:
            with _spice_errors(str(k)):
                sp.furnsh(str(k))
        yield sp
    finally:
        sp.kclear()
        _POOL_LOCK.release()


def utc_to_et(utc: Sequence[str], *, kernels: Iterable[str | os.PathLike] | None = None) -> list[float]:
    """Ephemeris times (TDB seconds past J2000) of UTC strings, with the shipped leapseconds kernel.

    Parameters
    ----------
    utc : sequence of str (any form ``str2et`` reads, e.g. ISO 8601)
    kernels : kernels to load instead of :func:`leapseconds_kernel`, keyword-only (one must be an LSK)

    Returns
    -------
    list of float

    Raises
    ------
    SpcwarpError
        For a string SPICE cannot read as a time (one line naming it).

    Examples
    --------
    >>> from spcwarp.io.spice import utc_to_et
    >>> a, b = utc_to_et(["2016-12-31T23:59:59", "2017-01-01T00:00:00"])
    >>> round(b - a, 6)  # the leap second of 2016 December 31
    2.0
    """
    files = [leapseconds_kernel()] if kernels is None else list(kernels)
    out: list[float] = []
    with spice_pool(files) as sp:
        for text in utc:
            with _spice_errors(f"time {text!r}"):
                out.append(float(sp.str2et(str(text))))
    return out


def _pool_strings(sp: Any, name: str) -> list[str]:
    try:
        n, kind = sp.dtpool(name)
    except sp.exceptions.NotFoundError:
        return []
    if kind != "C":
        return []
    vals = sp.gcpool(name, 0, int(n), lenout=2048)
    out: list[str] = []
    pending = ""
    for v in vals:  # SPICE continues a string on the next element when it ends with '+'
        v = v.rstrip()
        if v.endswith("+"):
            pending += v[:-1]
            continue
        out.append(pending + v)
        pending = ""
    if pending:
        out.append(pending)
    return out


def metakernel_files(path: str | os.PathLike) -> list[Path]:
    """The kernels a meta-kernel loads, resolved (or the file itself when it is a plain kernel).

    ``KERNELS_TO_LOAD`` is read with ``PATH_SYMBOLS``/``PATH_VALUES`` substituted. A relative path is
    taken, as SPICE does, from the working directory; a kernel not found where the meta-kernel says is
    looked for relative to the meta-kernel's folder (so a kernel folder may be moved).

    Parameters
    ----------
    path : a meta-kernel (``KPL/MK``), or any single kernel

    Returns
    -------
    list of Path, in load order

    Raises
    ------
    InputFileError
        For a missing meta-kernel, or one that names a kernel found nowhere.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.io.spice import metakernel_files
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (folder / "a.tls").write_text("KPL/LSK\\n")
    >>> _ = (folder / "m.tm").write_text(
    ...     "KPL/MK\\n\\\\begindata\\nPATH_VALUES = ( '/moved/away' )\\nPATH_SYMBOLS = ( 'K' )\\n"
    ...     "KERNELS_TO_LOAD = ( '$K/a.tls' )\\n\\\\begintext\\n")
    >>> [p.name for p in metakernel_files(folder / "m.tm")]  # found beside the meta-kernel
    ['a.tls']
    """
    p = Path(path)
    if not p.is_file():
        raise InputFileError(str(p), "no such file (a SPICE meta-kernel)")
    with open(p, "rb") as f:
        head = f.read(8)
    if head.startswith((b"DAF/", b"DAS/", b"NAIF/")):
        return [p]
    with spice_pool() as sp:
        with _spice_errors(str(p)):
            sp.ldpool(str(p))
        names = _pool_strings(sp, "KERNELS_TO_LOAD")
        symbols = _pool_strings(sp, "PATH_SYMBOLS")
        values = _pool_strings(sp, "PATH_VALUES")
    if not names:
        return [p]
    if len(symbols) != len(values):
        raise InputFileError(str(p), "PATH_SYMBOLS and PATH_VALUES have different lengths")
    pairs = sorted(zip(symbols, values, strict=True), key=lambda sv: -len(sv[0]))
    here = p.resolve().parent
    out: list[Path] = []
    for raw in names:
        text = raw
        for sym, val in pairs:
            text = text.replace("$" + sym, val)
        cand = Path(text)
        tries = [cand] if cand.is_absolute() else [Path.cwd() / cand, here / cand]
        m = re.match(r"^\$[A-Za-z0-9_]+[/\\](.*)$", raw)
        if m:
            tries.append(here / m.group(1))
        tries.append(here / cand.name)
        found = next((t for t in tries if t.is_file()), None)
        if found is None:
            raise InputFileError(str(p), f"lists the kernel {raw!r} ({text}), which is not found")
        out.append(found)
    return out


# ---------------------------------------------------------------------------------------------------
# Reading image geometry
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SpiceInstrument:
    """A framing camera as an instrument kernel describes it (keywords in the module docstring).

    Attributes
    ----------
    code : int, the NAIF code of the instrument
    frame : str, the instrument frame
    focal_length : float, metres
    pixel_pitch : float, metres
    width, height : int or None, pixels (None when the IK gives none)
    principal_point : (2,) float or None, spcwarp continuous pixels (None: the image centre)
    """

    code: int
    frame: str
    focal_length: float
    pixel_pitch: float
    width: int | None
    height: int | None
    principal_point: tuple[float, float] | None


@dataclass(frozen=True)
class SpiceView:
    """The geometry of one image from SPICE.

    Attributes
    ----------
    et : float, TDB seconds past J2000
    utc : str, ISO UTC (microseconds)
    camera : spcwarp.core.camera.Camera
        Position W of the spacecraft (m) and camera axes in the body frame, intrinsics from the IK.
    sun_direction : (3,) float64, unit vector body centre -> Sun, body frame
    sun_distance_au : float
    """

    et: float
    utc: str
    camera: Camera
    sun_direction: np.ndarray
    sun_distance_au: float


def _code(sp: Any, name: str | int, what: str) -> int:
    if isinstance(name, (int, np.integer)):
        return int(name)
    text = str(name).strip()
    if re.fullmatch(r"[+-]?\d+", text):
        return int(text)
    try:
        return int(sp.bods2c(text))
    except sp.exceptions.NotFoundError:
        raise SpcwarpError(f"{what}: the loaded kernels know no body or instrument named {text!r}") from None


def _numbers(sp: Any, name: str) -> np.ndarray | None:
    try:
        n, kind = sp.dtpool(name)
    except sp.exceptions.NotFoundError:
        return None
    if kind != "N":
        raise SpcwarpError(f"kernel variable {name} must be numeric")
    return np.asarray(sp.gdpool(name, 0, int(n)), dtype=np.float64)


def _instrument(sp: Any, code: int, name: str, frame: str | None, pixel_size_unit: str) -> SpiceInstrument:
    pre = f"INS{code}_"
    focal = _numbers(sp, pre + "FOCAL_LENGTH")
    if focal is None or focal.size < 1 or not focal[0] > 0:
        raise SpcwarpError(f"--instrument {name}: the kernels give no positive {pre}FOCAL_LENGTH (mm)")
    pitch = _numbers(sp, pre + "PIXEL_PITCH")
    scale = 1e-3
    if pitch is None:
        pitch = _numbers(sp, pre + "PIXEL_SIZE")
        scale = {"um": 1e-6, "mm": 1e-3}[pixel_size_unit]
    if pitch is None or pitch.size < 1 or not np.all(pitch > 0):
        raise SpcwarpError(f"--instrument {name}: the kernels give no {pre}PIXEL_PITCH or {pre}PIXEL_SIZE")
    if pitch.size > 1 and abs(pitch[1] - pitch[0]) > 1e-12 * pitch[0]:
        raise SpcwarpError(f"--instrument {name}: {pre}PIXEL_SIZE {pitch.tolist()}: only square pixels")
    samples = _numbers(sp, pre + "PIXEL_SAMPLES")
    lines = _numbers(sp, pre + "PIXEL_LINES")
    center = _numbers(sp, pre + "CCD_CENTER")
    if frame is None:
        try:
            n, kind = sp.dtpool(pre + "FOV_FRAME")
            frame = sp.gcpool(pre + "FOV_FRAME", 0, 1)[0].strip() if kind == "C" else None
        except sp.exceptions.NotFoundError:
            frame = None
    if frame is None:
        frame = str(name).upper()
    if sp.namfrm(frame) == 0:
        raise SpcwarpError(f"--instrument {name}: the kernels define no frame {frame!r}")
    return SpiceInstrument(
        code=code,
        frame=frame,
        focal_length=float(focal[0]) * 1e-3,
        pixel_pitch=float(pitch[0]) * scale,
        width=int(samples[0]) if samples is not None else None,
        height=int(lines[0]) if lines is not None else None,
        principal_point=(float(center[0]) + 0.5, float(center[1]) + 0.5) if center is not None else None,
    )


def _to_et(sp: Any, t: str | float) -> float:
    if isinstance(t, str):
        return float(sp.str2et(t))
    v = float(t)
    if not math.isfinite(v):
        raise SpcwarpError(f"image time {t!r} is not finite")
    return v


def read_spice_geometry(
    metakernel: str | os.PathLike,
    times: Sequence[str | float],
    *,
    instrument: str,
    body: str,
    body_frame: str | None = None,
    observer: str | None = None,
    instrument_frame: str | None = None,
    abcorr: str = "NONE",
    axes: np.ndarray | None = None,
    size: tuple[int, int] | None = None,
    pixel_size_unit: str = "um",
    kernels: Iterable[str | os.PathLike] = (),
) -> list[SpiceView]:
    """The geometry of each image from SPICE kernels: camera in the body frame and Sun direction.

    Per time: ``W = -spkpos(body, et, body_frame, abcorr, observer)`` (m), camera axes
    ``axes @ pxfrm2(body_frame, instrument_frame, et - lt, et)`` (the body frame at the time light left
    it), Sun ``spkpos(SUN, et - lt, body_frame, abcorr, body)``; the intrinsics come from the IK
    (keywords in the module docstring). Float64 throughout.

    Parameters
    ----------
    metakernel : a meta-kernel (or one kernel), see :func:`metakernel_files`
    times : sequence of UTC strings or floats (ET, TDB s past J2000), one per image
    instrument : str, keyword-only; the instrument's NAIF name or code (``SPCWARP_CAMERA``)
    body : str, keyword-only; the target body's name or code
    body_frame : str, optional, keyword-only; default the body's frame (``cidfrm``)
    observer : str, optional, keyword-only; the spacecraft, default the instrument code // 1000
    instrument_frame : str, optional, keyword-only; default ``INS<code>_FOV_FRAME`` or the instrument name
    abcorr : str, keyword-only; SPICE aberration correction (``NONE``, ``LT``, ``LT+S``, ...)
    axes : (3, 3) float, optional, keyword-only; instrument-frame to camera-axes mapping (rows
        c1, c2, c3 in instrument coordinates), default identity
    size : (width, height) int, optional, keyword-only; used when the IK gives no PIXEL_SAMPLES/LINES
    pixel_size_unit : ``"um"`` or ``"mm"``, keyword-only; the unit of ``PIXEL_SIZE``
    kernels : further kernels loaded after the meta-kernel's, keyword-only

    Returns
    -------
    list of SpiceView, in the order of ``times``

    Raises
    ------
    InputFileError
        For a missing meta-kernel or kernel.
    SpcwarpError
        For unknown names, missing IK keywords, missing coverage (SPICE errors, one line).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.spice import read_spice_geometry, write_campaign_kernels
    >>> cams = [Camera.look_at([5000.0, 100.0 * k, 0.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                        pixel_pitch=1e-5, width=64, height=48) for k in range(3)]
    >>> files = write_campaign_kernels(pathlib.Path(tempfile.mkdtemp()), cams, [0.0, 60.0, 120.0],
    ...                                [[0.0, 0.6, 0.8]] * 3)
    >>> views = read_spice_geometry(files["metakernel"], [files["ets"][1]],
    ...                             instrument="SPCWARP_CAMERA", body="SPCWARP_BODY")
    >>> (np.round(views[0].camera.position, 6) + 0.0).tolist(), views[0].sun_direction.round(12).tolist()
    ([5000.0, 100.0, 0.0], [0.0, 0.6, 0.8])
    """
    mk = Path(metakernel)
    files = [*metakernel_files(mk), *(Path(k) for k in kernels)]
    if pixel_size_unit not in ("um", "mm"):
        raise SpcwarpError(f"pixel_size_unit must be 'um' or 'mm', got {pixel_size_unit!r}")
    a = np.eye(3) if axes is None else np.asarray(axes, dtype=np.float64).reshape(3, 3)
    if abs(np.linalg.det(a) - 1.0) > 1e-9 or np.abs(a @ a.T - np.eye(3)).max() > 1e-9:
        raise SpcwarpError("axes: must be a proper rotation (orthonormal rows, det +1)")
    views: list[SpiceView] = []
    with spice_pool(files) as sp, _spice_errors(str(mk)):
        ets = [_to_et(sp, t) for t in times]
        inst_code = _code(sp, instrument, "--instrument")
        body_code = _code(sp, body, "--body")
        if observer is None:
            if inst_code >= 0:
                raise SpcwarpError("--observer: needed when the instrument code is not negative")
            obs_code = -((-inst_code) // 1000)
        else:
            obs_code = _code(sp, observer, "--observer")
        if body_frame is None:
            try:
                body_frame = sp.cidfrm(body_code)[1]
            except sp.exceptions.NotFoundError:
                raise SpcwarpError(f"--body {body}: the kernels give it no body-fixed frame") from None
        elif sp.namfrm(body_frame) == 0:
            raise SpcwarpError(f"--body-frame: the kernels define no frame {body_frame!r}")
        inst = _instrument(sp, inst_code, str(instrument), instrument_frame, pixel_size_unit)
        width = inst.width if inst.width is not None else (size[0] if size else None)
        height = inst.height if inst.height is not None else (size[1] if size else None)
        if width is None or height is None:
            raise SpcwarpError(
                f"--instrument {instrument}: the kernels give no INS{inst_code}_PIXEL_SAMPLES/LINES "
                "and no image size is known"
            )
        if size is not None and (int(size[0]), int(size[1])) != (width, height):
            raise SpcwarpError(
                f"--instrument {instrument}: the IK says {width}x{height} pixels, the image is "
                f"{int(size[0])}x{int(size[1])}"
            )
        pp = inst.principal_point or (math.nan, math.nan)
        for et in ets:
            rel, lt = sp.spkpos(str(body_code), et, body_frame, abcorr, str(obs_code))
            lt = 0.0 if abcorr.strip().upper() == "NONE" else float(lt)  # spkpos gives it regardless
            m = np.asarray(sp.pxfrm2(body_frame, inst.frame, et - lt, et), dtype=np.float64)
            sun, _ = sp.spkpos("10", et - lt, body_frame, abcorr, str(body_code))
            sun = np.asarray(sun, dtype=np.float64)
            dist = float(np.linalg.norm(sun))
            if not dist > 0:
                raise SpcwarpError(f"{mk}: the Sun coincides with {body} at ET {et}")
            camera = Camera(
                -1000.0 * np.asarray(rel, dtype=np.float64),
                a @ m,
                inst.focal_length,
                inst.pixel_pitch,
                width,
                height,
                pp,
            )
            views.append(
                SpiceView(
                    et=et,
                    utc=str(sp.et2utc(et, "ISOC", 6)),
                    camera=camera,
                    sun_direction=sun / dist,
                    sun_distance_au=dist / AU_KM,
                )
            )
    return views


# ---------------------------------------------------------------------------------------------------
# DSK type 2
# ---------------------------------------------------------------------------------------------------
def _shape_arrays(shape: Any, unit: str) -> tuple[np.ndarray, np.ndarray, int]:
    """(vertices km, plates 0-based, data class) of a ShapeModel, TriangleMesh or (vertices, plates)."""
    from spcwarp.core.mesh import TriangleMesh
    from spcwarp.core.shapemodel import ShapeModel, unit_scale

    if isinstance(shape, ShapeModel):
        mesh = shape.to_mesh(unit="km", albedo=False)
        return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.triangles, np.int64), 1
    if isinstance(shape, TriangleMesh):
        return np.asarray(shape.vertices, np.float64) / 1000.0, np.asarray(shape.triangles, np.int64), 2
    try:
        verts, plates = shape
    except (TypeError, ValueError):
        raise SpcwarpError("shape must be a ShapeModel, a TriangleMesh or (vertices, plates)") from None
    scale = unit_scale(unit) / 1000.0
    v = np.asarray(verts, dtype=np.float64).reshape(-1, 3) * scale
    return v, np.asarray(plates, dtype=np.int64).reshape(-1, 3), 2


def write_dsk(
    path: str | os.PathLike,
    shape: Any,
    *,
    body: str | int,
    frame: str,
    surface_id: int = 1,
    unit: str = "m",
    kernels: Iterable[str | os.PathLike] = (),
) -> Path:
    """Write a shape as a DSK type 2 (plate model) file, atomically.

    Parameters
    ----------
    path : the ``.bds`` file
    shape : spcwarp.core.shapemodel.ShapeModel (an ICQ model / GTM: its triangles
        :meth:`~spcwarp.core.shapemodel.ShapeModel.triangles` on its distinct vertices, written in km
        exactly as ``to_mesh(unit="km")`` gives them; data class 1, a single-valued surface), a
        :class:`~spcwarp.core.mesh.TriangleMesh` (metres) or ``(vertices (n, 3), plates (m, 3)
        0-based)`` in ``unit`` (data class 2, a general surface)
    body : NAIF name or code of the centre, keyword-only
    frame : the body-fixed frame name, keyword-only (it must be known: built in, or in ``kernels``)
    surface_id : int, keyword-only
    unit : ``"m"`` or ``"km"``, keyword-only; the unit of a ``(vertices, plates)`` pair
    kernels : kernels that define ``body`` and ``frame`` when they are not built in, keyword-only

    Returns
    -------
    Path of the file

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.io.spice import read_dsk_shape, write_dsk
    >>> model = ShapeModel.ellipsoid(3, 0.5, 0.4, 0.3, unit="km")
    >>> path = write_dsk(pathlib.Path(tempfile.mkdtemp()) / "body.bds", model, body=2000433,
    ...                  frame="IAU_EROS")
    >>> vertices, plates = read_dsk_shape(path, unit="km")
    >>> bool(np.array_equal(plates, model.triangles())), vertices.shape
    (True, (56, 3))
    """
    verts, plates, dclass = _shape_arrays(shape, unit)
    if len(verts) < 3 or len(plates) < 1:
        raise SpcwarpError("shape: a DSK needs at least 3 vertices and one plate")
    if not np.all(np.isfinite(verts)):
        raise SpcwarpError("shape: vertices must be finite")
    if plates.min() < 0 or plates.max() >= len(verts):
        raise SpcwarpError("shape: plate vertex indices out of range")
    path = Path(path)
    with spice_pool(list(kernels)) as sp, _spice_errors(str(path)):
        center = _code(sp, body, "--body")
        if sp.namfrm(frame) == 0:
            raise SpcwarpError(f"frame {frame!r} is not known (give the frame kernel that defines it)")
        verts = np.array(verts, dtype=np.float64, order="C")  # writable copies for ctypes
        p1 = np.array(plates + 1, dtype=np.int32, order="C")
        npl = len(p1)
        nvox = max(200000, 24 * npl)  # workspace and voxel-plate lists: a few voxels per plate
        spxisz = 400000 + 2 * nvox + 6 * npl + len(verts)
        spaixd, spaixi = sp.dskmi2(verts, p1, 5.0, 4, nvox, nvox, nvox, False, spxisz)
        corpar = np.zeros(10)
        mn3, mx3 = sp.dskrb2(verts, p1, 1, corpar)
        year = sp.jyear()
        with atomic_path(path) as tmp:
            handle = sp.dskopn(str(tmp), "spcwarp shape", 0)
            try:
                sp.dskw02(
                    handle, center, int(surface_id), dclass, frame, 1, corpar,
                    -math.pi, math.pi, -math.pi / 2, math.pi / 2, mn3, mx3,
                    -100 * year, 100 * year, verts, p1, spaixd, spaixi,
                )  # fmt: skip
            finally:
                sp.dskcls(handle, True)
    return path


def read_dsk_shape(path: str | os.PathLike, *, unit: str = "m") -> tuple[np.ndarray, np.ndarray]:
    """Vertices and plates of a DSK type 2 file (all segments, joined in file order).

    Parameters
    ----------
    path : the ``.bds`` file
    unit : ``"m"`` (default) or ``"km"`` (the file's own unit, exact), keyword-only

    Returns
    -------
    vertices : (n, 3) float64 in ``unit``, body-fixed frame of the segment
    plates : (m, 3) int64, 0-based vertex indices, in the file's order

    Raises
    ------
    InputFileError
        For a missing file, one that is not a DSK, or a segment of another type.

    Examples
    --------
    See :func:`write_dsk`.
    """
    from spcwarp.core.shapemodel import unit_scale

    p = Path(path)
    if not p.is_file():
        raise InputFileError(str(p), "no such file (a DSK)")
    scale = 1000.0 / unit_scale(unit)
    verts: list[np.ndarray] = []
    plates: list[np.ndarray] = []
    with spice_pool() as sp, _spice_errors(str(p)):
        handle = sp.dasopr(str(p))
        try:
            try:
                dla = sp.dlabfs(handle)
            except sp.exceptions.NotFoundError:
                raise InputFileError(str(p), "holds no DSK segment") from None
            offset = 0
            while True:
                desc = sp.dskgd(handle, dla)
                if int(desc.dtype) != 2:
                    raise InputFileError(
                        str(p), f"segment of DSK type {int(desc.dtype)}; only type 2 is read"
                    )
                nv, npl = sp.dskz02(handle, dla)
                v = np.asarray(sp.dskv02(handle, dla, 1, nv), dtype=np.float64).reshape(-1, 3)
                pl = np.asarray(sp.dskp02(handle, dla, 1, npl), dtype=np.int64).reshape(-1, 3)
                verts.append(v)
                plates.append(pl - 1 + offset)
                offset += len(v)
                try:
                    dla = sp.dlafns(handle, dla)
                except sp.exceptions.NotFoundError:
                    break
        finally:
            sp.dascls(handle)
    v = np.concatenate(verts)
    return (v if scale == 1.0 else v * scale), np.concatenate(plates)


# ---------------------------------------------------------------------------------------------------
# Writing a synthetic campaign
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SpiceNames:
    """NAIF names and codes of the synthetic kernels (:func:`write_campaign_kernels`).

    Attributes
    ----------
    body_name : str; default ``"SPCWARP_BODY"``
    body_id : int; default 2999999 (a code free in NAIF's asteroid range)
    body_frame : str; default ``"SPCWARP_BODY_FIXED"`` (a PCK frame)
    body_frame_id : int; default 1999999
    spacecraft_name : str; default ``"SPCWARP_SC"``
    spacecraft_id : int < 0; default -999 (also the SCLK code)
    instrument_name : str; default ``"SPCWARP_CAMERA"`` (also the instrument frame)
    instrument_id : int; default -999100 (spacecraft_id * 1000 - 100)

    The spacecraft frame is ``<spacecraft_name>_SPACECRAFT`` with code ``spacecraft_id * 1000``.
    """

    body_name: str = "SPCWARP_BODY"
    body_id: int = 2999999
    body_frame: str = "SPCWARP_BODY_FIXED"
    body_frame_id: int = 1999999
    spacecraft_name: str = "SPCWARP_SC"
    spacecraft_id: int = -999
    instrument_name: str = "SPCWARP_CAMERA"
    instrument_id: int = -999100

    def __post_init__(self) -> None:
        for name in ("body_name", "body_frame", "spacecraft_name", "instrument_name"):
            value = getattr(self, name)
            if not re.fullmatch(r"[A-Z][A-Z0-9_]{0,31}", str(value)):
                raise SpcwarpError(f"SPICE name {name}={value!r}: use 1-32 capitals, digits or '_'")
        if not self.spacecraft_id < 0:
            raise SpcwarpError(f"spacecraft_id must be negative, got {self.spacecraft_id}")
        if not self.spacecraft_id * 1000 - 1000 < self.instrument_id < self.spacecraft_id * 1000:
            raise SpcwarpError(
                "instrument_id must lie in (spacecraft_id * 1000 - 1000, spacecraft_id * 1000)"
            )
        if self.body_id <= 10 or self.body_frame_id <= 0:
            raise SpcwarpError("body_id must be > 10 and body_frame_id > 0")

    @property
    def bus_frame(self) -> str:
        """Name of the spacecraft (CK) frame."""
        return f"{self.spacecraft_name}_SPACECRAFT"

    @property
    def bus_id(self) -> int:
        """Code of the spacecraft (CK) frame."""
        return self.spacecraft_id * 1000

    def to_dict(self) -> dict:
        """JSON-ready dict of every field."""
        return asdict(self)


def _num(x: float) -> str:
    return f"{float(x):.17e}"


def _spice_string(text: str, width: int = 60) -> str:
    """A kernel string value, split with '+' continuations so no line gets too long."""
    parts = [text[i : i + width] for i in range(0, len(text), width)] or [""]
    quoted = [f"'{p}+'" for p in parts[:-1]] + [f"'{parts[-1]}'"]
    return "\n                       ".join(quoted)


def _fk_text(n: SpiceNames) -> str:
    sc, bus, ins, bf = n.spacecraft_id, n.bus_id, n.instrument_id, n.body_frame_id
    return f"""KPL/FK

Frames of a synthetic spcwarp campaign: the body-fixed PCK frame {n.body_frame}, the spacecraft CK
frame {n.bus_frame} and the instrument frame {n.instrument_name} (equal to it: +X along increasing
sample, +Y along increasing line, +Z the boresight).

\\begindata

NAIF_BODY_NAME          += ( '{n.body_name}', '{n.spacecraft_name}', '{n.instrument_name}' )
NAIF_BODY_CODE          += ( {n.body_id}, {sc}, {ins} )

FRAME_{n.body_frame}     = {bf}
FRAME_{bf}_NAME          = '{n.body_frame}'
FRAME_{bf}_CLASS         = 2
FRAME_{bf}_CLASS_ID      = {n.body_id}
FRAME_{bf}_CENTER        = {n.body_id}
OBJECT_{n.body_id}_FRAME = '{n.body_frame}'

FRAME_{n.bus_frame}      = {bus}
FRAME_{bus}_NAME         = '{n.bus_frame}'
FRAME_{bus}_CLASS        = 3
FRAME_{bus}_CLASS_ID     = {bus}
FRAME_{bus}_CENTER       = {sc}
CK_{bus}_SCLK            = {sc}
CK_{bus}_SPK             = {sc}

FRAME_{n.instrument_name} = {ins}
FRAME_{ins}_NAME         = '{n.instrument_name}'
FRAME_{ins}_CLASS        = 4
FRAME_{ins}_CLASS_ID     = {ins}
FRAME_{ins}_CENTER       = {sc}
TKFRAME_{ins}_RELATIVE   = '{n.bus_frame}'
TKFRAME_{ins}_SPEC       = 'MATRIX'
TKFRAME_{ins}_MATRIX     = ( 1 0 0 0 1 0 0 0 1 )

\\begintext
"""


def _ik_text(n: SpiceNames, cam: Camera) -> str:
    i = n.instrument_id
    hx = 0.5 * cam.width * cam.pixel_pitch / cam.focal_length
    hy = 0.5 * cam.height * cam.pixel_pitch / cam.focal_length
    corners = " ".join(f"{_num(x)} {_num(y)} 1.0" for x, y in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)))
    return f"""KPL/IK

Camera {n.instrument_name} of a synthetic spcwarp campaign: a pinhole camera. FOCAL_LENGTH in mm,
PIXEL_SIZE in micrometres (square pixels), CCD_CENTER (sample, line) with pixel centres at integers
0 .. N-1 (spcwarp principal point = CCD_CENTER + 0.5).

\\begindata

INS{i}_FOCAL_LENGTH        = {_num(cam.focal_length * 1e3)}
INS{i}_PIXEL_SIZE          = ( {_num(cam.pixel_pitch * 1e6)} {_num(cam.pixel_pitch * 1e6)} )
INS{i}_PIXEL_SAMPLES       = {cam.width}
INS{i}_PIXEL_LINES         = {cam.height}
INS{i}_CCD_CENTER          = ( {_num(cam.principal_point[0] - 0.5)} {_num(cam.principal_point[1] - 0.5)} )
INS{i}_FOV_SHAPE           = 'RECTANGLE'
INS{i}_FOV_FRAME           = '{n.instrument_name}'
INS{i}_BORESIGHT           = ( 0.0 0.0 1.0 )
INS{i}_FOV_CLASS_SPEC      = 'CORNERS'
INS{i}_FOV_BOUNDARY_CORNERS = ( {corners} )

\\begintext
"""


def _iau_angles(spin: Spin, epoch_et: float) -> tuple[float, float, float, float, float]:
    """(RA, Dec, W0, W1, JED) of the IAU model equal to ``spin`` with t = et - epoch_et: degrees, W1 per
    day, W0 at the constants' epoch JED (a whole Julian day near the campaign, exact in float64, so
    that ``W1 d`` stays small and SPICE evaluates the spin to float64 rounding)."""
    pm = spin.pole_matrix()
    node = pm[:, 0]
    ra = math.degrees(math.atan2(node[1], node[0])) - 90.0
    dec = math.degrees(math.asin(max(-1.0, min(1.0, float(spin.pole[2])))))
    days = float(round(epoch_et / 86400.0))
    w0 = math.fmod(math.degrees(spin.phase + spin.rate * (days * 86400.0 - epoch_et)), 360.0)
    w1 = math.degrees(spin.rate) * 86400.0
    return ra, dec, w0, w1, 2451545.0 + days


def _pck_text(n: SpiceNames, spin: Spin, epoch_et: float) -> str:
    ra, dec, w0, w1, jed = _iau_angles(spin, epoch_et)
    b = n.body_id
    return f"""KPL/PCK

Rotation of {n.body_name} (a uniform spin, spcwarp.core.spin.Spin, in the IAU form: J2000 to body is
[W]_3 [90 - DEC]_1 [90 + RA]_3, W = W0 + W1 d, d in days past the constants' epoch JED {jed!r}
(TDB); degrees).

\\begindata

BODY{b}_CONSTANTS_JED_EPOCH = {_num(jed)}
BODY{b}_POLE_RA  = ( {_num(ra)} 0.0 0.0 )
BODY{b}_POLE_DEC = ( {_num(dec)} 0.0 0.0 )
BODY{b}_PM       = ( {_num(w0)} {_num(w1)} 0.0 )

\\begintext
"""


def _sclk_text(n: SpiceNames, clock_et0: float) -> str:
    s = -n.spacecraft_id
    return f"""KPL/SCLK

Clock of {n.spacecraft_name}: two fields (seconds, 1/{TICKS_PER_SECOND} s), one partition, TDB
parallel time; tick 0 is ET {clock_et0!r} (TDB seconds past J2000).

\\begindata

SCLK_KERNEL_ID           = ( @2000-01-01/00:00:00 )
SCLK_DATA_TYPE_{s}        = ( 1 )
SCLK01_TIME_SYSTEM_{s}    = ( 1 )
SCLK01_N_FIELDS_{s}       = ( 2 )
SCLK01_MODULI_{s}         = ( 4294967296 {TICKS_PER_SECOND} )
SCLK01_OFFSETS_{s}        = ( 0 0 )
SCLK01_OUTPUT_DELIM_{s}   = ( 1 )
SCLK_PARTITION_START_{s}  = ( 0.0 )
SCLK_PARTITION_END_{s}    = ( 2.81474976710655E+14 )
SCLK01_COEFFICIENTS_{s}   = ( 0.0 {_num(clock_et0)} 1.0 )

\\begintext
"""


def _metakernel_text(folder_value: str, files: Sequence[str]) -> str:
    listed = "\n                     ".join(f"'$KERNELS/{f}'" for f in files)
    return f"""KPL/MK

Meta-kernel of a synthetic spcwarp campaign. spcwarp also finds the kernels beside this file when the
folder has moved.

\\begindata

PATH_VALUES     = ( {_spice_string(folder_value)} )
PATH_SYMBOLS    = ( 'KERNELS' )
KERNELS_TO_LOAD = ( {listed} )

\\begintext
"""


def _lagrange_degree(n: int) -> int:
    d = min(7, n - 1)
    return d if d % 2 == 1 else max(1, d - 1)


def write_campaign_kernels(
    folder: str | os.PathLike,
    cameras: Sequence[Camera],
    times: Sequence[float],
    sun_dirs: Sequence[Sequence[float]],
    spin: Spin | None = None,
    *,
    epoch_utc: str = DEFAULT_EPOCH_UTC,
    sun_distances_au: Sequence[float | None] | None = None,
    names: SpiceNames | None = None,
    image_names: Sequence[str] | None = None,
    shape: Any = None,
    path_value: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Write a synthetic campaign as SPICE kernels (SPK, CK, FK, IK, PCK, SCLK, LSK, DSK) and a meta-kernel.

    ``folder`` receives ``naif0012.tls``, ``campaign.tf`` (FK), ``camera.ti`` (IK), ``body.tpc``
    (PCK), ``spacecraft.tsc`` (SCLK), ``campaign.bsp`` (SPK: spacecraft and Sun relative to the body,
    type 9 with the image times as nodes, padded by :data:`PAD_S` at both ends), ``campaign.bc`` (CK
    type 3, one record per image and the padding),
    optionally ``body.bds`` (DSK type 2 of ``shape``), ``campaign.tm`` (the meta-kernel) and
    :data:`KERNELS_MARKER` (names, epoch, and per image its name, ``time_s``, ET and UTC). Each file
    is written atomically; the caller owns the folder (commands wrap it in
    :func:`spcwarp.core.atomic.output_directory`). Reading the kernels back with
    :func:`read_spice_geometry` at the image ETs gives the cameras and Sun directions back to float64
    rounding (~1e-12 relative).

    Parameters
    ----------
    folder : the folder to write into (created if missing)
    cameras : sequence of Camera, body frame (one intrinsic model: the same focal length, pixel
        pitch, size and principal point for all)
    times : sequence of float, seconds from the scene epoch (distinct)
    sun_dirs : sequence of (3,) unit vectors body -> Sun, body frame
    spin : Spin, optional; the body's rotation in J2000 (the stage frame); None = a static body
    epoch_utc : str, keyword-only; the UTC of time 0
    sun_distances_au : sequence of float or None, keyword-only; default 1 AU
    names : SpiceNames, keyword-only
    image_names : sequence of str, keyword-only; recorded in the marker (default ``image_NNNN``)
    shape : ShapeModel, TriangleMesh or None, keyword-only; written as ``body.bds`` (DSK type 2)
    path_value : the folder path written into the meta-kernel's ``PATH_VALUES``, keyword-only
        (default ``folder`` resolved; commands that write into a temporary give the final path)

    Returns
    -------
    dict: ``metakernel`` (Path), ``files`` (list of Path), ``ets`` (list of float, per image),
    ``utc`` (list of str), ``names`` (SpiceNames)

    Raises
    ------
    SpcwarpError
        For mismatched lengths, cameras with different intrinsics, repeated times with different
        geometry, non-finite input.

    Examples
    --------
    See :func:`read_spice_geometry`.
    """
    from spcwarp.io.jsonfile import write_json

    names = names or SpiceNames()
    cams = list(cameras)
    n = len(cams)
    if n == 0:
        raise SpcwarpError("a campaign needs at least one camera")
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    suns = np.asarray(sun_dirs, dtype=np.float64).reshape(-1, 3)
    if len(t) != n or len(suns) != n:
        raise SpcwarpError(
            f"{n} cameras, {len(t)} times and {len(suns)} Sun directions: one of each per image"
        )
    if not np.all(np.isfinite(t)) or not np.all(np.isfinite(suns)):
        raise SpcwarpError("times and Sun directions must be finite")
    if np.abs(np.linalg.norm(suns, axis=1) - 1.0).max() > 1e-9:
        raise SpcwarpError("Sun directions must be unit vectors")
    dist = (
        [1.0] * n if sun_distances_au is None else [1.0 if d is None else float(d) for d in sun_distances_au]
    )
    if len(dist) != n or not all(math.isfinite(d) and d > 0 for d in dist):
        raise SpcwarpError("sun_distances_au: one positive number (or None) per image")
    ref = cams[0]
    for c in cams:
        if getattr(c, "kmatrix", None) is not None or getattr(c, "distortion", None) is not None:
            raise SpcwarpError(
                "the IK written here holds a pinhole camera only; cameras with a K-matrix or distortion are not written"
            )
    for c in cams[1:]:
        same = (c.focal_length, c.pixel_pitch, c.width, c.height, c.principal_point) == (
            ref.focal_length, ref.pixel_pitch, ref.width, ref.height, ref.principal_point,
        )  # fmt: skip
        if not same:
            raise SpcwarpError(
                "the cameras differ in focal length, pixel pitch, size or principal point: one IK"
            )
    labels = list(image_names) if image_names is not None else [f"image_{k:04d}" for k in range(n)]
    if len(labels) != n:
        raise SpcwarpError("image_names: one per camera")
    order = np.argsort(t, kind="stable")
    # one node per distinct time: images at the same time must share the geometry
    nodes: list[int] = []
    for k in order:
        if nodes and t[k] == t[nodes[-1]]:
            j = nodes[-1]
            if not (
                np.array_equal(cams[k].position, cams[j].position)
                and np.array_equal(cams[k].axes, cams[j].axes)
                and np.array_equal(suns[k], suns[j])
                and dist[k] == dist[j]
            ):
                raise SpcwarpError(
                    f"images {labels[j]!r} and {labels[k]!r} have the same time {t[k]!r} but different "
                    "geometry; one spacecraft cannot be in two places"
                )
            continue
        nodes.append(int(k))
    spin = spin if spin is not None else Spin()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lsk = folder / "naif0012.tls"
    fk, ik, pck, sclk = (folder / x for x in ("campaign.tf", "camera.ti", "body.tpc", "spacecraft.tsc"))
    spk, ck, dsk, mk = (folder / x for x in ("campaign.bsp", "campaign.bc", "body.bds", "campaign.tm"))
    with atomic_path(lsk) as tmp:
        shutil.copyfile(leapseconds_kernel(), tmp)
    with spice_pool([lsk]) as sp, _spice_errors(f"epoch {epoch_utc!r}"):
        epoch_et = float(sp.str2et(epoch_utc))
    ets = epoch_et + t
    clock_et0 = math.floor(float(ets.min()) / 86400.0) * 86400.0 - 86400.0
    write_text(fk, _fk_text(names))
    write_text(ik, _ik_text(names, ref))
    write_text(pck, _pck_text(names, spin, epoch_et))
    write_text(sclk, _sclk_text(names, clock_et0))
    node_t = t[nodes]
    node_et = ets[nodes]
    rots = [spin.rotation(float(tk)) for tk in node_t]  # body -> J2000
    sc_pos = np.stack([r @ cams[k].position for r, k in zip(rots, nodes, strict=True)]) / 1000.0
    sun_pos = np.stack([r @ suns[k] * dist[k] * AU_KM for r, k in zip(rots, nodes, strict=True)])
    cmats = np.stack([cams[k].axes @ r.T for r, k in zip(rots, nodes, strict=True)])  # J2000 -> camera

    # one padding node PAD seconds before the first image and after the last (linear extrapolation
    # for the SPK, the end attitude for the CK), so that times a rounding away from the first or last
    # image (a UTC string) are covered; the image nodes themselves are reproduced exactly
    def vel(pos: np.ndarray) -> np.ndarray:
        return np.gradient(pos, node_et, axis=0) if len(node_et) > 1 else np.zeros_like(pos)

    def padded(pos: np.ndarray) -> np.ndarray:
        v = vel(pos)
        p = np.vstack([pos[:1] - PAD_S * v[:1], pos, pos[-1:] + PAD_S * v[-1:]])
        return np.ascontiguousarray(np.hstack([p, np.vstack([v[:1], v, v[-1:]])]))

    sc_states, sun_states = padded(sc_pos), padded(sun_pos)
    pad_et = np.concatenate([[node_et[0] - PAD_S], node_et, [node_et[-1] + PAD_S]])
    pad_c = np.concatenate([cmats[:1], cmats, cmats[-1:]])
    degree = _lagrange_degree(len(pad_et))

    files = [lsk, fk, ik, pck, sclk, spk, ck]
    with spice_pool([lsk, fk, pck, sclk]) as sp, _spice_errors(str(folder)):
        with atomic_path(spk) as tmp:
            h = sp.spkopn(str(tmp), "spcwarp campaign", 0)
            try:
                first, last = float(pad_et[0]), float(pad_et[-1])
                sp.spkw09(h, names.spacecraft_id, names.body_id, "J2000", first, last, "spacecraft",
                          degree, len(pad_et), sc_states, np.ascontiguousarray(pad_et))  # fmt: skip
                sp.spkw09(h, 10, names.body_id, "J2000", first, last, "sun", degree, len(pad_et),
                          sun_states, np.ascontiguousarray(pad_et))  # fmt: skip
            finally:
                sp.spkcls(h)
        ticks = np.array([sp.sce2c(names.spacecraft_id, float(e)) for e in pad_et])
        quats = np.stack([sp.m2q(c) for c in pad_c])
        with atomic_path(ck) as tmp:
            h = sp.ckopn(str(tmp), "spcwarp campaign", 0)
            try:
                sp.ckw03(h, float(ticks[0]), float(ticks[-1]), names.bus_id, "J2000", False, "attitude",
                         len(ticks), ticks, np.ascontiguousarray(quats), np.zeros((len(ticks), 3)), 1,
                         np.array([ticks[0]]))  # fmt: skip
            finally:
                sp.ckcls(h)
        utc = [str(sp.et2utc(float(e), "ISOC", 9)) for e in ets]
    if shape is not None:
        write_dsk(dsk, shape, body=names.body_id, frame=names.body_frame, kernels=[fk])
        files.append(dsk)
    value = str(Path(path_value) if path_value is not None else folder.resolve())
    write_text(mk, _metakernel_text(value, [f.name for f in files]))
    files.append(mk)
    marker = {
        "format": KERNELS_FORMAT,
        "version": 1,
        "metakernel": mk.name,
        "epoch_utc": epoch_utc,
        "epoch_et": epoch_et,
        "names": names.to_dict(),
        "files": [f.name for f in files],
        "images": [
            {"name": labels[k], "time_s": float(t[k]), "et": float(ets[k]), "utc": utc[k]} for k in range(n)
        ],
    }
    write_json(folder / KERNELS_MARKER, marker, indent=1)
    return {"metakernel": mk, "files": files, "ets": [float(e) for e in ets], "utc": utc, "names": names}
