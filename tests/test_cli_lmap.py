"""``spcwarp lmap build`` / ``spcwarp lmap score`` end to end through ``spcwarp.cli.main.main``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from spcwarp.cli.main import main
from spcwarp.io.lmapfile import read_lmap
from spcwarp.io.usd import write_scene
from spcwarp.render.raycast import RenderSettings, render_campaign
from spcwarp.scene.generate import Campaign, make_scene


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("lmapcli")
    scene = make_scene(
        "terrain", seed=3, size=120.0, campaign=Campaign(n_images=8, image_size=(96, 96), gsd_m=1.0)
    )
    path = write_scene(scene, root / "terrain.usda")
    render_campaign(path, root / "images", settings=RenderSettings(samples=2, noise=False), progress=False)
    return root


def test_build_and_score(campaign_dir, capsys):
    out = campaign_dir / "map.npz"
    rc = main(
        [
            "lmap", "build", "--scene", str(campaign_dir / "terrain.usda"), "--images",
            str(campaign_dir / "images"), "--center", "0,0,0", "--half-size", "20", "--scale", "1.0",
            "--smooth-resolution", "8", "--out", str(out), "--no-progress", "--json",
        ]
    )  # fmt: skip
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["smooth_resolution_m"] == 8.0
    assert len(summary["history"]["iterations"]) >= 1
    lmap = read_lmap(out)
    assert lmap.size == 41 and lmap.scale == 1.0
    assert np.all(np.isfinite(lmap.heights))
    assert main(["lmap", "score", str(out), "--scene", str(campaign_dir / "terrain.usda"), "--json"]) == 0
    score = json.loads(capsys.readouterr().out)
    for key in ("height_rms_gsd", "height_rms_m", "albedo_rms", "valid_fraction"):
        assert key in score
    assert score["height_rms_gsd"] < 0.3
    assert score["albedo_rms"] < 0.03
    assert score["valid_fraction"] > 0.95
    # the plain-text form names the same numbers
    assert main(["lmap", "score", str(out), "--scene", str(campaign_dir / "terrain.usda")]) == 0
    assert "height RMS" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--center", "1,2"], "--center"),
        (["--center", "a,b,c"], "--center"),
        (["--center", "0,0,0", "--scale", "-1"], "--scale"),
        (["--center", "0,0,0", "--half-size", "1"], "--half-size"),
        (["--center", "0,0,0", "--smooth-resolution", "0"], "--smooth-resolution"),
    ],
)
def test_build_bad_options(campaign_dir, tmp_path, capsys, args, message):
    base = [
        "lmap",
        "build",
        "--scene",
        str(campaign_dir / "terrain.usda"),
        "--images",
        str(campaign_dir / "images"),
    ]
    rc = main(base + args + ["--out", str(tmp_path / "x.npz"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.npz").exists()


def test_build_missing_inputs(campaign_dir, tmp_path, capsys):
    rc = main(
        ["lmap", "build", "--scene", str(tmp_path / "nope.usda"), "--images", str(campaign_dir / "images"),
         "--center", "0,0,0", "--out", str(tmp_path / "x.npz"), "--no-progress"]
    )  # fmt: skip
    assert rc == 2 and "nope.usda" in capsys.readouterr().err
    rc = main(
        ["lmap", "build", "--scene", str(campaign_dir / "terrain.usda"), "--images", str(tmp_path),
         "--center", "0,0,0", "--out", str(tmp_path / "x.npz"), "--no-progress"]
    )  # fmt: skip
    assert rc == 2 and "no spcwarp images" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def test_score_bad_file(campaign_dir, tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_text("not a map")
    assert main(["lmap", "score", str(bad), "--scene", str(campaign_dir / "terrain.usda")]) == 2
    assert "bad.npz" in capsys.readouterr().err
