"""The SQLite project catalog (spcwarp.io.catalog): exact round trips of every table, idempotent steps,
all-or-nothing transactions (also under SIGKILL), the schema check, bad files and a busy second writer."""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from spcwarp.core.camera import Camera
from spcwarp.core.errors import InputFileError, OutputError, SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.io.catalog import (
    APPLICATION_ID,
    CATALOG_NAME,
    SCHEMA_VERSION,
    Catalog,
    ImageRecord,
    LandmarkRecord,
    ObservationTable,
    catalog_path,
)

ROOT = Path(__file__).resolve().parents[1]


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[2] *= -1
    return q


def _camera(rng: np.random.Generator) -> Camera:
    return Camera(
        rng.normal(size=3) * 1234.5678901,
        _rotation(rng),
        0.1 + rng.random() * 1e-3,
        1e-5 * (1 + rng.random()),
        64,
        48,
        (31.0 + rng.random(), 23.0 + rng.random()),
    )


def _same_camera(a: Camera, b: Camera) -> bool:
    return (
        np.array_equal(a.position, b.position)
        and np.array_equal(a.axes, b.axes)
        and a.focal_length == b.focal_length
        and a.pixel_pitch == b.pixel_pitch
        and (a.width, a.height) == (b.width, b.height)
        and a.principal_point == b.principal_point
    )


@pytest.fixture()
def cat(tmp_path):
    c = Catalog.create(tmp_path / CATALOG_NAME, {"unit": "m"})
    yield c
    c.close()


def _images(rng, n, start=0):
    return [
        ImageRecord(
            f"Camera_{start + k:04d}", f"Camera_{start + k:04d}.png", k * 10.1, _camera(rng), 5.0, 1e-4
        )
        for k in range(n)
    ]


def _landmarks(rng, n):
    return [
        LandmarkRecord(f"AA{k + 1:04d}", f"maps/AA{k + 1:04d}.npz", rng.normal(size=3) * 987.654321, 0.5, 49)
        for k in range(n)
    ]


# -- files ----------------------------------------------------------------------------------------------
def test_create_settings_and_reopen(tmp_path):
    path = catalog_path(tmp_path / "work")
    settings = {
        "unit": "km",
        "shape": tmp_path / "shape.obj",  # a path is stored as a string
        "images_dir": "images",
        "rotation": {"ra_deg": 11.35, "dec_deg": 17.22, "rate_rad_s": 3.3e-4, "phase_rad": 0.1 / 3},
        "n": np.int64(3),
    }
    with Catalog.create(path, settings) as c:
        assert c.path == path
        c.update_settings({"unit": "m", "extra": [1, 2]})
    with Catalog.open(path) as c:
        got = c.settings()
        assert got["unit"] == "m" and got["extra"] == [1, 2] and got["n"] == 3
        assert got["shape"] == os.fspath(tmp_path / "shape.obj")
        assert got["rotation"]["phase_rad"] == 0.1 / 3  # exact through JSON
        assert c.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert c.db.execute("PRAGMA foreign_keys").fetchone()[0] == 1
        assert c.db.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
        assert c.db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert [p.name for p in path.parent.iterdir() if ".spcwarp-tmp" in p.name] == []


def test_create_never_replaces_and_refuses_bad_settings(tmp_path):
    path = tmp_path / CATALOG_NAME
    Catalog.create(path, {}).close()
    before = path.read_bytes()
    with pytest.raises(OutputError, match="exists"):
        Catalog.create(path, {"unit": "m"})
    assert path.read_bytes() == before
    with pytest.raises(SpcwarpError, match="'bad'"):
        Catalog.create(tmp_path / "other.sqlite", {"bad": float("nan")})
    with pytest.raises(SpcwarpError, match="'obj'"):
        Catalog.create(tmp_path / "other.sqlite", {"obj": object()})
    assert not (tmp_path / "other.sqlite").exists()


