"""USD scene files <-> spcwarp scene data types (body mesh, views, sensor), docs/method.md section 1.

A scene is a USD stage; every time code is one image ("view"), so an observation campaign is one file.
Only standard schemas are *required*, so stages written by other tools load:

Body
    The ``UsdGeom.Mesh`` prim(s). A mesh whose ``spcwarp:role`` attribute is ``"body"`` is the body;
    without one, every visible mesh is merged into the frame of the first (their relative transforms
    must not change with time). The **body frame** is the mesh's local frame in metres:
    ``points * metersPerUnit`` (times a constant uniform scale of the mesh's transform, if any).
    Polygons are fan-triangulated, ``orientation = "leftHanded"`` is flipped to right-handed,
    ``holeIndices`` faces are dropped. Topology and points are read at the earliest time code
    (deforming bodies are not supported).
Albedo
    Per vertex, from the primvar ``primvars:albedo`` (float[] or double[]; spcwarp writes double[]) if present, else ``primvars:displayColor``
    (mean of R, G, B), else 1. Interpolation ``constant`` is broadcast, ``uniform`` (per face) and
    ``faceVarying`` (per face corner) values are averaged onto the vertices, ``vertex``/``varying`` used
    as they are; indexed primvars are flattened.
Spin
    The mesh's (time-sampled) local-to-world transform; world -> body is its inverse at each time code.
    spcwarp writes ``xformOp:orient`` (pole, quatd) then a time-sampled ``xformOp:rotateZ`` (spin angle,
    degrees, double), plus informational ``spcwarp:spin:pole``, ``spcwarp:spin:rate`` (rad/s),
    ``spcwarp:spin:phase`` (rad).
Cameras
    ``UsdGeom.Camera`` prims (only those a ``UsdRender.Settings``/``UsdRender.Product`` names, when any
    do). A USD camera looks down its local -Z with +Y up and +X right; spcwarp's axes are
    ``c1 = +X``, ``c2 = -Y``, ``c3 = -Z`` (then turned into the body frame). ``focalLength``,
    ``horizontalAperture``, ``verticalAperture`` and the aperture offsets are in **tenths of a scene
    unit** (UsdGeom.Camera / GfCamera convention: millimetres when metersPerUnit = 0.01), so
    ``f [m] = focalLength * 0.1 * metersPerUnit`` and the pixel pitch is ``horizontalAperture / width``
    in the same unit. The principal point follows GfCamera's window: ``s0 = W/2 - hOffset / pitch``,
    ``l0 = H/2 + vOffset / pitch`` (image +Y is up, lines go down). When the aperture aspect differs
    from the image aspect, ``UsdRender.Settings.aspectRatioConformPolicy`` is applied (default
    ``expandAperture``); non-square pixels are refused. Because the standard attributes are float32,
    spcwarp also writes double-precision ``spcwarp:camera:focalLength`` (m), ``spcwarp:camera:pixelPitch``
    (m) and ``spcwarp:camera:principalPoint`` (pixels); they are used only where they agree with the
    standard attributes (so a stage edited by another tool reads as edited). A camera with a K-matrix
    or distortion (docs/camera.md) also has ``spcwarp:kmatrix`` (double[6], rows (sample, line) of
    (X, Y, X Y): px/m, px/m, px/m^2), ``spcwarp:distortion:spc`` (double4, D1 D2 D3 D4 in SI),
    ``spcwarp:distortion:radial`` (double3) and ``spcwarp:distortion:tangential`` (double2); without
    them a camera reads as the plain pinhole.
Image size
    ``resolution`` of a ``UsdRender.Product`` whose ``camera`` targets the camera, else of the stage's
    ``UsdRender.Settings``, else the schema fallback 2048 x 1080.
Sun
    The ``UsdLux.DistantLight`` (one; or the one with ``spcwarp:role = "sun"``). It shines along its
    local -Z, so the direction towards the Sun is its local +Z in world, turned into the body frame per
    time code. Optional ``spcwarp:sun:distanceAU`` (double).
Sensor and photometry (optional spcwarp attributes, defaults of :class:`spcwarp.io.images.SensorModel`)
    On the camera prim: ``spcwarp:sensor:gain`` (DN), ``spcwarp:sensor:background`` (DN),
    ``spcwarp:sensor:readNoise`` (DN rms), ``spcwarp:sensor:electronsPerDN``, ``spcwarp:sensor:bitDepth``
    (int), ``spcwarp:sensor:saturation`` (DN), ``spcwarp:sensor:seed`` (int64); exposure time from the
    standard ``exposure:time`` (seconds, default 1; refined by ``spcwarp:camera:exposureTime``, double). On the body mesh: ``spcwarp:photometry:model``
    (string, a name of :data:`spcwarp.core.photometry.MODELS`, default ``"gaskell"``). All may be time-sampled.
Time
    Views are the union of the time samples authored on the body, camera and light prims and their
    ancestors (limited to the stage's start/end time codes when authored), times every camera; a stage
    with no time samples gives one view per camera at the default time. ``time_s = timeCode /
    timeCodesPerSecond``; spcwarp writes ``timeCodesPerSecond = 1`` so time codes are seconds.
Metadata
    spcwarp keeps its scene metadata (kind, seed, generator settings) as JSON in the root layer's
    ``customLayerData["spcwarp:metadata"]``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from spcwarp.core.atomic import atomic_path
from spcwarp.core.camera import Camera, Distortion
from spcwarp.core.errors import FieldError, InputFileError, SpcwarpError
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.photometry import model_id
from spcwarp.core.spin import Spin  # noqa: F401  (re-exported: the scene's rotation)
from spcwarp.io.images import ImageMeta, SensorModel

DEFAULT_RESOLUTION = (2048, 1080)
"""UsdRender.Settings' schema fallback resolution, used when a stage authors none."""

