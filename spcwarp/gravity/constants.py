"""Constants of the gravity stage, in one place so that every gravity module can import them without cycles.

Examples
--------
>>> from spcwarp.gravity.constants import FAR_FIELD_DEGREE, G
>>> G, FAR_FIELD_DEGREE
(6.6743e-11, 6)
"""

from __future__ import annotations

G = 6.67430e-11
"""Newtonian constant of gravitation, m^3 kg^-1 s^-2 (CODATA 2018)."""

FAR_FIELD_DEGREE = 6
"""Degree of the exterior harmonic series that replaces the direct sums far from the body."""

FAR_FIELD_RADII = 32.0
"""The series replaces the direct sums beyond this many Brillouin radii (largest corner distance from
the body centre): there its truncation error, about (1 / 32)^7 of the degree-7 terms, is below 1e-10,
while the direct sums' rounding error is still ~1e-10 (float64 polyhedron) and ~3e-8 (float32 cells)."""

SURFACE_TOLERANCE = 1e-9
"""A point closer than this fraction of the Brillouin radius to a face's plane, inside the face, is on it."""
