"""Image selection and extraction / ortho-rectification of images onto L-maps (docs/method.md section 2).

For every map pixel x and selected image k, the surface point P(x) (from the map's current heights)
is projected with the shared :class:`~spcwarp.core.camera.Camera`, the image is sampled over the map
pixel's footprint, and the sample is masked when it is out of frame, hidden from the camera, in
shadow, unlit (cos i <= 0), unseen (cos e <= 0) or saturated. One Warp launch covers all
(pixel, image) pairs of one map or of many (:func:`extract_many`).

Choices (documented, since the method leaves them open)
----------------------------------------------------
- Footprint: the map pixel is the square ``[x1 - s/2, x1 + s/2] x [x2 - s/2, x2 + s/2]`` on the map's
  surface (heights bilinear in the map grid). It is sampled by ``n x n`` bilinear taps at the centres
  of an ``n x n`` sub-grid and averaged, with ``n = ceil(e)`` and ``e`` the larger of the image-pixel
  lengths of one map-pixel step along u1 and along u2 at the map centre (so there is at least about
  one tap per image pixel), capped at ``ExtractionSettings.max_subsamples``. ``n = 1`` (one bilinear
  tap at P) when the image is as coarse as the map or coarser.
- Out of frame: any tap outside the image (``0 <= sample < width``, ``0 <= line < height``).
- cos i and cos e use the normal of the map's current heights (central differences).
- Hidden / shadowed: one ray from P towards W (up to W) and one towards the Sun (unbounded), started
  ``ray_offset * s`` along the ray, against the map's own height-field BVH
  (:class:`~spcwarp.lmap.grid.MapSurface`) and the global shape's BVH (:class:`~spcwarp.lmap.grid.ShapeBVH`);
  global-shape hits inside the map footprint (``|x1|, |x2| <= (Q + 1/2) s``) do not count (there the
  map itself stands for the terrain), nor do back-face hits (a ray leaving the global shape from
  inside, where the map's surface lies below the smoothed global surface near its border).
- Sigma: the image's :class:`~spcwarp.io.images.SensorModel` noise, ``sqrt(read^2 + DN / electrons_per_dn
  + q^2 / 12)`` at the sampled DN, divided by ``sqrt(max(1, A))`` for a footprint covering ``A`` image
  pixels (the average of ``A`` independent pixels); ``A`` is the area of the map pixel in image pixels
  at the map centre (1 for single bilinear taps).
- Precision: projection and sampling run in float32 on map-local positions ``P - V``; cameras are
  converted relative to V on the host in float64.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.photometry import model_id
from spcwarp.core.runtime import init
from spcwarp.kernels.lmap import extract as kext
from spcwarp.lmap.grid import MapSurface, ShapeBVH

FLAG_OUT_OF_FRAME = 1
"""Reason bit: a footprint tap falls outside the image."""
FLAG_HIDDEN = 2
"""Reason bit: the ray from P towards the camera hits terrain."""
FLAG_SHADOWED = 4
"""Reason bit: the ray from P towards the Sun hits terrain."""
FLAG_UNLIT = 8
"""Reason bit: cos i <= 0 on the map's current surface."""
FLAG_UNSEEN = 16
"""Reason bit: cos e <= 0 on the map's current surface."""
FLAG_SATURATED = 32
"""Reason bit: a pixel used by the sample is at or above the sensor's saturation level."""

FLAG_NAMES = {
    FLAG_OUT_OF_FRAME: "out of frame",
    FLAG_HIDDEN: "hidden",
    FLAG_SHADOWED: "shadowed",
    FLAG_UNLIT: "unlit",
    FLAG_UNSEEN: "unseen",
    FLAG_SATURATED: "saturated",
}


