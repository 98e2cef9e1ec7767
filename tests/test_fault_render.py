"""Issue 8 for ``spcwarp render``: it destroys nothing it does not own, and fails in one line.

Every case checks the exit status, exactly one stderr line naming the problem (and no traceback), that
the inputs are unchanged, and that no temporaries (``*.spcwarp-tmp*``, ``*.spcwarp-partial``, lock
files) are left anywhere. Signals are sent to a real ``python -m spcwarp.cli.main`` process.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from faults import tree
from hypothesis import HealthCheck, given
from hypothesis import settings as hsettings
from hypothesis import strategies as st

from spcwarp.cli.main import main
from spcwarp.core.atomic import LOCK_TAG, PARTIAL_TAG, TEMP_TAG, OutputLock
from spcwarp.core.errors import InputFileError, Interrupted, SpcwarpError
from spcwarp.io.images import read_truth
from spcwarp.io.usd import write_scene
from spcwarp.render import raycast as render_mod
from spcwarp.render.raycast import MANIFEST_NAME, RenderSettings, parse_frames, partial_directory
from spcwarp.scene import generate as scenegen
from spcwarp.scene.generate import Campaign

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "scenes" / "tiny_rubble.usda"
SLOW_SAMPLES = "16"  # 64 x 64 x 256 rays: ~0.4 s a frame on one CPU core, time to send a signal


# ---------------------------------------------------------------------------------------------------
# helpers


def _strays(root: Path) -> list[str]:
    """Temporaries, partial folders of spcwarp.core.atomic and lock files anywhere under ``root``."""
    found = []
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            if TEMP_TAG in name or PARTIAL_TAG in name or name.endswith(LOCK_TAG):
                found.append(str(Path(dirpath) / name))
    return found


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _render(capsys, scene, out, *extra: str) -> tuple[int, str, list[str]]:
    capsys.readouterr()
    rc = main(["render", str(scene), "--out", str(out), "--device", "cpu", "--quiet", *extra])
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


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory) -> Path:
    """scene.usda: a 3-view 32 x 32 terrain patch; slow.usda: 6 views of 64 x 64 (rendered with 16 x 16
    samples for the signal tests); ref/: slow.usda rendered without interruption."""
    d = tmp_path_factory.mktemp("scenes")
    small = scenegen.make_scene(
        "terrain", seed=1, size=20.0, resolution=1.0, campaign=Campaign(n_images=3, image_size=(32, 32))
    )
    write_scene(small, d / "scene.usda")
    slow = scenegen.make_scene(
        "terrain", seed=2, size=20.0, resolution=1.0, campaign=Campaign(n_images=6, image_size=(64, 64))
    )
    write_scene(slow, d / "slow.usda")
    return d


@pytest.fixture()
def scene(scene_dir) -> Path:
    p = scene_dir / "scene.usda"
    before = _sha(p)
    yield p
    assert _sha(p) == before  # the input is never touched


@pytest.fixture(scope="module")
def slow_ref(scene_dir) -> Path:
    ref = scene_dir / "ref"
    args = ["render", str(scene_dir / "slow.usda"), "--out", str(ref), "--device", "cpu", "--quiet"]
    assert main([*args, "--samples", SLOW_SAMPLES]) == 0
    return ref


@pytest.fixture()
def campaign(scene, tmp_path, capsys) -> Path:
    """A finished campaign of ``scene`` (frames 0-1) in tmp_path/camp."""
    out = tmp_path / "camp"
    rc, _, err = _render(capsys, scene, out, "--frames", "0-1")
    assert rc == 0 and err == []
    return out


# ---------------------------------------------------------------------------------------------------
# what --overwrite may replace


@pytest.mark.parametrize("marker", [None, '{"format": "spcwarp-gravity-surface"}', "not json"])
@pytest.mark.parametrize("flags", [["--overwrite"], ["--resume"], ["--overwrite", "--resume"]])
def test_folder_that_is_not_a_campaign_is_never_replaced(scene, tmp_path, capsys, marker, flags):
    out = tmp_path / "mine"
    (out / "sub").mkdir(parents=True)
    (out / "thesis.tex").write_text("years of work")
    (out / "sub" / "data.bin").write_bytes(b"\x00\x01")
    if marker is not None:
        (out / MANIFEST_NAME).write_text(marker)
    before = tree(out)
    rc, stdout, err = _render(capsys, scene, out, *flags)
    assert rc == 2 and stdout == ""
    _one_error(err, str(out), "not a spcwarp-campaign output")
    assert tree(out) == before
    assert not partial_directory(out).exists() and _strays(tmp_path) == []


def test_overwrite_replaces_an_earlier_campaign(scene, campaign, tmp_path, capsys):
    rc, _, err = _render(capsys, scene, campaign, "--frames", "2")
    assert rc == 2
    _one_error(err, "--overwrite")
    rc, _, err = _render(capsys, scene, campaign, "--frames", "2", "--overwrite")
    assert rc == 0 and err == []
    assert json.loads((campaign / MANIFEST_NAME).read_text())["frames"] == [2]
    assert not (campaign / "Camera_0000.png").exists()
    assert _strays(tmp_path) == [] and not partial_directory(campaign).exists()


def test_never_the_working_directory_or_an_ancestor(scene, campaign, tmp_path, capsys, monkeypatch):
    before = tree(campaign)
    monkeypatch.chdir(campaign)
    rc, _, err = _render(capsys, scene, ".", "--overwrite")
    assert rc == 2
    _one_error(err, "working directory")
    (campaign / "sub").mkdir()
    monkeypatch.chdir(campaign / "sub")
    for out in ("..", str(campaign)):
        rc, _, err = _render(capsys, scene, out, "--overwrite")
        assert rc == 2
        _one_error(err, "working directory")
    monkeypatch.chdir(tmp_path)
    (campaign / "sub").rmdir()
    assert tree(campaign) == before and _strays(tmp_path) == []


def test_never_a_folder_holding_the_scene(scene, campaign, tmp_path, capsys):
    inside = campaign / "input.usda"
    shutil.copy(scene, inside)
    before = tree(campaign)
    rc, _, err = _render(capsys, inside, campaign, "--overwrite")
    assert rc == 2
    _one_error(err, "holds the input")
    assert tree(campaign) == before
    # nor the scene file itself
    rc, _, err = _render(capsys, scene, scene, "--overwrite")
    assert rc == 2
    _one_error(err, "is also an input")
    assert _strays(tmp_path) == [] and _strays(scene.parent) == []


def test_symlinked_output_is_refused_not_followed(scene, campaign, tmp_path, capsys):
    link = tmp_path / "link"
    link.symlink_to(campaign, target_is_directory=True)
    before = tree(campaign)
    for flags in (["--overwrite"], ["--resume"]):
        rc, _, err = _render(capsys, scene, link, "--frames", "2", *flags)
        assert rc == 2
        _one_error(err, "symbolic link")
    assert link.is_symlink() and tree(campaign) == before
    assert _strays(tmp_path) == []


@pytest.mark.parametrize("kind", ["link", "foreign"])
def test_partial_folder_that_is_not_ours_is_kept(scene, tmp_path, capsys, kind):
    """``.OUT.partial`` is deleted or resumed only when it holds spcwarp's render state."""
    out = tmp_path / "out"
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("keep me")
    part = partial_directory(out)
    if kind == "link":
        part.symlink_to(precious, target_is_directory=True)
    else:
        shutil.copytree(precious, part)
    before = tree(tmp_path)
    for flags in ([], ["--resume"], ["--overwrite"]):
        rc, _, err = _render(capsys, scene, out, *flags)
        assert rc == 2
        _one_error(err, str(part))
        assert tree(tmp_path) == before
    assert not out.exists() and _strays(tmp_path) == []


