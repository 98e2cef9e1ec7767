"""Accuracy of landmark registration (spcwarp.geometry.register) against synthetic truth.

Maps are cut from the TRUE body (heights by ray casting, albedo from the truth mesh), the images are
noise-free renders, and each camera is turned by a random sub-pixel-to-1.5-pixel offset (so that the
true location is at no particular fraction of a pixel: with exactly true cameras the first pass's
quadric, pulled towards the integer shifts, would be pulled towards the truth). The error of a pair is
the measured pixel minus the TRUE camera's projection of the landmark. What is left is the
estimator's error plus the maps' own sampling error (a map pixel cannot show the facets inside it).

Two properties, each failing with the earlier estimator (quadric-stencil refinement, cast shadows
left out of the correlation):

- on faceted terrain whose facets the map resolves, the per-pair error is unbiased and its RMS
  within 0.05 pixels (the stencil refinement converges where the correlations one map pixel either
  side are equal, not at the maximum: 0.065 RMS);
- cast shadows do not shift the locations: leaving shadowed pixels out while their lit neighbours
  straddle the shadow edge moves every map of an image away from its shadows, along the Sun's
  azimuth in the image, by 0.15-0.2 pixels; entered as predicted dark (the default), the per-image
  mean error stays within 0.06 pixels.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from spcwarp.geometry.register import RegistrationSettings, pairs_for, register
from spcwarp.lmap.grid import create_lmap
from spcwarp.lmap.truth import truth_for_lmap
from spcwarp.render.raycast import RenderSettings, render_scene
from spcwarp.scene.generate import Campaign, make_scene

OLD = RegistrationSettings(refinement="stencil", shadows_dark=False)
"""The estimator before the fix."""


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _campaign(resolution: float, shading: str) -> dict:
    """Eight noise-free 128 x 128 images (1 m GSD, 4 x 4 rays a pixel) of a 120 m terrain patch with
    2 m RMS roughness, 16 maps (Q = 12, 1 m pixels) cut from the true body, the cameras turned.
    The Sun azimuths are the two-axis set the thresholds were measured on (two images per azimuth;
    the default six azimuths give 0.053 px on this case, one or two images each)."""
    scene = make_scene(
        "terrain", seed=3, size=120, resolution=resolution, roughness_rms=2.0,
        campaign=Campaign(n_images=8, image_size=(128, 128), gsd_m=1.0, focal_length=0.012, emission_deg=(5.0, 35.0),
                          sun_azimuths_deg=(45.0, 135.0, 225.0, 315.0)),
    )  # fmt: skip
    body = scene.body
    rendered = render_scene(
        scene, device="cpu", progress=False, settings=RenderSettings(noise=False, samples=4, shading=shading)
    )
    maps = []
    for x in (-30.0, -10.0, 10.0, 30.0):
        for y in (-30.0, -10.0, 10.0, 30.0):
            lm = create_lmap(body, [x, y, 0.0], scale=1.0, half_size=12, device="cpu")
            t = truth_for_lmap(lm, body, device="cpu")
            maps.append(lm.replace(albedo=np.where(t.hit, t.albedo / t.albedo[t.hit].mean(), 1.0)))
    rng = np.random.default_rng(5)
    images, true_cams = [], []
    for r in rendered:
        cam = r.meta.camera
        dx, dy = rng.uniform(-1.5, 1.5, 2)
        turn = _rotation(cam.axes[1], dx * cam.ifov) @ _rotation(cam.axes[0], -dy * cam.ifov)
        images.append(
            (r.image, dataclasses.replace(r.meta, camera=dataclasses.replace(cam, axes=cam.axes @ turn.T)))
        )
        true_cams.append(cam)
    return {"body": body, "maps": maps, "images": images, "true_cams": true_cams}


@pytest.fixture(scope="module")
def facets():
    """Flat-shaded facets of 2 m, resolved by the 1 m maps; shadows are few."""
    return _campaign(2.0, "flat")


@pytest.fixture(scope="module")
def shadows():
    """The CI terrain's 0.5 m mesh, smooth-shaded: relief finer than the maps, cast shadows."""
    return _campaign(0.5, "smooth")


def _errors(c: dict, settings: RegistrationSettings, device: str):
    """(registration, (n, 2) error against the true projection, pair index of each row) of the
    accepted pairs; every pair must be accepted."""
    pairs = pairs_for(c["maps"], [m for _, m in c["images"]])
    reg = register(c["maps"], c["images"], pairs, c["body"], settings=settings, device=device)
    assert reg.accepted.all(), [reg.reasons(i) for i in np.flatnonzero(~reg.accepted)]
    true = np.array(
        [c["true_cams"][k].project(reg.point[i][None])[0, :2] for i, (_, k) in enumerate(reg.pairs)]
    )
    offset = np.abs(reg.predicted_pixel - true).max(axis=1)
    assert np.mean(offset) > 0.5  # the cameras really are off
    return reg, reg.pixel - true


def _per_image_mean(reg, err) -> np.ndarray:
    return np.array([err[reg.pairs[:, 1] == k].mean(axis=0) for k in np.unique(reg.pairs[:, 1])])


