"""Scoring a GTM against the true body (spcwarp.gtm.score, ``spcwarp gtm score``)."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from spcwarp.cli.main import main
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.gtm.score import outer_radii, score_gtm
from spcwarp.io.icq import write_icq
from spcwarp.io.usd import write_scene
from spcwarp.scene import Campaign, make_scene
from spcwarp.shape.icq import import_mesh


@functools.lru_cache(maxsize=1)
def scene():
    return make_scene("rubble-pile", seed=2, size=60.0, campaign=Campaign(n_images=2, image_size=(16, 16)))


def truth() -> TriangleMesh:
    b = scene().body
    return TriangleMesh(b.vertices, b.triangles)


def _rot(axis, deg) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = np.radians(deg)
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


def test_outer_radii_of_a_sphere(device):
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=5, radius=30.0)
    d = np.random.default_rng(0).normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = outer_radii(TriangleMesh(ball.vertices, ball.faces), d, device=device)
    # the icosphere's facets lie inside the sphere by at most R (1 - cos(edge / R / 2)) ~ 0.02 m
    assert np.all(r <= 30.0 + 1e-4) and np.all(r > 29.95)


def test_truth_at_q_scores_zero_and_known_errors_are_found(device):
    q = 16
    exact = import_mesh(truth().to_trimesh(), q, unit="m", center=np.zeros(3), device=device)
    sc = score_gtm(exact, truth(), scale=2.0, device=device)
    assert sc.seams_ok and sc.vectors_expected == 6 * q * q + 2 and sc.missed == 0
    assert sc.radial_rms_m < 2e-4 and abs(sc.volume_rel_error) < 1e-9
    # every vector 1 % out: radial error 0.01 r of the truth along it, volume 1.01^3
    big = ShapeModel(1.01 * exact.vectors, "m")
    sc = score_gtm(big, truth(), scale=2.0, device=device)
    r = np.linalg.norm(exact.distinct_vertices()[0], axis=1)
    assert sc.radial_mean_m == pytest.approx(0.01 * r.mean(), rel=1e-3)
    assert sc.radial_rms_m == pytest.approx(0.01 * np.sqrt(np.mean(r**2)), rel=1e-3)
    assert sc.radial_rms_over_scale == pytest.approx(sc.radial_rms_m / 2.0)
    assert sc.volume_rel_error == pytest.approx(1.01**3 - 1, rel=1e-6)
    # the error along the normal: each radial error times |cos(direction, truth normal)|
    e, c = sc.errors_m, sc.cos_normal
    assert sc.normal_rms_m == pytest.approx(float(np.sqrt(np.mean((e * c) ** 2))), rel=1e-12)
    assert 0.2 * sc.radial_rms_m < sc.normal_rms_m < sc.radial_rms_m
    graze = c < 0.3
    assert sc.grazing_fraction == pytest.approx(graze.mean())
    assert sc.radial_rms_m_not_grazing == pytest.approx(float(np.sqrt(np.mean(e[~graze] ** 2))))
    assert 0.0 < sc.grazing_fraction < 0.2  # boulders on the rubble pile
    # a torn seam is counted
    torn = exact.vectors.copy()
    torn[0, 0, 0] *= 1.001
    assert not score_gtm(ShapeModel(torn, "m"), truth(), device=device).seams_ok


def test_the_gauge_is_removed_by_the_similarity(device):
    """A GTM in a body frame rotated by 2 deg, shifted 3 m and scaled by 1.01 (the gauge of a
    solution) scores as the truth once the similarity back to the true frame is applied."""
    q = 16
    exact = import_mesh(truth().to_trimesh(), q, unit="m", center=np.zeros(3), device=device)
    s, rot, t = 1.0 / 1.01, _rot([1, 2, 3], 2.0), np.array([3.0, -1.0, 0.5])
    # the estimated frame: x_est = R^T (x_true - t) / s, so x_true = s R x_est + t
    est = ShapeModel(((exact.vectors - t) @ rot) / s, "m")
    raw = score_gtm(est, truth(), device=device)
    fixed = score_gtm(est, truth(), similarity=(s, rot, t), device=device)
    assert raw.radial_rms_m > 0.2
    # off the ICQ directions after the transform: the facets between the vectors, not the vectors
    assert fixed.radial_rms_m < 1e-3 and abs(fixed.volume_rel_error) < 1e-9


def test_gtm_score_cli(tmp_path, capsys, monkeypatch):
    path = tmp_path / "scene.usda"
    write_scene(scene(), path)
    exact = import_mesh(truth().to_trimesh(), 8, unit="m", center=np.zeros(3), device="cpu")
    model = tmp_path / "gtm.icq"
    write_icq(ShapeModel(1.02 * exact.vectors, "m").in_unit("km"), model)
    capsys.readouterr()
    assert (
        main(
            ["gtm", "score", str(model), "--scene", str(path), "--scale", "0.5", "--json", "--device", "cpu"]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["q"] == 8 and out["seams_ok"] and out["work"] is None and "similarity" not in out
    assert out["volume_rel_error"] == pytest.approx(1.02**3 - 1, rel=1e-6)
    assert out["radial_rms_over_scale"] == pytest.approx(out["radial_rms_m"] / 0.5)
    # --work: the similarity of the project's score and its map scale (both stood in for here)
    import spcwarp.gtm.work as gw
    import spcwarp.project.work as pw

    sim = {"scale": 1 / 1.02, "rotation": np.eye(3).tolist(), "translation_m": [0.0, 0.0, 0.0]}
    monkeypatch.setattr(pw, "score_project", lambda work, scene, device=None: {"similarity": sim})
    monkeypatch.setattr(gw, "project_lmaps", lambda work: ([type("M", (), {"scale": 1.5})()], 3))
    assert main(["gtm", "score", str(model), "--scene", str(path), "--work", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["radial_rms_m"] < 1e-3 and abs(out["volume_rel_error"]) < 1e-6  # float32 casts on a GPU: 5e-9
    assert out["scale_m"] == 1.5 and out["similarity"]["scale"] == pytest.approx(1 / 1.02)
    assert main(["gtm", "score", str(model), "--scene", str(path), "--scale", "-1"]) == 2
    assert "--scale" in capsys.readouterr().err
    assert main(["gtm", "score", str(tmp_path / "none.icq"), "--scene", str(path)]) == 2
    assert "none.icq" in capsys.readouterr().err
    # a model in metres scored as km (the default unit) is 1000 times the body: one line, exit 2
    in_m = tmp_path / "gtm_m.icq"
    write_icq(exact, in_m)
    assert main(["gtm", "score", str(in_m), "--scene", str(path), "--device", "cpu"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 1 and "gtm_m.icq" in err[0] and "--unit" in err[0] and "times that of the scene" in err[0]
    )
    assert main(["gtm", "score", str(in_m), "--unit", "m", "--scene", str(path), "--device", "cpu"]) == 0
