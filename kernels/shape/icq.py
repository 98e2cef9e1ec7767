"""Warp kernels for ICQ shape models: radial ray casting used to import a triangle mesh into ICQ form.

Precision: the mesh BVH is float32 (``wp.Mesh``), with the points given relative to the casting centre
so that no large absolute coordinate reaches the device; radii come back in float32 (relative error
about 1e-7 of the body size), which the host turns into float64 vectors.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def _outermost_along(mesh: wp.uint64, d: wp.vec3, r_far: float) -> float:
    """Largest r in [0, r_far] at which the ray from the origin along unit ``d`` meets the mesh; -1 if none.

    Cast from the far point ``r_far d`` back towards the origin: the closest hit of that ray is the
    outermost crossing of the radial line.
    """
    q = wp.mesh_query_ray(mesh, d * r_far, -d, r_far)
    if q.result:
        return r_far - q.t
    return -1.0


@wp.func
def _perpendicular(d: wp.vec3) -> wp.vec3:
    """A unit vector perpendicular to unit ``d``."""
    a = wp.vec3(1.0, 0.0, 0.0)
    if wp.abs(d[0]) > 0.9:
        a = wp.vec3(0.0, 1.0, 0.0)
    return wp.normalize(wp.cross(d, a))


@wp.kernel
def radial_hits_kernel(
    mesh: wp.uint64,
    directions: wp.array(dtype=wp.vec3),
    r_far: float,
    jitter: float,
    outer: wp.array(dtype=float),
    inner: wp.array(dtype=float),
):
    """Outermost and innermost crossing radii of the radial lines from the origin along ``directions``.

    directions : (n,) unit vectors
    r_far : float, a radius beyond every mesh point (same length unit as the mesh points)
    jitter : float, relative size of the direction nudges tried when a ray misses (a ray exactly
        through an edge can be lost to float32 rounding); 0 disables the retries
    outer : (n,) float, outermost crossing radius, -1 where the radial line never meets the mesh
    inner : (n,) float, first crossing radius seen from the origin, -1 where none
    """
    tid = wp.tid()
    d = directions[tid]
    r = _outermost_along(mesh, d, r_far)
    if r < 0.0 and jitter > 0.0:
        e1 = _perpendicular(d)
        e2 = wp.cross(d, e1)
        for k in range(4):
            s = jitter * float(k + 1)
            off = e1
            if k == 1:
                off = e2
            if k == 2:
                off = -e1
            if k == 3:
                off = -e2
            dk = wp.normalize(d + s * off)
            if r < 0.0:
                r = _outermost_along(mesh, dk, r_far)
    outer[tid] = r
    qi = wp.mesh_query_ray(mesh, wp.vec3(0.0, 0.0, 0.0), d, r_far)
    if qi.result:
        inner[tid] = qi.t
    else:
        inner[tid] = -1.0
