"""SPC files to and from the project's types (docs/spc-files.md, "Conversions").

- SUMFILE <-> :class:`spcwarp.core.camera.Camera` (:func:`sum_to_camera`, :func:`camera_to_sum`,
  :func:`with_pose`) and <-> :class:`spcwarp.io.images.ImageMeta` (:func:`sum_to_meta`).
- MAP <-> :class:`spcwarp.core.lmaptype.LMap` (:func:`map_to_lmap`, :func:`lmap_to_map`), LMK from an
  L-map (:func:`lmap_to_lmk`).

Units and conventions:

- ``W = -1000 SCOBJ`` m; the camera axes are the rows CX, CY, CZ; ``focal_length = MMFL / 1000`` m.
- Pixels: SPC's 1-based pixel ``px`` is spcwarp's continuous coordinate ``+ 0.5`` (spcwarp's pixel
  ``[row, col]`` is centred at ``(col + 0.5, row + 0.5)``), so the principal point is
  ``(CTR1 - 0.5, CTR2 - 0.5)``; measured rows convert the same way (:func:`spc_to_pixel`).
- K-matrix: px/mm -> px/m (K13, K23: px/mm^2 -> px/m^2); the pixel pitch is
  ``1 / sqrt(|det K[:, :2]|)``. D1..D4: D1 as is, D2 per mm^2 -> per m^2, D3 and D4 per mm -> per m.
  A camera without a K-matrix field is built when K is ``[[k, 0, 0], [0, k, 0]]`` with ``k > 0`` and
  no distortion; other SUMFILEs need :class:`~spcwarp.core.camera.Camera`'s ``kmatrix`` and
  ``distortion`` fields (used when the installed Camera has them).
- MAP pixel ``(I, J)`` is at ``V + SCALE (I UY + J UX + h UZ)``; the L-map has rows ``u1 = UX``,
  ``u2 = UY``, ``u3 = UZ``, so L-map pixel ``(i, j) = (J, I)`` and the L-map's arrays are the file's
  arrays transposed. Centre in m = 1000 V, scale in m = 1000 SCALE, heights in m = 1000 SCALE h.
- Times: ``time_s`` is UTC seconds since 2000-01-01 12:00:00 UTC (leap seconds not counted).

Examples
--------
>>> import numpy as np
>>> from spcwarp.io.spc import SumFile
>>> from spcwarp.io.spcconvert import sum_to_camera
>>> s = SumFile(name="P", utc="2020 JAN 01 00:00:00.000", npx=64, nln=48, mmfl=100.0, ctr=(32.5, 24.5),
...             scobj=(0.0, 0.0, 10.0), cx=(1.0, 0.0, 0.0), cy=(0.0, 1.0, 0.0), cz=(0.0, 0.0, 1.0),
...             sz=(0.0, 0.0, 1.0), kmat=(100.0, 0.0, 0.0, 0.0, 100.0, 0.0))
>>> cam = sum_to_camera(s)
>>> (cam.position + 0.0).tolist(), cam.focal_length, cam.pixel_pitch, cam.principal_point
([0.0, 0.0, -10000.0], 0.1, 1e-05, (32.0, 24.0))
"""

from __future__ import annotations

import dataclasses
import datetime
import math

import numpy as np

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.io.spc import LmkFile, MapFile, NomFile, SumFile, format_utc, parse_utc

SPC_EPOCH = datetime.datetime(2000, 1, 1, 12, 0, 0)
"""The origin of ``time_s`` for images read from SPC files (UTC; leap seconds not counted)."""

_K_SCALE = np.array([[1e3, 1e3, 1e6], [1e3, 1e3, 1e6]])
"""px/mm -> px/m (columns 1-2) and px/mm^2 -> px/m^2 (column 3)."""

_D_SCALE = np.array([1.0, 1e6, 1e3, 1e3])
"""D1 (none), D2 per mm^2 -> per m^2, D3 and D4 per mm -> per m."""

