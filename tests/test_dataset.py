"""Issue 16: ``spcwarp dataset make`` and ``spcwarp.dataset.open``.

The CI dataset: 3 bodies (one of each kind) x 4 views of 64 x 64 pixels, with 16 x 16 samples per pixel
so that a frame takes long enough (~0.3 s on one core) for a signal to land in the middle of a run.
Checked: the index is complete and consistent with the files and with the geometry it states (the
truth ``point`` layer projects through the index's K and pose onto its own pixel, the Sun direction
gives the ``incidence`` layer), every view re-renders to the same pixels through ``spcwarp render`` of
its stored stage, a rerun is byte-identical, and a run killed (SIGKILL) mid-way then resumed equals an
uninterrupted one.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from faults import no_strays, one_error, run, tree

import spcwarp.dataset
from spcwarp.core.atomic import PARTIAL_TAG, TEMP_TAG
from spcwarp.core.errors import SpcwarpError
from spcwarp.dataset.batch import render_batch
from spcwarp.dataset.make import DatasetSettings, draw_body, make_dataset, partial_directory
from spcwarp.io.dataset import checksums, read_index
from spcwarp.io.images import read_image_raw, read_meta, read_truth
from spcwarp.render.raycast import DISK_TRUTH_LAYERS, RenderSettings, render_view
from spcwarp.scene.generate import Campaign, make_scene

REPO = Path(__file__).resolve().parents[1]
SAMPLES = "16"
ARGS = [
    "--bodies", "3", "--views", "4", "--image-size", "64", "--device", "cpu",
    "--subdivisions", "3", "--terrain-cells", "32", "--samples", SAMPLES, "--quiet",
]  # fmt: skip
"""The CI dataset's options (``spcwarp dataset make --out DS ARGS``)."""


def _make(capsys, out: Path, *extra: str) -> None:
    rc, stdout, err = run(capsys, "dataset", "make", "--out", out, *ARGS, *extra)
    assert rc == 0 and err == "" and stdout == "", err


@pytest.fixture(scope="module")
def ref(tmp_path_factory) -> Path:
    """The CI dataset, made once without interruption."""
    out = tmp_path_factory.mktemp("ref") / "ds"
    from spcwarp.cli.main import main

    assert main(["dataset", "make", "--out", str(out), *ARGS]) == 0
    return out


