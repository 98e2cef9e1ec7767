"""Float64 numpy references of the shape stage: mesh import by ray casting and the properties sums (Eq. 13-14).

The production code never calls these; tests check the Warp kernels against them and benchmarks time them as baselines.
"""

from __future__ import annotations

import numpy as np

from spcwarp.core.shapemodel import ShapeModel, unit_scale
from spcwarp.shape.icq import ImportReport, _import_finish, _import_setup
from spcwarp.shape.properties import Properties, properties_from_sums, triangle_sums


def import_mesh_reference(
    mesh, q: int, *, unit: str, center=None, return_report: bool = False
) -> ShapeModel | tuple[ShapeModel, ImportReport]:
    """Float64 numpy reference of :func:`import_mesh`: every ray against every triangle (Moller-Trumbore).

    Same arguments and result; cost O(rays x triangles), so meant for small q and small meshes.

    Examples
    --------
    >>> import numpy as np
    >>> import trimesh
    >>> from spcwarp.shape.icq import import_mesh
    >>> from spcwarp.shape.reference import import_mesh_reference
    >>> sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    >>> ref = import_mesh_reference(sphere, 4, unit="km")
    >>> bool(np.allclose(ref.vectors, import_mesh(sphere, 4, unit="km", device="cpu").vectors, atol=1e-6))
    True
    """
    unit_scale(unit)
    q, rel, faces, center, dirs, index = _import_setup(mesh, q, center)
    a = rel[faces[:, 0]]
    e1 = rel[faces[:, 1]] - a
    e2 = rel[faces[:, 2]] - a
    n = dirs.shape[0]
    r_out = np.full(n, -1.0)
    r_in = np.full(n, -1.0)
    chunk = max(1, 4_000_000 // max(1, faces.shape[0]))
    eps = 1e-12
    for s in range(0, n, chunk):
        d = dirs[s : s + chunk]  # (m, 3)
        p = np.cross(d[:, None, :], e2[None])  # (m, T, 3)
        det = np.einsum("tk,mtk->mt", e1, p)
        ok = np.abs(det) > 1e-300
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = -a  # origin - a
        u = np.einsum("tk,mtk->mt", tv, p) * inv
        qv = np.cross(tv, e1)  # (T, 3)
        v = np.einsum("mk,tk->mt", d, qv) * inv
        t = np.einsum("tk,tk->t", e2, qv)[None, :] * inv
        hit = ok & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & (t > 0)
        tt = np.where(hit, t, -1.0)
        r_out[s : s + chunk] = tt.max(axis=1)
        r_in[s : s + chunk] = np.where(hit, t, np.inf).min(axis=1)
    r_in[~np.isfinite(r_in)] = -1.0
    scale = float(np.linalg.norm(rel, axis=1).max())
    return _import_finish(q, r_out, r_in, dirs, index, center, unit, 1e-5 * scale, return_report)


def cell_geometry_reference(model: ShapeModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Float64 numpy per-cell area vectors (Eq. 13), solid angles (Eq. 14) and mean corners.

    Returns
    -------
    area_vectors : (6 q^2, 3) float64, unit^2, outward, cells in ``quads()`` order
    solid_angles : (6 q^2,) float64, steradians (negative where the radius crosses the surface again)
    centers : (6 q^2, 3) float64, Vbar, unit

    References
    ----------
    Gaskell et al. (2008), Eq. 13-14.

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.shape.reference import cell_geometry_reference
    >>> dA, dOmega, centers = cell_geometry_reference(ShapeModel.from_cube(2, 1.0))
    >>> dA[0].tolist(), round(float(dOmega[0]), 12), centers[0].tolist()  # a quarter of face 1 (z = +1)
    ([0.0, 0.0, 1.0], 0.544331053952, [-0.5, 0.5, 1.0])
    """
    verts, _ = model.distinct_vertices()
    p = verts[model.quads()]
    da = 0.5 * np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    vbar = p.mean(axis=1)
    r = np.linalg.norm(vbar, axis=1)
    om = np.where(r > 0, np.einsum("ij,ij->i", vbar, da) / np.where(r > 0, r, 1.0) ** 3, 0.0)
    return da, om, vbar


def properties_reference(model: ShapeModel) -> Properties:
    """Float64 numpy reference of :func:`properties` (same formula, no Warp).

    References
    ----------
    Gaskell et al. (2008), Eq. 13-14 (``cell_area`` and ``cell_volume``).

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.shape.reference import properties_reference
    >>> p = properties_reference(ShapeModel.from_cube(2, 1.0, unit="km"))
    >>> [round(x, 12) for x in (p.volume, p.area, p.cell_area, p.cell_volume)]  # km^3, km^2
    [8.0, 24.0, 24.0, 8.0]
    """
    verts, _ = model.distinct_vertices()
    sums = triangle_sums(verts, model.triangles())
    da, _, vbar = cell_geometry_reference(model)
    cell = [np.linalg.norm(da, axis=1).sum(), np.einsum("ij,ij->i", vbar, da).sum() / 3.0]
    return properties_from_sums(np.concatenate([sums, cell]), unit=model.unit)
