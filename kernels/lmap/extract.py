"""Warp kernels of extraction / ortho-rectification (docs/method.md section 2).

One launch covers every (map pixel, image) pair of M maps of one size: launch dim (M, Kmax, P), the
layout of the solver's sample stack (map m, its image slot k < Kmax, pixel p = row * N + col, i.e.
flat element ``(j + Q) * N + (i + Q)`` of map pixel (i, j)). Slots k >= K_m of a map with fewer
images (``pair_image[m, k] < 0``) and inactive maps (``active[m] == 0``) are skipped: their samples
keep what they held (the padding written once at allocation: invalid).

Frames: map-local float32 positions ``P - V`` in body-frame components; each pair's camera view is
relative to its map's centre V; the global shape's BVH is relative to its own origin and each map
carries ``offset = V - origin``. Output view vectors are in map axes (components along u1, u2, u3).
"""

import warp as wp
from spcwarp.kernels.core.camera import CameraView, camera_in_frame, camera_project

wp.set_module_options({"enable_backward": False})

FLAG_OUT_OF_FRAME = wp.constant(1)
FLAG_HIDDEN = wp.constant(2)
FLAG_SHADOWED = wp.constant(4)
FLAG_UNLIT = wp.constant(8)
FLAG_UNSEEN = wp.constant(16)
FLAG_SATURATED = wp.constant(32)

BIG = wp.constant(1.0e20)


@wp.struct
class MapView:
    """Kernel view of one L-map: geometry, where its heights start in the flat array, its BVH.

    offset : V - (global shape origin), metres
    u1, u2, u3 : map axes in the body frame
    scale : metres per pixel; half_size : Q
    start : index of the map's pixel (0, 0) corner element in the flat heights array
    surface : wp.Mesh id of the map's own height field (vertices P - V)
    """

    offset: wp.vec3
    u1: wp.vec3
    u2: wp.vec3
    u3: wp.vec3
    scale: float
    half_size: int
    start: int
    surface: wp.uint64


@wp.struct
class ImageView:
    """Kernel view of one image: where its pixels start in the flat DN array, its Sun and noise model.

    start : index of pixel [0, 0] in the flat array (row-major [line, sample], width from the camera)
    sun : unit vector to the Sun, body frame
    read_var : read-noise variance, DN^2; inv_electrons : 1 / electrons_per_dn (0: no shot noise)
    quant_var : quantisation variance, DN^2 (1/12 for integer images, else 0)
    max_dn : saturation level, DN (1e20 for none)
    """

    start: int
    sun: wp.vec3
    read_var: float
    inv_electrons: float
    quant_var: float
    max_dn: float


@wp.func
def map_height(heights: wp.array(dtype=float), start: int, n: int, c: float, r: float) -> float:
    """Bilinear height at continuous array coordinates (column c, row r), clamped to the grid."""
    cc = wp.clamp(c, 0.0, float(n - 1))
    rr = wp.clamp(r, 0.0, float(n - 1))
    c0 = wp.min(int(wp.floor(cc)), n - 2)
    r0 = wp.min(int(wp.floor(rr)), n - 2)
    fc = cc - float(c0)
    fr = rr - float(r0)
    h00 = heights[start + r0 * n + c0]
    h01 = heights[start + r0 * n + c0 + 1]
    h10 = heights[start + (r0 + 1) * n + c0]
    h11 = heights[start + (r0 + 1) * n + c0 + 1]
    return (1.0 - fr) * ((1.0 - fc) * h00 + fc * h01) + fr * ((1.0 - fc) * h10 + fc * h11)


@wp.func
def map_slopes(
    heights: wp.array(dtype=float), start: int, n: int, col: int, row: int, scale: float
) -> wp.vec2:
    """(t1, t2) by central differences of the heights (one-sided at the border), as numpy.gradient."""
    cl = wp.max(col - 1, 0)
    cr = wp.min(col + 1, n - 1)
    ru = wp.max(row - 1, 0)
    rd = wp.min(row + 1, n - 1)
    t1 = (heights[start + row * n + cr] - heights[start + row * n + cl]) / (float(cr - cl) * scale)
    t2 = (heights[start + rd * n + col] - heights[start + ru * n + col]) / (float(rd - ru) * scale)
    return wp.vec2(t1, t2)


