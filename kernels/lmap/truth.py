"""Warp kernel sampling a truth mesh on an L-map grid (heights and albedo over each pixel's footprint).

Positions are float32 relative to the truth BVH's origin; ``center`` is V minus that origin. Map pixel
``(i, j)`` is flat element ``(j + Q) * N + (i + Q)``.
"""

import warp as wp
from spcwarp.kernels.lmap.grid import NUDGE, nudge_direction

wp.set_module_options({"enable_backward": False})


@wp.kernel
def truth_sample_kernel(
    mesh: wp.uint64,
    indices: wp.array(dtype=wp.int32),
    vertex_albedo: wp.array(dtype=float),
    center: wp.vec3,
    u1: wp.vec3,
    u2: wp.vec3,
    u3: wp.vec3,
    scale: float,
    half_size: int,
    nsub: int,
    ray_height: float,
    heights: wp.array(dtype=float),
    albedo: wp.array(dtype=float),
    hits: wp.array(dtype=wp.int32),
):
    """Mean height (along u3, above the plane through V) and albedo of nsub x nsub rays cast along -u3.

    The rays start at V + x + H u3 on an nsub x nsub sub-grid centred in the pixel's square; albedo is
    the per-vertex albedo interpolated with the hit's barycentric coordinates (as
    ``wp.mesh_eval_position``: u weights the face's first vertex, v the second). ``hits`` counts the
    sub-rays that hit; the means are over those.
    """
    tid = wp.tid()
    n = 2 * half_size + 1
    i = tid % n - half_size
    j = tid // n - half_size
    hsum = wp.float32(0.0)
    asum = wp.float32(0.0)
    count = wp.int32(0)
    for a in range(nsub):
        for b in range(nsub):
            du = (float(a) + 0.5) / float(nsub) - 0.5
            dv = (float(b) + 0.5) / float(nsub) - 0.5
            x = center + ((float(i) + du) * scale) * u1 + ((float(j) + dv) * scale) * u2
            found = wp.int32(0)
            for k in range(5):
                if found == 0:
                    xs = x + (NUDGE * scale) * nudge_direction(k, u1, u2)
                    q = wp.mesh_query_ray(mesh, xs + ray_height * u3, -u3, 2.0 * ray_height)
                    if q.result:
                        f = q.face
                        a0 = vertex_albedo[indices[3 * f + 0]]
                        a1 = vertex_albedo[indices[3 * f + 1]]
                        a2 = vertex_albedo[indices[3 * f + 2]]
                        hsum += ray_height - q.t
                        asum += q.u * a0 + q.v * a1 + (1.0 - q.u - q.v) * a2
                        count += 1
                        found = 1
    if count > 0:
        heights[tid] = hsum / float(count)
        albedo[tid] = asum / float(count)
    else:
        heights[tid] = 0.0
        albedo[tid] = 0.0
    hits[tid] = count
