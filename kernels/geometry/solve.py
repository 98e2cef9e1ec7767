"""Warp kernels of the geometry solves (docs/method.md section 6, Eq. 6-11), all float64.

Two kernels, one thread per observation (a landmark's measured location in one image):

- :func:`linearize_kernel` projects the landmark with its image's body-frame camera (Eq. 1) and
  writes the residual ``y - x`` (pixels) and the Jacobian blocks of the predicted ``x = (sample,
  line)``: 2 x 6 for the image correction ``(dp, dtheta)`` (expressed in the correction frame: the
  per-image matrix ``frame`` T maps a correction to the body frame, ``dW = T dp``, ``theta_body =
  T dtheta``), 2 x 3 for the landmark position (body frame) and 2 x 4 for the rotation parameters
  (``omega[i, k]``: the body-frame rotation vector per unit change of parameter k; a change turns
  the landmark by ``omega x P`` relative to the inertial camera).
- :func:`accumulate_kernel` adds ``J^T M J`` and ``J^T M r`` of every observation into the image
  6 x 6, landmark 3 x 3, rotation 4 x 4 blocks and their couplings (``wp.atomic_add``, float64) and
  writes the per-observation image-landmark block ``J_image^T M J_landmark`` (6 x 3).

With ``d = P - W``, camera coordinates ``x = A d`` (rows of ``A`` are c1, c2, c3) and
``k = (f / p) / x3``, the gradients of sample and line with respect to ``P`` are
``g_s = A^T (k, 0, -k x1 / x3)`` and ``g_l = A^T (0, k, -k x2 / x3)``; with respect to ``W`` they
are ``-g``, and with respect to a small rotation ``theta`` of the axes (``c_i -> c_i + theta x c_i``)
they are ``g x d``.

A camera with a K-matrix or distortion (``cam_model[i] == 1``, docs/camera.md) replaces the pinhole
by the float64 chain ``(sample, line) = (s0, l0) + chain(a, b)`` of the normalised coordinates
``a = x1 / x3``, ``b = x2 / x3`` (:func:`~spcwarp.kernels.core.camera.lens_distort64`). With ``J`` the
chain's 2 x 2 Jacobian (:func:`~spcwarp.kernels.core.camera.lens_distort_jacobian64`) and
``d(a, b) / dx = [(1, 0, -a), (0, 1, -b)] / x3``, the gradients become
``g_r = A^T (J[r, 0] (1, 0, -a) + J[r, 1] (0, 1, -b)) / x3``; the pinhole is the case
``J = (f / p) I``. Such an observation is also unusable (status 0) beyond a fold of the model, where
``Camera.project`` returns NaN. The pinhole (``cam_model[i] == 0``) keeps the original expressions, so
its results are bit-identical to those before the models existed. Kernels import no host code.
"""

import warp as wp
from spcwarp.kernels.core.camera import LensModel64, lens_distort64, lens_distort_jacobian64, lens_on_branch64

wp.set_module_options({"enable_backward": False})


