"""USD scenes keep a camera's K-matrix and distortion (``spcwarp:kmatrix``, ``spcwarp:distortion:*``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pxr import Sdf, Usd, Vt

from spcwarp.core.camera import Camera, Distortion
from spcwarp.core.errors import InputFileError
from spcwarp.io.usd import DISTORTION_ATTRS, KMATRIX_ATTR, Scene, View, read_scene, write_scene
from spcwarp.scene.generate import icosphere

F, PITCH, W, H = 0.05, 2.0e-5, 320, 240
K = [[1.0 / PITCH, 0.01 / PITCH, 1.0e6], [0.0, -1.0 / PITCH, -1.0e6]]  # lines flipped, X Y cross term
LENS = Distortion(spc=(-0.01, 1000.0, 2.0, -3.0), radial=(-4.0, 5.0, 0.0), tangential=(-1e-3, 2e-3))


def _camera(k: int, **model) -> Camera:
    rng = np.random.default_rng(k)
    d = rng.normal(size=3)
    return Camera.look_at(1000.0 * d / np.linalg.norm(d), rng.normal(size=3), focal_length=F, pixel_pitch=PITCH,
                          width=W, height=H, principal_point=(161.3, 118.7), **model)  # fmt: skip


def _scene(models: list[tuple[str, dict]]) -> Scene:
    v, f = icosphere(1)
    views = [View(f"v{k}", 100.0 * k, _camera(k, **m), [1.0, 0.0, 0.0], camera_name=name)
             for k, (name, m) in enumerate(models)]  # fmt: skip
    return Scene(((v * 100.0).astype(np.float32).astype(np.float64), f), views)


@pytest.mark.parametrize("ext", ["usda", "usdc"])
def test_lens_models_round_trip(tmp_path, ext):
    """K-matrix and distortion come back exactly (double attributes); a pinhole stays a pinhole."""
    models = [
        ("Lens", {"kmatrix": K, "distortion": LENS}),
        ("Lens", {"kmatrix": K, "distortion": LENS}),
        ("Pin", {}),
        ("Spc", {"distortion": Distortion(spc=(0.02, 2000.0, -5.0, 8.0))}),
    ]
    sc = _scene(models)
    path = write_scene(sc, tmp_path / f"s.{ext}")
    back = read_scene(path)
    pts = np.random.default_rng(9).normal(size=(40, 3)) * 20.0
    got = {(v.camera_name, v.time_s): v.camera for v in back.views}  # every camera at every time code
    for v in sc.views:
        a, b = v.camera, got[v.camera_name, v.time_s]
        assert b.is_pinhole == a.is_pinhole
        assert (b.kmatrix is None) == (a.kmatrix is None) and b.distortion == a.distortion
        if a.kmatrix is not None:
            assert np.array_equal(b.kmatrix, a.kmatrix)
        pa, pb = a.project(pts), b.project(pts)
        assert np.allclose(pa, pb, rtol=0, atol=1e-9 * np.nanmax(np.abs(pa)), equal_nan=True)
    stage = Usd.Stage.Open(str(path))
    pin = stage.GetPrimAtPath("/World/Pin")
    assert not pin.GetAttribute(KMATRIX_ATTR) and not pin.GetAttribute(DISTORTION_ATTRS["spc"])
    assert list(stage.GetPrimAtPath("/World/Lens").GetAttribute(KMATRIX_ATTR).Get()) == sum(K, [])
    assert not stage.GetPrimAtPath("/World/Spc").GetAttribute(KMATRIX_ATTR)  # only what the camera has
    # without the attributes the model is lost: the test above can fail
    lens = _camera(0, kmatrix=K, distortion=LENS)
    assert (
        np.nanmax(
            np.abs(dataclasses.replace(lens, kmatrix=None, distortion=None).project(pts) - lens.project(pts))
        )
        > 5
    )


def test_a_model_that_changes_between_views_is_time_sampled(tmp_path):
    models = [
        ("Cam", {"distortion": LENS}),
        ("Cam", {}),
        ("Cam", {"distortion": Distortion(radial=(1.0, 0, 0))}),
    ]
    sc = _scene(models)
    path = write_scene(sc, tmp_path / "s.usda")
    stage = Usd.Stage.Open(str(path))
    attr = stage.GetPrimAtPath("/World/Cam").GetAttribute(DISTORTION_ATTRS["radial"])
    assert attr.GetNumTimeSamples() == 3
    back = {v.time_s: v.camera for v in read_scene(path).views}
    assert back[0.0].distortion == LENS and back[200.0].distortion == Distortion(radial=(1.0, 0.0, 0.0))
    assert back[100.0].is_pinhole  # written as zeros


def test_bad_lens_attributes_name_the_file_and_attribute(tmp_path):
    path = write_scene(_scene([("Lens", {"kmatrix": K})]), tmp_path / "s.usda")
    stage = Usd.Stage.Open(str(path))
    stage.GetPrimAtPath("/World/Lens").GetAttribute(KMATRIX_ATTR).Set(Vt.DoubleArray([1.0, 2.0, 3.0]))
    stage.GetRootLayer().Save()
    with pytest.raises(InputFileError, match=KMATRIX_ATTR) as err:
        read_scene(path)
    assert str(path) in str(err.value) and "/World/Lens" in str(err.value)
    # a distortion term of the wrong type or size names its attribute
    stage.GetPrimAtPath("/World/Lens").GetAttribute(KMATRIX_ATTR).Clear()
    stage.GetPrimAtPath("/World/Lens").CreateAttribute(
        DISTORTION_ATTRS["spc"], Sdf.ValueTypeNames.Double2
    ).Set((1, 2))
    stage.GetRootLayer().Save()
    with pytest.raises(InputFileError, match=DISTORTION_ATTRS["spc"]):
        read_scene(path)
    stage.GetPrimAtPath("/World/Lens").RemoveProperty(DISTORTION_ATTRS["spc"])
    # a model that folds inside the image is refused by the camera, with the prim named
    stage.GetPrimAtPath("/World/Lens").GetAttribute(KMATRIX_ATTR).Set(Vt.DoubleArray(sum(K, [])))
    stage.GetPrimAtPath("/World/Lens").CreateAttribute(
        DISTORTION_ATTRS["radial"], Sdf.ValueTypeNames.Double3
    ).Set((-2000.0, 0, 0))
    stage.GetRootLayer().Save()
    with pytest.raises(InputFileError, match="not invertible") as err:
        read_scene(path)
    assert "/World/Lens" in str(err.value)
