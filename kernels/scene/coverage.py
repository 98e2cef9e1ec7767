"""Ray casts of :mod:`spcwarp.scene.coverage`: is a surface point hidden from a camera, or in shadow?

One thread per (point, view) pair. Positions are float32 relative to the BVH's origin (the host
subtracts it in float64), as every spcwarp kernel takes them.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

HIDDEN = wp.constant(1)
"""Flag bit: the ray from the point to the camera meets the mesh."""
SHADOWED = wp.constant(2)
"""Flag bit: the ray from the point towards the Sun meets the mesh."""


@wp.kernel
def hidden_shadowed_kernel(
    mesh: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    cameras: wp.array(dtype=wp.vec3),
    suns: wp.array(dtype=wp.vec3),
    pair_point: wp.array(dtype=wp.int32),
    pair_view: wp.array(dtype=wp.int32),
    offset: float,
    sun_max_t: float,
    flags: wp.array(dtype=wp.int32),
):
    """``flags[i]``: HIDDEN and/or SHADOWED of point ``pair_point[i]`` in view ``pair_view[i]``.

    Both rays start ``offset`` (metres) along their direction from the point; the camera ray ends at
    the camera, the Sun ray (``suns`` unit vectors) after ``sun_max_t`` metres.
    """
    i = wp.tid()
    p = points[pair_point[i]]
    to_cam = cameras[pair_view[i]] - p
    dist = wp.length(to_cam)
    e = to_cam / dist
    f = wp.int32(0)
    if dist > offset:
        q = wp.mesh_query_ray(mesh, p + e * offset, e, dist - offset)
        if q.result:
            f = f | HIDDEN
    s = suns[pair_view[i]]
    qs = wp.mesh_query_ray(mesh, p + s * offset, s, sun_max_t)
    if qs.result:
        f = f | SHADOWED
    flags[i] = f
