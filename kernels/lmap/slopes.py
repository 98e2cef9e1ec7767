"""Warp kernels of the per-pixel slope/albedo solve and the per-image gain/background sums (docs/method.md section 4).

Layout: samples are ``(M, K, P)`` arrays (map, image, pixel with P = N*N, pixel index row * N + col),
per-image quantities ``(M, K)`` (the photometric model id too), per-pixel quantities ``(M, P)``; one launch over (M, P) serves one map or
many. Everything is float32 except the gain/background sums (float64 atomics over all pixels of a map).

Model of a sample (docs/method.md section 3): I = gain * a * R(cos i, cos e, alpha) + background with
cos i = (s3 - s1 t1 - s2 t2) / sqrt(1 + t1^2 + t2^2), cos e likewise with the view vector e, and the
phase angle alpha = acos(s . e). R and its partials come from :mod:`spcwarp.kernels.core.photometry`.
"""

import warp as wp
from spcwarp.kernels.core import photometry as kphot

wp.set_module_options({"enable_backward": False})

FLAG_FEW_SAMPLES = wp.constant(wp.uint8(1))
FLAG_ILL_CONDITIONED = wp.constant(wp.uint8(2))
FLAG_NOT_CONVERGED = wp.constant(wp.uint8(4))

LINE_SEARCH_HALVINGS = wp.constant(12)


@wp.struct
class NormalEquations:
    """J^T W J (3x3), J^T W r (3), chi^2 = r^T W r, of one pixel at (t1, t2, a); order (t1, t2, a)."""

    A: wp.mat33
    g: wp.vec3
    chi: float


@wp.func
def model_partials(model: int, s: wp.vec3, e: wp.vec3, t: wp.vec2) -> wp.vec3:
    """(R, dR/dt1, dR/dt2) at slopes t for sun s and view e (unit vectors in map axes)."""
    n2 = 1.0 + t[0] * t[0] + t[1] * t[1]
    n = wp.sqrt(n2)
    mu0 = (s[2] - s[0] * t[0] - s[1] * t[1]) / n
    mu = (e[2] - e[0] * t[0] - e[1] * t[1]) / n
    alpha = wp.acos(wp.clamp(wp.dot(s, e), -1.0, 1.0))
    rp = kphot.reflectance_partials(model, mu0, mu, alpha)
    # d(mu0)/dt_l = -(s_l + mu0 t_l / n) / n, likewise for mu
    dmu0_1 = -(s[0] + mu0 * t[0] / n) / n
    dmu0_2 = -(s[1] + mu0 * t[1] / n) / n
    dmu_1 = -(e[0] + mu * t[0] / n) / n
    dmu_2 = -(e[1] + mu * t[1] / n) / n
    return wp.vec3(rp[0], rp[1] * dmu0_1 + rp[2] * dmu_1, rp[1] * dmu0_2 + rp[2] * dmu_2)


@wp.func
def sample_weight(
    brightness: wp.array3d(dtype=float),
    sigma: wp.array3d(dtype=float),
    valid: wp.array3d(dtype=wp.uint8),
    m: int,
    k: int,
    p: int,
) -> float:
    """1 / sigma^2 of a usable sample; 0 where flagged invalid, sigma <= 0 or anything is non-finite."""
    if valid[m, k, p] == wp.uint8(0):
        return 0.0
    sg = sigma[m, k, p]
    e = brightness[m, k, p]
    if not (wp.isfinite(sg) and wp.isfinite(e)) or sg <= 0.0:
        return 0.0
    return 1.0 / (sg * sg)


