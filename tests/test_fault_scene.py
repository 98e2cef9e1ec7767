"""Issue 8 for ``spcwarp scene``: bad values are one line naming the option, outputs are claimed first.

Every case checks the exit status, exactly one stderr line naming the option or path (no traceback),
that existing files are unchanged, and that no temporaries or lock files are left behind.
"""

from __future__ import annotations

import json
import math
import os
import signal
from pathlib import Path

import pytest
from faults import tree
from hypothesis import HealthCheck, given
from hypothesis import settings as hsettings
from hypothesis import strategies as st

from spcwarp.cli import scene as scene_cli
from spcwarp.cli.main import main
from spcwarp.core.atomic import LOCK_TAG, PARTIAL_TAG, TEMP_TAG, OutputLock
from spcwarp.core.errors import Interrupted, SpcwarpError
from spcwarp.io.images import SensorModel
from spcwarp.io.usd import read_scene
from spcwarp.scene.generate import MAX_IMAGE_PIXELS, Campaign

TERRAIN = ["--size", "20", "--resolution", "1", "--images", "3", "--image-size", "32x32"]
BODY = ["--resolution", "1", "--images", "2", "--image-size", "16x16"]


def _strays(root: Path) -> list[str]:
    return [
        str(Path(d) / n)
        for d, dirs, files in os.walk(root)
        for n in dirs + files
        if TEMP_TAG in n or PARTIAL_TAG in n or n.endswith(LOCK_TAG)
    ]


def _make(capsys, kind: str, out, *extra: str) -> tuple[int, str, list[str]]:
    capsys.readouterr()
    base = TERRAIN if kind == "terrain" else BODY
    rc = main(["scene", "make", kind, "--out", str(out), *base, *extra])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err.splitlines()


def _one_error(err: list[str], *needles: str) -> str:
    assert len(err) == 1, err
    line = err[0]
    assert line.startswith("spcwarp: error: "), line
    assert "Traceback" not in line and "internal error" not in line, line
    for n in needles:
        assert n in line, (n, line)
    return line


@pytest.fixture()
def no_generation(monkeypatch):
    """Fail the test if generation starts (the checks must come first)."""

    def boom(*a, **k):
        raise AssertionError("generation started before the options and the output were checked")

    monkeypatch.setattr(scene_cli, "make_scene", boom)


# ---------------------------------------------------------------------------------------------------
# option values


BAD = [
    ("rubble-pile", ["--size", "0"], "--size"),
    ("rubble-pile", ["--size", "-10"], "--size"),
    ("rubble-pile", ["--size", "nan"], "--size"),
    ("terrain", ["--size", "0"], "--size"),
    ("terrain", ["--size", "1e9"], "--size"),
    ("rubble-pile", ["--fill", "0"], "--fill"),
    ("rubble-pile", ["--spin-period", "0"], "--spin-period"),
    ("rubble-pile", ["--spin-period", "nan"], "--spin-period"),
    ("rubble-pile", ["--spin-period", "-10"], "--spin-period"),
    ("terrain", ["--resolution", "0"], "--resolution"),
    ("terrain", ["--resolution", "-1"], "--resolution"),
    ("terrain", ["--resolution", "1e-3"], "--resolution"),  # 20001 vertices per side
    ("rubble-pile", ["--resolution", "9"], "--resolution"),
    ("rubble-pile", ["--resolution", "nan"], "--resolution"),
    ("rubble-pile", ["--resolution", "2.5"], "--resolution"),
    ("terrain", ["--interval", "-10"], "--interval"),
    ("terrain", ["--interval", "0"], "--interval"),
    ("terrain", ["--image-size", "1e9"], "--image-size"),
    ("terrain", ["--image-size", "16384x16384"], "--image-size"),
    ("terrain", ["--image-size", "0x10"], "--image-size"),
    ("terrain", ["--images", "0"], "--images"),
    ("terrain", ["--images", "100001"], "--images"),
    ("terrain", ["--focal-length", "0"], "--focal-length"),
    ("terrain", ["--pixel-pitch", "-1e-6"], "--pixel-pitch"),
    ("terrain", ["--gsd", "0"], "--gsd"),
    ("terrain", ["--gsd", "inf"], "--gsd"),
    ("terrain", ["--range", "0"], "--range"),
    ("terrain", ["--range", "20,10"], "--range"),
    ("terrain", ["--range", "nan"], "--range"),
    ("terrain", ["--incidence", "0,95"], "--incidence"),
    ("terrain", ["--emission", "50,10"], "--emission"),
    ("terrain", ["--pole", "0,100"], "--pole"),
    ("terrain", ["--sun-azimuths", "nan"], "--sun-azimuths"),
    ("terrain", ["--bit-depth", "17"], "--bit-depth"),
    ("terrain", ["--read-noise", "-1"], "--read-noise"),
    ("terrain", ["--gain", "inf"], "--gain"),
    ("terrain", ["--electrons-per-dn", "nan"], "--electrons-per-dn"),
    ("terrain", ["--seed", "-1"], "--seed"),
    ("terrain", ["--noise-seed", str(2**60)], "--noise-seed"),
    ("terrain", ["--photometry", "hapke"], "--photometry"),
]