# -- selection --------------------------------------------------------------------------------
@dataclass(frozen=True)
class SelectionSettings:
    """Which images may contribute to an L-map.

    Attributes
    ----------
    max_incidence_deg : float, default 80
        Largest incidence angle at the map centre (angle between u3 and the Sun); also rejects unlit.
    max_emission_deg : float, default 60
        Largest emission angle at the map centre (angle between u3 and the direction to the camera).
    resolution_factor : float, default 3
        The image GSD at the map centre (range x IFOV) must lie in ``[s / f, s * f]``.
    full_coverage : bool, default True
        Require the four map corners (and the centre) in frame; False: the centre only.
    margin_pixels : float, default 1
        Distance (image pixels) the projected corners must keep from the image edge.
    """

    max_incidence_deg: float = 80.0
    max_emission_deg: float = 60.0
    resolution_factor: float = 3.0
    full_coverage: bool = True
    margin_pixels: float = 1.0

    def __post_init__(self) -> None:
        if not 0 < self.max_incidence_deg <= 90 or not 0 < self.max_emission_deg <= 90:
            raise SpcwarpError("incidence and emission limits must be in (0, 90] degrees")
        if not self.resolution_factor >= 1:
            raise SpcwarpError("resolution_factor must be >= 1")


@dataclass(frozen=True)
class ImageSelection:
    """The verdict on one image for one map.

    Attributes
    ----------
    index : int, the image's index in the list given to :func:`select_images`
    accepted : bool
    reason : str, why it was rejected ("" when accepted)
    incidence_deg, emission_deg, phase_deg : float, at the map centre against u3
    gsd_m : float, image GSD at the map centre (range x IFOV), metres per pixel
    """

    index: int
    accepted: bool
    reason: str
    incidence_deg: float
    emission_deg: float
    phase_deg: float
    gsd_m: float

    def __iter__(self):
        """Unpacks as ``(index, accepted, reason)``."""
        return iter((self.index, self.accepted, self.reason))


def select_images(
    lmap: LMap, metas: Sequence[Any], settings: SelectionSettings | None = None
) -> list[ImageSelection]:
    """Decide which images see the map (float64 geometry at the map centre and corners).

    Parameters
    ----------
    lmap : LMap
    metas : sequence of ImageMeta-like objects (``camera``, ``sun_direction``; or ``(image, meta)`` pairs)
    settings : SelectionSettings, optional

    Returns
    -------
    list of ImageSelection, one per image, in order; tests are applied in the order behind the
    camera / out of frame, unlit / incidence, emission, resolution, and the first failure is the reason.
    """
    cfg = settings or SelectionSettings()
    out = []
    q, s = lmap.half_size, lmap.scale
    corners = [(0, 0), (-q, -q), (q, -q), (q, q), (-q, q)]
    pts = np.array(
        [
            lmap.center + i * s * lmap.u1 + j * s * lmap.u2 + lmap.heights[j + q, i + q] * lmap.u3
            for i, j in corners
        ]
    )
    if not cfg.full_coverage:
        pts = pts[:1]
    for k, meta in enumerate(metas):
        meta = meta[1] if isinstance(meta, tuple) else meta
        cam = meta.camera
        sun = np.asarray(meta.sun_direction, dtype=np.float64)
        sun = sun / np.linalg.norm(sun)
        to_cam = cam.position - lmap.center
        rng = float(np.linalg.norm(to_cam))
        e = to_cam / rng
        inc = math.degrees(math.acos(np.clip(sun @ lmap.u3, -1, 1)))
        emi = math.degrees(math.acos(np.clip(e @ lmap.u3, -1, 1)))
        pha = math.degrees(math.acos(np.clip(sun @ e, -1, 1)))
        gsd = rng * cam.ifov
        pix = cam.project(pts)
        m = cfg.margin_pixels
        reason = ""
        if np.any(~np.isfinite(pix[:, 0])):
            reason = "behind the camera"
        elif np.any(
            (pix[:, 0] < m) | (pix[:, 1] < m) | (pix[:, 0] > cam.width - m) | (pix[:, 1] > cam.height - m)
        ):
            reason = "out of frame" if cfg.full_coverage else "centre out of frame"
        elif inc >= 90:
            reason = f"unlit (incidence {inc:.1f} deg)"
        elif inc > cfg.max_incidence_deg:
            reason = f"incidence {inc:.1f} deg > {cfg.max_incidence_deg:g}"
        elif emi > cfg.max_emission_deg:
            reason = f"emission {emi:.1f} deg > {cfg.max_emission_deg:g}"
        elif gsd > s * cfg.resolution_factor:
            reason = f"too coarse (GSD {gsd:.4g} m > {cfg.resolution_factor:g} x scale {s:.4g} m)"
        elif gsd < s / cfg.resolution_factor:
            reason = f"too fine (GSD {gsd:.4g} m < scale {s:.4g} m / {cfg.resolution_factor:g})"
        out.append(ImageSelection(k, reason == "", reason, inc, emi, pha, gsd))
    return out


