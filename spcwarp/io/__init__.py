"""Every file format spcwarp reads or writes, and nothing else: ICQ and triangle meshes, USD scenes, images with their JSON sidecars and truth layers, FITS images with headers (astropy), L-map files, GeoTIFF DEMs (rasterio), Gaskell SPC working files (SUM, NOM, LMK, MAP, lists), SPICE kernels and DSK shapes (spiceypy), the project catalog (SQLite), SHADR gravity tables, gravity product tables, dataset indexes and JSON summaries.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.io.catalog``: ``CATALOG_NAME``, ``SCHEMA_VERSION``, ``APPLICATION_ID``, ``STEP_STATUSES``, ``catalog_path``, ``ImageRecord``, ``LandmarkRecord``, ``ObservationTable``, ``Catalog``, ``pack_lmaps``, ``unpack_lmaps``
- ``spcwarp.io.dataset``: ``DATASET_FORMAT``, ``MANIFEST_NAME``, ``INDEX_NAME``, ``STATE_NAME``, ``STATE_FORMAT``, ``STAGE_NAME``, ``write_index``, ``read_index``, ``write_manifest``, ``read_manifest``, ``write_state``, ``read_state``, ``file_sha256``, ``checksums``, ``complete_sidecar``
- ``spcwarp.io.fits``: ``ROW_ORDERS``, ``FITS_DTYPES``, ``FitsHeader``, ``read_fits``, ``write_fits``, ``quaternion_to_matrix``, ``matrix_to_quaternion``
- ``spcwarp.io.geotiff``: ``dem_transform``, ``GeoTiffDEM``, ``write_geotiff``, ``read_geotiff``
- ``spcwarp.io.gravityfiles``: ``SURFACE_FORMAT``, ``SURFACE_COLUMNS``, ``read_points_csv``, ``write_surface_csv``, ``FIELD_COLUMNS``, ``write_field_csv``, ``write_anomaly_csv``
- ``spcwarp.io.icq``: ``read_icq``, ``write_icq``
- ``spcwarp.io.images``: ``SIDECAR_FORMAT``, ``SIDECAR_VERSION``, ``IMAGE_EXTENSIONS``, ``TRUTH_LAYERS``, ``SensorModel``, ``ImageMeta``, ``is_plain_name``, ``sidecar_path``, ``truth_path``, ``write_image``, ``read_meta``, ``read_image``, ``read_image_raw``, ``read_truth``, ``read_campaign``, ``CAMPAIGN_MANIFEST_NAME``, ``CAMPAIGN_FORMAT``, ``sidecar_files``, ``rewrite_sidecar``, ``read_true_geometry``, ``read_campaign_manifest``, ``read_campaign_rotation``, ``read_true_rotation``
- ``spcwarp.io.jsonfile``: ``write_json``, ``read_json_object``
- ``spcwarp.io.lmapfile``: ``lmap_header``, ``write_lmap``, ``read_lmap``
- ``spcwarp.io.mesh``: ``MESH_SUFFIXES``, ``is_mesh_path``, ``read_mesh``, ``write_mesh``
- ``spcwarp.io.shadr``: ``MAX_TABLE_DEGREE``, ``TABLE_UNITS``, ``MAX_ESCAPE_SPEED``, ``RADIUS_FACTOR``, ``DENSITY_RANGE``, ``TruncatedTableWarning``, ``read_shadr``, ``format_shadr``, ``write_shadr``
- ``spcwarp.io.spc``: ``SPC_LINE_WIDTH``, ``SPC_LABEL_COLUMN``, ``MAP_RECORD``, ``MAP_PIXELS_PER_RECORD``, ``MAP_HEIGHT_RANGE``, ``SPC_KINDS``, ``parse_number``, ``split_fields``, ``format_d``, ``format_lossless``, ``format_fixed``, ``parse_utc``, ``format_utc``, ``map_file_size``, ``SumFile``, ``NomFile``, ``LmkFile``, ``MapFile``, ``PictList``, ``LmrkList``, ``read_spc_file``, ``spc_info``
- ``spcwarp.io.spcconvert``: ``SPC_EPOCH``, ``camera_has_kmatrix``, ``nearest_rotation``, ``utc_to_seconds``, ``seconds_to_utc``, ``spc_to_pixel``, ``pixel_to_spc``, ``sum_to_camera``, ``camera_to_sum``, ``with_pose``, ``sum_to_meta``, ``meta_to_sum``, ``map_to_lmap``, ``lmap_to_map``, ``lmap_to_lmk``
- ``spcwarp.io.spcfolder``: ``SPC_SUBFOLDERS``, ``SPC_SHAPE_NAME``, ``SPC_PICTLIST_NAME``, ``SPC_LMRKLIST_NAME``, ``SpcFolder``, ``read_spc_folder``, ``write_spc_folder``
- ``spcwarp.io.spcreference``: ``sum_project``
- ``spcwarp.io.spice``: ``KERNELS_FORMAT``, ``KERNELS_MARKER``, ``DEFAULT_EPOCH_UTC``, ``SpiceNames``, ``SpiceInstrument``, ``SpiceView``, ``leapseconds_kernel``, ``utc_to_et``, ``spice_pool``, ``metakernel_files``, ``read_spice_geometry``, ``read_dsk_shape``, ``write_dsk``, ``write_campaign_kernels``
- ``spcwarp.io.usd``: ``DEFAULT_RESOLUTION``, ``KMATRIX_ATTR``, ``DISTORTION_ATTRS``, ``PHOTOMETRY_ATTR``, ``ROLE_ATTR``, ``METADATA_KEY``, ``View``, ``Scene``, ``read_scene``, ``SCENE_SUFFIXES``, ``write_scene``, ``with_views``, ``load_usd``
- ``spcwarp.core.spin``: ``Spin``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "CATALOG_NAME": "spcwarp.io.catalog",
    "SCHEMA_VERSION": "spcwarp.io.catalog",
    "APPLICATION_ID": "spcwarp.io.catalog",
    "STEP_STATUSES": "spcwarp.io.catalog",
    "catalog_path": "spcwarp.io.catalog",
    "ImageRecord": "spcwarp.io.catalog",
    "LandmarkRecord": "spcwarp.io.catalog",
    "ObservationTable": "spcwarp.io.catalog",
    "Catalog": "spcwarp.io.catalog",
    "pack_lmaps": "spcwarp.io.catalog",
    "unpack_lmaps": "spcwarp.io.catalog",
    "DATASET_FORMAT": "spcwarp.io.dataset",
    "MANIFEST_NAME": "spcwarp.io.dataset",
    "INDEX_NAME": "spcwarp.io.dataset",
    "STATE_NAME": "spcwarp.io.dataset",
    "STATE_FORMAT": "spcwarp.io.dataset",
    "STAGE_NAME": "spcwarp.io.dataset",
    "write_index": "spcwarp.io.dataset",
    "read_index": "spcwarp.io.dataset",
    "write_manifest": "spcwarp.io.dataset",
    "read_manifest": "spcwarp.io.dataset",
    "write_state": "spcwarp.io.dataset",
    "read_state": "spcwarp.io.dataset",
    "file_sha256": "spcwarp.io.dataset",
    "checksums": "spcwarp.io.dataset",
    "complete_sidecar": "spcwarp.io.dataset",
    "ROW_ORDERS": "spcwarp.io.fits",
    "FITS_DTYPES": "spcwarp.io.fits",
    "FitsHeader": "spcwarp.io.fits",
    "read_fits": "spcwarp.io.fits",
    "write_fits": "spcwarp.io.fits",
    "quaternion_to_matrix": "spcwarp.io.fits",
    "matrix_to_quaternion": "spcwarp.io.fits",
    "dem_transform": "spcwarp.io.geotiff",
    "GeoTiffDEM": "spcwarp.io.geotiff",
    "write_geotiff": "spcwarp.io.geotiff",
    "read_geotiff": "spcwarp.io.geotiff",
    "SURFACE_FORMAT": "spcwarp.io.gravityfiles",
    "SURFACE_COLUMNS": "spcwarp.io.gravityfiles",
    "read_points_csv": "spcwarp.io.gravityfiles",
    "write_surface_csv": "spcwarp.io.gravityfiles",
    "FIELD_COLUMNS": "spcwarp.io.gravityfiles",
    "write_field_csv": "spcwarp.io.gravityfiles",
    "write_anomaly_csv": "spcwarp.io.gravityfiles",
    "read_icq": "spcwarp.io.icq",
    "write_icq": "spcwarp.io.icq",
    "SIDECAR_FORMAT": "spcwarp.io.images",
    "SIDECAR_VERSION": "spcwarp.io.images",
    "IMAGE_EXTENSIONS": "spcwarp.io.images",
    "TRUTH_LAYERS": "spcwarp.io.images",
    "SensorModel": "spcwarp.io.images",
    "ImageMeta": "spcwarp.io.images",
    "is_plain_name": "spcwarp.io.images",
    "sidecar_path": "spcwarp.io.images",
    "truth_path": "spcwarp.io.images",
    "write_image": "spcwarp.io.images",
    "read_meta": "spcwarp.io.images",
    "read_image": "spcwarp.io.images",
    "read_image_raw": "spcwarp.io.images",
    "read_truth": "spcwarp.io.images",
    "read_campaign": "spcwarp.io.images",
    "CAMPAIGN_MANIFEST_NAME": "spcwarp.io.images",
    "CAMPAIGN_FORMAT": "spcwarp.io.images",
    "sidecar_files": "spcwarp.io.images",
    "rewrite_sidecar": "spcwarp.io.images",
    "read_true_geometry": "spcwarp.io.images",
    "read_campaign_manifest": "spcwarp.io.images",
    "read_campaign_rotation": "spcwarp.io.images",
    "read_true_rotation": "spcwarp.io.images",
    "write_json": "spcwarp.io.jsonfile",
    "read_json_object": "spcwarp.io.jsonfile",
    "lmap_header": "spcwarp.io.lmapfile",
    "write_lmap": "spcwarp.io.lmapfile",
    "read_lmap": "spcwarp.io.lmapfile",
    "MESH_SUFFIXES": "spcwarp.io.mesh",
    "is_mesh_path": "spcwarp.io.mesh",
    "read_mesh": "spcwarp.io.mesh",
    "write_mesh": "spcwarp.io.mesh",
    "MAX_TABLE_DEGREE": "spcwarp.io.shadr",
    "TABLE_UNITS": "spcwarp.io.shadr",
    "MAX_ESCAPE_SPEED": "spcwarp.io.shadr",
    "RADIUS_FACTOR": "spcwarp.io.shadr",
    "DENSITY_RANGE": "spcwarp.io.shadr",
    "TruncatedTableWarning": "spcwarp.io.shadr",
    "read_shadr": "spcwarp.io.shadr",
    "format_shadr": "spcwarp.io.shadr",
    "write_shadr": "spcwarp.io.shadr",
    "SPC_LINE_WIDTH": "spcwarp.io.spc",
    "SPC_LABEL_COLUMN": "spcwarp.io.spc",
    "MAP_RECORD": "spcwarp.io.spc",
    "MAP_PIXELS_PER_RECORD": "spcwarp.io.spc",
    "MAP_HEIGHT_RANGE": "spcwarp.io.spc",
    "SPC_KINDS": "spcwarp.io.spc",
    "parse_number": "spcwarp.io.spc",
    "split_fields": "spcwarp.io.spc",
    "format_d": "spcwarp.io.spc",
    "format_lossless": "spcwarp.io.spc",
    "format_fixed": "spcwarp.io.spc",
    "parse_utc": "spcwarp.io.spc",
    "format_utc": "spcwarp.io.spc",
    "map_file_size": "spcwarp.io.spc",
    "SumFile": "spcwarp.io.spc",
    "NomFile": "spcwarp.io.spc",
    "LmkFile": "spcwarp.io.spc",
    "MapFile": "spcwarp.io.spc",
    "PictList": "spcwarp.io.spc",
    "LmrkList": "spcwarp.io.spc",
    "read_spc_file": "spcwarp.io.spc",
    "spc_info": "spcwarp.io.spc",
    "SPC_EPOCH": "spcwarp.io.spcconvert",
    "camera_has_kmatrix": "spcwarp.io.spcconvert",
    "nearest_rotation": "spcwarp.io.spcconvert",
    "utc_to_seconds": "spcwarp.io.spcconvert",
    "seconds_to_utc": "spcwarp.io.spcconvert",
    "spc_to_pixel": "spcwarp.io.spcconvert",
    "pixel_to_spc": "spcwarp.io.spcconvert",
    "sum_to_camera": "spcwarp.io.spcconvert",
    "camera_to_sum": "spcwarp.io.spcconvert",
    "with_pose": "spcwarp.io.spcconvert",
    "sum_to_meta": "spcwarp.io.spcconvert",
    "meta_to_sum": "spcwarp.io.spcconvert",
    "map_to_lmap": "spcwarp.io.spcconvert",
    "lmap_to_map": "spcwarp.io.spcconvert",
    "lmap_to_lmk": "spcwarp.io.spcconvert",
    "SPC_SUBFOLDERS": "spcwarp.io.spcfolder",
    "SPC_SHAPE_NAME": "spcwarp.io.spcfolder",
    "SPC_PICTLIST_NAME": "spcwarp.io.spcfolder",
    "SPC_LMRKLIST_NAME": "spcwarp.io.spcfolder",
    "SpcFolder": "spcwarp.io.spcfolder",
    "read_spc_folder": "spcwarp.io.spcfolder",
    "write_spc_folder": "spcwarp.io.spcfolder",
    "sum_project": "spcwarp.io.spcreference",
    "KERNELS_FORMAT": "spcwarp.io.spice",
    "KERNELS_MARKER": "spcwarp.io.spice",
    "DEFAULT_EPOCH_UTC": "spcwarp.io.spice",
    "SpiceNames": "spcwarp.io.spice",
    "SpiceInstrument": "spcwarp.io.spice",
    "SpiceView": "spcwarp.io.spice",
    "leapseconds_kernel": "spcwarp.io.spice",
    "utc_to_et": "spcwarp.io.spice",
    "spice_pool": "spcwarp.io.spice",
    "metakernel_files": "spcwarp.io.spice",
    "read_spice_geometry": "spcwarp.io.spice",
    "read_dsk_shape": "spcwarp.io.spice",
    "write_dsk": "spcwarp.io.spice",
    "write_campaign_kernels": "spcwarp.io.spice",
    "DEFAULT_RESOLUTION": "spcwarp.io.usd",
    "KMATRIX_ATTR": "spcwarp.io.usd",
    "DISTORTION_ATTRS": "spcwarp.io.usd",
    "PHOTOMETRY_ATTR": "spcwarp.io.usd",
    "ROLE_ATTR": "spcwarp.io.usd",
    "METADATA_KEY": "spcwarp.io.usd",
    "View": "spcwarp.io.usd",
    "Scene": "spcwarp.io.usd",
    "read_scene": "spcwarp.io.usd",
    "SCENE_SUFFIXES": "spcwarp.io.usd",
    "write_scene": "spcwarp.io.usd",
    "with_views": "spcwarp.io.usd",
    "load_usd": "spcwarp.io.usd",
    "Spin": "spcwarp.core.spin",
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