def _layer_equal(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")


# ---------------------------------------------------------------------------------------------------
# the index


def test_index_is_complete_and_consistent_with_the_files(ref):
    manifest = json.loads((ref / "dataset.json").read_text())
    index = read_index(ref / "index.jsonl")
    assert manifest["format"] == "spcwarp-dataset" and manifest["code_version"] == spcwarp.__version__
    assert manifest["counts"]["bodies"] == 3 and manifest["counts"]["views"] == 12 == len(index)
    assert manifest["counts"]["views_by_kind"] == {"elongated": 4, "rubble-pile": 4, "terrain": 4}
    assert manifest["options"]["image_size"] == [64, 64] and manifest["options"]["render"]["samples"] == 16
    # the checksums name every file but the manifest, and match
    assert manifest["files"] == checksums(ref, skip=("dataset.json",))
    on_disk = {p.relative_to(ref).as_posix() for p in ref.rglob("*") if p.is_file()}
    assert on_disk == set(manifest["files"]) | {"dataset.json"}
    assert [r["sample"] for r in index] == list(range(12))
    seen = set()
    for r in index:
        seen.add((r["body"], r["view"]))
        for key in ("stage", "image", "sidecar", *r["truth"].values()):
            path = r[key] if key in r else key
            assert (ref / path).is_file(), path
        assert set(r["truth"]) == set(DISK_TRUTH_LAYERS)
        meta = read_meta(ref / r["image"])
        assert meta.camera.to_dict() == {k: v for k, v in r["camera"].items() if k != "K"}
        assert meta.sun_direction.tolist() == r["sun_direction"] and meta.time_s == r["time_s"]
        assert meta.photometric_model == r["photometric_model"] and meta.sensor.to_dict() == r["sensor"]
        assert meta.extra["noise_seed"] == r["noise_seed"] and r["seed"] == 0
        assert r["kind"] == manifest["bodies"][int(r["body"][-4:])]["kind"]
    assert seen == {(f"body_{b:04d}", v) for b in range(3) for v in range(4)}
    # body parameters drawn per body: sensors and models differ between bodies
    gains = {r["body"]: r["sensor"]["gain"] for r in index}
    assert len(set(gains.values())) == 3


def test_index_geometry_matches_the_truth_layers(ref):
    """The truth point of each visible pixel projects through the index's K and pose onto that pixel,
    its range is |P - W|, and cos(incidence) = n . sun with the index's Sun direction."""
    data = spcwarp.dataset.open(ref, layers=("point", "range", "normal", "incidence", "visible", "shadow"))
    for s in data:
        t, cam = s.truth, s.meta["camera"]
        vis = t["visible"]
        assert vis.any()
        P = t["point"][vis]
        W = np.array(cam["position_m"])
        axes = np.array(cam["axes"])
        d = (P - W) @ axes.T
        uvw = d / d[:, 2:3]
        pix = uvw @ np.array(cam["K"]).T
        rows, cols = np.nonzero(vis)
        assert (
            np.abs(pix[:, 0] - (cols + 0.5)).max() < 0.01 and np.abs(pix[:, 1] - (rows + 0.5)).max() < 0.01
        )  # float32 rays
        rng = np.linalg.norm(P - W, axis=1)
        assert np.allclose(t["range"][vis], rng, rtol=1e-6)
        lit = vis & ~t["shadow"]
        cos_i = t["normal"][lit].astype(np.float64) @ np.array(s.meta["sun_direction"])
        assert np.allclose(np.cos(t["incidence"][lit]), cos_i, atol=1e-5)
        assert s.meta["incidence_deg"] == pytest.approx(np.degrees(np.median(t["incidence"][vis])), abs=1e-3)


def test_every_view_rerenders_to_the_same_pixels_through_spcwarp_render(ref, tmp_path, capsys):
    data = spcwarp.dataset.open(ref)
    for body in sorted({r["body"] for r in data.records}):
        stage = ref / "bodies" / body / "scene.usda"
        out = tmp_path / body
        rc, _, err = run(
            capsys, "render", stage, "--out", out, "--device", "cpu", "--quiet", "--samples", SAMPLES
        )
        assert rc == 0, err
        for s in data.filter(body=body):
            again = out / Path(s.meta["image"]).name
            assert np.array_equal(read_image_raw(again), s.image)
            truth = read_truth(again)
            assert set(truth) == set(s.truth)
            for k in truth:
                assert _layer_equal(truth[k], s.truth[k]), (body, s.meta["name"], k)


def test_rerun_is_byte_identical(ref, tmp_path, capsys):
    _make(capsys, tmp_path / "again")
    assert tree(tmp_path / "again") == tree(ref)


# ---------------------------------------------------------------------------------------------------
# interruption and resume


def _start(cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    env.pop("SPCWARP_DEBUG", None)
    cmd = [sys.executable, "-m", "spcwarp.cli.main", "dataset", "make", "--out", "ds", *ARGS]
    return subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_sigkill_mid_run_then_resume_equals_an_uninterrupted_run(ref, tmp_path, capsys):
    proc = _start(tmp_path)
    part = tmp_path / ".ds.partial"
    t0 = time.monotonic()
    while not any(part.glob("bodies/*/images/Camera_*.json")):
        if proc.poll() is not None:
            pytest.fail(f"dataset make ended (rc {proc.returncode}) before the kill: {proc.communicate()[1]}")
        if time.monotonic() - t0 > 120:
            proc.kill()
            pytest.fail("no view finished in time")
        time.sleep(0.02)
    proc.kill()
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert not (tmp_path / "ds").exists() and part.is_dir()
    done = list(part.glob("bodies/*/images/Camera_*.json"))
    assert 1 <= len(done) < 12
    assert not (part / "index.jsonl").exists() and not (part / "dataset.json").exists()
    # what a kill in the middle of a write leaves behind
    images = sorted(part.glob("bodies/*/images"))[-1]
    (images / f".Camera_0003.png.0123abcd{TEMP_TAG}.png").write_bytes(b"half an image")
    (part / f".index.jsonl.4567cdef{TEMP_TAG}.jsonl").write_bytes(b"half an index")
    (tmp_path / f".ds.89abcdef{PARTIAL_TAG}").mkdir()
    _make(capsys, tmp_path / "ds", "--resume")
    assert tree(tmp_path / "ds") == tree(ref)
    assert not part.exists()
    no_strays(tmp_path)


SMALL = DatasetSettings(bodies=2, views=3, image_size=(24, 24), subdivisions=2, terrain_cells=16)


def test_interrupt_keeps_finished_views_and_resume_repeats_none(tmp_path):
    calls = []

    def stop_after_three(n):
        calls.append(n)
        if n == 3:  # one writer behind a queue of one: view 1 is written, view 2 may be
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as info:
        make_dataset(
            tmp_path / "ds", SMALL, device="cpu", batch=1, queue_depth=1, writers=1, on_view=stop_after_three
        )
    part = partial_directory(tmp_path / "ds")
    assert str(part) in info.value.note and not (tmp_path / "ds").exists()
    kept = sorted(p.name for p in part.glob("bodies/*/images/*.json"))
    assert 1 <= len(kept) <= 2
    with pytest.raises(SpcwarpError, match="cannot resume"):
        make_dataset(
            tmp_path / "ds", DatasetSettings(**{**SMALL.__dict__, "seed": 1}), device="cpu", resume=True
        )
    report = make_dataset(tmp_path / "ds", SMALL, device="cpu", resume=True)
    assert report.rendered == 6 - len(kept)  # nothing rendered twice, nothing lost
    fresh = make_dataset(tmp_path / "fresh", SMALL, device="cpu")
    assert fresh.rendered == 6 and tree(tmp_path / "ds") == tree(tmp_path / "fresh")
    # resuming a finished dataset renders nothing and changes nothing
    before = tree(tmp_path / "ds")
    assert make_dataset(tmp_path / "ds", SMALL, device="cpu", resume=True).rendered == 0
    assert tree(tmp_path / "ds") == before
    no_strays(tmp_path)


def test_output_rules(tmp_path, capsys):
    tiny = ["--bodies", "1", "--views", "1", "--image-size", "16", "--kinds", "terrain", "--device", "cpu"]
    tiny += ["--terrain-cells", "8", "--quiet"]
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    before = tree(mine)
    rc, _, err = run(capsys, "dataset", "make", "--out", mine, "--overwrite", *tiny)
    one_error(rc, err, str(mine), "not a spcwarp-dataset output")
    assert tree(mine) == before
    ds = tmp_path / "ds"
    assert run(capsys, "dataset", "make", "--out", ds, *tiny)[0] == 0
    rc, _, err = run(capsys, "dataset", "make", "--out", ds, *tiny, "--seed", "5")
    one_error(rc, err, str(ds), "--overwrite")
    rc, _, err = run(capsys, "dataset", "make", "--out", ds, *tiny, "--seed", "5", "--resume")
    one_error(rc, err, "cannot resume")
    assert run(capsys, "dataset", "make", "--out", ds, *tiny, "--seed", "5", "--overwrite")[0] == 0
    assert json.loads((ds / "dataset.json").read_text())["options"]["seed"] == 5
    rc, out, err = run(capsys, "dataset", "info", ds, "--json")
    assert rc == 0 and json.loads(out)["counts"]["views"] == 1
    few = tmp_path / "few"
    rc, out, err = run(
        capsys, "dataset", "make", "--out", few, *tiny[:-1], "--layers", "range,face", "--json"
    )
    assert rc == 0 and json.loads(out)["views"] == 1
    sample = spcwarp.dataset.open(few)[0]
    assert sorted(sample.truth) == ["face", "range"] and sample.meta["incidence_deg"] is not None
    assert sorted(p.name for p in (few / "bodies" / "body_0000" / "images").iterdir()) == [
        "Camera_0000.json", "Camera_0000.png", "Camera_0000.truth.face.tif", "Camera_0000.truth.range.exr",
    ]  # fmt: skip
    no_strays(tmp_path)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--kinds", "comet"], "--kinds: unknown kind 'comet'"),
        (["--incidence", "70,30"], "--incidence: must satisfy MIN <= MAX"),
        (["--photometry", "hapke"], "--photometry"),
        (["--bodies", "0"], "--bodies"),
        (["--albedo-variation", "0,1"], "--albedo-variation"),
        (["--layers", "range,bogus"], "--layers: unknown truth layer(s) bogus"),
    ],
)
def test_bad_options_are_one_line(tmp_path, capsys, args, needle):
    rc, _, err = run(capsys, "dataset", "make", "--out", tmp_path / "ds", "--device", "cpu", *args)
    one_error(rc, err, needle)
    assert not (tmp_path / "ds").exists()
    no_strays(tmp_path)


