"""How many images of a campaign could map each surface point: the L-map selection, point by point.

A view counts for a surface point ``P`` (body frame, metres) when an L-map centred at ``P`` would
accept the image and the image shows ``P``, the same tests the L-map stage applies (image selection
at the map centre, then visibility and shadow per map pixel; see docs/method.md section 2):

- **in frame**: ``P`` projects in front of the camera and at least ``margin_px`` pixels inside the
  image; with ``map_half_size = Q > 0`` the four corners ``P +- Q s u1 +- Q s u2`` of a
  ``(2Q + 1)``-pixel map at scale ``s = gsd_m`` must be too (``u1, u2`` the map axes of
  docs/conventions.md on the plane through ``P`` normal to ``u3``; the map's own heights are not
  known here, so the corners lie on that plane),
- **lit**: incidence (angle between ``u3`` and the Sun direction) ``<= max_incidence_deg``,
- **seen**: emission (angle between ``u3`` and the direction to the camera) ``<= max_emission_deg``,
- **resolution**: the image GSD at ``P`` (range x IFOV) lies in ``[s / f, s f]``,
  ``f = resolution_factor``,
- **not hidden**: the ray from ``P`` to the camera meets no triangle of the body,
- **not shadowed**: the ray from ``P`` towards the Sun meets no triangle of the body.

``u3`` is the area-weighted normal of the body's triangles whose centroids lie within
``normal_radius`` of ``P`` (as L-map creation takes its up vector; default the map's footprint
radius ``(Q + 1/2) s sqrt(2)``, or two mean edge lengths for ``Q = 0``), the 8 nearest triangles
where fewer lie that close. The angle and frame tests are float64 on the host; the two rays per
(point, view) pair that pass them are cast in float32 on the body's BVH
(:mod:`spcwarp.kernels.scene.coverage`, positions relative to the bounding-box centre), started
``ray_offset`` (default 1 % of the mean edge length) along the ray so the triangles at ``P`` itself
do not count; the Sun ray reaches twice the body's bounding diameter.

The default sample is the body's vertices (at most ``max_points``, evenly strided beyond that).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.mesh import TriangleMesh
from spcwarp.kernels.scene import coverage as kcov

MAX_POINTS = 20000
"""Default largest number of sample points (body vertices beyond it are strided)."""

MIN_TRIANGLES = 8
"""A point's normal averages at least this many triangles (the nearest ones, when fewer lie that close)."""


