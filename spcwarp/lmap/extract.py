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
  (:class:`~spcwarp.lmap.grid.MapSurface`) and the global shape's BVH (:class:`~spcwarp.core.mesh.MeshBVH`);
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
from spcwarp.core.mesh import MeshBVH
from spcwarp.core.photometry import model_id
from spcwarp.core.runtime import init
from spcwarp.kernels.lmap import extract as kext
from spcwarp.lmap import slopes as _slopes
from spcwarp.lmap.grid import MapSurface, shape_bvh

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

    The one-map form of :func:`select_table` (the same numbers, bit for bit, as the per-image
    formula kept in :func:`spcwarp.lmap.reference.select_images_reference`).

    Parameters
    ----------
    lmap : LMap
    metas : sequence of ImageMeta-like objects (``camera``, ``sun_direction``; or ``(image, meta)`` pairs)
    settings : SelectionSettings, optional

    Returns
    -------
    list of ImageSelection, one per image, in order; tests are applied in the order behind the
    camera / out of frame, unlit / incidence, emission, resolution, and the first failure is the reason.

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (projection of the map centre and corners) and Eq. 3 (incidence and
    emission from the Sun and view directions).

    Examples
    --------
    >>> from spcwarp.scene import Campaign, make_scene
    >>> from spcwarp.render import render_scene
    >>> from spcwarp.lmap.grid import create_lmap
    >>> from spcwarp.lmap.extract import accepted_indices, select_images
    >>> scene = make_scene("terrain", seed=0, size=40, resolution=1.0, campaign=Campaign(n_images=4, image_size=(48, 48), gsd_m=1.0))
    >>> rendered = render_scene(scene, device="cpu", progress=False)
    >>> lmap = create_lmap(scene.body, [0, 0, 0], scale=1.0, half_size=6, device="cpu")
    >>> selections = select_images(lmap, [r.meta for r in rendered])
    >>> [(s.index, s.accepted, s.reason) for s in selections]
    [(0, True, ''), (1, True, ''), (2, True, ''), (3, True, '')]
    >>> accepted_indices(selections)
    [0, 1, 2, 3]
    """
    return select_table([lmap], metas, settings).selections(0)


# reason codes of SelectionTable.code, in the order the tests are applied
_SEL_OK, _SEL_BEHIND, _SEL_FRAME, _SEL_UNLIT, _SEL_INC, _SEL_EMI, _SEL_COARSE, _SEL_FINE = range(8)


@dataclass(frozen=True)
class SelectionTable:
    """The verdicts of :func:`select_images` for M maps x K images, as arrays (host float64).

    Attributes
    ----------
    accepted : (M, K) bool
    code : (M, K) int8, 0 when accepted, else which test failed first (the order of :func:`select_images`)
    incidence_deg, emission_deg, phase_deg : (M, K) float64, at the map centre against u3
    gsd_m : (M, K) float64, image GSD at the map centre (range x IFOV), metres per pixel
    scale : (M,) float64, the maps' scales, metres per pixel
    settings : SelectionSettings
    """

    accepted: np.ndarray
    code: np.ndarray
    incidence_deg: np.ndarray
    emission_deg: np.ndarray
    phase_deg: np.ndarray
    gsd_m: np.ndarray
    scale: np.ndarray
    settings: SelectionSettings

    def counts(self) -> np.ndarray:
        """(M,) int64, accepted images per map."""
        return self.accepted.sum(axis=1).astype(np.int64)

    def pairs(self) -> np.ndarray:
        """(n, 2) int64, the accepted (map index, image index) pairs, by map then image."""
        return np.argwhere(self.accepted).astype(np.int64).reshape(-1, 2)

    def reason(self, m: int, k: int) -> str:
        """Why image ``k`` was rejected for map ``m`` ("" when accepted), worded as :func:`select_images`."""
        cfg = self.settings
        c = int(self.code[m, k])
        inc, emi = float(self.incidence_deg[m, k]), float(self.emission_deg[m, k])
        gsd, s = float(self.gsd_m[m, k]), float(self.scale[m])
        if c == _SEL_OK:
            return ""
        if c == _SEL_BEHIND:
            return "behind the camera"
        if c == _SEL_FRAME:
            return "out of frame" if cfg.full_coverage else "centre out of frame"
        if c == _SEL_UNLIT:
            return f"unlit (incidence {inc:.1f} deg)"
        if c == _SEL_INC:
            return f"incidence {inc:.1f} deg > {cfg.max_incidence_deg:g}"
        if c == _SEL_EMI:
            return f"emission {emi:.1f} deg > {cfg.max_emission_deg:g}"
        if c == _SEL_COARSE:
            return f"too coarse (GSD {gsd:.4g} m > {cfg.resolution_factor:g} x scale {s:.4g} m)"
        return f"too fine (GSD {gsd:.4g} m < scale {s:.4g} m / {cfg.resolution_factor:g})"

    def selections(self, m: int) -> list[ImageSelection]:
        """The :class:`ImageSelection` list of map ``m`` (what :func:`select_images` returns for it)."""
        acc = self.accepted[m].tolist()
        inc, emi = self.incidence_deg[m].tolist(), self.emission_deg[m].tolist()
        pha, gsd = self.phase_deg[m].tolist(), self.gsd_m[m].tolist()
        return [
            ImageSelection(k, acc[k], "" if acc[k] else self.reason(m, k), inc[k], emi[k], pha[k], gsd[k])
            for k in range(len(acc))
        ]


def _degrees_acos(c: np.ndarray) -> np.ndarray:
    """``math.degrees(math.acos(np.clip(c, -1, 1)))`` element by element (libm's acos, as the per-image formula)."""
    cl = np.clip(c, -1, 1).ravel().tolist()
    return np.array([math.degrees(math.acos(v)) for v in cl], dtype=np.float64).reshape(np.shape(c))


def _dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise ``a[i] @ b[i]`` of (n, 3) float64 rows, each through the same BLAS dot as ``a @ b`` of two (3,)."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    return np.matmul(a[..., None, :], b[..., :, None])[..., 0, 0]


def project_stacked(camera: Any, points: np.ndarray) -> np.ndarray:
    """``camera.project`` of B point sets at once: ``out[b]`` is bit for bit ``camera.project(points[b])``.

    Stacking makes numpy run the same BLAS product per set as a single call would (one flat call over
    all points would not: its matrix-vector kernel rounds some rows differently). Pinhole cameras are
    projected in one call; other models set by set.

    Parameters
    ----------
    camera : Camera
    points : (B, n, 3) float, metres, body frame

    Returns
    -------
    (B, n, 3) float64, (sample, line, depth) as :meth:`spcwarp.core.camera.Camera.project`
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 3:
        raise SpcwarpError(f"project_stacked: points must be (B, n, 3), got shape {p.shape}")
    if p.shape[0] == 0:
        return np.zeros(p.shape, np.float64)
    if camera.is_pinhole:
        return np.asarray(camera.project(p), np.float64).reshape(p.shape)
    return np.stack([camera.project(p[b]) for b in range(p.shape[0])])


def select_table(
    lmaps: Sequence[LMap], metas: Sequence[Any], settings: SelectionSettings | None = None
) -> SelectionTable:
    """:func:`select_images` for many maps at once: numpy over the maps, one pass per image.

    Parameters
    ----------
    lmaps : sequence of M LMap
    metas : sequence of K ImageMeta-like objects (``camera``, ``sun_direction``; or ``(image, meta)`` pairs)
    settings : SelectionSettings, optional

    Returns
    -------
    SelectionTable; ``table.selections(m)`` equals ``select_images(lmaps[m], metas, settings)``

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (projection of the map centre and corners) and Eq. 3 (incidence and
    emission from the Sun and view directions).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.io.images import ImageMeta
    >>> from spcwarp.lmap.extract import select_table
    >>> maps = [LMap(center=[x, 0.0, 0.0], axes=np.eye(3), scale=1.0, half_size=4) for x in (0.0, 900.0)]
    >>> cam = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-4,
    ...                      width=64, height=64)
    >>> t = select_table(maps, [ImageMeta(name="i0", time_s=0.0, camera=cam, sun_direction=[0.0, 0.6, 0.8])])
    >>> t.accepted.tolist(), t.pairs().tolist(), t.reason(1, 0)
    ([[True], [False]], [[0, 0]], 'out of frame')
    """
    cfg = settings or SelectionSettings()
    lmaps = list(lmaps)
    metas = [m[1] if isinstance(m, tuple) else m for m in metas]
    nm, nk = len(lmaps), len(metas)
    shape = (nm, nk)
    code = np.zeros(shape, np.int8)
    inc, emi, pha, gsd = (np.zeros(shape) for _ in range(4))
    scale = np.array([lm.scale for lm in lmaps], np.float64)
    if nm == 0 or nk == 0:
        return SelectionTable(code == 0, code, inc, emi, pha, gsd, scale, cfg)
    centers = np.array([lm.center for lm in lmaps], np.float64)
    axes = np.array([lm.axes for lm in lmaps], np.float64)
    u3 = axes[:, 2]
    corners = [(0, 0), (-1, -1), (1, -1), (1, 1), (-1, 1)]  # in units of Q
    if not cfg.full_coverage:
        corners = corners[:1]
    pts = np.empty((nm, len(corners), 3))
    for m, lm in enumerate(lmaps):  # per map (not per pair): the corner points
        q, s = lm.half_size, lm.scale
        for c, (a, b) in enumerate(corners):
            i, j = a * q, b * q
            pts[m, c] = lm.center + i * s * lm.u1 + j * s * lm.u2 + lm.heights[j + q, i + q] * lm.u3
    mg = cfg.margin_pixels
    for k, meta in enumerate(metas):
        cam = meta.camera
        sun = np.asarray(meta.sun_direction, dtype=np.float64)
        sun = sun / np.linalg.norm(sun)
        to_cam = cam.position - centers
        rng = np.sqrt(_dots(to_cam, to_cam))
        e = to_cam / rng[:, None]
        inc[:, k] = _degrees_acos(_dots(np.broadcast_to(sun, u3.shape), u3))
        emi[:, k] = _degrees_acos(_dots(e, u3))
        pha[:, k] = _degrees_acos(_dots(np.broadcast_to(sun, e.shape), e))
        gsd[:, k] = rng * cam.ifov
        pix = project_stacked(cam, pts)
        behind = np.any(~np.isfinite(pix[:, :, 0]), axis=1)
        frame = np.any(
            (pix[:, :, 0] < mg)
            | (pix[:, :, 1] < mg)
            | (pix[:, :, 0] > cam.width - mg)
            | (pix[:, :, 1] > cam.height - mg),
            axis=1,
        )
        ik, ek, gk = inc[:, k], emi[:, k], gsd[:, k]
        code[:, k] = np.select(
            [
                behind,
                frame,
                ik >= 90,
                ik > cfg.max_incidence_deg,
                ek > cfg.max_emission_deg,
                gk > scale * cfg.resolution_factor,
                gk < scale / cfg.resolution_factor,
            ],
            [_SEL_BEHIND, _SEL_FRAME, _SEL_UNLIT, _SEL_INC, _SEL_EMI, _SEL_COARSE, _SEL_FINE],
            _SEL_OK,
        )
    return SelectionTable(code == _SEL_OK, code, inc, emi, pha, gsd, scale, cfg)


def accepted_indices(selections: Sequence[ImageSelection]) -> list[int]:
    """Indices of the accepted images of a :func:`select_images` result.

    Examples
    --------
    >>> from spcwarp.lmap.extract import ImageSelection, accepted_indices
    >>> sels = [ImageSelection(0, True, "", 30.0, 10.0, 35.0, 1.0), ImageSelection(1, False, "emission 70.0 deg > 60", 30.0, 70.0, 80.0, 1.0)]
    >>> accepted_indices(sels)
    [0]
    """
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

    Examples
    --------
    >>> from spcwarp.scene import Campaign, make_scene
    >>> from spcwarp.render import render_scene
    >>> from spcwarp.lmap.extract import ImageStack
    >>> scene = make_scene("terrain", seed=0, size=40, resolution=1.0, campaign=Campaign(n_images=4, image_size=(48, 48), gsd_m=1.0))
    >>> rendered = render_scene(scene, device="cpu", progress=False)
    >>> stack = ImageStack([(r.image, r.meta) for r in rendered], device="cpu")
    >>> len(stack), stack.pixels.shape, stack.starts
    (4, (9216,), [0, 2304, 4608, 6912])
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


def _upload(dst: wp.array, staging: wp.array) -> None:
    """Copy a host staging array (cpu, aliasing a numpy array) into its device array (no-op on cpu)."""
    if dst.ptr != staging.ptr:
        wp.copy(dst, staging)


def _table(host: np.ndarray, dtype, device: str) -> tuple[wp.array, wp.array]:
    """(device array, cpu staging array aliasing ``host``) of a small per-pair table."""
    staging = wp.array(host, dtype=dtype, device="cpu", copy=False)
    if str(wp.get_device(device)) == "cpu":
        return staging, staging
    return wp.array(host, dtype=dtype, device=device), staging


def map_views(
    lmaps: Sequence[LMap], surface_ids: Sequence[int], origin: np.ndarray, *, device: str
) -> wp.array:
    """The kernel views (:class:`spcwarp.kernels.lmap.extract.MapView`) of M same-size maps.

    Parameters
    ----------
    lmaps : M LMap of one size N; map m's heights start at element ``m * N * N`` of the flat heights
    surface_ids : M ``wp.Mesh`` ids of the maps' height-field BVHs (:class:`MapSurface`)
    origin : (3,) float, metres, the global shape BVH's origin (zeros without one)
    device : str

    Returns
    -------
    wp.array of MapView, (M,)
    """
    m = len(lmaps)
    v = np.zeros(m, dtype=kext.MapView.numpy_dtype())
    p = lmaps[0].size ** 2 if m else 0
    for i, lm in enumerate(lmaps):
        a = lm.axes.astype(np.float32)
        v["offset"][i] = (lm.center - origin).astype(np.float32)
        v["u1"][i], v["u2"][i], v["u3"][i] = a[0], a[1], a[2]
        v["scale"][i] = np.float32(lm.scale)
        v["half_size"][i] = int(lm.half_size)
        v["start"][i] = i * p
        v["surface"][i] = int(surface_ids[i])
    return wp.array(v, dtype=kext.MapView, device=device)


def _camera_views(cameras: Sequence[Any], centers: np.ndarray) -> np.ndarray:
    """Structured (n,) CameraView records of cameras relative to per-pair origins (as ``Camera.to_warp``)."""
    from spcwarp.core.camera import camera_view_records  # the one place CameraView fields are filled

    return camera_view_records(cameras, centers)


class ExtractionPlan:
    """The (map, image) pairs of one extraction launch over M maps of one size, padded to Kmax images.

    Slot k of map m samples image ``image[m, k]`` of the stack (-1: padding, for maps with fewer than
    Kmax images). Built once per map batch; :meth:`update_footprints` recomputes the footprint
    sub-sampling and noise scale from the maps' current centre heights (host float64, as
    :func:`footprint_geometry`) and copies the two small tables to the device.

    Parameters
    ----------
    lmaps : M LMap of one size (their centres and axes; the heights only through :meth:`update_footprints`)
    stack : ImageStack
    indices : per map, the image indices to sample
    settings : ExtractionSettings
    device : str

    Attributes
    ----------
    m, kmax : int; n_images : (M,) int, K_m
    image : (M, Kmax) int32; subsamples : (M, Kmax) int32, n of the n x n taps; noise_scale : (M, Kmax) float32
    gsd : (M, Kmax) float64, image GSD at the map centre, m/pixel
    sun : (M, Kmax, 3) float32, Sun vectors in map axes (as :attr:`Extraction.sun`); sun_unit : normalised
    models : (M, Kmax) int32, photometric model ids (padding: the map's first image's)
    cams, d_image, d_subsamples, d_noise_scale, d_sun, d_models : the device tables
    """

    def __init__(
        self,
        lmaps: Sequence[LMap],
        stack: ImageStack,
        indices: Sequence[Sequence[int]],
        settings: ExtractionSettings,
        *,
        device: str,
    ) -> None:
        self.lmaps = list(lmaps)
        self.settings = settings
        self.device = str(device)
        self.m = len(self.lmaps)
        self.indices = [list(map(int, ix)) for ix in indices]
        self.n_images = np.array([len(ix) for ix in self.indices], np.int64)
        self.kmax = int(max(1, self.n_images.max(initial=0)))
        m, kmax = self.m, self.kmax
        self.image = np.full((m, kmax), -1, np.int32)
        self.sun = np.zeros((m, kmax, 3), np.float32)
        self.sun_unit = np.tile(np.array([0.0, 0.0, 1.0], np.float32), (m, kmax, 1))
        self.models = np.zeros((m, kmax), np.int32)
        self.subsamples = np.ones((m, kmax), np.int32)
        self.noise_scale = np.ones((m, kmax), np.float32)
        self.gsd = np.zeros((m, kmax), np.float64)
        self.metas = stack.metas
        # every pair at once (numpy; the same numbers as map by map, image by image)
        pm = np.repeat(np.arange(m), self.n_images)
        ps = np.concatenate(
            [np.arange(len(ix), dtype=np.int64) for ix in self.indices] + [np.zeros(0, np.int64)]
        )
        pk = np.array([kk for ix in self.indices for kk in ix], np.int64)
        self.image[pm, ps] = pk
        if len(pk):
            used = np.unique(pk).tolist()
            suns = {kk: np.asarray(stack.metas[kk].sun_direction, dtype=np.float64) for kk in used}
            model_of = {kk: model_id(getattr(stack.metas[kk], "photometric_model", "gaskell")) for kk in used}
            axes = np.array([lm.axes for lm in self.lmaps], np.float64).reshape(m, 3, 3)
            sd = np.array([suns[kk] for kk in pk.tolist()], np.float64).reshape(-1, 3, 1)
            # (3, 3) @ (3,) per pair, stacked: the same BLAS product as one pair at a time
            sun = np.matmul(axes[pm], sd)[:, :, 0].astype(np.float32)
            self.sun[pm, ps] = sun
            self.sun_unit[pm, ps] = sun / np.linalg.norm(sun, axis=-1, keepdims=True)
            mid = np.array([model_of[kk] for kk in pk.tolist()], np.int32)
            self.models[pm, ps] = mid
            first = np.concatenate([[0], np.cumsum(self.n_images)[:-1]])
            for mi in np.flatnonzero(self.n_images > 0).tolist():  # padding: the map's first image's model
                self.models[mi, self.n_images[mi] :] = mid[first[mi]]
        cams, centres = [], []
        cam0 = stack.metas[0].camera if len(stack.metas) else None
        for lm, ix in zip(self.lmaps, self.indices, strict=True):
            cams.extend([stack.metas[kk].camera for kk in ix] + [cam0] * (kmax - len(ix)))
            centres.extend([lm.center] * kmax)
        dev = self.device
        self.cams = wp.array(_camera_views(cams, np.array(centres)), dtype=kext.CameraView, device=dev)
        self.d_image = wp.array(self.image, dtype=wp.int32, device=dev)
        self.d_sun = wp.array(self.sun_unit, dtype=wp.vec3, device=dev)
        self.d_models = wp.array(self.models, dtype=wp.int32, device=dev)
        self.d_subsamples, self._s_subsamples = _table(self.subsamples, wp.int32, dev)
        self.d_noise_scale, self._s_noise_scale = _table(self.noise_scale, wp.float32, dev)
        # per image: the pairs that use it, for the vectorised footprint geometry
        self._by_image: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for kk in np.unique(self.image[self.image >= 0]):
            mm, ss = np.nonzero(self.image == kk)
            self._by_image[int(kk)] = (mm, ss)
        self._centers = np.array([lm.center for lm in self.lmaps])
        self._axes = np.array([lm.axes for lm in self.lmaps])
        self._scale = np.array([lm.scale for lm in self.lmaps], np.float64)

    def update_footprints(self, centre_heights: np.ndarray) -> None:
        """Footprint taps, noise scale and GSD of every pair at the maps' current centre heights.

        Parameters
        ----------
        centre_heights : (M,) float, metres along u3, each map's height at pixel (0, 0)
        """
        h = np.asarray(centre_heights, np.float64).reshape(self.m)
        cfg = self.settings
        for kk, (mm, ss) in self._by_image.items():
            cam = self.metas[kk].camera
            c = self._centers[mm] + h[mm, None] * self._axes[mm, 2]
            sc = self._scale[mm, None]
            pts = np.concatenate([c, c + sc * self._axes[mm, 0], c + sc * self._axes[mm, 1]])
            pix = cam.project(pts).reshape(3, len(mm), 3)
            gsd = np.linalg.norm(cam.position - c, axis=1) * cam.ifov
            ok = np.all(np.isfinite(pix[:, :, :2]), axis=(0, 2))
            j1 = pix[1, :, :2] - pix[0, :, :2]
            j2 = pix[2, :, :2] - pix[0, :, :2]
            step = np.where(ok, np.maximum(np.linalg.norm(j1, axis=1), np.linalg.norm(j2, axis=1)), 1.0)
            area = np.where(ok, np.abs(j1[:, 0] * j2[:, 1] - j1[:, 1] * j2[:, 0]), 1.0)
            # _subsamples, vectorised
            nsub = np.minimum(cfg.max_subsamples, np.ceil(step - 1e-9)).astype(np.int32)
            nsub = np.where((step <= 1.0) | (not cfg.footprint), 1, nsub).astype(np.int32)
            self.subsamples[mm, ss] = nsub
            noise = np.where(nsub > 1, 1.0 / np.sqrt(np.maximum(1.0, area)), 1.0)
            self.noise_scale[mm, ss] = noise.astype(np.float32)
            self.gsd[mm, ss] = gsd
        _upload(self.d_subsamples, self._s_subsamples)
        _upload(self.d_noise_scale, self._s_noise_scale)


class SampleStack:
    """The samples of M maps x Kmax image slots x P pixels, on the device, in the solver's layout.

    Arrays are (M, Kmax, P) with P = N * N in the maps' array order; allocated once and overwritten by
    every extraction (:func:`extract_into`) of the maps that are active. Padding slots (and
    never-extracted samples) are invalid: brightness 0, sigma 1, view (0, 0, 1).

    Parameters
    ----------
    m, kmax, p : int
    device : str

    Attributes
    ----------
    brightness : float32 DN; sigma : float32 DN (floored, see :func:`extract_into`); valid : uint8
    (1 where usable); flags : uint8 reason bits; view : vec3, unit P -> W in map axes; phase : float32 rad
    sun : vec3 (M, Kmax), unit Sun vectors in map axes; models : int32 (M, Kmax), photometric model ids
    """

    def __init__(self, m: int, kmax: int, p: int, *, device: str) -> None:
        init()
        self.m, self.kmax, self.p = int(m), int(kmax), int(p)
        self.device = str(device)
        shape = (self.m, self.kmax, self.p)
        dev = self.device
        self.brightness = wp.zeros(shape, dtype=wp.float32, device=dev)
        self.sigma = wp.full(shape, 1.0, dtype=wp.float32, device=dev)
        self.valid = wp.zeros(shape, dtype=wp.uint8, device=dev)
        self.flags = wp.zeros(shape, dtype=wp.uint8, device=dev)
        self.view = wp.full(shape, wp.vec3(0.0, 0.0, 1.0), dtype=wp.vec3, device=dev)
        self.phase = wp.zeros(shape, dtype=wp.float32, device=dev)
        self.sun: wp.array | None = None
        self.models: wp.array | None = None

    def set_images(self, plan: ExtractionPlan) -> None:
        """Take the per-image Sun vectors and photometric models of ``plan`` (device arrays, shared)."""
        self.sun = plan.d_sun
        self.models = plan.d_models

    def arrays(self) -> tuple[wp.array, ...]:
        """(brightness, sigma, valid, sun, view): the sample arguments of the solver kernels."""
        return (self.brightness, self.sigma, self.valid, self.sun, self.view)

    def to_extractions(self, plan: ExtractionPlan) -> list[Extraction]:
        """Host copies as one :class:`Extraction` per map (for tests and figures; one read of each array)."""
        b, sg, v, fl, vw, ph = (
            a.numpy() for a in (self.brightness, self.sigma, self.valid, self.flags, self.view, self.phase)
        )
        n = int(round(math.sqrt(self.p)))
        out = []
        for mi in range(self.m):
            k = int(plan.n_images[mi])
            out.append(
                Extraction(
                    image_indices=np.array(plan.indices[mi], np.int64),
                    brightness=b[mi, :k].reshape(k, n, n).copy(),
                    sigma=sg[mi, :k].reshape(k, n, n).copy(),
                    valid=v[mi, :k].reshape(k, n, n).copy(),
                    flags=fl[mi, :k].reshape(k, n, n).copy(),
                    sun=plan.sun[mi, :k].reshape(k, 3).copy(),
                    view=vw[mi, :k].reshape(k, n, n, 3).copy(),
                    phase=ph[mi, :k].reshape(k, n, n).copy(),
                    gsd=plan.gsd[mi, :k].copy(),
                    subsamples=plan.subsamples[mi, :k].copy(),
                    models=plan.models[mi, :k].copy(),
                )
            )
        return out


def extract_into(
    samples: SampleStack,
    plan: ExtractionPlan,
    stack: ImageStack,
    heights: wp.array,
    maps: wp.array,
    shape: MeshBVH | None,
    settings: ExtractionSettings,
    *,
    active: wp.array,
    sigma_floor: float = 0.0,
) -> None:
    """One launch of the extraction kernel over the (M, Kmax, P) samples (device arrays only).

    Parameters
    ----------
    samples : SampleStack (written in place: the active maps' non-padding samples)
    plan : ExtractionPlan of the same maps (its footprint tables current)
    stack : ImageStack on the same device
    heights : wp.array float32 (M * N * N,), metres along u3, map m from element ``m * N * N``
    maps : wp.array of MapView (:func:`map_views`), their height-field BVHs refitted to ``heights``
    shape : MeshBVH of the global shape (occluder outside the footprints) or None
    settings : ExtractionSettings
    active : wp.array uint8 (M,), maps to extract
    sigma_floor : float, DN; the sigma written is max(sigma, sigma_floor) (0: the sensor-model sigma)
    """
    wp.launch(
        kext.extract_kernel,
        dim=(samples.m, samples.kmax, samples.p),
        inputs=[
            maps, stack.views, plan.cams, plan.d_image, plan.d_subsamples, plan.d_noise_scale, active,
            heights, stack.pixels, wp.uint64(shape.id if shape is not None else 0), int(shape is not None),
            int(settings.check_hidden), int(settings.check_shadow), float(settings.ray_offset), float(sigma_floor),
        ],
        outputs=[samples.brightness, samples.sigma, samples.valid, samples.flags, samples.view, samples.phase],
        device=samples.device,
    )  # fmt: skip


def extract_many(
    lmaps: Sequence[LMap],
    images: ImageStack | Sequence[Any],
    indices: Sequence[Sequence[int]] | None = None,
    *,
    shape: MeshBVH | Any | None = None,
    surfaces: Sequence[MapSurface] | None = None,
    settings: ExtractionSettings | None = None,
    device: str | None = None,
) -> list[Extraction]:
    """Extract the selected images onto many L-maps, one batched Warp launch per map size.

    The device path of the outer iteration (:class:`ExtractionPlan`, :class:`SampleStack`,
    :func:`extract_into`) with the results copied to the host, for tests and figures.

    Parameters
    ----------
    lmaps : sequence of M LMap (their current heights are used)
    images : ImageStack, or ``(image, meta)`` pairs (packed on ``device``)
    indices : per map, the image indices to extract (default: every image for every map)
    shape : MeshBVH or a triangle shape (anything :func:`spcwarp.lmap.grid.shape_bvh` accepts), optional
        The global shape for visibility/shadow rays outside the map footprints; None: only the maps'
        own height fields occlude. A shape that is not a MeshBVH gets its BVH with origin at the mean
        of the map centres.
    surfaces : per map a MapSurface on the same device, optional (built when omitted). The caller
        keeps them across iterations and calls ``surface.update(heights)`` after height updates.
    settings : ExtractionSettings, optional
    device : str, optional; defaults to the stack's device

    Returns
    -------
    list of M Extraction (host numpy arrays)

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (projection of the map points into each image) and Eq. 3 (the Sun and
    view vectors in map axes).

    Examples
    --------
    >>> from spcwarp.scene import Campaign, make_scene
    >>> from spcwarp.render import render_scene
    >>> from spcwarp.lmap.grid import create_lmap
    >>> from spcwarp.lmap.extract import ImageStack, extract_many
    >>> scene = make_scene("terrain", seed=0, size=40, resolution=1.0, campaign=Campaign(n_images=4, image_size=(48, 48), gsd_m=1.0))
    >>> stack = ImageStack([(r.image, r.meta) for r in render_scene(scene, device="cpu", progress=False)], device="cpu")
    >>> maps = [create_lmap(scene.body, p, scale=1.0, half_size=6, device="cpu") for p in ([0, 0, 0], [5, 5, 0])]
    >>> extractions = extract_many(maps, stack, [[0, 1, 2, 3], [0, 2]])
    >>> [e.n_images for e in extractions], extractions[1].image_indices.tolist()
    ([4, 2], [0, 2])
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
        bvh = shape_bvh(shape, origin=np.mean([m.center for m in lmaps], axis=0), device=dev)
    origin = bvh.origin if bvh is not None else np.zeros(3)
    for what, d in [("shape BVH", bvh.device if bvh is not None else dev)] + [
        ("MapSurface", sf.device) for sf in surfaces
    ]:
        if str(wp.get_device(d)) != str(wp.get_device(dev)):
            raise SpcwarpError(
                f"the {what} is on {d!r} but the images are on {dev!r}; build both on one device"
            )
    results: list[Extraction | None] = [None] * len(lmaps)
    groups: dict[int, list[int]] = {}
    for i, m in enumerate(lmaps):
        groups.setdefault(m.size, []).append(i)
    for ids in groups.values():
        group = [lmaps[i] for i in ids]
        q = group[0].half_size
        plan = ExtractionPlan(group, stack, [indices[i] for i in ids], cfg, device=dev)
        plan.update_footprints(np.array([lm.heights[q, q] for lm in group]))
        heights = wp.array(
            np.concatenate([lm.heights.astype(np.float32).ravel() for lm in group]),
            dtype=wp.float32,
            device=dev,
        )
        views = map_views(group, [surfaces[i].id for i in ids], origin, device=dev)
        samples = SampleStack(len(group), plan.kmax, group[0].size ** 2, device=dev)
        samples.set_images(plan)
        if plan.n_images.max(initial=0) > 0:
            active = wp.ones(len(group), dtype=wp.uint8, device=dev)
            extract_into(samples, plan, stack, heights, views, bvh, cfg, active=active)
        for i, ex in zip(ids, samples.to_extractions(plan), strict=True):
            results[i] = ex
    return results  # type: ignore[return-value]


def extract(
    lmap: LMap,
    images: ImageStack | Sequence[Any],
    indices: Sequence[int] | None = None,
    *,
    shape: MeshBVH | Any | None = None,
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
    shape : global shape (MeshBVH or a triangle shape), optional
    surface : the map's MapSurface, optional (kept by the caller and updated between iterations)
    settings : ExtractionSettings, optional
    device : str, optional

    Returns
    -------
    Extraction

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (projection of the map points into each image) and Eq. 3 (the Sun and
    view vectors in map axes).

    Examples
    --------
    >>> from spcwarp.scene import Campaign, make_scene
    >>> from spcwarp.render import render_scene
    >>> from spcwarp.lmap.grid import create_lmap
    >>> from spcwarp.lmap.extract import ImageStack, extract
    >>> scene = make_scene("terrain", seed=0, size=40, resolution=1.0, campaign=Campaign(n_images=4, image_size=(48, 48), gsd_m=1.0))
    >>> stack = ImageStack([(r.image, r.meta) for r in render_scene(scene, device="cpu", progress=False)], device="cpu")
    >>> lmap = create_lmap(scene.body, [0, 0, 0], scale=1.0, half_size=6, device="cpu")
    >>> ex = extract(lmap, stack)
    >>> ex.n_images, ex.brightness.shape, ex.view.shape, int(ex.valid_counts().min())
    (4, (4, 13, 13), (4, 13, 13, 3), 4)
    >>> ex.flag_counts()["shadowed"], ex.flag_counts()["out of frame"]
    (0, 0)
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


# -- predictions --------------------------------------------------------------------------------
# the one prediction function (and kernel) of the L-map code lives with the solver; re-exported here
predict_brightness = _slopes.predict_brightness
