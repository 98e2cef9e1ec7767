"""Camera models (docs/camera.md): K-matrix, SPC and Brown-Conrady distortion on host and device.

The float64 ``Camera`` methods are the reference: the inverse is checked against the forward
projection over the whole image, the Jacobians against central finite differences, the Warp
functions against both; the plain pinhole is checked bit for bit against the original formula.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import warp as wp

from spcwarp.core.camera import Camera, Distortion, camera_view_records, pixel_rays, project_points
from spcwarp.core.errors import FieldError, SpcwarpError
from spcwarp.io.images import ImageMeta, read_meta, write_image

F, PITCH, W, H = 0.05, 2.0e-5, 320, 240  # half-diagonal 200 px = 0.08 in normalised coordinates

MODELS = {
    "brown": {"distortion": Distortion(radial=(5.0, -10.0, 20.0), tangential=(2e-3, -1.5e-3))},
    "spc": {"distortion": Distortion(spc=(0.02, 2000.0, -5.0, 8.0))},
    "kmatrix": {"kmatrix": [[1.01 / PITCH, 0.02 / PITCH, 2.0e6], [-0.01 / PITCH, -0.99 / PITCH, -1.5e6]]},
    "all": {
        "kmatrix": [[1.0 / PITCH, 0.01 / PITCH, 1.0e6], [0.0, -1.0 / PITCH, -1.0e6]],
        "distortion": Distortion(
            spc=(-0.01, 1000.0, 2.0, -3.0), radial=(-4.0, 5.0, 0.0), tangential=(-1e-3, 2e-3)
        ),
    },
}


def _camera(name: str, *, seed: int = 0) -> Camera:
    rng = np.random.default_rng(seed)
    pos = rng.normal(size=3) * 50.0 + np.array([0.0, 0.0, 400.0])
    return Camera.look_at(
        pos, rng.normal(size=3) * 5.0, focal_length=F, pixel_pitch=PITCH, width=W, height=H,
        principal_point=(161.3, 118.7), **MODELS[name],
    )  # fmt: skip


def _image_grid(cam: Camera, n: int = 25) -> np.ndarray:
    s, l = np.meshgrid(np.linspace(0.0, cam.width, n), np.linspace(0.0, cam.height, n))
    return np.stack([s.ravel(), l.ravel()], axis=-1)


def _shift(cam: Camera, pixels: np.ndarray) -> float:
    """Largest displacement (pixels) of the model from the plain pinhole of the same pose over ``pixels``."""
    pin = dataclasses.replace(cam, kmatrix=None, distortion=None)
    pts = cam.position + 100.0 * cam.rays(pixels)
    return float(np.abs(pin.project(pts)[:, :2] - pixels).max())


@pytest.mark.parametrize("name", list(MODELS))
def test_inverse_reproduces_every_pixel_over_the_image(name):
    cam = _camera(name)
    assert not cam.is_pinhole
    px = np.concatenate([_image_grid(cam), np.random.default_rng(1).uniform([0, 0], [W, H], (500, 2))])
    ab, ok = cam.undistort(px)
    assert ok.all()
    d = cam.rays(px)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=1e-14)
    depth = np.random.default_rng(2).uniform(10.0, 1000.0, len(px))
    back = cam.project(cam.position + depth[:, None] * d)
    assert np.abs(back[:, :2] - px).max() < 1e-9  # pixels
    np.testing.assert_allclose(back[:, 2] / depth, d @ cam.axes[2], rtol=1e-12)
    assert _shift(cam, px) > 2.0  # the model really moves pixels (by more than the tolerances below)


def test_default_and_explicit_pinhole_are_the_original_formula_bit_for_bit(device):
    base = Camera.look_at([30.0, -20.0, 400.0], [1.0, 2.0, 0.0], focal_length=F, pixel_pitch=PITCH, width=W,
                          height=H, principal_point=(161.3, 118.7))  # fmt: skip
    explicit = dataclasses.replace(
        base, kmatrix=[[1.0 / PITCH, 0.0, 0.0], [0.0, 1.0 / PITCH, 0.0]], distortion=Distortion()
    )
    pts = np.random.default_rng(3).normal(size=(400, 3)) * 20.0
    d = pts - base.position
    z = d @ base.axes[2]
    s = base.principal_point[0] + (F * (d @ base.axes[0]) / z) / PITCH  # the formula of Eq. 1
    l = base.principal_point[1] + (F * (d @ base.axes[1]) / z) / PITCH
    for cam in (base, explicit):
        assert cam.is_pinhole and cam.view_fields()["model"] == 0
        got = cam.project(pts)
        np.testing.assert_array_equal(got[:, 0], s)
        np.testing.assert_array_equal(got[:, 1], l)
    # device: the pinhole views of both are the same record, and projection follows the float32 formula
    rec = camera_view_records([base, explicit], np.zeros((2, 3)))
    assert rec[0].tobytes() == rec[1].tobytes()
    p32 = pts.astype(np.float32)
    v = base.view_fields()
    dd = p32 - v["position"]

    def dot(a, c):  # float32, left to right, as the kernel's wp.dot
        return (a[:, 0] * c[0] + a[:, 1] * c[1]) + a[:, 2] * c[2]

    z32 = dot(dd, v["c3"])
    s32 = np.float32(v["s0"]) + (np.float32(F) * dot(dd, v["c1"]) / z32) / np.float32(PITCH)
    l32 = np.float32(v["l0"]) + (np.float32(F) * dot(dd, v["c2"]) / z32) / np.float32(PITCH)
    out = project_points(base, wp.array(p32, dtype=wp.vec3, device=device)).numpy()
    expect = np.stack([s32, l32, z32], axis=-1)
    if device == "cpu":
        np.testing.assert_array_equal(out, expect)  # bit for bit: the original formula, untouched
    else:  # CUDA may contract multiply-adds (FMA): float32 rounding of the dot products at ~400 m
        np.testing.assert_allclose(out[:, :2], expect[:, :2], rtol=0, atol=5e-4)
        np.testing.assert_allclose(out[:, 2], expect[:, 2], rtol=4 * np.finfo(np.float32).eps)
    ref = base.project(pts)
    np.testing.assert_allclose(out[:, :2], ref[:, :2], atol=2e-3)
    # rays: x1 = (s - s0) p, x2 = (l - l0) p, normalize(x1 c1 + x2 c2 + f c3), in float32
    px = np.random.default_rng(4).uniform([0, 0], [W, H], (400, 2)).astype(np.float32)
    f32 = np.float32
    x1 = (px[:, 0] - f32(v["s0"])) * f32(PITCH)
    x2 = (px[:, 1] - f32(v["l0"])) * f32(PITCH)
    r = (x1[:, None] * v["c1"] + x2[:, None] * v["c2"]) + f32(F) * v["c3"]
    r = r / np.sqrt((r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1]) + r[:, 2] * r[:, 2])[:, None]
    rays = pixel_rays(base, wp.array(px, dtype=wp.vec2, device=device)).numpy()
    if device == "cpu":
        np.testing.assert_array_equal(rays, r)
    else:
        np.testing.assert_allclose(rays, r, rtol=0, atol=4 * np.finfo(np.float32).eps)


@pytest.mark.parametrize("name", list(MODELS))
def test_device_projection_and_rays_match_the_float64_reference(name, device):
    cam = _camera(name, seed=4)
    origin = np.array([1.0, -2.0, 3.0])
    px = np.concatenate([_image_grid(cam, 15), np.random.default_rng(5).uniform([0, 0], [W, H], (300, 2))])
    pts = cam.position + np.random.default_rng(6).uniform(50.0, 800.0, len(px))[:, None] * cam.rays(px)
    got = project_points(
        cam, wp.array((pts - origin).astype(np.float32), dtype=wp.vec3, device=device), origin=origin
    )
    got = got.numpy()
    ref = cam.project(pts)
    np.testing.assert_allclose(got[:, :2], px, atol=2e-3)  # float32 positions at ~400 m range
    np.testing.assert_allclose(got[:, 2], ref[:, 2], rtol=1e-5)
    rays = pixel_rays(cam, wp.array(px.astype(np.float32), dtype=wp.vec2, device=device)).numpy()
    np.testing.assert_allclose(rays, cam.rays(px), atol=1e-6)  # radians, as the pinhole's
    # the device inverse re-projects (float64) to its pixel within the accuracy stated in docs/camera.md
    back = cam.project(cam.position + 100.0 * rays.astype(np.float64))[:, :2]
    assert np.abs(back - px).max() < 2e-3


@pytest.mark.parametrize("name", list(MODELS))
def test_jacobians_match_finite_differences(name):
    cam = _camera(name, seed=7)
    rng = np.random.default_rng(8)
    pts = cam.position + rng.uniform(200.0, 600.0, 12)[:, None] * cam.rays(
        rng.uniform([0, 0], [W, H], (12, 2))
    )
    dp, dw, da = cam.jacobians(pts)
    np.testing.assert_array_equal(dw, -dp)
    h = 1e-3
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        num = (cam.project(pts + e)[:, :2] - cam.project(pts - e)[:, :2]) / (2 * h)
        np.testing.assert_allclose(dp[:, :, j], num, rtol=1e-6, atol=1e-7)
        # attitude: c_i -> c_i + theta x c_i, a small rotation of the axes
        t = np.zeros(3)
        t[j] = 1e-6
        rot = []
        for sgn in (1.0, -1.0):
            k = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) * sgn
            r = np.eye(3) + k + 0.5 * k @ k
            u, _, vt = np.linalg.svd(r)
            rot.append(dataclasses.replace(cam, axes=cam.axes @ (u @ vt).T).project(pts)[:, :2])
        np.testing.assert_allclose(da[:, :, j], (rot[0] - rot[1]) / 2e-6, rtol=1e-5, atol=1e-4)
    # intrinsic parameters
    pj = cam.parameter_jacobians(pts)
    k0 = cam.k_matrix
    dist = cam.distortion or Distortion()

    def moved(field: str, i: int, step: float) -> np.ndarray:
        if field == "focal_length":
            c = dataclasses.replace(cam, focal_length=cam.focal_length + step)
        elif field == "principal_point":
            pp = list(cam.principal_point)
            pp[i] += step
            c = dataclasses.replace(cam, principal_point=tuple(pp))
        elif field == "kmatrix":
            k = k0.copy()
            k.flat[i] += step
            c = dataclasses.replace(cam, kmatrix=k)
        else:
            vals = list(getattr(dist, field))
            vals[i] += step
            c = dataclasses.replace(cam, distortion=dataclasses.replace(dist, **{field: tuple(vals)}))
        return c.project(pts)[:, :2]

    assert set(pj) == {"focal_length", "principal_point", "kmatrix", "spc", "radial", "tangential"}
    for field in pj:
        jac = pj[field].reshape(len(pts), 2, -1)
        for i in range(jac.shape[2]):
            scale = np.abs(jac[:, :, i]).max()
            assert scale > 0, (field, i)  # every parameter moves some pixel
            ss = 1e-3 / scale  # a step that moves pixels by at most 1e-3 px
            num = (moved(field, i, ss) - moved(field, i, -ss)) / (2 * ss)
            assert np.abs(jac[:, :, i] - num).max() < 1e-6 * scale, (field, i)


def test_sidecar_round_trip_keeps_the_model_and_old_sidecars_read_as_pinhole(tmp_path):
    cam = _camera("all")
    d = json.loads(json.dumps(cam.to_dict()))
    back = Camera.from_dict(d)
    np.testing.assert_array_equal(back.kmatrix, cam.kmatrix)
    assert back.distortion == cam.distortion
    px = _image_grid(cam, 7)
    np.testing.assert_array_equal(back.rays(px), cam.rays(px))
    # through an image sidecar on disk
    meta = ImageMeta(name="img", time_s=0.0, camera=cam, sun_direction=[0.0, 0.6, 0.8])
    side = write_image(tmp_path / "img.tif", np.zeros((H, W), np.float32), meta)
    got = read_meta(side).camera
    np.testing.assert_array_equal(got.kmatrix, cam.kmatrix)
    assert got.distortion == cam.distortion
    # a pinhole writes exactly the fields it wrote before the models existed; such dicts read as pinholes
    pin = dataclasses.replace(cam, kmatrix=None, distortion=None)
    old = pin.to_dict()
    assert set(old) == {"position_m", "axes", "focal_length_m", "pixel_pitch_m", "width", "height",
                        "principal_point"}  # fmt: skip
    assert Camera.from_dict(old).is_pinhole
    with pytest.raises(FieldError, match="distortion"):
        Camera.from_dict({**old, "distortion": {"radial": [0.1, 0.0]}})
    with pytest.raises(FieldError, match="distortion"):
        Camera.from_dict({**old, "distortion": {"radial": [0.1, 0.0, 0.0], "k4": 1.0}})
    with pytest.raises(FieldError, match="kmatrix"):
        Camera.from_dict({**old, "kmatrix_px_per_m": [1.0, 2.0]})


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"kmatrix": [[np.inf, 0, 0], [0, 1, 0]]}, "finite"),
        ({"kmatrix": [[1.0, 2.0, 0], [2.0, 4.0, 0]]}, "invertible"),
        ({"kmatrix": [[1.0, 0.0], [0.0, 1.0]]}, "2 x 3"),
        ({"distortion": {"radial": (0.1, 0, 0)}}, "Distortion"),
        # k1 < 0 folds the image at r = 1 / sqrt(-3 k1) = 0.058 < the corner radius (0.08)
        ({"distortion": Distortion(radial=(-100.0, 0.0, 0.0))}, "not invertible"),
        # a K cross term that folds the image: ds/dX = K11 + K13 Y changes sign inside it
        ({"kmatrix": [[1 / PITCH, 0, 2.0e9], [0, 1 / PITCH, 0]]}, "not invertible"),
    ],
)
def test_bad_models_are_rejected(kwargs, message):
    with pytest.raises(SpcwarpError, match=message):
        Camera.look_at(
            [0, 0, 400.0], [0, 0, 0], focal_length=F, pixel_pitch=PITCH, width=W, height=H, **kwargs
        )


@pytest.mark.parametrize(
    "kwargs",
    [
        {"spc": (0.0, np.nan, 0.0, 0.0)},
        {"radial": (0.0, 0.0)},
        {"tangential": "ab"},
        {"spc": (-1.5, 0, 0, 0)},
    ],
)
def test_bad_distortion_is_rejected(kwargs):
    with pytest.raises(SpcwarpError, match="distortion field"):
        Distortion(**kwargs)


def test_pixels_outside_the_invertible_region_are_flagged_not_guessed():
    # k1 = -5 is invertible over this image (corner radius 0.08 < fold radius 0.26) but not far outside
    cam = Camera.look_at([0, 0, 400.0], [0, 0, 0], focal_length=F, pixel_pitch=PITCH, width=W, height=H,
                         distortion=Distortion(radial=(-5.0, 0.0, 0.0)))  # fmt: skip
    far = np.array([[W / 2 + 0.5 * F / PITCH, H / 2]])  # normalised radius 0.5 > the largest reachable, 0.17
    ab, ok = cam.undistort(np.concatenate([far, [[10.0, 10.0]]]))
    assert not ok[0] and np.isnan(ab[0]).all() and ok[1]
    with pytest.raises(SpcwarpError, match="cannot be inverted at pixel"):
        cam.rays(far)


def test_view_records_match_to_warp_field_by_field():
    cams = [_camera("all"), _camera("brown", seed=3), Camera.look_at([0, 0, 9.0], [0, 0, 0], focal_length=F,
            pixel_pitch=PITCH, width=8, height=6)]  # fmt: skip
    origins = np.arange(9.0).reshape(3, 3)
    rec = camera_view_records(cams, origins)
    for cam, o, r in zip(cams, origins, rec, strict=True):
        v = cam.to_warp(o)
        for name in rec.dtype.names:
            np.testing.assert_array_equal(
                np.asarray(getattr(v, name), dtype=r[name].dtype), r[name], err_msg=name
            )
    assert rec["model"].tolist() == [1, 1, 0]


def test_points_beyond_a_fold_of_the_model_are_not_projected_into_the_image(device):
    # a wide camera (0.68 normalised at the corners) with barrel distortion k1 = -0.3: invertible over the
    # image (the fold is at r = 1.05), but a point 58 deg off the boresight (r = 1.6) would come back
    # at R = r (1 - 0.3 r^2) = 0.37, inside the image, on the wrong side of the fold
    cam = Camera.look_at([0, 0, 100.0], [0, 0, 0], up=[0, 1, 0], focal_length=0.05, pixel_pitch=1e-3, width=48,
                         height=48, distortion=Distortion(radial=(-0.3, 0.0, 0.0)))  # fmt: skip
    beyond = cam.position + 50.0 * (cam.axes[2] + 1.6 * cam.axes[0])
    inside = cam.position + 50.0 * (cam.axes[2] + 0.3 * cam.axes[0])
    pts = np.stack([beyond, inside])
    r = 1.6
    s_fold = (
        cam.principal_point[0] + r * (1 - 0.3 * r * r) * 0.05 / 1e-3
    )  # where the polynomial alone puts it
    assert 0 < s_fold < cam.width
    got = cam.project(pts)
    assert np.isnan(got[0, :2]).all() and got[0, 2] > 0
    assert np.isfinite(got[1]).all()
    dev = project_points(cam, wp.array(pts.astype(np.float32), dtype=wp.vec3, device=device)).numpy()
    assert (dev[0, :2] == -1.0e30).all()  # never in the frame
    np.testing.assert_allclose(dev[1], got[1], rtol=1e-5)
