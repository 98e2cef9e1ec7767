"""Float64 reference of SPC's own image projection (docs/spc-files.md, "Projection"), for tests.

:func:`sum_project` is the chain SPC applies to a body-fixed point with a SUMFILE's numbers, in the
file's units (km, mm, px/mm) and 1-based pixels: the ray from the spacecraft, the pinhole on the
focal plane in mm, the D1..D4 distortion terms, then the K-matrix with its X*Y cross terms and the
principal point. The project camera (:class:`spcwarp.core.camera.Camera`, built by
:func:`spcwarp.io.spcconvert.sum_to_camera`) must give the same pixels, shifted by half a pixel.

Examples
--------
>>> from spcwarp.io.spc import SumFile
>>> from spcwarp.io.spcreference import sum_project
>>> s = SumFile(name="P", utc="2020 JAN 01 00:00:00.000", npx=64, nln=48, mmfl=100.0, ctr=(32.5, 24.5),
...             scobj=(0.0, 0.0, 10.0), cx=(1.0, 0.0, 0.0), cy=(0.0, 1.0, 0.0), cz=(0.0, 0.0, 1.0),
...             sz=(0.0, 0.0, 1.0), kmat=(100.0, 0.0, 0.0, 0.0, 100.0, 0.0))
>>> sum_project(s, [[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]).round(6).tolist()  # centre, then 10 m along CX
[[32.5, 24.5], [42.5, 24.5]]
"""

from __future__ import annotations

import numpy as np

from spcwarp.io.spc import SumFile

__all__ = ["sum_project"]


def sum_project(s: SumFile, points_km: np.ndarray) -> np.ndarray:
    """Project body-fixed points with a SUMFILE's geometry, as SPC does (float64).

    Steps: ``u = SCOBJ + V``; ``x = MMFL u.CX / u.CZ``, ``y = MMFL u.CY / u.CZ`` (mm);
    ``X = x (1 + D1)``, ``Y = y (1 + D1)``; when any of D2..D4 is non-zero both are multiplied by
    ``1 + D2 (X^2 + Y^2) + D3 Y + D4 X``; then ``sample = CTR1 + K11 X + K12 Y + K13 X Y`` and
    ``line = CTR2 + K21 X + K22 Y + K23 X Y``.

    Parameters
    ----------
    s : SumFile
    points_km : (n, 3) float, km, body frame

    Returns
    -------
    (n, 2) float64
        1-based (sample, line) as in the SUMFILE's LANDMARKS rows; NaN for points behind the camera.

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (the camera model), with SPC's K-matrix and distortion terms.
    """
    v = np.atleast_2d(np.asarray(points_km, dtype=np.float64))
    u = v + np.asarray(s.scobj, dtype=np.float64)
    z = u @ np.asarray(s.cz, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = s.mmfl * (u @ np.asarray(s.cx, dtype=np.float64)) / z
        y = s.mmfl * (u @ np.asarray(s.cy, dtype=np.float64)) / z
    d1, d2, d3, d4 = s.distortion
    X = x * (1.0 + d1)
    Y = y * (1.0 + d1)
    if d2 != 0.0 or d3 != 0.0 or d4 != 0.0:
        factor = 1.0 + d2 * (X * X + Y * Y) + d3 * Y + d4 * X
        X, Y = X * factor, Y * factor
    k = s.kmat
    sample = s.ctr[0] + k[0] * X + k[1] * Y + k[2] * X * Y
    line = s.ctr[1] + k[3] * X + k[4] * Y + k[5] * X * Y
    out = np.stack([sample, line], axis=-1)
    out[~(z > 0)] = np.nan
    return out
