"""Landmark maps (L-maps, docs/method.md section 1): creation on a shape, and the map's own height field.

The map type :class:`~spcwarp.core.lmaptype.LMap` (with its conventions: centre V, axes u1 u2 u3, scale,
half-size, pixel (i, j) at ``[j + Q, i + Q]``, slopes) is in :mod:`spcwarp.core.lmaptype`; its ``.npz``
file format in :mod:`spcwarp.io.lmapfile` (:func:`~spcwarp.io.lmapfile.read_lmap`,
:func:`~spcwarp.io.lmapfile.write_lmap`).

- Orientation made by :func:`create_lmap`: ``u3`` is the area-weighted mean normal of the shape's
  triangles whose centroids lie within the map's footprint radius ``(Q + 1/2) s sqrt(2)`` of the
  surface point (when fewer than 8 do, the shape is coarser than the map and the smooth normal at the
  closest surface point is used: vertex normals interpolated barycentrically); ``u1 = normalize(z_body x u3)`` points east
  (increasing longitude), falling back to ``normalize(x_body - (x_body . u3) u3)`` within 1e-6 of the
  poles; ``u2 = u3 x u1`` points north; ``u1 x u2 = u3``.
- Precision: geometry (V, axes) is float64 on the host; kernels receive map-local float32 positions
  ``P - V`` in body-frame components (docs/method.md section 11).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import MeshBVH, TriangleMesh
from spcwarp.core.runtime import init
from spcwarp.kernels.lmap import grid as klmap


# -- shapes -----------------------------------------------------------------------------------
def shape_bvh(shape: Any, *, origin: np.ndarray | str | None = None, device: str | None = None) -> MeshBVH:
    """The BVH of a shape on a device: the one mesh type's cached :meth:`TriangleMesh.bvh`.

    Parameters
    ----------
    shape : MeshBVH (returned as is, on its own device and origin) or anything
        :meth:`spcwarp.core.mesh.TriangleMesh.coerce` accepts: a TriangleMesh (its BVH cache is used,
        so a BVH is built once per (mesh, device, origin)), a ``(vertices, triangles[, albedo])``
        tuple, a ``trimesh.Trimesh`` or an ICQ ``ShapeModel`` (in metres)
    origin : (3,) float, metres, ``"center"`` or None
        Origin of the float32 device vertices (None: the bounding-box centre). Choose one near the
        maps queried against it (docs/method.md section 11) for full float32 precision.
    device : str, optional (Warp's default)

    Returns
    -------
    MeshBVH
    """
    if isinstance(shape, MeshBVH):
        return shape
    return TriangleMesh.coerce(shape).bvh(device, origin=origin)


def closest_surface_point(bvh: MeshBVH, point: np.ndarray) -> tuple[np.ndarray, int, tuple[float, float]]:
    """The closest point of the shape to ``point`` (Warp BVH query).

    Returns
    -------
    surface_point : (3,) float64, metres (float32 precision relative to the BVH origin)
    face : int, the triangle it lies on
    bary : (u, v), barycentric weights of the triangle's first and second vertices
    """
    init()
    p = wp.array(
        (np.asarray(point, np.float64) - bvh.origin).astype(np.float32)[None],
        dtype=wp.vec3,
        device=bvh.device,
    )
    face = wp.zeros(1, dtype=wp.int32, device=bvh.device)
    bary = wp.zeros(1, dtype=wp.vec2, device=bvh.device)
    wp.launch(
        klmap.closest_point_kernel, dim=1, inputs=[bvh.id, p, 1.0e30], outputs=[face, bary], device=bvh.device
    )
    f = int(face.numpy()[0])
    if f < 0:
        raise SpcwarpError("no closest point on the shape")
    u, v = (float(x) for x in bary.numpy()[0])
    t = bvh.vertices[bvh.triangles[f]]
    return u * t[0] + v * t[1] + (1.0 - u - v) * t[2], f, (u, v)


def surface_normal(
    vertices: np.ndarray,
    triangles: np.ndarray,
    point: np.ndarray,
    radius: float,
    *,
    min_triangles: int = 8,
    bvh: MeshBVH | None = None,
    mesh: TriangleMesh | None = None,
) -> np.ndarray:
    """The shape's outward normal around a point, float64.

    The area-weighted mean normal of the triangles whose centroids lie within ``radius`` of
    ``point``; when fewer than ``min_triangles`` do (a shape coarser than the map), the smooth normal
    at the closest surface point instead: the area-weighted vertex normals interpolated
    barycentrically (needs ``bvh``; without it, the ``min_triangles`` nearest triangles are averaged).

    Parameters
    ----------
    vertices : (n, 3) float, metres; triangles : (m, 3) int
    point : (3,) float, metres
    radius : float, metres
    min_triangles : int
    bvh : MeshBVH of the same shape, optional
    mesh : TriangleMesh of the same shape, optional (default: ``bvh``'s mesh). With a mesh the
        triangles are found in its cached centroid tree (:meth:`TriangleMesh.centroid_tree`), so many
        calls on one large shape do not each pass over every triangle; the same triangles are chosen.

    Returns
    -------
    (3,) float64 unit vector
    """
    point = np.asarray(point, dtype=np.float64).reshape(3)
    if mesh is None and bvh is not None:
        mesh = bvh.source
    if mesh is not None:
        _, cross = mesh.face_data()
        tree = mesh.centroid_tree()
        near = np.asarray(tree.query_ball_point(point, radius), dtype=np.int64)
        if near.size >= min_triangles:
            n = cross[np.sort(near)].sum(axis=0)
        elif bvh is not None:
            _, f, (u, v) = closest_surface_point(bvh, point)
            vn = bvh.source.vertex_normals()[bvh.triangles[f]]
            n = u * vn[0] + v * vn[1] + (1.0 - u - v) * vn[2]
        else:
            _, idx = tree.query(point, k=min(min_triangles, len(cross)))
            n = cross[np.atleast_1d(idx)].sum(axis=0)
    else:  # plain arrays: one pass over every triangle
        tri = vertices[triangles]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # 2 * area * normal
        dist = np.linalg.norm(tri.mean(axis=1) - point, axis=1)
        near = dist <= radius
        n = (
            cross[near].sum(axis=0)
            if near.sum() >= min_triangles
            else cross[np.argsort(dist)[:min_triangles]].sum(axis=0)
        )
    norm = np.linalg.norm(n)
    if norm == 0 or not np.isfinite(norm):
        raise SpcwarpError("the shape's triangles near the point have no defined mean normal")
    return n / norm


def map_axes(u3: np.ndarray) -> np.ndarray:
    """Map axes from the up vector: u1 east (``z x u3``, or ``x`` projected near the poles), u2 north.

    Parameters
    ----------
    u3 : (3,) float

    Returns
    -------
    (3, 3) float64, rows u1, u2, u3

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (the map frame u1, u2, u3 in which a map point is V + x1 u1 + x2 u2 + h u3).

    Examples
    --------
    >>> from spcwarp.lmap.grid import map_axes
    >>> map_axes([0.0, 0.0, 2.0]).round(3).tolist()  # the pole: u1 is x projected
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    >>> map_axes([1.0, 0.0, 0.0]).round(3).tolist()  # on the equator: u1 east, u2 north
    [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]
    """
    u3 = np.asarray(u3, dtype=np.float64)
    u3 = u3 / np.linalg.norm(u3)
    u1 = np.cross([0.0, 0.0, 1.0], u3)
    if np.linalg.norm(u1) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
        u1 = x - np.dot(x, u3) * u3
    u1 /= np.linalg.norm(u1)
    u2 = np.cross(u3, u1)
    return np.stack([u1, u2, u3])


def cast_heights(
    bvh: MeshBVH,
    center: np.ndarray,
    axes: np.ndarray,
    scale: float,
    half_size: int,
    *,
    ray_height: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Heights of a shape over a map grid, by rays cast along -u3 from ``V + x + H u3`` (Warp kernel).

    Parameters
    ----------
    bvh : MeshBVH (see :func:`shape_bvh`)
    center : (3,) float, metres (V); axes : (3, 3) float, rows u1, u2, u3
    scale : float, metres per pixel; half_size : int (Q)
    ray_height : float, metres, optional
        H, where the rays start above the map plane (default ``4 Q s``); rays run ``2 H``.

    Returns
    -------
    heights : (N, N) float64, metres along u3 (0 where no hit)
    hit : (N, N) bool
    """
    init()
    q = int(half_size)
    n = 2 * q + 1
    h_start = 4.0 * q * scale if ray_height is None else float(ray_height)
    axes = np.asarray(axes, dtype=np.float64)
    offset = (np.asarray(center, dtype=np.float64) - bvh.origin).astype(np.float32)
    heights = wp.zeros(n * n, dtype=wp.float32, device=bvh.device)
    hit = wp.zeros(n * n, dtype=wp.int32, device=bvh.device)
    wp.launch(
        klmap.cast_heights_kernel,
        dim=n * n,
        inputs=[
            bvh.id,
            wp.vec3(*offset),
            wp.vec3(*axes[0].astype(np.float32)),
            wp.vec3(*axes[1].astype(np.float32)),
            wp.vec3(*axes[2].astype(np.float32)),
            float(scale),
            q,
            float(h_start),
        ],
        outputs=[heights, hit],
        device=bvh.device,
    )
    h = heights.numpy().astype(np.float64).reshape(n, n)
    ok = hit.numpy().reshape(n, n).astype(bool)
    return np.where(ok, h, 0.0), ok


def create_lmap(
    shape: Any,
    point: np.ndarray,
    *,
    scale: float,
    half_size: int = 49,
    normal_radius: float | None = None,
    ray_height: float | None = None,
    name: str = "",
    device: str | None = None,
) -> LMap:
    """Create an L-map at a surface point of the current shape (docs/method.md section 1).

    ``u3`` is the area-weighted normal of the shape's triangles within ``normal_radius`` of
    the surface point below ``point`` (default: the footprint radius ``(Q + 1/2) s sqrt(2)``); u1/u2
    follow :func:`map_axes` (see :func:`surface_normal` for shapes coarser than the map). The map is
    placed at the shape's closest point to ``point``; two passes: the normal there gives a ray along
    -u3 to the surface, the normal around that surface point gives the final axes. Heights come from rays cast along -u3 onto the shape's BVH; the
    centre V is on the surface (the centre pixel has height 0). Pixels whose rays miss the shape are
    ``valid = False`` with height 0. Albedo starts at 1 and ``sigma_h`` at ``inf``.

    Parameters
    ----------
    shape : MeshBVH or anything :func:`shape_bvh` accepts (e.g. a scene's body). A mesh gets a BVH
        at ``point`` as its origin, built for this map and cached on the mesh; for many maps on one
        shape pass one :func:`shape_bvh` (origin near the maps) instead, as ``project tile`` does
    point : (3,) float, metres, body frame; the map goes to the closest surface point
    scale : float, metres per pixel (s)
    half_size : int (Q), default 49 (99 x 99 pixels)
    normal_radius : float, metres, optional
    ray_height : float, metres, optional (see :func:`cast_heights`)
    name : str
    device : str, optional

    Returns
    -------
    LMap

    Raises
    ------
    ValueError
        When the ray through the centre misses the shape.

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (the map frame and grid) and Eq. 5 (the heights h along u3).

    Examples
    --------
    >>> from spcwarp.scene import Campaign, make_scene
    >>> from spcwarp.lmap.grid import create_lmap
    >>> scene = make_scene("terrain", seed=0, size=40, resolution=1.0, campaign=Campaign(n_images=4, image_size=(48, 48), gsd_m=1.0))
    >>> lmap = create_lmap(scene.body, [0, 0, 0], scale=1.0, half_size=6, device="cpu")
    >>> lmap.size, lmap.heights.shape, float(lmap.heights[6, 6]), bool(lmap.valid.all())
    (13, (13, 13), 0.0, True)
    >>> round(float(lmap.u3[2]), 2), float(lmap.albedo.mean())  # a nearly flat terrain patch, albedo 1
    (1.0, 1.0)
    """
    point = np.asarray(point, dtype=np.float64).reshape(3)
    bvh = shape_bvh(shape, origin=point, device=device)
    q = int(half_size)
    radius = (q + 0.5) * scale * math.sqrt(2.0) if normal_radius is None else float(normal_radius)
    # start at the closest surface point; two passes: the normal there gives a ray along -u3 to the
    # surface, the normal around that surface point gives the final axes
    base = closest_surface_point(bvh, point)[0]
    for _ in range(2):
        axes = map_axes(surface_normal(bvh.vertices, bvh.triangles, base, radius, bvh=bvh))
        heights, hit = cast_heights(bvh, base, axes, scale, q, ray_height=ray_height)
        if not hit[q, q]:
            raise SpcwarpError(f"the ray along -u3 through point {point.tolist()} misses the shape")
        base = base + heights[q, q] * axes[2]
    center = base
    heights = np.where(hit, heights - heights[q, q], 0.0)
    return LMap(
        center=center,
        axes=axes,
        scale=float(scale),
        half_size=q,
        heights=heights,
        albedo=np.ones_like(heights),
        valid=hit,
        sigma_h=np.full_like(heights, np.inf),
        name=name,
        metadata={"created_from": "shape ray cast along -u3"},
    )


def heightfield_triangles(half_size: int) -> np.ndarray:
    """Triangles of the map grid, two per cell, counter-clockwise seen from +u3.

    Vertex ``(j + Q) * N + (i + Q)`` is map pixel ``(i, j)``. Cell ``(a, b)`` (column a, row b) gives
    ``(v00, v10, v11)`` and ``(v00, v11, v01)`` with ``v10`` one step along u1 and ``v01`` along u2.

    Returns
    -------
    (2 (N-1)^2, 3) int32
    """
    n = 2 * int(half_size) + 1
    r, c = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    v00 = (r * n + c).ravel()
    v10 = v00 + 1
    v01 = v00 + n
    v11 = v01 + 1
    return np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)]).astype(np.int32)