def accepted_indices(selections: Sequence[ImageSelection]) -> list[int]:
    """Indices of the accepted images of a :func:`select_images` result."""
    return [sel.index for sel in selections if sel.accepted]


# -- settings, images, output ------------------------------------------------------------------
@dataclass(frozen=True)
class ExtractionSettings:
    """How samples are taken and masked.

    Attributes
    ----------
    footprint : bool, default True
        Average taps over the map pixel's footprint where image pixels are finer than s; False: one
        bilinear tap at P always.
    max_subsamples : int, default 8
        Cap on n of the n x n footprint taps.
    check_hidden : bool, default True; cast visibility rays towards the camera
    check_shadow : bool, default True; cast shadow rays towards the Sun
    ray_offset : float, default 0.01
        Visibility/shadow rays start this many map pixels (times s) along the ray from P.
    """

    footprint: bool = True
    max_subsamples: int = 8
    check_hidden: bool = True
    check_shadow: bool = True
    ray_offset: float = 0.01

    def __post_init__(self) -> None:
        if int(self.max_subsamples) < 1:
            raise SpcwarpError("max_subsamples must be >= 1")
        if not self.ray_offset > 0:
            raise SpcwarpError("ray_offset must be > 0")


def _noise_params(sensor: Any) -> tuple[float, float, float, float]:
    """(read variance DN^2, 1/electrons_per_dn, quantisation variance DN^2, saturation DN) of a SensorModel."""
    if sensor is None:
        return 0.0, 0.0, 0.0, 1.0e20
    read = float(getattr(sensor, "read_noise", 0.0))
    epd = float(getattr(sensor, "electrons_per_dn", 0.0))
    bits = int(getattr(sensor, "bit_depth", 0))
    max_dn = float(getattr(sensor, "max_dn", math.inf))
    return (
        read * read,
        1.0 / epd if epd > 0 else 0.0,
        1.0 / 12.0 if bits > 0 else 0.0,
        max_dn if math.isfinite(max_dn) else 1.0e20,
    )


class ImageStack:
    """Images packed for extraction: one flat float32 DN array on a device, plus per-image views.

    Parameters
    ----------
    images : sequence of (H, W) arrays (DN) or of ``(image, meta)`` pairs (as :func:`spcwarp.io.images.read_campaign`)
    metas : sequence of ImageMeta (``camera``, ``sun_direction``, ``sensor``, ``photometric_model``);
        omitted when ``images`` holds pairs
    device : str, optional

    Attributes
    ----------
    metas : list of ImageMeta; device : str; pixels : wp.array float32 (flat)
    """

    def __init__(
        self, images: Sequence[Any], metas: Sequence[Any] | None = None, *, device: str | None = None
    ):
        init()
        if metas is None:
            pairs = list(images)
            if not all(isinstance(p, tuple) and len(p) == 2 for p in pairs):
                raise SpcwarpError("without metas, images must be (image, meta) pairs")
            images = [p[0] for p in pairs]
            metas = [p[1] for p in pairs]
        if len(images) != len(metas):
            raise SpcwarpError(f"{len(images)} images but {len(metas)} metadata records")
        self.metas = list(metas)
        self.device = str(wp.get_device(device))
        starts, flat = [], []
        total = 0
        for k, (img, meta) in enumerate(zip(images, self.metas, strict=True)):
            a = np.asarray(img, dtype=np.float32)
            cam = meta.camera
            if a.shape != (cam.height, cam.width):
                raise SpcwarpError(
                    f"image {k} ({getattr(meta, 'name', k)}): shape {a.shape} does not match its camera "
                    f"({cam.height}, {cam.width})"
                )
            if not np.all(np.isfinite(a)):
                raise SpcwarpError(f"image {k} ({getattr(meta, 'name', k)}) has non-finite pixels")
            starts.append(total)
            flat.append(a.ravel())
            total += a.size
        self.starts = starts
        self.pixels = wp.array(
            np.concatenate(flat) if flat else np.zeros(1, np.float32), dtype=wp.float32, device=self.device
        )
        views = []
        for start, meta in zip(starts, self.metas, strict=True):
            v = kext.ImageView()
            v.start = int(start)
            sun = np.asarray(meta.sun_direction, dtype=np.float64)
            v.sun = wp.vec3(*(sun / np.linalg.norm(sun)).astype(np.float32))
            rv, ie, qv, mx = _noise_params(getattr(meta, "sensor", None))
            v.read_var, v.inv_electrons, v.quant_var, v.max_dn = rv, ie, qv, mx
            views.append(v)
        self.views = wp.array(views, dtype=kext.ImageView, device=self.device) if views else None

    def __len__(self) -> int:
        return len(self.metas)


