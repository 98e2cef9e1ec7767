"""The L-map data type (docs/method.md section 1): :class:`LMap`, fixed geometry plus per-iteration state.

It is what the L-map reader returns (:func:`spcwarp.io.lmapfile.read_lmap`), so it sits in
``spcwarp.core`` below the readers. Creation on a shape (``create_lmap``), the map's own height-field
BVH (``MapSurface``) and every step of the solve are in :mod:`spcwarp.lmap`; the ``.npz`` file format
is :mod:`spcwarp.io.lmapfile` (docs/formats.md, "L-map files").

Conventions (pinned for every L-map stage)
-----------------------------------------
- An L-map has a centre **V** (body frame, metres, float64), orthonormal axes **u1, u2, u3** (rows of
  ``axes``; **u3** is the local "up"), a scale ``s`` (metres per map pixel) and a half-size ``Q``; it has
  ``N = 2 Q + 1`` pixels along each axis.
- Map pixel ``(i, j)``, ``i, j`` in ``-Q..Q``, is array element ``[j + Q, i + Q]`` (rows run along u2,
  columns along u1). Its map coordinates are ``x = (i s, j s)`` and its surface point is
  ``P = V + x1 u1 + x2 u2 + h u3`` with ``h = heights[j + Q, i + Q]`` in metres along u3.
- Slopes are ``t1 = dh/dx1`` (along array axis 1) and ``t2 = dh/dx2`` (along array axis 0); when stored,
  ``slopes`` is ``(2, N, N)`` with ``slopes[0] = t1`` and ``slopes[1] = t2``.
- Many maps: a leading map axis (``(M, N, N)``).
- Orientation: made by ``spcwarp.lmap.grid.create_lmap`` (u3 up, u1 east, u2 north).
- Precision: geometry (V, axes) is float64 on the host; kernels receive map-local float32 positions
  ``P - V`` in body-frame components (docs/method.md section 11).

Examples
--------
>>> import numpy as np
>>> from spcwarp.core.lmaptype import LMap
>>> m = LMap(center=np.zeros(3), axes=np.eye(3), scale=2.0, half_size=3)
>>> m.size, m.extent, m.heights.shape
(7, 7.0, (7, 7))
>>> m.replace(name="L0001").name
'L0001'
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from spcwarp.core.errors import SpcwarpError


def _array(value: Any, shape: tuple[int, ...], dtype, name: str) -> np.ndarray:
    arr = np.array(value, dtype=dtype, copy=True)
    if arr.shape != shape:
        raise SpcwarpError(f"LMap field {name!r} must have shape {shape}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class LMap:
    """A landmark map: fixed geometry plus the per-iteration state (heights, albedo, ...).

    The dataclass is frozen and its arrays are read-only; an iteration makes a new map with
    :meth:`replace` (``lmap.replace(heights=new_h)``), which re-validates shapes. Files:
    :func:`spcwarp.io.lmapfile.write_lmap` and :func:`spcwarp.io.lmapfile.read_lmap`.

    Attributes
    ----------
    center : (3,) float64, metres
        Map centre V in the body frame.
    axes : (3, 3) float64
        Rows u1, u2, u3 (orthonormal, right-handed, u3 "up").
    scale : float, metres per map pixel (s)
    half_size : int (Q); the map has N = 2 Q + 1 pixels along each axis
    heights : (N, N) float64, metres along u3 above the plane through V
    albedo : (N, N) float64, relative albedo (mean 1 over valid pixels)
    valid : (N, N) bool, pixels whose heights/albedo were determined
    sigma_h : (N, N) float64, metres, formal height uncertainty (``inf`` where unknown)
    slopes : (2, N, N) float64 or None; ``slopes[0] = t1 = dh/dx1``, ``slopes[1] = t2 = dh/dx2``
    name : str, a label (e.g. a landmark id)
    metadata : dict, JSON-serialisable provenance (iteration count, residuals, ...)
    """

    center: np.ndarray
    axes: np.ndarray
    scale: float
    half_size: int
    heights: np.ndarray | None = None
    albedo: np.ndarray | None = None
    valid: np.ndarray | None = None
    sigma_h: np.ndarray | None = None
    slopes: np.ndarray | None = None
    name: str = ""
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        center = _array(self.center, (3,), np.float64, "center")
        axes = _array(self.axes, (3, 3), np.float64, "axes")
        if not (np.all(np.isfinite(center)) and np.all(np.isfinite(axes))):
            raise SpcwarpError("LMap center and axes must be finite")
        if np.abs(axes @ axes.T - np.eye(3)).max() > 1e-9 or np.linalg.det(axes) < 0:
            raise SpcwarpError("LMap axes must be orthonormal rows u1, u2, u3 with u1 x u2 = u3")
        scale = float(self.scale)
        if not (math.isfinite(scale) and scale > 0):
            raise SpcwarpError(
                f"LMap scale must be a positive number of metres per pixel, got {self.scale!r}"
            )
        if int(self.half_size) != self.half_size or int(self.half_size) < 1:
            raise SpcwarpError(f"LMap half_size must be an integer >= 1, got {self.half_size!r}")
        q = int(self.half_size)
        n = 2 * q + 1
        heights = np.zeros((n, n)) if self.heights is None else self.heights
        albedo = np.ones((n, n)) if self.albedo is None else self.albedo
        valid = np.ones((n, n), bool) if self.valid is None else self.valid
        sigma = np.full((n, n), np.inf) if self.sigma_h is None else self.sigma_h
        heights = _array(heights, (n, n), np.float64, "heights")
        albedo = _array(albedo, (n, n), np.float64, "albedo")
        valid = _array(valid, (n, n), bool, "valid")
        sigma = _array(sigma, (n, n), np.float64, "sigma_h")
        if not np.all(np.isfinite(heights)):
            raise SpcwarpError("LMap heights must be finite (mark undetermined pixels with valid=False)")
        if not np.all(np.isfinite(albedo)):
            raise SpcwarpError("LMap albedo must be finite")
        if np.any(np.isnan(sigma)):
            raise SpcwarpError("LMap sigma_h must not be NaN (use inf for unknown)")
        slopes = None
        if self.slopes is not None:
            slopes = _array(self.slopes, (2, n, n), np.float64, "slopes")
            if not np.all(np.isfinite(slopes)):
                raise SpcwarpError("LMap slopes must be finite")
        for key, value in (
            ("center", center),
            ("axes", axes),
            ("scale", scale),
            ("half_size", q),
            ("heights", heights),
            ("albedo", albedo),
            ("valid", valid),
            ("sigma_h", sigma),
            ("slopes", slopes),
            ("name", str(self.name)),
            ("metadata", dict(self.metadata)),
        ):
            object.__setattr__(self, key, value)

    # -- geometry ------------------------------------------------------------------------------
    @property
    def size(self) -> int:
        """N = 2 Q + 1, pixels along each axis."""
        return 2 * self.half_size + 1

    @property
    def u1(self) -> np.ndarray:
        """(3,) float64, map axis 1 (columns) in the body frame."""
        return self.axes[0]

    @property
    def u2(self) -> np.ndarray:
        """(3,) float64, map axis 2 (rows) in the body frame."""
        return self.axes[1]

    @property
    def u3(self) -> np.ndarray:
        """(3,) float64, map "up" in the body frame."""
        return self.axes[2]

    @property
    def extent(self) -> float:
        """Half-width of the map footprint, metres: (Q + 1/2) s (to the outer edge of border pixels)."""
        return (self.half_size + 0.5) * self.scale

    def coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """Map coordinates of every pixel.

        Returns
        -------
        x1, x2 : (N, N) float64, metres; ``x1[j + Q, i + Q] = i s``, ``x2[j + Q, i + Q] = j s``
        """
        k = np.arange(-self.half_size, self.half_size + 1, dtype=np.float64) * self.scale
        x1, x2 = np.meshgrid(k, k)
        return x1, x2

    def local_points(self, heights: np.ndarray | None = None) -> np.ndarray:
        """Surface points relative to the centre, ``P - V``, in body-frame components (float64).

        Parameters
        ----------
        heights : (N, N) float, metres, optional; defaults to the map's heights

        Returns
        -------
        (N, N, 3) float64, metres
        """
        h = self.heights if heights is None else np.asarray(heights, dtype=np.float64)
        x1, x2 = self.coordinates()
        return x1[..., None] * self.u1 + x2[..., None] * self.u2 + h[..., None] * self.u3

    def heights_to_points(self, heights: np.ndarray | None = None) -> np.ndarray:
        """Body-frame surface points ``P = V + x1 u1 + x2 u2 + h u3``, float64.

        Parameters
        ----------
        heights : (N, N) float, metres, optional; defaults to the map's heights

        Returns
        -------
        (N, N, 3) float64, metres
        """
        return self.center + self.local_points(heights)

    def local_points_f32(self, heights: np.ndarray | None = None) -> np.ndarray:
        """``P - V`` as float32 (N, N, 3), metres: the map-local positions kernels receive."""
        return self.local_points(heights).astype(np.float32)

    def to_map_frame(self, points: np.ndarray) -> np.ndarray:
        """Body-frame points to map coordinates (x1, x2, h), float64.

        Parameters
        ----------
        points : (..., 3) float, metres, body frame

        Returns
        -------
        (..., 3) float64, metres: components of ``points - V`` along u1, u2, u3
        """
        return (np.asarray(points, dtype=np.float64) - self.center) @ self.axes.T

    def finite_difference_slopes(self, heights: np.ndarray | None = None) -> np.ndarray:
        """Slopes from heights by central differences (one-sided at the border), float64.

        Returns
        -------
        (2, N, N) float64: ``[t1 = dh/dx1, t2 = dh/dx2]``
        """
        h = self.heights if heights is None else np.asarray(heights, dtype=np.float64)
        t2, t1 = np.gradient(h, self.scale)
        return np.stack([t1, t2])

    def replace(self, **changes: Any) -> LMap:
        """A copy with some fields replaced (validated again); ``slopes=None`` drops stored slopes."""
        return dataclasses.replace(self, **changes)
