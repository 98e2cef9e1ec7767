"""The SPC project from nominal geometry, end to end through the CLI: init, tile, iterate (resumable
after SIGKILL), status, score; the estimators never read the truth; scores are invariant to the gauge."""

from __future__ import annotations

import ast
import dataclasses
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from spcwarp.cli.main import main
from spcwarp.core.camera import Camera
from spcwarp.core.mesh import TriangleMesh
from spcwarp.project.score import camera_errors_px, similarity_transform, transform_camera
from spcwarp.project.spc import IterateSettings

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> int:
    try:
        return main(list(args))
    except SystemExit as exc:
        return int(exc.code or 0)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("spc")
    scene = d / "t.usda"
    make = "scene make terrain --size 120 --resolution 0.5 --roughness 2 --images 12 --image-size 128 --gsd 1"
    assert _run(*make.split(), "--out", str(scene), "--focal-length", "0.012", "--emission", "5,35") == 0
    assert _run("render", str(scene), "--out", str(d / "r"), "--device", "cpu") == 0
    perturb = "--pointing-mrad 1 --position-frac 0.005 --seed 1"
    assert _run("campaign", "perturb", str(d / "r"), "--out", str(d / "n"), *perturb.split()) == 0
    plane = d / "plane.obj"
    s = 200.0
    trimesh.Trimesh([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]], [[0, 1, 2], [0, 2, 3]]).export(plane)
    return {"dir": d, "scene": scene, "nominal": d / "n", "plane": plane}


def _project(campaign: dict, name: str, images: Path | None = None) -> Path:
    work = campaign["dir"] / name
    assert (
        _run(
            "project",
            "init",
            str(work),
            "--images",
            str(images or campaign["nominal"]),
            "--shape",
            str(campaign["plane"]),
        )
        == 0
    )
    assert (
        _run(
            "project",
            "tile",
            str(work),
            "--scale",
            "1",
            "--half-size",
            "12",
            "--max-maps",
            "6",
            "--device",
            "cpu",
        )
        == 0
    )
    return work


def _json(capsys, *args: str) -> dict:
    capsys.readouterr()
    assert _run(*args, "--json") == 0
    return json.loads(capsys.readouterr().out)


def test_project_reduces_the_camera_error_and_resumes(campaign, capsys):
    work = _project(campaign, "w")
    # tiling again is a no-op
    assert (
        _json(capsys, "project", "tile", str(work), "--scale", "1", "--half-size", "12")["created"] is False
    )
    rounds = _json(capsys, "project", "iterate", str(work), "--rounds", "2", "--device", "cpu")
    assert [r["round"] for r in rounds] == [1, 2]
    assert all(r["accepted"] > 0 for r in rounds)
    st = _json(capsys, "project", "status", str(work))
    assert st["last_round"] == 2 and st["images"] == 12 and st["landmarks"] >= 3
    figs = campaign["dir"] / "figs"
    capsys.readouterr()
    assert (
        _run(
            "project",
            "score",
            str(work),
            "--scene",
            str(campaign["scene"]),
            "--device",
            "cpu",
            "--figures",
            str(figs),
            "--json",
        )
        == 0
    )
    out = capsys.readouterr().out
    json.loads(out, parse_constant=lambda c: pytest.fail(f"non-finite {c} in the scores"))
    sc = json.loads(out)
    for key in (
        "camera_error_px",
        "camera_error_observed_px",
        "n_images_observed",
        "pointing_rms_mrad",
        "position_rms_m",
        "landmark_rms_m",
        "landmark_rms_gsd",
        "lmap_height_rms_gsd",
        "start_height_rms_gsd",
        "pole_error_deg",
        "formal_over_true",
        "n_images",
        "n_landmarks",
        "n_observations",
        "similarity",
        "snr",
    ):
        assert key in sc
    assert sc["pole_error_deg"] is None  # a terrain patch
    # the solve must do better than the nominal geometry, and the maps better than the plane
    assert sc["camera_error_px"] < 0.8 * sc["start_camera_error_px"], sc
    assert sc["lmap_height_rms_gsd"] < sc["start_height_rms_gsd"], sc
    assert sc["n_observations"] > 0 and sc["snr"] > 10
    assert (figs / "convergence.png").is_file() and (figs / "landmarks.png").is_file()
    assert list(figs.glob("residuals_*.png"))
    # a later run continues with the next round
    more = _json(capsys, "project", "iterate", str(work), "--rounds", "1", "--device", "cpu")
    assert [r["round"] for r in more] == [3]
    assert not (work / "maps" / "r001").exists() and (work / "maps" / "r003").is_dir()