__all__ = [
    "SPC_EPOCH",
    "camera_has_kmatrix",
    "nearest_rotation",
    "utc_to_seconds",
    "seconds_to_utc",
    "spc_to_pixel",
    "pixel_to_spc",
    "sum_to_camera",
    "camera_to_sum",
    "with_pose",
    "sum_to_meta",
    "meta_to_sum",
    "map_to_lmap",
    "lmap_to_map",
    "lmap_to_lmk",
]


def camera_has_kmatrix() -> bool:
    """True when :class:`~spcwarp.core.camera.Camera` has the ``kmatrix`` and ``distortion`` fields."""
    names = {f.name for f in dataclasses.fields(Camera)}
    return {"kmatrix", "distortion"} <= names


def utc_to_seconds(utc: str) -> float:
    """SPC UTC text -> seconds since :data:`SPC_EPOCH`.

    Examples
    --------
    >>> from spcwarp.io.spcconvert import utc_to_seconds
    >>> utc_to_seconds("2000 JAN 01 12:00:01.500")
    1.5
    """
    return (parse_utc(utc) - SPC_EPOCH).total_seconds()


def seconds_to_utc(seconds: float) -> str:
    """Seconds since :data:`SPC_EPOCH` -> SPC UTC text (milliseconds).

    Examples
    --------
    >>> from spcwarp.io.spcconvert import seconds_to_utc
    >>> seconds_to_utc(1.5)
    '2000 JAN 01 12:00:01.500'
    """
    if not math.isfinite(seconds):
        raise SpcwarpError(f"image time {seconds!r} is not finite")
    return format_utc(SPC_EPOCH + datetime.timedelta(seconds=float(seconds)))


def spc_to_pixel(sample: float, line: float) -> tuple[float, float]:
    """SPC 1-based pixel (sample, line) -> spcwarp continuous (sample, line): minus 0.5 each.

    Examples
    --------
    >>> from spcwarp.io.spcconvert import spc_to_pixel, pixel_to_spc
    >>> spc_to_pixel(1.0, 1.0), pixel_to_spc(0.5, 0.5)  # the centre of the first pixel
    ((0.5, 0.5), (1.0, 1.0))
    """
    return float(sample) - 0.5, float(line) - 0.5


def pixel_to_spc(sample: float, line: float) -> tuple[float, float]:
    """spcwarp continuous (sample, line) -> SPC 1-based pixel: plus 0.5 each."""
    return float(sample) + 0.5, float(line) + 0.5


def _plain_k(k: np.ndarray) -> bool:
    return k[0, 1] == 0 and k[1, 0] == 0 and k[0, 2] == 0 and k[1, 2] == 0 and k[0, 0] == k[1, 1] > 0


