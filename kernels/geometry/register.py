"""Warp kernels of landmark registration (docs/method.md section 6, the measurement of Eq. 6-7).

Layouts (the host is :mod:`spcwarp.geometry.register`):

- Maps of one size N = 2Q + 1 are batched as in the L-map code: M maps, Kmax image slots per map
  (``pair_image[m, k] < 0`` is padding), P = N * N map pixels, flat index ``row * N + col`` of map
  pixel ``(i, j) = (col - Q, row - Q)``.
- The image is extracted onto an *enlarged* grid of half-size ``Q + R`` (``R`` the search radius),
  ``NE = N + 2R`` pixels a side, ``PE = NE * NE``; map pixel ``(row, col)`` is enlarged element
  ``(row + R) * NE + (col + R)``.
- Shift ``(a, b)`` (map pixels along u1 = columns and along u2 = rows), ``a, b = -R..R``, is shift
  index ``(b + R) * S + (a + R)`` with ``S = 2R + 1``; the correlation at that shift compares template
  pixel ``(row, col)`` with enlarged image element ``(row + b + R, col + a + R)``.
- Correlation rows: the template and image arrays are (rows, P) and (rows, PE); pair ``n`` reads
  template row ``trow[n]`` and image row ``erow[n]`` (``m * Kmax + k`` in the register batch).

- Refinement stencils: 3 x 3 image-plane offsets ``D + J (u, v)``, ``u, v = -1, 0, 1``, stencil index
  ``(v + 1) * 3 + (u + 1)``; they reuse the sums layout with S = 3 and the peak kernel with
  ``centred = 1``.
- Gauss-Newton refinement: per pair the :data:`NGN` float64 sums of :func:`gn_sums_kernel` (the
  normal equations of the linearised fit ``E + G . dD = gain T + background``), solved by
  :func:`gn_step_kernel` into a step in map pixels that :func:`update_offset_kernel` applies.

Sums over pixels are float64 (cast before the products); the normalised cross-correlation and the
quadric peak fit are float64 too.
"""

import warp as wp
from spcwarp.kernels.core.camera import CameraView, camera_in_frame, camera_project
from spcwarp.kernels.lmap.extract import ImageView, MapView, image_bilinear, map_height

wp.set_module_options({"enable_backward": False})

FLAG_OUT_OF_FRAME = wp.constant(1)
FLAG_HIDDEN = wp.constant(2)
FLAG_SHADOWED = wp.constant(4)
FLAG_UNLIT = wp.constant(8)
FLAG_UNSEEN = wp.constant(16)
FLAG_SATURATED = wp.constant(32)

PEAK_EDGE = wp.constant(1)
"""Peak bit: the integer maximum lies on the edge of the search window (no 3 x 3 neighbourhood)."""
PEAK_BAD = wp.constant(2)
"""Peak bit: the 3 x 3 quadric is not a maximum (Hessian not negative definite) or its vertex lies more
than one pixel from the integer maximum."""

NSUM = wp.constant(6)
"""Columns of the correlation sums: n, sum T, sum E, sum T^2, sum E^2, sum T E."""

BIG = wp.constant(1.0e20)


@wp.kernel
def gather_view_kernel(
    pair_image: wp.array2d(dtype=int),
    view: wp.array3d(dtype=wp.vec3),
    q: int,
    r: int,
    view_in: wp.array3d(dtype=wp.vec3),
):
    """The view vectors of the map pixels, taken from the enlarged extraction; dim (M, Kmax, P)."""
    mi, k, p = wp.tid()
    if pair_image[mi, k] < 0:
        view_in[mi, k, p] = wp.vec3(0.0, 0.0, 1.0)
        return
    n = 2 * q + 1
    ne = n + 2 * r
    row = p // n
    col = p - row * n
    view_in[mi, k, p] = view[mi, k, (row + r) * ne + (col + r)]


