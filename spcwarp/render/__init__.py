"""The ray-cast renderer (shadows, supersampling, truth layers) and the sensor model.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.render.raycast``: ``DISK_TRUTH_LAYERS``, ``MANIFEST_NAME``, ``RenderSettings``, ``RenderedImage``, ``parse_frames``, ``render_campaign``, ``render_radiance``, ``render_scene``, ``iter_render_scene``, ``render_view``
- ``spcwarp.render.sensor``: ``apply_sensor``, ``apply_sensor_device``, ``image_seed``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "DISK_TRUTH_LAYERS": "spcwarp.render.raycast",
    "MANIFEST_NAME": "spcwarp.render.raycast",
    "RenderSettings": "spcwarp.render.raycast",
    "RenderedImage": "spcwarp.render.raycast",
    "parse_frames": "spcwarp.render.raycast",
    "render_campaign": "spcwarp.render.raycast",
    "render_radiance": "spcwarp.render.raycast",
    "render_scene": "spcwarp.render.raycast",
    "iter_render_scene": "spcwarp.render.raycast",
    "render_view": "spcwarp.render.raycast",
    "apply_sensor": "spcwarp.render.sensor",
    "apply_sensor_device": "spcwarp.render.sensor",
    "image_seed": "spcwarp.render.sensor",
}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
