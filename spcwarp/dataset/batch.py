"""Batched rendering of many views of one body: every launch of a batch is queued before any host copy.

:func:`render_batch` renders a batch of views with the renderer's public API
(:func:`spcwarp.render.raycast.render_radiance`, :func:`spcwarp.render.sensor.apply_sensor_device`,
:func:`spcwarp.render.sensor.image_seed`): all ray-casting and sensor launches of the batch are queued
on the device first (asynchronous on CUDA), then the images and the requested truth layers are copied
back. The results are the arrays :func:`spcwarp.render.raycast.render_view` gives for the same view and
frame index, pixel for pixel (same kernels, same inputs, same per-image noise seed), so a view of a
dataset re-renders identically through ``spcwarp render`` of its stage.

Device arithmetic is float32 (the renderer's); the ``point`` layer is float64 (float32 offsets plus the
float64 BVH origin), as in :func:`~spcwarp.render.raycast.render_view`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.mesh import MeshBVH
from spcwarp.io.images import SensorModel
from spcwarp.render.raycast import RenderedImage, RenderSettings, render_radiance
from spcwarp.render.sensor import apply_sensor_device, image_seed

__all__ = ["BatchTimes", "render_batch"]

_FLOAT_LAYERS = ("range", "incidence", "emission", "phase", "albedo", "radiance", "coverage")


@dataclass
class BatchTimes:
    """Accumulated wall time of the phases of :func:`render_batch` (seconds).

    With ``sync=True`` the device is synchronised after each phase, so the split is exact (and the
    launches of one phase no longer overlap the next); with ``sync=False`` only the total is meaningful
    on CUDA (launches are asynchronous and ``readback`` absorbs the device time).

    Attributes
    ----------
    render : float, seconds, ray casting (primary and shadow rays, truth layers)
    sensor : float, seconds, the sensor model (noise, quantisation)
    readback : float, seconds, device-to-host copies and the host-side layer assembly
    views : int, views rendered
    sync : bool, synchronise between phases
    """

    render: float = 0.0
    sensor: float = 0.0
    readback: float = 0.0
    views: int = 0
    sync: bool = False

    def to_dict(self) -> dict:
        """JSON-ready dict of the phase times (seconds) and the view count."""
        return {
            "render_s": self.render,
            "sensor_s": self.sensor,
            "readback_s": self.readback,
            "views": self.views,
        }


def render_batch(
    model: MeshBVH,
    views: Sequence,
    indices: Sequence[int],
    *,
    settings: RenderSettings | None = None,
    layers: Sequence[str] | None = None,
    times: BatchTimes | None = None,
) -> list[RenderedImage]:
    """Render a batch of views of one body on the BVH's device.

    Parameters
    ----------
    model : MeshBVH
        The body on its device (``TriangleMesh.bvh(device, origin="center")``, as ``spcwarp render``
        builds it).
    views : sequence of spcwarp.io.usd.View
        Camera (body frame), Sun direction, sensor, photometric model of each view.
    indices : sequence of int, same length
        Each view's frame index in its stage: it seeds the view's noise
        (:func:`spcwarp.render.sensor.image_seed` of the sensor seed and the index).
    settings : RenderSettings, optional
    layers : sequence of str, optional
        Truth layers to copy back (default ``settings.truth_layers``); ``visible`` is always copied.
    times : BatchTimes, optional
        Accumulates the time of each phase.

    Returns
    -------
    list of RenderedImage, in the order of ``views``; ``truth`` holds ``layers`` (and ``visible``),
    ``meta.extra`` holds ``frame``, ``noise_seed`` and ``render`` exactly as
    :func:`~spcwarp.render.raycast.render_view` writes them.

    Raises
    ------
    SpcwarpError
        When a camera sees no part of the body (``settings.require_hit``), naming the frame.

    References
    ----------
    Gaskell et al. (2008), Eq. 2 (DN = Lambda a R + Phi, plus noise) and Eq. 4.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> from spcwarp.render.raycast import render_view
    >>> from spcwarp.dataset.batch import render_batch
    >>> scene = make_scene("terrain", seed=0, size=20, resolution=1.0,
    ...                    campaign=Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0))
    >>> bvh = scene.body.bvh("cpu", origin="center")
    >>> batch = render_batch(bvh, scene.views, [0, 1, 2])
    >>> one = render_view(bvh, scene.views[2], index=2)
    >>> bool(np.array_equal(batch[2].dn, one.dn)), batch[2].meta.extra == one.meta.extra
    (True, True)
    """
    if len(views) != len(indices):
        raise SpcwarpError(f"render_batch: {len(views)} views but {len(indices)} frame indices")
    settings = settings or RenderSettings()
    wanted = tuple(settings.truth_layers if layers is None else layers)
    dev = model.device
    sync = times is not None and times.sync
    t0 = time.perf_counter()
    outs = []
    for v in views:
        pm = str(getattr(v, "photometric_model", "gaskell"))
        outs.append(
            render_radiance(model, v.camera, v.sun_direction, photometric_model=pm, settings=settings)
        )
    if sync:
        wp.synchronize_device(dev)
    t1 = time.perf_counter()
    seeds, dns = [], []
    for v, i, out in zip(views, indices, outs, strict=True):
        sensor: SensorModel = getattr(v, "sensor", None) or SensorModel()
        seed = image_seed(sensor.seed, int(i))
        seeds.append(seed)
        dns.append(apply_sensor_device(out["radiance"], sensor, seed=seed, noise=settings.noise))
    if sync:
        wp.synchronize_device(dev)
    t2 = time.perf_counter()
    results = []
    for v, i, out, seed, dn_dev in zip(views, indices, outs, seeds, dns, strict=True):
        cam = v.camera
        name = str(v.name)
        visible = out["visible"].numpy().astype(bool)
        if settings.require_hit and not visible.any() and not (out["coverage"].numpy() > 0).any():
            raise SpcwarpError(
                f"frame {i} ({name}): the camera sees no part of the body "
                f"(camera at {np.round(cam.position, 3).tolist()} m, boresight {np.round(cam.axes[2], 4).tolist()})"
            )
        image = dn_dev.numpy()
        sensor = getattr(v, "sensor", None) or SensorModel()
        truth: dict[str, np.ndarray] = {}
        for key in wanted:
            if key in _FLOAT_LAYERS:
                truth[key] = out[key].numpy()
            elif key == "normal":
                truth[key] = out["normal"].numpy().reshape(cam.height, cam.width, 3)
            elif key == "point":
                pts = out["point"].numpy().reshape(cam.height, cam.width, 3)
                truth[key] = pts.astype(np.float64) + model.origin
            elif key in ("shadow", "shadow_code"):
                code = out["shadow_code"].numpy()
                truth["shadow_code" if key == "shadow_code" else "shadow"] = (
                    code if key == "shadow_code" else code != 0
                )
            elif key == "face":
                truth[key] = out["face"].numpy()
        truth["visible"] = visible
        extra = {"frame": int(i), "noise_seed": seed, "render": settings.to_dict()}
        meta = v.to_image_meta(extra=extra)
        results.append(RenderedImage(image=image, dn=image.astype(sensor.dtype), truth=truth, meta=meta))
    t3 = time.perf_counter()
    if times is not None:
        times.render += t1 - t0
        times.sensor += t2 - t1
        times.readback += t3 - t2
        times.views += len(views)
    return results