KMATRIX_ATTR = "spcwarp:kmatrix"
"""Camera attribute (double[6]): the K-matrix rows (K11 K12 K13 K21 K22 K23), SI (docs/camera.md)."""
DISTORTION_ATTRS = {
    "spc": "spcwarp:distortion:spc",
    "radial": "spcwarp:distortion:radial",
    "tangential": "spcwarp:distortion:tangential",
}
"""Camera attributes (double4, double3, double2) of the :class:`~spcwarp.core.camera.Distortion` fields."""

_SENSOR_ATTRS = {
    "gain": "spcwarp:sensor:gain",
    "background": "spcwarp:sensor:background",
    "read_noise": "spcwarp:sensor:readNoise",
    "electrons_per_dn": "spcwarp:sensor:electronsPerDN",
    "bit_depth": "spcwarp:sensor:bitDepth",
    "saturation": "spcwarp:sensor:saturation",
    "seed": "spcwarp:sensor:seed",
}
"""SensorModel field -> USD attribute name on the camera prim."""

PHOTOMETRY_ATTR = "spcwarp:photometry:model"
ROLE_ATTR = "spcwarp:role"
METADATA_KEY = "spcwarp:metadata"


# ---------------------------------------------------------------------------------------------------
# Data types
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class View:
    """One image of the campaign: where the camera is, where the Sun is, and the sensor (body frame).

    Attributes
    ----------
    name : str, image name (``"<camera>_<index:04d>"`` when read from USD)
    time_s : float, seconds from the scene epoch
    camera : Camera, pose in the body frame, intrinsics and image size (``camera.width/height``)
    sun_direction : (3,) float64, unit vector towards the Sun, body frame
    sensor : SensorModel
    photometric_model : str, a name of :data:`spcwarp.core.photometry.MODELS`
    exposure_s : float, seconds
    time_code : float or None, the USD time code (None: the stage's default time)
    sun_distance_au : float or None
    camera_name : str, the camera prim's name in the stage (views of one camera share its prim)

    Examples
    --------
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.usd import View
    >>> camera = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                         pixel_pitch=1e-5, width=32, height=24)
    >>> view = View(name="Camera_0000", time_s=0.0, camera=camera, sun_direction=[0.0, 3.0, 4.0])
    >>> view.image_size, view.sun_direction.tolist()  # the Sun direction is normalised
    ((32, 24), [0.0, 0.6, 0.8])
    >>> view.to_image_meta(extra={"frame": 0}).extra
    {'frame': 0}
    """

    name: str
    time_s: float
    camera: Camera
    sun_direction: np.ndarray
    sensor: SensorModel = field(default_factory=SensorModel)
    photometric_model: str = "gaskell"
    exposure_s: float = 1.0
    time_code: float | None = None
    sun_distance_au: float | None = None
    camera_name: str = "Camera"

    def __post_init__(self) -> None:
        s = np.asarray(self.sun_direction, dtype=np.float64).reshape(3)
        n = np.linalg.norm(s)
        if not np.isfinite(n) or n == 0:
            raise SpcwarpError("sun_direction must be a non-zero finite vector")
        object.__setattr__(self, "sun_direction", s / n)
        model_id(self.photometric_model)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return (self.camera.width, self.camera.height)

    def to_image_meta(self, *, extra: dict | None = None) -> ImageMeta:
        """The :class:`ImageMeta` of the image rendered from this view."""
        return ImageMeta(
            name=self.name,
            time_s=self.time_s,
            camera=self.camera,
            sun_direction=self.sun_direction,
            exposure_s=self.exposure_s,
            photometric_model=self.photometric_model,
            sensor=self.sensor,
            time_code=self.time_code,
            sun_distance_au=self.sun_distance_au,
            extra=dict(extra or {}),
        )


@dataclass(frozen=True)
class Scene:
    """A body and the views of an observation campaign.

    Attributes
    ----------
    body : TriangleMesh, the body in the body frame (float64 metres, outward triangles, per-vertex
        albedo; a mesh without albedo is written as albedo 1); anything :meth:`TriangleMesh.coerce`
        takes is converted on creation
    views : list of View, sorted by time then name
    metadata : dict, JSON-serialisable (``kind``, ``seed``, generator settings, ...)
    spin : Spin or None, the body's rotation used when writing (None = static body); when read from
        USD this is the authored ``spcwarp:spin:*`` information, if any (the views always come from
        the evaluated transforms)
    meters_per_unit : float, the stage's metersPerUnit (writing scales points and distances by it)
    up_axis : str, ``"Z"`` or ``"Y"`` (the stage's up axis; informational for the body frame)
    source : str or None, the file the scene was read from

    Examples
    --------
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> scene = make_scene("terrain", seed=0, size=20, resolution=1.0,
    ...                    campaign=Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0))
    >>> scene.body.n_triangles, len(scene.views), scene.metadata["kind"]
    (800, 3, 'terrain')
    >>> scene.view("Camera_0001").camera.width
    32
    """

    body: TriangleMesh
    views: list[View]
    metadata: dict = field(default_factory=dict)
    spin: Spin | None = None
    meters_per_unit: float = 1.0
    up_axis: str = "Z"
    source: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "body", TriangleMesh.coerce(self.body))
        object.__setattr__(self, "views", list(self.views))
        object.__setattr__(self, "metadata", dict(self.metadata))
        if not (self.meters_per_unit > 0):
            raise SpcwarpError("meters_per_unit must be positive")
        if self.up_axis not in ("Y", "Z"):
            raise SpcwarpError(f"up_axis must be 'Y' or 'Z', got {self.up_axis!r}")

    def view(self, name: str) -> View:
        """The view called ``name`` (KeyError listing a few names if absent)."""
        for v in self.views:
            if v.name == name:
                return v
        raise FieldError(f"no view {name!r}; views: {', '.join(v.name for v in self.views[:5])} ...")


# ---------------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------------
def _pxr():
    from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdLux, UsdRender, Vt

    return Gf, Sdf, Tf, Usd, UsdGeom, UsdLux, UsdRender, Vt


def _col_matrix(m) -> np.ndarray:
    """Gf.Matrix4d (row-vector convention) -> 4x4 float64 numpy in column-vector convention."""
    return np.array(m, dtype=np.float64).T


