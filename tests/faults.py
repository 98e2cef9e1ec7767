"""Shared helpers of the fault and fuzz suites (tests/test_fault_*.py): run the CLI in-process, check
that a failure is exactly one ``spcwarp: error:`` line, and that inputs are unchanged and no
temporaries are left behind."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest

from spcwarp.cli.main import main
from spcwarp.core.atomic import is_temporary

STRICT = {"parse_constant": lambda c: pytest.fail(f"non-JSON constant {c} in --json output")}
"""``json.loads`` keyword arguments that fail on NaN/Infinity."""


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_error(rc, err, *needles, code=2):
    """Exit ``code`` and exactly one ``spcwarp: error:`` line containing every needle."""
    assert rc == code, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("spcwarp: error: "), err
    for needle in needles:
        assert str(needle) in lines[0], (needle, err)
    assert ".spcwarp-tmp" not in err and ".spcwarp-partial" not in err


def digest(*paths) -> dict:
    out = {}
    for p in map(Path, paths):
        files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
        for f in files:
            out[str(f)] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def no_strays(root: Path) -> None:
    strays = [str(p) for p in Path(root).rglob("*") if is_temporary(p.name)]
    assert not strays, strays


def tree(root: Path) -> dict[str, str]:
    """relative path -> sha256 of every file under ``root`` (links as their target, not followed)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = "link:" + os.readlink(p)
            elif p.is_file():
                out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
            else:
                out[rel] = "dir"
    return out
