"""Camera projection (docs/method.md section 1, Eq. 1) as Warp functions shared by every stage.

Pixel convention (the one place it is pinned): an image is an array ``[line, sample]``; the
continuous pixel coordinates of a point are ``sample = s0 + X1 / p`` and ``line = l0 + X2 / p`` with
``X_n = f ((P - W) . c_n) / ((P - W) . c3)``; the centre of pixel ``[row, col]`` is at
``(sample, line) = (col + 0.5, row + 0.5)``. ``c1`` points along increasing sample (right),
``c2`` along increasing line (down), ``c3`` is the boresight, ``c1 x c2 = c3``.

Positions are float32 relative to a host-chosen origin (the body centre for renders of small bodies,
the L-map centre for map work) so that no kernel sees a large absolute coordinate.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.struct
class CameraView:
    """Kernel view of :class:`spcwarp.core.camera.Camera`, positions relative to an origin.

    position : spacecraft position W - origin, metres
    c1, c2, c3 : camera axes in the body frame (rows of the body-to-camera rotation)
    focal_length : metres
    pixel_pitch : metres per pixel
    s0, l0 : principal point, pixels (continuous coordinates)
    width, height : image size, pixels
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


@wp.func
def camera_project(cam: CameraView, p: wp.vec3) -> wp.vec3:
    """Project point ``p`` (relative to the origin): returns (sample, line, depth); depth <= 0 behind."""
    d = p - cam.position
    z = wp.dot(d, cam.c3)
    if z <= 0.0:
        return wp.vec3(-1.0e30, -1.0e30, z)
    x1 = cam.focal_length * wp.dot(d, cam.c1) / z
    x2 = cam.focal_length * wp.dot(d, cam.c2) / z
    return wp.vec3(cam.s0 + x1 / cam.pixel_pitch, cam.l0 + x2 / cam.pixel_pitch, z)


@wp.func
def camera_ray(cam: CameraView, sample: float, line: float) -> wp.vec3:
    """Unit direction (body frame) of the ray through continuous pixel coordinates (sample, line)."""
    x1 = (sample - cam.s0) * cam.pixel_pitch
    x2 = (line - cam.l0) * cam.pixel_pitch
    return wp.normalize(x1 * cam.c1 + x2 * cam.c2 + cam.focal_length * cam.c3)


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