@dataclass
class Extraction:
    """Samples of K images on one L-map's grid (numpy, host), the input of the per-pixel solve.

    Attributes
    ----------
    image_indices : (K,) int, indices of the images (in the image list/stack)
    brightness : (K, N, N) float32, DN (0 where out of frame)
    sigma : (K, N, N) float32, DN, noise standard deviation of each sample
    valid : (K, N, N) uint8, 1 where the sample is usable (``flags == 0``)
    flags : (K, N, N) uint8, reason bits (``FLAG_*``) of invalid samples
    sun : (K, 3) float32, unit vectors to the Sun in map axes (u1, u2, u3 components)
    view : (K, N, N, 3) float32, unit vectors P -> W in map axes
    phase : (K, N, N) float32, phase angle, radians
    gsd : (K,) float64, image GSD at the map centre (range x IFOV), metres per pixel
    subsamples : (K,) int, n of the n x n footprint taps per image
    models : (K,) int, photometric model id of each image (:data:`spcwarp.core.photometry.MODELS`)
    """

    image_indices: np.ndarray
    brightness: np.ndarray
    sigma: np.ndarray
    valid: np.ndarray
    flags: np.ndarray
    sun: np.ndarray
    view: np.ndarray
    phase: np.ndarray
    gsd: np.ndarray
    subsamples: np.ndarray
    models: np.ndarray

    @property
    def n_images(self) -> int:
        """K."""
        return int(self.brightness.shape[0])

    def valid_counts(self) -> np.ndarray:
        """(N, N) int: number of valid samples per map pixel."""
        return self.valid.astype(np.int32).sum(axis=0)

    def flag_counts(self) -> dict[str, int]:
        """How many samples carry each reason bit (a sample may carry several)."""
        return {name: int(np.count_nonzero(self.flags & bit)) for bit, name in FLAG_NAMES.items()}


def footprint_geometry(lmap: LMap, camera: Any) -> tuple[float, float, float]:
    """Image-pixel size of one map pixel at the map centre (float64).

    Returns
    -------
    step : float, image pixels per map-pixel step (the larger of the steps along u1 and u2)
    area : float, image pixels covered by one map pixel (|det| of the 2x2 Jacobian)
    gsd : float, metres per image pixel at the centre (range x IFOV)
    """
    q = lmap.half_size
    c = lmap.center + lmap.heights[q, q] * lmap.u3
    pix = camera.project(np.array([c, c + lmap.scale * lmap.u1, c + lmap.scale * lmap.u2]))
    if not np.all(np.isfinite(pix[:, :2])):
        return 1.0, 1.0, float(np.linalg.norm(camera.position - c) * camera.ifov)
    j1 = pix[1, :2] - pix[0, :2]
    j2 = pix[2, :2] - pix[0, :2]
    step = float(max(np.linalg.norm(j1), np.linalg.norm(j2)))
    area = float(abs(j1[0] * j2[1] - j1[1] * j2[0]))
    return step, area, float(np.linalg.norm(camera.position - c) * camera.ifov)


def _subsamples(step: float, cfg: ExtractionSettings) -> int:
    if not cfg.footprint or step <= 1.0:
        return 1
    return int(min(cfg.max_subsamples, math.ceil(step - 1e-9)))