@wp.kernel
def linearize_kernel(
    obs_image: wp.array(dtype=wp.int32),
    obs_landmark: wp.array(dtype=wp.int32),
    obs_pixel: wp.array(dtype=wp.vec2d),
    cam_position: wp.array(dtype=wp.vec3d),
    cam_axes: wp.array(dtype=wp.mat33d),
    cam_intrinsics: wp.array(dtype=wp.vec3d),
    cam_model: wp.array(dtype=wp.int32),
    cam_lens: wp.array(dtype=LensModel64),
    frame: wp.array(dtype=wp.mat33d),
    omega: wp.array2d(dtype=wp.vec3d),
    landmarks: wp.array(dtype=wp.vec3d),
    residual: wp.array(dtype=wp.vec2d),
    j_image: wp.array3d(dtype=wp.float64),
    j_landmark: wp.array3d(dtype=wp.float64),
    j_rotation: wp.array3d(dtype=wp.float64),
    status: wp.array(dtype=wp.int32),
):
    """Residual and Jacobian blocks of one observation; ``status`` 1, or 0 (zeros) behind the camera
    or, with a lens model, beyond a fold of it.

    cam_intrinsics[i] = (f / p, s0, l0); cam_model[i]: 0 the pinhole (cam_lens[i] unused), 1 the
    chain of cam_lens[i]; frame[i] = T (correction frame to body frame);
    omega[i, k], k = 0..3: body-frame rotation vectors of the rotation parameters (zero if not solved).
    """
    o = wp.tid()
    i = obs_image[o]
    p = landmarks[obs_landmark[o]]
    a = cam_axes[i]
    d = p - cam_position[i]
    x = a @ d
    zero = wp.float64(0.0)
    usable = x[2] > zero
    general = cam_model[i] != 0
    na = zero
    nb = zero
    if usable and general:
        na = x[0] / x[2]
        nb = x[1] / x[2]
        usable = lens_on_branch64(cam_lens[i], na, nb)
    if not usable:
        status[o] = 0
        residual[o] = wp.vec2d(zero, zero)
        for r in range(2):
            for c in range(6):
                j_image[o, r, c] = zero
            for c in range(3):
                j_landmark[o, r, c] = zero
            for c in range(4):
                j_rotation[o, r, c] = zero
        return
    status[o] = 1
    intr = cam_intrinsics[i]
    y = obs_pixel[o]
    at = wp.transpose(a)
    g0 = wp.vec3d(zero, zero, zero)
    g1 = wp.vec3d(zero, zero, zero)
    if general:
        off = lens_distort64(cam_lens[i], na, nb)
        jc = lens_distort_jacobian64(cam_lens[i], na, nb)
        residual[o] = wp.vec2d(y[0] - (intr[1] + off[0]), y[1] - (intr[2] + off[1]))
        iz = wp.float64(1.0) / x[2]
        g0 = at @ (iz * wp.vec3d(jc[0, 0], jc[0, 1], -(jc[0, 0] * na + jc[0, 1] * nb)))
        g1 = at @ (iz * wp.vec3d(jc[1, 0], jc[1, 1], -(jc[1, 0] * na + jc[1, 1] * nb)))
    else:
        k = intr[0] / x[2]
        residual[o] = wp.vec2d(y[0] - (intr[1] + k * x[0]), y[1] - (intr[2] + k * x[1]))
        g0 = at @ wp.vec3d(k, zero, -k * x[0] / x[2])
        g1 = at @ wp.vec3d(zero, k, -k * x[1] / x[2])
    tt = wp.transpose(frame[i])
    p0 = -(tt @ g0)
    p1 = -(tt @ g1)
    t0 = tt @ wp.cross(g0, d)
    t1 = tt @ wp.cross(g1, d)
    for c in range(3):
        j_image[o, 0, c] = p0[c]
        j_image[o, 1, c] = p1[c]
        j_image[o, 0, c + 3] = t0[c]
        j_image[o, 1, c + 3] = t1[c]
        j_landmark[o, 0, c] = g0[c]
        j_landmark[o, 1, c] = g1[c]
    for c in range(4):
        w = wp.cross(omega[i, c], p)
        j_rotation[o, 0, c] = wp.dot(g0, w)
        j_rotation[o, 1, c] = wp.dot(g1, w)


@wp.func
def _column(
    j_image: wp.array3d(dtype=wp.float64),
    j_landmark: wp.array3d(dtype=wp.float64),
    j_rotation: wp.array3d(dtype=wp.float64),
    o: int,
    r: int,
    c: int,
) -> wp.float64:
    """Entry (r, c) of the observation's 2 x 13 Jacobian [image (6) | landmark (3) | rotation (4)]."""
    if c < 6:
        return j_image[o, r, c]
    if c < 9:
        return j_landmark[o, r, c - 6]
    return j_rotation[o, r, c - 9]