def test_iterate_killed_mid_round_resumes_without_losing_or_repeating(campaign):
    work = _project(campaign, "k")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [
        sys.executable,
        "-m",
        "spcwarp.cli.main",
        "project",
        "iterate",
        str(work),
        "--rounds",
        "3",
        "--device",
        "cpu",
        "--json",
    ]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    db = work / "catalog.sqlite"

    def done_rounds() -> list[int]:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            return [
                r for (r,) in con.execute("SELECT round FROM rounds WHERE status = 'done' ORDER BY round")
            ]
        finally:
            con.close()

    deadline = time.time() + 240
    while time.time() < deadline and not done_rounds() and proc.poll() is None:
        time.sleep(0.2)
    time.sleep(0.5)  # into the next round
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = done_rounds()
    assert before, "no round finished before the kill"
    assert (
        subprocess.run(
            cmd[:6] + ["--rounds", "1", "--device", "cpu"], env=env, capture_output=True
        ).returncode
        == 0
    )
    after = done_rounds()
    assert after == list(range(1, len(before) + 2)), (before, after)  # contiguous: none lost, none repeated
    con = sqlite3.connect(db)
    obs_rounds = {r for (r,) in con.execute("SELECT DISTINCT round FROM observations")}
    con.close()
    assert max(obs_rounds) == after[-1]


def test_estimators_never_read_the_truth(campaign, capsys):
    """Garbage in every sidecar's meta.truth changes nothing that iterate computes."""
    import shutil

    bad = campaign["dir"] / "n_bad"
    shutil.copytree(campaign["nominal"], bad)
    for side in bad.glob("*.json"):
        d = json.loads(side.read_text())
        if d.get("format") != "spcwarp-image":
            continue
        cam = d["meta"]["truth"]["camera"]
        cam["position_m"] = [1e6, -1e6, 3.0]
        d["meta"]["truth"]["sun_direction"] = [1.0, 0.0, 0.0]
        side.write_text(json.dumps(d))
    a = _project(campaign, "ta")
    b = _project(campaign, "tb", images=bad)
    ra = _json(capsys, "project", "iterate", str(a), "--rounds", "1", "--device", "cpu")
    rb = _json(capsys, "project", "iterate", str(b), "--rounds", "1", "--device", "cpu")
    for key in ("accepted", "used", "rms_px", "camera_shift_px", "landmark_shift_m"):
        assert ra[0][key] == rb[0][key], key


