"""USD scene files: round trips, stages written with the plain pxr API, camera conventions, errors."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdRender, Vt

from spcwarp.core.camera import Camera
from spcwarp.core.errors import InputFileError
from spcwarp.core.mesh import TriangleMesh
from spcwarp.io.images import SensorModel
from spcwarp.io.usd import Scene, Spin, View, read_scene, write_scene
from spcwarp.scene.generate import icosphere


def _body(subdiv: int = 2, radius: float = 100.0) -> TriangleMesh:
    v, f = icosphere(subdiv)
    v = (v * radius).astype(np.float32).astype(np.float64)
    rng = np.random.default_rng(5)
    return TriangleMesh(v, f, 1.0 + 0.1 * rng.uniform(-1, 1, len(v)))


def _scene(n_views: int = 4) -> Scene:
    rng = np.random.default_rng(0)
    views = []
    for k in range(n_views):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        cam = Camera.look_at(
            d * 1000.0,
            rng.normal(size=3) * 5.0,
            focal_length=0.1234567891,
            pixel_pitch=1.1e-5,
            width=64,
            height=48,
            principal_point=(31.7, 24.3 + k),
        )
        s = rng.normal(size=3)
        views.append(
            View(
                f"v{k}",
                1000.0 * k + 0.25,
                cam,
                s / np.linalg.norm(s),
                sensor=SensorModel(seed=k, read_noise=0.5 * k, bit_depth=12 + k % 2),
                exposure_s=0.1 * (k + 1),
                photometric_model=["gaskell", "lambert"][k % 2],
                sun_distance_au=1.1 + 0.01 * k,
            )
        )
    return Scene(_body(), views, {"kind": "test", "seed": 3}, spin=Spin.from_ra_dec(30, 60, 3600 * 5, 10))


@pytest.mark.parametrize("ext,mpu", [("usda", 1.0), ("usdc", 1.0), ("usda", 0.01)])
def test_round_trip(tmp_path, ext, mpu):
    sc = replace(_scene(), meters_per_unit=mpu)
    p = tmp_path / f"s.{ext}"
    write_scene(sc, p)
    r = read_scene(p)
    assert r.meters_per_unit == mpu
    if mpu == 1.0:
        assert np.array_equal(r.body.vertices, sc.body.vertices)  # float32-exact vertices survive point3f[]
    else:
        assert np.abs(r.body.vertices - sc.body.vertices).max() < 1e-7 * 100.0
    assert np.array_equal(r.body.triangles, sc.body.triangles)
    assert np.array_equal(r.body.albedo, sc.body.albedo)
    assert r.metadata == sc.metadata
    assert np.allclose(r.spin.pole, sc.spin.pole, atol=1e-15) and r.spin.rate == sc.spin.rate
    assert len(r.views) == len(sc.views)
    pts = np.random.default_rng(1).normal(size=(50, 3)) * 100.0
    for a, b in zip(sc.views, r.views, strict=True):
        pa, pb = a.camera.project(pts), b.camera.project(pts)
        assert np.abs(pa - pb).max() <= 1e-9 * np.abs(pa).max()
        assert np.abs(a.camera.position - b.camera.position).max() <= 1e-9 * np.linalg.norm(a.camera.position)
        assert np.abs(a.sun_direction - b.sun_direction).max() < 1e-12
        assert a.sensor == b.sensor
        assert a.photometric_model == b.photometric_model
        assert b.exposure_s == a.exposure_s
        assert b.time_s == a.time_s and b.time_code == a.time_s
        assert b.sun_distance_au == a.sun_distance_au
        assert b.camera.focal_length == a.camera.focal_length
        assert b.camera.pixel_pitch == a.camera.pixel_pitch
        assert b.camera.principal_point == a.camera.principal_point
        assert (b.camera.width, b.camera.height) == (64, 48)


def test_spin_is_written_as_stage_transform(tmp_path):
    """The body prim's local-to-world at each time code is the Spin rotation."""
    sc = _scene()
    p = tmp_path / "s.usda"
    write_scene(sc, p)
    stage = Usd.Stage.Open(str(p))
    body = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Body"))
    for v in sc.views:
        M = np.array(body.ComputeLocalToWorldTransform(Usd.TimeCode(v.time_s))).T
        assert np.abs(M[:3, :3] - sc.spin.rotation(v.time_s)).max() < 1e-12
        # and the camera prim's world position is R(t) W_body
        cam = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Camera"))
        C = np.array(cam.ComputeLocalToWorldTransform(Usd.TimeCode(v.time_s))).T
        assert np.allclose(C[:3, 3], sc.spin.rotation(v.time_s) @ v.camera.position, rtol=0, atol=1e-9)
        # the light's +Z is the Sun direction in the stage frame
        L = np.array(
            UsdGeom.Xformable(stage.GetPrimAtPath("/World/Sun")).ComputeLocalToWorldTransform(
                Usd.TimeCode(v.time_s)
            )
        ).T
        assert np.allclose(L[:3, 2], sc.spin.rotation(v.time_s) @ v.sun_direction, atol=1e-12)


