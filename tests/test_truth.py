"""Truth sampling on L-map grids and scoring against it."""

from __future__ import annotations

import numpy as np
import pytest

from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import TriangleMesh
from spcwarp.lmap.grid import map_axes
from spcwarp.lmap.truth import score_arrays, score_lmap, truth_for_lmap


def grid_mesh(half, n, height_fn, albedo_fn):
    k = np.linspace(-half, half, n)
    x, y = np.meshgrid(k, k)
    v = np.stack([x.ravel(), y.ravel(), height_fn(x.ravel(), y.ravel())], 1)
    r, c = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    v00 = (r * n + c).ravel()
    tri = np.concatenate([np.stack([v00, v00 + 1, v00 + n + 1], 1), np.stack([v00, v00 + n + 1, v00 + n], 1)])
    return v, tri, albedo_fn(v[:, 0], v[:, 1])


def test_truth_of_tilted_plane_with_linear_albedo(device):
    # plane z = 0.2 x - 0.1 y + 3 (coarser than the map: one ray per pixel); linear albedo is exact
    v, t, a = grid_mesh(
        50.0, 6, lambda x, y: 0.2 * x - 0.1 * y + 3.0, lambda x, y: 1.0 + 0.01 * x - 0.005 * y
    )
    m = LMap(np.array([0.0, 0.0, 3.0]), np.eye(3), 1.0, 10)
    tr = truth_for_lmap(m, (v, t, a), device=device)
    assert tr.subsamples == 1 and tr.hit.all()
    x1, x2 = m.coordinates()
    np.testing.assert_allclose(tr.heights, 0.2 * x1 - 0.1 * x2, atol=2e-5)
    np.testing.assert_allclose(tr.albedo, 1.0 + 0.01 * x1 - 0.005 * x2, atol=2e-6)
    # a map equal to the truth up to a constant, a tilt and an albedo scale scores 0
    solved = m.replace(heights=tr.heights + 0.7 + 0.05 * x1 - 0.02 * x2, albedo=2.5 * tr.albedo)
    sc = score_lmap(solved, (v, t, a), device=device)
    assert sc.height_rms_m < 1e-4 and sc.height_rms_gsd < 1e-4 and sc.albedo_rms < 1e-5
    assert sc.valid_fraction == 1.0 and sc.n_pixels == 441
    np.testing.assert_allclose(sc.plane, (0.7, 0.05, -0.02), atol=1e-4)
    d = sc.to_dict()
    for key in ("height_rms_gsd", "height_rms_m", "albedo_rms", "valid_fraction"):
        assert isinstance(d[key], float)


def test_truth_paraboloid_is_footprint_averaged(device):
    c = 0.02
    v, t, a = grid_mesh(30.0, 241, lambda x, y: c * (x**2 + y**2), lambda x, y: 1.0 + 0.1 * np.sin(x))
    truth = TriangleMesh(v, t, a).bvh(device, origin=np.zeros(3))
    s = 2.0
    m = LMap(np.zeros(3), np.eye(3), s, 6)
    tr = truth_for_lmap(m, truth)
    n = tr.subsamples
    assert n == 7  # mean edge (0.25, 0.25, 0.35 m diagonal) 0.285 m; map pixels 2 m
    x1, x2 = m.coordinates()
    # the mean of c (x + du)^2 over n equally spaced du in the pixel is c (x^2 + s^2 (n^2 - 1) / (12 n^2))
    var = s**2 * (n**2 - 1) / (12 * n**2)
    np.testing.assert_allclose(tr.heights, c * (x1**2 + x2**2 + 2 * var), atol=3e-3)
    # albedo: mean of 1 + 0.1 sin(x + du) = 1 + 0.1 sin(x) * mean(cos du)
    du = ((np.arange(n) + 0.5) / n - 0.5) * s
    np.testing.assert_allclose(tr.albedo, 1 + 0.1 * np.sin(x1) * np.cos(du).mean(), atol=2e-3)
    one = truth_for_lmap(m, truth, subsamples=1)
    np.testing.assert_allclose(one.heights, c * (x1**2 + x2**2), atol=3e-3)