def test_only_the_scorers_reach_for_the_truth():
    allowed = {
        "spcwarp/io/images.py",
        "spcwarp/project/work.py",
        "spcwarp/project/perturb.py",
        "spcwarp/navigation/score.py",
        "spcwarp/project/spicecampaign.py",  # carries the truth of a rendered campaign over, unread
    }
    for path in sorted((ROOT / "spcwarp").rglob("*.py")):
        rel = str(path.relative_to(ROOT))
        tree = ast.parse(path.read_text())
        names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
        names |= {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
        names |= {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
        if names & {"read_true_geometry", "read_true_rotation"}:
            assert rel in allowed, f"{rel} reads the true geometry"
    # and in work.py only the scoring function (and its body, _score_project) does
    src = (ROOT / "spcwarp/project/work.py").read_text()
    tree = ast.parse(src)
    for fn in [n for n in tree.body if isinstance(n, ast.FunctionDef)]:
        body = ast.get_source_segment(src, fn)
        if "read_true_" in body:
            assert fn.name in ("score_project", "_score_project"), fn.name


def test_camera_error_is_invariant_to_a_similarity_of_the_whole_solution():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-30, 30, size=(20, 3))
    pts[:, 2] *= 0.1
    cams = [
        Camera.look_at(
            rng.normal(size=3) * 50 + [0, 0, 1000.0],
            [0, 0, 0],
            focal_length=0.012,
            pixel_pitch=12e-6,
            width=96,
            height=96,
        )
        for _ in range(5)
    ]
    c, s_ = np.cos(0.2), np.sin(0.2)
    rot = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1.0]])
    scale, t = 1.3, np.array([5.0, -2.0, 7.0])
    # the "estimate" is the truth carried by the inverse similarity: a pure gauge difference
    est_pts = (pts - t) @ rot / scale
    est_cams = [transform_camera(cam, 1 / scale, rot.T, -(rot.T @ t) / scale) for cam in cams]
    s, r, tt = similarity_transform(est_pts, pts)
    moved = [transform_camera(cam, s, r, tt) for cam in est_cams]
    assert np.nanmax(camera_errors_px(moved, cams, [pts] * 5)) < 1e-6
    # and a real error of one pixel shows up
    off = [transform_camera(cams[0], 1.0, np.eye(3), cams[0].axes[0] * 1.0)] + cams[1:]
    err = camera_errors_px(off, cams, [pts] * 5)
    assert 0.5 < err[0] < 2.0 and np.nanmax(err[1:]) < 1e-9


