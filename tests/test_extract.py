"""Extraction / ortho-rectification: analytic planes, footprint averaging, occlusion, shadow, frame masks.

Test images are made here by a float64 numpy ray caster onto planes (no renderer involved).
"""

from __future__ import annotations

import numpy as np
import pytest

from spcwarp.core.camera import Camera
from spcwarp.core.lmaptype import LMap
from spcwarp.core.reference import reflectance_reference
from spcwarp.io.images import ImageMeta, SensorModel
from spcwarp.lmap.extract import (
    FLAG_HIDDEN,
    FLAG_OUT_OF_FRAME,
    FLAG_SATURATED,
    FLAG_SHADOWED,
    FLAG_UNLIT,
    ExtractionSettings,
    ImageStack,
    SelectionSettings,
    accepted_indices,
    extract,
    extract_many,
    predict_brightness,
    select_images,
)
from spcwarp.lmap.grid import MapSurface, map_axes, shape_bvh
from spcwarp.lmap.reference import extract_reference, predict_brightness_reference

GAIN, BG = 1000.0, 10.0


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def sun_at(elevation_deg, azimuth_deg=0.0):
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def meta_for(cam, sun, *, sensor=None, name="img"):
    return ImageMeta(
        name=name, time_s=0.0, camera=cam, sun_direction=unit(sun), sensor=sensor or SensorModel(bit_depth=0)
    )


def plane_image(cam, sun, albedo_fn, *, model=0):
    """Float64 image of the plane z = 0 with albedo albedo_fn(x, y): GAIN a R + BG at pixel centres."""
    px = cam.pixel_centers().reshape(-1, 2)
    d = cam.rays(px)
    t = -cam.position[2] / d[:, 2]
    p = cam.position + t[:, None] * d
    e = -d
    r = reflectance_reference(model, sun[2], e[:, 2], np.arccos(np.clip(e @ sun, -1, 1)))
    return (GAIN * albedo_fn(p[:, 0], p[:, 1]) * r + BG).reshape(cam.height, cam.width)


def nadir_camera(height, gsd, size, *, xy=(0.0, 0.0)):
    """Camera above (xy, 0) at ``height`` looking down, ground sample distance ``gsd`` at the plane."""
    f = 0.05
    return Camera.look_at(
        [xy[0], xy[1], height], [xy[0], xy[1], 0.0], up=[0, 1, 0], focal_length=f,
        pixel_pitch=gsd * f / height, width=size, height=size,
    )  # fmt: skip


def test_plane_extraction_matches_analytic(device):
    q, s = 12, 1.0
    m = LMap(np.zeros(3), np.eye(3), s, q)
    sun = sun_at(50.0, 30.0)

    def albedo(x, y):
        return 1.0 + 0.2 * np.sin(x / 12.0) * np.cos(y / 8.0)

    cams = [
        Camera.look_at([60.0, -40.0, 300.0], [0, 0, 0], up=[0, 1, 0], focal_length=0.05,
                       pixel_pitch=2.4e-4, width=60, height=60),
        Camera.look_at([-50.0, 10.0, 250.0], [2, 1, 0], up=[1, 0, 0], focal_length=0.05,
                       pixel_pitch=0.5e-4, width=200, height=200),
    ]  # fmt: skip
    pairs = [(plane_image(c, sun, albedo), meta_for(c, sun)) for c in cams]
    ex = extract(m, pairs, device=device)
    assert ex.brightness.shape == (2, 25, 25) and ex.valid.all()
    assert ex.subsamples[0] == 1 and ex.subsamples[1] >= 3  # coarse image: one tap; fine: footprint
    x1, x2 = m.coordinates()
    for k, cam in enumerate(cams):
        e = unit(cam.position - m.heights_to_points().reshape(-1, 3)).reshape(25, 25, 3)
        np.testing.assert_allclose(ex.view[k], e, atol=2e-6)
        alpha = np.arccos(np.clip(e @ sun, -1, 1))
        np.testing.assert_allclose(ex.phase[k], alpha, atol=2e-5)
        np.testing.assert_allclose(ex.sun[k], sun, atol=1e-6)
        expect = GAIN * albedo(x1, x2) * reflectance_reference(0, sun[2], e[..., 2], alpha) + BG
        # the image is point-sampled at its pixel centres and interpolated: agree to ~0.3 %
        np.testing.assert_allclose(ex.brightness[k], expect, rtol=3e-3)
        # predicted map brightness with the true albedo and slopes reproduces the extraction
        truth = m.replace(albedo=albedo(x1, x2))
        pred = predict_brightness(truth, ex, GAIN, BG, device=device)
        np.testing.assert_allclose(pred[k], expect, rtol=2e-5)


