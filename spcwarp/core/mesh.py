"""The one triangle-mesh type of spcwarp, with its Warp BVH cached per (device, origin).

Every stage that ray-casts or integrates over triangles takes a :class:`TriangleMesh`: the renderer
(the scene body), L-map creation and extraction (the global shape as occluder), truth scoring, mesh
import, harmonics. Vertices are float64 metres in the body frame; the device copy is float32 relative
to an origin chosen near the work (the body centre for renders, a map centre for L-maps), so float32
keeps sub-millimetre precision on kilometre bodies. The BVH (``wp.Mesh``) of one (device, origin) is
built once and reused, as trimesh caches its derived data; :attr:`MeshBVH.builds` counts builds.

Two other surfaces exist for a reason: an L-map's own height field (``spcwarp.lmap.grid.MapSurface``)
is rebuilt from the heights and refit every iteration, and the gravity cell model
(``spcwarp.gravity.cells.GravityCellModel``) is made of bilinear ICQ cells, not triangles.

Examples
--------
>>> import numpy as np
>>> from spcwarp.core.mesh import TriangleMesh
>>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
>>> t = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
>>> mesh = TriangleMesh(v, t)
>>> mesh.n_triangles, round(mesh.volume(), 6)
(4, 0.166667)
>>> mesh.bvh("cpu") is mesh.bvh("cpu")
True
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.runtime import init, resolve_device
from spcwarp.kernels.core import mesh as kmesh


def area_weighted_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals of a triangle mesh (float64); zero for unused vertices.

    Parameters
    ----------
    vertices : (n, 3) float
    triangles : (m, 3) int, counter-clockwise seen from outside

    Returns
    -------
    (n, 3) float64

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.mesh import area_weighted_normals
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]], float)
    >>> area_weighted_normals(v, np.array([[0, 1, 2]])).tolist()  # the last vertex is unused
    [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]
    """
    tri = vertices[triangles]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros((len(vertices), 3))
    for c in range(3):
        np.add.at(vn, triangles[:, c], cross)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.divide(vn, norm, out=np.zeros_like(vn), where=norm > 0)


class MeshBVH:
    """A :class:`TriangleMesh` on one device: float32 vertices relative to ``origin`` and their BVH.

    Made by :meth:`TriangleMesh.bvh` (cached); do not build one directly.

    Attributes
    ----------
    mesh : wp.Mesh
        The BVH; ``id`` is what kernels query.
    origin : (3,) float64, metres
    radius : float, metres; largest distance of a vertex from ``origin``
    device : str
    points : wp.array of vec3, float32 vertices relative to ``origin``
    indices : wp.array of int32, flat triangle indices
    albedo : wp.array of float32, per-vertex albedo (1 where the mesh has none)
    vertex_normals : wp.array of vec3, unit area-weighted normals (from :meth:`TriangleMesh.vertex_normals`)
    vertices, triangles : the host arrays of the mesh (float64 metres, int32)
    """

    builds = 0
    """How many BVHs were built in this process (a test counts them)."""

    def __init__(
        self, mesh: TriangleMesh, origin: np.ndarray, device: str, bvh_constructor: str | None
    ) -> None:
        init()
        self.source = mesh
        self.vertices = mesh.vertices
        self.triangles = mesh.triangles
        self.origin = np.asarray(origin, dtype=np.float64).reshape(3)
        self.device = device
        rel = mesh.vertices - self.origin
        self.radius = float(np.sqrt((rel * rel).sum(axis=1).max()))
        self.points = wp.array(rel.astype(np.float32), dtype=wp.vec3, device=device)
        self.indices = wp.array(mesh.triangles.reshape(-1), dtype=wp.int32, device=device)
        self.albedo = wp.array(mesh.albedo_or_ones().astype(np.float32), dtype=wp.float32, device=device)
        self._vertex_normals: wp.array | None = None
        kw = {} if bvh_constructor is None else {"bvh_constructor": bvh_constructor}
        self.mesh = wp.Mesh(points=self.points, indices=self.indices, **kw)
        MeshBVH.builds += 1

    @property
    def id(self) -> int:
        """The ``wp.Mesh`` id kernels query."""
        return self.mesh.id

    @property
    def vertex_normals(self) -> wp.array:
        """Unit area-weighted vertex normals on the device (vec3), uploaded on first use (smooth shading)."""
        if self._vertex_normals is None:
            n = self.source.vertex_normals().astype(np.float32)
            self._vertex_normals = wp.array(n, dtype=wp.vec3, device=self.device)
        return self._vertex_normals

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_triangles(self) -> int:
        return len(self.triangles)

    def mean_edge_length(self, center: np.ndarray | None = None, radius: float | None = None) -> float:
        """Mean edge length (metres) of the whole mesh, or of triangles within ``radius`` of ``center``."""
        return self.source.mean_edge_length(center, radius)

    def ray_distances(
        self, starts: np.ndarray, directions: np.ndarray, *, max_distance: float | None = None
    ) -> np.ndarray:
        """Distance along each ray to its first hit on the mesh (one Warp launch, float32 on the device).

        Parameters
        ----------
        starts : (n, 3) float, metres, body frame
        directions : (n, 3) float, need not be unit
        max_distance : float, metres, keyword-only; default ``2 * radius + |start - origin|`` of the farthest start

        Returns
        -------
        (n,) float64, metres along the unit direction; ``inf`` where the ray hits nothing

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.core.mesh import TriangleMesh
        >>> plane = TriangleMesh([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], [[0, 1, 2], [0, 2, 3]])
        >>> bvh = plane.bvh("cpu")
        >>> bvh.ray_distances([[0.2, 0.1, 5.0], [3.0, 0.0, 5.0]], [[0, 0, -1], [0, 0, -1]]).tolist()
        [5.0, inf]
        """
        p = np.atleast_2d(np.asarray(starts, dtype=np.float64)) - self.origin
        d = np.atleast_2d(np.asarray(directions, dtype=np.float64))
        if p.shape != d.shape or p.shape[1:] != (3,):
            raise SpcwarpError(f"ray starts and directions must both be (n, 3), got {p.shape} and {d.shape}")
        if len(p) == 0:
            return np.zeros(0)
        if max_distance is None:
            max_distance = 2.0 * self.radius + float(np.linalg.norm(p, axis=1).max())
        out = wp.zeros(len(p), dtype=wp.float32, device=self.device)
        wp.launch(
            kmesh.ray_hit_distance_kernel,
            dim=len(p),
            inputs=[
                self.id,
                wp.array(p.astype(np.float32), dtype=wp.vec3, device=self.device),
                wp.array(d.astype(np.float32), dtype=wp.vec3, device=self.device),
                float(max_distance),
            ],
            outputs=[out],
            device=self.device,
        )
        t = out.numpy().astype(np.float64)
        return np.where(t < 0, np.inf, t)

    def __repr__(self) -> str:
        return (
            f"MeshBVH({self.n_triangles} triangles, origin {np.round(self.origin, 3).tolist()} m, "
            f"device {self.device!r})"
        )


