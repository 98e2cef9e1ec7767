"""Benchmarks of the gravity stage: cell-point pairs per second of the ICQ cell sum, and the surface product.

Cases:

- ``gravity.field``: potential + acceleration at field points 1.5-4 radii from a lumpy body (no
  subdivision: the pure cell-sum rate), q = 64, 128, 256, 512 (quick: 16). Work = points x cells.
  On CUDA 4096 points at every q; on the CPU (one Warp launch per core, cells split between them) the
  point count is scaled down with q to keep each case near 2 s (recorded in ``sizes``). Baseline measured in the same
  run: the float64 numpy reference of the same cell formula (:func:`spcwarp.gravity.reference.gravity_field_reference`)
  on a subset of the points. A second record, ``gravity.polyhedron_numpy``, times the float64 numpy
  Werner-Scheeres polyhedron (:func:`spcwarp.gravity.reference.polyhedron_field_reference`) of the triangulated model (two
  triangles per cell), as face-point pairs per second, at q <= 128 (its per-pair rate does not depend on q). Both records carry, for comparison, the published
  throughput of the fastest open polyhedral-gravity library as published (about 1.6e8 face-point
  pairs/s on 64 CPU threads, 5e9-7.5e9 on a consumer GPU in float32); those are not measured here.
- ``gravity.polyhedron``: the exact polyhedron Warp kernel (:class:`spcwarp.gravity.polyhedron.PolyhedronModel`,
  float64) on the triangulated lumpy body at q = 64 (49152 plates, as the Eros q = 64 model; quick: q = 16),
  on 256 points 1.5-4 radii out, side by side with the peer library ``polyhedral-gravity`` (Python
  package of the same name, the ``bench`` extra) on the same points and plates in the same run, timings
  interleaved; 64 of the body's vertices are evaluated once by both to count non-finite results. Work = points x faces; the record gives pairs per second
  and per CPU core (both use all of the machine's cores: Warp one launch per core, the peer its TBB
  pool), the ratio to the peer, and the largest potential difference where the peer is finite (on
  some meshes it returns NaN on surface vertices). Without the peer installed the record has no baseline. On
  CUDA the peer (CPU only) is still timed, on the host's cores; the ratio then compares devices.
- ``gravity.surface``: :func:`spcwarp.gravity.cells.surface_gravity` (potential, acceleration, slope at all
  6 q^2 + 2 vertices, on the surface, so every point subdivides its neighbouring cells to ``max_depth``)
  at q = 512 on CUDA (1.57 M vertices x 1.57 M cells; the issue's target is < 10 s on an H100), q = 32
  on the CPU (q = 512 would take hours on one CPU thread), quick: q = 16. Work = vertices x cells. On
  CUDA the cell sum runs in two phases (far cells summed and near pairs listed, then one thread per
  near pair subdivides) and, from 2e7 pairs on, blocks of 16 x 16 cells (q = 512) farther than 6 block
  radii enter by their exterior series (:func:`spcwarp.gravity.cells.block_size`); the record names
  the schedule.
"""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np

from spcwarp.bench.runner import Timing, record, time_call
from spcwarp.core.shapemodel import ShapeModel, icq_directions
from spcwarp.gravity.cells import GravityCellModel, gravity_field, surface_gravity
from spcwarp.gravity.polyhedron import PolyhedronModel
from spcwarp.gravity.reference import gravity_field_reference, polyhedron_field_reference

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
        lambda: polyhedron_field_reference(verts, tris, pts[:n_poly], density=RHO), "cpu", repeats=2, warmup=0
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


POLYHEDRON_Q = 64
"""q of the body whose 12 q^2 plates ``gravity.polyhedron`` uses (49152, as the Eros q = 64 model)."""


def _peer():
    """The ``polyhedral_gravity`` module, or None when it is not installed."""
    try:
        import polyhedral_gravity
    except ImportError:
        return None
    return polyhedral_gravity


