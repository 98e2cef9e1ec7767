"""Tests of landmark registration (spcwarp.geometry.register): the correlation kernels against a float64
numpy reference, the quadric peak on analytic surfaces, and registration of L-maps built from rendered
images in images whose cameras carry known pointing errors."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.mesh import TriangleMesh
from spcwarp.geometry.register import (
    FLAG_BAD_PEAK,
    FLAG_EDGE_PEAK,
    FLAG_LIMB,
    FLAG_LOW_CORRELATION,
    FLAG_NOT_VISIBLE,
    FLAG_OFF_IMAGE,
    FLAG_TERMINATOR,
    REJECT_FLAGS,
    RegistrationSettings,
    ncc_surface,
    pairs_for,
    refine_peak,
    register,
)
from spcwarp.io.images import ImageMeta, SensorModel
from spcwarp.lmap.grid import create_lmap
from spcwarp.lmap.mapping import build_lmaps, smooth_mesh
from spcwarp.render.raycast import RenderSettings, render_scene, render_view
from spcwarp.scene.generate import Campaign, icosphere, make_scene


# ---------------------------------------------------------------------------------------------------
# float64 references
# ---------------------------------------------------------------------------------------------------
def _ncc_reference(t, e, tv, ev, min_count):
    """Two-pass float64 NCC of T[r, c] with E[r + b + R, c + a + R] over the pixels valid in both."""
    n, nn = t.shape[:2]
    r = (e.shape[1] - nn) // 2
    s = 2 * r + 1
    rho = np.empty((n, s, s))
    count = np.empty((n, s, s), np.int64)
    x_all = t.astype(np.float32).astype(np.float64)
    for b in range(-r, r + 1):
        for a in range(-r, r + 1):
            ys = e[:, b + r : b + r + nn, a + r : a + r + nn].astype(np.float32).astype(np.float64)
            m = tv & ev[:, b + r : b + r + nn, a + r : a + r + nn]
            for i in range(n):
                x, y = x_all[i][m[i]], ys[i][m[i]]
                count[i, b + r, a + r] = x.size
                if x.size < max(2, min_count):
                    v = -1.0
                else:
                    dx, dy = x - x.mean(), y - y.mean()
                    vx, vy = (dx * dx).sum(), (dy * dy).sum()
                    v = (
                        0.0
                        if vx <= 1e-9 * (x * x).sum() or vy <= 1e-9 * (y * y).sum()
                        else (dx * dy).sum() / np.sqrt(vx * vy)
                    )
                rho[i, b + r, a + r] = v
    return rho, count


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _perturbed(cam: Camera, pixels: float, rng) -> Camera:
    """The camera turned about an axis across the boresight by ``pixels`` IFOVs (an image shift of about that)."""
    ax = rng.normal(size=3)
    ax -= (ax @ cam.axes[2]) * cam.axes[2]
    return dataclasses.replace(cam, axes=cam.axes @ _rotation(ax, pixels * cam.ifov).T)


# ---------------------------------------------------------------------------------------------------
# kernels against references
# ---------------------------------------------------------------------------------------------------
def test_ncc_kernel_matches_float64_reference(device):
    rng = np.random.default_rng(4)
    n, nn, r = 4, 9, 3
    e = rng.normal(100.0, 10.0, size=(n, nn + 2 * r, nn + 2 * r))
    t = 0.5 * e[:, r + 1 : r + 1 + nn, r - 2 : r - 2 + nn] + rng.normal(0.0, 2.0, size=(n, nn, nn))
    tv = rng.random((n, nn, nn)) > 0.2
    ev = rng.random(e.shape) > 0.1
    e[2] = 7.0  # constant image: rho = 0, never NaN
    tv[3] = False
    tv[3, :2, :2] = True  # 4 template pixels: below min_count -> -1
    rho, count = ncc_surface(t, e, template_valid=tv, image_valid=ev, min_count=10, device=device)
    ref, ref_count = _ncc_reference(t, e, tv, ev, 10)
    np.testing.assert_array_equal(count, ref_count)
    np.testing.assert_allclose(rho, ref, rtol=0, atol=1e-9)
    assert np.all(rho[2] == 0.0) and np.all(rho[3] == -1.0)
    # the maxima of the two correlated rows sit at the shift (a, b) = (-2, 1) the template was cut at
    for i in (0, 1):
        assert np.unravel_index(np.argmax(rho[i]), rho[i].shape) == (1 + r, -2 + r)


def test_quadric_peak_is_exact_on_quadratic_surfaces(device):
    rng = np.random.default_rng(2)
    r = 4
    b, a = np.mgrid[-r : r + 1, -r : r + 1].astype(float)
    n = 20
    centre = rng.integers(-r + 1, r, size=(n, 2)) + rng.uniform(-0.49, 0.49, size=(n, 2))
    surfaces = []
    for i in range(n):
        h = rng.normal(size=(2, 2))
        neg_h = h @ h.T + 0.3 * np.eye(2)  # positive definite: the quadric has a maximum
        d = np.stack([a - centre[i, 0], b - centre[i, 1]])
        surfaces.append(0.8 - 0.5 * np.einsum("i...,ij,j...->...", d, neg_h, d) * 0.05)
    surf = np.array(surfaces)
    shift, peak, hessian, flags = refine_peak(surf, device=device)
    ok = np.array([abs(np.rint(c)).max() < r for c in centre])  # integer maximum not on the window edge
    np.testing.assert_allclose(shift[ok], centre[ok], atol=1e-9)
    assert np.all(flags[ok] == 0)
    assert np.all(peak == surf.reshape(n, -1).max(axis=1))
    assert np.all(np.linalg.eigvalsh(hessian[ok]) < 0)
    # a maximum on the window edge and a saddle are flagged, never NaN
    edge = 1.0 - 0.1 * ((a - r) ** 2 + b**2)
    saddle = np.zeros_like(a)  # the maximum sits on a ridge along a: the 3 x 3 quadric has none
    saddle[r - 1 : r + 2, r - 1 : r + 2] = [[0.99, 0.5, 0.99], [0.99, 1.0, 0.99], [0.99, 0.5, 0.99]]
    s2, _, _, f2 = refine_peak(np.stack([edge, saddle]), device=device)
    assert f2.tolist() == [FLAG_EDGE_PEAK, FLAG_BAD_PEAK]
    assert np.all(np.isfinite(s2))


def test_settings_and_pairs_are_checked():
    for bad in ({"search_radius": 0}, {"min_correlation": 2.0}, {"sigma_floor_px": 0.0},
                {"landmark_surface": "mesh"}, {"min_valid_fraction": 0.0}, {"gradient": "template"}):  # fmt: skip
        with pytest.raises(SpcwarpError):
            RegistrationSettings(**bad)
    lm = create_lmap(_flat_mesh(), [0.0, 0.0, 0.0], scale=1.0, half_size=3, device="cpu")
    cam = Camera.look_at(
        [0.0, 0.0, 100.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-3, width=32, height=32
    )
    meta = ImageMeta(name="a", time_s=0.0, camera=cam, sun_direction=[0.6, 0.0, 0.8])
    img = [(np.zeros((32, 32), np.float32), meta)]
    for pairs in ([[0, 1]], [[1, 0]], [[0, 0, 0]], [[0.5, 0]]):
        with pytest.raises(SpcwarpError):
            register([lm], img, np.array(pairs), None, device="cpu")
    assert len(register([lm], img, np.zeros((0, 2), int), None, device="cpu")) == 0


def _flat_mesh() -> TriangleMesh:
    x, y = np.meshgrid(np.linspace(-20, 20, 21), np.linspace(-20, 20, 21))
    v = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    idx = np.arange(441).reshape(21, 21)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return TriangleMesh(v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]))


# ---------------------------------------------------------------------------------------------------
# registration on a rendered terrain scene
# ---------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def terrain():
    """Six noise-free images (96 x 96, 0.5 m GSD) of a terrain patch and two L-maps built with the true
    cameras (Q = 16 and Q = 12, 0.5 m pixels) on the patch smoothed to 4 m."""
    scene = make_scene(
        "terrain", seed=3, size=60, resolution=0.25,
        campaign=Campaign(n_images=6, image_size=(96, 96), gsd_m=0.5),
    )  # fmt: skip
    rendered = render_scene(
        scene, device="cpu", progress=False, settings=RenderSettings(noise=False, samples=3, shading="smooth")
    )
    images = [(r.image, r.meta) for r in rendered]
    body = scene.body
    shape = TriangleMesh(smooth_mesh(body.vertices, body.triangles, resolution=4.0), body.triangles)
    starts = [
        create_lmap(shape, [0.0, 0.0, 0.0], scale=0.5, half_size=16, device="cpu"),
        create_lmap(shape, [4.0, -3.0, 0.0], scale=0.5, half_size=12, device="cpu"),
    ]
    maps, _ = build_lmaps(starts, images, shape, device="cpu")
    return SimpleNamespace(images=images, maps=maps, shape=shape, cams=[m.camera for _, m in images])


def _true_error(reg, cams):
    """Measured pixel minus the projection of each pair's landmark with the true camera."""
    return np.array(
        [reg.pixel[i] - cams[k].project(reg.point[i][None])[0, :2] for i, (_, k) in enumerate(reg.pairs)]
    )


