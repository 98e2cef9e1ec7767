"""Global topography (Eq. 12): the GTM built from a project's L-maps on the ICQ grid with its densify chain, regional high-resolution topography maps (HRTM, Eq. 5) and the products made from them (Laplacian, ortho-image, stereo pairs, slope and gravity maps).

Public API (loaded on first use, so importing the package is cheap and free of cycles):
"""

from __future__ import annotations

import importlib
from typing import Any

_API: dict[str, str] = {}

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
