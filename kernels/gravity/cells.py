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
from spcwarp.kernels.gravity import harmonics as kh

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


@wp.kernel
def patch_moments_kernel(
    nodes: wp.array(dtype=wp.vec3d),
    weights: wp.array(dtype=wp.float64),
    per_block: int,
    nmax: int,
    sect: wp.array(dtype=wp.float64),
    alpha: wp.array(dtype=wp.float64),
    beta: wp.array(dtype=wp.float64),
    out_c: wp.array2d(dtype=wp.float64),
    out_s: wp.array2d(dtype=wp.float64),
):
    """Thread (order m, block b): partial sums over the block's quadrature nodes of ``weight * E_nm(node)``.

    The moments of the bilinear-patch body for its far-field series: with Gauss-Legendre nodes V(x, y) on
    every patch and weights ``w_x w_y V . da`` (da of Eq. 17), the sum is ``(n + 3) int_body E_nm dV``
    (divergence theorem; E_nm homogeneous of degree n), exactly when the rule has ceil((n + 3) / 2)
    points per direction. nodes : scaled by 1 / reference radius; out_c, out_s : ((nmax + 1)(nmax + 2) / 2,
    n_blocks) float64, zeroed by the host; the recursions are those of
    :func:`spcwarp.kernels.gravity.harmonics.tetra_moments_kernel`. float64 throughout.
    """
    m, b = wp.tid()
    i0 = b * per_block
    i1 = wp.min(i0 + per_block, nodes.shape[0])
    for i in range(i0, i1):
        y = nodes[i]
        w = weights[i]
        r2 = wp.dot(y, y)
        emm = kh.sectoral(sect, m, y[0], y[1])
        kh.add_column_moments(out_c, out_s, b, m, nmax, alpha, beta, emm, y[2], r2, w)


@wp.func
def far_node_term(pn: wp.vec3, wn: wp.vec3, r: wp.vec3) -> wp.vec4:
    """:func:`node_term` for a cell that passed an angle test with angle <= 1: its nodes are then at a
    distance > 0 from the point, so the test is left out."""
    p = pn - r
    inv = 1.0 / wp.sqrt(wp.dot(p, p))
    return wp.vec4(wp.dot(wn, p) * inv, wn[0] * inv, wn[1] * inv, wn[2] * inv)


@wp.kernel
def gravity_far_collect(
    cells: GravityCells,
    points: wp.array(dtype=wp.vec3),
    chunk: int,
    angle: float,
    capacity: int,
    out_u: wp.array(dtype=wp.float64),
    out_w: wp.array(dtype=wp.vec3d),
    near_count: wp.array(dtype=wp.int32),
    near_pairs: wp.array(dtype=wp.vec2i),
):
    """Phase 1 of the two-phase sum (for GPUs): thread (b, p) sums the cells [b chunk, (b + 1) chunk) that
    pass the angle test for point p (2 x 2 Gauss, as :func:`gravity_sum`) and appends the others to
    ``near_pairs`` as (p, cell) (``near_count[0]`` counts them all, even beyond ``capacity``).

    The far loop then carries no subdivision code: few registers, and no thread of a warp waits while
    another subdivides. :func:`gravity_near_sum` integrates the listed pairs, one thread each.
    """
    b, p = wp.tid()
    r = points[p]
    start = b * chunk
    end = wp.min(start + chunk, cells.n)
    angle2 = angle * angle
    su = wp.float64(0.0)
    sw = wp.vec3d(wp.float64(0.0))
    for k in range(start, end):
        dc = cells.centre[k] - r
        s = cells.size[k]
        if s * s <= angle2 * wp.dot(dc, dc):
            j = 4 * k
            res = far_node_term(cells.node[j], cells.weight[j], r)
            res += far_node_term(cells.node[j + 1], cells.weight[j + 1], r)
            res += far_node_term(cells.node[j + 2], cells.weight[j + 2], r)
            res += far_node_term(cells.node[j + 3], cells.weight[j + 3], r)
            su += wp.float64(res[0])
            sw += wp.vec3d(wp.float64(res[1]), wp.float64(res[2]), wp.float64(res[3]))
        else:
            slot = wp.atomic_add(near_count, 0, 1)
            if slot < capacity:
                near_pairs[slot] = wp.vec2i(p, k)
    if end > start:
        wp.atomic_add(out_u, p, su)
        wp.atomic_add(out_w, p, sw)