class TriangleMesh:
    """A triangle mesh in the body frame: float64 metres, int32 triangles, optional per-vertex albedo.

    Parameters
    ----------
    vertices : (n, 3) float, metres
    triangles : (m, 3) int, vertex indices, counter-clockwise seen from outside (outward normals)
    albedo : (n,) float, optional
        Relative albedo per vertex (1 = mean); None when the mesh has none.

    Raises
    ------
    SpcwarpError
        On wrong shapes, indices out of range, non-finite vertices or negative albedo.

    Notes
    -----
    The arrays are private read-only copies (the caller's arrays are untouched); derived data
    (normals, BVHs) is cached on the instance.
    """

    def __init__(self, vertices: Any, triangles: Any, albedo: Any = None) -> None:
        v = np.array(vertices, dtype=np.float64, order="C", copy=True)
        t = np.asarray(triangles)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
            raise SpcwarpError(f"mesh vertices must be (n >= 3, 3), got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise SpcwarpError("mesh vertices contain NaN or inf")
        if t.ndim != 2 or t.shape[1] != 3 or len(t) < 1 or not np.issubdtype(t.dtype, np.integer):
            raise SpcwarpError(f"mesh triangles must be (m >= 1, 3) integers, got shape {t.shape} {t.dtype}")
        if t.min() < 0 or t.max() >= len(v):
            raise SpcwarpError(f"mesh triangle indices must lie in 0..{len(v) - 1}")
        t = np.ascontiguousarray(t.astype(np.int32))
        a = None
        if albedo is not None:
            a = np.array(albedo, dtype=np.float64, copy=True).reshape(-1)
            if a.shape != (len(v),):
                raise SpcwarpError(f"mesh albedo has {a.shape[0]} values for {len(v)} vertices")
            if not np.all(np.isfinite(a)) or a.min() < 0:
                raise SpcwarpError("mesh albedo must be finite and >= 0")
            a.flags.writeable = False
        v.flags.writeable = False
        t.flags.writeable = False
        self.vertices = v
        self.triangles = t
        self.albedo = a
        self._normals: np.ndarray | None = None
        self._faces: tuple[np.ndarray, np.ndarray] | None = None
        self._tree: Any = None
        self._bvh: dict[tuple, MeshBVH] = {}
        self._lock = threading.Lock()

    # -- constructors ----------------------------------------------------------------------------
    @classmethod
    def from_trimesh(cls, tm: Any, *, albedo: Any = None) -> TriangleMesh:
        """A mesh of a ``trimesh.Trimesh`` (its vertices taken as metres)."""
        return cls(tm.vertices, tm.faces, albedo)

    @classmethod
    def coerce(cls, shape: Any) -> TriangleMesh:
        """``shape`` as a TriangleMesh.

        Parameters
        ----------
        shape : TriangleMesh (returned as is, so its BVH cache is kept), MeshBVH (its mesh), an ICQ
            ``ShapeModel`` (anything with ``to_mesh(unit="m")``), a ``trimesh.Trimesh`` (``vertices``,
            ``faces``), an object with ``vertices`` and ``triangles`` arrays and optionally ``albedo``
            or a ``(vertices, triangles[, albedo])`` tuple; vertices in metres.

        Returns
        -------
        TriangleMesh

        Raises
        ------
        SpcwarpError
            When ``shape`` is none of these, or its arrays are malformed (see :class:`TriangleMesh`).
        """
        if isinstance(shape, TriangleMesh):
            return shape
        if isinstance(shape, MeshBVH):
            return shape.source
        if hasattr(shape, "to_mesh"):
            return shape.to_mesh(unit="m")
        if isinstance(shape, tuple) and len(shape) in (2, 3):
            return cls(*shape)
        if hasattr(shape, "vertices") and hasattr(shape, "faces"):  # trimesh: its .triangles are corners
            return cls(shape.vertices, shape.faces)
        if hasattr(shape, "vertices") and hasattr(shape, "triangles") and not callable(shape.triangles):
            return cls(shape.vertices, shape.triangles, getattr(shape, "albedo", None))
        raise SpcwarpError(f"cannot use a {type(shape).__name__} as a triangle mesh")

    # -- sizes and derived data ---------------------------------------------------------------------
    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_triangles(self) -> int:
        return len(self.triangles)

    def albedo_or_ones(self) -> np.ndarray:
        """(n,) float64 albedo, ones where the mesh has none."""
        return np.ones(self.n_vertices) if self.albedo is None else self.albedo

    def vertex_normals(self) -> np.ndarray:
        """(n, 3) float64 unit area-weighted vertex normals (cached); zero for unused vertices."""
        if self._normals is None:
            n = area_weighted_normals(self.vertices, self.triangles)
            n.flags.writeable = False
            self._normals = n
        return self._normals

    def face_data(self) -> tuple[np.ndarray, np.ndarray]:
        """Triangle centroids and edge cross products (cached).

        Returns
        -------
        centroids : (m, 3) float64, metres
        cross : (m, 3) float64, m^2; ``(p1 - p0) x (p2 - p0)``, twice the area times the outward normal
        """
        if self._faces is None:
            tri = self.vertices[self.triangles]
            c = tri.mean(axis=1)
            x = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            c.flags.writeable = False
            x.flags.writeable = False
            self._faces = (c, x)
        return self._faces

    def centroid_tree(self) -> Any:
        """A ``scipy.spatial.cKDTree`` of the triangle centroids (cached; built on first use).

        The neighbourhood queries of many maps on one large shape (a map's normal from the triangles
        within its footprint) then cost O(log m + k) each instead of a pass over all ``m`` triangles.
        """
        if self._tree is None:
            from scipy.spatial import cKDTree

            tree = cKDTree(self.face_data()[0])
            with self._lock:
                if self._tree is None:
                    self._tree = tree
        return self._tree

    def bounding_center(self) -> np.ndarray:
        """(3,) float64 centre of the vertices' bounding box, metres."""
        return 0.5 * (self.vertices.min(axis=0) + self.vertices.max(axis=0))

    def mean_edge_length(self, center: np.ndarray | None = None, radius: float | None = None) -> float:
        """Mean triangle edge length (metres), of all triangles or of those within ``radius`` of ``center``."""
        tri = self.vertices[self.triangles]
        if center is not None and radius is not None:
            c = tri.mean(axis=1)
            near = np.linalg.norm(c - np.asarray(center, dtype=np.float64), axis=1) <= radius
            if near.any():
                tri = tri[near]
        e = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)
        return float(e.mean())

    def volume(self) -> float:
        """Signed enclosed volume (m^3, float64; positive for outward triangles of a closed mesh)."""
        tri = self.vertices[self.triangles]
        return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)

    def to_trimesh(self) -> Any:
        """A ``trimesh.Trimesh`` of the mesh (no processing, so indices are kept)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.triangles, process=False)

    # -- device ------------------------------------------------------------------------------------
    def bvh(
        self,
        device: str | None = None,
        *,
        origin: np.ndarray | str | None = None,
        bvh_constructor: str | None = None,
    ) -> MeshBVH:
        """The mesh on ``device`` with its BVH, built once per (device, origin, constructor).

        Parameters
        ----------
        device : str, optional
            Warp device (default: Warp's default).
        origin : (3,) float metres, ``"center"`` or None, keyword-only
            Origin of the float32 device vertices: None or ``"center"`` for the bounding-box centre;
            give a point near the work (a map centre) for full precision there. Origins are compared
            to the millimetre for caching.
        bvh_constructor : str, optional, keyword-only
            ``wp.Mesh`` builder (``"sah"``, ``"lbvh"``, ``"median"``; None = Warp's default).

        Returns
        -------
        MeshBVH
        """
        dev = resolve_device(device)
        o = self.bounding_center() if origin is None or isinstance(origin, str) else np.asarray(origin, float)
        key = (dev, tuple(np.round(o.reshape(3), 3)), bvh_constructor)
        with self._lock:
            hit = self._bvh.get(key)
            if hit is None:
                hit = MeshBVH(self, o, dev, bvh_constructor)
                self._bvh[key] = hit
        return hit

    def __repr__(self) -> str:
        return f"TriangleMesh({self.n_triangles} triangles, {self.n_vertices} vertices)"
