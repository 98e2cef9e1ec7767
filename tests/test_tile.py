"""Landmark tiling (spcwarp.project.tile): the lattice on a terrain patch and on a closed body, overlap
of neighbours, the visibility tests, the max_maps cap with an even spread, names and determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.mesh import TriangleMesh
from spcwarp.io.images import ImageMeta
from spcwarp.project.tile import (
    TileSettings,
    capped_order,
    farthest_point_order,
    framed_counts,
    is_closed,
    landmark_name,
    lattice_points,
    tile_landmarks,
    visible_from,
)

SETTINGS = TileSettings(scale=1.0, half_size=4, overlap=0.3)  # 9 x 9 maps, centres 6.3 m apart
D = SETTINGS.spacing


def _plane(half: float = 50.0, cells: int = 10, tilt=(0.0, 0.0), z0: float = 0.0) -> TriangleMesh:
    k = np.linspace(-half, half, cells + 1)
    x, y = np.meshgrid(k, k)
    z = z0 + tilt[0] * x + tilt[1] * y
    v = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    n = cells + 1
    tri = []
    for r in range(cells):
        for c in range(cells):
            a = r * n + c
            tri += [[a, a + 1, a + n + 1], [a, a + n + 1, a + n]]
    return TriangleMesh(v, np.array(tri))


def _overhead(xs=(-30.0, 30.0), ys=(-30.0, 30.0), *, pitch=2e-4) -> list[Camera]:
    return [
        Camera.look_at(
            [x, y, 400.0], [0.0, 0.0, 0.0], focal_length=0.05, pixel_pitch=pitch, width=128, height=128
        )
        for x in xs
        for y in ys
    ]


def _sphere(radius: float = 20.0) -> TriangleMesh:
    ico = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    return TriangleMesh(ico.vertices, ico.faces)


def _around(radius: float, n: int = 20) -> list[Camera]:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + np.sqrt(5.0)) * i
    u = np.stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z], axis=1)
    return [
        Camera.look_at(
            10 * radius * d,
            [0.0, 0.0, 0.0],
            up=[0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0],
            focal_length=0.1,
            pixel_pitch=4e-4,
            width=64,
            height=64,
        )
        for d in u
    ]


def _seen_by(lm, cameras) -> int:
    n = 0
    for cam in cameras:
        s, l, depth = cam.project(lm.center[None])[0]
        if (
            depth > 0
            and 0 <= s < cam.width
            and 0 <= l < cam.height
            and (cam.position - lm.center) @ lm.u3 > 0
        ):
            n += 1
    return n


def test_plane_patch_gives_the_expected_grid_and_overlap():
    maps = tile_landmarks(_plane(z0=3.0), _overhead(), settings=SETTINGS, device="cpu")
    n = int(np.floor((100.0 - 2 * SETTINGS.extent) / D)) + 1  # whole footprints on the 100 m patch
    assert n == 15 and len(maps) == n * n
    c = np.stack([m.center for m in maps])
    assert np.allclose(c[:, 2], 3.0, atol=1e-4)
    xs, ys = np.unique(c[:, 0].round(3)), np.unique(c[:, 1].round(3))
    assert len(xs) == n and len(ys) == n
    assert np.allclose(np.diff(xs), D, atol=1e-3) and np.allclose(np.diff(ys), D, atol=1e-3)
    assert np.allclose(xs.mean(), 0.0, atol=1e-3)  # centred on the patch
    nn = cKDTree(c).query(c, 2)[0][:, 1]
    overlap = 1.0 - nn / ((2 * SETTINGS.half_size + 1) * SETTINGS.scale)
    assert np.allclose(overlap, SETTINGS.overlap, atol=1e-4)
    assert np.all(np.abs(c[:, :2]) + SETTINGS.extent <= 50.0 + 1e-6)  # every footprint on the patch
    assert [m.name for m in maps[:3]] == ["AA0001", "AA0002", "AA0003"] and maps[-1].name == "AA0225"
    assert c[1, 0] > c[0, 0] and c[1, 1] == pytest.approx(c[0, 1])  # lattice order: x fastest
    assert all(m.size == 9 and m.scale == 1.0 and m.valid.all() for m in maps)
    assert all(m.u3 @ [0, 0, 1] > 0.999 and m.metadata["tile"]["images"] == 4 for m in maps)


def test_terrain_heights_come_from_the_mesh():
    tilt = (0.1, -0.05)
    mesh = _plane(half=20.0, cells=8, tilt=tilt, z0=2.0)
    maps = tile_landmarks(mesh, _overhead(), settings=SETTINGS, device="cpu")
    assert len(maps) == 25  # floor((40 - 9) / 6.3) + 1 = 5 per axis
    c = np.stack([m.center for m in maps])
    assert np.allclose(c[:, 2], 2.0 + tilt[0] * c[:, 0] + tilt[1] * c[:, 1], atol=1e-3)
    n = np.array([-tilt[0], -tilt[1], 1.0]) / np.linalg.norm([-tilt[0], -tilt[1], 1.0])
    assert all(abs(m.u3 @ n) > 1 - 1e-6 for m in maps)  # u3 is the surface normal


def test_sphere_gives_about_its_area_over_spacing_squared_maps_all_seen():
    radius = 20.0
    mesh = _sphere(radius)
    assert is_closed(mesh)
    cams = _around(radius)
    maps = tile_landmarks(mesh, cams, settings=SETTINGS, min_images=2, device="cpu")
    expected = 4 * np.pi * radius**2 / D**2
    assert 0.9 * expected <= len(maps) <= 1.3 * expected
    c = np.stack([m.center for m in maps])
    assert np.allclose(np.linalg.norm(c, axis=1), radius, atol=0.05)  # on the surface
    nn = cKDTree(c).query(c, 2)[0][:, 1]
    assert nn.min() >= 0.69 * D and np.median(nn) <= D and nn.max() <= 1.25 * D
    assert np.mean(nn <= D) > 0.9  # neighbours overlap by F or more
    for lm in maps:
        assert lm.u3 @ (lm.center / radius) > 0.99  # up is the outward normal
        assert _seen_by(lm, cams) >= 2 and lm.metadata["tile"]["images"] >= 2
    # one camera: only the half it faces, every map facing it
    one = tile_landmarks(mesh, cams[:1], settings=SETTINGS, min_images=1, device="cpu")
    assert 0.3 * len(maps) < len(one) < 0.55 * len(maps)
    assert all(_seen_by(lm, cams[:1]) == 1 for lm in one)
    assert tile_landmarks(mesh, cams[:1], settings=SETTINGS, min_images=2, device="cpu") == []


def test_min_images_keeps_only_what_enough_cameras_see():
    mesh = _plane(half=40.0, cells=8)
    narrow = [
        Camera.look_at(
            [x, 0.0, 300.0], [x, 0.0, 0.0], focal_length=0.05, pixel_pitch=1e-4, width=128, height=128
        )
        for x in (-20.0, 20.0)
    ]  # each sees 77 m around its own point: they overlap over the middle 37 m
    metas = [
        ImageMeta(name=f"Camera_{k:04d}", time_s=float(k), camera=cam, sun_direction=[0.0, 0.6, 0.8])
        for k, cam in enumerate(narrow)
    ]
    both = tile_landmarks(mesh, metas, settings=SETTINGS, min_images=2, device="cpu")
    either = tile_landmarks(mesh, metas, settings=SETTINGS, min_images=1, device="cpu")
    everything = lattice_points(mesh, SETTINGS, device="cpu")
    assert 0 < len(both) < len(either) < len(everything) + 1
    assert all(_seen_by(lm, narrow) >= 2 for lm in both)
    assert all(_seen_by(lm, narrow) >= 1 for lm in either)
    assert sum(_seen_by(lm, narrow) >= 2 for lm in either) == len(both)
    assert tile_landmarks(mesh, metas, settings=SETTINGS, min_images=3, device="cpu") == []


def test_max_maps_keeps_an_even_spread_and_runs_are_deterministic():
    mesh = _plane()
    cams = _overhead()
    capped = TileSettings(scale=1.0, half_size=4, overlap=0.3, max_maps=10)
    a = tile_landmarks(mesh, cams, settings=capped, device="cpu")
    b = tile_landmarks(mesh, cams, settings=capped, device="cpu")
    assert len(a) == 10 and [m.name for m in a] == [f"AA{k:04d}" for k in range(1, 11)]
    assert [m.name for m in a] == [m.name for m in b]
    assert all(
        np.array_equal(x.center, y.center) and np.array_equal(x.heights, y.heights)
        for x, y in zip(a, b, strict=True)
    )
    c = np.stack([m.center for m in a])
    gaps = np.linalg.norm(c[:, None] - c[None], axis=2) + np.eye(10) * 1e9
    assert gaps.min() > 4 * D  # spread over the patch, not the first ten of the lattice
    idx = [m.metadata["tile"]["index"] for m in a]
    assert idx == sorted(idx)  # named in lattice order
    sphere = _sphere()
    s1 = tile_landmarks(sphere, _around(20.0), settings=SETTINGS, device="cpu")
    s2 = tile_landmarks(sphere, _around(20.0), settings=SETTINGS, device="cpu")
    assert [m.name for m in s1] == [m.name for m in s2]
    assert all(np.array_equal(x.center, y.center) for x, y in zip(s1, s2, strict=True))


def test_capped_tile_takes_well_seen_maps_before_the_border_of_the_seen_area():
    # four cameras over the middle and one over the east edge: the east strip is seen only by it and
    # its neighbours; plain farthest-point order from the middle would go there first
    mesh = _plane(half=60.0, cells=12)
    spots = [(-8.0, -8.0), (-8.0, 8.0), (8.0, -8.0), (8.0, 8.0), (45.0, 0.0)]
    cams = [  # each sees 77 m around its own point
        Camera.look_at([x, y, 300.0], [x, y, 0.0], focal_length=0.05, pixel_pitch=1e-4, width=128, height=128)
        for x, y in spots
    ]
    capped = TileSettings(scale=1.0, half_size=4, overlap=0.3, max_maps=6)
    maps = tile_landmarks(mesh, cams, settings=capped, min_images=1, device="cpu")
    every = tile_landmarks(
        mesh, cams, settings=dataclasses.replace(capped, max_maps=10_000), min_images=1, device="cpu"
    )
    assert len(maps) == 6 and len(every) > 6
    seen_all = [_seen_by(lm, cams) for lm in every]
    best = max(seen_all)
    assert min(seen_all) < best / 2  # the border exists
    pts = np.stack([lm.center for lm in maps])
    seen = visible_from(mesh.bvh("cpu"), pts, cams, tolerance=0.5)
    framed = framed_counts(pts, cams, seen, radius=capped.half_size * capped.scale)
    assert framed.min() >= best / 2, framed  # every chosen map is wholly in at least half the best count
    # the order itself: well-seen ones first, farthest-point within each group
    order = list(
        capped_order(np.array([[0.0, 0, 0], [5, 0, 0], [1, 0, 0], [30, 0, 0]]), np.array([9, 9, 9, 1]))
    )
    assert order == [0, 1, 2, 3]
    assert sorted(order) == list(range(4))


def test_hidden_centres_are_not_seen():
    ground = _plane(half=20.0, cells=4)
    roof = _plane(half=5.0, cells=1, z0=10.0)
    v = np.concatenate([ground.vertices, roof.vertices])
    t = np.concatenate([ground.triangles, roof.triangles + ground.n_vertices])
    mesh = TriangleMesh(v, t)
    cam = Camera.look_at(
        [0.0, 0.0, 100.0], [0.0, 0.0, 0.0], focal_length=0.05, pixel_pitch=2e-4, width=128, height=128
    )
    pts = np.array([[0.0, 0.0, 0.0], [15.0, 0.0, 0.0], [0.0, 0.0, 10.0], [2.0, 2.0, 0.0]])
    bvh = mesh.bvh("cpu")
    assert visible_from(bvh, pts, [cam], tolerance=0.5)[:, 0].tolist() == [False, True, True, False]
    assert visible_from(bvh, pts, [cam], tolerance=0.5, occlusion=False)[:, 0].all()
    behind = Camera.look_at(
        [0.0, 0.0, 100.0], [0.0, 0.0, 200.0], focal_length=0.05, pixel_pitch=2e-4, width=128, height=128
    )
    assert not visible_from(bvh, pts, [behind], tolerance=0.5).any()


def test_bad_inputs_and_helpers():
    mesh = _plane(half=4.0, cells=2)
    with pytest.raises(SpcwarpError, match="min_images"):
        tile_landmarks(mesh, _overhead(), settings=SETTINGS, min_images=0, device="cpu")
    with pytest.raises(SpcwarpError, match="image 1"):
        tile_landmarks(mesh, [_overhead()[0], "not a camera"], settings=SETTINGS, device="cpu")
    with pytest.raises(SpcwarpError, match="--half-size"):
        TileSettings(half_size=0)
    with pytest.raises(SpcwarpError, match="--scale"):
        TileSettings(scale=0.0)
    with pytest.raises(SpcwarpError, match="--max-maps"):
        TileSettings(max_maps=0)
    assert tile_landmarks(mesh, [], settings=SETTINGS, device="cpu") == []
    assert TileSettings().half_size == 49 and TileSettings().overlap == 0.3
    one = lattice_points(mesh, SETTINGS, device="cpu")  # a patch narrower than two maps: one centre
    assert one.shape == (1, 3) and np.allclose(one, 0.0, atol=1e-5)
    assert landmark_name(0) == "AA0001" and landmark_name(26 * 26 * 9999 - 1) == "ZZ9999"
    with pytest.raises(SpcwarpError):
        landmark_name(26 * 26 * 9999)
    assert not is_closed(mesh)
    rng = np.random.default_rng(0)
    pts = rng.random((3000, 3))
    order = list(farthest_point_order(pts, first=5, radius=0.2))
    chosen = pts[order]
    assert order[0] == 5 and len(set(order)) == len(order)
    assert (np.linalg.norm(chosen[:, None] - chosen[None], axis=2) + np.eye(len(order)) * 9).min() >= 0.2
    assert cKDTree(chosen).query(pts)[0].max() < 0.2  # every point within the radius of a chosen one
    full = list(farthest_point_order(pts[:200]))
    assert sorted(full) == list(range(200))
    brute = [0]
    d = np.linalg.norm(pts[:200] - pts[0], axis=1)
    for _ in range(199):
        k = int(np.argmax(d))
        brute.append(k)
        d = np.minimum(d, np.linalg.norm(pts[:200] - pts[k], axis=1))
    assert full == brute  # the lazy order is the exact farthest-point order


def test_maps_too_large_for_a_closed_body_are_warned_about():
    from spcwarp.project.work import map_size_warnings

    sphere = _sphere(20.0)  # equivalent radius ~20 m
    assert map_size_warnings(sphere, TileSettings(scale=1.0, half_size=4)) == []  # 0.2 R
    (w,) = map_size_warnings(sphere, TileSettings(scale=1.0, half_size=10))  # 0.5 R
    assert "0.50 of the body's equivalent radius" in w and "--half-size 5" in w
    assert map_size_warnings(_plane(), TileSettings(scale=1.0, half_size=100)) == []  # terrain: none
