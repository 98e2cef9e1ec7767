"""Spherical-harmonic gravity of a homogeneous shape model, harmonic field evaluation and the Bouguer
anomaly map (docs/method.md section 8; Gaskell et al. 2008, Fig. 10).

The field type :class:`~spcwarp.core.harmonicfield.HarmonicField` is in :mod:`spcwarp.core.harmonicfield`,
SHADR tables in :mod:`spcwarp.io.shadr`, the anomaly CSV in :mod:`spcwarp.io.gravityfiles` and its PNG in
:mod:`spcwarp.viz.gravity`.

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

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.harmonicfield import MGAL, HarmonicField
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.runtime import init
from spcwarp.core.shapemodel import unit_scale
from spcwarp.gravity.constants import G
from spcwarp.kernels.gravity import harmonics as kh

MAX_DEGREE = 200
"""Highest degree :func:`mesh_coefficients` computes: the exact rule then needs ~10^4 points per triangle."""


# -- indexing and recursion tables ------------------------------------------------------------------
def n_coefficients(degree: int) -> int:
    """Number of (n, m) pairs with 0 <= m <= n <= degree: (N + 1)(N + 2) / 2.

    Examples
    --------
    >>> from spcwarp.gravity.harmonics import n_coefficients
    >>> n_coefficients(0), n_coefficients(2)
    (1, 6)
    """
    return (degree + 1) * (degree + 2) // 2


def packed_index(n: int | np.ndarray, m: int | np.ndarray) -> int | np.ndarray:
    """Packed lower-triangle index k = n (n + 1) / 2 + m of coefficient (n, m), m <= n.

    Examples
    --------
    >>> from spcwarp.gravity.harmonics import packed_index
    >>> packed_index(0, 0), packed_index(2, 1), packed_index(2, 2)
    (0, 4, 5)
    """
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

    Examples
    --------
    >>> from spcwarp.gravity.harmonics import triangle_rule
    >>> rule = triangle_rule(3)
    >>> rule.shape, round(float(rule[:, 2].sum()), 15)
    ((4, 3), 0.5)
    >>> round(float((rule[:, 2] * rule[:, 0] ** 3).sum()), 15)  # integral of u^3 over the triangle
    0.05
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
def _mesh(shape: Any) -> TriangleMesh:
    """``shape`` as a :class:`~spcwarp.core.mesh.TriangleMesh` in the shape's own length unit.

    Unit rule: harmonics are computed in the unit the vertices are given in, never converted. An ICQ
    ``ShapeModel`` (anything with ``to_mesh`` and ``unit``) gives ``shape.to_mesh(unit=shape.unit)``, so
    a model in km is integrated in km (``ref_radius`` in km, as it always was); everything else goes
    through :meth:`TriangleMesh.coerce` (a TriangleMesh, a ``(vertices, triangles)`` pair, a
    ``trimesh.Trimesh``), its vertices taken as they are, in the unit the caller states.

    Raises
    ------
    SpcwarpError
        For anything that is not a triangle mesh, or a mesh with bad shapes, indices or values.
    """
    if hasattr(shape, "to_mesh") and hasattr(shape, "unit"):
        return shape.to_mesh(unit=shape.unit, albedo=False)  # geometry only: any 4th column is ignored
    return TriangleMesh.coerce(shape)


def max_model_degree(n_vertices: int) -> int:
    """Highest degree a model with ``n_vertices`` distinct vertices supports: (N + 1)^2 <= n_vertices.

    Examples
    --------
    >>> from spcwarp.gravity.harmonics import max_model_degree
    >>> max_model_degree(6 * 4**2 + 2), max_model_degree(6 * 512**2 + 2)  # ICQ q = 4; q = 512 is capped
    (8, 200)
    """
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
    """Signed volume of a closed outward mesh, sum of det(a, b, c) / 6 (float64, unit^3).

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.harmonics import mesh_volume
    >>> mesh = ShapeModel.from_cube(2, 1.0, unit="km").to_mesh(unit="km")
    >>> round(mesh_volume(mesh.vertices, mesh.triangles), 12)
    8.0
    """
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
    shape : TriangleMesh, ShapeModel, ``(vertices (n, 3), triangles (m, 3))`` pair or ``trimesh.Trimesh``
        Closed, outward-facing (right-hand) triangles; any length unit, kept as given: a ShapeModel is
        integrated in its own ``unit`` (``to_mesh(unit=model.unit)``, not metres).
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

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.harmonics import mesh_coefficients
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> C, S = mesh_coefficients(m, 2, ref_radius=1.0, device="cpu")  # R = 1 km, the model's unit
    >>> C.shape, round(float(C[0, 0]), 12), round(float(C[2, 0]), 6), round(float(C[2, 2]), 6)
    ((3, 3), 1.0, -0.03462, 0.021743)
    >>> bool(np.allclose(C[1], 0.0) and np.allclose(S, 0.0))  # centred and symmetric
    True
    """
    init()
    mesh = _mesh(shape)
    vertices, triangles = mesh.vertices, mesh.triangles
    _check_request(degree, ref_radius, len(vertices))
    return _coefficients(vertices, triangles, int(degree), float(ref_radius), device, rule, kernel)


