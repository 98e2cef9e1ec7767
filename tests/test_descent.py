"""The descent campaign: the arc obeys its dynamics, it joins the requested heights, the LIDAR ranges are
the boresight ranges plus the stated noise, the body is the mapping campaign's, and the CLI records it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from spcwarp.cli.main import main
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.spin import Spin
from spcwarp.scene.descent import DescentSettings, design_descent, integrate_arc
from spcwarp.scene.generate import Campaign, make_body

GM = 0.05
"""m^3/s^2 of the point-mass field of the design tests (spherically symmetric: the spin cannot matter)."""


def _point_mass(p: np.ndarray) -> np.ndarray:
    return -GM * p / np.linalg.norm(p, axis=1, keepdims=True) ** 3


def _run(*args: str) -> int:
    try:
        return main(list(args))
    except SystemExit as exc:
        return int(exc.code or 0)


def test_a_symmetric_field_gives_the_same_arc_with_and_without_spin():
    spin = Spin.from_ra_dec(30.0, 40.0, 3600.0)
    s0 = [600.0, 100.0, -50.0, -0.002, 0.008, 0.001]
    t = np.linspace(0.0, 20000.0, 7)
    a = integrate_arc(s0, t, _point_mass, spin)
    b = integrate_arc(s0, t, _point_mass, None)
    assert np.abs(a - b).max() < 1e-5
    # energy is conserved to the tolerance
    e = 0.5 * np.sum(a[:, 3:] ** 2, axis=1) - GM / np.linalg.norm(a[:, :3], axis=1)
    assert np.ptp(e) < 1e-9 * np.abs(e).max() + 1e-14


def test_the_design_joins_the_heights_and_follows_its_dynamics():
    body = make_body("rubble-pile", seed=3, size=120.0, resolution=3)
    spin = Spin.from_ra_dec(90.0, -67.0, 12.132 * 3600.0)
    campaign = Campaign(image_size=(32, 32), focal_length=0.004)
    settings = DescentSettings(n_images=9, range_m=(40.0, 500.0), duration_s=30000.0, lidar_noise_m=0.0)
    views, got_spin, rec = design_descent(body, campaign, settings, _point_mass, seed=3)
    assert got_spin.to_dict() == spin.to_dict() and len(views) == 9
    times = np.array([v.time_s for v in views])
    assert np.allclose(np.diff(times), 30000.0 / 8)
    r = np.array(rec["true_range_m"])
    assert abs(r[0] - 500.0) < 1e-3 and abs(r[-1] - 40.0) < 1e-3  # heights along the boresight
    assert np.allclose(rec["lidar_range_m"], r)  # no noise asked for
    assert abs(rec["gm_m3_s2"] - GM) < 1e-9 * GM
    # every camera sits on the integrated arc (body frame) and looks at the body centre
    states = integrate_arc(rec["state0_stage"], times, _point_mass, spin)
    for v, s in zip(views, states, strict=True):
        w = spin.rotation(v.time_s).T @ s[:3]
        assert np.linalg.norm(v.camera.position - w) < 1e-6
        assert np.allclose(v.camera.axes[2], -w / np.linalg.norm(w), atol=1e-9)
    # the arc curves: it is far from the straight line between its ends
    x = states[:, :3]
    chord = x[-1] - x[0]
    off = np.linalg.norm(np.cross(x - x[0], chord), axis=1) / np.linalg.norm(chord)
    assert off.max() > 0.02 * np.linalg.norm(chord)


def test_lidar_noise_has_the_stated_spread():
    body = make_body("rubble-pile", seed=1, size=100.0, resolution=3)
    settings = DescentSettings(n_images=200, duration_s=20000.0, lidar_noise_m=2.0)
    _, _, rec = design_descent(body, Campaign(image_size=(8, 8)), settings, _point_mass, seed=1)
    d = np.array(rec["lidar_range_m"]) - np.array(rec["true_range_m"])
    assert abs(d.mean()) < 3 * 2.0 / np.sqrt(200)
    assert 1.6 < d.std() < 2.4


def test_settings_refuse_bad_values():
    with pytest.raises(SpcwarpError, match="--range"):
        DescentSettings(range_m=(800.0, 50.0))
    with pytest.raises(SpcwarpError, match="--density"):
        DescentSettings(density_kg_m3=-1.0)
    with pytest.raises(SpcwarpError, match="--images"):
        DescentSettings(n_images=1)


def test_cli_descent_records_the_density_and_ranges(tmp_path, capsys):
    from spcwarp.gravity.cells import G
    from spcwarp.io.usd import read_scene

    out = tmp_path / "d.usda"
    argv = "scene make rubble-pile --campaign descent --size 120 --resolution 3 --images 4 --image-size 16"
    assert (
        _run(
            *argv.split(),
            "--out",
            str(out),
            "--density",
            "2500",
            "--lidar-noise",
            "0.3",
            "--duration",
            "20000",
        )
        == 0
    )
    scene = read_scene(out)
    rec = scene.metadata["descent"]
    assert scene.metadata["campaign"]["design"] == "descent" and len(scene.views) == 4
    assert rec["density_kg_m3"] == 2500.0 and rec["lidar_noise_m"] == 0.3
    assert len(rec["lidar_range_m"]) == 4 and rec["true_range_m"][0] == pytest.approx(800.0, abs=1e-3)
    # the cell model carries the body's mass: GM = G rho V of the true body
    assert rec["gm_m3_s2"] == pytest.approx(G * 2500.0 * scene.body.volume(), rel=2e-3)
    # the same body as the mapping campaign of this kind and seed
    body = make_body("rubble-pile", seed=0, size=120.0, resolution=3)
    assert np.array_equal(scene.body.vertices, body.vertices.astype(scene.body.vertices.dtype))
    # the renderer writes the scene's own LIDAR draw into the sidecars, and perturb keeps it
    from spcwarp.io.images import read_campaign

    assert _run("render", str(out), "--out", str(tmp_path / "r"), "--device", "cpu") == 0
    pert = ["campaign", "perturb", str(tmp_path / "r"), "--out", str(tmp_path / "n")]
    assert _run(*pert, "--pointing-mrad", "1", "--position-frac", "0.01") == 0
    for folder in ("r", "n"):
        metas = [m for _, m in read_campaign(tmp_path / folder)]
        assert [m.lidar_range_m for m in metas] == rec["lidar_range_m"]
        assert all(m.lidar_sigma_m == 0.3 for m in metas)
    capsys.readouterr()
    assert _run("scene", "info", str(out), "--json") == 0
    assert json.loads(capsys.readouterr().out)["metadata"]["descent"]["density_kg_m3"] == 2500.0
    # a terrain patch has no descent
    capsys.readouterr()
    assert _run("scene", "make", "terrain", "--campaign", "descent", "--out", str(tmp_path / "t.usda")) == 2
    assert "closed body" in capsys.readouterr().err
