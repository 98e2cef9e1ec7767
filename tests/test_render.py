"""Renderer tests: closed-form sphere brightness, limb conic, analytic shadows, supersampling, truth layers.

Every test renders on the ``device`` fixture (CPU, and CUDA when present). Images are small (<= 128^2).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.mesh import MeshBVH, TriangleMesh
from spcwarp.core.photometry import MODELS
from spcwarp.core.reference import reflectance_reference
from spcwarp.io.images import SensorModel
from spcwarp.io.usd import Scene, View
from spcwarp.render.raycast import RenderSettings, render_radiance, render_scene, render_view

R_SPHERE = 1000.0


POINT = RenderSettings(samples=1)
"""One ray through each pixel centre: the per-pixel closed forms below hold for that ray (the default
integrates 2 x 2 rays per pixel)."""


def _icosphere(subdiv: int = 5, radius: float = R_SPHERE, center=(0.0, 0.0, 0.0)):
    m = trimesh.creation.icosphere(subdivisions=subdiv, radius=radius)
    return m.vertices + np.asarray(center, dtype=np.float64), np.asarray(m.faces)


def _sphere_camera(width=96, height=96, position=(5000.0, 0.0, 0.0), target=(0.0, 0.0, 0.0), pitch=1.0e-3):
    # f/p = 200 px per radian at the boresight: the sphere (R/D = 0.2) spans ~80 px
    return Camera.look_at(position, target, focal_length=0.2, pixel_pitch=pitch, width=width, height=height)


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _facet_reference(vertices, faces, face_idx, camera, sun, model):
    """Float64 closed form on the hit facet: ray/plane intersection, facet normal, R(mu0, mu, alpha)."""
    rows, cols = np.nonzero(face_idx >= 0)
    f = face_idx[rows, cols]
    p0, p1, p2 = (vertices[faces[f, k]] for k in range(3))
    n = np.cross(p1 - p0, p2 - p0)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = camera.rays(np.stack([cols + 0.5, rows + 0.5], axis=1))
    w = camera.position
    t = np.einsum("ij,ij->i", p0 - w, n) / np.einsum("ij,ij->i", d, n)
    p = w + t[:, None] * d
    mu0 = n @ sun
    mu = -np.einsum("ij,ij->i", n, d)
    alpha = np.arccos(np.clip(-(d @ sun), -1, 1))
    r = reflectance_reference(model, mu0, mu, alpha)
    return rows, cols, t, p, n, mu0, mu, alpha, r


@pytest.mark.parametrize("model", ["lambert", "lommel-seeliger", "gaskell"])
def test_sphere_closed_form_per_pixel(device, model):
    """Radiance of every lit pixel = albedo R of the exact hit facet (float32 precision), and = the analytic
    sphere's brightness to the faceting tolerance."""
    v, f = _icosphere(5)
    mm = TriangleMesh(v, f, np.full(len(v), 0.7)).bvh(device)
    cam = _sphere_camera()
    sun = _unit([1.0, 0.8, 0.35])  # phase ~ 40 deg
    mid = MODELS[model]
    out = render_radiance(mm, cam, sun, photometric_model=model, settings=POINT)
    rad = out["radiance"].numpy()
    face = out["face"].numpy()
    code = out["shadow_code"].numpy()
    # the reference uses the vertices as the device holds them (float32 offsets from the model origin), so
    # the comparison isolates the kernel's float32 arithmetic
    v32 = mm.origin + mm.points.numpy().astype(np.float64)
    rows, cols, t, p, n, mu0, mu, alpha, r = _facet_reference(v32, f, face, cam, sun, mid)
    # a convex body casts no shadows on itself: every hit pixel is lit or faces away
    assert not np.any(code == 1)
    lit = code[rows, cols] == 0
    assert np.array_equal(lit, mu0 > 0)
    assert lit.sum() > 1500
    expect = 0.7 * r
    got = rad[rows, cols]
    err = np.abs(got - expect)
    assert err.max() < 1e-6
    # off the body the radiance is exactly 0
    assert np.all(rad[face < 0] == 0.0)
    # analytic sphere: exact intersection with the ray, normal = P / R
    d = cam.rays(np.stack([cols + 0.5, rows + 0.5], axis=1))
    w = cam.position
    b = d @ w
    disc = b * b - (w @ w - R_SPHERE**2)
    ok = disc > 0
    ts = -b - np.sqrt(np.where(ok, disc, 0.0))
    ps = w + ts[:, None] * d
    ns = ps / R_SPHERE
    mu0s = ns @ sun
    mus = -np.einsum("ij,ij->i", ns, d)
    rs = 0.7 * reflectance_reference(mid, mu0s, mus, alpha)
    # faceting: the facet normal deviates from the sphere normal by at most ~half an edge angle
    edge = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).max() / R_SPHERE
    away = ok & (mu0s > 0.15) & (mus > 0.15)
    dev = np.abs(got - rs)[away]
    assert dev.max() < 0.5 * edge
    assert dev.mean() < 0.1 * edge


