"""Core types shared by every stage: errors, safe outputs, Warp runtime, settings validation, the camera model (Eq. 1), photometric models, the triangle mesh, and the data types the readers of spcwarp.io return (ICQ shape model, L-map, harmonic field).

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.core.atomic``: ``TEMP_TAG``, ``PARTIAL_TAG``, ``LOCK_TAG``, ``is_temporary``, ``remove_stray_temporaries``, ``atomic_path``, ``write_text``, ``read_marker``, ``check_output``, ``OutputLock``, ``output_file``, ``output_directory``, ``replace_directory``, ``check_partial_folder``, ``check_not_interrupted``, ``install_signal_handlers``
- ``spcwarp.core.camera``: ``NEWTON_MAX_ITERATIONS``, ``NEWTON_TOLERANCE_PX``, ``_INVERTIBLE``, ``Distortion``, ``Camera``, ``camera_view_records``, ``project_points``, ``pixel_rays``
- ``spcwarp.core.errors``: ``SpcwarpError``, ``InputFileError``, ``FieldError``, ``OutputError``, ``Interrupted``
- ``spcwarp.core.harmonicfield``: ``MGAL``, ``normalisation``, ``HarmonicField``
- ``spcwarp.core.jsonsafe``: ``sanitize``, ``dumps``
- ``spcwarp.core.lmaptype``: ``LMap``
- ``spcwarp.core.mesh``: ``area_weighted_normals``, ``MeshBVH``, ``TriangleMesh``
- ``spcwarp.core.photometry``: ``MODELS``, ``model_id``, ``reflectance``
- ``spcwarp.core.runtime``: ``init``, ``devices``, ``resolve_device``, ``device_description``
- ``spcwarp.core.shapemodel``: ``UNITS``, ``unit_scale``, ``label``, ``cube_points_int``, ``cube_points``, ``distinct_index``, ``quad_labels``, ``ShapeModel``, ``icq_directions``, ``DEFAULT_SEAM_RTOL``, ``SeamReport``, ``seam_report``
- ``spcwarp.core.spin``: ``Spin``
- ``spcwarp.core.validate``: ``bounded``, ``describe_range``, ``check_value``, ``check_bounds``, ``field_info``, ``add_option``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "TEMP_TAG": "spcwarp.core.atomic",
    "PARTIAL_TAG": "spcwarp.core.atomic",
    "LOCK_TAG": "spcwarp.core.atomic",
    "is_temporary": "spcwarp.core.atomic",
    "remove_stray_temporaries": "spcwarp.core.atomic",
    "atomic_path": "spcwarp.core.atomic",
    "write_text": "spcwarp.core.atomic",
    "read_marker": "spcwarp.core.atomic",
    "check_output": "spcwarp.core.atomic",
    "OutputLock": "spcwarp.core.atomic",
    "output_file": "spcwarp.core.atomic",
    "output_directory": "spcwarp.core.atomic",
    "replace_directory": "spcwarp.core.atomic",
    "check_partial_folder": "spcwarp.core.atomic",
    "check_not_interrupted": "spcwarp.core.atomic",
    "install_signal_handlers": "spcwarp.core.atomic",
    "NEWTON_MAX_ITERATIONS": "spcwarp.core.camera",
    "NEWTON_TOLERANCE_PX": "spcwarp.core.camera",
    "_INVERTIBLE": "spcwarp.core.camera",
    "Distortion": "spcwarp.core.camera",
    "Camera": "spcwarp.core.camera",
    "camera_view_records": "spcwarp.core.camera",
    "project_points": "spcwarp.core.camera",
    "pixel_rays": "spcwarp.core.camera",
    "SpcwarpError": "spcwarp.core.errors",
    "InputFileError": "spcwarp.core.errors",
    "FieldError": "spcwarp.core.errors",
    "OutputError": "spcwarp.core.errors",
    "Interrupted": "spcwarp.core.errors",
    "MGAL": "spcwarp.core.harmonicfield",
    "normalisation": "spcwarp.core.harmonicfield",
    "HarmonicField": "spcwarp.core.harmonicfield",
    "sanitize": "spcwarp.core.jsonsafe",
    "dumps": "spcwarp.core.jsonsafe",
    "LMap": "spcwarp.core.lmaptype",
    "area_weighted_normals": "spcwarp.core.mesh",
    "MeshBVH": "spcwarp.core.mesh",
    "TriangleMesh": "spcwarp.core.mesh",
    "MODELS": "spcwarp.core.photometry",
    "model_id": "spcwarp.core.photometry",
    "reflectance": "spcwarp.core.photometry",
    "init": "spcwarp.core.runtime",
    "devices": "spcwarp.core.runtime",
    "resolve_device": "spcwarp.core.runtime",
    "device_description": "spcwarp.core.runtime",
    "UNITS": "spcwarp.core.shapemodel",
    "unit_scale": "spcwarp.core.shapemodel",
    "label": "spcwarp.core.shapemodel",
    "cube_points_int": "spcwarp.core.shapemodel",
    "cube_points": "spcwarp.core.shapemodel",
    "distinct_index": "spcwarp.core.shapemodel",
    "quad_labels": "spcwarp.core.shapemodel",
    "ShapeModel": "spcwarp.core.shapemodel",
    "icq_directions": "spcwarp.core.shapemodel",
    "DEFAULT_SEAM_RTOL": "spcwarp.core.shapemodel",
    "SeamReport": "spcwarp.core.shapemodel",
    "seam_report": "spcwarp.core.shapemodel",
    "Spin": "spcwarp.core.spin",
    "bounded": "spcwarp.core.validate",
    "describe_range": "spcwarp.core.validate",
    "check_value": "spcwarp.core.validate",
    "check_bounds": "spcwarp.core.validate",
    "field_info": "spcwarp.core.validate",
    "add_option": "spcwarp.core.validate",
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