def _check(value, lo: float, hi: float, name: str, *, lo_open: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
        left = "(" if lo_open else "["
        raise SpcwarpError(f"{name}: must be a number in {left}{lo:g}, {hi:g}], got {value!r}")
    return v


def map_axes_of(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map axes ``(u1, u2)`` of unit up vectors, as docs/conventions.md defines them for L-maps.

    ``u1 = normalize(z x u3)`` (east), or body ``x`` projected on the map plane within 1e-6 of the
    poles; ``u2 = u3 x u1`` (north).

    Parameters
    ----------
    normals : (n, 3) float, unit vectors ``u3``

    Returns
    -------
    (u1, u2) : two (n, 3) float64 arrays of unit vectors

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene.coverage import map_axes_of
    >>> u1, u2 = map_axes_of(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    >>> u1.round(6).tolist(), u2.round(6).tolist()
    ([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    """
    u3 = np.atleast_2d(np.asarray(normals, dtype=np.float64))
    u1 = np.cross(np.array([0.0, 0.0, 1.0]), u3)
    pole = np.linalg.norm(u1, axis=1) < 1e-6
    if pole.any():
        x = np.array([1.0, 0.0, 0.0])
        u1[pole] = x - (u3[pole] @ x)[:, None] * u3[pole]
    u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
    return u1, np.cross(u3, u1)


def smoothed_normals(body: TriangleMesh, points: np.ndarray, radius: float) -> np.ndarray:
    """Area-weighted normals of the triangles whose centroids lie within ``radius`` of each point.

    Where fewer than :data:`MIN_TRIANGLES` triangles lie that close, the nearest ones are used.

    Parameters
    ----------
    body : TriangleMesh
    points : (n, 3) float, metres, body frame
    radius : float, metres

    Returns
    -------
    (n, 3) float64 unit vectors (outward for outward triangles)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene.coverage import smoothed_normals
    >>> from spcwarp.scene.generate import icosphere
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> v, t = icosphere(3)
    >>> n = smoothed_normals(TriangleMesh(100.0 * v, t), 100.0 * v[:5], radius=20.0)
    >>> bool(np.allclose(n, v[:5], atol=1e-3))  # a sphere's normal is radial
    True
    """
    from scipy.spatial import cKDTree

    pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
    tri = body.vertices[body.triangles]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # 2 * area * normal
    tree = cKDTree(tri.mean(axis=1))
    out = np.zeros((len(pts), 3))
    counts = np.zeros(len(pts), dtype=np.int64)
    chunk = 2048
    for a in range(0, len(pts), chunk):
        sub = cKDTree(pts[a : a + chunk])
        pairs = sub.sparse_distance_matrix(tree, float(radius), output_type="ndarray")
        i, j = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
        n = min(chunk, len(pts) - a)
        counts[a : a + n] = np.bincount(i, minlength=n)
        for c in range(3):
            out[a : a + n, c] = np.bincount(i, weights=cross[j, c], minlength=n)
    few = np.flatnonzero(counts < MIN_TRIANGLES)
    if len(few):
        k = min(MIN_TRIANGLES, len(tri))
        _, nearest = tree.query(pts[few], k=k)
        out[few] = cross[np.asarray(nearest).reshape(len(few), k)].sum(axis=1)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    if np.any(norm == 0):
        raise SpcwarpError("the body's triangles near a coverage point have no defined mean normal")
    return out / norm


class CoverageEvaluator:
    """The coverage tests of a set of surface points, ready to judge views (see the module docstring).

    Parameters
    ----------
    body : TriangleMesh
    max_incidence_deg, max_emission_deg : float, degrees in (0, 90], keyword-only
    gsd_m : float, metres per map pixel (the map scale ``s``), keyword-only
    resolution_factor : float >= 1, keyword-only; default 3
    map_half_size : int >= 0, keyword-only; default 0 (the point alone must be in frame)
    margin_px : float >= 0, pixels, keyword-only; default 1
    points : (n, 3) float, metres, optional, keyword-only; default the body's vertices
    normal_radius : float, metres, optional, keyword-only
    max_points : int, keyword-only; default :data:`MAX_POINTS` (for the default sample)
    ray_offset : float, metres, optional, keyword-only; default 1 % of the mean edge length
    device : str, optional, keyword-only; Warp device of the ray casts (default Warp's)

    Attributes
    ----------
    points, normals : (n, 3) float64; the sample and its ``u3``
    u1, u2 : (n, 3) float64; map axes of the sample

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.scene.coverage import CoverageEvaluator
    >>> from spcwarp.scene.generate import rubble_pile
    >>> body = rubble_pile(seed=0, subdivisions=2, n_boulders=0)
    >>> ev = CoverageEvaluator(body, max_incidence_deg=70, max_emission_deg=45, gsd_m=1.0, device="cpu")
    >>> cam = Camera.look_at([2000.0, 0, 0], [0, 0, 0], focal_length=0.1, pixel_pitch=5e-5,
    ...                      width=512, height=512)
    >>> ok = ev.passes([cam], [[1.0, 0.0, 0.0]])  # (views, points); the GSD is 1 m at 2 km
    >>> ok.shape, bool(ok.any()), bool(np.all(ev.normals[ok[0], 0] > 0.7))  # the +x side, facing the camera
    ((1, 162), True, True)
    """

    def __init__(
        self,
        body: TriangleMesh,
        *,
        max_incidence_deg: float,
        max_emission_deg: float,
        gsd_m: float,
        resolution_factor: float = 3.0,
        map_half_size: int = 0,
        margin_px: float = 1.0,
        points: np.ndarray | None = None,
        normal_radius: float | None = None,
        max_points: int = MAX_POINTS,
        ray_offset: float | None = None,
        device: str | None = None,
    ) -> None:
        body = TriangleMesh.coerce(body)
        self.body = body
        self.max_incidence_deg = _check(max_incidence_deg, 0.0, 90.0, "max_incidence_deg", lo_open=True)
        self.max_emission_deg = _check(max_emission_deg, 0.0, 90.0, "max_emission_deg", lo_open=True)
        self.gsd_m = _check(gsd_m, 0.0, 1e12, "gsd_m", lo_open=True)
        self.resolution_factor = _check(resolution_factor, 1.0, 1e6, "resolution_factor")
        q = _check(map_half_size, 0, 1e6, "map_half_size")
        if q != int(q):
            raise SpcwarpError(f"map_half_size: must be an integer >= 0, got {map_half_size!r}")
        self.map_half_size = int(q)
        self.margin_px = _check(margin_px, 0.0, 1e6, "margin_px")
        if points is None:
            n = body.n_vertices
            m = int(_check(max_points, 1, 1e9, "max_points"))
            idx = np.arange(n) if n <= m else np.unique(np.linspace(0, n - 1, m).round().astype(np.int64))
            pts = body.vertices[idx]
        else:
            pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
            if pts.ndim != 2 or pts.shape[1] != 3 or not len(pts) or not np.all(np.isfinite(pts)):
                raise SpcwarpError(f"points: expected finite (n >= 1, 3) metres, got shape {pts.shape}")
        self.points = np.ascontiguousarray(pts)
        edge = body.mean_edge_length()
        if normal_radius is None:
            q = self.map_half_size
            normal_radius = (q + 0.5) * self.gsd_m * math.sqrt(2.0) if q > 0 else 2.0 * edge
        self.normal_radius = _check(normal_radius, 0.0, 1e12, "normal_radius")
        self.normals = smoothed_normals(body, self.points, self.normal_radius)
        self.u1, self.u2 = map_axes_of(self.normals)
        self.ray_offset = (
            0.01 * edge if ray_offset is None else _check(ray_offset, 0.0, 1e12, "ray_offset", lo_open=True)
        )
        self.device = device
        self._device_points = None
        self._corners = None
        if self.map_half_size > 0:
            d = self.map_half_size * self.gsd_m
            signs = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
            self._corners = (
                self.points[:, None, :]
                + d * signs[None, :, 0:1] * self.u1[:, None, :]
                + d * signs[None, :, 1:2] * self.u2[:, None, :]
            )  # (n, 4, 3)

    @property
    def n_points(self) -> int:
        """Number of sample points."""
        return len(self.points)

    def criteria(self) -> dict:
        """The tests' parameters as a JSON-ready dict."""
        return {
            "max_incidence_deg": self.max_incidence_deg,
            "max_emission_deg": self.max_emission_deg,
            "gsd_m": self.gsd_m,
            "resolution_factor": self.resolution_factor,
            "map_half_size": self.map_half_size,
            "margin_px": self.margin_px,
            "normal_radius_m": self.normal_radius,
        }

    def _in_frame(self, cam: Camera, pts: np.ndarray) -> np.ndarray:
        rel = pts.reshape(-1, 3) - cam.position
        x = rel @ cam.axes.T
        depth = x[:, 2]
        k = cam.focal_length / cam.pixel_pitch
        with np.errstate(divide="ignore", invalid="ignore"):
            s = cam.principal_point[0] + k * x[:, 0] / depth
            ln = cam.principal_point[1] + k * x[:, 1] / depth
        m = self.margin_px
        ok = (depth > 0) & (s >= m) & (ln >= m) & (s <= cam.width - m) & (ln <= cam.height - m)
        return ok.reshape(pts.shape[:-1])

    def geometry(self, camera: Camera, sun_direction: np.ndarray) -> np.ndarray:
        """(n,) bool: the points that pass every test of one view but the two ray casts."""
        sun = np.asarray(sun_direction, dtype=np.float64).reshape(3)
        sun = sun / np.linalg.norm(sun)
        to_cam = camera.position - self.points
        dist = np.linalg.norm(to_cam, axis=1)
        cos_e = np.einsum("ij,ij->i", to_cam, self.normals) / np.where(dist > 0, dist, 1.0)
        cos_i = self.normals @ sun
        gsd = dist * camera.ifov
        s, f = self.gsd_m, self.resolution_factor
        ok = (
            (cos_i >= math.cos(math.radians(self.max_incidence_deg)))
            & (cos_i > 0)
            & (cos_e >= math.cos(math.radians(self.max_emission_deg)))
            & (cos_e > 0)
            & (gsd <= s * f)
            & (gsd >= s / f)
        )
        idx = np.flatnonzero(ok)
        if len(idx):
            inside = self._in_frame(camera, self.points[idx])
            if self._corners is not None:
                inside &= self._in_frame(camera, self._corners[idx]).all(axis=1)
            ok[idx[~inside]] = False
        return ok

    def passes(self, cameras: Sequence[Camera], sun_directions: np.ndarray) -> np.ndarray:
        """Which points each view counts for.

        Parameters
        ----------
        cameras : sequence of V Camera (body frame)
        sun_directions : (V, 3) float, towards the Sun, body frame (need not be unit)

        Returns
        -------
        (V, n) bool
        """
        suns = np.atleast_2d(np.asarray(sun_directions, dtype=np.float64))
        if len(suns) != len(cameras):
            raise SpcwarpError(f"{len(cameras)} cameras but {len(suns)} Sun directions")
        out = np.zeros((len(cameras), self.n_points), dtype=bool)
        pv, pp = [], []
        for v, (cam, sun) in enumerate(zip(cameras, suns, strict=True)):
            idx = np.flatnonzero(self.geometry(cam, sun))
            pv.append(np.full(len(idx), v, dtype=np.int64))
            pp.append(idx)
        if not cameras:
            return out
        pv, pp = np.concatenate(pv), np.concatenate(pp)
        if not len(pp):
            return out
        flags = self._ray_flags(
            np.array([c.position for c in cameras], dtype=np.float64),
            suns / np.linalg.norm(suns, axis=1, keepdims=True),
            pp,
            pv,
        )
        keep = flags == 0
        out[pv[keep], pp[keep]] = True
        return out

    def _ray_flags(self, cam_pos: np.ndarray, suns: np.ndarray, pp: np.ndarray, pv: np.ndarray) -> np.ndarray:
        """(k,) int32 flags (1 hidden, 2 shadowed) of the (point ``pp``, view ``pv``) pairs: one launch."""
        bvh = self.body.bvh(self.device)
        dev = bvh.device
        if self._device_points is None or self._device_points[0] != dev:
            rel = (self.points - bvh.origin).astype(np.float32)
            self._device_points = (dev, wp.array(rel, dtype=wp.vec3, device=dev))
        flags = wp.zeros(len(pp), dtype=wp.int32, device=dev)
        wp.launch(
            kcov.hidden_shadowed_kernel,
            dim=len(pp),
            inputs=[
                bvh.id,
                self._device_points[1],
                wp.array((cam_pos - bvh.origin).astype(np.float32), dtype=wp.vec3, device=dev),
                wp.array(suns.astype(np.float32), dtype=wp.vec3, device=dev),
                wp.array(pp.astype(np.int32), dtype=wp.int32, device=dev),
                wp.array(pv.astype(np.int32), dtype=wp.int32, device=dev),
                float(self.ray_offset),
                float(4.0 * bvh.radius),
            ],
            outputs=[flags],
            device=dev,
        )
        return flags.numpy()


@dataclass(frozen=True)
class CoverageReport:
    """How many views count for each sample point (see :func:`campaign_coverage`).

    Attributes
    ----------
    counts : (n,) int64, views counting for each point
    points : (n, 3) float64, metres, body frame
    required : int, the coverage asked for
    per_view : (V,) int64, points each view counts for
    criteria : dict, the tests' parameters

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene.coverage import CoverageReport
    >>> rep = CoverageReport(np.array([3, 5, 6, 4]), np.zeros((4, 3)), 4, np.array([2, 3, 4, 4, 5]))
    >>> rep.min, rep.median, rep.fraction, rep.met
    (3, 4.5, 0.75, False)
    >>> rep.to_dict()["histogram"]  # points seen by 0, 1, ... views
    [0, 0, 0, 1, 1, 1, 1]
    """

    counts: np.ndarray
    points: np.ndarray
    required: int
    per_view: np.ndarray
    criteria: dict = field(default_factory=dict)

    @property
    def n_points(self) -> int:
        """Number of sample points."""
        return len(self.counts)

    @property
    def n_views(self) -> int:
        """Number of views judged."""
        return len(self.per_view)

    @property
    def min(self) -> int:
        """Fewest views of any point."""
        return int(self.counts.min())

    @property
    def median(self) -> float:
        """Median views per point."""
        return float(np.median(self.counts))

    @property
    def mean(self) -> float:
        """Mean views per point."""
        return float(self.counts.mean())

    @property
    def fraction(self) -> float:
        """Share of the points with at least ``required`` views."""
        return float(np.mean(self.counts >= self.required))

    @property
    def met(self) -> bool:
        """Every point has at least ``required`` views."""
        return self.min >= self.required

    def summary(self) -> str:
        """One line: minimum, median and mean coverage, and the share of points that reach ``required``."""
        return coverage_line(self.to_dict())

    def to_dict(self) -> dict:
        """JSON-ready summary (no per-point arrays; ``histogram[k]`` = points with ``k`` views)."""
        return {
            "required": int(self.required),
            "met": self.met,
            "n_points": self.n_points,
            "n_views": self.n_views,
            "min": self.min,
            "median": self.median,
            "mean": self.mean,
            "fraction": self.fraction,
            "histogram": np.bincount(self.counts).astype(int).tolist(),
            "criteria": dict(self.criteria),
        }


def coverage_line(report: dict) -> str:
    """The one-line summary of a :meth:`CoverageReport.to_dict` (as recorded in ``metadata["coverage"]``).

    Examples
    --------
    >>> from spcwarp.scene.coverage import coverage_line
    >>> coverage_line({"n_points": 642, "n_views": 40, "min": 3, "median": 7.0, "mean": 7.4,
    ...                "fraction": 0.95, "required": 4})
    'coverage over 642 surface points by 40 images: min 3, median 7, mean 7.4; 95.0 % of the points have >= 4'
    """
    d = report
    return (
        f"coverage over {d['n_points']} surface points by {d['n_views']} images: min {d['min']}, "
        f"median {d['median']:g}, mean {d['mean']:.1f}; {100 * d['fraction']:.1f} % of the points "
        f"have >= {d['required']}"
    )


def campaign_coverage(
    body: TriangleMesh,
    views: Sequence,
    *,
    max_incidence_deg: float,
    max_emission_deg: float,
    gsd_m: float,
    resolution_factor: float = 3.0,
    required: int = 1,
    map_half_size: int = 0,
    margin_px: float = 1.0,
    points: np.ndarray | None = None,
    normal_radius: float | None = None,
    device: str | None = None,
) -> CoverageReport:
    """Count, for each surface point, the views that an L-map there could use (module docstring).

    Parameters
    ----------
    body : TriangleMesh (metres, body frame)
    views : sequence of views with ``camera`` and ``sun_direction`` in the body frame
        (:class:`spcwarp.io.usd.View`, rendered frames' metadata)
    max_incidence_deg, max_emission_deg : float, degrees in (0, 90], keyword-only
    gsd_m : float, metres, the map scale, keyword-only
    resolution_factor : float >= 1, keyword-only; default 3
    required : int >= 1, keyword-only; the coverage the report is judged against (default 1)
    map_half_size : int >= 0, keyword-only; default 0
    margin_px : float, pixels, keyword-only; default 1
    points : (n, 3) float, metres, optional, keyword-only; default the body's vertices
    normal_radius : float, metres, optional, keyword-only
    device : str, optional, keyword-only; Warp device of the ray casts

    Returns
    -------
    CoverageReport

    Examples
    --------
    >>> from spcwarp.scene.coverage import campaign_coverage
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> scene = make_scene("rubble-pile", seed=0, resolution=2,
    ...                    campaign=Campaign(n_images=6, image_size=(64, 64)))
    >>> rep = campaign_coverage(scene.body, scene.views, max_incidence_deg=70, max_emission_deg=40,
    ...                         gsd_m=10.0, required=1, device="cpu")
    >>> rep.n_points, rep.n_views, rep.min >= 0, rep.counts.shape
    (162, 6, True, (162,))
    """
    req = _check(required, 1, 1e9, "required")
    if req != int(req):
        raise SpcwarpError(f"required: must be an integer >= 1, got {required!r}")
    ev = CoverageEvaluator(
        body,
        max_incidence_deg=max_incidence_deg,
        max_emission_deg=max_emission_deg,
        gsd_m=gsd_m,
        resolution_factor=resolution_factor,
        map_half_size=map_half_size,
        margin_px=margin_px,
        points=points,
        normal_radius=normal_radius,
        device=device,
    )
    views = list(views)
    ok = ev.passes([v.camera for v in views], np.array([v.sun_direction for v in views]).reshape(-1, 3))
    return CoverageReport(
        counts=ok.sum(axis=0).astype(np.int64),
        points=ev.points,
        required=int(req),
        per_view=ok.sum(axis=1).astype(np.int64),
        criteria=ev.criteria(),
    )
