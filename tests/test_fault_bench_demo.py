"""Faults of ``spcwarp bench`` and ``spcwarp demo``: outputs checked before any work, malformed benchmark
JSON, extreme options, non-finite numbers in JSON output. No benchmark or demo really runs here.

Every failing case asserts: its exit status, exactly one stderr line naming the problem, no traceback,
the inputs unchanged and no spcwarp temporary left anywhere under the test folder.
"""

from __future__ import annotations

import json
import math
import signal
from pathlib import Path

import pytest
from faults import no_strays, one_error, run
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spcwarp.core import jsonsafe
from spcwarp.core.atomic import OutputLock
from spcwarp.core.errors import Interrupted, SpcwarpError

STRICT = {"parse_constant": lambda c: pytest.fail(f"non-JSON constant {c} in JSON output")}
FAST = {"suppress_health_check": [HealthCheck.function_scoped_fixture], "deadline": None, "max_examples": 25}


# -- helpers ---------------------------------------------------------------------------------------


def tree(root: Path) -> dict:
    """Every file under ``root`` with its bytes (to show a folder unchanged)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(Path(root).rglob("*")) if p.is_file()}


def _record(**over):
    rec = {
        "name": "x.case",
        "device": "cpu",
        "device_name": "cpu (test)",
        "sizes": {"n": 4},
        "time_s": 0.5,
        "best_time_s": 0.4,
        "repeats": 3,
        "throughput": 8.0,
        "throughput_unit": "items/s",
    }
    rec.update(over)
    return rec


def _result(*records):
    return {"host": "h", "python": "3", "warp_version": "1", "quick": True, "records": list(records)}


# -- bench: 1. --out checked before the run -------------------------------------------------------------
@pytest.fixture
def no_benchmarks(monkeypatch):
    import spcwarp.cli.bench as cli_bench

    monkeypatch.setattr(cli_bench, "run_benchmarks", lambda *a, **k: pytest.fail("benchmarks ran first"))


def test_bench_bad_out_fails_before_running(tmp_path, capsys, monkeypatch, no_benchmarks):
    existing = tmp_path / "old.json"
    existing.write_text("{}")
    (tmp_path / "file").write_text("x")
    (tmp_path / "link.json").symlink_to(existing)
    monkeypatch.chdir(tmp_path)
    for out, needle in [
        ("old.json", "--overwrite"),
        ("", "empty output path"),
        (".", "is a folder"),
        ("link.json", "symbolic link"),
        ("file/b.json", "not a folder"),
    ]:
        rc, stdout, err = run(capsys, "bench", "--device", "cpu", "--out", out)
        one_error(rc, err, needle)
        assert stdout == ""
    with OutputLock(tmp_path / "new.json"):
        rc, _, err = run(capsys, "bench", "--device", "cpu", "--out", "new.json")
        one_error(rc, err, "another spcwarp process is writing")
    assert existing.read_text() == "{}"
    no_strays(tmp_path)


def test_bench_unknown_case_fails_before_any_case_runs(capsys, no_benchmarks):
    from spcwarp.bench.runner import run_benchmarks

    with pytest.raises(SpcwarpError, match="unknown benchmark 'nosuch'"):
        run_benchmarks(["cpu"], only=["shape", "nosuch"], quick=True, progress=False)


def test_bench_out_is_strict_json_and_replaced_only_with_overwrite(tmp_path, capsys, monkeypatch):
    import spcwarp.cli.bench as cli_bench

    fake = _result(_record(throughput=math.inf, ratio_to_baseline=math.nan, baseline="ref"))
    monkeypatch.setattr(cli_bench, "run_benchmarks", lambda *a, **k: fake)
    out = tmp_path / "b.json"
    rc, _, err = run(capsys, "bench", "--device", "cpu", "--out", out)
    assert rc == 0, err
    d = json.loads(out.read_text(), **STRICT)
    assert d["records"][0]["throughput"] is None
    assert d["nonfinite"] == ["records[0].throughput", "records[0].ratio_to_baseline"]
    rc, _, err = run(capsys, "bench", "--device", "cpu", "--out", out)
    one_error(rc, err, "--overwrite")
    rc, _, err = run(capsys, "bench", "--device", "cpu", "--out", out, "--overwrite")
    assert rc == 0, err
    # without --out: the same strict JSON on stdout
    rc, stdout, err = run(capsys, "bench", "--device", "cpu")
    assert rc == 0 and json.loads(stdout, **STRICT)["records"][0]["throughput"] is None
    # and its Markdown table reads the file back, n/a for the missing numbers
    rc, stdout, err = run(capsys, "bench", "--markdown", out)
    assert rc == 0, err
    assert "n/a items/s" in stdout and "n/ax ref" in stdout
    no_strays(tmp_path)


def test_bench_interrupt_leaves_no_output(tmp_path, capsys, monkeypatch):
    import spcwarp.cli.bench as cli_bench

    def interrupted(*a, **k):
        raise Interrupted(signal.SIGTERM)

    monkeypatch.setattr(cli_bench, "run_benchmarks", interrupted)
    out = tmp_path / "b.json"
    rc, _, err = run(capsys, "bench", "--device", "cpu", "--out", out)
    assert rc == 143 and err.strip().splitlines() == ["spcwarp: interrupted (SIGTERM)"]
    assert not out.exists()
    no_strays(tmp_path)


# -- bench: 6. --markdown on malformed files -------------------------------------------------------------
@pytest.mark.parametrize(
    "name, data, needle",
    [
        ("empty.json", b"", "not a benchmark JSON file"),
        ("truncated.json", json.dumps(_result(_record())).encode()[:40], "not a benchmark JSON file"),
        ("binary.json", b"\xff\xfe\x00\x01", "not UTF-8"),
        ("list.json", b"[1, 2]", "no 'records'"),
        ("norecords.json", b'{"host": "h"}', "no 'records'"),
        ("records_dict.json", b'{"records": {}}', "'records' is not a list"),
        ("record_int.json", b'{"records": [3]}', "records[0] is not an object"),
        ("missing.json", json.dumps(_result(_record(), {"name": "y"})).encode(), "records[1] has no field"),
        ("types.json", json.dumps(_result(_record(time_s="fast"))).encode(), "records[0].time_s"),
        ("sizes.json", json.dumps(_result(_record(sizes=[1]))).encode(), "records[0].sizes"),
    ],
)
def test_markdown_malformed_files(tmp_path, capsys, name, data, needle):
    path = tmp_path / name
    path.write_bytes(data)
    rc, out, err = run(capsys, "bench", "--markdown", path)
    one_error(rc, err, str(path), needle)
    assert out == "" and path.read_bytes() == data


def test_markdown_missing_file_folder_and_empty_name(tmp_path, capsys, no_benchmarks):
    for path in (tmp_path / "none.json", tmp_path):
        rc, _, err = run(capsys, "bench", "--markdown", path)
        one_error(rc, err, str(path))
    rc, _, err = run(capsys, "bench", "--markdown", "")
    one_error(rc, err, "--markdown: empty file name")


def test_markdown_nan_values_print_as_na(tmp_path, capsys):
    path = tmp_path / "nan.json"
    record = json.dumps(_record()).replace("8.0", "NaN").replace("0.5,", "Infinity,")
    path.write_text('{"records": [' + record + "]}")
    rc, out, err = run(capsys, "bench", "--markdown", path)
    assert rc == 0 and err == ""
    assert "| n/a | n/a items/s |" in out


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=8,
)


@settings(**FAST)
@given(
    doc=st.one_of(
        _JSON,
        st.builds(lambda r: {"records": r}, _JSON),
        st.builds(lambda r: {"records": [r]}, st.dictionaries(st.sampled_from(list(_record())), _JSON)),
    )
)
def test_markdown_any_json_is_a_table_or_one_line(tmp_path, capsys, doc):
    path = tmp_path / "any.json"
    path.write_text(json.dumps(doc))
    rc, out, err = run(capsys, "bench", "--markdown", path)
    if rc == 0:
        assert out.startswith("| case |") and err == ""
    else:
        one_error(rc, err, str(path))


# -- demo: 1. the output folder, checked before any work -----------------------------------------------------
@pytest.fixture
def no_demo(monkeypatch):
    """Make any real demo work fail the test (the checks must come first)."""
    import spcwarp.scene.generate as scenegen

    monkeypatch.setattr(scenegen, "make_scene", lambda *a, **k: pytest.fail("the demo started working"))


def _earlier_demo(folder: Path) -> Path:
    folder.mkdir(parents=True)
    (folder / "demo.json").write_text(json.dumps({"format": "spcwarp-demo", "maps": []}))
    (folder / "lmap_00.png").write_bytes(b"\x89PNG old")
    return folder


def test_demo_refuses_unsafe_out_folders(tmp_path, capsys, monkeypatch, no_demo):
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "thesis.tex").write_text("years of work")
    earlier = _earlier_demo(tmp_path / "earlier")
    (tmp_path / "file").write_text("x")
    (tmp_path / "link").symlink_to(earlier)
    cwd = tmp_path / "work" / "deep"
    cwd.mkdir(parents=True)
    monkeypatch.chdir(cwd)
    before = tree(tmp_path)
    for out, extra, needle in [
        (".", ["--overwrite"], "working directory"),
        ("..", ["--overwrite"], "working directory"),
        (tmp_path, ["--overwrite"], "working directory"),
        (theirs, ["--overwrite"], "not a spcwarp-demo output"),
        (earlier, [], "use --overwrite"),
        (tmp_path / "link", ["--overwrite"], "symbolic link"),
        (tmp_path / "file", ["--overwrite"], "is not a folder"),
        (tmp_path / "file" / "demo", [], "not a folder"),
        ("", [], "empty output path"),
    ]:
        rc, out_text, err = run(capsys, "demo", "--out", out, *extra)
        one_error(rc, err, needle)
        assert out_text == ""
    with OutputLock(tmp_path / "new"):
        rc, _, err = run(capsys, "demo", "--out", tmp_path / "new")
        one_error(rc, err, "another spcwarp process is writing")
    assert tree(tmp_path) == before
    no_strays(tmp_path)


def test_demo_failure_keeps_the_earlier_output(tmp_path, capsys, monkeypatch):
    import spcwarp.scene.generate as scenegen

    earlier = _earlier_demo(tmp_path / "demo")
    before = tree(tmp_path)

    def broken(*a, **k):
        raise SpcwarpError("scene generation failed (test)")

    monkeypatch.setattr(scenegen, "make_scene", broken)
    rc, _, err = run(capsys, "demo", "--out", earlier, "--overwrite", "--device", "cpu")
    one_error(rc, err, "scene generation failed (test)")

    def interrupted(*a, **k):
        raise Interrupted(signal.SIGINT)

    monkeypatch.setattr(scenegen, "make_scene", interrupted)
    rc, _, err = run(capsys, "demo", "--out", earlier, "--overwrite", "--device", "cpu")
    assert rc == 130 and err.strip().splitlines() == ["spcwarp: interrupted (SIGINT)"]
    assert tree(tmp_path) == before
    no_strays(tmp_path)


def test_demo_output_is_marked_strict_json_and_replaced(tmp_path, capsys, monkeypatch):
    import spcwarp.demo as demo

    def fake_work(out, cfg, **kw):  # writes what the real demo writes, with a non-finite score
        names = [f"{k}_{i:02d}.png" for i in range(cfg.maps) for k in ("lmap", "images")] + [
            "convergence.png"
        ]
        for name in names:
            (out / name).write_bytes(b"\x89PNG")
        summary = {
            "format": demo.DEMO_FORMAT,
            "maps": [{"name": "map00", "height_rms_gsd": math.nan, "history": {}}],
            "figures": names,
            "timings": {"total_s": 0.0},
        }
        (out / "demo.json").write_text(jsonsafe.dumps(summary))
        return summary

    monkeypatch.setattr(demo, "_run_demo", fake_work)
    out = tmp_path / "demo"
    rc, stdout, err = run(capsys, "demo", "--out", out, "--maps", 1, "--json")
    assert rc == 0, err
    d = json.loads(stdout, **STRICT)
    assert d["maps"][0]["height_rms_gsd"] is None and "history" not in d["maps"][0]
    marker = json.loads((out / "demo.json").read_text(), **STRICT)
    assert marker["format"] == "spcwarp-demo"
    rc, _, err = run(capsys, "demo", "--out", out, "--maps", 1)
    one_error(rc, err, "use --overwrite")
    (out / "stale.png").write_bytes(b"old")
    rc, stdout, err = run(capsys, "demo", "--out", out, "--maps", 2, "--overwrite")
    assert rc == 0, err
    assert f"figures in {out}" in stdout
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["demo.json", "convergence.png", "lmap_00.png", "lmap_01.png", "images_00.png", "images_01.png"]
    )
    no_strays(tmp_path)


# -- demo: 7. option ranges -------------------------------------------------------------------------------------
@settings(**FAST)
@given(
    case=st.one_of(
        st.tuples(st.just("--maps"), st.one_of(st.integers(max_value=0), st.integers(min_value=65))),
        st.tuples(st.just("--half-size"), st.one_of(st.integers(max_value=3), st.integers(min_value=129))),
        st.tuples(st.just("--seed"), st.one_of(st.integers(max_value=-1), st.integers(min_value=2**32))),
        st.tuples(
            st.sampled_from(["--maps", "--half-size", "--seed"]), st.sampled_from(["2.5", "x", "nan", ""])
        ),
    )
)
def test_demo_options_out_of_range(tmp_path, capsys, no_demo, case):
    flag, value = case
    rc, out, err = run(capsys, "demo", "--out", tmp_path / "d", flag, str(value))
    one_error(rc, err, flag)
    assert not (tmp_path / "d").exists()


def test_demo_settings_bound_the_terrain():
    from spcwarp.demo import MAX_TERRAIN_M, DemoSettings

    assert DemoSettings(maps=64, half_size=128).terrain_size() <= MAX_TERRAIN_M  # every CLI choice fits
    with pytest.raises(SpcwarpError, match="terrain patch"):
        DemoSettings(maps=64, half_size=128, scale=4.0)
    with pytest.raises(SpcwarpError, match="--image-size"):
        DemoSettings(image_size=10**6)