@wp.kernel
def gravity_near_sum(
    cells: GravityCells,
    points: wp.array(dtype=wp.vec3),
    near_pairs: wp.array(dtype=wp.vec2i),
    angle: float,
    max_depth: int,
    out_u: wp.array(dtype=wp.float64),
    out_w: wp.array(dtype=wp.vec3d),
):
    """Phase 2 of the two-phase sum: thread i subdivides the cell of pair i for its point (as
    :func:`gravity_sum` does near the surface) and adds the float64 result atomically."""
    i = wp.tid()
    pair = near_pairs[i]
    p = pair[0]
    k = pair[1]
    acc = patch_subdivided(
        cells.v0[k],
        cells.v1[k],
        cells.v2[k],
        cells.v3[k],
        cells.a0[k],
        cells.a1[k],
        cells.a2[k],
        points[p],
        angle * angle,
        max_depth,
    )
    wp.atomic_add(out_u, p, acc[0])
    wp.atomic_add(out_w, p, wp.vec3d(acc[1], acc[2], acc[3]))


# -- block series (far field of blocks of cells, for surface products of large models) -----------------


@wp.struct
class CellBlocks:
    """Blocks of B x B cells of one ICQ face, the cells stored block by block (``cells_per_block`` each).

    centre : (nb,) vec3d, metres relative to the origin; radius : (nb,) float64, metres, the largest
    corner distance from ``centre``; C, S : (nb, (N + 1)(N + 2) / 2) vec4d, the exterior-series
    coefficients of the block's 2 x 2 Gauss nodes as four charge sets (the three components of the
    weighted area elements w and t = w . (V - centre)), already divided by (2n + 1) radius;
    degree : N; cells_per_block : B^2.
    """

    centre: wp.array(dtype=wp.vec3d)
    radius: wp.array(dtype=wp.float64)
    C: wp.array2d(dtype=wp.vec4d)
    S: wp.array2d(dtype=wp.vec4d)
    degree: int
    cells_per_block: int


@wp.kernel
def block_moments_kernel(
    nodes: wp.array(dtype=wp.vec3d),
    charges: wp.array(dtype=wp.vec4d),
    per_block: int,
    nmax: int,
    sect: wp.array(dtype=wp.float64),
    alpha: wp.array(dtype=wp.float64),
    beta: wp.array(dtype=wp.float64),
    out_c: wp.array2d(dtype=wp.vec4d),
    out_s: wp.array2d(dtype=wp.vec4d),
):
    """Thread (m, b): out[b, k(n, m)] += charge * E_nm(node) over block b's nodes, n = m .. nmax (only
    this thread writes there; the host zeroes the outputs).

    nodes : relative to the block centre and divided by its radius; charges : (w_x, w_y, w_z, t) per
    node; the recursions are those of :func:`spcwarp.kernels.gravity.harmonics.tetra_moments_kernel`.
    float64.
    """
    m, b = wp.tid()
    zero = wp.float64(0.0)
    kmm = m * (m + 1) // 2 + m
    for i in range(b * per_block, (b + 1) * per_block):
        y = nodes[i]
        q = charges[i]
        r2 = wp.dot(y, y)
        emm = kh.sectoral(sect, m, y[0], y[1])
        pr = emm[0]
        pi = emm[1]
        out_c[b, kmm] = out_c[b, kmm] + q * pr
        out_s[b, kmm] = out_s[b, kmm] + q * pi
        qr = zero
        qi = zero
        for n in range(m + 1, nmax + 1):
            k = n * (n + 1) // 2 + m
            a = alpha[k] * y[2]
            c = beta[k] * r2
            cr = a * pr - c * qr
            ci = a * pi - c * qi
            out_c[b, k] = out_c[b, k] + q * cr
            out_s[b, k] = out_s[b, k] + q * ci
            qr = pr
            qi = pi
            pr = cr
            pi = ci


