"""Camera model (SPEC.md section 1): pixel convention, projection vs its inverse, Warp vs float64 numpy."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from spcwarp.core.camera import Camera, pixel_rays, project_points


def _camera(rng: np.random.Generator) -> Camera:
    pos = rng.normal(size=3) * 50.0 + np.array([0.0, 0.0, 400.0])
    target = rng.normal(size=3) * 5.0
    return Camera.look_at(
        pos,
        target,
        focal_length=0.05,
        pixel_pitch=1.2e-5,
        width=320,
        height=240,
        principal_point=(161.3, 118.7),
    )


def test_boresight_point_lands_on_principal_point():
    rng = np.random.default_rng(1)
    cam = _camera(rng)
    p = cam.position + 123.0 * cam.axes[2]
    s, l, z = cam.project(p)[0]
    assert s == pytest.approx(cam.principal_point[0], abs=1e-9)
    assert l == pytest.approx(cam.principal_point[1], abs=1e-9)
    assert z == pytest.approx(123.0)


def test_pixel_convention_axes_and_centres():
    cam = Camera(np.zeros(3), np.eye(3), focal_length=1.0, pixel_pitch=0.01, width=4, height=2)
    # principal point defaults to the image centre; pixel [row 0, col 0] is centred at (0.5, 0.5)
    assert cam.principal_point == (2.0, 1.0)
    centres = cam.pixel_centers()
    assert centres.shape == (2, 4, 2)
    np.testing.assert_allclose(centres[0, 0], [0.5, 0.5])
    np.testing.assert_allclose(centres[1, 3], [3.5, 1.5])
    # +c1 increases sample, +c2 increases line
    s, l, _ = cam.project(np.array([[0.01, 0.0, 1.0], [0.0, 0.01, 1.0]])).T
    np.testing.assert_allclose(s, [3.0, 2.0])
    np.testing.assert_allclose(l, [1.0, 2.0])
    # c1 x c2 = c3 for look_at cameras
    cam2 = Camera.look_at([10, 0, 0], [0, 0, 0], focal_length=1, pixel_pitch=1e-3, width=8, height=8)
    np.testing.assert_allclose(np.cross(cam2.axes[0], cam2.axes[1]), cam2.axes[2], atol=1e-12)
    # "up" of the scene appears towards smaller line numbers
    _, l_up, _ = cam2.project(np.array([[0, 0, 1.0]]))[0]
    assert l_up < cam2.principal_point[1]


def test_project_and_rays_round_trip():
    rng = np.random.default_rng(2)
    cam = _camera(rng)
    px = rng.uniform([0, 0], [cam.width, cam.height], size=(200, 2))
    d = cam.rays(px)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=1e-12)
    depth = rng.uniform(10, 1000, size=200)
    pts = cam.position + d * depth[:, None]
    back = cam.project(pts)
    np.testing.assert_allclose(back[:, :2], px, atol=1e-8)
    assert np.all(back[:, 2] > 0)


def test_points_behind_camera_are_nan_not_garbage():
    cam = Camera(np.zeros(3), np.eye(3), focal_length=1.0, pixel_pitch=0.01, width=4, height=2)
    out = cam.project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0]]))
    assert np.isnan(out[:, :2]).all()
    assert (out[:, 2] <= 0).all()


def test_warp_projection_matches_float64_reference(device):
    rng = np.random.default_rng(3)
    cam = _camera(rng)
    origin = np.array([1.0, -2.0, 3.0])
    pts = rng.normal(size=(500, 3)) * 20.0
    wpts = wp.array((pts - origin).astype(np.float32), dtype=wp.vec3, device=device)
    got = project_points(cam, wpts, origin=origin).numpy()
    ref = cam.project(pts)
    np.testing.assert_allclose(got[:, :2], ref[:, :2], atol=2e-3)  # float32 at ~400 m range
    np.testing.assert_allclose(got[:, 2], ref[:, 2], rtol=1e-5)


def test_warp_rays_match_float64_reference(device):
    rng = np.random.default_rng(4)
    cam = _camera(rng)
    px = rng.uniform([0, 0], [cam.width, cam.height], size=(300, 2))
    got = pixel_rays(cam, wp.array(px.astype(np.float32), dtype=wp.vec2, device=device)).numpy()
    np.testing.assert_allclose(got, cam.rays(px), atol=1e-6)


def test_dict_round_trip_is_lossless():
    cam = _camera(np.random.default_rng(5))
    back = Camera.from_dict(cam.to_dict())
    np.testing.assert_array_equal(back.position, cam.position)
    np.testing.assert_array_equal(back.axes, cam.axes)
    assert back.principal_point == cam.principal_point
    assert (back.width, back.height, back.focal_length, back.pixel_pitch) == (
        cam.width,
        cam.height,
        cam.focal_length,
        cam.pixel_pitch,
    )


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"axes": np.diag([1.0, 1.0, -1.0])}, "rotation"),
        ({"focal_length": 0.0}, "positive"),
        ({"width": 0}, "positive"),
        ({"position": [np.nan, 0, 0]}, "finite"),
    ],
)
def test_bad_camera_is_rejected(kwargs, message):
    args = dict(position=np.zeros(3), axes=np.eye(3), focal_length=1.0, pixel_pitch=0.01, width=4, height=4)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        Camera(**args)


def test_projection_jacobians_match_finite_differences():
    from spcwarp.core.camera import Camera

    rng = np.random.default_rng(7)
    cam = Camera.look_at(
        [300.0, -200.0, 900.0], [5.0, 3.0, 0.0], focal_length=0.12, pixel_pitch=1.2e-5, width=512, height=384
    )
    pts = rng.normal(scale=40.0, size=(6, 3))
    dp, dw, da = cam.jacobians(pts)
    h = 1e-3
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        num_p = (cam.project(pts + e)[:, :2] - cam.project(pts - e)[:, :2]) / (2 * h)
        assert np.allclose(dp[:, :, j], num_p, rtol=1e-7, atol=1e-9)
        moved = [
            Camera(cam.position + s * e, cam.axes, cam.focal_length, cam.pixel_pitch, 512, 384)
            for s in (1, -1)
        ]
        num_w = (moved[0].project(pts)[:, :2] - moved[1].project(pts)[:, :2]) / (2 * h)
        assert np.allclose(dw[:, :, j], num_w, rtol=1e-7, atol=1e-9)
        t = 1e-7
        rot = []
        for s in (1, -1):
            th = np.zeros(3)
            th[j] = s * t
            k = np.array([[0, -th[2], th[1]], [th[2], 0, -th[0]], [-th[1], th[0], 0]])
            r = np.eye(3) + k + 0.5 * k @ k  # second order: a proper rotation to O(t^3)
            u, _, vt = np.linalg.svd(r)
            r = u @ vt
            rot.append(Camera(cam.position, cam.axes @ r.T, cam.focal_length, cam.pixel_pitch, 512, 384))
        num_a = (rot[0].project(pts)[:, :2] - rot[1].project(pts)[:, :2]) / (2 * t)
        assert np.allclose(da[:, :, j], num_a, rtol=1e-5, atol=1e-4)
