"""Float64 numpy references of the GTM and HRTM map sampling (tests compare the Warp kernels with them).

- :func:`normal_offsets_reference`: the weighted mean offset along each vector's normal to the L-map
  surfaces (:func:`spcwarp.gtm.build.normal_offsets`), map by map.
- :func:`hrtm_sums_reference`: the weighted mean heights and slopes of the maps on an HRTM grid
  (:func:`spcwarp.gtm.hrtm.average_maps`).

Examples
--------
>>> import numpy as np
>>> from spcwarp.core.lmaptype import LMap
>>> from spcwarp.gtm.build import GTMSettings
>>> from spcwarp.gtm.reference import normal_offsets_reference
>>> plane = LMap([0.0, 0.0, 1.5], np.eye(3), 1.0, 4)
>>> t, w, spread = normal_offsets_reference(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), [plane], GTMSettings())
>>> float(t[0]), bool(w[0] > 0)
(1.5, True)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from spcwarp.core.lmaptype import LMap
from spcwarp.gtm.build import GTMSettings, pixel_weights


def _bilinear(h: np.ndarray, w: np.ndarray, scale: float, q: int, x1: np.ndarray, x2: np.ndarray):
    """(h, dh/dx1, dh/dx2, w) of the bilinear map surface; w = -1 outside or at invalid corners."""
    n = 2 * q + 1
    gx = x1 / scale + q
    gy = x2 / scale + q
    inside = (gx >= 0) & (gy >= 0) & (gx <= n - 1) & (gy <= n - 1)
    c0 = np.clip(np.floor(np.where(inside, gx, 0)).astype(np.int64), 0, n - 2)
    r0 = np.clip(np.floor(np.where(inside, gy, 0)).astype(np.int64), 0, n - 2)
    fx, fy = gx - c0, gy - r0
    w00, w10, w01, w11 = w[r0, c0], w[r0, c0 + 1], w[r0 + 1, c0], w[r0 + 1, c0 + 1]
    h00, h10, h01, h11 = h[r0, c0], h[r0, c0 + 1], h[r0 + 1, c0], h[r0 + 1, c0 + 1]
    ok = inside & (w00 > 0) & (w10 > 0) & (w01 > 0) & (w11 > 0)
    val = (1 - fx) * (1 - fy) * h00 + fx * (1 - fy) * h10 + (1 - fx) * fy * h01 + fx * fy * h11
    dx = ((1 - fy) * (h10 - h00) + fy * (h11 - h01)) / scale
    dy = ((1 - fx) * (h01 - h00) + fx * (h11 - h10)) / scale
    wt = (1 - fx) * (1 - fy) * w00 + fx * (1 - fy) * w10 + (1 - fx) * fy * w01 + fx * fy * w11
    return val, dx, dy, np.where(ok, wt, -1.0)


def line_hits_reference(lmap: LMap, weights: np.ndarray, p: np.ndarray, d: np.ndarray, iterations: int):
    """Where lines ``p + t d`` (map frame, (n, 3)) meet the map surface: (t, x1, x2, w), w < 0 for none.

    Same Newton steps as the kernel (``spcwarp.kernels.gtm.build.line_hit``), float64.
    """
    h, s, q = lmap.heights, lmap.scale, lmap.half_size
    t = np.zeros(p.shape[0])
    ok = np.ones(p.shape[0], bool)
    for _ in range(iterations):
        val, dx, dy, w = _bilinear(h, weights, s, q, p[:, 0] + t * d[:, 0], p[:, 1] + t * d[:, 1])
        ok &= w >= 0
        f = p[:, 2] + t * d[:, 2] - val
        fp = d[:, 2] - (dx * d[:, 0] + dy * d[:, 1])
        fp = np.where(fp < 0.1 * d[:, 2], d[:, 2], fp)
        t = np.where(ok, t - f / fp, t)
    x1, x2 = p[:, 0] + t * d[:, 0], p[:, 1] + t * d[:, 1]
    val, _, _, w = _bilinear(h, weights, s, q, x1, x2)
    good = ok & (w > 0) & (np.abs(p[:, 2] + t * d[:, 2] - val) <= 1e-3 * s)
    return t, x1, x2, np.where(good, w, -1.0)


def normal_offsets_reference(
    vertices: np.ndarray, normals: np.ndarray, lmaps: Sequence[LMap], settings: GTMSettings
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Float64 reference of :func:`spcwarp.gtm.build.normal_offsets` (every vector against every map).

    Parameters
    ----------
    vertices : (n, 3) float, metres; normals : (n, 3) float, unit
    lmaps : sequence of LMap; settings : GTMSettings

    Returns
    -------
    offset (n,) metres, weight (n,) 1/m^2, spread (n,) metres, float64

    References
    ----------
    Gaskell et al. (2008), Eq. 12.
    """
    v = np.asarray(vertices, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    swt = np.zeros(len(v))
    sw = np.zeros(len(v))
    swtt = np.zeros(len(v))
    for lm in lmaps:
        q, s = lm.half_size, lm.scale
        reach = (q + 1) * s * np.sqrt(2.0) + settings.max_offset * q * s
        near = np.nonzero(np.linalg.norm(v - lm.center, axis=1) <= reach)[0]
        p = (v[near] - lm.center) @ lm.axes.T
        d = nrm[near] @ lm.axes.T
        t, x1, x2, w = line_hits_reference(lm, pixel_weights(lm, settings), p, d, settings.iterations)
        good = (d[:, 2] >= settings.min_cos) & (w > 0) & (np.abs(t) <= settings.max_offset * q * s)
        if settings.taper:
            w = w * np.maximum(1.0 - np.maximum(np.abs(x1), np.abs(x2)) / ((q + 1) * s), 0.0)
        good &= w > 0
        idx = near[good]
        np.add.at(swt, idx, (w * t)[good])
        np.add.at(sw, idx, w[good])
        np.add.at(swtt, idx, (w * t * t)[good])
    has = sw > 0
    t = np.where(has, swt / np.where(has, sw, 1.0), 0.0)
    var = np.where(has, swtt / np.where(has, sw, 1.0) - t * t, 0.0)
    return t, sw, np.sqrt(np.maximum(var, 0.0))


def hrtm_sums_reference(
    lmaps: Sequence[LMap],
    center: np.ndarray,
    axes: np.ndarray,
    scale: float,
    size: int,
    *,
    iterations: int = 8,
    taper: bool = True,
    settings: GTMSettings | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Float64 reference of the HRTM averaging (:func:`spcwarp.gtm.hrtm.build_hrtm`, before integration).

    Parameters
    ----------
    lmaps : sequence of LMap; center : (3,) metres; axes : (3, 3) rows u1, u2, u3; scale : m/pixel;
    size : int, N (odd)
    iterations, taper : as in :class:`spcwarp.gtm.hrtm.HRTMSettings`
    settings : GTMSettings for the pixel weights (``unknown_sigma``, ``sigma_floor``)

    Returns
    -------
    mean_h : (N, N) float64 metres, slopes : (N, N, 2) float64 (t1, t2), weight : (N, N) float64 1/m^2
    """
    settings = GTMSettings() if settings is None else settings
    A = np.asarray(axes, dtype=np.float64)
    k = size // 2
    g = (np.arange(size) - k) * float(scale)
    gx, gy = np.meshgrid(g, g)
    plane = np.asarray(center, dtype=np.float64) + gx.reshape(-1, 1) * A[0] + gy.reshape(-1, 1) * A[1]
    sw = np.zeros(size * size)
    swh = np.zeros(size * size)
    swt = np.zeros((size * size, 2))
    for lm in lmaps:
        p = (plane - lm.center) @ lm.axes.T
        d = np.broadcast_to(lm.axes @ A[2], p.shape)
        t, x1, x2, w = line_hits_reference(lm, pixel_weights(lm, settings), p, d, iterations)
        q, s = lm.half_size, lm.scale
        if taper:
            w = w * np.maximum(1.0 - np.maximum(np.abs(x1), np.abs(x2)) / ((q + 1) * s), 0.0)
        sl = lm.slopes if lm.slopes is not None else lm.finite_difference_slopes()
        gxm = np.clip(x1 / s + q, 0, 2 * q)
        gym = np.clip(x2 / s + q, 0, 2 * q)
        t1, _ = _bilinear_plain(sl[0], gxm, gym)
        t2, _ = _bilinear_plain(sl[1], gxm, gym)
        m = np.stack([-t1, -t2, np.ones_like(t1)], axis=1) @ lm.axes  # map normal, body frame
        nh = m @ A.T
        good = (w > 0) & (nh[:, 2] > 1e-3)
        sw[good] += w[good]
        swh[good] += (w * t)[good]
        swt[good, 0] += (w * -nh[:, 0] / nh[:, 2])[good]
        swt[good, 1] += (w * -nh[:, 1] / nh[:, 2])[good]
    has = sw > 0
    den = np.where(has, sw, 1.0)
    mean_h = np.where(has, swh / den, 0.0).reshape(size, size)
    slopes = np.where(has[:, None], swt / den[:, None], 0.0).reshape(size, size, 2)
    return mean_h, slopes, sw.reshape(size, size)


def _bilinear_plain(a: np.ndarray, gx: np.ndarray, gy: np.ndarray):
    n = a.shape[0]
    c0 = np.clip(np.floor(gx).astype(np.int64), 0, n - 2)
    r0 = np.clip(np.floor(gy).astype(np.int64), 0, n - 2)
    fx, fy = gx - c0, gy - r0
    v = (1 - fx) * (1 - fy) * a[r0, c0] + fx * (1 - fy) * a[r0, c0 + 1] + (1 - fx) * fy * a[r0 + 1, c0]
    return v + fx * fy * a[r0 + 1, c0 + 1], None
