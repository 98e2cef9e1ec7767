"""Sensor model kernel: radiance -> DN with scale, background, shot and read noise, quantisation.

One thread per pixel, float32. For pixel index ``k = row * width + col`` the random state is
``wp.rand_init(seed, k)`` (Warp's counter-based PCG hash), so the noise of a pixel depends only on the
seed and the pixel index: the same seed gives the same image whatever the launch order or device.

Per pixel, with radiance ``I`` (albedo * R):

1. mean signal ``m = gain * I + background`` DN (Gaskell et al. 2008, Eq. 2: Lambda = gain, Phi = background);
2. shot noise (``shot = 1`` and ``electrons_per_dn > 0``): ``n_e ~ Poisson(m * electrons_per_dn)``
   electrons (``wp.poisson``; a normal approximation with the same mean and variance above 1e7 electrons,
   where float32 counts lose integer precision), ``d = n_e / electrons_per_dn``; else ``d = m``;
3. read noise: ``d += read_noise * N(0, 1)`` (``read_noise`` in DN);
4. quantisation (``quantise = 1``): ``d = round(d)`` (half away from zero; ties have probability 0);
5. clipping: ``d = max(d, 0)`` (no negative DN) and, when ``max_dn > 0``, ``d = min(d, max_dn)``
   (saturation; the host passes ``max_dn = 2^bits - 1`` or the sensor's saturation level, and
   ``max_dn <= 0`` for "no upper clip").

So ``E[d] = m`` and ``Var[d] = read_noise^2 + m / electrons_per_dn`` (+ 1/12 DN^2 from rounding).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

POISSON_EXACT_MAX = wp.constant(1.0e7)


@wp.kernel
def sensor_kernel(
    radiance: wp.array2d(dtype=float),
    gain: float,
    background: float,
    electrons_per_dn: float,
    read_noise: float,
    max_dn: float,
    shot: int,
    quantise: int,
    seed: int,
    dn: wp.array2d(dtype=float),
):
    """Apply the sensor model to ``radiance`` (H, W) and write DN (H, W); see the module docstring."""
    row, col = wp.tid()
    k = row * radiance.shape[1] + col
    state = wp.rand_init(seed, k)
    m = gain * radiance[row, col] + background
    d = m
    if shot != 0 and electrons_per_dn > 0.0:
        lam = wp.max(m * electrons_per_dn, 0.0)
        ne = wp.float32(0.0)
        if lam < POISSON_EXACT_MAX:
            ne = float(wp.poisson(state, lam))
        else:
            ne = lam + wp.sqrt(lam) * wp.randn(state)
        d = ne / electrons_per_dn
    if read_noise > 0.0:
        d = d + read_noise * wp.randn(state)
    if quantise != 0:
        d = wp.round(d)
    d = wp.max(d, 0.0)
    if max_dn > 0.0:
        d = wp.min(d, max_dn)
    dn[row, col] = d
