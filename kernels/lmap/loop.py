"""Warp kernels of the device-resident outer L-map iteration (:mod:`spcwarp.lmap.loop`).

Layout: M maps of one size N, P = N * N pixels (index row * N + col), Kmax image slots per map.
Per-pixel state is (M, P) (heights (M, N, N)), per-image state (M, Kmax), samples (M, Kmax, P).
``active[m] == 0`` freezes map m: nothing of its state is written. Per-map scalars for the
convergence test and the history records accumulate in ``stats`` (M, NSTAT), float64, the only array
an iteration reads back; its columns are the ``STAT_*`` constants.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

STAT_DH2 = wp.constant(0)
"""Sum over the map of ((h_new - h_old) / s)^2."""
STAT_DH_MAX = wp.constant(1)
"""Largest |h_new - h_old| / s."""
STAT_RES2_DN = wp.constant(2)
"""Sum of (E - I)^2 over the valid samples, DN^2."""
STAT_RES2 = wp.constant(3)
"""Sum of ((E - I) / sigma)^2 over the valid samples."""
STAT_SAMPLES = wp.constant(4)
"""Valid samples."""
STAT_SOLVED = wp.constant(5)
"""Pixels whose slope/albedo solve succeeded (flags == 0)."""
STAT_IMAGES = wp.constant(6)
"""Images with at least one valid sample."""
STAT_CENTRE = wp.constant(7)
"""The new height at the map centre, metres (for the next iteration's footprint geometry)."""
STAT_COUNT = wp.constant(8)
"""V-cycles (multigrid) or sweeps (Jacobi) of the height integration."""
NSTAT = 9


@wp.kernel
def nominal_slopes_kernel(
    heights: wp.array3d(dtype=wp.float64),
    scale: wp.array(dtype=wp.float64),
    active: wp.array(dtype=wp.uint8),
    slopes: wp.array2d(dtype=wp.vec2d),
    slopes32: wp.array2d(dtype=wp.vec2),
):
    """(t1, t2) of the heights by central differences, one-sided at the border (``numpy.gradient``,
    float64), and their float32 copy. Launch dim (M, N, N)."""
    m, r, c = wp.tid()
    if active[m] == wp.uint8(0):
        return
    n_r = heights.shape[1]
    n_c = heights.shape[2]
    s = scale[m]
    two = wp.float64(2.0)
    t1 = wp.float64(0.0)
    t2 = wp.float64(0.0)
    if c == 0:
        t1 = (heights[m, r, 1] - heights[m, r, 0]) / s
    elif c == n_c - 1:
        t1 = (heights[m, r, c] - heights[m, r, c - 1]) / s
    else:
        t1 = (heights[m, r, c + 1] - heights[m, r, c - 1]) / (two * s)
    if r == 0:
        t2 = (heights[m, 1, c] - heights[m, 0, c]) / s
    elif r == n_r - 1:
        t2 = (heights[m, r, c] - heights[m, r - 1, c]) / s
    else:
        t2 = (heights[m, r + 1, c] - heights[m, r - 1, c]) / (two * s)
    p = r * n_c + c
    slopes[m, p] = wp.vec2d(t1, t2)
    slopes32[m, p] = wp.vec2(float(t1), float(t2))


@wp.kernel
def copy_images_kernel(
    active: wp.array(dtype=wp.uint8),
    src_a: wp.array2d(dtype=wp.float64),
    src_b: wp.array2d(dtype=wp.float64),
    dst_a: wp.array2d(dtype=wp.float64),
    dst_b: wp.array2d(dtype=wp.float64),
):
    """dst = src for the per-image (gain, background) of the active maps. Launch dim (M, Kmax)."""
    m, k = wp.tid()
    if active[m] == wp.uint8(0):
        return
    dst_a[m, k] = src_a[m, k]
    dst_b[m, k] = src_b[m, k]


@wp.kernel
def finish_solve_kernel(
    active: wp.array(dtype=wp.uint8),
    flags: wp.array2d(dtype=wp.uint8),
    solved_slopes: wp.array2d(dtype=wp.vec2),
    solved_albedo: wp.array2d(dtype=float),
    covariance: wp.array2d(dtype=wp.mat33),
    nominal: wp.array2d(dtype=wp.vec2d),
    albedo: wp.array2d(dtype=wp.float64),
    albedo32: wp.array2d(dtype=float),
    ok: wp.array2d(dtype=wp.uint8),
    slopes: wp.array2d(dtype=wp.vec2d),
    slopes32: wp.array2d(dtype=wp.vec2),
    sigma_t: wp.array2d(dtype=wp.float64),
    stats: wp.array2d(dtype=wp.float64),
):
    """The per-pixel state after the photometric solve: solved pixels (flags == 0) take the solved
    slopes and albedo, the others keep the nominal slopes and their albedo; sigma_t = RMS of the two
    formal slope standard deviations (inf where unsolved). Launch dim (M, P)."""
    m, p = wp.tid()
    if active[m] == wp.uint8(0):
        return
    if flags[m, p] == wp.uint8(0):
        t = solved_slopes[m, p]
        a = solved_albedo[m, p]
        cv = covariance[m, p]
        # formal standard deviations in float32 (as SlopeSolution.sigma), combined in float64
        s1 = wp.float64(wp.sqrt(wp.max(cv[0, 0], 0.0)))
        s2 = wp.float64(wp.sqrt(wp.max(cv[1, 1], 0.0)))
        ok[m, p] = wp.uint8(1)
        slopes[m, p] = wp.vec2d(wp.float64(t[0]), wp.float64(t[1]))
        slopes32[m, p] = t
        albedo[m, p] = wp.float64(a)
        albedo32[m, p] = a
        sigma_t[m, p] = wp.sqrt(wp.float64(0.5) * (s1 * s1 + s2 * s2))
        wp.atomic_add(stats, m, STAT_SOLVED, wp.float64(1.0))
    else:
        tn = nominal[m, p]
        ok[m, p] = wp.uint8(0)
        slopes[m, p] = tn
        slopes32[m, p] = wp.vec2(float(tn[0]), float(tn[1]))
        albedo32[m, p] = float(albedo[m, p])
        sigma_t[m, p] = wp.float64(wp.inf)


@wp.kernel
def fill_unsolved_slopes_kernel(
    active: wp.array(dtype=wp.uint8),
    ok: wp.array2d(dtype=wp.uint8),
    n: int,
    radius: int,
    slopes: wp.array2d(dtype=wp.vec2d),
    slopes32: wp.array2d(dtype=wp.vec2),
):
    """An unsolved pixel (ok == 0) with solved pixels within ``radius`` (square window) takes the
    mean of their slopes (float64; the float32 copy too); solved pixels are only read and unsolved
    ones only written, so the launch has no race. Launch dim (M, P), P = n * n."""
    m, p = wp.tid()
    if active[m] == wp.uint8(0) or ok[m, p] != wp.uint8(0):
        return
    r = p / n
    c = p - r * n
    acc = wp.vec2d(wp.float64(0.0), wp.float64(0.0))
    cnt = wp.float64(0.0)
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            rr = r + dr
            cc = c + dc
            if rr >= 0 and rr < n and cc >= 0 and cc < n:
                q = rr * n + cc
                if ok[m, q] != wp.uint8(0):
                    acc = acc + slopes[m, q]
                    cnt = cnt + wp.float64(1.0)
    if cnt > wp.float64(0.0):
        t = acc / cnt
        slopes[m, p] = t
        slopes32[m, p] = wp.vec2(float(t[0]), float(t[1]))


@wp.kernel
def residual_kernel(
    active: wp.array(dtype=wp.uint8),
    brightness: wp.array3d(dtype=float),
    sigma: wp.array3d(dtype=float),
    valid: wp.array3d(dtype=wp.uint8),
    predicted: wp.array3d(dtype=float),
    image_used: wp.array2d(dtype=wp.int32),
    stats: wp.array2d(dtype=wp.float64),
):
    """Sums of (E - I)^2 and ((E - I) / sigma)^2 and the count over the valid samples of a pixel
    (float64), added to the map's stats; marks the images that have a valid sample. Dim (M, P)."""
    m, p = wp.tid()
    if active[m] == wp.uint8(0):
        return
    r2 = wp.float64(0.0)
    w2 = wp.float64(0.0)
    count = int(0)  # noqa: UP018 (Warp: dynamic loop variable)
    for k in range(brightness.shape[1]):
        if valid[m, k, p] != wp.uint8(0):
            d = wp.float64(brightness[m, k, p]) - wp.float64(predicted[m, k, p])
            ds = d / wp.float64(sigma[m, k, p])
            r2 += d * d
            w2 += ds * ds
            count += 1
            if image_used[m, k] == 0:
                image_used[m, k] = 1
    if count > 0:
        wp.atomic_add(stats, m, STAT_RES2_DN, r2)
        wp.atomic_add(stats, m, STAT_RES2, w2)
        wp.atomic_add(stats, m, STAT_SAMPLES, wp.float64(count))


@wp.kernel
def image_count_kernel(
    active: wp.array(dtype=wp.uint8),
    image_used: wp.array2d(dtype=wp.int32),
    stats: wp.array2d(dtype=wp.float64),
):
    """stats[m, STAT_IMAGES] = images of map m with a valid sample. Launch dim M."""
    m = wp.tid()
    if active[m] == wp.uint8(0):
        return
    n = int(0)  # noqa: UP018 (Warp: dynamic loop variable)
    for k in range(image_used.shape[1]):
        if image_used[m, k] != 0:
            n += 1
    stats[m, STAT_IMAGES] = wp.float64(n)


@wp.kernel
def commit_heights_kernel(
    active: wp.array(dtype=wp.uint8),
    new_heights: wp.array3d(dtype=wp.float64),
    scale: wp.array(dtype=wp.float64),
    heights: wp.array3d(dtype=wp.float64),
    heights32: wp.array(dtype=float),
    stats: wp.array2d(dtype=wp.float64),
):
    """heights = new_heights (and its float32 copy, flat m * P + pixel) with the change statistics
    (sum of squares and largest |dh| / s) and the new centre height. Launch dim (M, N, N)."""
    m, r, c = wp.tid()
    if active[m] == wp.uint8(0):
        return
    n_r = heights.shape[1]
    n_c = heights.shape[2]
    h = new_heights[m, r, c]
    dh = wp.abs(h - heights[m, r, c]) / scale[m]
    wp.atomic_add(stats, m, STAT_DH2, dh * dh)
    wp.atomic_max(stats, m, STAT_DH_MAX, dh)
    heights[m, r, c] = h
    heights32[(m * n_r + r) * n_c + c] = float(h)
    if 2 * r == n_r - 1 and 2 * c == n_c - 1:
        stats[m, STAT_CENTRE] = h


@wp.kernel
def record_count_kernel(
    active: wp.array(dtype=wp.uint8), counts: wp.array(dtype=wp.int32), stats: wp.array2d(dtype=wp.float64)
):
    """stats[m, STAT_COUNT] = counts[0] (the integration's V-cycles or sweeps). Launch dim M."""
    m = wp.tid()
    if active[m] != wp.uint8(0):
        stats[m, STAT_COUNT] = wp.float64(counts[0])
