"""Faults of ``spcwarp gravity field / surface / harmonics / bouguer``: bad files, truncated SHADR tables,
extreme options, unsafe outputs, non-finite numbers in ``--json``.

Every failing case asserts: exit status 2, exactly one stderr line naming the problem, no traceback,
the inputs unchanged (hashed) and no spcwarp temporary left anywhere under the test folder.
"""

from __future__ import annotations

import errno
import json
import math
import os
import types
import warnings
from pathlib import Path

import numpy as np
import pytest
from faults import STRICT, digest, no_strays, one_error, run
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spcwarp.cli.main import main
from spcwarp.core.atomic import OutputLock
from spcwarp.core.errors import InputFileError
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.gravity import harmonics as h
from spcwarp.gravity.cells import GravitySettings
from spcwarp.io.icq import write_icq
from spcwarp.io.shadr import TruncatedTableWarning, read_shadr, write_shadr

RHO = "2000"
FAST = {"suppress_health_check": [HealthCheck.function_scoped_fixture], "deadline": None, "max_examples": 25}


# -- helpers ---------------------------------------------------------------------------------------


@pytest.fixture
def body(tmp_path):
    """An off-centre ellipsoid ICQ file (q = 4, 98 vertices: degree <= 8), km, in its own folder."""
    d = tmp_path / "in"
    d.mkdir()
    shape = ShapeModel.ellipsoid(4, 0.6, 0.4, 0.3, unit="km")
    shape = ShapeModel(shape.vectors + np.array([0.02, 0.01, -0.015]), "km")
    path = d / "body.icq"
    write_icq(shape, path)
    pts = d / "pts.csv"
    pts.write_text("x,y,z\n2,0,0\n0,0,-3\n")
    return types.SimpleNamespace(dir=d, icq=path, shape=shape, points=pts)


@pytest.fixture
def table(body):
    """A degree-6 SHADR table of the same body at twice the density, beside it."""
    field = h.homogeneous_field(body.shape, 6, ref_radius=0.7, density=4000.0, device="cpu")
    path = body.dir / "measured.tab"
    write_shadr(path, field)
    return path


# -- 3. truncated SHADR tables -------------------------------------------------------------------------
def _truncate(src: Path, dst: Path, drop: int) -> Path:
    lines = src.read_text().splitlines()
    dst.write_text("\n".join(lines[:-drop]) + "\n")
    return dst