def _hand_stage(path, *, mpu=0.01, with_light=True, with_camera=True, with_mesh=True, extra_light=False):
    """A stage written with plain pxr calls and no spcwarp attributes: a cube of quads in cm."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, mpu)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.Xform.Define(stage, "/Root")
    if with_mesh:
        mesh = UsdGeom.Mesh.Define(stage, "/Root/Rock")
        pts = [(x, y, z) for z in (-100, 100) for y in (-100, 100) for x in (-100, 100)]
        quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
        mesh.CreatePointsAttr([Gf.Vec3f(*p) for p in pts])
        mesh.CreateFaceVertexCountsAttr([4] * 6)
        mesh.CreateFaceVertexIndicesAttr([i for q in quads for i in q])
        rz = mesh.AddRotateZOp()
        rz.Set(0.0, 1.0)
        rz.Set(90.0, 2.0)
    if with_camera:
        cam = UsdGeom.Camera.Define(stage, "/Root/Cam")
        cam.AddTranslateOp().Set(Gf.Vec3d(0, 0, 1000))  # 10 m up +z, looking down -z at the rock
        cam.CreateFocalLengthAttr(50.0)
        cam.CreateHorizontalApertureAttr(36.0)
        cam.CreateVerticalApertureAttr(24.0)
    if with_light:
        light = UsdLux.DistantLight.Define(stage, "/Root/Sun")
        light.AddRotateXOp().Set(-90.0)  # local +Z -> world +Y
        if extra_light:
            UsdLux.DistantLight.Define(stage, "/Root/Sun2")
    settings = UsdRender.Settings.Define(stage, "/Render/Settings")
    settings.CreateResolutionAttr(Gf.Vec2i(60, 40))
    stage.GetRootLayer().Save()
    return path


def test_hand_built_stage_loads_with_defaults(tmp_path):
    sc = read_scene(_hand_stage(tmp_path / "hand.usda"))
    # quads -> 12 triangles, cm -> m
    assert sc.body.n_triangles == 12 and sc.body.n_vertices == 8
    assert np.allclose(np.abs(sc.body.vertices), 1.0)
    assert np.all(sc.body.albedo == 1.0)
    tm = sc.body.to_trimesh()
    assert tm.is_watertight and tm.is_winding_consistent and tm.volume == pytest.approx(8.0)
    assert sc.meters_per_unit == 0.01 and sc.up_axis == "Y"
    assert [v.time_code for v in sc.views] == [1.0, 2.0]
    assert [v.time_s for v in sc.views] == [1 / 24, 2 / 24]  # default timeCodesPerSecond 24
    for v in sc.views:
        assert v.sensor == SensorModel()
        assert v.photometric_model == "gaskell"
        assert v.exposure_s == 1.0
        c = v.camera
        assert (c.width, c.height) == (60, 40)
        assert c.focal_length == pytest.approx(0.05)  # 50 tenths of a cm = 50 mm
        assert c.pixel_pitch == pytest.approx(0.036 / 60)  # 36 x 24 aperture, 60 x 40 image: no conform
        assert c.principal_point == (30.0, 20.0)
    # time code 1: body unrotated; camera 10 m above along +z, boresight -z, image up (-c2) = +y
    v1, v2 = sc.views
    assert np.allclose(v1.camera.position, [0, 0, 10], atol=1e-12)
    assert np.allclose(v1.camera.axes, [[1, 0, 0], [0, -1, 0], [0, 0, -1]], atol=1e-12)
    assert np.allclose(v1.sun_direction, [0, 1, 0], atol=1e-12)
    # time code 2: body turned +90 deg about z, so world +y is body -x and world +x is body +y
    assert np.allclose(v2.sun_direction, [1, 0, 0], atol=1e-12)
    assert np.allclose(v2.camera.axes[0], [0, -1, 0], atol=1e-12)


def test_albedo_primvars(tmp_path):
    p = _hand_stage(tmp_path / "alb.usda")
    stage = Usd.Stage.Open(str(p))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Rock"))
    pv = UsdGeom.PrimvarsAPI(mesh)
    pv.CreatePrimvar("displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.uniform).Set(
        Vt.Vec3fArray([Gf.Vec3f(0.3 * (k + 1)) for k in range(6)])
    )
    stage.GetRootLayer().Save()
    sc = read_scene(p)
    # vertex 0 is in faces 0, 2, 4 (values 0.3, 0.9, 1.5): the per-face values average onto vertices
    assert sc.body.albedo[0] == pytest.approx((0.3 + 0.9 + 1.5) / 3, rel=1e-6)
    pv.CreatePrimvar("albedo", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex).Set(
        Vt.FloatArray([0.5 + 0.125 * k for k in range(8)])
    )
    stage.GetRootLayer().Save()
    sc = read_scene(p)  # the albedo primvar wins over displayColor
    assert np.array_equal(sc.body.albedo, 0.5 + 0.125 * np.arange(8))


def _project_gf(cam: Gf.Camera, world_pt, w, h):
    fr = cam.frustum
    q = fr.ComputeProjectionMatrix().Transform(fr.ComputeViewMatrix().Transform(Gf.Vec3d(*world_pt)))
    return ((q[0] + 1) / 2 * w, (1 - q[1]) / 2 * h)


@pytest.mark.parametrize("offsets", [(0.0, 0.0), (1.5, -2.0)])
def test_camera_convention_matches_gfcamera(tmp_path, offsets):
    """A point on the camera's -Z axis lands on the principal point; all points match GfCamera's frustum."""
    path = tmp_path / "cam.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    mesh = UsdGeom.Mesh.Define(stage, "/Body")
    v, f = icosphere(1)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(v.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr([3] * len(f))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(f.reshape(-1).astype(np.int32)))
    UsdLux.DistantLight.Define(stage, "/Sun")
    cam = UsdGeom.Camera.Define(stage, "/Cam")
    xf = Gf.Matrix4d().SetRotate(Gf.Rotation(Gf.Vec3d(0.3, -0.5, 0.8), 37.0)) * Gf.Matrix4d().SetTranslate(
        Gf.Vec3d(3.0, -2.0, 40.0)
    )
    cam.AddTransformOp().Set(xf)
    cam.CreateFocalLengthAttr(0.5)
    cam.CreateHorizontalApertureAttr(0.32)
    cam.CreateVerticalApertureAttr(0.24)
    cam.CreateHorizontalApertureOffsetAttr(offsets[0] * 0.32 / 80)
    cam.CreateVerticalApertureOffsetAttr(offsets[1] * 0.32 / 80)
    UsdRender.Settings.Define(stage, "/Render/Settings").CreateResolutionAttr(Gf.Vec2i(80, 60))
    stage.GetRootLayer().Save()
    view = read_scene(path).views[0]
    c = view.camera
    assert c.principal_point == pytest.approx((40.0 - offsets[0], 30.0 + offsets[1]), abs=1e-4)
    M = np.array(xf).T
    on_axis = M[:3, 3] - 25.0 * M[:3, 2]  # 25 units down the camera's -Z
    s, l, depth = c.project(on_axis)[0]
    assert (s, l) == pytest.approx(c.principal_point, abs=1e-9)
    assert depth == pytest.approx(25.0)
    up_pt = on_axis + 1.0 * M[:3, 1]  # towards the camera's +Y: image up = smaller line
    right_pt = on_axis + 1.0 * M[:3, 0]  # towards +X: larger sample
    assert c.project(up_pt)[0, 1] < l and c.project(right_pt)[0, 0] > s
    stage2 = Usd.Stage.Open(str(path))
    gcam = UsdGeom.Camera(stage2.GetPrimAtPath("/Cam")).GetCamera(Usd.TimeCode.Default())
    rng = np.random.default_rng(2)
    for _ in range(20):
        p = on_axis + rng.normal(size=3) * 3.0
        assert c.project(p)[0, :2] == pytest.approx(_project_gf(gcam, p, 80, 60), abs=1e-4)


@pytest.mark.parametrize(
    "policy,expect_pitch",
    [
        ("expandAperture", 0.036 / 100),  # 36x24 aperture, square 100x100 image: vA expands to 36
        ("cropAperture", 0.024 / 100),  # hA cropped to 24
        ("adjustApertureWidth", 0.024 / 100),
        ("adjustApertureHeight", 0.036 / 100),
    ],
)
def test_aspect_ratio_conform(tmp_path, policy, expect_pitch):
    p = _hand_stage(tmp_path / "c.usda")
    stage = Usd.Stage.Open(str(p))
    s = UsdRender.Settings(stage.GetPrimAtPath("/Render/Settings"))
    s.GetResolutionAttr().Set(Gf.Vec2i(100, 100))
    s.CreateAspectRatioConformPolicyAttr(policy)
    stage.GetRootLayer().Save()
    c = read_scene(p).views[0].camera
    assert c.pixel_pitch == pytest.approx(expect_pitch)
    s.GetAspectRatioConformPolicyAttr().Set("adjustPixelAspectRatio")
    stage.GetRootLayer().Save()
    with pytest.raises(InputFileError, match="non-square"):
        read_scene(p)


def test_errors_name_the_file(tmp_path):
    for kw, msg in [
        ({"with_mesh": False}, "no body"),
        ({"with_camera": False}, "no camera"),
        ({"with_light": False}, "no Sun"),
        ({"extra_light": True}, "DistantLight"),
    ]:
        p = _hand_stage(tmp_path / f"e_{msg.replace(' ', '_')}.usda", **kw)
        with pytest.raises(InputFileError, match=msg) as ei:
            read_scene(p)
        assert str(p) in str(ei.value)
    bad = tmp_path / "junk.usda"
    bad.write_text("this is not usd\n")
    with pytest.raises(InputFileError, match="cannot open"):
        read_scene(bad)
    with pytest.raises(InputFileError, match="no such file"):
        read_scene(tmp_path / "missing.usda")
    # an unknown photometric model is named with its attribute
    p = tmp_path / "s.usda"
    write_scene(_scene(1), p)
    stage = Usd.Stage.Open(str(p))
    stage.GetPrimAtPath("/World/Body").GetAttribute("spcwarp:photometry:model").Set("hapke-ish")
    stage.GetRootLayer().Save()
    with pytest.raises(InputFileError, match="spcwarp:photometry:model"):
        read_scene(p)


def test_bad_mesh_and_writer_inputs(tmp_path):
    with pytest.raises(ValueError):
        TriangleMesh(np.zeros((3, 3)), np.array([[0, 1, 3]]))
    with pytest.raises(ValueError):
        TriangleMesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), np.ones(2))
    with pytest.raises(ValueError, match="usda"):
        write_scene(_scene(1), tmp_path / "x.obj")
    p = _hand_stage(tmp_path / "m.usda")
    stage = Usd.Stage.Open(str(p))
    UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Rock")).GetFaceVertexIndicesAttr().Set([0, 1, 99] + [0] * 21)
    stage.GetRootLayer().Save()
    with pytest.raises(InputFileError, match="out of range"):
        read_scene(p)


def test_meshes_merged_and_left_handed(tmp_path):
    """Two meshes (one translated, one left-handed) merge into the first mesh's frame, outward."""
    path = tmp_path / "two.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    v, f = icosphere(1)
    for name, shift, left in (("A", (0, 0, 0), False), ("B", (5, 0, 0), True)):
        m = UsdGeom.Mesh.Define(stage, f"/{name}")
        m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(v.astype(np.float32)))
        m.CreateFaceVertexCountsAttr([3] * len(f))
        ff = f[:, [0, 2, 1]] if left else f
        m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(ff.reshape(-1).astype(np.int32)))
        if left:
            m.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
        m.AddTranslateOp().Set(Gf.Vec3d(*shift))
    UsdLux.DistantLight.Define(stage, "/Sun")
    UsdGeom.Camera.Define(stage, "/Cam").AddTranslateOp().Set(Gf.Vec3d(0, 0, 50))
    stage.GetRootLayer().Save()
    sc = read_scene(path)
    assert sc.body.n_vertices == 2 * len(v)
    assert sc.views[0].camera.width == 2048  # UsdRender fallback resolution without settings
    import trimesh

    tm = trimesh.Trimesh(sc.body.vertices, sc.body.triangles, process=False)
    parts = tm.split(only_watertight=True)
    assert len(parts) == 2 and all(p.volume > 0 for p in parts)
    assert sc.body.vertices[len(v) :, 0].mean() == pytest.approx(5.0, abs=1e-6)