@wp.func
def normal_equations(
    model: wp.array2d(dtype=wp.int32),
    m: int,
    p: int,
    t: wp.vec2,
    a: float,
    brightness: wp.array3d(dtype=float),
    sigma: wp.array3d(dtype=float),
    valid: wp.array3d(dtype=wp.uint8),
    sun: wp.array2d(dtype=wp.vec3),
    view: wp.array3d(dtype=wp.vec3),
    gain: wp.array2d(dtype=float),
    background: wp.array2d(dtype=float),
) -> NormalEquations:
    """Gauss-Newton normal equations of pixel p at (t, a): J_k = gain_k (a dR/dt1, a dR/dt2, R)."""
    ne = NormalEquations()
    A = wp.mat33(0.0)
    g = wp.vec3(0.0)
    chi = float(0.0)  # noqa: UP018 (Warp: dynamic loop variable)
    for k in range(brightness.shape[1]):
        w = sample_weight(brightness, sigma, valid, m, k, p)
        if w > 0.0:
            rp = model_partials(model[m, k], sun[m, k], view[m, k, p], t)
            lam = gain[m, k]
            r = brightness[m, k, p] - (lam * a * rp[0] + background[m, k])
            j = wp.vec3(lam * a * rp[1], lam * a * rp[2], lam * rp[0])
            A += w * wp.outer(j, j)
            g += (w * r) * j
            chi += w * r * r
    ne.A = A
    ne.g = g
    ne.chi = chi
    return ne


@wp.func
def scaled_inverse(A: wp.mat33, cond_limit: float) -> wp.mat33:
    """A^-1 via the unit-diagonal scaled matrix C = D A D, D = diag(A)^-1/2; zeros when ill-conditioned.

    det(C) (in (0, 1] for a positive definite A) is the conditioning test: det(C) < cond_limit, a
    non-positive diagonal or a non-finite entry make the system ill-conditioned. The scaling makes the
    test independent of the units of t and a and keeps the float32 closed-form inverse accurate.
    """
    zero = wp.mat33(0.0)
    if A[0, 0] <= 0.0 or A[1, 1] <= 0.0 or A[2, 2] <= 0.0:
        return zero
    d = wp.vec3(1.0 / wp.sqrt(A[0, 0]), 1.0 / wp.sqrt(A[1, 1]), 1.0 / wp.sqrt(A[2, 2]))
    D = wp.diag(d)
    C = D * A * D
    det = wp.determinant(C)
    if not wp.isfinite(det) or det < cond_limit:
        return zero
    return D * wp.inverse(C) * D