def test_bad_project_input_is_one_line_and_exit_2(campaign, tmp_path, capsys, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.chdir(empty)
    cases = [
        ["project", "init", ".", "--images", str(campaign["nominal"]), "--shape", str(campaign["plane"])],
        [
            "project",
            "init",
            str(tmp_path / "p"),
            "--images",
            str(tmp_path / "nope"),
            "--shape",
            str(campaign["plane"]),
        ],
        [
            "project",
            "init",
            str(tmp_path / "q"),
            "--images",
            str(campaign["nominal"]),
            "--shape",
            "missing.obj",
        ],
        ["project", "iterate", str(tmp_path / "not-a-project")],
        ["project", "tile", str(tmp_path / "not-a-project"), "--scale", "-1"],
    ]
    for argv in cases:
        capsys.readouterr()
        assert _run(*argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("spcwarp: error:"), (argv, err)
    # nothing was created, and the working directory is untouched
    assert empty.is_dir() and not any(empty.iterdir())
    assert not (tmp_path / "p").exists() and not (tmp_path / "q").exists()


def test_the_newest_stored_gtm_is_the_shape_of_the_next_round(campaign):
    from spcwarp.core.shapemodel import ShapeModel
    from spcwarp.gtm.work import store_gtm
    from spcwarp.io.catalog import Catalog, catalog_path
    from spcwarp.project.work import load_state

    work = _project(campaign, "gtm_hook")
    with Catalog.open(catalog_path(work)) as cat:
        before = load_state(work, cat)[0].shape
    older = ShapeModel.ellipsoid(4, 300.0, 300.0, 200.0, unit="m")
    newer = ShapeModel.ellipsoid(8, 310.0, 300.0, 200.0, unit="m")
    store_gtm(work, older, 1)
    store_gtm(work, newer, 2)
    with Catalog.open(catalog_path(work)) as cat:
        shape = load_state(work, cat)[0].shape
    assert len(shape.vertices) != len(before.vertices)
    expect = newer.to_mesh(unit="m", albedo=False)
    np.testing.assert_array_equal(np.asarray(shape.vertices), np.asarray(expect.vertices))
    np.testing.assert_array_equal(np.asarray(shape.triangles), np.asarray(expect.triangles))


def test_tile_add_fills_in_between_the_landmarks_once_per_round(campaign, capsys):
    from scipy.spatial import cKDTree

    from spcwarp.io.catalog import Catalog, catalog_path

    work = _project(campaign, "add")  # 6 maps at overlap 0.3
    with Catalog.open(catalog_path(work)) as cat:
        old = cat.landmarks()
    assert _run("project", "iterate", str(work), "--rounds", "1", "--device", "cpu") == 0
    add = ("project", "tile", str(work), "--scale", "1", "--half-size", "12", "--add", "--overlap", "0.6")
    out = _json(capsys, *add, "--max-maps", "8", "--device", "cpu")
    assert out["created"] is True and out["round"] == 1 and 0 < out["added"] <= 8
    assert out["landmarks"] == len(old) + out["added"]
    again = _json(capsys, *add, "--device", "cpu")  # once per finished round
    assert again["created"] is False and again["added"] == 0 and again["landmarks"] == out["landmarks"]
    with Catalog.open(catalog_path(work)) as cat:
        lms = cat.landmarks()
    new = lms[len(old) :]
    assert [x.name for x in lms[: len(old)]] == [x.name for x in old]
    assert all(x.name.startswith("AB") for x in new) and len({x.name for x in lms}) == len(lms)
    spacing = 0.4 * 25 * 1.0  # (1 - F)(2Q + 1) S
    d, _ = cKDTree(np.array([x.center for x in old])).query(np.array([x.center for x in new]))
    assert np.all(d >= 0.5 * spacing - 1e-9)
    assert all((work / x.map_file).is_file() and x.map_file.startswith("maps/r000/") for x in new)
    # the next round builds and registers the new maps too, and the scores cover them
    rounds = _json(capsys, "project", "iterate", str(work), "--rounds", "1", "--device", "cpu")
    last = rounds[-1]
    assert last["round"] == 2 and last["maps"] + len(last["inactive_maps"]) == out["landmarks"]
    with Catalog.open(catalog_path(work)) as cat:
        obs = cat.observations(2)
        ids = {x.id for x in new}
    assert any(int(i) in ids for i in np.asarray(obs.landmark_id)[np.asarray(obs.used, bool)])
    sc = _json(capsys, "project", "score", str(work), "--scene", str(campaign["scene"]), "--device", "cpu")
    assert sc["n_landmarks"] == out["landmarks"] and np.isfinite(sc["camera_error_px"])
    # bad input: another map size, or --add before any tiles
    capsys.readouterr()
    assert _run("project", "tile", str(work), "--scale", "2", "--half-size", "12", "--add") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--scale 1" in err[0]
    bare = campaign["dir"] / "add_bare"
    init = ("project", "init", str(bare), "--images", str(campaign["nominal"]))
    assert _run(*init, "--shape", str(campaign["plane"])) == 0
    assert _run("project", "tile", str(bare), "--scale", "1", "--add") == 2
    assert "project tile first" in capsys.readouterr().err


def _plane_problem():
    from spcwarp.core.mesh import TriangleMesh

    s = 200.0
    plane = TriangleMesh([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]], [[0, 1, 2], [0, 2, 3]])
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.uniform(-40, 40, (12, 2)), np.zeros(12)])
    cams = [
        Camera.look_at(
            [x, y, 1000.0], [0, 0, 0], focal_length=0.012, pixel_pitch=12e-6, width=128, height=128
        )
        for x, y in ((-80, 0), (80, 0), (0, -80), (0, 80))
    ]
    obs_i, obs_l, obs_p = [], [], []
    for i, cam in enumerate(cams):
        for k, p in enumerate(pts):
            obs_i.append(i)
            obs_l.append(k)
            obs_p.append(cam.project(p[None])[0, :2])
    obs = {"obs_image": np.array(obs_i), "obs_landmark": np.array(obs_l), "obs_pixel": np.array(obs_p)}
    return plane, pts, cams, obs, rng


