"""The renderer: ray-cast synthetic images of a body mesh with exact truth layers.

Pipeline per image (kernels in :mod:`spcwarp.kernels.render` and :mod:`spcwarp.kernels.render.sensor`):

1. The body, a :class:`spcwarp.core.mesh.TriangleMesh`, on one device: its cached
   :class:`spcwarp.core.mesh.MeshBVH` (``mesh.bvh(device, origin="center")``): a ``wp.Mesh`` (BVH) of
   float32 vertices relative to the ``origin`` (the centre of the vertices' bounding box, float64 on the
   host) plus per-vertex albedo and area-weighted vertex normals. It never changes and is built once per
   (mesh, device), so one BVH serves every frame of a campaign and every later call with the same mesh.
2. Ray casting: ``samples x samples`` stratified rays per pixel (sub-pixel grid
   ``(col + (a + 0.5) / n, row + (b + 0.5) / n)``), closest hit, shading normal (flat geometric by
   default), barycentric albedo, one shadow ray per lit hit (start lifted along the facet normal by a
   fraction of the local triangle size), radiance ``albedo * R(cos i, cos e, alpha)`` with the view's
   photometric model (:mod:`spcwarp.kernels.core.photometry`), averaged over the samples.
3. Sensor (:mod:`spcwarp.render.sensor`): DN = gain * radiance + background, shot and read noise seeded per image
   (:func:`spcwarp.render.sensor.image_seed` of the sensor seed and the frame index), quantisation, saturation.

Truth layers (``RenderedImage.truth``) come from the ray through each pixel centre (not averaged over the
sub-samples), so they describe one exact surface point per pixel:

============== ========================= ===============================================================
name           dtype, shape              meaning
============== ========================= ===============================================================
range          float32 (H, W)            metres from W to the surface point; NaN where no hit
incidence      float32 (H, W)            i, radians, from the shading normal (> pi/2 facing away)
emission       float32 (H, W)            e, radians
phase          float32 (H, W)            alpha, radians
normal         float32 (H, W, 3)         unit shading normal, body frame
point          float64 (H, W, 3)         body-frame surface point, metres (float32 offset + float64 origin)
shadow         bool (H, W)               hit but not lit: cast shadow or facing away from the Sun
visible        bool (H, W)               the pixel-centre ray hits the body
albedo         float32 (H, W)            interpolated vertex albedo; NaN where no hit
radiance       float32 (H, W)            noise-free albedo * R averaged over the samples (0 off the body)
coverage       float32 (H, W)            fraction of the sub-pixel rays that hit the body
shadow_code    uint8 (H, W)              0 lit or no hit, 1 cast shadow, 2 facing away from the Sun
face           int32 (H, W)              index of the hit triangle, -1 where none (on disk only on request)
============== ========================= ===============================================================

Off the body the float geometry layers are NaN (never silently: ``visible`` says where), masks False.
``render_campaign`` writes :data:`DISK_TRUTH_LAYERS` by default (``RenderSettings.truth_layers``).

All device arithmetic is float32; positions are relative to the BVH origin, so the float32 resolution
is that of the body's size (docs/method.md section 11), not of its distance from any other origin.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import secrets
import shutil
import signal
import threading
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import warp as wp

from spcwarp.core.atomic import (
    PARTIAL_TAG,
    OutputLock,
    check_output,
    check_partial_folder,
    read_marker,
    remove_stray_temporaries,
    replace_directory,
)
from spcwarp.core.camera import Camera
from spcwarp.core.errors import OutputError, SpcwarpError
from spcwarp.core.mesh import MeshBVH, TriangleMesh
from spcwarp.core.photometry import model_id
from spcwarp.core.runtime import init, resolve_device
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.io.images import ImageMeta, SensorModel, is_plain_name, sidecar_path, write_image
from spcwarp.io.jsonfile import read_json_object as _read_json
from spcwarp.io.jsonfile import write_json
from spcwarp.kernels.render import raycast as krender
from spcwarp.render.sensor import apply_sensor_device, image_seed

__all__ = [
    "DISK_TRUTH_LAYERS",
    "MANIFEST_NAME",
    "RenderSettings",
    "RenderedImage",
    "parse_frames",
    "render_campaign",
    "render_radiance",
    "render_scene",
    "iter_render_scene",
    "render_view",
]

DISK_TRUTH_LAYERS: tuple[str, ...] = (
    "range",
    "incidence",
    "emission",
    "phase",
    "normal",
    "point",
    "shadow",
    "visible",
    "albedo",
    "radiance",
)
"""Truth layers :func:`render_campaign` writes by default (``face``, ``coverage`` and ``shadow_code`` are
available in memory and can be requested with ``RenderSettings.truth_layers``)."""

MANIFEST_NAME = "manifest.json"
"""File written last into a campaign directory; its presence marks the directory as complete."""

CAMPAIGN_FORMAT = "spcwarp-campaign"
"""The ``format`` of a campaign's manifest: the marker that makes a folder an earlier spcwarp campaign,
the only kind of folder ``render --overwrite`` replaces."""

STATE_NAME = "render-state.json"
"""File written first into a campaign's partial directory: what is being rendered, checked by resume."""

STATE_FORMAT = "spcwarp-render-state"
"""The ``format`` of :data:`STATE_NAME`: marks a partial directory as spcwarp's own."""