@wp.kernel
def solve_slopes_kernel(
    active: wp.array(dtype=wp.uint8),
    model: wp.array2d(dtype=wp.int32),
    iterations: int,
    min_valid: int,
    cond_limit: float,
    xtol: float,
    brightness: wp.array3d(dtype=float),
    sigma: wp.array3d(dtype=float),
    valid: wp.array3d(dtype=wp.uint8),
    sun: wp.array2d(dtype=wp.vec3),
    view: wp.array3d(dtype=wp.vec3),
    gain: wp.array2d(dtype=float),
    background: wp.array2d(dtype=float),
    slopes0: wp.array2d(dtype=wp.vec2),
    albedo0: wp.array2d(dtype=float),
    slopes: wp.array2d(dtype=wp.vec2),
    albedo: wp.array2d(dtype=float),
    flags: wp.array2d(dtype=wp.uint8),
    n_valid: wp.array2d(dtype=wp.int32),
    covariance: wp.array2d(dtype=wp.mat33),
    chi2: wp.array2d(dtype=float),
):
    """Gauss-Newton with step halving for (t1, t2, a) at pixel p of map m; launch dim (M, P).

    Maps with ``active[m] == 0`` are skipped (their outputs keep what they held).
    """
    m, p = wp.tid()
    if active[m] == wp.uint8(0):
        return
    t0 = slopes0[m, p]
    a0 = albedo0[m, p]
    n = int(0)  # noqa: UP018 (Warp: dynamic loop variable)
    for k in range(brightness.shape[1]):
        if sample_weight(brightness, sigma, valid, m, k, p) > 0.0:
            n += 1
    n_valid[m, p] = n
    slopes[m, p] = t0
    albedo[m, p] = a0
    covariance[m, p] = wp.mat33(0.0)
    chi2[m, p] = 0.0
    if n < min_valid or n < 3:
        flags[m, p] = FLAG_FEW_SAMPLES
        return

    t = wp.vec2(t0)
    a = float(a0)
    ne = normal_equations(model, m, p, t, a, brightness, sigma, valid, sun, view, gain, background)
    A = wp.mat33(ne.A)
    g = wp.vec3(ne.g)
    chi = float(ne.chi)
    ill = bool(False)  # noqa: UP018 (Warp: dynamic loop variable)
    converged = bool(False)  # noqa: UP018 (Warp: dynamic loop variable)
    for _it in range(iterations):
        Ai = scaled_inverse(A, cond_limit)
        if Ai[0, 0] <= 0.0:
            ill = True
            break
        delta = Ai * g
        step = float(1.0)  # noqa: UP018 (Warp: dynamic loop variable)
        accepted = bool(False)  # noqa: UP018 (Warp: dynamic loop variable)
        tn = wp.vec2(t)
        an = float(a)
        An = wp.mat33(A)
        gn = wp.vec3(g)
        chin = float(chi)
        for _ls in range(LINE_SEARCH_HALVINGS):
            tn = t + step * wp.vec2(delta[0], delta[1])
            an = a + step * delta[2]
            if an > 0.0:
                # one pass over the samples gives chi^2 and, if the step is taken, the next normal equations
                trial = normal_equations(
                    model, m, p, tn, an, brightness, sigma, valid, sun, view, gain, background
                )
                if trial.chi <= chi:
                    An = trial.A
                    gn = trial.g
                    chin = trial.chi
                    accepted = True
                    break
            step = step * 0.5
        if not accepted:
            # no descent even for tiny steps: at the float32 resolution of chi^2
            converged = True
            break
        small = wp.abs(step * delta[0]) <= xtol and wp.abs(step * delta[1]) <= xtol
        small = small and wp.abs(step * delta[2]) <= xtol * wp.max(an, 1.0)
        t = tn
        a = an
        A = An
        g = gn
        chi = chin
        if small:
            converged = True
            break

    Ai = scaled_inverse(A, cond_limit)
    if ill or Ai[0, 0] <= 0.0:
        flags[m, p] = FLAG_ILL_CONDITIONED
        return
    f = wp.uint8(0)
    if not converged:
        f = FLAG_NOT_CONVERGED
    flags[m, p] = f
    slopes[m, p] = t
    albedo[m, p] = a
    covariance[m, p] = Ai
    if n > 3:
        chi2[m, p] = chi / float(n - 3)


@wp.kernel
def gain_sums_kernel(
    model: wp.array2d(dtype=wp.int32),
    brightness: wp.array3d(dtype=float),
    sigma: wp.array3d(dtype=float),
    valid: wp.array3d(dtype=wp.uint8),
    sun: wp.array2d(dtype=wp.vec3),
    view: wp.array3d(dtype=wp.vec3),
    slopes: wp.array2d(dtype=wp.vec2),
    albedo: wp.array2d(dtype=float),
    pixel_ok: wp.array2d(dtype=wp.uint8),
    chunks: int,
    sums: wp.array3d(dtype=wp.float64),
):
    """Weighted sums (w, w x, w x^2, w E, w x E), x = a R, of image k of map m; launch dim (M, K, chunks).

    Thread c sums the pixels c, c + chunks, c + 2 chunks, ... (neighbouring threads read neighbouring
    pixels) in float64 and adds its five partial sums atomically: ``chunks`` atomics per (m, k)
    instead of one per sample.
    """
    m, k, c = wp.tid()
    n_pix = brightness.shape[2]
    s0 = wp.float64(0.0)
    s1 = wp.float64(0.0)
    s2 = wp.float64(0.0)
    s3 = wp.float64(0.0)
    s4 = wp.float64(0.0)
    used = int(0)  # noqa: UP018 (Warp: dynamic loop variable)
    for p in range(c, n_pix, chunks):
        if pixel_ok[m, p] != wp.uint8(0):
            w = sample_weight(brightness, sigma, valid, m, k, p)
            if w > 0.0:
                rp = model_partials(model[m, k], sun[m, k], view[m, k, p], slopes[m, p])
                x = wp.float64(albedo[m, p] * rp[0])
                e = wp.float64(brightness[m, k, p])
                wd = wp.float64(w)
                s0 += wd
                s1 += wd * x
                s2 += wd * x * x
                s3 += wd * e
                s4 += wd * x * e
                used += 1
    if used > 0:
        wp.atomic_add(sums, m, k, 0, s0)
        wp.atomic_add(sums, m, k, 1, s1)
        wp.atomic_add(sums, m, k, 2, s2)
        wp.atomic_add(sums, m, k, 3, s3)
        wp.atomic_add(sums, m, k, 4, s4)


