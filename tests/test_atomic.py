"""The output discipline: checked paths, exclusive locks, unique temporaries, all-or-nothing renames,
signal clean-up; one-line CLI errors; settings ranges; NaN-free JSON."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spcwarp.core.atomic import (
    OutputLock,
    atomic_path,
    check_output,
    is_temporary,
    output_directory,
    output_file,
    remove_stray_temporaries,
    write_text,
)
from spcwarp.core.errors import OutputError, SpcwarpError
from spcwarp.core.jsonsafe import dumps
from spcwarp.core.validate import bounded, check_bounds


def _names(folder):
    return sorted(p.name for p in folder.iterdir())


def _strays(root):
    return [str(p) for p in root.rglob("*") if is_temporary(p.name)]


# ----------------------------------------------------------------------------- atomic_path


def test_atomic_path_success_and_mode(tmp_path):
    target = tmp_path / "sub" / "a.txt"
    write_text(target, "hello")
    assert target.read_text() == "hello"
    mask = os.umask(0)
    os.umask(mask)
    assert (target.stat().st_mode & 0o777) == (0o666 & ~mask)
    assert _names(target.parent) == ["a.txt"]


def test_atomic_path_failure_leaves_nothing(tmp_path):
    target = tmp_path / "b.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert _names(tmp_path) == ["b.txt"]


def test_atomic_path_temporaries_are_unique_and_keep_the_suffix(tmp_path):
    with atomic_path(tmp_path / "x.png") as a, atomic_path(tmp_path / "x.png") as b:
        assert a != b and a.suffix == ".png" and is_temporary(a.name)
        a.write_text("1")
        b.write_text("2")
    assert (tmp_path / "x.png").read_text() in {"1", "2"}


# ----------------------------------------------------------------------------- check_output


def test_check_output_refuses_empty_symlink_input_and_file_parent(tmp_path):
    inp = tmp_path / "model.icq"
    inp.write_text("8\n")
    with pytest.raises(OutputError, match="empty output path"):
        check_output("")
    with pytest.raises(OutputError, match="also an input"):
        check_output(inp, inputs=[inp], overwrite=True)
    link = tmp_path / "link.icq"
    link.symlink_to(inp)
    with pytest.raises(OutputError, match="symbolic link"):
        check_output(link, overwrite=True)
    with pytest.raises(OutputError, match="not a folder"):
        check_output(inp / "out.icq")
    with pytest.raises(OutputError, match="exists; use --overwrite"):
        check_output(inp)
    assert check_output(inp, overwrite=True) == inp
    assert check_output(tmp_path / "new" / "deeper" / "x.icq") == tmp_path / "new" / "deeper" / "x.icq"


def test_check_output_folder_rules(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "model.icq").write_text("8\n")
    kw = dict(directory=True, marker="summary.json", kind="k1", overwrite=True)
    with pytest.raises(OutputError, match="working directory"):
        check_output(".", **kw)
    with pytest.raises(OutputError, match="working directory"):
        check_output("..", **kw)
    with pytest.raises(OutputError, match="holds the input"):
        check_output(tmp_path, inputs=["model.icq"], **kw)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="not a k1 output"):
        check_output(other, **kw)
    (other / "summary.json").write_text(json.dumps({"format": "k2"}))
    with pytest.raises(OutputError, match="not a k1 output"):
        check_output(other, **kw)
    (other / "summary.json").write_text(json.dumps({"format": "k1"}))
    assert check_output(other, **kw) == other
    with pytest.raises(OutputError, match="use --overwrite"):
        check_output(other, **{**kw, "overwrite": False})
    (tmp_path / "afile").write_text("x")
    with pytest.raises(OutputError, match="not a folder"):
        check_output("afile", **kw)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert check_output(empty, **{**kw, "overwrite": False}) == empty


# ----------------------------------------------------------------------------- outputs


def test_output_file_renames_only_on_success_and_cleans_strays(tmp_path):
    target = tmp_path / "out.txt"
    stray = tmp_path / ".out.txt.deadbeef.spcwarp-tmp.txt"
    stray.write_text("left by a SIGKILL")
    with output_file(target) as tmp:
        assert not stray.exists()
        assert (tmp_path / ".out.txt.spcwarp-lock").exists()
        tmp.write_text("new")
    assert target.read_text() == "new"
    assert _names(tmp_path) == ["out.txt"]
    with pytest.raises(ZeroDivisionError), output_file(target, overwrite=True) as tmp:
        tmp.write_text("half")
        raise ZeroDivisionError("boom")
    assert target.read_text() == "new" and _names(tmp_path) == ["out.txt"]


def test_output_file_body_must_write(tmp_path):
    with pytest.raises(RuntimeError, match="was not written"), output_file(tmp_path / "a.txt"):
        pass
    assert _names(tmp_path) == []


def test_output_directory_checks_completeness_and_replaces_only_its_own(tmp_path):
    out = tmp_path / "res"
    with output_directory(out, kind="k1", marker="summary.json", expect=["a.csv"]) as tmp:
        (tmp / "a.csv").write_text("1")
        (tmp / "summary.json").write_text(json.dumps({"format": "k1"}))
    assert _names(out) == ["a.csv", "summary.json"]
    # incomplete: nothing renamed, the old output stays
    with (
        pytest.raises(RuntimeError, match="incomplete"),
        output_directory(out, kind="k1", marker="summary.json", expect=["a.csv"], overwrite=True) as tmp,
    ):
        (tmp / "summary.json").write_text(json.dumps({"format": "k1"}))
    assert (out / "a.csv").read_text() == "1"
    # a symlink inside the old output is removed, never followed
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "precious.txt").write_text("keep")
    (out / "link").symlink_to(victim)
    with output_directory(out, kind="k1", marker="summary.json", overwrite=True) as tmp:
        (tmp / "summary.json").write_text(json.dumps({"format": "k1", "n": 2}))
    assert _names(out) == ["summary.json"] and (victim / "precious.txt").read_text() == "keep"
    assert _names(tmp_path) == ["res", "victim"]


def test_lock_refuses_a_second_writer_and_survives_unlinks(tmp_path):
    target = tmp_path / "x.txt"
    with OutputLock(target):
        with pytest.raises(OutputError, match="another spcwarp process"):
            OutputLock(target).acquire()
        with pytest.raises(OutputError, match="another spcwarp process"), output_file(target):
            pass
    assert _names(tmp_path) == []
    with OutputLock(target), pytest.raises(OutputError):
        OutputLock(target).acquire()


def test_lock_is_exclusive_across_processes(tmp_path):
    target = tmp_path / "x.txt"
    code = textwrap.dedent(
        f"""
        import sys, time
        from spcwarp.core.atomic import OutputLock
        with OutputLock({str(target)!r}):
            print("locked", flush=True)
            time.sleep(30)
        """
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "locked"
        with pytest.raises(OutputError, match=rf"process {p.pid}"):
            OutputLock(target).acquire()
        p.kill()  # SIGKILL: the kernel drops the lock; the stale lock file is reused
        p.wait()
        with OutputLock(target):
            pass
        assert _names(tmp_path) == []
    finally:
        p.kill()


def test_remove_stray_temporaries_leaves_other_files(tmp_path):
    (tmp_path / "keep.png").write_text("x")
    (tmp_path / ".keep.png.0011aabb.spcwarp-tmp.png").write_text("x")
    (tmp_path / ".d.0011aabb.spcwarp-partial").mkdir()
    (tmp_path / ".hidden").write_text("user file")
    removed = remove_stray_temporaries(tmp_path)
    assert len(removed) == 2 and _names(tmp_path) == [".hidden", "keep.png"]


# ----------------------------------------------------------------------------- signals and main()

_WRITER = textwrap.dedent(
    """
    import sys, time
    from spcwarp.core.atomic import install_signal_handlers, output_file
    install_signal_handlers()
    try:
        with output_file(sys.argv[1]) as tmp:
            tmp.write_text("partial")
            print("writing", flush=True)
            time.sleep(30)
    except KeyboardInterrupt as exc:
        print("cleaned", type(exc).__name__, flush=True)
        sys.exit(143)
    """
)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signals_run_the_clean_up(tmp_path, sig):
    target = tmp_path / "out.txt"
    p = subprocess.Popen([sys.executable, "-c", _WRITER, str(target)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "writing"
    p.send_signal(sig)
    out, _ = p.communicate(timeout=30)
    assert p.returncode == 143 and "cleaned Interrupted" in out
    assert _names(tmp_path) == []


def test_sigkill_leftovers_are_removed_by_the_next_run(tmp_path):
    target = tmp_path / "out.txt"
    p = subprocess.Popen([sys.executable, "-c", _WRITER, str(target)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "writing"
    p.kill()
    p.wait()
    assert _strays(tmp_path)  # the temporary and the lock file are left behind
    with output_file(target) as tmp:
        tmp.write_text("done")
    assert _names(tmp_path) == ["out.txt"]


def _cli(args, env=None, cwd=None):
    e = {k: v for k, v in os.environ.items() if k != "SPCWARP_DEBUG"}
    e.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "spcwarp.cli.main", *args], capture_output=True, text=True, env=e, cwd=cwd
    )


def test_main_argparse_errors_are_one_line(tmp_path):
    r = _cli(["shape", "info"], cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("spcwarp: error: ") and "usage" not in r.stderr
    r = _cli(["render", "x.usda", "--out", "o", "--samples", "many"], cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--samples" in r.stderr


def test_main_user_errors_and_bugs(tmp_path, monkeypatch, capsys):
    from spcwarp.cli import main as cli_main

    def boom(args):
        raise ZeroDivisionError("division by zero")

    def bad(args):
        raise SpcwarpError("model.icq:3: expected 3 numbers")

    def oserr(args):
        raise PermissionError(13, "Permission denied", str(tmp_path / "ro" / "x"))

    for func, code, text in [
        (boom, 1, "internal error (a bug in spcwarp"),
        (bad, 2, "model.icq:3: expected 3 numbers"),
        (oserr, 2, "Permission denied"),
    ]:
        parser = cli_main.build_parser()
        real = parser.parse_args

        def parse(argv=None, real=real, func=func):
            ns = real(["shape", "info", "x"])
            ns.func = func
            return ns

        monkeypatch.setattr(parser, "parse_args", parse)
        monkeypatch.setattr(cli_main, "build_parser", lambda parser=parser: parser)
        assert cli_main.main(["shape", "info", "x"]) == code
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and text in err and "Traceback" not in err
    monkeypatch.setenv("SPCWARP_DEBUG", "1")
    parser = cli_main.build_parser()
    real = parser.parse_args

    def parse_debug(argv=None):
        ns = real(["shape", "info", "x"])
        ns.func = boom
        return ns

    monkeypatch.setattr(parser, "parse_args", parse_debug)
    monkeypatch.setattr(cli_main, "build_parser", lambda: parser)
    assert cli_main.main(["shape", "info", "x"]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_main_sigterm_exit_status(tmp_path):
    # a command that would run for long: gravity surface on a fine ellipsoid, terminated at once
    code = textwrap.dedent(
        """
        import sys, time, signal, os
        from spcwarp.cli import main as m
        def slow(args):
            print("running", flush=True)
            time.sleep(30)
        parser = m.build_parser()
        real = parser.parse_args
        def parse(argv=None):
            ns = real(["shape", "info", "x"]); ns.func = slow; return ns
        parser.parse_args = parse
        m.build_parser = lambda: parser
        sys.exit(m.main(["shape", "info", "x"]))
        """
    )
    p = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path
    )
    assert p.stdout.readline().strip() == "running"
    time.sleep(0.2)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 143 and err.strip() == "spcwarp: interrupted (SIGTERM)"


# ----------------------------------------------------------------------------- settings ranges


@dataclass(frozen=True)
class _Settings:
    samples: int = bounded(2, lo=1, hi=16, integer=True, doc="rays per pixel side", option="--samples")
    angle: float = bounded(0.3, lo=0.0, hi=3.0, lo_open=True, doc="angle", unit="rad")
    pair: tuple = bounded((30.0, 70.0), lo=0.0, hi=90.0, doc="range of angles", option="--incidence")

    def __post_init__(self):
        check_bounds(self)


@settings(max_examples=25, deadline=None)
@given(st.one_of(st.integers(-(10**12), 0), st.integers(17, 10**12)))
def test_bounds_reject_out_of_range_integers(n):
    with pytest.raises(SpcwarpError, match=r"--samples: must be an integer in \[1, 16\]"):
        _Settings(samples=n)


@pytest.mark.parametrize("value", [0.0, -1.0, 3.5, float("nan"), float("inf")])
def test_bounds_reject_bad_floats(value):
    with pytest.raises(SpcwarpError, match=r"--angle: must be a number in \(0, 3\]"):
        _Settings(angle=value)


def test_bounds_accept_valid_values_and_check_tuples():
    assert _Settings(samples=16, angle=3.0).samples == 16
    with pytest.raises(SpcwarpError, match="--incidence"):
        _Settings(pair=(30.0, 95.0))
    with pytest.raises(SpcwarpError, match="--samples"):
        _Settings(samples=2.5)


def test_add_option_reads_defaults_and_ranges():
    import argparse

    from spcwarp.core.validate import add_option

    p = argparse.ArgumentParser()
    p.error = lambda msg: (_ for _ in ()).throw(ValueError(msg))
    a = add_option(p, _Settings, "samples")
    assert a.default == 2 and "[1, 16]" in a.help and "default 2" in a.help
    assert p.parse_args(["--samples", "4"]).samples == 4
    with pytest.raises(ValueError, match=r"must be an integer in \[1, 16\]"):
        p.parse_args(["--samples", "40"])


# ----------------------------------------------------------------------------- JSON


def test_dumps_never_writes_nan():
    import numpy as np

    text = dumps({"a": [1.0, float("nan")], "b": {"c": np.float32("inf")}, "d": np.arange(2)})
    data = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert data == {"a": [1.0, None], "b": {"c": None}, "d": [0, 1], "nonfinite": ["a[1]", "b.c"]}
    assert json.loads(dumps({"x": 1.5})) == {"x": 1.5}


def test_stray_clean_up_of_one_output_spares_its_neighbours(tmp_path):
    # `render --out x` must not touch the temporary of a concurrent `scene make --out x.usda`
    other = tmp_path / ".x.usda.0011aabb.spcwarp-tmp.usda"
    other.write_text("in progress")
    mine = tmp_path / ".x.0011aabb.spcwarp-partial"
    mine.mkdir()
    assert remove_stray_temporaries(tmp_path, stem="x") == [mine.name]
    assert other.exists()