@pytest.mark.parametrize("kind,args,option", BAD, ids=[" ".join(a) for _, a, _ in BAD])
def test_bad_value_is_one_line_naming_the_option(tmp_path, capsys, no_generation, kind, args, option):
    out = tmp_path / "s.usda"
    rc, stdout, err = _make(capsys, kind, out, *args)
    assert rc == 2 and stdout == ""
    _one_error(err, option)
    assert not out.exists() and _strays(tmp_path) == []


def _bad_floats(lo: float, hi: float, lo_open: bool) -> st.SearchStrategy[float]:
    below = st.floats(max_value=lo, exclude_max=not lo_open, allow_nan=False)
    above = st.floats(min_value=hi, exclude_min=True, allow_nan=False)
    return below | above | st.just(math.nan)


_BAD_OPTION_VALUES = st.one_of(
    st.tuples(st.just("--fill"), _bad_floats(0.0, 10.0, True)),
    st.tuples(st.just("--interval"), _bad_floats(0.0, 1e9, True)),
    st.tuples(st.just("--spin-period"), st.floats(max_value=1.0, exclude_max=True) | st.just(math.nan)),
    st.tuples(st.just("--size"), _bad_floats(0.01, 1e6, False)),
    st.tuples(st.just("--focal-length"), _bad_floats(0.0, 10.0, True)),
    st.tuples(st.just("--gsd"), _bad_floats(0.0, 1e6, True)),
)


@hsettings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option_value=_BAD_OPTION_VALUES)
def test_bad_numbers_never_crash(tmp_path, capsys, no_generation, option_value):
    option, value = option_value
    out = tmp_path / "s.usda"
    rc, stdout, err = _make(capsys, "rubble-pile", out, f"{option}={value!r}")
    assert rc == 2 and stdout == ""
    _one_error(err, option)
    assert not out.exists() and _strays(tmp_path) == []


@pytest.mark.parametrize(
    "kind,args,needle",
    [
        ("rubble-pile", ["--range", "10"], "inside the body"),
        ("elongated", ["--range", "500,5000"], "inside the body"),
        ("terrain", ["--range", "0.001"], "below the terrain surface"),
    ],
)
def test_camera_inside_the_body_is_refused(tmp_path, capsys, kind, args, needle):
    """Checked once the body exists, before anything is written (the range was silently raised, or
    the camera put inside the body)."""
    out = tmp_path / "s.usda"
    rc, _, err = _make(capsys, kind, out, *args)
    assert rc == 2
    _one_error(err, "--range", needle)
    assert not out.exists() and _strays(tmp_path) == []


def test_bounds_live_on_the_settings_dataclasses():
    with pytest.raises(SpcwarpError, match="--image-size"):
        Campaign(image_size=(10**9, 10**9))
    with pytest.raises(SpcwarpError, match="--image-size"):
        Campaign(image_size=(16384, 16384))
    assert Campaign(image_size=(8192, 8192)).image_size[0] * 8192 <= MAX_IMAGE_PIXELS
    with pytest.raises(SpcwarpError, match="--spin-period"):
        Campaign(spin_period_s=math.nan)
    assert Campaign(spin_period_s=math.inf).to_dict()["spin_period_s"] is None
    with pytest.raises(SpcwarpError, match="--fill"):
        Campaign(fill_fraction=0.0)
    with pytest.raises(SpcwarpError, match="--bit-depth"):
        SensorModel(bit_depth=17)
    with pytest.raises(SpcwarpError, match="--gain"):
        SensorModel(gain=math.inf)


# ---------------------------------------------------------------------------------------------------
# the output file


