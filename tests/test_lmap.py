"""L-map type, file format, creation on a shape, and the height-field BVH."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from spcwarp.core.errors import InputFileError
from spcwarp.core.lmaptype import LMap
from spcwarp.io.lmapfile import lmap_header, read_lmap, write_lmap
from spcwarp.lmap.grid import (
    MapSurface,
    cast_heights,
    create_lmap,
    heightfield_triangles,
    map_axes,
    shape_bvh,
    surface_normal,
)


def icosphere(radius: float, subdivisions: int = 4):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices), np.asarray(m.faces)


def plane_mesh(half: float, n: int, *, normal=(0.0, 0.0, 1.0), origin=(0.0, 0.0, 0.0)):
    """A square plane of n x n vertices through ``origin`` with the given normal."""
    axes = map_axes(np.asarray(normal, float))
    k = np.linspace(-half, half, n)
    a, b = np.meshgrid(k, k)
    v = np.asarray(origin, float) + a.ravel()[:, None] * axes[0] + b.ravel()[:, None] * axes[1]
    r, c = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    v00 = (r * n + c).ravel()
    tri = np.concatenate([np.stack([v00, v00 + 1, v00 + n + 1], 1), np.stack([v00, v00 + n + 1, v00 + n], 1)])
    return v, tri


def sample_lmap(q: int = 4) -> LMap:
    rng = np.random.default_rng(1)
    n = 2 * q + 1
    axes = map_axes(np.array([0.3, -0.2, 0.9]))
    return LMap(
        center=np.array([1.7e6 + 0.123456789, -2.5, 3.25]),
        axes=axes,
        scale=0.7,
        half_size=q,
        heights=rng.normal(size=(n, n)),
        albedo=1 + 0.1 * rng.normal(size=(n, n)),
        valid=rng.random((n, n)) > 0.2,
        sigma_h=np.where(rng.random((n, n)) > 0.5, rng.random((n, n)), np.inf),
        slopes=rng.normal(size=(2, n, n)),
        name="L0001",
        metadata={"iterations": 3, "residual": [1.5, 0.25]},
    )


def test_save_load_round_trip_is_lossless(tmp_path):
    m = sample_lmap()
    path = write_lmap(tmp_path / "map.npz", m)
    r = read_lmap(path)
    assert r.name == m.name and r.metadata == m.metadata
    assert r.scale == m.scale and r.half_size == m.half_size
    for key in ("center", "axes", "heights", "albedo", "valid", "sigma_h", "slopes"):
        a, b = getattr(m, key), getattr(r, key)
        assert a.dtype == b.dtype and np.array_equal(a, b), key
    # without slopes, and a suffix other than .npz keeps its name
    m2 = m.replace(slopes=None)
    p2 = write_lmap(tmp_path / "map.lmap", m2)
    assert p2.exists() and read_lmap(p2).slopes is None
    assert not list(tmp_path.glob(".*tmp*"))


def test_load_reports_bad_files(tmp_path):
    with pytest.raises(InputFileError, match="no such"):
        read_lmap(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_text("not a zip")
    with pytest.raises(InputFileError, match="bad.npz"):
        read_lmap(bad)
    m = sample_lmap()
    arrays = {"header": np.array('{"format": "other"}'), "heights": m.heights}
    np.savez(tmp_path / "other.npz", **arrays)
    with pytest.raises(InputFileError, match="header.format"):
        read_lmap(tmp_path / "other.npz")
    h = lmap_header(m)
    np.savez(tmp_path / "noalb.npz", header=np.array(__import__("json").dumps(h)), heights=m.heights)
    with pytest.raises(InputFileError, match="'albedo' missing"):
        read_lmap(tmp_path / "noalb.npz")
    h["half_size"] = 7
    np.savez(
        tmp_path / "shape.npz",
        header=np.array(__import__("json").dumps(h)),
        heights=m.heights,
        albedo=m.albedo,
        valid=m.valid,
        sigma_h=m.sigma_h,
    )
    with pytest.raises(InputFileError, match="heights"):
        read_lmap(tmp_path / "shape.npz")


def test_validation():
    m = sample_lmap()
    with pytest.raises(ValueError, match="finite"):
        m.replace(heights=np.full_like(m.heights, np.nan))
    with pytest.raises(ValueError, match="orthonormal"):
        m.replace(axes=np.eye(3) * 2)
    with pytest.raises(ValueError, match="scale"):
        m.replace(scale=0.0)
    with pytest.raises(ValueError, match="shape"):
        m.replace(albedo=np.ones((3, 3)))
    assert not m.heights.flags.writeable


def test_pixel_convention_and_points():
    m = sample_lmap(q=3)
    q, s = m.half_size, m.scale
    p = m.heights_to_points()
    i, j = 2, -1  # pixel (i, j) is element [j + Q, i + Q]
    expect = m.center + i * s * m.u1 + j * s * m.u2 + m.heights[j + q, i + q] * m.u3
    np.testing.assert_allclose(p[j + q, i + q], expect, rtol=0, atol=1e-9)
    x = m.to_map_frame(p)
    x1, x2 = m.coordinates()
    np.testing.assert_allclose(x[..., 0], x1, atol=1e-6)
    np.testing.assert_allclose(x[..., 1], x2, atol=1e-6)
    np.testing.assert_allclose(x[..., 2], m.heights, atol=1e-6)
    # slopes: t1 along axis 1 (u1), t2 along axis 0 (u2)
    t = m.finite_difference_slopes(0.3 * x1 - 0.2 * x2)
    np.testing.assert_allclose(t[0], 0.3, atol=1e-12)
    np.testing.assert_allclose(t[1], -0.2, atol=1e-12)
    assert m.local_points_f32().dtype == np.float32


def test_map_axes_orientation():
    for u3 in ([1.0, 0, 0], [0.3, 0.5, 0.2], [0, 0, 1.0], [0, 1e-9, -1.0]):
        a = map_axes(np.array(u3))
        np.testing.assert_allclose(a @ a.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(np.cross(a[0], a[1]), a[2], atol=1e-12)
        np.testing.assert_allclose(a[2], np.array(u3) / np.linalg.norm(u3), atol=1e-12)
    a = map_axes(np.array([1.0, 0, 0]))
    np.testing.assert_allclose(a[0], [0, 1, 0], atol=1e-12)  # east at longitude 0
    np.testing.assert_allclose(a[1], [0, 0, 1], atol=1e-12)  # north
    a = map_axes(np.array([0, 0, 1.0]))
    np.testing.assert_allclose(a[0], [1, 0, 0], atol=1e-12)  # pole fallback: x_body


def test_create_lmap_on_sphere(device):
    radius = 1000.0
    v, f = icosphere(radius, 5)  # edges ~34 m, facets within ~0.35 m of the sphere
    point = np.array([0.6, 0.3, 0.74])
    point = 1.05 * radius * point / np.linalg.norm(point)  # 50 m above the surface
    m = create_lmap((v, f), point, scale=10.0, half_size=10, device=device)
    rhat = point / np.linalg.norm(point)
    assert np.degrees(np.arccos(np.clip(m.u3 @ rhat, -1, 1))) < 0.3
    np.testing.assert_allclose(np.cross(m.u3, rhat), 0, atol=0.006)
    assert radius - 0.4 < np.linalg.norm(m.center) < radius + 1e-3  # V on the surface
    assert m.valid.all() and m.heights[10, 10] == 0.0
    r = np.linalg.norm(m.heights_to_points(), axis=-1)
    assert r.max() < radius + 1e-3 and r.min() > radius - 0.4  # on the facets, inside the sphere
    assert -11.0 < m.heights[0, 0] < -9.0  # curvature: -(100^2 + 100^2) / (2 R) = -10 m


def test_surface_normal_from_the_mesh_tree_equals_the_pass_over_all_triangles():
    """The cached centroid tree of a mesh picks the triangles the pass over every triangle picks."""
    from spcwarp.core.mesh import TriangleMesh

    rng = np.random.default_rng(3)
    v, f = icosphere(100.0, 4)
    v = v * (1.0 + 0.05 * rng.standard_normal(len(v)))[:, None]  # a rough, non-convex body
    mesh = TriangleMesh(v, f)
    for _ in range(20):
        d = rng.standard_normal(3)
        p = 100.0 * d / np.linalg.norm(d)
        for radius in (0.5, 5.0, 12.0, 40.0):  # 0.5 m holds fewer than 8 centroids: the nearest 8
            ref = surface_normal(v, f, p, radius)
            fast = surface_normal(v, f, p, radius, mesh=mesh)
            np.testing.assert_allclose(fast, ref, atol=1e-12)
    assert mesh.centroid_tree() is mesh.centroid_tree()  # built once
    c, x = mesh.face_data()
    import trimesh

    np.testing.assert_allclose(np.linalg.norm(x, axis=1).sum() / 2, trimesh.Trimesh(v, f, process=False).area)
    np.testing.assert_allclose(c, v[f].mean(axis=1))


def test_create_lmap_on_tilted_plane_and_misses(device):
    normal = np.array([0.2, -0.1, 1.0])
    normal /= np.linalg.norm(normal)
    v, f = plane_mesh(30.0, 7, normal=normal, origin=(5.0, 5.0, 100.0))
    m = create_lmap((v, f), np.array([5.0, 5.0, 101.0]), scale=1.0, half_size=8, device=device)
    np.testing.assert_allclose(m.u3, normal, atol=1e-9)
    assert np.abs(m.heights).max() < 1e-4
    assert abs((m.center - [5.0, 5.0, 100.0]) @ normal) < 1e-4
    # a map larger than the plane: outer pixels miss and are invalid
    big = create_lmap((v, f), np.array([5.0, 5.0, 101.0]), scale=3.0, half_size=12, device=device)
    assert big.valid[12, 12] and not big.valid[0, 0] and big.heights[0, 0] == 0.0
    # a point far off is moved to the closest surface point first
    far = create_lmap(
        (v, f), np.array([5.0, 5.0, 100.0]) + 400.0 * normal, scale=1.0, half_size=2, device=device
    )
    np.testing.assert_allclose(far.center, [5.0, 5.0, 100.0], atol=1e-3)


def test_cast_heights_matches_analytic_paraboloid(device):
    # z = 0.01 (x^2 + y^2) sampled finely; cast from a flat map frame
    v, f = plane_mesh(20.0, 81)
    v[:, 2] = 0.01 * (v[:, 0] ** 2 + v[:, 1] ** 2)
    bvh = shape_bvh((v, f), origin=np.zeros(3), device=device)
    h, hit = cast_heights(bvh, np.zeros(3), np.eye(3), 1.5, 6)
    x1, x2 = LMap(np.zeros(3), np.eye(3), 1.5, 6).coordinates()
    assert hit.all()
    np.testing.assert_allclose(h, 0.01 * (x1**2 + x2**2), atol=0.02)  # mesh chord error <= 0.01*0.5^2*2


def test_shape_inputs_become_the_one_mesh_type(device):
    """Every shape the L-map functions accept is a TriangleMesh, its BVH built once per (device, origin)."""
    import trimesh

    from spcwarp.core.mesh import MeshBVH, TriangleMesh
    from spcwarp.core.shapemodel import ShapeModel

    class BodyLike:  # any object with vertices, triangles and optional albedo arrays
        def __init__(self, vertices, triangles, albedo=None):
            self.vertices, self.triangles, self.albedo = vertices, triangles, albedo

    v, f = plane_mesh(1.0, 3)
    tm = trimesh.Trimesh(v, f, process=False)
    for s in ((v, f), tm, BodyLike(v, f)):
        mesh = TriangleMesh.coerce(s)
        vv, ff = mesh.vertices, mesh.triangles
        assert vv.dtype == np.float64 and ff.dtype == np.int32 and ff.shape == f.shape
    assert TriangleMesh.coerce(BodyLike(v, f, albedo=np.full(len(v), 0.5))).albedo.max() == 0.5
    with pytest.raises(ValueError, match="0.."):
        TriangleMesh.coerce((v, f + 100))
    with pytest.raises(ValueError, match="triangle mesh"):
        TriangleMesh.coerce(3)
    # an ICQ model converts once, to metres, with the distinct vertices and the grid's triangles
    icq = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    mesh = icq.to_mesh(unit="m")
    assert mesh.n_vertices == icq.n_vertices and mesh.n_triangles == icq.n_triangles
    tri = icq.to_trimesh()
    np.testing.assert_allclose(mesh.vertices, 1000.0 * tri.vertices)
    np.testing.assert_array_equal(mesh.triangles, tri.faces)
    # the BVH of a TriangleMesh is cached per (device, origin); a MeshBVH passes through
    mesh = TriangleMesh(v, f)
    before = MeshBVH.builds
    a = shape_bvh(mesh, origin=np.zeros(3), device=device)
    assert shape_bvh(mesh, origin=np.zeros(3), device=device) is a and shape_bvh(a) is a
    assert MeshBVH.builds == before + 1


def test_map_surface_refit(device):
    m = sample_lmap(q=3)
    surf = MapSurface(m, device=device)
    np.testing.assert_allclose(surf.points.reshape(7, 7, 3), m.local_points(), atol=1e-4)
    tri = heightfield_triangles(3)
    pts = m.local_points().reshape(-1, 3)
    nrm = np.cross(pts[tri[:, 1]] - pts[tri[:, 0]], pts[tri[:, 2]] - pts[tri[:, 0]])
    assert np.all(nrm @ m.u3 > 0)  # counter-clockwise seen from +u3
    new_h = m.heights + 5.0
    surf.update(new_h)
    np.testing.assert_allclose(surf.points.reshape(7, 7, 3), m.local_points(new_h), atol=1e-4)
    # the refitted BVH answers ray queries at the new heights
    surf.update(wp.array(np.full(49, 2.0, np.float32), device=device))
    flat = m.replace(heights=np.full((7, 7), 2.0))
    bvh = shape_bvh((surf.points.astype(np.float64), tri), origin=np.zeros(3), device=device)
    h, hit = cast_heights(bvh, np.zeros(3), m.axes, m.scale, 2, ray_height=10.0)
    assert hit.all()
    np.testing.assert_allclose(h, 2.0, atol=1e-4)
    with pytest.raises(ValueError):
        surf.update(np.zeros((3, 3)))
    del flat


def test_map_surface_batch_refits_from_the_device_heights(device):
    """M height fields sharing one flat device heights array: one launch fills every vertex (as each
    map's own MapSurface would), refits only the active maps, and the BVHs answer at the new heights."""
    from spcwarp.lmap.grid import MapSurfaceBatch

    maps = [sample_lmap(q=3), sample_lmap(q=3).replace(center=np.array([5.0, 0.0, 0.0]))]
    flat = np.concatenate([m.heights.ravel() for m in maps]).astype(np.float32)
    heights = wp.array(flat, dtype=wp.float32, device=device)
    batch = MapSurfaceBatch(maps, heights)
    for m, s in zip(maps, batch.surfaces, strict=True):
        np.testing.assert_array_equal(s.points, MapSurface(m, device=device).points)
        assert s.heights.ptr != 0
    heights.assign(flat + np.repeat(np.array([1.0, 2.0], np.float32), 49))
    batch.refit(np.array([True, False]))
    np.testing.assert_allclose(batch.surfaces[0].points.reshape(7, 7, 3), maps[0].local_points(maps[0].heights + 1.0),
                               atol=1e-5)  # fmt: skip
    np.testing.assert_array_equal(batch.surfaces[1].points, MapSurface(maps[1], device=device).points)
    tri = heightfield_triangles(3)
    bvh = shape_bvh((batch.surfaces[0].points.astype(np.float64), tri), origin=np.zeros(3), device=device)
    h, hit = cast_heights(bvh, np.zeros(3), maps[0].axes, maps[0].scale, 2, ray_height=20.0)
    assert hit.all()
    np.testing.assert_allclose(h, maps[0].heights[1:-1, 1:-1] + 1.0, atol=1e-4)


def test_create_lmap_on_coarse_icq_ellipsoid(device):
    """A shape much coarser than the map: u3 is the smooth (vertex-interpolated) normal."""
    from spcwarp.core.shapemodel import ShapeModel

    shape = ShapeModel.ellipsoid(16, 1.0, 0.8, 0.6, unit="km")  # facets ~100 m; read in metres
    m = create_lmap(shape, np.array([1100.0, 0.0, 0.0]), scale=5.0, half_size=10, device=device)
    np.testing.assert_allclose(m.center, [1000.0, 0.0, 0.0], atol=1e-3)  # an ICQ vertex on the x axis
    np.testing.assert_allclose(m.axes, [[0, 1, 0], [0, 0, 1], [1, 0, 0]], atol=1e-9)
    m = create_lmap(shape, np.array([600.0, 400.0, 300.0]), scale=5.0, half_size=10, device=device)
    g = m.center / np.array([1000.0, 800.0, 600.0]) ** 2  # the ellipsoid's normal
    assert np.degrees(np.arccos(m.u3 @ (g / np.linalg.norm(g)))) < 1.5