def test_formal_over_true_compares_sigma_and_error_in_the_same_frame():
    """A solution off by a common 2 m translation (the gauge the priors fix) whose formal sigma is
    that translation's size: ratio 1 in the solution's frame; after the similarity the error is ~0."""
    from spcwarp.project.score import score_solution

    plane, pts, cams, obs, rng = _plane_problem()
    shift = np.array([1.0, -1.0, 1.0]) * 2.0 / np.sqrt(3.0)  # |shift| = 2 m
    est_cams = [transform_camera(c, 1.0, np.eye(3), shift) for c in cams]
    cov = np.repeat((np.eye(3) * 4.0 / 3.0)[None], len(pts), axis=0)  # trace 4 m^2: sigma 2 m
    sc = score_solution(
        cameras=est_cams,
        start_cameras=cams,
        true_cameras=cams,
        landmarks=pts + shift + rng.normal(0, 1e-3, pts.shape),
        landmark_covariance=cov,
        lmaps=[],
        start_lmaps=[],
        truth=plane,
        device="cpu",
        **obs,
    )
    assert sc["formal_over_true"] == pytest.approx(1.0, rel=0.01)
    assert sc["formal_over_true_after_similarity"] > 100  # the similarity took the gauge out of the error
    assert sc["camera_error_px"] < 0.01 and sc["landmark_rms_m"] < 0.01
    assert sc["n_images_observed"] == 4 and sc["camera_error_observed_px"] == pytest.approx(
        sc["camera_error_px"]
    )
    keep = obs["obs_image"] != 0
    keep[np.flatnonzero(obs["obs_image"] == 0)[:2]] = True  # image 0 keeps 2 landmarks: not counted
    few = {k: v[keep] for k, v in obs.items()}
    sc2 = score_solution(
        cameras=est_cams,
        start_cameras=cams,
        true_cameras=cams,
        landmarks=pts + shift,
        landmark_covariance=cov,
        lmaps=[],
        start_lmaps=[],
        truth=plane,
        device="cpu",
        **few,
    )
    assert sc2["n_images_observed"] == 3


def test_a_poorly_determined_landmark_does_not_turn_the_scoring_similarity():
    """Exact cameras, one landmark 5 m off: the scoring similarity (formal weights, Huber weights)
    stays the identity (camera error ~0); a plain least-squares fit would turn the network and show in
    every camera."""
    from spcwarp.project.score import score_solution, similarity_weights

    plane, pts, cams, obs, _ = _plane_problem()
    est = pts.copy()
    est[0] += [0.0, 0.0, 5.0]
    cov = np.repeat((np.eye(3) * 1e-4)[None], len(pts), axis=0)
    cov[0] = np.eye(3) * 9.0
    kw = {"cameras": cams, "start_cameras": cams, "true_cameras": cams, "landmarks": est}
    kw |= {"lmaps": [], "start_lmaps": [], "truth": plane, "device": "cpu"}
    good = score_solution(landmark_covariance=cov, **kw, **obs)
    robust = score_solution(landmark_covariance=None, **kw, **obs)  # no covariance: Huber weights alone
    assert good["camera_error_px"] < 0.01 and robust["camera_error_px"] < 0.01
    assert robust["landmark_rms_m"] > 5.0 / np.sqrt(len(pts)) * 0.9  # the bad landmark still shows
    s, r, t = similarity_transform(est, pts)  # the plain least-squares fit turns the network
    plain = camera_errors_px([transform_camera(c, s, r, t) for c in cams], cams, [pts] * len(cams))
    assert np.sqrt(np.mean(plain**2)) > 0.05  # 0.09 px
    assert similarity_weights(cov, len(pts))[0] < 1e-4


def test_one_far_landmark_of_a_flat_network_does_not_tilt_the_gauge():
    """Nine landmarks of a terrain patch (240 m across, 3 m of relief), one 5 m off vertically: the
    robust similarity equals the fit without it. A Huber weight alone leaves the outlier a pull of
    k sigma, which on so flat a network tilted the gauge by 13 mrad (0.5 px on every camera score)."""
    from spcwarp.project.score import robust_similarity, rotation_angle

    rng = np.random.default_rng(3)
    x = np.c_[rng.uniform(-120, 120, (9, 2)), rng.normal(0, 3, 9)]
    y = x + rng.normal(0, 0.1, x.shape)
    y[0, 2] += 5.0
    s, rot, t = robust_similarity(x, y)
    s0, rot0, t0 = similarity_transform(x[1:], y[1:])
    assert rotation_angle(rot, rot0) < 5e-5
    assert abs(s - s0) < 1e-5 and np.abs(t - t0).max() < 5e-3