def test_truth_on_sphere_cap(device):
    import trimesh

    radius = 500.0
    ico = trimesh.creation.icosphere(subdivisions=6, radius=radius)
    p = np.array([0.2, -0.5, 0.8])
    p = radius * p / np.linalg.norm(p)
    axes = map_axes(p)
    m = LMap(p, axes, 4.0, 8)
    tr = truth_for_lmap(m, (np.asarray(ico.vertices), np.asarray(ico.faces)), subsamples=1, device=device)
    x1, x2 = m.coordinates()
    expect = np.sqrt(radius**2 - x1**2 - x2**2) - radius
    np.testing.assert_allclose(tr.heights, expect, atol=0.1)  # facets within 0.1 m of the sphere
    np.testing.assert_allclose(tr.albedo, 1.0)  # no albedo given: 1


def test_score_arithmetic():
    n, s = 21, 0.5
    q = n // 2
    rng = np.random.default_rng(5)
    truth_h = rng.normal(0, 2, (n, n))
    truth_a = rng.uniform(0.5, 1.5, (n, n))
    i = np.arange(-q, q + 1)
    checker = np.outer((-1.0) ** i, (-1.0) ** i)  # orthogonal to a tilt; mean 1 / n^2
    k = i * s
    x1, x2 = np.meshgrid(k, k)
    d = 0.1
    h = truth_h + d * checker + 3.0 - 0.2 * x1 + 0.4 * x2
    ok = np.ones((n, n), bool)
    rms, gsd, arms, frac, count, hmax, plane, he, ae = score_arrays(h, truth_a, ok, truth_h, truth_a, ok, s)
    np.testing.assert_allclose(rms, d * np.sqrt(1 - 1 / n**4), rtol=1e-9)
    np.testing.assert_allclose(gsd, rms / s)
    assert arms < 1e-12 and frac == 1.0 and count == n * n
    np.testing.assert_allclose(plane, (3.0 + d / n**2, -0.2, 0.4), atol=1e-9)
    # albedo: 5 % multiplicative noise of zero mean on a normalised map
    noise = 0.05 * checker
    a = truth_a * (1 + noise)
    _, _, arms, *_ = score_arrays(truth_h, a, ok, truth_h, truth_a, ok, s)
    at = truth_a / truth_a.mean()
    am = a / a.mean()
    np.testing.assert_allclose(arms, np.sqrt(np.mean((am - at) ** 2)), rtol=1e-12)
    assert 0.03 < arms < 0.06
    # invalid pixels and margins
    valid = ok.copy()
    valid[:5] = False
    tv = ok.copy()
    tv[:, -1] = False
    r = score_arrays(h, truth_a, valid, truth_h, truth_a, tv, s)
    assert r[4] == (n - 5) * (n - 1) and r[3] == pytest.approx((n - 5) * (n - 1) / n**2)
    assert np.isnan(r[7][0, 0]) and np.isfinite(r[7][10, 10])
    r = score_arrays(h, truth_a, ok, truth_h, truth_a, ok, s, margin=3)
    assert r[4] == (n - 6) ** 2
    r = score_arrays(h, truth_a, np.zeros((n, n), bool), truth_h, truth_a, ok, s)
    assert np.isnan(r[0]) and r[3] == 0.0


def test_truth_misses_and_bad_albedo(device):
    v, t, a = grid_mesh(5.0, 3, lambda x, y: 0 * x, lambda x, y: 1 + 0 * x)
    m = LMap(np.zeros(3), np.eye(3), 1.0, 8)  # wider than the 10 m plane
    tr = truth_for_lmap(m, (v, t, a), device=device)
    x1, x2 = m.coordinates()
    assert tr.hit[(np.abs(x1) <= 4) & (np.abs(x2) <= 4)].all()
    assert not tr.hit[(np.abs(x1) >= 6) | (np.abs(x2) >= 6)].any()
    sc = score_lmap(m, (v, t, a), device=device)
    assert sc.valid_fraction == pytest.approx(tr.hit.mean())
    with pytest.raises(ValueError, match="albedo has"):
        truth_for_lmap(m, (v, t, a[:-1]), device=device)
