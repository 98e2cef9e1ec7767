"""Gravity of a homogeneous ICQ body: potential, acceleration and surface slopes (docs/method.md section 8, Eq. 15-17).

What surface the sum represents
-------------------------------
Every ICQ cell is taken as the bilinear patch through its four corners (Eq. 16),
V(x, y) = V0 + V1 x + V2 y + V3 x y with V0 = V(i, j), V1 = V(i+1, j) - V0, V2 = V(i, j+1) - V0,
V3 = V(i+1, j+1) - V(i+1, j) - V(i, j+1) + V0, and area element (Eq. 17)
da = dV/dy x dV/dx dx dy = (A0 + A1 x + A2 y) dx dy with A0 = V2 x V1, A1 = V3 x V1, A2 = V2 x V3.
Sign check: the integral of da over the cell is A0 + (A1 + A2) / 2, which equals the Eq. 13 area
vector dA = (V(i+1, j+1) - V(i, j)) x (V(i+1, j) - V(i, j+1)) / 2 identically, and with the ICQ labels it
points outward (face 1, z = +1, gives +z; ``tests/test_gravity.py`` checks this on an ellipsoid and on
Itokawa). Neighbouring patches share their straight edges, so the patches form a closed surface and
the divergence-theorem sums of Eq. 15 are the exact field of the homogeneous *bilinear-patch body*,
up to quadrature error. That body differs from the planar triangulation of the same vectors
(``ShapeModel.triangles``) by O(cell curvature); the exact polyhedron of a finely refined
triangulation of the patches (:func:`bilinear_triangulation`) converges to it as O(m^-2).

The sums (U(R) = -(G rho / 2) sum integral da . (V - R) / |V - R|, g(R) = -G rho sum integral da / |V - R|)
are evaluated with a 2 x 2 Gauss rule per cell, which integrates the terms of the expansion of the
integrand up to third order exactly (the one-point rule of Eq. 15 leaves an O(h^2) relative bias even
far away); cells seen under more than ``GravitySettings.angle`` (longer diagonal / distance) are split
recursively into four by bilinear interpolation (Eq. 16) and each piece is integrated the same way;
pieces at ``max_depth`` still too close are integrated exactly as two flat triangles (Werner & Scheeres
face terms), which takes care of the integrable singularity at points on the surface. Valid outside,
inside and on the surface.

Units: SI throughout (metres, kg/m^3, J/kg, m/s^2); a model in km is converted with
:func:`spcwarp.core.shapemodel.unit_scale`. Sign convention: U < 0 (U -> -GM/r far away), g = -grad U points
towards the body, rotational potential -|omega x R|^2 / 2.

Precision: the float64 host model is rounded to float32 relative to the body centre (mean of the
distinct vertices) for the kernel; per-(sub)cell Gauss terms are float32, the sums over cells float64.
:func:`gravity_field_reference` is the same formula in float64 numpy; the two agree to <= 5e-8 relative
in U and <= 2.5e-7 in g (far, near and on-surface points, q = 8-32), well inside the 1e-6 target, so the
kernel stays float32 where the work is (float64 throughout would halve the H100 rate and cost far more
on consumer GPUs). Far away the float32 terms lose the body's shape (error ~1e-9 r / R: 7e-7 at 1e3
radii, 1.5e-3 at 1e6); beyond :data:`~spcwarp.gravity.constants.FAR_FIELD_RADII` Brillouin radii
(error there 3e-8) the points are evaluated instead by the exact exterior series of the same
bilinear-patch body (:func:`spcwarp.gravity.farfield.cell_series`, float64), which agrees with the
float64 cell sum to 1e-13 from 16 to 1e3 radii: relative error <= 1e-7 at any distance, never a
positive potential.

Large models: from :data:`BLOCKED_MIN_PAIRS` point-cell pairs on, blocks of B x B cells of one face
(:func:`block_size`: 16 x 16 at q = 512) that lie at least :data:`BLOCK_RATIO` block radii from a point
enter by the exterior series of their 2 x 2 Gauss nodes (degree :data:`BLOCK_DEGREE`, float64; truncation
~3e-9 of the block's share), the other blocks cell by cell as above. The sum is the same to the float32
level (measured <= 4e-8 in U against the direct schedule, as close to the float64 reference), and a
surface point then meets ~70 near blocks and ~6000 block series instead of 1.57 M cells at q = 512
(q = 64 surface product on 2 CPU cores: 35.7 s direct, 9.4 s blocked).

Inside: :func:`gravity_field` with ``flags=True`` also says which points are inside the body and which
on its surface, by the solid angle of the planar triangulation of the cells (two triangles per cell,
as ``ShapeModel.triangles``; :class:`spcwarp.gravity.polyhedron.PolyhedronField`); it agrees with the
patch body except within a cell's bilinear bulge (< 1e-3 of a cell for smooth models) of the surface.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.runtime import init, resolve_device
from spcwarp.core.shapemodel import ShapeModel, unit_scale
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.gravity.constants import FAR_FIELD_RADII, G
from spcwarp.kernels.gravity import cells as kern
from spcwarp.shape import icq as shape_module

__all__ = [
    "G",
    "GravitySettings",
    "GravityCellModel",
    "GravityField",
    "SurfaceGravity",
    "gravity_field",
    "rotational_potential",
    "centrifugal_acceleration",
    "spin_vector",
    "surface_gravity",
    "bilinear_triangulation",
    "surface_lonlat",
    "surface_summary",
]

_GAUSS = (0.21132486540518713, 0.78867513459481287)


@dataclass(frozen=True)
class GravitySettings:
    """Accuracy settings of the cell sum.

    angle : float, 0.01 .. pi
        Subdivision limit, radians: a (sub)cell whose longer diagonal exceeds ``angle`` times the
        distance from the field point to its centre is split into four. Smaller is more accurate and
        slower near the surface (the error falls roughly as angle^4). Measured with the defaults against
        the exact bilinear-patch body (ellipsoid, q = 8 and 16): far field (3 radii) <= 2e-7 relative in
        U and 4e-7 in g; a third of a cell outside or half a cell inside the surface <= 4e-7 (U) and
        1.4e-6 (g); on the surface (vertices) <= 4e-7 (U) and 3e-6 (g).
    max_depth : int
        Deepest subdivision level (a level-d piece has edge 2^-d of its cell), 0 .. 12. A piece at this
        level that still fails the angle test (those around a point on the surface) is integrated
        exactly as two flat triangles, so depth 5-6 already reaches ~1e-6 on the surface. 0 disables
        subdivision (every cell by the 2 x 2 Gauss rule).

    Examples
    --------
    >>> from spcwarp.gravity.cells import GravitySettings
    >>> GravitySettings(), GravitySettings(angle=0.1, max_depth=8).max_depth
    (GravitySettings(angle=0.3, max_depth=6), 8)
    >>> GravitySettings(angle=0.0)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --angle: ...
    """

    angle: float = bounded(
        0.3,
        lo=0.01,
        hi=math.pi,
        doc="subdivision angle limit (smaller: more accurate near the surface, slower)",
        unit="rad",
        option="--angle",
    )
    max_depth: int = bounded(
        6,
        lo=0,
        hi=kern.MAX_DEPTH,
        integer=True,
        doc="deepest subdivision level (0: no subdivision)",
        option="--max-depth",
    )

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass(frozen=True, eq=False)
class GravityCellModel:
    """Per-cell coefficients of an ICQ model for the gravity sums: an unchanging object, built once.

    Attributes
    ----------
    v : (n, 4, 3) float64, metres, relative to ``origin``
        V0, V1, V2, V3 of Eq. 16 for each of the n = 6 q^2 cells (order: face, j, i).
    a : (n, 3, 3) float64, m^2
        A0, A1, A2 of Eq. 17.
    origin : (3,) float64, metres
        Body centre (mean of the distinct vertices) in the model's frame; the cells are stored relative to it.
    q : int

    References
    ----------
    Gaskell et al. (2008), Eq. 13 (``area_vector``), Eq. 16 (``v``) and Eq. 17 (``a``).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.cells import GravityCellModel
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> cells = GravityCellModel.from_shape(m)  # build once, reuse for many gravity_field calls
    >>> cells.n, cells.v.shape, cells.a.shape
    (96, (96, 4, 3), (96, 3, 3))
    >>> round(cells.volume() / 1e9, 6)  # km^3 (the exact ellipsoid: 2.010619)
    1.828455
    >>> bool(np.allclose(cells.area_vector.sum(axis=0), 0.0, atol=1e-6))  # a closed surface
    True
    """

    v: np.ndarray
    a: np.ndarray
    origin: np.ndarray
    q: int
    _views: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_shape(cls, shape: ShapeModel) -> GravityCellModel:
        """Cells of ``shape`` (seam duplicates replaced by their mean, so the patches close exactly)."""
        verts, index = shape.distinct_vertices()
        verts = verts * unit_scale(shape.unit)
        origin = verts.mean(axis=0)
        grid = (verts - origin)[index]  # (6, q+1, q+1, 3): grid[f, j, i] = V(i, j)
        p00 = grid[:, :-1, :-1]
        p10 = grid[:, :-1, 1:]
        p01 = grid[:, 1:, :-1]
        p11 = grid[:, 1:, 1:]
        v0 = p00
        v1 = p10 - p00
        v2 = p01 - p00
        v3 = p11 - p10 - p01 + p00
        v = np.stack([v0, v1, v2, v3], axis=-2).reshape(-1, 4, 3)
        a0 = np.cross(v2, v1)
        a1 = np.cross(v3, v1)
        a2 = np.cross(v2, v3)
        a = np.stack([a0, a1, a2], axis=-2).reshape(-1, 3, 3)
        return cls(v, a, origin, shape.q)

    @property
    def n(self) -> int:
        """Number of cells, 6 q^2."""
        return len(self.v)

    @property
    def area_vector(self) -> np.ndarray:
        """(n, 3) float64, m^2: Eq. 13 dA of each cell (= integral of Eq. 17 da over the cell), outward."""
        return self.a[:, 0] + 0.5 * (self.a[:, 1] + self.a[:, 2])

    @property
    def centre(self) -> np.ndarray:
        """(n, 3) float64, metres relative to ``origin``: V(1/2, 1/2), the mean of the four corners."""
        v = self.v
        return v[:, 0] + 0.5 * (v[:, 1] + v[:, 2]) + 0.25 * v[:, 3]

    @property
    def size(self) -> np.ndarray:
        """(n,) float64, metres: the longer diagonal of each cell."""
        v = self.v
        d1 = v[:, 1] + v[:, 2] + v[:, 3]  # V11 - V00
        d2 = v[:, 1] - v[:, 2]  # V10 - V01
        return np.maximum(np.linalg.norm(d1, axis=1), np.linalg.norm(d2, axis=1))

    def volume(self) -> float:
        """Exact volume of the bilinear-patch body, m^3.

        One third of the flux of V: per cell integral V . da = V0 . dA + [V1, V2, V3] / 4 (closed form),
        which is also V(1/2, 1/2) . dA, so it equals the Eq. 14 volume of the vertex-mean rule.
        """
        v = self.v
        trip = np.einsum("ij,ij->i", v[:, 1], np.cross(v[:, 2], v[:, 3]))
        return float((np.einsum("ij,ij->i", v[:, 0], self.area_vector) + 0.25 * trip).sum() / 3.0)

    def gauss_nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """2 x 2 Gauss rule of every whole cell: nodes ``(n, 4, 3)`` metres (relative to ``origin``) and
        weighted area elements ``(n, 4, 3)`` m^2 (da at the node times 1/4); used where a cell needs no split."""
        nodes, weights = [], []
        v, a = self.v, self.a
        for gy in _GAUSS:
            for gx in _GAUSS:
                nodes.append(v[:, 0] + v[:, 1] * gx + v[:, 2] * gy + v[:, 3] * (gx * gy))
                weights.append(0.25 * (a[:, 0] + a[:, 1] * gx + a[:, 2] * gy))
        return np.stack(nodes, axis=1), np.stack(weights, axis=1)

    @property
    def radius(self) -> float:
        """Brillouin radius about ``origin``, metres: the largest corner distance (the patches lie inside it)."""
        if "radius" not in self._views:
            v = self.v
            corners = (v[:, 0], v[:, 0] + v[:, 1], v[:, 0] + v[:, 2], v[:, 0] + v[:, 1] + v[:, 2] + v[:, 3])
            self._views["radius"] = float(max(np.linalg.norm(c, axis=1).max() for c in corners))
        return self._views["radius"]

    def triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """The planar triangulation of the cells (two outward triangles each, as ``ShapeModel.triangles``).

        Returns
        -------
        vertices : (4 n, 3) float64, metres relative to ``origin`` (V00, V10, V01, V11 of every cell);
        faces : (2 n, 3) int64
        """
        v = self.v
        corners = np.stack(
            [v[:, 0], v[:, 0] + v[:, 1], v[:, 0] + v[:, 2], v[:, 0] + v[:, 1] + v[:, 2] + v[:, 3]], 1
        )
        base = 4 * np.arange(self.n)[:, None]
        faces = np.stack([base + [0, 2, 3], base + [0, 3, 1]], axis=1).reshape(-1, 3)
        return corners.reshape(-1, 3), faces

    def point_state(self, points: np.ndarray, *, device: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(inside, on_surface) of points (n, 3) metres relative to ``origin``, by the triangulation's solid angle.

        Points beyond the Brillouin sphere are outside without a sum. See the module docstring for the
        tolerance (that of :mod:`spcwarp.gravity.polyhedron`).
        """
        from spcwarp.gravity.polyhedron import PolyhedronModel

        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        inside = np.zeros(len(pts), dtype=bool)
        on = np.zeros(len(pts), dtype=bool)
        near = np.nonzero(np.linalg.norm(pts, axis=1) <= 1.001 * self.radius)[0]
        if len(near):
            poly = self._views.get("polyhedron")
            if poly is None:
                poly = self._views["polyhedron"] = PolyhedronModel.from_mesh(*self.triangles())
            f = poly.field(pts[near], density=1.0, device=device, far_radii=None)
            inside[near], on[near] = f.inside, f.on_surface
        return inside, on

    def blocks(self, device: str) -> tuple | None:
        """Blocks of B x B cells with their exterior series (the far field of their 2 x 2 Gauss nodes).

        Returns the model with its cells stored block by block, the device view of the blocks
        (:class:`spcwarp.kernels.gravity.cells.CellBlocks`) and the harmonic recursion tables on the
        device, cached per device; None when q has no block size (:func:`block_size`).
        """
        device = resolve_device(device)
        key = ("blocks", device)
        if key not in self._views:
            self._views[key] = _build_blocks(self, device)
        return self._views[key]

    def series(self, device: str | None = None):
        """The exact exterior series of the patch body (:func:`spcwarp.gravity.farfield.cell_series`), cached."""
        from spcwarp.gravity.farfield import cell_series

        if "series" not in self._views:
            self._views["series"] = cell_series(self, device=device)
        return self._views["series"]

    def view(self, device: str) -> kern.GravityCells:
        """The float32 device arrays of the cells as a :class:`spcwarp.kernels.gravity.cells.GravityCells` (cached)."""
        device = resolve_device(device)
        if device not in self._views:
            s = kern.GravityCells()
            f32 = np.float32
            for k, name in enumerate(("v0", "v1", "v2", "v3")):
                setattr(s, name, wp.array(self.v[:, k].astype(f32), dtype=wp.vec3, device=device))
            for k, name in enumerate(("a0", "a1", "a2")):
                setattr(s, name, wp.array(self.a[:, k].astype(f32), dtype=wp.vec3, device=device))
            s.centre = wp.array(self.centre.astype(f32), dtype=wp.vec3, device=device)
            s.size = wp.array(self.size.astype(f32), dtype=wp.float32, device=device)
            node, weight = self.gauss_nodes()
            s.node = wp.array(node.reshape(-1, 3).astype(f32), dtype=wp.vec3, device=device)
            s.weight = wp.array(weight.reshape(-1, 3).astype(f32), dtype=wp.vec3, device=device)
            s.n = self.n
            self._views[device] = s
        return self._views[device]