def sum_to_camera(s: SumFile, *, nominal: NomFile | None = None) -> Camera:
    """The project camera of a SUMFILE (or of its NOM file's a-priori pose with the SUM's intrinsics).

    Parameters
    ----------
    s : SumFile
    nominal : NomFile, optional, keyword-only
        Take SCOBJ and CX, CY, CZ from it (the a-priori camera).

    Returns
    -------
    Camera, SI units; ``principal_point = (CTR1 - 0.5, CTR2 - 0.5)``.

    Raises
    ------
    SpcwarpError
        For axes that are not a rotation, a singular K-matrix, or a K-matrix or distortion that the
        installed Camera cannot represent (no ``kmatrix`` field).

    References
    ----------
    Gaskell et al. (2008), Eq. 1.
    """
    pose = nominal if nominal is not None else s
    k_si = s.kmatrix * _K_SCALE
    det = float(k_si[0, 0] * k_si[1, 1] - k_si[0, 1] * k_si[1, 0])
    if not (math.isfinite(det) and det != 0.0):
        raise SpcwarpError(f"SUM {s.name}: the K-matrix {list(s.kmat)} is singular")
    d_si = np.asarray(s.distortion, dtype=np.float64) * _D_SCALE
    plain = _plain_k(k_si) and not np.any(d_si)
    pitch = 1.0 / k_si[0, 0] if plain else 1.0 / math.sqrt(abs(det))
    kw = {}
    if not plain:
        if not camera_has_kmatrix():
            raise SpcwarpError(
                f"SUM {s.name}: K-matrix {list(s.kmat)} with distortion {list(s.distortion)} needs a "
                "camera model with a K-matrix, which this spcwarp's Camera does not have"
            )
        from spcwarp.core.camera import Distortion  # type: ignore[attr-defined]

        kw["kmatrix"] = k_si
        kw["distortion"] = Distortion(spc=tuple(float(v) for v in d_si)) if np.any(d_si) else None
    try:
        return Camera(
            -1000.0 * np.asarray(pose.scobj, dtype=np.float64),
            pose.axes,
            s.mmfl / 1000.0,
            pitch,
            s.npx,
            s.nln,
            (s.ctr[0] - 0.5, s.ctr[1] - 0.5),
            **kw,
        )
    except SpcwarpError as exc:
        raise SpcwarpError(f"SUM {s.name}: {exc}") from None


def _camera_k_spc(camera: Camera) -> tuple[float, ...]:
    k = getattr(camera, "kmatrix", None)
    if k is None:
        per_mm = 1.0 / (camera.pixel_pitch * 1e3)
        return (per_mm, 0.0, 0.0, 0.0, per_mm, 0.0)
    return tuple(float(v) for v in (np.asarray(k, dtype=np.float64) / _K_SCALE).reshape(-1))


def _camera_d_spc(camera: Camera) -> tuple[float, float, float, float]:
    d = getattr(camera, "distortion", None)
    spc = None if d is None else getattr(d, "spc", None)
    if d is not None and (any(getattr(d, "radial", None) or ()) or any(getattr(d, "tangential", None) or ())):
        raise SpcwarpError("a camera with radial or tangential distortion has no SUMFILE equivalent")
    if spc is None:
        return (0.0, 0.0, 0.0, 0.0)
    return tuple(float(v) for v in np.asarray(spc, dtype=np.float64) / _D_SCALE)


def camera_to_sum(
    camera: Camera,
    *,
    name: str,
    utc: str,
    sz: np.ndarray,
    t1: int = 0,
    t2: int = 65535,
    sigma_vso_km: tuple[float, float, float] = (0.0, 0.0, 0.0),
    sigma_ptg_rad: tuple[float, float, float] = (0.0, 0.0, 0.0),
    landmarks: list | None = None,
    limbs: list | None = None,
) -> SumFile:
    """A SUMFILE from a project camera (the inverse of :func:`sum_to_camera`).

    Parameters
    ----------
    camera : Camera
    name : str, keyword-only; the image name
    utc : str, keyword-only; SPC UTC text (:func:`seconds_to_utc`)
    sz : (3,) float, keyword-only; the body-to-Sun unit vector
    t1, t2 : int, keyword-only; DN thresholds
    sigma_vso_km, sigma_ptg_rad : (3,) float, keyword-only
    landmarks, limbs : rows as in :class:`SumFile`, 1-based pixels, keyword-only

    Returns
    -------
    SumFile

    Examples
    --------
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.spcconvert import camera_to_sum, sum_to_camera
    >>> cam = Camera.look_at([0.0, 0.0, 5000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
    ...                      width=64, height=48)
    >>> s = camera_to_sum(cam, name="P", utc="2020 JAN 01 00:00:00.000", sz=[0.0, 0.0, 1.0])
    >>> s.scobj, s.ctr, s.kmat[0]
    ((-0.0, -0.0, -5.0), (32.5, 24.5), 100.0)
    >>> bool(abs(sum_to_camera(s).position - cam.position).max() < 1e-9)
    True
    """
    return SumFile(
        name=name,
        utc=utc,
        npx=camera.width,
        nln=camera.height,
        t1=t1,
        t2=t2,
        mmfl=camera.focal_length * 1000.0,
        ctr=(camera.principal_point[0] + 0.5, camera.principal_point[1] + 0.5),
        scobj=tuple(float(v) for v in -camera.position / 1000.0),
        cx=tuple(camera.axes[0]),
        cy=tuple(camera.axes[1]),
        cz=tuple(camera.axes[2]),
        sz=tuple(float(v) for v in np.asarray(sz, dtype=np.float64).reshape(3)),
        kmat=_camera_k_spc(camera),
        distortion=_camera_d_spc(camera),
        sigma_vso=sigma_vso_km,
        sigma_ptg=sigma_ptg_rad,
        landmarks=list(landmarks or []),
        limbs=list(limbs or []),
    )


