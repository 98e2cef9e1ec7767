"""L-maps: creation on a shape, image selection, extraction, the photometric solve, height integration (Eq. 5), the outer SPC iteration and scoring against truth; the map type is spcwarp.core.lmaptype, its file spcwarp.io.lmapfile.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.lmap.extract``: ``FLAG_OUT_OF_FRAME``, ``FLAG_HIDDEN``, ``FLAG_SHADOWED``, ``FLAG_UNLIT``, ``FLAG_UNSEEN``, ``FLAG_SATURATED``, ``FLAG_NAMES``, ``SelectionSettings``, ``ImageSelection``, ``select_images``, ``SelectionTable``, ``project_stacked``, ``select_table``, ``accepted_indices``, ``ExtractionSettings``, ``ImageStack``, ``Extraction``, ``footprint_geometry``, ``map_views``, ``ExtractionPlan``, ``SampleStack``, ``extract_into``, ``extract_many``
- ``spcwarp.lmap.grid``: ``shape_bvh``, ``closest_surface_point``, ``surface_normal``, ``map_axes``, ``cast_heights``, ``create_lmap``, ``heightfield_triangles``, ``MapSurface``, ``MapSurfaceBatch``
- ``spcwarp.lmap.integrate``: ``METHODS``, ``IntegrationResult``, ``HeightIntegrator``, ``integrate_heights``
- ``spcwarp.lmap.loop``: ``STAGES``, ``NSTAT``, ``MapBatch``, ``MapLoop``
- ``spcwarp.lmap.mapping``: ``MappingSettings``, ``IterationRecord``, ``History``, ``smooth_mesh``, ``constraint_weight_map``, ``level_constraint``, ``constraint_heights``, ``build_lmaps``, ``build_lmap``
- ``spcwarp.lmap.slopes``: ``FLAG_FEW_SAMPLES``, ``FLAG_ILL_CONDITIONED``, ``FLAG_NOT_CONVERGED``, ``SlopeSolution``, ``PhotometrySolution``, ``solve_slopes_albedo``, ``GAIN_SUM_CHUNKS``, ``PhotometryWorkspace``, ``estimate_gain_background``, ``normalize_albedo``, ``solve_photometry``, ``predict_brightness``, ``sample_pass_bytes``
- ``spcwarp.lmap.truth``: ``TruthMap``, ``truth_subsamples``, ``truth_for_lmap``, ``Score``, ``score_arrays``, ``score_lmap``
- ``spcwarp.core.lmaptype``: ``LMap``
- ``spcwarp.io.lmapfile``: ``FORMAT_NAME``, ``FORMAT_VERSION``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "FLAG_OUT_OF_FRAME": "spcwarp.lmap.extract",
    "FLAG_HIDDEN": "spcwarp.lmap.extract",
    "FLAG_SHADOWED": "spcwarp.lmap.extract",
    "FLAG_UNLIT": "spcwarp.lmap.extract",
    "FLAG_UNSEEN": "spcwarp.lmap.extract",
    "FLAG_SATURATED": "spcwarp.lmap.extract",
    "FLAG_NAMES": "spcwarp.lmap.extract",
    "SelectionSettings": "spcwarp.lmap.extract",
    "ImageSelection": "spcwarp.lmap.extract",
    "select_images": "spcwarp.lmap.extract",
    "SelectionTable": "spcwarp.lmap.extract",
    "project_stacked": "spcwarp.lmap.extract",
    "select_table": "spcwarp.lmap.extract",
    "accepted_indices": "spcwarp.lmap.extract",
    "ExtractionSettings": "spcwarp.lmap.extract",
    "ImageStack": "spcwarp.lmap.extract",
    "Extraction": "spcwarp.lmap.extract",
    "footprint_geometry": "spcwarp.lmap.extract",
    "map_views": "spcwarp.lmap.extract",
    "ExtractionPlan": "spcwarp.lmap.extract",
    "SampleStack": "spcwarp.lmap.extract",
    "extract_into": "spcwarp.lmap.extract",
    "extract_many": "spcwarp.lmap.extract",
    "shape_bvh": "spcwarp.lmap.grid",
    "closest_surface_point": "spcwarp.lmap.grid",
    "surface_normal": "spcwarp.lmap.grid",
    "map_axes": "spcwarp.lmap.grid",
    "cast_heights": "spcwarp.lmap.grid",
    "create_lmap": "spcwarp.lmap.grid",
    "heightfield_triangles": "spcwarp.lmap.grid",
    "MapSurface": "spcwarp.lmap.grid",
    "MapSurfaceBatch": "spcwarp.lmap.grid",
    "METHODS": "spcwarp.lmap.integrate",
    "IntegrationResult": "spcwarp.lmap.integrate",
    "HeightIntegrator": "spcwarp.lmap.integrate",
    "integrate_heights": "spcwarp.lmap.integrate",
    "STAGES": "spcwarp.lmap.loop",
    "NSTAT": "spcwarp.lmap.loop",
    "MapBatch": "spcwarp.lmap.loop",
    "MapLoop": "spcwarp.lmap.loop",
    "MappingSettings": "spcwarp.lmap.mapping",
    "IterationRecord": "spcwarp.lmap.mapping",
    "History": "spcwarp.lmap.mapping",
    "smooth_mesh": "spcwarp.lmap.mapping",
    "constraint_weight_map": "spcwarp.lmap.mapping",
    "level_constraint": "spcwarp.lmap.mapping",
    "constraint_heights": "spcwarp.lmap.mapping",
    "build_lmaps": "spcwarp.lmap.mapping",
    "build_lmap": "spcwarp.lmap.mapping",
    "FLAG_FEW_SAMPLES": "spcwarp.lmap.slopes",
    "FLAG_ILL_CONDITIONED": "spcwarp.lmap.slopes",
    "FLAG_NOT_CONVERGED": "spcwarp.lmap.slopes",
    "SlopeSolution": "spcwarp.lmap.slopes",
    "PhotometrySolution": "spcwarp.lmap.slopes",
    "solve_slopes_albedo": "spcwarp.lmap.slopes",
    "GAIN_SUM_CHUNKS": "spcwarp.lmap.slopes",
    "PhotometryWorkspace": "spcwarp.lmap.slopes",
    "estimate_gain_background": "spcwarp.lmap.slopes",
    "normalize_albedo": "spcwarp.lmap.slopes",
    "solve_photometry": "spcwarp.lmap.slopes",
    "predict_brightness": "spcwarp.lmap.slopes",
    "sample_pass_bytes": "spcwarp.lmap.slopes",
    "TruthMap": "spcwarp.lmap.truth",
    "truth_subsamples": "spcwarp.lmap.truth",
    "truth_for_lmap": "spcwarp.lmap.truth",
    "Score": "spcwarp.lmap.truth",
    "score_arrays": "spcwarp.lmap.truth",
    "score_lmap": "spcwarp.lmap.truth",
    "LMap": "spcwarp.core.lmaptype",
    "FORMAT_NAME": "spcwarp.io.lmapfile",
    "FORMAT_VERSION": "spcwarp.io.lmapfile",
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
