"""Truth for an L-map from a scene's truth mesh, and the map's errors against it.

Truth heights and albedo at each map pixel come from rays cast along -u3 onto the truth mesh (from
``V + x + H u3``), averaged over an ``n x n`` sub-grid of the pixel's square where the truth mesh is
finer than the map scale (``n = ceil(s / e)``, ``e`` the mean edge length of the truth triangles near
the map, capped at ``max_subsamples``); albedo is the per-vertex albedo interpolated barycentrically
at each hit, averaged likewise.

Scores (geometry estimation, a later stage, owns the absolute position and orientation of a map):

- heights: the error ``h - h_truth`` over the pixels valid in both, minus its least-squares plane
  ``c0 + c1 x1 + c2 x2`` (float64), RMS in metres and in units of the map scale s (GSD);
- albedo: both normalised to mean 1 over those pixels, RMS of the difference (a fraction, 0.03 = 3 %);
- valid fraction: the fraction of map pixels valid in the map and hit in the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import MeshBVH
from spcwarp.kernels.lmap import truth as ktruth
from spcwarp.lmap.grid import shape_bvh


@dataclass(frozen=True)
class TruthMap:
    """Truth on an L-map grid.

    Attributes
    ----------
    heights : (N, N) float64, metres along u3 above the plane through the map's V (0 where no hit)
    albedo : (N, N) float64, interpolated truth albedo (not normalised; 0 where no hit)
    hit : (N, N) bool, every sub-ray of the pixel hit the truth mesh
    subsamples : int, n of the n x n sub-rays per pixel
    """

    heights: np.ndarray
    albedo: np.ndarray
    hit: np.ndarray
    subsamples: int


def truth_subsamples(truth: MeshBVH, lmap: LMap, *, max_subsamples: int = 8) -> int:
    """n of the n x n sub-rays: ``ceil(s / e)`` for mean truth edge length ``e`` near the map, in 1..max.

    Parameters
    ----------
    truth : MeshBVH of the truth mesh (see :func:`spcwarp.lmap.grid.shape_bvh`)
    lmap : LMap
    max_subsamples : int

    Returns
    -------
    int
    """
    edge = truth.mean_edge_length(lmap.center, radius=lmap.extent * math.sqrt(2.0))
    if not edge > 0:
        return 1
    return int(min(max_subsamples, max(1, math.ceil(lmap.scale / edge - 1e-9))))


def truth_for_lmap(
    lmap: LMap,
    truth_mesh: Any,
    *,
    subsamples: int | None = None,
    max_subsamples: int = 8,
    ray_height: float | None = None,
    device: str | None = None,
) -> TruthMap:
    """Sample the truth mesh on the map's grid (one Warp launch, float32 relative to V).

    Parameters
    ----------
    lmap : LMap (its centre and axes define the grid)
    truth_mesh : MeshBVH of the truth mesh, or anything :func:`spcwarp.lmap.grid.shape_bvh` accepts
        (a TriangleMesh with per-vertex albedo, a ``(vertices, triangles[, albedo])``
        tuple; its BVH is taken with origin V, cached on a TriangleMesh)
    subsamples : int, optional; n of the n x n sub-rays (default :func:`truth_subsamples`)
    max_subsamples : int, cap for the default
    ray_height : float, metres, optional; rays start H above the map plane (default ``4 Q s``,
        at least 10 s) and run 2 H
    device : str, optional

    Returns
    -------
    TruthMap

    Examples
    --------
    A map created on the truth mesh itself matches its truth:

    >>> import numpy as np
    >>> from spcwarp.scene import make_scene
    >>> from spcwarp.lmap.grid import create_lmap
    >>> from spcwarp.lmap.truth import truth_for_lmap
    >>> body = make_scene("terrain", seed=0, size=40, resolution=1.0).body
    >>> lmap = create_lmap(body, [0, 0, 0], scale=1.0, half_size=6, device="cpu")
    >>> truth = truth_for_lmap(lmap, body, device="cpu")
    >>> truth.heights.shape, bool(truth.hit.all()), round(float(np.abs(truth.heights - lmap.heights).max()), 3)
    ((13, 13), True, 0.0)
    """
    truth = shape_bvh(truth_mesh, origin=lmap.center, device=device)
    nsub = (
        truth_subsamples(truth, lmap, max_subsamples=max_subsamples)
        if subsamples is None
        else int(subsamples)
    )
    if nsub < 1:
        raise SpcwarpError("subsamples must be >= 1")
    n = lmap.size
    h_start = max(4.0 * lmap.half_size, 10.0) * lmap.scale if ray_height is None else float(ray_height)
    dev = truth.device
    heights = wp.zeros(n * n, dtype=wp.float32, device=dev)
    albedo = wp.zeros(n * n, dtype=wp.float32, device=dev)
    hits = wp.zeros(n * n, dtype=wp.int32, device=dev)
    a = lmap.axes.astype(np.float32)
    wp.launch(
        ktruth.truth_sample_kernel,
        dim=n * n,
        inputs=[
            truth.id,
            truth.indices,
            truth.albedo,
            wp.vec3(*(lmap.center - truth.origin).astype(np.float32)),
            wp.vec3(*a[0]),
            wp.vec3(*a[1]),
            wp.vec3(*a[2]),
            float(lmap.scale),
            int(lmap.half_size),
            nsub,
            float(h_start),
        ],
        outputs=[heights, albedo, hits],
        device=dev,
    )
    count = hits.numpy().reshape(n, n)
    return TruthMap(
        heights=heights.numpy().astype(np.float64).reshape(n, n),
        albedo=albedo.numpy().astype(np.float64).reshape(n, n),
        hit=count == nsub * nsub,
        subsamples=nsub,
    )


@dataclass(frozen=True)
class Score:
    """Errors of an L-map against truth.

    Attributes
    ----------
    height_rms_m : float, metres, RMS height error after removing the mean and best-fit plane
    height_rms_gsd : float, the same in units of the map scale s
    albedo_rms : float, RMS albedo error after normalising both to mean 1 (fraction)
    valid_fraction : float, fraction of map pixels valid in the map and covered by the truth
    n_pixels : int, pixels scored
    height_max_m : float, metres, largest |height error| after plane removal
    plane : (3,) float, the removed plane (c0 m, c1 = dh/dx1, c2 = dh/dx2) of (map - truth)
    height_error : (N, N) float64, metres, error after plane removal (NaN where not scored)
    albedo_error : (N, N) float64, normalised albedo error (NaN where not scored)
    truth : TruthMap
    """

    height_rms_m: float
    height_rms_gsd: float
    albedo_rms: float
    valid_fraction: float
    n_pixels: int
    height_max_m: float
    plane: tuple[float, float, float]
    height_error: np.ndarray
    albedo_error: np.ndarray
    truth: TruthMap

    def to_dict(self) -> dict:
        """JSON-ready scalars: ``height_rms_gsd``, ``height_rms_m``, ``albedo_rms``, ``valid_fraction``, ..."""
        return {
            "height_rms_gsd": self.height_rms_gsd,
            "height_rms_m": self.height_rms_m,
            "albedo_rms": self.albedo_rms,
            "valid_fraction": self.valid_fraction,
            "n_pixels": self.n_pixels,
            "height_max_m": self.height_max_m,
            "plane": list(self.plane),
            "truth_subsamples": self.truth.subsamples,
        }


def score_arrays(
    heights: np.ndarray,
    albedo: np.ndarray,
    valid: np.ndarray,
    truth_heights: np.ndarray,
    truth_albedo: np.ndarray,
    truth_valid: np.ndarray,
    scale: float,
    *,
    margin: int = 0,
) -> tuple[float, float, float, float, int, float, tuple[float, float, float], np.ndarray, np.ndarray]:
    """The scoring arithmetic on plain arrays (float64); see :func:`score_lmap`.

    Parameters
    ----------
    heights, truth_heights : (N, N) float, metres
    albedo, truth_albedo : (N, N) float
    valid, truth_valid : (N, N) bool
    scale : float, metres per pixel
    margin : int, border pixels left out of the score

    Returns
    -------
    (height_rms_m, height_rms_gsd, albedo_rms, valid_fraction, n_pixels, height_max_m, plane,
    height_error, albedo_error)
    """
    h = np.asarray(heights, np.float64)
    n = h.shape[0]
    q = (n - 1) // 2
    ok = np.asarray(valid, bool) & np.asarray(truth_valid, bool)
    ok &= np.isfinite(h) & np.isfinite(truth_heights)
    if margin > 0:
        inner = np.zeros_like(ok)
        inner[margin : n - margin, margin : n - margin] = True
        ok &= inner
    frac = float(ok.mean())
    he = np.full(h.shape, np.nan)
    ae = np.full(h.shape, np.nan)
    count = int(ok.sum())
    if count < 3:
        return math.nan, math.nan, math.nan, frac, count, math.nan, (math.nan,) * 3, he, ae
    k = (np.arange(n) - q) * float(scale)
    x1, x2 = np.meshgrid(k, k)
    err = h[ok] - np.asarray(truth_heights, np.float64)[ok]
    design = np.stack([np.ones(count), x1[ok], x2[ok]], axis=1)
    coef, *_ = np.linalg.lstsq(design, err, rcond=None)
    res = err - design @ coef
    rms = float(np.sqrt(np.mean(res**2)))
    he[ok] = res
    a = np.asarray(albedo, np.float64)[ok]
    at = np.asarray(truth_albedo, np.float64)[ok]
    ma, mt = a.mean(), at.mean()
    if ma > 0 and mt > 0:
        d = a / ma - at / mt
        arms = float(np.sqrt(np.mean(d**2)))
        ae[ok] = d
    else:
        arms = math.nan
    return (
        rms,
        rms / float(scale),
        arms,
        frac,
        count,
        float(np.abs(res).max()),
        tuple(map(float, coef)),
        he,
        ae,
    )


def score_lmap(
    lmap: LMap,
    truth_mesh: Any,
    *,
    margin: int = 0,
    subsamples: int | None = None,
    device: str | None = None,
) -> Score:
    """Score an L-map against a truth mesh (heights after mean and plane removal, normalised albedo).

    Parameters
    ----------
    lmap : LMap
    truth_mesh : TriangleMesh (with per-vertex albedo), MeshBVH or a tuple
    margin : int, border pixels left out (default 0)
    subsamples : int, optional; truth sub-rays per axis (default from the truth mesh's resolution)
    device : str, optional

    Returns
    -------
    Score

    Examples
    --------
    >>> from spcwarp.scene import make_scene
    >>> from spcwarp.lmap.grid import create_lmap
    >>> from spcwarp.lmap.truth import score_lmap
    >>> body = make_scene("terrain", seed=0, size=40, resolution=1.0).body
    >>> lmap = create_lmap(body, [0, 0, 0], scale=1.0, half_size=6, device="cpu")
    >>> score = score_lmap(lmap, body, margin=1, device="cpu")
    >>> round(score.height_rms_gsd, 3), score.n_pixels, round(score.valid_fraction, 3)  # 11 x 11 of 13 x 13
    (0.0, 121, 0.716)
    """
    truth = truth_for_lmap(lmap, truth_mesh, subsamples=subsamples, device=device)
    rms, gsd, arms, frac, count, hmax, plane, he, ae = score_arrays(
        lmap.heights,
        lmap.albedo,
        lmap.valid,
        truth.heights,
        truth.albedo,
        truth.hit,
        lmap.scale,
        margin=margin,
    )
    return Score(rms, gsd, arms, frac, count, hmax, plane, he, ae, truth)