def _map_view(lmap: LMap, start: int, surface: MapSurface, origin: np.ndarray) -> kext.MapView:
    v = kext.MapView()
    a = lmap.axes.astype(np.float32)
    v.offset = wp.vec3(*(lmap.center - origin).astype(np.float32))
    v.u1, v.u2, v.u3 = wp.vec3(*a[0]), wp.vec3(*a[1]), wp.vec3(*a[2])
    v.scale = float(lmap.scale)
    v.half_size = int(lmap.half_size)
    v.start = int(start)
    v.surface = wp.uint64(surface.id)
    return v


def extract_many(
    lmaps: Sequence[LMap],
    images: ImageStack | Sequence[Any],
    indices: Sequence[Sequence[int]] | None = None,
    *,
    shape: ShapeBVH | Any | None = None,
    surfaces: Sequence[MapSurface] | None = None,
    settings: ExtractionSettings | None = None,
    device: str | None = None,
) -> list[Extraction]:
    """Extract the selected images onto many L-maps in one batched Warp launch.

    Parameters
    ----------
    lmaps : sequence of M LMap (their current heights are used)
    images : ImageStack, or ``(image, meta)`` pairs (packed on ``device``)
    indices : per map, the image indices to extract (default: every image for every map)
    shape : ShapeBVH or a triangle shape (see :func:`spcwarp.lmap.grid.shape_triangles`), optional
        The global shape for visibility/shadow rays outside the map footprints; None: only the maps'
        own height fields occlude.
    surfaces : per map a MapSurface on the same device, optional (built when omitted). The caller
        keeps them across iterations and calls ``surface.update(heights)`` after height updates.
    settings : ExtractionSettings, optional
    device : str, optional; defaults to the stack's device

    Returns
    -------
    list of M Extraction (host numpy arrays)
    """
    init()
    cfg = settings or ExtractionSettings()
    stack = images if isinstance(images, ImageStack) else ImageStack(images, device=device)
    dev = stack.device
    lmaps = list(lmaps)
    if indices is None:
        indices = [list(range(len(stack)))] * len(lmaps)
    indices = [list(map(int, ix)) for ix in indices]
    if len(indices) != len(lmaps):
        raise SpcwarpError(f"{len(lmaps)} maps but {len(indices)} image index lists")
    for ix in indices:
        for k in ix:
            if not 0 <= k < len(stack):
                raise IndexError(f"image index {k} out of range (0..{len(stack) - 1})")
    if surfaces is None:
        surfaces = [MapSurface(m, device=dev) for m in lmaps]
    if len(surfaces) != len(lmaps):
        raise SpcwarpError("one MapSurface per map is needed")
    bvh = None
    if shape is not None:
        bvh = (
            shape
            if isinstance(shape, ShapeBVH)
            else ShapeBVH(shape, origin=np.mean([m.center for m in lmaps], axis=0), device=dev)
        )
    origin = bvh.origin if bvh is not None else np.zeros(3)
    for what, d in [("shape BVH", bvh.device if bvh is not None else dev)] + [
        ("MapSurface", sf.device) for sf in surfaces
    ]:
        if str(wp.get_device(d)) != str(wp.get_device(dev)):
            raise SpcwarpError(
                f"the {what} is on {d!r} but the images are on {dev!r}; build both on one device"
            )

    # flat heights of all maps and their views
    starts, hs, views = [], [], []
    total = 0
    for m, surf in zip(lmaps, surfaces, strict=True):
        starts.append(total)
        hs.append(m.heights.astype(np.float32).ravel())
        views.append(_map_view(m, total, surf, origin))
        total += m.size * m.size
    # pairs
    pair_start, pair_map, pair_image, pair_nsub, pair_noise, cams = [0], [], [], [], [], []
    per_map_meta = []
    for mi, (m, ix) in enumerate(zip(lmaps, indices, strict=True)):
        gsd, nsub = [], []
        for k in ix:
            meta = stack.metas[k]
            step, area, g = footprint_geometry(m, meta.camera)
            n = _subsamples(step, cfg)
            pair_map.append(mi)
            pair_image.append(k)
            pair_nsub.append(n)
            pair_noise.append(1.0 / math.sqrt(max(1.0, area)) if n > 1 else 1.0)
            cams.append(meta.camera.to_warp(origin=m.center))
            pair_start.append(pair_start[-1] + m.size * m.size)
            gsd.append(g)
            nsub.append(n)
        per_map_meta.append((np.array(gsd, np.float64), np.array(nsub, np.int32)))
    n_pairs = len(pair_map)
    n_samples = pair_start[-1]
    results = []
    if n_samples > 0:
        arr = lambda a, dt: wp.array(np.asarray(a), dtype=dt, device=dev)  # noqa: E731
        brightness = wp.zeros(n_samples, dtype=wp.float32, device=dev)
        sigma = wp.zeros(n_samples, dtype=wp.float32, device=dev)
        valid = wp.zeros(n_samples, dtype=wp.uint8, device=dev)
        flags = wp.zeros(n_samples, dtype=wp.uint8, device=dev)
        view = wp.zeros(n_samples, dtype=wp.vec3, device=dev)
        phase = wp.zeros(n_samples, dtype=wp.float32, device=dev)
        wp.launch(
            kext.extract_kernel,
            dim=n_samples,
            inputs=[
                wp.array(views, dtype=kext.MapView, device=dev),
                stack.views,
                wp.array(cams, dtype=kext.CameraView, device=dev),
                arr(np.array(pair_start, np.int32), wp.int32),
                arr(np.array(pair_map, np.int32), wp.int32),
                arr(np.array(pair_image, np.int32), wp.int32),
                arr(np.array(pair_nsub, np.int32), wp.int32),
                arr(np.array(pair_noise, np.float32), wp.float32),
                n_pairs,
                arr(np.concatenate(hs), wp.float32),
                stack.pixels,
                wp.uint64(bvh.id if bvh is not None else 0),
                int(bvh is not None),
                int(cfg.check_hidden),
                int(cfg.check_shadow),
                float(cfg.ray_offset),
            ],
            outputs=[brightness, sigma, valid, flags, view, phase],
            device=dev,
        )
        b, sg, v, fl, vw, ph = (a.numpy() for a in (brightness, sigma, valid, flags, view, phase))
    pos = 0
    for m, ix, (gsd, nsub) in zip(lmaps, indices, per_map_meta, strict=True):
        n, k = m.size, len(ix)
        sl = slice(pos, pos + k * n * n)
        pos += k * n * n
        sun = np.array([m.axes @ stack.metas[kk].sun_direction for kk in ix], dtype=np.float32).reshape(k, 3)
        models = np.array(
            [model_id(getattr(stack.metas[kk], "photometric_model", "gaskell")) for kk in ix], np.int32
        )
        if k == 0:
            e = lambda *sh, dt=np.float32, n=n: np.zeros((0, n, n) + sh, dt)  # noqa: E731
            results.append(
                Extraction(
                    np.zeros(0, np.int64),
                    e(),
                    e(),
                    e(dt=np.uint8),
                    e(dt=np.uint8),
                    sun,
                    e(3),
                    e(),
                    gsd,
                    nsub,
                    models,
                )
            )
            continue
        results.append(
            Extraction(
                image_indices=np.array(ix, np.int64),
                brightness=b[sl].reshape(k, n, n),
                sigma=sg[sl].reshape(k, n, n),
                valid=v[sl].reshape(k, n, n),
                flags=fl[sl].reshape(k, n, n),
                sun=sun,
                view=vw[sl].reshape(k, n, n, 3),
                phase=ph[sl].reshape(k, n, n),
                gsd=gsd,
                subsamples=nsub,
                models=models,
            )
        )
    return results