def test_sphere_smooth_shading_matches_analytic(device):
    """Smooth (interpolated vertex-normal) shading of a fine icosphere reproduces the analytic sphere."""
    v, f = _icosphere(5)
    mm = TriangleMesh(v, f).bvh(device)
    cam = _sphere_camera()
    sun = _unit([1.0, -0.6, 0.4])
    out = render_radiance(
        mm, cam, sun, photometric_model="lambert", settings=RenderSettings(samples=1, shading="smooth")
    )
    rad = out["radiance"].numpy()
    nrm = out["normal"].numpy().reshape(cam.height, cam.width, 3)
    rows, cols = np.nonzero(out["face"].numpy() >= 0)
    d = cam.rays(np.stack([cols + 0.5, rows + 0.5], axis=1))
    w = cam.position
    b = d @ w
    ts = -b - np.sqrt(np.maximum(b * b - (w @ w - R_SPHERE**2), 0.0))
    ns = (w + ts[:, None] * d) / R_SPHERE
    mu0s = ns @ sun
    mus = -np.einsum("ij,ij->i", ns, d)
    away = (mu0s > 0.15) & (mus > 0.15)
    # interpolated normals are within 1e-3 rad of the sphere normal; Lambert R = mu0 follows
    ang = np.arccos(np.clip(np.einsum("ij,ij->i", nrm[rows, cols], ns), -1, 1))
    edge = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).max() / R_SPHERE  # ~0.041 rad
    assert ang[away].max() < 0.1 * edge
    assert ang[away].mean() < 0.025 * edge
    assert np.abs(rad[rows, cols] - mu0s)[away].max() < 0.1 * edge
    # flat shading of the same mesh deviates by up to ~edge / 2
    flat = render_radiance(mm, cam, sun, photometric_model="lambert", settings=POINT)["radiance"].numpy()
    assert np.abs(flat[rows, cols] - mu0s)[away].max() > 0.2 * edge


def _sphere_conic(camera: Camera, center, radius):
    """Quadratic form Q(s, l) > 0 inside the projected sphere: (d . C)^2 - (|C|^2 - r^2) |d|^2, d in pixels."""
    c = camera.axes @ (np.asarray(center, dtype=np.float64) - camera.position)  # centre in camera frame
    fp = camera.focal_length / camera.pixel_pitch
    s0, l0 = camera.principal_point
    k = c @ c - radius**2
    m = np.outer(c, c) - k * np.eye(3)

    def q(s, l):
        d = np.stack([s - s0, l - l0, np.full_like(s, fp)], axis=-1)
        return np.einsum("...i,ij,...j->...", d, m, d)

    # conic area in pixels^2 (homogeneous 3x3 matrix in (x, y, 1) with x = s - s0, y = l - l0)
    mh = m.copy()
    mh[:, 2] *= fp
    mh[2, :] *= fp
    area = math.pi * abs(np.linalg.det(mh)) / np.linalg.det(mh[:2, :2]) ** 1.5
    return q, area, mh