def test_spin_rotation():
    s = Spin.from_ra_dec(0.0, 90.0, 100.0, 0.0)
    assert np.allclose(s.rotation(25.0), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    s = Spin.from_ra_dec(123.0, -40.0, 3600.0, 17.0)
    R = s.rotation(1234.5)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-14) and np.linalg.det(R) == pytest.approx(1.0)
    assert np.allclose(R[:, 2], s.pole) and s.pole[2] == pytest.approx(math.sin(math.radians(-40)))


def test_translated_body_and_animated_parent(tmp_path):
    """World -> body uses the body's full (translated, rotating) transform; camera parents are composed."""
    path = tmp_path / "anim.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 2.0)  # scene unit = 2 m
    v, f = icosphere(1)
    m = UsdGeom.Mesh.Define(stage, "/Body")
    m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy((10 * v).astype(np.float32)))
    m.CreateFaceVertexCountsAttr([3] * len(f))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(f.reshape(-1).astype(np.int32)))
    m.AddTranslateOp().Set(Gf.Vec3d(100, 0, 0))
    rx = m.AddRotateXOp()
    rx.Set(0.0, 0.0)
    rx.Set(30.0, 10.0)
    sc_xf = UsdGeom.Xform.Define(stage, "/Craft")
    tr = sc_xf.AddTranslateOp()
    tr.Set(Gf.Vec3d(100, 0, 200), 0.0)
    tr.Set(Gf.Vec3d(100, -50, 200), 10.0)
    UsdGeom.Camera.Define(stage, "/Craft/Cam")  # looks down -z at the body from above
    sun = UsdLux.DistantLight.Define(stage, "/Sun")
    sun.AddRotateYOp().Set(90.0)  # local +Z -> world +X
    stage.GetRootLayer().Save()
    sc = read_scene(path)
    assert len(sc.views) == 2
    for v, t in zip(sc.views, (0.0, 10.0), strict=True):
        a = math.radians(30.0 * t / 10.0)
        Rb = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
        cam_world = np.array([100.0, -5.0 * t, 200.0])
        expect_w = 2.0 * Rb.T @ (cam_world - [100.0, 0, 0])
        assert np.allclose(v.camera.position, expect_w, atol=1e-9)
        assert np.allclose(v.camera.axes[2], Rb.T @ [0, 0, -1], atol=1e-12)
        assert np.allclose(v.sun_direction, Rb.T @ [1, 0, 0], atol=1e-12)
    assert np.allclose(np.linalg.norm(sc.body.vertices, axis=1), 20.0, rtol=1e-6)  # 10 units x 2 m


def test_instanced_mesh_is_found(tmp_path):
    """A body inside an instanceable reference (an instance proxy) is read like any mesh."""
    path = tmp_path / "inst.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    v, f = icosphere(1)
    proto = stage.CreateClassPrim("/Proto")
    m = UsdGeom.Mesh.Define(stage, "/Proto/Rock")
    m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy((3 * v).astype(np.float32)))
    m.CreateFaceVertexCountsAttr([3] * len(f))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(f.reshape(-1).astype(np.int32)))
    inst = UsdGeom.Xform.Define(stage, "/Body").GetPrim()
    inst.GetReferences().AddInternalReference(proto.GetPath())
    inst.SetInstanceable(True)
    UsdGeom.Xformable(inst).AddTranslateOp().Set(Gf.Vec3d(0, 0, 0))
    UsdLux.DistantLight.Define(stage, "/Sun")
    UsdGeom.Camera.Define(stage, "/Cam").AddTranslateOp().Set(Gf.Vec3d(0, 0, 30))
    stage.GetRootLayer().Save()
    sc = read_scene(path)
    assert sc.body.n_vertices == len(v)
    assert np.allclose(np.linalg.norm(sc.body.vertices, axis=1), 3.0, rtol=1e-6)
