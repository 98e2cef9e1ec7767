"""Spherical-harmonic gravity of a homogeneous shape model, harmonic field evaluation, SHADR tables and
the Bouguer anomaly map (docs/method.md section 8; Gaskell et al. 2008, Fig. 10).

Conventions
-----------
- **Normalisation**: geodesy "fully normalised" (4 pi) coefficients, no Condon-Shortley phase:
  ``Pbar_nm = N_nm P_nm`` with ``N_nm = sqrt((2 - delta_m0) (2n + 1) (n - m)! / (n + m)!)``, and
  ``V = (GM / r) sum_n (R / r)^n sum_m Pbar_nm(sin phi) (C_nm cos m lambda + S_nm sin m lambda)``
  (phi latitude, lambda east longitude, R the reference radius). Unnormalised C = Cbar * N_nm.
- **Origin**: the coefficients of a shape are taken about the origin of the body frame in which the
  vertices are given, *not* about the centre of mass; the degree-1 terms therefore hold the centre of
  mass: ``x_cm = sqrt(3) R C_11``, ``y_cm = sqrt(3) R S_11``, ``z_cm = sqrt(3) R C_10``. ``C_00 = 1``.
- **Homogeneous body** of volume Vol: ``Cbar_nm + i Sbar_nm = 1 / (Vol R^n (2n + 1)) int_body E_nm dV``
  with the regular solid harmonic ``E_nm(x) = r^n Pbar_nm(sin phi) exp(i m lambda)`` (a homogeneous
  polynomial of degree n).
- **Signs of the field**: V above is the positive geodesy potential; spcwarp's ``potential`` is -V
  (negative, -GM/r far away, J/kg, as :mod:`spcwarp.gravity.cells`); ``acceleration`` = grad V is the
  gravitational acceleration (m/s^2, pointing towards the body).
- **Validity**: the series converges outside the Brillouin sphere (the smallest origin-centred sphere
  holding the body); evaluate it only there.

Method
------
The body is the signed sum of the tetrahedra (origin, a, b, c) over its outward triangles, which holds
for any closed surface, star-shaped or not. Each ``E_nm`` is homogeneous of degree n, so over a
tetrahedron ``int E_nm dV = det(a, b, c) / (n + 3) * int_T E_nm(a + u (b - a) + v (c - a)) du dv``: a
surface integral over the triangle, done with a collapsed Gauss-Jacobi rule. With the rule exact for
polynomials of degree N (``rule="exact"``) the coefficients are *exact* for the polyhedron (to float64
rounding); the default ``rule="auto"`` (for N >= 20; below it is the exact rule) climbs through cheaper
rules (degree 3, 7, 11, ...) and stops when the estimated error is below 1e-15 of the coefficient
scale (on fine meshes several times faster, same result to rounding). The Warp kernel (:mod:`spcwarp.kernels.gravity.harmonics`) evaluates ``E_nm`` with
the standard stable recursions and accumulates in float64 (per-block partial sums, then a compensated
sum over blocks); a plain numpy float64 implementation of the same formula
(:func:`spcwarp.gravity.reference.mesh_coefficients_reference`) is kept as the test reference. Cost of the exact rule:
``12 q^2`` triangles x ``ceil((N + 1) / 2)^2`` rule points x ``(N + 1)(N + 2) / 2`` harmonics.

Degree limit
------------
A model with ``n_v`` distinct vertices has about ``n_v`` independent radii, while a field of degree N
has ``(N + 1)^2`` coefficients; a degree above ``floor(sqrt(n_v)) - 1`` describes the facets rather than
the body and is refused (:func:`max_model_degree`; an ICQ model has ``n_v = 6 q^2 + 2``, so
N <= ~2.45 q - 1).
Independently the degree is capped at :data:`MAX_DEGREE`.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import warp as wp

from spcwarp.core.atomic import atomic_path, write_text
from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.core.runtime import init
from spcwarp.gravity.polyhedron import G
from spcwarp.kernels.gravity import harmonics as kh

MAX_DEGREE = 200
"""Highest degree :func:`mesh_coefficients` computes: the exact rule then needs ~10^4 points per triangle."""

MAX_TABLE_DEGREE = 2000
"""Highest degree :func:`read_shadr` accepts: its five (N + 1)^2 float64 tables then take 160 MB."""

MGAL = 1e-5
"""One milligal in m/s^2."""


# -- indexing and recursion tables ------------------------------------------------------------------
def n_coefficients(degree: int) -> int:
    """Number of (n, m) pairs with 0 <= m <= n <= degree: (N + 1)(N + 2) / 2."""
    return (degree + 1) * (degree + 2) // 2


def packed_index(n: int | np.ndarray, m: int | np.ndarray) -> int | np.ndarray:
    """Packed lower-triangle index k = n (n + 1) / 2 + m of coefficient (n, m), m <= n."""
    return n * (n + 1) // 2 + m


def _unpack(packed: np.ndarray, degree: int) -> np.ndarray:
    """(N+1)(N+2)/2 packed values -> (N + 1, N + 1) array [n, m], zero for m > n."""
    out = np.zeros((degree + 1, degree + 1))
    n, m = np.tril_indices(degree + 1)
    out[n, m] = packed[packed_index(n, m)]
    return out


def _pack(full: np.ndarray, degree: int) -> np.ndarray:
    n, m = np.tril_indices(degree + 1)
    return np.ascontiguousarray(full[n, m], dtype=np.float64)


def normalisation(n: int, m: int) -> float:
    """N_nm = sqrt((2 - delta_m0)(2n + 1)(n - m)! / (n + m)!): unnormalised = normalised * N_nm."""
    lg = math.lgamma(n - m + 1) - math.lgamma(n + m + 1)
    return math.sqrt((2.0 - (m == 0)) * (2 * n + 1) * math.exp(lg))


@dataclass(frozen=True)
class _Tables:
    """Recursion factors up to a degree, packed by :func:`packed_index` (float64)."""

    sect: np.ndarray  # (N + 1,) E_mm = sect[m] (x + i y) E_{m-1,m-1}; sect[0] = 1
    alpha: np.ndarray  # E_nm = alpha z E_{n-1,m} - beta r^2 E_{n-2,m}
    beta: np.ndarray
    grad_z: np.ndarray  # d/dz Ibar_nm = -grad_z Ibar_{n+1,m}
    grad_p: np.ndarray  # (d/dx + i d/dy) Ibar_nm = -grad_p Ibar_{n+1,m+1}
    grad_m: np.ndarray  # (d/dx - i d/dy) Ibar_nm = grad_m Ibar_{n+1,m-1}  (m >= 1)


def _tables(degree: int) -> _Tables:
    nmax = int(degree)
    sect = np.ones(nmax + 1)
    if nmax >= 1:
        sect[1] = math.sqrt(3.0)
    for m in range(2, nmax + 1):
        sect[m] = math.sqrt((2 * m + 1) / (2 * m))
    n, m = (a.astype(np.float64) for a in np.tril_indices(nmax + 1))
    alpha = np.zeros(n.size)
    beta = np.zeros(n.size)
    col = n > m
    nn, mm = n[col], m[col]
    alpha[col] = np.sqrt((2 * nn - 1) * (2 * nn + 1) / ((nn - mm) * (nn + mm)))
    deep = col & (n >= m + 2)
    nn, mm = n[deep], m[deep]
    beta[deep] = np.sqrt(
        (2 * nn + 1) * (nn + mm - 1) * (nn - mm - 1) / ((nn - mm) * (nn + mm) * (2 * nn - 3))
    )
    ratio = (2 * n + 1) / (2 * n + 3)
    grad_z = np.sqrt(ratio * (n + m + 1) * (n - m + 1))
    grad_p = np.sqrt(np.where(m == 0, 0.5, 1.0) * ratio * (n + m + 1) * (n + m + 2))
    grad_m = np.where(m >= 1, np.sqrt(np.where(m == 1, 2.0, 1.0) * ratio * (n - m + 2) * (n - m + 1)), 0.0)
    return _Tables(sect, alpha, beta, grad_z, grad_p, grad_m)


# -- quadrature -----------------------------------------------------------------------------------
def triangle_rule(degree: int) -> np.ndarray:
    """Collapsed Gauss-Jacobi rule on the triangle u, v >= 0, u + v <= 1, exact to polynomial ``degree``.

    With u = s, v = (1 - s) t, du dv = (1 - s) ds dt: Gauss-Jacobi (weight 1 - s) in s and
    Gauss-Legendre in t, ``k = floor(degree / 2) + 1`` points each.

    Returns
    -------
    (k^2, 3) float64 rows (u, v, weight); the weights sum to 1/2 (the triangle's area).
    """
    from scipy.special import roots_jacobi, roots_legendre

    k = int(degree) // 2 + 1
    xj, wj = roots_jacobi(k, 1.0, 0.0)  # weight (1 - x) on [-1, 1]
    s = (1.0 + xj) / 2.0
    ws = wj / 4.0
    xl, wl = roots_legendre(k)
    tt = (1.0 + xl) / 2.0
    wt = wl / 2.0
    S, T = np.meshgrid(s, tt, indexing="ij")
    W = np.outer(ws, wt)
    return np.stack([S.ravel(), ((1.0 - S) * T).ravel(), W.ravel()], axis=1)


# -- meshes ---------------------------------------------------------------------------------------
def _mesh(shape: Any) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (n, 3) float64, triangles (m, 3) int64) of a ShapeModel, (V, T) pair or trimesh."""
    if hasattr(shape, "distinct_vertices") and hasattr(shape, "triangles") and callable(shape.triangles):
        vertices, _ = shape.distinct_vertices()
        triangles = shape.triangles()
    elif isinstance(shape, tuple) and len(shape) == 2:
        vertices, triangles = shape
    elif hasattr(shape, "vertices") and hasattr(shape, "faces"):
        vertices, triangles = shape.vertices, shape.faces
    else:
        raise TypeError(f"cannot read a triangle mesh from a {type(shape).__name__}")
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or triangles.ndim != 2 or triangles.shape[1] != 3:
        raise SpcwarpError("a mesh needs vertices (n, 3) and triangles (m, 3)")
    if len(triangles) == 0:
        raise SpcwarpError("a mesh needs at least one triangle")
    if triangles.min() < 0 or triangles.max() >= len(vertices):
        raise SpcwarpError("mesh triangle indices out of range")
    if not np.all(np.isfinite(vertices)):
        raise SpcwarpError("mesh vertices must be finite")
    return vertices, triangles.astype(np.int64)


def max_model_degree(n_vertices: int) -> int:
    """Highest degree a model with ``n_vertices`` distinct vertices supports: (N + 1)^2 <= n_vertices."""
    return min(MAX_DEGREE, math.isqrt(max(int(n_vertices), 1)) - 1)


def _check_request(degree: int, ref_radius: float, n_vertices: int) -> None:
    if int(degree) != degree or degree < 0:
        raise SpcwarpError(f"degree must be a non-negative integer, got {degree}")
    limit = max_model_degree(n_vertices)
    if degree > limit:
        raise SpcwarpError(
            f"degree {degree} is too high for a model with {n_vertices} vertices: at most {limit} "
            f"((N + 1)^2 <= vertices; hard cap {MAX_DEGREE})"
        )
    if not (np.isfinite(ref_radius) and ref_radius > 0):
        raise SpcwarpError(f"reference radius must be positive and finite, got {ref_radius}")


def mesh_volume(vertices: np.ndarray, triangles: np.ndarray) -> float:
    """Signed volume of a closed outward mesh, sum of det(a, b, c) / 6 (float64, unit^3)."""
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _finish(
    sum_c: np.ndarray, sum_s: np.ndarray, degree: int, volume: float
) -> tuple[np.ndarray, np.ndarray]:
    """Packed sums of det * w * E_nm -> normalised (C, S) (N + 1, N + 1)."""
    if not volume > 0:
        raise SpcwarpError(f"mesh volume is {volume:g}: triangles must be closed and facing outward")
    n, _ = np.tril_indices(degree + 1)
    scale = 1.0 / ((n + 3.0) * (2.0 * n + 1.0) * volume)
    c = _unpack(sum_c * scale, degree)
    s = _unpack(sum_s * scale, degree)
    s[:, 0] = 0.0
    return c, s


def _block_count(n_triangles: int, degree: int, is_cuda: bool) -> int:
    """Blocks of >= 16 triangles, their partial sums within 256 MiB (CUDA) or 64 MiB (CPU)."""
    budget = (256 if is_cuda else 64) * 2**20 // (16 * n_coefficients(degree))
    return max(1, min(budget, -(-n_triangles // 16)))


AUTO_TOLERANCE = 1e-15
"""``rule="auto"`` accepts a rule when its (estimated) error is below this, per coefficient, relative to
``max(1, r_max / R)^n`` (the size bound of degree-n coefficients of a body within radius r_max)."""


def _rule_degrees(rule: str | int, degree: int) -> list[int]:
    """The rule degrees to try, in order: one for a fixed rule, a ladder 3, 7, 11, ... for ``"auto"``."""
    if rule == "exact":
        return [degree]
    if rule == "auto":
        if degree < 20:  # the exact rule ((N//2 + 1)^2 <= 100 points) costs little more than a climb
            return [degree]
        return [*range(3, degree, 4), degree]
    if isinstance(rule, (int, np.integer)) and not isinstance(rule, bool) and rule >= 0:
        return [int(rule)]
    raise SpcwarpError(f"rule must be 'auto', 'exact' or a non-negative polynomial degree, got {rule!r}")


def mesh_coefficients(
    shape: Any,
    degree: int,
    *,
    ref_radius: float,
    device: str | None = None,
    rule: str | int = "auto",
    kernel: str = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """Fully normalised C_nm, S_nm of a homogeneous closed triangle mesh about its frame's origin.

    Parameters
    ----------
    shape : ShapeModel, ``(vertices (n, 3), triangles (m, 3))`` pair or ``trimesh.Trimesh``
        Closed, outward-facing (right-hand) triangles; any length unit.
    degree : int, highest degree N (checked against :func:`max_model_degree`)
    ref_radius : float, reference radius R in the mesh's length unit (> 0)
    device : str, Warp device (default Warp's); all sums are float64 on the device
    rule : ``"auto"``, ``"exact"`` or int
        The triangle rule. ``"exact"``: exact for polynomials of degree N, so the result is exact for
        the polyhedron (cost grows as N^4 per triangle). An int p: exact to degree p only
        (approximate for p < N). ``"auto"`` (default): for N < 20 the exact rule; above, rules of
        degree 3, 7, 11, ... until two successive ones agree to :data:`AUTO_TOLERANCE` (scaled by
        ``max(1, r_max / R)^n``), or their changes fall so fast that the next change would (geometric
        extrapolation), then the finer one; it jumps to the exact rule once climbing would cost more.
        On fine meshes (small facets against the radius) it is several times faster than ``"exact"``
        and agrees with it to rounding.
    kernel : ``"auto"``, ``"column"`` or ``"chunked"``
        ``"column"``: one thread per (order, triangle block) walks its column of degrees once per rule
        point and accumulates into memory (fastest on CPU, where that memory stays in cache);
        ``"chunked"``: one thread per (order, 8 degrees, block) accumulates in registers at about twice
        the arithmetic (for GPUs). ``"auto"``: chunked on CUDA, column on CPU. Same sums either way.

    Returns
    -------
    C, S : (N + 1, N + 1) float64, ``[n, m]``, zero for m > n; ``C[0, 0] = 1``, ``S[:, 0] = 0``.
    """
    init()
    vertices, triangles = _mesh(shape)
    _check_request(degree, ref_radius, len(vertices))
    degree = int(degree)
    ladder = _rule_degrees(rule, degree)
    dev = wp.get_device(device)
    if kernel not in ("auto", "column", "chunked"):
        raise SpcwarpError(f"kernel must be 'auto', 'column' or 'chunked', got {kernel!r}")
    chunked = kernel == "chunked" or (kernel == "auto" and dev.is_cuda)
    v = vertices / float(ref_radius)
    tab = _tables(degree)
    nt = len(triangles)
    n_blocks = _block_count(nt, degree, dev.is_cuda)
    per_block = -(-nt // n_blocks)
    n_blocks = -(-nt // per_block)
    nc = n_coefficients(degree)
    f64 = wp.float64
    d_v = wp.array(v, dtype=wp.vec3d, device=dev)
    d_t = wp.array(triangles.astype(np.int32), dtype=wp.vec3i, device=dev)
    d_sect = wp.array(tab.sect, dtype=f64, device=dev)
    d_alpha = wp.array(tab.alpha, dtype=f64, device=dev)
    d_beta = wp.array(tab.beta, dtype=f64, device=dev)
    part_c = wp.empty((nc, n_blocks), dtype=f64, device=dev)
    part_s = wp.empty((nc, n_blocks), dtype=f64, device=dev)
    sum_c = wp.empty(nc, dtype=f64, device=dev)
    sum_s = wp.empty(nc, dtype=f64, device=dev)
    a, b, c = (v[triangles[:, i]] for i in range(3))
    volume = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
    n, _ = np.tril_indices(degree + 1)
    scale = max(1.0, float(np.linalg.norm(v, axis=1).max())) ** n

    def run(rule_degree: int) -> tuple[np.ndarray, np.ndarray]:
        d_rule = wp.array(triangle_rule(rule_degree), dtype=wp.vec3d, device=dev)
        inputs = [d_v, d_t, d_rule, per_block, degree, d_sect, d_alpha, d_beta, part_c, part_s]
        if chunked:
            n_chunks = -(-(degree + 1) // kh.CHUNK)
            wp.launch(
                kh.tetra_moments_chunked_kernel,
                dim=(degree + 1, n_chunks, n_blocks),
                inputs=inputs,
                device=dev,
            )
        else:
            part_c.zero_()
            part_s.zero_()
            wp.launch(kh.tetra_moments_kernel, dim=(degree + 1, n_blocks), inputs=inputs, device=dev)
        wp.launch(kh.sum_blocks_kernel, dim=nc, inputs=[part_c, sum_c], device=dev)
        wp.launch(kh.sum_blocks_kernel, dim=nc, inputs=[part_s, sum_s], device=dev)
        return sum_c.numpy().copy(), sum_s.numpy().copy()  # (on CPU .numpy() is a view)

    def normalised(sums):
        # packed coefficients, each divided by its size bound
        return np.concatenate(sums) / np.tile((n + 3.0) * (2.0 * n + 1.0) * volume * scale, 2)

    def points(p: int) -> int:
        return (p // 2 + 1) ** 2

    exact_cost = points(degree)
    sums = run(ladder[0])
    spent = points(ladder[0])
    previous_change = np.inf
    for i, p in enumerate(ladder[1:], start=1):
        if i < len(ladder) - 1 and spent + points(p) >= exact_cost:
            p = degree  # climbing further would cost more than the exact rule: take it
        finer = run(p)
        spent += points(p)
        change = float(np.abs(normalised(finer) - normalised(sums)).max())
        sums = finer
        # accept the finer rule when the change is below tolerance, or when the changes fall fast and
        # the next one (extrapolated geometrically) would be
        if p == degree or (
            change <= AUTO_TOLERANCE
            or (
                np.isfinite(previous_change)
                and change <= 1e-2 * previous_change
                and change * change / previous_change <= AUTO_TOLERANCE
            )
        ):
            break
        previous_change = change
    return _finish(sums[0], sums[1], degree, volume)


# -- fields ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HarmonicField:
    """A gravity field as fully normalised spherical-harmonic coefficients (SI units).

    Attributes
    ----------
    gm : float, GM in m^3/s^2
    ref_radius : float, reference radius R in metres
    C, S : (N + 1, N + 1) float64, fully normalised coefficients ``[n, m]`` (zero for m > n)
    sigma_gm : float, uncertainty of GM, m^3/s^2 (0 when unknown)
    sigma_C, sigma_S : (N + 1, N + 1) float64 or None, coefficient uncertainties
    ref_lon, ref_lat : float, reference longitude and latitude of the table, degrees (SHADR header)
    """

    gm: float
    ref_radius: float
    C: np.ndarray
    S: np.ndarray
    sigma_gm: float = 0.0
    sigma_C: np.ndarray | None = field(default=None)
    sigma_S: np.ndarray | None = field(default=None)
    ref_lon: float = 0.0
    ref_lat: float = 0.0

    def __post_init__(self) -> None:
        c = np.array(self.C, dtype=np.float64)
        s = np.array(self.S, dtype=np.float64)
        if c.ndim != 2 or c.shape[0] != c.shape[1] or s.shape != c.shape:
            raise SpcwarpError(f"C and S must both be (N + 1, N + 1), got {c.shape} and {s.shape}")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(s))):
            raise SpcwarpError("harmonic coefficients must be finite")
        if not (np.isfinite(self.ref_radius) and self.ref_radius > 0):
            raise SpcwarpError(f"reference radius must be positive, got {self.ref_radius}")
        if not np.isfinite(self.gm):
            raise SpcwarpError(f"GM must be finite, got {self.gm}")
        c = np.tril(c)
        s = np.tril(s)
        s[:, 0] = 0.0
        object.__setattr__(self, "C", c)
        object.__setattr__(self, "S", s)
        for name in ("sigma_C", "sigma_S"):
            val = getattr(self, name)
            if val is not None:
                val = np.tril(np.array(val, dtype=np.float64))
                if val.shape != c.shape:
                    raise SpcwarpError(f"{name} must have the shape of C, {c.shape}")
                object.__setattr__(self, name, val)

    @property
    def degree(self) -> int:
        """Highest degree N."""
        return self.C.shape[0] - 1

    def truncated(self, degree: int) -> HarmonicField:
        """The same field up to ``degree`` (<= N) only."""
        if not 0 <= degree <= self.degree:
            raise SpcwarpError(f"cannot truncate a degree-{self.degree} field to degree {degree}")
        k = degree + 1

        def cut(a):
            return None if a is None else a[:k, :k]

        return replace(
            self, C=cut(self.C), S=cut(self.S), sigma_C=cut(self.sigma_C), sigma_S=cut(self.sigma_S)
        )


def homogeneous_field(
    shape: Any,
    degree: int,
    *,
    ref_radius: float,
    density: float,
    unit: str | None = None,
    device: str | None = None,
    rule: str | int = "auto",
) -> HarmonicField:
    """The harmonic field of a homogeneous shape (coefficients by :func:`mesh_coefficients`), in SI units.

    Parameters
    ----------
    shape : ShapeModel (its ``unit`` is used) or a mesh as :func:`mesh_coefficients` takes
    degree : int
    ref_radius : float, reference radius in the shape's unit
    density : float, kg/m^3 (> 0)
    unit : str, the mesh's length unit when ``shape`` has none (``"m"`` or ``"km"``; default ``"m"``)
    device : str, Warp device
    rule : the triangle rule, as :func:`mesh_coefficients`

    Returns
    -------
    HarmonicField with GM = G density volume and R in metres.
    """
    from spcwarp.shape.icq import unit_scale

    if not (np.isfinite(density) and density > 0):
        raise SpcwarpError(f"density must be positive, got {density}")
    scale = unit_scale(getattr(shape, "unit", None) or unit or "m")
    vertices, triangles = _mesh(shape)
    c, s = mesh_coefficients((vertices, triangles), degree, ref_radius=ref_radius, device=device, rule=rule)
    volume = mesh_volume(vertices, triangles) * scale**3
    return HarmonicField(gm=G * density * volume, ref_radius=ref_radius * scale, C=c, S=s)


def _field_arrays(field: HarmonicField, degree: int | None) -> tuple[int, np.ndarray, np.ndarray, _Tables]:
    nmax = field.degree if degree is None else int(degree)
    if not 0 <= nmax <= field.degree:
        raise SpcwarpError(f"degree {degree} outside the field's 0..{field.degree}")
    return nmax, _pack(field.C, nmax), _pack(field.S, nmax), _tables(nmax + 1)


def _points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1:
        p = p.reshape(1, -1)
    if p.ndim != 2 or p.shape[1] != 3:
        raise SpcwarpError(f"points must be (n, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise SpcwarpError("points must be finite")
    if np.any(np.einsum("ij,ij->i", p, p) == 0):
        raise SpcwarpError("a harmonic field cannot be evaluated at the origin")
    return p


def evaluate_field(
    field: HarmonicField, points: np.ndarray, *, degree: int | None = None, device: str | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Potential and acceleration of a harmonic field at points outside its Brillouin sphere (Warp, float64).

    Parameters
    ----------
    field : HarmonicField
    points : (p, 3) float, metres, in the field's body frame (origin the expansion centre)
    degree : int, optional, truncate the series at this degree (default the field's)
    device : str, Warp device

    Returns
    -------
    potential : (p,) float64, J/kg, negative (-GM/r far away)
    acceleration : (p, 3) float64, m/s^2, gravitational acceleration (-grad potential)
    """
    init()
    p = _points(points) / field.ref_radius
    nmax, kc, ks, t = _field_arrays(field, degree)
    dev = wp.get_device(device)
    f64 = wp.float64

    def arr(a):
        return wp.array(np.ascontiguousarray(a, dtype=np.float64), dtype=f64, device=dev)

    nc = n_coefficients(nmax)
    d_pot = wp.zeros(len(p), dtype=f64, device=dev)
    d_grad = wp.zeros(len(p), dtype=wp.vec3d, device=dev)
    wp.launch(
        kh.exterior_field_kernel,
        dim=len(p),
        inputs=[
            wp.array(p, dtype=wp.vec3d, device=dev),
            nmax,
            arr(t.sect),
            arr(t.alpha),
            arr(t.beta),
            arr(kc),
            arr(ks),
            arr(t.grad_z[:nc]),
            arr(t.grad_p[:nc]),
            arr(t.grad_m[:nc]),
            d_pot,
            d_grad,
        ],
        device=dev,
    )
    r = field.ref_radius
    return -field.gm / r * d_pot.numpy(), field.gm / r**2 * d_grad.numpy()


# -- SHADR tables ---------------------------------------------------------------------------------
_SPLIT = re.compile(r"[,\s]+")


def _numbers(text: str, path: str, line: int, what: str) -> list[float]:
    parts = [s for s in _SPLIT.split(text.strip()) if s]
    try:
        vals = [float(s.replace("D", "E").replace("d", "e")) for s in parts]
    except ValueError as exc:
        raise InputFileError(path, f"{what}: not a number ({exc})", line) from None
    if not all(math.isfinite(v) for v in vals):
        raise InputFileError(path, f"{what}: non-finite value", line)
    return vals


def _integer(value: float, path: str, line: int, name: str) -> int:
    if value != int(value):
        raise InputFileError(path, f"{name} must be an integer, got {value}", line)
    return int(value)


class TruncatedTableWarning(UserWarning):
    """A SHADR table read with ``allow_truncated=True`` lacks coefficients (they were set to zero)."""


def _missing_text(missing: list[tuple[int, int]], degree: int, order: int, required: int) -> str:
    first = ", ".join(f"({n}, {m})" for n, m in missing[:3]) + (", ..." if len(missing) > 3 else "")
    return (
        f"{len(missing)} of the {required} coefficients of degrees 2..{degree} (order {order}) that the "
        f"header announces are missing: {first}"
    )


def read_shadr(path: str | os.PathLike, *, allow_truncated: bool = False) -> HarmonicField:
    """Read a gravity field from a PDS SHADR-style text table.

    Format: a header line ``R (km), GM (km^3/s^2), sigma GM, degree, order, normalisation state
    (1 = fully normalised, 0 = unnormalised), reference longitude, reference latitude`` (the last two
    optional), then one row per coefficient ``n, m, C, S[, sigma C, sigma S]``, comma or whitespace
    separated (Fortran ``D`` exponents accepted). Degrees 0 and 1 may be left out (C_00 = 1 and the
    degree-1 terms zero unless given, as many published tables do); every other coefficient the header
    announces, ``2 <= n <= degree``, ``m <= min(n, order)``, must be present: a table that lacks some
    (a file cut short, most often) is refused unless ``allow_truncated``, and then they are zero and a
    :class:`TruncatedTableWarning` says how many. Unnormalised tables are converted to fully normalised
    ones.

    Parameters
    ----------
    path : the table
    allow_truncated : bool, keyword-only
        Accept a table with missing coefficients (read as zero, with a warning).

    Returns
    -------
    HarmonicField in SI units.

    Raises
    ------
    InputFileError naming the file and line of a malformed header or row, or naming the missing
    coefficients of a truncated table.
    """
    path = str(path)
    try:
        text = Path(path).read_text()
    except UnicodeDecodeError:
        raise InputFileError(path, "not a text file") from None
    lines = text.splitlines()
    header_line = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if header_line is None:
        raise InputFileError(path, "empty file")
    h = _numbers(lines[header_line], path, header_line + 1, "header")
    if len(h) < 6:
        raise InputFileError(
            path,
            f"header has {len(h)} fields; need reference radius, GM, sigma GM, degree, order, normalisation",
            header_line + 1,
        )
    radius_km, gm_km, sgm_km = h[0], h[1], h[2]
    degree = _integer(h[3], path, header_line + 1, "degree")
    order = _integer(h[4], path, header_line + 1, "order")
    state = _integer(h[5], path, header_line + 1, "normalisation state")
    if not radius_km > 0:
        raise InputFileError(path, f"reference radius must be positive, got {radius_km}", header_line + 1)
    if degree < 0 or order < 0 or order > degree:
        raise InputFileError(path, f"bad degree/order {degree}/{order}", header_line + 1)
    if degree > MAX_TABLE_DEGREE:
        raise InputFileError(
            path, f"degree {degree} is above the {MAX_TABLE_DEGREE} that spcwarp reads", header_line + 1
        )
    if state not in (0, 1):
        raise InputFileError(path, f"normalisation state must be 0 or 1, got {state}", header_line + 1)
    size = degree + 1
    c = np.zeros((size, size))
    s = np.zeros((size, size))
    sc = np.zeros((size, size))
    ss = np.zeros((size, size))
    seen = np.zeros((size, size), dtype=bool)
    for i in range(header_line + 1, len(lines)):
        if not lines[i].strip():
            continue
        vals = _numbers(lines[i], path, i + 1, "row")
        if len(vals) not in (4, 6):
            raise InputFileError(
                path, f"row has {len(vals)} fields; expected n, m, C, S[, sigma C, sigma S]", i + 1
            )
        n = _integer(vals[0], path, i + 1, "degree n")
        m = _integer(vals[1], path, i + 1, "order m")
        if not (0 <= m <= n <= degree) or m > order:
            raise InputFileError(path, f"(n, m) = ({n}, {m}) outside degree {degree} / order {order}", i + 1)
        if seen[n, m]:
            raise InputFileError(path, f"duplicate coefficient (n, m) = ({n}, {m})", i + 1)
        seen[n, m] = True
        c[n, m], s[n, m] = vals[2], vals[3]
        if len(vals) == 6:
            sc[n, m], ss[n, m] = vals[4], vals[5]
    required = [(n, m) for n in range(2, size) for m in range(min(n, order) + 1)]
    missing = [(n, m) for n, m in required if not seen[n, m]]
    if missing:
        text = _missing_text(missing, degree, order, len(required))
        if not allow_truncated:
            raise InputFileError(
                path,
                f"truncated table: {text}; pass --allow-truncated (allow_truncated=True) to read them as zero",
            )
        warnings.warn(f"{path}: truncated table: {text}; read as zero", TruncatedTableWarning, stacklevel=2)
    if not seen[0, 0]:
        c[0, 0] = 1.0
    if state == 0:
        for n in range(size):
            for m in range(n + 1):
                k = normalisation(n, m)
                c[n, m] /= k
                s[n, m] /= k
                sc[n, m] /= k
                ss[n, m] /= k
    lon = h[6] if len(h) > 6 else 0.0
    lat = h[7] if len(h) > 7 else 0.0
    try:
        return HarmonicField(
            gm=gm_km * 1e9,
            ref_radius=radius_km * 1e3,
            C=c,
            S=s,
            sigma_gm=sgm_km * 1e9,
            sigma_C=sc,
            sigma_S=ss,
            ref_lon=lon,
            ref_lat=lat,
        )
    except ValueError as exc:
        raise InputFileError(path, str(exc)) from None


def format_shadr(field: HarmonicField) -> str:
    """SHADR text of a field (fully normalised, km and km^3/s^2, 17 significant digits: exact round trip)."""

    def e(v: float) -> str:
        return f"{v: .16E}"

    n_deg = field.degree
    rows = [
        ",".join(
            [
                e(field.ref_radius / 1e3),
                e(field.gm / 1e9),
                e(field.sigma_gm / 1e9),
                f"{n_deg:5d}",
                f"{n_deg:5d}",
            ]
            + ["    1", e(field.ref_lon), e(field.ref_lat)]
        )
    ]
    sc = field.sigma_C if field.sigma_C is not None else np.zeros_like(field.C)
    ss = field.sigma_S if field.sigma_S is not None else np.zeros_like(field.S)
    for n in range(n_deg + 1):
        for m in range(n + 1):
            rows.append(
                ",".join([f"{n:5d}", f"{m:5d}", e(field.C[n, m]), e(field.S[n, m]), e(sc[n, m]), e(ss[n, m])])
            )
    return "\n".join(rows) + "\n"


def write_shadr(path: str | os.PathLike, field: HarmonicField) -> None:
    """Write ``field`` as a SHADR table (see :func:`read_shadr`), atomically."""
    write_text(path, format_shadr(field))


# -- difference map -------------------------------------------------------------------------------
@dataclass(frozen=True)
class AnomalyMap:
    """Radial gravity of a measured field minus a homogeneous model on a sphere (Bouguer anomaly).

    Attributes
    ----------
    lon : (nlon,) float64, east longitude of the cell centres, degrees, in (-180, 180)
    lat : (nlat,) float64, latitude of the cell centres, degrees, in (-90, 90)
    radius : float, metres, radius of the sphere
    measured, model : (nlat, nlon) float64, radial gravity -a . r_hat (m/s^2, positive downwards)
    degree : int, the degree both series were truncated to
    """

    lon: np.ndarray
    lat: np.ndarray
    radius: float
    measured: np.ndarray
    model: np.ndarray
    degree: int

    @property
    def anomaly(self) -> np.ndarray:
        """(nlat, nlon) measured minus model radial gravity, m/s^2."""
        return self.measured - self.model

    def summary(self) -> dict:
        """Min, max, mean and RMS of the anomaly in mGal, with the grid and radius."""
        a = self.anomaly / MGAL
        return {
            "radius_m": self.radius,
            "degree": self.degree,
            "n_lon": int(self.lon.size),
            "n_lat": int(self.lat.size),
            "anomaly_min_mgal": float(a.min()),
            "anomaly_max_mgal": float(a.max()),
            "anomaly_mean_mgal": float(a.mean()),
            "anomaly_rms_mgal": float(np.sqrt(np.mean(a * a))),
        }


def sphere_grid(radius: float, *, step_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell-centred lon/lat grid on a sphere.

    Returns
    -------
    lon : (nlon,) degrees; lat : (nlat,) degrees; points : (nlat, nlon, 3) float64 in radius's unit
    """
    if not (np.isfinite(step_deg) and 0 < step_deg <= 90):
        raise SpcwarpError(f"grid step must be in (0, 90] degrees, got {step_deg}")
    nlon = max(1, round(360.0 / step_deg))
    nlat = max(1, round(180.0 / step_deg))
    lon = -180.0 + (np.arange(nlon) + 0.5) * 360.0 / nlon
    lat = -90.0 + (np.arange(nlat) + 0.5) * 180.0 / nlat
    lo, la = np.meshgrid(np.radians(lon), np.radians(lat))
    pts = radius * np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], axis=-1)
    return lon, lat, pts


def radial_gravity(
    field: HarmonicField, points: np.ndarray, *, degree: int | None = None, device: str | None = None
) -> np.ndarray:
    """-a . r_hat at points (m/s^2, positive towards the origin): (p,) float64."""
    p = _points(points)
    _, acc = evaluate_field(field, p, degree=degree, device=device)
    return -np.einsum("ij,ij->i", acc, p) / np.linalg.norm(p, axis=1)


def bouguer_anomaly(
    measured: HarmonicField,
    model: HarmonicField,
    *,
    radius: float,
    step_deg: float = 2.0,
    degree: int | None = None,
    device: str | None = None,
) -> AnomalyMap:
    """Measured minus homogeneous-model radial gravity on a sphere (the paper's Fig. 10).

    Parameters
    ----------
    measured, model : HarmonicField, same body frame
    radius : float, metres, sphere radius (outside both Brillouin spheres)
    step_deg : float, grid spacing in degrees
    degree : int, optional, degree both series are cut at (default the lower of the two degrees)
    device : str, Warp device

    Returns
    -------
    AnomalyMap
    """
    if not (np.isfinite(radius) and radius > 0):
        raise SpcwarpError(f"radius must be positive, got {radius}")
    common = min(measured.degree, model.degree)
    deg = common if degree is None else int(degree)
    if not 0 <= deg <= common:
        raise SpcwarpError(f"degree {degree} outside 0..{common} (the lower degree of the two fields)")
    lon, lat, pts = sphere_grid(radius, step_deg=step_deg)
    flat = pts.reshape(-1, 3)
    gm_ = radial_gravity(measured, flat, degree=deg, device=device).reshape(pts.shape[:2])
    gh_ = radial_gravity(model, flat, degree=deg, device=device).reshape(pts.shape[:2])
    return AnomalyMap(lon=lon, lat=lat, radius=float(radius), measured=gm_, model=gh_, degree=deg)


def anomaly_figure(path: str | os.PathLike, amap: AnomalyMap, *, title: str = "Bouguer anomaly") -> None:
    """PNG of the anomaly map in mGal (equirectangular lon/lat), written atomically."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    a = amap.anomaly / MGAL
    lim = float(np.max(np.abs(a))) or 1.0
    fig, ax = plt.subplots(figsize=(8, 4.4))
    im = ax.imshow(
        a, origin="lower", extent=[-180, 180, -90, 90], cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="auto"
    )
    ax.set_xlabel("east longitude (deg)")
    ax.set_ylabel("latitude (deg)")
    ax.set_title(f"{title}, r = {amap.radius / 1e3:.4g} km, degree {amap.degree}")
    fig.colorbar(im, ax=ax, label="measured - homogeneous (mGal)")
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)


def write_anomaly_csv(path: str | os.PathLike, amap: AnomalyMap) -> None:
    """CSV ``lon_deg, lat_deg, measured_mgal, model_mgal, anomaly_mgal`` (one row per cell), atomically."""
    lo, la = np.meshgrid(amap.lon, amap.lat)
    cols = [lo, la, amap.measured / MGAL, amap.model / MGAL, amap.anomaly / MGAL]
    rows = np.stack([c.ravel() for c in cols], axis=1)
    lines = ["lon_deg,lat_deg,measured_mgal,model_mgal,anomaly_mgal"]
    lines += [",".join(f"{v:.10g}" for v in r) for r in rows]
    write_text(path, "\n".join(lines) + "\n")


__all__ = [
    "G",
    "MAX_DEGREE",
    "MAX_TABLE_DEGREE",
    "MGAL",
    "AnomalyMap",
    "HarmonicField",
    "TruncatedTableWarning",
    "anomaly_figure",
    "bouguer_anomaly",
    "evaluate_field",
    "format_shadr",
    "homogeneous_field",
    "max_model_degree",
    "mesh_coefficients",
    "mesh_volume",
    "normalisation",
    "packed_index",
    "radial_gravity",
    "read_shadr",
    "sphere_grid",
    "triangle_rule",
    "write_anomaly_csv",
    "write_shadr",
]
