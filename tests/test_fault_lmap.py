"""Faults of ``spcwarp lmap build`` / ``lmap score``: bad sidecars, extreme options, unsafe outputs,
SIGTERM, non-finite numbers in ``--json``.

Every failing case asserts: its exit status, exactly one stderr line naming the problem, no traceback,
the inputs unchanged (hashed) and no spcwarp temporary left anywhere under the test folder.
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import pytest
from faults import STRICT, digest, no_strays, one_error, run
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spcwarp.core.atomic import OutputLock
from spcwarp.core.lmaptype import LMap
from spcwarp.io.lmapfile import read_lmap, write_lmap
from spcwarp.io.usd import write_scene
from spcwarp.render.raycast import RenderSettings, render_campaign
from spcwarp.scene.generate import Campaign, make_scene

ROOT = Path(__file__).resolve().parents[1]
FAST = {"suppress_health_check": [HealthCheck.function_scoped_fixture], "deadline": None, "max_examples": 25}
QUICK = ["--center", "0,0,0", "--half-size", 8, "--scale", 1.0, "--smooth-resolution", 8, "--iterations", 2]


# -- helpers ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A tiny rendered campaign: terrain scene and 6 images of 64 x 64 pixels."""
    root = tmp_path_factory.mktemp("faultlmap")
    scene = make_scene(
        "terrain", seed=3, size=80.0, campaign=Campaign(n_images=6, image_size=(64, 64), gsd_m=1.0)
    )
    path = write_scene(scene, root / "terrain.usda")
    render_campaign(path, root / "images", settings=RenderSettings(samples=1, noise=False), progress=False)
    return root


@pytest.fixture
def campaign(rendered, tmp_path):
    """A private copy of the campaign (tests may add bad sidecars to it)."""
    d = tmp_path / "campaign"
    shutil.copytree(rendered, d)
    return types.SimpleNamespace(root=d, scene=d / "terrain.usda", images=d / "images")


def build(campaign, out, *extra):
    return [
        "lmap",
        "build",
        "--scene",
        campaign.scene,
        "--images",
        campaign.images,
        "--out",
        out,
        "--no-progress",
        *extra,
    ]


# -- 2. sidecars that are not valid JSON ----------------------------------------------------------------
def _sidecars(campaign) -> list[Path]:
    return sorted(p for p in campaign.images.glob("*.json") if p.name != "manifest.json")