@wp.kernel
def accumulate_kernel(
    obs_image: wp.array(dtype=wp.int32),
    obs_image_slot: wp.array(dtype=wp.int32),
    obs_landmark_slot: wp.array(dtype=wp.int32),
    weight: wp.array(dtype=wp.mat22d),
    residual: wp.array(dtype=wp.vec2d),
    j_image: wp.array3d(dtype=wp.float64),
    j_landmark: wp.array3d(dtype=wp.float64),
    j_rotation: wp.array3d(dtype=wp.float64),
    n_rotation: int,
    image_hh: wp.array3d(dtype=wp.float64),
    image_b: wp.array2d(dtype=wp.float64),
    image_hr: wp.array3d(dtype=wp.float64),
    landmark_hh: wp.array3d(dtype=wp.float64),
    landmark_b: wp.array2d(dtype=wp.float64),
    landmark_hr: wp.array3d(dtype=wp.float64),
    rotation_hh: wp.array3d(dtype=wp.float64),
    rotation_b: wp.array2d(dtype=wp.float64),
    cross: wp.array3d(dtype=wp.float64),
):
    """Normal-equation blocks of one observation, added into per-image / per-landmark slots.

    obs_image_slot / obs_landmark_slot: the solved image / landmark slot, -1 where that parameter is
    not estimated; weight = M (1/px^2), zero for unused observations. Rotation blocks are accumulated
    per image (rotation_hh[i], rotation_b[i]) and summed on the host. cross[o] = J_image^T M J_landmark
    (zero unless both are estimated).
    """
    o = wp.tid()
    m = weight[o]
    res = residual[o]
    s = obs_image_slot[o]
    q = obs_landmark_slot[o]
    i = obs_image[o]
    mr = m @ res
    # M J, 2 x 13, computed column by column where needed
    if s >= 0:
        for a in range(6):
            ja0 = j_image[o, 0, a]
            ja1 = j_image[o, 1, a]
            wp.atomic_add(image_b, s, a, ja0 * mr[0] + ja1 * mr[1])
            for b in range(13):
                jb0 = _column(j_image, j_landmark, j_rotation, o, 0, b)
                jb1 = _column(j_image, j_landmark, j_rotation, o, 1, b)
                mb0 = m[0, 0] * jb0 + m[0, 1] * jb1
                mb1 = m[1, 0] * jb0 + m[1, 1] * jb1
                v = ja0 * mb0 + ja1 * mb1
                if b < 6:
                    wp.atomic_add(image_hh, s, a, b, v)
                elif b < 9:
                    if q >= 0:
                        cross[o, a, b - 6] = v
                elif b - 9 < n_rotation:
                    wp.atomic_add(image_hr, s, a, b - 9, v)
    if q >= 0:
        for a in range(3):
            ja0 = j_landmark[o, 0, a]
            ja1 = j_landmark[o, 1, a]
            wp.atomic_add(landmark_b, q, a, ja0 * mr[0] + ja1 * mr[1])
            for b in range(6, 13):
                jb0 = _column(j_image, j_landmark, j_rotation, o, 0, b)
                jb1 = _column(j_image, j_landmark, j_rotation, o, 1, b)
                mb0 = m[0, 0] * jb0 + m[0, 1] * jb1
                mb1 = m[1, 0] * jb0 + m[1, 1] * jb1
                v = ja0 * mb0 + ja1 * mb1
                if b < 9:
                    wp.atomic_add(landmark_hh, q, a, b - 6, v)
                elif b - 9 < n_rotation:
                    wp.atomic_add(landmark_hr, q, a, b - 9, v)
    for a in range(n_rotation):
        ja0 = j_rotation[o, 0, a]
        ja1 = j_rotation[o, 1, a]
        wp.atomic_add(rotation_b, i, a, ja0 * mr[0] + ja1 * mr[1])
        for b in range(n_rotation):
            jb0 = j_rotation[o, 0, b]
            jb1 = j_rotation[o, 1, b]
            mb0 = m[0, 0] * jb0 + m[0, 1] * jb1
            mb1 = m[1, 0] * jb0 + m[1, 1] * jb1
            wp.atomic_add(rotation_hh, i, a, b, ja0 * mb0 + ja1 * mb1)
