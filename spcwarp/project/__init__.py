"""SPC projects: the working directory with its SQLite catalog, landmark tiling, the iterate loop, scores against truth, and the work that ties stages to files on disk.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.project.campaign``: ``build_lmap_from_campaign``
- ``spcwarp.project.drape``: ``refine_mesh``, ``drape_shape``
- ``spcwarp.project.executor``: ``EXECUTORS``, ``LocalExecutor``, ``BlockWorker``, ``RaySettings``, ``RayExecutor``, ``make_executor``
- ``spcwarp.project.perturb``: ``perturb_campaign``
- ``spcwarp.project.score``: ``similarity_transform``, ``transform_camera``, ``SNAP_BACK``, ``TRIANGULATION_COND``, ``true_landmark_points``, ``camera_errors_px``, ``rotation_angle``, ``transform_lmap``, ``lmap_height_errors``, ``measured_snr``, ``similarity_weights``, ``MIN_OBSERVED_LANDMARKS``, ``BVH_CELL_GSD``, ``MIN_SCORED_OBSERVATIONS``, ``ROBUST_K``, ``TUKEY_C``, ``robust_similarity``, ``score_solution``
- ``spcwarp.project.spc``: ``IterateSettings``, ``MIN_LEVEL_HALF_SIZE``, ``resample_lmap``, ``level_factor``, ``level_maps``, ``SpcState``, ``body_sun``, ``camera_in_frame``, ``rotation_prior_sigma``, ``RESULT_VERSION``, ``RoundContext``, ``round_context``, ``landmark_groups``, ``RoundImages``, ``BlockResult``, ``landmark_block``, ``assemble_registration``, ``BlockTask``, ``RoundInputs``, ``inputs_key``, ``block_tasks``, ``run_blocks_local``, ``camera_shifts``, ``EXACT_POSITION_SIGMA_M``, ``EXACT_POINTING_SIGMA_RAD``, ``damped_camera``, ``run_round``
- ``spcwarp.project.spcfiles``: ``SPC_IMPORT_KIND``, ``SPC_IMPORT_MARKER``, ``SPC_EXPORT_KIND``, ``SPC_EXPORT_MARKER``, ``SPC_KEPT``, ``import_spc``, ``export_spc``
- ``spcwarp.project.spicecampaign``: ``SpiceCampaignSettings``, ``campaign_from_spice``, ``campaign_to_spice``
- ``spcwarp.project.tile``: ``MAX_CANDIDATES``, ``CLOSED_RADIUS``, ``CLOSED_SAMPLES``, ``TileSettings``, ``landmark_name``, ``is_closed``, ``surface_samples``, ``farthest_point_order``, ``WELL_SEEN_FRACTION``, ``framed_counts``, ``capped_order``, ``lattice_points``, ``visible_from``, ``tile_landmarks``
- ``spcwarp.project.work``: ``START_SHAPE``, ``MAPS``, ``read_start_shape``, ``init_project``, ``MAX_MAP_FRACTION``, ``map_size_warnings``, ``tile_project``, ``add_tiles``, ``load_state``, ``iterate_project``, ``project_status``, ``score_project``, ``check_project``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "build_lmap_from_campaign": "spcwarp.project.campaign",
    "refine_mesh": "spcwarp.project.drape",
    "drape_shape": "spcwarp.project.drape",
    "EXECUTORS": "spcwarp.project.executor",
    "LocalExecutor": "spcwarp.project.executor",
    "BlockWorker": "spcwarp.project.executor",
    "RaySettings": "spcwarp.project.executor",
    "RayExecutor": "spcwarp.project.executor",
    "make_executor": "spcwarp.project.executor",
    "perturb_campaign": "spcwarp.project.perturb",
    "similarity_transform": "spcwarp.project.score",
    "transform_camera": "spcwarp.project.score",
    "SNAP_BACK": "spcwarp.project.score",
    "TRIANGULATION_COND": "spcwarp.project.score",
    "true_landmark_points": "spcwarp.project.score",
    "camera_errors_px": "spcwarp.project.score",
    "rotation_angle": "spcwarp.project.score",
    "transform_lmap": "spcwarp.project.score",
    "lmap_height_errors": "spcwarp.project.score",
    "measured_snr": "spcwarp.project.score",
    "similarity_weights": "spcwarp.project.score",
    "MIN_OBSERVED_LANDMARKS": "spcwarp.project.score",
    "BVH_CELL_GSD": "spcwarp.project.score",
    "MIN_SCORED_OBSERVATIONS": "spcwarp.project.score",
    "ROBUST_K": "spcwarp.project.score",
    "TUKEY_C": "spcwarp.project.score",
    "robust_similarity": "spcwarp.project.score",
    "score_solution": "spcwarp.project.score",
    "IterateSettings": "spcwarp.project.spc",
    "MIN_LEVEL_HALF_SIZE": "spcwarp.project.spc",
    "resample_lmap": "spcwarp.project.spc",
    "level_factor": "spcwarp.project.spc",
    "level_maps": "spcwarp.project.spc",
    "SpcState": "spcwarp.project.spc",
    "body_sun": "spcwarp.project.spc",
    "camera_in_frame": "spcwarp.project.spc",
    "rotation_prior_sigma": "spcwarp.project.spc",
    "RESULT_VERSION": "spcwarp.project.spc",
    "RoundContext": "spcwarp.project.spc",
    "round_context": "spcwarp.project.spc",
    "landmark_groups": "spcwarp.project.spc",
    "RoundImages": "spcwarp.project.spc",
    "BlockResult": "spcwarp.project.spc",
    "landmark_block": "spcwarp.project.spc",
    "assemble_registration": "spcwarp.project.spc",
    "BlockTask": "spcwarp.project.spc",
    "RoundInputs": "spcwarp.project.spc",
    "inputs_key": "spcwarp.project.spc",
    "block_tasks": "spcwarp.project.spc",
    "run_blocks_local": "spcwarp.project.spc",
    "camera_shifts": "spcwarp.project.spc",
    "EXACT_POSITION_SIGMA_M": "spcwarp.project.spc",
    "EXACT_POINTING_SIGMA_RAD": "spcwarp.project.spc",
    "damped_camera": "spcwarp.project.spc",
    "run_round": "spcwarp.project.spc",
    "SPC_IMPORT_KIND": "spcwarp.project.spcfiles",
    "SPC_IMPORT_MARKER": "spcwarp.project.spcfiles",
    "SPC_EXPORT_KIND": "spcwarp.project.spcfiles",
    "SPC_EXPORT_MARKER": "spcwarp.project.spcfiles",
    "SPC_KEPT": "spcwarp.project.spcfiles",
    "import_spc": "spcwarp.project.spcfiles",
    "export_spc": "spcwarp.project.spcfiles",
    "SpiceCampaignSettings": "spcwarp.project.spicecampaign",
    "campaign_from_spice": "spcwarp.project.spicecampaign",
    "campaign_to_spice": "spcwarp.project.spicecampaign",
    "MAX_CANDIDATES": "spcwarp.project.tile",
    "CLOSED_RADIUS": "spcwarp.project.tile",
    "CLOSED_SAMPLES": "spcwarp.project.tile",
    "TileSettings": "spcwarp.project.tile",
    "landmark_name": "spcwarp.project.tile",
    "is_closed": "spcwarp.project.tile",
    "surface_samples": "spcwarp.project.tile",
    "farthest_point_order": "spcwarp.project.tile",
    "WELL_SEEN_FRACTION": "spcwarp.project.tile",
    "framed_counts": "spcwarp.project.tile",
    "capped_order": "spcwarp.project.tile",
    "lattice_points": "spcwarp.project.tile",
    "visible_from": "spcwarp.project.tile",
    "tile_landmarks": "spcwarp.project.tile",
    "START_SHAPE": "spcwarp.project.work",
    "MAPS": "spcwarp.project.work",
    "read_start_shape": "spcwarp.project.work",
    "init_project": "spcwarp.project.work",
    "MAX_MAP_FRACTION": "spcwarp.project.work",
    "map_size_warnings": "spcwarp.project.work",
    "tile_project": "spcwarp.project.work",
    "add_tiles": "spcwarp.project.work",
    "load_state": "spcwarp.project.work",
    "iterate_project": "spcwarp.project.work",
    "project_status": "spcwarp.project.work",
    "score_project": "spcwarp.project.work",
    "check_project": "spcwarp.project.work",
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