@pytest.mark.parametrize("kind", ["garbage", "empty", "binary", "truncated", "nan", "types"])
def test_bad_sidecar_is_an_error_naming_it(campaign, tmp_path, capsys, kind):
    if kind == "truncated":  # a real sidecar cut in half
        bad = _sidecars(campaign)[0]
        bad.write_bytes(bad.read_bytes()[: len(bad.read_bytes()) // 2])
    elif kind in ("nan", "types"):  # valid JSON, a NaN camera position or a number for the camera
        bad = _sidecars(campaign)[0]
        side = json.loads(bad.read_text())
        if kind == "nan":
            side["meta"]["camera"]["position_m"] = [math.nan] * 3
        else:
            side["meta"]["camera"] = 5
        bad.write_text(json.dumps(side))
    else:
        bad = campaign.images / "zz_bad.json"
        bad.write_bytes({"garbage": b"{not json", "empty": b"", "binary": b"\xff\xfe\x00{"}[kind])
    before = digest(campaign.root)
    out = tmp_path / "map.npz"
    rc, stdout, err = run(capsys, *build(campaign, out, *QUICK))
    one_error(rc, err, str(bad), "--skip-bad")
    assert stdout == "" and not out.exists()
    assert digest(campaign.root) == before
    no_strays(tmp_path)


def test_skip_bad_warns_counts_and_records(campaign, tmp_path, capsys):
    broken = _sidecars(campaign)[0]  # valid JSON, but its camera is a number
    side = json.loads(broken.read_text())
    side["meta"]["camera"] = 5
    broken.write_text(json.dumps(side))
    bad = sorted([broken, campaign.images / "aa_bad.json", campaign.images / "zz_bad.json"])
    (campaign.images / "aa_bad.json").write_text("{not json")
    (campaign.images / "zz_bad.json").write_bytes(b"\xff")
    (campaign.images / ".x.json.0a1b2c3d.spcwarp-tmp.json").write_text("{half")  # someone's temporary
    notes = campaign.images / "notes.json"
    notes.write_text('{"format": "something-else"}')  # valid JSON of another kind: not a sidecar
    before = digest(campaign.root)
    out = tmp_path / "map.npz"
    rc, stdout, err = run(capsys, *build(campaign, out, *QUICK, "--skip-bad"))
    assert rc == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 3, err
    for line, path in zip(lines, bad, strict=True):
        assert line.startswith("spcwarp: warning: ") and str(path) in line and "skipped" in line
    assert "3 bad sidecars skipped" in stdout
    meta = read_lmap(out).metadata
    assert meta["skipped_sidecars"] == 3 and meta["skipped_sidecar_files"] == [str(p) for p in bad]
    assert digest(campaign.root) == before
    # --json records the count too, and is strict JSON
    (campaign.images / ".x.json.0a1b2c3d.spcwarp-tmp.json").unlink()
    rc, stdout, err = run(capsys, *build(campaign, out, *QUICK, "--skip-bad", "--overwrite", "--json"))
    assert rc == 0, err
    assert json.loads(stdout, **STRICT)["skipped_sidecars"] == 3
    no_strays(tmp_path)


# -- 7. extreme options ------------------------------------------------------------------------------------
def _outside(lo, hi, integer=False, lo_open=False):
    if integer:
        outside = st.one_of(st.integers(max_value=lo - 1), st.integers(min_value=hi + 1))
    else:
        outside = st.one_of(
            st.floats(max_value=lo, exclude_max=not lo_open), st.floats(min_value=hi, exclude_min=True)
        )
    return st.one_of(outside, st.sampled_from(["nan", "inf", "-inf", "x", ""]))


@settings(**FAST)
@given(
    case=st.one_of(
        st.tuples(st.just("--half-size"), _outside(2, 500, integer=True)),
        st.tuples(st.just("--scale"), _outside(0.0, 1e6, lo_open=True)),
        st.tuples(st.just("--smooth-resolution"), _outside(0.0, 1e6 * 10, lo_open=True)),
        st.tuples(st.just("--iterations"), _outside(1, 1000, integer=True)),
        st.tuples(st.just("--constraint-sigma"), _outside(0.0, 1e9, lo_open=True)),
    )
)
def test_numeric_options_out_of_range(rendered, tmp_path, capsys, case):
    flag, value = case
    out = tmp_path / "x.npz"
    argv = ["lmap", "build", "--scene", rendered / "terrain.usda", "--images", rendered / "images"]
    rc, stdout, err = run(capsys, *argv, "--center", "0,0,0", flag, str(value), "--out", out)
    one_error(rc, err, flag)
    assert stdout == "" and not out.exists()


def test_mapping_settings_declare_their_ranges():
    from spcwarp.lmap.mapping import MappingSettings

    for bad in (
        {"max_iterations": 10**6},
        {"integration_max_sweeps": 10**9},
        {"gain_rounds": 2.5},
        {"solve_iterations": 0},
        {"height_tolerance": math.inf},
        {"sigma_floor": math.nan},
    ):
        with pytest.raises(ValueError, match="must be"):
            MappingSettings(**bad)


# -- 1. output paths ------------------------------------------------------------------------------------
def test_out_may_not_be_an_input(campaign, tmp_path, capsys):
    before = digest(campaign.root)
    image = next(p for p in campaign.images.iterdir() if p.suffix != ".json")
    for out in (campaign.scene, campaign.images, _sidecars(campaign)[0], image):
        rc, _, err = run(capsys, *build(campaign, out, *QUICK, "--overwrite"))
        one_error(rc, err, "is also an input")
    assert digest(campaign.root) == before
    no_strays(tmp_path)


def test_bad_out_paths_fail_before_the_work(campaign, tmp_path, capsys, monkeypatch):
    import spcwarp.project.campaign as mapping

    monkeypatch.setattr(mapping, "build_lmap_from_campaign", lambda *a, **k: pytest.fail("ran first"))
    existing = tmp_path / "old.npz"
    existing.write_text("precious")
    (tmp_path / "file").write_text("x")
    (tmp_path / "link.npz").symlink_to(existing)
    (tmp_path / "folder.npz").mkdir()
    monkeypatch.chdir(tmp_path)
    for out, needle in [
        ("old.npz", "--overwrite"),
        ("", "empty output path"),
        (".", "is a folder"),
        ("folder.npz", "is a folder"),
        ("link.npz", "symbolic link"),
        ("file/map.npz", "not a folder"),
    ]:
        rc, _, err = run(capsys, *build(campaign, out, *QUICK))
        one_error(rc, err, needle)
    with OutputLock(tmp_path / "new.npz"):
        rc, _, err = run(capsys, *build(campaign, "new.npz", *QUICK))
        one_error(rc, err, "another spcwarp process is writing")
    assert existing.read_text() == "precious" and (tmp_path / "file").read_text() == "x"
    no_strays(tmp_path)


def test_write_error_names_the_output_not_the_temporary(campaign, tmp_path, capsys, monkeypatch):
    import spcwarp.project.campaign as mapping

    out = tmp_path / "map.npz"

    def full_disk(*a, **k):  # as if writing the hidden temporary beside the output failed
        assert (tmp_path / ".map.npz.spcwarp-lock").exists()  # the output is locked during the work
        hidden = tmp_path / ".map.npz.0badf00d.spcwarp-tmp.npz"
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(hidden))

    monkeypatch.setattr(mapping, "build_lmap_from_campaign", full_disk)
    rc, _, err = run(capsys, *build(campaign, out, *QUICK))
    one_error(rc, err, f"{out}: {os.strerror(errno.ENOSPC)}")
    assert not out.exists()
    no_strays(tmp_path)


# -- SIGTERM in the middle of a build --------------------------------------------------------------------
def test_sigterm_during_build_exits_143_and_leaves_nothing(campaign, tmp_path):
    out = tmp_path / "map.npz"
    before = digest(campaign.root)
    argv = [str(a) for a in build(campaign, out, "--center", "0,0,0", "--half-size", 12, "--scale", 1.0)]
    code = "import sys; from spcwarp.cli.main import main; sys.exit(main(sys.argv[1:]))"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        cwd=tmp_path,
    )
    lock = tmp_path / ".map.npz.spcwarp-lock"
    deadline = time.monotonic() + 120
    while not lock.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert lock.exists(), proc.communicate()
    time.sleep(0.05)  # into the work: the lock is taken just before it starts
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr.decode()
    assert stderr.decode().strip().splitlines() == ["spcwarp: interrupted (SIGTERM)"]
    assert b"Traceback" not in stderr
    assert not out.exists()
    no_strays(tmp_path)
    assert digest(campaign.root) == before