def test_existing_file_needs_overwrite(tmp_path, capsys, monkeypatch):
    out = tmp_path / "s.usda"
    out.write_text("user data")
    with monkeypatch.context() as m:
        m.setattr(scene_cli, "make_scene", lambda *a, **k: pytest.fail("generation started"))
        rc, _, err = _make(capsys, "terrain", out)
    assert rc == 2
    _one_error(err, str(out), "--overwrite")
    assert out.read_text() == "user data" and _strays(tmp_path) == []
    rc, stdout, err = _make(capsys, "terrain", out, "--overwrite")
    assert rc == 0 and err == [] and stdout.startswith(str(out))
    assert len(read_scene(out).views) == 3 and _strays(tmp_path) == []


@pytest.mark.parametrize("case", ["folder", "symlink", "under-file", "empty", "suffix"])
def test_refused_output_paths(tmp_path, capsys, no_generation, case, monkeypatch):
    monkeypatch.chdir(tmp_path)
    target = tmp_path / "target.usda"
    target.write_text("somebody's stage")
    if case == "folder":
        out, needle = tmp_path / "dir.usda", "is a folder"
        out.mkdir()
    elif case == "symlink":
        out, needle = tmp_path / "link.usda", "symbolic link"
        out.symlink_to(target)
    elif case == "under-file":
        out, needle = target / "s.usda", "is not a folder"
    elif case == "empty":
        out, needle = "", "empty output path"
    else:
        out, needle = tmp_path / "s.txt", ".usda"
    before = tree(tmp_path)
    for flags in ([], ["--overwrite"]):
        rc, _, err = _make(capsys, "terrain", out, *flags)
        assert rc == 2
        _one_error(err, needle)
        assert tree(tmp_path) == before
    assert _strays(tmp_path) == []


def test_locked_output_is_refused(tmp_path, capsys, no_generation):
    out = tmp_path / "s.usda"
    with OutputLock(out):
        rc, _, err = _make(capsys, "terrain", out)
        assert rc == 2
        _one_error(err, "another spcwarp process")
    assert not out.exists() and _strays(tmp_path) == []


@pytest.mark.parametrize("existing", [False, True])
def test_interrupted_make_leaves_nothing(tmp_path, capsys, monkeypatch, existing):
    out = tmp_path / "s.usda"
    if existing:
        out.write_text("the old stage")
    real = scene_cli.write_scene

    def write_then_sigterm(scene, path):
        real(scene, path)
        raise Interrupted(signal.SIGTERM)

    monkeypatch.setattr(scene_cli, "write_scene", write_then_sigterm)
    rc, stdout, err = _make(capsys, "terrain", out, *(["--overwrite"] if existing else []))
    assert rc == 143 and stdout == ""
    assert err == ["spcwarp: interrupted (SIGTERM)"]
    assert (out.read_text() == "the old stage") if existing else not out.exists()
    assert _strays(tmp_path) == []


def test_make_writes_one_clean_file(tmp_path, capsys):
    out = tmp_path / "s.usda"
    rc, stdout, err = _make(capsys, "terrain", out)
    assert rc == 0 and err == [] and len(stdout.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.usda"]
    first = out.read_bytes()
    rc, _, _ = _make(capsys, "terrain", out, "--overwrite")
    assert rc == 0 and out.read_bytes() == first


# ---------------------------------------------------------------------------------------------------
# scene info --json


def _strict(text: str):
    def refuse(name):
        raise AssertionError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_info_json_is_strict_json(tmp_path, capsys, monkeypatch):
    out = tmp_path / "s.usda"
    assert _make(capsys, "terrain", out)[0] == 0
    assert main(["scene", "info", str(out), "--json"]) == 0
    info = _strict(capsys.readouterr().out)
    assert len(info["views"]) == 3 and "nonfinite" not in info
    real = scene_cli.describe

    def with_nan(path):
        d = real(path)
        d["views"][1]["distance_m"] = math.nan
        d["albedo_range"] = [math.inf, 1.0]
        return d

    monkeypatch.setattr(scene_cli, "describe", with_nan)
    assert main(["scene", "info", str(out), "--json"]) == 0
    cap = capsys.readouterr()
    info = _strict(cap.out)
    assert cap.err == ""
    assert info["views"][1]["distance_m"] is None and info["albedo_range"][0] is None
    assert info["nonfinite"] == ["albedo_range[0]", "views[1].distance_m"]
