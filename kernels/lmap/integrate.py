"""Warp kernels of the height integration (docs/method.md section 5, Eq. 5).

Every array is 3-D ``(M, rows, cols)``: a leading map axis, so one launch serves one map or many.
Row index = j + Q (along u2), column index = i + Q (along u1). Heights, right-hand sides and
weights are float64 (see :mod:`spcwarp.lmap.integrate` for why); slopes come in as float32.

The discrete system on a level is the finite-volume form

    (sum_q c_pq + w_p) h_p - sum_{q in nb(p)} c_pq h_q = b_p

with nb(p) the 4-neighbours of p that exist (fewer at the border) and c_pq = face length / centre
distance of the two cells (1 on the map grid; coarse cells may be partial where a size is odd),
w_p and b_p summed over the fine cells a coarse cell covers. On the map grid (all c_pq = 1) this is
exactly Eq. 5 rearranged, with b_p = sum_q -d_pq . (t_p + t_q) / 2 + w_p h_c(p).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def rhs_kernel(
    slopes: wp.array3d(dtype=wp.vec2),
    scale: wp.array(dtype=wp.float64),
    w: wp.array3d(dtype=wp.float64),
    hc: wp.array3d(dtype=wp.float64),
    b: wp.array3d(dtype=wp.float64),
):
    """b = sum over existing neighbours of -d.(t_p + t_q)/2, plus w h_c; d in metres (scale per map)."""
    m, r, c = wp.tid()
    nr = b.shape[1]
    nc = b.shape[2]
    s = scale[m]
    tp = slopes[m, r, c]
    acc = wp.float64(0.0)
    half = wp.float64(0.5)
    if c + 1 < nc:  # d = (+s, 0)
        acc -= s * half * wp.float64(tp[0] + slopes[m, r, c + 1][0])
    if c > 0:  # d = (-s, 0)
        acc += s * half * wp.float64(tp[0] + slopes[m, r, c - 1][0])
    if r + 1 < nr:  # d = (0, +s)
        acc -= s * half * wp.float64(tp[1] + slopes[m, r + 1, c][1])
    if r > 0:  # d = (0, -s)
        acc += s * half * wp.float64(tp[1] + slopes[m, r - 1, c][1])
    b[m, r, c] = acc + w[m, r, c] * hc[m, r, c]


@wp.func
def neighbour_sum(
    h: wp.array3d(dtype=wp.float64),
    hx: wp.array(dtype=wp.float64),
    dxi: wp.array(dtype=wp.float64),
    hy: wp.array(dtype=wp.float64),
    dyi: wp.array(dtype=wp.float64),
    m: int,
    r: int,
    c: int,
) -> wp.vec2d:
    """(sum of c_pq h_q over the existing 4-neighbours q, sum of c_pq) at (r, c).

    Edge coefficients are finite-volume face length / centre distance: c = hy[r] * dxi[col edge] between
    columns, hx[c] * dyi[row edge] between rows (all 1 on the map grid).
    """
    nr = h.shape[1]
    nc = h.shape[2]
    s = wp.float64(0.0)
    n = wp.float64(0.0)
    if c + 1 < nc:
        k = hy[r] * dxi[c]
        s += k * h[m, r, c + 1]
        n += k
    if c > 0:
        k = hy[r] * dxi[c - 1]
        s += k * h[m, r, c - 1]
        n += k
    if r + 1 < nr:
        k = hx[c] * dyi[r]
        s += k * h[m, r + 1, c]
        n += k
    if r > 0:
        k = hx[c] * dyi[r - 1]
        s += k * h[m, r - 1, c]
        n += k
    return wp.vec2d(s, n)


@wp.kernel
def rb_sweep_kernel(
    h: wp.array3d(dtype=wp.float64),
    b: wp.array3d(dtype=wp.float64),
    w: wp.array3d(dtype=wp.float64),
    hx: wp.array(dtype=wp.float64),
    dxi: wp.array(dtype=wp.float64),
    hy: wp.array(dtype=wp.float64),
    dyi: wp.array(dtype=wp.float64),
    color: int,
):
    """One half-sweep: update the pixels with (row + col) % 2 == color. Launch dim (M, rows, (cols+1)//2)."""
    m, r, k = wp.tid()
    nc = h.shape[2]
    c = 2 * k + ((r + color) % 2)
    if c >= nc:
        return
    sn = neighbour_sum(h, hx, dxi, hy, dyi, m, r, c)
    denom = sn[1] + w[m, r, c]
    if denom > wp.float64(0.0):
        h[m, r, c] = (b[m, r, c] + sn[0]) / denom


@wp.kernel
def residual_kernel(
    h: wp.array3d(dtype=wp.float64),
    b: wp.array3d(dtype=wp.float64),
    w: wp.array3d(dtype=wp.float64),
    hx: wp.array(dtype=wp.float64),
    dxi: wp.array(dtype=wp.float64),
    hy: wp.array(dtype=wp.float64),
    dyi: wp.array(dtype=wp.float64),
    res: wp.array3d(dtype=wp.float64),
):
    """res = b - A h (float64)."""
    m, r, c = wp.tid()
    sn = neighbour_sum(h, hx, dxi, hy, dyi, m, r, c)
    res[m, r, c] = b[m, r, c] - ((sn[1] + w[m, r, c]) * h[m, r, c] - sn[0])


@wp.kernel
def norms_kernel(
    res: wp.array3d(dtype=wp.float64),
    b: wp.array3d(dtype=wp.float64),
    norms: wp.array2d(dtype=wp.float64),
):
    """norms[m, 0] += sum res^2, norms[m, 1] += sum b^2 over one row (float64); launch dim (M, rows).

    One thread sums a row and adds it once, instead of an atomic add per cell to the same two
    addresses (about a million contended float64 atomics per norm at 1025^2; suspected, not yet
    measured, to be much of the 9.6 ms V-cycle on an H200, BENCHMARKS.md)."""
    m, r = wp.tid()
    s_r = wp.float64(0.0)
    s_b = wp.float64(0.0)
    for c in range(res.shape[2]):
        rp = res[m, r, c]
        bp = b[m, r, c]
        s_r += rp * rp
        s_b += bp * bp
    wp.atomic_add(norms, m, 0, s_r)
    wp.atomic_add(norms, m, 1, s_b)


@wp.kernel
def restrict_kernel(fine: wp.array3d(dtype=wp.float64), coarse: wp.array3d(dtype=wp.float64)):
    """Coarse cell (R, C) = sum over its existing fine children (2R..2R+1, 2C..2C+1) (finite volume)."""
    m, rr, cc = wp.tid()
    nr = fine.shape[1]
    nc = fine.shape[2]
    s = wp.float64(0.0)
    for dr in range(2):
        for dc in range(2):
            r = 2 * rr + dr
            c = 2 * cc + dc
            if r < nr and c < nc:
                s += fine[m, r, c]
    coarse[m, rr, cc] = s


@wp.func
def interp_weights(i: int, xf: wp.array(dtype=wp.float64), xc: wp.array(dtype=wp.float64)) -> wp.vec3d:
    """(near coarse index, far coarse index, weight of far) of linear interpolation at fine cell i.

    ``xf``/``xc`` are the fine/coarse cell centres along the axis (same units); beyond the first and
    last coarse centres the interpolation is constant.
    """
    n_coarse = xc.shape[0]
    near = i // 2
    far = near + 1
    if xf[i] < xc[near]:
        far = near - 1
    wf = wp.float64(0.0)
    if far >= 0 and far < n_coarse:
        wf = wp.clamp((xf[i] - xc[near]) / (xc[far] - xc[near]), wp.float64(0.0), wp.float64(1.0))
    else:
        far = near
    return wp.vec3d(wp.float64(near), wp.float64(far), wf)


@wp.kernel
def prolong_add_kernel(
    coarse: wp.array3d(dtype=wp.float64),
    fine: wp.array3d(dtype=wp.float64),
    xf: wp.array(dtype=wp.float64),
    xc: wp.array(dtype=wp.float64),
    yf: wp.array(dtype=wp.float64),
    yc: wp.array(dtype=wp.float64),
):
    """fine += bilinear interpolation of coarse between cell centres (x along columns, y along rows)."""
    m, r, c = wp.tid()
    ri = interp_weights(r, yf, yc)
    ci = interp_weights(c, xf, xc)
    r0 = int(ri[0])
    r1 = int(ri[1])
    c0 = int(ci[0])
    c1 = int(ci[1])
    one = wp.float64(1.0)
    v = (one - ri[2]) * ((one - ci[2]) * coarse[m, r0, c0] + ci[2] * coarse[m, r0, c1]) + ri[2] * (
        (one - ci[2]) * coarse[m, r1, c0] + ci[2] * coarse[m, r1, c1]
    )
    fine[m, r, c] = fine[m, r, c] + v


@wp.kernel
def map_sum_kernel(x: wp.array3d(dtype=wp.float64), sums: wp.array(dtype=wp.float64)):
    """sums[m] += sum of x over map m."""
    m, r, c = wp.tid()
    wp.atomic_add(sums, m, x[m, r, c])


@wp.kernel
def shift_kernel(x: wp.array3d(dtype=wp.float64), offset: wp.array(dtype=wp.float64)):
    """x[m] += offset[m]."""
    m, r, c = wp.tid()
    x[m, r, c] = x[m, r, c] + offset[m]


@wp.kernel
def convergence_kernel(
    norms: wp.array2d(dtype=wp.float64),
    active: wp.array(dtype=wp.uint8),
    tol: wp.float64,
    first: int,
    increment: int,
    limit: int,
    denom: wp.array(dtype=wp.float64),
    counts: wp.array(dtype=wp.int32),
    history: wp.array2d(dtype=wp.float64),
    cond: wp.array(dtype=wp.int32),
):
    """The convergence test after a residual evaluation, on the device; launch dim 1 (loops the maps).

    ``norms[m] = (||b - A h||^2, ||b||^2)``. ``first != 0`` (the initial guess): the per-map
    denominators ``||b||`` (or the initial residual where b = 0, or 1) are set and the counters reset;
    otherwise ``counts[0] += increment`` (V-cycles or sweeps done). ``counts[1]`` numbers the checks;
    the relative residuals of check c go to ``history[c]`` (while rows last). ``cond[0] = 1`` while
    some active map's relative residual exceeds ``tol`` and ``counts[0] < limit``, else 0.
    """
    if first != 0:
        counts[0] = 0
        counts[1] = 0
    else:
        counts[0] = counts[0] + increment
        counts[1] = counts[1] + 1
    row = counts[1]
    zero = wp.float64(0.0)
    more = int(0)  # noqa: UP018 (Warp: dynamic loop variable)
    for m in range(norms.shape[0]):
        r = wp.sqrt(norms[m, 0])
        if first != 0:
            b = wp.sqrt(norms[m, 1])
            d = wp.float64(1.0)
            if b > zero:
                d = b
            elif r > zero:
                d = r
            denom[m] = d
        rel = r / denom[m]
        if row < history.shape[0]:
            history[row, m] = rel
        if active[m] != wp.uint8(0) and rel > tol:
            more = 1
    if more != 0 and counts[0] < limit:
        cond[0] = 1
    else:
        cond[0] = 0


@wp.kernel
def mean_shift_kernel(
    x: wp.array3d(dtype=wp.float64),
    target_sums: wp.array(dtype=wp.float64),
    sums: wp.array(dtype=wp.float64),
    singular: wp.array(dtype=wp.uint8),
    n_pixels: wp.float64,
):
    """x[m] += target_sums[m] / n - sums[m] / n on the maps flagged singular (their mean becomes the target's)."""
    m, r, c = wp.tid()
    if singular[m] != wp.uint8(0):
        x[m, r, c] = x[m, r, c] + (target_sums[m] / n_pixels - sums[m] / n_pixels)