@wp.func
def image_bilinear(
    image: wp.array(dtype=float), start: int, width: int, height: int, s: float, l: float
) -> wp.vec2:
    """(bilinear DN, max DN of the 4 taps) at continuous pixel coordinates, clamped to the edge."""
    fx = s - 0.5
    fy = l - 0.5
    x0 = int(wp.floor(fx))
    y0 = int(wp.floor(fy))
    wx = fx - float(x0)
    wy = fy - float(y0)
    xa = wp.clamp(x0, 0, width - 1)
    xb = wp.clamp(x0 + 1, 0, width - 1)
    ya = wp.clamp(y0, 0, height - 1)
    yb = wp.clamp(y0 + 1, 0, height - 1)
    v00 = image[start + ya * width + xa]
    v01 = image[start + ya * width + xb]
    v10 = image[start + yb * width + xa]
    v11 = image[start + yb * width + xb]
    v = (1.0 - wy) * ((1.0 - wx) * v00 + wx * v01) + wy * ((1.0 - wx) * v10 + wx * v11)
    return wp.vec2(v, wp.max(wp.max(v00, v01), wp.max(v10, v11)))


@wp.func
def shape_blocks(
    shape: wp.uint64,
    start: wp.vec3,
    d: wp.vec3,
    max_t: float,
    offset: wp.vec3,
    u1: wp.vec3,
    u2: wp.vec3,
    extent: float,
    step: float,
) -> bool:
    """Whether a ray (map-local start, unit d) hits the front of the global shape outside the footprint.

    Skipped hits (up to 16 are stepped over):

    - inside the footprint (map-plane coordinates |x1|, |x2| <= extent): there the map's own height
      field stands for the terrain (a smoothed global shape above a crater floor must not shadow it);
    - back faces (the ray leaving the global shape from inside): the map's surface may lie below the
      smoothed global surface near its border; a real occluder is entered through a front face.
    """
    t0 = wp.float32(0.0)
    origin = start + offset
    for _it in range(16):
        if t0 >= max_t:
            return False
        q = wp.mesh_query_ray(shape, origin + t0 * d, d, max_t - t0)
        if not q.result:
            return False
        t_hit = t0 + q.t
        hp = start + t_hit * d
        if q.sign > 0.0 and (wp.abs(wp.dot(hp, u1)) > extent or wp.abs(wp.dot(hp, u2)) > extent):
            return True
        t0 = t_hit + step
    return False