def extract(
    lmap: LMap,
    images: ImageStack | Sequence[Any],
    indices: Sequence[int] | None = None,
    *,
    shape: ShapeBVH | Any | None = None,
    surface: MapSurface | None = None,
    settings: ExtractionSettings | None = None,
    device: str | None = None,
) -> Extraction:
    """Extract the selected images onto one L-map (one Warp launch); see :func:`extract_many`.

    Parameters
    ----------
    lmap : LMap
    images : ImageStack or ``(image, meta)`` pairs
    indices : image indices (default all), e.g. :func:`accepted_indices` of :func:`select_images`
    shape : global shape (ShapeBVH or triangles), optional
    surface : the map's MapSurface, optional (kept by the caller and updated between iterations)
    settings : ExtractionSettings, optional
    device : str, optional

    Returns
    -------
    Extraction
    """
    stack = images if isinstance(images, ImageStack) else ImageStack(images, device=device)
    ix = list(range(len(stack))) if indices is None else list(indices)
    return extract_many(
        [lmap],
        stack,
        [ix],
        shape=shape,
        surfaces=None if surface is None else [surface],
        settings=settings,
    )[0]


# -- references and predictions ---------------------------------------------------------------


def _map_slopes(lmap: LMap, slopes: np.ndarray | None) -> np.ndarray:
    if slopes is not None:
        t = np.asarray(slopes, dtype=np.float64)
    elif lmap.slopes is not None:
        t = lmap.slopes
    else:
        t = lmap.finite_difference_slopes()
    if t.shape != (2, lmap.size, lmap.size):
        raise SpcwarpError(f"slopes must have shape {(2, lmap.size, lmap.size)}, got {t.shape}")
    return t