def test_iterate_selection_limits_reach_maps_and_registration(monkeypatch, capsys):
    """--max-emission / --max-incidence set one selection for building and registering the maps."""
    import spcwarp.project.work as work_mod

    seen = {}

    def fake(work, settings, **kw):
        seen["settings"] = settings
        return {"rounds": []}

    monkeypatch.setattr(work_mod, "iterate_project", fake)
    monkeypatch.setattr(work_mod, "check_project", lambda w: type("C", (), {"close": lambda self: None})())
    _run("project", "iterate", "somewhere", "--max-emission", "30", "--max-incidence", "65", "--json")
    st = seen["settings"]
    assert st.selection.max_emission_deg == 30.0 and st.selection.max_incidence_deg == 65.0
    assert st.mapping.selection == st.selection
    # the rest of the loop's mapping settings stay the loop's (its maps keep their level)
    assert st.mapping == dataclasses.replace(IterateSettings().mapping, selection=st.selection)
    assert st.register_selection is None  # registration takes the building selection
    _run("project", "iterate", "somewhere", "--max-emission", "30", "--register-max-emission", "60", "--json")
    st = seen["settings"]
    assert st.selection.max_emission_deg == 30.0 and st.mapping.selection == st.selection
    assert st.register_selection == dataclasses.replace(st.selection, max_emission_deg=60.0)
    assert IterateSettings().mapping.fill_unsolved == 1  # the loop's default fills unsolved slopes
    _run("project", "iterate", "somewhere", "--fill-unsolved", "0", "--max-emission", "30", "--json")
    st = seen["settings"]
    assert st.mapping == dataclasses.replace(
        IterateSettings().mapping, selection=st.selection, fill_unsolved=0
    )
    capsys.readouterr()
    for opt in ("--max-emission", "--register-max-emission"):
        assert _run("project", "iterate", "somewhere", opt, "95") == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and opt in err[0]
    assert _run("project", "iterate", "somewhere", "--fill-unsolved", "9") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--fill-unsolved" in err[0], err


def test_register_selection_adds_pairs_without_changing_the_maps(campaign, capsys):
    """--register-max-emission registers the maps in more oblique images; the maps stay as built.

    The campaign's views are 5-35 degrees off nadir: with maps built from the views within 20
    degrees, registration up to 40 degrees takes every view that sees a map. One round's maps
    (heights and albedo; the solve moves them rigidly) are the same with and without it.
    """
    from spcwarp.io.lmapfile import read_lmap

    out = {}
    for name, extra in (("sel20", ()), ("sel20r40", ("--register-max-emission", "40"))):
        work = _project(campaign, name)
        args = ("project", "iterate", str(work), "--rounds", "1", "--device", "cpu", "--max-emission", "20")
        (summary,) = _json(capsys, *args, *extra)
        maps = {p.name: read_lmap(p) for p in sorted((work / "maps" / "r001").glob("*.lmap"))}
        out[name] = summary, maps
    (s0, m0), (s1, m1) = out["sel20"], out["sel20r40"]
    assert s1["pairs"] > s0["pairs"] and s1["accepted"] > s0["accepted"], (s0, s1)
    assert m0.keys() == m1.keys() and len(m0) >= 3
    for k in m0:
        np.testing.assert_array_equal(m0[k].heights, m1[k].heights)
        np.testing.assert_array_equal(m0[k].albedo, m1[k].albedo)


