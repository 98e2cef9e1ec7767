"""Shape models: the ICQ grid (labels, seams, normals, densify), mesh import by ray casting, exact ICQ recovery, and physical properties (Eq. 13-14).

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``icq``: ``UNITS``, ``unit_scale``, ``label``, ``cube_points_int``, ``cube_points``, ``distinct_index``, ``quad_labels``, ``ShapeModel``, ``icq_directions``, ``DEFAULT_SEAM_RTOL``, ``SeamReport``, ``seam_report``, ``read_icq``, ``write_icq``, ``grid_neighbours``, ``vertex_normals``, ``densify``, ``MESH_SUFFIXES``, ``is_mesh_path``, ``read_mesh``, ``check_closed``, ``write_mesh``, ``ImportReport``, ``MAX_Q``, ``ImportSettings``, ``import_mesh``, ``recover_icq``
- ``properties``: ``Properties``, ``properties_from_sums``, ``triangle_sums``, ``mesh_properties``, ``property_sums``, ``cell_geometry``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "UNITS": "icq",
    "unit_scale": "icq",
    "label": "icq",
    "cube_points_int": "icq",
    "cube_points": "icq",
    "distinct_index": "icq",
    "quad_labels": "icq",
    "ShapeModel": "icq",
    "icq_directions": "icq",
    "DEFAULT_SEAM_RTOL": "icq",
    "SeamReport": "icq",
    "seam_report": "icq",
    "read_icq": "icq",
    "write_icq": "icq",
    "grid_neighbours": "icq",
    "vertex_normals": "icq",
    "densify": "icq",
    "MESH_SUFFIXES": "icq",
    "is_mesh_path": "icq",
    "read_mesh": "icq",
    "check_closed": "icq",
    "write_mesh": "icq",
    "ImportReport": "icq",
    "MAX_Q": "icq",
    "ImportSettings": "icq",
    "import_mesh": "icq",
    "recover_icq": "icq",
    "Properties": "properties",
    "properties_from_sums": "properties",
    "triangle_sums": "properties",
    "mesh_properties": "properties",
    "property_sums": "properties",
    "cell_geometry": "properties",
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
