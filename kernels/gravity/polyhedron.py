"""Warp kernel of the exact gravity of a homogeneous polyhedron (Werner & Scheeres 1997), float64.

Per face f (unit outward normal n, corners r_k = P_k - R relative to the field point, unit outward
in-plane edge normals m_k, edge lengths e_k) the kernel accumulates

    I_f = sum_k (m_k . r_k) L_k - h_f omega_f,    L_k = ln((|r_k| + |r_k+1| + e_k) / (|r_k| + |r_k+1| - e_k)),
    u += h_f I_f,   w += n_f I_f                  (U = -(G rho / 2) u,  g = -G rho w)

with h_f = n . r_1 and omega_f the signed solid angle of the face (van Oosterom & Strackee). The
singular terms are taken at their limits: an edge seen from a point on its line contributes 0 (its
m . r is 0 there), a corner at the point gives omega = 0 (atan2(0, 0)). Faces whose plane passes
within ``tol`` of the point contribute nothing to the solid-angle sum (their omega is +-2 pi or 0 by
the sign of a rounding error, while h omega = 0); the point is counted as on that face when it also
lies within ``tol`` of the triangle's inner side of all three edges.

Each edge is shared by two faces and each corner by several: per block of points the distances to the
vertices (:func:`vertex_distances`) and the edges' logarithms (:func:`edge_logs`) are computed once, then
:func:`polyhedron_sum` gathers them per face (1.5 logarithms and one arctangent per face instead of
three and one). Everything is float64: corners and points relative to the mesh centre chosen by the host.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.struct
class PolyhedronFaces:
    """Device view of a mesh (float64, metres, relative to the mesh centre).

    vertices : (nv,) corners; edges : (ne,) vertex index pairs of the distinct edges; edge_length : (ne,);
    vidx : (nf,) the face's three vertex indices (outward, counter-clockwise seen from outside);
    eidx : (nf,) the indices of its edges c1 -> c2, c2 -> c3, c3 -> c1; normal : (nf,) unit outward normal;
    m1, m2, m3 : (nf,) unit outward in-plane normals of those edges; n : number of faces.
    """

    vertices: wp.array(dtype=wp.vec3d)
    edges: wp.array(dtype=wp.vec2i)
    edge_length: wp.array(dtype=wp.float64)
    vidx: wp.array(dtype=wp.vec3i)
    eidx: wp.array(dtype=wp.vec3i)
    normal: wp.array(dtype=wp.vec3d)
    m1: wp.array(dtype=wp.vec3d)
    m2: wp.array(dtype=wp.vec3d)
    m3: wp.array(dtype=wp.vec3d)
    n: int


@wp.func
def log1p(x: wp.float64) -> wp.float64:
    """ln(1 + x) accurate to rounding for small x (Goldberg 1991: ln(u) x / (u - 1), u = 1 + x)."""
    u = wp.float64(1.0) + x
    out = x
    if u != wp.float64(1.0):
        out = wp.log(u) * x / (u - wp.float64(1.0))
    return out


@wp.kernel
def vertex_distances(
    mesh: PolyhedronFaces,
    points: wp.array(dtype=wp.vec3d),
    p0: int,
    span: int,
    dist: wp.array2d(dtype=wp.float64),
):
    """Thread (v, j): dist[v, p] = |vertex v - point p0 + p| (m) for p in [j span, (j + 1) span)."""
    v, j = wp.tid()
    x = mesh.vertices[v]
    for p in range(j * span, wp.min((j + 1) * span, dist.shape[1])):
        dist[v, p] = wp.length(x - points[p0 + p])


@wp.kernel
def edge_logs(
    mesh: PolyhedronFaces,
    dist: wp.array2d(dtype=wp.float64),
    span: int,
    logs: wp.array2d(dtype=wp.float64),
):
    """Thread (e, j): logs[e, p] = L_e = ln((a + b + e) / (a + b - e)) of edge e seen from point p, p in
    [j span, (j + 1) span).

    a, b the distances to the edge's ends, e its length; 0 on the edge's line between its ends (a + b = e),
    where the factor m . r of the term vanishes."""
    e, j = wp.tid()
    ends = mesh.edges[e]
    le = mesh.edge_length[e]
    for p in range(j * span, wp.min((j + 1) * span, dist.shape[1])):
        s = dist[ends[0], p] + dist[ends[1], p]
        out = wp.float64(0.0)
        z = le / s
        if z < wp.float64(0.03):
            # L = 2 atanh(z): its series to z^13 (next term < 1e-21 relative); no logarithm
            z2 = z * z
            poly = wp.float64(1.0) / wp.float64(13.0)
            poly = poly * z2 + wp.float64(1.0) / wp.float64(11.0)
            poly = poly * z2 + wp.float64(1.0) / wp.float64(9.0)
            poly = poly * z2 + wp.float64(1.0) / wp.float64(7.0)
            poly = poly * z2 + wp.float64(0.2)
            poly = poly * z2 + wp.float64(1.0) / wp.float64(3.0)
            out = wp.float64(2.0) * z * (poly * z2 + wp.float64(1.0))
        elif s - le > wp.float64(0.0):
            out = log1p(wp.float64(2.0) * le / (s - le))  # accurate also where 2 le / (s - le) is small
        logs[e, p] = out


@wp.kernel
def polyhedron_sum(
    mesh: PolyhedronFaces,
    points: wp.array(dtype=wp.vec3d),
    p0: int,
    dist: wp.array2d(dtype=wp.float64),
    logs: wp.array2d(dtype=wp.float64),
    chunk: int,
    tol: wp.float64,
    out_u: wp.array(dtype=wp.float64),
    out_w: wp.array(dtype=wp.vec3d),
    out_omega: wp.array(dtype=wp.float64),
    out_on: wp.array(dtype=wp.int32),
):
    """Thread (b, p): point p0 + p against faces [b chunk, (b + 1) chunk).

    Adds (atomically, float64) to out_u[p] the sum of h I (m^2), to out_w[p] the sum of n I (m), to
    out_omega[p] the solid angles of the faces whose plane is farther than ``tol`` (m) from the point,
    and to out_on[p] the number of faces the point lies on (within ``tol``). Consecutive threads share b
    (the same faces: one broadcast load per warp on CUDA, the block's faces stay in cache on the CPU);
    ``dist`` and ``logs`` are indexed [vertex or edge, p], contiguous along p.
    """
    b, p = wp.tid()
    r = points[p0 + p]
    start = b * chunk
    end = wp.min(start + chunk, mesh.n)
    zero = wp.float64(0.0)
    two = wp.float64(2.0)
    su = zero
    sw = wp.vec3d(zero, zero, zero)
    so = zero
    on = int(0)  # noqa: UP018 (a dynamic, mutable loop variable in Warp)
    for k in range(start, end):
        vi = mesh.vidx[k]
        ei = mesh.eidx[k]
        a = mesh.vertices[vi[0]] - r
        bb = mesh.vertices[vi[1]] - r
        c = mesh.vertices[vi[2]] - r
        n = mesh.normal[k]
        la = dist[vi[0], p]
        lb = dist[vi[1], p]
        lc = dist[vi[2], p]
        h = wp.dot(n, a)
        d1 = wp.dot(mesh.m1[k], a)
        d2 = wp.dot(mesh.m2[k], bb)
        d3 = wp.dot(mesh.m3[k], c)
        edges = d1 * logs[ei[0], p] + d2 * logs[ei[1], p] + d3 * logs[ei[2], p]
        den = la * lb * lc + la * wp.dot(bb, c) + lb * wp.dot(c, a) + lc * wp.dot(a, bb)
        omega = two * wp.atan2(wp.dot(a, wp.cross(bb, c)), den)
        i = edges - h * omega
        su += h * i
        sw += n * i
        if wp.abs(h) > tol:
            so += omega
        elif d1 >= -tol and d2 >= -tol and d3 >= -tol:
            on += 1
    if end > start:
        wp.atomic_add(out_u, p, su)
        wp.atomic_add(out_w, p, sw)
        wp.atomic_add(out_omega, p, so)
        if on > 0:
            wp.atomic_add(out_on, p, on)
