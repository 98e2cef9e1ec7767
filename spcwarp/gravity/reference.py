"""Float64 numpy references of the gravity stage: the exact polyhedron (Werner & Scheeres), the cell-model field (Eq. 15-17) and the spherical-harmonic coefficients and field.

The production code never calls these; tests check the Warp kernels against them and benchmarks time them as baselines.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.harmonicfield import HarmonicField
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.gravity.cells import (
    _GAUSS,
    GravityCellModel,
    GravityField,
    GravitySettings,
    _as_model,
    _check_inputs,
)
from spcwarp.gravity.constants import SURFACE_TOLERANCE
from spcwarp.gravity.harmonics import (
    _field_arrays,
    _finish,
    _mesh,
    _points,
    _rule_degrees,
    _tables,
    n_coefficients,
    packed_index,
    triangle_rule,
)
from spcwarp.gravity.polyhedron import G, PolyhedronField, _check_points, face_geometry, face_integrals


def polyhedron_field_reference(
    vertices: np.ndarray,
    faces: np.ndarray,
    points: np.ndarray,
    *,
    density: float,
    chunk_elements: int = 4_000_000,
) -> PolyhedronField:
    """The Werner & Scheeres sum of :func:`spcwarp.gravity.polyhedron.polyhedron_field` in float64 numpy.

    The same per-face formula, limits and surface test (faces whose plane passes within
    ``SURFACE_TOLERANCE`` times the Brillouin radius of the point are left out of the solid-angle sum, and
    the point is on the surface if it lies on such a face), but the direct sum at every distance: its
    rounding error grows as ~1e-15 (r / R)^3 (8e-7 at 1e3 Brillouin radii), so far away it is no
    reference (the tests use the point mass there).

    Parameters
    ----------
    vertices : (nv, 3) float, metres; faces : (nf, 3) int, outward
    points : (n, 3) float, metres
    density : float, kg/m^3
    chunk_elements : int, keyword-only; at most this many point-face pairs are held at once

    Returns
    -------
    PolyhedronField

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.polyhedron import polyhedron_field
    >>> from spcwarp.gravity.reference import polyhedron_field_reference
    >>> cube = ShapeModel.from_cube(1, 1.0).to_mesh()  # [-1, 1]^3, metres
    >>> points = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [10.0, 0.0, 0.0]]
    >>> ref = polyhedron_field_reference(cube.vertices, cube.triangles, points, density=1000.0)
    >>> warp = polyhedron_field(cube.vertices, cube.triangles, points, density=1000.0, device="cpu")
    >>> ref.inside.tolist(), bool(np.allclose(ref.potential, warp.potential, rtol=1e-13))
    ([True, False, False], True)
    """
    geo = face_geometry(vertices, faces)
    pts = _check_points(points)
    used = np.asarray(vertices, dtype=np.float64)[np.unique(np.asarray(faces))]
    centre = used.mean(axis=0)
    tol = SURFACE_TOLERANCE * float(np.linalg.norm(used - centre, axis=1).max())
    corners = [geo[k] - centre for k in ("c1", "c2", "c3")]
    n, m_e, len_e = geo["normal"], [geo["m1"], geo["m2"], geo["m3"]], geo["length"].T
    nf = len(n)
    chunk = max(1, chunk_elements // max(nf, 1))
    U = np.empty(len(pts))
    g = np.empty((len(pts), 3))
    omega_sum = np.empty(len(pts))
    on = np.empty(len(pts), dtype=bool)
    for s in range(0, len(pts), chunk):
        R = (pts[s : s + chunk] - centre)[:, None, :]
        r = [c[None] - R for c in corners]  # (c, nf, 3)
        d = [np.linalg.norm(x, axis=-1) for x in r]
        h = np.einsum("fk,cfk->cf", n, r[0])
        edge_sum = np.zeros(h.shape)
        inner = np.ones(h.shape, dtype=bool)
        for k in range(3):
            a, b = d[k], d[(k + 1) % 3]
            den = a + b - len_e[k][None]
            with np.errstate(divide="ignore", invalid="ignore"):
                L = np.where(den > 0, np.log1p(2.0 * len_e[k][None] / np.where(den > 0, den, 1.0)), 0.0)
            me_r = np.einsum("fk,cfk->cf", m_e[k], r[k])
            edge_sum += me_r * L  # on the edge line (den = 0) m_e . r = 0 and the limit is 0
            inner &= me_r >= -tol
        triple = np.einsum("cfk,cfk->cf", r[0], np.cross(r[1], r[2]))
        denom = (
            d[0] * d[1] * d[2]
            + d[0] * np.einsum("cfk,cfk->cf", r[1], r[2])
            + d[1] * np.einsum("cfk,cfk->cf", r[2], r[0])
            + d[2] * np.einsum("cfk,cfk->cf", r[0], r[1])
        )
        omega = 2.0 * np.arctan2(triple, denom)
        I = edge_sum - h * omega
        U[s : s + chunk] = -0.5 * G * density * np.sum(h * I, axis=1)
        g[s : s + chunk] = -G * density * (I @ n)
        planar = np.abs(h) <= tol
        omega_sum[s : s + chunk] = np.where(planar, 0.0, omega).sum(axis=1)
        on[s : s + chunk] = (planar & inner).any(axis=1)
    return PolyhedronField(U, g, omega_sum, on)


def _gauss_np(v, a, x0, y0, w, r):
    """2 x 2 Gauss sums over sub-cells (broadcasting): (u (...), w (..., 3)); v (..., 4, 3), a (..., 3, 3)."""
    u = 0.0
    acc = 0.0
    x0 = np.asarray(x0, dtype=np.float64)[..., None]
    y0 = np.asarray(y0, dtype=np.float64)[..., None]
    w = np.asarray(w, dtype=np.float64)[..., None]
    for gx in _GAUSS:
        for gy in _GAUSS:
            x = x0 + w * gx
            y = y0 + w * gy
            p = v[..., 0, :] + v[..., 1, :] * x + v[..., 2, :] * y + v[..., 3, :] * (x * y) - r
            da = a[..., 0, :] + a[..., 1, :] * x + a[..., 2, :] * y
            inv = 1.0 / np.linalg.norm(p, axis=-1)
            u = u + np.einsum("...k,...k->...", da, p) * inv
            acc = acc + da * inv[..., None]
    wt = 0.25 * w[..., 0] ** 2
    return u * wt, acc * wt[..., None]


def gravity_field_reference(
    model: GravityCellModel | ShapeModel,
    points: np.ndarray,
    *,
    density: float,
    settings: GravitySettings = GravitySettings(),
    max_pairs: int = 1_000_000,
) -> GravityField:
    """The same sum as :func:`gravity_field` (2 x 2 Gauss, same subdivision test) in float64 numpy.

    Cell-level pairs are vectorised in chunks of ``max_pairs``; pairs that need subdivision are refined
    breadth-first, all pieces of one level at once. Same parameters and result as :func:`gravity_field`.

    References
    ----------
    Gaskell et al. (2008), Eq. 15-17.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.cells import gravity_field
    >>> from spcwarp.gravity.reference import gravity_field_reference
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> points = [[3000.0, 0.0, 0.0], [0.0, 0.0, 2000.0]]
    >>> ref = gravity_field_reference(m, points, density=2000.0)
    >>> warp = gravity_field(m, points, density=2000.0, device="cpu")
    >>> np.round(ref.potential, 6).tolist(), bool(np.allclose(warp.potential, ref.potential, rtol=1e-6))
    ([-0.0821, -0.119767], True)
    """
    cells = _as_model(model)
    pts = _check_inputs(points, density)
    R = pts - cells.origin
    centre, size = cells.centre, cells.size
    ang2 = settings.angle**2
    u_sum = np.zeros(len(R))
    w_sum = np.zeros((len(R), 3))
    step = max(1, max_pairs // cells.n)
    v, a = cells.v, cells.a
    for s in range(0, len(R), step):
        r = R[s : s + step, None, :]
        dc = centre[None] - r
        far = (size[None] ** 2 <= ang2 * np.einsum("pck,pck->pc", dc, dc)) | (settings.max_depth == 0)
        u, w = _gauss_np(v[None], a[None], 0.0, 0.0, 1.0, r)
        u_sum[s : s + step] += np.where(far, u, 0.0).sum(axis=1)
        w_sum[s : s + step] += np.where(far[..., None], w, 0.0).sum(axis=1)
        pi, ci = np.nonzero(~far)
        pi = pi + s
        # level-1 children of every near pair
        ix = np.tile([0, 1, 0, 1], len(pi))
        iy = np.tile([0, 0, 1, 1], len(pi))
        pi, ci = np.repeat(pi, 4), np.repeat(ci, 4)
        dep = 1
        while len(pi):
            wl = 0.5**dep
            x0, y0 = ix * wl, iy * wl
            vv, aa, rr = v[ci], a[ci], R[pi]

            def at(x, y, vv=vv):
                return vv[:, 0] + vv[:, 1] * x[:, None] + vv[:, 2] * y[:, None] + vv[:, 3] * (x * y)[:, None]

            c00, c10, c01, c11 = at(x0, y0), at(x0 + wl, y0), at(x0, y0 + wl), at(x0 + wl, y0 + wl)
            s2 = np.maximum(((c11 - c00) ** 2).sum(1), ((c10 - c01) ** 2).sum(1))
            dc = 0.25 * (c00 + c10 + c01 + c11) - rr
            near = s2 > ang2 * (dc**2).sum(1)
            split = near & (dep < settings.max_depth)
            leaf = ~near
            u, w = _gauss_np(vv[leaf], aa[leaf], x0[leaf], y0[leaf], np.full(leaf.sum(), wl), rr[leaf])
            np.add.at(u_sum, pi[leaf], u)
            np.add.at(w_sum, pi[leaf], w)
            flat = near & ~split  # deepest level and still close: two flat triangles, exactly
            if flat.any():
                r_ = rr[flat][:, None, :]
                tri_a = np.stack([c00[flat], c00[flat]], 1) - r_
                tri_b = np.stack([c01[flat], c11[flat]], 1) - r_
                tri_c = np.stack([c11[flat], c10[flat]], 1) - r_
                u, w = face_integrals(tri_a, tri_b, tri_c)
                np.add.at(u_sum, pi[flat], u.sum(1))
                np.add.at(w_sum, pi[flat], w.sum(1))
            k = np.nonzero(split)[0]
            pi, ci = np.repeat(pi[k], 4), np.repeat(ci[k], 4)
            ix = np.repeat(2 * ix[k], 4) + np.tile([0, 1, 0, 1], len(k))
            iy = np.repeat(2 * iy[k], 4) + np.tile([0, 0, 1, 1], len(k))
            dep += 1
    gr = G * density
    return GravityField(-0.5 * gr * u_sum, -gr * w_sum)


def solid_harmonics_reference(points: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Regular solid harmonics ``r^n Pbar_nm(sin phi) (cos m lambda, sin m lambda)`` (numpy float64).

    Parameters
    ----------
    points : (p, 3) float, any length unit (dimensionless if scaled by the reference radius)
    degree : int, highest degree N

    Returns
    -------
    ec, es : (p, (N + 1)(N + 2) / 2) float64, packed by :func:`packed_index`

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.gravity.reference import solid_harmonics_reference
    >>> ec, es = solid_harmonics_reference([[0.0, 0.0, 2.0]], 2)  # on the z axis: m = 0 terms only
    >>> np.round(ec, 6).tolist(), bool((es == 0).all())  # (0,0), (1,0), (1,1), (2,0), (2,1), (2,2)
    ([[1.0, 3.464102, 0.0, 8.944272, 0.0, 0.0]], True)
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    t = _tables(degree)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    r2 = x * x + y * y + z * z
    nc = n_coefficients(degree)
    ec = np.zeros((p.shape[0], nc))
    es = np.zeros((p.shape[0], nc))
    sr, si = np.ones_like(x), np.zeros_like(x)
    for m in range(degree + 1):
        if m > 0:
            sr, si = t.sect[m] * (sr * x - si * y), t.sect[m] * (sr * y + si * x)
        k = packed_index(m, m)
        ec[:, k], es[:, k] = sr, si
        pr, pi, qr, qi = sr, si, 0.0, 0.0
        for n in range(m + 1, degree + 1):
            k = packed_index(n, m)
            cr = t.alpha[k] * z * pr - t.beta[k] * r2 * qr
            ci = t.alpha[k] * z * pi - t.beta[k] * r2 * qi
            ec[:, k], es[:, k] = cr, ci
            qr, qi, pr, pi = pr, pi, cr, ci
    return ec, es


def mesh_coefficients_reference(
    shape: Any, degree: int, *, ref_radius: float, rule: str | int = "exact"
) -> tuple[np.ndarray, np.ndarray]:
    """Numpy float64 reference of :func:`mesh_coefficients` (same formula, no degree limit check).

    ``rule`` is ``"exact"`` or a rule degree (no ``"auto"``).

    Parameters and returns as :func:`mesh_coefficients`. Slow: for tests at small degree.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.harmonics import mesh_coefficients
    >>> from spcwarp.gravity.reference import mesh_coefficients_reference
    >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> C, S = mesh_coefficients_reference(m, 2, ref_radius=1.0)
    >>> round(float(C[2, 0]), 6), bool(np.allclose(C, mesh_coefficients(m, 2, ref_radius=1.0, device="cpu")[0]))
    (-0.03462, True)
    """
    mesh = _mesh(shape)
    vertices, triangles = mesh.vertices, mesh.triangles
    if not (np.isfinite(ref_radius) and ref_radius > 0):
        raise SpcwarpError(f"reference radius must be positive and finite, got {ref_radius}")
    v = vertices / float(ref_radius)
    a, b, c = (v[triangles[:, i]] for i in range(3))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    rules = _rule_degrees(rule, degree)
    if len(rules) != 1:
        raise SpcwarpError("the reference takes a fixed rule ('exact' or a degree)")
    rule = triangle_rule(rules[0])
    nc = n_coefficients(degree)
    sc, ss = np.zeros(nc), np.zeros(nc)
    for u, w, wt in rule:
        y = a + u * (b - a) + w * (c - a)
        ec, es = solid_harmonics_reference(y, degree)
        sc += (wt * det) @ ec
        ss += (wt * det) @ es
    return _finish(sc, ss, degree, float(det.sum() / 6.0))


def evaluate_field_reference(
    field: HarmonicField, points: np.ndarray, *, degree: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Numpy float64 reference of :func:`evaluate_field` (same formula).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.harmonicfield import HarmonicField
    >>> from spcwarp.gravity.reference import evaluate_field_reference
    >>> point_mass = HarmonicField(gm=2.4, ref_radius=300.0, C=np.eye(1), S=np.zeros((1, 1)))
    >>> potential, acceleration = evaluate_field_reference(point_mass, [[600.0, 0.0, 0.0]])
    >>> round(float(potential[0]), 12), round(float(acceleration[0, 0]), 12)  # -GM / r, -GM / r^2
    (-0.004, -6.666667e-06)
    """
    p = _points(points) / field.ref_radius
    nmax, kc, ks, t = _field_arrays(field, degree)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    inv_r2 = 1.0 / np.einsum("ij,ij->i", p, p)
    top = nmax + 1
    # irregular harmonics Ibar_nm, packed, up to degree nmax + 1
    ir = np.zeros((p.shape[0], n_coefficients(top)))
    ii = np.zeros_like(ir)
    sr, si = np.sqrt(inv_r2), np.zeros_like(x)
    for m in range(top + 1):
        if m > 0:
            f = t.sect[m] * inv_r2
            sr, si = f * (sr * x - si * y), f * (sr * y + si * x)
        k = packed_index(m, m)
        ir[:, k], ii[:, k] = sr, si
        pr, pi, qr, qi = sr, si, 0.0, 0.0
        for n in range(m + 1, top + 1):
            k = packed_index(n, m)
            a = t.alpha[k] * z * inv_r2
            b = t.beta[k] * inv_r2
            cr, ci = a * pr - b * qr, a * pi - b * qi
            ir[:, k], ii[:, k] = cr, ci
            qr, qi, pr, pi = pr, pi, cr, ci
    n, m = (a.astype(np.int64) for a in np.tril_indices(nmax + 1))
    k = packed_index(n, m)
    u = ir[:, k] @ kc + ii[:, k] @ ks
    # gradient by the ladder relations
    kz = packed_index(n + 1, m)
    gz = -(ir[:, kz] @ (t.grad_z[k] * kc) + ii[:, kz] @ (t.grad_z[k] * ks))
    kp = packed_index(n + 1, m + 1)
    dpr, dpi = -ir[:, kp] * t.grad_p[k], -ii[:, kp] * t.grad_p[k]
    zero_m = m == 0
    w = np.where(zero_m, 1.0, 0.5)
    gx = (dpr * kc + dpi * ks) @ w
    gy = (dpi * kc - dpr * ks) @ w
    pos = m >= 1
    km = packed_index(n[pos] + 1, m[pos] - 1)
    dmr, dmi = ir[:, km] * t.grad_m[k[pos]], ii[:, km] * t.grad_m[k[pos]]
    gx += 0.5 * (dmr @ kc[pos] + dmi @ ks[pos])
    gy -= 0.5 * (dmi @ kc[pos] - dmr @ ks[pos])
    r = field.ref_radius
    potential = -field.gm / r * u
    acceleration = field.gm / r**2 * np.stack([gx, gy, gz], axis=1)
    return potential, acceleration
