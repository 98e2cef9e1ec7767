"""Overlap terms between landmark maps (Gaskell et al. 2008, Eq. 7): neighbouring maps must meet.

Where two maps overlap, the surface of one must lie on the surface of the other. Moving a landmark
moves its map rigidly, so the mean height mismatch over the overlap measures the relative position
of the two landmarks along the normal: with ``n = u3_k``, the term is ``n . (X_j - X_k) = d`` where
``d = n . (X_j0 - X_k0) - mean(m)`` and ``m`` is the height of map j's surface points above map k's
surface (metres, along ``u3_k``). Its sigma is the scatter of ``m`` reduced by the number of
independent samples (heights are correlated over about ``correlation_px`` pixels), with a floor.
The geometry solve (:func:`spcwarp.geometry.solve.solve_geometry`) takes the terms as they are.
Host code, float64 (a few thousand points per pair).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from spcwarp.core.lmaptype import LMap
from spcwarp.core.validate import bounded, check_bounds


@dataclass(frozen=True)
class OverlapSettings:
    """How overlap terms are measured.

    Attributes
    ----------
    min_pixels : int in [3, 1e9]; default 50
        Fewest overlapping valid pixels for a term.
    correlation_px : float in [1, 1000]; default 5
        Map pixels over which height errors are correlated (sets the independent sample count).
    sigma_floor_gsd : float in [0, 100]; default 0.05
        Smallest sigma of a term, in map pixels of the finer map.
    """

    min_pixels: int = bounded(50, lo=3, hi=10**9, integer=True, option="OverlapSettings.min_pixels")
    correlation_px: float = bounded(5.0, lo=1.0, hi=1000.0, option="OverlapSettings.correlation_px")
    sigma_floor_gsd: float = bounded(0.05, lo=0.0, hi=100.0, option="OverlapSettings.sigma_floor_gsd")

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass(frozen=True)
class OverlapTerms:
    """Overlap terms ``normal . (X_j - X_k) = offset`` between landmark pairs.

    Attributes
    ----------
    pairs : (n, 2) int, landmark indices (j, k)
    normal : (n, 3) float64, unit normal (``u3`` of map k)
    offset : (n,) float64, metres
    sigma : (n,) float64, metres
    n_pixels : (n,) int, overlapping valid pixels
    """

    pairs: np.ndarray
    normal: np.ndarray
    offset: np.ndarray
    sigma: np.ndarray
    n_pixels: np.ndarray

    def __len__(self) -> int:
        return len(self.pairs)


def landmark_points(lmaps: Sequence[LMap]) -> np.ndarray:
    """The landmark of every map: its centre surface point ``V + h[Q, Q] u3`` ((M, 3) float64, metres)."""
    return np.array([lm.center + lm.heights[lm.half_size, lm.half_size] * lm.u3 for lm in lmaps]).reshape(
        -1, 3
    )


def bilinear(h: np.ndarray, ok: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear ``h`` at continuous (column x, row y) grid coordinates, float64.

    Parameters
    ----------
    h : (N, N) float; ok : (N, N) bool, the usable cells
    x, y : (n,) float, grid coordinates (0 .. N - 1)

    Returns
    -------
    values : (n,) float64; good : (n,) bool, inside the grid with all four corners usable
    """
    n = h.shape[0]
    x0 = np.clip(np.floor(x).astype(np.int64), 0, n - 2)
    y0 = np.clip(np.floor(y).astype(np.int64), 0, n - 2)
    fx, fy = x - x0, y - y0
    inside = (x >= 0) & (y >= 0) & (x <= n - 1) & (y <= n - 1)
    good = inside & ok[y0, x0] & ok[y0, x0 + 1] & ok[y0 + 1, x0] & ok[y0 + 1, x0 + 1]
    val = (
        h[y0, x0] * (1 - fx) * (1 - fy)
        + h[y0, x0 + 1] * fx * (1 - fy)
        + h[y0 + 1, x0] * (1 - fx) * fy
        + h[y0 + 1, x0 + 1] * fx * fy
    )
    return val, good


def overlap_terms(lmaps: Sequence[LMap], *, settings: OverlapSettings | None = None) -> OverlapTerms:
    """Overlap terms between every pair of overlapping maps (each unordered pair once).

    Parameters
    ----------
    lmaps : M LMap (heights, valid; the row index of ``heights`` runs along u2, the column along u1)
    settings : OverlapSettings, keyword-only

    Returns
    -------
    OverlapTerms

    References
    ----------
    Gaskell et al. (2008), Eq. 7 (landmark solution with overlap terms).

    Examples
    --------
    Two flat maps 10 pixels apart on the same plane; the second sits 0.5 m too high:

    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.geometry.overlap import overlap_terms
    >>> a = LMap([0.0, 0.0, 0.0], np.eye(3), 1.0, 10)
    >>> b = LMap([10.0, 0.0, 0.5], np.eye(3), 1.0, 10)
    >>> t = overlap_terms([a, b])
    >>> t.pairs.tolist(), np.round(t.offset, 9).tolist(), t.normal.tolist()  # n . (X_a - X_b) = 0
    ([[0, 1]], [0.0], [[0.0, 0.0, 1.0]])
    """
    cfg = settings or OverlapSettings()
    m = len(lmaps)
    pts = landmark_points(lmaps) if m else np.zeros((0, 3))
    pairs, normals, offsets, sigmas, counts = [], [], [], [], []
    reach = np.array([np.sqrt(2.0) * lm.half_size * lm.scale for lm in lmaps])
    centers = np.array([lm.center for lm in lmaps]).reshape(-1, 3)
    for j in range(m):
        for k in range(j + 1, m):
            if np.linalg.norm(centers[j] - centers[k]) >= reach[j] + reach[k]:
                continue
            a, b = lmaps[j], lmaps[k]
            p = a.heights_to_points()[a.valid]  # (n, 3) body-frame surface points of map j
            rel = p - b.center
            x1 = rel @ b.u1 / b.scale + b.half_size
            x2 = rel @ b.u2 / b.scale + b.half_size
            hk, good = bilinear(b.heights, b.valid, x1, x2)
            if good.sum() < cfg.min_pixels:
                continue
            mis = (rel @ b.u3)[good] - hk[good]
            n_eff = max(1.0, good.sum() / cfg.correlation_px**2)
            floor = cfg.sigma_floor_gsd * min(a.scale, b.scale)
            sigma = float(np.hypot(np.std(mis) / np.sqrt(n_eff), floor))
            normal = b.u3
            pairs.append((j, k))
            normals.append(normal)
            offsets.append(float(normal @ (pts[j] - pts[k]) - np.mean(mis)))
            sigmas.append(max(sigma, 1e-12))
            counts.append(int(good.sum()))
    return OverlapTerms(
        np.array(pairs, dtype=np.int64).reshape(-1, 2),
        np.array(normals, dtype=np.float64).reshape(-1, 3),
        np.array(offsets, dtype=np.float64),
        np.array(sigmas, dtype=np.float64),
        np.array(counts, dtype=np.int64),
    )
