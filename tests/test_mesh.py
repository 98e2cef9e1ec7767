"""The one triangle-mesh type: validation, normals against a float64 formula, volume against the
analytic tetrahedron and cube, BVH caching per (device, origin), and ray hits on the device."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.mesh import MeshBVH, TriangleMesh, area_weighted_normals

TET_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TET_T = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def _cube(a=2.0):
    import trimesh

    return TriangleMesh.from_trimesh(trimesh.creation.box(extents=(a, a, a)))


def test_validation_names_the_problem():
    with pytest.raises(SpcwarpError, match="vertices must be"):
        TriangleMesh(np.zeros((2, 3)), TET_T)
    with pytest.raises(SpcwarpError, match="NaN"):
        TriangleMesh(np.where(TET_V == 1, np.nan, TET_V), TET_T)
    with pytest.raises(SpcwarpError, match="indices"):
        TriangleMesh(TET_V, TET_T + 1)
    with pytest.raises(SpcwarpError, match="albedo"):
        TriangleMesh(TET_V, TET_T, albedo=[1.0, 2.0])
    with pytest.raises(SpcwarpError, match="albedo"):
        TriangleMesh(TET_V, TET_T, albedo=[1.0, -2.0, 1.0, 1.0])


def test_arrays_are_read_only_and_typed():
    m = TriangleMesh(TET_V, TET_T.astype(np.int64))
    assert m.vertices.dtype == np.float64 and m.triangles.dtype == np.int32
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 5.0


def test_volume_is_analytic():
    assert TriangleMesh(TET_V, TET_T).volume() == pytest.approx(1.0 / 6.0, rel=1e-15)
    assert _cube(2.0).volume() == pytest.approx(8.0, rel=1e-14)


def test_normals_match_a_float64_loop():
    rng = np.random.default_rng(3)
    m = _cube()
    v = m.vertices + rng.normal(scale=0.01, size=m.vertices.shape)
    n = area_weighted_normals(v, m.triangles)
    ref = np.zeros_like(v)
    for a, b, c in m.triangles:
        cr = np.cross(v[b] - v[a], v[c] - v[a])
        for k in (a, b, c):
            ref[k] += cr
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    assert np.abs(n - ref).max() < 1e-14
    # outward on a convex body
    assert np.all(np.einsum("ij,ij->i", n, v - v.mean(axis=0)) > 0)


def test_bvh_is_cached_per_device_and_origin(device):
    m = _cube()
    before = MeshBVH.builds
    a = m.bvh(device)
    assert m.bvh(device) is a and m.bvh(device, origin="center") is a
    b = m.bvh(device, origin=[0.5, 0.0, 0.0])
    assert b is not a and m.bvh(device, origin=np.array([0.5, 0.0, 0.0])) is b
    assert MeshBVH.builds == before + 2
    assert np.allclose(b.points.numpy() + b.origin, m.vertices, atol=1e-6)
    assert TriangleMesh.coerce(b) is m and TriangleMesh.coerce(m) is m


def test_bvh_ray_hits_the_cube_face(device):
    from spcwarp.kernels.core.mesh import ray_hit_distance_kernel

    m = _cube(2.0)
    bvh = m.bvh(device, origin=[0.25, 0.0, 0.0])
    starts = np.array([[5.0, 0.1, 0.2], [0.0, 5.0, 0.0], [0.0, 0.0, -5.0]]) - bvh.origin
    dirs = np.array([[-1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]])
    out = wp.zeros(3, dtype=wp.float32, device=device)
    wp.launch(
        ray_hit_distance_kernel,
        dim=3,
        inputs=[
            bvh.id,
            wp.array(starts.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(dirs.astype(np.float32), dtype=wp.vec3, device=device),
            1e6,
        ],
        outputs=[out],
        device=device,
    )
    assert np.allclose(out.numpy(), [4.0, 4.0, 4.0], atol=1e-5)
