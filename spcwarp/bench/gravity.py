"""Benchmarks of the gravity stage: cell-point pairs per second of the ICQ cell sum, and the surface product.

Cases:

- ``gravity.field``: potential + acceleration at field points 1.5-4 radii from a lumpy body (no
  subdivision: the pure cell-sum rate), q = 64, 128, 256, 512 (quick: 16). Work = points x cells.
  On CUDA 4096 points at every q; on the CPU (one Warp launch per core, cells split between them) the
  point count is scaled down with q to keep each case near 2 s (recorded in ``sizes``). Baseline measured in the same
  run: the float64 numpy reference of the same cell formula (:func:`spcwarp.gravity.reference.gravity_field_reference`)
  on a subset of the points. A second record, ``gravity.polyhedron_numpy``, times the float64 numpy
  Werner-Scheeres polyhedron (:func:`spcwarp.gravity.polyhedron.polyhedron_field`) of the triangulated model (two
  triangles per cell), as face-point pairs per second, at q <= 128 (its per-pair rate does not depend on q). Both records carry, for comparison, the published
  throughput of the fastest open polyhedral-gravity library as published (about 1.6e8 face-point
  pairs/s on 64 CPU threads, 5e9-7.5e9 on a consumer GPU in float32); those are not measured here.
- ``gravity.surface``: :func:`spcwarp.gravity.cells.surface_gravity` (potential, acceleration, slope at all
  6 q^2 + 2 vertices, on the surface, so every point subdivides its neighbouring cells to ``max_depth``)
  at q = 512 on CUDA, q = 32 on the CPU (q = 512 would take hours on one CPU thread), quick: q = 16.
  Work = vertices x cells.
"""

from __future__ import annotations

import numpy as np

from spcwarp.bench.runner import record, time_call
from spcwarp.core.shapemodel import ShapeModel, icq_directions
from spcwarp.gravity.cells import GravityCellModel, gravity_field, surface_gravity
from spcwarp.gravity.polyhedron import polyhedron_field
from spcwarp.gravity.reference import gravity_field_reference

SIZES = (64, 128, 256, 512)
QUICK_SIZES = (16,)
RHO = 2000.0
POLYHEDRON_MAX_Q = 128
"""The numpy polyhedron baseline runs at q <= this (its rate per pair does not depend on q)."""

PUBLISHED = {
    "published_reference": "fastest open polyhedral-gravity library, published figures (not measured here)",
    "published_cpu_pairs_per_s": 1.6e8,
    "published_cpu_threads": 64,
    "published_gpu_float32_pairs_per_s": [5.0e9, 7.5e9],
    "published_gpu": "consumer GPU, float32",
}


def _body(q: int) -> ShapeModel:
    """A deterministic lumpy body (not symmetric), metres, about 300 x 200 x 150 m."""
    m = ShapeModel.ellipsoid(q, 300.0, 200.0, 150.0)
    d = icq_directions(q)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    bump = 0.12 * np.sin(3 * x + 1) * np.cos(2 * y - 0.4) + 0.05 * np.sin(5 * z + 0.3) * (1 + x * y)
    r = np.linalg.norm(m.vectors, axis=-1) * (1 + bump)
    return ShapeModel(d * r[..., None], "m")