def test_kernel_matches_float64_reference(device):
    """Projection and footprint sampling on a tilted map with relief, against the numpy reference."""
    q = 10
    axes = map_axes(unit([0.2, -0.3, 1.0]))
    x = np.arange(-q, q + 1) * 0.8
    h = 1.5 * np.sin(x[None, :] / 3.0) * np.cos(x[:, None] / 5.0)
    m = LMap(np.array([3.0, -2.0, 1.0]), axes, 0.8, q, heights=h)
    rng = np.random.default_rng(3)
    sun = unit([0.4, 0.1, 1.0])
    sensor = SensorModel(read_noise=2.0, electrons_per_dn=15.0, bit_depth=12, saturation=3000.0)
    pairs = []
    for k, (pos, pitch, size) in enumerate(
        [
            ((40.0, 20.0, 200.0), 2e-4, 48),
            ((-30.0, 5.0, 150.0), 0.35e-4, 150),
            ((10.0, -60.0, 120.0), 1e-4, 40),
        ]
    ):
        cam = Camera.look_at(np.array(pos) + m.center, m.center + [4.0, 0, 0], up=[0, 1, 0],
                             focal_length=0.05, pixel_pitch=pitch, width=size, height=size)  # fmt: skip
        yy, xx = np.mgrid[0:size, 0:size]
        img = 1500 + 800 * np.sin(xx / 3.1 + k) * np.cos(yy / 4.3) + rng.normal(0, 30, (size, size))
        img[:3, :3] = 3500.0  # saturated corner
        pairs.append((img.astype(np.float32), meta_for(cam, sun, sensor=sensor, name=f"i{k}")))
    cfg = ExtractionSettings(check_hidden=False, check_shadow=False)
    ex = extract(m, pairs, settings=cfg, device=device)
    ref = extract_reference(m, pairs, settings=cfg)
    np.testing.assert_array_equal(ex.subsamples, ref.subsamples)
    assert ex.subsamples.max() > 1
    np.testing.assert_array_equal(ex.flags, ref.flags)
    assert (ex.flags & FLAG_OUT_OF_FRAME).any() and ex.valid.any()  # the third camera sees part of the map
    ok = ex.valid.astype(bool)
    np.testing.assert_allclose(ex.brightness[ok], ref.brightness[ok], rtol=1e-4, atol=0.05)
    np.testing.assert_allclose(ex.sigma[ok], ref.sigma[ok], rtol=1e-4)
    np.testing.assert_allclose(ex.view, ref.view, atol=1e-5)
    np.testing.assert_allclose(ex.phase, ref.phase, atol=1e-4)
    np.testing.assert_allclose(ex.gsd, ref.gsd)
    # the sigma of a single tap is the sensor's noise at that DN
    k1 = int(np.argmin(ex.subsamples))
    assert ex.subsamples[k1] == 1
    np.testing.assert_allclose(
        ex.sigma[k1][ok[k1]], sensor.sigma(ex.brightness[k1][ok[k1]].astype(np.float64)), rtol=1e-5
    )


