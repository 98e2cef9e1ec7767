"""Atomic output: a failed write leaves nothing behind, a finished one appears whole."""

from __future__ import annotations

import os

import pytest

from spcwarp.core.atomic import atomic_directory, atomic_path, write_text


def test_atomic_path_success_and_mode(tmp_path):
    target = tmp_path / "sub" / "a.txt"
    write_text(target, "hello")
    assert target.read_text() == "hello"
    mask = os.umask(0)
    os.umask(mask)
    assert (target.stat().st_mode & 0o777) == (0o666 & ~mask)
    assert [p.name for p in target.parent.iterdir()] == ["a.txt"]


def test_atomic_path_failure_leaves_nothing(tmp_path):
    target = tmp_path / "b.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["b.txt"]


def test_atomic_directory_failure_and_success(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(RuntimeError), atomic_directory(target) as tmp:
        (tmp / "x").write_text("1")
        raise RuntimeError("boom")
    assert not target.exists() and list(tmp_path.iterdir()) == []
    with atomic_directory(target) as tmp:
        (tmp / "y").write_text("2")
    assert (target / "y").read_text() == "2"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
