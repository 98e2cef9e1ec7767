"""Products: Laplacian of heights, ortho-image, slope and gravity of a GTM, their figures, stereo pairs and
anaglyphs; ``spcwarp gtm maps`` and ``spcwarp hrtm build``."""

from __future__ import annotations

import numpy as np
import pytest

from spcwarp.cli.main import main
from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.gravity.cells import G
from spcwarp.gtm.products import gtm_surface, laplacian, ortho_image
from spcwarp.io.icq import write_icq

PNG = b"\x89PNG\r\n\x1a\n"


def test_laplacian_of_a_paraboloid_and_a_crater():
    lm = LMap(np.zeros(3), np.eye(3), 0.5, 10)
    x1, x2 = lm.coordinates()
    lap, ok = laplacian(0.3 * x1**2 - 0.1 * x2**2 + 2 * x1, scale=0.5)
    assert ok[1:-1, 1:-1].all() and not ok[0].any() and not ok[:, -1].any()
    np.testing.assert_allclose(lap[ok], 2 * 0.3 - 2 * 0.1, atol=1e-12)  # exact for quadratics
    bowl = -3.0 * np.exp(-(x1**2 + x2**2) / 4.0)  # a crater: a bowl, positive Laplacian at its floor
    boulder = -bowl
    assert laplacian(bowl, scale=0.5)[0][10, 10] > 0 > laplacian(boulder, scale=0.5)[0][10, 10]
    valid = np.ones((21, 21), bool)
    valid[5, 5] = False
    lap2, ok2 = laplacian(bowl, scale=0.5, valid=valid)
    assert not ok2[5, 5] and not ok2[4, 5] and not ok2[5, 6] and ok2[7, 7]
    with pytest.raises(SpcwarpError, match="scale"):
        laplacian(bowl, scale=0.0)


def test_ortho_image_samples_the_projected_surface_points():
    cam = Camera.look_at([300.0, -200.0, 1500.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=2e-4,
                         width=128, height=96)  # fmt: skip
    s, line = np.meshgrid(np.arange(128) + 0.5, np.arange(96) + 0.5)
    image = 3.0 * s - 2.0 * line + 7.0  # linear in the pixel coordinates: bilinear sampling is exact
    lm = LMap(np.array([5.0, 5.0, 0.0]), np.eye(3), 2.0, 15)
    x1, x2 = lm.coordinates()
    valid = np.ones((31, 31), bool)
    valid[0, 0] = False
    dem = lm.replace(heights=5.0 * np.sin(x1 / 7.0) + 0.1 * x2, valid=valid)
    values, ok = ortho_image(image, cam, dem)
    p = cam.project(dem.heights_to_points().reshape(-1, 3)).reshape(31, 31, 3)
    inside = (p[..., 0] >= 0.5) & (p[..., 0] <= 127.5) & (p[..., 1] >= 0.5) & (p[..., 1] <= 95.5) & valid
    np.testing.assert_array_equal(ok, inside)
    assert ok.mean() > 0.8 and not ok.all()  # part of the DEM is off the image
    np.testing.assert_allclose(values[ok], (3.0 * p[..., 0] - 2.0 * p[..., 1] + 7.0)[ok], atol=1e-9)
    assert np.all(values[~ok] == 0.0)


def test_gtm_surface_of_a_sphere():
    """A homogeneous sphere: g = G M / R^2 everywhere, level (slope 0) without rotation."""
    R, rho = 1000.0, 2000.0
    model = ShapeModel.ellipsoid(12, R, R, R)
    surf = gtm_surface(model, density=rho, device="cpu")
    g = np.linalg.norm(surf.surface.acceleration, axis=1)
    gm = G * rho * 4 / 3 * np.pi * R**3
    assert surf.lon.shape == (6 * 144 + 2,)
    np.testing.assert_allclose(g, gm / R**2, rtol=0.01)  # the facets lie inside the sphere
    assert surf.surface.slope.max() < 1.0
    spun = gtm_surface(model, density=rho, spin_period_h=3.0, device="cpu")
    eq = np.abs(spun.lat) < 10
    mid = np.abs(np.abs(spun.lat) - 45) < 5
    assert spun.surface.slope[mid].mean() > spun.surface.slope[eq].mean()  # centrifugal tilt peaks at 45 deg
    s = spun.summary()
    assert s["slope_deg"]["max"] > 1.0 and s["acceleration_m_s2"]["min"] > 0


def test_figures(tmp_path):
    from spcwarp.viz.products import dem_figures, gtm_figures, ortho_figure

    lm = LMap(np.zeros(3), np.eye(3), 1.0, 12)
    x1, x2 = lm.coordinates()
    dem = lm.replace(heights=-2.0 * np.exp(-(x1**2 + x2**2) / 20.0))
    lap, ok = laplacian(dem.heights, scale=1.0)
    assert dem_figures(tmp_path, dem, lap, ok, title="crater") == ["heights.png", "laplacian.png"]
    ortho_figure(tmp_path / "ortho.png", x1, scale=1.0)
    model = ShapeModel.ellipsoid(6, 300.0, 200.0, 150.0)
    surf = gtm_surface(model, density=1500.0, spin_period_h=5.0, device="cpu")
    flags = np.zeros((6, 7, 7), bool)
    flags[0] = True
    files = gtm_figures(tmp_path, surf, uncovered=flags, model=model, title="e: ")
    assert files == ["potential.png", "slope.png", "uncovered.png"]
    for name in ["heights.png", "laplacian.png", "ortho.png", *files]:
        assert (tmp_path / name).read_bytes()[:8] == PNG


def test_stereo_pair_and_anaglyph(tmp_path):
    from spcwarp.viz.stereo import anaglyph, stereo_figures, stereo_pair

    model = ShapeModel.ellipsoid(12, 300.0, 200.0, 150.0)
    left, right = stereo_pair(model, size=48, baseline_deg=8.0, device="cpu")
    assert left.shape == (48, 48) and (left > 0).mean() > 0.1
    assert not np.allclose(left, right)  # the views differ by the parallax
    assert abs(float(left.mean()) - float(right.mean())) < 0.2 * float(left.mean())
    ana = anaglyph(left, right)
    assert ana.dtype == np.uint8 and ana.shape == (48, 48, 3)
    np.testing.assert_array_equal(ana[..., 1], ana[..., 2])
    assert np.corrcoef(ana[..., 0].ravel(), left.ravel())[0, 1] > 0.99
    with pytest.raises(SpcwarpError, match="anaglyph"):
        anaglyph(left, right[:10])
    files = stereo_figures(tmp_path, model, size=32, device="cpu")
    assert files == ["left.png", "right.png", "anaglyph.png"]
    assert all((tmp_path / f).read_bytes()[:8] == PNG for f in files)


def test_gtm_maps_cli(tmp_path, capsys):
    icq = tmp_path / "e.icq"
    write_icq(ShapeModel.ellipsoid(8, 0.3, 0.2, 0.15, unit="km"), icq)
    out = tmp_path / "maps"
    args = ["gtm", "maps", str(icq), "--density", "1900", "--spin-period", "4", "--stereo", "--out", str(out),
            "--device", "cpu"]  # fmt: skip
    assert main(args) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["anaglyph.png", "left.png", "potential.png", "right.png", "slope.png", "summary.json"]
    assert "slope" in capsys.readouterr().out
    assert main(args) == 2
    assert main([*args, "--overwrite"]) == 0
    assert main(["gtm", "maps", str(icq), "--density", "-1", "--out", str(tmp_path / "m2")]) == 2
