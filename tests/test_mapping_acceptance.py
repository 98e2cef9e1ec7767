"""Issue 4 acceptance: L-maps built from rendered images, scored against the scene's synthetic truth.

Lunar-style terrain (spcwarp.scene.generate), 12 images (Sun from 4 azimuths, incidence 30-70 deg,
emission 0-40 deg, image GSD = map scale s = 1 m), exact geometry, constraining heights from the
truth mesh smoothed to 8 m (``smooth_mesh``): a 99 x 99 map must reach height RMS <= 0.3 s and
albedo RMS <= 3 % without noise, height RMS <= 0.5 s with shot and read noise at SNR ~ 50; and an
asteroid (rubble pile) map must work too. The renderer is used only here, to make the images.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from spcwarp.core.camera import Camera
from spcwarp.core.mesh import TriangleMesh
from spcwarp.io.images import SensorModel
from spcwarp.io.usd import Scene, View
from spcwarp.lmap.grid import create_lmap
from spcwarp.lmap.mapping import MappingSettings, build_lmap, build_lmaps, smooth_mesh
from spcwarp.lmap.truth import score_lmap
from spcwarp.render.raycast import RenderSettings, render_scene
from spcwarp.scene.generate import Campaign, make_body, make_scene

NOISY = SensorModel(electrons_per_dn=2.0, read_noise=10.0)
"""SNR ~ 50 at the terrain's ~1500 DN: sqrt(1500 / 2 + 10^2) ~ 29 DN."""


def _render(scene: Scene, noise: bool) -> list:
    out = render_scene(scene, settings=RenderSettings(samples=2, noise=noise), device="cpu")
    return [(r.image, r.meta) for r in out]


def _smoothed(body: TriangleMesh, resolution: float) -> TriangleMesh:
    return TriangleMesh(smooth_mesh(body.vertices, body.triangles, resolution=resolution), body.triangles)


@pytest.fixture(scope="module")
def terrain_scene():
    scene = make_scene(
        "terrain", seed=0, size=200.0, campaign=Campaign(n_images=12, image_size=(192, 192), gsd_m=1.0)
    )
    return scene, _smoothed(scene.body, 8.0), _render(scene, False)


