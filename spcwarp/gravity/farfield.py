"""Far-field series of a homogeneous body: exact exterior harmonics of the polyhedron or of the ICQ bilinear-patch body.

Far from a body, the direct sums over its faces or cells lose precision: each term is of the size of
the face's area while their sum falls as R/r, so rounding errors grow with r (float64 polyhedron
terms as ~1e-16 (r/R)^2, float32 cell terms as ~1e-7 (r/R)). Beyond a switch radius the gravity
functions therefore evaluate the exterior series

    U = -(GM / r) sum_n (R / r)^n sum_m Pbar_nm(sin phi) (C_nm cos m lambda + S_nm sin m lambda)

about the body centre, R the Brillouin radius (largest corner distance from the centre), degree
:data:`~spcwarp.gravity.constants.FAR_FIELD_DEGREE`. The coefficients are exact moments of the same
body the direct sum integrates:

- polyhedron: :func:`spcwarp.gravity.harmonics.mesh_coefficients` with the exact triangle rule;
- ICQ cells: the bilinear-patch body of :mod:`spcwarp.gravity.cells` (Eq. 16-17), by the divergence
  theorem ``int_body E_nm dV = 1 / (n + 3) int_S E_nm(V) V . da`` with a Gauss-Legendre rule of
  ceil((N + 3) / 2)^2 points per cell, exact for the patch (the integrand is a polynomial of degree
  <= N + 2 in each patch coordinate).

At the switch radius (:data:`~spcwarp.gravity.constants.FAR_FIELD_RADII` Brillouin radii) the
truncation error is about (1 / 32)^7 of the degree-7 terms, < 1e-10 relative (measured on Eros q = 64:
series and float64 direct sums agree to 1e-10 at 32 radii, 3e-11 at 8), so the series is the field of
the body to that precision there and at every larger distance; its potential is negative (dominated
by -GM/r). Everything is float64 (Warp kernels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from spcwarp.core.harmonicfield import HarmonicField
from spcwarp.core.runtime import init
from spcwarp.gravity.constants import FAR_FIELD_DEGREE, G
from spcwarp.gravity.harmonics import (
    _block_count,
    _coefficients,
    _finish,
    _tables,
    evaluate_field,
    n_coefficients,
)
from spcwarp.kernels.gravity import cells as kc

__all__ = ["FarFieldSeries", "cell_series", "evaluate_series", "polyhedron_series"]

CELL_CHUNK = 1 << 18
"""Cells whose quadrature nodes are built and summed at once (bounds host memory at large q)."""


@dataclass(frozen=True)
class FarFieldSeries:
    """Exterior series of a homogeneous body, density-free.

    Attributes
    ----------
    C, S : (N + 1, N + 1) float64, fully normalised coefficients about the body centre
    ref_radius : float, metres, the reference (Brillouin) radius R
    volume : float, m^3, the body's volume (GM = G rho volume)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.gravity.farfield import FarFieldSeries, evaluate_series
    >>> point = FarFieldSeries(C=np.eye(1), S=np.zeros((1, 1)), ref_radius=1.0, volume=1.0)
    >>> u, g = evaluate_series(point, [[0.0, 0.0, 100.0]], density=1000.0, device="cpu")
    >>> bool(np.isclose(u[0], -6.6743e-11 * 1000.0 / 100.0)), bool(g[0, 2] < 0)
    (True, True)
    """

    C: np.ndarray
    S: np.ndarray
    ref_radius: float
    volume: float

    @property
    def degree(self) -> int:
        """Highest degree N."""
        return self.C.shape[0] - 1


def polyhedron_series(
    model: Any, *, degree: int = FAR_FIELD_DEGREE, device: str | None = None
) -> FarFieldSeries:
    """Exact exterior series of a :class:`~spcwarp.gravity.polyhedron.PolyhedronModel` about its centre.

    Parameters
    ----------
    model : PolyhedronModel (``vertices``, ``faces``, ``centre``, ``radius``, ``volume()``; metres)
    degree : int, keyword-only, highest degree
    device : str or None, Warp device

    Returns
    -------
    FarFieldSeries

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.farfield import polyhedron_series
    >>> from spcwarp.gravity.polyhedron import PolyhedronModel
    >>> cube = ShapeModel.from_cube(1, 1.0).to_mesh()
    >>> s = polyhedron_series(PolyhedronModel.from_mesh(cube.vertices, cube.triangles), device="cpu")
    >>> s.degree, round(s.volume, 12), round(float(s.C[2, 0]), 12)  # a cube has no degree-2 terms
    (6, 8.0, 0.0)
    """
    v = np.asarray(model.vertices, dtype=np.float64) - model.centre
    c, s = _coefficients(v, model.faces, int(degree), float(model.radius), device, "exact", "auto")
    return FarFieldSeries(C=c, S=s, ref_radius=float(model.radius), volume=float(model.volume()))


def _gauss_legendre(k: int) -> tuple[np.ndarray, np.ndarray]:
    """k-point Gauss-Legendre nodes and weights on [0, 1] (weights sum to 1)."""
    x, w = np.polynomial.legendre.leggauss(k)
    return 0.5 * (x + 1.0), 0.5 * w


def cell_series(cells: Any, *, degree: int = FAR_FIELD_DEGREE, device: str | None = None) -> FarFieldSeries:
    """Exact exterior series of the bilinear-patch body of a :class:`~spcwarp.gravity.cells.GravityCellModel`.

    About the cells' ``origin`` (the body centre), R = the largest corner distance from it.

    Parameters
    ----------
    cells : GravityCellModel (``v`` (n, 4, 3), ``a`` (n, 3, 3), metres relative to ``origin``; ``radius``,
        ``volume()``)
    degree : int, keyword-only, highest degree
    device : str or None, Warp device

    Returns
    -------
    FarFieldSeries

    References
    ----------
    Gaskell et al. (2008), Eq. 16-17 (the patches and their area elements).

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.cells import GravityCellModel
    >>> from spcwarp.gravity.farfield import cell_series
    >>> cells = GravityCellModel.from_shape(ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km"))
    >>> s = cell_series(cells, degree=2, device="cpu")
    >>> round(float(s.C[0, 0]), 12), round(s.volume / 1e9, 6)  # km^3, as cells.volume()
    (1.0, 1.828455)
    """
    init()
    degree = int(degree)
    v, a = np.asarray(cells.v, dtype=np.float64), np.asarray(cells.a, dtype=np.float64)
    radius = float(cells.radius)
    volume = float(cells.volume())
    dev = wp.get_device(device)
    k = max(1, math.ceil((degree + 3) / 2))
    x, wx = _gauss_legendre(k)
    gx, gy = (t.ravel() for t in np.meshgrid(x, x, indexing="ij"))
    gw = np.outer(wx, wx).ravel()
    tab = _tables(degree)
    f64 = wp.float64
    d_sect = wp.array(tab.sect, dtype=f64, device=dev)
    d_alpha = wp.array(tab.alpha, dtype=f64, device=dev)
    d_beta = wp.array(tab.beta, dtype=f64, device=dev)
    nc = n_coefficients(degree)
    total_c = np.zeros(nc)
    total_s = np.zeros(nc)
    for c0 in range(0, len(v), CELL_CHUNK):
        vv, aa = v[c0 : c0 + CELL_CHUNK] / radius, a[c0 : c0 + CELL_CHUNK] / radius**2
        node = (
            vv[:, None, 0]
            + vv[:, None, 1] * gx[None, :, None]
            + vv[:, None, 2] * gy[None, :, None]
            + vv[:, None, 3] * (gx * gy)[None, :, None]
        )
        da = aa[:, None, 0] + aa[:, None, 1] * gx[None, :, None] + aa[:, None, 2] * gy[None, :, None]
        weight = gw[None] * np.einsum("nqk,nqk->nq", node, da)
        node, weight = node.reshape(-1, 3), weight.reshape(-1)
        blocks = _block_count(len(node), degree, dev.is_cuda)
        per = -(-len(node) // blocks)
        blocks = -(-len(node) // per)
        part_c = wp.zeros((nc, blocks), dtype=f64, device=dev)
        part_s = wp.zeros((nc, blocks), dtype=f64, device=dev)
        wp.launch(
            kc.patch_moments_kernel,
            dim=(degree + 1, blocks),
            inputs=[
                wp.array(node, dtype=wp.vec3d, device=dev),
                wp.array(weight, dtype=f64, device=dev),
                per,
                degree,
                d_sect,
                d_alpha,
                d_beta,
                part_c,
                part_s,
            ],
            device=dev,
        )
        total_c += part_c.numpy().sum(axis=1)
        total_s += part_s.numpy().sum(axis=1)
    c, s = _finish(total_c, total_s, degree, volume / radius**3)
    return FarFieldSeries(C=c, S=s, ref_radius=radius, volume=volume)


def evaluate_series(
    series: FarFieldSeries, points: np.ndarray, *, density: float, device: str | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Potential (J/kg, negative) and acceleration (m/s^2) of the series at points outside its sphere.

    Parameters
    ----------
    series : FarFieldSeries
    points : (n, 3) float, metres relative to the body centre, outside the Brillouin sphere
    density : float, kg/m^3
    device : str or None, Warp device

    Returns
    -------
    potential : (n,) float64; acceleration : (n, 3) float64

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.gravity.farfield import FarFieldSeries, evaluate_series
    >>> s = FarFieldSeries(C=np.eye(1), S=np.zeros((1, 1)), ref_radius=1.0, volume=2.0)
    >>> u, _ = evaluate_series(s, [[3.0, 0.0, 4.0]], density=1.0, device="cpu")
    >>> bool(np.isclose(u[0], -6.6743e-11 * 2.0 / 5.0))
    True
    """
    field = HarmonicField(
        gm=G * density * series.volume, ref_radius=series.ref_radius, C=series.C, S=series.S
    )
    return evaluate_field(field, points, device=device)
