"""Camera projection (docs/camera.md, docs/method.md section 1, Eq. 1) as Warp functions shared by every stage.

Pixel convention (the one place it is pinned): an image is an array ``[line, sample]``; the
continuous pixel coordinates of a point are ``sample = s0 + X1 / p`` and ``line = l0 + X2 / p`` with
``X_n = f ((P - W) . c_n) / ((P - W) . c3)``; the centre of pixel ``[row, col]`` is at
``(sample, line) = (col + 0.5, row + 0.5)``. ``c1`` points along increasing sample (right),
``c2`` along increasing line (down), ``c3`` is the boresight, ``c1 x c2 = c3``.

Cameras with a K-matrix or distortion (``CameraView.model == 1``) follow the chain of
docs/camera.md: normalised coordinates ``a = (P - W).c1 / (P - W).c3``, ``b`` likewise; the
Brown-Conrady radial/tangential terms on (a, b); focal-plane metres ``x = f a_d``, ``y = f b_d``;
SPC's ``X = x (1 + D1) g``, ``Y = y (1 + D1) g`` with ``g = 1 + D2 (U^2 + V^2) + D3 V + D4 U``
(``U = x (1 + D1)``, ``V = y (1 + D1)``); and ``sample = s0 + K11 X + K12 Y + K13 X Y``,
``line = l0 + K21 X + K22 Y + K23 X Y``. The plain pinhole (``model == 0``) keeps the
original two-line formula, so its results are bit-identical to those before the models existed.
:func:`camera_ray` inverts the general chain by :data:`RAY_NEWTON_STEPS` float32 Newton steps from
the K-affine, distortion-free guess (accuracy: docs/camera.md).

The float64 geometry solves use the same chain through :class:`LensModel64`,
:func:`lens_distort64`, :func:`lens_distort_jacobian64` and :func:`lens_on_branch64` (float64
copies of :func:`camera_distort`, :func:`camera_distort_jacobian` and :func:`camera_on_branch`).

Positions are float32 relative to a host-chosen origin (the body centre for renders of small bodies,
the L-map centre for map work) so that no kernel sees a large absolute coordinate.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

RAY_NEWTON_STEPS = wp.constant(6)


@wp.struct
class CameraView:
    """Kernel view of :class:`spcwarp.core.camera.Camera`, positions relative to an origin.

    position : spacecraft position W - origin, metres
    c1, c2, c3 : camera axes in the body frame (rows of the body-to-camera rotation)
    focal_length : metres
    pixel_pitch : metres per pixel
    s0, l0 : principal point, pixels (continuous coordinates)
    width, height : image size, pixels
    model : 0 the plain pinhole (K and distortion unused), 1 the general chain
    k1, k2 : K-matrix rows (K_i1, K_i2, K_i3): pixels per metre, pixels per metre, pixels per m^2
    spc : SPC distortion (D1, D2, D3, D4): 1, per m^2, per m, per m (focal-plane metres)
    radial : Brown-Conrady (k1, k2, k3) on normalised coordinates (dimensionless)
    tangential : Brown-Conrady (p1, p2) on normalised coordinates (dimensionless)
    """

    position: wp.vec3
    c1: wp.vec3
    c2: wp.vec3
    c3: wp.vec3
    focal_length: float
    pixel_pitch: float
    s0: float
    l0: float
    width: int
    height: int
    model: int
    k1: wp.vec3
    k2: wp.vec3
    spc: wp.vec4
    radial: wp.vec3
    tangential: wp.vec2


@wp.func
def camera_distort(cam: CameraView, a: float, b: float) -> wp.vec2:
    """Pixel offsets (sample - s0, line - l0) of normalised coordinates (a, b) through the general chain."""
    r2 = a * a + b * b
    rad = 1.0 + r2 * (cam.radial[0] + r2 * (cam.radial[1] + r2 * cam.radial[2]))
    p1 = cam.tangential[0]
    p2 = cam.tangential[1]
    ad = a * rad + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a)
    bd = b * rad + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b
    e = cam.focal_length * (1.0 + cam.spc[0])
    u = e * ad
    v = e * bd
    g = 1.0 + cam.spc[1] * (u * u + v * v) + cam.spc[2] * v + cam.spc[3] * u
    x = u * g
    y = v * g
    return wp.vec2(
        cam.k1[0] * x + cam.k1[1] * y + cam.k1[2] * x * y,
        cam.k2[0] * x + cam.k2[1] * y + cam.k2[2] * x * y,
    )


@wp.func
def camera_distort_jacobian(cam: CameraView, a: float, b: float) -> wp.mat22:
    """d(sample, line) / d(a, b) of :func:`camera_distort` (pixels per unit normalised coordinate)."""
    r2 = a * a + b * b
    rad = 1.0 + r2 * (cam.radial[0] + r2 * (cam.radial[1] + r2 * cam.radial[2]))
    drad = cam.radial[0] + r2 * (2.0 * cam.radial[1] + 3.0 * r2 * cam.radial[2])
    p1 = cam.tangential[0]
    p2 = cam.tangential[1]
    ad = a * rad + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a)
    bd = b * rad + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b
    cross = 2.0 * a * b * drad + 2.0 * p1 * a + 2.0 * p2 * b
    jb = wp.mat22(
        rad + 2.0 * a * a * drad + 2.0 * p1 * b + 6.0 * p2 * a,
        cross,
        cross,
        rad + 2.0 * b * b * drad + 6.0 * p1 * b + 2.0 * p2 * a,
    )
    e = cam.focal_length * (1.0 + cam.spc[0])
    u = e * ad
    v = e * bd
    g = 1.0 + cam.spc[1] * (u * u + v * v) + cam.spc[2] * v + cam.spc[3] * u
    gu = 2.0 * cam.spc[1] * u + cam.spc[3]
    gv = 2.0 * cam.spc[1] * v + cam.spc[2]
    js = wp.mat22(g + u * gu, u * gv, v * gu, g + v * gv)
    x = u * g
    y = v * g
    jk = wp.mat22(
        cam.k1[0] + cam.k1[2] * y,
        cam.k1[1] + cam.k1[2] * x,
        cam.k2[0] + cam.k2[2] * y,
        cam.k2[1] + cam.k2[2] * x,
    )
    return (jk * js) * (e * jb)


@wp.func
def camera_on_branch(cam: CameraView, a: float, b: float) -> bool:
    """True where the chain at (a, b) is on the branch of the image centre (as the host's ``undistort``).

    Every stage keeps its orientation and its scale factor positive: Brown ``R > 0``, SPC ``g > 0``,
    and the determinants of the Brown, SPC and K stage Jacobians keep their signs. Beyond a fold of
    the model (e.g. strong barrel distortion far outside the field) this is False.
    """
    r2 = a * a + b * b
    rad = 1.0 + r2 * (cam.radial[0] + r2 * (cam.radial[1] + r2 * cam.radial[2]))
    drad = cam.radial[0] + r2 * (2.0 * cam.radial[1] + 3.0 * r2 * cam.radial[2])
    p1 = cam.tangential[0]
    p2 = cam.tangential[1]
    cross = 2.0 * a * b * drad + 2.0 * p1 * a + 2.0 * p2 * b
    db = (rad + 2.0 * a * a * drad + 2.0 * p1 * b + 6.0 * p2 * a) * (
        rad + 2.0 * b * b * drad + 6.0 * p1 * b + 2.0 * p2 * a
    ) - cross * cross
    ad = a * rad + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a)
    bd = b * rad + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b
    e = cam.focal_length * (1.0 + cam.spc[0])
    u = e * ad
    v = e * bd
    g = 1.0 + cam.spc[1] * (u * u + v * v) + cam.spc[2] * v + cam.spc[3] * u
    gu = 2.0 * cam.spc[1] * u + cam.spc[3]
    gv = 2.0 * cam.spc[1] * v + cam.spc[2]
    ds = (g + u * gu) * (g + v * gv) - u * gv * v * gu
    x = u * g
    y = v * g
    dk = (cam.k1[0] + cam.k1[2] * y) * (cam.k2[1] + cam.k2[2] * x) - (cam.k1[1] + cam.k1[2] * x) * (
        cam.k2[0] + cam.k2[2] * y
    )
    det = cam.k1[0] * cam.k2[1] - cam.k1[1] * cam.k2[0]
    return rad > 0.0 and g > 0.0 and db > 0.0 and ds > 0.0 and dk * det > 0.0


@wp.func
def camera_project(cam: CameraView, p: wp.vec3) -> wp.vec3:
    """Project point ``p`` (relative to the origin): returns (sample, line, depth); depth <= 0 behind.

    A point behind the camera, or (general model) beyond a fold of the distortion
    (:func:`camera_on_branch` False), gets (sample, line) = (-1e30, -1e30): never in the frame.
    """
    d = p - cam.position
    z = wp.dot(d, cam.c3)
    if z <= 0.0:
        return wp.vec3(-1.0e30, -1.0e30, z)
    if cam.model == 0:
        x1 = cam.focal_length * wp.dot(d, cam.c1) / z
        x2 = cam.focal_length * wp.dot(d, cam.c2) / z
        return wp.vec3(cam.s0 + x1 / cam.pixel_pitch, cam.l0 + x2 / cam.pixel_pitch, z)
    a = wp.dot(d, cam.c1) / z
    b = wp.dot(d, cam.c2) / z
    if not camera_on_branch(cam, a, b):
        return wp.vec3(-1.0e30, -1.0e30, z)
    o = camera_distort(cam, a, b)
    return wp.vec3(cam.s0 + o[0], cam.l0 + o[1], z)


@wp.func
def camera_undistort(cam: CameraView, sample: float, line: float) -> wp.vec2:
    """Normalised coordinates (a, b) of continuous pixel (sample, line): the general chain inverted.

    Starts from the inverse of K's linear part without distortion and takes ``RAY_NEWTON_STEPS``
    Newton steps on the whole chain (float32; accuracy in docs/camera.md).
    """
    ts = sample - cam.s0
    tl = line - cam.l0
    det = cam.k1[0] * cam.k2[1] - cam.k1[1] * cam.k2[0]
    e = cam.focal_length * (1.0 + cam.spc[0])
    a = (cam.k2[1] * ts - cam.k1[1] * tl) / (det * e)
    b = (cam.k1[0] * tl - cam.k2[0] * ts) / (det * e)
    for _it in range(RAY_NEWTON_STEPS):
        o = camera_distort(cam, a, b)
        j = camera_distort_jacobian(cam, a, b)
        rs = o[0] - ts
        rl = o[1] - tl
        dj = j[0, 0] * j[1, 1] - j[0, 1] * j[1, 0]
        if dj != 0.0:
            a = a - (j[1, 1] * rs - j[0, 1] * rl) / dj
            b = b - (j[0, 0] * rl - j[1, 0] * rs) / dj
    return wp.vec2(a, b)


@wp.func
def camera_ray(cam: CameraView, sample: float, line: float) -> wp.vec3:
    """Unit direction (body frame) of the ray through continuous pixel coordinates (sample, line).

    General model: :func:`camera_undistort` (fixed Newton steps, no convergence flag; the host checks
    on construction that the model inverts over the image). Measured: the float64 projection of the
    float32 ray returns to its pixel within 6e-5 px for models moving pixels by up to 250 px, a few
    times the 1.5e-5 px of rounding the exact ray to float32 (docs/camera.md).
    """
    if cam.model == 0:
        x1 = (sample - cam.s0) * cam.pixel_pitch
        x2 = (line - cam.l0) * cam.pixel_pitch
        return wp.normalize(x1 * cam.c1 + x2 * cam.c2 + cam.focal_length * cam.c3)
    ab = camera_undistort(cam, sample, line)
    return wp.normalize(ab[0] * cam.c1 + ab[1] * cam.c2 + cam.c3)


@wp.func
def camera_in_frame(cam: CameraView, pix: wp.vec3) -> bool:
    """True when projected coordinates ``pix`` (from :func:`camera_project`) fall inside the image."""
    return (
        pix[2] > 0.0
        and pix[0] >= 0.0
        and pix[1] >= 0.0
        and pix[0] < float(cam.width)
        and pix[1] < float(cam.height)
    )


@wp.kernel
def project_points_kernel(cam: CameraView, points: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = camera_project(cam, points[i])


@wp.kernel
def pixel_rays_kernel(cam: CameraView, pixels: wp.array(dtype=wp.vec2), out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    px = pixels[i]
    out[i] = camera_ray(cam, px[0], px[1])


# ---------------------------------------------------------------------------------------------------
# float64 chain (the geometry solves)
# ---------------------------------------------------------------------------------------------------


@wp.struct
class LensModel64:
    """Float64 intrinsic chain of a camera with a K-matrix or distortion, for the geometry solves.

    The same chain as :func:`camera_distort` (docs/camera.md), all in float64:

    focal_length : metres
    k1, k2 : K-matrix rows (K_i1, K_i2, K_i3): pixels per metre, pixels per metre, pixels per m^2
    spc : SPC distortion (D1, D2, D3, D4): 1, per m^2, per m, per m (focal-plane metres)
    radial : Brown-Conrady (k1, k2, k3) on normalised coordinates (dimensionless)
    tangential : Brown-Conrady (p1, p2) on normalised coordinates (dimensionless)
    """

    focal_length: wp.float64
    k1: wp.vec3d
    k2: wp.vec3d
    spc: wp.vec4d
    radial: wp.vec3d
    tangential: wp.vec2d


@wp.func
def lens_distort64(m: LensModel64, a: wp.float64, b: wp.float64) -> wp.vec2d:
    """Pixel offsets (sample - s0, line - l0) of normalised (a, b) through the chain, float64.

    The operations are those of the host reference ``Camera._chain``, in the same order.
    """
    one = wp.float64(1.0)
    two = wp.float64(2.0)
    r2 = a * a + b * b
    rad = one + r2 * (m.radial[0] + r2 * (m.radial[1] + r2 * m.radial[2]))
    p1 = m.tangential[0]
    p2 = m.tangential[1]
    ad = a * rad + two * p1 * a * b + p2 * (r2 + two * a * a)
    bd = b * rad + p1 * (r2 + two * b * b) + two * p2 * a * b
    e = m.focal_length * (one + m.spc[0])
    u = e * ad
    v = e * bd
    g = one + m.spc[1] * (u * u + v * v) + m.spc[2] * v + m.spc[3] * u
    x = u * g
    y = v * g
    return wp.vec2d(
        m.k1[0] * x + m.k1[1] * y + m.k1[2] * x * y,
        m.k2[0] * x + m.k2[1] * y + m.k2[2] * x * y,
    )


@wp.func
def lens_distort_jacobian64(m: LensModel64, a: wp.float64, b: wp.float64) -> wp.mat22d:
    """d(sample, line) / d(a, b) of :func:`lens_distort64`, float64 (pixels per unit normalised coordinate).

    The product ``J_K J_SPC (e J_Brown)`` of the stage Jacobians, ``e = f (1 + D1)``.
    """
    one = wp.float64(1.0)
    two = wp.float64(2.0)
    three = wp.float64(3.0)
    six = wp.float64(6.0)
    r2 = a * a + b * b
    rad = one + r2 * (m.radial[0] + r2 * (m.radial[1] + r2 * m.radial[2]))
    drad = m.radial[0] + r2 * (two * m.radial[1] + three * r2 * m.radial[2])
    p1 = m.tangential[0]
    p2 = m.tangential[1]
    ad = a * rad + two * p1 * a * b + p2 * (r2 + two * a * a)
    bd = b * rad + p1 * (r2 + two * b * b) + two * p2 * a * b
    cross = two * a * b * drad + two * p1 * a + two * p2 * b
    jb = wp.mat22d(
        rad + two * a * a * drad + two * p1 * b + six * p2 * a,
        cross,
        cross,
        rad + two * b * b * drad + six * p1 * b + two * p2 * a,
    )
    e = m.focal_length * (one + m.spc[0])
    u = e * ad
    v = e * bd
    g = one + m.spc[1] * (u * u + v * v) + m.spc[2] * v + m.spc[3] * u
    gu = two * m.spc[1] * u + m.spc[3]
    gv = two * m.spc[1] * v + m.spc[2]
    js = wp.mat22d(g + u * gu, u * gv, v * gu, g + v * gv)
    x = u * g
    y = v * g
    jk = wp.mat22d(
        m.k1[0] + m.k1[2] * y,
        m.k1[1] + m.k1[2] * x,
        m.k2[0] + m.k2[2] * y,
        m.k2[1] + m.k2[2] * x,
    )
    return (jk @ js) @ (e * jb)


@wp.func
def lens_on_branch64(m: LensModel64, a: wp.float64, b: wp.float64) -> bool:
    """Float64 :func:`camera_on_branch`: True where the chain at (a, b) is on the image centre's branch.

    Brown ``R > 0``, SPC ``g > 0``, and the Brown, SPC and K stage Jacobians keep their orientation
    (as the host's ``Camera.project``, which returns NaN elsewhere).
    """
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    two = wp.float64(2.0)
    three = wp.float64(3.0)
    six = wp.float64(6.0)
    r2 = a * a + b * b
    rad = one + r2 * (m.radial[0] + r2 * (m.radial[1] + r2 * m.radial[2]))
    drad = m.radial[0] + r2 * (two * m.radial[1] + three * r2 * m.radial[2])
    p1 = m.tangential[0]
    p2 = m.tangential[1]
    cross = two * a * b * drad + two * p1 * a + two * p2 * b
    db = (rad + two * a * a * drad + two * p1 * b + six * p2 * a) * (
        rad + two * b * b * drad + six * p1 * b + two * p2 * a
    ) - cross * cross
    ad = a * rad + two * p1 * a * b + p2 * (r2 + two * a * a)
    bd = b * rad + p1 * (r2 + two * b * b) + two * p2 * a * b
    e = m.focal_length * (one + m.spc[0])
    u = e * ad
    v = e * bd
    g = one + m.spc[1] * (u * u + v * v) + m.spc[2] * v + m.spc[3] * u
    gu = two * m.spc[1] * u + m.spc[3]
    gv = two * m.spc[1] * v + m.spc[2]
    ds = (g + u * gu) * (g + v * gv) - u * gv * v * gu
    x = u * g
    y = v * g
    dk = (m.k1[0] + m.k1[2] * y) * (m.k2[1] + m.k2[2] * x) - (m.k1[1] + m.k1[2] * x) * (m.k2[0] + m.k2[2] * y)
    det = m.k1[0] * m.k2[1] - m.k1[1] * m.k2[0]
    return rad > zero and g > zero and db > zero and ds > zero and dk * det > zero