@wp.kernel
def extract_kernel(
    maps: wp.array(dtype=MapView),
    images: wp.array(dtype=ImageView),
    cams: wp.array(dtype=CameraView),
    pair_image: wp.array2d(dtype=int),
    pair_nsub: wp.array2d(dtype=int),
    pair_noise_scale: wp.array2d(dtype=float),
    active: wp.array(dtype=wp.uint8),
    heights: wp.array(dtype=float),
    pixels: wp.array(dtype=float),
    shape: wp.uint64,
    use_shape: int,
    check_hidden: int,
    check_shadow: int,
    ray_offset: float,
    sigma_floor: float,
    brightness: wp.array3d(dtype=float),
    sigma: wp.array3d(dtype=float),
    valid: wp.array3d(dtype=wp.uint8),
    flags: wp.array3d(dtype=wp.uint8),
    view: wp.array3d(dtype=wp.vec3),
    phase: wp.array3d(dtype=float),
):
    """One (map pixel, image) sample: footprint-averaged DN, its sigma (at least ``sigma_floor``),
    validity and geometry. ``cams`` holds pair (m, k) at ``m * Kmax + k``. Launch dim (M, Kmax, P)."""
    mi, k, local = wp.tid()
    if active[mi] == wp.uint8(0):
        return
    ii = pair_image[mi, k]
    if ii < 0:
        return
    m = maps[mi]
    img = images[ii]
    cam = cams[mi * pair_image.shape[1] + k]
    q = m.half_size
    n = 2 * q + 1
    row = local // n
    col = local - row * n
    s = m.scale
    h = heights[m.start + local]
    x1 = float(col - q) * s
    x2 = float(row - q) * s
    P = x1 * m.u1 + x2 * m.u2 + h * m.u3

    # geometry: surface normal from the current heights, directions to the camera and the Sun
    t = map_slopes(heights, m.start, n, col, row, s)
    nrm = wp.normalize(m.u3 - t[0] * m.u1 - t[1] * m.u2)
    to_cam = cam.position - P
    dist = wp.length(to_cam)
    e = to_cam / dist
    sun = img.sun
    mu0 = wp.dot(nrm, sun)
    mu = wp.dot(nrm, e)
    view[mi, k, local] = wp.vec3(wp.dot(e, m.u1), wp.dot(e, m.u2), wp.dot(e, m.u3))
    phase[mi, k, local] = wp.acos(wp.clamp(wp.dot(e, sun), -1.0, 1.0))

    f = wp.int32(0)
    if mu0 <= 0.0:
        f = f | FLAG_UNLIT
    if mu <= 0.0:
        f = f | FLAG_UNSEEN

    # footprint sampling: n_sub x n_sub bilinear taps over the map pixel's square (heights bilinear)
    nsub = pair_nsub[mi, k]
    acc = wp.float32(0.0)
    peak = wp.float32(0.0)
    inside = wp.int32(1)
    for a in range(nsub):
        for b in range(nsub):
            du = (float(a) + 0.5) / float(nsub) - 0.5
            dv = (float(b) + 0.5) / float(nsub) - 0.5
            hs = h
            if nsub > 1:
                hs = map_height(heights, m.start, n, float(col) + du, float(row) + dv)
            ps = (x1 + du * s) * m.u1 + (x2 + dv * s) * m.u2 + hs * m.u3
            pix = camera_project(cam, ps)
            if camera_in_frame(cam, pix):
                tap = image_bilinear(pixels, img.start, cam.width, cam.height, pix[0], pix[1])
                acc += tap[0]
                peak = wp.max(peak, tap[1])
            else:
                inside = 0
    if inside == 0:
        f = f | FLAG_OUT_OF_FRAME
        acc = 0.0
    else:
        acc = acc / float(nsub * nsub)
        if peak >= img.max_dn:
            f = f | FLAG_SATURATED

    # visibility and shadow rays against the map's height field and the global shape
    eps = ray_offset * s
    if check_hidden != 0 and (f & (FLAG_UNSEEN | FLAG_OUT_OF_FRAME)) == 0:
        start = P + eps * e
        blocked = wp.mesh_query_ray_anyhit(m.surface, start, e, dist - eps)
        if not blocked and use_shape != 0:
            blocked = shape_blocks(
                shape, start, e, dist - eps, m.offset, m.u1, m.u2, (float(q) + 0.5) * s, eps
            )
        if blocked:
            f = f | FLAG_HIDDEN
    if check_shadow != 0 and (f & FLAG_UNLIT) == 0:
        start = P + eps * sun
        blocked = wp.mesh_query_ray_anyhit(m.surface, start, sun, BIG)
        if not blocked and use_shape != 0:
            blocked = shape_blocks(shape, start, sun, BIG, m.offset, m.u1, m.u2, (float(q) + 0.5) * s, eps)
        if blocked:
            f = f | FLAG_SHADOWED

    var = img.read_var + wp.max(acc, 0.0) * img.inv_electrons + img.quant_var
    brightness[mi, k, local] = acc
    sigma[mi, k, local] = wp.max(wp.sqrt(var) * pair_noise_scale[mi, k], sigma_floor)
    flags[mi, k, local] = wp.uint8(f)
    if f == 0:
        valid[mi, k, local] = wp.uint8(1)
    else:
        valid[mi, k, local] = wp.uint8(0)
