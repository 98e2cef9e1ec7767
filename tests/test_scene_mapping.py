"""Scenes that can fail: mapping campaigns that reach a coverage, terrain relief and crater counts, and
the coverage count itself against a float64 brute force (numpy projection, trimesh ray casting)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import numpy as np
import pytest
import trimesh

from spcwarp.cli.main import main
from spcwarp.io.usd import read_scene
from spcwarp.scene.coverage import campaign_coverage
from spcwarp.scene.generate import (
    Campaign,
    crater_profile,
    make_body,
    make_scene,
    mapping_criteria,
    terrain,
    terrain_craters,
)


def _digest(scene) -> str:
    h = hashlib.sha256()
    for a in (scene.body.vertices, scene.body.triangles, scene.body.albedo):
        h.update(np.ascontiguousarray(a).tobytes())
    for v in scene.views:
        for a in (v.camera.position, v.camera.axes, v.sun_direction):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        h.update(repr(v.time_s).encode())
    return h.hexdigest()[:16]


# digests and numbers of the survey design as it was before the mapping design and the terrain options
SURVEY = [
    ("rubble-pile", {"resolution": 3}, {}, "f01ea2a4660f57c7", 3, [128821.37604434203, 16486.941684764814]),
    ("elongated", {"resolution": 3, "n_craters": 20}, {}, "9d771ba6fade7065", 3, [455529.96187733207]),
    ("terrain", {"size": 40.0, "resolution": 0.5}, {}, "e106414b4bfc9a6f", 3, [-1183.5402865306062]),
    (
        "rubble-pile",
        {"resolution": 3},
        {"n_images": 5, "look_at": "target", "gsd_m": 0.5, "image_size": (64, 64)},
        "317568b223044d7e",
        2,
        [-2507.2491206083655, 3811.2798402033195],
    ),
]


@pytest.mark.parametrize("kind,body,camp,digest,k,pos", SURVEY, ids=lambda x: str(x)[:24])
def test_survey_default_is_unchanged(kind, body, camp, digest, k, pos):
    seed = 0 if camp else 4
    # the Sun azimuths of that time (the default now has three illumination axes)
    old_sun = {"sun_azimuths_deg": (45.0, 135.0, 225.0, 315.0)}
    campaign = Campaign(**camp, **old_sun) if camp else Campaign(n_images=8, image_size=(64, 48), **old_sun)
    sc = make_scene(kind, seed=seed, campaign=campaign, **body)
    assert sc.views[k].camera.position[: len(pos)].tolist() == pos
    assert _digest(sc) == digest
    assert "coverage" not in sc.metadata
    assert not {"design", "coverage", "max_images", "map_half_size"} & set(campaign.to_dict())


def _detrended_rms(z: np.ndarray) -> float:
    n = z.shape[0]
    y, x = np.mgrid[0:n, 0:n]
    a = np.stack([np.ones(z.size), x.ravel(), y.ravel()], axis=1).astype(np.float64)
    c, *_ = np.linalg.lstsq(a, z.ravel(), rcond=None)
    return float(np.std(z.ravel() - a @ c))


@pytest.mark.parametrize("rough,seed", [(3.0, 0), (1.0, 5)])
def test_terrain_roughness_is_the_rms_of_the_fractal_component(rough, seed):
    b = terrain(seed=seed, size=100.0, spacing=1.0, roughness_rms=rough, n_craters=0, boulder_density=0.0)
    z = b.vertices[:, 2].reshape(101, 101)
    assert _detrended_rms(z) == pytest.approx(rough, rel=0.10)
    assert np.ptp(z[1:100, 1:100]) > 3.0 * rough  # relief of several 1 m map pixels inside a 99 x 99 map


def test_cli_roughness_and_craters(tmp_path, capsys):
    out = tmp_path / "t.usda"
    args = ["scene", "make", "terrain", "--out", str(out), "--size", "100", "--resolution", "1"]
    args += ["--images", "1", "--image-size", "16", "--roughness", "3", "--craters", "0"]
    assert main(args) == 0
    sc = read_scene(out)
    assert sc.metadata["body_options"] == {"roughness_rms": 3.0, "n_craters": 0}
    # boulders stay (the CLI sets only these two); they add little to the fractal RMS
    assert _detrended_rms(sc.body.vertices[:, 2].reshape(101, 101)) == pytest.approx(3.0, rel=0.10)
    capsys.readouterr()


def test_craters_option_gives_that_many_craters_in_the_height_field():
    kw = dict(seed=2, size=120.0, spacing=1.0)
    cr = terrain_craters(**kw, n_craters=7)
    assert len(cr["x"]) == 7 and len(terrain_craters(**kw, n_craters=0)["x"]) == 0
    assert len(terrain_craters(**kw)["x"]) == round(0.05 * 120.0**2 / 4.0**2)  # the density default
    b = make_body(
        "terrain", seed=2, size=120.0, resolution=1.0, n_craters=7, roughness_rms=0.0, boulder_density=0
    )
    z = b.vertices[:, 2].reshape(121, 121)
    xs = np.linspace(-60.0, 60.0, 121)
    X, Y = np.meshgrid(xs, xs)
    expect = np.zeros_like(z)
    for k in np.argsort(-cr["diameter"]):
        r = np.hypot(X - cr["x"][k], Y - cr["y"][k])
        R = 0.5 * cr["diameter"][k]
        expect += np.where(r < 3 * R, crater_profile(r / R, cr["depth"][k], cr["rim"][k]), 0.0)
    expect -= expect.mean()
    assert np.abs(z - expect).max() < 1e-4  # float32 vertices
    for k in range(7):  # each bowl is there: its centre lies below its rim
        i = np.argmin(np.abs(xs - cr["x"][k]))
        j = np.argmin(np.abs(xs - cr["y"][k]))
        ring = np.abs(np.hypot(X - cr["x"][k], Y - cr["y"][k]) - 0.5 * cr["diameter"][k]) < 0.7
        assert z[j, i] < z[ring].mean() - 0.5 * cr["depth"][k]


# -- mapping campaign ----------------------------------------------------------------------------
MAP = Campaign(
    design="mapping",
    coverage=6,
    image_size=(128, 128),
    gsd_m=0.5,
    emission_deg=(0.0, 45.0),
    max_images=400,
    sun_azimuths_deg=(45.0, 135.0, 225.0, 315.0),
)
"""The mapping fixture: the two-axis Sun azimuths of its time (its design meets coverage 6 on every
point; the default three-axis set leaves one pit vertex of 2562 short, which the report states,
test_default_mapping_design_reports_what_it_reaches)."""


@pytest.fixture(scope="module")
def mapping_scene():
    return make_scene("rubble-pile", seed=3, size=100.0, resolution=4, campaign=MAP)


def _normal_at(body, point, radius):
    tri = body.vertices[body.triangles]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    near = np.linalg.norm(tri.mean(axis=1) - point, axis=1) <= radius
    n = cross[near].sum(axis=0)
    return n / np.linalg.norm(n)


def test_mapping_campaign_reaches_its_coverage(mapping_scene):
    sc = mapping_scene
    cov = sc.metadata["coverage"]
    assert sc.body.n_triangles == 5120 and cov["n_points"] == sc.body.n_vertices
    assert cov["met"] and cov["min"] >= 6 and cov["fraction"] == 1.0 and cov["required"] == 6
    assert len(sc.views) < MAP.max_images
    rep = campaign_coverage(sc.body, sc.views, device="cpu", **mapping_criteria(MAP, sc.body))
    assert rep.min >= 6 and rep.to_dict() == cov
    assert sc.metadata["campaign"]["design"] == "mapping" and sc.spin is not None
    assert np.all(np.diff([v.time_s for v in sc.views]) == MAP.interval_s)


def test_default_mapping_design_reports_what_it_reaches():
    camp = dataclasses.replace(MAP, sun_azimuths_deg=Campaign().sun_azimuths_deg)
    sc = make_scene("rubble-pile", seed=3, size=100.0, resolution=4, campaign=camp)
    cov = sc.metadata["coverage"]
    rep = campaign_coverage(sc.body, sc.views, device="cpu", **mapping_criteria(camp, sc.body))
    assert rep.to_dict() == cov  # the report is the coverage the views reach
    assert cov["fraction"] > 0.999 and cov["median"] >= camp.coverage
    assert cov["met"] == (cov["min"] >= camp.coverage)


def test_each_mapping_view_meets_the_geometry_at_its_target(mapping_scene):
    sc = mapping_scene
    tm = trimesh.Trimesh(sc.body.vertices, sc.body.triangles, process=False)
    radius = 2.0 * sc.body.mean_edge_length()
    classes = set()
    for v in sc.views:
        c = v.camera
        # the target is a body vertex on the boresight (a ray cast exactly through a vertex can slip
        # between its triangles, so it is found as the vertex nearest to the boresight line)
        rel = sc.body.vertices - c.position
        along = rel @ c.axes[2]
        off = np.linalg.norm(rel - along[:, None] * c.axes[2], axis=1)
        k = int(np.argmin(np.where(along > 0, off, np.inf)))
        target = sc.body.vertices[k]
        assert off[k] < 1e-6 * along[k]
        hit, _, _ = tm.ray.intersects_location([c.position], [c.axes[2]], multiple_hits=True)
        assert len(hit) and np.linalg.norm(hit - c.position, axis=1).min() >= along[k] * (
            1 - 1e-6
        )  # not hidden
        assert c.gsd(np.linalg.norm(target - c.position)) == pytest.approx(0.5, rel=1e-6)
        n = _normal_at(sc.body, target, radius)
        inc = math.degrees(math.acos(np.clip(v.sun_direction @ n, -1, 1)))
        emi = math.degrees(math.acos(np.clip(-c.axes[2] @ n, -1, 1)))
        assert 30.0 - 1e-6 <= inc <= 70.0 + 1e-6
        assert emi <= 45.0 + 1e-6
        east = np.cross([0.0, 0.0, 1.0], n)
        east /= np.linalg.norm(east)
        s = v.sun_direction
        az = math.degrees(math.atan2(s @ np.cross(n, east), s @ east)) % 360
        classes.add(int(((az + 45.0) % 360) // 90))
    assert classes == {0, 1, 2, 3}  # the Sun comes from all four quadrants


def test_mapping_is_deterministic_and_says_when_it_falls_short(tmp_path, capsys):
    small = Campaign(design="mapping", coverage=3, image_size=(96, 96), gsd_m=1.0)
    a = make_scene("rubble-pile", seed=1, size=100.0, resolution=2, campaign=small)
    b = make_scene("rubble-pile", seed=1, size=100.0, resolution=2, campaign=small)
    assert _digest(a) == _digest(b) and a.metadata["coverage"]["met"]
    out = tmp_path / "short.usda"
    args = ["scene", "make", "rubble-pile", "--out", str(out), "--size", "100", "--resolution", "2"]
    args += [
        "--campaign",
        "mapping",
        "--coverage",
        "10",
        "--max-images",
        "6",
        "--image-size",
        "96",
        "--gsd",
        "1",
    ]
    assert main(args) == 0
    std = capsys.readouterr()
    lines = std.out.strip().splitlines()
    assert len(lines) == 2 and lines[1].startswith("coverage over 162 surface points by 6 images: min ")
    warn = std.err.strip().splitlines()
    assert len(warn) == 1 and warn[0].startswith("spcwarp: warning: --coverage 10 not reached")
    meta = read_scene(out).metadata["coverage"]
    assert not meta["met"] and meta["n_views"] == 6 and meta["min"] < 10
    json.dumps(meta)


def _brute_force_counts(body, views, points, crit, offset):
    """Float64 reference of the coverage tests: numpy angles and projection, trimesh rays."""
    tm = trimesh.Trimesh(body.vertices, body.triangles, process=False)
    s, f, q = crit["gsd_m"], crit["resolution_factor"], crit["map_half_size"]
    radius = (q + 0.5) * s * math.sqrt(2.0) if q > 0 else 2.0 * body.mean_edge_length()
    counts = np.zeros(len(points), dtype=int)
    ray_fail = 0
    for p_i, p in enumerate(points):
        n = _normal_at(body, p, radius)
        u1 = np.cross([0.0, 0.0, 1.0], n)
        u1 /= np.linalg.norm(u1)
        u2 = np.cross(n, u1)
        corners = [p + q * s * (a * u1 + b * u2) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        for v in views:
            c = v.camera
            sun = v.sun_direction / np.linalg.norm(v.sun_direction)
            to = c.position - p
            d = np.linalg.norm(to)
            e = to / d
            if math.degrees(math.acos(np.clip(sun @ n, -1, 1))) > crit["max_incidence_deg"]:
                continue
            if math.degrees(math.acos(np.clip(e @ n, -1, 1))) > crit["max_emission_deg"]:
                continue
            if not s / f <= d * c.ifov <= s * f:
                continue
            pix = c.project(np.array([p, *corners]) if q else p[None])
            if not np.all(np.isfinite(pix[:, 0])):
                continue
            if np.any(
                (pix[:, 0] < 1) | (pix[:, 1] < 1) | (pix[:, 0] > c.width - 1) | (pix[:, 1] > c.height - 1)
            ):
                continue
            loc, ray, _ = tm.ray.intersects_location([p + offset * e, p + offset * sun], [e, sun])
            loc = np.asarray(loc, dtype=np.float64).reshape(-1, 3)
            dist = np.linalg.norm(loc - (p + offset * e), axis=1)
            hidden = bool(np.any((ray == 0) & (dist < d - offset)))
            shadow = bool(np.any(ray == 1))
            if hidden or shadow:
                ray_fail += 1
                continue
            counts[p_i] += 1
    return counts, ray_fail


@pytest.mark.parametrize("q", [0, 8])
def test_coverage_matches_a_float64_brute_force(mapping_scene, q):
    sc = mapping_scene
    crit = mapping_criteria(MAP, sc.body)
    crit.pop("required")
    crit["map_half_size"] = q
    idx = np.random.default_rng(q).choice(sc.body.n_vertices, 30, replace=False)
    points = sc.body.vertices[idx]
    views = sc.views
    rep = campaign_coverage(sc.body, views, points=points, device="cpu", **crit)
    ref, ray_fail = _brute_force_counts(sc.body, views, points, crit, 0.01 * sc.body.mean_edge_length())
    assert rep.counts.tolist() == ref.tolist()
    assert ref.sum() > 0 and ray_fail > 0  # both outcomes of the ray tests occur


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--coverage", "0"], "--coverage"),
        (["--campaign", "bogus"], "--campaign"),
        (["--roughness", "-1"], "--roughness"),
        (["--max-images", "0"], "--max-images"),
        (["--campaign", "mapping"], "--campaign"),  # terrain: closed bodies only
    ],
)
def test_bad_options_are_one_line(tmp_path, capsys, extra, needle):
    out = tmp_path / "x.usda"
    assert main(["scene", "make", "terrain", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("spcwarp: error:") and needle in err[0]
    assert not out.exists()


def test_map_that_does_not_fit_the_image_is_refused(tmp_path, capsys):
    out = tmp_path / "x.usda"
    args = ["scene", "make", "rubble-pile", "--out", str(out), "--resolution", "2", "--campaign", "mapping"]
    assert main([*args, "--image-size", "64", "--map-half-size", "40", "--gsd", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--map-half-size" in err[0]