@wp.func
def block_series(
    blocks: CellBlocks,
    b: int,
    x: wp.vec3d,
    sect: wp.array(dtype=wp.float64),
    alpha: wp.array(dtype=wp.float64),
    beta: wp.array(dtype=wp.float64),
) -> wp.vec4d:
    """(sum w / |V - R|, sum t / |V - R|) of block b's nodes by its series at x = (R - centre) / radius:
    the exterior harmonics Ibar_nm(x) = E_nm(x) / r^(2n + 1) by the recursions of
    :func:`spcwarp.kernels.gravity.harmonics.exterior_field_kernel` (values only), float64."""
    zero = wp.float64(0.0)
    inv_r2 = wp.float64(1.0) / wp.dot(x, x)
    acc = wp.vec4d(zero, zero, zero, zero)
    sr = wp.sqrt(inv_r2)
    si = zero
    for m in range(0, blocks.degree + 1):
        if m > 0:
            f = sect[m] * inv_r2
            nr = f * (sr * x[0] - si * x[1])
            ni = f * (sr * x[1] + si * x[0])
            sr = nr
            si = ni
        pr = sr
        pi = si
        qr = zero
        qi = zero
        for n in range(m, blocks.degree + 1):
            if n > m:
                k1 = n * (n + 1) // 2 + m
                a = alpha[k1] * x[2] * inv_r2
                c = beta[k1] * inv_r2
                cr = a * pr - c * qr
                ci = a * pi - c * qi
                qr = pr
                qi = pi
                pr = cr
                pi = ci
            k = n * (n + 1) // 2 + m
            acc += blocks.C[b, k] * pr + blocks.S[b, k] * pi
    return acc


@wp.kernel
def block_far_collect(
    blocks: CellBlocks,
    points: wp.array(dtype=wp.vec3d),
    chunk: int,
    ratio: wp.float64,
    sect: wp.array(dtype=wp.float64),
    alpha: wp.array(dtype=wp.float64),
    beta: wp.array(dtype=wp.float64),
    capacity: int,
    out_u: wp.array(dtype=wp.float64),
    out_w: wp.array(dtype=wp.vec3d),
    near_count: wp.array(dtype=wp.int32),
    near_blocks: wp.array(dtype=wp.vec2i),
):
    """Thread (g, p): the blocks [g chunk, (g + 1) chunk) at least ``ratio`` block radii from point p by
    their series (u += t-sum + (centre - R) . w-sum, w += w-sum); the others are listed as (p, block)."""
    g, p = wp.tid()
    r = points[p]
    start = g * chunk
    end = wp.min(start + chunk, blocks.centre.shape[0])
    zero = wp.float64(0.0)
    su = zero
    sw = wp.vec3d(zero, zero, zero)
    for b in range(start, end):
        rad = blocks.radius[b]
        x = r - blocks.centre[b]
        if wp.dot(x, x) >= ratio * ratio * rad * rad:
            v = block_series(blocks, b, x / rad, sect, alpha, beta)
            wb = wp.vec3d(v[0], v[1], v[2])
            su += v[3] - wp.dot(x, wb)
            sw += wb
        else:
            slot = wp.atomic_add(near_count, 0, 1)
            if slot < capacity:
                near_blocks[slot] = wp.vec2i(p, b)
    if end > start:
        wp.atomic_add(out_u, p, su)
        wp.atomic_add(out_w, p, sw)


@wp.kernel
def block_near_collect(
    cells: GravityCells,
    cells_per_block: int,
    points: wp.array(dtype=wp.vec3),
    near_blocks: wp.array(dtype=wp.vec2i),
    angle: float,
    capacity: int,
    out_u: wp.array(dtype=wp.float64),
    out_w: wp.array(dtype=wp.vec3d),
    near_count: wp.array(dtype=wp.int32),
    near_pairs: wp.array(dtype=wp.vec2i),
):
    """Thread i: the cells of the i-th listed (point, block) pair, far ones by 2 x 2 Gauss (as
    :func:`gravity_far_collect`), near ones listed as (point, cell) for :func:`gravity_near_sum`."""
    i = wp.tid()
    pair = near_blocks[i]
    p = pair[0]
    r = points[p]
    angle2 = angle * angle
    su = wp.float64(0.0)
    sw = wp.vec3d(wp.float64(0.0))
    for k in range(pair[1] * cells_per_block, (pair[1] + 1) * cells_per_block):
        dc = cells.centre[k] - r
        s = cells.size[k]
        if s * s <= angle2 * wp.dot(dc, dc):
            j = 4 * k
            res = far_node_term(cells.node[j], cells.weight[j], r)
            res += far_node_term(cells.node[j + 1], cells.weight[j + 1], r)
            res += far_node_term(cells.node[j + 2], cells.weight[j + 2], r)
            res += far_node_term(cells.node[j + 3], cells.weight[j + 3], r)
            su += wp.float64(res[0])
            sw += wp.vec3d(wp.float64(res[1]), wp.float64(res[2]), wp.float64(res[3]))
        else:
            slot = wp.atomic_add(near_count, 0, 1)
            if slot < capacity:
                near_pairs[slot] = wp.vec2i(p, k)
    wp.atomic_add(out_u, p, su)
    wp.atomic_add(out_w, p, sw)
