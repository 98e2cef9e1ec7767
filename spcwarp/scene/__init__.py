"""Synthetic scenes: seeded body generators (rubble pile, elongated, terrain) and campaign design.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``generate``: ``KINDS``, ``MAX_IMAGE_SIDE``, ``MAX_IMAGE_PIXELS``, ``SEED_RANGE``, ``SIZE_RANGE``, ``RESOLUTION_RANGE``, ``check_seed``, ``check_body_options``, ``icosphere``, ``power_law_sizes``, ``crater_profile``, ``sphere_noise``, ``grid_noise``, ``rubble_pile``, ``elongated``, ``terrain``, ``grid_triangles``, ``Campaign``, ``design_views``, ``make_body``, ``make_scene``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "KINDS": "generate",
    "MAX_IMAGE_SIDE": "generate",
    "MAX_IMAGE_PIXELS": "generate",
    "SEED_RANGE": "generate",
    "SIZE_RANGE": "generate",
    "RESOLUTION_RANGE": "generate",
    "check_seed": "generate",
    "check_body_options": "generate",
    "icosphere": "generate",
    "power_law_sizes": "generate",
    "crater_profile": "generate",
    "sphere_noise": "generate",
    "grid_noise": "generate",
    "rubble_pile": "generate",
    "elongated": "generate",
    "terrain": "generate",
    "grid_triangles": "generate",
    "Campaign": "generate",
    "design_views": "generate",
    "make_body": "generate",
    "make_scene": "generate",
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
