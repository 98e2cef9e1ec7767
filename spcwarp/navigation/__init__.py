"""Navigation from landmarks: spacecraft position and pointing of new images from a project's fixed landmarks (Eq. 6), LIDAR comparison, scores against truth, and the fit of GM and initial state to the image-derived trajectory.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.navigation.fit``: ``FitSettings``, ``UnitField``, ``unit_field``, ``fit_trajectory``
- ``spcwarp.navigation.score``: ``nav_cameras``, ``score_navigation``
- ``spcwarp.navigation.solve``: ``NAV_FORMAT``, ``FLAG_FEW_LANDMARKS``, ``FLAG_ILL_CONDITIONED_NAME``, ``NavSettings``, ``MappedBody``, ``load_mapped_body``, ``predicted_ranges``, ``navigate``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "FitSettings": "spcwarp.navigation.fit",
    "UnitField": "spcwarp.navigation.fit",
    "unit_field": "spcwarp.navigation.fit",
    "fit_trajectory": "spcwarp.navigation.fit",
    "nav_cameras": "spcwarp.navigation.score",
    "score_navigation": "spcwarp.navigation.score",
    "NAV_FORMAT": "spcwarp.navigation.solve",
    "FLAG_FEW_LANDMARKS": "spcwarp.navigation.solve",
    "FLAG_ILL_CONDITIONED_NAME": "spcwarp.navigation.solve",
    "NavSettings": "spcwarp.navigation.solve",
    "MappedBody": "spcwarp.navigation.solve",
    "load_mapped_body": "spcwarp.navigation.solve",
    "predicted_ranges": "spcwarp.navigation.solve",
    "navigate": "spcwarp.navigation.solve",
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