@wp.kernel
def gain_from_sums_kernel(
    sums: wp.array3d(dtype=wp.float64),
    fit_background: int,
    gain: wp.array2d(dtype=wp.float64),
    background: wp.array2d(dtype=wp.float64),
):
    """Weighted least squares E = Lambda x + Phi of image k of map m from its sums, Phi >= 0 (float64).

    Without usable samples (w or w x^2 zero) both keep their values. ``fit_background == 0``: Phi is
    kept and Lambda fitted alone (with Phi clipped at 0). Otherwise (Lambda, Phi) are fitted together
    where x varies enough to separate them (det > 1e-9 sxx s1), else Phi is kept; a fit with Phi < 0
    becomes Phi = 0 and Lambda fitted through the origin. Launch dim (M, K).
    """
    m, k = wp.tid()
    s1 = sums[m, k, 0]
    sx = sums[m, k, 1]
    sxx = sums[m, k, 2]
    se = sums[m, k, 3]
    sxe = sums[m, k, 4]
    zero = wp.float64(0.0)
    if not (s1 > zero and sxx > zero):
        return
    phi_keep = wp.max(background[m, k], zero)
    lam_keep = (sxe - phi_keep * sx) / sxx
    if fit_background == 0:
        gain[m, k] = lam_keep
        return
    det = sxx * s1 - sx * sx
    lam = lam_keep
    phi = phi_keep
    if det > wp.float64(1.0e-9) * sxx * s1:
        lam = (s1 * sxe - sx * se) / det
        phi = (sxx * se - sx * sxe) / det
    if phi < zero:
        phi = zero
        lam = sxe / sxx
    gain[m, k] = lam
    background[m, k] = phi


@wp.kernel
def cast_gain_kernel(
    gain: wp.array2d(dtype=wp.float64),
    background: wp.array2d(dtype=wp.float64),
    gain32: wp.array2d(dtype=float),
    background32: wp.array2d(dtype=float),
):
    """The float32 copies of (Lambda_k, Phi_k) the per-sample kernels read; launch dim (M, K)."""
    m, k = wp.tid()
    gain32[m, k] = float(gain[m, k])
    background32[m, k] = float(background[m, k])


@wp.kernel
def predict_kernel(
    model: wp.array2d(dtype=wp.int32),
    sun: wp.array2d(dtype=wp.vec3),
    view: wp.array3d(dtype=wp.vec3),
    slopes: wp.array2d(dtype=wp.vec2),
    albedo: wp.array2d(dtype=float),
    gain: wp.array2d(dtype=float),
    background: wp.array2d(dtype=float),
    out: wp.array3d(dtype=float),
):
    """Predicted brightness I = gain a R(cos i, cos e, alpha) + background of every sample, the model
    the solve fits (alpha = acos(s . e)); the one prediction kernel of the L-map code. Dim (M, K, P)."""
    m, k, p = wp.tid()
    rp = model_partials(model[m, k], sun[m, k], view[m, k, p], slopes[m, p])
    out[m, k, p] = gain[m, k] * albedo[m, p] * rp[0] + background[m, k]


