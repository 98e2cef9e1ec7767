"""The ray-cast renderer (shadows, supersampling, truth layers) and the sensor model.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``raycast``: ``DISK_TRUTH_LAYERS``, ``MANIFEST_NAME``, ``MeshModel``, ``RenderSettings``, ``RenderedImage``, ``parse_frames``, ``render_campaign``, ``render_radiance``, ``render_scene``, ``iter_render_scene``, ``render_view``
- ``sensor``: ``apply_sensor``, ``apply_sensor_device``, ``image_seed``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "DISK_TRUTH_LAYERS": "raycast",
    "MANIFEST_NAME": "raycast",
    "MeshModel": "raycast",
    "RenderSettings": "raycast",
    "RenderedImage": "raycast",
    "parse_frames": "raycast",
    "render_campaign": "raycast",
    "render_radiance": "raycast",
    "render_scene": "raycast",
    "iter_render_scene": "raycast",
    "render_view": "raycast",
    "apply_sensor": "sensor",
    "apply_sensor_device": "sensor",
    "image_seed": "sensor",
}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
