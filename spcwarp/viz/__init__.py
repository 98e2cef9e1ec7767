"""Figures (matplotlib PNGs) of L-maps, iterations and gravity products.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``figures``: ``lmap_figure``, ``comparison_figure``, ``history_figure``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "lmap_figure": "figures",
    "comparison_figure": "figures",
    "history_figure": "figures",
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
