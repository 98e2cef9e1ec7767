"""Navigation from a mapped body, end to end through the CLI: a descent over a rubble pile is rendered
and perturbed, its images are navigated from a project's landmarks (``nav solve``), scored against the
truth (``nav score``) and GM is fitted to the trajectory (``nav fit``).

The mapped body is a project whose landmark maps were cut from the TRUE body (heights by ray casting,
albedo interpolated on the true surface as the renderer does) around each descent image's boresight, at the image's ground
sample distance: the cheapest honest stand-in for a project mapped by ``project iterate`` (which
would take minutes). Its starting shape is the true body, so the GTM of the gravity fit is the true
shape too.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from spcwarp.cli.main import main

SCENE = (
    "scene make rubble-pile --campaign descent --size 150 --resolution 6 --images 12 --image-size 128 "
    "--focal-length 0.008 --duration 86400 --lidar-noise 1.0 --seed 0 --gain 250"
)
"""The descent: 12 frames from 800 m to 50 m above a 150 m rubble pile (GSD 2.4 m to 0.15 m)."""

LIDAR_NOISE_M = 1.0
MAP_OFFSETS = [(0, 0)] + [(a, b) for a in (-1.2, -0.4, 0.4, 1.2) for b in (-1.2, -0.4, 0.4, 1.2)]
"""Where the maps of each image go: boresight offsets in units of a quarter of the field of view."""


def _run(*args: str) -> int:
    try:
        return main(list(args))
    except SystemExit as exc:
        return int(exc.code or 0)


def _json(capsys, *args: str) -> dict:
    capsys.readouterr()
    assert _run(*args, "--json") == 0, args
    return json.loads(capsys.readouterr().out)


def _truth_project(work: Path, images: Path, scene_path: Path) -> int:
    """A project over ``images`` whose maps are cut from the true body of the scene (see the module doc)."""
    import trimesh

    from spcwarp.io.catalog import Catalog, LandmarkRecord, catalog_path
    from spcwarp.io.lmapfile import write_lmap
    from spcwarp.io.mesh import write_mesh
    from spcwarp.io.usd import read_scene
    from spcwarp.lmap.grid import create_lmap
    from spcwarp.project.work import init_project

    scene = read_scene(scene_path)
    body = scene.body
    write_mesh(body, work.parent / "body.ply")
    init_project(work, images, work.parent / "body.ply")
    bvh = body.bvh("cpu")
    tm = body.to_trimesh()
    maps = []
    for v in scene.views:
        cam = v.camera
        r = float(bvh.ray_distances(cam.position[None], cam.axes[2][None])[0])
        gsd = r * cam.ifov
        for dx, dy in MAP_OFFSETS:
            ray = cam.axes[2] + 0.25 * cam.width * cam.ifov * (dx * cam.axes[0] + dy * cam.axes[1])
            ray /= np.linalg.norm(ray)
            hit = float(bvh.ray_distances(cam.position[None], ray[None])[0])
            if not np.isfinite(hit):
                continue
            lm = create_lmap(
                bvh, cam.position + hit * ray, scale=gsd, half_size=10, name=f"AA{len(maps):04d}"
            )
            maps.append(lm)
    # albedo: barycentric on the nearest true triangle (the renderer's interpolation)
    pts = np.concatenate([lm.heights_to_points().reshape(-1, 3) for lm in maps])
    near, _, tri = tm.nearest.on_surface(pts)
    w = trimesh.triangles.points_to_barycentric(tm.triangles[tri], near)
    alb = np.sum(w * body.albedo[tm.faces[tri]], axis=1)
    n = maps[0].heights.size
    maps = [
        lm.replace(albedo=alb[k * n : (k + 1) * n].reshape(lm.heights.shape)) for k, lm in enumerate(maps)
    ]
    folder = work / "maps" / "r000"
    folder.mkdir(parents=True)
    recs = []
    for lm in maps:
        write_lmap(folder / f"{lm.name}.lmap", lm)
        recs.append(LandmarkRecord.from_lmap(lm, f"maps/r000/{lm.name}.lmap", round=0))
    with Catalog.open(catalog_path(work)) as cat, cat.transaction():
        cat.add_landmarks(recs)
    return len(maps)


@pytest.fixture(scope="module")
def descent(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("nav")
    scene = d / "descent.usda"
    assert _run(*SCENE.split(), "--out", str(scene)) == 0
    assert _run("render", str(scene), "--out", str(d / "r"), "--device", "cpu") == 0
    perturb = f"--pointing-mrad 1 --position-frac 0.01 --lidar-sigma {LIDAR_NOISE_M} --seed 1"
    assert _run("campaign", "perturb", str(d / "r"), "--out", str(d / "n"), *perturb.split()) == 0
    work = d / "work"
    n_maps = _truth_project(work, d / "n", scene)
    nav = d / "nav.json"
    argv = ["nav", "solve", str(work), "--images", str(d / "n"), "--device", "cpu"]
    assert _run(*argv, "--out", str(nav)) == 0
    tied = d / "tied.json"
    assert _run(*argv, "--out", str(tied), "--dynamics") == 0
    return {
        "dir": d,
        "scene": scene,
        "images": d / "n",
        "work": work,
        "nav": nav,
        "tied": tied,
        "n_maps": n_maps,
    }


def _true_gm(scene_path: Path) -> float:
    from spcwarp.gravity.cells import G
    from spcwarp.io.usd import read_scene

    scene = read_scene(scene_path)
    return G * scene.metadata["descent"]["density_kg_m3"] * scene.body.volume()


def test_descent_is_navigated_to_a_fraction_of_its_range(descent, capsys):
    nav = json.loads(descent["nav"].read_text())
    assert nav["format"] == "spcwarp-navigation" and len(nav["images"]) == 12
    figs = descent["dir"] / "figs"
    sc = _json(
        capsys,
        "nav",
        "score",
        str(descent["nav"]),
        "--images",
        str(descent["images"]),
        "--figures",
        str(figs),
    )
    assert (figs / "trajectory.png").is_file() and (figs / "ranges.png").is_file()
    assert sc["n_solved"] + sc["n_flagged"] == 12
    assert sc["n_solved"] >= 10, sc
    # the solve improves on the nominal positions (errors drawn at 1 % of the range) ...
    assert sc["position_rms_m"] < sc["start_position_rms_m"], sc
    # ... to the acceptance: <= 1 % of the range RMS
    assert sc["position_rms_frac"] <= 0.01, sc
    assert sc["pointing_rms_px"] <= 0.2, sc  # the acceptance (measured 0.14 px)
    # the LIDAR check: predicted minus measured range, the noise plus the solve's range errors
    assert sc["lidar_rms_m"] is not None and sc["lidar_rms_m"] <= 2.0 * LIDAR_NOISE_M, sc
    # formal sigmas are honest: the errors are of their size (ratio RMS within a factor of 3)
    per = [p for p in sc["images"] if p["solved"]]
    recs = {r["name"]: r for r in nav["images"]}
    ratio = [p["position_error_m"] / recs[p["name"]]["sigma_position_m"] for p in per]
    assert 0.2 < float(np.sqrt(np.mean(np.square(ratio)))) < 3.0, ratio
    for r in nav["images"]:
        if r["solved"]:
            assert r["n_landmarks"] >= 3 and r["predicted_range_m"] is not None
            assert np.isfinite(r["residual_rms_px"]) and r["lidar_range_m"] is not None


def test_the_dynamics_tie_improves_positions_and_keeps_the_lidar_check(descent, capsys):
    plain = _json(capsys, "nav", "score", str(descent["nav"]), "--images", str(descent["images"]))
    tied = _json(capsys, "nav", "score", str(descent["tied"]), "--images", str(descent["images"]))
    recs = json.loads(descent["tied"].read_text())["images"]
    assert all(r["tied"] for r in recs if r["solved"]) and tied["n_solved"] == plain["n_solved"]
    assert tied["position_rms_m"] < plain["position_rms_m"], (tied, plain)
    # the LIDAR residual is the range noise (1 m) plus the solve's range error (below 1 m here), so
    # once both solves are near the noise the tie may move it either way by a small part of the noise
    # (measured: 0.99 m plain, 1.02 m tied, on images of 2 x 2 rays a pixel)
    assert tied["lidar_rms_m"] <= plain["lidar_rms_m"] + 0.1 * LIDAR_NOISE_M, (tied, plain)
    assert tied["lidar_rms_m"] <= 2.0 * LIDAR_NOISE_M, tied
    assert tied["position_rms_frac"] <= 0.01 and tied["pointing_rms_px"] <= 0.2, tied


def test_gm_from_the_trajectory(descent, capsys, tmp_path):
    gm_true = _true_gm(descent["scene"])
    fit = _json(capsys, "nav", "fit", str(descent["work"]), str(descent["nav"]))
    err = fit["gm_m3_s2"] - gm_true
    assert abs(err) <= 0.01 * gm_true, (fit["gm_m3_s2"], gm_true)
    assert abs(err) <= 3.0 * fit["gm_sigma_m3_s2"], (err, fit["gm_sigma_m3_s2"])
    assert abs(fit["density_kg_m3"] - 1900.0) <= 0.01 * 1900.0
    assert fit["residual_rms_m"] > 0
    # fewer frames (every other one): a larger sigma, and still within 3 sigma
    nav = json.loads(descent["nav"].read_text())
    nav["images"] = nav["images"][::2]
    half = tmp_path / "half.json"
    half.write_text(json.dumps(nav))
    fit2 = _json(capsys, "nav", "fit", str(descent["work"]), str(half))
    assert fit2["n_images"] < fit["n_images"]
    assert fit2["gm_sigma_m3_s2"] > fit["gm_sigma_m3_s2"]
    assert abs(fit2["gm_m3_s2"] - gm_true) <= 3.0 * fit2["gm_sigma_m3_s2"]


def test_unseen_images_are_flagged_and_the_truth_is_never_read(descent, capsys):
    """An image looking away from the body (no landmark in view) is flagged and the others are solved
    as before; garbage in every sidecar's meta.truth changes nothing that nav solve computes."""
    from spcwarp.io.images import read_image, write_image

    d = descent["dir"] / "away"
    shutil.copytree(descent["images"], d)
    image, meta = read_image(d / "Camera_0005.json")
    cam = meta.camera
    turned = dataclasses.replace(cam, axes=np.diag([1.0, -1.0, -1.0]) @ cam.axes)  # boresight reversed
    away = dataclasses.replace(meta, name="Camera_0099", camera=turned)
    write_image(d / "Camera_0099.png", image.astype(np.uint16), away)
    for side in d.glob("*.json"):
        doc = json.loads(side.read_text())
        if doc.get("format") == "spcwarp-image" and "truth" in doc["meta"]:
            doc["meta"]["truth"]["camera"]["position_m"] = [1e6, -1e6, 3.0]
            side.write_text(json.dumps(doc))
    out = descent["dir"] / "away.json"
    argv = ["nav", "solve", str(descent["work"]), "--images", str(d), "--out", str(out), "--device", "cpu"]
    recs = _json(capsys, *argv)
    rec = next(r for r in recs if r["name"] == "Camera_0099")
    assert not rec["solved"] and rec["flags"] == ["few_landmarks"]
    assert rec["n_landmarks"] == 0 and rec["sigma_position_m"] is None and rec["predicted_range_m"] is None
    before = {r["name"]: r for r in json.loads(descent["nav"].read_text())["images"]}
    others = [r for r in recs if r["name"] != "Camera_0099"]
    assert len(others) == 12
    for r in others:
        assert r["solved"] == before[r["name"]]["solved"]
        assert r["position_m"] == before[r["name"]]["position_m"]  # the truth was never read


def test_bad_nav_input_is_one_line_and_exit_2(descent, tmp_path, capsys):
    junk = tmp_path / "junk.json"
    junk.write_text('{"format": "something-else"}')
    cases = [
        [
            "nav",
            "solve",
            str(tmp_path / "nope"),
            "--images",
            str(descent["images"]),
            "--out",
            str(tmp_path / "o.json"),
        ],
        [
            "nav",
            "solve",
            str(descent["work"]),
            "--images",
            str(tmp_path / "nope"),
            "--out",
            str(tmp_path / "o.json"),
        ],
        ["nav", "score", str(junk), "--images", str(descent["images"])],
        ["nav", "fit", str(descent["work"]), str(tmp_path / "missing.json")],
        [
            "nav",
            "solve",
            str(descent["work"]),
            "--images",
            str(descent["images"]),
            "--out",
            str(descent["nav"]),
        ],
    ]
    for argv in cases:
        capsys.readouterr()
        assert _run(*argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("spcwarp: error:"), (argv, err)
    assert not (tmp_path / "o.json").exists()
