"""The layout rules: one subpackage per domain with kernels mirrored under ``kernels/``, host code
defines no kernels, kernels import no host code, file formats live in ``io`` alone (format libraries,
array/JSON/CSV/mesh files; exceptions in :data:`FORMAT_EXCEPTIONS`), matplotlib figures in ``viz``
alone, stages know no CLI, and the solver never depends on the renderer or on USD. The import-linter contracts in
``pyproject.toml`` (run by ``.ci/run``) check the layers; these tests check what they cannot."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "spcwarp"
HOST = sorted(PKG.rglob("*.py"))
KERNELS = sorted((ROOT / "kernels").rglob("*.py"))
DOMAINS = [
    "core",
    "io",
    "shape",
    "scene",
    "render",
    "lmap",
    "gravity",
    "geometry",
    "gtm",
    "navigation",
    "dataset",
    "viz",
    "project",
    "bench",
    "cli",
]
FORMAT_LIBRARIES = ("pxr", "OpenImageIO", "astropy", "rasterio", "spiceypy")
"""Packages that read or write files in a format: only ``spcwarp.io`` may import them."""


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


def _rel(p: Path) -> str:
    return str(p.relative_to(ROOT))


@pytest.mark.parametrize("name", DOMAINS)
def test_every_domain_is_a_subpackage_with_a_public_api(name):
    init = PKG / name / "__init__.py"
    assert init.is_file(), f"{init} missing"
    mod = importlib.import_module(f"spcwarp.{name}")
    assert mod.__doc__ and len(mod.__doc__.strip()) > 20, f"spcwarp.{name} has no docstring"
    if name != "cli":
        for attr in getattr(mod, "__all__", []):
            assert getattr(mod, attr) is not None, f"spcwarp.{name}.{attr} does not resolve"


def test_no_flat_modules_left():
    flat = sorted(p.name for p in PKG.glob("*.py") if p.name not in {"__init__.py", "demo.py"})
    assert not flat, f"modules outside the domain subpackages: {flat}"


@pytest.mark.parametrize("path", HOST, ids=_rel)
def test_host_defines_no_kernels(path):
    assert not _decorators(path), f"{path} defines Warp device code; move it to kernels/"


@pytest.mark.parametrize("path", KERNELS, ids=_rel)
def test_kernels_import_no_host_code(path):
    bad = {
        n
        for n in _imports(path)
        if n.startswith("spcwarp") and not n.startswith("spcwarp.kernels") and n != "spcwarp"
    }
    assert not bad, f"{path} imports host code {sorted(bad)}"


@pytest.mark.parametrize("path", [p for p in KERNELS if p.name != "__init__.py"], ids=_rel)
def test_kernel_modules_mirror_host_modules(path):
    host = PKG / path.relative_to(ROOT / "kernels")
    assert host.is_file(), f"{_rel(path)} has no host module {_rel(host)}"


@pytest.mark.parametrize("path", [p for p in HOST if "cli" not in p.parts], ids=_rel)
def test_stages_know_nothing_of_the_cli(path):
    assert not {n for n in _imports(path) if n.startswith("spcwarp.cli")}, f"{path} imports the CLI"


@pytest.mark.parametrize("path", [p for p in HOST if "io" not in p.relative_to(PKG).parts[:1]], ids=_rel)
def test_file_formats_live_in_io(path):
    bad = {n for n in _imports(path) if n.split(".")[0] in FORMAT_LIBRARIES}
    assert not bad, f"{_rel(path)} imports a file-format library {sorted(bad)}; formats live in spcwarp.io"


FORMAT_CALLS = {
    *(f"{np_}.{f}" for np_ in ("np", "numpy") for f in ("save", "savez", "savez_compressed", "savetxt")),
    *(f"{np_}.{f}" for np_ in ("np", "numpy") for f in ("load", "loadtxt", "genfromtxt", "fromfile")),
    "json.dump",
    "json.load",
    "csv.writer",
    "csv.reader",
    "csv.DictWriter",
    "csv.DictReader",
    "pickle.dump",
    "pickle.load",
    "trimesh.load",
    "trimesh.load_mesh",
}
"""Calls that read or write a file in a format (arrays, JSON, CSV, pickles, meshes): only in spcwarp.io."""

FORMAT_METHODS = {"tofile", "export"}
"""Methods that write a file in a format (``ndarray.tofile``, ``trimesh.Trimesh.export``): only in spcwarp.io."""

FORMAT_EXCEPTIONS = {
    "spcwarp/core/atomic.py": "the atomic-output helpers write the bytes or text they are given (temporaries, "
    "locks) and read the marker of an output folder; they know no format",
    "spcwarp/cli/bench.py": "the benchmark result JSON (``spcwarp bench --out``) is the runner's own report, "
    "made by spcwarp.bench.runner.to_json and read back by the same module for --markdown",
}
"""Modules outside spcwarp.io that may write files in a format, and why."""


def _dotted(node: ast.AST) -> str | None:
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        return ".".join([node.id, *reversed(parts)])
    return None


def _format_writes(path: Path) -> list[str]:
    """What in ``path`` reads or writes a file in a format: ``"line: call"`` for each."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Call):
            continue
        name = _dotted(node.func) or ""
        method = node.func.attr if isinstance(node.func, ast.Attribute) else None
        if name in FORMAT_CALLS or method in FORMAT_METHODS:
            found.append(f"{node.lineno}: {name or method}")
        elif name == "open":
            mode = node.args[1] if len(node.args) > 1 else None
            mode = next((k.value for k in node.keywords if k.arg == "mode"), mode)
            if (
                isinstance(mode, ast.Constant)
                and isinstance(mode.value, str)
                and set(mode.value) & set("wax+")
            ):
                found.append(f"{node.lineno}: open(..., {mode.value!r})")
        elif name.split(".")[-1] in ("write_text", "write_bytes"):
            # text made by a serializer (json.dumps, jsonsafe.dumps, to_json, ...) written to a file
            for arg in node.args:
                for sub in ast.walk(arg):
                    if isinstance(sub, ast.Call) and (_dotted(sub.func) or "").split(".")[-1] in (
                        "dumps",
                        "to_json",
                    ):
                        found.append(f"{node.lineno}: {name}({_dotted(sub.func)}(...))")
    return found


