"""Warp kernels for the gravity of a homogeneous ICQ body, summed over bilinear cells (Gaskell et al. 2008, Eq. 15-17).

Each cell is the bilinear patch V(x, y) = V0 + V1 x + V2 y + V3 x y, x, y in [0, 1] (Eq. 16), with
area element da = (A0 + A1 x + A2 y) dx dy (Eq. 17). For a field point R the kernels accumulate

    u(R) = sum over cells of  integral da . (V - R) / |V - R|      (U = -(G rho / 2) u)
    w(R) = sum over cells of  integral da / |V - R|                (g = -G rho w)

with a 2 x 2 Gauss-Legendre rule on each (sub)cell. A (sub)cell whose size (longer diagonal) exceeds
``angle`` times its distance from R is split into four by bilinear interpolation, recursively, up to
``max_depth`` levels (an explicit stack of packed (ix, iy, depth) integers, no recursion). A piece at
the deepest level that is still too close (the pieces around a point on the surface) is integrated
exactly as two flat triangles (the Werner & Scheeres face terms), so the singular 1/|V - R| is handled.

Precision: cell coefficients and points are float32 relative to the body centre chosen by the host;
each (sub)cell's four Gauss terms are summed in float32 and the sum over cells in float64.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

MAX_DEPTH = 12
"""Deepest subdivision level the stack supports (a level-d sub-cell has edge 2^-d of the cell)."""

STACK_SIZE = 3 * MAX_DEPTH + 4
stack_t = wp.types.vector(length=STACK_SIZE, dtype=wp.int32)

GAUSS_LO = wp.constant(0.21132486540518713)  # (1 - 1/sqrt(3)) / 2
GAUSS_HI = wp.constant(0.78867513459481287)  # (1 + 1/sqrt(3)) / 2


@wp.struct
class GravityCells:
    """Device view of the per-cell coefficients (all ``n`` long, float32, metres, relative to the origin).

    v0, v1, v2, v3 : Eq. 16 coefficients; a0, a1, a2 : Eq. 17 coefficients (m^2);
    centre : V(1/2, 1/2); size : the cell's longer diagonal, m; n : number of cells;
    node, weight : (4 n) the 2 x 2 Gauss nodes V(x_g, y_g) of cell k at 4 k .. 4 k + 3 and their weighted
    area elements da(x_g, y_g) / 4 (m^2), for the unsubdivided (far) case.
    """

    v0: wp.array(dtype=wp.vec3)
    v1: wp.array(dtype=wp.vec3)
    v2: wp.array(dtype=wp.vec3)
    v3: wp.array(dtype=wp.vec3)
    a0: wp.array(dtype=wp.vec3)
    a1: wp.array(dtype=wp.vec3)
    a2: wp.array(dtype=wp.vec3)
    centre: wp.array(dtype=wp.vec3)
    size: wp.array(dtype=wp.float32)
    node: wp.array(dtype=wp.vec3)
    weight: wp.array(dtype=wp.vec3)
    n: int


@wp.func
def node_term(pn: wp.vec3, wn: wp.vec3, r: wp.vec3) -> wp.vec4:
    """(w . (P - R) / |P - R|, w / |P - R|) of one precomputed Gauss node."""
    p = pn - r
    l2 = wp.dot(p, p)
    out = wp.vec4(0.0)
    if l2 > 0.0:
        inv = 1.0 / wp.sqrt(l2)
        out = wp.vec4(wp.dot(wn, p) * inv, wn[0] * inv, wn[1] * inv, wn[2] * inv)
    return out


@wp.func
def patch_node(
    v0: wp.vec3,
    v1: wp.vec3,
    v2: wp.vec3,
    v3: wp.vec3,
    a0: wp.vec3,
    a1: wp.vec3,
    a2: wp.vec3,
    x: float,
    y: float,
    r: wp.vec3,
) -> wp.vec4:
    """(da . (V - R) / |V - R|, da / |V - R|) at one point (x, y) of the patch, unit weight."""
    return node_term(v0 + v1 * x + v2 * y + v3 * (x * y), a0 + a1 * x + a2 * y, r)


@wp.func
def patch_gauss(
    v0: wp.vec3,
    v1: wp.vec3,
    v2: wp.vec3,
    v3: wp.vec3,
    a0: wp.vec3,
    a1: wp.vec3,
    a2: wp.vec3,
    x0: float,
    y0: float,
    w: float,
    r: wp.vec3,
) -> wp.vec4:
    """2 x 2 Gauss rule over the sub-cell [x0, x0 + w] x [y0, y0 + w]: (u, w_x, w_y, w_z) contributions."""
    xl = x0 + w * GAUSS_LO
    xh = x0 + w * GAUSS_HI
    yl = y0 + w * GAUSS_LO
    yh = y0 + w * GAUSS_HI
    s = patch_node(v0, v1, v2, v3, a0, a1, a2, xl, yl, r)
    s += patch_node(v0, v1, v2, v3, a0, a1, a2, xh, yl, r)
    s += patch_node(v0, v1, v2, v3, a0, a1, a2, xl, yh, r)
    s += patch_node(v0, v1, v2, v3, a0, a1, a2, xh, yh, r)
    return s * (0.25 * w * w)


@wp.func
def edge_term(a: wp.vec3, b: wp.vec3, n: wp.vec3) -> float:
    """(m . a) L of the edge a -> b (corners relative to R) of a face with unit normal n (Werner & Scheeres).

    m = unit(e x n) is the edge's outward in-plane normal, L = ln((|a| + |b| + |e|) / (|a| + |b| - |e|));
    on the edge's line (|a| + |b| = |e|) the product's limit 0 is returned."""
    e = b - a
    le = wp.length(e)
    s = wp.length(a) + wp.length(b)
    out = float(0.0)  # noqa: UP018
    if s - le > 0.0 and le > 0.0:
        m = wp.normalize(wp.cross(e, n))
        out = wp.dot(m, a) * wp.log((s + le) / (s - le))
    return out


@wp.func
def flat_triangle(a: wp.vec3, b: wp.vec3, c: wp.vec3) -> wp.vec4:
    """Exact (h I, n I) of the flat triangle a, b, c (corners relative to R, outward counter-clockwise).

    I = integral dA / |P - R| = sum_e (m_e . r_e) L_e - h omega, h = n . a, omega the signed solid angle;
    h I = integral da . (P - R) / |P - R| and n I = integral da / |P - R|, like :func:`patch_gauss`."""
    nc = wp.cross(b - a, c - a)
    ln = wp.length(nc)
    out = wp.vec4(0.0)
    if ln > 0.0:
        n = nc / ln
        h = wp.dot(n, a)
        la = wp.length(a)
        lb = wp.length(b)
        lc = wp.length(c)
        den = la * lb * lc + la * wp.dot(b, c) + lb * wp.dot(c, a) + lc * wp.dot(a, b)
        omega = 2.0 * wp.atan2(wp.dot(a, wp.cross(b, c)), den)
        i = edge_term(a, b, n) + edge_term(b, c, n) + edge_term(c, a, n) - h * omega
        out = wp.vec4(h * i, n[0] * i, n[1] * i, n[2] * i)
    return out


@wp.func
def bilinear(v0: wp.vec3, v1: wp.vec3, v2: wp.vec3, v3: wp.vec3, x: float, y: float) -> wp.vec3:
    return v0 + v1 * x + v2 * y + v3 * (x * y)


@wp.func
def patch_subdivided(
    v0: wp.vec3,
    v1: wp.vec3,
    v2: wp.vec3,
    v3: wp.vec3,
    a0: wp.vec3,
    a1: wp.vec3,
    a2: wp.vec3,
    r: wp.vec3,
    angle2: float,
    max_depth: int,
) -> wp.vec4d:
    """Recursive bilinear subdivision of one cell (its four children first), float64 sum of the leaves."""
    st = stack_t()
    st[0] = 0 | (0 << 12) | (1 << 24)
    st[1] = 1 | (0 << 12) | (1 << 24)
    st[2] = 0 | (1 << 12) | (1 << 24)
    st[3] = 1 | (1 << 12) | (1 << 24)
    top = int(4)  # noqa: UP018 (a dynamic, mutable loop variable in Warp)
    acc = wp.vec4d(wp.float64(0.0))
    while top > 0:
        top -= 1
        e = st[top]
        ix = e & 4095
        iy = (e >> 12) & 4095
        dep = e >> 24
        w = 1.0 / float(1 << dep)
        x0 = float(ix) * w
        y0 = float(iy) * w
        c00 = bilinear(v0, v1, v2, v3, x0, y0)
        c10 = bilinear(v0, v1, v2, v3, x0 + w, y0)
        c01 = bilinear(v0, v1, v2, v3, x0, y0 + w)
        c11 = bilinear(v0, v1, v2, v3, x0 + w, y0 + w)
        d1 = c11 - c00
        d2 = c10 - c01
        s2 = wp.max(wp.dot(d1, d1), wp.dot(d2, d2))
        dc = (c00 + c10 + c01 + c11) * 0.25 - r
        near = s2 > angle2 * wp.dot(dc, dc)
        if near and dep < max_depth:
            nd = (dep + 1) << 24
            st[top] = (2 * ix) | ((2 * iy) << 12) | nd
            st[top + 1] = (2 * ix + 1) | ((2 * iy) << 12) | nd
            st[top + 2] = (2 * ix) | ((2 * iy + 1) << 12) | nd
            st[top + 3] = (2 * ix + 1) | ((2 * iy + 1) << 12) | nd
            top += 4
        else:
            res = wp.vec4(0.0)
            if near:
                # deepest level, still close: the piece as two flat triangles, integrated exactly
                res = flat_triangle(c00 - r, c01 - r, c11 - r) + flat_triangle(c00 - r, c11 - r, c10 - r)
            else:
                res = patch_gauss(v0, v1, v2, v3, a0, a1, a2, x0, y0, w, r)
            acc += wp.vec4d(wp.float64(res[0]), wp.float64(res[1]), wp.float64(res[2]), wp.float64(res[3]))
    return acc


@wp.kernel
def gravity_sum(
    cells: GravityCells,
    points: wp.array(dtype=wp.vec3),
    cell_begin: int,
    cell_end: int,
    chunk: int,
    angle: float,
    max_depth: int,
    out_u: wp.array(dtype=wp.float64),
    out_w: wp.array(dtype=wp.vec3d),
):
    """Thread (b, p): point p against cells [cell_begin + b chunk, + chunk) within [.., cell_end); float64
    atomics into the outputs. Neighbouring threads share b and so read the same cell at the same time
    (one broadcast load per warp on CUDA).

    out_u[p] += sum da . (V - R) / |V - R| (m^2), out_w[p] += sum da / |V - R| (m); both zeroed by the host.
    """
    b, p = wp.tid()
    r = points[p]
    start = cell_begin + b * chunk
    end = wp.min(start + chunk, cell_end)
    angle2 = angle * angle
    su = wp.float64(0.0)
    sw = wp.vec3d(wp.float64(0.0))
    for k in range(start, end):
        dc = cells.centre[k] - r
        s = cells.size[k]
        if s * s <= angle2 * wp.dot(dc, dc) or max_depth == 0:
            j = 4 * k
            res = node_term(cells.node[j], cells.weight[j], r)
            res += node_term(cells.node[j + 1], cells.weight[j + 1], r)
            res += node_term(cells.node[j + 2], cells.weight[j + 2], r)
            res += node_term(cells.node[j + 3], cells.weight[j + 3], r)
            su += wp.float64(res[0])
            sw += wp.vec3d(wp.float64(res[1]), wp.float64(res[2]), wp.float64(res[3]))
        else:
            v0 = cells.v0[k]
            v1 = cells.v1[k]
            v2 = cells.v2[k]
            v3 = cells.v3[k]
            a0 = cells.a0[k]
            a1 = cells.a1[k]
            a2 = cells.a2[k]
            acc = patch_subdivided(v0, v1, v2, v3, a0, a1, a2, r, angle2, max_depth)
            su += acc[0]
            sw += wp.vec3d(acc[1], acc[2], acc[3])
    if end > start:
        wp.atomic_add(out_u, p, su)
        wp.atomic_add(out_w, p, sw)
