"""Warp kernels for L-map creation and the L-map's own height-field BVH (docs/method.md sections 1, 11).

Positions are float32 relative to a host-chosen origin: the shape BVH's origin for ray casts onto a
shape, the map centre V for the height field. Map pixel ``(i, j)`` is flat element
``(j + Q) * N + (i + Q)`` of an ``(N, N)`` array (row along u2, column along u1).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

NUDGE = wp.constant(1.0e-3)
"""Lateral nudge, as a fraction of the map scale, of the retries of a ray that missed: a ray that passes
exactly through a mesh vertex or edge (map pixels often sit on the vertices of a regular grid) can slip
between triangles in float32 on some devices; up to four nudged rays are tried before a miss counts."""


@wp.func
def nudge_direction(k: int, u1: wp.vec3, u2: wp.vec3) -> wp.vec3:
    """Offset direction of retry ``k`` of a downward ray: 0 (the ray itself), then +u1, +u2, -u1, -u2."""
    if k == 1:
        return u1
    if k == 2:
        return u2
    if k == 3:
        return -u1
    if k == 4:
        return -u2
    return wp.vec3(0.0, 0.0, 0.0)


@wp.kernel
def cast_heights_kernel(
    mesh: wp.uint64,
    center: wp.vec3,
    u1: wp.vec3,
    u2: wp.vec3,
    u3: wp.vec3,
    scale: float,
    half_size: int,
    ray_height: float,
    heights: wp.array(dtype=float),
    hit: wp.array(dtype=wp.int32),
):
    """Heights along u3 of the first surface hit by a ray cast along -u3 from V + x + H u3.

    ``center`` is V relative to the mesh's origin; heights are metres above the plane through V.
    """
    tid = wp.tid()
    n = 2 * half_size + 1
    i = tid % n - half_size
    j = tid // n - half_size
    x = center + (float(i) * scale) * u1 + (float(j) * scale) * u2
    t = wp.float32(0.0)
    found = wp.int32(0)
    for k in range(5):
        if found == 0:
            xs = x + (NUDGE * scale) * nudge_direction(k, u1, u2)
            q = wp.mesh_query_ray(mesh, xs + ray_height * u3, -u3, 2.0 * ray_height)
            if q.result:
                t = q.t
                found = 1
    if found == 1:
        heights[tid] = ray_height - t
        hit[tid] = 1
    else:
        heights[tid] = 0.0
        hit[tid] = 0


@wp.kernel
def heightfield_points_kernel(
    heights: wp.array(dtype=float),
    u1: wp.vec3,
    u2: wp.vec3,
    u3: wp.vec3,
    scale: float,
    half_size: int,
    points: wp.array(dtype=wp.vec3),
):
    """Vertex positions P - V = x1 u1 + x2 u2 + h u3 of an L-map's height field (one per pixel)."""
    tid = wp.tid()
    n = 2 * half_size + 1
    i = tid % n - half_size
    j = tid // n - half_size
    points[tid] = (float(i) * scale) * u1 + (float(j) * scale) * u2 + heights[tid] * u3


@wp.kernel
def heightfield_points_batch_kernel(
    heights: wp.array(dtype=float),
    u1: wp.array(dtype=wp.vec3),
    u2: wp.array(dtype=wp.vec3),
    u3: wp.array(dtype=wp.vec3),
    scale: wp.array(dtype=float),
    half_size: int,
    active: wp.array(dtype=wp.uint8),
    points: wp.array(dtype=wp.vec3),
):
    """:func:`heightfield_points_kernel` for M maps of one size at once (flat ``m * N * N + pixel``
    arrays, per-map axes and scale); maps with ``active[m] == 0`` are left as they are. Dim (M, N*N)."""
    m, p = wp.tid()
    if active[m] == wp.uint8(0):
        return
    n = 2 * half_size + 1
    i = p % n - half_size
    j = p // n - half_size
    tid = m * n * n + p
    s = scale[m]
    points[tid] = (float(i) * s) * u1[m] + (float(j) * s) * u2[m] + heights[tid] * u3[m]


@wp.kernel
def closest_point_kernel(
    mesh: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    max_dist: float,
    face: wp.array(dtype=wp.int32),
    bary: wp.array(dtype=wp.vec2),
):
    """Closest mesh point to each query point: face index (-1 if none within max_dist) and (u, v)."""
    tid = wp.tid()
    q = wp.mesh_query_point_no_sign(mesh, points[tid], max_dist)
    if q.result:
        face[tid] = q.face
        bary[tid] = wp.vec2(q.u, q.v)
    else:
        face[tid] = -1
        bary[tid] = wp.vec2(0.0, 0.0)