@pytest.mark.parametrize("path", [p for p in HOST if p.relative_to(PKG).parts[0] != "io"], ids=_rel)
def test_files_in_a_format_are_read_and_written_in_io(path):
    if _rel(path) in FORMAT_EXCEPTIONS:
        return
    found = _format_writes(path)
    assert not found, (
        f"{_rel(path)} reads or writes a file format ({'; '.join(found)}); move it to spcwarp.io "
        "(JSON documents: spcwarp.io.jsonfile.write_json)"
    )


def test_format_exceptions_are_real():
    for rel in FORMAT_EXCEPTIONS:
        assert (ROOT / rel).is_file(), f"stale entry {rel} in FORMAT_EXCEPTIONS"
    assert _format_writes(PKG / "cli" / "bench.py"), "cli/bench.py writes no benchmark JSON any more"


@pytest.mark.parametrize("path", [p for p in HOST if p.relative_to(PKG).parts[0] != "viz"], ids=_rel)
def test_figures_live_in_viz(path):
    bad = {n for n in _imports(path) if n.split(".")[0] == "matplotlib"}
    bad |= {
        f"{n.lineno}: savefig"
        for n in ast.walk(ast.parse(path.read_text()))
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr == "savefig"
    }
    assert not bad, f"{_rel(path)} draws figures {sorted(bad)}; matplotlib figures live in spcwarp.viz"


def test_the_scan_sees_format_writes(tmp_path):
    p = tmp_path / "m.py"
    p.write_text(
        "import json, numpy as np\n"
        "np.savez(f, a=1)\nx = np.load(p)\njson.dump(d, f)\nopen(p, 'wb')\nopen(p)\n"
        "write_text(p, jsonsafe.dumps(d))\npath.write_text('plain')\nmesh.export(p)\n"
    )
    assert [f.split(":")[0] for f in _format_writes(p)] == ["2", "3", "4", "5", "7", "9"]


@pytest.mark.parametrize("path", sorted((PKG / "lmap").glob("*.py")), ids=_rel)
def test_solver_never_imports_the_renderer(path):
    bad = {n for n in _imports(path) if n.startswith(("spcwarp.render", "spcwarp.kernels.render", "pxr"))}
    assert not bad, f"{path} imports the renderer or USD: {sorted(bad)}"


def test_kernels_import_from_a_source_checkout(tmp_path):
    code = "import spcwarp.kernels, spcwarp.kernels.lmap.extract as k; print(k.__file__)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    assert Path(out.strip()).resolve().is_relative_to((ROOT / "kernels").resolve()) or "site-packages" in out


def test_docstrings_point_inside_the_repository():
    bad = []
    for path in [*HOST, *KERNELS]:
        text = path.read_text()
        if "SPEC.md" in text or "../shared" in text:
            bad.append(_rel(path))
    assert not bad, f"docstrings pointing outside the repository: {bad}"
