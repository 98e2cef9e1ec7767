"""Algorithms on ICQ shape models (docs/method.md section 7): grid neighbours, vertex normals,
densification, import of a closed triangle mesh, and exact recovery of an ICQ model written as triangles.

The model type itself (labels, cube points, seams, facets, triangles) is
:class:`spcwarp.core.shapemodel.ShapeModel`; its files are read and written by :mod:`spcwarp.io.icq`
and :mod:`spcwarp.io.mesh`. Contents: per-vertex normals (:func:`vertex_normals`, corners included,
over :func:`grid_neighbours`); densification q -> 2q (:func:`densify`); the closed-mesh check
(:func:`check_closed`); import of a closed mesh at any q by radial ray casting on the device
(:func:`import_mesh`, float64 numpy reference :func:`spcwarp.shape.reference.import_mesh_reference`);
exact relabelling of an ICQ model that was written as a triangle mesh (:func:`recover_icq`). Physical
properties are in :mod:`spcwarp.shape.properties`.

Units: every model states its ``unit`` ("m" or "km"); mesh import takes the unit of the mesh
coordinates, which mesh files do not record.

Examples
--------
>>> from spcwarp.core.shapemodel import ShapeModel
>>> from spcwarp.shape.icq import densify, vertex_normals
>>> m = ShapeModel.ellipsoid(4, 3.0, 2.0, 1.0)
>>> densify(m).q, vertex_normals(m).shape
(8, (6, 5, 5, 3))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.shapemodel import (
    ShapeModel,
    _distinct_index,
    cube_points_int,
    icq_directions,
    quad_labels,
    unit_scale,
)
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.shape.properties import mesh_properties

# ---------------------------------------------------------------------------------------------
# Normals and densification
# ---------------------------------------------------------------------------------------------

_FACE_NORMAL_AXIS = ((2, 1), (1, -1), (0, -1), (1, 1), (0, 1), (2, -1))
"""(axis, sign) of the outward normal of faces 1..6 of the cube."""


def _point_keys(p: np.ndarray, q: int) -> np.ndarray:
    """Integer key of integer cube points ``p`` (..., 3) with entries in [-q, q]."""
    m = 2 * q + 1
    p = p.astype(np.int64) + q
    return (p[..., 0] * m + p[..., 1]) * m + p[..., 2]


def grid_neighbours(q: int) -> np.ndarray:
    """Distinct-vertex ids of the four grid neighbours of every label, across edges where needed.

    Returns
    -------
    (6, q + 1, q + 1, 4) int64
        Ids of v(i + 1, j), v(i - 1, j), v(i, j + 1), v(i, j - 1) of the label's own face; a step
        over a face edge lands on the adjacent face's grid point one step from that edge. At the
        8 cube corners two of the four steps lead to the same vertex (a corner has three neighbours).

    Examples
    --------
    >>> from spcwarp.shape.icq import grid_neighbours
    >>> nb = grid_neighbours(4)
    >>> nb.shape, nb[0, 2, 2].tolist()  # v(3, 2), v(1, 2), v(2, 3), v(2, 1) of face 1
    ((6, 5, 5, 4), [13, 11, 17, 7])
    >>> len(set(nb[0, 0, 0].tolist()))  # a cube corner has three neighbours
    3
    """
    cp = cube_points_int(q)
    index, _ = _distinct_index(q)
    keys = _point_keys(cp, q).reshape(-1)
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    sorted_ids = index.reshape(-1)[order]
    out = np.empty((6, q + 1, q + 1, 4), dtype=np.int64)
    for f in range(6):
        di = cp[f, 0, 1] - cp[f, 0, 0]
        dj = cp[f, 1, 0] - cp[f, 0, 0]
        axis, sign = _FACE_NORMAL_AXIS[f]
        for k, step in enumerate((di, -di, dj, -dj)):
            p = cp[f] + step
            over = np.abs(p) > q
            overshoot = np.where(over, np.abs(p) - q, 0).sum(axis=-1)
            p = np.clip(p, -q, q)
            p[..., axis] -= sign * overshoot
            pos = np.searchsorted(sorted_keys, _point_keys(p, q))
            out[f, :, :, k] = sorted_ids[pos]
    return out


def vertex_normals(model: ShapeModel) -> np.ndarray:
    """Outward unit normal at every label (docs/method.md section 7), float64.

    n(i, j, f) is the direction of (v(i, j+1) - v(i, j-1)) x (v(i+1, j) - v(i-1, j)) computed on the
    seam-deduplicated vertices, with neighbours across an edge taken from the adjacent face; at a
    cube corner (three neighbours) it is the normal of the triangle of the three. Labels that share
    a cube point get the same normal.

    Returns
    -------
    (6, q + 1, q + 1, 3) float64, unit vectors

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.shape.icq import vertex_normals
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> n = vertex_normals(m)
    >>> n.shape, (np.round(n[0, 2, 2], 6) + 0.0).tolist()  # the centre of face 1 is the +z pole
    ((6, 5, 5, 3), [0.0, 0.0, 1.0])
    """
    verts, _ = model.distinct_vertices()
    nb = grid_neighbours(model.q)
    n = np.cross(verts[nb[..., 2]] - verts[nb[..., 3]], verts[nb[..., 0]] - verts[nb[..., 1]])
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    if np.any(norm == 0):
        raise SpcwarpError("degenerate shape model: a vertex normal has zero length (coincident neighbours)")
    return n / norm


def _densify_grid(g: np.ndarray) -> np.ndarray:
    """Bilinear refinement of (6, q+1, q+1, ...) to (6, 2q+1, 2q+1, ...); even points are the old points."""
    q = g.shape[1] - 1
    out = np.empty((6, 2 * q + 1, 2 * q + 1) + g.shape[3:], dtype=np.float64)
    out[:, ::2, ::2] = g
    out[:, 1::2, ::2] = 0.5 * (g[:, :-1, :] + g[:, 1:, :])
    out[:, ::2, 1::2] = 0.5 * (g[:, :, :-1] + g[:, :, 1:])
    out[:, 1::2, 1::2] = 0.25 * (g[:, :-1, :-1] + g[:, 1:, :-1] + g[:, :-1, 1:] + g[:, 1:, 1:])
    return out


def densify(model: ShapeModel) -> ShapeModel:
    """The model at 2q: bilinear interpolation within each cell; even points of the new grid are the old points.

    Edge midpoints depend only on the two edge vectors, so seams stay consistent; albedo (if any) is
    interpolated the same way.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.shape.icq import densify
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> fine = densify(m)
    >>> fine.q, fine.n_vertices, bool(np.array_equal(fine.vectors[:, ::2, ::2], m.vectors))
    (8, 386, True)
    >>> fine.seam_report().ok
    True
    """
    alb = None if model.albedo is None else _densify_grid(model.albedo)
    return ShapeModel(_densify_grid(model.vectors), model.unit, alb)


# ---------------------------------------------------------------------------------------------
# Closed triangle meshes
# ---------------------------------------------------------------------------------------------


def check_closed(mesh, *, name: str = "mesh") -> None:
    """Raise ``SpcwarpError`` unless the triangle mesh is closed (watertight after merging duplicate vertices)
    and faces outward (positive signed volume).

    Examples
    --------
    >>> import trimesh
    >>> from spcwarp.shape.icq import check_closed
    >>> sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)  # a closed mesh, in km
    >>> check_closed(sphere)  # closed and outward: no error
    >>> check_closed(trimesh.Trimesh(sphere.vertices, sphere.faces[1:]), name="holed.obj")
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: holed.obj: the triangle mesh is not closed (it has boundary or non-manifold edges)
    """
    import trimesh

    merged = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=True)
    if not merged.is_watertight:
        raise SpcwarpError(f"{name}: the triangle mesh is not closed (it has boundary or non-manifold edges)")
    if not merged.is_winding_consistent:
        raise SpcwarpError(f"{name}: the triangle mesh's faces are not consistently oriented")
    if merged.volume <= 0:
        raise SpcwarpError(f"{name}: the triangle mesh faces inward (negative volume); flip its faces")


# ---------------------------------------------------------------------------------------------
# Mesh import (radial ray casting)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImportReport:
    """What :func:`import_mesh` found along the ICQ directions.

    Attributes
    ----------
    center : (3,) float64, the casting centre, in the model unit
    n_rays : int, radial lines cast (one per distinct vertex, 6 q^2 + 2)
    n_multiple : int, radial lines whose first crossing from the centre is not the outermost one
        (overhangs or caves: there the ICQ model keeps only the outer surface)
    max_gap : float, largest difference outer - first crossing radius, model unit
    """

    center: np.ndarray
    n_rays: int
    n_multiple: int
    max_gap: float


MAX_Q = 1024
"""Highest ICQ resolution that mesh import makes: 6 (q + 1)^2 = 6.3 million vectors and 12.6 million
triangles at q = 1024 (a few GiB while importing, a 480 MB ICQ file), within a 24 GiB machine."""


@dataclass(frozen=True)
class ImportSettings:
    """The range of the resolution of :func:`import_mesh` (``spcwarp shape convert --q``).

    Attributes
    ----------
    q : int, ICQ resolution, 1 .. :data:`MAX_Q`

    Examples
    --------
    >>> from spcwarp.shape.icq import ImportSettings
    >>> ImportSettings().q
    64
    >>> ImportSettings(q=0)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: q: must be an integer in [1, 1024], got 0
    """

    q: int = bounded(
        64,
        lo=1,
        hi=MAX_Q,
        integer=True,
        option="q",
        doc="resample to this ICQ resolution (needed for mesh -> ICQ unless the mesh is an ICQ model "
        "written as triangles, which is relabelled exactly)",
    )

    def __post_init__(self) -> None:
        check_bounds(self)


def _import_setup(mesh, q: int, center):
    """Shared set-up of :func:`import_mesh` and :func:`import_mesh_reference`."""
    try:
        ImportSettings(q=q)
    except SpcwarpError:
        raise SpcwarpError(f"q must be a positive integer, at most {MAX_Q}, got {q!r}") from None
    q = int(q)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if center is None:
        center = mesh_properties(verts, faces).center_of_mass
    center = np.asarray(center, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(center)):
        raise SpcwarpError(f"centre must be finite, got {center}")
    index, n = _distinct_index(q)
    _, first = np.unique(index.reshape(-1), return_index=True)
    dirs = icq_directions(q).reshape(-1, 3)[first]
    return q, verts - center, faces, center, dirs, index


def _import_finish(q, r_out, r_in, dirs, index, center, unit, tol, return_report):
    miss = np.nonzero(r_out < 0)[0]
    if miss.size:
        d = dirs[miss[0]]
        raise SpcwarpError(
            f"{miss.size} of {r_out.size} ICQ directions never meet the mesh from the centre "
            f"({center[0]:.6g}, {center[1]:.6g}, {center[2]:.6g}), first along ({d[0]:.4f}, {d[1]:.4f}, "
            f"{d[2]:.4f}): the centre is outside the body or the mesh is not closed"
        )
    pts = center + dirs * r_out[:, None]
    model = ShapeModel(pts[index], unit)
    if not return_report:
        return model
    gap = r_out - np.where(r_in >= 0, r_in, r_out)
    rep = ImportReport(center, int(r_out.size), int(np.sum(gap > tol)), float(gap.max()))
    return model, rep


def import_mesh(
    mesh,
    q: int,
    *,
    unit: str,
    center=None,
    device: str | None = None,
    return_report: bool = False,
) -> ShapeModel | tuple[ShapeModel, ImportReport]:
    """Resample a closed triangle mesh into an ICQ model of resolution q by radial ray casting (Warp).

    From the centre, a ray along the ICQ direction of every distinct vertex is cast through a
    ``wp.Mesh`` BVH and the OUTERMOST crossing kept: v = centre + r_max d. The ICQ model is a radial
    function, so overhangs are bridged and caves filled: wherever a radial line crosses the surface
    more than once, only the outer surface survives and the non-star-shaped part of the body is lost
    (the report counts such directions). Vectors stay in the mesh's own frame (not shifted to the centre).

    Parameters
    ----------
    mesh : trimesh.Trimesh (or anything with ``vertices`` (n, 3) and ``faces`` (m, 3)), closed, outward
    q : int, ICQ resolution
    unit : ``"m"`` or ``"km"``, the unit of the mesh coordinates (mesh files record none)
    center : (3,) float, casting centre in that unit; default the mesh's volume centroid
    device : Warp device (``"cpu"``, ``"cuda:0"``); default Warp's default device
    return_report : bool, also return an :class:`ImportReport`

    Returns
    -------
    ShapeModel (``unit``), or (ShapeModel, ImportReport)

    Raises
    ------
    SpcwarpError
        When some direction never meets the mesh (centre outside the body, or a mesh with holes).

    Notes
    -----
    Float32 on the device: mesh points relative to the centre, radii with ~1e-7 relative error.

    Examples
    --------
    >>> import numpy as np
    >>> import trimesh
    >>> from spcwarp.shape.icq import import_mesh
    >>> sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)  # a closed mesh, in km
    >>> model, report = import_mesh(sphere, 4, unit="km", device="cpu", return_report=True)
    >>> model.q, model.unit, report.n_rays, report.n_multiple  # a star-shaped body: one crossing per ray
    (4, 'km', 98, 0)
    >>> r = np.linalg.norm(model.vectors, axis=-1)
    >>> bool(0.98 < r.min() and r.max() <= 1.0 + 1e-6)  # between the facets and the vertices
    True
    """
    import warp as wp

    from spcwarp.core.runtime import init, resolve_device
    from spcwarp.kernels.shape.icq import radial_hits_kernel

    init()
    unit_scale(unit)
    device = resolve_device(device)
    q, rel, faces, center, dirs, index = _import_setup(mesh, q, center)
    r_far = 1.01 * float(np.linalg.norm(rel, axis=1).max()) + 1e-30
    scale = r_far
    with wp.ScopedDevice(device):
        wmesh = wp.Mesh(
            points=wp.array((rel / scale).astype(np.float32), dtype=wp.vec3),
            indices=wp.array(faces.astype(np.int32).reshape(-1), dtype=wp.int32),
        )
        wdirs = wp.array(dirs.astype(np.float32), dtype=wp.vec3)
        outer = wp.empty(dirs.shape[0], dtype=float)
        inner = wp.empty(dirs.shape[0], dtype=float)
        wp.launch(
            radial_hits_kernel,
            dim=dirs.shape[0],
            inputs=[wmesh.id, wdirs, 1.0, 1e-5, outer, inner],
            outputs=[],
        )
        r_out = outer.numpy().astype(np.float64)
        r_in = inner.numpy().astype(np.float64)
    r_out = np.where(r_out >= 0, r_out * scale, -1.0)
    r_in = np.where(r_in >= 0, r_in * scale, -1.0)
    return _import_finish(q, r_out, r_in, dirs, index, center, unit, 1e-5 * scale, return_report)


# ---------------------------------------------------------------------------------------------
# Exact recovery of an ICQ model written as a triangle mesh
# ---------------------------------------------------------------------------------------------


def _cube_rotations() -> np.ndarray:
    """The 24 proper rotations of the cube as integer matrices, (24, 3, 3)."""
    import itertools

    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            m = np.zeros((3, 3), dtype=np.int64)
            m[np.arange(3), perm] = signs
            if round(np.linalg.det(m)) == 1:
                mats.append(m)
    return np.array(mats)


def _quads_from_pairs(t1: np.ndarray, t2: np.ndarray) -> np.ndarray | None:
    """Quads (x0, x1, w, x2) from triangle pairs (x0, x1, x2), (.., x2, x1, w) sharing one edge; None if not."""
    quads = np.full((t1.shape[0], 4), -1, dtype=np.int64)
    found = np.zeros(t1.shape[0], dtype=np.int64)
    for k in range(3):
        x0, x1, x2 = t1[:, k], t1[:, (k + 1) % 3], t1[:, (k + 2) % 3]
        for m in range(3):
            hit = (t2[:, m] == x2) & (t2[:, (m + 1) % 3] == x1)
            w = t2[:, (m + 2) % 3]
            quads[hit] = np.stack([x0, x1, w, x2], axis=1)[hit]
            found += hit
    if np.any(found != 1) or np.any(quads < 0):
        return None
    return quads


def _pair_triangles(faces: np.ndarray) -> list[np.ndarray]:
    """Candidate quad pairings of a triangulated quad mesh: consecutive triangles, then shared longest edges."""
    out = []
    if faces.shape[0] % 2 == 0:
        qd = _quads_from_pairs(faces[0::2], faces[1::2])
        if qd is not None:
            out.append(qd)
    return out


def _pair_by_longest_edge(faces: np.ndarray, verts: np.ndarray) -> np.ndarray | None:
    e = np.stack([faces, np.roll(faces, -1, axis=1)], axis=-1)  # (m, 3, 2) edges k: (f[k], f[k+1])
    length = np.linalg.norm(verts[e[..., 0]] - verts[e[..., 1]], axis=-1)
    k = np.argmax(length, axis=1)
    le = np.sort(e[np.arange(faces.shape[0]), k], axis=1)
    key = le[:, 0] * verts.shape[0] + le[:, 1]
    order = np.argsort(key, kind="stable")
    ks = key[order]
    if ks.size % 2 or np.any(ks[0::2] != ks[1::2]) or np.any(ks[1:-1:2] == ks[2::2]):
        return None
    return _quads_from_pairs(faces[order[0::2]], faces[order[1::2]])


def recover_icq(mesh, *, unit: str) -> ShapeModel | None:
    """Recover the ICQ model a triangle mesh was written from, exactly, or ``None`` if it is not one.

    A mesh with 6 q^2 + 2 vertices and 12 q^2 triangles that are the quads of an ICQ grid split along a
    diagonal (vertex and face order free) is relabelled: triangles are paired into quads (consecutive
    triangles, or the two sharing their longest edge), the quad grid is walked face by face from a cube
    corner (a vertex of three quads) in the ICQ face layout, and of the 24 rotations of the cube the
    one whose label directions best match the vertex directions (seen from the vertex centroid) is
    kept. The result has the mesh's vertices as its vectors (no resampling); a model of the other
    diagonal split differs from the mesh only by the quad-vs-triangle difference of each cell.

    Parameters
    ----------
    mesh : trimesh.Trimesh (``vertices`` (n, 3), ``faces`` (m, 3)), outward
    unit : ``"m"`` or ``"km"``, the unit of the mesh coordinates

    Returns
    -------
    ShapeModel or None

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.shape.icq import recover_icq
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> back = recover_icq(m.to_trimesh(), unit="km")  # an ICQ model written as triangles
    >>> back.q, bool(np.array_equal(back.vectors, m.vectors))
    (4, True)
    >>> import trimesh
    >>> recover_icq(trimesh.creation.icosphere(subdivisions=2), unit="km") is None  # not an ICQ grid
    True
    """
    unit_scale(unit)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    nv = verts.shape[0]
    q = int(round(np.sqrt(max(nv - 2, 0) / 6)))
    if q < 1 or 6 * q * q + 2 != nv or faces.shape[0] != 12 * q * q:
        return None
    candidates = _pair_triangles(faces)
    if not candidates:
        qd = _pair_by_longest_edge(faces, verts)
        candidates = [] if qd is None else [qd]
    for quads in candidates:
        labels = _label_quad_grid(quads, q, nv)
        if labels is not None:
            return _best_rotation(labels, verts, q, unit)
    return None


def _label_quad_grid(quads: np.ndarray, q: int, nv: int) -> np.ndarray | None:
    """Mesh vertex of every ICQ label, (6, q+1, q+1) int64, for one cube orientation; None if the quads
    do not form an ICQ grid."""
    m = quads.shape[0]
    if m != 6 * q * q:
        return None
    a = quads.reshape(-1)
    b = np.roll(quads, -1, axis=1).reshape(-1)
    keys = a * nv + b
    order = np.argsort(keys)
    skeys = keys[order]
    if np.any(skeys[1:] == skeys[:-1]):
        return None
    count = np.bincount(a, minlength=nv)
    corners = np.nonzero(count == 3)[0]
    if corners.size != 8 or np.count_nonzero(count == 4) != nv - 8:
        return None

    def find(u, v):
        """(quad, position of u) of the quads holding directed edges u -> v; None if any is missing."""
        k = np.asarray(u, dtype=np.int64) * nv + np.asarray(v, dtype=np.int64)
        pos = np.searchsorted(skeys, k)
        pos = np.minimum(pos, skeys.size - 1)
        if np.any(skeys[pos] != k):
            return None
        e = order[pos]
        return e // 4, e % 4

    def corner_of(qi, p, s):
        return quads[qi, (p + s) % 4]

    G = np.full((6, q + 1, q + 1), -1, dtype=np.int64)  # G[f, j, i]

    def fill_face(f: int, g00: int, g10: int) -> bool:
        G[f, 0, 0], G[f, 0, 1] = g00, g10
        for j in range(q):  # walk up column 0 with the horizontal edge (G(1,j) -> G(0,j)) of cell (1, j+1)
            r = find(G[f, j, 1], G[f, j, 0])
            if r is None:
                return False
            qi, p = r
            G[f, j + 1, 0] = corner_of(qi, p, 2)
            G[f, j + 1, 1] = corner_of(qi, p, 3)
        for i in range(1, q):  # column i -> column i + 1 with edges (G(i,j-1) -> G(i,j)) of cells (i+1, j)
            r = find(G[f, :-1, i], G[f, 1:, i])
            if r is None:
                return False
            qi, p = r
            G[f, 1:, i + 1] = corner_of(qi, p, 2)
            G[f, :-1, i + 1] = corner_of(qi, p, 3)
        return True

    # face 1 from a corner and one of its quads: cell (1, 1) has cycle (1,1) (1,0) (0,0) (0,1)
    c = int(corners[0])
    qi = int(np.nonzero(np.any(quads == c, axis=1))[0][0])
    p = int(np.nonzero(quads[qi] == c)[0][0])
    if not fill_face(0, c, int(quads[qi, (p + 3) % 4])):
        return None
    # faces 2-5 start on face 1's edges, face 6 on face 2's: the first label of their (0,0) and (1,0)
    # cube points lies on a face already walked (distinct ids follow label order)
    index, n = _distinct_index(q)
    flat_i = index.reshape(-1)
    _, first = np.unique(flat_i, return_index=True)
    flat_g = G.reshape(-1)
    for f in (1, 2, 3, 4, 5):
        g00 = flat_g[first[index[f, 0, 0]]]
        g10 = flat_g[first[index[f, 0, 1]]]
        if g00 < 0 or g10 < 0 or not fill_face(f, int(g00), int(g10)):
            return None
    # every cube point one vertex, every vertex one cube point, and the quads are the mesh's quads
    vert_of = np.full(n, -1, dtype=np.int64)
    vert_of[flat_i] = flat_g
    if np.any(vert_of[flat_i] != flat_g) or np.unique(vert_of).size != nv:
        return None
    ql = G.reshape(-1)[quad_labels(q).reshape(-1, 4)]

    def canonical(x):
        x = np.sort(x, axis=1)
        return x[np.lexsort(x.T[::-1])]

    if not np.array_equal(canonical(ql), canonical(quads)):
        return None
    return G


def _best_rotation(G: np.ndarray, verts: np.ndarray, q: int, unit: str) -> ShapeModel:
    """Re-orient a labelling by the cube rotation that best aligns label directions with the vertices."""
    cp = cube_points_int(q)
    keys = _point_keys(cp, q).reshape(-1)
    order = np.argsort(keys)
    skeys, svert = keys[order], G.reshape(-1)[order]
    d = verts - verts.mean(axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    dirs = icq_directions(q).reshape(-1, 3)
    pts = cp.reshape(-1, 3)
    sample = np.arange(0, pts.shape[0], max(1, pts.shape[0] // 20000))  # scoring needs no more labels

    def labelling(R, rows):  # label L takes the vertex that sat at cube point R P_L
        return svert[np.searchsorted(skeys, _point_keys(pts[rows] @ R.T, q))]

    scores = [float(np.einsum("ij,ij->", d[labelling(R, sample)], dirs[sample])) for R in _cube_rotations()]
    best = labelling(_cube_rotations()[int(np.argmax(scores))], slice(None))
    return ShapeModel(verts[best].reshape(6, q + 1, q + 1, 3), unit)
