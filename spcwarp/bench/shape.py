"""Benchmarks of the ICQ shape stage: physical properties (float64 cell sums) and mesh import (ray casting).

Cases (``q`` = 64, 256, 512; quick mode 16, 32):

- ``shape.properties``: the Warp reduction over the 6 q^2 cells on prepared device arrays (launch,
  per-thread rows back to the host, float64 sum). Baseline, same run: the float64 numpy reference of the
  same formula (:func:`spcwarp.shape.properties.triangle_sums` plus the Eq. 13-14 cell sums) on the same
  vertices. Bytes per cell (16 B of corner ids + one 24 B vertex) give an effective bandwidth, compared
  with the card's peak memory bandwidth where it is known (H100/H200 by name).
- ``shape.properties_end_to_end``: :func:`spcwarp.shape.properties.properties` from a ``ShapeModel``
  (seam deduplication, upload, kernel, assembly).
- ``shape.import``: radial ray casting of every distinct ICQ direction (outermost and first crossing,
  two BVH queries each) into a 27,648-triangle synthetic body, BVH built beforehand. Baseline: Embree
  through trimesh (same two queries per direction) when ``embreex`` is installed, else the float64 numpy
  brute-force reference at q <= 32.
"""

from __future__ import annotations

import numpy as np

from spcwarp.bench.runner import memory_limit, record, time_call
from spcwarp.core.shapemodel import ShapeModel, _distinct_index, icq_directions
from spcwarp.shape.properties import properties, property_sums, triangle_sums

SIZES = (64, 256, 512)
QUICK_SIZES = (16, 32)
BYTES_PER_CELL = 16 + 24
"""Device memory read per cell by the property kernel: four int32 corner ids and (amortised) one vec3d."""


def _body(q: int) -> ShapeModel:
    """A deterministic lumpy, off-centre body (not symmetric) at resolution q, metres."""
    m = ShapeModel.ellipsoid(q, 300.0, 200.0, 150.0)
    d = icq_directions(q)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    bump = 0.12 * np.sin(3 * x + 1) * np.cos(2 * y - 0.4) + 0.05 * np.sin(5 * z + 0.3) * (1 + x * y)
    r = np.linalg.norm(m.vectors, axis=-1) * (1 + bump)
    return ShapeModel(d * r[..., None] + np.array([3.0, -2.0, 1.0]), "m")


def _reference_sums(verts: np.ndarray, quads: np.ndarray) -> np.ndarray:
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    s = triangle_sums(verts, tris)
    p = verts[quads]
    da = 0.5 * np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    vbar = p.mean(axis=1)
    return np.concatenate([s, [np.linalg.norm(da, axis=1).sum(), np.einsum("ij,ij->i", vbar, da).sum() / 3]])


def _properties_records(device: str, q: int) -> list[dict]:
    import warp as wp

    model = _body(q)
    verts, _ = model.distinct_vertices()
    quads = model.quads()
    wv = wp.array(verts, dtype=wp.vec3d, device=device)
    wq = wp.array(quads.astype(np.int32), dtype=wp.vec4i, device=device)
    cells = quads.shape[0]
    big = q >= 256
    t = time_call(lambda: property_sums(wv, wq), device, repeats=5 if big else 10)
    tref = time_call(
        lambda: _reference_sums(verts, quads), "cpu", repeats=2 if big else 5, warmup=0 if big else 1
    )
    s_dev = property_sums(wv, wq)
    s_ref = _reference_sums(verts, quads)
    rel = float(abs(s_dev[0] - s_ref[0]) / abs(s_ref[0]))
    limit_label, bw = memory_limit(device)
    recs = [
        record(
            "shape.properties",
            device,
            sizes={"q": q, "cells": cells},
            timing=t,
            work=cells,
            unit="cells/s",
            baseline="numpy float64 reference, same formula (cpu)",
            baseline_throughput=cells / tref.seconds,
            limit=limit_label if bw else None,
            limit_throughput=bw / BYTES_PER_CELL if bw else None,
            extra={
                "effective_bandwidth_GBps": cells * BYTES_PER_CELL / t.seconds / 1e9,
                "baseline_time_s": tref.seconds,
                "volume_rel_diff_to_baseline": rel,
            },
        )
    ]
    te = time_call(lambda: properties(model, device=device), device, repeats=3 if big else 5)
    recs.append(
        record(
            "shape.properties_end_to_end",
            device,
            sizes={"q": q, "cells": cells},
            timing=te,
            work=cells,
            unit="cells/s",
            baseline="numpy float64 reference, same formula (cpu)",
            baseline_throughput=cells / tref.seconds,
        )
    )
    return recs


def _import_records(device: str, q: int, source) -> list[dict]:
    import warp as wp

    from spcwarp.kernels.shape.icq import radial_hits_kernel
    from spcwarp.shape.properties import mesh_properties

    verts = np.asarray(source.vertices, dtype=np.float64)
    faces = np.asarray(source.faces, dtype=np.int64)
    center = mesh_properties(verts, faces).center_of_mass
    rel = verts - center
    scale = 1.01 * float(np.linalg.norm(rel, axis=1).max())
    index, n = _distinct_index(q)
    _, first = np.unique(index.reshape(-1), return_index=True)
    dirs = icq_directions(q).reshape(-1, 3)[first]
    with wp.ScopedDevice(device):
        wmesh = wp.Mesh(
            points=wp.array((rel / scale).astype(np.float32), dtype=wp.vec3),
            indices=wp.array(faces.astype(np.int32).reshape(-1), dtype=wp.int32),
        )
        wdirs = wp.array(dirs.astype(np.float32), dtype=wp.vec3)
        outer = wp.empty(n, dtype=float)
        inner = wp.empty(n, dtype=float)

    def launch():
        wp.launch(radial_hits_kernel, dim=n, inputs=[wmesh.id, wdirs, 1.0, 1e-5, outer, inner], device=device)

    big = q >= 256
    t = time_call(launch, device, repeats=3 if big else 10)
    base_name, base_thr, extra = None, None, {"triangles": int(faces.shape[0])}
    try:
        import trimesh
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        emb = RayMeshIntersector(trimesh.Trimesh(rel / scale, faces, process=False))
        o_far = dirs.astype(np.float64)

        def embree():
            emb.intersects_first(o_far, -dirs)
            emb.intersects_first(np.zeros_like(dirs), dirs)

        tb = time_call(embree, "cpu", repeats=2 if big else 5)
        base_name, base_thr = "Embree via trimesh (cpu, 2 queries per direction)", n / tb.seconds
        extra["baseline_time_s"] = tb.seconds
    except ImportError:
        if q <= 32:
            from spcwarp.shape.reference import import_mesh_reference

            tb = time_call(lambda: import_mesh_reference(source, q, unit="m"), "cpu", repeats=2)
            base_name, base_thr = "numpy float64 brute-force reference (cpu)", n / tb.seconds
            extra["baseline_time_s"] = tb.seconds
    return [
        record(
            "shape.import",
            device,
            sizes={"q": q, "directions": n, "triangles": int(faces.shape[0])},
            timing=t,
            work=n,
            unit="directions/s",
            baseline=base_name,
            baseline_throughput=base_thr,
            extra=extra,
        )
    ]


def run(device: str, *, quick: bool) -> list[dict]:
    """All shape-stage records on ``device`` (quick: q = 16, 32 only)."""
    sizes = QUICK_SIZES if quick else SIZES
    source = _body(48).to_trimesh()
    recs: list[dict] = []
    for q in sizes:
        recs.extend(_properties_records(device, q))
    for q in sizes:
        recs.extend(_import_records(device, q, source))
    return recs
