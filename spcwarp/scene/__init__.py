"""Synthetic scenes: seeded body generators (rubble pile, elongated, terrain) and campaign design.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.scene.generate``: ``KINDS``, ``MAX_IMAGE_SIDE``, ``MAX_IMAGE_PIXELS``, ``SEED_RANGE``, ``SIZE_RANGE``, ``RESOLUTION_RANGE``, ``check_seed``, ``check_body_options``, ``icosphere``, ``power_law_sizes``, ``crater_profile``, ``sphere_noise``, ``grid_noise``, ``rubble_pile``, ``elongated``, ``terrain``, ``grid_triangles``, ``Campaign``, ``design_views``, ``make_body``, ``make_scene``
- ``spcwarp.core.spin``: ``Spin``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "KINDS": "spcwarp.scene.generate",
    "MAX_IMAGE_SIDE": "spcwarp.scene.generate",
    "MAX_IMAGE_PIXELS": "spcwarp.scene.generate",
    "SEED_RANGE": "spcwarp.scene.generate",
    "SIZE_RANGE": "spcwarp.scene.generate",
    "RESOLUTION_RANGE": "spcwarp.scene.generate",
    "check_seed": "spcwarp.scene.generate",
    "check_body_options": "spcwarp.scene.generate",
    "icosphere": "spcwarp.scene.generate",
    "power_law_sizes": "spcwarp.scene.generate",
    "crater_profile": "spcwarp.scene.generate",
    "sphere_noise": "spcwarp.scene.generate",
    "grid_noise": "spcwarp.scene.generate",
    "rubble_pile": "spcwarp.scene.generate",
    "elongated": "spcwarp.scene.generate",
    "terrain": "spcwarp.scene.generate",
    "grid_triangles": "spcwarp.scene.generate",
    "Campaign": "spcwarp.scene.generate",
    "design_views": "spcwarp.scene.generate",
    "make_body": "spcwarp.scene.generate",
    "make_scene": "spcwarp.scene.generate",
    "Spin": "spcwarp.core.spin",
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
