"""Spherical-harmonic kernels (docs/method.md section 8): volume integrals of solid harmonics over signed tetrahedra.

Everything here is float64: the coefficients are sums of millions of small terms of both signs.

Conventions shared with :mod:`spcwarp.gravity.harmonics` (which documents them in full):

- Regular solid harmonics in the fully normalised (geodesy, 4 pi, no Condon-Shortley phase) basis,
  ``E_nm(x) = r^n Pbar_nm(sin phi) exp(i m lambda)``, are built by the recursions
  ``E_00 = 1``, ``E_mm = sect[m] (x + i y) E_{m-1,m-1}``,
  ``E_nm = alpha[k] z E_{n-1,m} - beta[k] r^2 E_{n-2,m}`` with ``k = n (n + 1) / 2 + m``.
- A coefficient index is ``k = n (n + 1) / 2 + m`` (packed lower triangle, m <= n).
- The body is the signed sum of tetrahedra (origin, a, b, c) over the outward triangles. For a
  polynomial homogeneous of degree n, ``int_tet f dV = det(a, b, c) / (n + 3) * int_T f(a + u (b - a) +
  v (c - a)) du dv`` over the reference triangle T; the kernel sums ``det * sum_q w_q E_nm(y_q)`` with a
  triangle rule (u_q, v_q, w_q) exact to the requested degree, and the host applies ``1 / (n + 3)``.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def sectoral(sect: wp.array(dtype=wp.float64), m: int, px: wp.float64, py: wp.float64) -> wp.vec2d:
    """Sectoral term E_mm = prod_{j=1..m} sect[j] (x + i y)^m as (real, imaginary), float64."""
    er = wp.float64(1.0)
    ei = wp.float64(0.0)
    for j in range(1, m + 1):
        f = sect[j]
        nr = f * (er * px - ei * py)
        ni = f * (er * py + ei * px)
        er = nr
        ei = ni
    return wp.vec2d(er, ei)


@wp.func
def add_column_moments(
    out_c: wp.array2d(dtype=wp.float64),
    out_s: wp.array2d(dtype=wp.float64),
    b: int,
    m: int,
    nmax: int,
    alpha: wp.array(dtype=wp.float64),
    beta: wp.array(dtype=wp.float64),
    emm: wp.vec2d,
    z: wp.float64,
    r2: wp.float64,
    w: wp.float64,
):
    """Add ``w * E_nm`` for n = m .. nmax of one node to column ``b`` of ``out_c`` / ``out_s`` (float64).

    ``emm`` is the sectoral (E_mm real, imaginary part) at the node, ``z`` its third coordinate and
    ``r2`` its squared radius; the column n = m + 1 .. nmax follows the three-term recursion
    ``E_nm = alpha[k] z E_(n-1)m - beta[k] r^2 E_(n-2)m`` (k the packed index of (n, m)).
    """
    zero = wp.float64(0.0)
    er = emm[0]
    ei = emm[1]
    kmm = m * (m + 1) // 2 + m
    out_c[kmm, b] = out_c[kmm, b] + w * er
    out_s[kmm, b] = out_s[kmm, b] + w * ei
    pr = er
    pi = ei
    qr = zero
    qi = zero
    for n in range(m + 1, nmax + 1):
        k = n * (n + 1) // 2 + m
        a = alpha[k] * z
        c = beta[k] * r2
        cr = a * pr - c * qr
        ci = a * pi - c * qi
        out_c[k, b] = out_c[k, b] + w * cr
        out_s[k, b] = out_s[k, b] + w * ci
        qr = pr
        qi = pi
        pr = cr
        pi = ci


@wp.kernel
def tetra_moments_kernel(
    vertices: wp.array(dtype=wp.vec3d),
    triangles: wp.array(dtype=wp.vec3i),
    rule: wp.array(dtype=wp.vec3d),
    tri_per_block: int,
    nmax: int,
    sect: wp.array(dtype=wp.float64),
    alpha: wp.array(dtype=wp.float64),
    beta: wp.array(dtype=wp.float64),
    out_c: wp.array2d(dtype=wp.float64),
    out_s: wp.array2d(dtype=wp.float64),
):
    """Thread (order m, block b): partial sums over the block's triangles of ``det * w_q * E_nm(y_q)``.

    vertices : (nv,) vec3d, scaled by 1 / reference radius, relative to the frame's origin
    triangles : (nt,) vec3i, outward (right-hand) vertex indices
    rule : (nq,) vec3d, (u, v, weight) on the reference triangle, weights summing to 1/2
    out_c, out_s : ((nmax + 1)(nmax + 2) / 2, n_blocks) float64; the thread adds to ``[k(n, m), b]``
        for n = m .. nmax only (no other thread writes there), so no atomics are needed. Launch with
        dim (nmax + 1, n_blocks): neighbouring threads share m and write neighbouring addresses.
    """
    m, b = wp.tid()
    t0 = b * tri_per_block
    t1 = wp.min(t0 + tri_per_block, triangles.shape[0])
    for t in range(t0, t1):
        tri = triangles[t]
        p0 = vertices[tri[0]]
        p1 = vertices[tri[1]]
        p2 = vertices[tri[2]]
        det = wp.dot(p0, wp.cross(p1, p2))
        e1 = p1 - p0
        e2 = p2 - p0
        for iq in range(rule.shape[0]):
            rq = rule[iq]
            y = p0 + rq[0] * e1 + rq[1] * e2
            w = rq[2] * det
            px = y[0]
            py = y[1]
            pz = y[2]
            r2 = wp.dot(y, y)
            # sectoral E_mm = prod_j sect[j] * (x + i y)^m
            emm = sectoral(sect, m, px, py)
            add_column_moments(out_c, out_s, b, m, nmax, alpha, beta, emm, pz, r2, w)


@wp.kernel
def sum_blocks_kernel(partial: wp.array2d(dtype=wp.float64), out: wp.array(dtype=wp.float64)):
    """out[k] = sum over blocks b of partial[k, b], compensated (Kahan-Neumaier) float64 sum."""
    k = wp.tid()
    s = wp.float64(0.0)
    comp = wp.float64(0.0)
    for b in range(partial.shape[1]):
        v = partial[k, b]
        t = s + v
        if wp.abs(s) >= wp.abs(v):
            comp = comp + ((s - t) + v)
        else:
            comp = comp + ((v - t) + s)
        s = t
    out[k] = s + comp


@wp.kernel
def exterior_field_kernel(
    points: wp.array(dtype=wp.vec3d),
    nmax: int,
    sect: wp.array(dtype=wp.float64),
    alpha: wp.array(dtype=wp.float64),
    beta: wp.array(dtype=wp.float64),
    kc: wp.array(dtype=wp.float64),
    ks: wp.array(dtype=wp.float64),
    grad_z: wp.array(dtype=wp.float64),
    grad_p: wp.array(dtype=wp.float64),
    grad_m: wp.array(dtype=wp.float64),
    potential: wp.array(dtype=wp.float64),
    gradient: wp.array(dtype=wp.vec3d),
):
    """Sum of ``Re[(C - i S) Ibar_nm]`` and its gradient at points (scaled by 1 / reference radius).

    ``Ibar_nm(x) = E_nm(x) / r^(2n+1)`` are the exterior (irregular) solid harmonics, built with the
    same recursion divided by r^2 per step. With coefficient index k(n, m) (see the module docstring),
    ``kc, ks`` hold C and S up to degree nmax, and ``grad_z, grad_p, grad_m`` the ladder factors:
    ``d/dz Ibar_nm = -grad_z[k] Ibar_{n+1,m}``, ``(d/dx + i d/dy) Ibar_nm = -grad_p[k] Ibar_{n+1,m+1}``,
    ``(d/dx - i d/dy) Ibar_nm = grad_m[k] Ibar_{n+1,m-1}`` (m >= 1; m = 0 uses the conjugate of the
    second). ``sect, alpha, beta`` must reach degree nmax + 1. One thread per point; float64 throughout.
    """
    i = wp.tid()
    x = points[i]
    inv_r2 = wp.float64(1.0) / wp.dot(x, x)
    zero = wp.float64(0.0)
    half = wp.float64(0.5)
    u = zero
    gx = zero
    gy = zero
    gz = zero
    # sectoral Ibar_mm of the current order, for m = 0 .. nmax + 1
    sr = wp.sqrt(inv_r2)
    si = zero
    for m in range(0, nmax + 2):
        if m > 0:
            f = sect[m] * inv_r2
            nr = f * (sr * x[0] - si * x[1])
            ni = f * (sr * x[1] + si * x[0])
            sr = nr
            si = ni
        # walk the column of order m (degree n = m .. nmax + 1); Ibar_{n,m} = (pr, pi)
        pr = sr
        pi = si
        qr = zero
        qi = zero
        for n in range(m, nmax + 2):
            if n > m:
                k1 = n * (n + 1) // 2 + m
                a = alpha[k1] * x[2] * inv_r2
                c = beta[k1] * inv_r2
                cr = a * pr - c * qr
                ci = a * pi - c * qi
                qr = pr
                qi = pi
                pr = cr
                pi = ci
            # (pr, pi) = Ibar_{n, m}. Contributions of this harmonic:
            # potential term (n, m) when n <= nmax and m <= n
            if n <= nmax:
                k = n * (n + 1) // 2 + m
                u = u + kc[k] * pr + ks[k] * pi
            # gradient terms that use Ibar_{n, m} as the degree-(n'+1) harmonic, n' = n - 1
            if n >= 1:
                np_ = n - 1
                # d/dz of (n', m): needs m <= n'
                if m <= np_:
                    kk = np_ * (np_ + 1) // 2 + m
                    g = -grad_z[kk]
                    gz = gz + g * (kc[kk] * pr + ks[kk] * pi)
                # (d/dx + i d/dy) of (n', m - 1) = -grad_p * Ibar_{n, m}
                if m >= 1 and m - 1 <= np_:
                    kk = np_ * (np_ + 1) // 2 + m - 1
                    g = -grad_p[kk]
                    # D+ = g * I ; Re[K D+] and Re[K D+ / i] with K = C - i S
                    dr = g * pr
                    di = g * pi
                    if m - 1 == 0:
                        # m' = 0: D- = conj(D+); d/dx = Re(D+), d/dy = Im(D+)
                        gx = gx + kc[kk] * dr
                        gy = gy + kc[kk] * di
                    else:
                        # d/dx I = (D+ + D-) / 2, d/dy I = (D+ - D-) / (2 i)
                        gx = gx + half * (kc[kk] * dr + ks[kk] * di)
                        gy = gy + half * (kc[kk] * di - ks[kk] * dr)
                # (d/dx - i d/dy) of (n', m + 1) = grad_m * Ibar_{n, m}, m' = m + 1 >= 1
                if m + 1 <= np_:
                    kk = np_ * (np_ + 1) // 2 + m + 1
                    g = grad_m[kk]
                    dr = g * pr
                    di = g * pi
                    gx = gx + half * (kc[kk] * dr + ks[kk] * di)
                    gy = gy + half * (-(kc[kk] * di - ks[kk] * dr))
    potential[i] = u
    gradient[i] = wp.vec3d(gx, gy, gz)


CHUNK = wp.constant(8)
"""Degrees accumulated in registers per thread by :func:`tetra_moments_chunked_kernel`."""

vec8d = wp.types.vector(length=8, dtype=wp.float64)


@wp.kernel
def tetra_moments_chunked_kernel(
    vertices: wp.array(dtype=wp.vec3d),
    triangles: wp.array(dtype=wp.vec3i),
    rule: wp.array(dtype=wp.vec3d),
    tri_per_block: int,
    nmax: int,
    sect: wp.array(dtype=wp.float64),
    alpha: wp.array(dtype=wp.float64),
    beta: wp.array(dtype=wp.float64),
    out_c: wp.array2d(dtype=wp.float64),
    out_s: wp.array2d(dtype=wp.float64),
):
    """Same sums as :func:`tetra_moments_kernel`, accumulated in registers: thread (m, chunk c, block b).

    The thread walks the column of order m up to degree n0 = m + 8 c at every rule point (recomputing the
    lower degrees) and accumulates degrees n0 .. n0 + 7 only, in registers; it stores its sums once at
    the end, so global memory sees no per-point traffic (worth it on GPUs; about twice the arithmetic).
    Launch with dim (nmax + 1, ceil((nmax + 1) / 8), n_blocks); threads with n0 > nmax return.
    """
    m, c, b = wp.tid()
    n0 = m + c * CHUNK
    if n0 > nmax:
        return
    t0 = b * tri_per_block
    t1 = wp.min(t0 + tri_per_block, triangles.shape[0])
    zero = wp.float64(0.0)
    acc_c = vec8d()
    acc_s = vec8d()
    for t in range(t0, t1):
        tri = triangles[t]
        p0 = vertices[tri[0]]
        p1 = vertices[tri[1]]
        p2 = vertices[tri[2]]
        det = wp.dot(p0, wp.cross(p1, p2))
        e1 = p1 - p0
        e2 = p2 - p0
        for iq in range(rule.shape[0]):
            rq = rule[iq]
            y = p0 + rq[0] * e1 + rq[1] * e2
            w = rq[2] * det
            px = y[0]
            py = y[1]
            pz = y[2]
            r2 = wp.dot(y, y)
            emm = sectoral(sect, m, px, py)
            pr = emm[0]
            pi = emm[1]
            qr = zero
            qi = zero
            # (pr, pi) = E_{n-1,m} and (qr, qi) = E_{n-2,m} after the step to degree n - 1
            for n in range(m + 1, n0 + 1):
                k = n * (n + 1) // 2 + m
                a = alpha[k] * pz
                cc = beta[k] * r2
                cr = a * pr - cc * qr
                ci = a * pi - cc * qi
                qr = pr
                qi = pi
                pr = cr
                pi = ci
            acc_c[0] = acc_c[0] + w * pr
            acc_s[0] = acc_s[0] + w * pi
            for i in range(1, CHUNK):
                n = n0 + i
                if n <= nmax:
                    k = n * (n + 1) // 2 + m
                    a = alpha[k] * pz
                    cc = beta[k] * r2
                    cr = a * pr - cc * qr
                    ci = a * pi - cc * qi
                    qr = pr
                    qi = pi
                    pr = cr
                    pi = ci
                    acc_c[i] = acc_c[i] + w * pr
                    acc_s[i] = acc_s[i] + w * pi
    for i in range(CHUNK):
        n = n0 + i
        if n <= nmax:
            k = n * (n + 1) // 2 + m
            out_c[k, b] = acc_c[i]
            out_s[k, b] = acc_s[i]
