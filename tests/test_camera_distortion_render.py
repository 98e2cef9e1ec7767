"""A camera with distortion, rendered and extracted with the same model, reproduces the pinhole case.

What is compared, honestly:

- A model whose pixel grid coincides with the pinhole's (an SPC ``D1`` scale undone by the
  K-matrix, and ``K22 < 0`` flipping the lines, as OSIRIS-REx's K-matrix does) goes through the
  general code path (Newton inverse in the renderer, the full chain in extraction), yet the same
  surface points fall on the same pixel centres: the rendered image is the flipped pinhole image
  and the extracted map samples are the pinhole's, both within float32 rounding.
- A real nonlinear model (Brown-Conrady radial and tangential terms, SPC ``D1``-``D4`` and a K
  cross term, moving map points by up to 4.5 px) samples the surface at other points than the pinhole's
  pixel centres, so images cannot agree pixel for pixel. Instead: every rendered pixel's hit point
  lies on the model's ray of that pixel (float32 rounding); the extraction kernel equals the float64
  reference extraction with the same model (float32 rounding); and the map samples at the same
  surface points agree with the pinhole case within the interpolation effect of resampling, measured
  by a pinhole whose grid is shifted by half a pixel, while extracting the distorted image with the
  pinhole model (the wrong one) misses by far more.
- Registration of landmarks (maps cast on the true, albedo-free surface) in a distorted image with
  the matching model finds each landmark where the model projects it, as closely as in the pinhole
  image; with the pinhole model the same image is off by the distortion (0.8-1.5 px).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from spcwarp.core.camera import Camera, Distortion
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import TriangleMesh
from spcwarp.geometry.register import pairs_for, register
from spcwarp.io.images import ImageMeta, SensorModel
from spcwarp.lmap.extract import ExtractionSettings, extract
from spcwarp.lmap.grid import create_lmap
from spcwarp.lmap.reference import extract_reference
from spcwarp.render.raycast import RenderSettings, render_radiance

SIZE, PITCH = (
    48,
    1.0e-3,
)  # 20 mrad pixels: a wide field (0.68 normalised at the corners), so distortion is large
GAIN, BG = 1000.0, 10.0
SUN = np.array([0.3, 0.2, 0.93]) / np.linalg.norm([0.3, 0.2, 0.93])
SETTINGS = RenderSettings(shading="smooth", shadows=False, noise=False)  # radiance continuous across facets
MAP = LMap(np.zeros(3), np.eye(3), 0.8, 22)  # 0.8 m map pixels: < 1 image pixel, one tap per map pixel
EXTRACT = ExtractionSettings(check_hidden=False, check_shadow=False)


@pytest.fixture(scope="module")
def terrain() -> TriangleMesh:
    """Smooth rolling terrain (+-3 m) with an albedo pattern, 90 m across, 1.5 m vertex spacing."""
    x = np.linspace(-45.0, 45.0, 61)
    X, Y = np.meshgrid(x, x)
    Z = 2.0 * np.sin(X / 6.0) * np.cos(Y / 8.0) + np.cos((X + Y) / 5.0)
    albedo = 1.0 + 0.3 * np.sin(X / 4.0) * np.cos(Y / 5.0)
    i = np.arange(X.size).reshape(X.shape)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    tri = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)])
    return TriangleMesh(np.stack([X.ravel(), Y.ravel(), Z.ravel()], -1), tri, albedo.ravel())


def _pinhole(principal_point=(24.3, 23.8)) -> Camera:
    return Camera.look_at([3.0, -2.0, 60.0], [0.0, 0.0, 0.0], up=[0, 1, 0], focal_length=0.05, pixel_pitch=PITCH,
                          width=SIZE, height=SIZE, principal_point=principal_point)  # fmt: skip


def _render(terrain: TriangleMesh, cam: Camera, device: str) -> tuple[np.ndarray, dict]:
    out = render_radiance(
        terrain.bvh(device, origin="center"), cam, SUN, photometric_model="lambert", settings=SETTINGS
    )
    assert (out["face"].numpy() >= 0).all()  # every pixel sees the terrain
    return (GAIN * out["radiance"].numpy() + BG).astype(np.float32), out


def _extract(image: np.ndarray, cam: Camera, device: str, *, reference: bool = False):
    meta = ImageMeta(name="img", time_s=0.0, camera=cam, sun_direction=SUN, sensor=SensorModel(bit_depth=0))
    ex = extract(MAP, [(image, meta)], settings=EXTRACT, device=device)
    assert ex.valid.all() and ex.subsamples[0] == 1
    if reference:
        return ex, extract_reference(MAP, [(image, meta)], settings=EXTRACT)
    return ex


def _brightness(ex) -> np.ndarray:
    return ex.brightness[0].astype(np.float64)


def test_equivalent_model_renders_and_extracts_the_pinhole_case_within_float32(terrain, device):
    pin = _pinhole()
    d1 = 0.25
    k = 1.0 / (PITCH * (1.0 + d1))
    eq = dataclasses.replace(
        pin,
        principal_point=(pin.principal_point[0], SIZE - pin.principal_point[1]),
        kmatrix=[[k, 0.0, 0.0], [0.0, -k, 0.0]],
        distortion=Distortion(spc=(d1, 0.0, 0.0, 0.0)),
    )
    assert not eq.is_pinhole and eq.view_fields()["model"] == 1  # the general path, Newton inverse included
    img_p, out_p = _render(terrain, pin, device)
    img_e, out_e = _render(terrain, eq, device)
    # the same facets (a ray within float32 rounding of an edge may take the neighbour: continuous radiance)
    assert (out_e["face"].numpy() != out_p["face"].numpy()[::-1]).mean() < 0.01
    np.testing.assert_allclose(out_e["point"].numpy(), out_p["point"].numpy()[::-1], rtol=0, atol=2e-5)  # m
    np.testing.assert_allclose(img_e, img_p[::-1], rtol=2e-6, atol=0)  # float32 rounding of the ray (7e-7)
    b_p, b_e = _brightness(_extract(img_p, pin, device)), _brightness(_extract(img_e, eq, device))
    np.testing.assert_allclose(b_e, b_p, rtol=2e-6, atol=0)  # measured 7e-7
    # the same test with the model ignored fails by far
    assert np.abs(_brightness(_extract(img_e, pin, device)) - b_p).max() > 100.0


def test_distorted_render_and_extraction_reproduce_the_pinhole_case(terrain, device):
    pin = _pinhole()
    dist = dataclasses.replace(
        pin,
        kmatrix=[[1.0 / PITCH, 0.01 / PITCH, 2000.0], [0.005 / PITCH, 1.0 / PITCH, -1500.0]],
        distortion=Distortion(
            spc=(0.03, 20.0, 0.5, -0.4), radial=(1.0, 0.2, 0.0), tangential=(0.004, -0.003)
        ),
    )
    grid = MAP.heights_to_points().reshape(-1, 3)
    moved = np.abs(dist.project(grid)[:, :2] - pin.project(grid)[:, :2]).max()
    assert moved > 4.0  # pixels: the model matters over the map (measured 4.5)
    # 1. the renderer casts each pixel along the model's ray: the hit point re-projects onto the pixel centre
    img_d, out_d = _render(terrain, dist, device)
    origin = terrain.bvh(device, origin="center").origin
    hits = out_d["point"].numpy().reshape(-1, 3).astype(np.float64) + origin
    err = np.abs(dist.project(hits)[:, :2] - dist.pixel_centers().reshape(-1, 2)).max()
    assert err < 2e-4  # pixels (float32 positions ~60 m from the camera, measured 1.2e-5)
    # 2. the extraction kernel samples where the float64 model says (float32 rounding, ~1000 DN)
    ex_d, ref_d = _extract(img_d, dist, device, reference=True)
    np.testing.assert_allclose(_brightness(ex_d), ref_d.brightness[0], rtol=0, atol=5e-3)  # measured 5e-4 DN
    # 3. map samples at the same surface points: as close to the pinhole case as pure resampling allows
    img_p, _ = _render(terrain, pin, device)
    b_p = _brightness(_extract(img_p, pin, device))
    shifted = _pinhole((pin.principal_point[0] + 0.5, pin.principal_point[1] - 0.5))  # other pixel centres
    img_s, _ = _render(terrain, shifted, device)
    resample = _brightness(_extract(img_s, shifted, device)) - b_p
    diff = _brightness(ex_d) - b_p
    wrong = _brightness(_extract(img_d, pin, device)) - b_p
    rms = lambda a: float(np.sqrt(np.mean(a**2)))  # noqa: E731
    # measured (cpu, of 530-1290 DN): resample max 11.8 / rms 3.1 DN; distorted 9.0 / 2.1; wrong model 248 / 52
    assert np.abs(diff).max() <= 1.2 * np.abs(resample).max()
    assert rms(diff) <= 1.2 * rms(resample)
    assert rms(wrong) > 10.0 * rms(resample)


def test_registration_with_the_matching_model_finds_landmarks_where_it_projects_them(device):
    x = np.linspace(-45.0, 45.0, 91)
    X, Y = np.meshgrid(x, x)
    Z = (
        2.0 * np.sin(X / 6.0) * np.cos(Y / 8.0)
        + np.cos((X + Y) / 5.0)
        + 0.6 * np.sin(X / 2.3 + 1) * np.sin(Y / 2.9)
    )
    i = np.arange(X.size).reshape(X.shape)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    tri = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)])
    mesh = TriangleMesh(np.stack([X.ravel(), Y.ravel(), Z.ravel()], -1), tri)  # albedo 1: shading only
    sun = np.array([0.6, 0.3, 0.74]) / np.linalg.norm([0.6, 0.3, 0.74])
    pin = _pinhole()
    dist = dataclasses.replace(
        pin,
        kmatrix=[[1.0 / PITCH, 0.01 / PITCH, 2000.0], [0.005 / PITCH, 1.0 / PITCH, -1500.0]],
        distortion=Distortion(spc=(0.15, 20.0, 2.0, -1.5), radial=(3.0, 0.0, 0.0), tangential=(0.01, -0.008)),
    )
    centres = [[7.0, 6.0, 0.0], [-7.0, 7.0, 0.0], [1.0, -7.0, 0.0]]
    maps = [create_lmap(mesh, c, scale=0.8, half_size=9, device=device) for c in centres]

    def measured(image_cam, model_cam):
        out = render_radiance(mesh.bvh(device, origin="center"), image_cam, sun, photometric_model="lambert",
                              settings=SETTINGS)  # fmt: skip
        meta = ImageMeta(name="img", time_s=0.0, camera=model_cam, sun_direction=sun, photometric_model="lambert",
                         sensor=SensorModel(bit_depth=0))  # fmt: skip
        images = [((GAIN * out["radiance"].numpy() + BG).astype(np.float32), meta)]
        pairs = pairs_for(maps, [meta])
        assert pairs[:, 0].tolist() == [0, 1, 2]
        reg = register(maps, images, pairs, mesh, device=device)
        assert reg.accepted.all()
        truth = image_cam.project(reg.point)[:, :2]  # where the landmark really is in the image
        return np.abs(reg.pixel - truth).max(), np.linalg.norm(reg.pixel - reg.predicted_pixel, axis=1)

    err_pin, _ = measured(pin, pin)
    err_dist, off_dist = measured(dist, dist)
    _, off_wrong = measured(dist, pin)
    # measured (cpu): pinhole 0.12 px, distorted with its model 0.14 px; with the pinhole model 0.76-1.52 px
    assert err_pin < 0.2 and err_dist < 0.2
    assert off_dist.max() < 0.2
    assert off_wrong.min() > 0.5 and off_wrong.max() > 1.2