def _rigid(path: str, what: str, L: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Split a column-convention 4x4 into (R, uniform scale s, T); error on shear/non-uniform/mirror."""
    A = L[:3, :3]
    det = float(np.linalg.det(A))
    if not det > 0:
        raise InputFileError(path, f"{what}: transform is singular or mirrored (det {det:.3g})")
    s = det ** (1.0 / 3.0)
    R = A / s
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6:
        raise InputFileError(path, f"{what}: transform has shear or non-uniform scale (not supported)")
    return R, s, L[:3, 3].copy()


def _get(prim, name: str, t, default):
    attr = prim.GetAttribute(name)
    if not attr or not attr.HasAuthoredValue():
        return default
    v = attr.Get(t)
    return default if v is None else v


def _prim_time_samples(prim) -> set[float]:
    out: set[float] = set()
    p = prim
    while p and not p.IsPseudoRoot():
        for a in p.GetAttributes():
            out.update(a.GetTimeSamples())
        p = p.GetParent()
    return out


def _traverse(stage):
    """All active, defined, loaded prims, including those inside instances (instance proxies)."""
    from pxr import Usd

    return stage.Traverse(Usd.TraverseInstanceProxies())


def _visible_meshes(stage, UsdGeom) -> list:
    meshes = []
    for prim in _traverse(stage):
        if not prim.IsA(UsdGeom.Mesh):
            continue
        img = UsdGeom.Imageable(prim)
        if img.ComputeVisibility() == UsdGeom.Tokens.invisible:
            continue
        if img.ComputePurpose() in (UsdGeom.Tokens.guide, UsdGeom.Tokens.proxy):
            continue
        meshes.append(prim)
    return meshes


def _triangulate(path: str, prim, counts: np.ndarray, idx: np.ndarray, holes: np.ndarray, n: int):
    """Fan-triangulate polygons; returns (triangles (m, 3) int64, face index of each triangle)."""
    if counts.size == 0 or idx.size == 0:
        raise InputFileError(path, f"{prim.GetPath()}: mesh has no faces")
    if counts.min() < 3:
        raise InputFileError(path, f"{prim.GetPath()}: faceVertexCounts has a face with < 3 vertices")
    if counts.sum() != idx.size:
        raise InputFileError(
            path, f"{prim.GetPath()}: faceVertexCounts sum {counts.sum()} != faceVertexIndices {idx.size}"
        )
    if idx.min() < 0 or idx.max() >= n:
        raise InputFileError(path, f"{prim.GetPath()}: faceVertexIndices out of range 0..{n - 1}")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ntri = counts - 2
    keep = np.ones(len(counts), dtype=bool)
    if holes.size:
        keep[holes[(holes >= 0) & (holes < len(counts))]] = False
    ntri = np.where(keep, ntri, 0)
    face = np.repeat(np.arange(len(counts)), ntri)
    first = np.concatenate([[0], np.cumsum(ntri)[:-1]])
    k = np.arange(ntri.sum()) - np.repeat(first, ntri) + 1
    s = starts[face]
    tris = np.stack([idx[s], idx[s + k], idx[s + k + 1]], axis=1).astype(np.int64)
    return tris, face


def _albedo(path, prim, UsdGeom, t, counts, idx, n) -> np.ndarray:
    api = UsdGeom.PrimvarsAPI(prim)
    for name, reduce_rgb in (("albedo", False), ("displayColor", True)):
        pv = api.GetPrimvar(name)
        if not pv or not pv.HasAuthoredValue():
            continue
        vals = pv.ComputeFlattened(t)
        if vals is None:
            continue
        a = np.asarray(vals, dtype=np.float64)
        if reduce_rgb and a.ndim == 2:
            a = a.mean(axis=1)
        a = a.reshape(-1)
        interp = pv.GetInterpolation()
        where = f"{prim.GetPath()}: primvars:{name}"
        if interp == UsdGeom.Tokens.constant:
            if a.size < 1:
                raise InputFileError(path, f"{where} is empty")
            return np.full(n, a[0])
        if interp in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying):
            if a.size != n:
                raise InputFileError(path, f"{where} has {a.size} values for {n} vertices")
            return a
        if interp == UsdGeom.Tokens.uniform:
            if a.size != len(counts):
                raise InputFileError(path, f"{where} has {a.size} values for {len(counts)} faces")
            per_corner = np.repeat(a, counts)
        elif interp == UsdGeom.Tokens.faceVarying:
            if a.size != idx.size:
                raise InputFileError(path, f"{where} has {a.size} values for {idx.size} face corners")
            per_corner = a
        else:
            raise InputFileError(path, f"{where}: unknown interpolation {interp!r}")
        s = np.bincount(idx, weights=per_corner, minlength=n)
        c = np.bincount(idx, minlength=n)
        return np.where(c > 0, s / np.maximum(c, 1), 1.0)
    return np.ones(n)


def _read_mesh(path, prim, UsdGeom, t0):
    mesh = UsdGeom.Mesh(prim)
    pts = mesh.GetPointsAttr().Get(t0)
    if pts is None or len(pts) == 0:
        raise InputFileError(path, f"{prim.GetPath()}: mesh has no points")
    pts = np.asarray(pts, dtype=np.float64)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(t0) or [], dtype=np.int64)
    idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(t0) or [], dtype=np.int64)
    holes = np.asarray(mesh.GetHoleIndicesAttr().Get(t0) or [], dtype=np.int64)
    tris, _ = _triangulate(path, prim, counts, idx, holes, len(pts))
    if mesh.GetOrientationAttr().Get(t0) == UsdGeom.Tokens.leftHanded:
        tris = tris[:, [0, 2, 1]]
    alb = _albedo(path, prim, UsdGeom, t0, counts, idx, len(pts))
    if not np.all(np.isfinite(pts)):
        raise InputFileError(path, f"{prim.GetPath()}: points are not finite")
    return pts, tris, alb


def _conform(policy: str, ha: float, va: float, w: int, h: int, path: str, cam: str) -> tuple[float, float]:
    """Apply UsdRender's aspectRatioConformPolicy to apertures (ha, va) for a w x h image."""
    img_aspect = w / h
    ap_aspect = ha / va
    if abs(ap_aspect / img_aspect - 1.0) < 1e-6:
        return ha, va
    if policy == "expandAperture":
        return (va * img_aspect, va) if ap_aspect < img_aspect else (ha, ha / img_aspect)
    if policy == "cropAperture":
        return (ha, ha / img_aspect) if ap_aspect < img_aspect else (va * img_aspect, va)
    if policy == "adjustApertureWidth":
        return va * img_aspect, va
    if policy == "adjustApertureHeight":
        return ha, ha / img_aspect
    raise InputFileError(
        path,
        f"{cam}: aperture aspect {ap_aspect:.6g} != image aspect {img_aspect:.6g} and conform policy "
        f"{policy!r} would make pixels non-square (not supported)",
    )


def _close(a: float, b: float, rel: float) -> bool:
    return abs(a - b) <= rel * max(abs(a), abs(b), 1e-300)


def read_scene(path: str | os.PathLike) -> Scene:
    """Read a USD stage (``.usda``, ``.usdc``, ``.usd``, ``.usdz``) into a :class:`Scene`.

    Parameters
    ----------
    path : the stage file

    Returns
    -------
    Scene with the body mesh in the body frame (metres) and one View per (camera, time code).

    Raises
    ------
    InputFileError
        The file cannot be opened, or has no body mesh, camera or distant light, or a value is invalid
        (the message names the file and the prim/attribute).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> from spcwarp.io.usd import read_scene, write_scene
    >>> scene = make_scene("terrain", seed=0, size=20, resolution=1.0,
    ...                    campaign=Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0))
    >>> path = write_scene(scene, pathlib.Path(tempfile.mkdtemp()) / "patch.usda")
    >>> back = read_scene(path)
    >>> [v.name for v in back.views], back.metadata["seed"]
    (['Camera_0000', 'Camera_0001', 'Camera_0002'], 0)
    >>> bool(np.array_equal(back.body.vertices, scene.body.vertices))  # float32 vertices: exact
    True
    """
    Gf, Sdf, Tf, Usd, UsdGeom, UsdLux, UsdRender, Vt = _pxr()
    path = str(path)
    if not Path(path).is_file():
        raise InputFileError(path, "no such file")
    try:
        stage = Usd.Stage.Open(path)
    except Tf.ErrorException as exc:
        text = str(exc)
        msg = "not a valid USD layer" if "Failed to open layer" in text or not text.strip() else text
        raise InputFileError(path, f"cannot open as a USD stage: {msg.strip()[-300:]}") from None
    if stage is None:
        raise InputFileError(path, "cannot open as a USD stage")
    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    up = str(UsdGeom.GetStageUpAxis(stage))
    tcps = float(stage.GetTimeCodesPerSecond()) or 24.0

    # -- body --------------------------------------------------------------------------------------
    meshes = _visible_meshes(stage, UsdGeom)
    if not meshes:
        raise InputFileError(path, "no body: the stage has no (visible) UsdGeom.Mesh prim")
    marked = [m for m in meshes if _get(m, ROLE_ATTR, Usd.TimeCode.Default(), "") == "body"]
    body_prims = marked if marked else meshes

    # -- light -------------------------------------------------------------------------------------
    lights = [p for p in _traverse(stage) if p.IsA(UsdLux.DistantLight)]
    if not lights:
        raise InputFileError(path, "no Sun: the stage has no UsdLux.DistantLight prim")
    if len(lights) > 1:
        suns = [p for p in lights if _get(p, ROLE_ATTR, Usd.TimeCode.Default(), "") == "sun"]
        if len(suns) != 1:
            raise InputFileError(
                path,
                f"{len(lights)} DistantLight prims; mark the Sun with the attribute {ROLE_ATTR} = 'sun'",
            )
        lights = suns
    light = lights[0]

    # -- cameras and render settings ---------------------------------------------------------------
    all_cams = [p for p in _traverse(stage) if p.IsA(UsdGeom.Camera)]
    settings = UsdRender.Settings.GetStageRenderSettings(stage)
    if not settings:
        sp = [p for p in _traverse(stage) if p.IsA(UsdRender.Settings)]
        settings = UsdRender.Settings(sp[0]) if sp else None
    products = [UsdRender.Product(p) for p in _traverse(stage) if p.IsA(UsdRender.Product)]
    named: list = []
    for obj in ([settings] if settings else []) + products:
        for tgt in obj.GetCameraRel().GetForwardedTargets():
            if tgt not in named:
                named.append(tgt)
    cams = [stage.GetPrimAtPath(t) for t in named] if named else all_cams
    cams = [c for c in cams if c and c.IsA(UsdGeom.Camera)]
    if not cams:
        raise InputFileError(path, "no camera: the stage has no UsdGeom.Camera prim")
    policy = "expandAperture"
    res_default = DEFAULT_RESOLUTION
    if settings:
        policy = str(settings.GetAspectRatioConformPolicyAttr().Get() or policy)
        r = settings.GetResolutionAttr().Get()
        if r is not None:
            res_default = (int(r[0]), int(r[1]))
        par = settings.GetPixelAspectRatioAttr().Get()
        if par is not None and abs(float(par) - 1.0) > 1e-6:
            raise InputFileError(path, f"{settings.GetPath()}: pixelAspectRatio {par} != 1 is not supported")

    # -- time codes --------------------------------------------------------------------------------
    times: set[float] = set()
    for p in [*body_prims, light, *cams]:
        times |= _prim_time_samples(p)
    if stage.HasAuthoredTimeCodeRange() and times:
        t_lo, t_hi = stage.GetStartTimeCode(), stage.GetEndTimeCode()
        times = {t for t in times if t_lo - 1e-9 <= t <= t_hi + 1e-9}
    codes: list[float | None] = sorted(times) if times else [None]

    def tc(c):
        return Usd.TimeCode.Default() if c is None else Usd.TimeCode(c)

    t0 = tc(codes[0])

    # -- merge meshes into the first one's frame ---------------------------------------------------
    ref = body_prims[0]
    xf_cache = {c: UsdGeom.XformCache(tc(c)) for c in codes}
    ref_R, ref_s, _ = _rigid(
        path, f"{ref.GetPath()}", _col_matrix(xf_cache[codes[0]].GetLocalToWorldTransform(ref))
    )
    for c in codes:
        _, s_c, _ = _rigid(path, f"{ref.GetPath()}", _col_matrix(xf_cache[c].GetLocalToWorldTransform(ref)))
        if not _close(s_c, ref_s, 1e-9):
            raise InputFileError(path, f"{ref.GetPath()}: the body's scale changes with time (not supported)")
    verts, tris, albs = [], [], []
    offset = 0
    for prim in body_prims:
        pts, tr, alb = _read_mesh(path, prim, UsdGeom, t0)
        if prim != ref:
            rel0 = None
            for c in codes:
                Lr = _col_matrix(xf_cache[c].GetLocalToWorldTransform(ref))
                Lp = _col_matrix(xf_cache[c].GetLocalToWorldTransform(prim))
                rel = np.linalg.solve(Lr, Lp)
                if rel0 is None:
                    rel0 = rel
                elif np.abs(rel - rel0).max() > 1e-9 * max(1.0, np.abs(rel0).max()):
                    raise InputFileError(
                        path,
                        f"{prim.GetPath()} moves relative to {ref.GetPath()}; mark the body with "
                        f"{ROLE_ATTR} = 'body'",
                    )
            pts = pts @ rel0[:3, :3].T + rel0[:3, 3]
        verts.append(pts)
        tris.append(tr + offset)
        albs.append(alb)
        offset += len(pts)
    body_scale = ref_s * mpu
    body = TriangleMesh(np.concatenate(verts) * body_scale, np.concatenate(tris), np.concatenate(albs))
    model_attr = ref.GetAttribute(PHOTOMETRY_ATTR)

    # -- spin info ---------------------------------------------------------------------------------
    spin = None
    if ref.GetAttribute("spcwarp:spin:pole") and ref.GetAttribute("spcwarp:spin:pole").HasAuthoredValue():
        try:
            spin = Spin(
                np.array(_get(ref, "spcwarp:spin:pole", Usd.TimeCode.Default(), (0, 0, 1)), dtype=float),
                float(_get(ref, "spcwarp:spin:rate", Usd.TimeCode.Default(), 0.0)),
                float(_get(ref, "spcwarp:spin:phase", Usd.TimeCode.Default(), 0.0)),
            )
        except ValueError as exc:
            raise InputFileError(path, f"{ref.GetPath()}: spcwarp:spin:*: {exc}") from None

    # -- resolution per camera ---------------------------------------------------------------------
    def resolution(cam_prim) -> tuple[int, int]:
        for prod in products:
            if cam_prim.GetPath() in prod.GetCameraRel().GetForwardedTargets():
                a = prod.GetResolutionAttr()
                if a.HasAuthoredValue():
                    r = a.Get()
                    return int(r[0]), int(r[1])
        return res_default

    # -- views -------------------------------------------------------------------------------------
    views: list[View] = []
    for cam_prim in cams:
        cam = UsdGeom.Camera(cam_prim)
        cname = cam_prim.GetName()
        cpath = str(cam_prim.GetPath())
        w, h = resolution(cam_prim)
        if w <= 0 or h <= 0:
            raise InputFileError(path, f"{cpath}: image resolution {w}x{h} is not positive")
        for k, c in enumerate(codes):
            t = tc(c)
            xc = xf_cache[c]
            Rb, sb, Tb = _rigid(path, str(ref.GetPath()), _col_matrix(xc.GetLocalToWorldTransform(ref)))
            Lc = _col_matrix(xc.GetLocalToWorldTransform(cam_prim))
            Rc, _, Tc = _rigid(path, cpath, Lc)
            if cam.GetProjectionAttr().Get(t) not in (None, UsdGeom.Tokens.perspective):
                raise InputFileError(path, f"{cpath}: only perspective projection is supported")
            W = mpu * (Rb.T @ (Tc - Tb))
            axes = np.stack([Rb.T @ Rc[:, 0], -(Rb.T @ Rc[:, 1]), -(Rb.T @ Rc[:, 2])])
            # orthonormalise away float noise from the matrix products (<1e-15)
            u, _, vt = np.linalg.svd(axes)
            axes = u @ vt
            fl = float(cam.GetFocalLengthAttr().Get(t))
            ha = float(cam.GetHorizontalApertureAttr().Get(t))
            va = float(cam.GetVerticalApertureAttr().Get(t))
            ho = float(cam.GetHorizontalApertureOffsetAttr().Get(t))
            vo = float(cam.GetVerticalApertureOffsetAttr().Get(t))
            if not (fl > 0 and ha > 0 and va > 0):
                raise InputFileError(path, f"{cpath}: focalLength and apertures must be positive")
            ha, va = _conform(policy, ha, va, w, h, path, cpath)
            unit = 0.1 * mpu
            f_m = fl * unit
            pitch_ap = ha / w
            pitch_m = pitch_ap * unit
            pp = (w / 2 - ho / pitch_ap, h / 2 + vo / pitch_ap)
            f64 = _get(cam_prim, "spcwarp:camera:focalLength", t, None)
            p64 = _get(cam_prim, "spcwarp:camera:pixelPitch", t, None)
            pp64 = _get(cam_prim, "spcwarp:camera:principalPoint", t, None)
            if f64 is not None and p64 is not None and _close(f64, f_m, 1e-6) and _close(p64, pitch_m, 1e-6):
                f_m, pitch_m = float(f64), float(p64)
            if pp64 is not None and max(abs(pp64[0] - pp[0]), abs(pp64[1] - pp[1])) < 1e-3:
                pp = (float(pp64[0]), float(pp64[1]))
            try:
                kmatrix, distortion = _lens_model(cam_prim, t)
                camera = Camera(W, axes, f_m, pitch_m, w, h, pp, kmatrix=kmatrix, distortion=distortion)
                sensor_kw = {}
                for fname, aname in _SENSOR_ATTRS.items():
                    v = _get(cam_prim, aname, t, None)
                    if v is not None:
                        sensor_kw[fname] = v
                sensor = SensorModel(**sensor_kw)
            except ValueError as exc:
                raise InputFileError(path, f"{cpath} at time code {c}: {exc}") from None
            exposure = 1.0
            ea = cam_prim.GetAttribute("exposure:time")
            if ea and ea.HasAuthoredValue():
                exposure = float(ea.Get(t))
            e64 = _get(cam_prim, "spcwarp:camera:exposureTime", t, None)
            if e64 is not None and (not (ea and ea.HasAuthoredValue()) or _close(e64, exposure, 1e-6)):
                exposure = float(e64)
            model = "gaskell"
            if model_attr and model_attr.HasAuthoredValue():
                model = str(model_attr.Get(t))
            try:
                model_id(model)
            except ValueError as exc:
                raise InputFileError(path, f"{ref.GetPath()}.{PHOTOMETRY_ATTR}: {exc}") from None
            Ll = _col_matrix(xc.GetLocalToWorldTransform(light))
            Rl, _, _ = _rigid(path, str(light.GetPath()), Ll)
            sun = Rb.T @ Rl[:, 2]
            sun = sun / np.linalg.norm(sun)
            dist = _get(light, "spcwarp:sun:distanceAU", t, None)
            views.append(
                View(
                    name=f"{cname}_{k:04d}",
                    time_s=0.0 if c is None else c / tcps,
                    camera=camera,
                    sun_direction=sun,
                    sensor=sensor,
                    photometric_model=model,
                    exposure_s=exposure,
                    time_code=c,
                    sun_distance_au=None if dist is None else float(dist),
                    camera_name=cname,
                )
            )
    views.sort(key=lambda v: (v.time_s, v.name))
    meta = {}
    raw = stage.GetRootLayer().customLayerData.get(METADATA_KEY)
    if raw:
        try:
            meta = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise InputFileError(path, f"customLayerData {METADATA_KEY!r} is not JSON: {exc}") from None
    return Scene(
        body=body,
        views=views,
        metadata=meta,
        spin=spin,
        meters_per_unit=mpu,
        up_axis=up if up in ("Y", "Z") else "Z",
        source=path,
    )


# ---------------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------------
def _quat(R: np.ndarray):
    """Gf.Quatd of the rotation matrix R (column convention, active)."""
    from pxr import Gf
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return Gf.Quatd(float(w), Gf.Vec3d(float(x), float(y), float(z)))


def _frame_z(d: np.ndarray) -> np.ndarray:
    """A rotation matrix whose third column is the unit vector ``d``."""
    z = d / np.linalg.norm(d)
    a = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _set_values(attr, by_time: list[tuple[float, object]]) -> None:
    """Author ``attr``: one default value if every view agrees, else one time sample per view."""
    first = by_time[0][1]
    if all(v == first for _, v in by_time):
        attr.Set(first)
    else:
        for t, v in by_time:
            attr.Set(v, t)


def _lens_model(cam_prim, t) -> tuple[np.ndarray | None, Distortion | None]:
    """The camera's ``spcwarp:kmatrix`` and ``spcwarp:distortion:*`` at time ``t`` (None where absent).

    Raises ``SpcwarpError`` (a ``ValueError``, reported with the prim and time code) for a value of
    the wrong size.
    """
    k = _get(cam_prim, KMATRIX_ATTR, t, None)
    kmatrix = None
    if k is not None:
        try:
            kmatrix = np.array(list(k), dtype=np.float64).reshape(2, 3)
        except (TypeError, ValueError):
            raise SpcwarpError(
                f"{KMATRIX_ATTR} must be 6 numbers (K11 K12 K13 K21 K22 K23), got {k!r}"
            ) from None
    terms = {}
    for name, aname in DISTORTION_ATTRS.items():
        v = _get(cam_prim, aname, t, None)
        if v is not None:
            try:
                terms[name] = Distortion(**{name: tuple(v)}).to_dict()[name]
            except (TypeError, ValueError) as exc:
                raise SpcwarpError(f"{aname}: {exc}") from None
    return kmatrix, (Distortion(**terms) if terms else None)


def _write_lens_model(cprim, cviews: list[View], Sdf) -> None:
    """Author the K-matrix and distortion attributes of one camera, if any of its views has them.

    Views without one get the value in effect (the default K-matrix, zero distortion), so that
    time samples cover every view.
    """
    if any(v.camera.kmatrix is not None for v in cviews):
        _set_values(
            cprim.CreateAttribute(KMATRIX_ATTR, Sdf.ValueTypeNames.DoubleArray),
            [(v.time_s, tuple(float(x) for x in v.camera.k_matrix.ravel())) for v in cviews],
        )
    if any(v.camera.distortion is not None for v in cviews):
        types = {"spc": Sdf.ValueTypeNames.Double4, "radial": Sdf.ValueTypeNames.Double3,
                 "tangential": Sdf.ValueTypeNames.Double2}  # fmt: skip
        for name, aname in DISTORTION_ATTRS.items():
            _set_values(
                cprim.CreateAttribute(aname, types[name]),
                [(v.time_s, getattr(v.camera.distortion or Distortion(), name)) for v in cviews],
            )


SCENE_SUFFIXES = (".usda", ".usdc", ".usd")
"""File name endings :func:`write_scene` accepts (text, binary, either)."""


def write_scene(scene: Scene, path: str | os.PathLike) -> Path:
    """Write a :class:`Scene` as a USD stage (``.usda`` text or ``.usdc``/``.usd`` binary), atomically.

    The stage has ``/World`` (default prim) with ``/World/Body`` (``UsdGeom.Mesh``: points in scene
    units, ``primvars:albedo`` and a grey ``primvars:displayColor``, spin xform ops), ``/World/Sun``
    (``UsdLux.DistantLight``, time-sampled ``xformOp:orient``), one ``UsdGeom.Camera`` per camera name
    (time-sampled ``xformOp:translate`` + ``xformOp:orient``), and ``/Render/Settings`` with one
    ``UsdRender.Product`` per camera. Time codes are seconds (``timeCodesPerSecond = 1``); each view's
    time code is its ``time_s``. Views are placed in the stage frame with ``scene.spin`` (identity when
    None). Points are stored as float32 (USD's ``point3f[]``).

    The file is written to a unique temporary beside ``path`` and renamed onto it only when the export
    succeeded (:func:`spcwarp.core.atomic.atomic_path`); no checks and no lock here: a command claims its
    output first with :func:`spcwarp.core.atomic.output_file` and passes the temporary it yields as
    ``path`` (it keeps the suffix, which picks the USD format).

    Parameters
    ----------
    scene : Scene
    path : output file (.usda, .usdc or .usd)

    Returns
    -------
    Path written.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> from spcwarp.io.usd import write_scene
    >>> scene = make_scene("terrain", seed=0, size=20, resolution=1.0,
    ...                    campaign=Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0))
    >>> path = write_scene(scene, pathlib.Path(tempfile.mkdtemp()) / "patch.usda")
    >>> path.name, path.read_text().startswith("#usda 1.0")
    ('patch.usda', True)
    """
    Gf, Sdf, Tf, Usd, UsdGeom, UsdLux, UsdRender, Vt = _pxr()
    path = Path(path)
    if path.suffix.lower() not in SCENE_SUFFIXES:
        raise SpcwarpError(f"{path}: scene files must end in {', '.join(SCENE_SUFFIXES)}")
    if not scene.views:
        raise SpcwarpError("a scene needs at least one view")
    mpu = float(scene.meters_per_unit)
    spin = scene.spin or Spin()
    views = sorted(scene.views, key=lambda v: (v.time_s, v.name))
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageMetersPerUnit(stage, mpu)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if scene.up_axis == "Z" else UsdGeom.Tokens.y)
    stage.SetTimeCodesPerSecond(1.0)
    stage.SetFramesPerSecond(1.0)
    times = sorted({float(v.time_s) for v in views})
    stage.SetStartTimeCode(times[0])
    stage.SetEndTimeCode(times[-1])
    layer = stage.GetRootLayer()
    layer.customLayerData = {METADATA_KEY: json.dumps(scene.metadata, sort_keys=True, allow_nan=False)}
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())

    # body
    body = scene.body
    albedo = body.albedo_or_ones()
    mesh = UsdGeom.Mesh.Define(stage, "/World/Body")
    pts = (body.vertices / mpu).astype(np.float32)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(body.n_triangles, 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(body.triangles.reshape(-1).astype(np.int32)))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateDoubleSidedAttr(False)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
    pv = UsdGeom.PrimvarsAPI(mesh)
    pv.CreatePrimvar("albedo", Sdf.ValueTypeNames.DoubleArray, UsdGeom.Tokens.vertex).Set(
        Vt.DoubleArray.FromNumpy(albedo)
    )
    grey = np.clip(0.5 * albedo, 0.0, 1.0).astype(np.float32)
    mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex).Set(
        Vt.Vec3fArray.FromNumpy(np.repeat(grey[:, None], 3, axis=1))
    )
    bprim = mesh.GetPrim()
    bprim.CreateAttribute(ROLE_ATTR, Sdf.ValueTypeNames.String).Set("body")
    _set_values(
        bprim.CreateAttribute(PHOTOMETRY_ATTR, Sdf.ValueTypeNames.String),
        [(v.time_s, v.photometric_model) for v in views],
    )
    bprim.CreateAttribute("spcwarp:spin:pole", Sdf.ValueTypeNames.Double3).Set(Gf.Vec3d(*spin.pole))
    bprim.CreateAttribute("spcwarp:spin:rate", Sdf.ValueTypeNames.Double).Set(spin.rate)
    bprim.CreateAttribute("spcwarp:spin:phase", Sdf.ValueTypeNames.Double).Set(spin.phase)
    orient = mesh.AddOrientOp(UsdGeom.XformOp.PrecisionDouble)
    orient.Set(_quat(spin.pole_matrix()))
    rot = mesh.AddRotateZOp(UsdGeom.XformOp.PrecisionDouble, "spin")
    for t in times:
        rot.Set(math.degrees(spin.angle(t)), t)

    # sun
    sun = UsdLux.DistantLight.Define(stage, "/World/Sun")
    sun.GetPrim().CreateAttribute(ROLE_ATTR, Sdf.ValueTypeNames.String).Set("sun")
    sun.CreateAngleAttr(0.53)
    sun_op = sun.AddOrientOp(UsdGeom.XformOp.PrecisionDouble)
    seen: dict[float, np.ndarray] = {}
    for v in views:
        s_world = spin.rotation(v.time_s) @ v.sun_direction
        if v.time_s in seen and np.abs(seen[v.time_s] - s_world).max() > 1e-12:
            raise SpcwarpError(f"views at time {v.time_s} s disagree on the Sun direction")
        seen[v.time_s] = s_world
    for t in times:
        sun_op.Set(_quat(_frame_z(seen[t])), t)
    dists = [(v.time_s, v.sun_distance_au) for v in views if v.sun_distance_au is not None]
    if dists:
        _set_values(sun.GetPrim().CreateAttribute("spcwarp:sun:distanceAU", Sdf.ValueTypeNames.Double), dists)

    # cameras
    render = UsdGeom.Scope.Define(stage, "/Render")
    settings = UsdRender.Settings.Define(stage, render.GetPath().AppendChild("Settings"))
    stage.SetMetadata("renderSettingsPrimPath", str(settings.GetPath()))
    by_cam: dict[str, list[View]] = {}
    for v in views:
        by_cam.setdefault(v.camera_name, []).append(v)
    product_paths = []
    for cname, cviews in by_cam.items():
        if not Sdf.Path.IsValidIdentifier(cname):
            raise SpcwarpError(f"camera name {cname!r} is not a valid USD prim name")
        tset = [v.time_s for v in cviews]
        if len(set(tset)) != len(tset):
            raise SpcwarpError(f"camera {cname!r} has two views at the same time")
        sizes = {(v.camera.width, v.camera.height) for v in cviews}
        if len(sizes) != 1:
            raise SpcwarpError(f"camera {cname!r}: views differ in image size {sorted(sizes)}")
        (w, h) = sizes.pop()
        cam = UsdGeom.Camera.Define(stage, world.GetPath().AppendChild(cname))
        cprim = cam.GetPrim()
        tr = cam.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
        ori = cam.AddOrientOp(UsdGeom.XformOp.PrecisionDouble)
        unit = 0.1 * mpu
        fl, ha, va, ho, vo = [], [], [], [], []
        f64, p64, pp64 = [], [], []
        for v in cviews:
            c = v.camera
            R = spin.rotation(v.time_s)
            pos = R @ c.position / mpu
            # USD camera local axes in world: X = c1, Y = -c2, Z = -c3
            Rc = np.stack([R @ c.axes[0], -(R @ c.axes[1]), -(R @ c.axes[2])], axis=1)
            tr.Set(Gf.Vec3d(*map(float, pos)), v.time_s)
            ori.Set(_quat(Rc), v.time_s)
            pitch_ap = c.pixel_pitch / unit
            fl.append((v.time_s, float(c.focal_length / unit)))
            ha.append((v.time_s, float(pitch_ap * w)))
            va.append((v.time_s, float(pitch_ap * h)))
            ho.append((v.time_s, float((w / 2 - c.principal_point[0]) * pitch_ap)))
            vo.append((v.time_s, float((c.principal_point[1] - h / 2) * pitch_ap)))
            f64.append((v.time_s, c.focal_length))
            p64.append((v.time_s, c.pixel_pitch))
            pp64.append((v.time_s, Gf.Vec2d(*c.principal_point)))
        _set_values(cam.CreateFocalLengthAttr(), fl)
        _set_values(cam.CreateHorizontalApertureAttr(), ha)
        _set_values(cam.CreateVerticalApertureAttr(), va)
        _set_values(cam.CreateHorizontalApertureOffsetAttr(), ho)
        _set_values(cam.CreateVerticalApertureOffsetAttr(), vo)
        cam.CreateProjectionAttr(UsdGeom.Tokens.perspective)
        dmax = max(np.linalg.norm(v.camera.position) for v in cviews) + np.abs(body.vertices).max()
        cam.CreateClippingRangeAttr(Gf.Vec2f(float(1e-3 * dmax / mpu), float(10 * dmax / mpu)))
        _set_values(cprim.CreateAttribute("spcwarp:camera:focalLength", Sdf.ValueTypeNames.Double), f64)
        _set_values(cprim.CreateAttribute("spcwarp:camera:pixelPitch", Sdf.ValueTypeNames.Double), p64)
        _set_values(cprim.CreateAttribute("spcwarp:camera:principalPoint", Sdf.ValueTypeNames.Double2), pp64)
        exp = [(v.time_s, float(v.exposure_s)) for v in cviews]
        if "exposure:time" in UsdGeom.Camera.GetSchemaAttributeNames(False):
            _set_values(cam.CreateExposureTimeAttr(), exp)
        _set_values(cprim.CreateAttribute("spcwarp:camera:exposureTime", Sdf.ValueTypeNames.Double), exp)
        _write_lens_model(cprim, cviews, Sdf)
        types = {"bit_depth": Sdf.ValueTypeNames.Int, "seed": Sdf.ValueTypeNames.Int64}
        for f in fields(SensorModel):
            attr = cprim.CreateAttribute(_SENSOR_ATTRS[f.name], types.get(f.name, Sdf.ValueTypeNames.Double))
            _set_values(attr, [(v.time_s, getattr(v.sensor, f.name)) for v in cviews])
        prod = UsdRender.Product.Define(stage, render.GetPath().AppendChild("Products").AppendChild(cname))
        prod.CreateCameraRel().SetTargets([cam.GetPath()])
        prod.CreateResolutionAttr(Gf.Vec2i(int(w), int(h)))
        product_paths.append(prod.GetPath())
        if len(product_paths) == 1:
            settings.CreateCameraRel().SetTargets([cam.GetPath()])
            settings.CreateResolutionAttr(Gf.Vec2i(int(w), int(h)))
    settings.CreatePixelAspectRatioAttr(1.0)
    settings.CreateAspectRatioConformPolicyAttr("expandAperture")
    settings.CreateProductsRel().SetTargets(product_paths)

    with atomic_path(path) as tmp:
        if not layer.Export(str(tmp)):
            raise OSError(f"{path}: USD export failed")
    return path


