"""Device queries of :mod:`spcwarp.core.mesh`: closest ray hit against a mesh BVH."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def ray_hit_distance_kernel(
    mesh: wp.uint64,
    starts: wp.array(dtype=wp.vec3),
    directions: wp.array(dtype=wp.vec3),
    max_distance: float,
    distance: wp.array(dtype=wp.float32),
):
    """Distance along each ray to its first hit (``-1`` when it hits nothing within ``max_distance``)."""
    i = wp.tid()
    q = wp.mesh_query_ray(mesh, starts[i], wp.normalize(directions[i]), max_distance)
    if q.result:
        distance[i] = q.t
    else:
        distance[i] = -1.0