def test_read_shadr_refuses_a_truncated_table(table, tmp_path):
    cut = _truncate(table, tmp_path / "cut.tab", drop=5)  # the last 5 rows of degree 6
    with pytest.raises(
        InputFileError, match=r"truncated table: 5 of the 25 .* missing: \(6, 2\), \(6, 3\)"
    ) as e:
        read_shadr(cut)
    assert str(e.value).startswith(f"{cut}: ") and "allow_truncated" in str(e.value)
    with pytest.warns(TruncatedTableWarning, match="5 of the 25"):
        f = read_shadr(cut, allow_truncated=True)
    full = read_shadr(table)
    assert f.degree == 6
    np.testing.assert_array_equal(f.C[6, 2:], 0.0)
    np.testing.assert_array_equal(f.C[:6], full.C[:6])
    # degrees 0 and 1 may be left out (as published tables do); that is not truncation
    lines = table.read_text().splitlines()
    no_low = tmp_path / "no_low.tab"
    no_low.write_text("\n".join([lines[0], *lines[4:]]) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = read_shadr(no_low)
    assert g.C[0, 0] == 1.0 and g.C[1, 0] == 0.0
    # a header that promises degree 6 with no rows at all
    bare = tmp_path / "bare.tab"
    bare.write_text(lines[0] + "\n")
    with pytest.raises(InputFileError, match="25 of the 25"):
        read_shadr(bare)


def test_bouguer_truncated_field_needs_allow_truncated(body, table, tmp_path, capsys):
    cut = _truncate(table, body.dir / "cut.tab", drop=3)
    before = digest(body.dir)
    out = tmp_path / "map"
    argv = ["gravity", "bouguer", body.icq, "--density", RHO, "--field", cut, "--radius", 1.0]
    argv += ["--out", out, "--step", 30]
    rc, stdout, err = run(capsys, *argv)
    one_error(rc, err, str(cut), "truncated table", "3 of the 25", "--allow-truncated")
    assert stdout == "" and not out.exists()
    rc, stdout, err = run(capsys, *argv, "--allow-truncated", "--json")
    assert rc == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("spcwarp: warning: ") and str(cut) in lines[0]
    assert "3 of the 25" in lines[0] and "read as zero" in lines[0]
    assert json.loads(stdout, **STRICT)["degree"] == 6
    assert digest(body.dir) == before
    no_strays(tmp_path)


@pytest.mark.parametrize(
    "name, text, needle",
    [
        ("empty.tab", b"", "empty file"),
        ("binary.tab", bytes(range(256)), "not a text file"),
        ("nan.tab", b"0.7, nan, 0, 2, 2, 1\n", "non-finite"),
        ("inf.tab", b"0.7, 1.0, 0, 2, 2, 1\n2, 0, inf, 0\n", "non-finite"),
        ("words.tab", b"radius, gm, sigma, degree, order, state\n", "not a number"),
        ("short.tab", b"0.7, 1.0, 0, 2, 2, 1\n2, 0, 1e-3\n", "row has 3 fields"),
        ("huge_degree.tab", b"0.7, 1.0, 0, 1e30, 2, 1\n", "above the 2000"),
    ],
)
def test_bouguer_bad_field_files(body, tmp_path, capsys, name, text, needle):
    bad = body.dir / name
    bad.write_bytes(text)
    before = digest(body.dir)
    out = tmp_path / "map"
    rc, stdout, err = run(
        capsys,
        "gravity",
        "bouguer",
        body.icq,
        "--density",
        RHO,
        "--field",
        bad,
        "--radius",
        1.0,
        "--out",
        out,
    )
    one_error(rc, err, name, needle)
    assert stdout == "" and not out.exists()
    assert digest(body.dir) == before
    no_strays(tmp_path)


# -- bad shape and point files ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name, text, needle",
    [
        ("binary.csv", b"\xff\xfe\x00\x01" * 50, "not a text (UTF-8) CSV file"),
        ("nan.csv", b"x,y,z\n1,nan,0\n", "finite"),
        ("inf.csv", b"x,y,z\n1,0,-inf\n", "finite"),
        ("types.csv", b"x,y,z\n1,[2],0\n", "must be numbers"),
        ("empty.csv", b"", "empty file"),
    ],
)
def test_field_bad_points(body, capsys, name, text, needle):
    bad = body.dir / name
    bad.write_bytes(text)
    before = digest(body.dir)
    rc, out, err = run(capsys, "gravity", "field", body.icq, "--density", RHO, "--points", bad)
    one_error(rc, err, name, needle)
    assert out == "" and digest(body.dir) == before


@pytest.mark.parametrize("cmd", ["field", "harmonics", "surface"])
def test_bad_shape_files(body, tmp_path, capsys, cmd):
    for name, data in (("e.icq", b""), ("b.icq", bytes(range(256))), ("t.icq", b"4\n1 2 3\n")):
        bad = body.dir / name
        bad.write_bytes(data)
        extra = {
            "field": ["--density", RHO, "--points", body.points],
            "harmonics": ["--degree", 2, "--ref-radius", 1],
            "surface": ["--density", RHO, "--spin-period", 5, "--out", tmp_path / "surf"],
        }[cmd]
        rc, out, err = run(capsys, "gravity", cmd, bad, *extra)
        one_error(rc, err, name)
        assert out == ""
    assert not (tmp_path / "surf").exists()
    no_strays(tmp_path)


# -- 7. extreme options -------------------------------------------------------------------------------------
def _bad_number(lo, hi, integer=False):
    outside = st.one_of(st.floats(max_value=lo, exclude_max=True), st.floats(min_value=hi, exclude_min=True))
    if integer:
        outside = st.one_of(
            st.integers(max_value=int(lo) - 1), st.integers(min_value=int(hi) + 1), st.just("2.5")
        )
    return st.one_of(outside, st.sampled_from(["nan", "inf", "-inf", "", "x"]))


@settings(**FAST)
@given(value=_bad_number(0.01, math.pi))
def test_angle_out_of_range(body, capsys, value):
    rc, out, err = run(
        capsys, "gravity", "field", body.icq, "--density", RHO, "--points", body.points, "--angle", str(value)
    )
    one_error(rc, err, "--angle")


@settings(**FAST)
@given(value=_bad_number(0, 12, integer=True))
def test_max_depth_out_of_range(body, capsys, value):
    rc, out, err = run(
        capsys,
        "gravity",
        "field",
        body.icq,
        "--density",
        RHO,
        "--points",
        body.points,
        "--max-depth",
        str(value),
    )
    one_error(rc, err, "--max-depth")


