"""The layout rule: host code defines no kernels, kernels import no host code, stages know no CLI,
and the solver never depends on the renderer."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HOST = sorted((ROOT / "spcwarp").rglob("*.py"))
KERNELS = sorted((ROOT / "kernels").glob("*.py"))
SOLVER = ["extract", "slopes", "integrate", "lmap", "mapping", "truth"]


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def _decorators(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.ClassDef):
            for d in node.decorator_list:
                target = d.func if isinstance(d, ast.Call) else d
                if isinstance(target, ast.Attribute) and isinstance(target.value, ast.Name):
                    if target.value.id == "wp" and target.attr in {"kernel", "func", "struct", "func_native"}:
                        found.add(f"wp.{target.attr}")
    return found


@pytest.mark.parametrize("path", HOST, ids=lambda p: str(p.relative_to(ROOT)))
def test_host_defines_no_kernels(path):
    assert not _decorators(path), f"{path} defines Warp device code; move it to kernels/"


@pytest.mark.parametrize("path", KERNELS, ids=lambda p: p.name)
def test_kernels_import_no_host_code(path):
    bad = {
        n
        for n in _imports(path)
        if n.startswith("spcwarp") and not n.startswith("spcwarp.kernels") and n != "spcwarp"
    }
    assert not bad, f"{path} imports host code {sorted(bad)}"


@pytest.mark.parametrize("path", [p for p in HOST if "cli" not in p.parts], ids=lambda p: p.name)
def test_stages_know_nothing_of_the_cli(path):
    assert not {n for n in _imports(path) if n.startswith("spcwarp.cli")}, f"{path} imports the CLI"


@pytest.mark.parametrize("name", SOLVER)
def test_solver_never_imports_the_renderer(name):
    path = ROOT / "spcwarp" / f"{name}.py"
    if not path.exists():
        pytest.fail(f"solver module {path} missing")
    bad = {n for n in _imports(path) if n.startswith(("spcwarp.render", "spcwarp.kernels.render"))}
    assert not bad, f"{path} imports the renderer: {sorted(bad)}"


def test_every_kernel_module_has_a_host_module():
    host = {p.stem for p in (ROOT / "spcwarp").glob("*.py")}
    orphans = [p.stem for p in KERNELS if p.stem != "__init__" and p.stem not in host]
    assert not orphans, f"kernel modules without a host module of the same name: {orphans}"