def test_a_map_left_mostly_unsolved_is_not_registered(campaign):
    """A map hanging off the terrain's edge is built but sits out registration below min_solved_fraction.

    The terrain spans +-60 m: a 25 m map centred at x = 56 m is about half solved (its outer
    columns have no surface under them), the interior maps (almost) fully.
    """
    from spcwarp.io.images import read_campaign
    from spcwarp.lmap.grid import create_lmap
    from spcwarp.project.drape import refine_mesh
    from spcwarp.project.spc import RoundContext, landmark_block

    images = read_campaign(campaign["dir"] / "r")
    s = 100.0
    plane = refine_mesh(
        TriangleMesh([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]], [[0, 1, 2], [0, 2, 3]]), 2.0
    )
    centres = ((0.0, 0.0, 0.0), (30.0, -20.0, 0.0), (56.0, 0.0, 0.0))
    maps = [create_lmap(plane, np.array(c), scale=1.0, half_size=12, device="cpu") for c in centres]
    seen = {}
    for need in (0.3, 0.8):
        cfg = IterateSettings(min_solved_fraction=need)
        res = landmark_block(maps, [0, 1, 2], images, plane, context=RoundContext(4, 1, 0, cfg), device="cpu")
        solved = [float(m.valid.mean()) for m in res.maps]
        registered = {int(i) for p in res.parts for i in np.asarray(p.pairs)[:, 0]}
        seen[need] = res.active.tolist(), registered
        assert min(solved[:2]) > 0.95 and 0.3 < solved[2] < 0.8, solved
    assert seen[0.3] == ([True, True, True], {0, 1, 2})
    assert seen[0.8] == ([True, True, False], {0, 1})


def test_map_heights_are_scored_over_the_maps_the_loop_observed():
    """``lmap_height_rms_gsd`` takes the maps whose landmark has 3 or more used observations; a map no
    image registered (left at bumpy starting heights) shows only in ``lmap_height_rms_gsd_all_maps``."""
    from spcwarp.core.lmaptype import LMap
    from spcwarp.project.score import score_solution

    plane, pts, cams, obs, rng = _plane_problem()
    q = 4
    bumpy = rng.normal(0.0, 2.0, (2 * q + 1, 2 * q + 1))
    maps = [
        LMap(p, np.eye(3), 1.0, q, heights=bumpy if k >= 6 else np.zeros((2 * q + 1, 2 * q + 1)))
        for k, p in enumerate(pts)
    ]
    unseen = obs["obs_landmark"] < 6  # landmarks 6-11 (the bumpy maps) have no used observation
    seen = {k: v[unseen] for k, v in obs.items()}
    kw = dict(cameras=cams, start_cameras=cams, true_cameras=cams, landmark_covariance=None, truth=plane)
    sc = score_solution(landmarks=pts, lmaps=maps, start_lmaps=maps, device="cpu", **kw, **seen)
    assert sc["n_maps_scored"] == 6
    assert sc["lmap_height_rms_gsd"] == pytest.approx(0.0, abs=1e-4)
    assert sc["start_height_rms_gsd"] == pytest.approx(0.0, abs=1e-4)
    # the median over all 12 maps, 6 flat and 6 bumpy, is half the smallest bumpy one
    assert sc["lmap_height_rms_gsd_all_maps"] > 0.5
    all_seen = score_solution(landmarks=pts, lmaps=maps, start_lmaps=maps, device="cpu", **kw, **obs)
    assert all_seen["n_maps_scored"] == 12 and all_seen["lmap_height_rms_gsd"] > 0.5
    # a bumpy map among the scored ones shows
    maps2 = [m.replace(heights=bumpy) if k < 4 else m for k, m in enumerate(maps)]
    sc2 = score_solution(landmarks=pts, lmaps=maps2, start_lmaps=maps, device="cpu", **kw, **seen)
    assert sc2["lmap_height_rms_gsd"] > 1.0 and sc2["lmap_height_rms_gsd_all_maps"] > 1.0


