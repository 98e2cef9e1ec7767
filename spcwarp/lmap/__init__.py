"""L-maps: the map type, image selection, extraction, the photometric solve, height integration (Eq. 5), the outer SPC iteration and scoring against truth.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``extract``: ``FLAG_OUT_OF_FRAME``, ``FLAG_HIDDEN``, ``FLAG_SHADOWED``, ``FLAG_UNLIT``, ``FLAG_UNSEEN``, ``FLAG_SATURATED``, ``FLAG_NAMES``, ``SelectionSettings``, ``ImageSelection``, ``select_images``, ``accepted_indices``, ``ExtractionSettings``, ``ImageStack``, ``Extraction``, ``footprint_geometry``, ``ExtractionPlan``, ``SampleStack``, ``extract_into``, ``extract_many``, ``predict_brightness``
- ``grid``: ``FORMAT_NAME``, ``FORMAT_VERSION``, ``LMap``, ``shape_bvh``, ``closest_surface_point``, ``surface_normal``, ``map_axes``, ``cast_heights``, ``create_lmap``, ``heightfield_triangles``, ``MapSurface``, ``MapSurfaceBatch``
- ``integrate``: ``METHODS``, ``IntegrationResult``, ``HeightIntegrator``, ``integrate_heights``
- ``loop``: ``MapBatch``, ``MapLoop``
- ``mapping``: ``MappingSettings``, ``IterationRecord``, ``History``, ``smooth_mesh``, ``constraint_weight_map``, ``constraint_heights``, ``build_lmaps``, ``build_lmap``, ``build_lmap_from_campaign``
- ``slopes``: ``FLAG_FEW_SAMPLES``, ``FLAG_ILL_CONDITIONED``, ``FLAG_NOT_CONVERGED``, ``SlopeSolution``, ``PhotometrySolution``, ``PhotometryWorkspace``, ``solve_slopes_albedo``, ``estimate_gain_background``, ``normalize_albedo``, ``solve_photometry``, ``predict_brightness``, ``sample_pass_bytes``
- ``truth``: ``TruthMap``, ``truth_subsamples``, ``truth_for_lmap``, ``Score``, ``score_arrays``, ``score_lmap``

The global shape, truth meshes and every other triangle shape are :class:`spcwarp.core.mesh.TriangleMesh`
(their BVHs :class:`spcwarp.core.mesh.MeshBVH`, see :func:`spcwarp.lmap.grid.shape_bvh`).
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "FLAG_OUT_OF_FRAME": "extract",
    "FLAG_HIDDEN": "extract",
    "FLAG_SHADOWED": "extract",
    "FLAG_UNLIT": "extract",
    "FLAG_UNSEEN": "extract",
    "FLAG_SATURATED": "extract",
    "FLAG_NAMES": "extract",
    "SelectionSettings": "extract",
    "ImageSelection": "extract",
    "select_images": "extract",
    "accepted_indices": "extract",
    "ExtractionSettings": "extract",
    "ImageStack": "extract",
    "Extraction": "extract",
    "footprint_geometry": "extract",
    "ExtractionPlan": "extract",
    "SampleStack": "extract",
    "extract_into": "extract",
    "extract_many": "extract",
    "predict_brightness": "slopes",
    "FORMAT_NAME": "grid",
    "FORMAT_VERSION": "grid",
    "LMap": "grid",
    "shape_bvh": "grid",
    "closest_surface_point": "grid",
    "surface_normal": "grid",
    "map_axes": "grid",
    "cast_heights": "grid",
    "create_lmap": "grid",
    "heightfield_triangles": "grid",
    "MapSurface": "grid",
    "MapSurfaceBatch": "grid",
    "METHODS": "integrate",
    "IntegrationResult": "integrate",
    "HeightIntegrator": "integrate",
    "MapBatch": "loop",
    "MapLoop": "loop",
    "integrate_heights": "integrate",
    "MappingSettings": "mapping",
    "IterationRecord": "mapping",
    "History": "mapping",
    "smooth_mesh": "mapping",
    "constraint_weight_map": "mapping",
    "constraint_heights": "mapping",
    "build_lmaps": "mapping",
    "build_lmap": "mapping",
    "build_lmap_from_campaign": "mapping",
    "FLAG_FEW_SAMPLES": "slopes",
    "FLAG_ILL_CONDITIONED": "slopes",
    "FLAG_NOT_CONVERGED": "slopes",
    "SlopeSolution": "slopes",
    "PhotometrySolution": "slopes",
    "PhotometryWorkspace": "slopes",
    "solve_slopes_albedo": "slopes",
    "estimate_gain_background": "slopes",
    "normalize_albedo": "slopes",
    "solve_photometry": "slopes",
    "sample_pass_bytes": "slopes",
    "TruthMap": "truth",
    "truth_subsamples": "truth",
    "truth_for_lmap": "truth",
    "Score": "truth",
    "score_arrays": "truth",
    "score_lmap": "truth",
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
