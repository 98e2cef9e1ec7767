"""HRTM: a terrain patch from 25 overlapping L-maps that carry individual offsets and tilts (registration
errors) and noise; the averaging kernel against its float64 reference; seams at map borders."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import TriangleMesh
from spcwarp.gtm.hrtm import HRTMSettings, build_hrtm, tangent_axes
from spcwarp.gtm.reference import hrtm_sums_reference
from spcwarp.lmap.grid import cast_heights, create_lmap, shape_bvh

GSD = 1.0
HALF = 12
N = 61


@functools.lru_cache(maxsize=1)
def terrain() -> tuple[TriangleMesh, object]:
    """A 120 m patch at 0.5 m: two wave trains and 15 Gaussian hills and pits, and its BVH."""
    k = np.arange(-60.0, 60.25, 0.5)
    X, Y = np.meshgrid(k, k)
    rng = np.random.default_rng(3)
    Z = 2.0 * np.sin(X / 9.0) * np.cos(Y / 13.0) + 0.8 * np.sin((X + 2 * Y) / 4.0)
    for _ in range(15):
        cx, cy = rng.uniform(-60, 60, 2)
        w = rng.uniform(2, 6)
        Z += (
            rng.choice([-1, 1]) * rng.uniform(0.5, 2) * np.exp(-((X - cx) ** 2 + (Y - cy) ** 2) / (2 * w * w))
        )
    n = len(k)
    r, c = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    v00 = (r * n + c).ravel()
    tri = np.concatenate([np.stack([v00, v00 + 1, v00 + n + 1], 1), np.stack([v00, v00 + n + 1, v00 + n], 1)])
    mesh = TriangleMesh(np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1), tri)
    return mesh, shape_bvh(mesh, origin=np.zeros(3), device="cpu")


@functools.lru_cache(maxsize=1)
def maps() -> tuple[LMap, ...]:
    """25 maps of 25 x 25 pixels at 1 m on a 15 m grid (centres jittered by 2 m), each with its own
    offset (0.3 m RMS), tilt (5 mm/m RMS) and 5 cm noise: what registration leaves behind."""
    _, bvh = terrain()
    rng = np.random.default_rng(3)
    out = []
    for cx in np.arange(-30, 31, 15.0):
        for cy in np.arange(-30, 31, 15.0):
            lm = create_lmap(bvh, [cx + rng.uniform(-2, 2), cy + rng.uniform(-2, 2), 10.0], scale=GSD,
                             half_size=HALF, device="cpu")  # fmt: skip
            x1, x2 = lm.coordinates()
            bias = rng.normal(scale=0.3) + rng.normal(scale=0.005) * x1 + rng.normal(scale=0.005) * x2
            noise = rng.normal(scale=0.05, size=x1.shape)
            out.append(lm.replace(heights=lm.heights + bias + noise, sigma_h=np.full(x1.shape, 0.3)))
    return tuple(out)


def _detrended(err: np.ndarray, mask: np.ndarray) -> np.ndarray:
    yy, xx = np.nonzero(mask)
    a = np.stack([np.ones(xx.size), xx, yy], 1)
    c = np.linalg.lstsq(a, err[mask], rcond=None)[0]
    out = np.zeros_like(err)
    out[mask] = err[mask] - a @ c
    return out


def _borders(shape_n: int, scale: float) -> np.ndarray:
    """HRTM pixels within 1.5 pixels of some map's border."""
    g = (np.arange(shape_n) - shape_n // 2) * scale
    xx, yy = np.meshgrid(g, g)
    border = np.zeros((shape_n, shape_n), bool)
    for lm in maps():
        d = np.maximum(np.abs(xx - lm.center[0]), np.abs(yy - lm.center[1]))
        border |= np.abs(d - HALF * lm.scale) < 1.5 * scale
    return border


def test_hrtm_of_a_terrain_patch(device):
    """Acceptance: height RMS <= 0.15 GSD after removing mean and plane; no seams along map borders."""
    _, bvh = terrain()
    res = build_hrtm(list(maps()), center=[0.0, 0.0, 0.0], scale=GSD, size=N, axes=np.eye(3), device=device)
    h = res.hrtm
    assert h.size == N and h.scale == GSD and res.maps_used == 25
    assert 0 < res.constraints <= N * N / 50 and res.residual <= 1e-6
    truth, hit = cast_heights(bvh, np.zeros(3), np.eye(3), GSD, N // 2)
    mask = hit & h.valid
    assert mask.mean() > 0.95
    border = _borders(N, GSD) & mask
    inside = ~border & mask
    err = _detrended(h.heights - truth, mask)
    rms = float(np.sqrt(np.mean(err[mask] ** 2)))
    rms_border = float(np.sqrt(np.mean(err[border] ** 2)))
    rms_inside = float(np.sqrt(np.mean(err[inside] ** 2)))
    assert rms <= 0.15 * GSD, rms
    assert rms_border <= 1.05 * rms_inside, (rms_border, rms_inside)
    # the plain average of the maps' heights carries their offsets: twice the error, seams at borders
    avg = _detrended(res.average - truth, mask)
    rms_avg = float(np.sqrt(np.mean(avg[mask] ** 2)))
    assert rms_avg > 1.5 * rms
    # seams are steps of the error: compare the pixel-to-pixel error steps along borders and inside
    step_h, step_avg = _steps(err, mask), _steps(avg, mask)
    ratio_h = np.sqrt(np.mean(step_h[border] ** 2)) / np.sqrt(np.mean(step_h[inside] ** 2))
    ratio_avg = np.sqrt(np.mean(step_avg[border] ** 2)) / np.sqrt(np.mean(step_avg[inside] ** 2))
    assert ratio_h <= 1.1, ratio_h
    assert ratio_avg > 1.25, ratio_avg  # the measure does see seams


def _steps(err: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Largest error difference to the 4 neighbours (0 where a neighbour is outside ``mask``)."""
    out = np.zeros_like(err)
    for axis in (0, 1):
        d = np.abs(np.diff(err, axis=axis))
        ok = np.logical_and(
            np.take(mask, range(0, err.shape[axis] - 1), axis), np.take(mask, range(1, err.shape[axis]), axis)
        )
        d = np.where(ok, d, 0.0)
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis] = slice(0, -1)
        hi[axis] = slice(1, None)
        out[tuple(lo)] = np.maximum(out[tuple(lo)], d)
        out[tuple(hi)] = np.maximum(out[tuple(hi)], d)
    return out


def test_hrtm_finer_than_the_maps(device):
    _, bvh = terrain()
    res = build_hrtm(list(maps()), center=[5.0, -5.0, 0.0], scale=0.5, size=81, axes=np.eye(3), device=device)
    truth, hit = cast_heights(bvh, np.array([5.0, -5.0, 0.0]), np.eye(3), 0.5, 40)
    mask = hit & res.hrtm.valid
    err = _detrended(res.hrtm.heights - truth, mask)
    assert np.sqrt(np.mean(err[mask] ** 2)) <= 0.15 * GSD  # the maps' GSD bounds what can be resolved


def test_averaging_matches_float64_reference(device):
    sel = list(maps()[:6])
    s = HRTMSettings(constraint_stride=1, constraint_weight=1e6)  # the averaged heights come back as they are
    res = build_hrtm(
        sel, center=[-20.0, -20.0, 0.0], scale=GSD, size=31, axes=np.eye(3), settings=s, device=device
    )
    mean_h, slopes, weight = hrtm_sums_reference(sel, np.array([-20.0, -20.0, 0.0]), np.eye(3), GSD, 31)
    both = (weight > 0) & (res.weight > 0)
    assert both.sum() > 500
    assert np.count_nonzero((weight > 0) != (res.weight > 0)) <= 0.01 * both.sum()
    np.testing.assert_allclose(res.average[both], mean_h[both], atol=1e-4)
    np.testing.assert_allclose(res.weight[both], weight[both], rtol=1e-4)
    np.testing.assert_allclose(res.hrtm.slopes[0][both], slopes[..., 0][both], atol=1e-4)
    np.testing.assert_allclose(res.hrtm.slopes[1][both], slopes[..., 1][both], atol=1e-4)
    np.testing.assert_allclose(res.hrtm.heights[both], mean_h[both], atol=1e-3)


def test_tangent_frame_and_errors():
    a = tangent_axes(list(maps()), np.zeros(3), 30.0)
    assert a[2][2] > 0.99 and abs(np.linalg.det(a) - 1) < 1e-12
    with pytest.raises(SpcwarpError, match="size: must be an odd integer"):
        build_hrtm(list(maps()), center=[0.0, 0.0, 0.0], scale=1.0, size=64, device="cpu")
    with pytest.raises(SpcwarpError, match="no L-map covers"):
        build_hrtm(list(maps()), center=[500.0, 0.0, 0.0], scale=1.0, size=11, axes=np.eye(3), device="cpu")


def test_hrtm_build_cli(tmp_path, capsys):
    pytest.importorskip("rasterio")  # the GeoTIFF output is the optional extra spcwarp[geotiff]
    from test_gtm import make_project

    from spcwarp.cli.main import main
    from spcwarp.io.geotiff import read_geotiff

    mesh, bvh = terrain()
    work = make_project(tmp_path / "work", maps(), mesh)
    out = tmp_path / "hrtm.tif"
    figs = tmp_path / "figs"
    args = ["hrtm", "build", str(work), "--center", "0,0,0", "--scale", "1", "--size", "41", "--out", str(out),
            "--figures", str(figs), "--device", "cpu"]  # fmt: skip
    assert main(args) == 0
    assert "HRTM 41^2" in capsys.readouterr().out
    dem = read_geotiff(out).lmap
    assert dem.size == 41 and dem.metadata["maps_used"] >= 16 and dem.u3[2] > 0.99
    truth, hit = cast_heights(bvh, dem.center, dem.axes, 1.0, 20)
    m = hit & dem.valid
    err = _detrended(dem.heights - truth, m)
    assert np.sqrt(np.mean(err[m] ** 2)) <= 0.15 * GSD
    assert sorted(p.name for p in figs.iterdir()) == ["heights.png", "laplacian.png", "summary.json"]
    assert main(args) == 2  # outputs exist
    assert main([*args[:-6], "--size", "40", "--out", str(tmp_path / "b.tif")]) == 2
    assert "odd integer" in capsys.readouterr().err