def _field_points(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * rng.uniform(1.5 * 350.0, 4 * 350.0, size=(n, 1))


def _n_points(device: str, cells: int) -> int:
    import warp as wp

    if wp.get_device(device).is_cuda:
        return 4096
    return int(np.clip(4.0e7 / cells, 16, 1024))


def _threads(device: str) -> int | None:
    """Concurrent CPU launches :func:`spcwarp.gravity.cells.gravity_field` uses (None on CUDA)."""
    import os

    import warp as wp

    return None if wp.get_device(device).is_cuda else (os.cpu_count() or 1)


def _field_records(device: str, q: int, first: bool) -> list[dict]:
    shape = _body(q)
    cells = GravityCellModel.from_shape(shape)
    n = _n_points(device, cells.n)
    pts = _field_points(n)
    cells.view(device)  # upload outside the timing

    def run():
        return gravity_field(cells, pts, density=RHO, device=device)

    big = cells.n * n > 2e7
    t = time_call(run, device, repeats=2 if big else 5, warmup=1 if (first or not big) else 0)
    n_ref = int(np.clip(1.0e6 / cells.n, 1, 64))
    tref = time_call(
        lambda: gravity_field_reference(cells, pts[:n_ref], density=RHO), "cpu", repeats=2, warmup=0
    )
    got = run()
    ref = gravity_field_reference(cells, pts[:n_ref], density=RHO)
    rel = float(np.max(np.abs(got.potential[:n_ref] - ref.potential) / np.abs(ref.potential)))
    pairs = n * cells.n
    recs = [
        record(
            "gravity.field",
            device,
            sizes={"q": q, "cells": cells.n, "points": n},
            timing=t,
            work=pairs,
            unit="cell-point pairs/s",
            baseline=f"numpy float64 reference of the same cell formula (cpu, {n_ref} points)",
            baseline_throughput=n_ref * cells.n / tref.seconds,
            extra={
                "baseline_time_s": tref.seconds,
                "potential_max_rel_diff_to_baseline": rel,
                "precision": "float32 terms, float64 sums",
                "cpu_threads": _threads(device),
                **PUBLISHED,
            },
        )
    ]
    if q > POLYHEDRON_MAX_Q:
        return recs
    # numpy polyhedron of the same (triangulated) model, face-point pairs
    verts, _ = shape.distinct_vertices()
    tris = shape.triangles()
    n_poly = int(np.clip(1.0e6 / len(tris), 1, 64))
    tp = time_call(
        lambda: polyhedron_field(verts, tris, pts[:n_poly], density=RHO), "cpu", repeats=2, warmup=0
    )
    recs.append(
        record(
            "gravity.polyhedron_numpy",
            "cpu",
            sizes={"q": q, "triangles": len(tris), "points": n_poly},
            timing=tp,
            work=n_poly * len(tris),
            unit="face-point pairs/s",
            extra={"note": "float64 numpy Werner-Scheeres oracle, one CPU thread", **PUBLISHED},
        )
    )
    return recs


def _surface_record(device: str, q: int) -> dict:
    shape = _body(q)
    cells = GravityCellModel.from_shape(shape)
    cells.view(device)
    w = np.array([0.0, 0.0, 2 * np.pi / (12.1 * 3600.0)])

    last = {}

    def run():
        last["result"] = surface_gravity(shape, density=RHO, spin=w, device=device, cells=cells)

    t = time_call(run, device, repeats=1 if q >= 256 else 2, warmup=0)
    s = last["result"]  # the timed call's own result: at q = 512 one call is minutes of work
    pairs = shape.n_vertices * cells.n
    return record(
        "gravity.surface",
        device,
        sizes={"q": q, "vertices": shape.n_vertices, "cells": cells.n},
        timing=t,
        work=pairs,
        unit="vertex-cell pairs/s",
        extra={
            "vertices_per_s": shape.n_vertices / t.seconds,
            "cpu_threads": _threads(device),
            "slope_deg_max": float(s.slope.max()),
            "note": "points on the surface: neighbouring cells subdivided to max_depth (default settings)",
        },
    )


def run(device: str, *, quick: bool) -> list[dict]:
    """All gravity records on ``device`` (quick: q = 16 only)."""
    import warp as wp

    recs: list[dict] = []
    for k, q in enumerate(QUICK_SIZES if quick else SIZES):
        recs.extend(_field_records(device, q, first=k == 0))
    if quick:
        q_surf = 16
    else:
        q_surf = 512 if wp.get_device(device).is_cuda else 32
    recs.append(_surface_record(device, q_surf))
    return recs
