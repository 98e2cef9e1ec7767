"""The sensor model on the device: radiance (albedo x reflectance) -> DN image.

The settings are :class:`spcwarp.io.images.SensorModel` (gain = Lambda, background = Phi, read noise,
electrons per DN, bit depth, saturation, seed); the kernel is :func:`spcwarp.kernels.render.sensor.sensor_kernel`
(float32, one thread per pixel, noise from ``wp.rand_init(seed, pixel_index)``: a counter-based generator,
so the same seed gives the same image whatever the launch order). The float64 numpy reference of the same
model is :meth:`spcwarp.io.images.SensorModel.apply_reference` (its random stream is numpy's, so the two agree
exactly without noise and statistically with it).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.runtime import init
from spcwarp.io.images import SensorModel
from spcwarp.kernels.render import sensor as ksensor

__all__ = ["apply_sensor", "apply_sensor_device", "image_seed"]


def image_seed(seed: int, index: int) -> int:
    """The noise seed of image ``index`` of a campaign whose sensor seed is ``seed``.

    A hash of the pair (numpy ``SeedSequence``; platform independent), reduced to a non-negative
    int32 for ``wp.rand_init``, so different images of one campaign get independent noise and
    the same (seed, index) always gives the same noise.

    Parameters
    ----------
    seed : int, the sensor's seed (any integer; negative values are allowed)
    index : int >= 0, the image's index in the campaign (frame number)

    Returns
    -------
    int in [0, 2**31)

    Examples
    --------
    >>> from spcwarp.render.sensor import image_seed
    >>> image_seed(0, 0), image_seed(0, 1)
    (821328062, 1817441348)
    >>> image_seed(0, 1) == image_seed(0, 1)
    True
    """
    if int(index) < 0:
        raise SpcwarpError(f"image index must be >= 0, got {index}")
    ss = np.random.SeedSequence([int(seed) & 0xFFFFFFFFFFFFFFFF, int(index)])
    return int(ss.generate_state(1, dtype=np.uint32)[0] & 0x7FFFFFFF)


def apply_sensor_device(
    radiance: wp.array, sensor: SensorModel, *, seed: int | None = None, noise: bool = True
) -> wp.array:
    """Apply the sensor model on the device of ``radiance``; the result stays there.

    Parameters
    ----------
    radiance : wp.array2d of float32, (H, W), albedo x reflectance (0 off the body)
    sensor : SensorModel
    seed : int, optional; the noise seed (default ``sensor.seed``); reduced modulo 2**31
    noise : bool; False gives the expected DN, rounded and clipped like the noisy image

    Returns
    -------
    wp.array2d of float32, (H, W): DN values (integers when ``sensor.bit_depth > 0``)

    References
    ----------
    Gaskell et al. (2008), Eq. 2 (the expected DN, Lambda a R + Phi).

    Examples
    --------
    >>> import numpy as np
    >>> import warp as wp
    >>> from spcwarp.core.runtime import init
    >>> from spcwarp.io.images import SensorModel
    >>> from spcwarp.render.sensor import apply_sensor_device
    >>> init()
    >>> radiance = wp.array(np.full((2, 2), 0.5, np.float32), dtype=wp.float32, device="cpu")
    >>> dn = apply_sensor_device(radiance, SensorModel(gain=1000.0, background=10.0), noise=False)
    >>> dn.device, dn.numpy().tolist()
    ('cpu', [[510.0, 510.0], [510.0, 510.0]])
    """
    init()
    if radiance.ndim != 2 or radiance.dtype != wp.float32:
        raise SpcwarpError(
            f"radiance must be a 2-D float32 warp array, got {radiance.ndim}-D {radiance.dtype}"
        )
    s = int(sensor.seed if seed is None else seed) % (2**31)
    max_dn = sensor.max_dn
    if sensor.bit_depth > 0:  # never beyond what the integer image can hold
        max_dn = min(max_dn, float(2**sensor.bit_depth - 1))
    out = wp.empty(radiance.shape, dtype=wp.float32, device=radiance.device)
    wp.launch(
        ksensor.sensor_kernel,
        dim=radiance.shape,
        inputs=[
            radiance,
            float(sensor.gain),
            float(sensor.background),
            float(sensor.electrons_per_dn),
            float(sensor.read_noise) if noise else 0.0,
            float(max_dn) if math.isfinite(max_dn) else -1.0,
            1 if noise else 0,
            1 if sensor.bit_depth > 0 else 0,
            s,
            out,
        ],
        device=radiance.device,
    )
    return out


def apply_sensor(
    radiance: np.ndarray | wp.array,
    sensor: SensorModel,
    *,
    seed: int | None = None,
    noise: bool = True,
    device: str | None = None,
) -> np.ndarray:
    """Radiance -> DN image with the Warp kernel (see the module docstring for the model).

    Parameters
    ----------
    radiance : (H, W) float array (numpy or warp), albedo x reflectance
    sensor : SensorModel
    seed : int, optional; the noise seed (default ``sensor.seed``)
    noise : bool; False gives the noise-free expected DN (still rounded and clipped)
    device : str, optional; Warp device for a numpy input (default Warp's default device)

    Returns
    -------
    (H, W) ``sensor.dtype`` (uint16 DN for integer sensors, float32 DN for ``bit_depth = 0``)

    References
    ----------
    Gaskell et al. (2008), Eq. 2, plus shot noise, read noise, quantisation and clipping.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.io.images import SensorModel
    >>> from spcwarp.render.sensor import apply_sensor
    >>> sensor = SensorModel(gain=1000.0, background=10.0, read_noise=0.0, electrons_per_dn=0.0)
    >>> apply_sensor(np.array([[0.0, 0.5], [1.0, 9.0]]), sensor, device="cpu")  # 9 saturates
    array([[  10,  510],
           [1010, 4095]], dtype=uint16)
    >>> noisy = apply_sensor(np.full((8, 8), 0.5), SensorModel(seed=1), device="cpu")
    >>> bool(np.array_equal(noisy, apply_sensor(np.full((8, 8), 0.5), SensorModel(seed=1), device="cpu")))
    True
    """
    init()
    if isinstance(radiance, wp.array):
        arr = radiance
    else:
        a = np.asarray(radiance, dtype=np.float32)
        if a.ndim != 2:
            raise SpcwarpError(f"radiance must be 2-D (H, W), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise SpcwarpError("radiance contains NaN or inf")
        arr = wp.array(a, dtype=wp.float32, device=device)
    dn = apply_sensor_device(arr, sensor, seed=seed, noise=noise).numpy()
    return dn.astype(sensor.dtype)