def _interleaved(fns: list, device: str, repeats: int) -> list[Timing]:
    """Median and best of each function, timed in turn (a, b, a, b, ...) so that load on the machine hits all alike."""
    import time

    import warp as wp

    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            wp.synchronize_device(device)
            times[k].append(time.perf_counter() - t0)
    out = []
    for t in times:
        t.sort()
        out.append(Timing(t[len(t) // 2], t[0], len(t)))
    return out


@contextlib.contextmanager
def _quiet_stdio():
    """Silence the C++ logger of the peer (it prints a warning per plane seen from a surface point)."""
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


def _polyhedron_record(device: str, q: int) -> dict:
    shape = _body(q)
    verts, _ = shape.distinct_vertices()
    tris = shape.triangles()
    pts = _field_points(256, seed=1)
    surface = verts[np.random.default_rng(2).choice(len(verts), 64, replace=False)]
    model = PolyhedronModel.from_mesh(verts, tris)
    ours = model.field(pts, density=RHO, device=device)  # uploads the faces, compiles
    ours_surface = model.field(surface, density=RHO, device=device)
    cores = os.cpu_count() or 1
    pairs = len(pts) * len(tris)
    peer = _peer()
    fns = [lambda: model.field(pts, density=RHO, device=device)]
    extra: dict = {"precision": "float64", "cpu_threads": _threads(device), "cpu_cores": cores}
    if peer is not None:
        poly = peer.Polyhedron(
            (verts, tris), RHO, peer.NormalOrientation.OUTWARDS, peer.PolyhedronIntegrity.DISABLE
        )

        def peer_potential(p: np.ndarray) -> np.ndarray:
            return -np.array([r[0] for r in peer.evaluate(poly, p, parallel=True)])  # theirs is positive

        u_peer = peer_potential(pts)
        with _quiet_stdio():
            u_peer_surface = peer_potential(surface)
        fns.append(lambda: peer.evaluate(poly, pts, parallel=True))
    timings = _interleaved(fns, device, repeats=5)
    t = timings[0]
    extra["pairs_per_s_per_core"] = pairs / t.seconds / cores
    extra["best_pairs_per_s_per_core"] = pairs / t.best / cores
    extra["surface_points"] = len(surface)
    extra["ours_nonfinite_surface_points"] = int((~np.isfinite(ours_surface.potential)).sum())
    base = {}
    if peer is not None:
        tp = timings[1]

        def rel(a: np.ndarray, b: np.ndarray) -> float | None:
            ok = np.isfinite(a)
            return float(np.max(np.abs(a[ok] - b[ok]) / np.abs(b[ok]))) if ok.any() else None

        version = getattr(peer, "__version__", None) or "(version unknown)"
        extra.update(
            {
                "peer": f"polyhedral-gravity {version}, parallel=True on the {cores} cores",
                "peer_time_s": tp.seconds,
                "peer_pairs_per_s_per_core": pairs / tp.seconds / cores,
                "peer_best_pairs_per_s_per_core": pairs / tp.best / cores,
                "best_ratio_to_peer": tp.best / t.best,
                "peer_nonfinite_surface_points": int((~np.isfinite(u_peer_surface)).sum()),
                "potential_max_rel_diff_to_peer": rel(u_peer, ours.potential),
                "surface_potential_max_rel_diff_to_peer": rel(u_peer_surface, ours_surface.potential),
                "peer_note": "the peer also returns the gravity tensor (6 more components) per point",
            }
        )
        base = {
            "baseline": "polyhedral-gravity (same points and plates, same run, interleaved)",
            "baseline_throughput": pairs / tp.seconds,
        }
    else:
        extra["peer"] = "polyhedral-gravity not installed (pip install 'spcwarp[bench]'): not compared"
    return record(
        "gravity.polyhedron",
        device,
        sizes={"q": q, "faces": len(tris), "points": len(pts)},
        timing=t,
        work=pairs,
        unit="face-point pairs/s",
        extra=extra,
        **base,
    )


def _schedule(device: str, q: int, pairs: int) -> str:
    """How :func:`spcwarp.gravity.cells.gravity_field` schedules this many point-cell pairs."""
    from spcwarp.gravity import cells as gc

    b = gc.block_size(q)
    if b is not None and pairs >= gc.BLOCKED_MIN_PAIRS:
        return f"far {b} x {b}-cell blocks by series, near cells direct, near pairs listed"
    return "two-phase (far sum + near-pair list)" if _threads(device) is None else "one launch per core"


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
            "schedule": _schedule(device, q, shape.n_vertices * cells.n),
        },
    )


def run(device: str, *, quick: bool) -> list[dict]:
    """All gravity records on ``device`` (quick: q = 16 only)."""
    import warp as wp

    recs: list[dict] = []
    for k, q in enumerate(QUICK_SIZES if quick else SIZES):
        recs.extend(_field_records(device, q, first=k == 0))
    recs.append(_polyhedron_record(device, 16 if quick else POLYHEDRON_Q))
    if quick:
        q_surf = 16
    else:
        q_surf = 512 if wp.get_device(device).is_cuda else 32
    recs.append(_surface_record(device, q_surf))
    return recs