def with_pose(s: SumFile, camera: Camera) -> SumFile:
    """``s`` with SCOBJ and CX, CY, CZ from ``camera``; values are kept where the pose is unchanged.

    Only the pose is taken (the intrinsics stay the SUMFILE's). When ``camera`` has exactly the pose
    :func:`sum_to_camera` builds from ``s``, the file's own numbers are kept (no round-off).

    Examples
    --------
    >>> from spcwarp.io.spc import SumFile
    >>> from spcwarp.io.spcconvert import sum_to_camera, with_pose
    >>> s = SumFile(name="P", utc="2020 JAN 01 00:00:00.000", npx=64, nln=48, mmfl=100.0, ctr=(32.5, 24.5),
    ...             scobj=(0.1, 0.2, 10.3), cx=(1.0, 0.0, 0.0), cy=(0.0, 1.0, 0.0), cz=(0.0, 0.0, 1.0),
    ...             sz=(0.0, 0.0, 1.0), kmat=(100.0, 0.0, 0.0, 0.0, 100.0, 0.0))
    >>> with_pose(s, sum_to_camera(s)).scobj
    (0.1, 0.2, 10.3)
    """
    position = -1000.0 * np.asarray(s.scobj, dtype=np.float64)
    if np.array_equal(camera.position, position) and np.array_equal(camera.axes, s.axes):
        return dataclasses.replace(s)
    return dataclasses.replace(
        s,
        scobj=tuple(float(v) for v in -camera.position / 1000.0),
        cx=tuple(camera.axes[0]),
        cy=tuple(camera.axes[1]),
        cz=tuple(camera.axes[2]),
    )


def sum_to_meta(s: SumFile, *, nominal: NomFile | None = None):
    """The image metadata (:class:`spcwarp.io.images.ImageMeta`) of a SUMFILE.

    ``camera`` is :func:`sum_to_camera`; ``sun_direction`` is SZ normalised; ``time_s`` is
    :func:`utc_to_seconds`; the a-priori sigmas are the RMS over the three axes of SIGMA_VSO (km ->
    m) and SIGMA_PTG (rad), from the NOM file when given; ``extra["spc"]`` keeps the SUMFILE's
    numbers as written (UTC text, thresholds, SZ, the SUMFILE's sigma triples, MMFL, CTR, K-matrix,
    distortion, SCOBJ and the axes), so that :func:`meta_to_sum` gives the same file back.

    Parameters
    ----------
    s : SumFile
    nominal : NomFile, optional, keyword-only; its sigmas are the a-priori ones

    Returns
    -------
    ImageMeta
    """
    from spcwarp.io.images import ImageMeta

    sz = np.asarray(s.sz, dtype=np.float64)
    norm = float(np.linalg.norm(sz))
    if not (math.isfinite(norm) and norm > 0):
        raise SpcwarpError(f"SUM {s.name}: SZ {list(s.sz)} is not a direction")
    try:
        time_s = utc_to_seconds(s.utc)
    except SpcwarpError as exc:
        raise SpcwarpError(f"SUM {s.name}: {exc}") from None
    prior = nominal if nominal is not None else s
    return ImageMeta(
        name=s.name,
        time_s=time_s,
        camera=sum_to_camera(s),
        sun_direction=sz / norm,
        sigma_position_m=1000.0 * float(np.sqrt(np.mean(np.square(prior.sigma_vso)))),
        sigma_pointing_rad=float(np.sqrt(np.mean(np.square(prior.sigma_ptg)))),
        extra={
            "spc": {
                "utc": s.utc,
                "t1": s.t1,
                "t2": s.t2,
                "sz": list(s.sz),
                "sigma_vso_km": list(s.sigma_vso),
                "sigma_ptg_rad": list(s.sigma_ptg),
                "mmfl": s.mmfl,
                "ctr": list(s.ctr),
                "kmat": list(s.kmat),
                "distortion": list(s.distortion),
                "scobj_km": list(s.scobj),
                "axes": s.axes.tolist(),
            }
        },
    )


