"""GeoTIFF DEMs: written and read back with rasterio, same heights and same pixel-to-map transform;
``spcwarp lmap export``."""

from __future__ import annotations

import numpy as np
import pytest

rasterio = pytest.importorskip("rasterio")

from spcwarp.cli.main import main  # noqa: E402
from spcwarp.core.errors import InputFileError  # noqa: E402
from spcwarp.core.lmaptype import LMap  # noqa: E402
from spcwarp.io.geotiff import dem_transform, read_geotiff, write_geotiff  # noqa: E402
from spcwarp.io.lmapfile import write_lmap  # noqa: E402
from spcwarp.lmap.grid import map_axes  # noqa: E402


def _map() -> LMap:
    rng = np.random.default_rng(0)
    axes = map_axes(np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9]))
    valid = np.ones((21, 21), bool)
    valid[0, :3] = False
    return LMap(
        center=[312.5, -208.25, 937.0 + 1e-9], axes=axes, scale=0.37, half_size=10,
        heights=rng.normal(scale=3.0, size=(21, 21)), valid=valid, name="L0007", metadata={"round": 3},
    )  # fmt: skip


def test_round_trip_same_heights_and_transform(tmp_path):
    m = _map()
    path = tmp_path / "L0007.tif"
    write_geotiff(path, m)
    dem = read_geotiff(path)
    back = dem.lmap
    np.testing.assert_array_equal(back.heights[m.valid], m.heights[m.valid])  # float64, bit for bit
    np.testing.assert_array_equal(back.valid, m.valid)
    np.testing.assert_array_equal(back.center, m.center)
    np.testing.assert_array_equal(back.axes, m.axes)
    assert back.scale == m.scale and back.half_size == 10 and back.name == "L0007"
    assert back.metadata == {"round": 3}
    assert dem.transform == dem_transform(m)
    assert not [p for p in tmp_path.iterdir() if p.name != "L0007.tif"]  # nothing half-written left


def test_file_as_other_tools_see_it(tmp_path):
    """Plain rasterio: north-up rows, NaN nodata, the affine maps pixel centres to map coordinates."""
    m = _map()
    path = tmp_path / "dem.tif"
    write_geotiff(path, m)
    with rasterio.open(path) as src:
        band = src.read(1)
        assert src.dtypes[0] == "float64" and np.isnan(src.nodata) and src.crs is None
        x1, x2 = src.transform @ (3 + 0.5, 5 + 0.5)  # centre of file column 3, row 5
        assert src.tags()["SPCWARP_HALF_SIZE"] == "10"
    q, s = m.half_size, m.scale
    i, j = round(x1 / s), round(x2 / s)
    assert (i, j) == (3 - q, q - 5)
    assert band[5, 3] == m.heights[j + q, i + q]
    assert np.isnan(band[20, 0]) and not m.valid[0, 0]  # file row 20 is map row 0 (south)
    x1_0, x2_0 = m.coordinates()
    assert np.isclose(x1, x1_0[j + q, i + q]) and np.isclose(x2, x2_0[j + q, i + q])


@pytest.mark.filterwarnings("ignore::rasterio.errors.NotGeoreferencedWarning")
def test_read_rejects_foreign_files(tmp_path):
    path = tmp_path / "plain.tif"
    with rasterio.open(path, "w", driver="GTiff", width=3, height=3, count=1, dtype="float32") as dst:
        dst.write(np.zeros((3, 3), np.float32), 1)
    with pytest.raises(InputFileError, match="plain.tif: not an spcwarp DEM"):
        read_geotiff(path)
    bad = tmp_path / "bad.tif"
    bad.write_text("not a tiff\n")
    with pytest.raises(InputFileError, match="bad.tif: cannot read as a GeoTIFF"):
        read_geotiff(bad)


def test_lmap_export_cli(tmp_path, capsys):
    m = _map()
    src = tmp_path / "L0007.lmap"
    write_lmap(src, m)
    assert main(["lmap", "export", str(src), "--format", "geotiff"]) == 0
    tif = tmp_path / "L0007.tif"
    np.testing.assert_array_equal(read_geotiff(tif).lmap.heights[m.valid], m.heights[m.valid])
    assert "wrote" in capsys.readouterr().out
    assert main(["lmap", "export", str(src), "--format", "geotiff"]) == 2  # exists: needs --overwrite
    assert "exists" in capsys.readouterr().err
    assert main(["lmap", "export", str(src), "--format", "geotiff", "--overwrite"]) == 0
    png = tmp_path / "fig.png"
    assert main(["lmap", "export", str(src), "--format", "png", "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
