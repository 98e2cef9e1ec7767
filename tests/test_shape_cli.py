"""``spcwarp shape info`` and ``spcwarp shape convert`` through ``spcwarp.cli.main.main``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from spcwarp.cli.main import main
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.io.icq import read_icq, write_icq
from spcwarp.io.mesh import read_mesh
from spcwarp.shape.properties import mesh_properties
from spcwarp.shape.reference import properties_reference

DATA = Path(__file__).parent / "data"
ITOKAWA8 = DATA / "itokawa_q8_sbgat.obj"


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_info_icq_json(tmp_path, capsys):
    m = ShapeModel.ellipsoid(6, 0.3, 0.2, 0.15, unit="km")
    p = tmp_path / "e.icq"
    write_icq(m, p)
    out = _json(capsys, ["shape", "info", str(p), "--json", "--device", "cpu"])
    ref = properties_reference(m)
    assert out["q"] == 6 and out["vertices"] == 218 and out["facets"] == 216 and out["triangles"] == 432
    assert out["unit"] == "km"
    assert out["volume"] == pytest.approx(ref.volume, rel=1e-12)
    assert out["area"] == pytest.approx(ref.area, rel=1e-12)
    np.testing.assert_allclose(out["center_of_mass"], ref.center_of_mass, atol=1e-15)
    np.testing.assert_allclose(out["principal_moments_per_mass"], ref.principal_moments_per_mass, rtol=1e-12)
    assert out["principal_moments_per_mass"] == sorted(out["principal_moments_per_mass"])
    assert out["seam_mismatches"] == 0


def test_info_unit_is_the_files_unit(tmp_path, capsys):
    p = tmp_path / "e.icq"
    write_icq(ShapeModel.ellipsoid(4, 300.0, 200.0, 150.0, unit="m"), p)
    km = _json(capsys, ["shape", "info", str(p), "--json", "--device", "cpu"])
    m = _json(capsys, ["shape", "info", str(p), "--json", "--unit", "m", "--device", "cpu"])
    assert km["unit"] == "km" and m["unit"] == "m"
    assert km["volume"] == pytest.approx(m["volume"])  # same numbers, stated unit differs (no rescaling)


def test_info_mesh_text_and_json(capsys):
    out = _json(capsys, ["shape", "info", str(ITOKAWA8), "--json"])
    assert out["q"] is None and out["vertices"] == 386 and out["triangles"] == 768 and out["facets"] == 768
    assert out["volume"] == pytest.approx(0.01728868, rel=1e-6)
    assert out["area"] == pytest.approx(0.3858808, rel=1e-6)
    np.testing.assert_allclose(
        out["principal_moments_per_mass"], [0.00620337, 0.0204461, 0.0215356], rtol=1e-5
    )
    assert main(["shape", "info", str(ITOKAWA8)]) == 0
    text = capsys.readouterr().out
    assert "triangle mesh" in text and "volume" in text and "km^3" in text and "0.01728868" in text


def test_convert_recovers_icq_mesh_exactly(tmp_path, capsys):
    icq = tmp_path / "ito.icq"
    assert main(["shape", "convert", str(ITOKAWA8), str(icq)]) == 0
    assert "recovered exactly" in capsys.readouterr().out
    m = read_icq(icq, unit="km")
    mesh = read_mesh(ITOKAWA8)
    assert m.q == 8
    verts, _ = m.distinct_vertices()
    np.testing.assert_allclose(
        np.unique(verts, axis=0), np.unique(np.asarray(mesh.vertices), axis=0), atol=1e-15
    )
    ref = mesh_properties(mesh.vertices, mesh.faces)
    # the file splits cells along the other diagonal: the quad-vs-triangle difference only
    assert properties_reference(m).volume == pytest.approx(ref.volume, rel=3e-3)


def test_convert_mesh_to_icq_and_back(tmp_path, capsys):
    icq = tmp_path / "ito.icq"
    assert (
        main(["shape", "convert", str(ITOKAWA8), str(icq), "--q", "8", "--resample", "--device", "cpu"]) == 0
    )
    out = capsys.readouterr().out
    assert "ICQ q = 8" in out and "recovered" not in out
    m = read_icq(icq, unit="km")
    assert m.q == 8
    obj = tmp_path / "ito.obj"
    assert main(["shape", "convert", str(icq), str(obj)]) == 0
    mesh = read_mesh(obj)
    assert len(mesh.vertices) == 386 and len(mesh.faces) == 768
    back = mesh_properties(mesh.vertices, mesh.faces)
    ref = properties_reference(m)
    assert back.volume == pytest.approx(ref.volume, rel=1e-6)
    ply = tmp_path / "ito_m.ply"
    assert main(["shape", "convert", str(icq), str(ply), "--out-unit", "m"]) == 0
    assert mesh_properties(read_mesh(ply).vertices, read_mesh(ply).faces).volume == pytest.approx(
        ref.volume * 1e9, rel=1e-6
    )


def test_convert_icq_resample(tmp_path, capsys):
    src = tmp_path / "e.icq"
    write_icq(ShapeModel.ellipsoid(4, 3.0, 2.0, 1.0), src)
    dst = tmp_path / "e16.icq"
    assert main(["shape", "convert", str(src), str(dst), "--q", "16", "--device", "cpu"]) == 0
    m = read_icq(dst, unit="km")
    assert m.q == 16
    # the resampled points lie on the q = 4 polyhedron, inside the ellipsoid
    v = m.vectors.reshape(-1, 3)
    assert np.all((v[:, 0] / 3) ** 2 + (v[:, 1] / 2) ** 2 + v[:, 2] ** 2 <= 1 + 1e-5)


@pytest.mark.parametrize(
    "argv_tail, match",
    [
        (["info", "{missing}"], "no such file"),
        (["info", "{bad}"], "truncated"),
        (["info", "{bad_obj}"], "bad.obj: no triangles found"),
        (["info", "{open_obj}"], "not closed"),
        (["convert", "{sphere}", "{out_icq}"], "give --q to resample"),
        (["convert", "{obj}", "{out_icq}", "--q", "0"], "--q: must be an integer in [1, 1024], got 0"),
    ],
)
def test_errors_exit_nonzero_with_one_line(tmp_path, capsys, argv_tail, match):
    bad = tmp_path / "bad.icq"
    bad.write_text("4\n1 2 3\n")
    bad_obj = tmp_path / "bad.obj"
    bad_obj.write_text("nothing here\n")
    open_obj = tmp_path / "open.obj"
    open_obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\n")
    sphere = tmp_path / "sphere.obj"
    trimesh.creation.icosphere(subdivisions=2).export(sphere)
    names = {
        "missing": tmp_path / "none.icq",
        "bad": bad,
        "bad_obj": bad_obj,
        "open_obj": open_obj,
        "obj": ITOKAWA8,
        "sphere": sphere,
        "out_icq": tmp_path / "o.icq",
    }
    argv = ["shape"] + [a.format(**names) for a in argv_tail]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("spcwarp: error:") and match in err[0]
    assert not (tmp_path / "o.icq").exists()


def test_seam_warning_on_stderr(tmp_path, capsys):
    m = ShapeModel.ellipsoid(3, 1.0, 1.0, 1.0)
    v = m.vectors.copy()
    v[1, 0, 0] *= 1.05  # a duplicated seam vector of face 2 torn away from face 1
    p = tmp_path / "torn.icq"
    write_icq(ShapeModel(v, "km"), p)
    assert main(["shape", "info", str(p), "--json", "--device", "cpu"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["seam_mismatches"] == 1
    assert "disagree" in cap.err and cap.err.startswith("spcwarp: warning:")