@dataclass(frozen=True)
class RenderSettings:
    """How images are rendered (everything not in the scene).

    Attributes
    ----------
    samples : int in [1, 16]; default 2
        Sub-pixel rays per pixel along each axis: ``samples**2`` stratified rays per pixel
        (antialiasing); the truth layers always come from the pixel-centre ray. The bound keeps a
        frame's work within ``256`` rays per pixel. A detector integrates over its pixel; one ray
        per pixel (``1``) samples one point of it, which on a mesh as fine as the pixel or finer shows
        one facet's brightness per pixel (aliasing). Measured on a rendered 240 m terrain (roughness
        3 m, 0.5 m facets, 1 m pixels; docs/method.md section 6): the images at 1 and 2 rays per axis differ by
        15 % of their mean brightness on average, and L-maps built from the true heights with the
        true cameras settle at 0.160 GSD height RMS from point-sampled images against 0.130 GSD at
        2 x 2 rays (0.131 at 3 x 3), so 2 is the default; 1 remains for speed.
    shading : ``"flat"`` or ``"smooth"``; default ``"flat"``
        Shading normal: the hit facet's geometric normal (flat, the exact geometry of the mesh), or the
        barycentric interpolation of area-weighted vertex normals (smooth; visibility and shadow rays
        still use the facet geometry, so the terminator can show facet steps).
    shadows : bool; default True
        Cast shadow rays; False lights every point facing the Sun.
    shadow_offset : float in [0, 1]; default 1e-3
        The shadow ray starts at the hit point lifted along the facet normal by
        ``shadow_offset * h + 32 eps |P|``, ``h = sqrt(2 area)`` of the hit triangle, ``eps`` the float32
        epsilon and ``|P|`` the distance from the model origin.
    noise : bool; default True
        Apply the sensor's shot and read noise; False gives the expected DN (rounded and clipped).
    require_hit : bool; default True
        Raise :class:`~spcwarp.core.errors.SpcwarpError` naming the frame when a camera sees no part of the body.
    truth_layers : tuple of str; default :data:`DISK_TRUTH_LAYERS`
        Truth layers :func:`render_campaign` writes to disk (names of the ``RenderedImage.truth`` keys).

    Examples
    --------
    >>> from spcwarp.render.raycast import RenderSettings
    >>> s = RenderSettings(samples=2, noise=False, truth_layers=("range", "face"))
    >>> s.to_dict()["truth_layers"], s.shading
    (['range', 'face'], 'flat')
    >>> RenderSettings(samples=32)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --samples: must be an integer in [1, 16], got 32
    """

    samples: int = bounded(
        2, lo=1, hi=16, integer=True, doc="N x N stratified rays per pixel", option="--samples"
    )
    shading: str = "flat"
    shadows: bool = True
    shadow_offset: float = bounded(
        1.0e-3,
        lo=0.0,
        hi=1.0,
        doc="shadow-ray start lift, in triangle sizes",
        option="render setting 'shadow_offset'",
    )
    noise: bool = True
    require_hit: bool = True
    truth_layers: tuple[str, ...] = DISK_TRUTH_LAYERS

    def __post_init__(self) -> None:
        check_bounds(self)
        object.__setattr__(self, "samples", int(self.samples))
        if self.shading not in ("flat", "smooth"):
            raise SpcwarpError(f"render setting 'shading' must be 'flat' or 'smooth', got {self.shading!r}")
        object.__setattr__(self, "shadow_offset", float(self.shadow_offset))
        layers = tuple(self.truth_layers)
        unknown = [n for n in layers if n not in _ALL_TRUTH]
        if unknown:
            raise SpcwarpError(f"unknown truth layer(s) {unknown}; known: {', '.join(_ALL_TRUTH)}")
        object.__setattr__(self, "truth_layers", layers)

    def to_dict(self) -> dict:
        """JSON-ready dict of every field."""
        d = asdict(self)
        d["truth_layers"] = list(self.truth_layers)
        return d


_ALL_TRUTH = DISK_TRUTH_LAYERS + ("coverage", "shadow_code", "face")


def _device_mesh(body, device: str | None = None) -> MeshBVH:
    """The render BVH of ``body``: a :class:`MeshBVH` as it is (its own device), else
    ``TriangleMesh.coerce(body).bvh(device, origin="center")`` (built once per mesh and device, cached
    on the mesh)."""
    if isinstance(body, MeshBVH):
        return body
    return TriangleMesh.coerce(body).bvh(device, origin="center")


@dataclass
class RenderedImage:
    """One rendered image with its truth and metadata.

    Attributes
    ----------
    image : (H, W) float32, DN
        The sensor output (noisy, quantised unless the sensor is a float sensor), as the solver reads it.
    dn : (H, W) ``meta.sensor.dtype``
        The same values in the sensor's storage dtype (uint16 for integer sensors, float32 otherwise):
        what is written to disk.
    truth : dict of str -> array
        Truth layers (see the module docstring), from the pixel-centre ray.
    meta : ImageMeta
        Camera, Sun, sensor, photometric model, time; ``meta.extra`` holds ``frame`` (index in the scene),
        ``noise_seed`` (the per-image seed used) and ``render`` (the :class:`RenderSettings`).
    """

    image: np.ndarray
    dn: np.ndarray
    truth: dict[str, np.ndarray]
    meta: ImageMeta = field(repr=False)

    @property
    def radiance(self) -> np.ndarray:
        """(H, W) float32 noise-free albedo * R (the ``radiance`` truth layer)."""
        return self.truth["radiance"]


# ---------------------------------------------------------------------------------------------------
# One view
# ---------------------------------------------------------------------------------------------------
def _view_field(view, *names, default=None):
    for n in names:
        if hasattr(view, n):
            return getattr(view, n)
    return default