# -- 5. --json never prints NaN -------------------------------------------------------------------------
def test_score_json_with_non_finite_values_is_strict(rendered, tmp_path, capsys, monkeypatch):
    import spcwarp.lmap.truth as truth

    path = write_lmap(tmp_path / "m.npz", LMap(center=np.zeros(3), axes=np.eye(3), scale=1.0, half_size=4))
    fake = types.SimpleNamespace(
        to_dict=lambda: {
            "height_rms_gsd": math.nan,
            "height_rms_m": math.inf,
            "albedo_rms": 0.1,
            "valid_fraction": 0.0,
        }
    )
    monkeypatch.setattr(truth, "score_lmap", lambda *a, **k: fake)
    rc, out, err = run(capsys, "lmap", "score", path, "--scene", rendered / "terrain.usda", "--json")
    assert rc == 0, err
    d = json.loads(out, **STRICT)
    assert d["height_rms_gsd"] is None and d["nonfinite"] == ["height_rms_gsd", "height_rms_m"]


def test_saved_header_is_strict_json(tmp_path):
    lm = LMap(center=np.zeros(3), axes=np.eye(3), scale=1.0, half_size=2, metadata={"residual_rms": math.nan})
    path = write_lmap(tmp_path / "m.npz", lm)
    with np.load(path, allow_pickle=False) as z:
        header = json.loads(str(z["header"]), **STRICT)
    assert header["metadata"]["residual_rms"] is None and header["nonfinite"] == ["metadata.residual_rms"]
    assert read_lmap(path).metadata["residual_rms"] is None
