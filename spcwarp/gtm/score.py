"""A GTM against the true body of a synthetic scene: radial errors, volume and seams.

The radial error of an ICQ vector v is ``|v| - r_true(v / |v|)``, with r_true the distance from the
body-frame origin to the OUTERMOST crossing of the truth mesh along the vector's direction (the ICQ
model is a radial function, so the outer surface is what it can represent; :func:`import_mesh`
resamples the same way). The volume is compared with the truth resampled on the same ICQ grid, so
that the resampling loss of a finite q is not counted against the GTM; seams are counted as distinct
vectors (6 q^2 + 2 when the faces agree).

A GTM from a project lives in the project's body frame, whose origin, orientation and scale are a
gauge the camera priors fix only to their own accuracy; scores of such a GTM first apply the
similarity ``x_true = s R x + t`` that :func:`spcwarp.project.score.score_solution` fits between
the estimated and the true landmarks (``spcwarp gtm score --work``). Host code; the ray casts run
in one Warp launch (float32 relative to the truth's BVH origin, about 1e-5 m at 100 m), the sums in
float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.shapemodel import ShapeModel, distinct_index

GRAZING_COS = 0.3
"""|cos| between a vector's direction and the surface normal below which the radial line grazes the
surface (more than 72.5 deg): there a height error e becomes a radial error e / cos. On a rubble pile
with boulders scored at q = 64, GTMs built from maps cast on the truth mesh itself (1 m maps) have a
radial RMS of 0.25 m, three quarters of its square sum from the 2.8 % of grazing directions."""


@dataclass(frozen=True)
class GTMScore:
    """Scores of a GTM against a truth mesh (all lengths in metres).

    Attributes
    ----------
    q : int
    vectors_distinct : int, distinct vectors of the model (after rounding to 1e-9 of its radius)
    vectors_expected : int, 6 q^2 + 2
    radial_rms_m, radial_mean_m : float, RMS and mean of the radial errors of the distinct vectors
        (positive: the GTM lies outside the truth)
    radial_abs_p50_m, radial_abs_p90_m, radial_abs_p99_m, radial_max_abs_m : float, quantiles and
        largest absolute radial error
    radial_rms_over_scale : float or None, radial RMS over the L-map scale (None: no scale given)
    volume_m3 : float, volume of the GTM (after the similarity)
    truth_volume_m3 : float, volume of the truth resampled at the same q (same origin)
    volume_rel_error : float, volume_m3 / truth_volume_m3 - 1
    normal_rms_m : float, RMS of the radial errors times |cos| of the angle between the vector's
        direction and the truth's outward normal there (the normals of the truth resampled at q):
        about the distance to the surface, which the radial error overstates by 1 / cos where the
        radial line grazes the surface
    grazing_fraction : float, fraction of the vectors whose direction makes more than
        acos(GRAZING_COS) with the truth's normal
    radial_rms_m_not_grazing : float or None, radial RMS over the other vectors
    missed : int, directions along which no truth surface was found (left out of the statistics)
    errors_m : (6 q^2 + 2,) float64, the radial error of every distinct vector (NaN where missed)
    cos_normal : (6 q^2 + 2,) float64, |cos| between each direction and the truth's normal
    """

    q: int
    vectors_distinct: int
    vectors_expected: int
    radial_rms_m: float
    radial_mean_m: float
    radial_abs_p50_m: float
    radial_abs_p90_m: float
    radial_abs_p99_m: float
    radial_max_abs_m: float
    radial_rms_over_scale: float | None
    volume_m3: float
    truth_volume_m3: float
    volume_rel_error: float
    normal_rms_m: float
    grazing_fraction: float
    radial_rms_m_not_grazing: float | None
    missed: int
    errors_m: np.ndarray
    cos_normal: np.ndarray

    @property
    def seams_ok(self) -> bool:
        """True when the model has exactly 6 q^2 + 2 distinct vectors."""
        return self.vectors_distinct == self.vectors_expected

    def to_dict(self) -> dict:
        """JSON-ready scores (without the per-vector errors)."""
        out = {k: v for k, v in vars(self).items() if k not in ("errors_m", "cos_normal")}
        out["seams_ok"] = self.seams_ok
        return out


def outer_radii(truth: TriangleMesh, directions: np.ndarray, *, device: str | None = None) -> np.ndarray:
    """Distance from the origin to the outermost crossing of ``truth`` along each direction.

    Rays start outside the body at twice its largest vertex radius and run inward; the first hit is
    the outermost crossing.

    Parameters
    ----------
    truth : TriangleMesh, closed, metres
    directions : (n, 3) float, unit vectors from the origin
    device : Warp device, keyword-only

    Returns
    -------
    (n,) float64, metres; NaN where the line misses the mesh

    Examples
    --------
    >>> import numpy as np, trimesh
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.gtm.score import outer_radii
    >>> box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    >>> r = outer_radii(TriangleMesh(box.vertices, box.faces), np.eye(3), device="cpu")
    >>> np.round(r, 5).tolist()
    [1.0, 1.0, 1.0]
    """
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    far = 2.0 * float(np.linalg.norm(truth.vertices, axis=1).max())
    bvh = truth.bvh(device, origin=np.zeros(3))
    t = bvh.ray_distances(far * d, -d, max_distance=2.0 * far)
    return np.where(np.isfinite(t), far - t, np.nan)


def score_gtm(
    model: ShapeModel,
    truth: TriangleMesh,
    *,
    similarity: tuple[float, np.ndarray, np.ndarray] | None = None,
    scale: float | None = None,
    device: str | None = None,
) -> GTMScore:
    """Radial errors, volume and seam count of a GTM against a truth mesh.

    Parameters
    ----------
    model : ShapeModel (any unit; scored in metres)
    truth : TriangleMesh of the true body, metres, in the true body frame
    similarity : (s, R (3, 3), t (3,) metres), keyword-only; applied to the model first,
        ``x_true = s R x + t`` (the gauge of a project's solution); default none
    scale : float, metres, keyword-only; the L-map scale, for ``radial_rms_over_scale``
    device : Warp device, keyword-only

    Returns
    -------
    GTMScore

    References
    ----------
    Gaskell et al. (2008), Eq. 12 (the GTM built from the L-maps).

    Examples
    --------
    The truth resampled on the ICQ grid scores zero against itself:

    >>> import numpy as np, trimesh
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.gtm.score import score_gtm
    >>> from spcwarp.shape.icq import import_mesh
    >>> ball = trimesh.creation.icosphere(subdivisions=3, radius=50.0)
    >>> gtm = import_mesh(ball, 8, unit="m", center=np.zeros(3), device="cpu")
    >>> sc = score_gtm(gtm, TriangleMesh(ball.vertices, ball.faces), scale=1.0, device="cpu")
    >>> bool(sc.radial_rms_m < 1e-3), abs(sc.volume_rel_error) < 1e-6, sc.seams_ok
    (True, True, True)
    """
    from spcwarp.shape.icq import import_mesh, vertex_normals

    m = model.in_unit("m")
    q = m.q
    v, _ = m.distinct_vertices()
    expected = 6 * q * q + 2
    radius = float(np.linalg.norm(v, axis=1).max())
    distinct = len(np.unique(np.round(m.vectors.reshape(-1, 3) / (1e-9 * max(radius, 1e-300))), axis=0))
    s, rot, t = (1.0, np.eye(3), np.zeros(3)) if similarity is None else similarity
    rot = np.asarray(rot, dtype=np.float64).reshape(3, 3)
    t = np.asarray(t, dtype=np.float64).reshape(3)
    if not (np.isfinite(s) and s > 0):
        raise SpcwarpError(f"score_gtm: similarity scale must be positive, got {s!r}")
    w = float(s) * v @ rot.T + t
    r = np.linalg.norm(w, axis=1)
    rt = outer_radii(truth, w / r[:, None], device=device)
    err = r - rt
    ok = np.isfinite(err)
    if not ok.any():
        raise SpcwarpError("score_gtm: no GTM direction meets the truth mesh (different frames?)")
    e = err[ok]
    a = np.abs(e)
    rms = float(np.sqrt(np.mean(e**2)))
    truth_q = import_mesh(truth.to_trimesh(), q, unit="m", center=np.zeros(3), device=device)
    vol = float(m.to_mesh().volume()) * float(s) ** 3
    vol_t = float(truth_q.to_mesh().volume())
    # the truth's normals on the same grid, at the same directions as the vectors after the
    # similarity (nearly the ICQ directions: the gauge is small); index of each distinct vector
    index, _ = distinct_index(q)
    _, first = np.unique(index.reshape(-1), return_index=True)
    normals = vertex_normals(truth_q).reshape(-1, 3)[first]
    cos = np.abs(np.sum(normals * (w / r[:, None]), axis=1))
    graze = cos < GRAZING_COS
    keep = ok & ~graze
    return GTMScore(
        q=q,
        vectors_distinct=int(distinct),
        vectors_expected=expected,
        radial_rms_m=rms,
        radial_mean_m=float(np.mean(e)),
        radial_abs_p50_m=float(np.percentile(a, 50)),
        radial_abs_p90_m=float(np.percentile(a, 90)),
        radial_abs_p99_m=float(np.percentile(a, 99)),
        radial_max_abs_m=float(a.max()),
        radial_rms_over_scale=None if scale is None else rms / float(scale),
        volume_m3=vol,
        truth_volume_m3=vol_t,
        volume_rel_error=vol / vol_t - 1.0,
        normal_rms_m=float(np.sqrt(np.mean((e * cos[ok]) ** 2))),
        grazing_fraction=float(graze[ok].mean()),
        radial_rms_m_not_grazing=float(np.sqrt(np.mean(err[keep] ** 2))) if keep.any() else None,
        missed=int((~ok).sum()),
        errors_m=err,
        cos_normal=cos,
    )