def render_radiance(
    model: TriangleMesh | MeshBVH,
    camera: Camera,
    sun_direction: np.ndarray,
    *,
    photometric_model: str | int = "gaskell",
    settings: RenderSettings | None = None,
) -> dict[str, wp.array]:
    """Ray-cast one view of a mesh; returns device arrays (no sensor, no host copies).

    Parameters
    ----------
    model : TriangleMesh or MeshBVH
        The body (metres, body frame). A TriangleMesh is cast on Warp's default device with its cached
        bounding-box-centred BVH (``model.bvh(None, origin="center")``); a MeshBVH on its own device
        about its own origin.
    camera : Camera, body frame
    sun_direction : (3,) float, unit vector towards the Sun, body frame
    photometric_model : str or int; a name of :data:`spcwarp.core.photometry.MODELS` (or its id)
    settings : RenderSettings, optional

    Returns
    -------
    dict of wp.array2d on the BVH's device: ``radiance``, ``coverage`` (float32), ``visible``,
    ``shadow_code`` (uint8), ``face`` (int32), ``range``, ``incidence``, ``emission``, ``phase``,
    ``albedo`` (float32), ``normal``, ``point`` (vec3, metres relative to the BVH's ``origin``).

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (the camera rays) and Eq. 4 (the reflectance of the ``"gaskell"``
    model).

    Examples
    --------
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> from spcwarp.render.raycast import render_radiance
    >>> scene = make_scene("terrain", seed=0, size=20, resolution=1.0,
    ...                    campaign=Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0))
    >>> view = scene.views[0]
    >>> out = render_radiance(scene.body.bvh("cpu", origin="center"), view.camera, view.sun_direction)
    >>> out["radiance"].shape, out["radiance"].device
    ((32, 32), 'cpu')
    >>> float(out["radiance"].numpy().max()) <= 1.0  # albedo x R, no sensor
    True
    """
    init()
    model = _device_mesh(model)
    settings = settings or RenderSettings()
    mid = model_id(photometric_model) if isinstance(photometric_model, str) else int(photometric_model)
    sun = np.asarray(sun_direction, dtype=np.float64).reshape(3)
    ns = float(np.linalg.norm(sun))
    if not np.isfinite(ns) or ns == 0.0:
        raise SpcwarpError(f"sun direction must be a non-zero finite vector, got {sun.tolist()}")
    sun = sun / ns
    dev = model.device
    h, w = camera.height, camera.width
    dist = float(np.linalg.norm(camera.position - model.origin))
    max_t = dist + 2.0 * model.radius + 1.0
    shadow_max_t = 2.0 * model.radius * 1.001 + 1.0 if settings.shadows else 0.0

    def z(dtype):
        return wp.empty((h, w), dtype=dtype, device=dev)

    out = {
        "radiance": z(wp.float32),
        "coverage": z(wp.float32),
        "visible": z(wp.uint8),
        "shadow_code": z(wp.uint8),
        "face": z(wp.int32),
        "range": z(wp.float32),
        "incidence": z(wp.float32),
        "emission": z(wp.float32),
        "phase": z(wp.float32),
        "albedo": z(wp.float32),
        "normal": z(wp.vec3),
        "point": z(wp.vec3),
    }
    wp.launch(
        krender.render_kernel,
        dim=(h, w),
        inputs=[
            model.mesh.id,
            model.points,
            model.indices,
            model.vertex_normals,
            model.albedo,
            camera.to_warp(model.origin),
            wp.vec3(*sun.astype(np.float32)),
            mid,
            settings.samples,
            1 if settings.shading == "smooth" else 0,
            settings.shadow_offset,
            max_t,
            shadow_max_t,
        ],
        outputs=[out[k] for k in out],
        device=dev,
    )
    return out


