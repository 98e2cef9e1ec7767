"""Global topography (Eq. 12): the GTM built from a project's L-maps on the ICQ grid with its densify chain, regional high-resolution topography maps (HRTM, Eq. 5) and the products made from them (Laplacian, ortho-image, stereo pairs, slope and gravity maps).

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.gtm.build``: ``GTMSettings``, ``GTMStage``, ``GTMResult``, ``chain``, ``pixel_weights``, ``MapStack``, ``normal_offsets``, ``gtm_stage``, ``build_gtm``
- ``spcwarp.gtm.hrtm``: ``MAX_SIZE``, ``HRTMSettings``, ``HRTMResult``, ``tangent_axes``, ``build_hrtm``
- ``spcwarp.gtm.products``: ``laplacian``, ``ortho_image``, ``GTMSurface``, ``gtm_surface``
- ``spcwarp.gtm.score``: ``GRAZING_COS``, ``GTMScore``, ``outer_radii``, ``score_gtm``
- ``spcwarp.gtm.work``: ``GTM_DIR``, ``START_SHAPE``, ``gtm_file_name``, ``project_lmaps``, ``stored_gtms``, ``newest_gtm``, ``current_model``, ``build_project_gtm``, ``store_gtm``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "GTMSettings": "spcwarp.gtm.build",
    "GTMStage": "spcwarp.gtm.build",
    "GTMResult": "spcwarp.gtm.build",
    "chain": "spcwarp.gtm.build",
    "pixel_weights": "spcwarp.gtm.build",
    "MapStack": "spcwarp.gtm.build",
    "normal_offsets": "spcwarp.gtm.build",
    "gtm_stage": "spcwarp.gtm.build",
    "build_gtm": "spcwarp.gtm.build",
    "MAX_SIZE": "spcwarp.gtm.hrtm",
    "HRTMSettings": "spcwarp.gtm.hrtm",
    "HRTMResult": "spcwarp.gtm.hrtm",
    "tangent_axes": "spcwarp.gtm.hrtm",
    "build_hrtm": "spcwarp.gtm.hrtm",
    "laplacian": "spcwarp.gtm.products",
    "ortho_image": "spcwarp.gtm.products",
    "GTMSurface": "spcwarp.gtm.products",
    "gtm_surface": "spcwarp.gtm.products",
    "GRAZING_COS": "spcwarp.gtm.score",
    "GTMScore": "spcwarp.gtm.score",
    "outer_radii": "spcwarp.gtm.score",
    "score_gtm": "spcwarp.gtm.score",
    "GTM_DIR": "spcwarp.gtm.work",
    "START_SHAPE": "spcwarp.gtm.work",
    "gtm_file_name": "spcwarp.gtm.work",
    "project_lmaps": "spcwarp.gtm.work",
    "stored_gtms": "spcwarp.gtm.work",
    "newest_gtm": "spcwarp.gtm.work",
    "current_model": "spcwarp.gtm.work",
    "build_project_gtm": "spcwarp.gtm.work",
    "store_gtm": "spcwarp.gtm.work",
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
