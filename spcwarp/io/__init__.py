"""Every file format spcwarp reads or writes, and nothing else: ICQ and triangle meshes, USD scenes, images with their JSON sidecars and truth layers, L-map files, SHADR gravity tables, gravity product tables and JSON summaries.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.io.catalog``: ``CATALOG_NAME``, ``FORMAT_NAME``, ``SCHEMA_VERSION``, ``APPLICATION_ID``, ``STEP_STATUSES``, ``catalog_path``, ``ImageRecord``, ``LandmarkRecord``, ``ObservationTable``, ``Catalog``
- ``spcwarp.io.gravityfiles``: ``SURFACE_FORMAT``, ``SURFACE_COLUMNS``, ``read_points_csv``, ``write_surface_csv``, ``write_anomaly_csv``
- ``spcwarp.io.icq``: ``read_icq``, ``write_icq``
- ``spcwarp.io.images``: ``SIDECAR_FORMAT``, ``SIDECAR_VERSION``, ``IMAGE_EXTENSIONS``, ``TRUTH_LAYERS``, ``SensorModel``, ``ImageMeta``, ``is_plain_name``, ``sidecar_path``, ``truth_path``, ``write_image``, ``read_meta``, ``read_image``, ``read_image_raw``, ``read_truth``, ``read_campaign``, ``CAMPAIGN_MANIFEST_NAME``, ``CAMPAIGN_FORMAT``, ``sidecar_files``, ``rewrite_sidecar``, ``read_true_geometry``, ``read_campaign_manifest``, ``read_campaign_rotation``, ``read_true_rotation``
- ``spcwarp.io.jsonfile``: ``write_json``, ``read_json_object``
- ``spcwarp.io.lmapfile``: ``FORMAT_VERSION``, ``lmap_header``, ``write_lmap``, ``read_lmap``
- ``spcwarp.io.mesh``: ``MESH_SUFFIXES``, ``is_mesh_path``, ``read_mesh``, ``write_mesh``
- ``spcwarp.io.shadr``: ``MAX_TABLE_DEGREE``, ``TruncatedTableWarning``, ``read_shadr``, ``format_shadr``, ``write_shadr``
- ``spcwarp.io.usd``: ``DEFAULT_RESOLUTION``, ``PHOTOMETRY_ATTR``, ``ROLE_ATTR``, ``METADATA_KEY``, ``View``, ``Scene``, ``read_scene``, ``SCENE_SUFFIXES``, ``write_scene``, ``with_views``, ``load_usd``
- ``spcwarp.core.spin``: ``Spin``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "CATALOG_NAME": "spcwarp.io.catalog",
    "FORMAT_NAME": "spcwarp.io.catalog",
    "SCHEMA_VERSION": "spcwarp.io.catalog",
    "APPLICATION_ID": "spcwarp.io.catalog",
    "STEP_STATUSES": "spcwarp.io.catalog",
    "catalog_path": "spcwarp.io.catalog",
    "ImageRecord": "spcwarp.io.catalog",
    "LandmarkRecord": "spcwarp.io.catalog",
    "ObservationTable": "spcwarp.io.catalog",
    "Catalog": "spcwarp.io.catalog",
    "SURFACE_FORMAT": "spcwarp.io.gravityfiles",
    "SURFACE_COLUMNS": "spcwarp.io.gravityfiles",
    "read_points_csv": "spcwarp.io.gravityfiles",
    "write_surface_csv": "spcwarp.io.gravityfiles",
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
    "FORMAT_VERSION": "spcwarp.io.lmapfile",
    "lmap_header": "spcwarp.io.lmapfile",
    "write_lmap": "spcwarp.io.lmapfile",
    "read_lmap": "spcwarp.io.lmapfile",
    "MESH_SUFFIXES": "spcwarp.io.mesh",
    "is_mesh_path": "spcwarp.io.mesh",
    "read_mesh": "spcwarp.io.mesh",
    "write_mesh": "spcwarp.io.mesh",
    "MAX_TABLE_DEGREE": "spcwarp.io.shadr",
    "TruncatedTableWarning": "spcwarp.io.shadr",
    "read_shadr": "spcwarp.io.shadr",
    "format_shadr": "spcwarp.io.shadr",
    "write_shadr": "spcwarp.io.shadr",
    "DEFAULT_RESOLUTION": "spcwarp.io.usd",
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
