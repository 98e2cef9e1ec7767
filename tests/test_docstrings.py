"""The ``Examples`` sections of the docstrings run and give what they show (``doctest``, on the CPU).

One test per module of ``spcwarp`` (and of ``spcwarp.kernels``), except ``spcwarp.cli``. Examples
marked ``# doctest: +SKIP`` (slow ones, such as the whole demo) are not run. Every example uses tiny inputs and ``device="cpu"``; the files they
write go to ``tempfile.mkdtemp()`` folders, which this test places under pytest's ``tmp_path``.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil
import tempfile

import pytest

import spcwarp

EXCLUDED = ("spcwarp.cli",)
"""Packages whose docstrings are not run here (the CLI has its own tests)."""

OPTIONS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _excluded(name: str) -> bool:
    return any(name == p or name.startswith(p + ".") for p in EXCLUDED)


def _modules() -> list[str]:
    kernels = importlib.import_module("spcwarp.kernels")
    names = {spcwarp.__name__, kernels.__name__}
    for pkg in (spcwarp, kernels):
        names.update(m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."))
    return sorted(n for n in names if not _excluded(n))


MODULES = _modules()


def test_the_modules_are_found():
    expected = {
        "spcwarp.io.icq",
        "spcwarp.render.raycast",
        "spcwarp.gravity.cells",
        "spcwarp.demo",
        "spcwarp.lmap.slopes",
    }
    assert expected <= set(MODULES)
    assert not [n for n in MODULES if _excluded(n)]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name, tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # tempfile.mkdtemp() folders go here
    monkeypatch.chdir(tmp_path)
    module = importlib.import_module(name)
    tests = [t for t in doctest.DocTestFinder(exclude_empty=True).find(module, name) if t.examples]
    runner = doctest.DocTestRunner(optionflags=OPTIONS, verbose=False)
    report: list[str] = []
    for test in sorted(tests, key=lambda t: t.name):
        runner.run(test, out=report.append)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed:\n" + "".join(report)