def with_views(scene: Scene, views: list[View]) -> Scene:
    """A copy of ``scene`` with other views (e.g. a subset of frames).

    Examples
    --------
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> from spcwarp.io.usd import with_views
    >>> scene = make_scene("terrain", seed=0, size=20, resolution=1.0,
    ...                    campaign=Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0))
    >>> first = with_views(scene, scene.views[:1])
    >>> len(first.views), len(scene.views), first.body is scene.body
    (1, 3, True)
    """
    return replace(scene, views=list(views))


def load_usd() -> None:
    """Import USD's Python modules now, before a command takes its output.

    USD loads its library modules lazily, while a stage is opened, and swallows a Python exception
    raised during that import (``Tf_PyPostProcessModule``, ``_LoadLibModules``): a SIGINT or SIGTERM
    arriving then would be lost and the build would run on to completion. With the modules loaded
    beforehand, an interruption during the work unwinds through the output block as it must
    (:func:`spcwarp.core.atomic.check_not_interrupted` also refuses the final rename after one).

    Examples
    --------
    >>> import sys
    >>> from spcwarp.io.usd import load_usd
    >>> load_usd()
    >>> "pxr.UsdGeom" in sys.modules
    True
    """
    from pxr import Gf, Sdf, Sdr, Tf, Usd, UsdGeom, UsdLux, UsdRender, UsdShade, Vt  # noqa: F401

    Usd.Stage.CreateInMemory()
