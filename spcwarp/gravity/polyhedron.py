"""Exact gravity of a homogeneous polyhedron (Werner & Scheeres 1997): a float64 Warp kernel on CPU and CUDA.

For a closed, outward-oriented triangle mesh of constant density rho the potential and acceleration
at a field point R are (spcwarp sign convention: U < 0, U -> -GM/|R| far away, g = -grad U points
towards the body)::

    U(R) = -(G rho / 2) sum_f h_f I_f          g(R) = -G rho sum_f n_f I_f

with, per face f (unit outward normal n_f, r_k = P_k - R from the field point to the face's vertices),
h_f = n_f . r_1 and the single-layer integral

    I_f = integral over f of dA / |P - R| = sum_e (m_e . r_e) L_e - h_f omega_f.

Here m_e is the outward in-plane normal of edge e of the face, L_e = ln((a + b + e) / (a + b - e)) with
a, b the distances to the edge's ends and e its length, and omega_f the signed solid angle of the face.
This is Werner & Scheeres' edge and face sum (their dyads E_e = n_A m_A + n_B m_B and F_f = n_f n_f),
written per face. The kernel is :mod:`spcwarp.kernels.gravity.polyhedron`; the float64 numpy version of
the same sum, :func:`spcwarp.gravity.reference.polyhedron_field_reference`, is the test oracle.

Singular points: on an edge's line the edge's term is taken at its limit 0, at a corner the face's solid
angle is 0, so the field is finite on faces, edges and vertices, where the potential and acceleration
of the volume are continuous (only their second derivatives jump).

Precision: float64 throughout, corners and points relative to the mesh centre; the edge logarithm is
taken as log1p(2 e / (a + b - e)), accurate far away. Near the body the sums agree with the numpy
reference to ~1e-14 relative; far away the face terms cancel (the potential is ~R/r of each face's
term) and the rounding error grows as ~1e-15 (r/R)^3 (Eros q = 64, against the exact series: 3e-11 at
32 radii, 8e-7 at 1e3, 1e-3 at 1e4). Beyond :data:`~spcwarp.gravity.constants.FAR_FIELD_RADII` Brillouin
radii the points are therefore evaluated by the exterior harmonic series of the same polyhedron (exact
moments to degree :data:`~spcwarp.gravity.constants.FAR_FIELD_DEGREE`, :mod:`spcwarp.gravity.farfield`),
whose truncation error there is < 1e-10: relative error <= 1e-10 from the surface to any distance,
and the potential is never positive.

Inside, on the surface: the sum of the faces' solid angles is 4 pi inside, 0 outside; faces whose plane
passes within ``SURFACE_TOLERANCE`` Brillouin radii of the point are left out of it (on a face the sum is
then 2 pi, on an edge twice the interior dihedral angle, at a vertex the interior solid angle), and a
point that lies within that tolerance on a face (its edges and corners included) is flagged
``on_surface``; ``inside`` is true only strictly inside. Inside the body the potential is that of the
homogeneous body at the point (it satisfies Poisson's equation, Laplacian 4 pi G rho, and stays
negative and finite); it is not the exterior field continued inwards.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.runtime import init, resolve_device
from spcwarp.gravity.constants import FAR_FIELD_RADII, SURFACE_TOLERANCE, G
from spcwarp.kernels.gravity import polyhedron as kern

__all__ = [
    "G",
    "PolyhedronField",
    "PolyhedronModel",
    "polyhedron_field",
    "face_geometry",
    "face_integrals",
    "polyhedron_volume",
    "prism_potential",
]

CPU_FACE_BLOCK = 512
"""Faces per thread block on the CPU: a block's face data stays in cache across the points."""

CUDA_FACE_BLOCK = 2048
"""Most faces one CUDA thread walks (each block's face data stays in cache while all points pass)."""

SCRATCH_BYTES_CPU = 8 << 20
SCRATCH_BYTES_CUDA = 1 << 30
"""Per-launch scratch for the vertex distances and edge logarithms (float64, (vertices + edges) x points)."""