def render_view(
    model: TriangleMesh | MeshBVH,
    view,
    *,
    settings: RenderSettings | None = None,
    index: int = 0,
    name: str | None = None,
) -> RenderedImage:
    """Render one view of a scene: ray casting, sensor model, truth layers, metadata.

    Parameters
    ----------
    model : TriangleMesh or MeshBVH
        The body; where the work runs and the float32 origin as in :func:`render_radiance`.
    view : spcwarp.io.usd.View
        Needs ``camera`` (body frame), ``sun_direction``, ``sensor`` (SensorModel), the photometric model
        name (``photometric_model``), ``time_s`` and ``time_code``.
    settings : RenderSettings, optional
    index : int; the frame index in the campaign (seeds the noise with
        :func:`spcwarp.render.sensor.image_seed`)
    name : str, optional; image name (default the view's ``name`` or ``image_{index:04d}``)

    Returns
    -------
    RenderedImage

    Raises
    ------
    SpcwarpError
        When the camera sees no part of the body (and ``settings.require_hit``), naming the frame.
    ValueError
        For an unknown photometric model name.

    References
    ----------
    Gaskell et al. (2008), Eq. 2 (DN = Lambda a R + Phi, plus the sensor's noise) and Eq. 4.

    Examples
    --------
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> from spcwarp.render.raycast import render_view
    >>> scene = make_scene("terrain", seed=0, size=20, resolution=1.0,
    ...                    campaign=Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0))
    >>> r = render_view(scene.body.bvh("cpu", origin="center"), scene.views[0], index=0)
    >>> r.image.dtype, r.dn.dtype, r.image.shape, r.meta.name
    (dtype('float32'), dtype('uint16'), (32, 32), 'Camera_0000')
    >>> sorted(r.truth)
    ['albedo', 'coverage', 'emission', 'face', 'incidence', 'normal', 'phase', 'point', 'radiance',
     'range', 'shadow', 'shadow_code', 'visible']
    >>> bool(r.truth["visible"].any()), r.truth["point"].dtype, r.meta.extra["frame"]
    (True, dtype('float64'), 0)
    """
    settings = settings or RenderSettings()
    model = _device_mesh(model)
    camera: Camera = view.camera
    sun = np.asarray(view.sun_direction, dtype=np.float64)
    pmodel = str(_view_field(view, "photometric_model", "photometry", "model", default="gaskell"))
    model_id(pmodel)
    sensor: SensorModel = _view_field(view, "sensor", default=None) or SensorModel()
    name = name or _view_field(view, "name", default=None) or f"image_{index:04d}"
    dev_out = render_radiance(model, camera, sun, photometric_model=pmodel, settings=settings)
    visible = dev_out["visible"].numpy().astype(bool)
    if settings.require_hit and not visible.any() and not (dev_out["coverage"].numpy() > 0).any():
        raise SpcwarpError(
            f"frame {index} ({name}): the camera sees no part of the body "
            f"(camera at {np.round(camera.position, 3).tolist()} m, boresight {np.round(camera.axes[2], 4).tolist()})"
        )
    seed = image_seed(sensor.seed, index)
    dn_dev = apply_sensor_device(dev_out["radiance"], sensor, seed=seed, noise=settings.noise)
    image = dn_dev.numpy()
    dn = image.astype(sensor.dtype)
    truth: dict[str, np.ndarray] = {}
    for key in ("range", "incidence", "emission", "phase", "albedo", "radiance", "coverage"):
        truth[key] = dev_out[key].numpy()
    truth["normal"] = dev_out["normal"].numpy().reshape(camera.height, camera.width, 3)
    truth["point"] = (
        dev_out["point"].numpy().reshape(camera.height, camera.width, 3).astype(np.float64) + model.origin
    )
    code = dev_out["shadow_code"].numpy()
    truth["shadow_code"] = code
    truth["shadow"] = code != 0
    truth["visible"] = visible
    truth["face"] = dev_out["face"].numpy()
    extra = {"frame": int(index), "noise_seed": seed, "render": settings.to_dict()}
    if hasattr(view, "to_image_meta"):
        meta = view.to_image_meta(extra=extra)
        if meta.name != name:
            meta = replace(meta, name=name)
    else:
        time_code = _view_field(view, "time_code", default=None)
        meta = ImageMeta(
            name=name,
            time_s=float(_view_field(view, "time_s", default=0.0) or 0.0),
            camera=camera,
            sun_direction=sun / np.linalg.norm(sun),
            exposure_s=float(_view_field(view, "exposure_s", default=1.0) or 1.0),
            photometric_model=pmodel,
            sensor=sensor,
            time_code=None if time_code is None else float(time_code),
            sun_distance_au=_view_field(view, "sun_distance_au", default=None),
            extra=extra,
        )
    return RenderedImage(image=image, dn=dn, truth=truth, meta=meta)


# ---------------------------------------------------------------------------------------------------
# Scenes and campaigns
# ---------------------------------------------------------------------------------------------------
def with_scene_lidar(rendered: RenderedImage, scene, index: int) -> RenderedImage:
    """The rendered image with the scene's LIDAR range of frame ``index`` in its metadata, if it has one.

    Descent scenes (``scene make --campaign descent``) record one noisy boresight range per view in
    ``metadata["descent"]`` (``lidar_range_m``, ``lidar_noise_m``, metres); the sidecar carries that
    draw as ``lidar_range_m`` and ``lidar_sigma_m``. Other scenes are returned unchanged.

    Parameters
    ----------
    rendered : RenderedImage
    scene : spcwarp.io.usd.Scene (anything with a ``metadata`` dict)
    index : int, the view index in the scene

    Returns
    -------
    RenderedImage
    """
    meta_src = getattr(scene, "metadata", None) or {}
    descent = meta_src.get("descent") if isinstance(meta_src, dict) else None
    ranges = descent.get("lidar_range_m") if isinstance(descent, dict) else None
    if not isinstance(ranges, list) or not 0 <= index < len(ranges):
        return rendered
    r = float(ranges[index])
    if not math.isfinite(r):
        return rendered
    sigma = float(descent.get("lidar_noise_m", 0.0))
    meta = replace(rendered.meta, lidar_range_m=r, lidar_sigma_m=sigma if sigma > 0 else None)
    return replace(rendered, meta=meta)


def _scene_views(scene) -> list:
    views = _view_field(scene, "views", "frames", default=None)
    if views is None:
        raise SpcwarpError("scene has no 'views'")
    return list(views)


def _view_name(view, index: int) -> str:
    return str(_view_field(view, "name", default=None) or f"image_{index:04d}")


