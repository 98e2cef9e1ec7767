"""Integration: images from the renderer (issue 3) extracted onto an L-map built on the truth terrain.

The solver side never imports the renderer; this test does, to check that both sides agree on the
camera, photometry, albedo and shadow conventions.
"""

from __future__ import annotations

import numpy as np
import pytest

from spcwarp.core.camera import Camera
from spcwarp.io.images import ImageMeta, SensorModel
from spcwarp.lmap.extract import FLAG_SHADOWED, FLAG_UNLIT, extract, predict_brightness, select_images
from spcwarp.lmap.grid import create_lmap, shape_bvh
from spcwarp.lmap.truth import truth_for_lmap

render = pytest.importorskip("spcwarp.render.raycast")
scenegen = pytest.importorskip("spcwarp.scene.generate")

GAIN, BG = 2000.0, 15.0


def views(n, *, incidence=50.0, rng=None):
    rng = rng or np.random.default_rng(0)
    out = []
    for k in range(n):
        az = np.radians(45.0 + 90.0 * k + rng.uniform(-10, 10))
        inc = np.radians(incidence + rng.uniform(-10, 10))
        sun = np.array([np.sin(inc) * np.cos(az), np.sin(inc) * np.sin(az), np.cos(inc)])
        emi = np.radians(rng.uniform(0, 30))
        caz = rng.uniform(0, 2 * np.pi)
        d = np.array([np.sin(emi) * np.cos(caz), np.sin(emi) * np.sin(caz), np.cos(emi)])
        cam = Camera.look_at(2500.0 * d, [0.0, 0.0, 0.0], up=[0, 1, 0], focal_length=0.05, pixel_pitch=1e-5,
                             width=96, height=96)  # fmt: skip
        out.append((cam, sun))
    return out


def test_rendered_terrain_extracts_to_the_predicted_brightness(device):
    body = scenegen.terrain(seed=3, size=48.0, spacing=0.25, roughness_rms=0.02, boulder_density=0.0)
    model = body.bvh(device)  # the terrain TriangleMesh's cached render BVH
    settings = render.RenderSettings(samples=3, noise=False)
    pairs, shadow_truth = [], []
    sensor = SensorModel(bit_depth=0, read_noise=0.0, electrons_per_dn=0.0, background=BG, gain=GAIN)
    for k, (cam, sun) in enumerate(views(4) + views(3, incidence=78.0)):
        out = render.render_radiance(model, cam, sun, photometric_model="gaskell", settings=settings)
        img = GAIN * out["radiance"].numpy() + BG
        meta = ImageMeta(name=f"v{k}", time_s=0.0, camera=cam, sun_direction=sun, sensor=sensor)
        pairs.append((img, meta))
        shadow_truth.append(out["shadow_code"].numpy())
    lm = create_lmap(body, np.array([0.0, 0.0, 5.0]), scale=0.5, half_size=16, device=device)
    truth = truth_for_lmap(lm, body, device=device)
    assert truth.hit.all() and truth.subsamples == 2
    lm = lm.replace(heights=truth.heights - truth.heights[16, 16], albedo=truth.albedo / truth.albedo.mean())
    sel = select_images(lm, [p[1] for p in pairs])
    assert all(s.accepted for s in sel[:4]), [s.reason for s in sel]
    ex = extract(lm, pairs, shape=shape_bvh(body, origin=lm.center, device=device), device=device)
    pred = predict_brightness(lm, ex, GAIN * truth.albedo.mean(), BG, device=device)
    ok = ex.valid.astype(bool)
    ok[4:] = False  # brightness is compared at incidence 40-60 deg only
    assert ok[:4].mean() > 0.9
    rel = np.abs(ex.brightness - pred)[ok] / (pred[ok] - BG)
    # sub-pixel facets shade differently from the map-scale slope: a few per cent at most
    assert np.median(rel) < 0.005 and np.percentile(rel, 95) < 0.05
    # shadows agree with the renderer's truth layer at the image pixel each map point falls in
    agree, total = 0, 0
    pts = lm.heights_to_points().reshape(-1, 3)
    for k, (_img, meta) in enumerate(pairs):
        pix = meta.camera.project(pts)
        col = np.floor(pix[:, 0]).astype(int).clip(0, 95)
        row = np.floor(pix[:, 1]).astype(int).clip(0, 95)
        rendered_dark = shadow_truth[k][row, col] != 0
        mine = ((ex.flags[k] & (FLAG_SHADOWED | FLAG_UNLIT)) != 0).ravel()
        agree += int((rendered_dark == mine).sum())
        total += mine.size
    assert agree / total > 0.97
    assert (ex.flags[4:] & FLAG_SHADOWED).astype(bool).mean() > 0.03  # low Sun: real shadows to compare
