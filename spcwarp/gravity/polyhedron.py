"""Exact gravity of a homogeneous polyhedron (Werner & Scheeres 1997), float64 numpy: the test oracle.

For a closed, outward-oriented triangle mesh of constant density rho the potential and acceleration
at a field point R are (spcwarp sign convention: U < 0, U -> -GM/|R| far away, g = -grad U points
towards the body)::

    U(R) = -(G rho / 2) sum_f h_f I_f          g(R) = -G rho sum_f n_f I_f

with, per face f (unit outward normal n_f, r_k = P_k - R from the field point to the face's vertices),
h_f = n_f . r_1 and the single-layer integral

    I_f = integral over f of dA / |P - R| = sum_e (m_e . r_e) L_e - h_f omega_f.

Here m_e is the outward in-plane normal of edge e of the face, L_e = ln((a + b + e) / (a + b - e)) =
2 atanh(e / (a + b)) with a, b the distances to the edge's ends and e its length, and omega_f the
signed solid angle of the face (positive seen from the inner side). This is Werner & Scheeres' edge
and face sum (their dyads E_e = n_A m_A + n_B m_B and F_f = n_f n_f), written per face. The solid-angle
sum sum_f omega_f is 4 pi inside, 2 pi on a face, 0 outside; the Laplacian of U is 4 pi G rho
times that sum over 4 pi (``inside`` flag).

Everything is float64; points are processed in chunks to bound memory (chunk x faces elements).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spcwarp.core.errors import SpcwarpError

G = 6.67430e-11
"""Newtonian constant of gravitation, m^3 kg^-1 s^-2 (CODATA 2018)."""


@dataclass(frozen=True)
class PolyhedronField:
    """Field of a homogeneous polyhedron at a set of points.

    potential : (n,) float64, J/kg (negative)
    acceleration : (n, 3) float64, m/s^2 (towards the body)
    solid_angle : (n,) float64, sum of the faces' signed solid angles, sr (4 pi inside, 0 outside)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.polyhedron import polyhedron_field
    >>> cube = ShapeModel.from_cube(1, 1.0).to_mesh()  # [-1, 1]^3, metres
    >>> f = polyhedron_field(cube.vertices, cube.triangles, [[0, 0, 0], [1, 0, 0], [10, 0, 0]], density=1000.0)
    >>> f.inside.tolist(), np.abs(np.round(f.solid_angle / np.pi, 9)).tolist()  # inside, on a face, outside
    ([True, False, False], [4.0, 2.0, 0.0])
    """

    potential: np.ndarray
    acceleration: np.ndarray
    solid_angle: np.ndarray

    @property
    def inside(self) -> np.ndarray:
        """(n,) bool: the point is strictly inside the body (solid-angle sum 4 pi; on a face it is 2 pi)."""
        return self.solid_angle > 3.0 * np.pi

    def laplacian(self, density: float) -> np.ndarray:
        """(n,) float64, s^-2: Laplacian of the potential, 4 pi G rho inside, 0 outside (Poisson)."""
        return G * density * self.solid_angle


def _check_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise SpcwarpError(f"vertices must have shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise SpcwarpError(f"faces must have shape (m, 3), got {f.shape}")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise SpcwarpError("face indices out of range")
    return v, f


def polyhedron_field(
    vertices: np.ndarray,
    faces: np.ndarray,
    points: np.ndarray,
    *,
    density: float,
    chunk_elements: int = 4_000_000,
) -> PolyhedronField:
    """Potential, acceleration and solid-angle sum of a homogeneous polyhedron, exactly (float64).

    Parameters
    ----------
    vertices : (nv, 3) float, metres
    faces : (nf, 3) int, vertex indices of each triangle, counter-clockwise seen from outside
    points : (n, 3) float, metres, field points (anywhere: outside, inside or on the surface; on an
        edge or vertex the singular terms are taken at their limit, 0)
    density : float, kg/m^3
    chunk_elements : int, keyword-only; at most this many point-face pairs are held at once

    Returns
    -------
    PolyhedronField

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.polyhedron import G, polyhedron_field
    >>> cube = ShapeModel.from_cube(1, 1.0).to_mesh()  # [-1, 1]^3, metres
    >>> f = polyhedron_field(cube.vertices, cube.triangles, [[10.0, 0.0, 0.0]], density=1000.0)
    >>> round(float(f.potential[0] / (-G * 1000.0 * 8.0 / 10.0)), 4)  # nearly a point mass at 10 m
    1.0
    >>> bool(f.acceleration[0, 0] < 0)  # towards the body
    True
    """
    v, f = _check_mesh(vertices, faces)
    pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
    if pts.shape[1] != 3:
        raise SpcwarpError(f"points must have shape (n, 3), got {pts.shape}")
    p1, p2, p3 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(p2 - p1, p3 - p1)
    nn = np.linalg.norm(n, axis=1)
    keep = nn > 0
    p1, p2, p3, n, nn = p1[keep], p2[keep], p3[keep], n[keep], nn[keep]
    n = n / nn[:, None]
    corners = (p1, p2, p3)
    # per edge k (from corner k to corner k+1): outward in-plane normal and length
    m_e, len_e = [], []
    for k in range(3):
        a, b = corners[k], corners[(k + 1) % 3]
        e = b - a
        le = np.linalg.norm(e, axis=1)
        m = np.cross(e, n)
        m_e.append(m / np.linalg.norm(m, axis=1)[:, None])
        len_e.append(le)
    nf = len(p1)
    chunk = max(1, chunk_elements // max(nf, 1))
    U = np.empty(len(pts))
    g = np.empty((len(pts), 3))
    omega_sum = np.empty(len(pts))
    for s in range(0, len(pts), chunk):
        R = pts[s : s + chunk, None, :]
        r = [c[None] - R for c in corners]  # (c, nf, 3)
        d = [np.linalg.norm(x, axis=-1) for x in r]
        h = np.einsum("fk,cfk->cf", n, r[0])
        edge_sum = np.zeros(h.shape)
        for k in range(3):
            a, b = d[k], d[(k + 1) % 3]
            x = len_e[k][None] / (a + b)
            with np.errstate(divide="ignore", invalid="ignore"):
                L = 2.0 * np.arctanh(np.minimum(x, 1.0))
            me_r = np.einsum("fk,cfk->cf", m_e[k], r[k])
            # on the edge line (x -> 1) m_e . r -> 0 and the product -> 0
            with np.errstate(invalid="ignore"):
                term = np.where(np.isfinite(L), me_r * L, 0.0)
            edge_sum += term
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
        omega_sum[s : s + chunk] = omega.sum(axis=1)
    return PolyhedronField(U, g, omega_sum)


def face_integrals(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact surface integrals over flat triangles, corners given relative to the field point (float64).

    Parameters
    ----------
    a, b, c : (..., 3) float, metres, the corners minus R, counter-clockwise seen from outside

    Returns
    -------
    u : (...,) float64, m^2, integral of da . (P - R) / |P - R| = h I
    w : (..., 3) float64, m, integral of da / |P - R| = n I
        (U = -(G rho / 2) u and g = -G rho w for the face; degenerate triangles give 0).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.gravity.polyhedron import face_integrals
    >>> u, w = face_integrals(np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 1.0]), np.array([0.0, 1.0, 1.0]))
    >>> round(float(u), 9), np.round(w, 9).tolist()  # a triangle 1 m above the field point
    (0.43699929, [0.0, 0.0, 0.43699929])
    """
    a, b, c = (np.asarray(x, dtype=np.float64) for x in (a, b, c))
    nc = np.cross(b - a, c - a)
    ln = np.linalg.norm(nc, axis=-1)
    ok = ln > 0
    n = nc / np.where(ok, ln, 1.0)[..., None]
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    total = np.zeros(ln.shape)
    for p, q, lp, lq in ((a, b, la, lb), (b, c, lb, lc), (c, a, lc, la)):
        e = q - p
        le = np.linalg.norm(e, axis=-1)
        m = np.cross(e, n)
        mn = np.linalg.norm(m, axis=-1)
        x = le / np.where(lp + lq > 0, lp + lq, 1.0)
        good = (x < 1.0) & (mn > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            L = 2.0 * np.arctanh(np.where(good, x, 0.0))
            t = np.einsum("...k,...k->...", m, p) / np.where(mn > 0, mn, 1.0) * L
        total += np.where(good, t, 0.0)
    triple = np.einsum("...k,...k->...", a, np.cross(b, c))
    dot = lambda x, y: np.einsum("...k,...k->...", x, y)  # noqa: E731
    den = la * lb * lc + la * dot(b, c) + lb * dot(c, a) + lc * dot(a, b)
    omega = 2.0 * np.arctan2(triple, den)
    h = dot(n, a)
    I = np.where(ok, total - h * omega, 0.0)
    return h * I, n * I[..., None]


def polyhedron_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume (signed tetrahedra from the origin), in the cube of the vertices' unit.

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.polyhedron import polyhedron_volume
    >>> cube = ShapeModel.from_cube(1, 1.0).to_mesh()
    >>> round(polyhedron_volume(cube.vertices, cube.triangles), 12)
    8.0
    """
    v, f = _check_mesh(vertices, faces)
    return float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0)


def prism_potential(
    lower: np.ndarray, upper: np.ndarray, points: np.ndarray, *, density: float
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form field of a homogeneous rectangular prism (Nagy 1966; Nagy, Papp & Benedek 2000).

    With x, y, z the corner coordinates relative to the field point and r = sqrt(x^2 + y^2 + z^2)::

        U = G rho ||| x y ln(z + r) + y z ln(x + r) + z x ln(y + r)
                       - x^2/2 atan(y z / (x r)) - y^2/2 atan(z x / (y r)) - z^2/2 atan(x y / (z r)) |||
        g_x = G rho ||| y ln(z + r) + z ln(y + r) - x atan(y z / (x r)) |||  (and cyclic)

    where ||| f ||| = sum over the 8 corners of (-1)^(i + j + k) f, i, j, k = 1 for the upper bound.
    Valid at every point (terms with a vanishing factor are taken at their limit 0).

    Parameters
    ----------
    lower, upper : (3,) float, metres, opposite corners of the prism
    points : (n, 3) float, metres
    density : float, kg/m^3

    Returns
    -------
    potential : (n,) float64, J/kg;  acceleration : (n, 3) float64, m/s^2

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gravity.polyhedron import polyhedron_field, prism_potential
    >>> points = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]
    >>> u, g = prism_potential([-1, -1, -1], [1, 1, 1], points, density=1000.0)
    >>> cube = ShapeModel.from_cube(1, 1.0).to_mesh()
    >>> bool(np.allclose(u, polyhedron_field(cube.vertices, cube.triangles, points, density=1000.0).potential))
    True
    """
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    pts = np.atleast_2d(np.asarray(points, dtype=np.float64))

    def xlog(a, b):  # a * ln(b), 0 where a == 0
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(a == 0.0, 0.0, a * np.log(np.where(b > 0, b, 1.0)))

    def xatan_signed(a, y, z, r):
        # atan(yz / (a r)) evaluated as arctan of the ratio (branch of the formula), 0 where a == 0
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(a == 0.0, 0.0, np.arctan((y * z) / np.where(a == 0.0, 1.0, a * r)))
        return t

    U = np.zeros(len(pts))
    g = np.zeros((len(pts), 3))
    for i in (0, 1):
        for j in (0, 1):
            for k in (0, 1):
                sgn = (-1.0) ** (i + j + k)
                x = (hi[0] if i else lo[0]) - pts[:, 0]
                y = (hi[1] if j else lo[1]) - pts[:, 1]
                z = (hi[2] if k else lo[2]) - pts[:, 2]
                r = np.sqrt(x * x + y * y + z * z)
                tx = xatan_signed(x, y, z, r)
                ty = xatan_signed(y, z, x, r)
                tz = xatan_signed(z, x, y, r)
                f = (
                    xlog(x * y, z + r)
                    + xlog(y * z, x + r)
                    + xlog(z * x, y + r)
                    - 0.5 * x * x * tx
                    - 0.5 * y * y * ty
                    - 0.5 * z * z * tz
                )
                U += sgn * f
                g[:, 0] += sgn * (xlog(y, z + r) + xlog(z, y + r) - x * tx)
                g[:, 1] += sgn * (xlog(z, x + r) + xlog(x, z + r) - y * ty)
                g[:, 2] += sgn * (xlog(x, y + r) + xlog(y, x + r) - z * tz)
    return G * density * U, G * density * g
