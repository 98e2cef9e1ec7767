"""Shape models: algorithms on the ICQ grid (normals, densify, grid neighbours), mesh import by ray casting, exact ICQ recovery, and physical properties (Eq. 13-14); the model type is spcwarp.core.shapemodel, its files spcwarp.io.icq and spcwarp.io.mesh.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.shape.icq``: ``grid_neighbours``, ``vertex_normals``, ``densify``, ``check_closed``, ``ImportReport``, ``MAX_Q``, ``ImportSettings``, ``import_mesh``, ``recover_icq``
- ``spcwarp.shape.properties``: ``Properties``, ``properties_from_sums``, ``triangle_sums``, ``mesh_properties``, ``property_sums``, ``cell_geometry``
- ``spcwarp.core.shapemodel``: ``UNITS``, ``unit_scale``, ``label``, ``cube_points_int``, ``cube_points``, ``distinct_index``, ``quad_labels``, ``ShapeModel``, ``icq_directions``, ``DEFAULT_SEAM_RTOL``, ``SeamReport``, ``seam_report``
- ``spcwarp.io.icq``: ``read_icq``, ``write_icq``
- ``spcwarp.io.mesh``: ``MESH_SUFFIXES``, ``is_mesh_path``, ``read_mesh``, ``write_mesh``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "grid_neighbours": "spcwarp.shape.icq",
    "vertex_normals": "spcwarp.shape.icq",
    "densify": "spcwarp.shape.icq",
    "check_closed": "spcwarp.shape.icq",
    "ImportReport": "spcwarp.shape.icq",
    "MAX_Q": "spcwarp.shape.icq",
    "ImportSettings": "spcwarp.shape.icq",
    "import_mesh": "spcwarp.shape.icq",
    "recover_icq": "spcwarp.shape.icq",
    "Properties": "spcwarp.shape.properties",
    "properties_from_sums": "spcwarp.shape.properties",
    "triangle_sums": "spcwarp.shape.properties",
    "mesh_properties": "spcwarp.shape.properties",
    "property_sums": "spcwarp.shape.properties",
    "cell_geometry": "spcwarp.shape.properties",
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
    "read_icq": "spcwarp.io.icq",
    "write_icq": "spcwarp.io.icq",
    "MESH_SUFFIXES": "spcwarp.io.mesh",
    "is_mesh_path": "spcwarp.io.mesh",
    "read_mesh": "spcwarp.io.mesh",
    "write_mesh": "spcwarp.io.mesh",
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
