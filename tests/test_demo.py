"""``spcwarp demo`` end to end (small maps so it stays quick), and the figure writers."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from spcwarp.cli.main import main
from spcwarp.demo import map_centres
from spcwarp.viz.figures import comparison_figure, lmap_figure


def _count_builds_and_uploads(monkeypatch) -> dict:
    """Record every MeshBVH build (its mesh, device, origin), every ImageStack upload and the scene the
    demo generates."""
    import spcwarp.lmap.extract as extract_mod
    import spcwarp.scene.generate as generate_mod
    from spcwarp.core.mesh import MeshBVH

    seen: dict = {"builds": [], "uploads": 0, "scene": None, "builds_before": MeshBVH.builds}
    bvh_init = MeshBVH.__init__
    stack_init = extract_mod.ImageStack.__init__
    make_scene = generate_mod.make_scene

    def counted_bvh(self, *args, **kwargs):
        bvh_init(self, *args, **kwargs)
        seen["builds"].append((self.source, self.device, tuple(np.round(self.origin, 3))))

    def counted_stack(self, *args, **kwargs):
        stack_init(self, *args, **kwargs)
        seen["uploads"] += 1

    @functools.wraps(make_scene)  # the CLI reads make_scene's defaults from its signature
    def kept_scene(*args, **kwargs):
        seen["scene"] = make_scene(*args, **kwargs)
        return seen["scene"]

    monkeypatch.setattr(MeshBVH, "__init__", counted_bvh)
    monkeypatch.setattr(extract_mod.ImageStack, "__init__", counted_stack)
    monkeypatch.setattr(generate_mod, "make_scene", kept_scene)
    return seen


def test_demo_json_and_figures(tmp_path, capsys, monkeypatch):
    from spcwarp.core.mesh import MeshBVH

    seen = _count_builds_and_uploads(monkeypatch)
    out = tmp_path / "demo"
    n_maps = 2
    rc = main(
        [
            "demo",
            "--json",
            "--out",
            str(out),
            "--maps",
            str(n_maps),
            "--half-size",
            "16",
            "--device",
            "cpu",
            "--geometry-rounds",
            "0",
        ]
    )
    assert rc == 0
    # the rendered images are uploaded once, as one ImageStack that every call taking images shares
    assert seen["uploads"] == 1
    # BVH builds. Render, scene and truth side: the scene body (the truth) is one TriangleMesh, so its
    # BVH about the bounding-box centre is built exactly once for every frame, and truth scoring may
    # add at most one per map centre (a map's start and its result share the centre and the mesh):
    # at most 1 + n_maps builds of the body. L-map side (the smoothed shape): not bounded here.
    assert MeshBVH.builds - seen["builds_before"] == len(seen["builds"])
    body = seen["scene"].body
    body_builds = [b for b in seen["builds"] if b[0] is body]
    centre = tuple(np.round(body.bounding_center(), 3))
    assert [b for b in body_builds if b[2] == centre] == [(body, "cpu", centre)]
    assert len(body_builds) <= 1 + n_maps, body_builds
    # whichever side builds, a (mesh, device, origin) is built once: every build goes through the cache
    keys = [(id(m), dev, o) for m, dev, o in seen["builds"]]
    assert len(keys) == len(set(keys))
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


def test_demo_estimates_the_cameras_from_nominal_geometry(tmp_path, capsys):
    """With the geometry step the demo starts from perturbed cameras and reports the recovered error."""
    out = tmp_path / "demo"
    rc = main(["demo", "--json", "--out", str(out), "--maps", "2", "--half-size", "16", "--device", "cpu",
               "--geometry-rounds", "3"])  # fmt: skip
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    g = summary["geometry"]["scores"]
    assert len(summary["geometry"]["rounds"]) == 3
    assert g["start_camera_error_px"] > 1.5  # nominal errors of a few pixels
    assert g["camera_error_px"] < 0.6 * g["start_camera_error_px"], g
    for m in summary["maps"]:
        assert m["height_rms_gsd"] < m["initial_height_rms_gsd"]