def parse_frames(spec: str | Iterable[int] | None, n_views: int) -> list[int]:
    """Frame indices from ``"0,2,5-9"`` (inclusive ranges) or an iterable of ints; None = all.

    Raises ``ValueError`` naming a bad item or an index outside ``0 .. n_views - 1``. Duplicates are removed,
    order is ascending. A range's ends are checked against ``n_views`` before it is expanded, so
    ``"0-999999999"`` is an error at once, not a billion-item list.

    Examples
    --------
    >>> from spcwarp.render.raycast import parse_frames
    >>> parse_frames("4,0,2-3", 6), parse_frames(None, 3), parse_frames([2, 2, 1], 3)
    ([0, 2, 3, 4], [0, 1, 2], [1, 2])
    >>> parse_frames("0-999999999", 6)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: frame(s) [999999999] out of range: the scene has 6 views (0..5)
    """
    if spec is None:
        return list(range(n_views))
    items: list[int] = []
    bad: list[int] = []
    if isinstance(spec, str):
        for part in spec.split(","):
            part = part.strip()
            if not part:
                continue
            try:
                if "-" in part[1:]:
                    a, b = part.split("-", 1) if part[0] != "-" else (part, "")
                    lo, hi = int(a), int(b)
                    if hi < lo:
                        raise ValueError
                    ends = [v for v in (lo, hi) if not 0 <= v < n_views]
                    if ends:  # never expand a range that leaves the scene
                        bad.extend(ends)
                        continue
                    items.extend(range(lo, hi + 1))
                else:
                    items.append(int(part))
            except ValueError:
                raise SpcwarpError(f"bad frame list item {part!r} in {spec!r} (use e.g. 0,2,5-9)") from None
    else:
        items = [int(i) for i in spec]
    bad += [i for i in items if not 0 <= i < n_views]
    if bad:
        raise SpcwarpError(
            f"frame(s) {sorted(set(bad))} out of range: the scene has {n_views} views (0..{n_views - 1})"
        )
    if not items:
        raise SpcwarpError("no frames selected")
    return sorted(set(items))


def iter_render_scene(
    scene,
    *,
    frames: str | Sequence[int] | None = None,
    settings: RenderSettings | None = None,
    device: str | None = None,
    progress: bool = False,
    model: TriangleMesh | MeshBVH | None = None,
) -> Iterator[RenderedImage]:
    """Yield the rendered images of a scene's views one by one (see :func:`render_scene`).

    Examples
    --------
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> from spcwarp.render.raycast import iter_render_scene
    >>> scene = make_scene("terrain", seed=0, size=20, resolution=1.0,
    ...                    campaign=Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0))
    >>> for r in iter_render_scene(scene, frames="1-2", device="cpu"):
    ...     print(r.meta.name, r.image.shape)
    Camera_0001 (32, 32)
    Camera_0002 (32, 32)
    """
    views = _scene_views(scene)
    idx = parse_frames(frames, len(views))
    settings = settings or RenderSettings()
    for i in idx:
        model_id(str(_view_field(views[i], "photometric_model", "photometry", "model", default="gaskell")))
    bvh = _device_mesh(scene.body if model is None else model, device)
    bar = _progress(len(idx), progress, "render")
    try:
        for i in idx:
            r = render_view(bvh, views[i], settings=settings, index=i, name=_view_name(views[i], i))
            yield with_scene_lidar(r, scene, i)
            bar.update(1)
    finally:
        bar.close()


def render_scene(
    scene,
    *,
    frames: str | Sequence[int] | None = None,
    settings: RenderSettings | None = None,
    device: str | None = None,
    progress: bool = True,
    model: TriangleMesh | MeshBVH | None = None,
) -> list[RenderedImage]:
    """Render the views of an in-memory scene (e.g. from :func:`spcwarp.scene.generate.make_scene`).

    Parameters
    ----------
    scene : spcwarp.io.usd.Scene (``body`` TriangleMesh and ``views``)
    frames : ``"0,2,5-9"`` or a sequence of view indices; None = all views
    settings : RenderSettings, optional
    device : str, optional; Warp device (default Warp's default); ignored when ``model`` is a MeshBVH
    progress : bool; show a tqdm progress bar (stderr)
    model : TriangleMesh or MeshBVH, optional
        The mesh to cast instead of ``scene.body`` (default). The body's BVH
        (``scene.body.bvh(device, origin="center")``) is cached on the mesh, so rendering the same
        scene again reuses it without passing anything; a MeshBVH is used as it is (its device).

    Returns
    -------
    list of RenderedImage, in frame order; ``meta.extra["frame"]`` is each image's view index.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> from spcwarp.render.raycast import RenderSettings, render_scene
    >>> scene = make_scene("terrain", seed=0, size=20, resolution=1.0,
    ...                    campaign=Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0))
    >>> images = render_scene(scene, device="cpu", progress=False)
    >>> [r.meta.name for r in images], images[0].image.shape
    (['Camera_0000', 'Camera_0001', 'Camera_0002'], (32, 32))
    >>> again = render_scene(scene, frames=[0], device="cpu", progress=False)  # the same seeded noise
    >>> bool(np.array_equal(again[0].dn, images[0].dn))
    True
    >>> clean = render_scene(scene, frames="0", settings=RenderSettings(samples=2, noise=False),
    ...                      device="cpu", progress=False)
    >>> clean[0].meta.extra["render"]["samples"]
    2
    """
    return list(
        iter_render_scene(
            scene, frames=frames, settings=settings, device=device, progress=progress, model=model
        )
    )


def _progress(total: int, enabled: bool, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, disable=not enabled, desc=desc, unit="image", leave=False)


_FORMATS = {"png": ".png", "tif": ".tif", "tiff": ".tif", "exr": ".exr", "fits": ".fits"}


def _stored_image(r: RenderedImage, ext: str) -> np.ndarray:
    if ext == ".png":
        if r.dn.dtype != np.uint16 and r.dn.dtype != np.uint8:
            raise SpcwarpError(
                "png stores integer DN only; this sensor has bit_depth 0 (float DN): use tiff, exr or fits"
            )
        return r.dn
    if ext == ".exr":
        return r.image.astype(np.float32)
    return r.dn


