"""Core types shared by every stage: errors, safe outputs, Warp runtime, settings validation, the camera model (Eq. 1), photometric models, and the triangle mesh.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``atomic``: ``TEMP_TAG``, ``PARTIAL_TAG``, ``LOCK_TAG``, ``is_temporary``, ``remove_stray_temporaries``, ``atomic_path``, ``write_text``, ``read_marker``, ``check_output``, ``OutputLock``, ``output_file``, ``output_directory``, ``replace_directory``, ``check_not_interrupted``, ``install_signal_handlers``
- ``camera``: ``Camera``, ``project_points``, ``pixel_rays``
- ``errors``: ``SpcwarpError``, ``InputFileError``, ``FieldError``, ``OutputError``, ``Interrupted``
- ``jsonsafe``: ``sanitize``, ``dumps``
- ``mesh``: ``area_weighted_normals``, ``MeshBVH``, ``TriangleMesh``
- ``photometry``: ``MODELS``, ``model_id``, ``reflectance``
- ``runtime``: ``init``, ``devices``, ``resolve_device``, ``device_description``
- ``validate``: ``bounded``, ``describe_range``, ``check_value``, ``check_bounds``, ``field_info``, ``add_option``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "TEMP_TAG": "atomic",
    "PARTIAL_TAG": "atomic",
    "LOCK_TAG": "atomic",
    "is_temporary": "atomic",
    "remove_stray_temporaries": "atomic",
    "atomic_path": "atomic",
    "write_text": "atomic",
    "read_marker": "atomic",
    "check_output": "atomic",
    "OutputLock": "atomic",
    "output_file": "atomic",
    "output_directory": "atomic",
    "replace_directory": "atomic",
    "check_not_interrupted": "atomic",
    "install_signal_handlers": "atomic",
    "Camera": "camera",
    "project_points": "camera",
    "pixel_rays": "camera",
    "SpcwarpError": "errors",
    "InputFileError": "errors",
    "FieldError": "errors",
    "OutputError": "errors",
    "Interrupted": "errors",
    "sanitize": "jsonsafe",
    "dumps": "jsonsafe",
    "area_weighted_normals": "mesh",
    "MeshBVH": "mesh",
    "TriangleMesh": "mesh",
    "MODELS": "photometry",
    "model_id": "photometry",
    "reflectance": "photometry",
    "init": "runtime",
    "devices": "runtime",
    "resolve_device": "runtime",
    "device_description": "runtime",
    "bounded": "validate",
    "describe_range": "validate",
    "check_value": "validate",
    "check_bounds": "validate",
    "field_info": "validate",
    "add_option": "validate",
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