def test_gravity_settings_declare_and_check_their_ranges(body, capsys):
    with pytest.raises(ValueError, match=r"--angle: must be a number in \[0.01, 3.14159\]"):
        GravitySettings(angle=10.0)
    with pytest.raises(ValueError, match="--max-depth"):
        GravitySettings(max_depth=2.5)
    # the CLI help states the same defaults and ranges
    with pytest.raises(SystemExit):
        main(["gravity", "field", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "valid [0.01, 3.14159] rad (default 0.3 rad)" in text and "valid [0, 12] (default 6)" in text


@settings(**FAST)
@given(
    case=st.one_of(
        st.tuples(st.just("--degree"), _bad_number(0, h.MAX_DEGREE, integer=True)),
        st.tuples(st.just("--rule"), st.one_of(st.integers(max_value=-1), st.integers(min_value=201))),
        st.tuples(st.just("--rule"), st.sampled_from(["fast", "1e9", "2.5", ""])),
    )
)
def test_harmonics_options_out_of_range(body, capsys, case):
    flag, value = case
    argv = ["gravity", "harmonics", body.icq, "--ref-radius", 0.7, "--degree", 2, flag, str(value)]
    rc, out, err = run(capsys, *argv)
    one_error(rc, err, flag)


@settings(**FAST)
@given(case=st.one_of(
    st.tuples(st.just("--step"), _bad_number(0.1, 90.0)),
    st.tuples(st.just("--degree"), _bad_number(0, h.MAX_DEGREE, integer=True)),
    st.tuples(st.just("--rule"), st.sampled_from(["-1", "1000000000"])),
))  # fmt: skip
def test_bouguer_options_out_of_range(body, tmp_path, capsys, case):
    flag, value = case
    out = tmp_path / "map"
    argv = ["gravity", "bouguer", body.icq, "--density", RHO, "--field", body.icq, "--radius", 1.0]
    rc, stdout, err = run(capsys, *argv, "--out", out, flag, str(value))
    one_error(rc, err, flag)
    assert not out.exists()


def test_rule_degree_upper_bound_is_stated(body, capsys):
    rc, _, err = run(
        capsys, "gravity", "harmonics", body.icq, "--ref-radius", 0.7, "--degree", 2, "--rule", 10**9
    )
    one_error(rc, err, "--rule", f"[0, {h.MAX_DEGREE}]", str(10**9))


# -- 1. output paths ----------------------------------------------------------------------------------------
def test_harmonics_out_refuses_the_model_and_existing_files(body, tmp_path, capsys):
    before = digest(body.dir)
    base = ["gravity", "harmonics", body.icq, "--degree", 4, "--ref-radius", 0.7, "--density", RHO]
    rc, _, err = run(capsys, *base, "--out", body.icq, "--overwrite")
    one_error(rc, err, "is also an input")
    existing = tmp_path / "f.tab"
    existing.write_text("precious\n")
    rc, _, err = run(capsys, *base, "--out", existing)
    one_error(rc, err, str(existing), "--overwrite")
    assert existing.read_text() == "precious\n"
    rc, out, err = run(capsys, *base, "--out", existing, "--overwrite")
    assert rc == 0 and err == "" and f"wrote {existing}" in out
    assert read_shadr(existing).degree == 4
    assert digest(body.dir) == before
    no_strays(tmp_path)


def test_harmonics_bad_out_paths_fail_before_the_work(body, tmp_path, capsys, monkeypatch):
    import spcwarp.cli.gravity as gh

    monkeypatch.setattr(gh, "mesh_coefficients", lambda *a, **k: pytest.fail("ran before checking --out"))
    (tmp_path / "file").write_text("x")
    (tmp_path / "link.tab").symlink_to(tmp_path / "file")
    monkeypatch.chdir(tmp_path)
    base = ["gravity", "harmonics", body.icq, "--degree", 4, "--ref-radius", 0.7, "--density", RHO]
    for out, needle in [
        ("", "empty output path"),
        (".", "is a folder"),
        (body.dir, "is a folder"),
        ("link.tab", "symbolic link"),
        ("file/f.tab", "not a folder"),
    ]:
        rc, _, err = run(capsys, *base, "--out", out, "--overwrite")
        one_error(rc, err, needle)
    with OutputLock(tmp_path / "f.tab"):
        rc, _, err = run(capsys, *base, "--out", "f.tab")
        one_error(rc, err, "another spcwarp process is writing")
    assert (tmp_path / "file").read_text() == "x"
    no_strays(tmp_path)


@pytest.mark.parametrize("cmd", ["bouguer", "surface"])
def test_folder_outputs_refuse_unsafe_folders(body, table, tmp_path, capsys, monkeypatch, cmd):
    import spcwarp.cli.gravity as gh
    import spcwarp.gravity.cells as grav

    monkeypatch.setattr(gh, "homogeneous_field", lambda *a, **k: pytest.fail("ran before checking --out"))
    monkeypatch.setattr(grav, "surface_gravity", lambda *a, **k: pytest.fail("ran before checking --out"))
    base = {
        "bouguer": ["gravity", "bouguer", body.icq, "--density", RHO, "--field", table, "--radius", 1.0],
        "surface": ["gravity", "surface", body.icq, "--density", RHO, "--spin-period", 5],
    }[cmd]
    before = digest(body.dir)
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "notes.txt").write_text("mine")
    (tmp_path / "file").write_text("x")
    (tmp_path / "link").symlink_to(theirs)
    cwd = tmp_path / "work" / "deep"
    cwd.mkdir(parents=True)
    monkeypatch.chdir(cwd)
    for out, needle in [
        (".", "working directory"),
        ("..", "working directory"),
        (cwd / "x" / "..", "working directory"),
        (body.dir, "holds the input"),
        (tmp_path, "holds the input"),
        (theirs, "is not a"),
        (tmp_path / "link", "symbolic link"),
        (tmp_path / "file", "is not a folder"),
        (tmp_path / "file" / "out", "not a folder"),
        ("", "empty output path"),
    ]:
        rc, _, err = run(capsys, *base, "--out", out, "--overwrite")
        one_error(rc, err, needle)
    with OutputLock(tmp_path / "new"):
        rc, _, err = run(capsys, *base, "--out", tmp_path / "new")
        one_error(rc, err, "another spcwarp process is writing")
    assert (theirs / "notes.txt").read_text() == "mine" and (tmp_path / "file").read_text() == "x"
    assert digest(body.dir) == before
    no_strays(tmp_path)


def test_write_error_names_the_output_not_the_temporary(body, tmp_path, capsys, monkeypatch):
    import spcwarp.cli.gravity as gh

    def full_disk(path, field):
        Path(path).write_text("partial")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(gh, "write_shadr", full_disk)
    out = tmp_path / "f.tab"
    rc, _, err = run(
        capsys,
        "gravity",
        "harmonics",
        body.icq,
        "--degree",
        2,
        "--ref-radius",
        0.7,
        "--density",
        RHO,
        "--out",
        out,
    )
    one_error(rc, err, f"{out}: {os.strerror(errno.ENOSPC)}")
    assert not out.exists()
    no_strays(tmp_path)


# -- 5. --json never prints NaN --------------------------------------------------------------------------
def test_field_json_with_non_finite_values_is_strict(body, capsys, monkeypatch):
    import spcwarp.gravity.cells as grav
    import spcwarp.gravity.polyhedron as poly

    fake = types.SimpleNamespace(
        potential=np.array([np.nan, -1.0]), acceleration=np.array([[np.inf, 0.0, 0.0], [0.0, -np.inf, 1.0]])
    )
    monkeypatch.setattr(grav, "gravity_field", lambda *a, **k: fake)
    monkeypatch.setattr(poly, "polyhedron_field", lambda *a, **k: fake)
    mesh = body.dir / "body.obj"
    from spcwarp.io.mesh import write_mesh

    write_mesh(body.shape, mesh)
    for shape in (body.icq, mesh):
        rc, out, err = run(
            capsys, "gravity", "field", shape, "--density", RHO, "--points", body.points, "--json"
        )
        assert rc == 0, err
        d = json.loads(out, **STRICT)
        assert d["potential"] == [None, -1.0] and d["acceleration"][1] == [0.0, None, 1.0]
        assert d["nonfinite"] == ["potential[0]", "acceleration[0][0]", "acceleration[1][1]"]


def test_harmonics_json_with_non_finite_values_is_strict(body, capsys, monkeypatch):
    import spcwarp.cli.gravity as gh

    monkeypatch.setattr(gh, "mesh_volume", lambda *a: math.inf)
    rc, out, err = run(capsys, "gravity", "harmonics", body.icq, "--degree", 2, "--ref-radius", 0.7, "--json")
    assert rc == 0, err
    d = json.loads(out, **STRICT)
    assert d["volume"] is None and "volume" in d["nonfinite"]
