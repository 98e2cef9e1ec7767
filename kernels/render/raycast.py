"""Ray-casting renderer kernels (docs/method.md sections 1, 3 and 11).

One thread per image pixel. Every ray is cast against a ``wp.Mesh`` (BVH) of the body whose float32
vertices are relative to a host-chosen origin (the body model's centre), so no kernel sees a large
absolute coordinate. All kernel arithmetic is float32.

Per ray (:func:`trace_ray`):

- closest hit with ``wp.mesh_query_ray`` from the camera position along the pixel ray;
- the hit point is re-evaluated on the facet from the barycentric coordinates
  (``wp.mesh_eval_position``), so it lies in the triangle's plane;
- shading normal: the facet's geometric normal ``normalize((p1 - p0) x (p2 - p0))`` (outward for
  counter-clockwise winding seen from outside), or with ``smooth = 1`` the barycentric interpolation
  of per-vertex normals;
- albedo: barycentric interpolation of the per-vertex albedo;
- cos i = n . S, cos e = n . (-d), phase alpha = acos(S . (-d)) (radians);
- shadow (when ``shadow_max_t > 0``; 0 switches shadows off): when cos i > 0 and the facet faces the Sun,
  one any-hit ray towards the Sun starting at the hit
  point lifted along the geometric normal by ``offset_scale * h + 32 eps |P|`` (``h = sqrt(2 area)``
  of the hit triangle, ``eps`` the float32 epsilon), so it never hits its own facet (docs/method.md section 11);
- radiance = albedo * R(cos i, cos e, alpha) of the photometric model (:mod:`spcwarp.kernels.core.photometry`),
  0 where the point is in shadow, faces away from the Sun or from the camera, or the ray misses.

The shadow code written per pixel is 0 (lit, or no hit), 1 (cast shadow: facing the Sun but the Sun ray is
blocked) or 2 (self-shadowed: cos i <= 0 or the facet faces away from the Sun).
"""

import warp as wp
from spcwarp.kernels.core.camera import CameraView, camera_ray
from spcwarp.kernels.core.photometry import reflectance

wp.set_module_options({"enable_backward": False})

SHADOW_NONE = wp.constant(0)
SHADOW_CAST = wp.constant(1)
SHADOW_SELF = wp.constant(2)

FLOAT32_EPS = wp.constant(1.1920929e-07)


@wp.struct
class RayHit:
    """Result of :func:`trace_ray` for one ray.

    hit : 1 when the ray hits the mesh within ``max_t``, else 0 (the other fields are then undefined)
    face : index of the hit triangle
    t : distance from the ray origin to the hit, metres
    point : hit point on the facet, metres relative to the mesh origin
    normal : unit shading normal (flat or smooth)
    mu0, mu : cos i and cos e with the shading normal
    alpha : phase angle, radians
    albedo : interpolated vertex albedo
    shadow : SHADOW_NONE, SHADOW_CAST or SHADOW_SELF
    radiance : albedo * R, 0 where not lit or not seen
    """

    hit: int
    face: int
    t: float
    point: wp.vec3
    normal: wp.vec3
    mu0: float
    mu: float
    alpha: float
    albedo: float
    shadow: int
    radiance: float


@wp.func
def trace_ray(
    mesh: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    indices: wp.array(dtype=wp.int32),
    vertex_normals: wp.array(dtype=wp.vec3),
    vertex_albedo: wp.array(dtype=float),
    origin: wp.vec3,
    direction: wp.vec3,
    sun: wp.vec3,
    model: int,
    smooth: int,
    offset_scale: float,
    max_t: float,
    shadow_max_t: float,
) -> RayHit:
    """Cast one primary ray (unit ``direction``) and its shadow ray; see the module docstring."""
    out = RayHit()
    out.hit = 0
    out.face = -1
    out.t = 0.0
    out.point = wp.vec3(0.0, 0.0, 0.0)
    out.normal = wp.vec3(0.0, 0.0, 0.0)
    out.mu0 = 0.0
    out.mu = 0.0
    out.alpha = 0.0
    out.albedo = 0.0
    out.shadow = SHADOW_NONE
    out.radiance = 0.0
    q = wp.mesh_query_ray(mesh, origin, direction, max_t)
    if not q.result:
        return out
    f = q.face
    i0 = indices[3 * f + 0]
    i1 = indices[3 * f + 1]
    i2 = indices[3 * f + 2]
    p0 = points[i0]
    p1 = points[i1]
    p2 = points[i2]
    u = q.u
    v = q.v
    w = 1.0 - u - v
    cr = wp.cross(p1 - p0, p2 - p0)
    area2 = wp.length(cr)
    ng = cr / wp.max(area2, 1.0e-30)
    n = ng
    if smooth != 0:
        ns = u * vertex_normals[i0] + v * vertex_normals[i1] + w * vertex_normals[i2]
        ln = wp.length(ns)
        if ln > 0.0:
            n = ns / ln
    p = u * p0 + v * p1 + w * p2
    view = -direction
    mu0 = wp.dot(n, sun)
    mu = wp.dot(n, view)
    alpha = wp.acos(wp.clamp(wp.dot(sun, view), -1.0, 1.0))
    albedo = u * vertex_albedo[i0] + v * vertex_albedo[i1] + w * vertex_albedo[i2]
    out.hit = 1
    out.face = f
    out.t = q.t
    out.point = p
    out.normal = n
    out.mu0 = mu0
    out.mu = mu
    out.alpha = alpha
    out.albedo = albedo
    ngs = wp.dot(ng, sun)
    if mu0 <= 0.0 or ngs <= 0.0:
        out.shadow = SHADOW_SELF
        return out
    if shadow_max_t > 0.0:
        off = offset_scale * wp.sqrt(area2) + 32.0 * FLOAT32_EPS * wp.length(p)
        start = p + off * ng
        if wp.mesh_query_ray_anyhit(mesh, start, sun, shadow_max_t):
            out.shadow = SHADOW_CAST
            return out
    out.radiance = albedo * reflectance(model, mu0, mu, alpha)
    return out


