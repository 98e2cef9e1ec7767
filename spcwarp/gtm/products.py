"""Products made from topography: the Laplacian of heights, an ortho-image, slope and gravity maps of a GTM.

- :func:`laplacian`: the 5-point Laplacian of an L-map's or HRTM's heights (1/m): craters are positive
  bowls, boulders and rims negative, the regional slope drops out.
- :func:`ortho_image`: an image resampled onto the topography: every DEM pixel's surface point
  ``V + x1 u1 + x2 u2 + h u3`` is projected through the :class:`~spcwarp.core.camera.Camera` (Eq. 1)
  and the image sampled bilinearly there (no occlusion test: the DEM is assumed seen in full; points
  behind the camera or off the image are not valid).
- :func:`gtm_surface`: slopes (angle of the total gravity + centrifugal acceleration to the inward
  normal) and potential at every GTM vector, from :func:`spcwarp.gravity.cells.surface_gravity`, with
  the longitude and latitude the figures use.

Figures of all of them are in :mod:`spcwarp.viz.products` (and :mod:`spcwarp.viz.gravity`); stereo
pairs and anaglyphs, which need the renderer, in :mod:`spcwarp.viz.stereo`. Host code, float64.

Examples
--------
>>> import numpy as np
>>> from spcwarp.gtm.products import laplacian
>>> x = np.arange(-3, 4) * 2.0
>>> h = 0.5 * x[None, :] ** 2 + 0.25 * x[:, None] ** 2  # d2h/dx1^2 = 1, d2h/dx2^2 = 0.5
>>> lap, ok = laplacian(h, scale=2.0)
>>> float(lap[3, 3]), bool(ok[3, 3]), bool(ok[0, 0])
(1.5, True, False)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.shapemodel import ShapeModel


def laplacian(
    heights: np.ndarray, *, scale: float, valid: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """5-point Laplacian of heights: (h[j, i+1] + h[j, i-1] + h[j+1, i] + h[j-1, i] - 4 h) / s^2.

    Parameters
    ----------
    heights : (N, M) float, metres
    scale : float, metres per pixel, keyword-only
    valid : (N, M) bool, optional, keyword-only; pixels whose heights may be used

    Returns
    -------
    lap : (N, M) float64, 1/m (0 where not ``ok``)
    ok : (N, M) bool, the pixel and its four neighbours exist and are valid
    """
    h = np.asarray(heights, dtype=np.float64)
    if h.ndim != 2 or min(h.shape) < 3:
        raise SpcwarpError(f"heights: need a 2-D grid of at least 3 x 3, got shape {h.shape}")
    if not (np.isfinite(scale) and scale > 0):
        raise SpcwarpError(f"scale: must be positive metres per pixel, got {scale!r}")
    v = np.ones(h.shape, bool) if valid is None else np.asarray(valid, bool)
    if not np.all(np.isfinite(h[v])):
        raise SpcwarpError("heights: non-finite values at valid pixels")
    hz = np.where(v, h, 0.0)
    lap = np.zeros_like(hz)
    ok = np.zeros(h.shape, bool)
    c = hz[1:-1, 1:-1]
    lap[1:-1, 1:-1] = (hz[1:-1, 2:] + hz[1:-1, :-2] + hz[2:, 1:-1] + hz[:-2, 1:-1] - 4 * c) / scale**2
    ok[1:-1, 1:-1] = v[1:-1, 1:-1] & v[1:-1, 2:] & v[1:-1, :-2] & v[2:, 1:-1] & v[:-2, 1:-1]
    return np.where(ok, lap, 0.0), ok


def ortho_image(image: np.ndarray, camera: Camera, dem: LMap) -> tuple[np.ndarray, np.ndarray]:
    """Resample an image onto the topography of a DEM (L-map or HRTM): one value per DEM pixel.

    Parameters
    ----------
    image : (H, W) float, the camera's image (element [row, col] has its centre at sample col + 1/2,
        line row + 1/2)
    camera : Camera, body frame (the DEM's frame)
    dem : LMap, metres

    Returns
    -------
    values : (N, N) float64, image values at the DEM's surface points (0 where not ``ok``)
    ok : (N, N) bool, valid DEM pixel, in front of the camera and inside the image

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (the projection).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.gtm.products import ortho_image
    >>> cam = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-4,
    ...                      width=64, height=64)
    >>> s, l = np.meshgrid(np.arange(64) + 0.5, np.arange(64) + 0.5)
    >>> image = 2.0 * s + l  # a linear image: bilinear sampling reproduces it
    >>> dem = LMap(np.zeros(3), np.eye(3), 1.0, 5, heights=np.full((11, 11), 3.0))
    >>> values, ok = ortho_image(image, cam, dem)
    >>> p = cam.project(dem.heights_to_points().reshape(-1, 3))
    >>> bool(ok.all()), bool(np.allclose(values.ravel(), 2.0 * p[:, 0] + p[:, 1]))
    (True, True)
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise SpcwarpError(f"image: expected a 2-D array, got shape {img.shape}")
    n = dem.size
    p = camera.project(dem.heights_to_points().reshape(-1, 3))
    x = p[:, 0] - 0.5
    y = p[:, 1] - 0.5
    hgt, wid = img.shape
    ok = np.isfinite(x) & np.isfinite(y) & (x >= 0) & (y >= 0) & (x <= wid - 1) & (y <= hgt - 1)
    ok &= dem.valid.reshape(-1)
    xs = np.where(ok, x, 0.0)
    ys = np.where(ok, y, 0.0)
    c0 = np.clip(np.floor(xs).astype(np.int64), 0, max(wid - 2, 0))
    r0 = np.clip(np.floor(ys).astype(np.int64), 0, max(hgt - 2, 0))
    fx, fy = xs - c0, ys - r0
    c1 = np.minimum(c0 + 1, wid - 1)
    r1 = np.minimum(r0 + 1, hgt - 1)
    val = (1 - fx) * (1 - fy) * img[r0, c0] + fx * (1 - fy) * img[r0, c1] + (1 - fx) * fy * img[r1, c0]
    val = val + fx * fy * img[r1, c1]
    ok &= np.isfinite(val)
    return np.where(ok, val, 0.0).reshape(n, n), ok.reshape(n, n)


