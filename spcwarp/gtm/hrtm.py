"""Regional high-resolution topography maps (HRTM): every contributing L-map averaged on a regional grid,
then the averaged slopes integrated (Eq. 5) with a few of the averaged heights as constraints.

Frame: an HRTM is an :class:`~spcwarp.core.lmaptype.LMap` (the same conventions: centre V, rows u1 u2
u3 of ``axes``, scale S metres per pixel, half-size K, ``N = 2 K + 1`` pixels a side, pixel (i, j) at
``[j + K, i + K]``, heights along u3 above the plane through V). The tangent plane: u3 is the
normalised mean of the contributing maps' u3 (weighted by their overlap with the region), u1 east and
u2 north (:func:`spcwarp.lmap.grid.map_axes`), unless ``axes`` is given.

Method (docs/gtm.md): for every (HRTM pixel, map) pair -- each map covers a rectangle of HRTM pixels,
all rectangles numbered in one launch -- the vertical line of the pixel meets the map's bilinear
surface (the same Newton steps as the GTM); the height there and the map's slopes, turned into the
HRTM frame, are summed with the map's 1 / sigma_h^2 times a border tent (float64 atomics). The means
give averaged heights and slopes; one pixel in ``constraint_stride^2`` keeps its averaged height as a
constraint (weight ``constraint_weight``) and :func:`spcwarp.lmap.integrate.integrate_heights`
(multigrid) integrates the averaged slopes. Averaged heights carry the maps' individual offsets and
step at map borders; the slopes do not, so the integrated surface has no seams. Pixels no map covers
get zero slopes and no constraint (a smooth fill) and are marked not valid.

Precision: map-local float32 sampling, float64 sums, float64 heights in the integration.

Examples
--------
>>> import numpy as np
>>> from spcwarp.core.lmaptype import LMap
>>> from spcwarp.gtm.hrtm import HRTMSettings, build_hrtm
>>> x1, x2 = LMap(np.zeros(3), np.eye(3), 1.0, 8).coordinates()
>>> tilted = LMap(np.zeros(3), np.eye(3), 1.0, 8, heights=0.1 * x1 + 0.05 * x2)
>>> res = build_hrtm([tilted], center=[0.0, 0.0, 0.0], scale=0.5, size=17, axes=np.eye(3), device="cpu")
>>> h = res.hrtm.heights
>>> round(float(h[8, 9] - h[8, 8]), 4), round(float(h[9, 8] - h[8, 8]), 4), bool(res.hrtm.valid.all())
(0.05, 0.025, True)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.runtime import init, resolve_device
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.gtm.build import GTMSettings, pixel_weights

MAX_SIZE = 8193
"""Largest HRTM size N (pixels a side)."""


@dataclass(frozen=True)
class HRTMSettings:
    """Settings of :func:`build_hrtm` (``spcwarp hrtm build`` reads its defaults here).

    Attributes
    ----------
    constraint_stride : int, one averaged height in stride x stride pixels is kept as a constraint
        (8: 1/64 of the pixels), 1 .. 1024
    constraint_weight : float, weight of each kept height relative to the unit weight of each
        neighbour in Eq. 5, (0, 1e6]
    min_cos : float, maps whose u3 makes more than acos(min_cos) with the HRTM's u3 are left out, (0, 1]
    iterations : int, Newton steps per (pixel, map) intersection, 1 .. 50
    tol : float, relative residual at which the multigrid integration stops, (0, 1)
    max_cycles : int, most V-cycles, 1 .. 1000
    unknown_sigma, sigma_floor : float, map pixels, as in :class:`spcwarp.gtm.build.GTMSettings`
    taper : bool, weight each map by a tent falling to 0 at its border
    """

    constraint_stride: int = bounded(8, lo=1, hi=1024, integer=True, doc="one constraint per stride^2 pixels")
    constraint_weight: float = bounded(1.0, lo=0.0, lo_open=True, hi=1e6, doc="weight of a kept height")
    min_cos: float = bounded(0.5, lo=0.0, lo_open=True, hi=1.0, doc="least cosine between map and HRTM u3")
    iterations: int = bounded(8, lo=1, hi=50, integer=True, doc="Newton steps per intersection")
    tol: float = bounded(1e-6, lo=0.0, lo_open=True, hi=1.0, hi_open=True, doc="integration tolerance")
    max_cycles: int = bounded(60, lo=1, hi=1000, integer=True, doc="most V-cycles")
    unknown_sigma: float = bounded(
        1.0, lo=0.0, lo_open=True, hi=1e6, doc="sigma where unknown", unit="map pixels"
    )
    sigma_floor: float = bounded(0.01, lo=0.0, lo_open=True, hi=1e6, doc="least sigma", unit="map pixels")
    taper: bool = True

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass(frozen=True)
class HRTMResult:
    """Result of :func:`build_hrtm`.

    Attributes
    ----------
    hrtm : LMap, the integrated heights (metres), ``valid`` = covered by a map, ``slopes`` the
        averaged slopes (2, N, N), ``sigma_h`` inf, metadata with the build's numbers
    average : (N, N) float64, metres, the weighted mean heights of the maps (0 where uncovered)
    weight : (N, N) float64, 1/m^2, the sum of the weights (0: uncovered)
    maps_used : int, maps that cover part of the region
    constraints : int, kept heights
    cycles : int, V-cycles of the integration
    residual : float, final relative residual of the integration
    """

    hrtm: LMap
    average: np.ndarray
    weight: np.ndarray
    maps_used: int
    constraints: int
    cycles: int
    residual: float


def tangent_axes(lmaps: Sequence[LMap], center: np.ndarray, radius: float) -> np.ndarray:
    """Axes of the HRTM tangent plane at ``center``: u3 the mean u3 of the maps within ``radius``.

    Parameters
    ----------
    lmaps : sequence of LMap; center : (3,) float, metres; radius : float, metres

    Returns
    -------
    (3, 3) float64, rows u1 (east), u2 (north), u3

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.gtm.hrtm import tangent_axes
    >>> tangent_axes([LMap(np.zeros(3), np.eye(3), 1.0, 2)], np.zeros(3), 10.0).round(6).tolist()
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    """
    from spcwarp.lmap.grid import map_axes

    c = np.asarray(center, dtype=np.float64)
    acc = np.zeros(3)
    for lm in lmaps:
        dist = float(np.linalg.norm(lm.center - c))
        reach = radius + lm.extent * np.sqrt(2.0)
        if dist < reach:
            acc += (1.0 - dist / reach) * lm.u3
    if not np.linalg.norm(acc) > 0:
        if not np.linalg.norm(c) > 0:
            raise SpcwarpError("HRTM centre: no L-map near it and no radial direction (centre at the origin)")
        acc = c
    return map_axes(acc / np.linalg.norm(acc))


def _rectangles(lmaps, ids, V, axes, step, k_grid, n):
    """Per map, the rectangle (col0, row0, cols, rows) of HRTM pixels its footprint can cover."""
    rects = []
    keep = []
    for k in ids:
        lm = lmaps[k]
        r = (lm.half_size + 1) * lm.scale
        hmax = float(np.abs(lm.heights).max()) + lm.scale
        corners = [
            lm.center + a * r * lm.u1 + b * r * lm.u2 + c * hmax * lm.u3
            for a in (-1, 1)
            for b in (-1, 1)
            for c in (-1, 1)
        ]
        xy = (np.array(corners) - V) @ axes[:2].T / step + k_grid
        c0 = max(0, int(np.floor(xy[:, 0].min())))
        r0 = max(0, int(np.floor(xy[:, 1].min())))
        c1 = min(n - 1, int(np.ceil(xy[:, 0].max())))
        r1 = min(n - 1, int(np.ceil(xy[:, 1].max())))
        if c1 >= c0 and r1 >= r0:
            rects.append((c0, r0, c1 - c0 + 1, r1 - r0 + 1))
            keep.append(k)
    return np.array(rects, dtype=np.int32).reshape(-1, 4), keep


def build_hrtm(
    lmaps: Sequence[LMap],
    *,
    center,
    scale: float,
    size: int,
    axes: np.ndarray | None = None,
    settings: HRTMSettings | None = None,
    name: str = "HRTM",
    device: str | None = None,
) -> HRTMResult:
    """A regional high-resolution topography map from every L-map that covers the region.

    Parameters
    ----------
    lmaps : sequence of LMap (metres; heights, valid, sigma_h, slopes where stored, else finite
        differences of the heights)
    center : (3,) float, metres, keyword-only: V, the centre of the region (body frame)
    scale : float, metres per HRTM pixel (S), keyword-only
    size : int, odd, 3 .. 8193, keyword-only: N pixels a side
    axes : (3, 3) float, rows u1, u2, u3, keyword-only (default :func:`tangent_axes`)
    settings : HRTMSettings, keyword-only
    name : str, keyword-only, the HRTM's name
    device : Warp device, keyword-only

    Returns
    -------
    HRTMResult

    References
    ----------
    Gaskell et al. (2008), Eq. 5 (the height integration of the averaged slopes).
    """
    settings = HRTMSettings() if settings is None else settings
    init()
    dev = resolve_device(device)
    if int(size) != size or size < 3 or size % 2 == 0 or size > MAX_SIZE:
        raise SpcwarpError(f"size: must be an odd integer in [3, {MAX_SIZE}], got {size!r}")
    if not (np.isfinite(scale) and scale > 0):
        raise SpcwarpError(f"scale: must be a positive number of metres per pixel, got {scale!r}")
    if len(lmaps) == 0:
        raise SpcwarpError("no L-maps to build the HRTM from")
    n = int(size)
    k_grid = n // 2
    V = np.asarray(center, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(V)):
        raise SpcwarpError(f"center: must be finite, got {V.tolist()}")
    half_width = (k_grid + 0.5) * scale * np.sqrt(2.0)
    A = tangent_axes(lmaps, V, half_width) if axes is None else np.asarray(axes, dtype=np.float64)
    if A.shape != (3, 3) or np.abs(A @ A.T - np.eye(3)).max() > 1e-9 or np.linalg.det(A) < 0:
        raise SpcwarpError("axes: must be orthonormal rows u1, u2, u3 with u1 x u2 = u3")
    ids = [
        k
        for k, lm in enumerate(lmaps)
        if np.linalg.norm(lm.center - V)
        < half_width + lm.extent * np.sqrt(2.0) + float(np.abs(lm.heights).max())
        and float(lm.u3 @ A[2]) >= settings.min_cos
    ]
    rects, used = _rectangles(lmaps, ids, V, A, float(scale), k_grid, n)
    gset = GTMSettings(unknown_sigma=settings.unknown_sigma, sigma_floor=settings.sigma_floor)
    npix = n * n
    with wp.ScopedDevice(dev):
        sums = [wp.zeros(npix, dtype=wp.float64) for _ in range(4)]
        if used:
            from spcwarp.kernels.gtm.hrtm import hrtm_sums_kernel

            sel = [lmaps[k] for k in used]
            sizes = np.array([lm.size**2 for lm in sel], dtype=np.int64)
            offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int32)
            area = rects[:, 2].astype(np.int64) * rects[:, 3]
            starts = np.concatenate([[0], np.cumsum(area)]).astype(np.int64)
            if int(starts[-1]) >= 2**31:
                raise SpcwarpError(
                    f"{int(starts[-1])} (pixel, map) pairs: more than one launch holds; build the HRTM in tiles"
                )
            R = np.array([lm.axes for lm in sel])
            base = np.einsum("kij,kj->ki", R, V - np.array([lm.center for lm in sel]))
            e = np.einsum("kij,lj->kli", R, A)  # (k, axis l of the HRTM, map-frame components)
            slopes = np.concatenate(
                [
                    (lm.slopes if lm.slopes is not None else lm.finite_difference_slopes()).reshape(2, -1).T
                    for lm in sel
                ]
            )
            wp.launch(
                hrtm_sums_kernel,
                dim=int(starts[-1]),
                inputs=[
                    wp.array(starts, dtype=wp.int64), wp.array(rects, dtype=wp.vec4i),
                    wp.array(np.arange(len(sel), dtype=np.int32), dtype=wp.int32),
                    wp.array(base.astype(np.float32), dtype=wp.vec3),
                    wp.array(np.ascontiguousarray(e[:, 0]).astype(np.float32), dtype=wp.vec3),
                    wp.array(np.ascontiguousarray(e[:, 1]).astype(np.float32), dtype=wp.vec3),
                    wp.array(np.ascontiguousarray(e[:, 2]).astype(np.float32), dtype=wp.vec3),
                    wp.array(np.array([lm.scale for lm in sel], dtype=np.float32), dtype=float),
                    wp.array(np.array([lm.half_size for lm in sel], dtype=np.int32), dtype=wp.int32),
                    wp.array(offsets, dtype=wp.int32),
                    wp.array(np.concatenate([lm.heights.reshape(-1) for lm in sel]).astype(np.float32), dtype=float),
                    wp.array(
                        np.concatenate([pixel_weights(lm, gset).reshape(-1) for lm in sel]).astype(np.float32),
                        dtype=float,
                    ),
                    wp.array(slopes.astype(np.float32), dtype=wp.vec2),
                    n, k_grid, float(scale), int(settings.iterations), int(bool(settings.taper)),
                ],
                outputs=sums,
            )  # fmt: skip
        return _integrate(sums, n, k_grid, V, A, float(scale), settings, name, len(used), dev)


def _integrate(sums, n, k_grid, V, A, scale, settings, name, n_used, dev) -> HRTMResult:
    """Means, constraints and the Eq. 5 integration on the device; one read-back of the results."""
    from spcwarp.kernels.gtm.hrtm import hrtm_finish_kernel
    from spcwarp.lmap.integrate import integrate_heights

    npix = n * n
    mean_h = wp.zeros(npix, dtype=wp.float64)
    slopes = wp.zeros(npix, dtype=wp.vec2)
    w_c = wp.zeros(npix, dtype=wp.float64)
    wp.launch(
        hrtm_finish_kernel,
        dim=npix,
        inputs=[*sums, n, int(settings.constraint_stride), wp.float64(settings.constraint_weight)],
        outputs=[mean_h, slopes, w_c],
    )
    res = integrate_heights(
        slopes.reshape((n, n)),
        scale=scale,
        h_c=mean_h.reshape((n, n)),
        w_c=w_c.reshape((n, n)),
        h0=mean_h.reshape((n, n)),
        method="multigrid",
        tol=settings.tol,
        max_cycles=settings.max_cycles,
    )
    heights = res.heights.numpy().reshape(n, n)
    weight = sums[0].numpy().reshape(n, n)
    average = mean_h.numpy().reshape(n, n)
    t = slopes.numpy().reshape(n, n, 2).astype(np.float64)
    n_c = int(np.count_nonzero(w_c.numpy()))
    valid = weight > 0
    if not valid.any():
        raise SpcwarpError("no L-map covers the HRTM region (check --center, --scale and --size)")
    if not np.all(np.isfinite(heights)):
        raise SpcwarpError("HRTM integration produced non-finite heights (a bug; please report it)")
    resid = float(res.residual_history[-1].max())
    meta = {
        "product": "HRTM",
        "maps_used": n_used,
        "constraints": n_c,
        "constraint_stride": settings.constraint_stride,
        "constraint_weight": settings.constraint_weight,
        "cycles": int(res.cycles),
        "residual": resid,
        "covered_fraction": float(valid.mean()),
    }
    hrtm = LMap(
        center=V,
        axes=A,
        scale=scale,
        half_size=k_grid,
        heights=heights,
        valid=valid,
        slopes=np.stack([t[..., 0], t[..., 1]]),
        name=name,
        metadata=meta,
    )
    return HRTMResult(hrtm, average, weight, n_used, n_c, int(res.cycles), resid)
