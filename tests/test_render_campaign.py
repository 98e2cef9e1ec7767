"""Campaign rendering: USD round trip, on-disk layout, completeness, resume, CLI errors without partial output."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from spcwarp.cli.main import main
from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.io.images import read_campaign, read_image_raw, read_truth
from spcwarp.io.usd import read_scene, with_views, write_scene
from spcwarp.render import raycast as render_mod
from spcwarp.render.raycast import (
    MANIFEST_NAME,
    RenderSettings,
    partial_directory,
    render_campaign,
    render_scene,
)
from spcwarp.scene import generate as scenegen
from spcwarp.scene.generate import Campaign


@pytest.fixture(scope="module")
def small_scene():
    """A 4-view rubble-pile (subdivision 3) at 48 x 40 pixels."""
    return scenegen.make_scene(
        "rubble-pile", seed=3, resolution=3, campaign=Campaign(n_images=4, image_size=(48, 40))
    )


@pytest.fixture()
def stage(small_scene, tmp_path) -> Path:
    return write_scene(small_scene, tmp_path / "scene.usda")


def _files(d: Path) -> dict[str, float]:
    return {p.name: p.stat().st_mtime_ns for p in d.iterdir()}


def test_usd_round_trip_renders_like_memory(device, small_scene, stage, tmp_path):
    """render_campaign(USD) == render_scene(read_scene(USD)) pixel for pixel, metadata and truth included;
    and the USD scene renders like the in-memory scene up to USD's float32 points."""
    out = render_campaign(stage, tmp_path / "out", device=device, progress=False)
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["frames"] == [0, 1, 2, 3]
    assert not partial_directory(out).exists()
    scene = read_scene(stage)
    mem = render_scene(scene, device=device)
    disk = read_campaign(out)
    assert len(disk) == 4
    for r, (img, meta) in zip(mem, disk, strict=True):
        assert meta.name == r.meta.name
        np.testing.assert_array_equal(img, r.image.astype(np.float64))
        raw = read_image_raw(out / f"{meta.name}.png")
        assert raw.dtype == np.uint16
        np.testing.assert_array_equal(raw, r.dn)
        assert meta.to_dict() == r.meta.to_dict()
        truth = read_truth(out / f"{meta.name}.png")
        assert set(truth) == set(RenderSettings().truth_layers)
        for k, v in truth.items():
            np.testing.assert_array_equal(v, r.truth[k])
    # the in-memory scene (float64 points) and its USD copy (float32 points) give nearly the same radiance
    direct = render_scene(small_scene, device=device, frames=[0])[0]
    vis = direct.truth["visible"] & mem[0].truth["visible"]
    assert vis.sum() > 100
    assert np.abs(direct.radiance[vis] - mem[0].radiance[vis]).mean() < 1e-3


def test_formats(stage, tmp_path):
    for fmt, dtype in (("exr", np.float32), ("tiff", np.uint16), ("fits", np.uint16)):
        out = render_campaign(stage, tmp_path / fmt, frames="1", format=fmt, device="cpu", progress=False)
        ((img, meta),) = read_campaign(out)
        ext = {"tiff": "tif"}.get(fmt, fmt)
        assert read_image_raw(out / f"{meta.name}.{ext}").dtype == dtype
        assert meta.extra["frame"] == 1 and img.max() > meta.sensor.background


def test_resume_after_interruption(stage, tmp_path, monkeypatch):
    """An interrupted run leaves only the hidden partial directory; resume renders just the missing frames."""
    out = tmp_path / "out"
    real = render_mod.write_image
    calls = []

    def flaky(path, *a, **k):
        calls.append(Path(path).name)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(path, *a, **k)

    monkeypatch.setattr(render_mod, "write_image", flaky)
    with pytest.raises(KeyboardInterrupt):
        render_campaign(stage, out, device="cpu", progress=False)
    part = partial_directory(out)
    assert not out.exists() and part.is_dir()
    assert not (part / MANIFEST_NAME).exists()
    before = _files(part)
    monkeypatch.setattr(render_mod, "write_image", real)
    render_campaign(stage, out, device="cpu", resume=True, progress=False)
    assert out.is_dir() and not part.exists()
    after = _files(out)
    for name in ("Camera_0000.png", "Camera_0001.png", "Camera_0000.json"):
        assert after[name] == before[name]  # not re-rendered
    full = render_campaign(stage, tmp_path / "ref", device="cpu", progress=False)
    for (a, ma), (b, mb) in zip(read_campaign(out), read_campaign(full), strict=True):
        np.testing.assert_array_equal(a, b)
        assert ma.to_dict() == mb.to_dict()


def test_resume_extends_finished_campaign(stage, tmp_path):
    out = render_campaign(stage, tmp_path / "out", frames="0-1", device="cpu", progress=False)
    before = _files(out)
    render_campaign(stage, out, frames="0-2", device="cpu", resume=True, progress=False)
    after = _files(out)
    assert after["Camera_0000.png"] == before["Camera_0000.png"]
    assert "Camera_0002.png" in after
    assert json.loads((out / MANIFEST_NAME).read_text())["frames"] == [0, 1, 2]
    # resuming with other settings is refused, and the finished directory stays as it was
    with pytest.raises(ValueError, match="cannot resume"):
        render_campaign(
            stage, out, settings=RenderSettings(samples=3), device="cpu", resume=True, progress=False
        )
    assert (out / MANIFEST_NAME).is_file()


