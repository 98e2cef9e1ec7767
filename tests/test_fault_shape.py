"""Faults of ``spcwarp shape info`` / ``shape convert``: bad files, extreme options, unsafe outputs.

Every failing case asserts: exit status 2, exactly one stderr line naming the problem, no traceback,
the inputs unchanged (hashed) and no spcwarp temporary left anywhere under the test folder.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import math
import os
import shutil
import signal
from pathlib import Path

import numpy as np
import pytest
import trimesh
from faults import STRICT, digest, no_strays, one_error, run
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spcwarp.core.atomic import OutputLock
from spcwarp.core.errors import Interrupted
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.io.icq import read_icq, write_icq
from spcwarp.io.mesh import read_mesh
from spcwarp.shape.icq import MAX_Q

DATA = Path(__file__).parent / "data"
ITOKAWA8 = DATA / "itokawa_q8_sbgat.obj"
CUBE = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cube_q8_m.icq"


# -- helpers ---------------------------------------------------------------------------------------


@pytest.fixture
def icq(tmp_path) -> Path:
    """An ICQ model in metres (the shared cube model when present, else an ellipsoid)."""
    dst = tmp_path / "in" / "cube.icq"
    dst.parent.mkdir()
    if CUBE.is_file():
        shutil.copy(CUBE, dst)
    else:
        write_icq(ShapeModel.ellipsoid(8, 300.0, 200.0, 150.0, unit="m"), dst)
    return dst


def _obj_with_latin1_comment(path: Path) -> Path:
    """ITOKAWA8 with a comment holding one 0xff byte (not UTF-8)."""
    path.write_bytes(b"# exported by caf\xe9 tool \xff\n" + ITOKAWA8.read_bytes())
    return path


# -- 4. comment encodings ----------------------------------------------------------------------------
def test_obj_with_non_utf8_comment_is_read(tmp_path, capsys):
    obj = _obj_with_latin1_comment(tmp_path / "ito.obj")
    before = digest(obj)
    ref = read_mesh(ITOKAWA8)
    mesh = read_mesh(obj)
    np.testing.assert_array_equal(mesh.vertices, ref.vertices)
    np.testing.assert_array_equal(mesh.faces, ref.faces)
    rc, out, err = run(capsys, "shape", "info", obj, "--json")
    assert rc == 0, err
    assert json.loads(out, **STRICT)["vertices"] == len(ref.vertices)
    rc, out, err = run(capsys, "shape", "convert", obj, tmp_path / "ito.icq")
    assert rc == 0, err
    assert read_icq(tmp_path / "ito.icq", unit="km").q == 8
    assert digest(obj) == before
    no_strays(tmp_path)


@pytest.mark.parametrize("encoding", ["ascii", "binary"])
def test_ply_with_non_utf8_header_comment_is_read(tmp_path, encoding):
    ref = trimesh.creation.icosphere(subdivisions=1)
    data = ref.export(file_type="ply", encoding=encoding)
    cut = data.index(b"element")
    path = tmp_path / "s.ply"
    path.write_bytes(data[:cut] + b"comment made by caf\xe9 \xff\n" + data[cut:])
    mesh = read_mesh(path)
    np.testing.assert_allclose(mesh.vertices, ref.vertices)
    assert len(mesh.faces) == len(ref.faces)


def test_stl_and_off_with_non_utf8_text_are_read(tmp_path):
    ref = trimesh.creation.icosphere(subdivisions=1)
    binary = bytearray(ref.export(file_type="stl"))
    binary[3] = 0xFF  # inside the 80-byte header
    (tmp_path / "b.stl").write_bytes(bytes(binary))
    ascii_stl = ref.export(file_type="stl_ascii").encode()
    (tmp_path / "a.stl").write_bytes(ascii_stl.replace(b"solid", b"solid caf\xe9", 1))
    off = ref.export(file_type="off").encode()
    (tmp_path / "o.off").write_bytes(off.replace(b"\n", b"\n# caf\xe9\n", 1))
    for name in ("b.stl", "a.stl", "o.off"):
        assert len(read_mesh(tmp_path / name).faces) == len(ref.faces), name


# -- bad input files --------------------------------------------------------------------------------
def _bad_files(d: Path) -> dict[str, tuple[Path, str]]:
    d.mkdir(exist_ok=True)
    cases = {}

    def put(name, data, needle):
        p = d / name
        p.write_bytes(data if isinstance(data, bytes) else data.encode())
        cases[name] = (p, needle)

    good = ShapeModel.ellipsoid(2, 3.0, 2.0, 1.0)
    write_icq(good, d / "good.icq")
    lines = (d / "good.icq").read_text().splitlines()
    put("empty.icq", b"", "empty first line")
    put("truncated.icq", "\n".join(lines[:10]) + "\n", "truncated")
    put("binary.icq", bytes(range(256)) * 4, "binary.icq")
    put("nan.icq", "\n".join([lines[0], "nan 0 0", *lines[2:]]) + "\n", "NaN or infinite")
    put("inf.icq", "\n".join([lines[0], "1 inf 0", *lines[2:]]) + "\n", "NaN or infinite")
    put("word.icq", "\n".join(["two", *lines[1:]]) + "\n", "q must be a positive integer")
    put("float_q.icq", "\n".join(["2.5", *lines[1:]]) + "\n", "q must be a positive integer")
    put("empty.obj", b"", "empty.obj")
    put("binary.obj", b"\x00\xff\xfe" * 300, "binary.obj")
    put("nan.obj", "v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n", "NaN or infinite")
    put("words.obj", "v a b c\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "words.obj")
    put("truncated.ply", b"ply\nformat ascii 1.0\nelement vertex 8\n", "truncated.ply")
    return cases


def test_bad_input_files_are_one_line_errors(tmp_path, capsys):
    cases = _bad_files(tmp_path / "bad")
    before = digest(tmp_path / "bad")
    for name, (path, needle) in cases.items():
        for argv in (["shape", "info", path], ["shape", "convert", path, tmp_path / "out.obj"]):
            rc, out, err = run(capsys, *argv)
            one_error(rc, err, path.name, needle)
            assert out == "", (name, out)
            assert not (tmp_path / "out.obj").exists(), name
    assert digest(tmp_path / "bad") == before
    no_strays(tmp_path)


def test_missing_input_and_folder_input(tmp_path, capsys):
    for path in (tmp_path / "none.icq", tmp_path):
        rc, _, err = run(capsys, "shape", "convert", path, tmp_path / "o.icq")
        one_error(rc, err, str(path))
    assert not (tmp_path / "o.icq").exists()
    no_strays(tmp_path)


# -- 7. extreme options ----------------------------------------------------------------------------------
def test_q_huge_is_refused_at_once(icq, tmp_path, capsys):
    before = digest(icq)
    rc, _, err = run(capsys, "shape", "convert", icq, tmp_path / "o.icq", "--q", 100000, "--unit", "m")
    one_error(rc, err, "--q", f"[1, {MAX_Q}]", "100000")
    assert digest(icq) == before and not (tmp_path / "o.icq").exists()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    q=st.one_of(
        st.integers(max_value=0),
        st.integers(min_value=MAX_Q + 1),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.sampled_from(["", "abc", "1e3", "8.5", "nan", "-inf", "0x10"]),
    )
)
def test_q_out_of_range_hypothesis(tmp_path, capsys, q):
    out = tmp_path / "o.icq"
    rc, _, err = run(capsys, "shape", "convert", ITOKAWA8, out, "--q", str(q))
    one_error(rc, err, "--q")
    assert not out.exists()


def test_q_bound_is_enforced_by_the_library():
    from spcwarp.shape.icq import import_mesh

    sphere = trimesh.creation.icosphere(subdivisions=1)
    with pytest.raises(ValueError, match=f"at most {MAX_Q}"):
        import_mesh(sphere, MAX_Q + 1, unit="m", device="cpu")


# -- 1. output paths ------------------------------------------------------------------------------------
def test_convert_refuses_its_own_input(icq, capsys):
    before = digest(icq)
    for out in (icq, icq.parent / ".." / icq.parent.name / icq.name):
        rc, _, err = run(capsys, "shape", "convert", icq, out, "--unit", "m", "--overwrite")
        one_error(rc, err, "is also an input")
    assert digest(icq) == before
    no_strays(icq.parent)


def test_convert_existing_output_needs_overwrite(icq, tmp_path, capsys):
    out = tmp_path / "o.obj"
    out.write_text("precious\n")
    before = digest(icq, out)
    rc, _, err = run(capsys, "shape", "convert", icq, out, "--unit", "m")
    one_error(rc, err, str(out), "--overwrite")
    assert digest(icq, out) == before
    rc, stdout, err = run(capsys, "shape", "convert", icq, out, "--unit", "m", "--overwrite")
    assert rc == 0 and err == "" and f"wrote {out}" in stdout
    assert len(read_mesh(out).faces) == 768
    no_strays(tmp_path)


def test_convert_bad_output_paths(icq, tmp_path, capsys, monkeypatch):
    before = digest(icq)
    (tmp_path / "file").write_text("x")
    target = tmp_path / "target.obj"
    target.write_text("kept")
    (tmp_path / "link.obj").symlink_to(target)
    (tmp_path / "dangling.icq").symlink_to(tmp_path / "nowhere.icq")
    (tmp_path / "folder.obj").mkdir()
    monkeypatch.chdir(tmp_path)
    cases = [
        ("", "empty output path"),
        (".", "is a folder"),
        (tmp_path, "is a folder"),
        (icq.parent, "is a folder"),
        ("folder.obj", "is a folder"),
        ("link.obj", "symbolic link"),
        ("dangling.icq", "symbolic link"),
        ("file/o.icq", "not a folder"),
        ("file/deeper/o.icq", "not a folder"),
    ]
    for out, needle in cases:
        rc, _, err = run(capsys, "shape", "convert", icq, out, "--unit", "m", "--overwrite")
        one_error(rc, err, needle)
    assert target.read_text() == "kept" and (tmp_path / "file").read_text() == "x"
    assert digest(icq) == before
    no_strays(tmp_path)


def test_second_run_on_a_locked_output_is_refused(icq, tmp_path, capsys):
    out = tmp_path / "o.icq"
    with OutputLock(out):
        rc, _, err = run(capsys, "shape", "convert", icq, out, "--unit", "m")
        one_error(rc, err, "another spcwarp process is writing")
    assert not out.exists()
    no_strays(tmp_path)


# -- 8. messages name the user's path; interruptions leave nothing ------------------------------------------
def test_write_error_names_the_output_not_the_temporary(icq, tmp_path, capsys, monkeypatch):
    import spcwarp.cli.shape as cli_shape

    def full_disk(model, path):
        Path(path).write_text("partial")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(cli_shape, "write_icq", full_disk)
    out = tmp_path / "o.icq"
    rc, _, err = run(capsys, "shape", "convert", icq, out, "--unit", "m")
    one_error(rc, err, f"{out}: {os.strerror(errno.ENOSPC)}")
    assert not out.exists()
    no_strays(tmp_path)


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupt_during_import_leaves_no_output(tmp_path, capsys, monkeypatch, sig, code):
    import spcwarp.cli.shape as cli_shape

    def interrupted(*a, **k):
        raise Interrupted(sig)

    monkeypatch.setattr(cli_shape, "import_mesh", interrupted)
    out = tmp_path / "o.icq"
    rc, _, err = run(capsys, "shape", "convert", ITOKAWA8, out, "--q", 4, "--resample")
    assert rc == code and err.strip().splitlines() == [f"spcwarp: interrupted ({sig.name})"]
    assert not out.exists()
    no_strays(tmp_path)


# -- 5. --json never prints NaN ------------------------------------------------------------------------------------
def test_info_json_with_non_finite_properties_is_strict_json(capsys, monkeypatch):
    import spcwarp.cli.shape as cli_shape

    real = cli_shape.mesh_properties

    def nan_properties(*a, **k):
        p = real(*a, **k)
        return dataclasses.replace(p, volume=math.nan, center_of_mass=np.array([np.inf, 0.0, -np.inf]))

    monkeypatch.setattr(cli_shape, "mesh_properties", nan_properties)
    rc, out, err = run(capsys, "shape", "info", ITOKAWA8, "--json")
    assert rc == 0, err
    d = json.loads(out, **STRICT)
    assert d["volume"] is None and d["center_of_mass"] == [None, 0.0, None]
    assert {"volume", "center_of_mass[0]", "center_of_mass[2]"} <= set(d["nonfinite"])