def _frame_complete(
    directory: Path,
    name: str,
    ext: str,
    layers: Sequence[str] = (),
    frame: int | None = None,
) -> bool:
    """True when image ``name`` in ``directory`` is completely written: its sidecar (written last) exists,
    names this image, lists every truth layer in ``layers`` (and, given ``frame``, that frame index), and
    every file it names exists *in* ``directory``.

    A sidecar is not trusted with paths: a file name that is absolute or has a folder part (``/``,
    ``..``) never counts as present, so such a frame is incomplete (and re-rendered by resume).
    """
    img = directory / f"{name}{ext}"
    sp = sidecar_path(img)
    if not (img.is_file() and not img.is_symlink() and sp.is_file() and not sp.is_symlink()):
        return False
    side = _read_json(sp)
    if side is None or side.get("image") != img.name:
        return False
    truth = side.get("truth", {})
    if not isinstance(truth, dict) or any(k not in truth for k in layers):
        return False
    if frame is not None:
        try:
            if int(side["meta"]["extra"]["frame"]) != int(frame):
                return False
        except (KeyError, TypeError, ValueError):
            return False
    for entry in truth.values():
        f = entry.get("file") if isinstance(entry, dict) else None
        if not is_plain_name(f):
            return False
        p = directory / f
        if not p.is_file() or p.is_symlink():
            return False
    return True


def _complete_frames(directory: Path, ext: str, layers: Sequence[str] = ()) -> list[tuple[int, str]]:
    """(frame index, image file name) of every complete image in ``directory``, by frame."""
    done = []
    for sp in directory.glob("*.json"):
        side = _read_json(sp)
        if side is None:
            continue
        try:
            frame = int(side["meta"]["extra"]["frame"])
            name = str(side["image"])
        except (KeyError, TypeError, ValueError):
            continue
        if not is_plain_name(name) or not name.endswith(ext):
            continue
        if _frame_complete(directory, name[: -len(ext)], ext, layers, frame):
            done.append((frame, name))
    return sorted(done)


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def partial_directory(out_dir: str | os.PathLike) -> Path:
    """The hidden sibling ``.NAME.partial`` a campaign is rendered into before it is renamed to ``NAME``.

    The path is made absolute without following links (a linked output is refused anyway).
    """
    p = Path(os.path.abspath(os.fspath(out_dir)))
    return p.parent / f".{p.name}.partial"


def _check_partial(part: Path, out: Path, scene_path: Path) -> None:
    """Refuse a partial folder that spcwarp did not make (a link, a file, a folder without our state)."""
    check_partial_folder(
        part, out=out, state_name=STATE_NAME, state_format=STATE_FORMAT, what="render", verb="render"
    )
    if not part.exists():
        return
    real_part = Path(os.path.realpath(part))
    real_scene = Path(os.path.realpath(scene_path))
    if real_scene == real_part or real_part in real_scene.parents:
        raise OutputError(f"{part}: holds the input {scene_path}; move the scene out of it (--out {out})")


def _link_or_copy(src: str, dst: str) -> None:
    """Hard-link ``src`` to ``dst`` (the original file is never modified: spcwarp replaces files by
    rename), or copy it where the file system has no hard links."""
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        shutil.copy2(src, dst, follow_symlinks=False)


def _aside(path: Path) -> Path:
    """A stray-temporary name beside ``path`` (``.NAME.XXXXXXXX.spcwarp-partial``): what a killed run
    leaves under it is deleted by the next run on the same output."""
    stem = path.name[1:-8] if path.name.startswith(".") and path.name.endswith(".partial") else path.name
    return path.parent / f".{stem}.{secrets.token_hex(4)}{PARTIAL_TAG}"


def _discard(part: Path) -> None:
    """Delete the partial folder ``part`` (ours): renamed aside first, so a kill half-way leaves only a
    stray temporary, never a half-deleted partial folder. Links inside are removed, not followed."""
    if not part.is_dir() or part.is_symlink():
        return
    gone = _aside(part)
    os.replace(part, gone)
    shutil.rmtree(gone, ignore_errors=True)