def test_locations_are_unbiased_and_within_five_hundredths_of_a_pixel(device, facets):
    reg, err = _errors(facets, RegistrationSettings(), device)
    rms = float(np.sqrt((err**2).sum(axis=1).mean()))
    assert rms <= 0.05, rms  # measured 0.044
    assert np.all(np.abs(err.mean(axis=0)) <= 0.01), err.mean(axis=0)  # measured (0.002, 0.001)
    assert np.abs(_per_image_mean(reg, err)).max() <= 0.03  # measured 0.020
    # no pixel locking: the error does not follow the fraction of a pixel of the camera offset
    true = reg.pixel - err
    frac = (reg.predicted_pixel - true) - np.round(reg.predicted_pixel - true)
    assert abs(np.polyfit(frac.ravel(), err.ravel(), 1)[0]) < 0.03
    # the earlier estimator misses the bound (measured 0.065)
    old_reg, old_err = _errors(facets, OLD, device)
    assert float(np.sqrt((old_err**2).sum(axis=1).mean())) > 1.3 * rms


def test_cast_shadows_do_not_shift_the_locations(device, shadows):
    reg, err = _errors(shadows, RegistrationSettings(), device)
    per = _per_image_mean(reg, err)
    assert np.abs(per).max() <= 0.06, per  # measured 0.034
    assert np.all(np.abs(err.mean(axis=0)) <= 0.02), err.mean(axis=0)
    assert float(np.sqrt((err**2).sum(axis=1).mean())) <= 0.1  # measured 0.078 (the maps' own error)
    # shadowed pixels left out: every image's maps move away from the Sun (the earlier estimator)
    images = shadows["images"]
    for settings, least in (
        (dataclasses.replace(RegistrationSettings(), shadows_dark=False), 0.025),
        (OLD, 0.06),
    ):
        out_reg, out_err = _errors(shadows, settings, device)
        per_out = _per_image_mean(out_reg, out_err)
        away = []
        for row, k in enumerate(np.unique(out_reg.pairs[:, 1])):
            # the image direction towards the Sun: where a step towards the Sun projects
            cam, x = shadows["true_cams"][k], out_reg.point[out_reg.pairs[:, 1] == k]
            sun = np.asarray(images[k][1].sun_direction, float)
            d = (cam.project(x + sun) - cam.project(x))[:, :2].mean(axis=0)
            away.append(-per_out[row] @ (d / np.linalg.norm(d)))
        # measured 0.048 (Gauss-Newton) and 0.091 (stencil) on average, none towards the Sun
        assert np.mean(away) > least and min(away) > -0.01, (settings, away)
        assert np.abs(per_out).max() > np.abs(per).max()


@pytest.fixture(scope="module")
def oblique():
    """48 noise-free images of one region of a rubble pile (radius about 40 m: 25 m maps curve by
    about 2 m) at emission 30-55 deg, 1 m GSD; one true map (Q = 12, 1 m) at the point each image's
    boresight sees."""
    scene = make_scene(
        "rubble-pile", seed=2, size=150, resolution=5,
        campaign=Campaign(n_images=48, image_size=(128, 128), gsd_m=1.0, focal_length=0.012,
                          emission_deg=(30.0, 55.0), target_spread=0.02, look_at="target"),
    )  # fmt: skip
    body = scene.body
    rendered = render_scene(scene, device="cpu", progress=False, settings=RenderSettings(noise=False))
    maps = []
    for r in rendered:
        c = r.meta.camera
        point = np.asarray(r.truth["point"]).reshape(c.height, c.width, 3)[c.height // 2, c.width // 2]
        lm = create_lmap(body, point, scale=1.0, half_size=12, device="cpu")
        t = truth_for_lmap(lm, body, device="cpu")
        maps.append(lm.replace(albedo=np.where(t.hit, t.albedo / t.albedo[t.hit].mean(), 1.0)))
    return {"body": body, "maps": maps, "images": [(r.image, r.meta) for r in rendered]}


def _up_errors(c: dict, settings: RegistrationSettings, device: str) -> np.ndarray:
    """Error (true cameras) of every accepted pair along the image direction of its map's u3."""
    metas = [m for _, m in c["images"]]
    pairs = pairs_for(c["maps"], metas)
    reg = register(c["maps"], c["images"], pairs, c["body"], settings=settings, device=device)
    assert reg.accepted.mean() > 0.9
    out = []
    for k in np.flatnonzero(reg.accepted):
        j, i = reg.pairs[k]
        cam, x = metas[i].camera, reg.point[k]
        p = cam.project(x[None])[0, :2]
        up = cam.project((x + c["maps"][j].axes[2])[None])[0, :2] - p
        out.append((reg.pixel[k] - p) @ (up / np.linalg.norm(up)))
    return np.array(out)


def test_oblique_views_of_curved_maps_are_not_biased_along_u3(device, oblique):
    """With the image's gradient alone the Gauss-Newton fixed point moves every oblique registration
    along the image direction of u3, as though the landmark lay lower (measured -0.070 pixels over
    about 300 pairs, standard error 0.011); the symmetric gradient removes it (measured -0.003)."""
    sym = _up_errors(oblique, RegistrationSettings(), device)
    img = _up_errors(oblique, RegistrationSettings(gradient="image"), device)
    assert len(sym) > 250
    assert abs(sym.mean()) < 0.02, sym.mean()
    assert img.mean() < -0.04, img.mean()
