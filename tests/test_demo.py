"""``spcwarp demo`` end to end (small maps so it stays quick), and the figure writers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from spcwarp.cli.main import main
from spcwarp.demo import map_centres
from spcwarp.viz.figures import comparison_figure, lmap_figure


def test_demo_json_and_figures(tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(["demo", "--json", "--out", str(out), "--maps", "2", "--half-size", "16", "--device", "cpu"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert len(summary["maps"]) == 2
    for m in summary["maps"]:
        for key in ("height_rms_gsd", "height_rms_m", "albedo_rms", "valid_fraction"):
            assert np.isfinite(m[key])
        assert m["height_rms_gsd"] < 0.3 and m["albedo_rms"] < 0.03
        assert m["height_rms_gsd"] < m["initial_height_rms_gsd"]
    names = set(summary["figures"])
    assert {"lmap_00.png", "lmap_01.png", "images_00.png", "images_01.png", "convergence.png"} <= names
    for name in names:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((out / "demo.json").read_text())["maps"][0]["name"] == "map00"


def test_demo_rejects_bad_options(tmp_path, capsys):
    assert main(["demo", "--maps", "0", "--out", str(tmp_path / "d")]) == 2
    assert "--maps" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_map_centres_grid():
    c = map_centres(4, 10.0)
    np.testing.assert_allclose(c, [[-5, -5, 0], [5, -5, 0], [-5, 5, 0], [5, 5, 0]])
    assert map_centres(3, 1.0).shape == (3, 3)


def test_figures_write_png(tmp_path):
    h = np.random.default_rng(0).normal(size=(9, 9))
    lmap_figure(
        tmp_path / "a.png", h, 1 + 0.1 * h, scale=2.0, valid=h > -1, height_error=0.1 * h, truth_heights=h
    )
    ext = np.random.default_rng(1).random((3, 9, 9))
    comparison_figure(tmp_path / "b.png", ext, ext, valid=ext > 0.1, labels=["x", "y", "z"])
    for p in ("a.png", "b.png"):
        assert (tmp_path / p).read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError):
        comparison_figure(tmp_path / "c.png", ext[:0], ext[:0])
    assert not (tmp_path / "c.png").exists()
