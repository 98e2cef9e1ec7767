"""Reflectance functions (docs/method.md section 3, Eq. 2-4): one Warp implementation for renderer and solver.

Model ids (``MODEL_*``) are ints so a kernel can take the model as a launch argument. Every function
returns 0 where cos i <= 0 or cos e <= 0 (unlit or unseen), never NaN. ``alpha`` is the phase angle in
radians.

- ``MODEL_GASKELL`` (the paper's default): R = (1 - L) mu0 + L mu0 / (mu0 + mu), L = exp(-alpha / 60 deg)
- ``MODEL_LAMBERT``: R = mu0
- ``MODEL_LOMMEL_SEELIGER``: R = mu0 / (mu0 + mu)
- ``MODEL_LUNAR_LAMBERT`` (McEwen): R = (1 - L) mu0 + 2 L mu0 / (mu0 + mu), with McEwen's (1996)
  polynomial L(alpha) = 1 - 0.019 a + 2.42e-4 a^2 - 1.46e-6 a^3, a = alpha in degrees, clamped to [0, 1].
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

MODEL_GASKELL = wp.constant(0)
MODEL_LAMBERT = wp.constant(1)
MODEL_LOMMEL_SEELIGER = wp.constant(2)
MODEL_LUNAR_LAMBERT = wp.constant(3)


@wp.func
def limb_weight(model: int, alpha: float) -> float:
    """Weight L(alpha) of the limb-darkening (Lommel-Seeliger-like) term; 0 for pure Lambert."""
    if model == MODEL_GASKELL:
        return wp.exp(-alpha / (wp.pi / 3.0))
    if model == MODEL_LOMMEL_SEELIGER:
        return 1.0
    if model == MODEL_LUNAR_LAMBERT:
        a = alpha * 180.0 / wp.pi
        return wp.clamp(1.0 - 0.019 * a + 2.42e-4 * a * a - 1.46e-6 * a * a * a, 0.0, 1.0)
    return 0.0


@wp.func
def reflectance_partials(model: int, mu0: float, mu: float, alpha: float) -> wp.vec3:
    """(R, dR/dmu0, dR/dmu) for cos i = ``mu0``, cos e = ``mu``, phase ``alpha`` (radians).

    Returns zeros where mu0 <= 0 or mu <= 0. The phase angle does not depend on the surface slope, so
    these two partials are all the per-pixel solve needs for its chain rule.
    """
    if mu0 <= 0.0 or mu <= 0.0:
        return wp.vec3(0.0, 0.0, 0.0)
    L = limb_weight(model, alpha)
    k = 1.0
    lambert = 1.0 - L
    if model == MODEL_LOMMEL_SEELIGER:
        lambert = 0.0
    if model == MODEL_LUNAR_LAMBERT:
        k = 2.0
    s = mu0 + mu
    r = lambert * mu0 + k * L * mu0 / s
    dr_dmu0 = lambert + k * L * mu / (s * s)
    dr_dmu = -k * L * mu0 / (s * s)
    return wp.vec3(r, dr_dmu0, dr_dmu)


@wp.func
def reflectance(model: int, mu0: float, mu: float, alpha: float) -> float:
    """Reflectance R(cos i, cos e, alpha) of the model; 0 where unlit or unseen."""
    return reflectance_partials(model, mu0, mu, alpha)[0]


@wp.kernel
def reflectance_kernel(
    model: int,
    mu0: wp.array(dtype=float),
    mu: wp.array(dtype=float),
    alpha: wp.array(dtype=float),
    out: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    out[i] = reflectance_partials(model, mu0[i], mu[i], alpha[i])