# ---------------------------------------------------------------------------------------------------
# drawing bodies, batches


def test_a_body_depends_only_on_the_seed_its_index_and_the_ranges():
    three = DatasetSettings(bodies=3, image_size=(64, 64))
    five = DatasetSettings(bodies=5, image_size=(64, 64))
    assert draw_body(three, 2) == draw_body(five, 2)
    other = draw_body(DatasetSettings(bodies=3, image_size=(64, 64), seed=1), 2)
    assert other.seed != draw_body(three, 2).seed
    s = DatasetSettings(gain=(2000, 2000), read_noise=(1, 1), photometry=("lambert",))
    spec = draw_body(s, 0)
    assert (
        spec.sensor.gain == 2000.0 and spec.sensor.read_noise == 1.0 and spec.photometric_model == "lambert"
    )
    lo, hi = spec.campaign.range_m
    assert hi == pytest.approx(1.5 * lo)


def test_render_batch_equals_render_view(device):
    scene = make_scene(
        "rubble-pile", seed=3, resolution=2, campaign=Campaign(n_images=3, image_size=(24, 20))
    )
    bvh = scene.body.bvh(device, origin="center")
    settings = RenderSettings(samples=2, truth_layers=(*DISK_TRUTH_LAYERS, "face", "coverage", "shadow_code"))
    batch = render_batch(bvh, scene.views, [0, 1, 2], settings=settings)
    for i, b in enumerate(batch):
        one = render_view(bvh, scene.views[i], settings=settings, index=i)
        assert np.array_equal(b.dn, one.dn) and np.array_equal(b.image, one.image)
        assert b.meta.to_dict() == one.meta.to_dict()
        for k in settings.truth_layers:
            assert _layer_equal(b.truth[k], one.truth[k]), k


