"""Gravity: ICQ cell model (Eq. 15-17), the exact polyhedron, surface products, spherical harmonics and the Bouguer map.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``cells``: ``G``, ``GravitySettings``, ``GravityCellModel``, ``GravityField``, ``SurfaceGravity``, ``gravity_field``, ``rotational_potential``, ``centrifugal_acceleration``, ``spin_vector``, ``surface_gravity``, ``bilinear_triangulation``, ``surface_summary``, ``write_surface_products``
- ``harmonics``: ``MAX_DEGREE``, ``MAX_TABLE_DEGREE``, ``MGAL``, ``AnomalyMap``, ``HarmonicField``, ``TruncatedTableWarning``, ``anomaly_figure``, ``bouguer_anomaly``, ``evaluate_field``, ``format_shadr``, ``homogeneous_field``, ``max_model_degree``, ``mesh_coefficients``, ``mesh_volume``, ``normalisation``, ``packed_index``, ``radial_gravity``, ``read_shadr``, ``sphere_grid``, ``triangle_rule``, ``write_anomaly_csv``, ``write_shadr``
- ``polyhedron``: ``PolyhedronField``, ``polyhedron_field``, ``face_integrals``, ``polyhedron_volume``, ``prism_potential``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "G": "cells",
    "GravitySettings": "cells",
    "GravityCellModel": "cells",
    "GravityField": "cells",
    "SurfaceGravity": "cells",
    "gravity_field": "cells",
    "rotational_potential": "cells",
    "centrifugal_acceleration": "cells",
    "spin_vector": "cells",
    "surface_gravity": "cells",
    "bilinear_triangulation": "cells",
    "surface_summary": "cells",
    "write_surface_products": "cells",
    "MAX_DEGREE": "harmonics",
    "MAX_TABLE_DEGREE": "harmonics",
    "MGAL": "harmonics",
    "AnomalyMap": "harmonics",
    "HarmonicField": "harmonics",
    "TruncatedTableWarning": "harmonics",
    "anomaly_figure": "harmonics",
    "bouguer_anomaly": "harmonics",
    "evaluate_field": "harmonics",
    "format_shadr": "harmonics",
    "homogeneous_field": "harmonics",
    "max_model_degree": "harmonics",
    "mesh_coefficients": "harmonics",
    "mesh_volume": "harmonics",
    "normalisation": "harmonics",
    "packed_index": "harmonics",
    "radial_gravity": "harmonics",
    "read_shadr": "harmonics",
    "sphere_grid": "harmonics",
    "triangle_rule": "harmonics",
    "write_anomaly_csv": "harmonics",
    "write_shadr": "harmonics",
    "PolyhedronField": "polyhedron",
    "polyhedron_field": "polyhedron",
    "face_integrals": "polyhedron",
    "polyhedron_volume": "polyhedron",
    "prism_potential": "polyhedron",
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