class MapSurface:
    """The BVH of an L-map's own height field (float32 vertices ``P - V``), for visibility and shadow rays.

    Built once per map; :meth:`update` writes new heights and refits the BVH (same triangles), as
    docs/method.md section 11 asks.

    Parameters
    ----------
    lmap : LMap (its geometry and current heights)
    device : str, optional
    heights : wp.array of float32, (N*N,), optional, keyword-only
        A device buffer to use as the surface's own heights (shared, not copied: e.g. one map's slice
        of a batch's flat heights, see :class:`MapSurfaceBatch`); it must hold the map's current
        heights (metres along u3). Default: a new buffer filled from ``lmap.heights``.
    points : wp.array of vec3, (N*N,), optional, keyword-only
        A device buffer for the vertices (shared likewise); default: a new one.
    indices : wp.array of int32, optional, keyword-only
        The flat :func:`heightfield_triangles` of the map's size on the device (shared by the maps of
        one size); default: made here.

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (the map points V + x1 u1 + x2 u2 + h u3 the rays hit).

    Examples
    --------
    >>> from spcwarp.scene import Campaign, make_scene
    >>> from spcwarp.lmap.grid import MapSurface, create_lmap
    >>> scene = make_scene("terrain", seed=0, size=40, resolution=1.0, campaign=Campaign(n_images=4, image_size=(48, 48), gsd_m=1.0))
    >>> lmap = create_lmap(scene.body, [0, 0, 0], scale=1.0, half_size=6, device="cpu")
    >>> surface = MapSurface(lmap, device="cpu")
    >>> surface.points.shape, surface.heights.shape
    ((169, 3), (169,))
    >>> surface.update(lmap.heights + 1.0)  # new heights, same triangles: the BVH is refitted
    >>> round(float(surface.heights.numpy()[84]), 3)  # the centre pixel, 1 m up
    1.0
    """

    def __init__(
        self,
        lmap: LMap,
        *,
        device: str | None = None,
        heights: wp.array | None = None,
        points: wp.array | None = None,
        indices: wp.array | None = None,
    ) -> None:
        init()
        self.device = str(wp.get_device(device))
        self.axes = lmap.axes.copy()
        self.scale = lmap.scale
        self.half_size = lmap.half_size
        n = lmap.size
        for name, buf, dtype in (("heights", heights, wp.float32), ("points", points, wp.vec3)):
            if buf is not None and (
                buf.dtype != dtype or buf.size != n * n or str(buf.device) != self.device
            ):
                raise SpcwarpError(
                    f"MapSurface {name}: need a {dtype.__name__} array of {n * n} elements on {self.device}"
                )
        if heights is None:
            heights = wp.array(lmap.heights.astype(np.float32).ravel(), dtype=wp.float32, device=self.device)
        self._heights = heights
        self._points = wp.zeros(n * n, dtype=wp.vec3, device=self.device) if points is None else points
        if indices is None:
            indices = wp.array(
                heightfield_triangles(lmap.half_size).ravel(), dtype=wp.int32, device=self.device
            )
        self._indices = indices
        self._fill()
        self.mesh = wp.Mesh(points=self._points, indices=self._indices)

    def _fill(self) -> None:
        a = self.axes.astype(np.float32)
        wp.launch(
            klmap.heightfield_points_kernel,
            dim=self._points.shape[0],
            inputs=[
                self._heights,
                wp.vec3(*a[0]),
                wp.vec3(*a[1]),
                wp.vec3(*a[2]),
                float(self.scale),
                int(self.half_size),
            ],
            outputs=[self._points],
            device=self.device,
        )

    @property
    def id(self) -> int:
        """The ``wp.Mesh`` id kernels query."""
        return self.mesh.id

    @property
    def points(self) -> np.ndarray:
        """(N*N, 3) float32 current vertex positions P - V (a host copy)."""
        return self._points.numpy()

    @property
    def heights(self) -> wp.array:
        """The device buffer of the current heights, (N*N,) float32 metres (not a copy)."""
        return self._heights

    def update(self, heights: np.ndarray | wp.array) -> None:
        """Set new heights and refit the BVH.

        Parameters
        ----------
        heights : (N, N) float numpy array, metres along u3, or a Warp float32 array of N*N elements
            on the surface's device (copied on the device, no host copy; the surface's own
            :attr:`heights` buffer is used in place)
        """
        n = 2 * self.half_size + 1
        if isinstance(heights, wp.array):
            if heights.size != n * n:
                raise SpcwarpError(f"heights must have {n * n} elements")
            flat = heights.flatten() if heights.ndim > 1 else heights
            if flat.ptr != self._heights.ptr:
                wp.copy(self._heights, flat)
        else:
            h = np.asarray(heights, dtype=np.float32)
            if h.shape != (n, n):
                raise SpcwarpError(f"heights must have shape {(n, n)}, got {h.shape}")
            self._heights.assign(h.ravel())
        self.refit()

    def refit(self) -> None:
        """Recompute the vertices from the :attr:`heights` buffer and refit the BVH."""
        self._fill()
        self.mesh.refit()