@wp.kernel
def render_kernel(
    mesh: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    indices: wp.array(dtype=wp.int32),
    vertex_normals: wp.array(dtype=wp.vec3),
    vertex_albedo: wp.array(dtype=float),
    cam: CameraView,
    sun: wp.vec3,
    model: int,
    samples: int,
    smooth: int,
    offset_scale: float,
    max_t: float,
    shadow_max_t: float,
    radiance: wp.array2d(dtype=float),
    coverage: wp.array2d(dtype=float),
    hit_mask: wp.array2d(dtype=wp.uint8),
    shadow_code: wp.array2d(dtype=wp.uint8),
    face: wp.array2d(dtype=wp.int32),
    range_m: wp.array2d(dtype=float),
    incidence: wp.array2d(dtype=float),
    emission: wp.array2d(dtype=float),
    phase: wp.array2d(dtype=float),
    albedo: wp.array2d(dtype=float),
    normal: wp.array2d(dtype=wp.vec3),
    point: wp.array2d(dtype=wp.vec3),
):
    """Render one image: ``samples x samples`` stratified rays per pixel, truth from the pixel-centre ray.

    ``radiance[row, col]`` is the mean of albedo * R over the sub-pixel grid at
    ``(col + (a + 0.5) / n, row + (b + 0.5) / n)``, a, b = 0..n-1 (misses count 0); ``coverage`` the
    fraction of those rays that hit. The truth layers come from the ray through the pixel centre
    ``(col + 0.5, row + 0.5)``; where it misses, ``face`` is -1, masks are 0, and the float layers NaN.
    """
    row, col = wp.tid()
    nan = wp.nan
    c = trace_ray(
        mesh,
        points,
        indices,
        vertex_normals,
        vertex_albedo,
        cam.position,
        camera_ray(cam, float(col) + 0.5, float(row) + 0.5),
        sun,
        model,
        smooth,
        offset_scale,
        max_t,
        shadow_max_t,
    )
    if c.hit != 0:
        hit_mask[row, col] = wp.uint8(1)
        shadow_code[row, col] = wp.uint8(c.shadow)
        face[row, col] = c.face
        range_m[row, col] = c.t
        incidence[row, col] = wp.acos(wp.clamp(c.mu0, -1.0, 1.0))
        emission[row, col] = wp.acos(wp.clamp(c.mu, -1.0, 1.0))
        phase[row, col] = c.alpha
        albedo[row, col] = c.albedo
        normal[row, col] = c.normal
        point[row, col] = c.point
    else:
        hit_mask[row, col] = wp.uint8(0)
        shadow_code[row, col] = wp.uint8(0)
        face[row, col] = -1
        range_m[row, col] = nan
        incidence[row, col] = nan
        emission[row, col] = nan
        phase[row, col] = nan
        albedo[row, col] = nan
        normal[row, col] = wp.vec3(nan, nan, nan)
        point[row, col] = wp.vec3(nan, nan, nan)
    if samples <= 1:
        radiance[row, col] = c.radiance
        coverage[row, col] = float(c.hit)
        return
    inv = 1.0 / float(samples)
    total = wp.float32(0.0)
    hits = wp.float32(0.0)
    for k in range(samples * samples):
        a = k % samples
        b = k // samples
        s = float(col) + (float(a) + 0.5) * inv
        l = float(row) + (float(b) + 0.5) * inv
        r = trace_ray(
            mesh,
            points,
            indices,
            vertex_normals,
            vertex_albedo,
            cam.position,
            camera_ray(cam, s, l),
            sun,
            model,
            smooth,
            offset_scale,
            max_t,
            shadow_max_t,
        )
        total += r.radiance
        hits += float(r.hit)
    radiance[row, col] = total * inv * inv
    coverage[row, col] = hits * inv * inv


@wp.kernel
def primary_hits_kernel(
    mesh: wp.uint64,
    origins: wp.array(dtype=wp.vec3),
    directions: wp.array(dtype=wp.vec3),
    max_t: float,
    t_out: wp.array(dtype=float),
    face_out: wp.array(dtype=wp.int32),
):
    """Closest hit of arbitrary rays (unit directions): ``t`` (metres, inf on a miss) and face (-1)."""
    i = wp.tid()
    q = wp.mesh_query_ray(mesh, origins[i], directions[i], max_t)
    if q.result:
        t_out[i] = q.t
        face_out[i] = q.face
    else:
        t_out[i] = wp.inf
        face_out[i] = -1
