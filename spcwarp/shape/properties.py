"""Physical properties of shape models (docs/method.md section 8, Eq. 13-14): area, volume, centre of mass, inertia.

Formulation (one for ICQ models and triangle meshes): exact polyhedron integrals. Every triangle
(a, b, c) of the closed surface spans with the origin a signed tetrahedron of volume
v = a . (b x c) / 6, first moment v (a + b + c) / 4 and second moment
v / 20 (a a^T + b b^T + c c^T + s s^T), s = a + b + c; their sums are the exact volume, first and second
moments of the solid polyhedron (any origin). An ICQ cell is integrated as its two triangles
(p0, p1, p2), (p0, p2, p3), the split of ``ShapeModel.triangles()``, so the ICQ results equal the
triangle-mesh integrals of ``model.to_trimesh()``. Surface area is the sum of triangle areas. ICQ
cells use the seam-deduplicated vertices (``ShapeModel.distinct_vertices``: the mean of the labels that
share a cube point), so the surface is closed even where a published model's seams differ slightly.

The SPEC's cell quantities, area vector dA (Eq. 13) and solid angle dOmega = Vbar . dA / |Vbar|^3
(Eq. 14), are computed too (:func:`cell_geometry`); ``cell_area`` = sum |dA| and
``cell_volume`` = sum Vbar . dA / 3 = sum dOmega |Vbar|^3 / 3 (the cone formulation) are reported next to
the exact numbers; they differ from them by O(cell size^2).

Homogeneous body of unit density; the inertia tensor is given per unit mass about the centre of mass,
I/M = (tr(S_c) 1 - S_c) / V with S_c the second moment about the centre of mass (multiply by the mass
for kg m^2). All sums are float64: on the device (Warp, :func:`properties`) each thread sums a
grid-stride subset of cells and the host adds the per-thread rows; :func:`spcwarp.shape.reference.properties_reference` is the
float64 numpy evaluation of the same formula.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.shapemodel import ShapeModel, unit_scale

_PARTIAL_ROWS = 16384
"""Upper bound on threads of the property reduction (rows of float64 partial sums)."""


@dataclass(frozen=True)
class Properties:
    """Mass properties of a homogeneous closed body.

    Attributes
    ----------
    unit : str, length unit of every field (``"m"`` or ``"km"``)
    volume : float, unit^3
    area : float, surface area (sum of triangle areas), unit^2
    center_of_mass : (3,) float64, unit
    inertia_per_mass : (3, 3) float64, inertia tensor per unit mass about the centre of mass, unit^2
    principal_moments_per_mass : (3,) float64, eigenvalues of ``inertia_per_mass``, ascending, unit^2
    principal_axes : (3, 3) float64, columns are the unit principal axes (same order), right-handed,
        each column's largest component positive (the third follows from handedness)
    cell_area : float or None, sum of |dA| (Eq. 13) over ICQ cells, unit^2; None for triangle meshes
    cell_volume : float or None, sum of Vbar . dA / 3 over ICQ cells (Eq. 14 cones), unit^3

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.shape.properties import properties
    >>> p = properties(ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km"), device="cpu")
    >>> p.unit, round(p.volume, 6), round(p.in_unit("m").volume / 1e9, 6)
    ('km', 1.828455, 1.828455)
    >>> sorted(p.to_dict())[:4]
    ['area', 'cell_area', 'cell_volume', 'center_of_mass']
    """

    unit: str
    volume: float
    area: float
    center_of_mass: np.ndarray
    inertia_per_mass: np.ndarray
    principal_moments_per_mass: np.ndarray
    principal_axes: np.ndarray
    cell_area: float | None = field(default=None)
    cell_volume: float | None = field(default=None)

    def to_dict(self) -> dict:
        """Plain-Python dictionary (lists for arrays), for JSON."""
        return {
            "unit": self.unit,
            "volume": self.volume,
            "area": self.area,
            "center_of_mass": [float(x) for x in self.center_of_mass],
            "principal_moments_per_mass": [float(x) for x in self.principal_moments_per_mass],
            "principal_axes": self.principal_axes.T.tolist(),
            "inertia_per_mass": self.inertia_per_mass.tolist(),
            "cell_area": self.cell_area,
            "cell_volume": self.cell_volume,
        }

    def in_unit(self, unit: str) -> Properties:
        """The same properties expressed in ``unit``."""
        s = unit_scale(self.unit) / unit_scale(unit)
        return Properties(
            unit,
            self.volume * s**3,
            self.area * s**2,
            self.center_of_mass * s,
            self.inertia_per_mass * s**2,
            self.principal_moments_per_mass * s**2,
            self.principal_axes,
            None if self.cell_area is None else self.cell_area * s**2,
            None if self.cell_volume is None else self.cell_volume * s**3,
        )


def properties_from_sums(sums: np.ndarray, *, unit: str) -> Properties:
    """Assemble :class:`Properties` from the summed integrals.

    Parameters
    ----------
    sums : (11,) or (13,) float64
        volume, first moment (3), second moment about the origin xx yy zz xy xz yz (6), area
        [, cell area, cell cone volume]
    unit : str

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.shape.properties import properties_from_sums
    >>> s = np.zeros(11)
    >>> s[0], s[4:7], s[10] = 8.0, 8.0 / 3.0, 24.0  # the cube [-1, 1]^3: volume, second moments, area
    >>> p = properties_from_sums(s, unit="m")
    >>> p.volume, p.area, np.round(p.principal_moments_per_mass, 12).tolist()  # (b^2 + c^2) / 3 = 2/3
    (8.0, 24.0, [0.666666666667, 0.666666666667, 0.666666666667])
    """
    s = np.asarray(sums, dtype=np.float64)
    vol = float(s[0])
    if not vol > 0:
        raise SpcwarpError(
            f"the surface encloses a non-positive volume ({vol:.6g}): not closed, or facing inward"
        )
    com = s[1:4] / vol
    xx, yy, zz, xy, xz, yz = s[4:10]
    second = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    sc = second - vol * np.outer(com, com)
    inertia = (np.trace(sc) * np.eye(3) - sc) / vol
    w, axes = np.linalg.eigh(inertia)
    for k in range(3):
        if axes[np.argmax(np.abs(axes[:, k])), k] < 0:
            axes[:, k] = -axes[:, k]
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    cell_area = float(s[11]) if s.size > 11 else None
    cell_volume = float(s[12]) if s.size > 12 else None
    return Properties(unit, vol, float(s[10]), com, inertia, w, axes, cell_area, cell_volume)


def triangle_sums(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Float64 sums of the signed-tetrahedron integrals over triangles: (11,) as in :func:`properties_from_sums`.

    Parameters
    ----------
    vertices : (n, 3) float
    triangles : (m, 3) int, outward (right-hand) order

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.shape.properties import triangle_sums
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    >>> t = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> s = triangle_sums(v, t)
    >>> s.shape, round(float(s[0]), 12), np.round(s[1:4] / s[0], 12).tolist()  # volume 1/6, centroid
    ((11,), 0.166666666667, [0.25, 0.25, 0.25])
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    cr = np.cross(b, c)
    vol = np.einsum("ij,ij->i", a, cr) / 6.0
    s = a + b + c
    first = (vol[:, None] * s).sum(axis=0) / 4.0
    w = vol / 20.0

    def sec(i: int, j: int) -> float:
        return float(
            np.sum(w * (a[:, i] * a[:, j] + b[:, i] * b[:, j] + c[:, i] * c[:, j] + s[:, i] * s[:, j]))
        )

    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    return np.array(
        [vol.sum(), *first, sec(0, 0), sec(1, 1), sec(2, 2), sec(0, 1), sec(0, 2), sec(1, 2), area]
    )


def mesh_properties(vertices: np.ndarray, triangles: np.ndarray, *, unit: str = "m") -> Properties:
    """Exact properties of a closed, outward triangle mesh (float64 numpy).

    Parameters
    ----------
    vertices : (n, 3) float, in ``unit``
    triangles : (m, 3) int
    unit : str, the unit of ``vertices`` (results are in the same unit)

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.shape.properties import mesh_properties
    >>> mesh = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km").to_mesh(unit="km")
    >>> p = mesh_properties(mesh.vertices, mesh.triangles, unit="km")
    >>> round(p.volume, 6), p.cell_area is None  # no ICQ cells for a triangle mesh
    (1.828455, True)
    """
    unit_scale(unit)
    return properties_from_sums(triangle_sums(vertices, triangles), unit=unit)


def _device_inputs(model: ShapeModel, device: str):
    import warp as wp

    verts, _ = model.distinct_vertices()
    wv = wp.array(verts, dtype=wp.vec3d, device=device)
    wq = wp.array(model.quads().astype(np.int32), dtype=wp.vec4i, device=device)
    return wv, wq


def property_sums(vertices, quads, *, rows: int | None = None) -> np.ndarray:
    """Launch the property reduction on device arrays and return the (13,) float64 sums.

    Parameters
    ----------
    vertices : wp.array of vec3d, distinct vertices
    quads : wp.array of vec4i, cells (right-hand order)
    rows : int, threads / partial-sum rows (default min(cells, 16384))

    Examples
    --------
    >>> import numpy as np
    >>> import warp as wp
    >>> from spcwarp.core.runtime import init
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.shape.properties import property_sums
    >>> init()
    >>> m = ShapeModel.from_cube(2, 1.0)
    >>> vertices = wp.array(m.distinct_vertices()[0], dtype=wp.vec3d, device="cpu")
    >>> quads = wp.array(m.quads().astype(np.int32), dtype=wp.vec4i, device="cpu")
    >>> s = property_sums(vertices, quads, rows=4)
    >>> s.shape, round(float(s[0]), 12), round(float(s[10]), 12)  # volume and area of [-1, 1]^3
    ((13,), 8.0, 24.0)
    """
    import warp as wp

    from spcwarp.kernels.shape.properties import N_SUMS, properties_partials_kernel

    m = quads.shape[0]
    rows = int(rows or min(m, _PARTIAL_ROWS))
    out = wp.empty((rows, N_SUMS), dtype=wp.float64, device=quads.device)
    wp.launch(properties_partials_kernel, dim=rows, inputs=[vertices, quads, out], device=quads.device)
    return out.numpy().sum(axis=0)


def properties(model: ShapeModel, *, device: str | None = None) -> Properties:
    """Area, volume, centre of mass and inertia of an ICQ model, summed over its 6 q^2 cells by a Warp kernel.

    Parameters
    ----------
    model : ShapeModel (lengths in ``model.unit``; results in the same unit)
    device : Warp device name; default Warp's default device

    Returns
    -------
    Properties (with ``cell_area`` and ``cell_volume`` of Eq. 13-14)

    Notes
    -----
    float64 throughout (inputs, per-cell terms, per-thread and final sums).

    References
    ----------
    Gaskell et al. (2008), Eq. 13-14 (``cell_area`` and ``cell_volume``).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.shape.properties import properties
    >>> p = properties(ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km"), device="cpu")
    >>> round(p.volume, 6), round(p.area, 6), round(p.cell_volume, 6)  # km^3, km^2 (true: 2.010619)
    (1.828455, 7.583434, 1.828455)
    >>> np.round(p.principal_moments_per_mass, 6).tolist()  # km^2, ascending
    [0.19235, 0.248489, 0.297833]
    """
    from spcwarp.core.runtime import init, resolve_device

    init()
    device = resolve_device(device)
    wv, wq = _device_inputs(model, device)
    return properties_from_sums(property_sums(wv, wq), unit=model.unit)


def cell_geometry(
    model: ShapeModel, *, device: str | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-cell area vectors (Eq. 13), solid angles (Eq. 14) and mean corners, by a Warp kernel (float64).

    Same result as :func:`cell_geometry_reference`: ``(area_vectors (6q^2, 3), solid_angles (6q^2,),
    centers (6q^2, 3))`` float64 numpy arrays, cells in ``model.quads()`` order.

    References
    ----------
    Gaskell et al. (2008), Eq. 13 (dA) and Eq. 14 (dOmega).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.shape.properties import cell_geometry
    >>> dA, dOmega, centers = cell_geometry(ShapeModel.from_cube(2, 1.0), device="cpu")
    >>> dA.shape, dA[0].tolist(), bool(np.allclose(dA.sum(axis=0), 0.0))  # outward; a closed surface
    ((24, 3), [0.0, 0.0, 1.0], True)
    >>> bool((dOmega > 0).all())  # every cell seen from the centre from outside
    True
    """
    import warp as wp

    from spcwarp.core.runtime import init, resolve_device
    from spcwarp.kernels.shape.properties import cell_geometry_kernel

    init()
    device = resolve_device(device)
    wv, wq = _device_inputs(model, device)
    m = wq.shape[0]
    da = wp.empty(m, dtype=wp.vec3d, device=device)
    om = wp.empty(m, dtype=wp.float64, device=device)
    vb = wp.empty(m, dtype=wp.vec3d, device=device)
    wp.launch(cell_geometry_kernel, dim=m, inputs=[wv, wq, da, om, vb], device=device)
    return da.numpy(), om.numpy(), vb.numpy()