@pytest.mark.parametrize("case", ["file", "empty", "under-file"])
def test_bad_output_paths(scene, tmp_path, capsys, case, monkeypatch):
    monkeypatch.chdir(tmp_path)
    f = tmp_path / "afile"
    f.write_text("not a folder")
    out = {"file": str(f), "empty": "", "under-file": str(f / "sub")}[case]
    needle = {"file": "not a folder", "empty": "empty output path", "under-file": "is not a folder"}[case]
    before = tree(tmp_path)
    rc, _, err = _render(capsys, scene, out)
    assert rc == 2
    _one_error(err, needle)
    assert tree(tmp_path) == before and _strays(tmp_path) == []


# ---------------------------------------------------------------------------------------------------
# one render per output, complete or nothing


def test_second_render_of_one_output_is_refused(scene, tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    with OutputLock(out):
        rc, _, err = _render(capsys, scene, out)
        assert rc == 2
        _one_error(err, "another spcwarp process")
        assert not out.exists() and not partial_directory(out).exists()
    # also while another run holds a resumable partial folder
    _interrupt_after(monkeypatch, 1)
    rc, _, err = _render(capsys, scene, out)
    assert rc == 143
    monkeypatch.undo()
    part = partial_directory(out)
    before = tree(part)
    with OutputLock(out):
        rc, _, err = _render(capsys, scene, out, "--resume")
        assert rc == 2
        _one_error(err, "another spcwarp process")
    assert tree(part) == before and not out.exists()
    rc, _, err = _render(capsys, scene, out, "--resume")
    assert rc == 0 and err == [] and _strays(tmp_path) == []


def _interrupt_after(monkeypatch, n_frames: int) -> None:
    """Make the render raise SIGTERM's Interrupted when frame number ``n_frames`` is about to be written."""
    real = render_mod.write_image
    calls = []

    def write(path, *a, **k):
        calls.append(path)
        if len(calls) > n_frames:
            raise Interrupted(signal.SIGTERM)
        return real(path, *a, **k)

    monkeypatch.setattr(render_mod, "write_image", write)


def test_interrupt_prints_one_line_and_keeps_frames(scene, tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    _interrupt_after(monkeypatch, 1)
    rc, stdout, err = _render(capsys, scene, out)
    monkeypatch.undo()
    part = partial_directory(out)
    assert rc == 143 and stdout == ""
    assert err == [f"spcwarp: interrupted (SIGTERM); finished frames kept in {part} (rerun with --resume)"]
    assert not out.exists() and (part / "Camera_0000.json").is_file()
    assert _strays(tmp_path) == []
    rc, _, err = _render(capsys, scene, out, "--resume")
    assert rc == 0 and err == []
    rc, _, err = _render(capsys, scene, tmp_path / "ref")
    assert rc == 0 and tree(out) == tree(tmp_path / "ref")


@pytest.mark.parametrize("flags", [["--resume", "--frames", "0-2"], ["--overwrite", "--frames", "2"]])
def test_interrupted_run_leaves_the_earlier_campaign_intact(
    scene, campaign, tmp_path, capsys, monkeypatch, flags
):
    """Extending (--resume) or replacing (--overwrite) a campaign never takes it apart before the new
    one is complete: interrupted, the old campaign is exactly as it was."""
    before = tree(campaign)
    _interrupt_after(monkeypatch, 0)
    rc, _, err = _render(capsys, scene, campaign, *flags)
    monkeypatch.undo()
    assert rc == 143 and len(err) == 1 and err[0].startswith("spcwarp: interrupted (SIGTERM)")
    assert tree(campaign) == before and _strays(tmp_path) == []
    rc, _, err = _render(capsys, scene, campaign, *flags)
    assert rc == 0 and err == [] and _strays(tmp_path) == []
    frames = json.loads((campaign / MANIFEST_NAME).read_text())["frames"]
    assert frames == ([0, 1, 2] if "--resume" in flags else [2])
    if "--resume" in flags:  # the finished frames were kept, not rendered again
        assert all(tree(campaign)[k] == v for k, v in before.items() if k.startswith("Camera_0000"))


def test_final_rename_needs_every_requested_frame(scene, tmp_path, capsys, monkeypatch):
    """A requested frame whose files are not there at the end (here: never written) keeps OUT from
    appearing; the manifest never lists "whatever exists"."""
    out = tmp_path / "out"
    real = render_mod.write_image

    def lossy(path, *a, **k):
        if Path(path).stem != "Camera_0001":
            return real(path, *a, **k)
        return Path(path).with_suffix(".json")

    monkeypatch.setattr(render_mod, "write_image", lossy)
    rc, _, err = _render(capsys, scene, out)
    monkeypatch.undo()
    assert rc == 2
    _one_error(err, "Camera_0001", "incomplete")
    part = partial_directory(out)
    assert not out.exists() and (part / "Camera_0002.json").is_file() and _strays(tmp_path) == []
    rc, _, err = _render(capsys, scene, out, "--resume")
    assert rc == 0 and err == []
    assert json.loads((out / MANIFEST_NAME).read_text())["frames"] == [0, 1, 2]


def test_manifest_is_requested_plus_earlier_frames(scene, tmp_path, capsys):
    """Resume lists the frames asked for and those finished earlier, and drops what an incomplete frame
    that is not asked for left behind."""
    out = tmp_path / "out"
    rc, _, _ = _render(capsys, scene, out, "--frames", "0")
    assert rc == 0
    part = partial_directory(out)
    shutil.copytree(out, part)
    (part / MANIFEST_NAME).unlink()
    shutil.copy(part / "Camera_0000.png", part / "Camera_0001.png")  # image of frame 1, no sidecar
    shutil.copy(part / "Camera_0000.truth.range.exr", part / "Camera_0001.truth.range.exr")
    rc, _, err = _render(capsys, scene, out, "--frames", "2", "--resume")
    assert rc == 0 and err == []
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["frames"] == [0, 2] and manifest["images"] == ["Camera_0000.png", "Camera_0002.png"]
    assert not any(p.name.startswith("Camera_0001") for p in out.iterdir())
    assert not part.exists() and _strays(tmp_path) == []


@pytest.mark.parametrize("where", ["parent", "absolute"])
def test_resume_does_not_trust_sidecar_paths(scene, tmp_path, capsys, where):
    ref = tmp_path / "ref"
    rc, _, _ = _render(capsys, scene, ref)
    assert rc == 0
    out = tmp_path / "out"
    part = partial_directory(out)
    shutil.copytree(ref, part)
    (part / MANIFEST_NAME).unlink()
    outside = tmp_path / "outside.exr"
    shutil.copy(part / "Camera_0001.truth.range.exr", outside)
    (part / "Camera_0001.truth.range.exr").unlink()
    side_path = part / "Camera_0001.json"
    side = json.loads(side_path.read_text())
    side["truth"]["range"]["file"] = "../outside.exr" if where == "parent" else str(outside)
    side_path.write_text(json.dumps(side))
    digest = _sha(outside)
    # the reader refuses such a sidecar outright
    with pytest.raises(InputFileError, match="not a plain file name"):
        read_truth(side_path)
    # resume re-renders the frame instead of taking the file outside the folder as present
    rc, _, err = _render(capsys, scene, out, "--resume")
    assert rc == 0 and err == []
    assert json.loads((out / "Camera_0001.json").read_text())["truth"]["range"]["file"] == (
        "Camera_0001.truth.range.exr"
    )
    assert tree(out) == tree(ref) and _sha(outside) == digest and _strays(tmp_path) == []


# ---------------------------------------------------------------------------------------------------
# option bounds


def test_huge_frame_range_is_rejected_before_expansion(scene, tmp_path, capsys):
    t0 = time.perf_counter()
    with pytest.raises(SpcwarpError, match=r"\[999999999\] out of range.*3 views"):
        parse_frames("0-999999999", 3)
    rc, _, err = _render(capsys, scene, tmp_path / "out", "--frames", "0-999999999")
    assert time.perf_counter() - t0 < 10.0
    assert rc == 2
    _one_error(err, "999999999", "out of range")
    assert parse_frames("1-2,0", 3) == [0, 1, 2]
    assert not (tmp_path / "out").exists() and _strays(tmp_path) == []


_BAD_SAMPLES = st.one_of(st.integers(max_value=0), st.integers(min_value=17, max_value=10**30)).map(
    str
) | st.sampled_from(["2.5", "x", "nan", "1e3"])


@hsettings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=_BAD_SAMPLES)
def test_samples_out_of_range(scene, tmp_path, capsys, value):
    rc, _, err = _render(capsys, scene, tmp_path / "out", f"--samples={value}")
    assert rc == 2
    _one_error(err, "--samples")
    assert not (tmp_path / "out").exists() and _strays(tmp_path) == []


def test_samples_bound_lives_on_render_settings():
    assert RenderSettings(samples=16).samples == 16
    for bad in (0, 17, 2.5, math.nan):
        with pytest.raises(SpcwarpError, match=r"--samples: must be an integer in \[1, 16\]"):
            RenderSettings(samples=bad)


# ---------------------------------------------------------------------------------------------------
# reproducible output


def test_same_scene_renders_to_identical_bytes(tmp_path, capsys):
    """Every file of two renders of one scene is byte-identical, truth EXR/TIFF included (no timestamps)."""
    digest = _sha(TINY)
    for run in ("a", "b"):
        if run == "b":
            time.sleep(1.1)  # a timestamp in a header would now differ
        for fmt in ("exr", "tiff"):
            rc, _, err = _render(capsys, TINY, tmp_path / f"{run}_{fmt}", "--frames", "0-1", "--format", fmt)
            assert rc == 0 and err == []
    for fmt in ("exr", "tiff"):
        a, b = tree(tmp_path / f"a_{fmt}"), tree(tmp_path / f"b_{fmt}")
        assert any(n.endswith(".exr") for n in a) and any(n.endswith(".tif") for n in a)
        assert a == b
    assert _sha(TINY) == digest


# ---------------------------------------------------------------------------------------------------
# signals, in a real process


def _start(scene: Path, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    env.pop("SPCWARP_DEBUG", None)
    cmd = [sys.executable, "-m", "spcwarp.cli.main", "render", str(scene), "--out", "out"]
    cmd += ["--device", "cpu", "--quiet", "--samples", SLOW_SAMPLES]
    return subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_a_frame(proc: subprocess.Popen, part: Path, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if part.is_dir() and any(p.name.startswith("Camera_") for p in part.glob("*.json")):
            return
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"render ended (rc {proc.returncode}) before a signal could be sent: {err}")
        time.sleep(0.02)
    proc.kill()
    pytest.fail("no frame finished in time")


def _resume(capsys, scene: Path, out: Path) -> None:
    rc, stdout, err = _render(capsys, scene, out, "--samples", SLOW_SAMPLES, "--resume")
    assert rc == 0 and err == [] and stdout == ""


def test_sigterm_keeps_finished_frames_and_resume_completes(scene_dir, slow_ref, tmp_path, capsys):
    scene = scene_dir / "slow.usda"
    digest = _sha(scene)
    proc = _start(scene, tmp_path)
    part = tmp_path / ".out.partial"
    _wait_for_a_frame(proc, part)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert stdout == ""
    assert stderr.splitlines() == [
        f"spcwarp: interrupted (SIGTERM); finished frames kept in {part} (rerun with --resume)"
    ]
    assert "Traceback" not in stderr
    assert not (tmp_path / "out").exists() and part.is_dir()
    assert _strays(tmp_path) == []
    done = sorted(p.name for p in part.glob("Camera_*.json"))
    assert 1 <= len(done) < 6
    _resume(capsys, scene, tmp_path / "out")
    assert tree(tmp_path / "out") == tree(slow_ref)
    assert not part.exists() and _strays(tmp_path) == [] and _sha(scene) == digest


def test_sigkill_leftovers_are_removed_by_resume(scene_dir, slow_ref, tmp_path, capsys):
    scene = scene_dir / "slow.usda"
    proc = _start(scene, tmp_path)
    part = tmp_path / ".out.partial"
    _wait_for_a_frame(proc, part)
    proc.kill()
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert not (tmp_path / "out").exists()
    # what a kill in the middle of a write, or of the final swap, leaves behind
    (part / f".Camera_0005.png.0123abcd{TEMP_TAG}.png").write_bytes(b"half an image")
    (part / f".Camera_0005.truth.range.exr.4567cdef{TEMP_TAG}.exr").write_bytes(b"half a layer")
    old = tmp_path / f".out.89abcdef{PARTIAL_TAG}"
    old.mkdir()
    (old / "Camera_0000.png").write_bytes(b"an old campaign being removed")
    _resume(capsys, scene, tmp_path / "out")
    assert _strays(tmp_path) == []
    assert tree(tmp_path / "out") == tree(slow_ref)
    assert not part.exists()