@dataclass(frozen=True)
class GravityField:
    """Field at a set of points.

    potential : (n,) float64, J/kg (negative; -GM/r far away). Inside the body it is the potential of
        the homogeneous body at the point (Laplacian 4 pi G rho), not the exterior field continued.
    acceleration : (n, 3) float64, m/s^2 (towards the body)
    inside : (n,) bool or None, strictly inside the body (``gravity_field(..., flags=True)``)
    on_surface : (n,) bool or None, on a face, edge or vertex of the cells' triangulation (same)
    """

    potential: np.ndarray
    acceleration: np.ndarray
    inside: np.ndarray | None = None
    on_surface: np.ndarray | None = None


def _as_model(model: GravityCellModel | ShapeModel) -> GravityCellModel:
    if isinstance(model, ShapeModel):
        return GravityCellModel.from_shape(model)
    if isinstance(model, GravityCellModel):
        return model
    raise TypeError(f"expected a ShapeModel or GravityCellModel, got {type(model).__name__}")


def _check_inputs(points: np.ndarray, density: float) -> np.ndarray:
    if not (density > 0 and math.isfinite(density)):
        raise SpcwarpError(f"density must be positive (kg/m^3), got {density}")
    pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise SpcwarpError(f"points must have shape (n, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise SpcwarpError("points contain NaN or infinite values")
    return pts


def gravity_field(
    model: GravityCellModel | ShapeModel,
    points: np.ndarray,
    *,
    density: float,
    settings: GravitySettings = GravitySettings(),
    device: str | None = None,
    threads: int | None = None,
    far_radii: float | None = FAR_FIELD_RADII,
    flags: bool = False,
) -> GravityField:
    """Potential and acceleration of the homogeneous body at ``points`` (Warp kernel, points x cells).

    Parameters
    ----------
    model : GravityCellModel or ShapeModel (built into cells on the fly; build once to reuse)
    points : (n, 3) float, metres, in the model's frame
    density : float, kg/m^3
    settings : GravitySettings
    device : str or None, Warp device
    threads : int or None, CPU only: the cells are split over this many concurrent launches (default
        ``os.cpu_count()``); on CUDA one launch of (points x blocks of cells) threads
    far_radii : float or None
        Points farther than this many Brillouin radii from the body centre are evaluated by the exact
        exterior series of the patch body (:meth:`GravityCellModel.series`); None: the cell sum everywhere
        (its float32 terms then lose precision as ~1e-9 r / R).
    flags : bool
        Also fill ``inside`` and ``on_surface`` (:meth:`GravityCellModel.point_state`; costs one exact
        polyhedron sum over the 12 q^2 triangles for the points within the Brillouin sphere).

    Returns
    -------
    GravityField

    References
    ----------
    Gaskell et al. (2008), Eq. 15 (the cell sums) with the subdivision of Eq. 16-17.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.cells import gravity_field
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> f = gravity_field(m, [[3000.0, 0.0, 0.0], [0.0, 0.0, 2000.0]], density=2000.0, device="cpu")
    >>> np.round(f.potential, 6).tolist()  # J/kg
    [-0.0821, -0.119767]
    >>> np.round(np.linalg.norm(f.acceleration, axis=1), 9).tolist()  # m/s^2, towards the body
    [2.787e-05, 5.7701e-05]
    """
    init()
    cells = _as_model(model)
    pts = _check_inputs(points, density)
    device = resolve_device(device)
    n_all = len(pts)
    if n_all == 0:
        empty = np.zeros(0, dtype=bool) if flags else None
        return GravityField(np.zeros(0), np.zeros((0, 3)), empty, empty)
    rel_all = pts - cells.origin
    far = np.zeros(n_all, dtype=bool)
    if far_radii is not None:
        far = np.linalg.norm(rel_all, axis=1) > float(far_radii) * cells.radius
    U = np.zeros(n_all)
    g = np.zeros((n_all, 3))
    if far.any():
        from spcwarp.gravity.farfield import evaluate_series

        U[far], g[far] = evaluate_series(cells.series(device), rel_all[far], density=density, device=device)
    near = np.nonzero(~far)[0]
    if len(near):
        U[near], g[near] = _cell_sum(cells, rel_all[near], density, settings, device, threads)
    inside = on = None
    if flags:
        inside, on = cells.point_state(rel_all, device=device)
    return GravityField(U, g, inside, on)


def _cell_sum(
    cells: GravityCellModel,
    rel_points: np.ndarray,
    density: float,
    settings: GravitySettings,
    device: str,
    threads: int | None,
    two_phase: bool | None = None,
    blocked: bool | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The kernel sum at points relative to the cells' origin: (U J/kg, g m/s^2).

    Schedules (same sums): with ``blocked`` (default: from :data:`BLOCKED_MIN_PAIRS` pairs on, q with a
    block size) blocks of B x B cells far from a point enter by their exterior series (float64, matched
    to their 2 x 2 Gauss nodes to ~3e-9) and the rest as below (:func:`_blocked_sum`); otherwise on CUDA
    (or with ``two_phase=True``) the far cells and the near (subdivided) pairs are separate launches
    (:func:`_two_phase_sum`); on the CPU one launch per thread does both (no warps to diverge).
    """
    view = cells.view(device)
    n = len(rel_points)
    rel = wp.array(rel_points.astype(np.float32), dtype=wp.vec3, device=device)
    angle, depth = float(settings.angle), int(settings.max_depth)

    def launch(c0: int, c1: int, blocks: int) -> tuple[np.ndarray, np.ndarray]:
        out_u = wp.zeros(n, dtype=wp.float64, device=device)
        out_w = wp.zeros(n, dtype=wp.vec3d, device=device)
        chunk = -(-(c1 - c0) // blocks)
        wp.launch(
            kern.gravity_sum,
            dim=(blocks, n),
            inputs=[view, rel, c0, c1, chunk, angle, depth],
            outputs=[out_u, out_w],
            device=device,
        )
        return out_u.numpy(), out_w.numpy()

    cuda = wp.get_device(device).is_cuda
    use_blocks = (n * cells.n >= BLOCKED_MIN_PAIRS) if blocked is None else blocked
    if use_blocks and depth > 0 and angle <= 1.0 and cells.blocks(device) is not None:
        nt = 1 if cuda else max(1, min(int(threads or os.cpu_count() or 1), n))
        if nt == 1:
            res = _blocked_sum(cells, rel_points, angle, depth, device, cuda)
        else:  # CPU: the points split over concurrent launches (they release the GIL)
            edges = np.linspace(0, n, nt + 1).astype(int)
            with ThreadPoolExecutor(nt) as ex:
                parts = list(
                    ex.map(
                        lambda k: _blocked_sum(
                            cells, rel_points[edges[k] : edges[k + 1]], angle, depth, device, cuda
                        ),
                        range(nt),
                    )
                )
            res = (
                None
                if any(p is None for p in parts)
                else tuple(np.concatenate(x) for x in zip(*parts, strict=True))
            )
        if res is not None:
            u, w = res
            gr = G * density
            return -0.5 * gr * u, -gr * w
    # the two-phase far loop skips the zero-distance test, valid for angle <= 1 (a far cell's nodes are then
    # at least 0.3 diagonals from the point)
    if (cuda if two_phase is None else two_phase) and depth > 0 and angle <= 1.0:
        u, w = _two_phase_sum(view, rel, n, angle, depth, device, cuda)
    elif cuda:
        blocks = max(1, min(-(-cells.n // 64), -(-(1 << 18) // n)))
        u, w = launch(0, cells.n, blocks)
    else:
        # Warp runs a CPU launch on one thread; launches release the GIL, so split the cells over threads
        nt = max(1, min(int(threads or os.cpu_count() or 1), cells.n // 256 + 1))
        if nt == 1:
            u, w = launch(0, cells.n, 1)
        else:
            edges = np.linspace(0, cells.n, nt + 1).astype(int)
            with ThreadPoolExecutor(nt) as ex:
                parts = list(ex.map(lambda k: launch(edges[k], edges[k + 1], 1), range(nt)))
            u = np.sum([p[0] for p in parts], axis=0)
            w = np.sum([p[1] for p in parts], axis=0)
    gr = G * density
    return -0.5 * gr * u, -gr * w


BLOCK_RATIO = 6.0
"""A block of cells is summed by its series for points at least this many block radii from its centre
(truncation at :data:`BLOCK_DEGREE`: about 6^-11 = 3e-9 of the block's contribution)."""

BLOCK_DEGREE = 10
"""Degree of the blocks' exterior series."""

MAX_BLOCK = 16
"""Largest block edge, cells (a power of two)."""

NEAR_BLOCKS_PER_POINT = 160
"""Initial room for near (point, block) pairs per point (a surface point has ~70 blocks within
:data:`BLOCK_RATIO` radii; more are found by one retry)."""


def block_size(q: int) -> int | None:
    """Edge B of the cell blocks for an ICQ model of size q: the largest power of two <= :data:`MAX_BLOCK`
    dividing q with at least 4 blocks along a face edge; None when that is below 4 (q < 16 or odd q).

    Examples
    --------
    >>> from spcwarp.gravity.cells import block_size
    >>> block_size(512), block_size(64), block_size(32), block_size(12), block_size(8)
    (16, 16, 8, None, None)
    """
    b = MAX_BLOCK
    while b >= 4:
        if q % b == 0 and q // b >= 4:
            return b
        b //= 2
    return None


def _build_blocks(cells: GravityCellModel, device: str) -> tuple | None:
    """The blocked cell model and its :class:`~spcwarp.kernels.gravity.cells.CellBlocks` on ``device``."""
    from spcwarp.gravity.harmonics import _tables, n_coefficients

    q = cells.q
    bsz = block_size(q)
    if bsz is None or cells.n != 6 * q * q:
        return None
    nbq = q // bsz
    f, bj, bi, jj, ii = np.meshgrid(
        np.arange(6), np.arange(nbq), np.arange(nbq), np.arange(bsz), np.arange(bsz), indexing="ij"
    )
    perm = ((f * q + bj * bsz + jj) * q + bi * bsz + ii).reshape(-1)
    blocked = GravityCellModel(cells.v[perm], cells.a[perm], cells.origin, q)
    per = bsz * bsz
    nb = blocked.n // per
    v = blocked.v
    corners = np.stack(
        [v[:, 0], v[:, 0] + v[:, 1], v[:, 0] + v[:, 2], v[:, 0] + v[:, 1] + v[:, 2] + v[:, 3]], 1
    )
    corners = corners.reshape(nb, 4 * per, 3)
    centre = corners.mean(axis=1)
    radius = np.linalg.norm(corners - centre[:, None], axis=2).max(axis=1)
    node, weight = blocked.gauss_nodes()  # (n, 4, 3): nodes inside the patches, within the corners' hull
    node = node.reshape(nb, 4 * per, 3) - centre[:, None]
    weight = weight.reshape(nb, 4 * per, 3)
    charges = np.concatenate([weight, np.einsum("bik,bik->bi", weight, node)[..., None]], axis=2)
    scaled = node / radius[:, None, None]
    deg = BLOCK_DEGREE
    tab = _tables(deg)
    nc = n_coefficients(deg)
    f64 = wp.float64
    d_sect = wp.array(tab.sect, dtype=f64, device=device)
    d_alpha = wp.array(tab.alpha, dtype=f64, device=device)
    d_beta = wp.array(tab.beta, dtype=f64, device=device)
    out_c = wp.zeros((nb, nc), dtype=wp.vec4d, device=device)
    out_s = wp.zeros((nb, nc), dtype=wp.vec4d, device=device)
    wp.launch(
        kern.block_moments_kernel,
        dim=(deg + 1, nb),
        inputs=[
            wp.array(scaled.reshape(-1, 3), dtype=wp.vec3d, device=device),
            wp.array(charges.reshape(-1, 4), dtype=wp.vec4d, device=device),
            4 * per,
            deg,
            d_sect,
            d_alpha,
            d_beta,
            out_c,
            out_s,
        ],
        device=device,
    )
    n_idx, _ = np.tril_indices(deg + 1)
    scale = 1.0 / ((2.0 * n_idx + 1.0)[None, :, None] * radius[:, None, None])
    s = kern.CellBlocks()
    s.centre = wp.array(centre, dtype=wp.vec3d, device=device)
    s.radius = wp.array(radius, dtype=f64, device=device)
    s.C = wp.array(out_c.numpy() * scale, dtype=wp.vec4d, device=device)
    s.S = wp.array(out_s.numpy() * scale, dtype=wp.vec4d, device=device)
    s.degree = deg
    s.cells_per_block = per
    tables = (d_sect, d_alpha, d_beta)
    return blocked, s, tables


def _blocked_sum(
    cells: GravityCellModel, rel_points: np.ndarray, angle: float, depth: int, device: str, cuda: bool
) -> tuple[np.ndarray, np.ndarray] | None:
    """u, w sums with far blocks of cells by their series (three launches per batch of points:
    :func:`~spcwarp.kernels.gravity.cells.block_far_collect`, ``block_near_collect``, ``gravity_near_sum``);
    None when the model has no blocks."""
    built = cells.blocks(device)
    if built is None:
        return None
    blocked, blocks, (d_sect, d_alpha, d_beta) = built
    view = blocked.view(device)
    n = len(rel_points)
    nb = blocks.centre.shape[0]
    pts32 = wp.array(rel_points.astype(np.float32), dtype=wp.vec3, device=device)
    pts64 = wp.array(rel_points, dtype=wp.vec3d, device=device)
    out_u = wp.zeros(n, dtype=wp.float64, device=device)
    out_w = wp.zeros(n, dtype=wp.vec3d, device=device)
    counts = wp.zeros(2, dtype=wp.int32, device=device)
    batch = max(1, min(n, MAX_NEAR_PAIRS // max(NEAR_PAIRS_PER_POINT, NEAR_BLOCKS_PER_POINT)))
    cap_b = NEAR_BLOCKS_PER_POINT * batch
    cap_c = NEAR_PAIRS_PER_POINT * batch
    near_b = wp.empty(cap_b, dtype=wp.vec2i, device=device)
    near_c = wp.empty(cap_c, dtype=wp.vec2i, device=device)
    groups = max(1, -(-nb // 64)) if cuda else 1
    chunk = -(-nb // groups)
    for p0 in range(0, n, batch):
        m = min(batch, n - p0)
        p32, p64 = pts32[p0 : p0 + m], pts64[p0 : p0 + m]
        u, w = out_u[p0 : p0 + m], out_w[p0 : p0 + m]
        while True:
            counts.zero_()
            u.zero_()
            w.zero_()
            wp.launch(
                kern.block_far_collect,
                dim=(groups, m),
                inputs=[blocks, p64, chunk, wp.float64(BLOCK_RATIO), d_sect, d_alpha, d_beta, cap_b],
                outputs=[u, w, counts[0:1], near_b],
                device=device,
            )
            found_b = int(counts.numpy()[0])
            if found_b > cap_b:
                if found_b > MAX_NEAR_PAIRS:
                    return None
                cap_b = found_b
                near_b = wp.empty(cap_b, dtype=wp.vec2i, device=device)
                continue
            if found_b:
                wp.launch(
                    kern.block_near_collect,
                    dim=found_b,
                    inputs=[view, blocks.cells_per_block, p32, near_b, angle, cap_c],
                    outputs=[u, w, counts[1:2], near_c],
                    device=device,
                )
            found_c = int(counts.numpy()[1])
            if found_c > cap_c:
                if found_c > MAX_NEAR_PAIRS:
                    return None
                cap_c = found_c
                near_c = wp.empty(cap_c, dtype=wp.vec2i, device=device)
                continue
            if found_c:
                wp.launch(
                    kern.gravity_near_sum,
                    dim=found_c,
                    inputs=[view, p32, near_c, angle, depth],
                    outputs=[u, w],
                    device=device,
                )
            break
    return out_u.numpy(), out_w.numpy()


NEAR_PAIRS_PER_POINT = 96
"""Initial room for near (subdivided) point-cell pairs per point in the two-phase sum (a surface point
of a smooth model has ~50-70 cells within the angle test; more are found by one retry)."""

CUDA_CELL_CHUNK = 4096
"""Most cells one CUDA thread of the two-phase far sum walks (the block's cell data then stays in cache)."""

BLOCKED_MIN_PAIRS = 2e7
"""Point-cell pairs from which :func:`gravity_field` sums far blocks of cells by their series (when q
has a block size, :func:`block_size`): building the blocks' series once costs about as much as 1e7 pairs."""

MAX_NEAR_PAIRS = 1 << 28
"""Most near pairs held at once (2 GiB of (point, cell) int32 pairs); beyond it the points are batched."""


def _two_phase_sum(
    view: kern.GravityCells, rel: wp.array, n: int, angle: float, depth: int, device: str, cuda: bool
) -> tuple[np.ndarray, np.ndarray]:
    """u, w sums by the two launches of :func:`spcwarp.kernels.gravity.cells.gravity_far_collect` and
    :func:`~spcwarp.kernels.gravity.cells.gravity_near_sum` (points in batches that fit the pair list)."""
    out_u = wp.zeros(n, dtype=wp.float64, device=device)
    out_w = wp.zeros(n, dtype=wp.vec3d, device=device)
    count = wp.zeros(1, dtype=wp.int32, device=device)
    batch = max(1, min(n, MAX_NEAR_PAIRS // NEAR_PAIRS_PER_POINT))
    capacity = min(MAX_NEAR_PAIRS, NEAR_PAIRS_PER_POINT * batch)
    pairs = wp.empty(capacity, dtype=wp.vec2i, device=device)
    for p0 in range(0, n, batch):
        m = min(batch, n - p0)
        pts = rel[p0 : p0 + m]
        u = out_u[p0 : p0 + m]
        w = out_w[p0 : p0 + m]
        # CUDA: blocks of at most CUDA_CELL_CHUNK cells (their 460 KiB stay in L2 while every point's
        # warps pass over them), and at least 2^18 threads in all
        blocks = max(-(-view.n // CUDA_CELL_CHUNK), min(-(-view.n // 64), -(-(1 << 18) // m))) if cuda else 1
        chunk = -(-view.n // blocks)
        while True:
            count.zero_()
            u.zero_()
            w.zero_()
            wp.launch(
                kern.gravity_far_collect,
                dim=(blocks, m),
                inputs=[view, pts, chunk, angle, capacity],
                outputs=[u, w, count, pairs],
                device=device,
            )
            found = int(count.numpy()[0])
            if found <= capacity:
                break
            if found > MAX_NEAR_PAIRS:  # too many near pairs for one list: halve the batch
                return _two_phase_halves(view, rel, n, angle, depth, device, cuda)
            capacity = found
            pairs = wp.empty(capacity, dtype=wp.vec2i, device=device)
        if found:
            wp.launch(
                kern.gravity_near_sum,
                dim=found,
                inputs=[view, pts, pairs, angle, depth],
                outputs=[u, w],
                device=device,
            )
    return out_u.numpy(), out_w.numpy()


def _two_phase_halves(
    view: kern.GravityCells, rel: wp.array, n: int, angle: float, depth: int, device: str, cuda: bool
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_two_phase_sum` of the two halves of the points (a pair list that would not fit)."""
    if n == 1:
        raise SpcwarpError("one point has more near cells than the pair list holds")
    h = n // 2
    a = _two_phase_sum(view, rel[:h], h, angle, depth, device, cuda)
    b = _two_phase_sum(view, rel[h:], n - h, angle, depth, device, cuda)
    return np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1]])


# ---------------------------------------------------------------------------------------------
# float64 numpy reference of the same cell formula


def bilinear_triangulation(model: GravityCellModel | ShapeModel, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of the bilinear patches, each cell refined m x m by Eq. 16 (metres, model frame).

    The exact polyhedron of this mesh (:func:`spcwarp.gravity.polyhedron.polyhedron_field`) tends to the
    bilinear-patch body of :func:`gravity_field` as O(m^-2); it is the oracle of the tests.

    Returns
    -------
    vertices : (12 q^2 m^2 * 3 / ..., 3) float64, metres; faces : (12 q^2 m^2, 3) int64 (outward).
    Vertices are not shared between triangles (3 per face), which the per-face oracle does not need.

    References
    ----------
    Gaskell et al. (2008), Eq. 16 (the bilinear patch of a cell).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.cells import bilinear_triangulation, gravity_field
    >>> from spcwarp.gravity.polyhedron import polyhedron_field
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> vertices, faces = bilinear_triangulation(m, 2)
    >>> vertices.shape, faces.shape  # 6 q^2 cells x 2 m^2 triangles x 3 corners
    ((2304, 3), (768, 3))
    >>> exact = polyhedron_field(vertices, faces, [[3000.0, 0.0, 0.0]], density=2000.0)
    >>> cells = gravity_field(m, [[3000.0, 0.0, 0.0]], density=2000.0, device="cpu")
    >>> round(float(exact.potential[0]), 6), round(float(cells.potential[0]), 6)
    (-0.0821, -0.0821)
    """
    cells = _as_model(model)
    t = np.linspace(0.0, 1.0, m + 1)
    y, x = np.meshgrid(t, t, indexing="ij")  # [jy, ix]
    v = cells.v
    grid = (
        v[:, None, None, 0]
        + v[:, None, None, 1] * x[None, ..., None]
        + v[:, None, None, 2] * y[None, ..., None]
        + v[:, None, None, 3] * (x * y)[None, ..., None]
    ) + cells.origin  # (n, m+1, m+1, 3): [cell, jy, ix]
    p00 = grid[:, :-1, :-1].reshape(-1, 3)
    p10 = grid[:, :-1, 1:].reshape(-1, 3)
    p01 = grid[:, 1:, :-1].reshape(-1, 3)
    p11 = grid[:, 1:, 1:].reshape(-1, 3)
    # outward order follows da = dV/dy x dV/dx: (p00, p01, p11) and (p00, p11, p10)
    tri = np.stack([np.stack([p00, p01, p11], 1), np.stack([p00, p11, p10], 1)], 1).reshape(-1, 3, 3)
    return tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3)


# ---------------------------------------------------------------------------------------------
# rotation and surface products


def spin_vector(period_hours: float, axis: np.ndarray | tuple = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Spin vector omega, rad/s: 2 pi / (period in seconds) along the unit ``axis`` (body frame).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.gravity.cells import spin_vector
    >>> w = spin_vector(12.0, axis=(0.0, 0.0, 2.0))
    >>> bool(np.isclose(w[2], 2 * np.pi / 43200.0)), w[:2].tolist()
    (True, [0.0, 0.0])
    """
    if not (period_hours > 0 and math.isfinite(period_hours)):
        raise SpcwarpError(f"spin period must be positive (hours), got {period_hours}")
    ax = np.asarray(axis, dtype=np.float64).reshape(3)
    nrm = np.linalg.norm(ax)
    if not nrm > 0:
        raise SpcwarpError("spin axis must be a non-zero vector")
    return 2.0 * np.pi / (period_hours * 3600.0) * ax / nrm


def rotational_potential(points: np.ndarray, spin: np.ndarray) -> np.ndarray:
    """(n,) float64, J/kg: -|omega x R|^2 / 2 at ``points`` (n, 3) metres, ``spin`` (3,) rad/s.

    Examples
    --------
    >>> from spcwarp.gravity.cells import rotational_potential
    >>> u = rotational_potential([[1000.0, 0.0, 0.0], [0.0, 2000.0, 0.0]], [0.0, 0.0, 1e-4])
    >>> [round(float(x), 12) for x in u]  # -(omega r)^2 / 2
    [-0.005, -0.02]
    """
    c = np.cross(np.asarray(spin, dtype=np.float64), np.atleast_2d(points))
    return -0.5 * np.einsum("ij,ij->i", c, c)


def centrifugal_acceleration(points: np.ndarray, spin: np.ndarray) -> np.ndarray:
    """(n, 3) float64, m/s^2: -grad of the rotational potential, -omega x (omega x R), away from the axis.

    Examples
    --------
    >>> from spcwarp.gravity.cells import centrifugal_acceleration
    >>> a = centrifugal_acceleration([[1000.0, 0.0, 0.0]], [0.0, 0.0, 1e-4])
    >>> round(float(a[0, 0]), 12)  # omega^2 r, outwards
    1e-05
    """
    w = np.asarray(spin, dtype=np.float64)
    p = np.atleast_2d(points)
    return -np.cross(w, np.cross(w, p))


def _vertex_normals(shape: ShapeModel, index: np.ndarray, n_vertices: int) -> np.ndarray:
    """Outward unit normal per distinct vertex: ICQ normals of ``spcwarp.shape.icq`` where available,
    else the normalised sum of the Eq. 13 area vectors of the cells around the vertex."""
    fn = getattr(shape_module, "vertex_normals", None)
    if fn is not None:
        per_label = np.asarray(fn(shape), dtype=np.float64).reshape(-1, 3)
        out = np.zeros((n_vertices, 3))
        np.add.at(out, index.reshape(-1), per_label)
    else:
        cells = GravityCellModel.from_shape(shape)
        dA = cells.area_vector.reshape(6, shape.q, shape.q, 3)
        out = np.zeros((n_vertices, 3))
        for dj in (0, 1):
            for di in (0, 1):
                ids = index[:, dj : dj + shape.q, di : di + shape.q].reshape(-1)
                np.add.at(out, ids, dA.reshape(-1, 3))
    return out / np.linalg.norm(out, axis=1, keepdims=True)


@dataclass(frozen=True)
class SurfaceGravity:
    """Gravity and rotation on the distinct vertices of a model (SI units, body frame).

    vertices : (n, 3) float64, metres (distinct vertices, 6 q^2 + 2)
    normals : (n, 3) float64, outward unit normals
    gravity_potential : (n,) float64, J/kg, gravitational part (Eq. 15)
    potential : (n,) float64, J/kg, gravitational + rotational (-|omega x R|^2 / 2)
    gravity_acceleration : (n, 3) float64, m/s^2, gravitational part
    acceleration : (n, 3) float64, m/s^2, total (gravity + centrifugal)
    slope : (n,) float64, degrees: angle between the total acceleration and the inward normal
        (0 = level ground, 90 = wall, > 90 = overhang with respect to local "down")
    spin : (3,) float64, rad/s
    """

    vertices: np.ndarray
    normals: np.ndarray
    gravity_potential: np.ndarray
    potential: np.ndarray
    gravity_acceleration: np.ndarray
    acceleration: np.ndarray
    slope: np.ndarray
    spin: np.ndarray


def surface_gravity(
    shape: ShapeModel,
    *,
    density: float,
    spin: np.ndarray | tuple = (0.0, 0.0, 0.0),
    settings: GravitySettings = GravitySettings(),
    device: str | None = None,
    cells: GravityCellModel | None = None,
    threads: int | None = None,
) -> SurfaceGravity:
    """Potential, acceleration and gravity-relative slope at every distinct vertex of ``shape``.

    Parameters
    ----------
    shape : ShapeModel
    density : float, kg/m^3
    spin : (3,) float, rad/s (see :func:`spin_vector`)
    settings : GravitySettings (the vertices lie on the surface: subdivision runs to ``max_depth``)
    device : str or None, Warp device
    cells : GravityCellModel of ``shape`` if already built
    threads : int or None, CPU launches run concurrently (see :func:`gravity_field`)

    Returns
    -------
    SurfaceGravity

    References
    ----------
    Gaskell et al. (2008), Eq. 15 (evaluated on the surface) and Fig. 11-12 (the surface maps).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.cells import spin_vector, surface_gravity
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> s = surface_gravity(m, density=2000.0, spin=spin_vector(12.0), device="cpu")
    >>> s.vertices.shape, s.slope.shape  # every distinct vertex, 6 q^2 + 2
    ((98, 3), (98,))
    >>> round(float(s.slope.max()), 2), bool((s.potential <= s.gravity_potential).all())  # degrees
    (7.17, True)
    """
    w = np.asarray(spin, dtype=np.float64).reshape(3)
    verts, index = shape.distinct_vertices()
    verts = verts * unit_scale(shape.unit)
    normals = _vertex_normals(shape, index, len(verts))
    f = gravity_field(
        cells if cells is not None else shape,
        verts,
        density=density,
        settings=settings,
        device=device,
        threads=threads,
    )
    acc = f.acceleration + centrifugal_acceleration(verts, w)
    pot = f.potential + rotational_potential(verts, w)
    cosang = -np.einsum("ij,ij->i", acc, normals) / np.linalg.norm(acc, axis=1)
    slope = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
    return SurfaceGravity(verts, normals, f.potential, pot, f.acceleration, acc, slope, w)


# ---------------------------------------------------------------------------------------------
# surface products (numbers; the files are written by spcwarp.io.gravityfiles and spcwarp.viz.gravity)


def _lonlat(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = np.linalg.norm(p, axis=1)
    return np.degrees(np.arctan2(p[:, 1], p[:, 0])), np.degrees(np.arcsin(np.clip(p[:, 2] / r, -1, 1)))


def surface_lonlat(surface: SurfaceGravity) -> tuple[np.ndarray, np.ndarray]:
    """Longitude and latitude of the vertex directions seen from the body centre (mean of the vertices).

    The coordinates of the surface maps (Gaskell et al. 2008 Fig. 11-12) and of ``vertices.csv``.

    Parameters
    ----------
    surface : SurfaceGravity

    Returns
    -------
    lon, lat : (n,) float64, degrees; lon in (-180, 180], lat in [-90, 90]

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.cells import surface_gravity, surface_lonlat
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> lon, lat = surface_lonlat(surface_gravity(m, density=2000.0, device="cpu"))
    >>> lon.shape, float(lat.max()), float(lat.min())  # face 1 and face 6 centres are the poles
    ((98,), 90.0, -90.0)
    """
    return _lonlat(surface.vertices - surface.vertices.mean(axis=0))


def surface_summary(surface: SurfaceGravity) -> dict:
    """Min / mean / max of the surface products (potential J/kg, slope degrees, |g| m/s^2), JSON-ready.

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.cells import surface_gravity, surface_summary
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> summary = surface_summary(surface_gravity(m, density=2000.0, device="cpu"))
    >>> summary["vertices"], sorted(summary["slope_deg"])
    (98, ['max', 'mean', 'min'])
    """

    def stats(a: np.ndarray) -> dict:
        return {"min": float(a.min()), "mean": float(a.mean()), "max": float(a.max())}

    return {
        "vertices": int(len(surface.vertices)),
        "spin_rad_per_s": surface.spin.tolist(),
        "potential_J_per_kg": stats(surface.potential),
        "gravity_potential_J_per_kg": stats(surface.gravity_potential),
        "acceleration_m_per_s2": stats(np.linalg.norm(surface.acceleration, axis=1)),
        "slope_deg": stats(surface.slope),
    }