@pytest.mark.parametrize(
    "kind, message",
    [
        ("missing", "no such catalog file"),
        ("folder", "is a folder"),
        ("text", "not an SQLite database"),
        ("empty", "not an SQLite database"),
        ("other-sqlite", "another program"),
        ("no-schema", "no valid spcwarp_schema"),
        ("newer", "schema version 2 is newer"),
        ("truncated", "damaged|not an SQLite|no valid"),
    ],
)
def test_bad_files_give_one_clear_error(tmp_path, kind, message):
    path = tmp_path / "catalog.sqlite"
    if kind == "folder":
        path.mkdir()
    elif kind == "text":
        path.write_text("x,y,z\n1,2,3\n")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "other-sqlite":
        db = sqlite3.connect(path)
        db.execute("CREATE TABLE t (x)")
        db.commit()
        db.close()
    elif kind in ("no-schema", "newer", "truncated"):
        Catalog.create(path, {"unit": "m"}).close()
        db = sqlite3.connect(path)
        if kind == "no-schema":
            db.execute("DROP TABLE spcwarp_schema")
        elif kind == "newer":
            db.execute("UPDATE spcwarp_schema SET version = 2")
            db.execute("PRAGMA user_version = 2")
        db.commit()
        db.close()
        if kind == "truncated":
            data = path.read_bytes()
            path.write_bytes(data[:100] + b"\x00" * 50 + data[150 : len(data) // 2])
    with pytest.raises(InputFileError, match=message) as info:
        Catalog.open(path)
    text = str(info.value)
    assert "\n" not in text and text.startswith(str(path))


# -- tables ---------------------------------------------------------------------------------------------
def test_images_round_trip_exactly(cat):
    rng = np.random.default_rng(1)
    recs = _images(rng, 5)
    recs[2] = ImageRecord(
        "Camera_0002", "sub/Camera_0002.fits", 1 / 3, _camera(rng), math.inf, 2e-5 / 3, flags=5
    )
    ids = cat.add_images(recs)
    assert ids == [1, 2, 3, 4, 5]
    back = cat.images()
    assert [b.id for b in back] == ids
    for a, b in zip(recs, back, strict=True):
        assert (a.name, a.file, a.time_s, a.sigma_position_m, a.sigma_pointing_rad, a.flags) == (
            b.name,
            b.file,
            b.time_s,
            b.sigma_position_m,
            b.sigma_pointing_rad,
            b.flags,
        )
        assert _same_camera(a.nominal_camera, b.nominal_camera) and _same_camera(b.camera, b.nominal_camera)
    new = {"Camera_0001": _camera(rng), 4: _camera(rng)}
    cat.update_cameras(new, round=3)
    back = {b.name: b for b in cat.images()}
    assert _same_camera(back["Camera_0001"].camera, new["Camera_0001"])
    assert _same_camera(back["Camera_0003"].camera, new[4])
    assert _same_camera(back["Camera_0001"].nominal_camera, recs[1].nominal_camera)  # nominal kept
    assert back["Camera_0001"].round_updated == 3 and back["Camera_0000"].round_updated == 0
    with pytest.raises(SpcwarpError, match="no image named 'nope'"):
        cat.update_cameras({"Camera_0000": _camera(rng), "nope": _camera(rng)})
    assert _same_camera(cat.images()[0].camera, recs[0].nominal_camera)  # all or none
    with pytest.raises(SpcwarpError, match="already in the catalog"):
        cat.add_images(_images(rng, 1, start=4))
    with pytest.raises(SpcwarpError, match="more than once"):
        cat.add_images(_images(rng, 1, start=9) * 2)
    assert len(cat.images()) == 5


def test_landmarks_round_trip_exactly(cat):
    rng = np.random.default_rng(2)
    recs = _landmarks(rng, 4)
    cov = rng.normal(size=(3, 3))
    recs[1] = LandmarkRecord(
        "AA0002", "maps\\AA0002.npz", [1 / 3, 2 / 7, -1e-17], 0.123456789, 7, covariance=cov @ cov.T, flags=2
    )
    lm = LMap(center=[1.0, 2.0, 3.0], axes=np.eye(3), scale=0.25, half_size=4, name="AB0001")
    recs.append(LandmarkRecord.from_lmap(lm, "maps/AB0001.npz", round=2))
    ids = cat.add_landmarks(recs)
    back = cat.landmarks()
    assert [b.id for b in back] == ids
    for a, b in zip(recs, back, strict=True):
        assert np.array_equal(a.center, b.center) and np.array_equal(a.position, b.position)
        assert (a.name, a.map_file, a.scale, a.half_size, a.status, a.flags) == (
            b.name,
            b.map_file,
            b.scale,
            b.half_size,
            b.status,
            b.flags,
        )
        assert (a.covariance is None and b.covariance is None) or np.array_equal(a.covariance, b.covariance)
    assert back[1].map_file == "maps/AA0002.npz" and back[-1].round_created == 2
    pos = rng.normal(size=(2, 3)) * 1e3 + np.array([1e-9, 0.0, 7 / 3])
    covs = np.stack([np.eye(3) * 1 / 3, np.eye(3) * 2e-7])
    cat.set_landmark_positions(["AA0001", ids[2]], pos, covariances=covs, round=4)
    got = {b.name: b for b in cat.landmarks()}
    assert np.array_equal(got["AA0001"].position, pos[0]) and np.array_equal(got["AA0003"].position, pos[1])
    assert np.array_equal(got["AA0003"].covariance, covs[1]) and got["AA0003"].round_updated == 4
    assert np.array_equal(got["AA0001"].center, recs[0].center)  # the centre V is kept
    cat.set_landmark_positions([ids[1]], [[9.0, 9.0, 9.0]], round=5)  # covariance left as it was
    assert np.array_equal(cat.landmarks()[1].covariance, recs[1].covariance)
    cat.set_landmark_status(["AA0004"], "rejected", round=5)
    assert [b.name for b in cat.landmarks(status="rejected")] == ["AA0004"]
    with pytest.raises(SpcwarpError, match="no landmark with id 99"):
        cat.set_landmark_positions([ids[0], 99], np.zeros((2, 3)), round=6)
    assert np.array_equal(cat.landmarks()[0].position, pos[0])
    with pytest.raises(SpcwarpError, match="relative to the project folder"):
        LandmarkRecord("AC0001", "/abs/AC0001.npz", [0, 0, 0], 1.0, 3)
    with pytest.raises(SpcwarpError, match="center"):
        LandmarkRecord("AC0001", "m.npz", [0, np.nan, 0], 1.0, 3)
    with pytest.raises(SpcwarpError, match="finite"):
        cat.set_landmark_positions([ids[0]], [[0.0, np.inf, 0.0]], round=6)


def _observations(rng, lm_ids, im_ids, frac=0.6):
    pairs = [(a, b) for a in lm_ids for b in im_ids if rng.random() < frac]
    n = len(pairs)
    a = rng.normal(size=(n, 2, 2))
    info = a @ a.transpose(0, 2, 1) + np.eye(2)
    pred = rng.random((n, 2)) * 64
    pred[::3] = np.nan
    return ObservationTable(
        [p[0] for p in pairs],
        [p[1] for p in pairs],
        rng.random((n, 2)) * 64,
        predicted=pred,
        information=info,
        correlation=np.where(rng.random(n) < 0.2, np.nan, rng.random(n)),
        flags=rng.integers(0, 8, n),
        used=rng.random(n) < 0.8,
    )


def _same_rows(a: ObservationTable, b: ObservationTable) -> bool:
    order = np.lexsort((a.image_id, a.landmark_id))
    a = a.select(order)
    return all(
        np.array_equal(
            getattr(a, k), getattr(b, k), equal_nan=k not in ("landmark_id", "image_id", "flags", "used")
        )
        for k in (
            "landmark_id",
            "image_id",
            "measured",
            "predicted",
            "information",
            "correlation",
            "flags",
            "used",
        )
    )


def test_observations_round_trip_exactly_per_round(cat):
    rng = np.random.default_rng(3)
    im = cat.add_images(_images(rng, 6))
    lm = cat.add_landmarks(_landmarks(rng, 5))
    r1, r2 = _observations(rng, lm, im), _observations(rng, lm, im)
    assert cat.replace_observations(1, r1) == len(r1)
    assert cat.replace_observations(2, r2) == len(r2)
    assert _same_rows(r1, cat.observations(1)) and _same_rows(r2, cat.observations(2))
    every = cat.observations()
    assert len(every) == len(r1) + len(r2) and every.round.tolist() == [1] * len(r1) + [2] * len(r2)
    assert cat.observation_rounds() == [1, 2]
    r1b = _observations(rng, lm[:2], im[:3], frac=1.0)
    cat.replace_observations(1, r1b)  # round 1 replaced, round 2 untouched
    assert _same_rows(r1b, cat.observations(1)) and _same_rows(r2, cat.observations(2))
    cat.replace_observations(1, ObservationTable.empty())
    assert len(cat.observations(1)) == 0 and cat.observation_rounds() == [2]
    assert len(cat.observations(7)) == 0
    bad = ObservationTable([lm[0], 999], [im[0], im[1]], [[1.0, 2.0], [3.0, 4.0]])
    with pytest.raises(SpcwarpError, match="landmark id 999"):
        cat.replace_observations(2, bad)
    with pytest.raises(SpcwarpError, match="repeats"):
        cat.replace_observations(2, ObservationTable([lm[0]] * 2, [im[0]] * 2, np.zeros((2, 2))))
    assert _same_rows(r2, cat.observations(2))  # failed replaces change nothing
    with pytest.raises(SpcwarpError, match="symmetric"):
        ObservationTable([1], [1], [[0.0, 0.0]], information=[[[1.0, 0.5], [0.0, 1.0]]])
    with pytest.raises(SpcwarpError, match="measured"):
        ObservationTable([1], [1], [[0.0, 0.0, 0.0]])


def test_steps_are_idempotent_and_recorded(cat):
    assert cat.step_status("correlate", 1) is None
    assert cat.begin_step("correlate", 1) is True
    assert cat.begin_step("correlate", 1) is True  # a run that died: begun again, redone
    assert cat.status()["running_steps"] == [[1, "correlate"]]
    with pytest.raises(SpcwarpError, match="not begun"):
        cat.finish_step("solve", 1)
    cat.finish_step("correlate", 1, {"observations": 12, "rms_px": float("nan")})
    assert cat.begin_step("correlate", 1) is False and cat.step_status("correlate", 1) == "done"
    with pytest.raises(SpcwarpError, match="done already"):
        cat.finish_step("correlate", 1)
    assert cat.begin_step("correlate", 2) is True  # another round is another step
    cat.record_round(1, status="running")
    assert cat.status()["running_rounds"] == [1] and cat.status()["last_round"] is None
    cat.record_round(1, {"camera_rms_px": 0.25, "landmark_rms_m": 0.1})
    hist = cat.history()
    assert [h["round"] for h in hist] == [1, 2]
    h1 = hist[0]
    assert h1["status"] == "done" and h1["finished"] is not None and h1["started"] <= h1["finished"]
    assert h1["summary"] == {"camera_rms_px": 0.25, "landmark_rms_m": 0.1}
    [step] = h1["steps"]
    assert step["name"] == "correlate" and step["attempts"] == 2 and step["status"] == "done"
    assert step["summary"] == {"observations": 12, "rms_px": None, "nonfinite": ["rms_px"]}
    assert hist[1]["status"] is None and hist[1]["steps"][0]["status"] == "running"
    s = cat.status()
    assert s["last_round"] == 1 and s["last_summary"]["camera_rms_px"] == 0.25
    assert s["running_steps"] == [[2, "correlate"]] and s["running_rounds"] == []
    with pytest.raises(SpcwarpError, match="round status"):
        cat.record_round(3, status="failed")
    with pytest.raises(SpcwarpError, match="round"):
        cat.begin_step("x", -1)


def test_a_failed_transaction_leaves_the_previous_state(cat):
    rng = np.random.default_rng(4)
    im = cat.add_images(_images(rng, 3))
    lm = cat.add_landmarks(_landmarks(rng, 3))
    r1 = _observations(rng, lm, im, frac=1.0)
    cat.replace_observations(1, r1)
    cat.begin_step("solve", 1)
    before = (cat.landmarks(), cat.settings(), cat.status())

    with pytest.raises(KeyboardInterrupt):
        with cat.transaction():
            cat.replace_observations(1, _observations(rng, lm[:1], im, frac=1.0))
            cat.set_landmark_positions(lm, np.zeros((3, 3)), round=1)
            cat.add_images(_images(rng, 2, start=10))
            cat.finish_step("solve", 1)
            cat.update_settings({"unit": "km"})
            raise KeyboardInterrupt  # Ctrl-C half-way
    assert _same_rows(r1, cat.observations(1))
    assert [lm_.position.tolist() for lm_ in cat.landmarks()] == [b.position.tolist() for b in before[0]]
    assert cat.settings() == before[1] and cat.status() == before[2] and len(cat.images()) == 3
    assert cat.step_status("solve", 1) == "running"

    with cat.transaction():  # a failing inner block is rolled back alone
        cat.update_settings({"a": 1})
        with pytest.raises(SpcwarpError):
            with cat.transaction():
                cat.update_settings({"b": 2})
                cat.set_landmark_positions([12345], np.zeros((1, 3)), round=1)
    assert cat.settings()["a"] == 1 and "b" not in cat.settings()


def test_a_second_writer_waits_then_gets_a_clear_error_and_readers_go_on(tmp_path):
    path = tmp_path / CATALOG_NAME
    a = Catalog.create(path, {"unit": "m"})
    b = Catalog.open(path, timeout_s=0.2)
    try:
        with a.transaction():
            a.update_settings({"unit": "km"})
            assert b.settings()["unit"] == "m"  # a reader sees the last commit, without waiting
            t = time.perf_counter()
            with pytest.raises(SpcwarpError, match="busy") as info:
                b.update_settings({"unit": "cm"})
            assert time.perf_counter() - t >= 0.15 and "\n" not in str(info.value)
        assert b.settings()["unit"] == "km"
        b.update_settings({"unit": "cm"})  # free again
        assert a.settings()["unit"] == "cm"
    finally:
        a.close()
        b.close()
    with pytest.raises(SpcwarpError, match="closed"):
        a.settings()


_CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from spcwarp.io.catalog import Catalog, ObservationTable

    cat = Catalog.open(sys.argv[1])
    lm = [r.id for r in cat.landmarks()]
    im = [r.id for r in cat.images()]
    lid = np.repeat(lm, len(im))
    iid = np.tile(im, len(lm))
    n = len(lid)
    k = 0
    while True:
        k += 1
        rows = ObservationTable(lid, iid, np.full((n, 2), float(k)), correlation=np.full(n, float(k)))
        print(f"begin {k}", flush=True)
        t = time.perf_counter()
        with cat.transaction():
            cat.replace_observations(1, rows)
            cat.update_settings({"version": k})
        print(f"done {k} {time.perf_counter() - t}", flush=True)
    """
)


def test_sigkill_in_the_middle_of_replace_observations_leaves_old_or_new_rows(tmp_path):
    rng = np.random.default_rng(5)
    path = tmp_path / CATALOG_NAME
    with Catalog.create(path, {"version": 0}) as c:
        c.add_images(_images(rng, 250))
        c.add_landmarks(_landmarks(rng, 240))  # 60 000 rows per replace
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT
    )
    try:
        deadline = time.monotonic() + 60
        last_done, duration = 0, 0.1
        while time.monotonic() < deadline:
            line = child.stdout.readline()
            assert line, "the writer died on its own"
            word, k, *rest = line.split()
            if word == "done":
                last_done, duration = int(k), float(rest[0])
            elif word == "begin" and last_done >= 2:
                time.sleep(0.5 * duration)  # well inside the next transaction
                os.kill(child.pid, signal.SIGKILL)
                break
        else:
            pytest.fail("the writer made no progress")
        child.wait(10)
        assert child.returncode == -signal.SIGKILL
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    with Catalog.open(path) as c:
        assert c.db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        version = c.settings()["version"]
        assert version in (last_done, last_done + 1)
        obs = c.observations(1)
        assert len(obs) == 250 * 240
        assert np.all(obs.measured == float(version)) and np.all(obs.correlation == float(version))
        assert c.status()["observations"] == 250 * 240


def test_status_counts(cat):
    rng = np.random.default_rng(6)
    s = cat.status()
    assert s["images"] == 0 and s["landmarks"] == 0 and s["last_round"] is None and s["schema_version"] == 1
    im = cat.add_images(_images(rng, 2))
    lm = cat.add_landmarks(_landmarks(rng, 3))
    cat.set_landmark_status([lm[0]], "rejected", round=1)
    cat.replace_observations(0, _observations(rng, lm, im, frac=1.0))
    s = cat.status()
    assert (s["images"], s["landmarks"], s["observations"]) == (2, 3, 6)
    assert s["landmarks_by_status"] == {"active": 2, "rejected": 1} and s["observation_rounds"] == [0]
    assert json.loads(json.dumps(s)) == s  # JSON-ready for `project status --json`