@wp.kernel
def albedo_sum_kernel(
    albedo: wp.array2d(dtype=float), pixel_ok: wp.array2d(dtype=wp.uint8), sums: wp.array2d(dtype=wp.float64)
):
    """sums[m] += (albedo, 1) over the pixels with pixel_ok != 0; launch dim (M, P)."""
    m, p = wp.tid()
    if pixel_ok[m, p] != wp.uint8(0):
        wp.atomic_add(sums, m, 0, wp.float64(albedo[m, p]))
        wp.atomic_add(sums, m, 1, wp.float64(1.0))


@wp.func
def albedo_mean(sums: wp.array2d(dtype=wp.float64), m: int) -> wp.float64:
    """Mean albedo of map m from (sum, count); 1 without pixels or for a non-positive (or NaN) mean."""
    one = wp.float64(1.0)
    mean = one
    if sums[m, 1] > wp.float64(0.0):
        mean = sums[m, 0] / wp.max(sums[m, 1], one)
    if not (mean > wp.float64(0.0)):
        mean = one
    return mean


@wp.kernel
def normalise_albedo_kernel(albedo: wp.array2d(dtype=float), sums: wp.array2d(dtype=wp.float64)):
    """albedo[m] *= float32(1 / mean[m]) (mean from :func:`albedo_mean`); launch dim (M, P)."""
    m, p = wp.tid()
    factor = float(wp.float64(1.0) / albedo_mean(sums, m))
    albedo[m, p] = albedo[m, p] * factor


@wp.kernel
def scale_gain_kernel(gain: wp.array2d(dtype=wp.float64), sums: wp.array2d(dtype=wp.float64)):
    """gain[m] *= mean albedo of map m (so that gain * albedo is unchanged); launch dim (M, K)."""
    m, k = wp.tid()
    gain[m, k] = gain[m, k] * albedo_mean(sums, m)


@wp.kernel
def flags_ok_kernel(flags: wp.array2d(dtype=wp.uint8), ok: wp.array2d(dtype=wp.uint8)):
    """ok = 1 where no flag is set."""
    m, p = wp.tid()
    o = wp.uint8(0)
    if flags[m, p] == wp.uint8(0):
        o = wp.uint8(1)
    ok[m, p] = o


@wp.kernel
def slope_offset_sum_kernel(
    slopes: wp.array2d(dtype=wp.vec2),
    slopes0: wp.array2d(dtype=wp.vec2),
    pixel_ok: wp.array2d(dtype=wp.uint8),
    sums: wp.array2d(dtype=wp.float64),
):
    """sums[m] += (t1 - t01, t2 - t02, 1) over the pixels with pixel_ok != 0; launch dim (M, P)."""
    m, p = wp.tid()
    if pixel_ok[m, p] != wp.uint8(0):
        d = slopes[m, p] - slopes0[m, p]
        wp.atomic_add(sums, m, 0, wp.float64(d[0]))
        wp.atomic_add(sums, m, 1, wp.float64(d[1]))
        wp.atomic_add(sums, m, 2, wp.float64(1.0))


@wp.kernel
def shift_slopes_kernel(
    slopes: wp.array2d(dtype=wp.vec2), sums: wp.array2d(dtype=wp.float64), out: wp.array2d(dtype=wp.vec2)
):
    """out = slopes - mean offset (sums[m, 0:2] / sums[m, 2]); launch dim (M, P)."""
    m, p = wp.tid()
    n = sums[m, 2]
    if n > wp.float64(0.0):
        out[m, p] = slopes[m, p] - wp.vec2(float(sums[m, 0] / n), float(sums[m, 1] / n))
    else:
        out[m, p] = slopes[m, p]