def test_limb_matches_projected_ellipse(device):
    """Hit pixels lie between the projected conics of the icosphere's inscribed and circumscribed spheres, and
    their count (coverage sum) matches the ellipse area; the sphere is off-axis so the conic is an ellipse."""
    v, f = _icosphere(5)
    mm = TriangleMesh(v, f).bvh(device)
    # sphere (angular radius 0.125 rad) about 0.2 rad off the boresight, wholly inside the image
    cam = _sphere_camera(width=160, height=128, position=(8000.0, 0.0, 0.0), target=(0.0, 1621.0, 803.0))
    out = render_radiance(
        mm, cam, _unit([1, 0, 0]), photometric_model="lambert", settings=RenderSettings(samples=4)
    )
    hit = out["visible"].numpy().astype(bool)
    cov = out["coverage"].numpy()
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    r_in = np.abs(np.einsum("ij,ij->i", n, v[f[:, 0]])).min()
    q_out, a_out, m_out = _sphere_conic(cam, (0, 0, 0), R_SPHERE)
    q_in, a_in, _ = _sphere_conic(cam, (0, 0, 0), r_in)
    s, l = np.meshgrid(np.arange(cam.width) + 0.5, np.arange(cam.height) + 0.5)
    inside_in = q_in(s, l) > 1e-6 * np.abs(q_in(s, l)).max()
    outside_out = q_out(s, l) < -1e-6 * np.abs(q_out(s, l)).max()
    assert inside_in.sum() > 1500 and outside_out.sum() > 5000
    border = np.concatenate(
        [q_out(s[0], l[0]), q_out(s[-1], l[-1]), q_out(s[:, 0], l[:, 0]), q_out(s[:, -1], l[:, -1])]
    )
    assert np.all(border < 0)  # the whole limb is in the image
    # the projection is an ellipse, not a circle: semi-axes differ by > 1 %
    ev = np.abs(np.linalg.eigvalsh(m_out[:2, :2]))
    assert math.sqrt(ev.max() / ev.min()) > 1.01
    assert hit[inside_in].all()
    assert not hit[outside_out].any()
    assert 0 < a_in < a_out
    area = cov.sum()
    assert a_in - 2.0 < area < a_out + 2.0
    assert abs(area - 0.5 * (a_in + a_out)) < 0.5 * (a_out - a_in) + 2.0


def _plane(half: float, z: float = 0.0, n: int = 8):
    xs = np.linspace(-half, half, n + 1)
    X, Y = np.meshgrid(xs, xs)
    verts = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], axis=1)
    tris = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            tris += [[a, a + 1, a + n + 2], [a, a + n + 2, a + n + 1]]
    return verts, np.array(tris)


def _merge(*parts):
    verts, tris, off = [], [], 0
    for v, t in parts:
        verts.append(v)
        tris.append(np.asarray(t) + off)
        off += len(v)
    return np.concatenate(verts), np.concatenate(tris)


def _plane_points(camera: Camera, z=0.0):
    s, l = np.meshgrid(np.arange(camera.width) + 0.5, np.arange(camera.height) + 0.5)
    d = camera.rays(np.stack([s.ravel(), l.ravel()], axis=1)).reshape(camera.height, camera.width, 3)
    t = (z - camera.position[2]) / d[..., 2]
    return camera.position + t[..., None] * d


def _box_shadow(q, sun, lo, hi):
    """Float64 slab test: does the ray q + t sun (t > 0) pass through the box [lo, hi]?"""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - q) / sun
        t2 = (hi - q) / sun
    tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
    return (tmax >= np.maximum(tmin, 0.0)) & (tmax > 0)


