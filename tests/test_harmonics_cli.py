"""``spcwarp gravity harmonics`` and ``spcwarp gravity bouguer`` through ``spcwarp.cli.main.main``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from spcwarp.cli import main as cli_main
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.gravity import harmonics as h
from spcwarp.gravity.polyhedron import G
from spcwarp.io.icq import read_icq, write_icq
from spcwarp.io.shadr import read_shadr


@pytest.fixture
def run(capsys):
    """Run the CLI; returns (exit code, stdout, stderr)."""

    def _run(*argv):
        rc = cli_main.main([str(a) for a in argv])
        out, err = capsys.readouterr()
        return rc, out, err

    return _run


@pytest.fixture
def icq_file(tmp_path):
    """An off-centre ellipsoid ICQ file (q = 8) in km."""
    shape = ShapeModel.ellipsoid(8, 0.6, 0.4, 0.3, unit="km")
    shape = ShapeModel(shape.vectors + np.array([0.02, 0.01, -0.015]), "km")
    path = tmp_path / "body.icq"
    write_icq(shape, path)
    return path


def test_harmonics_json(run, icq_file, tmp_path):
    rc, out, err = run("gravity", "harmonics", icq_file, "--degree", 6, "--ref-radius", 0.7, "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["degree"] == 6 and d["ref_radius"] == 0.7 and d["unit"] == "km" and "GM" not in d
    assert [len(row) for row in d["C"]] == list(range(1, 8)) and len(d["S"]) == 7
    model = read_icq(icq_file, unit="km")
    c, s = h.mesh_coefficients(model, 6, ref_radius=0.7, device="cpu")
    np.testing.assert_allclose(np.array(d["C"][4]), c[4, :5], rtol=0, atol=1e-16)
    np.testing.assert_allclose(np.array(d["S"][6]), s[6, :7], rtol=0, atol=1e-16)
    np.testing.assert_allclose(d["center_of_mass"], [0.02, 0.01, -0.015], atol=2e-4)
    # with a density: GM in SI, and a SHADR table that reads back the same coefficients
    tab = tmp_path / "model.tab"
    rc, out, err = run(
        "gravity", "harmonics", icq_file, "--degree", 6, "--ref-radius", 0.7, "--density", 2000, "--json",
        "--out", tab,
    )  # fmt: skip
    assert rc == 0, err
    d = json.loads(out)
    assert d["GM"] == pytest.approx(G * 2000 * d["volume"] * 1e9, rel=1e-15)
    f = read_shadr(tab)
    assert f.ref_radius == pytest.approx(700.0) and f.gm == pytest.approx(d["GM"], rel=1e-15)
    np.testing.assert_allclose(f.C, c, rtol=0, atol=1e-17)


def test_harmonics_text_and_mesh_input(run, shared_data):
    obj = shared_data / "itokawa" / "sbgat_itokawa_8.obj"
    rc, out, err = run("gravity", "harmonics", obj, "--degree", 4, "--ref-radius", 0.3)
    assert rc == 0, err
    assert "degree 4, reference radius 0.3 km" in out
    rows = [ln.split() for ln in out.splitlines() if ln.strip()[:1].isdigit()]
    assert (
        len(rows) == 15 and rows[0][:2] == ["0", "0"] and float(rows[0][2]) == pytest.approx(1.0, abs=1e-14)
    )


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--degree", 19, "--ref-radius", 0.7], "too high"),  # 386 vertices: at most 18
        (["--degree", 4, "--ref-radius", 0], "--ref-radius must be a positive number"),
        (["--degree", 4, "--ref-radius", 0.7, "--out", "x.tab"], "give --density"),
        (["--degree", -1, "--ref-radius", 0.7], "--degree: must be an integer in [0, 200], got -1"),
    ],
)
def test_harmonics_bad_input(run, icq_file, extra, match):
    rc, out, err = run("gravity", "harmonics", icq_file, *extra)
    assert rc == 2 and out == ""
    assert err.startswith("spcwarp: error: ") and match in err and err.count("\n") == 1


def test_bouguer(run, icq_file, tmp_path):
    tab = tmp_path / "measured.tab"
    # a "measured" field: the same body at twice the density, so the anomaly is the model's own gravity
    rc, _, err = run(
        "gravity", "harmonics", icq_file, "--degree", 6, "--ref-radius", 0.7, "--density", 4000, "--out", tab
    )
    assert rc == 0, err
    out_dir = tmp_path / "map"
    rc, out, err = run(
        "gravity", "bouguer", icq_file, "--density", 2000, "--field", tab, "--radius", 1.0,
        "--out", out_dir, "--step", 10, "--json",
    )  # fmt: skip
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["degree"] == 6 and summary["n_lon"] == 36 and summary["n_lat"] == 18
    assert summary == json.loads((out_dir / "summary.json").read_text())
    rows = np.loadtxt(out_dir / "anomaly.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(rows[:, 4], rows[:, 3], rtol=1e-9)  # anomaly = model (CSV: 10 digits)
    assert rows[:, 3].min() > 0
    assert (out_dir / "anomaly.png").read_bytes()[:4] == b"\x89PNG"
    assert summary["anomaly_min_mgal"] == pytest.approx(rows[:, 4].min(), rel=1e-8)
    # inside the Brillouin sphere, a broken table, a missing one: one-line errors, no output left
    bad = tmp_path / "bad.tab"
    bad.write_text("0.7, 3.9e-8, 0.0, 2, 2, 1\n2, 0, 1e-3, x\n")  # GM plausible for the shape
    for extra, match in (
        (["--field", tab, "--radius", 0.5], "inside the shape's Brillouin sphere"),
        (["--field", bad, "--radius", 1.0], f"{bad}:2: row: not a number"),
        (["--field", tmp_path / "none.tab", "--radius", 1.0], "no such file"),
        (["--field", tab, "--radius", 1.0, "--degree", 7], "exceeds the table's degree"),
    ):
        rc, out, err = run(
            "gravity", "bouguer", icq_file, "--density", 2000, "--out", tmp_path / "m2", *extra
        )
        assert rc == 2 and match in err and err.count("\n") == 1, err
        assert not (tmp_path / "m2").exists()
