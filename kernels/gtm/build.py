"""Warp kernels of the GTM build (Eq. 12): where the normal line of an ICQ vector meets an L-map surface.

Maps are stored flat: map ``k`` has ``N_k = 2 Q_k + 1`` pixels a side, its pixel ``(i, j)`` (``i, j`` in
``-Q..Q``) is element ``offset[k] + (j + Q_k) N_k + (i + Q_k)`` of ``heights`` (float32 metres along
``u3``) and ``weights`` (float32, 1 / sigma^2 in 1/m^2; 0 marks a pixel that is not valid). Geometry
differences (vector minus map centre) are taken in float64 and rounded to float32 map-local
coordinates; the maps of a vector are found with a ``wp.HashGrid`` of the map centres (float32, binning
only), and its sums over maps are float64.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def map_bilinear(
    heights: wp.array(dtype=float),
    weights: wp.array(dtype=float),
    offset: int,
    half_size: int,
    scale: float,
    x1: float,
    x2: float,
) -> wp.vec4:
    """(h, dh/dx1, dh/dx2, w) of the bilinear map surface at map coordinates (x1, x2) in metres.

    ``w`` is the bilinear weight; it is -1 outside the map or when a corner pixel is not valid
    (weight 0). The gradient is that of the bilinear interpolant (exact for Newton steps).
    """
    n = 2 * half_size + 1
    gx = x1 / scale + float(half_size)
    gy = x2 / scale + float(half_size)
    out = wp.vec4(0.0, 0.0, 0.0, -1.0)
    if gx >= 0.0 and gy >= 0.0 and gx <= float(n - 1) and gy <= float(n - 1):
        c0 = wp.min(int(wp.floor(gx)), n - 2)
        r0 = wp.min(int(wp.floor(gy)), n - 2)
        fx = gx - float(c0)
        fy = gy - float(r0)
        k = offset + r0 * n + c0
        w00 = weights[k]
        w10 = weights[k + 1]
        w01 = weights[k + n]
        w11 = weights[k + n + 1]
        if w00 > 0.0 and w10 > 0.0 and w01 > 0.0 and w11 > 0.0:
            h00 = heights[k]
            h10 = heights[k + 1]
            h01 = heights[k + n]
            h11 = heights[k + n + 1]
            h = (1.0 - fx) * (1.0 - fy) * h00 + fx * (1.0 - fy) * h10 + (1.0 - fx) * fy * h01 + fx * fy * h11
            dx = ((1.0 - fy) * (h10 - h00) + fy * (h11 - h01)) / scale
            dy = ((1.0 - fx) * (h01 - h00) + fx * (h11 - h10)) / scale
            w = (1.0 - fx) * (1.0 - fy) * w00 + fx * (1.0 - fy) * w10 + (1.0 - fx) * fy * w01 + fx * fy * w11
            out = wp.vec4(h, dx, dy, w)
    return out


@wp.func
def line_hit(
    heights: wp.array(dtype=float),
    weights: wp.array(dtype=float),
    offset: int,
    half_size: int,
    scale: float,
    p: wp.vec3,
    d: wp.vec3,
    iterations: int,
) -> wp.vec4:
    """Where the line ``p + t d`` (map frame: x1, x2, up) meets the map surface: (t, x1, x2, w).

    Newton steps on f(t) = p3 + t d3 - H(p1 + t d1, p2 + t d2) from t = 0 (a fixed-point step when the
    surface is steeper than the line); ``w`` < 0 when the line leaves the map or does not converge to
    within 1e-3 scale.
    """
    t = wp.float32(0.0)
    ok = wp.int32(1)
    for _k in range(iterations):
        if ok == 1:
            s = map_bilinear(heights, weights, offset, half_size, scale, p[0] + t * d[0], p[1] + t * d[1])
            if s[3] < 0.0:
                ok = 0
            else:
                f = p[2] + t * d[2] - s[0]
                fp = d[2] - (s[1] * d[0] + s[2] * d[1])
                if fp < 0.1 * d[2]:
                    fp = d[2]
                t = t - f / fp
    out = wp.vec4(0.0, 0.0, 0.0, -1.0)
    if ok == 1:
        x1 = p[0] + t * d[0]
        x2 = p[1] + t * d[1]
        s = map_bilinear(heights, weights, offset, half_size, scale, x1, x2)
        if s[3] > 0.0 and wp.abs(p[2] + t * d[2] - s[0]) <= 1.0e-3 * scale:
            out = wp.vec4(t, x1, x2, s[3])
    return out


@wp.kernel
def normal_offsets_kernel(
    grid: wp.uint64,
    search: float,
    vertices: wp.array(dtype=wp.vec3d),
    normals: wp.array(dtype=wp.vec3),
    centers: wp.array(dtype=wp.vec3d),
    u1: wp.array(dtype=wp.vec3),
    u2: wp.array(dtype=wp.vec3),
    u3: wp.array(dtype=wp.vec3),
    scales: wp.array(dtype=float),
    half_sizes: wp.array(dtype=wp.int32),
    offsets: wp.array(dtype=wp.int32),
    heights: wp.array(dtype=float),
    weights: wp.array(dtype=float),
    max_offset: wp.array(dtype=float),
    reach: wp.array(dtype=float),
    min_cos: float,
    iterations: int,
    taper: int,
    sum_wt: wp.array(dtype=wp.float64),
    sum_w: wp.array(dtype=wp.float64),
    sum_wtt: wp.array(dtype=wp.float64),
    candidates: wp.array(dtype=wp.int32),
):
    """One vector against every map whose centre lies within its reach (hash-grid query of the centres).

    For each candidate map the normal line of the vector meets the map at offset t; the vector's sums
    of w t, w and w t^2 are float64, with w the map's bilinear 1 / sigma^2 times (when ``taper``) a
    tent falling to 0 at the map border. Maps are skipped where the normal makes more than
    acos(min_cos) with the map's u3, or |t| > the map's max_offset. ``candidates`` counts the maps
    within reach (the (vector, map) pairs tried).
    """
    tid = wp.tid()
    v = vertices[tid]
    vf = wp.vec3(float(v[0]), float(v[1]), float(v[2]))
    n = normals[tid]
    swt = wp.float64(0.0)
    sw = wp.float64(0.0)
    swtt = wp.float64(0.0)
    count = wp.int32(0)
    im = wp.int32(0)
    query = wp.hash_grid_query(grid, vf, search)
    while wp.hash_grid_query_next(query, im):
        rel = v - centers[im]
        r = wp.vec3(float(rel[0]), float(rel[1]), float(rel[2]))
        if wp.length(r) <= reach[im]:
            count += 1
            a = u1[im]
            b = u2[im]
            c = u3[im]
            d = wp.vec3(wp.dot(a, n), wp.dot(b, n), wp.dot(c, n))
            if d[2] >= min_cos:
                p = wp.vec3(wp.dot(a, r), wp.dot(b, r), wp.dot(c, r))
                q = half_sizes[im]
                s = scales[im]
                hit = line_hit(heights, weights, offsets[im], q, s, p, d, iterations)
                if hit[3] > 0.0 and wp.abs(hit[0]) <= max_offset[im]:
                    w = hit[3]
                    if taper == 1:
                        e = wp.max(wp.abs(hit[1]), wp.abs(hit[2])) / (float(q + 1) * s)
                        w = w * wp.max(1.0 - e, 0.0)
                    if w > 0.0:
                        t64 = wp.float64(hit[0])
                        w64 = wp.float64(w)
                        swt += w64 * t64
                        sw += w64
                        swtt += w64 * t64 * t64
    sum_wt[tid] = swt
    sum_w[tid] = sw
    sum_wtt[tid] = swtt
    candidates[tid] = count
