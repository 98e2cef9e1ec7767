"""Synthetic scenes: seeded body generators (rubble pile, elongated, terrain) and campaign design.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.scene.coverage``: ``MAX_POINTS``, ``MIN_TRIANGLES``, ``map_axes_of``, ``smoothed_normals``, ``CoverageEvaluator``, ``CoverageReport``, ``coverage_line``, ``campaign_coverage``
- ``spcwarp.scene.descent``: ``DescentSettings``, ``Acceleration``, ``integrate_arc``, ``design_descent``, ``make_descent_scene``
- ``spcwarp.scene.generate``: ``KINDS``, ``MAX_IMAGE_SIDE``, ``MAX_IMAGE_PIXELS``, ``SEED_RANGE``, ``SIZE_RANGE``, ``RESOLUTION_RANGE``, ``ROUGHNESS_RANGE``, ``CRATERS_RANGE``, ``DESIGNS``, ``check_seed``, ``check_body_options``, ``icosphere``, ``power_law_sizes``, ``crater_profile``, ``sphere_noise``, ``grid_noise``, ``rubble_pile``, ``elongated``, ``terrain``, ``terrain_craters``, ``grid_triangles``, ``Campaign``, ``design_views``, ``mapping_criteria``, ``make_body``, ``make_scene``
- ``spcwarp.core.spin``: ``Spin``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "MAX_POINTS": "spcwarp.scene.coverage",
    "MIN_TRIANGLES": "spcwarp.scene.coverage",
    "map_axes_of": "spcwarp.scene.coverage",
    "smoothed_normals": "spcwarp.scene.coverage",
    "CoverageEvaluator": "spcwarp.scene.coverage",
    "CoverageReport": "spcwarp.scene.coverage",
    "coverage_line": "spcwarp.scene.coverage",
    "campaign_coverage": "spcwarp.scene.coverage",
    "DescentSettings": "spcwarp.scene.descent",
    "Acceleration": "spcwarp.scene.descent",
    "integrate_arc": "spcwarp.scene.descent",
    "design_descent": "spcwarp.scene.descent",
    "make_descent_scene": "spcwarp.scene.descent",
    "KINDS": "spcwarp.scene.generate",
    "MAX_IMAGE_SIDE": "spcwarp.scene.generate",
    "MAX_IMAGE_PIXELS": "spcwarp.scene.generate",
    "SEED_RANGE": "spcwarp.scene.generate",
    "SIZE_RANGE": "spcwarp.scene.generate",
    "RESOLUTION_RANGE": "spcwarp.scene.generate",
    "ROUGHNESS_RANGE": "spcwarp.scene.generate",
    "CRATERS_RANGE": "spcwarp.scene.generate",
    "DESIGNS": "spcwarp.scene.generate",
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
    "terrain_craters": "spcwarp.scene.generate",
    "grid_triangles": "spcwarp.scene.generate",
    "Campaign": "spcwarp.scene.generate",
    "design_views": "spcwarp.scene.generate",
    "mapping_criteria": "spcwarp.scene.generate",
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