@wp.kernel
def template_kernel(
    pair_image: wp.array2d(dtype=int),
    flags: wp.array3d(dtype=wp.uint8),
    map_valid: wp.array2d(dtype=wp.uint8),
    sun: wp.array2d(dtype=wp.vec3),
    slopes: wp.array2d(dtype=wp.vec2),
    q: int,
    r: int,
    shadows_dark: int,
    cos_terminator: float,
    tmpl: wp.array3d(dtype=float),
    template_valid: wp.array3d(dtype=wp.uint8),
    counts: wp.array2d(dtype=wp.int32),
):
    """Template mask (valid map pixel, seen, not hidden, lit and, unless ``shadows_dark``, not in
    shadow; shadowed pixels enter as predicted dark, 0, when it is set) and the per-pair counts
    ``counts[m * Kmax + k] = (valid map pixels, of them with local cos i < cos_terminator)``.
    Dim (M, Kmax, P)."""
    mi, k, p = wp.tid()
    if pair_image[mi, k] < 0:
        template_valid[mi, k, p] = wp.uint8(0)
        return
    n = 2 * q + 1
    ne = n + 2 * r
    row = p // n
    col = p - row * n
    f = int(flags[mi, k, (row + r) * ne + (col + r)])
    bad = FLAG_HIDDEN | FLAG_UNSEEN | FLAG_UNLIT
    if shadows_dark == 0:
        bad = bad | FLAG_SHADOWED
    elif (f & FLAG_SHADOWED) != 0:
        tmpl[mi, k, p] = 0.0
    ok = map_valid[mi, p] != wp.uint8(0)
    tv = wp.uint8(0)
    if ok and (f & bad) == 0:
        tv = wp.uint8(1)
    template_valid[mi, k, p] = tv
    if ok:
        row_pair = mi * pair_image.shape[1] + k
        wp.atomic_add(counts, row_pair, 0, 1)
        s = sun[mi, k]
        t = slopes[mi, p]
        mu0 = (s[2] - s[0] * t[0] - s[1] * t[1]) / wp.sqrt(1.0 + t[0] * t[0] + t[1] * t[1])
        if mu0 < cos_terminator:
            wp.atomic_add(counts, row_pair, 1, 1)


@wp.kernel
def image_valid_kernel(
    pair_image: wp.array2d(dtype=int),
    flags: wp.array3d(dtype=wp.uint8),
    image_valid: wp.array3d(dtype=wp.uint8),
):
    """Image samples that were taken: in frame and not saturated; dim (M, Kmax, PE)."""
    mi, k, p = wp.tid()
    v = wp.uint8(0)
    if pair_image[mi, k] >= 0:
        if (int(flags[mi, k, p]) & (FLAG_OUT_OF_FRAME | FLAG_SATURATED)) == 0:
            v = wp.uint8(1)
    image_valid[mi, k, p] = v