def test_true_cameras_give_zero_shift(device, terrain):
    pairs = pairs_for(terrain.maps, [m for _, m in terrain.images])
    assert len(pairs) == 12  # both maps in all six images
    reg = register(terrain.maps, terrain.images, pairs, terrain.shape, device=device)
    assert reg.accepted.all(), [reg.reasons(i) for i in range(len(reg))]
    assert np.abs(reg.shift_map_px).max() < 0.15
    assert np.abs(reg.residual).max() < 0.1
    assert np.all(reg.correlation > 0.95)
    # gain and background of E = gain T + background: the sensor's (3000 DN, 20 DN), the albedo being
    # normalised to mean 1 on the maps
    gain = np.array([terrain.images[k][1].sensor.gain for k in reg.pairs[:, 1]])
    np.testing.assert_allclose(reg.gain, gain, rtol=0.1)
    assert np.all(np.abs(reg.background - 20.0) < 0.05 * gain)
    # information = covariance^-1, positive definite; covariance at least the floor
    floor2 = RegistrationSettings().sigma_floor_px ** 2
    assert np.all(np.linalg.eigvalsh(reg.covariance) >= floor2 * (1 - 1e-9))
    np.testing.assert_allclose(
        reg.information @ reg.covariance, np.tile(np.eye(2), (len(reg), 1, 1)), atol=1e-9
    )
    assert np.all(reg.n_valid > 0.5 * np.array([terrain.maps[m].valid.sum() for m in reg.pairs[:, 0]]))