def _predict_args(extraction: Extraction, gain: Any, background: Any, model: str | int | None):
    k = extraction.n_images
    gain = np.broadcast_to(np.asarray(gain, np.float64), (k,))
    background = np.broadcast_to(np.asarray(background, np.float64), (k,))
    if model is None:
        models = np.asarray(extraction.models, np.int32)
    else:
        models = np.full(k, model_id(model) if isinstance(model, str) else int(model), np.int32)
    return gain, background, models


def predict_brightness(
    lmap: LMap,
    extraction: Extraction,
    gain: Any,
    background: Any,
    *,
    model: str | int | None = None,
    slopes: np.ndarray | None = None,
    device: str | None = None,
) -> np.ndarray:
    """The map's predicted brightness under each extracted image's geometry (docs/method.md section 3).

    ``I_k(x) = Lambda_k a(x) R(cos i, cos e, alpha) + Phi_k`` with cos i, cos e from the map's slopes
    and the extraction's Sun/view vectors (map axes) and phase: the "render the L-map" of the solver
    side (no renderer involved). One Warp launch over all (image, pixel) samples, float32.

    Parameters
    ----------
    lmap : LMap (albedo, and slopes: ``slopes`` if given, else ``lmap.slopes``, else finite
        differences of the heights)
    extraction : Extraction (its ``sun``, ``view``, ``phase``, ``models``)
    gain : float or (K,) float, Lambda_k, DN
    background : float or (K,) float, Phi_k, DN
    model : photometric model name/id for every image, optional (default: each image's own)
    slopes : (2, N, N) float, optional
    device : str, optional

    Returns
    -------
    (K, N, N) float32, DN (``Phi_k`` where unlit or unseen, R = 0 there)
    """
    init()
    gain, background, models = _predict_args(extraction, gain, background, model)
    t = _map_slopes(lmap, slopes)
    k, n = extraction.n_images, lmap.size
    if k == 0:
        return np.zeros((0, n, n), np.float32)
    dev = str(wp.get_device(device))
    out = wp.zeros(k * n * n, dtype=wp.float32, device=dev)
    wp.launch(
        kext.predict_kernel,
        dim=k * n * n,
        inputs=[
            wp.array(models, dtype=wp.int32, device=dev),
            wp.array(
                np.stack([t[0].ravel(), t[1].ravel()], -1).astype(np.float32), dtype=wp.vec2, device=dev
            ),
            wp.array(lmap.albedo.astype(np.float32).ravel(), dtype=wp.float32, device=dev),
            wp.array(np.asarray(extraction.sun, np.float32).reshape(k, 3), dtype=wp.vec3, device=dev),
            wp.array(np.asarray(extraction.view, np.float32).reshape(-1, 3), dtype=wp.vec3, device=dev),
            wp.array(np.asarray(extraction.phase, np.float32).ravel(), dtype=wp.float32, device=dev),
            wp.array(gain.astype(np.float32), dtype=wp.float32, device=dev),
            wp.array(background.astype(np.float32), dtype=wp.float32, device=dev),
            n * n,
        ],
        outputs=[out],
        device=dev,
    )
    return out.numpy().reshape(k, n, n)