def _check_campaign(lmap, images, history):
    """The campaign is what the acceptance criterion asks for (at the map centre)."""
    inc, emi, az = [], [], []
    for k in history.selected:
        meta = images[k][1]
        s = lmap.axes @ meta.sun_direction
        e = lmap.axes @ (meta.camera.position - lmap.center)
        e /= np.linalg.norm(e)
        inc.append(math.degrees(math.acos(s[2])))
        emi.append(math.degrees(math.acos(e[2])))
        az.append(math.degrees(math.atan2(s[1], s[0])) % 360)
        assert abs(np.linalg.norm(meta.camera.position - lmap.center) * meta.camera.ifov - lmap.scale) < 0.1
    assert len(history.selected) >= 12
    assert 29 <= min(inc) and max(inc) <= 71
    assert max(emi) <= 41
    assert len({int(a // 90) for a in az}) >= 4


@pytest.mark.parametrize("noise", [False, True], ids=["noise-free", "snr50"])
def test_terrain_map_meets_acceptance(terrain_scene, noise, device):
    scene, smooth, images = terrain_scene
    if noise:
        scene = make_scene(
            "terrain",
            seed=0,
            size=200.0,
            campaign=Campaign(n_images=12, image_size=(192, 192), gsd_m=1.0, sensor=NOISY),
        )
        images = _render(scene, noise)
    lm0 = create_lmap(smooth, np.zeros(3), scale=1.0, half_size=49)
    lmap, history = build_lmap(lm0, images, smooth, settings=MappingSettings(), device=device)
    _check_campaign(lmap, images, history)
    before = score_lmap(lm0, scene.body)
    score = score_lmap(lmap, scene.body)
    print(f"terrain noise={noise} on {device}: {score.to_dict()} (start {before.height_rms_gsd:.3f} s)")
    assert lmap.size == 99
    assert score.valid_fraction > 0.95
    assert np.all(np.isfinite(lmap.heights)) and np.all(np.isfinite(lmap.albedo))
    assert score.height_rms_gsd <= (0.5 if noise else 0.3)
    assert score.height_rms_gsd < 0.5 * before.height_rms_gsd  # the images, not h_c, made the heights
    if not noise:
        assert score.albedo_rms <= 0.03
    # the history: residual down, height changes shrinking, noise-level residuals with noise
    it = history.iterations
    assert it[-1].residual_rms < it[0].residual_rms
    assert it[-1].height_change_rms_gsd < it[0].height_change_rms_gsd
    if noise:
        assert it[-1].residual_rms < 2.0


def _local_views(body: TriangleMesh, lmap, *, n: int, sensor: SensorModel) -> list[View]:
    """12 views around one surface point: Sun from 4 azimuths at incidence 30-70, emission 0-40 deg."""
    rng = np.random.default_rng(1)
    f, pitch = 0.12, 12e-6
    distance = lmap.scale / (pitch / f)
    views = []
    for k in range(n):
        inc = math.radians(30 + 40 * ((7 * k) % n) / (n - 1))
        az = math.radians(45 + 90 * (k % 4) + rng.uniform(-10, 10))
        emi = math.radians(40 * ((5 * k) % n) / (n - 1))
        caz = rng.uniform(0, 2 * math.pi)
        u1, u2, u3 = lmap.axes
        sun = math.cos(inc) * u3 + math.sin(inc) * (math.cos(az) * u1 + math.sin(az) * u2)
        vd = math.cos(emi) * u3 + math.sin(emi) * (math.cos(caz) * u1 + math.sin(caz) * u2)
        cam = Camera.look_at(
            lmap.center + distance * vd,
            lmap.center,
            up=u3 if abs(vd @ u3) < 0.9 else u2,
            focal_length=f,
            pixel_pitch=pitch,
            width=192,
            height=192,
        )
        views.append(View(name=f"v{k:02d}", time_s=float(k), camera=cam, sun_direction=sun, sensor=sensor))
    return views


def test_rubble_pile_map_works():
    body = make_body("rubble-pile", seed=0, resolution=7)
    smooth = _smoothed(body, 8.0)
    d = np.array([0.3, 0.8, 0.5])
    truth_map = create_lmap(body, 2000.0 * d / np.linalg.norm(d), scale=1.0, half_size=49)
    scene = Scene(body, _local_views(body, truth_map, n=12, sensor=SensorModel()))
    images = _render(scene, False)
    lm0 = create_lmap(smooth, truth_map.center, scale=1.0, half_size=49)
    lmap, history = build_lmap(lm0, images, smooth, settings=MappingSettings(), device="cpu")
    before = score_lmap(lm0, body)
    score = score_lmap(lmap, body)
    print(f"rubble pile: {score.to_dict()} (start {before.height_rms_gsd:.3f} s)")
    assert score.valid_fraction > 0.95
    assert score.height_rms_gsd <= 0.3
    assert score.albedo_rms <= 0.03
    assert score.height_rms_gsd < 0.5 * before.height_rms_gsd


def test_batched_maps_match_single_maps(terrain_scene):
    """build_lmaps over several maps in one launch per stage gives each map's single-map result."""
    scene, smooth, images = terrain_scene
    cfg = MappingSettings(max_iterations=3)
    maps0 = [
        create_lmap(smooth, np.array(c), scale=1.0, half_size=12) for c in ((-20.0, 0, 0), (15.0, 10.0, 0))
    ]
    batched, hb = build_lmaps(maps0, images, smooth, settings=cfg, device="cpu")
    for m0, mb, h in zip(maps0, batched, hb, strict=True):
        single, hs = build_lmap(m0, images, smooth, settings=cfg, device="cpu")
        assert len(hs.iterations) == len(h.iterations)
        np.testing.assert_allclose(mb.heights, single.heights, atol=2e-3 * m0.scale)
        np.testing.assert_allclose(mb.albedo, single.albedo, atol=2e-3)
        assert score_lmap(mb, scene.body).height_rms_gsd < 0.3


def test_pixels_without_samples_keep_nominal_values_never_nan(terrain_scene, device):
    """Saturate a patch of every image: the map pixels there have no usable sample, get flagged
    (valid False), keep the nominal albedo, and their heights come from the integration (finite)."""
    from spcwarp.lmap.extract import FLAG_SATURATED, extract

    scene, smooth, images = terrain_scene
    lm0 = create_lmap(smooth, np.zeros(3), scale=1.0, half_size=12)
    burnt = []
    for img, meta in images:
        img = img.copy()
        s, l, _ = meta.camera.project(lm0.center[None])[0]
        rr, cc = np.mgrid[: img.shape[0], : img.shape[1]]
        img[(rr + 0.5 - l) ** 2 + (cc + 0.5 - s) ** 2 < 4.0**2] = meta.sensor.max_dn
        burnt.append((img, meta))
    ex = extract(lm0, burnt, shape=smooth, device=device)
    dead = ex.valid.sum(axis=0) < 3
    assert dead[12, 12] and dead.sum() > 4 and (ex.flags & FLAG_SATURATED).any()
    lmap, history = build_lmap(lm0, burnt, smooth, settings=MappingSettings(max_iterations=3), device=device)
    assert np.all(np.isfinite(lmap.heights)) and np.all(np.isfinite(lmap.albedo))
    assert not lmap.valid[dead].any() and lmap.valid[~dead].mean() > 0.95
    assert np.all(np.isinf(lmap.sigma_h[dead])) and np.all(np.isfinite(lmap.sigma_h[~dead & lmap.valid]))
    # flagged pixels keep the starting albedo (1), up to the mean-1 normalisation of the solved ones
    assert np.ptp(lmap.albedo[dead]) < 1e-9
    assert history.iterations[-1].solved_fraction == pytest.approx(1.0 - dead.mean(), abs=0.02)


@pytest.mark.parametrize("keep", [False, True], ids=["level-from-shape", "keep-level"])
def test_keep_level_holds_the_map_level_on_a_shape_that_sits_lower(terrain_scene, keep, device):
    """A map rebuilt on a shape 3 m below it keeps its level with ``keep_level``, else sinks to it.

    The map starts on the smoothed truth (the right level); the constraining shape is that mesh
    moved 3 m down, as a shape draped over maps sags between them. With the default w_c the
    integration takes the map's mean height from h_c alone. (``score_lmap`` removes the mean, so it
    scores the relief only.)
    """
    scene, smooth, images = terrain_scene
    start = create_lmap(smooth, np.array([-20.0, 0.0, 0.0]), scale=1.0, half_size=12, device=device)
    low = TriangleMesh(smooth.vertices - np.array([0.0, 0.0, 3.0]), smooth.triangles)
    cfg = MappingSettings(max_iterations=3, keep_level=keep)
    lmap, _ = build_lmap(start, images, low, settings=cfg, device=device)
    ok = start.valid & lmap.valid
    drop = float(np.mean(start.heights[ok]) - np.mean(lmap.heights[ok]))
    assert score_lmap(lmap, scene.body, device=device).height_rms_gsd < 0.3  # the relief either way
    if keep:
        assert abs(drop) < 1e-3, drop  # to the integration's tolerance
    else:
        assert drop > 2.5, drop