def test_perturbed_cameras_measure_the_true_projection(device, terrain):
    rng = np.random.default_rng(1)
    cams = [_perturbed(c, rng.uniform(2.0, 4.0), rng) for c in terrain.cams]
    images = [
        (img, dataclasses.replace(meta, camera=c))
        for (img, meta), c in zip(terrain.images, cams, strict=True)
    ]
    # interleaved pairs of both map sizes, plus a repeated pair
    pairs = np.array([[k % 2, k // 2] for k in range(12)] + [[0, 3]])
    reg = register(terrain.maps, images, pairs, terrain.shape, device=device)
    assert reg.accepted.all(), [reg.reasons(i) for i in range(len(reg))]
    offset = np.linalg.norm(reg.predicted_pixel - (reg.pixel - _true_error(reg, terrain.cams)), axis=1)
    assert offset.min() > 1.5  # the cameras really are off by 2-4 pixels
    err = _true_error(reg, terrain.cams)
    assert np.abs(err).max() < 0.1, err
    np.testing.assert_allclose(reg.pixel[-1], reg.pixel[6], atol=1e-6)
    # batching: each map registered alone gives the same numbers
    for m in (0, 1):
        sel = np.flatnonzero(pairs[:, 0] == m)
        alone = register(terrain.maps[m : m + 1], images, pairs[sel] * [0, 1], terrain.shape, device=device)
        np.testing.assert_allclose(alone.pixel, reg.pixel[sel], atol=1e-6)
        np.testing.assert_allclose(alone.correlation, reg.correlation[sel], atol=1e-9)
    # the first pass alone (integer search + quadric, no image-plane refinement) is within a few tenths
    first = register(
        terrain.maps,
        images,
        pairs,
        terrain.shape,
        settings=RegistrationSettings(refine_iterations=0),
        device=device,
    )
    assert first.accepted.all() and np.abs(_true_error(first, terrain.cams)).max() < 0.3


def test_uncertainty_follows_the_noise(device, terrain):
    """With white noise added, the scatter of the measured locations matches the predicted covariance
    (which, counting the map's own model error as noise, is on the safe side: about 0.8 of it)."""
    img, meta = terrain.images[3]
    rng = np.random.default_rng(7)
    sigma = 0.8 * float(img.std())
    noisy = [(img + rng.normal(0.0, sigma, img.shape).astype(np.float32), meta) for _ in range(48)]
    pairs = np.stack([np.zeros(48, int), np.arange(48)], 1)
    cfg = RegistrationSettings(sigma_floor_px=1e-6)
    reg = register(terrain.maps, noisy, pairs, terrain.shape, settings=cfg, device=device)
    assert reg.accepted.all()
    scatter = np.cov(reg.pixel.T)
    predicted = reg.covariance.mean(axis=0)
    ratio = np.trace(scatter) / np.trace(predicted)
    assert 0.45 < ratio < 1.6, (scatter, predicted)  # 48 samples: the trace scatters by about 20 %
    assert np.all(reg.correlation < 0.95)
    # the floor adds in quadrature
    floored = register(terrain.maps, noisy[:2], pairs[:2], terrain.shape, device=device)
    np.testing.assert_allclose(
        floored.covariance, reg.covariance[:2] + 0.1**2 * np.eye(2), rtol=1e-9, atol=1e-12
    )


def test_bad_pairs_are_flagged_not_nan(device, terrain):
    img, meta = terrain.images[0]
    rng = np.random.default_rng(3)
    cam = meta.camera
    away = Camera.look_at(cam.position, cam.position + (cam.position - [0.0, 0.0, 0.0]), focal_length=cam.focal_length,
                          pixel_pitch=cam.pixel_pitch, width=cam.width, height=cam.height)  # fmt: skip
    low_sun = np.array([1.0, 0.0, np.tan(np.radians(5.0))])
    images = [
        (np.full_like(img, 500.0), meta),  # no texture
        (rng.normal(500.0, 50.0, img.shape).astype(np.float32), meta),  # an unrelated image
        (img, dataclasses.replace(meta, camera=away)),  # looks away from the map
        (
            img,
            dataclasses.replace(meta, sun_direction=low_sun / np.linalg.norm(low_sun)),
        ),  # Sun 85 deg from up
        (img, dataclasses.replace(meta, camera=_perturbed(cam, 7.0, rng))),  # error beyond the search radius
    ]
    pairs = np.array([[0, k] for k in range(len(images))])
    cfg = RegistrationSettings(search_radius=3)
    reg = register(terrain.maps, images, pairs, terrain.shape, settings=cfg, device=device)
    for a in (reg.pixel, reg.predicted_pixel, reg.shift_map_px, reg.correlation, reg.information, reg.gain,
              reg.background, reg.point):  # fmt: skip
        assert not np.any(np.isnan(a))
    rejected = [0, 1, 2, 4]
    assert not reg.accepted[rejected].any(), [reg.reasons(i) for i in range(len(reg))]
    assert np.all(reg.information[rejected] == 0.0)
    assert np.all(np.isinf(reg.covariance[2].diagonal()))  # no peak at all: unknown, not NaN
    assert reg.flags[0] & FLAG_LOW_CORRELATION and reg.flags[1] & FLAG_LOW_CORRELATION
    assert abs(reg.correlation[0]) < 1e-12 and reg.correlation[1] < 0.3
    assert reg.flags[2] & (FLAG_NOT_VISIBLE | FLAG_OFF_IMAGE)
    assert reg.flags[3] & FLAG_TERMINATOR and not reg.flags[0] & FLAG_TERMINATOR  # informational
    assert reg.flags[4] & (FLAG_EDGE_PEAK | FLAG_LOW_CORRELATION)
    assert all((f & REJECT_FLAGS) for f in reg.flags[rejected])


def test_limb_information_is_rank_one_along_projected_up(device, terrain):
    cfg = RegistrationSettings(limb_emission_deg=1.0)  # every pair counts as on the limb
    pairs = np.array([[0, k] for k in range(6)])
    reg = register(terrain.maps, terrain.images, pairs, terrain.shape, settings=cfg, device=device)
    assert reg.accepted.all() and np.all(reg.flags & FLAG_LIMB)
    lm = terrain.maps[0]
    for i, (_, k) in enumerate(pairs):
        cam = terrain.cams[k]
        n = cam.project((reg.point[i] + 1e-3 * lm.u3)[None])[0, :2] - reg.predicted_pixel[i]
        n /= np.linalg.norm(n)
        w, v = np.linalg.eigh(reg.information[i])
        assert abs(w[0]) < 1e-9 * w[1]
        assert abs(abs(v[:, 1] @ n) - 1.0) < 1e-6
        assert w[1] == pytest.approx(1.0 / (n @ reg.covariance[i] @ n), rel=1e-9)


def _disk_view(device, body: TriangleMesh, centres) -> tuple[np.ndarray, ImageMeta, list]:
    """A 100 m body seen from 1000 m (4 m pixels, the disk 25 pixels in radius) and 13 x 13 maps of 4 m."""
    cam = Camera.look_at(
        [0.0, -1000.0, 0.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=4e-4, width=64, height=64
    )
    meta = ImageMeta(
        name="disk", time_s=0.0, camera=cam, sun_direction=[0.0, -0.6, 0.8], sensor=SensorModel(bit_depth=0)
    )
    image = render_view(body.bvh(device, origin="center"), meta, settings=RenderSettings(noise=False)).image
    maps = [create_lmap(body, c, scale=4.0, half_size=6, device=device) for c in centres]
    return image, meta, maps


def test_sky_in_the_search_window_flags_the_limb(device):
    """A closed body: a map on the limb sees sky through its search window, one at the disk centre does not."""
    v, f = icosphere(4)
    body = TriangleMesh(100.0 * v, f)
    image, meta, maps = _disk_view(device, body, ([0.0, -100.0, 0.0], [0.0, -10.0, 99.0]))  # centre, top limb
    cfg = RegistrationSettings(limb_emission_deg=90.0, search_radius=3)
    reg = register(maps, [(image, meta)], np.array([[0, 0], [1, 0]]), body, settings=cfg, device=device)
    assert not reg.flags[0] & FLAG_LIMB
    assert reg.flags[1] & FLAG_LIMB
    assert reg.emission_deg[1] > 80.0 and reg.emission_deg[0] < 5.0
    assert np.all(np.isfinite(reg.pixel)) and np.all(np.isfinite(reg.information))


def test_limb_test_looks_at_the_footprint_not_the_search_window(device):
    """A map whose search window, but not its footprint, reaches the limb keeps full information.

    Rubble sphere of 100 m seen from 1000 m (4 m pixels, the disk 25 pixels in radius); 13 x 13 maps
    of 4 m with a search radius of 6 pixels. The map at 45 degrees emission ends about 3 image
    pixels inside the limb: the old test (outline grown and lifted by the search radius,
    ``limb_margin_px = 6``) calls it a limb map, the default (1 pixel) does not, and its
    information has rank 2. The map beyond 80 degrees is on the limb under both.
    """
    v, f = icosphere(4)
    rng = np.random.default_rng(3)
    body = TriangleMesh(v * (100.0 + rng.uniform(-1.5, 1.5, len(v)))[:, None], f)
    image, meta, maps = _disk_view(device, body, ([0.0, -70.7, 70.7], [0.0, -10.0, 99.0]))  # 45 deg, top limb
    pairs = np.array([[0, 0], [1, 0]])
    base = dict(limb_emission_deg=90.0, search_radius=6)  # the sky test alone
    new = register(maps, [(image, meta)], pairs, body, settings=RegistrationSettings(**base), device=device)
    old = register(
        maps,
        [(image, meta)],
        pairs,
        body,
        settings=RegistrationSettings(**base, limb_margin_px=6.0),
        device=device,
    )
    assert 35.0 < new.emission_deg[0] < 55.0 and new.emission_deg[1] > 80.0
    assert old.flags[0] & FLAG_LIMB and old.flags[1] & FLAG_LIMB
    assert not new.flags[0] & FLAG_LIMB and new.flags[1] & FLAG_LIMB
    assert new.accepted[0] and old.accepted[0]
    np.testing.assert_allclose(
        new.pixel, old.pixel, rtol=0, atol=1e-9
    )  # the flag changes the information only
    w_new = np.linalg.eigvalsh(new.information[0])
    w_old = np.linalg.eigvalsh(old.information[0])
    assert w_new[0] > 0.05 * w_new[1]  # rank 2
    assert abs(w_old[0]) < 1e-9 * w_old[1]  # rank 1
    np.testing.assert_allclose(new.information[0], np.linalg.inv(new.covariance[0]), rtol=1e-9)