class MapSurfaceBatch:
    """The height-field BVHs of M maps of one size whose heights live in one flat device array.

    Each map's :class:`MapSurface` uses its slice of ``heights`` and of one flat vertex array as its
    own buffers; :meth:`refit` recomputes the vertices of all (active) maps in one launch and refits
    their BVHs, with no host copy.

    Parameters
    ----------
    lmaps : M LMap of one size N (geometry; the heights are read from ``heights``)
    heights : wp.array of float32, (M * N * N,), metres along u3, map m's pixels at
        ``m * N * N ...``; must hold the current heights
    device : str, optional (default: the device of ``heights``)

    Attributes
    ----------
    surfaces : list of M MapSurface
    points : wp.array of vec3, (M * N * N,), vertices P - V of every map
    """

    def __init__(self, lmaps: list[LMap], heights: wp.array, *, device: str | None = None) -> None:
        init()
        self.device = str(heights.device if device is None else wp.get_device(device))
        self.m = len(lmaps)
        if self.m == 0:
            raise SpcwarpError("MapSurfaceBatch needs at least one map")
        n = lmaps[0].size
        if any(lm.size != n for lm in lmaps):
            raise SpcwarpError("MapSurfaceBatch: all maps must have the same size")
        self.n = n
        self.half_size = lmaps[0].half_size
        p = n * n
        if heights.dtype != wp.float32 or heights.size != self.m * p or str(heights.device) != self.device:
            raise SpcwarpError(
                f"MapSurfaceBatch heights: need float32 of {self.m * p} elements on {self.device}"
            )
        self.heights = heights
        self.points = wp.zeros(self.m * p, dtype=wp.vec3, device=self.device)
        axes = np.stack([lm.axes for lm in lmaps]).astype(np.float32)
        self._u = [
            wp.array(np.ascontiguousarray(axes[:, r]), dtype=wp.vec3, device=self.device) for r in range(3)
        ]
        self._scale = wp.array(
            np.array([lm.scale for lm in lmaps], np.float32), dtype=wp.float32, device=self.device
        )
        tri = wp.array(heightfield_triangles(self.half_size).ravel(), dtype=wp.int32, device=self.device)
        self.surfaces = [
            MapSurface(
                lm,
                device=self.device,
                heights=heights[i * p : (i + 1) * p],
                points=self.points[i * p : (i + 1) * p],
                indices=tri,
            )
            for i, lm in enumerate(lmaps)
        ]

    def fill(self, active: wp.array | None = None) -> None:
        """Recompute the vertices of the maps with ``active[m] != 0`` (all when None); one launch."""
        if active is None:
            active = wp.ones(self.m, dtype=wp.uint8, device=self.device)
        wp.launch(
            klmap.heightfield_points_batch_kernel,
            dim=(self.m, self.n * self.n),
            inputs=[self.heights, *self._u, self._scale, int(self.half_size), active],
            outputs=[self.points],
            device=self.device,
        )

    def refit(self, active: np.ndarray | None = None, active_device: wp.array | None = None) -> None:
        """Recompute the vertices (one launch) and refit the BVHs of the active maps.

        Parameters
        ----------
        active : (M,) bool, maps to refit (default all)
        active_device : wp.array of uint8, (M,), the same mask on the device (default: made from ``active``)
        """
        mask = np.ones(self.m, bool) if active is None else np.asarray(active, bool)
        if active_device is None:
            active_device = wp.array(mask.astype(np.uint8), dtype=wp.uint8, device=self.device)
        self.fill(active_device)
        self.refit_meshes(mask)

    def refit_meshes(self, active: np.ndarray | None = None) -> None:
        """Refit the BVHs of the active maps (their vertices already recomputed by :meth:`fill`)."""
        for i, surf in enumerate(self.surfaces):
            if active is None or active[i]:
                surf.mesh.refit()