# ---------------------------------------------------------------------------------------------------
# the loader


def test_loader_arrays_and_filters(ref):
    data = spcwarp.dataset.open(ref)
    assert len(data) == 12 and len(data[2:5]) == 3
    s = data[0]
    assert s.image.shape == (64, 64) and s.image.dtype == np.uint16
    assert s.truth["point"].dtype == np.float64 and s.truth["normal"].shape == (64, 64, 3)
    assert s.truth["visible"].dtype == np.bool_
    terrain = data.filter(kind="terrain")
    assert len(terrain) == 4 and {r["kind"] for r in terrain.records} == {"terrain"}
    inc = sorted(r["incidence_deg"] for r in data.records)
    mid = inc[6]
    low = data.filter(incidence=(None, mid))
    assert len(low) == 7 and all(r["incidence_deg"] <= mid for r in low.records)
    ranges = sorted(r["range_m"] for r in data.records)
    near = data.filter(range=(ranges[0], ranges[3]), kind=["terrain", "elongated", "rubble-pile"])
    assert len(near) == 4
    assert data.with_layers(())[0].truth == {}


def test_torch_wrapper(ref):
    torch = pytest.importorskip("torch")
    views = spcwarp.dataset.open(ref, layers=("range", "normal")).torch()
    item = views[0]
    assert len(views) == 12 and item["image"].shape == (1, 64, 64) and item["normal"].shape == (3, 64, 64)
    assert item["image"].dtype == torch.float32 and item["meta"]["sample"] == 0


def test_open_refuses_a_folder_that_is_not_a_dataset(tmp_path):
    with pytest.raises(SpcwarpError, match="not a finished spcwarp dataset"):
        spcwarp.dataset.open(tmp_path)