def test_footprint_average_versus_single_tap(device):
    """A pattern finer than the map pixel: the footprint average gives its mean, one tap does not."""
    q, s = 5, 1.0
    m = LMap(np.zeros(3), np.eye(3), s, q)
    sun = sun_at(90.0)
    cam = nadir_camera(400.0, s / 8, 112)

    def pattern(x, y):
        return 1.0 + 0.5 * np.cos(2 * np.pi * x / (s / 2))  # period s / 2 = 4 image pixels

    pairs = [
        (plane_image(cam, sun, pattern), meta_for(cam, sun, sensor=SensorModel(bit_depth=0, read_noise=4.0)))
    ]
    ex = extract(m, pairs, device=device)
    one = extract(m, pairs, settings=ExtractionSettings(footprint=False), device=device)
    assert ex.subsamples[0] == 8 and one.subsamples[0] == 1
    x1, _ = m.coordinates()
    e = unit(cam.position - m.heights_to_points().reshape(-1, 3)).reshape(2 * q + 1, 2 * q + 1, 3)
    r = reflectance_reference(0, 1.0, e[..., 2], np.arccos(e[..., 2]))
    mean = GAIN * 1.0 * r + BG  # the pattern's mean over any whole number of periods
    np.testing.assert_allclose(ex.brightness[0], mean, rtol=2e-3)
    tap = one.brightness[0]
    assert np.all(np.abs(tap - mean) > 0.2 * GAIN * 0.5 * 0.5)  # one tap sees the pattern's phase
    # footprint sigma: the noise of the mean of ~64 image pixels
    np.testing.assert_allclose(ex.sigma[0], np.sqrt(16.0 + ex.brightness[0] / 20.0) / 8.0, rtol=0.02)
    np.testing.assert_allclose(one.sigma[0], np.sqrt(16.0 + one.brightness[0] / 20.0), rtol=1e-6)


def block_map(q=15, s=1.0, height=4.0, half=3):
    x = np.arange(-q, q + 1) * s
    h = np.where((np.abs(x)[None, :] <= half) & (np.abs(x)[:, None] <= half), height, 0.0)
    return LMap(np.zeros(3), np.eye(3), s, q, heights=h)


def test_block_shadow_and_hidden(device):
    """A 4 m block: its shadow (Sun 30 deg from +x) and the ground it hides (camera 35 deg from -x)."""
    m = block_map()
    x1, x2 = m.coordinates()
    sun = sun_at(30.0, 0.0)
    el = np.radians(35.0)
    w = 3000.0 * np.array([-np.cos(el), 0.0, np.sin(el)])
    cam = Camera.look_at(
        w, [0, 0, 0], up=[0, 0, 1], focal_length=0.1, pixel_pitch=2e-5, width=128, height=128
    )
    img = np.full((128, 128), 500.0)
    surface = MapSurface(m, device=device)
    ex = extract(m, [(img, meta_for(cam, sun))], surface=surface, device=device)
    f = ex.flags[0]
    assert not (f & FLAG_OUT_OF_FRAME).any()
    shadowed = (f & FLAG_SHADOWED) != 0
    hidden = (f & FLAG_HIDDEN) != 0
    core = np.abs(x2) <= 3
    # shadow: ground from x1 = -3 - 4 / tan 30 = -9.93 to the block's foot (x1 = -4)
    assert shadowed[core & (x1 >= -9) & (x1 <= -5)].all()
    assert not shadowed[(x1 <= -11) | (np.abs(x2) >= 5) | (x1 >= 4)].any()
    # hidden: ground from the foot (x1 = 4) to x1 = 3 + 4 / tan 35 = 8.71
    assert hidden[core & (x1 >= 5) & (x1 <= 8)].all()
    assert not hidden[(x1 >= 10) | (np.abs(x2) >= 5) | (x1 <= -5)].any()
    assert not (hidden | shadowed)[(np.abs(x1) <= 2) & (np.abs(x2) <= 2)].any()  # the block's top
    # refit: with the block removed, nothing is hidden or shadowed
    flat = m.replace(heights=np.zeros_like(m.heights))
    surface.update(flat.heights)
    ex2 = extract(flat, [(img, meta_for(cam, sun))], surface=surface, device=device)
    assert ex2.valid.all()