def _intrinsics(camera: Camera) -> dict:
    d = camera.to_dict()
    d.pop("position_m")
    d.pop("axes")
    return d


def meta_to_sum(meta, *, camera: Camera | None = None, landmarks: list | None = None) -> SumFile:
    """The SUMFILE of an image's metadata (the inverse of :func:`sum_to_meta`).

    The values :func:`sum_to_meta` keeps in ``extra["spc"]`` (UTC text, thresholds, SZ as written,
    the sigma triples) are used when present, so a SUMFILE read, turned into metadata and back is
    the same file; otherwise the UTC comes from ``time_s``, SZ from ``sun_direction`` and the sigmas
    from the a-priori fields (the same value on each axis; 0 when unknown).

    Parameters
    ----------
    meta : ImageMeta
    camera : Camera, optional, keyword-only; the pose to write (default ``meta.camera``)
    landmarks : rows ``(name, sample, line)``, 1-based, optional, keyword-only

    Returns
    -------
    SumFile

    Examples
    --------
    >>> from spcwarp.io.spc import SumFile
    >>> from spcwarp.io.spcconvert import meta_to_sum, sum_to_meta
    >>> s = SumFile(name="P", utc="2020 JAN 01 00:00:00.125", npx=64, nln=48, mmfl=100.0, ctr=(32.5, 24.5),
    ...             scobj=(0.5, 0.25, 10.0), cx=(1.0, 0.0, 0.0), cy=(0.0, 1.0, 0.0), cz=(0.0, 0.0, 1.0),
    ...             sz=(0.0, 0.0, 2.0), kmat=(100.0, 0.0, 0.0, 0.0, 100.0, 0.0), sigma_vso=(1.0, 2.0, 3.0))
    >>> meta_to_sum(sum_to_meta(s)) == s
    True
    """
    spc = dict((meta.extra or {}).get("spc") or {})
    cam = meta.camera if camera is None else camera
    sig_p = 0.0 if meta.sigma_position_m is None else meta.sigma_position_m / 1000.0
    sig_a = 0.0 if meta.sigma_pointing_rad is None else meta.sigma_pointing_rad
    out = camera_to_sum(
        cam,
        name=meta.name,
        utc=spc.get("utc") or seconds_to_utc(meta.time_s),
        sz=spc.get("sz") or meta.sun_direction,
        t1=int(spc.get("t1", 0)),
        t2=int(spc.get("t2", 65535)),
        sigma_vso_km=tuple(spc.get("sigma_vso_km") or (sig_p,) * 3),
        sigma_ptg_rad=tuple(spc.get("sigma_ptg_rad") or (sig_a,) * 3),
        landmarks=landmarks,
    )
    if "mmfl" in spc:  # the SUMFILE's own intrinsics and pose, where the camera still has them
        try:
            kept = dataclasses.replace(
                out,
                mmfl=spc["mmfl"],
                ctr=tuple(spc["ctr"]),
                kmat=tuple(spc["kmat"]),
                distortion=tuple(spc["distortion"]),
                scobj=tuple(spc["scobj_km"]),
                cx=tuple(spc["axes"][0]),
                cy=tuple(spc["axes"][1]),
                cz=tuple(spc["axes"][2]),
            )
            same = sum_to_camera(kept)
        except (KeyError, TypeError, ValueError, SpcwarpError):
            return out
        if _intrinsics(same) == _intrinsics(cam):
            return with_pose(kept, cam)
    return out