@dataclass(frozen=True)
class PolyhedronField:
    """Field of a homogeneous polyhedron at a set of points.

    potential : (n,) float64, J/kg (negative)
    acceleration : (n, 3) float64, m/s^2 (towards the body)
    solid_angle : (n,) float64, sr: sum of the faces' signed solid angles, leaving out faces whose plane
        holds the point (4 pi inside, 0 outside, 2 pi on a face, twice the interior dihedral angle on an
        edge, the interior solid angle at a vertex)
    on_surface : (n,) bool, the point lies on a face, edge or vertex (within the stated tolerance)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.polyhedron import polyhedron_field
    >>> cube = ShapeModel.from_cube(1, 1.0).to_mesh()  # [-1, 1]^3, metres
    >>> points = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [1, 1, 1], [10, 0, 0]]  # in, face, edge, vertex, out
    >>> f = polyhedron_field(cube.vertices, cube.triangles, points, density=1000.0, device="cpu")
    >>> f.inside.tolist(), f.on_surface.tolist()
    ([True, False, False, False, False], [False, True, True, True, False])
    >>> np.round(f.solid_angle / np.pi, 9).tolist()  # 4 pi inside, 2 pi on a face, pi on an edge
    [4.0, 2.0, 1.0, 0.5, 0.0]
    """

    potential: np.ndarray
    acceleration: np.ndarray
    solid_angle: np.ndarray
    on_surface: np.ndarray

    @property
    def inside(self) -> np.ndarray:
        """(n,) bool: the point is strictly inside the body (not on its surface, solid-angle sum 4 pi)."""
        return ~self.on_surface & (self.solid_angle > 2.0 * np.pi)

    def laplacian(self, density: float) -> np.ndarray:
        """(n,) float64, s^-2: Laplacian of the potential, 4 pi G rho inside, 0 outside (Poisson)."""
        return G * density * self.solid_angle