def _clone_campaign(out: Path, part: Path) -> None:
    """Start a resume of the finished campaign ``out`` in ``part``; ``out`` itself stays untouched.

    The copy (hard links) is made under a stray-temporary name and renamed to ``part`` when complete.
    """
    tmp = _aside(part)
    try:
        shutil.copytree(out, tmp, symlinks=True, copy_function=_link_or_copy)
        (tmp / MANIFEST_NAME).unlink(missing_ok=True)
        os.replace(tmp, part)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _remove_frame_files(part: Path, names: Iterable[str], ext: str) -> None:
    """Delete the files of frames ``names`` in ``part`` (``NAME.EXT``, ``NAME.json``, ``NAME.truth.*``):
    what an incomplete attempt left. Only files named after those views are touched."""
    names = {n for n in names if "." not in n}
    if not names:
        return
    for entry in part.iterdir():
        base, dot, rest = entry.name.partition(".")
        if base not in names or not dot:
            continue
        if rest in (ext[1:], "json") or rest.startswith("truth."):
            if entry.is_symlink() or entry.is_file():
                entry.unlink(missing_ok=True)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT/SIGTERM back (delivered after the block) while a folder is being swapped into place."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def render_campaign(
    scene_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    frames: str | Sequence[int] | None = None,
    settings: RenderSettings | None = None,
    device: str | None = None,
    format: str = "png",
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Render a USD campaign to a directory of images, sidecars and truth layers.

    Output layout (:mod:`spcwarp.io.images`): per view ``NAME.EXT`` + ``NAME.json`` + ``NAME.truth.LAYER.*``,
    and ``manifest.json`` (``"format": "spcwarp-campaign"``, scene, its SHA-256, frames, images,
    settings) written last.

    Ownership (``docs/cli.md``): ``out_dir`` is checked before any work
    (:func:`spcwarp.core.atomic.check_output`): it may not be a symbolic link, a file, ``.``, the working
    directory or an ancestor of it, or a folder holding the scene; an existing non-empty folder is
    replaced (``overwrite``) or continued (``resume``) only when it is an earlier campaign (its manifest
    has ``"format": "spcwarp-campaign"``). An exclusive lock (:class:`spcwarp.core.atomic.OutputLock`) on
    ``out_dir`` is held for the whole run, so a second render of the same output is refused.

    Completeness and resume: the campaign is rendered into the hidden sibling ``.OUT.partial`` (see
    :func:`partial_directory`), which starts with ``render-state.json`` (scene path and SHA-256, settings,
    format). Each frame's files are written atomically, its sidecar last, so a frame is complete exactly
    when its sidecar and every file it names exist in the folder. When every *requested* frame is
    complete, the manifest (the requested frames plus those completed by earlier runs) is written and the
    directory is swapped into place with :func:`spcwarp.core.atomic.replace_directory` (an earlier ``OUT`` is
    removed only after the new one is in place): a directory named ``OUT`` is always complete. A failed
    run leaves at most ``.OUT.partial`` (never ``OUT``): an input error (bad frame, camera that sees
    nothing, unknown model) removes it, any other interruption (SIGINT, SIGTERM) keeps its finished frames
    for ``resume=True``, which re-renders only the frames not complete, after checking the state file
    matches (same scene contents, settings and format; the scene file may have moved). Resume and the
    final rename delete stray temporaries that a killed run left. Resuming onto a complete ``OUT``
    renders only frames it lacks, in a hard-linked copy, so ``OUT`` is untouched until the end.

    Parameters
    ----------
    scene_path : USD stage (read with :func:`spcwarp.io.usd.read_scene`)
    out_dir : output directory
    frames : ``"0,2,5-9"`` or a sequence of view indices; None = all
    settings : RenderSettings, optional
    device : str, optional; Warp device
    format : ``"png"`` (16-bit DN), ``"tiff"`` (DN dtype), ``"exr"`` (float32 DN) or ``"fits"``
    resume : bool; continue an interrupted or extend a finished campaign (see above)
    overwrite : bool; replace an existing campaign ``out_dir`` (otherwise an existing one is an error
        unless resuming)
    progress : bool; tqdm progress bar

    Returns
    -------
    Path of the finished directory.

    Raises
    ------
    OutputError
        For an output path it refuses (see above) or one that another process is rendering.
    SpcwarpError
        For bad input (scene, frames, format).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> from spcwarp.io.images import read_campaign
    >>> from spcwarp.io.usd import write_scene
    >>> from spcwarp.render.raycast import render_campaign
    >>> scene = make_scene("terrain", seed=0, size=20, resolution=1.0,
    ...                    campaign=Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0))
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> scene_path = write_scene(scene, folder / "patch.usda")
    >>> out = render_campaign(scene_path, folder / "images", device="cpu", progress=False)
    >>> sorted(p.name for p in out.glob("Camera_0000*"))
    ['Camera_0000.json', 'Camera_0000.png', 'Camera_0000.truth.albedo.exr',
     'Camera_0000.truth.emission.exr', 'Camera_0000.truth.incidence.exr',
     'Camera_0000.truth.normal.exr', 'Camera_0000.truth.phase.exr', 'Camera_0000.truth.point.tif',
     'Camera_0000.truth.radiance.exr', 'Camera_0000.truth.range.exr', 'Camera_0000.truth.shadow.tif',
     'Camera_0000.truth.visible.tif']
    >>> (out / "manifest.json").is_file(), len(read_campaign(out))
    (True, 3)
    """
    settings = settings or RenderSettings()
    fmt = str(format).lower().lstrip(".")
    if fmt not in _FORMATS:
        raise SpcwarpError(f"unknown image format {format!r}; use one of png, tiff, exr, fits")
    ext = _FORMATS[fmt]
    scene_path = Path(scene_path)
    check = dict(
        inputs=[scene_path],
        overwrite=overwrite,
        directory=True,
        marker=MANIFEST_NAME,
        kind=CAMPAIGN_FORMAT,
        resume=resume,
    )
    out = check_output(out_dir, **check)
    part = partial_directory(out)
    with OutputLock(out):
        # under the lock: what a killed run left beside the output, then the same checks again
        remove_stray_temporaries(out.parent, stem=out.name)
        check_output(out_dir, **check)
        _check_partial(part, out, scene_path)
        return _render_locked(scene_path, out, part, frames, settings, device, ext, resume, progress)


def _render_locked(
    scene_path: Path,
    out: Path,
    part: Path,
    frames,
    settings: RenderSettings,
    device: str | None,
    ext: str,
    resume: bool,
    progress: bool,
) -> Path:
    from spcwarp.io.usd import read_scene
    from spcwarp.scene.generate import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE

    device = resolve_device(device)
    # -- validate everything that can be validated before anything is written -------------------
    scene = read_scene(scene_path)
    views = _scene_views(scene)
    idx = parse_frames(frames, len(views))
    for i in idx:
        model_id(str(_view_field(views[i], "photometric_model", "photometry", "model", default="gaskell")))
        sensor = _view_field(views[i], "sensor", default=None) or SensorModel()
        if ext == ".png" and sensor.bit_depth == 0:
            raise SpcwarpError(
                f"frame {i}: png stores integer DN only and this sensor has bit_depth 0 (float DN): "
                "use --format tiff, exr or fits"
            )
        cam = views[i].camera
        if max(cam.width, cam.height) > MAX_IMAGE_SIDE or cam.width * cam.height > MAX_IMAGE_PIXELS:
            raise SpcwarpError(
                f"frame {i}: image of {cam.width} x {cam.height} pixels is too large to render "
                f"(at most {MAX_IMAGE_SIDE} per side and {MAX_IMAGE_PIXELS} pixels)"
            )
    names = [_view_name(views[i], i) for i in idx]
    unsafe = [n for n in names if not is_plain_name(f"{n}{ext}") or n.startswith(".")]
    if unsafe:
        raise SpcwarpError(
            f"{scene_path}: view name {unsafe[0]!r} cannot be a file name in the output folder"
        )
    if len(set(names)) != len(names):
        raise SpcwarpError(f"{scene_path}: views have duplicate names; cannot write them into one directory")
    layers = tuple(settings.truth_layers)
    state = {
        "format": STATE_FORMAT,
        "version": 1,
        "scene": str(scene_path.resolve()),
        "scene_sha256": _file_digest(scene_path),
        "image_format": ext,
        "settings": settings.to_dict(),
    }
    complete_out = out.is_dir() and read_marker(out, MANIFEST_NAME) == CAMPAIGN_FORMAT
    if part.is_dir() and not part.is_symlink() and not any(part.iterdir()):
        part.rmdir()  # killed between creating it and writing the state: nothing to keep
    src = None
    if resume:
        src = part if part.is_dir() else (out if complete_out else None)
        if src is not None:
            st_path = src / STATE_NAME
            old = _read_json(st_path)
            same = isinstance(old, dict) and all(old.get(k) == v for k, v in state.items() if k != "scene")
            if not same:
                raise SpcwarpError(
                    f"{src}: cannot resume: it was rendered from a different scene file, settings or format "
                    f"(compare {st_path}); rerun without --resume (with --overwrite)"
                )
    elif part.exists():
        _discard(part)  # checked to be ours (_check_partial)
    created = not part.exists()
    if src is out:
        _clone_campaign(out, part)
    part.mkdir(parents=True, exist_ok=True)
    remove_stray_temporaries(part)
    write_json(part / STATE_NAME, state, indent=1)
    todo = [(i, n) for i, n in zip(idx, names, strict=True) if not _frame_complete(part, n, ext, layers, i)]
    try:
        _remove_frame_files(part, [n for _, n in todo], ext)  # what an earlier attempt left of them
        model = _device_mesh(scene.body, device)
        bar = _progress(len(idx), progress, f"render {scene_path.name}")
        bar.update(len(idx) - len(todo))
        try:
            for i, n in todo:
                r = with_scene_lidar(
                    render_view(model, views[i], settings=settings, index=i, name=n), scene, i
                )
                truth = {k: r.truth[k] for k in settings.truth_layers if k != "face"}
                if "face" in settings.truth_layers:
                    truth["face"] = r.truth["face"].astype(np.float64)
                write_image(part / f"{n}{ext}", _stored_image(r, ext), r.meta, truth=truth)
                bar.update(1)
        finally:
            bar.close()
        # -- the final rename needs every requested frame --------------------------------------
        missing = [n for i, n in zip(idx, names, strict=True) if not _frame_complete(part, n, ext, layers, i)]
        if missing:
            raise OutputError(
                f"{part}: frame(s) {', '.join(missing)} incomplete after rendering (files removed meanwhile?); "
                f"{out} not written; rerun with --resume"
            )
        final = dict(zip(idx, (f"{n}{ext}" for n in names), strict=True))
        for f, img in _complete_frames(part, ext, layers):
            if 0 <= f < len(views) and f not in final and img == f"{_view_name(views[f], f)}{ext}":
                final[f] = img  # completed by an earlier run
        keep = {img[: -len(ext)] for img in final.values()}
        _remove_frame_files(part, {_view_name(v, i) for i, v in enumerate(views)} - keep, ext)
        remove_stray_temporaries(part)
        order = sorted(final)
        manifest = {
            "format": CAMPAIGN_FORMAT,
            "version": 1,
            "scene": str(scene_path.resolve()),
            "scene_sha256": state["scene_sha256"],
            "device": device,
            "frames": order,
            "images": [final[f] for f in order],
            "settings": settings.to_dict(),
        }
        write_json(part / MANIFEST_NAME, manifest, indent=1)
        with _signals_deferred():
            replace_directory(part, out)
    except BaseException as exc:
        # bad input (a camera that sees nothing...): a fresh run leaves nothing; a resumed run keeps the
        # frames it had. Anything else (SIGINT/SIGTERM, a full disk, files removed): finished frames are
        # kept for --resume; a partial folder with none is removed.
        bad_input = isinstance(exc, ValueError) and not isinstance(exc, OutputError)
        if part.is_dir() and (
            (bad_input and not resume) or (created and not _complete_frames(part, ext, layers))
        ):
            _discard(part)
        raise
    return out
