"""Nominal campaigns (``spcwarp campaign perturb``): seeded pointing, position and pole errors.

The statistics of the errors are checked on many cameras through the pure functions of
``spcwarp.geometry.perturb``; the folder work on small rendered campaigns (a terrain patch and a
rubble pile, 32 x 32 pixels) through the command line: images untouched, the nominal geometry what
the wrong pole and the drawn errors make of the truth, the truth kept for scoring only, the output
rules, and one-line errors.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from faults import no_strays, one_error, run, tree

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.spin import Spin
from spcwarp.geometry.perturb import (
    PerturbSettings,
    centre_range,
    draw_image_errors,
    error_range,
    nominal_spin,
    nominal_view,
    rotation_angle,
    rotation_matrix,
)
from spcwarp.io import images as io_images
from spcwarp.io.images import (
    ImageMeta,
    read_campaign,
    read_campaign_rotation,
    read_meta,
    read_true_geometry,
    read_true_rotation,
    read_truth,
    write_image,
)
from spcwarp.io.usd import write_scene
from spcwarp.render import raycast
from spcwarp.render.raycast import render_campaign
from spcwarp.scene.generate import Campaign, make_scene

N_STAT = 400
"""Cameras for the statistical checks: the sample mean square of a chi-square law with k degrees of
freedom has a relative standard deviation sqrt(2 / k) / sqrt(N); the bounds below are 5 of those."""


# ---------------------------------------------------------------------------------------------------
# fixtures


def _render(tmp: Path, kind: str, name: str, **kw) -> tuple[Path, Path]:
    scene = make_scene(kind, **kw)
    scene_path = write_scene(scene, tmp / f"{name}.usda")
    renders = render_campaign(scene_path, tmp / name, device="cpu", progress=False)
    return scene_path, renders


@pytest.fixture(scope="module")
def terrain(tmp_path_factory) -> tuple[Path, Path]:
    """(scene, renders): a 20 m terrain patch, 6 images of 32 x 32."""
    tmp = tmp_path_factory.mktemp("terrain")
    return _render(
        tmp,
        "terrain",
        "patch",
        seed=0,
        size=20,
        resolution=1.0,
        campaign=Campaign(n_images=6, image_size=(32, 32), gsd_m=1.0),
    )


@pytest.fixture(scope="module")
def body(tmp_path_factory) -> tuple[Path, Path]:
    """(scene, renders): a small rubble pile (162 vertices) seen 6 times over 5 hours, 32 x 32."""
    tmp = tmp_path_factory.mktemp("body")
    return _render(
        tmp, "rubble-pile", "pile", seed=1, resolution=2, campaign=Campaign(n_images=6, image_size=(32, 32))
    )


def _perturb(capsys, renders, out, *extra) -> tuple[int, str, str]:
    return run(capsys, "campaign", "perturb", renders, "--out", out, *extra)


def _sidecars(folder: Path) -> list[Path]:
    return sorted(
        p for p in folder.glob("*.json") if json.loads(p.read_text()).get("format") == "spcwarp-image"
    )


def _random_cameras(n: int, seed: int = 0) -> list[Camera]:
    rng = np.random.default_rng(seed)
    cams = []
    for _ in range(n):
        d = rng.normal(size=3)
        pos = d / np.linalg.norm(d) * rng.uniform(500.0, 5000.0)
        cams.append(
            Camera.look_at(
                pos, rng.normal(size=3) * 10.0, focal_length=0.1, pixel_pitch=1e-5, width=32, height=32
            )
        )
    return cams


# ---------------------------------------------------------------------------------------------------
# the pure functions: statistics, exact pole angle, composition


def test_pointing_and_position_errors_have_the_requested_rms():
    p_mrad, frac = 2.0, 0.01
    s = PerturbSettings(pointing_mrad=p_mrad, position_frac=frac, seed=11)
    sun = np.array([0.0, 0.6, 0.8])
    angles, bore, pos_rel, rotvecs = [], [], [], []
    for k, cam in enumerate(_random_cameras(N_STAT)):
        rng_m = error_range(cam)
        e = draw_image_errors(s, f"Camera_{k:04d}", rng_m)
        nom, nsun = nominal_view(cam, sun, 100.0 * k, e)
        angles.append(rotation_angle(cam.axes, nom.axes))
        bore.append(math.acos(min(1.0, float(cam.axes[2] @ nom.axes[2]))))
        pos_rel.append(np.linalg.norm(nom.position - cam.position) / rng_m)
        rotvecs.append(e.rotation_vector)
        assert np.array_equal(nsun, sun)  # no spin: the Sun is untouched
    p = p_mrad / 1000.0
    tol3 = 5 * math.sqrt(2 / 3) / math.sqrt(N_STAT)
    tol2 = 5 * math.sqrt(2 / 2) / math.sqrt(N_STAT)
    assert abs(np.mean(np.square(angles)) / p**2 - 1) < tol3  # RMS rotation angle = P
    # the boresight moves by the part of the rotation across it: RMS P sqrt(2/3)
    assert abs(np.mean(np.square(bore)) / (p**2 * 2 / 3) - 1) < tol2
    assert abs(np.mean(np.square(pos_rel)) / frac**2 - 1) < tol3  # RMS position error = F range
    # unbiased and isotropic
    v = np.array(rotvecs)
    assert np.all(np.abs(v.mean(axis=0)) < 5 * p / math.sqrt(3) / math.sqrt(N_STAT))
    assert np.allclose(v.std(axis=0), p / math.sqrt(3), rtol=0.25)
    # independent between images: consecutive images uncorrelated
    corr = np.corrcoef(v[:-1, 0], v[1:, 0])[0, 1]
    assert abs(corr) < 5 / math.sqrt(N_STAT)


def test_errors_are_seeded_and_per_image():
    a = PerturbSettings(pointing_mrad=1.0, position_frac=0.1, seed=3)
    b = PerturbSettings(pointing_mrad=1.0, position_frac=0.1, seed=4)
    e1, e2 = draw_image_errors(a, "Camera_0000", 100.0), draw_image_errors(a, "Camera_0000", 100.0)
    assert np.array_equal(e1.rotation_vector, e2.rotation_vector)
    assert np.array_equal(e1.position_offset_m, e2.position_offset_m)
    other = draw_image_errors(a, "Camera_0001", 100.0)
    assert not np.allclose(other.rotation_vector, e1.rotation_vector)
    reseeded = draw_image_errors(b, "Camera_0000", 100.0)
    assert not np.allclose(reseeded.rotation_vector, e1.rotation_vector)
    # LIDAR on does not change the other errors
    lidar = draw_image_errors(
        PerturbSettings(pointing_mrad=1.0, position_frac=0.1, seed=3, lidar_sigma_m=2.0), "Camera_0000", 100.0
    )
    assert np.array_equal(lidar.rotation_vector, e1.rotation_vector) and lidar.lidar_noise_m != 0.0
    assert e1.lidar_noise_m == 0.0


@pytest.mark.parametrize("pole_deg", [0.0, 0.01, 3.0, 45.0, 179.0])
def test_pole_error_is_exactly_the_requested_angle(pole_deg):
    true = Spin.from_ra_dec(90.0, -67.0, period_s=12.132 * 3600.0, phase_deg=20.0)
    for seed in range(5):
        nom = nominal_spin(true, PerturbSettings(pole_deg=pole_deg, seed=seed))
        angle = math.degrees(math.atan2(np.linalg.norm(np.cross(true.pole, nom.pole)), true.pole @ nom.pole))
        assert angle == pytest.approx(pole_deg, abs=1e-9)
        assert nom.rate == true.rate and nom.phase == true.phase
    dirs = [nominal_spin(true, PerturbSettings(pole_deg=3.0, seed=s)).pole for s in range(2)]
    assert not np.allclose(dirs[0], dirs[1])  # a random direction, seeded


def test_nominal_view_is_the_wrong_pole_applied_to_the_truth():
    true = Spin.from_ra_dec(40.0, 30.0, period_s=7200.0, phase_deg=10.0)
    nom = nominal_spin(true, PerturbSettings(pole_deg=5.0, seed=2))
    cam = _random_cameras(1, seed=5)[0]
    sun = np.array([0.6, 0.0, 0.8])
    t = 1234.5
    m = nom.rotation(t).T @ true.rotation(t)
    got, gsun = nominal_view(cam, sun, t, None, spin=true, nominal=nom)
    np.testing.assert_allclose(got.position, m @ cam.position, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.axes, cam.axes @ m.T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(gsun, m @ sun, rtol=0, atol=1e-12)
    assert (got.focal_length, got.width, got.principal_point) == (
        cam.focal_length,
        cam.width,
        cam.principal_point,
    )
    # the same spin on both sides and no errors: the truth itself
    same, ssun = nominal_view(cam, sun, t, None, spin=true, nominal=true)
    np.testing.assert_allclose(same.position, cam.position, atol=1e-9)
    np.testing.assert_allclose(same.axes, cam.axes, atol=1e-12)


def test_centre_range_and_settings_bounds():
    layer = np.arange(16, dtype=np.float64).reshape(4, 4)
    assert centre_range(layer, (2.0, 2.0)) == pytest.approx(np.mean(layer[1:3, 1:3]))
    layer[1, 1] = np.nan
    assert centre_range(layer, (2.0, 2.0)) == layer[2, 2]  # the pixel holding the principal point
    for bad in (
        dict(pointing_mrad=-1.0),
        dict(position_frac=2.0),
        dict(pole_deg=200.0),
        dict(seed=-1),
        dict(lidar_sigma_m=math.nan),
    ):
        with pytest.raises(SpcwarpError):
            PerturbSettings(**bad)


# ---------------------------------------------------------------------------------------------------
# sidecar and manifest additions


def _meta() -> ImageMeta:
    cam = Camera.look_at(
        [0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5, width=8, height=6
    )
    return ImageMeta(name="Camera_0000", time_s=0.0, camera=cam, sun_direction=[0.0, 0.6, 0.8])


def test_old_sidecars_read_unchanged_and_new_fields_round_trip(tmp_path):
    meta = _meta()
    sidecar = write_image(tmp_path / "Camera_0000.png", np.zeros((6, 8), np.uint16), meta)
    stored = json.loads(sidecar.read_text())["meta"]
    assert not {"sigma_position_m", "sigma_pointing_rad", "lidar_range_m", "lidar_sigma_m", "truth"} & set(
        stored
    )
    back = read_meta(sidecar)
    assert back.sigma_position_m is None and back.lidar_range_m is None
    assert read_true_geometry(sidecar) is None
    full = replace(
        meta, sigma_position_m=2.5, sigma_pointing_rad=1e-3, lidar_range_m=999.5, lidar_sigma_m=0.5
    )
    back = ImageMeta.from_dict(json.loads(json.dumps(full.to_dict())))
    assert back.to_dict() == full.to_dict()
    assert (back.sigma_position_m, back.sigma_pointing_rad, back.lidar_range_m, back.lidar_sigma_m) == (
        2.5,
        1e-3,
        999.5,
        0.5,
    )
    with pytest.raises(SpcwarpError, match="sigma_position_m"):
        replace(meta, sigma_position_m=-1.0)
    with pytest.raises(SpcwarpError, match="lidar_range_m"):
        replace(meta, lidar_range_m=math.inf)


def test_from_dict_ignores_the_true_geometry():
    meta = _meta()
    d = meta.to_dict()
    d["truth"] = {"camera": {"garbage": True}, "sun_direction": "not a vector"}
    assert ImageMeta.from_dict(d).to_dict() == meta.to_dict()


def test_campaign_constants_match_the_renderer():
    assert io_images.CAMPAIGN_MANIFEST_NAME == raycast.MANIFEST_NAME
    assert io_images.CAMPAIGN_FORMAT == raycast.CAMPAIGN_FORMAT


# ---------------------------------------------------------------------------------------------------
# the command on rendered campaigns


def test_terrain_campaign(terrain, tmp_path, capsys):
    _, renders = terrain
    before = tree(renders)
    out = tmp_path / "nominal"
    rc, stdout, err = _perturb(
        capsys,
        renders,
        out,
        "--pointing-mrad",
        "1",
        "--position-frac",
        "0.02",
        "--seed",
        "7",
        "--lidar-sigma",
        "0.25",
    )
    assert rc == 0 and err == "" and str(out) in stdout
    assert tree(renders) == before  # the source is never modified
    # images and truth layers byte-identical; render-state.json is not carried over
    for f in renders.iterdir():
        if f.suffix == ".json":
            continue
        assert (out / f.name).read_bytes() == f.read_bytes(), f.name
    assert not (out / "render-state.json").exists()
    manifest = json.loads((out / "manifest.json").read_text())
    src_manifest = json.loads((renders / "manifest.json").read_text())
    assert manifest["format"] == "spcwarp-campaign"
    assert {k: manifest[k] for k in src_manifest} == src_manifest
    assert manifest["nominal"] == {
        "pointing_mrad": 1.0,
        "position_frac": 0.02,
        "pole_deg": 0.0,
        "seed": 7,
        "lidar_sigma_m": 0.25,
        "source": str(renders.resolve()),
        "rotation": None,
    }
    assert manifest["truth"] == {"rotation": None}
    assert read_campaign_rotation(out) is None and read_true_rotation(out) is None
    assert read_campaign_rotation(renders) is None
    images = read_campaign(out)
    assert len(images) == 6
    settings = PerturbSettings(pointing_mrad=1.0, position_frac=0.02, seed=7, lidar_sigma_m=0.25)
    for sidecar in _sidecars(out):
        src = renders / sidecar.name
        true_meta, nom = read_meta(src), read_meta(sidecar)
        truth = read_true_geometry(sidecar)
        assert truth["camera"].to_dict() == true_meta.camera.to_dict()  # exact round trip
        assert np.array_equal(truth["sun_direction"], true_meta.sun_direction)
        assert read_true_geometry(src) is None
        layer = read_truth(src)["range"]
        rng_m = error_range(true_meta.camera, layer)
        e = draw_image_errors(settings, true_meta.name, rng_m)
        np.testing.assert_allclose(
            nom.camera.position, true_meta.camera.position + e.position_offset_m, atol=1e-9
        )
        np.testing.assert_allclose(
            nom.camera.axes, true_meta.camera.axes @ rotation_matrix(e.rotation_vector).T, atol=1e-12
        )
        assert np.array_equal(nom.sun_direction, true_meta.sun_direction)
        assert nom.sigma_pointing_rad == 1e-3
        assert nom.sigma_position_m == pytest.approx(0.02 * rng_m, rel=1e-12)
        height = true_meta.camera.position[2]  # above a surface near z = 0, views up to 40 deg off nadir
        assert 0.9 * height < rng_m < height / math.cos(math.radians(45.0))
        true_lidar = centre_range(layer, true_meta.camera.principal_point)
        assert nom.lidar_range_m == pytest.approx(true_lidar + e.lidar_noise_m, abs=1e-9)
        assert nom.lidar_sigma_m == 0.25 and abs(nom.lidar_range_m - true_lidar) < 5 * 0.25
        assert (nom.name, nom.time_s, nom.extra) == (true_meta.name, true_meta.time_s, true_meta.extra)
        side, src_side = json.loads(sidecar.read_text()), json.loads(src.read_text())
        assert side["truth"] == src_side["truth"] and side["image"] == src_side["image"]
    no_strays(tmp_path)
    no_strays(renders.parent)


def test_closed_body_pole_error(body, tmp_path, capsys):
    scene, renders = body
    before = tree(renders)
    exact = tmp_path / "pole-only"
    rc, _, err = _perturb(
        capsys,
        renders,
        exact,
        "--pointing-mrad",
        "0",
        "--position-frac",
        "0",
        "--pole-deg",
        "3",
        "--seed",
        "5",
    )
    assert rc == 0 and err == ""
    true, nom = read_true_rotation(exact), read_campaign_rotation(exact)
    from spcwarp.io.usd import read_scene

    assert true.to_dict() == read_scene(scene).spin.to_dict()
    assert math.degrees(math.acos(min(1.0, float(true.pole @ nom.pole)))) == pytest.approx(3.0, abs=1e-6)
    assert (nom.rate, nom.phase) == (true.rate, true.phase)
    for sidecar in _sidecars(exact):
        meta, truth = read_meta(sidecar), read_true_geometry(sidecar)
        m = nom.rotation(meta.time_s).T @ true.rotation(meta.time_s)
        np.testing.assert_allclose(meta.camera.position, m @ truth["camera"].position, atol=1e-9)
        np.testing.assert_allclose(meta.camera.axes, truth["camera"].axes @ m.T, atol=1e-12)
        np.testing.assert_allclose(meta.sun_direction, m @ truth["sun_direction"], atol=1e-12)
        assert meta.sigma_position_m == 0.0 and meta.sigma_pointing_rad == 0.0 and meta.lidar_range_m is None
    # with position and pointing errors too: applied in the inertial frame, then the wrong pole
    full = tmp_path / "full"
    args = ["--pointing-mrad", "2", "--position-frac", "0.01", "--pole-deg", "3", "--seed", "5"]
    rc, _, err = _perturb(capsys, renders, full, *args)
    assert rc == 0 and err == ""
    assert read_campaign_rotation(full).to_dict() == nom.to_dict()  # the pole error depends on the seed only
    settings = PerturbSettings(pointing_mrad=2.0, position_frac=0.01, pole_deg=3.0, seed=5)
    for sidecar in _sidecars(full):
        meta, truth = read_meta(sidecar), read_true_geometry(sidecar)
        t = meta.time_s
        rng_m = meta.sigma_position_m / 0.01
        assert rng_m == pytest.approx(error_range(truth["camera"], read_truth(sidecar)["range"]), rel=1e-12)
        e = draw_image_errors(settings, meta.name, rng_m)
        w_stage = true.rotation(t) @ truth["camera"].position + e.position_offset_m
        np.testing.assert_allclose(meta.camera.position, nom.rotation(t).T @ w_stage, atol=1e-9)
        axes_stage = truth["camera"].axes @ true.rotation(t).T @ rotation_matrix(e.rotation_vector).T
        np.testing.assert_allclose(meta.camera.axes, axes_stage @ nom.rotation(t), atol=1e-12)
        m = nom.rotation(t).T @ true.rotation(t)
        np.testing.assert_allclose(meta.sun_direction, m @ truth["sun_direction"], atol=1e-12)
    assert tree(renders) == before
    no_strays(tmp_path)


def test_same_seed_same_output_other_seed_other_errors(body, tmp_path, capsys):
    _, renders = body
    args = ["--pointing-mrad", "1", "--position-frac", "0.01", "--pole-deg", "1"]
    for name, seed in (("a", "4"), ("b", "4"), ("c", "5")):
        rc, _, err = _perturb(capsys, renders, tmp_path / name, *args, "--seed", seed)
        assert rc == 0 and err == ""
    a, b, c = (tree(tmp_path / n) for n in "abc")
    assert a == b
    assert {k: v for k, v in a.items() if k.endswith(".png")} == {
        k: v for k, v in c.items() if k.endswith(".png")
    }
    differ = [k for k in a if k.endswith(".json") and a[k] != c[k]]
    assert len(differ) == 7  # every sidecar and the manifest
    cams = [read_meta(p).camera.position for p in _sidecars(tmp_path / "a")]
    offsets = [
        read_meta(p).camera.position - read_true_geometry(p)["camera"].position
        for p in _sidecars(tmp_path / "a")
    ]
    assert len({tuple(np.round(o, 9)) for o in offsets}) == len(cams)  # independent per image


def test_overwrite_replaces_only_a_campaign(terrain, tmp_path, capsys):
    _, renders = terrain
    out = tmp_path / "nominal"
    args = ["--pointing-mrad", "1", "--position-frac", "0.01"]
    assert _perturb(capsys, renders, out, *args)[0] == 0
    rc, _, err = _perturb(capsys, renders, out, *args, "--seed", "1")
    one_error(rc, err, str(out), "--overwrite")
    rc, _, err = _perturb(capsys, renders, out, *args, "--seed", "1", "--overwrite")
    assert rc == 0 and err == ""
    assert json.loads((out / "manifest.json").read_text())["nominal"]["seed"] == 1
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    rc, _, err = _perturb(capsys, renders, mine, *args, "--overwrite")
    one_error(rc, err, str(mine), "not a spcwarp-campaign output")
    assert (mine / "thesis.tex").read_text() == "years of work"
    # a nominal campaign is not perturbed again
    rc, _, err = _perturb(capsys, out, tmp_path / "again", *args)
    one_error(rc, err, "already a nominal campaign")
    no_strays(tmp_path)


def test_interrupted_write_leaves_nothing(terrain, tmp_path, capsys, monkeypatch):
    from spcwarp.project import perturb as project_perturb

    _, renders = terrain
    before = tree(renders)
    calls = []

    def boom(*a, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return io_images.rewrite_sidecar(*a, **kw)

    monkeypatch.setattr(project_perturb, "rewrite_sidecar", boom)
    out = tmp_path / "nominal"
    rc, _, err = _perturb(capsys, renders, out, "--pointing-mrad", "1", "--position-frac", "0.01")
    assert rc == 130 and "interrupted" in err
    assert not out.exists() and list(tmp_path.iterdir()) == []
    assert tree(renders) == before


# ---------------------------------------------------------------------------------------------------
# bad input: one line, exit 2, nothing written


def test_bad_input_is_one_line(terrain, body, tmp_path, capsys):
    _, renders = terrain
    before = tree(renders)
    ok = ["--pointing-mrad", "1", "--position-frac", "0.01"]
    rc, _, err = _perturb(capsys, tmp_path / "missing", tmp_path / "o", *ok)
    one_error(rc, err, "missing", "no such folder")
    rc, _, err = _perturb(capsys, renders, tmp_path / "o", "--pointing-mrad", "-1", "--position-frac", "0.01")
    one_error(rc, err, "--pointing-mrad", "[0, 1000]")
    rc, _, err = _perturb(capsys, renders, tmp_path / "o", "--pointing-mrad", "1")
    one_error(rc, err, "--position-frac")
    rc, _, err = _perturb(capsys, renders, tmp_path / "o", *ok, "--pole-deg", "2")
    one_error(rc, err, "--pole-deg", "terrain")
    rc, _, err = _perturb(capsys, renders, renders / "sub", *ok)
    one_error(rc, err, "inside")
    rc, _, err = _perturb(capsys, renders, renders, *ok, "--overwrite")
    one_error(rc, err, "input campaign")
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "notes.txt").write_text("no campaign")
    rc, _, err = _perturb(capsys, plain, tmp_path / "o", *ok)  # a folder that is no campaign
    one_error(rc, err, "manifest.json")
    assert tree(renders) == before
    assert not (tmp_path / "o").exists()
    no_strays(tmp_path)
    no_strays(renders.parent)


def test_scene_missing_or_changed(body, tmp_path, capsys):
    scene, renders = body
    copy = tmp_path / "renders"
    shutil.copytree(renders, copy)
    moved = tmp_path / "moved.usda"
    shutil.copy(scene, moved)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["scene"] = str(tmp_path / "gone.usda")
    (copy / "manifest.json").write_text(json.dumps(manifest))
    rc, _, err = _perturb(
        capsys, copy, tmp_path / "o", "--pointing-mrad", "1", "--position-frac", "0.01", "--pole-deg", "1"
    )
    one_error(rc, err, "gone.usda", "--pole-deg")
    rc, _, err = _perturb(capsys, copy, tmp_path / "o", "--pointing-mrad", "1", "--position-frac", "0.01")
    assert rc == 0 and "spcwarp: warning:" in err and "gone.usda" in err
    assert read_campaign_rotation(tmp_path / "o") is None
    manifest["scene"] = str(moved)
    (copy / "manifest.json").write_text(json.dumps(manifest))
    with moved.open("a") as f:
        f.write("\n")
    rc, _, err = _perturb(capsys, copy, tmp_path / "p", "--pointing-mrad", "1", "--position-frac", "0.01")
    one_error(rc, err, "moved.usda", "SHA-256")
    assert not (tmp_path / "p").exists()
    no_strays(tmp_path)


def test_nominal_files_validate_against_the_published_schemas(terrain, tmp_path, capsys):
    jsonschema = pytest.importorskip("jsonschema")
    _, renders = terrain
    out = tmp_path / "nominal"
    args = ["--pointing-mrad", "1", "--position-frac", "0.01", "--lidar-sigma", "0.1"]
    assert _perturb(capsys, renders, out, *args)[0] == 0
    schemas = Path(__file__).resolve().parents[1] / "docs" / "schemas"

    def validator(name):
        return jsonschema.Draft202012Validator(json.loads((schemas / name).read_text()))

    manifest = validator("render-manifest.schema.json")
    manifest.validate(json.loads((out / "manifest.json").read_text()))
    sidecar = validator("image-sidecar.schema.json")
    for p in _sidecars(out):
        sidecar.validate(json.loads(p.read_text()))
