"""The working shape of an SPC project: the starting shape refined, then draped over the solved maps.

Each round of ``spcwarp project iterate`` moves the maps (landmark solution) and re-solves their
heights; the working shape follows them so that the next round's constraint heights, occlusion and
shadows come from the current solution, never from truth. A vertex that lies inside map footprints
moves along each map's ``u3`` to that map's surface, weighted by a tent that falls to zero at the map
edge, and averaged over the maps; vertices outside every map keep their place. The global
topography model built from all maps (Eq. 12) is a later product; this is the working shape only.
Host code, float64.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import TriangleMesh
from spcwarp.geometry.overlap import bilinear


def refine_mesh(mesh: TriangleMesh, max_edge: float, *, max_triangles: int = 2_000_000) -> TriangleMesh:
    """Subdivide triangles until every edge is at most ``max_edge`` metres (trimesh midpoint split).

    A starting shape may be as coarse as a two-triangle plane; draping needs vertices at about the
    map scale.

    Parameters
    ----------
    mesh : TriangleMesh
    max_edge : float, metres
    max_triangles : int, keyword-only; refuse (SpcwarpError) beyond this many triangles

    Returns
    -------
    TriangleMesh (per-vertex albedo dropped: the working shape carries none)

    Examples
    --------
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.project.drape import refine_mesh
    >>> plane = TriangleMesh([[-8, -8, 0], [8, -8, 0], [8, 8, 0], [-8, 8, 0]], [[0, 1, 2], [0, 2, 3]])
    >>> fine = refine_mesh(plane, 2.0)
    >>> fine.n_triangles >= 128, bool(abs(fine.vertices[:, 2]).max() == 0.0)
    (True, True)
    """
    import trimesh

    if not max_edge > 0:
        raise SpcwarpError(f"refine_mesh: max_edge must be positive, got {max_edge!r}")
    edges = mesh.vertices[mesh.triangles[:, [1, 2, 0]]] - mesh.vertices[mesh.triangles]
    longest = float(np.linalg.norm(edges, axis=2).max())
    estimate = mesh.n_triangles * max(1.0, (longest / max_edge) ** 2)
    if estimate > max_triangles:
        raise SpcwarpError(
            f"refining the starting shape to {max_edge:g} m edges would make about {estimate:.3g} "
            f"triangles (at most {max_triangles}); use a finer starting shape or a coarser --scale"
        )
    if longest <= max_edge:
        return TriangleMesh(mesh.vertices, mesh.triangles)
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.triangles, max_edge=max_edge, max_iter=20)
    return TriangleMesh(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int32))


def drape_shape(shape: TriangleMesh, lmaps: Sequence[LMap], *, only_valid: bool = True) -> TriangleMesh:
    """Move the vertices of ``shape`` onto the surfaces of the maps that cover them.

    Parameters
    ----------
    shape : TriangleMesh, the working shape (refined to about the map scale: :func:`refine_mesh`)
    lmaps : the solved maps (centre, axes, scale, heights, valid)
    only_valid : bool, keyword-only; use only the solved pixels of each map (default)

    Returns
    -------
    TriangleMesh with the same triangles

    Examples
    --------
    A flat 2 m map above a flat shape pulls the covered vertices up to it:

    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.project.drape import drape_shape, refine_mesh
    >>> plane = refine_mesh(TriangleMesh([[-20, -20, 0], [20, -20, 0], [20, 20, 0], [-20, 20, 0]],
    ...                                  [[0, 1, 2], [0, 2, 3]]), 2.0)
    >>> lm = LMap([0.0, 0.0, 0.0], np.eye(3), 1.0, 8, heights=np.full((17, 17), 2.0))
    >>> z = drape_shape(plane, [lm]).vertices[:, 2]
    >>> float(z.max()), float(z.min())
    (2.0, 0.0)
    """
    v = shape.vertices
    shift = np.zeros_like(v)
    weight = np.zeros(len(v))
    for lm in lmaps:
        q = lm.half_size
        rel = v - lm.center
        # in the map's plane: the map's centre need not lie on the surface (its heights are relative)
        reach = (q + 1) * lm.scale
        near = (np.abs(rel @ lm.u1) < reach) & (np.abs(rel @ lm.u2) < reach)
        if not near.any():
            continue
        r = rel[near]
        x1 = r @ lm.u1 / lm.scale
        x2 = r @ lm.u2 / lm.scale
        ok = lm.valid if only_valid else np.ones_like(lm.valid)
        h, good = bilinear(lm.heights, ok, x1 + q, x2 + q)
        # a vertex on the far side of a closed body is not under this map
        up = r @ lm.u3
        good &= np.abs(up - h) < 0.5 * q * lm.scale
        if not good.any():
            continue
        w = np.clip(1.0 - np.maximum(np.abs(x1), np.abs(x2)) / (q + 1), 0.0, None) * good
        idx = np.nonzero(near)[0]
        shift[idx] += (w * (h - up))[:, None] * lm.u3
        weight[idx] += w
    moved = v.copy()
    has = weight > 0
    moved[has] += shift[has] / weight[has, None]
    return TriangleMesh(moved, shape.triangles)