def test_existing_output_needs_resume_or_overwrite(stage, tmp_path):
    """A folder that is not an earlier campaign is never resumed into nor replaced (issue 8); a campaign
    is replaced only with overwrite."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("user data")
    with pytest.raises(ValueError, match="exists"):
        render_campaign(stage, out, device="cpu", progress=False)
    assert (out / "keep.txt").exists()
    with pytest.raises(ValueError, match="not a spcwarp-campaign output"):
        render_campaign(stage, out, device="cpu", resume=True, progress=False)
    with pytest.raises(ValueError, match="not a spcwarp-campaign output"):
        render_campaign(stage, out, frames="0", device="cpu", overwrite=True, progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    assert (out / "keep.txt").read_text() == "user data"
    camp = render_campaign(stage, tmp_path / "camp", frames="0", device="cpu", progress=False)
    with pytest.raises(ValueError, match="--overwrite"):
        render_campaign(stage, camp, frames="1", device="cpu", progress=False)
    render_campaign(stage, camp, frames="1", device="cpu", overwrite=True, progress=False)
    assert json.loads((camp / MANIFEST_NAME).read_text())["frames"] == [1]
    assert not (camp / "Camera_0000.png").exists()


def test_camera_that_sees_nothing_leaves_no_output(small_scene, tmp_path):
    v = small_scene.views[1]
    away = type(v)(
        name="Away_0000",
        time_s=v.time_s + 1.0,
        camera=type(v.camera).look_at(
            v.camera.position,
            2.0 * v.camera.position,
            focal_length=0.1,
            pixel_pitch=1e-5,
            width=16,
            height=16,
        ),
        sun_direction=v.sun_direction,
        camera_name="Away",
    )
    path = write_scene(with_views(small_scene, [*small_scene.views[:2], away]), tmp_path / "away.usda")
    with pytest.raises(SpcwarpError, match=r"frame \d \(Away_0000\).*sees no part"):
        render_campaign(path, tmp_path / "out", device="cpu", progress=False)
    assert not (tmp_path / "out").exists() and not partial_directory(tmp_path / "out").exists()


def test_cli_render(stage, tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(
        [
            "render",
            str(stage),
            "--out",
            str(out),
            "--device",
            "cpu",
            "--frames",
            "0,2-3",
            "--samples",
            "2",
            "--quiet",
        ]
    )
    assert rc == 0
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["frames"] == [0, 2, 3] and manifest["settings"]["samples"] == 2


@pytest.mark.parametrize(
    "case",
    ["unknown-model", "no-camera", "no-light", "no-mesh", "bad-frames", "not-usd"],
)
def test_cli_errors_one_line_no_output(stage, tmp_path, capsys, case):
    text = stage.read_text()
    bad = tmp_path / "bad.usda"
    frames = []
    if case == "unknown-model":
        assert 'string spcwarp:photometry:model = "gaskell"' in text
        bad.write_text(
            text.replace(
                'string spcwarp:photometry:model = "gaskell"', 'string spcwarp:photometry:model = "hapke"'
            )
        )
    elif case == "no-camera":
        bad.write_text(text.replace('def Camera "Camera"', 'def Xform "Camera"'))
    elif case == "no-light":
        bad.write_text(text.replace('def DistantLight "Sun"', 'def Xform "Sun"'))
    elif case == "no-mesh":
        bad.write_text(text.replace('def Mesh "Body"', 'def Xform "Body"'))
    elif case == "bad-frames":
        bad = stage
        frames = ["--frames", "1,9"]
    else:
        bad.write_text("this is not a USD file\n")
    out = tmp_path / "out"
    rc = main(["render", str(bad), "--out", str(out), "--device", "cpu", "--quiet", *frames])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert err.startswith("spcwarp: error:") and "\n" not in err
    assert not out.exists() and not partial_directory(out).exists()
    if case == "unknown-model":
        assert "hapke" in err
    if case == "bad-frames":
        assert "[9]" in err


def test_read_scene_errors_are_input_errors(tmp_path):
    p = tmp_path / "empty.usda"
    p.write_text("#usda 1.0\n")
    with pytest.raises(InputFileError):
        render_campaign(p, tmp_path / "out", device="cpu", progress=False)
    assert not (tmp_path / "out").exists()


def test_committed_example_scene_renders(tmp_path):
    """scenes/tiny_rubble.usda (committed) renders through the CLI; DN match the sensor model of each view."""
    from spcwarp.core.photometry import MODELS
    from spcwarp.core.reference import reflectance_reference

    stage = Path(__file__).resolve().parents[1] / "scenes" / "tiny_rubble.usda"
    out = tmp_path / "tiny"
    assert (
        main(["render", str(stage), "--out", str(out), "--device", "cpu", "--samples", "1", "--quiet"]) == 0
    )
    images = read_campaign(out)
    assert len(images) == 4
    for img, meta in images:
        assert img.shape == (48, 64)
        t = read_truth(out / f"{meta.name}.png")
        lit = t["visible"] & ~t["shadow"]
        assert lit.sum() > 50
        r = t["albedo"] * reflectance_reference(
            MODELS[meta.photometric_model], np.cos(t["incidence"]), np.cos(t["emission"]), t["phase"]
        )
        np.testing.assert_allclose(t["radiance"][lit], r[lit], atol=2e-6)
        expect = meta.sensor.expected_dn(t["radiance"])
        z = (img - expect) / meta.sensor.sigma(expect)
        assert abs(z.mean()) < 5 / np.sqrt(z.size) + 0.05 and 0.8 < z.std() < 1.2