def test_block_on_plane_casts_analytic_shadow(device):
    """A box standing on a plane: shadowed plane pixels are exactly those whose Sun ray crosses the box."""
    box = trimesh.creation.box(extents=(200.0, 300.0, 250.0))
    bv = np.asarray(box.vertices) + np.array([0.0, 0.0, 125.0])
    pv, pt = _plane(1000.0)
    v, f = _merge((pv, pt), (bv, box.faces))
    mm = TriangleMesh(v, f).bvh(device)
    cam = Camera.look_at(
        (300.0, -1500.0, 2500.0), (0.0, 0.0, 0.0), focal_length=0.1, pixel_pitch=1e-3, width=128, height=96
    )
    sun = _unit([-1.0, 0.5, 0.9])
    out = render_radiance(mm, cam, sun, photometric_model="lambert", settings=POINT)
    face = out["face"].numpy()
    code = out["shadow_code"].numpy()
    rad = out["radiance"].numpy()
    on_plane = (face >= 0) & (face < len(pt))
    q = _plane_points(cam)
    lo = np.array([-100.0, -150.0, 0.0])
    hi = np.array([100.0, 150.0, 250.0])
    eps = 0.5  # metres (the ground pixel is ~20 m): classify only pixels clear of the shadow edge
    sure_shadow = _box_shadow(q, sun, lo + eps, hi - eps) & on_plane
    sure_lit = ~_box_shadow(q, sun, lo - eps, hi + eps) & on_plane
    assert sure_shadow.sum() > 80 and sure_lit.sum() > 3000
    assert np.all(code[sure_shadow] == 1)
    assert np.all(rad[sure_shadow] == 0)
    assert np.all(code[sure_lit] == 0)
    np.testing.assert_allclose(rad[sure_lit], sun[2], rtol=2e-6)
    # the box's own top and sunward faces are lit, the far faces are self-shadowed (code 2)
    on_box = face >= len(pt)
    assert (code[on_box] == 2).any() and (code[on_box] == 0).any()
    # without shadow rays the same pixels are lit
    off = render_radiance(
        mm, cam, sun, photometric_model="lambert", settings=RenderSettings(samples=1, shadows=False)
    )
    assert np.all(off["shadow_code"].numpy()[sure_shadow] == 0)
    np.testing.assert_allclose(off["radiance"].numpy()[sure_shadow], sun[2], rtol=2e-6)


@pytest.mark.parametrize("elevation_deg", [0.5, 5.0])
def test_no_self_shadowing_at_grazing_sun(device, elevation_deg):
    """A finely tessellated flat plane under a grazing Sun is lit everywhere (no shadow acne)."""
    pv, pt = _plane(500.0, z=0.0, n=64)
    pv = pv + np.array([3.0e4, -2.0e4, 0.0])  # away from the frame origin (the model origin follows the mesh)
    mm = TriangleMesh(pv, pt).bvh(device)
    cam = Camera.look_at(
        pv.mean(axis=0) + [0.0, -300.0, 1500.0],
        pv.mean(axis=0),
        focal_length=0.1,
        pixel_pitch=5e-4,
        width=64,
        height=64,
    )
    e = np.radians(elevation_deg)
    sun = np.array([np.cos(e) * 0.6, np.cos(e) * 0.8, np.sin(e)])
    out = render_radiance(mm, cam, sun, photometric_model="lambert", settings=POINT)
    vis = out["visible"].numpy().astype(bool)
    assert vis.all()
    assert np.all(out["shadow_code"].numpy() == 0)
    np.testing.assert_allclose(out["radiance"].numpy(), np.sin(e), rtol=1e-4)


