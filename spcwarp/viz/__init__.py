"""Figures (matplotlib PNGs) of L-maps, iterations and gravity products.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.viz.figures``: ``lmap_figure``, ``comparison_figure``, ``history_figure``
- ``spcwarp.viz.geometry``: ``DPI``, ``RESIDUAL_SIZE``, ``LANDMARK_SIZE``, ``CONVERGENCE_SIZE``, ``CONVERGENCE_KEYS``, ``residual_vectors_figure``, ``landmark_error_figure``, ``convergence_figure``
- ``spcwarp.viz.gravity``: ``SURFACE_MAPS``, ``surface_figures``, ``anomaly_figure``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "lmap_figure": "spcwarp.viz.figures",
    "comparison_figure": "spcwarp.viz.figures",
    "history_figure": "spcwarp.viz.figures",
    "DPI": "spcwarp.viz.geometry",
    "RESIDUAL_SIZE": "spcwarp.viz.geometry",
    "LANDMARK_SIZE": "spcwarp.viz.geometry",
    "CONVERGENCE_SIZE": "spcwarp.viz.geometry",
    "CONVERGENCE_KEYS": "spcwarp.viz.geometry",
    "residual_vectors_figure": "spcwarp.viz.geometry",
    "landmark_error_figure": "spcwarp.viz.geometry",
    "convergence_figure": "spcwarp.viz.geometry",
    "SURFACE_MAPS": "spcwarp.viz.gravity",
    "surface_figures": "spcwarp.viz.gravity",
    "anomaly_figure": "spcwarp.viz.gravity",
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
