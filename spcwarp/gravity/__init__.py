"""Gravity: ICQ cell model (Eq. 15-17), the exact polyhedron (float64 Warp kernel), far-field series, surface products, spherical harmonics and the Bouguer map; the field type is spcwarp.core.harmonicfield, SHADR tables and product tables are in spcwarp.io, figures in spcwarp.viz. Precision per path, inside points and units: docs/gravity.md.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.gravity.cells``: ``GravitySettings``, ``GravityCellModel``, ``GravityField``, ``SurfaceGravity``, ``gravity_field``, ``rotational_potential``, ``centrifugal_acceleration``, ``spin_vector``, ``surface_gravity``, ``bilinear_triangulation``, ``surface_lonlat``, ``surface_summary``
- ``spcwarp.gravity.constants``: ``FAR_FIELD_DEGREE``, ``FAR_FIELD_RADII``, ``SURFACE_TOLERANCE``, ``G``
- ``spcwarp.gravity.farfield``: ``FarFieldSeries``, ``cell_series``, ``evaluate_series``, ``polyhedron_series``
- ``spcwarp.gravity.harmonics``: ``MAX_DEGREE``, ``AnomalyMap``, ``bouguer_anomaly``, ``evaluate_field``, ``homogeneous_field``, ``max_model_degree``, ``mesh_coefficients``, ``mesh_volume``, ``packed_index``, ``radial_gravity``, ``sphere_grid``, ``triangle_rule``
- ``spcwarp.gravity.polyhedron``: ``PolyhedronField``, ``PolyhedronModel``, ``polyhedron_field``, ``face_geometry``, ``face_integrals``, ``polyhedron_volume``, ``prism_potential``
- ``spcwarp.core.harmonicfield``: ``MGAL``, ``HarmonicField``, ``normalisation``
- ``spcwarp.io.shadr``: ``MAX_TABLE_DEGREE``, ``TruncatedTableWarning``, ``read_shadr``, ``format_shadr``, ``write_shadr``, ``TABLE_UNITS``
- ``spcwarp.io.gravityfiles``: ``write_anomaly_csv``, ``write_field_csv``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "GravitySettings": "spcwarp.gravity.cells",
    "GravityCellModel": "spcwarp.gravity.cells",
    "GravityField": "spcwarp.gravity.cells",
    "SurfaceGravity": "spcwarp.gravity.cells",
    "gravity_field": "spcwarp.gravity.cells",
    "rotational_potential": "spcwarp.gravity.cells",
    "centrifugal_acceleration": "spcwarp.gravity.cells",
    "spin_vector": "spcwarp.gravity.cells",
    "surface_gravity": "spcwarp.gravity.cells",
    "bilinear_triangulation": "spcwarp.gravity.cells",
    "surface_lonlat": "spcwarp.gravity.cells",
    "surface_summary": "spcwarp.gravity.cells",
    "FAR_FIELD_DEGREE": "spcwarp.gravity.constants",
    "FAR_FIELD_RADII": "spcwarp.gravity.constants",
    "SURFACE_TOLERANCE": "spcwarp.gravity.constants",
    "FarFieldSeries": "spcwarp.gravity.farfield",
    "cell_series": "spcwarp.gravity.farfield",
    "evaluate_series": "spcwarp.gravity.farfield",
    "polyhedron_series": "spcwarp.gravity.farfield",
    "MAX_DEGREE": "spcwarp.gravity.harmonics",
    "AnomalyMap": "spcwarp.gravity.harmonics",
    "bouguer_anomaly": "spcwarp.gravity.harmonics",
    "evaluate_field": "spcwarp.gravity.harmonics",
    "homogeneous_field": "spcwarp.gravity.harmonics",
    "max_model_degree": "spcwarp.gravity.harmonics",
    "mesh_coefficients": "spcwarp.gravity.harmonics",
    "mesh_volume": "spcwarp.gravity.harmonics",
    "packed_index": "spcwarp.gravity.harmonics",
    "radial_gravity": "spcwarp.gravity.harmonics",
    "sphere_grid": "spcwarp.gravity.harmonics",
    "triangle_rule": "spcwarp.gravity.harmonics",
    "PolyhedronField": "spcwarp.gravity.polyhedron",
    "PolyhedronModel": "spcwarp.gravity.polyhedron",
    "polyhedron_field": "spcwarp.gravity.polyhedron",
    "face_geometry": "spcwarp.gravity.polyhedron",
    "face_integrals": "spcwarp.gravity.polyhedron",
    "polyhedron_volume": "spcwarp.gravity.polyhedron",
    "prism_potential": "spcwarp.gravity.polyhedron",
    "MGAL": "spcwarp.core.harmonicfield",
    "HarmonicField": "spcwarp.core.harmonicfield",
    "normalisation": "spcwarp.core.harmonicfield",
    "MAX_TABLE_DEGREE": "spcwarp.io.shadr",
    "TruncatedTableWarning": "spcwarp.io.shadr",
    "read_shadr": "spcwarp.io.shadr",
    "format_shadr": "spcwarp.io.shadr",
    "write_shadr": "spcwarp.io.shadr",
    "write_anomaly_csv": "spcwarp.io.gravityfiles",
    "write_field_csv": "spcwarp.io.gravityfiles",
    "TABLE_UNITS": "spcwarp.io.shadr",
    "G": "spcwarp.gravity.constants",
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