def nearest_rotation(axes: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``axes`` (e.g. float32 rows from a MAP header), float64 (polar factor).

    Parameters
    ----------
    axes : (3, 3) float, rows UX, UY, UZ

    Returns
    -------
    (3, 3) float64 orthonormal rows with determinant +1

    Raises
    ------
    SpcwarpError
        When the rows are left-handed.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.io.spcconvert import nearest_rotation
    >>> r = nearest_rotation(np.eye(3, dtype=np.float32) + 1e-7)
    >>> bool(np.abs(r @ r.T - np.eye(3)).max() < 1e-12)
    True
    """
    u, _, vt = np.linalg.svd(np.asarray(axes, dtype=np.float64).reshape(3, 3))
    r = u @ vt
    if np.linalg.det(r) < 0:
        raise SpcwarpError("MAP axes UX, UY, UZ are not right-handed (UX x UY must be UZ)")
    return r


def map_to_lmap(m: MapFile, *, lmk: LmkFile | None = None, name: str | None = None) -> LMap:
    """The L-map of a maplet: SI units, L-map pixel ``(i, j)`` = MAP pixel ``(I, J) = (j, i)``.

    The centre is the MAP's V (float32 values, km -> m). The axes are the LMK file's (float64) when
    given and within 1e-6 of the MAP's, else the rotation nearest the MAP's float32 axes. Heights
    are ``1000 SCALE HSCALE raw`` m, albedo :attr:`MapFile.albedo` (``raw / 100``, SPC's relative
    albedo, not rescaled; an OLA maplet's intensity); missing pixels (albedo byte 0, as SPC reads
    them) are ``valid = False`` with height 0 and albedo 1.

    Parameters
    ----------
    m : MapFile
    lmk : LmkFile, optional, keyword-only
    name : str, optional, keyword-only; default the map's name

    Returns
    -------
    LMap

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.io.spc import MapFile
    >>> from spcwarp.io.spcconvert import map_to_lmap
    >>> h = np.zeros((5, 5)); h[0, 4] = 3.0  # file order [J + Q, I + Q]: pixel I = 2, J = -2
    >>> m = MapFile.from_heights("AA0001", scale=0.5, v=[10.0, 0, 0], ux=[0, 1, 0], uy=[0, 0, 1],
    ...                          uz=[1, 0, 0], heights=h, albedo=np.ones((5, 5)))
    >>> lm = map_to_lmap(m)
    >>> lm.scale, round(float(lm.heights[4, 0]), 3)  # element [j + Q, i + Q], (i, j) = (J, I) = (-2, 2)
    (500.0, 1500.0)
    >>> bool(np.allclose(lm.heights_to_points()[4, 0], 1000 * m.positions()[0, 4]))
    True
    """
    raw_axes = m.axes
    axes = None
    if lmk is not None and np.abs(lmk.axes - raw_axes).max() <= 1e-6:
        cand = lmk.axes
        if np.abs(cand @ cand.T - np.eye(3)).max() <= 1e-9 and np.linalg.det(cand) > 0:
            axes = cand
    if axes is None:
        axes = nearest_rotation(raw_axes)
    valid = ~m.missing.T
    heights = np.where(valid, 1000.0 * m.heights_km.T, 0.0)
    albedo = np.where(valid, m.albedo.T, 1.0)
    return LMap(
        center=1000.0 * np.array(m.v, dtype=np.float64),
        axes=axes,
        scale=1000.0 * m.scale,
        half_size=m.q,
        heights=heights,
        albedo=albedo,
        valid=valid,
        name=name if name is not None else m.name,
        metadata={"created_from": "spc-map"},
    )


def lmap_to_map(lmap: LMap) -> MapFile:
    """The maplet of an L-map (inverse of :func:`map_to_lmap`, within the file's float32 and int16).

    Parameters
    ----------
    lmap : LMap (its name names the map)

    Returns
    -------
    MapFile

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.io.spcconvert import lmap_to_map
    >>> lm = LMap(center=[1000.0, 0.0, 0.0], axes=[[0, 1, 0], [0, 0, 1], [1, 0, 0]], scale=2.0,
    ...           half_size=2, heights=np.full((5, 5), 4.0), name="AA0001")
    >>> m = lmap_to_map(lm)
    >>> round(m.scale, 9), m.v, round(float(m.heights_km[0, 0]), 9)  # float32 in the file
    (0.002, (1.0, 0.0, 0.0), 0.004)
    """
    s_km = lmap.scale / 1000.0
    ax = lmap.axes
    return MapFile.from_heights(
        lmap.name or "MAP",
        scale=s_km,
        v=tuple(lmap.center / 1000.0),
        ux=tuple(ax[0]),
        uy=tuple(ax[1]),
        uz=tuple(ax[2]),
        heights=(lmap.heights / lmap.scale).T,
        albedo=lmap.albedo.T,
        valid=lmap.valid.T,
    )


def lmap_to_lmk(
    lmap: LMap, *, position_m: np.ndarray | None = None, template: LmkFile | None = None
) -> LmkFile:
    """The LMK file of an L-map: name, QSZ, SCALE, VLM and the axes; the other lines from ``template``.

    Where ``template`` already holds the same values (VLM with ``1000 VLM == position_m`` exactly, the
    axes exactly, SCALE within 1e-6 relative) its own numbers are kept, so an unchanged landmark
    writes the file it was read from.

    Parameters
    ----------
    lmap : LMap
    position_m : (3,) float, metres, optional, keyword-only; VLM (default the map centre)
    template : LmkFile, optional, keyword-only; its sigmas and sections are kept

    Returns
    -------
    LmkFile

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.io.spcconvert import lmap_to_lmk
    >>> lm = LMap(center=[1000.0, 0.0, 0.0], axes=[[0, 1, 0], [0, 0, 1], [1, 0, 0]], scale=2.0,
    ...           half_size=2, name="AA0001")
    >>> k = lmap_to_lmk(lm)
    >>> k.vlm, k.q, k.scale, k.uz
    ((1.0, 0.0, 0.0), 2, 0.002, (1.0, 0.0, 0.0))
    """
    vlm = lmap.center if position_m is None else np.asarray(position_m, dtype=np.float64)
    values = {
        "name": lmap.name,
        "q": lmap.half_size,
        "scale": lmap.scale / 1000.0,
        "vlm": tuple(float(v) for v in vlm / 1000.0),
        "ux": tuple(float(v) for v in lmap.axes[0]),
        "uy": tuple(float(v) for v in lmap.axes[1]),
        "uz": tuple(float(v) for v in lmap.axes[2]),
    }
    if template is None:
        return LmkFile(**values)
    if np.array_equal(1000.0 * np.asarray(template.vlm, dtype=np.float64), vlm):
        values.pop("vlm")
    if np.array_equal(template.axes, lmap.axes):
        for key in ("ux", "uy", "uz"):
            values.pop(key)
    if template.q == lmap.half_size and abs(1000.0 * template.scale - lmap.scale) <= 1e-6 * lmap.scale:
        values.pop("scale")
    return dataclasses.replace(template, **values)
