"""The SPC loop from nominal geometry converges on the CI terrain: the camera error (after the best-fit
similarity) falls round after round instead of oscillating, to well below what the undamped loop
reaches (docs/method.md section 6, "Status")."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from spcwarp.cli.main import main
from spcwarp.core.camera import Camera
from spcwarp.io.lmapfile import read_lmap
from spcwarp.project.score import rotation_angle
from spcwarp.project.spc import IterateSettings, damped_camera


def _run(*args: str) -> int:
    try:
        return main(list(args))
    except SystemExit as exc:
        return int(exc.code or 0)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("loop")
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


def _json(capsys, *args: str) -> dict:
    capsys.readouterr()
    assert _run(*args, "--json") == 0
    return json.loads(capsys.readouterr().out)


def test_loop_from_nominal_converges_on_the_ci_terrain(campaign, capsys):
    """10 rounds from 1 mrad / 0.5 % nominal errors, 6 maps: 4.3 px -> below 0.4 px, never rising.

    Measured (CPU, the default campaign's three Sun axes, the well-seen-first tile cap and maps that
    keep their level): 4.34 px nominal; 3.92, 2.80, 2.17, 1.44, 0.82, 0.51, 0.36, 0.28, 0.24, 0.21
    px, L-map heights 0.14 GSD (from 1.07); on to 0.10 px by round 26 (0.22 px plateau before
    ``keep_level``). With the old two-axis Sun azimuths (45, 135, 225, 315) the same loop stalls near
    0.85 px; with the old cap (farthest-point order from the middle) half the maps sat on the border
    of the seen area where no image passes selection.
    """
    work = campaign["dir"] / "w"
    assert (
        _run(
            "project",
            "init",
            str(work),
            "--images",
            str(campaign["nominal"]),
            "--shape",
            str(campaign["plane"]),
        )
        == 0
    )
    tile = "--scale 1 --half-size 12 --max-maps 6 --device cpu".split()
    assert _run("project", "tile", str(work), *tile) == 0
    errors = []
    for _ in range(10):
        _json(capsys, "project", "iterate", str(work), "--rounds", "1", "--device", "cpu")
        sc = _json(
            capsys, "project", "score", str(work), "--scene", str(campaign["scene"]), "--device", "cpu"
        )
        errors.append(sc["camera_error_px"])
    start = sc["start_camera_error_px"]
    assert start > 3.5, sc  # the nominal errors are several pixels
    assert errors[-1] < 0.4, errors
    # from round 2 on (fine maps and folds), each round improves: no round-to-round oscillation
    assert all(b < a + 0.05 for a, b in zip(errors[1:-1], errors[2:], strict=True)), errors
    assert sc["lmap_height_rms_gsd"] < 0.25 < sc["start_height_rms_gsd"], sc
    assert sc["n_observations"] >= 60, sc  # every map is observed (6 maps x about 11 images)
    # the maps keep their level (tiled on the plane: mean height 0); the landmark solution moves them.
    # Before MappingSettings.keep_level one map's level sank 1.5 m per rebuild onto a working shape
    # that sagged at the map edges, the solve lifted it back each round, and after 10 rounds its
    # mean height was -10 m under a centre 13 m above the surface.
    last = sorted((work / "maps").glob("r*"))[-1]  # the newest round's maps
    levels = [float(np.mean(m.heights[m.valid])) for m in map(read_lmap, sorted(last.glob("*.lmap")))]
    assert len(levels) == 6 and max(map(abs, levels)) < 1.0, levels


def test_damped_camera_is_the_geodesic_fraction_of_the_update():
    a = Camera.look_at([0, 0, 100.0], [0, 0, 0], focal_length=0.1, pixel_pitch=1e-5, width=64, height=64)
    b = Camera.look_at(
        [3.0, -1.0, 98.0], [1.0, 0.5, 0], focal_length=0.1, pixel_pitch=1e-5, width=64, height=64
    )
    for step in (0.0, 0.3, 1.0):
        c = damped_camera(a, b, step)
        np.testing.assert_allclose(c.position, a.position + step * (b.position - a.position), atol=1e-12)
        full = rotation_angle(a.axes, b.axes)
        assert rotation_angle(a.axes, c.axes) == pytest.approx(step * full, abs=1e-12)
        assert rotation_angle(c.axes, b.axes) == pytest.approx((1 - step) * full, abs=1e-12)
        np.testing.assert_allclose(c.axes @ c.axes.T, np.eye(3), atol=1e-12)


def test_update_step_is_bounded():
    from spcwarp.core.errors import SpcwarpError

    assert 0 < IterateSettings().update_step <= 1
    with pytest.raises(SpcwarpError):
        IterateSettings(update_step=0.0)
    with pytest.raises(SpcwarpError):
        IterateSettings(update_step=1.5)


def test_geometry_given_as_exact_is_a_tight_prior_not_an_error(campaign, capsys):
    """A campaign perturbed by zero records zero prior sigmas; the loop takes them as tight priors
    (spcwarp.project.spc.EXACT_POSITION_SIGMA_M, EXACT_POINTING_SIGMA_RAD): the round runs and the
    solved cameras stay on the given ones."""
    from spcwarp.io.catalog import Catalog, catalog_path

    d = campaign["dir"]
    exact = "--pointing-mrad 0 --position-frac 0 --seed 1".split()
    assert _run("campaign", "perturb", str(d / "r"), "--out", str(d / "exact"), *exact) == 0
    work = d / "w_exact"
    assert (
        _run("project", "init", str(work), "--images", str(d / "exact"), "--shape", str(campaign["plane"]))
        == 0
    )
    tile = "--scale 1 --half-size 12 --max-maps 4 --device cpu".split()
    assert _run("project", "tile", str(work), *tile) == 0
    _json(capsys, "project", "iterate", str(work), "--rounds", "1", "--device", "cpu")
    with Catalog.open(catalog_path(work)) as cat:
        recs = cat.images()
    assert recs and all(r.camera is not None for r in recs)
    for r in recs:
        assert np.abs(r.camera.position - r.nominal_camera.position).max() < 1e-4  # metres
        assert rotation_angle(r.camera.axes, r.nominal_camera.axes) < 1e-7  # radians


def test_rotation_prior_sigmas_of_a_closed_body():
    from spcwarp.core.spin import Spin
    from spcwarp.project.spc import rotation_prior_sigma

    dec = np.deg2rad(30.0)
    pole = np.array([np.cos(dec), 0.0, np.sin(dec)])
    s = rotation_prior_sigma(Spin(pole=pole, rate=2 * np.pi / (12 * 3600.0)))
    # RA sigma is an angle on the sky of 1 degree: d(RA) cos(Dec) = 1 deg
    np.testing.assert_allclose(s[0] * np.cos(dec), np.deg2rad(1.0), rtol=1e-12)
    np.testing.assert_allclose(s[1], np.deg2rad(1.0), rtol=1e-12)
    np.testing.assert_allclose(s[2], 1e-4 * 2 * np.pi / (12 * 3600.0), rtol=1e-12)
    assert s[3] == 1e-5
    # a body that does not spin gets no rate prior
    assert np.isinf(rotation_prior_sigma(Spin(pole=pole, rate=0.0))[2])


def test_the_loop_estimates_landmarks_seen_by_three_images_or_more():
    from spcwarp.geometry.solve import SolveSettings

    assert IterateSettings().solve.min_observations_per_landmark == 3
    assert SolveSettings().min_observations_per_landmark == 2  # the stage itself keeps the minimum
    # behaviour: landmarks 1 and 2 seen by two images, 0 and 3 by three; the loop's solve estimates 0 and 3
    from spcwarp.geometry.solve import GeometryProblem, solve_geometry

    cams = [
        Camera.look_at(
            [x, 0.0, 5000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5, width=1024, height=1024
        )
        for x in (-500.0, 0.0, 500.0)
    ]
    X = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 10.0], [-80.0, 60.0, -5.0], [5.0, 5.0, 50.0]])
    oi = np.r_[0, 0, 0, 0, 1, 1, 1, 1, 2, 2]
    ol = np.r_[0, 1, 2, 3, 0, 1, 2, 3, 0, 3]
    px = np.stack([cams[i].project(X[j][None])[0, :2] for i, j in zip(oi, ol, strict=True)])
    problem = GeometryProblem(cams, [0.0, 0.0, 0.0], 1.0, 1e-4, X + 0.5, np.inf, oi, ol, px, np.eye(2))
    loop = solve_geometry(problem, settings=IterateSettings().solve, device="cpu")
    stage = solve_geometry(problem, settings=SolveSettings(), device="cpu")
    flags = loop.landmark_flags.tolist()
    assert flags[0] == flags[3] == 0 and flags[1] != 0 and flags[2] != 0, flags
    assert np.allclose(loop.landmarks[1:3], X[1:3] + 0.5)  # kept at their prior
    assert np.all(stage.landmark_flags == 0)  # the stage default estimates all four