def _check_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise SpcwarpError(f"vertices must have shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise SpcwarpError(f"faces must have shape (m, 3), got {f.shape}")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise SpcwarpError("face indices out of range")
    if not np.all(np.isfinite(v)):
        raise SpcwarpError("vertices contain NaN or infinite values")
    return v, f


def _check_points(points: np.ndarray) -> np.ndarray:
    pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise SpcwarpError(f"points must have shape (n, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise SpcwarpError("points contain NaN or infinite values")
    return pts


def face_geometry(vertices: np.ndarray, faces: np.ndarray) -> dict[str, np.ndarray]:
    """Per-face corners, unit normals, unit outward edge normals and edge lengths (degenerate faces dropped).

    Parameters
    ----------
    vertices : (nv, 3) float, any length unit; faces : (nf, 3) int, outward (counter-clockwise from outside)

    Returns
    -------
    dict of float64 arrays: ``c1, c2, c3, normal, m1, m2, m3`` (k, 3) and ``length`` (k, 3), k <= nf the
    faces of non-zero area; ``m1`` belongs to the edge c1 -> c2, ``m2`` to c2 -> c3, ``m3`` to c3 -> c1;
    and ``index`` (k,) int64, which faces they are.

    Examples
    --------
    >>> from spcwarp.gravity.polyhedron import face_geometry
    >>> g = face_geometry([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    >>> g["normal"].tolist(), g["m1"].tolist(), float(g["length"][0, 0])
    ([[0.0, 0.0, 1.0]], [[0.0, -1.0, 0.0]], 1.0)
    """
    v, f = _check_mesh(vertices, faces)
    p1, p2, p3 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    nc = np.cross(p2 - p1, p3 - p1)
    nn = np.linalg.norm(nc, axis=1)
    keep = nn > 0
    p1, p2, p3, nc, nn = p1[keep], p2[keep], p3[keep], nc[keep], nn[keep]
    n = nc / nn[:, None]
    out = {"c1": p1, "c2": p2, "c3": p3, "normal": n, "index": np.nonzero(keep)[0]}
    lengths = []
    for k, (a, b) in enumerate(((p1, p2), (p2, p3), (p3, p1)), start=1):
        e = b - a
        m = np.cross(e, n)
        out[f"m{k}"] = m / np.linalg.norm(m, axis=1)[:, None]
        lengths.append(np.linalg.norm(e, axis=1))
    out["length"] = np.stack(lengths, axis=1)
    return out


@dataclass(frozen=True, eq=False)
class PolyhedronModel:
    """A closed triangle mesh prepared for :meth:`field`: face data built once, kept on each device.

    Attributes
    ----------
    vertices : (nv, 3) float64, metres
    faces : (nf, 3) int64, outward (counter-clockwise seen from outside)
    centre : (3,) float64, metres: mean of the vertices, the origin of the device data and of the series
    radius : float, metres: Brillouin radius about ``centre`` (largest vertex distance)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.polyhedron import PolyhedronModel
    >>> cube = ShapeModel.from_cube(1, 1.0).to_mesh()  # [-1, 1]^3, metres
    >>> model = PolyhedronModel.from_mesh(cube.vertices, cube.triangles)
    >>> round(model.radius ** 2, 12), round(model.volume(), 12)
    (3.0, 8.0)
    >>> f = model.field([[0.0, 0.0, 10.0], [0.0, 0.0, 1e12]], density=1000.0, device="cpu")
    >>> bool(np.allclose(f.potential, -6.6743e-11 * 8000.0 / np.array([10.0, 1e12]), rtol=1e-3))
    True
    """

    vertices: np.ndarray
    faces: np.ndarray
    centre: np.ndarray
    radius: float
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_mesh(cls, vertices: np.ndarray, faces: np.ndarray) -> PolyhedronModel:
        """The model of ``vertices`` (metres) and outward ``faces`` (checked for shape and index range)."""
        v, f = _check_mesh(vertices, faces)
        if len(f) == 0:
            raise SpcwarpError("the mesh has no faces")
        used = v[np.unique(f)]
        centre = used.mean(axis=0)
        radius = float(np.linalg.norm(used - centre, axis=1).max())
        if not radius > 0:
            raise SpcwarpError("the mesh has no extent (all vertices coincide)")
        return cls(v, f, centre, radius)

    def volume(self) -> float:
        """Enclosed volume, m^3 (signed tetrahedra from the centre)."""
        return polyhedron_volume(self.vertices - self.centre, self.faces)

    def geometry(self) -> dict[str, np.ndarray]:
        """:func:`face_geometry` of the mesh relative to ``centre`` (cached)."""
        if "geometry" not in self._cache:
            self._cache["geometry"] = face_geometry(self.vertices - self.centre, self.faces)
        return self._cache["geometry"]

    def view(self, device: str | None = None) -> kern.PolyhedronFaces:
        """The float64 device arrays of the mesh (:class:`spcwarp.kernels.gravity.polyhedron.PolyhedronFaces`), cached per device."""
        init()
        device = resolve_device(device)
        key = ("view", device)
        if key not in self._cache:
            g = self.geometry()
            faces = self.faces[g["index"]]
            used, inverse = np.unique(faces, return_inverse=True)
            vidx = inverse.reshape(-1, 3)
            verts = self.vertices[used] - self.centre
            pairs = np.sort(np.stack([vidx[:, [0, 1]], vidx[:, [1, 2]], vidx[:, [2, 0]]], axis=1), axis=2)
            edges, eidx = np.unique(pairs.reshape(-1, 2), axis=0, return_inverse=True)
            s = kern.PolyhedronFaces()
            s.vertices = wp.array(verts, dtype=wp.vec3d, device=device)
            s.edges = wp.array(edges.astype(np.int32), dtype=wp.vec2i, device=device)
            s.edge_length = wp.array(
                np.linalg.norm(verts[edges[:, 1]] - verts[edges[:, 0]], axis=1),
                dtype=wp.float64,
                device=device,
            )
            s.vidx = wp.array(vidx.astype(np.int32), dtype=wp.vec3i, device=device)
            s.eidx = wp.array(eidx.reshape(-1, 3).astype(np.int32), dtype=wp.vec3i, device=device)
            for name in ("normal", "m1", "m2", "m3"):
                setattr(s, name, wp.array(np.ascontiguousarray(g[name]), dtype=wp.vec3d, device=device))
            s.n = len(vidx)
            self._cache[key] = (s, len(verts), len(edges))
        return self._cache[key][0]

    def field(
        self,
        points: np.ndarray,
        *,
        density: float,
        device: str | None = None,
        threads: int | None = None,
        far_radii: float | None = FAR_FIELD_RADII,
    ) -> PolyhedronField:
        """Potential, acceleration, solid-angle sum and surface flag at ``points`` (metres, model frame).

        Parameters
        ----------
        points : (n, 3) float, metres (anywhere: outside, inside, on the surface, or at any distance)
        density : float, kg/m^3
        device : str or None, Warp device
        threads : int or None, CPU only: the faces are split over this many concurrent launches
            (default ``os.cpu_count()``); on CUDA one launch of (face blocks x points) threads
        far_radii : float or None
            Points farther than this many Brillouin radii from the centre are evaluated by the exterior
            harmonic series of the polyhedron (:mod:`spcwarp.gravity.farfield`); None: direct sum everywhere.

        Returns
        -------
        PolyhedronField
        """
        if not (density > 0 and np.isfinite(density)):
            raise SpcwarpError(f"density must be positive (kg/m^3), got {density}")
        pts = _check_points(points)
        rel = pts - self.centre
        n = len(rel)
        omega = np.zeros(n)
        on = np.zeros(n, dtype=bool)
        far = np.zeros(n, dtype=bool)
        if far_radii is not None:
            far = np.linalg.norm(rel, axis=1) > float(far_radii) * self.radius
        near = np.nonzero(~far)[0]
        gr = G * density
        U = np.zeros(n)
        g = np.zeros((n, 3))
        if len(near):
            un, wn, on_n, cnt = self._direct(rel[near], device, threads)
            U[near] = -0.5 * gr * un
            g[near] = -gr * wn
            omega[near] = on_n
            on[near] = cnt > 0
        if far.any():
            from spcwarp.gravity.farfield import evaluate_series, polyhedron_series

            series = self._cache.get("series")
            if series is None:
                series = self._cache["series"] = polyhedron_series(self, device=device)
            U[far], g[far] = evaluate_series(series, rel[far], density=density, device=device)
        return PolyhedronField(U, g, omega, on)

    def _direct(
        self, rel: np.ndarray, device: str | None, threads: int | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Kernel sums (u m^2, w m, solid angle sr, on-face count) at points relative to the centre."""
        init()
        device = resolve_device(device)
        view = self.view(device)
        _, nv, ne = self._cache[("view", device)]
        n, nf = len(rel), view.n
        pts = wp.array(np.ascontiguousarray(rel), dtype=wp.vec3d, device=device)
        tol = wp.float64(SURFACE_TOLERANCE * self.radius)
        cuda = wp.get_device(device).is_cuda
        budget = (SCRATCH_BYTES_CUDA if cuda else SCRATCH_BYTES_CPU) // (8 * (nv + ne))
        per = max(1, min(n, budget))

        def chunk(p0: int, p1: int) -> tuple[np.ndarray, ...]:
            m = p1 - p0
            dist = wp.empty((nv, m), dtype=wp.float64, device=device)
            logs = wp.empty((ne, m), dtype=wp.float64, device=device)
            outs = (
                wp.zeros(m, dtype=wp.float64, device=device),
                wp.zeros(m, dtype=wp.vec3d, device=device),
                wp.zeros(m, dtype=wp.float64, device=device),
                wp.zeros(m, dtype=wp.int32, device=device),
            )
            span = 1 if cuda else m  # CUDA: a thread per (vertex or edge, point); CPU: per row
            cols = -(-m // span)
            wp.launch(
                kern.vertex_distances, dim=(nv, cols), inputs=[view, pts, p0, span, dist], device=device
            )
            wp.launch(kern.edge_logs, dim=(ne, cols), inputs=[view, dist, span, logs], device=device)
            if cuda:  # blocks of <= CUDA_FACE_BLOCK faces (kept in cache), >= 2^18 threads in all
                blocks = max(-(-nf // CUDA_FACE_BLOCK), min(-(-nf // 64), -(-(1 << 18) // m)))
                size = -(-nf // blocks)
            else:
                size = CPU_FACE_BLOCK
            wp.launch(
                kern.polyhedron_sum,
                dim=(-(-nf // size), m),
                inputs=[view, pts, p0, dist, logs, size, tol],
                outputs=list(outs),
                device=device,
            )
            return tuple(o.numpy().copy() for o in outs)

        if cuda:
            bounds = [(p0, min(p0 + per, n)) for p0 in range(0, n, per)]
            parts = [chunk(*b) for b in bounds]
        else:
            # Warp runs a CPU launch on one thread; launches release the GIL: split the points over threads
            nt = max(1, min(int(threads or os.cpu_count() or 1), n))
            per = max(1, min(per, -(-n // nt)))
            bounds = [(p0, min(p0 + per, n)) for p0 in range(0, n, per)]
            if nt == 1:
                parts = [chunk(*b) for b in bounds]
            else:
                with ThreadPoolExecutor(nt) as ex:
                    parts = list(ex.map(lambda b: chunk(*b), bounds))
        return tuple(np.concatenate([p[i] for p in parts]) for i in range(4))


def polyhedron_field(
    vertices: np.ndarray,
    faces: np.ndarray,
    points: np.ndarray,
    *,
    density: float,
    device: str | None = None,
    threads: int | None = None,
    far_radii: float | None = FAR_FIELD_RADII,
) -> PolyhedronField:
    """Potential, acceleration and inside/on-surface state of a homogeneous polyhedron, exactly (float64 Warp).

    Builds a :class:`PolyhedronModel` and calls :meth:`PolyhedronModel.field`; build the model once to
    evaluate the same mesh repeatedly (its face data then stays on the device).

    Parameters
    ----------
    vertices : (nv, 3) float, metres
    faces : (nf, 3) int, vertex indices of each triangle, counter-clockwise seen from outside
    points : (n, 3) float, metres, field points (anywhere: outside, inside or on the surface; on an
        edge or vertex the singular terms are taken at their limit, 0)
    density : float, kg/m^3
    device : str or None, Warp device
    threads : int or None, CPU only: concurrent launches (default ``os.cpu_count()``)
    far_radii : float or None, see :meth:`PolyhedronModel.field`

    Returns
    -------
    PolyhedronField

    References
    ----------
    Werner, R. A. & Scheeres, D. J. (1997), Celest. Mech. Dyn. Astron. 65, 313-344.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.polyhedron import G, polyhedron_field
    >>> cube = ShapeModel.from_cube(1, 1.0).to_mesh()  # [-1, 1]^3, metres
    >>> f = polyhedron_field(cube.vertices, cube.triangles, [[10.0, 0.0, 0.0]], density=1000.0, device="cpu")
    >>> round(float(f.potential[0] / (-G * 1000.0 * 8.0 / 10.0)), 4)  # nearly a point mass at 10 m
    1.0
    >>> bool(f.acceleration[0, 0] < 0)  # towards the body
    True
    """
    model = PolyhedronModel.from_mesh(vertices, faces)
    return model.field(points, density=density, device=device, threads=threads, far_radii=far_radii)


def face_integrals(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact surface integrals over flat triangles, corners given relative to the field point (float64).

    Parameters
    ----------
    a, b, c : (..., 3) float, metres, the corners minus R, counter-clockwise seen from outside

    Returns
    -------
    u : (...,) float64, m^2, integral of da . (P - R) / |P - R| = h I
    w : (..., 3) float64, m, integral of da / |P - R| = n I
        (U = -(G rho / 2) u and g = -G rho w for the face; degenerate triangles give 0).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.gravity.polyhedron import face_integrals
    >>> u, w = face_integrals(np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 1.0]), np.array([0.0, 1.0, 1.0]))
    >>> round(float(u), 9), np.round(w, 9).tolist()  # a triangle 1 m above the field point
    (0.43699929, [0.0, 0.0, 0.43699929])
    """
    a, b, c = (np.asarray(x, dtype=np.float64) for x in (a, b, c))
    nc = np.cross(b - a, c - a)
    ln = np.linalg.norm(nc, axis=-1)
    ok = ln > 0
    n = nc / np.where(ok, ln, 1.0)[..., None]
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    total = np.zeros(ln.shape)
    for p, q, lp, lq in ((a, b, la, lb), (b, c, lb, lc), (c, a, lc, la)):
        e = q - p
        le = np.linalg.norm(e, axis=-1)
        m = np.cross(e, n)
        mn = np.linalg.norm(m, axis=-1)
        x = le / np.where(lp + lq > 0, lp + lq, 1.0)
        good = (x < 1.0) & (mn > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            L = 2.0 * np.arctanh(np.where(good, x, 0.0))
            t = np.einsum("...k,...k->...", m, p) / np.where(mn > 0, mn, 1.0) * L
        total += np.where(good, t, 0.0)
    triple = np.einsum("...k,...k->...", a, np.cross(b, c))
    dot = lambda x, y: np.einsum("...k,...k->...", x, y)  # noqa: E731
    den = la * lb * lc + la * dot(b, c) + lb * dot(c, a) + lc * dot(a, b)
    omega = 2.0 * np.arctan2(triple, den)
    h = dot(n, a)
    I = np.where(ok, total - h * omega, 0.0)
    return h * I, n * I[..., None]


def polyhedron_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume (signed tetrahedra from the origin), in the cube of the vertices' unit.

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.polyhedron import polyhedron_volume
    >>> cube = ShapeModel.from_cube(1, 1.0).to_mesh()
    >>> round(polyhedron_volume(cube.vertices, cube.triangles), 12)
    8.0
    """
    v, f = _check_mesh(vertices, faces)
    return float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0)


def prism_potential(
    lower: np.ndarray, upper: np.ndarray, points: np.ndarray, *, density: float
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form field of a homogeneous rectangular prism (Nagy 1966; Nagy, Papp & Benedek 2000).

    With x, y, z the corner coordinates relative to the field point and r = sqrt(x^2 + y^2 + z^2)::

        U = G rho ||| x y ln(z + r) + y z ln(x + r) + z x ln(y + r)
                       - x^2/2 atan(y z / (x r)) - y^2/2 atan(z x / (y r)) - z^2/2 atan(x y / (z r)) |||
        g_x = G rho ||| y ln(z + r) + z ln(y + r) - x atan(y z / (x r)) |||  (and cyclic)

    where ||| f ||| = sum over the 8 corners of (-1)^(i + j + k) f, i, j, k = 1 for the upper bound.
    Valid at every point (terms with a vanishing factor are taken at their limit 0).

    Parameters
    ----------
    lower, upper : (3,) float, metres, opposite corners of the prism
    points : (n, 3) float, metres
    density : float, kg/m^3

    Returns
    -------
    potential : (n,) float64, J/kg;  acceleration : (n, 3) float64, m/s^2

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.polyhedron import polyhedron_field, prism_potential
    >>> points = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]
    >>> u, g = prism_potential([-1, -1, -1], [1, 1, 1], points, density=1000.0)
    >>> cube = ShapeModel.from_cube(1, 1.0).to_mesh()
    >>> bool(np.allclose(u, polyhedron_field(cube.vertices, cube.triangles, points, density=1000.0).potential))
    True
    """
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    pts = np.atleast_2d(np.asarray(points, dtype=np.float64))

    def xlog(a, b):  # a * ln(b), 0 where a == 0
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(a == 0.0, 0.0, a * np.log(np.where(b > 0, b, 1.0)))

    def xatan_signed(a, y, z, r):
        # atan(yz / (a r)) evaluated as arctan of the ratio (branch of the formula), 0 where a == 0
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(a == 0.0, 0.0, np.arctan((y * z) / np.where(a == 0.0, 1.0, a * r)))
        return t

    U = np.zeros(len(pts))
    g = np.zeros((len(pts), 3))
    for i in (0, 1):
        for j in (0, 1):
            for k in (0, 1):
                sgn = (-1.0) ** (i + j + k)
                x = (hi[0] if i else lo[0]) - pts[:, 0]
                y = (hi[1] if j else lo[1]) - pts[:, 1]
                z = (hi[2] if k else lo[2]) - pts[:, 2]
                r = np.sqrt(x * x + y * y + z * z)
                tx = xatan_signed(x, y, z, r)
                ty = xatan_signed(y, z, x, r)
                tz = xatan_signed(z, x, y, r)
                f = (
                    xlog(x * y, z + r)
                    + xlog(y * z, x + r)
                    + xlog(z * x, y + r)
                    - 0.5 * x * x * tx
                    - 0.5 * y * y * ty
                    - 0.5 * z * z * tz
                )
                U += sgn * f
                g[:, 0] += sgn * (xlog(y, z + r) + xlog(z, y + r) - x * tx)
                g[:, 1] += sgn * (xlog(z, x + r) + xlog(x, z + r) - y * ty)
                g[:, 2] += sgn * (xlog(x, y + r) + xlog(y, x + r) - z * tz)
    return G * density * U, G * density * g
