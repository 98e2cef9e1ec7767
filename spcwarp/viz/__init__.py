"""Figures (matplotlib PNGs) of L-maps, iterations and gravity products.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.viz.figures``: ``lmap_figure``, ``comparison_figure``, ``history_figure``
- ``spcwarp.viz.geometry``: ``DPI``, ``RESIDUAL_SIZE``, ``LANDMARK_SIZE``, ``CONVERGENCE_SIZE``, ``CONVERGENCE_KEYS``, ``residual_vectors_figure``, ``landmark_error_figure``, ``convergence_figure``
- ``spcwarp.viz.gravity``: ``SURFACE_MAPS``, ``surface_figures``, ``anomaly_figure``
- ``spcwarp.viz.navigation``: ``TRAJECTORY_SIZE``, ``RANGES_SIZE``, ``trajectory_figure``, ``ranges_figure``
- ``spcwarp.viz.products``: ``PRODUCT_FIGURES``, ``dem_figure``, ``laplacian_figure``, ``ortho_figure``, ``dem_figures``, ``gtm_figures``
- ``spcwarp.viz.stereo``: ``STEREO_FILES``, ``stereo_cameras``, ``stereo_pair``, ``anaglyph``, ``stereo_figures``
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
    "TRAJECTORY_SIZE": "spcwarp.viz.navigation",
    "RANGES_SIZE": "spcwarp.viz.navigation",
    "trajectory_figure": "spcwarp.viz.navigation",
    "ranges_figure": "spcwarp.viz.navigation",
    "PRODUCT_FIGURES": "spcwarp.viz.products",
    "dem_figure": "spcwarp.viz.products",
    "laplacian_figure": "spcwarp.viz.products",
    "ortho_figure": "spcwarp.viz.products",
    "dem_figures": "spcwarp.viz.products",
    "gtm_figures": "spcwarp.viz.products",
    "STEREO_FILES": "spcwarp.viz.stereo",
    "stereo_cameras": "spcwarp.viz.stereo",
    "stereo_pair": "spcwarp.viz.stereo",
    "anaglyph": "spcwarp.viz.stereo",
    "stereo_figures": "spcwarp.viz.stereo",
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