def test_sphere_above_plane_casts_elliptic_shadow(device):
    """A sphere floating above a plane: its shadow is the ellipse {Q: |(Q-C) x S| < R, (Q-C).S < 0}."""
    c = np.array([100.0, -50.0, 500.0])
    rs = 250.0
    sv, sf = _icosphere(4, rs, c)
    pv, pt = _plane(1500.0)
    v, f = _merge((pv, pt), (sv, sf))
    mm = TriangleMesh(v, f).bvh(device)
    cam = Camera.look_at(
        (-400.0, -1800.0, 3000.0),
        (200.0, 200.0, 0.0),
        focal_length=0.1,
        pixel_pitch=1e-3,
        width=128,
        height=128,
    )
    sun = _unit([0.6, 0.4, 0.8])
    out = render_radiance(mm, cam, sun, photometric_model="lommel-seeliger")
    face = out["face"].numpy()
    code = out["shadow_code"].numpy()
    on_plane = (face >= 0) & (face < len(pt))
    q = _plane_points(cam)
    rel = q - c
    along = rel @ sun
    perp = np.linalg.norm(rel - along[..., None] * sun, axis=-1)
    n = np.cross(sv[sf[:, 1]] - sv[sf[:, 0]], sv[sf[:, 2]] - sv[sf[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    r_in = np.abs(np.einsum("ij,ij->i", n, sv[sf[:, 0]] - c)).min()
    sure_shadow = on_plane & (along < 0) & (perp < r_in - 0.5)
    sure_lit = on_plane & ((along > 0) | (perp > rs + 0.5))
    assert sure_shadow.sum() > 200 and sure_lit.sum() > 5000
    assert np.all(code[sure_shadow] == 1)
    assert np.all(code[sure_lit] == 0)


@pytest.mark.parametrize("n", [2, 3])
def test_supersampling_equals_block_mean_of_fine_render(device, n):
    """samples = n equals rendering at n times the resolution and averaging n x n blocks."""
    v, f = _icosphere(4)
    mm = TriangleMesh(v, f).bvh(device)
    cam = _sphere_camera(width=40, height=32, pitch=3.0e-3)
    fine = Camera(
        cam.position,
        cam.axes,
        cam.focal_length,
        cam.pixel_pitch / n,
        cam.width * n,
        cam.height * n,
        (cam.principal_point[0] * n, cam.principal_point[1] * n),
    )
    sun = _unit([1.0, 0.3, 0.2])
    coarse = render_radiance(mm, cam, sun, photometric_model="gaskell", settings=RenderSettings(samples=n))
    hi = render_radiance(mm, fine, sun, photometric_model="gaskell", settings=POINT)
    block = hi["radiance"].numpy().reshape(cam.height, n, cam.width, n).mean(axis=(1, 3))
    cov_block = hi["coverage"].numpy().reshape(cam.height, n, cam.width, n).mean(axis=(1, 3))
    diff = np.abs(coarse["radiance"].numpy() - block)
    assert diff.max() < 1.0 / n**2 and diff.mean() < 1e-5
    assert np.abs(coarse["coverage"].numpy() - cov_block).max() <= 1.0 / n**2 + 1e-6
    # the truth layers come from the pixel-centre ray whatever the sampling
    one = render_radiance(mm, cam, sun, photometric_model="gaskell")
    for k in ("face", "range", "incidence", "point", "shadow_code"):
        np.testing.assert_array_equal(coarse[k].numpy(), one[k].numpy())
    # anti-aliased limb: some pixels are partially covered
    cov = coarse["coverage"].numpy()
    assert ((cov > 0) & (cov < 1)).sum() > 20


def test_truth_layers_consistent(device):
    """range = |P - W|, angles from the normal, Sun and camera, P on the hit facet, point in float64 body frame."""
    # a sphere far from the frame origin: truth points come back in absolute body-frame metres
    c = np.array([2.0e5, -1.0e5, 3.0e4])
    v, f = _icosphere(4, R_SPHERE, c)
    alb = 0.5 + 0.4 * np.sin(v[:, 0] / 300.0)
    cam = _sphere_camera(position=c + [0.0, 5000.0, 0.0], target=c)
    sun = _unit([0.3, 1.0, 0.5])
    scene = Scene(TriangleMesh(v, f, alb), [View("v0", 0.0, cam, sun, photometric_model="gaskell")])
    (img,) = render_scene(scene, device=device, settings=POINT)
    t = img.truth
    vis = t["visible"]
    assert vis.sum() > 1000
    p = t["point"][vis]
    w = cam.position
    rng = np.linalg.norm(p - w, axis=1)
    np.testing.assert_allclose(t["range"][vis], rng, rtol=3e-6)
    nrm = t["normal"][vis].astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-6)
    to_cam = (w - p) / rng[:, None]
    np.testing.assert_allclose(np.cos(t["incidence"][vis]), nrm @ sun, atol=2e-6)
    np.testing.assert_allclose(np.cos(t["emission"][vis]), np.einsum("ij,ij->i", nrm, to_cam), atol=2e-6)
    np.testing.assert_allclose(np.cos(t["phase"][vis]), to_cam @ sun, atol=2e-6)
    # the point lies on its facet's plane, and the albedo is the barycentric blend of the facet's vertices
    fi = t["face"][vis]
    p0, p1, p2 = (v[f[fi, k]] for k in range(3))
    fn = np.cross(p1 - p0, p2 - p0)
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    assert np.abs(np.einsum("ij,ij->i", p - p0, fn)).max() < 2e-3
    # barycentric weights of P (float64) -> albedo
    m = np.stack([p0 - p2, p1 - p2], axis=2)
    ab = np.einsum("ijk,ik->ij", np.linalg.pinv(m), p - p2)
    a_ref = ab[:, 0] * alb[f[fi, 0]] + ab[:, 1] * alb[f[fi, 1]] + (1 - ab.sum(axis=1)) * alb[f[fi, 2]]
    np.testing.assert_allclose(t["albedo"][vis], a_ref, atol=2e-5)
    # layers off the body: NaN geometry, False masks, face -1
    assert np.all(np.isnan(t["range"][~vis])) and np.all(t["face"][~vis] == -1)
    assert not t["shadow"][~vis].any()
    # the shadow mask is "hit and not lit"
    assert np.array_equal(t["shadow"], vis & (t["shadow_code"] > 0))
    assert np.all(t["radiance"][t["shadow"]] == 0)
    # meta carries the camera, Sun and sensor of the view, plus the frame and its noise seed
    assert img.meta.camera == cam or np.allclose(img.meta.camera.position, cam.position)
    np.testing.assert_allclose(img.meta.sun_direction, sun)
    assert img.meta.extra["frame"] == 0 and isinstance(img.meta.extra["noise_seed"], int)


def test_expected_dn_image(device):
    """With noise off the image is gain * radiance + background, rounded, in the sensor's dtype."""
    v, f = _icosphere(3)
    sensor = SensorModel(gain=2000.0, background=15.0, read_noise=2.0, electrons_per_dn=10.0, bit_depth=12)
    cam = _sphere_camera(width=48, height=48)
    scene = Scene(
        TriangleMesh(v, f),
        [View("v0", 0.0, cam, _unit([1, 1, 0]), sensor=sensor, photometric_model="lambert")],
    )
    (img,) = render_scene(scene, device=device, settings=RenderSettings(noise=False))
    assert img.dn.dtype == np.uint16 and img.image.dtype == np.float32
    expect = np.clip(np.rint(2000.0 * img.radiance.astype(np.float64) + 15.0), 0, 4095)
    assert np.abs(img.image - expect).max() <= 1.0  # float32 rounding at .5 boundaries only
    assert (img.image != expect).mean() < 0.01
    np.testing.assert_array_equal(img.dn, img.image.astype(np.uint16))
    (noisy,) = render_scene(scene, device=device)
    (again,) = render_scene(scene, device=device)
    np.testing.assert_array_equal(noisy.dn, again.dn)
    assert (noisy.dn != img.dn).mean() > 0.5


def test_frames_are_seeded_differently(device):
    v, f = _icosphere(2)
    cam = _sphere_camera(width=32, height=32)
    views = [View(f"v{i}", float(i), cam, _unit([1, 0, 0])) for i in range(3)]
    imgs = render_scene(Scene(TriangleMesh(v, f), views), frames="0,2", device=device)
    assert [im.meta.extra["frame"] for im in imgs] == [0, 2]
    assert [im.meta.name for im in imgs] == ["v0", "v2"]
    assert imgs[0].meta.extra["noise_seed"] != imgs[1].meta.extra["noise_seed"]
    assert not np.array_equal(imgs[0].dn, imgs[1].dn)
    np.testing.assert_array_equal(imgs[0].radiance, imgs[1].radiance)


def test_generated_terrain_scene_renders(device):
    """The library path the L-map stages use: scenegen terrain -> render_scene -> images with metadata."""
    from spcwarp.scene import generate as scenegen

    scene = scenegen.make_scene(
        "terrain",
        seed=2,
        size=48.0,
        resolution=1.0,
        campaign=scenegen.Campaign(n_images=2, image_size=(40, 32)),
    )
    imgs = render_scene(scene, device=device, settings=POINT)
    assert len(imgs) == 2
    for r, v in zip(imgs, scene.views, strict=True):
        assert r.image.shape == (32, 40) and r.meta.camera.width == 40
        assert r.meta.name == v.name and r.meta.sensor == v.sensor
        np.testing.assert_allclose(r.meta.sun_direction, v.sun_direction)
        vis = r.truth["visible"]
        assert vis.mean() > 0.5
        lit = vis & ~r.truth["shadow"]
        # lit pixels: DN well above the background; radiance = albedo R of the truth angles
        expect = r.truth["albedo"] * reflectance_reference(
            MODELS[v.photometric_model],
            np.cos(r.truth["incidence"]),
            np.cos(r.truth["emission"]),
            r.truth["phase"],
        )
        np.testing.assert_allclose(r.radiance[lit], expect[lit], atol=2e-6)


def test_scene_body_bvh_is_built_once_and_reused(device):
    """The renderer casts ``scene.body.bvh(device, origin="center")``: one build for every frame and
    every later call with the same body; a TriangleMesh or its MeshBVH render the same image."""
    v, f = _icosphere(2, center=(3.0, -2.0, 1.0))
    body = TriangleMesh(v, f, np.linspace(0.8, 1.2, len(v)))
    cam = _sphere_camera(width=24, height=24)
    scene = Scene(body, [View(f"v{i}", float(i), cam, _unit([1, 0.2 * i, 0])) for i in range(3)])
    n0 = MeshBVH.builds
    first = render_scene(scene, device=device, progress=False)
    again = render_scene(scene, device=device, progress=False)
    assert MeshBVH.builds == n0 + 1
    bvh = body.bvh(device)  # the cached one
    assert MeshBVH.builds == n0 + 1
    np.testing.assert_array_equal(bvh.origin, body.bounding_center())
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.dn, b.dn)
    one = render_view(bvh, scene.views[1], index=1)
    np.testing.assert_array_equal(one.dn, first[1].dn)
    np.testing.assert_array_equal(one.truth["point"], first[1].truth["point"])
    # a BVH about another origin is used as it is: same image up to float32 rounding of the positions
    off = body.bvh(device, origin=np.array([900.0, 0.0, 0.0]))
    other = render_radiance(off, cam, scene.views[0].sun_direction, photometric_model="gaskell")
    ref = render_radiance(bvh, cam, scene.views[0].sun_direction, photometric_model="gaskell")
    assert (other["face"].numpy() == ref["face"].numpy()).mean() > 0.99
    assert MeshBVH.builds == n0 + 2


def test_smooth_normals_are_the_mesh_vertex_normals(device):
    """Smooth shading interpolates ``MeshBVH.vertex_normals``: the float64 area-weighted normals of the
    TriangleMesh rounded to float32; where a ray hits a vertex the shading normal is that vertex's."""
    v, f = _icosphere(3)
    body = TriangleMesh(v, f)
    bvh = body.bvh(device)
    np.testing.assert_array_equal(bvh.vertex_normals.numpy(), body.vertex_normals().astype(np.float32))
    k = int(np.argmax(v[:, 0]))  # the vertex facing the camera on +x
    cam = Camera.look_at((5000.0, 0.0, 0.0), v[k], focal_length=0.2, pixel_pitch=1.0e-3, width=9, height=9)
    out = render_radiance(
        bvh, cam, _unit([1, 0, 0]), photometric_model="lambert", settings=RenderSettings(shading="smooth")
    )
    nrm = out["normal"].numpy().reshape(9, 9, 3)
    # the ray through the centre (4.5, 4.5) of pixel (4, 4) is the boresight: it hits the vertex
    np.testing.assert_allclose(nrm[4, 4], body.vertex_normals()[k], atol=1e-4)


def test_camera_that_sees_nothing_raises(device):
    v, f = _icosphere(2)
    mm = TriangleMesh(v, f).bvh(device)
    cam = _sphere_camera(width=16, height=16, target=(0.0, 0.0, 1.0e5))  # looks away
    view = View("away", 0.0, cam, _unit([1, 0, 0]))
    with pytest.raises(SpcwarpError, match="frame 7 .*sees no part of the body"):
        render_view(mm, view, index=7)
    empty = render_view(mm, view, index=7, settings=RenderSettings(require_hit=False))
    assert not empty.truth["visible"].any()


def test_unknown_photometric_model(device):
    v, f = _icosphere(1)
    mm = TriangleMesh(v, f).bvh(device)
    with pytest.raises(ValueError, match="unknown photometric model 'hapke'"):
        render_radiance(mm, _sphere_camera(16, 16), _unit([1, 0, 0]), photometric_model="hapke")


def test_bad_inputs():
    with pytest.raises(ValueError, match="samples"):
        RenderSettings(samples=0)
    with pytest.raises(ValueError, match="shading"):
        RenderSettings(shading="phong")
    with pytest.raises(ValueError, match="truth layer"):
        RenderSettings(truth_layers=("range", "depth"))
    with pytest.raises(ValueError, match="indices"):
        TriangleMesh(np.zeros((3, 3)), np.array([[0, 1, 3]])).bvh("cpu")
    with pytest.raises(ValueError, match="albedo"):
        TriangleMesh(np.eye(3), np.array([[0, 1, 2]]), np.ones(2)).bvh("cpu")


def test_benchmark_body_is_closed_and_outward():
    from spcwarp.bench.render import bumpy_sphere

    v, t = bumpy_sphere(10**4)
    m = trimesh.Trimesh(v, t, process=True)
    assert abs(len(t) - 10**4) < 300
    assert m.is_watertight and m.is_winding_consistent
    assert 0.9 < m.volume / (4.0 / 3.0 * np.pi * 1000.0**3) < 1.1  # positive: outward normals


def test_parse_frames():
    from spcwarp.render.raycast import parse_frames

    assert parse_frames(None, 3) == [0, 1, 2]
    assert parse_frames("0,2,5-7", 10) == [0, 2, 5, 6, 7]
    assert parse_frames(" 3 , 1-2,3", 4) == [1, 2, 3]
    assert parse_frames([2, 0], 3) == [0, 2]
    for bad in ("a", "3-1", "1-", ""):
        with pytest.raises(ValueError):
            parse_frames(bad, 10)
    with pytest.raises(ValueError, match=r"\[10\] out of range.*10 views"):
        parse_frames("0,10", 10)
