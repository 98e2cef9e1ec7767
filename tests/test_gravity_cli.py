"""``spcwarp gravity field`` / ``surface`` through ``spcwarp.cli.main.main``: outputs, units, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from spcwarp.cli.main import main
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.gravity.cells import G
from spcwarp.gravity.polyhedron import polyhedron_field
from spcwarp.gravity.reference import gravity_field_reference
from spcwarp.io.icq import write_icq
from spcwarp.io.mesh import write_mesh

RHO = 1900.0


@pytest.fixture
def icq_km(tmp_path):
    shape = ShapeModel.ellipsoid(8, 0.3, 0.2, 0.15, unit="km")
    path = tmp_path / "body.icq"
    write_icq(shape, path)
    return path, shape


def _points_file(tmp_path, text, name="pts.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_field_json_matches_reference_in_input_order(tmp_path, icq_km, capsys):
    path, shape = icq_km
    pts_km = np.array([[1.0, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.0, -2.0]])
    # columns in another order, an extra column, a comment line
    text = "id,z,y,x\n# a comment\n" + "".join(f"p{k},{p[2]},{p[1]},{p[0]}\n" for k, p in enumerate(pts_km))
    pf = _points_file(tmp_path, text)
    rc = main(["gravity", "field", str(path), "--density", str(RHO), "--points", str(pf), "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["G"] == G and out["potential_unit"] == "J/kg" and out["acceleration_unit"] == "m/s^2"
    assert out["points_unit"] == "km"
    np.testing.assert_allclose(out["points"], pts_km)
    ref = gravity_field_reference(shape, pts_km * 1000.0, density=RHO)
    np.testing.assert_allclose(out["potential"], ref.potential, rtol=2e-6)
    np.testing.assert_allclose(out["acceleration"], ref.acceleration, rtol=2e-5, atol=1e-12)
    U = np.array(out["potential"])
    g = np.array(out["acceleration"])
    assert np.all(U < 0)
    # far points: acceleration points towards the body
    assert g[0, 0] < 0 and g[2, 2] > 0


def test_field_text_output_and_unit_m(tmp_path, capsys):
    shape = ShapeModel.ellipsoid(6, 300.0, 200.0, 150.0, unit="m")
    path = tmp_path / "body_m.icq"
    write_icq(shape, path)
    pf = _points_file(tmp_path, "x,y,z\n1000,0,0\n")
    rc = main(["gravity", "field", str(path), "--density", str(RHO), "--points", str(pf), "--unit", "m"])
    assert rc == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if not ln.startswith("#")]
    assert len(lines) == 1
    vals = [float(v) for v in lines[0].split()]
    ref = gravity_field_reference(shape, np.array([[1000.0, 0, 0]]), density=RHO)
    np.testing.assert_allclose(vals[3], ref.potential[0], rtol=1e-6)


def test_field_of_triangle_mesh_is_exact_polyhedron(tmp_path, icq_km, capsys):
    _, shape = icq_km
    mesh_path = tmp_path / "body.obj"
    write_mesh(shape, mesh_path)
    pf = _points_file(tmp_path, "x,y,z\n0.5,0.1,0.0\n")
    rc = main(["gravity", "field", str(mesh_path), "--density", str(RHO), "--points", str(pf), "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    verts, _ = shape.distinct_vertices()
    P = polyhedron_field(verts * 1000.0, shape.triangles(), np.array([[500.0, 100.0, 0.0]]), density=RHO)
    np.testing.assert_allclose(out["potential"], P.potential, rtol=1e-6)
    assert "polyhedron" in out["method"]


def test_surface_writes_maps_and_numbers(tmp_path, icq_km, capsys):
    path, shape = icq_km
    out_dir = tmp_path / "surf"
    rc = main(
        [
            "gravity",
            "surface",
            str(path),
            "--density",
            str(RHO),
            "--spin-period",
            "12.1",
            "--out",
            str(out_dir),
        ]
    )
    assert rc == 0
    names = sorted(p.name for p in out_dir.iterdir())
    assert names == ["potential.png", "slope.png", "summary.json", "vertices.csv"]
    for png in ("potential.png", "slope.png"):
        assert (out_dir / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out_dir / "summary.json").read_text())
    table = np.loadtxt(out_dir / "vertices.csv", delimiter=",", skiprows=1)
    assert table.shape == (shape.n_vertices, 11)
    assert summary["vertices"] == shape.n_vertices
    np.testing.assert_allclose(summary["slope_deg"]["max"], table[:, 10].max(), rtol=1e-9)
    np.testing.assert_allclose(summary["potential_J_per_kg"]["mean"], table[:, 5].mean(), rtol=1e-8)
    assert summary["spin_rad_per_s"][2] == pytest.approx(2 * np.pi / (12.1 * 3600))
    # positions in the shape's unit (km); potential negative; the rotational term -|w x R|^2/2 lowers it
    verts, _ = shape.distinct_vertices()
    np.testing.assert_allclose(table[:, :3], verts, atol=1e-9)
    assert np.all(table[:, 5] < 0) and np.all(table[:, 5] <= table[:, 6])


@pytest.mark.parametrize(
    "text, message",
    [
        ("a,b,c\n1,2,3\n", "pts.csv:1: header must name columns x, y, z"),
        ("x,y,z\n1,2,3\n4,five,6\n", "pts.csv:3: x, y, z must be numbers"),
        ("x,y,z\n1,2\n", "pts.csv:2: expected at least 3 columns"),
        ("x,y,z\n", "no points"),
        ("", "empty file"),
    ],
)
def test_field_bad_points_file(tmp_path, icq_km, capsys, text, message):
    path, _ = icq_km
    pf = _points_file(tmp_path, text)
    rc = main(["gravity", "field", str(path), "--density", str(RHO), "--points", str(pf)])
    assert rc == 2
    err = capsys.readouterr()
    assert message in err.err and err.out == ""
    assert len(err.err.strip().splitlines()) == 1


def test_bad_density_missing_files_and_no_partial_output(tmp_path, icq_km, capsys):
    path, _ = icq_km
    pf = _points_file(tmp_path, "x,y,z\n1,0,0\n")
    for rho in ("0", "-5", "nan"):
        assert main(["gravity", "field", str(path), "--density", rho, "--points", str(pf)]) == 2
        assert "--density must be a positive" in capsys.readouterr().err
    assert (
        main(["gravity", "field", str(tmp_path / "none.icq"), "--density", "2000", "--points", str(pf)]) == 2
    )
    assert "none.icq: no such file" in capsys.readouterr().err
    assert (
        main(["gravity", "field", str(path), "--density", "2000", "--points", str(tmp_path / "no.csv")]) == 2
    )
    assert "no.csv: no such file" in capsys.readouterr().err
    out_dir = tmp_path / "surf"
    args = ["gravity", "surface", str(path), "--density", "2000", "--out", str(out_dir)]
    assert main(args + ["--spin-period", "-1"]) == 2
    assert "--spin-period must be a positive" in capsys.readouterr().err
    assert main(args + ["--spin-period", "5", "--spin-axis", "0,0"]) == 2
    assert "--spin-axis" in capsys.readouterr().err
    assert (
        main(
            ["gravity", "surface", str(path), "--density", "-1", "--spin-period", "5", "--out", str(out_dir)]
        )
        == 2
    )
    assert not out_dir.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".surf")]
    mesh_path = tmp_path / "body.obj"
    write_mesh(ShapeModel.ellipsoid(4, 0.3, 0.2, 0.15, unit="km"), mesh_path)
    assert (
        main(
            [
                "gravity",
                "surface",
                str(mesh_path),
                "--density",
                "2000",
                "--spin-period",
                "5",
                "--out",
                str(out_dir),
            ]
        )
        == 2
    )
    assert "needs an ICQ model" in capsys.readouterr().err
    bad = tmp_path / "bad.icq"
    bad.write_text("3\n1 2 3\n")
    assert (
        main(
            ["gravity", "surface", str(bad), "--density", "2000", "--spin-period", "5", "--out", str(out_dir)]
        )
        == 2
    )
    assert "bad.icq" in capsys.readouterr().err
    assert not out_dir.exists()