def global_shape_with_wall():
    """Plane z = 0 over [-200, 200]^2 plus a 20 m wall at 30 <= x <= 40 (all y in [-100, 100])."""
    import trimesh

    v = np.array([[-200, -200, 0], [200, -200, 0], [200, 200, 0], [-200, 200, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    box = trimesh.creation.box(extents=[10.0, 200.0, 20.0])
    bv = np.asarray(box.vertices) + [35.0, 0.0, 10.0]
    return np.vstack([v, bv]), np.vstack([f, np.asarray(box.faces) + 4])


def test_global_shape_shadows_outside_but_not_inside_the_footprint(device):
    q = 10
    x = np.arange(-q, q + 1, dtype=float)
    pit = (np.abs(x)[None, :] <= 4) & (np.abs(x)[:, None] <= 4)
    m = LMap(np.zeros(3), np.eye(3), 1.0, q, heights=np.where(pit, -3.0, 0.0))
    x1, x2 = m.coordinates()
    cam = nadir_camera(500.0, 0.8, 64)
    img = np.full((64, 64), 300.0)
    high, low = sun_at(60.0), sun_at(20.0)
    pairs = [(img, meta_for(cam, high)), (img, meta_for(cam, low))]
    shape = shape_bvh(global_shape_with_wall(), origin=np.array([1.0, 2.0, 0.0]), device=device)
    ex = extract(m, pairs, shape=shape, device=device)
    sh = (ex.flags & FLAG_SHADOWED) != 0
    # high Sun: the wall's shadow ends at x = 30 - 20 / tan 60 = 18.5 (outside the map); the global
    # plane lies 3 m above the pit floor but inside the footprint, so it must not shadow the floor
    floor_lit = pit & (x1 <= 2) & (np.abs(x2) <= 3)
    assert not sh[0][floor_lit].any()
    assert not sh[0][~pit & ((np.abs(x1) >= 6) | (np.abs(x2) >= 6))].any()
    assert sh[0][pit & (x1 == 4) & (np.abs(x2) <= 3)].all()  # pit floor at the east wall
    # low Sun: the wall shadows the whole map (shadow to x = 30 - 20 / tan 20 = -25)
    unlit = (ex.flags & FLAG_UNLIT) != 0  # pit walls facing away from the Sun (no shadow ray cast)
    assert sh[1][~unlit[1]].all() and not unlit[1][~pit & (np.abs(x1) >= 6)].any()
    # a map 0.5 m below the global plane everywhere: rays leave the plane from below just outside the
    # footprint (back faces) and must not count; the Sun from -x at 20 deg misses the wall
    sunk = m.replace(heights=np.full_like(m.heights, -0.5))
    ex_sunk = extract(sunk, [(img, meta_for(cam, sun_at(20.0, 180.0)))], shape=shape, device=device)
    assert ex_sunk.valid.all()
    # without the global shape only the pit casts shadows
    ex_local = extract(m, pairs, device=device)
    assert not ((ex_local.flags[1] & FLAG_SHADOWED) != 0)[~pit & (np.abs(x1) >= 6)].any()


def test_out_of_frame_and_saturation(device):
    m = LMap(np.zeros(3), np.eye(3), 1.0, 8)
    x1, _ = m.coordinates()
    sun = sun_at(60.0)
    cam = nadir_camera(200.0, 1.0, 20, xy=(8.5, 0.0))  # sees x in [-1.5, 18.5]
    img = np.full((20, 20), 200.0)
    img[:, 7:] = 4095.0  # saturated columns of a 12-bit sensor (sample = x + 1.5: x >= 5.5)
    meta = meta_for(cam, sun, sensor=SensorModel(bit_depth=12))
    ex = extract(m, [(img, meta)], device=device)
    oof = (ex.flags[0] & FLAG_OUT_OF_FRAME) != 0
    assert oof[x1 <= -2].all() and not oof[x1 >= -1].any()
    assert (ex.brightness[0][oof] == 0).all()
    # saturated: x1 >= 6 sample columns >= 7; x1 <= 4 only columns <= 6
    sat = (ex.flags[0] & FLAG_SATURATED) != 0
    assert sat[x1 >= 6].all() and not sat[(x1 <= 4) & ~oof].any()


def test_many_maps_in_one_launch_equal_single_extractions(device):
    rng = np.random.default_rng(7)
    maps = [
        block_map(q=6, s=1.0, height=2.0, half=2),
        LMap(
            np.array([4.0, -3.0, 0.5]),
            map_axes(unit([0.1, 0.2, 1.0])),
            0.7,
            4,
            heights=rng.normal(0, 0.1, (9, 9)),
        ),
    ]
    sun = sun_at(45.0, 100.0)
    pairs = []
    for k in range(3):
        cam = Camera.look_at([30.0 * k - 20, 15.0, 150.0], [1.0, 0, 0], up=[0, 1, 0], focal_length=0.05,
                             pixel_pitch=1.2e-4, width=64, height=64)  # fmt: skip
        pairs.append((rng.uniform(100, 900, (64, 64)), meta_for(cam, sun)))
    stack = ImageStack(pairs, device=device)
    indices = [[0, 2], [1, 2, 0]]
    shape = shape_bvh(global_shape_with_wall(), device=device)
    many = extract_many(maps, stack, indices, shape=shape)
    for m, ix, got in zip(maps, indices, many, strict=True):
        one = extract(m, stack, ix, shape=shape)
        assert list(got.image_indices) == ix
        for key in ("brightness", "sigma", "valid", "flags", "view", "phase"):
            np.testing.assert_array_equal(getattr(got, key), getattr(one, key), err_msg=key)


def test_predict_brightness_kernel_matches_reference(device):
    rng = np.random.default_rng(11)
    q = 6
    n = 2 * q + 1
    m = LMap(
        np.zeros(3),
        np.eye(3),
        1.0,
        q,
        heights=rng.normal(0, 0.3, (n, n)),
        albedo=rng.uniform(0.7, 1.3, (n, n)),
    )
    sun = sun_at(40.0, 60.0)
    cams = [Camera.look_at([a, 20.0, 120.0], [0, 0, 0], up=[0, 1, 0], focal_length=0.05, pixel_pitch=1e-4,
                           width=64, height=64) for a in (-40.0, 0.0, 50.0)]  # fmt: skip
    pairs = [(np.full((64, 64), 100.0), meta_for(c, sun)) for c in cams]
    ex = extract(m, pairs, device=device)
    gain, bg = np.array([900.0, 1000.0, 1100.0]), np.array([5.0, 0.0, 12.0])
    for model in ("gaskell", "lambert", "lommel-seeliger", "lunar-lambert"):
        got = predict_brightness(m, ex, gain, bg, model=model, device=device)
        ref = predict_brightness_reference(m, ex, gain, bg, model=model)
        np.testing.assert_allclose(got, ref, rtol=2e-5, atol=1e-3)
    slopes = rng.normal(0, 0.2, (2, n, n))
    np.testing.assert_allclose(
        predict_brightness(m, ex, gain, bg, slopes=slopes, device=device),
        predict_brightness_reference(m, ex, gain, bg, slopes=slopes),
        rtol=2e-5,
        atol=1e-3,
    )


def test_one_prediction_function_and_kernel_on_device_arrays(device):
    """The prediction of the outer iteration (device arrays in the kernels' layout, written in place)
    is the function and kernel of the figures and tests, and matches the float64 reference."""
    import pathlib

    import warp as wp

    from spcwarp.lmap import slopes as S
    from spcwarp.lmap.extract import predict_brightness as predict_from_extract

    assert predict_from_extract is S.predict_brightness
    kernels = pathlib.Path(__file__).resolve().parents[1] / "kernels" / "lmap"
    assert sum(f.read_text().count("def predict_kernel(") for f in kernels.glob("*.py")) == 1
    rng = np.random.default_rng(12)
    q, n, k = 5, 11, 3
    maps, exts = [], []
    sun = sun_at(35.0, 80.0)
    cams = [Camera.look_at([a, -15.0, 130.0], [0, 0, 0], up=[0, 1, 0], focal_length=0.05, pixel_pitch=1e-4,
                           width=64, height=64) for a in (-30.0, 10.0, 45.0)]  # fmt: skip
    pairs = [(np.full((64, 64), 100.0), meta_for(c, sun)) for c in cams]
    for _ in range(2):
        m = LMap(np.zeros(3), np.eye(3), 1.0, q, heights=rng.normal(0, 0.3, (n, n)),
                 albedo=rng.uniform(0.7, 1.3, (n, n)))  # fmt: skip
        maps.append(m)
        exts.append(extract(m, pairs, device=device))
    gain = rng.uniform(900, 1100, (2, k))
    bg = rng.uniform(0, 10, (2, k))
    p = n * n
    out = wp.zeros((2, k, p), dtype=wp.float32, device=device)
    got = S.predict_brightness(
        wp.array(np.stack([e.sun for e in exts]), dtype=wp.vec3, device=device),
        wp.array(np.stack([e.view.reshape(k, p, 3) for e in exts]), dtype=wp.vec3, device=device),
        wp.array(np.stack([np.moveaxis(m.finite_difference_slopes(), 0, -1).reshape(p, 2) for m in maps])
                 .astype(np.float32), dtype=wp.vec2, device=device),
        wp.array(np.stack([m.albedo.ravel() for m in maps]).astype(np.float32), dtype=wp.float32, device=device),
        wp.array(gain.astype(np.float32), dtype=wp.float32, device=device),
        wp.array(bg.astype(np.float32), dtype=wp.float32, device=device),
        model=wp.array(np.zeros((2, k), np.int32), dtype=wp.int32, device=device),
        out=out,
    )  # fmt: skip
    assert got is out
    for i, (m, ex) in enumerate(zip(maps, exts, strict=True)):
        ref = predict_brightness_reference(m, ex, gain[i], bg[i], model="gaskell")
        np.testing.assert_allclose(got.numpy()[i].reshape(k, n, n), ref, rtol=2e-5, atol=1e-3)


def test_extraction_plan_and_sample_stack(device):
    """The vectorised footprint tables equal footprint_geometry pair by pair; padding slots stay invalid."""
    from spcwarp.lmap.extract import ExtractionPlan, SampleStack, _subsamples, footprint_geometry

    rng = np.random.default_rng(13)
    sun = sun_at(50.0, 20.0)
    cams = [nadir_camera(200.0, g, 48, xy=(x, 1.0)) for g, x in ((0.3, 0.0), (1.5, 2.0), (0.6, -1.0))]
    pairs = [(rng.uniform(100, 900, (48, 48)), meta_for(c, sun)) for c in cams]
    stack = ImageStack(pairs, device=device)
    maps = [
        LMap(np.array([1.0, 0.5, 0.0]), np.eye(3), 1.0, 4, heights=rng.normal(0, 0.5, (9, 9))),
        LMap(np.array([-1.0, 0.0, 0.0]), map_axes(unit([0.1, -0.2, 1.0])), 0.8, 4),
    ]
    cfg = ExtractionSettings()
    plan = ExtractionPlan(maps, stack, [[0, 1, 2], [2]], cfg, device=device)
    plan.update_footprints(np.array([m.heights[4, 4] for m in maps]))
    assert plan.kmax == 3 and list(plan.n_images) == [3, 1] and list(plan.image[1]) == [2, -1, -1]
    for mi, (m, ix) in enumerate(zip(maps, ([0, 1, 2], [2]), strict=True)):
        for k, kk in enumerate(ix):
            step, area, gsd = footprint_geometry(m, cams[kk])
            nsub = _subsamples(step, cfg)
            assert plan.subsamples[mi, k] == nsub
            assert plan.noise_scale[mi, k] == np.float32(1.0 / np.sqrt(max(1.0, area)) if nsub > 1 else 1.0)
            assert plan.gsd[mi, k] == pytest.approx(gsd, rel=1e-12)
    assert plan.subsamples.max() > 1  # the fine image is footprint-averaged
    samples = SampleStack(2, plan.kmax, 81, device=device)
    exts = extract_many(maps, stack, [[0, 1, 2], [2]])
    assert exts[1].n_images == 1 and exts[0].n_images == 3
    assert not samples.valid.numpy().any() and (samples.sigma.numpy() == 1.0).all()


def test_select_images_reasons():
    m = LMap(np.zeros(3), np.eye(3), 1.0, 10)

    def cam(pos, target=(0, 0, 0), pitch=1e-4, size=100):
        return Camera.look_at(
            pos, target, up=[0, 1, 0], focal_length=0.05, pixel_pitch=pitch, width=size, height=size
        )

    metas = [
        meta_for(cam([0, 0, 500.0]), sun_at(45.0)),  # GSD 1 m: accepted
        meta_for(cam([0, 0, 500.0], target=(80, 0, 0)), sun_at(45.0)),  # map off to the side
        meta_for(cam([0, 0, 500.0]), sun_at(-10.0)),  # Sun below the horizon
        meta_for(cam([0, 0, 500.0]), sun_at(5.0)),  # incidence 85 deg
        meta_for(cam([800.0, 0, 300.0], pitch=0.25e-4, size=200), sun_at(45.0)),  # emission 69 deg
        meta_for(cam([0, 0, 5000.0]), sun_at(45.0)),  # GSD 10 m
        meta_for(cam([0, 0, 100.0], pitch=0.5e-4, size=500), sun_at(45.0)),  # GSD 0.1 m
        meta_for(cam([0, 0, -500.0], target=(0, 0, -1000.0)), sun_at(45.0)),  # map behind the camera
    ]
    sel = select_images(m, metas)
    assert [s.index for s in sel] == list(range(8))
    reasons = [s.reason for s in sel]
    assert sel[0].accepted and reasons[0] == ""
    assert "out of frame" in reasons[1]
    assert "unlit" in reasons[2]
    assert "incidence" in reasons[3]
    assert "emission" in reasons[4]
    assert "too coarse" in reasons[5]
    assert "too fine" in reasons[6]
    assert "behind" in reasons[7]
    assert accepted_indices(sel) == [0]
    k, ok, why = sel[3]
    assert (k, ok) == (3, False) and why == reasons[3]
    np.testing.assert_allclose(sel[0].gsd_m, 1.0)
    np.testing.assert_allclose(sel[3].incidence_deg, 85.0)
    loose = select_images(m, metas, SelectionSettings(max_incidence_deg=89.0, resolution_factor=20.0))
    assert accepted_indices(loose) == [0, 3, 5, 6]
    with pytest.raises(ValueError):
        SelectionSettings(resolution_factor=0.5)


def test_bad_inputs(device):
    m = LMap(np.zeros(3), np.eye(3), 1.0, 3)
    cam = nadir_camera(100.0, 1.0, 16)
    meta = meta_for(cam, sun_at(45.0))
    with pytest.raises(ValueError, match="shape"):
        extract(m, [(np.zeros((8, 8)), meta)], device=device)
    bad = np.zeros((16, 16))
    bad[3, 3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        extract(m, [(bad, meta)], device=device)
    with pytest.raises(IndexError):
        extract(m, [(np.zeros((16, 16)), meta)], [3], device=device)
    empty = extract(m, [(np.zeros((16, 16)), meta)], [], device=device)
    assert empty.brightness.shape == (0, 7, 7)