@wp.kernel
def ncc_sums_kernel(
    tmpl: wp.array2d(dtype=float),
    template_valid: wp.array2d(dtype=wp.uint8),
    image: wp.array2d(dtype=float),
    image_valid: wp.array2d(dtype=wp.uint8),
    trow: wp.array(dtype=int),
    erow: wp.array(dtype=int),
    n: int,
    r: int,
    sums: wp.array3d(dtype=wp.float64),
):
    """Float64 sums (n, T, E, T^2, E^2, T E) of one template row at one shift, added to
    ``sums[pair, shift]`` (zeroed by the caller); dim (pairs, S * S, N)."""
    pi, sidx, row = wp.tid()
    s = 2 * r + 1
    b = sidx // s - r
    a = sidx - (sidx // s) * s - r
    ne = n + 2 * r
    tr = trow[pi]
    er = erow[pi]
    c0 = wp.float64(0.0)
    sx = wp.float64(0.0)
    sy = wp.float64(0.0)
    sxx = wp.float64(0.0)
    syy = wp.float64(0.0)
    sxy = wp.float64(0.0)
    base = (row + b + r) * ne + a + r
    for col in range(n):
        p = row * n + col
        if template_valid[tr, p] != wp.uint8(0):
            pe = base + col
            if image_valid[er, pe] != wp.uint8(0):
                x = wp.float64(tmpl[tr, p])
                y = wp.float64(image[er, pe])
                c0 += wp.float64(1.0)
                sx += x
                sy += y
                sxx += x * x
                syy += y * y
                sxy += x * y
    if c0 > wp.float64(0.0):
        wp.atomic_add(sums, pi, sidx, 0, c0)
        wp.atomic_add(sums, pi, sidx, 1, sx)
        wp.atomic_add(sums, pi, sidx, 2, sy)
        wp.atomic_add(sums, pi, sidx, 3, sxx)
        wp.atomic_add(sums, pi, sidx, 4, syy)
        wp.atomic_add(sums, pi, sidx, 5, sxy)


@wp.func
def ncc_from_sums(sums: wp.array3d(dtype=wp.float64), pi: int, sidx: int, min_count: float) -> wp.float64:
    """rho = cov(T, E) / sqrt(var T var E) from the sums; -1 with fewer than ``min_count`` pixels,
    0 where either variance vanishes (relative to its sum of squares), clamped to [-1, 1]."""
    nn = sums[pi, sidx, 0]
    if nn < wp.float64(min_count) or nn < wp.float64(2.0):
        return wp.float64(-1.0)
    sx = sums[pi, sidx, 1]
    sy = sums[pi, sidx, 2]
    vx = sums[pi, sidx, 3] - sx * sx / nn
    vy = sums[pi, sidx, 4] - sy * sy / nn
    cxy = sums[pi, sidx, 5] - sx * sy / nn
    tiny = wp.float64(1.0e-9)
    if vx <= tiny * sums[pi, sidx, 3] + wp.float64(1.0e-30):
        return wp.float64(0.0)
    if vy <= tiny * sums[pi, sidx, 4] + wp.float64(1.0e-30):
        return wp.float64(0.0)
    rho = cxy / wp.sqrt(vx * vy)
    return wp.clamp(rho, wp.float64(-1.0), wp.float64(1.0))


@wp.kernel
def ncc_kernel(
    sums: wp.array3d(dtype=wp.float64),
    min_count: wp.array(dtype=float),
    corr: wp.array2d(dtype=wp.float64),
):
    """The normalised cross-correlation of every (pair, shift) from its sums, -1 where fewer than
    ``min_count[pair]`` pixels were used; dim (pairs, S * S)."""
    pi, sidx = wp.tid()
    corr[pi, sidx] = ncc_from_sums(sums, pi, sidx, min_count[pi])


@wp.kernel
def peak_kernel(
    corr: wp.array2d(dtype=wp.float64),
    sums: wp.array3d(dtype=wp.float64),
    r: int,
    centred: int,
    shift: wp.array2d(dtype=wp.float64),
    peak: wp.array(dtype=wp.float64),
    hessian: wp.array2d(dtype=wp.float64),
    gain: wp.array(dtype=wp.float64),
    background: wp.array(dtype=wp.float64),
    count: wp.array(dtype=wp.float64),
    peak_flags: wp.array(dtype=wp.int32),
):
    """Integer maximum of the correlation window, its 3 x 3 quadric refinement, and the gain and
    background of the least-squares fit E = gain T + background at the integer maximum; dim (pairs,).

    Quadric ``f(x, y) = c0 + c1 x + c2 y + c3 x^2 + c4 x y + c5 y^2`` fitted by least squares to the
    3 x 3 values around the maximum (``x`` along the window columns, shifts along u1); on that grid
    the fit has the closed form ``c1 = sum(x f) / 6``, ``c2 = sum(y f) / 6``, ``c4 = sum(x y f) / 4``,
    ``c3 = sum(x^2 f) / 2 - sum(f) / 3``, ``c5 = sum(y^2 f) / 2 - sum(f) / 3``; Hessian
    ``H = [[2 c3, c4], [c4, 2 c5]]``, vertex ``-H^-1 (c1, c2)``. ``hessian`` holds (H11, H12, H22).

    With ``centred != 0`` (the refinement stencils, r = 1) the fit is about the window centre instead
    of the maximum, and a vertex more than one pixel away is clamped to +-1 rather than flagged;
    ``peak``, gain, background and count are then those of the centre."""
    pi = wp.tid()
    s = 2 * r + 1
    best = wp.float64(-1.0e300)
    bi = wp.int32(0)
    for t in range(s * s):
        v = corr[pi, t]
        if v > best:
            best = v
            bi = t
    if centred != 0:
        bi = r * s + r
        best = corr[pi, bi]
    b = bi // s - r
    a = bi - (bi // s) * s - r
    pf = wp.int32(0)
    dx = wp.float64(0.0)
    dy = wp.float64(0.0)
    h11 = wp.float64(0.0)
    h12 = wp.float64(0.0)
    h22 = wp.float64(0.0)
    if a <= -r or a >= r or b <= -r or b >= r:
        pf = pf | PEAK_EDGE
    else:
        sf = wp.float64(0.0)
        sxf = wp.float64(0.0)
        syf = wp.float64(0.0)
        sxxf = wp.float64(0.0)
        syyf = wp.float64(0.0)
        sxyf = wp.float64(0.0)
        for yy in range(3):
            for xx in range(3):
                x = wp.float64(float(xx - 1))
                y = wp.float64(float(yy - 1))
                f = corr[pi, (b + r + yy - 1) * s + (a + r + xx - 1)]
                sf += f
                sxf += x * f
                syf += y * f
                sxxf += x * x * f
                syyf += y * y * f
                sxyf += x * y * f
        c1 = sxf / wp.float64(6.0)
        c2 = syf / wp.float64(6.0)
        c4 = sxyf / wp.float64(4.0)
        c3 = sxxf / wp.float64(2.0) - sf / wp.float64(3.0)
        c5 = syyf / wp.float64(2.0) - sf / wp.float64(3.0)
        h11 = wp.float64(2.0) * c3
        h12 = c4
        h22 = wp.float64(2.0) * c5
        det = h11 * h22 - h12 * h12
        if h11 < wp.float64(0.0) and det > wp.float64(0.0):
            dx = -(h22 * c1 - h12 * c2) / det
            dy = -(-h12 * c1 + h11 * c2) / det
            if wp.abs(dx) > wp.float64(1.0) or wp.abs(dy) > wp.float64(1.0):
                if centred != 0:
                    dx = wp.clamp(dx, wp.float64(-1.0), wp.float64(1.0))
                    dy = wp.clamp(dy, wp.float64(-1.0), wp.float64(1.0))
                else:
                    pf = pf | PEAK_BAD
                    dx = wp.float64(0.0)
                    dy = wp.float64(0.0)
        else:
            pf = pf | PEAK_BAD
    shift[pi, 0] = wp.float64(float(a)) + dx
    shift[pi, 1] = wp.float64(float(b)) + dy
    peak[pi] = best
    hessian[pi, 0] = h11
    hessian[pi, 1] = h12
    hessian[pi, 2] = h22
    peak_flags[pi] = pf
    # E = gain T + background, least squares over the pixels of the integer maximum
    nn = sums[pi, bi, 0]
    g = wp.float64(0.0)
    bg = wp.float64(0.0)
    if nn >= wp.float64(2.0):
        sx = sums[pi, bi, 1]
        sy = sums[pi, bi, 2]
        vx = sums[pi, bi, 3] - sx * sx / nn
        if vx > wp.float64(1.0e-9) * sums[pi, bi, 3] + wp.float64(1.0e-30):
            g = (sums[pi, bi, 5] - sx * sy / nn) / vx
        bg = (sy - g * sx) / nn
    gain[pi] = g
    background[pi] = bg
    count[pi] = nn


@wp.kernel
def limb_kernel(
    maps: wp.array(dtype=MapView),
    cams: wp.array(dtype=CameraView),
    heights: wp.array(dtype=float),
    pair_map: wp.array(dtype=int),
    pair_slot: wp.array(dtype=int),
    kmax: int,
    inset: int,
    lift: float,
    shape: wp.uint64,
    sky: wp.array(dtype=wp.int32),
):
    """Count the camera rays through the outline of a grid, lifted ``lift`` map pixels along u3, that
    miss the global shape: sky within about ``lift`` map pixels of that outline in the image; dim
    (pairs, 4 (N_o - 1)), N_o = NE - 2 inset the outline grid's size.

    ``maps`` are the enlarged maps (half-size Q + R, ``offset = V - shape origin``), whose pixels
    ``inset`` in from the edge form the outline (``inset = R``: the map's own outline); ``cams`` the
    pair cameras relative to V at ``m * kmax + k``. A map seen face-on lifts its outline towards the
    camera (no change in the image); one that reaches the limb lifts it across the limb."""
    pi, t = wp.tid()
    mi = pair_map[pi]
    m = maps[mi]
    cam = cams[mi * kmax + pair_slot[pi]]
    qe = m.half_size
    ne = 2 * qe + 1
    side_len = ne - 1 - 2 * inset
    side = t // side_len
    u = t - side * side_len
    col = u
    row = 0
    if side == 1:
        col = side_len
        row = u
    elif side == 2:
        col = side_len - u
        row = side_len
    elif side == 3:
        col = 0
        row = side_len - u
    col = col + inset
    row = row + inset
    h = heights[m.start + row * ne + col] + lift * m.scale
    p = (float(col - qe) * m.scale) * m.u1 + (float(row - qe) * m.scale) * m.u2 + h * m.u3
    d = p - cam.position
    if wp.dot(d, cam.c3) <= 0.0:
        return
    q = wp.mesh_query_ray(shape, cam.position + m.offset, wp.normalize(d), BIG)
    if not q.result:
        wp.atomic_add(sky, pi, 1)


@wp.kernel
def refine_sums_kernel(
    maps: wp.array(dtype=MapView),
    images: wp.array(dtype=ImageView),
    cams: wp.array(dtype=CameraView),
    pixels: wp.array(dtype=float),
    heights: wp.array(dtype=float),
    pair_image: wp.array2d(dtype=int),
    pair_nsub: wp.array2d(dtype=int),
    pair_map: wp.array(dtype=int),
    pair_slot: wp.array(dtype=int),
    tmpl: wp.array2d(dtype=float),
    template_valid: wp.array2d(dtype=wp.uint8),
    trow: wp.array(dtype=int),
    r: int,
    offset: wp.array(dtype=wp.vec2d),
    jac: wp.array(dtype=wp.mat22d),
    sums: wp.array3d(dtype=wp.float64),
):
    """Correlation sums of the template with the image resampled at image-plane offsets: map pixel p
    is sampled (the extraction's footprint taps) at ``project(P_tap) + offset + J (u, v)``,
    ``u, v = -1, 0, 1`` (stencil index ``(v + 1) * 3 + u + 1``), ``J`` the image pixels per map pixel
    along u1 and u2 (columns). ``maps`` are the enlarged maps (their heights give the map's own at the
    inner pixels); samples out of frame or saturated are skipped. Dim (pairs, 9, N); ``sums`` zeroed
    by the caller."""
    pi, sidx, row = wp.tid()
    mi = pair_map[pi]
    k = pair_slot[pi]
    m = maps[mi]
    img = images[pair_image[mi, k]]
    cam = cams[mi * pair_image.shape[1] + k]
    nsub = pair_nsub[mi, k]
    ne = 2 * m.half_size + 1
    n = ne - 2 * r
    q = (n - 1) // 2
    uu = float(sidx - (sidx // 3) * 3 - 1)
    vv = float(sidx // 3 - 1)
    jm = jac[pi]
    off = offset[pi]
    ds = float(off[0] + jm[0, 0] * wp.float64(uu) + jm[0, 1] * wp.float64(vv))
    dl = float(off[1] + jm[1, 0] * wp.float64(uu) + jm[1, 1] * wp.float64(vv))
    tr = trow[pi]
    s = m.scale
    c0 = wp.float64(0.0)
    sx = wp.float64(0.0)
    sy = wp.float64(0.0)
    sxx = wp.float64(0.0)
    syy = wp.float64(0.0)
    sxy = wp.float64(0.0)
    for col in range(n):
        p = row * n + col
        if template_valid[tr, p] != wp.uint8(0):
            x1 = float(col - q) * s
            x2 = float(row - q) * s
            acc = wp.float32(0.0)
            peak = wp.float32(0.0)
            inside = wp.int32(1)
            for a in range(nsub):
                for b in range(nsub):
                    du = (float(a) + 0.5) / float(nsub) - 0.5
                    dv = (float(b) + 0.5) / float(nsub) - 0.5
                    hs = map_height(heights, m.start, ne, float(col + r) + du, float(row + r) + dv)
                    ps = (x1 + du * s) * m.u1 + (x2 + dv * s) * m.u2 + hs * m.u3
                    pix = camera_project(cam, ps)
                    pix = wp.vec3(pix[0] + ds, pix[1] + dl, pix[2])
                    if camera_in_frame(cam, pix):
                        tap = image_bilinear(pixels, img.start, cam.width, cam.height, pix[0], pix[1])
                        acc += tap[0]
                        peak = wp.max(peak, tap[1])
                    else:
                        inside = 0
            if inside != 0 and peak < img.max_dn:
                x = wp.float64(tmpl[tr, p])
                y = wp.float64(acc / float(nsub * nsub))
                c0 += wp.float64(1.0)
                sx += x
                sy += y
                sxx += x * x
                syy += y * y
                sxy += x * y
    if c0 > wp.float64(0.0):
        wp.atomic_add(sums, pi, sidx, 0, c0)
        wp.atomic_add(sums, pi, sidx, 1, sx)
        wp.atomic_add(sums, pi, sidx, 2, sy)
        wp.atomic_add(sums, pi, sidx, 3, sxx)
        wp.atomic_add(sums, pi, sidx, 4, syy)
        wp.atomic_add(sums, pi, sidx, 5, sxy)


@wp.kernel
def update_offset_kernel(
    step: wp.array2d(dtype=wp.float64),
    jac: wp.array(dtype=wp.mat22d),
    offset: wp.array(dtype=wp.vec2d),
    total: wp.array(dtype=wp.vec2d),
):
    """offset += J step (image pixels) and total += step (map pixels) of every pair; dim (pairs,)."""
    pi = wp.tid()
    d = wp.vec2d(step[pi, 0], step[pi, 1])
    offset[pi] = offset[pi] + jac[pi] * d
    total[pi] = total[pi] + d


vec15d = wp.types.vector(length=15, dtype=wp.float64)
"""15 float64: one row of the Gauss-Newton sums."""

NGN = wp.constant(15)
"""Columns of the Gauss-Newton sums: the 10 products ``v_i v_j`` (i <= j, row by row) of
``v = (G_s, G_l, T, 1)``, the 4 products ``v_i E`` and ``E^2`` (:func:`gn_sums_kernel`)."""


@wp.func
def image_gradient(
    pixels: wp.array(dtype=float), start: int, width: int, height: int, s: float, l: float, h: float
) -> wp.vec2:
    """(dDN/ds, dDN/dl) at continuous pixel coordinates: central differences of the bilinear
    interpolant over +-h pixels (h = 1/2: the interpolant's slope averaged over the pixel around the
    point, continuous where the interpolant's own slope jumps at pixel centres; h = 1/4 and 1 gave the
    same locations within 0.01 pixel RMS on rendered terrain)."""
    gs = (
        image_bilinear(pixels, start, width, height, s + h, l)[0]
        - image_bilinear(pixels, start, width, height, s - h, l)[0]
    )
    gl = (
        image_bilinear(pixels, start, width, height, s, l + h)[0]
        - image_bilinear(pixels, start, width, height, s, l - h)[0]
    )
    return wp.vec2(gs / (2.0 * h), gl / (2.0 * h))


@wp.func
def template_slope(
    tmpl: wp.array2d(dtype=float),
    template_valid: wp.array2d(dtype=wp.uint8),
    tr: int,
    n: int,
    col: int,
    row: int,
) -> wp.vec3:
    """``(dT/dcol, dT/drow, ok)`` of template row ``tr`` at map pixel (col, row), per map pixel:
    central differences between valid neighbours, one-sided where only one is valid; ``ok = 0`` where
    an axis has neither."""
    p = row * n + col
    t0 = tmpl[tr, p]
    g = wp.vec2(0.0, 0.0)
    ok = float(1.0)  # noqa: UP018 (Warp: dynamic loop variable)
    for axis in range(2):
        step = 1
        at = col
        if axis == 1:
            step = n
            at = row
        lo = bool(False)  # noqa: UP018 (Warp: dynamic loop variable)
        hi = bool(False)  # noqa: UP018 (Warp: dynamic loop variable)
        if at > 0:
            lo = template_valid[tr, p - step] != wp.uint8(0)
        if at < n - 1:
            hi = template_valid[tr, p + step] != wp.uint8(0)
        d = float(0.0)  # noqa: UP018 (Warp: dynamic loop variable)
        if lo and hi:
            d = 0.5 * (tmpl[tr, p + step] - tmpl[tr, p - step])
        elif hi:
            d = tmpl[tr, p + step] - t0
        elif lo:
            d = t0 - tmpl[tr, p - step]
        else:
            ok = 0.0
        g[axis] = d
    return wp.vec3(g[0], g[1], ok)


@wp.kernel
def gn_sums_kernel(
    maps: wp.array(dtype=MapView),
    images: wp.array(dtype=ImageView),
    cams: wp.array(dtype=CameraView),
    pixels: wp.array(dtype=float),
    heights: wp.array(dtype=float),
    pair_image: wp.array2d(dtype=int),
    pair_nsub: wp.array2d(dtype=int),
    pair_map: wp.array(dtype=int),
    pair_slot: wp.array(dtype=int),
    tmpl: wp.array2d(dtype=float),
    template_valid: wp.array2d(dtype=wp.uint8),
    trow: wp.array(dtype=int),
    r: int,
    offset: wp.array(dtype=wp.vec2d),
    symmetric: int,
    gain: wp.array(dtype=wp.float64),
    sums: wp.array2d(dtype=wp.float64),
):
    """Float64 sums of the Gauss-Newton (Lucas-Kanade) step of the image-plane offset ``D``: map
    pixel p is sampled as in :func:`refine_sums_kernel` (footprint taps at ``project(P_tap) + D``),
    with its image gradient ``G = dE/dD`` (:func:`image_gradient`, averaged over the taps like
    the value). With ``symmetric`` the gradient is the mean of that and the template's own,
    ``gain dT/dD = gain (dT / d(col, row)) J_p^-1`` (:func:`template_slope`; ``J_p`` the local
    image pixels per map pixel, from the projections of the pixel's four neighbours on the map's
    heights; ``gain`` the pair's current estimate), and a template pixel without a valid neighbour
    along an axis is left out; the columns are those of :data:`NGN`. Samples out of frame or
    saturated are skipped. Dim (pairs, N); ``sums``
    (pairs, NGN) zeroed by the caller."""
    pi, row = wp.tid()
    mi = pair_map[pi]
    k = pair_slot[pi]
    m = maps[mi]
    img = images[pair_image[mi, k]]
    cam = cams[mi * pair_image.shape[1] + k]
    nsub = pair_nsub[mi, k]
    ne = 2 * m.half_size + 1
    n = ne - 2 * r
    q = (n - 1) // 2
    off = offset[pi]
    ds = float(off[0])
    dl = float(off[1])
    tr = trow[pi]
    s = m.scale
    acc = vec15d()
    for col in range(n):
        p = row * n + col
        if template_valid[tr, p] != wp.uint8(0):
            x1 = float(col - q) * s
            x2 = float(row - q) * s
            val = wp.vec3(0.0, 0.0, 0.0)
            peak = wp.float32(0.0)
            inside = wp.int32(1)
            for a in range(nsub):
                for b in range(nsub):
                    du = (float(a) + 0.5) / float(nsub) - 0.5
                    dv = (float(b) + 0.5) / float(nsub) - 0.5
                    hs = map_height(heights, m.start, ne, float(col + r) + du, float(row + r) + dv)
                    ps = (x1 + du * s) * m.u1 + (x2 + dv * s) * m.u2 + hs * m.u3
                    pix = camera_project(cam, ps)
                    pix = wp.vec3(pix[0] + ds, pix[1] + dl, pix[2])
                    if camera_in_frame(cam, pix):
                        tap = image_bilinear(pixels, img.start, cam.width, cam.height, pix[0], pix[1])
                        g = image_gradient(pixels, img.start, cam.width, cam.height, pix[0], pix[1], 0.5)
                        val += wp.vec3(tap[0], g[0], g[1])
                        peak = wp.max(peak, tap[1])
                    else:
                        inside = 0
            use = inside != 0 and peak < img.max_dn
            tg = wp.vec3(0.0, 0.0, 0.0)
            if use and symmetric != 0:
                tg = template_slope(tmpl, template_valid, tr, n, col, row)
                use = tg[2] != 0.0
            if use:
                w = wp.float64(1.0) / wp.float64(float(nsub * nsub))
                e = wp.float64(val[0]) * w
                v0 = wp.float64(val[1]) * w
                v1 = wp.float64(val[2]) * w
                if symmetric != 0:
                    # the local Jacobian: where the four neighbouring map pixels project
                    c0 = m.start + (row + r) * ne + (col + r)
                    pe = camera_project(cam, (x1 + s) * m.u1 + x2 * m.u2 + heights[c0 + 1] * m.u3)
                    pw = camera_project(cam, (x1 - s) * m.u1 + x2 * m.u2 + heights[c0 - 1] * m.u3)
                    pn = camera_project(cam, x1 * m.u1 + (x2 + s) * m.u2 + heights[c0 + ne] * m.u3)
                    pso = camera_project(cam, x1 * m.u1 + (x2 - s) * m.u2 + heights[c0 - ne] * m.u3)
                    j00 = wp.float64(0.5 * (pe[0] - pw[0]))
                    j01 = wp.float64(0.5 * (pn[0] - pso[0]))
                    j10 = wp.float64(0.5 * (pe[1] - pw[1]))
                    j11 = wp.float64(0.5 * (pn[1] - pso[1]))
                    det = j00 * j11 - j01 * j10
                    if wp.abs(det) > wp.float64(1.0e-12):
                        g0 = wp.float64(tg[0]) * gain[pi]
                        g1 = wp.float64(tg[1]) * gain[pi]
                        # the row vector (g0, g1) J_p^-1
                        v0 = wp.float64(0.5) * (v0 + (g0 * j11 - g1 * j10) / det)
                        v1 = wp.float64(0.5) * (v1 + (-g0 * j01 + g1 * j00) / det)
                v2 = wp.float64(tmpl[tr, p])
                v3 = wp.float64(1.0)
                acc[0] += v0 * v0
                acc[1] += v0 * v1
                acc[2] += v0 * v2
                acc[3] += v0 * v3
                acc[4] += v1 * v1
                acc[5] += v1 * v2
                acc[6] += v1 * v3
                acc[7] += v2 * v2
                acc[8] += v2 * v3
                acc[9] += v3 * v3
                acc[10] += v0 * e
                acc[11] += v1 * e
                acc[12] += v2 * e
                acc[13] += v3 * e
                acc[14] += e * e
    if acc[9] > wp.float64(0.0):
        for c in range(15):
            wp.atomic_add(sums, pi, c, acc[c])


@wp.kernel
def gn_step_kernel(
    sums: wp.array2d(dtype=wp.float64),
    jac: wp.array(dtype=wp.mat22d),
    min_count: wp.array(dtype=float),
    step: wp.array2d(dtype=wp.float64),
    gain: wp.array(dtype=wp.float64),
):
    """The Gauss-Newton step of every pair, in map pixels along (u1, u2); dim (pairs,).

    Linearising the image about the current offset, ``E(D + dD) ~ E + G . dD``, the model
    ``E(D + dD) = gain T + background`` is linear in ``(dD, gain, background)``: the least-squares
    solution of ``G . dD - gain T - background = -E`` over the sampled pixels (4 x 4 normal
    equations from the sums, float64 Gaussian elimination with partial pivoting). The step is
    ``J^-1 dD`` (``J`` image pixels per map pixel), each component clamped to +-1 map pixel; 0 with
    fewer than ``min_count`` pixels or a singular system. A solved gain above 0 replaces the pair's
    ``gain`` (the symmetric gradient of the next pass uses it)."""
    pi = wp.tid()
    a = wp.mat44d()
    rhs = wp.vec4d()
    idx = wp.int32(0)
    for i in range(4):
        for j in range(i, 4):
            a[i, j] = sums[pi, idx]
            a[j, i] = sums[pi, idx]
            idx += 1
        rhs[i] = -sums[pi, 10 + i]
    step[pi, 0] = wp.float64(0.0)
    step[pi, 1] = wp.float64(0.0)
    if a[3, 3] < wp.float64(min_count[pi]) or a[3, 3] < wp.float64(4.0):
        return
    scale = wp.float64(0.0)
    for i in range(4):
        scale = wp.max(scale, wp.abs(a[i, i]))
    # forward elimination with partial pivoting
    for c in range(4):
        piv = c
        best = wp.abs(a[c, c])
        for rr in range(c + 1, 4):
            if wp.abs(a[rr, c]) > best:
                best = wp.abs(a[rr, c])
                piv = rr
        if best <= wp.float64(1.0e-12) * scale:
            return
        if piv != c:
            for j in range(4):
                t = a[c, j]
                a[c, j] = a[piv, j]
                a[piv, j] = t
            t = rhs[c]
            rhs[c] = rhs[piv]
            rhs[piv] = t
        for rr in range(c + 1, 4):
            f = a[rr, c] / a[c, c]
            for j in range(c, 4):
                a[rr, j] = a[rr, j] - f * a[c, j]
            rhs[rr] = rhs[rr] - f * rhs[c]
    x = wp.vec4d()
    for ii in range(4):
        i = 3 - ii
        v = rhs[i]
        for j in range(i + 1, 4):
            v = v - a[i, j] * x[j]
        x[i] = v / a[i, i]
    if x[2] < wp.float64(0.0):
        gain[pi] = -x[2]  # the solution is (dD, -gain, -background)
    jm = jac[pi]
    det = jm[0, 0] * jm[1, 1] - jm[0, 1] * jm[1, 0]
    if wp.abs(det) <= wp.float64(1.0e-30):
        return
    s0 = (jm[1, 1] * x[0] - jm[0, 1] * x[1]) / det
    s1 = (-jm[1, 0] * x[0] + jm[0, 0] * x[1]) / det
    step[pi, 0] = wp.clamp(s0, wp.float64(-1.0), wp.float64(1.0))
    step[pi, 1] = wp.clamp(s1, wp.float64(-1.0), wp.float64(1.0))