def _coefficients(
    vertices: np.ndarray,
    triangles: np.ndarray,
    degree: int,
    ref_radius: float,
    device: str | None,
    rule: str | int,
    kernel: str,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`mesh_coefficients` without the degree limit (exact moments of any closed mesh, e.g. for
    the far-field series of :mod:`spcwarp.gravity.farfield`)."""
    init()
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

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.harmonics import homogeneous_field
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> field = homogeneous_field(m, 2, ref_radius=1.0, density=2000.0, device="cpu")
    >>> field.degree, field.ref_radius, round(field.gm, 4)  # m^3/s^2
    (2, 1000.0, 244.0732)
    """
    if not (np.isfinite(density) and density > 0):
        raise SpcwarpError(f"density must be positive, got {density}")
    scale = unit_scale(getattr(shape, "unit", None) or unit or "m")
    mesh = _mesh(shape)
    c, s = mesh_coefficients(mesh, degree, ref_radius=ref_radius, device=device, rule=rule)
    volume = mesh_volume(mesh.vertices, mesh.triangles) * scale**3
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

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.harmonics import evaluate_field, homogeneous_field
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> field = homogeneous_field(m, 2, ref_radius=1.0, density=2000.0, device="cpu")
    >>> potential, acceleration = evaluate_field(field, [[3000.0, 0.0, 0.0], [0.0, 0.0, 2000.0]], device="cpu")
    >>> np.round(potential, 6).tolist(), np.round(np.linalg.norm(acceleration, axis=1), 9).tolist()
    ([-0.082088, -0.119675], [2.785e-05, 5.7476e-05])
    >>> round(float(evaluate_field(field, [[3000.0, 0.0, 0.0]], degree=0, device="cpu")[0][0]), 6)  # -GM / r
    -0.081358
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

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.gravity.harmonics import AnomalyMap
    >>> amap = AnomalyMap(lon=np.array([0.0]), lat=np.array([0.0]), radius=3000.0,
    ...                   measured=np.full((1, 1), 3e-5), model=np.full((1, 1), 2e-5), degree=2)
    >>> round(float(amap.anomaly[0, 0]), 12), round(amap.summary()["anomaly_rms_mgal"], 9)  # 1 mGal
    (1e-05, 1.0)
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

    Examples
    --------
    >>> from spcwarp.gravity.harmonics import sphere_grid
    >>> lon, lat, points = sphere_grid(3000.0, step_deg=30.0)
    >>> lon.tolist()[:3], lat.tolist(), points.shape  # cell centres
    ([-165.0, -135.0, -105.0], [-75.0, -45.0, -15.0, 15.0, 45.0, 75.0], (6, 12, 3))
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
    """-a . r_hat at points (m/s^2, positive towards the origin): (p,) float64.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.harmonics import homogeneous_field, radial_gravity
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> field = homogeneous_field(m, 2, ref_radius=1.0, density=2000.0, device="cpu")
    >>> np.round(radial_gravity(field, [[3000.0, 0.0, 0.0], [0.0, 0.0, 2000.0]], device="cpu"), 9).tolist()
    [2.785e-05, 5.7476e-05]
    """
    p = _points(points)
    _, acc = evaluate_field(field, p, degree=degree, device=device)
    return -np.einsum("ij,ij->i", acc, p) / np.linalg.norm(p, axis=1)


def _without_low_degrees(field: HarmonicField, min_degree: int) -> HarmonicField:
    """The field with the coefficients of degree < ``min_degree`` set to zero (C_00 too)."""
    c, s = field.C.copy(), field.S.copy()
    c[:min_degree] = 0.0
    s[:min_degree] = 0.0
    return dataclasses.replace(field, C=c, S=s)


def bouguer_anomaly(
    measured: HarmonicField,
    model: HarmonicField,
    *,
    radius: float,
    step_deg: float = 2.0,
    degree: int | None = None,
    min_degree: int = 0,
    device: str | None = None,
) -> AnomalyMap:
    """Measured minus homogeneous-model radial gravity on a sphere (the paper's Fig. 10).

    Parameters
    ----------
    measured, model : HarmonicField, same body frame
    radius : float, metres, sphere radius (outside both Brillouin spheres; inside, the series may
        diverge and the map is only as good as its convergence: the paper's Fig. 10 is at 16 km on Eros,
        inside its 17.6 km Brillouin sphere)
    step_deg : float, grid spacing in degrees
    degree : int, optional, degree both series are cut at (default the lower of the two degrees)
    min_degree : int, the terms of lower degree are left out of both series (the paper's Fig. 10: 2,
        "harmonics L = 2 to L = 6")
    device : str, Warp device

    Returns
    -------
    AnomalyMap

    Examples
    --------
    A "measured" field of the same shape 5 % denser than the model:

    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.harmonics import bouguer_anomaly, homogeneous_field
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> model = homogeneous_field(m, 2, ref_radius=1.0, density=2000.0, device="cpu")
    >>> measured = homogeneous_field(m, 2, ref_radius=1.0, density=2100.0, device="cpu")
    >>> amap = bouguer_anomaly(measured, model, radius=3000.0, step_deg=30.0, device="cpu")
    >>> amap.anomaly.shape, amap.degree, round(amap.summary()["anomaly_mean_mgal"], 4)
    ((6, 12), 2, 0.1347)
    """
    if not (np.isfinite(radius) and radius > 0):
        raise SpcwarpError(f"radius must be positive, got {radius}")
    common = min(measured.degree, model.degree)
    deg = common if degree is None else int(degree)
    if not 0 <= deg <= common:
        raise SpcwarpError(f"degree {degree} outside 0..{common} (the lower degree of the two fields)")
    if not 0 <= int(min_degree) <= deg:
        raise SpcwarpError(f"minimum degree {min_degree} outside 0..{deg}")
    if min_degree > 0:
        measured, model = (_without_low_degrees(f, int(min_degree)) for f in (measured, model))
    lon, lat, pts = sphere_grid(radius, step_deg=step_deg)
    flat = pts.reshape(-1, 3)
    gm_ = radial_gravity(measured, flat, degree=deg, device=device).reshape(pts.shape[:2])
    gh_ = radial_gravity(model, flat, degree=deg, device=device).reshape(pts.shape[:2])
    return AnomalyMap(lon=lon, lat=lat, radius=float(radius), measured=gm_, model=gh_, degree=deg)


__all__ = [
    "G",
    "MAX_DEGREE",
    "AnomalyMap",
    "bouguer_anomaly",
    "evaluate_field",
    "homogeneous_field",
    "max_model_degree",
    "mesh_coefficients",
    "mesh_volume",
    "packed_index",
    "radial_gravity",
    "sphere_grid",
    "triangle_rule",
]