@dataclass(frozen=True)
class GTMSurface:
    """Slope and gravity maps of a GTM: :class:`spcwarp.gravity.cells.SurfaceGravity` with coordinates.

    Attributes
    ----------
    surface : SurfaceGravity (SI units; ``slope`` in degrees, ``potential`` J/kg, per distinct vector)
    lon, lat : (6 q^2 + 2,) float64, degrees, of the vectors seen from the body centre
    """

    surface: object
    lon: np.ndarray
    lat: np.ndarray

    def summary(self) -> dict:
        """Ranges of slope (deg), potential (J/kg) and |acceleration| (m/s^2), JSON-ready."""
        s = self.surface
        g = np.linalg.norm(s.acceleration, axis=1)

        def rng(a):
            return {"min": float(a.min()), "max": float(a.max()), "mean": float(a.mean())}

        return {
            "slope_deg": rng(s.slope),
            "potential_J_per_kg": rng(s.potential),
            "acceleration_m_s2": rng(g),
        }


def gtm_surface(
    model: ShapeModel,
    *,
    density: float,
    spin_period_h: float | None = None,
    spin_axis=(0.0, 0.0, 1.0),
    device: str | None = None,
) -> GTMSurface:
    """Slope and gravity of a homogeneous GTM at its vectors (the gravity stage's surface products).

    Parameters
    ----------
    model : ShapeModel (any unit)
    density : float, kg/m^3, keyword-only
    spin_period_h : float, hours, keyword-only (None: no rotation)
    spin_axis : (3,) float, body frame, keyword-only
    device : Warp device, keyword-only

    Returns
    -------
    GTMSurface

    References
    ----------
    Gaskell et al. (2008), Eq. 15 (the potential of the ICQ cells) and Fig. 11-12 (slope and gravity maps).
    """
    from spcwarp.gravity.cells import spin_vector, surface_gravity, surface_lonlat

    if not (np.isfinite(density) and density > 0):
        raise SpcwarpError(f"density: must be positive kg/m^3, got {density!r}")
    spin = np.zeros(3) if spin_period_h is None else spin_vector(spin_period_h, spin_axis)
    surf = surface_gravity(model, density=density, spin=spin, device=device)
    lon, lat = surface_lonlat(surf)
    return GTMSurface(surf, lon, lat)