def test_rounds_free_their_shapes_without_the_automatic_collector(campaign):
    """A TriangleMesh and the BVHs it caches form reference cycles, and their Warp memory is native,
    so the collector's thresholds never see it; each round collects. With automatic collection off,
    the live BVHs after three rounds are no more than after one (without the collection each round
    left its shapes and their BVHs behind: 0.5 GB a round on a 20-image terrain)."""
    import gc

    from spcwarp.core.mesh import MeshBVH
    from spcwarp.lmap.mapping import MappingSettings
    from spcwarp.project.work import iterate_project

    work = _project(campaign, "gc")
    cfg = IterateSettings(rounds=1, mapping=MappingSettings(keep_level=True, max_iterations=2))

    def live() -> int:
        return sum(isinstance(o, MeshBVH) for o in gc.get_objects())

    was = gc.isenabled()
    gc.disable()
    try:
        iterate_project(work, cfg, device="cpu")
        after_one = live()
        iterate_project(work, dataclasses.replace(cfg, rounds=2), device="cpu")
        after_three = live()
    finally:
        if was:
            gc.enable()
    assert after_three <= after_one, (after_one, after_three)


def test_true_landmark_point_is_on_the_surface_where_the_true_rays_meet():
    """A landmark on the top of a 3 m block, 0.2 m from its edge; one of its two measured image
    locations is 2 px off, so that ray passes the edge and hits the ground behind. The mean of the
    surface hits is then metres off; the rays' intersection, carried onto the surface along the mean
    line of sight, stays on the block top within about the pixel error on the ground. A point the
    rays put below the surface (a landmark network sitting low) is carried up to the surface."""
    from spcwarp.project.score import true_landmark_points

    ground = trimesh.creation.box(extents=(200.0, 200.0, 2.0))
    ground.apply_translation([0.0, 0.0, -1.0])
    block = trimesh.creation.box(extents=(10.0, 10.0, 3.0))
    block.apply_translation([0.0, 0.0, 1.5])
    body = trimesh.util.concatenate([ground, block])
    truth = TriangleMesh(body.vertices, body.faces)
    point = np.array([4.8, 0.0, 3.0])  # on the block's top, 0.2 m from its +x edge
    cams = [
        Camera.look_at(c, point, focal_length=0.01, pixel_pitch=1e-5, width=256, height=256)
        for c in ([-60.0, 0.0, 100.0], [60.0, 20.0, 100.0])
    ]
    pix = np.concatenate([c.project([point])[:, :2] for c in cams])
    exact, found = true_landmark_points([0, 1], [0, 0], pix, cams, truth, 1, device="cpu")
    assert found.all() and np.abs(exact[0] - point).max() < 1e-4
    off = pix.copy()
    step = cams[0].project([point + [1.0, 0.0, 0.0]])[0, :2] - pix[0]
    off[0] += 2.0 * step / np.linalg.norm(step)  # 2 px (about 0.24 m) towards +x: past the edge
    ray = cams[0].rays(off[:1])
    t = truth.bvh("cpu", origin=truth.bounding_center()).ray_distances(cams[0].position[None], ray)
    assert (cams[0].position + t[0] * ray[0])[2] < 0.5  # that ray hits the ground behind the block
    got, _ = true_landmark_points([0, 1], [0, 0], off, cams, truth, 1, device="cpu")
    assert abs(got[0, 2] - 3.0) < 1e-4 and np.linalg.norm(got[0] - point) < 0.3
    # the mean of the hits (the landmark seen along one ray each time) is metres off
    one = [true_landmark_points([k], [0], off[k : k + 1], cams, truth, 1, device="cpu")[0][0] for k in (0, 1)]
    assert np.linalg.norm(np.mean(one, axis=0) - point) > 1.0
    # measurements of a point 0.3 m inside the block: the true landmark is the surface point above
    low = np.concatenate([c.project([point - [0.0, 0.0, 0.3]])[:, :2] for c in cams])
    got, _ = true_landmark_points([0, 1], [0, 0], low, cams, truth, 1, device="cpu")
    assert abs(got[0, 2] - 3.0) < 1e-4 and np.linalg.norm(got[0, :2] - point[:2]) < 0.05
