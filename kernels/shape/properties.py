"""Warp kernels for the physical properties of ICQ models (docs/method.md section 8, Eq. 13-14), all in float64.

A cell is a quadrilateral facet with corners p0..p3 in right-hand order (``ShapeModel.quads()``).
Per cell the kernels evaluate

- the area vector (Eq. 13) dA = (p2 - p0) x (p3 - p1) / 2, which equals
  (V(i+1, j+1) - V(i, j)) x (V(i+1, j) - V(i, j+1)) / 2 of the SPEC, outward;
- the solid angle (Eq. 14) dOmega = Vbar . dA / |Vbar|^3, Vbar the mean of the four corners;
- exact polyhedron integrals of the cell's two triangles (p0, p1, p2) and (p0, p2, p3) (the split of
  ``ShapeModel.triangles()``): each triangle with the origin O spans a signed tetrahedron of volume
  v = a . (b x c) / 6, first moment v (a + b + c) / 4 and second moment
  v / 20 (a a^T + b b^T + c c^T + s s^T), s = a + b + c. Summed over a closed surface these are the
  exact volume, first and second moments of the polyhedron, whatever the origin.

Cells are visited grid-stride (thread t takes cells t, t + T, ...), so loads coalesce on a GPU; each
thread sums its cells in float64 and writes one row of partial sums, which the host adds in float64
(no atomics, deterministic).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

N_SUMS = 13
"""Columns of the partial-sum rows: volume, first moment (3), second moment xx yy zz xy xz yz (6),
triangle area, cell area |dA|, cone volume Vbar . dA / 3."""


@wp.func
def tet_volume(a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> wp.float64:
    """Signed volume of the tetrahedron (O, a, b, c)."""
    return wp.dot(a, wp.cross(b, c)) / wp.float64(6.0)


@wp.func
def tet_second_diag(a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> wp.vec3d:
    """Diagonal (xx, yy, zz) of a a^T + b b^T + c c^T + s s^T, s = a + b + c."""
    s = a + b + c
    return wp.cw_mul(a, a) + wp.cw_mul(b, b) + wp.cw_mul(c, c) + wp.cw_mul(s, s)


@wp.func
def tet_second_off(a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> wp.vec3d:
    """Off-diagonal (xy, xz, yz) of a a^T + b b^T + c c^T + s s^T, s = a + b + c."""
    s = a + b + c
    return wp.vec3d(
        a[0] * a[1] + b[0] * b[1] + c[0] * c[1] + s[0] * s[1],
        a[0] * a[2] + b[0] * b[2] + c[0] * c[2] + s[0] * s[2],
        a[1] * a[2] + b[1] * b[2] + c[1] * c[2] + s[1] * s[2],
    )


@wp.func
def cell_area_vector(p0: wp.vec3d, p1: wp.vec3d, p2: wp.vec3d, p3: wp.vec3d) -> wp.vec3d:
    """Eq. 13: outward area vector of the quadrilateral cell (half the cross product of its diagonals)."""
    return wp.cross(p2 - p0, p3 - p1) / wp.float64(2.0)


@wp.kernel
def properties_partials_kernel(
    vertices: wp.array(dtype=wp.vec3d),
    quads: wp.array(dtype=wp.vec4i),
    out: wp.array2d(dtype=wp.float64),
):
    """Partial sums over cells, one row of :data:`N_SUMS` float64 per thread.

    vertices : (n,) vec3d, distinct vertices (any length unit)
    quads : (m,) vec4i, corner ids in right-hand order
    out : (T, N_SUMS) float64; launch with dim T (every row is overwritten)
    """
    t = wp.tid()
    nthreads = out.shape[0]
    m = quads.shape[0]
    zero = wp.float64(0.0)
    vol = zero
    first = wp.vec3d(zero, zero, zero)
    diag = wp.vec3d(zero, zero, zero)
    off = wp.vec3d(zero, zero, zero)
    tri_area = zero
    cell_area = zero
    cone = zero
    half = wp.float64(0.5)
    c = t
    while c < m:
        qd = quads[c]
        p0 = vertices[qd[0]]
        p1 = vertices[qd[1]]
        p2 = vertices[qd[2]]
        p3 = vertices[qd[3]]
        v1 = tet_volume(p0, p1, p2)
        v2 = tet_volume(p0, p2, p3)
        vol += v1 + v2
        first += v1 * (p0 + p1 + p2) + v2 * (p0 + p2 + p3)
        diag += v1 * tet_second_diag(p0, p1, p2) + v2 * tet_second_diag(p0, p2, p3)
        off += v1 * tet_second_off(p0, p1, p2) + v2 * tet_second_off(p0, p2, p3)
        tri_area += half * (wp.length(wp.cross(p1 - p0, p2 - p0)) + wp.length(wp.cross(p2 - p0, p3 - p0)))
        da = cell_area_vector(p0, p1, p2, p3)
        vbar = (p0 + p1 + p2 + p3) / wp.float64(4.0)
        cell_area += wp.length(da)
        cone += wp.dot(vbar, da) / wp.float64(3.0)
        c += nthreads
    q4 = wp.float64(0.25)
    q20 = wp.float64(0.05)
    out[t, 0] = vol
    out[t, 1] = q4 * first[0]
    out[t, 2] = q4 * first[1]
    out[t, 3] = q4 * first[2]
    out[t, 4] = q20 * diag[0]
    out[t, 5] = q20 * diag[1]
    out[t, 6] = q20 * diag[2]
    out[t, 7] = q20 * off[0]
    out[t, 8] = q20 * off[1]
    out[t, 9] = q20 * off[2]
    out[t, 10] = tri_area
    out[t, 11] = cell_area
    out[t, 12] = cone


@wp.kernel
def cell_geometry_kernel(
    vertices: wp.array(dtype=wp.vec3d),
    quads: wp.array(dtype=wp.vec4i),
    area_vectors: wp.array(dtype=wp.vec3d),
    solid_angles: wp.array(dtype=wp.float64),
    centers: wp.array(dtype=wp.vec3d),
):
    """Per cell: area vector dA (Eq. 13), solid angle dOmega = Vbar . dA / |Vbar|^3 (Eq. 14), Vbar.

    Launch with dim = number of cells. A cell whose mean corner is at the origin gets dOmega = 0.
    """
    c = wp.tid()
    qd = quads[c]
    p0 = vertices[qd[0]]
    p1 = vertices[qd[1]]
    p2 = vertices[qd[2]]
    p3 = vertices[qd[3]]
    da = cell_area_vector(p0, p1, p2, p3)
    vbar = (p0 + p1 + p2 + p3) / wp.float64(4.0)
    r = wp.length(vbar)
    om = wp.float64(0.0)
    if r > wp.float64(0.0):
        om = wp.dot(vbar, da) / (r * r * r)
    area_vectors[c] = da
    solid_angles[c] = om
    centers[c] = vbar
