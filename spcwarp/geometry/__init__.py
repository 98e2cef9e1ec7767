"""Geometry estimation (Gaskell et al. 2008, Eq. 6-11): nominal campaigns with seeded errors, landmark registration by correlation, and the float64 solves for images, landmarks and the rotation model.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.geometry.overlap``: ``OverlapSettings``, ``OverlapTerms``, ``landmark_points``, ``bilinear``, ``overlap_terms``
- ``spcwarp.geometry.perturb``: ``ImageErrors``, ``PerturbSettings``, ``centre_range``, ``draw_image_errors``, ``error_range``, ``image_rng``, ``nominal_pole``, ``nominal_spin``, ``nominal_view``, ``rotation_angle``, ``rotation_matrix``
- ``spcwarp.geometry.register``: ``FLAG_NOT_VISIBLE``, ``FLAG_OFF_IMAGE``, ``FLAG_FEW_VALID``, ``FLAG_LOW_CORRELATION``, ``FLAG_EDGE_PEAK``, ``FLAG_BAD_PEAK``, ``FLAG_LIMB``, ``FLAG_TERMINATOR``, ``REJECT_FLAGS``, ``BILINEAR_NOISE_FACTOR``, ``LANDMARK_SURFACES``, ``REFINEMENTS``, ``GRADIENTS``, ``RegistrationSettings``, ``Registration``, ``pairs_for``, ``ncc_surface``, ``refine_peak``, ``limb_outline``, ``FLAG_NAMES``
- ``spcwarp.geometry.solve``: ``FLAG_FEW_OBSERVATIONS``, ``FLAG_ILL_CONDITIONED``, ``FLAG_OUTLIERS``, ``OBS_OUTLIER``, ``OBS_BEHIND_CAMERA``, ``OBS_FROZEN``, ``OBS_NO_INFORMATION``, ``OBS_FLAG_NAMES``, ``flag_names``, ``Ties``, ``Overlaps``, ``Ranges``, ``GeometryProblem``, ``SolveSettings``, ``rotation_partials``, ``ObservationJacobians``, ``observation_jacobians``, ``NormalSystem``, ``NormalStep``, ``solve_normal_system``, ``GeometrySolution``, ``normal_system``, ``solve_geometry``, ``residual_report``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "OverlapSettings": "spcwarp.geometry.overlap",
    "OverlapTerms": "spcwarp.geometry.overlap",
    "landmark_points": "spcwarp.geometry.overlap",
    "bilinear": "spcwarp.geometry.overlap",
    "overlap_terms": "spcwarp.geometry.overlap",
    "ImageErrors": "spcwarp.geometry.perturb",
    "PerturbSettings": "spcwarp.geometry.perturb",
    "centre_range": "spcwarp.geometry.perturb",
    "draw_image_errors": "spcwarp.geometry.perturb",
    "error_range": "spcwarp.geometry.perturb",
    "image_rng": "spcwarp.geometry.perturb",
    "nominal_pole": "spcwarp.geometry.perturb",
    "nominal_spin": "spcwarp.geometry.perturb",
    "nominal_view": "spcwarp.geometry.perturb",
    "rotation_angle": "spcwarp.geometry.perturb",
    "rotation_matrix": "spcwarp.geometry.perturb",
    "FLAG_NOT_VISIBLE": "spcwarp.geometry.register",
    "FLAG_OFF_IMAGE": "spcwarp.geometry.register",
    "FLAG_FEW_VALID": "spcwarp.geometry.register",
    "FLAG_LOW_CORRELATION": "spcwarp.geometry.register",
    "FLAG_EDGE_PEAK": "spcwarp.geometry.register",
    "FLAG_BAD_PEAK": "spcwarp.geometry.register",
    "FLAG_LIMB": "spcwarp.geometry.register",
    "FLAG_TERMINATOR": "spcwarp.geometry.register",
    "REJECT_FLAGS": "spcwarp.geometry.register",
    "BILINEAR_NOISE_FACTOR": "spcwarp.geometry.register",
    "LANDMARK_SURFACES": "spcwarp.geometry.register",
    "REFINEMENTS": "spcwarp.geometry.register",
    "GRADIENTS": "spcwarp.geometry.register",
    "RegistrationSettings": "spcwarp.geometry.register",
    "Registration": "spcwarp.geometry.register",
    "pairs_for": "spcwarp.geometry.register",
    "ncc_surface": "spcwarp.geometry.register",
    "refine_peak": "spcwarp.geometry.register",
    "limb_outline": "spcwarp.geometry.register",
    "FLAG_FEW_OBSERVATIONS": "spcwarp.geometry.solve",
    "FLAG_ILL_CONDITIONED": "spcwarp.geometry.solve",
    "FLAG_OUTLIERS": "spcwarp.geometry.solve",
    "OBS_OUTLIER": "spcwarp.geometry.solve",
    "OBS_BEHIND_CAMERA": "spcwarp.geometry.solve",
    "OBS_FROZEN": "spcwarp.geometry.solve",
    "OBS_NO_INFORMATION": "spcwarp.geometry.solve",
    "OBS_FLAG_NAMES": "spcwarp.geometry.solve",
    "flag_names": "spcwarp.geometry.solve",
    "Ties": "spcwarp.geometry.solve",
    "Overlaps": "spcwarp.geometry.solve",
    "Ranges": "spcwarp.geometry.solve",
    "GeometryProblem": "spcwarp.geometry.solve",
    "SolveSettings": "spcwarp.geometry.solve",
    "rotation_partials": "spcwarp.geometry.solve",
    "ObservationJacobians": "spcwarp.geometry.solve",
    "observation_jacobians": "spcwarp.geometry.solve",
    "NormalSystem": "spcwarp.geometry.solve",
    "NormalStep": "spcwarp.geometry.solve",
    "solve_normal_system": "spcwarp.geometry.solve",
    "GeometrySolution": "spcwarp.geometry.solve",
    "normal_system": "spcwarp.geometry.solve",
    "solve_geometry": "spcwarp.geometry.solve",
    "residual_report": "spcwarp.geometry.solve",
    "FLAG_NAMES": "spcwarp.geometry.register",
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
