"""Procedural bodies and campaigns: determinism, closed outward meshes, geometry of the designed views."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from spcwarp.cli.main import main
from spcwarp.io.usd import read_scene, write_scene
from spcwarp.scene.generate import (
    Campaign,
    crater_profile,
    design_views,
    elongated,
    make_scene,
    power_law_sizes,
    rubble_pile,
    terrain,
)

SMALL = {
    "rubble-pile": {"resolution": 3},
    "elongated": {"resolution": 3, "n_craters": 20},
    "terrain": {"size": 40.0, "resolution": 0.5},
}
CAMP = Campaign(n_images=8, image_size=(64, 48))


def _arrays(scene):
    b = scene.body
    out = [b.vertices, b.triangles, b.albedo]
    for v in scene.views:
        out += [v.camera.position, v.camera.axes, v.sun_direction]
    return out


@pytest.mark.parametrize("kind", list(SMALL))
def test_same_seed_same_scene_other_seed_differs(kind):
    a = make_scene(kind, seed=4, campaign=CAMP, **SMALL[kind])
    b = make_scene(kind, seed=4, campaign=CAMP, **SMALL[kind])
    c = make_scene(kind, seed=5, campaign=CAMP, **SMALL[kind])
    for x, y in zip(_arrays(a), _arrays(b), strict=True):
        assert np.array_equal(x, y)
    assert not np.array_equal(a.body.vertices, c.body.vertices)
    assert not np.array_equal(a.body.albedo, c.body.albedo)
    assert not np.array_equal(a.views[0].sun_direction, c.views[0].sun_direction)


@pytest.mark.parametrize("gen,length", [(rubble_pile, 535.0), (elongated, 2000.0)])
def test_closed_bodies_are_closed_outward_and_centred(gen, length):
    b = gen(seed=1, subdivisions=3, length=length)
    tm = trimesh.Trimesh(b.vertices, b.triangles, process=False)
    assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0
    # outward: every face normal points away from the centroid for these star-shaped bodies
    centers = tm.triangles_center
    assert np.mean(np.einsum("ij,ij->i", tm.face_normals, centers) > 0) > 0.98
    assert np.linalg.norm(tm.center_mass) < 1e-3 * length
    assert np.ptp(b.vertices[:, 0]) == pytest.approx(length, rel=0.05)
    assert np.array_equal(b.vertices, b.vertices.astype(np.float32).astype(np.float64))
    assert b.albedo.mean() == pytest.approx(1.0, abs=1e-12)
    assert 0.05 < np.abs(b.albedo - 1).max() <= 0.2


def test_rubble_pile_has_two_lobes():
    """The radius along x has a neck: the mid-body cross-section is narrower than both lobes."""
    b = rubble_pile(seed=0, subdivisions=4, n_boulders=0, roughness=0.0)
    x = b.vertices[:, 0]
    r = np.hypot(b.vertices[:, 1], b.vertices[:, 2])
    bins = np.linspace(x.min(), x.max(), 21)
    prof = np.array([r[(x >= lo) & (x < hi)].max() for lo, hi in zip(bins[:-1], bins[1:], strict=True)])
    neck = prof[8:16].argmin() + 8
    assert prof[neck] < 0.95 * prof[:neck].max() and prof[neck] < 0.95 * prof[neck + 1 :].max()


def test_terrain_is_a_height_field_with_craters():
    b = terrain(seed=2, size=60.0, spacing=0.5)
    n = int(round(60.0 / 0.5)) + 1
    assert b.n_vertices == n * n and b.n_triangles == 2 * (n - 1) ** 2
    tm = trimesh.Trimesh(b.vertices, b.triangles, process=False)
    assert np.all(tm.face_normals[:, 2] > 0)  # all triangles face +z
    assert tm.is_winding_consistent
    z = b.vertices[:, 2].reshape(n, n)
    assert abs(z.mean()) < 1e-6
    assert z.max() - z.min() > 1.0  # craters and boulders give relief of metres
    assert b.albedo.mean() == pytest.approx(1.0, abs=1e-12) and np.abs(b.albedo - 1).max() <= 0.15 + 1e-12


def test_crater_profile_and_power_law():
    x = np.array([0.0, 1.0 - 1e-12, 1.0, 2.0, 3.0, 5.0])
    h = crater_profile(x, 2.0, 0.4)
    assert h[0] == pytest.approx(-1.6) and h[1] == pytest.approx(0.4) and h[2] == pytest.approx(0.4)
    assert 0 < h[3] < 0.4 and h[4] == 0.0 and h[5] == 0.0
    d = power_law_sizes(np.random.default_rng(0), 20000, 2.0, 50.0, 2.0)
    assert d.min() >= 2.0 and d.max() <= 50.0
    # N(>4) / N(>2) = (4^-2 - 50^-2) / (2^-2 - 50^-2)
    expect = (4.0**-2 - 50.0**-2) / (2.0**-2 - 50.0**-2)
    assert np.mean(d > 4.0) == pytest.approx(expect, abs=0.01)


def test_terrain_campaign_geometry():
    body = terrain(seed=0, size=80.0, spacing=1.0)
    camp = Campaign(n_images=16, image_size=(100, 80), gsd_m=0.5)
    views, spin = design_views(body, camp, kind="terrain", seed=0)
    assert spin is None and len(views) == 16
    az = []
    for v in views:
        c = v.camera
        inc = math.degrees(math.acos(v.sun_direction[2]))
        assert 30.0 - 1e-9 <= inc <= 70.0 + 1e-9
        d = c.axes[2]  # boresight: looks down at the target
        emi = math.degrees(math.acos(-d[2]))
        assert emi <= 40.0 + 1e-9
        # the boresight hits the patch near the centre and the GSD there is 0.5 m
        t = -c.position[2] / d[2]
        hit = c.position + t * d
        assert np.all(np.abs(hit[:2]) < 0.15 * 40.0 + 1.0)
        assert c.gsd(np.linalg.norm(hit - c.position)) == pytest.approx(0.5, rel=0.01)
        az.append(math.degrees(math.atan2(v.sun_direction[1], v.sun_direction[0])) % 360)
    groups = {int(((a + 45) % 360) // 90) for a in az}
    assert len(groups) == 4  # the Sun comes from 4 quadrants
    assert np.all(np.diff([v.time_s for v in views]) > 0)


def test_body_campaign_geometry():
    body = rubble_pile(seed=0, subdivisions=3)
    camp = Campaign(n_images=6, image_size=(64, 64))
    views, spin = design_views(body, camp, kind="rubble-pile", seed=1)
    rmax = np.linalg.norm(body.vertices, axis=1).max()
    for v in views:
        c = v.camera
        s, l, depth = c.project(np.zeros(3))[0]  # aimed at the centre
        assert (s, l) == pytest.approx(c.principal_point, abs=1e-6)
        # the body fits inside the frame and fills ~80 % of it
        p = c.project(body.vertices)
        assert np.all((p[:, 0] > 0) & (p[:, 0] < 64) & (p[:, 1] > 0) & (p[:, 1] < 64))
        assert np.ptp(p[:, 0]) > 0.3 * 64
        assert depth > rmax
    assert spin is not None and spin.rate == pytest.approx(2 * math.pi / (12.132 * 3600))


def test_generated_scene_usd_round_trip(tmp_path):
    sc = make_scene("elongated", seed=3, campaign=CAMP, **SMALL["elongated"])
    p = tmp_path / "e.usdc"
    write_scene(sc, p)
    r = read_scene(p)
    assert np.array_equal(r.body.vertices, sc.body.vertices)
    assert np.array_equal(r.body.albedo, sc.body.albedo)
    assert r.metadata["kind"] == "elongated" and r.metadata["seed"] == 3
    pts = sc.body.vertices[::7]
    for a, b in zip(sc.views, r.views, strict=True):
        pa, pb = a.camera.project(pts), b.camera.project(pts)
        assert np.abs(pa - pb).max() <= 1e-9 * np.abs(pa).max()
        assert np.abs(a.sun_direction - b.sun_direction).max() < 1e-12


def test_cli_make_and_info(tmp_path, capsys):
    out = tmp_path / "t.usda"
    rc = main(
        [
            "scene",
            "make",
            "terrain",
            "--out",
            str(out),
            "--seed",
            "7",
            "--images",
            "5",
            "--size",
            "30",
            "--resolution",
            "1",
            "--image-size",
            "40x30",
            "--gsd",
            "0.25",
            "--read-noise",
            "2.5",
        ]
    )
    assert rc == 0 and out.is_file()
    capsys.readouterr()
    assert main(["scene", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["vertices"] == 31 * 31 and len(info["views"]) == 5
    assert info["views"][0]["size"] == [40, 30]
    assert info["sensor"]["read_noise"] == 2.5 and info["metadata"]["seed"] == 7
    assert (
        main(["scene", "make", "rubble-pile", "--out", str(tmp_path / "x.usda"), "--resolution", "2.5"]) == 2
    )
    assert "integer" in capsys.readouterr().err
    assert main(["scene", "info", str(tmp_path / "missing.usda")]) == 2


SCENES = Path(__file__).resolve().parents[1] / "scenes"


@pytest.mark.parametrize(
    "name,kind,n_views",
    [
        ("itokawa_like.usdc", "rubble-pile", 12),
        ("eros_like.usdc", "elongated", 12),
        ("lunar_patch.usdc", "terrain", 12),
        ("tiny_rubble.usda", "rubble-pile", 4),
    ],
)
def test_committed_scenes_load(name, kind, n_views):
    p = SCENES / name
    assert p.stat().st_size < 2_000_000
    sc = read_scene(p)
    assert sc.metadata["kind"] == kind and len(sc.views) == n_views
    if kind != "terrain":
        tm = sc.body.to_trimesh()
        assert tm.is_watertight and tm.volume > 0


def test_committed_tiny_scene_is_what_the_script_makes(tmp_path):
    """scenes/make_scenes.sh's last command regenerates tiny_rubble.usda byte for byte."""
    script = (SCENES / "make_scenes.sh").read_text().splitlines()
    line = [ln for ln in script if "tiny_rubble.usda" in ln][0]
    old_sun = [ln for ln in script if ln.startswith("OLD_SUN=")][0].split("=", 1)[1].strip('"')
    args = line.split('"$SPCWARP"')[1].replace("$OLD_SUN", old_sun).split()
    out = tmp_path / "tiny_rubble.usda"
    args[args.index("--out") + 1] = str(out)
    assert main(args) == 0
    assert out.read_bytes() == (SCENES / "tiny_rubble.usda").read_bytes()


def test_close_up_campaign_aims_at_surface_targets():
    body = elongated(seed=0, subdivisions=3, n_craters=10)
    camp = Campaign(n_images=5, image_size=(32, 32), look_at="target", gsd_m=2.0)
    views, _ = design_views(body, camp, kind="elongated", seed=0)
    tm = trimesh.Trimesh(body.vertices, body.triangles, process=False)
    for v in views:
        c = v.camera
        hit, _, _ = tm.ray.intersects_location([c.position], [c.axes[2]], multiple_hits=False)
        assert len(hit) == 1  # the boresight meets the body
        dist = np.linalg.norm(hit[0] - c.position)
        assert c.gsd(dist) == pytest.approx(2.0, rel=1e-6)
