"""Warp kernels of the HRTM: weighted sums of L-map heights and slopes on a regional grid, and the
constraint set-up before the Eq. 5 integration.

HRTM pixel ``(col, row)`` of an ``N x N`` grid with half-size ``K`` is flat element ``row * N + col``
at plane coordinates ``x = (col - K) S``, ``y = (row - K) S``. Each candidate map ``k`` covers a
rectangle of HRTM pixels (``rect[k] = (col0, row0, cols, rows)``); the pairs of all rectangles are
numbered consecutively (``starts``: M + 1 prefix sums) and a thread finds its map by bisection. Map
geometry arrives as float32 map-frame vectors: ``base[k]`` = HRTM centre minus map centre, ``e1``,
``e2``, ``e3`` the HRTM axes, all in map-k components. Sums are float64 atomics.
"""

import warp as wp
from spcwarp.kernels.gtm.build import line_hit

wp.set_module_options({"enable_backward": False})


@wp.func
def slopes_bilinear(
    slopes: wp.array(dtype=wp.vec2),
    offset: int,
    half_size: int,
    scale: float,
    x1: float,
    x2: float,
) -> wp.vec2:
    """Bilinear map slopes (t1, t2) at map coordinates (x1, x2), metres (clamped to the map)."""
    n = 2 * half_size + 1
    gx = wp.clamp(x1 / scale + float(half_size), 0.0, float(n - 1))
    gy = wp.clamp(x2 / scale + float(half_size), 0.0, float(n - 1))
    c0 = wp.min(int(wp.floor(gx)), n - 2)
    r0 = wp.min(int(wp.floor(gy)), n - 2)
    fx = gx - float(c0)
    fy = gy - float(r0)
    k = offset + r0 * n + c0
    return (
        (1.0 - fx) * (1.0 - fy) * slopes[k]
        + fx * (1.0 - fy) * slopes[k + 1]
        + (1.0 - fx) * fy * slopes[k + n]
        + fx * fy * slopes[k + n + 1]
    )


@wp.kernel
def hrtm_sums_kernel(
    starts: wp.array(dtype=wp.int64),
    rects: wp.array(dtype=wp.vec4i),
    maps: wp.array(dtype=wp.int32),
    base: wp.array(dtype=wp.vec3),
    e1: wp.array(dtype=wp.vec3),
    e2: wp.array(dtype=wp.vec3),
    e3: wp.array(dtype=wp.vec3),
    scales: wp.array(dtype=float),
    half_sizes: wp.array(dtype=wp.int32),
    offsets: wp.array(dtype=wp.int32),
    heights: wp.array(dtype=float),
    weights: wp.array(dtype=float),
    slopes: wp.array(dtype=wp.vec2),
    n_grid: int,
    k_grid: int,
    step: float,
    iterations: int,
    taper: int,
    sum_w: wp.array(dtype=wp.float64),
    sum_wh: wp.array(dtype=wp.float64),
    sum_wt1: wp.array(dtype=wp.float64),
    sum_wt2: wp.array(dtype=wp.float64),
):
    """One (HRTM pixel, map) pair: the HRTM's vertical line meets the map; add w h, w t1, w t2, w."""
    tid = wp.int64(wp.tid())
    lo = wp.int32(0)
    hi = wp.int32(rects.shape[0])
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if starts[mid] <= tid:
            lo = mid
        else:
            hi = mid
    r = rects[lo]
    local = int(tid - starts[lo])
    col = r[0] + local % r[2]
    row = r[1] + local // r[2]
    im = maps[lo]
    x = float(col - k_grid) * step
    y = float(row - k_grid) * step
    a = e1[lo]
    b = e2[lo]
    c = e3[lo]
    p = base[lo] + x * a + y * b
    q = half_sizes[im]
    s = scales[im]
    hit = line_hit(heights, weights, offsets[im], q, s, p, c, iterations)
    if hit[3] > 0.0:
        w = hit[3]
        if taper == 1:
            e = wp.max(wp.abs(hit[1]), wp.abs(hit[2])) / (float(q + 1) * s)
            w = w * wp.max(1.0 - e, 0.0)
        if w > 0.0:
            t = slopes_bilinear(slopes, offsets[im], q, s, hit[1], hit[2])
            m = wp.vec3(-t[0], -t[1], 1.0)
            n1 = wp.dot(m, a)
            n2 = wp.dot(m, b)
            n3 = wp.dot(m, c)
            if n3 > 1.0e-3:
                k = row * n_grid + col
                w64 = wp.float64(w)
                wp.atomic_add(sum_w, k, w64)
                wp.atomic_add(sum_wh, k, w64 * wp.float64(hit[0]))
                wp.atomic_add(sum_wt1, k, w64 * wp.float64(-n1 / n3))
                wp.atomic_add(sum_wt2, k, w64 * wp.float64(-n2 / n3))


@wp.kernel
def hrtm_finish_kernel(
    sum_w: wp.array(dtype=wp.float64),
    sum_wh: wp.array(dtype=wp.float64),
    sum_wt1: wp.array(dtype=wp.float64),
    sum_wt2: wp.array(dtype=wp.float64),
    n_grid: int,
    stride: int,
    constraint_weight: wp.float64,
    mean_h: wp.array(dtype=wp.float64),
    slopes_out: wp.array(dtype=wp.vec2),
    w_c: wp.array(dtype=wp.float64),
):
    """Means of the sums; constraints w_c at every ``stride``-th covered pixel (0 elsewhere); slopes 0
    where no map covers a pixel."""
    k = wp.tid()
    w = sum_w[k]
    col = k % n_grid
    row = k // n_grid
    if w > wp.float64(0.0):
        mean_h[k] = sum_wh[k] / w
        slopes_out[k] = wp.vec2(float(sum_wt1[k] / w), float(sum_wt2[k] / w))
        half = stride // 2
        if col % stride == half and row % stride == half:
            w_c[k] = constraint_weight
        else:
            w_c[k] = wp.float64(0.0)
    else:
        mean_h[k] = wp.float64(0.0)
        slopes_out[k] = wp.vec2(0.0, 0.0)
        w_c[k] = wp.float64(0.0)
