"""Faults of ``spcwarp project iterate --executor ray`` on a small local Ray cluster (CPU, dashboard and
authentication off): a worker killed in the middle of a round, the driver and its process group killed
in the middle of a round and resumed. Every run must end with the catalog, maps and scores of an
uninterrupted run of the local executor, bit for bit: nothing lost, nothing done twice, nothing that
depends on which worker ran a group or how groups were bundled into tasks."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from spcwarp.cli.main import main
from spcwarp.io.lmapfile import read_lmap

ROOT = Path(__file__).resolve().parents[1]
ray = None  # imported by the cluster fixture (the tests that need Ray are skipped without it)
ROUNDS = ("--rounds", "2", "--map-iterations", "2", "--group-size", "1", "--device", "cpu")
ENV = {"RAY_AUTH_MODE": "disabled", "RAY_USAGE_STATS_ENABLED": "0"}


def _run(*args: str) -> int:
    try:
        return main([str(a) for a in args])
    except SystemExit as exc:
        return int(exc.code or 0)


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> dict:
    """A tiled project (4 landmarks, 8 images) and an uninterrupted local run of it."""
    d = tmp_path_factory.mktemp("rayf")
    scene = d / "t.usda"
    make = "scene make terrain --size 100 --resolution 0.5 --roughness 2 --images 8 --image-size 96 --gsd 1"
    assert _run(*make.split(), "--out", scene, "--focal-length", "0.012", "--emission", "5,35") == 0
    assert _run("render", scene, "--out", d / "r", "--device", "cpu") == 0
    perturb = "--pointing-mrad 1 --position-frac 0.005 --seed 2"
    assert _run("campaign", "perturb", d / "r", "--out", d / "n", *perturb.split()) == 0
    plane = d / "plane.obj"
    s = 200.0
    trimesh.Trimesh([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]], [[0, 1, 2], [0, 2, 3]]).export(plane)
    tiled = d / "tiled"
    assert _run("project", "init", tiled, "--images", d / "n", "--shape", plane) == 0
    tile = ("--scale", "1", "--half-size", "10", "--max-maps", "4", "--device", "cpu")
    assert _run("project", "tile", tiled, *tile) == 0
    ref = d / "ref"
    shutil.copytree(tiled, ref)
    assert _run("project", "iterate", ref, *ROUNDS) == 0
    return {"dir": d, "scene": scene, "tiled": tiled, "ref": ref}


def _copy(project: dict, name: str) -> Path:
    work = project["dir"] / name
    shutil.copytree(project["tiled"], work)
    return work


def _tables(work: Path) -> dict:
    """Everything the catalog knows, less wall-clock times and attempt counts."""
    con = sqlite3.connect(f"file:{work / 'catalog.sqlite'}?mode=ro", uri=True)
    try:
        out = {
            "images": con.execute("SELECT * FROM images ORDER BY id").fetchall(),
            "landmarks": con.execute("SELECT * FROM landmarks ORDER BY id").fetchall(),
            "observations": con.execute(
                "SELECT * FROM observations ORDER BY round, landmark_id, image_id"
            ).fetchall(),
            "settings": con.execute(
                "SELECT * FROM project WHERE key != 'images_dir' ORDER BY key"
            ).fetchall(),
        }
        rounds = []
        for r, st, summary in con.execute("SELECT round, status, summary FROM rounds ORDER BY round"):
            s = json.loads(summary)
            s.pop("seconds", None)
            rounds.append((r, st, s))
        out["rounds"] = rounds
        tasks = con.execute("SELECT name FROM sqlite_master WHERE name = 'task_results'").fetchone()
        out["task_results"] = con.execute("SELECT COUNT(*) FROM task_results").fetchone()[0] if tasks else 0
    finally:
        con.close()
    return out


def _maps(work: Path) -> dict:
    out = {}
    for p in sorted((work / "maps").rglob("*.lmap")):
        lm = read_lmap(p)
        out[str(p.relative_to(work))] = (lm.center, lm.heights, lm.albedo, lm.valid, lm.sigma_h, lm.slopes)
    return out


def _assert_same(work: Path, ref: Path, rounds: tuple[int, ...] | None = None) -> None:
    a, b = _tables(work), _tables(ref)
    if rounds is not None:  # compare only these rounds (a shorter run against the reference)
        b["observations"] = [o for o in b["observations"] if o[0] in rounds]
        b["rounds"] = [r for r in b["rounds"] if r[0] in rounds]
        for key in ("images", "landmarks", "settings"):  # these hold the later round's state
            a.pop(key), b.pop(key)
    assert a == b
    ma, mb = _maps(work), _maps(ref)
    if rounds is not None:
        mb = {k: v for k, v in mb.items() if any(f"r{r:03d}" in k for r in (0, *rounds))}
    assert ma.keys() == mb.keys()
    for k in ma:
        for x, y in zip(ma[k], mb[k], strict=True):
            assert (x is None and y is None) or np.array_equal(x, y), k


class _Shuffled:
    """An executor that runs the groups last first, each on images and a shape of its own (as a
    fresh worker that got them through the object store would)."""

    def run_blocks(self, inputs, tasks, done):
        from spcwarp.project.spc import RoundImages, landmark_block

        shared = inputs.for_workers()
        for t in reversed(tasks):
            images = RoundImages(inputs.pixels, shared.metas, device="cpu")
            done(t, landmark_block(t.maps, t.indices, images, shared.shape, context=shared.context))


def test_groups_run_in_any_order_on_fresh_workers_give_the_local_result(project):
    from spcwarp.project.spc import IterateSettings
    from spcwarp.project.work import iterate_project

    work = _copy(project, "shuffled")
    out = iterate_project(
        work, IterateSettings(rounds=2, map_iterations=2, group_size=1), device="cpu", executor=_Shuffled()
    )
    assert [s["tasks"] for s in out] == [{"groups": 4, "reused": 0, "ran": 4}] * 2
    _assert_same(work, project["ref"])


@pytest.fixture(scope="module")
def cluster():
    global ray
    ray = pytest.importorskip("ray")
    old = {k: os.environ.get(k) for k in ENV}
    os.environ.update(ENV)
    _reset_auth()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        _reset_auth()


def _reset_auth() -> None:
    """Make Ray read RAY_AUTH_MODE again (it caches the mode when first asked)."""
    try:
        from ray._private.authentication_test_utils import reset_auth_token_state
    except ImportError:  # older Ray: no token authentication to turn off
        return
    reset_auth_token_state()


def test_a_worker_killed_mid_round_changes_nothing(project, cluster):
    from spcwarp.project.executor import RayExecutor, RaySettings
    from spcwarp.project.spc import IterateSettings
    from spcwarp.project.work import iterate_project

    settings = IterateSettings(rounds=2, map_iterations=2, group_size=1)
    killed = []

    def strike(finished: int, total: int) -> None:
        # the first result of round 1: each actor has 2 of the 4 tasks in flight, so actor 0 has at
        # least one left, running or queued, when it dies
        if not killed and finished < total:
            os.kill(first_pid, signal.SIGKILL)
            killed.append(first_pid)

    work = _copy(project, "killed-worker")
    with RayExecutor(RaySettings(workers=2, device="cpu", in_flight=2), on_result=strike) as ex:
        first_pid = ex.workers()[0]["pid"]
        out = iterate_project(work, settings, device="cpu", executor=ex)
        pids = {w["pid"] for w in ex.workers()}
    assert killed and killed[0] not in pids  # the worker was restarted in a new process
    assert [s["tasks"]["ran"] for s in out] == [4, 4]
    _assert_same(work, project["ref"])
    assert _tables(work)["task_results"] == 0  # committed rounds leave no task results behind

    # bundling groups into tasks and the worker that ran them change nothing either
    one = _copy(project, "bundled")
    with RayExecutor(RaySettings(workers=2, device="cpu", groups_per_task=3)) as ex:
        iterate_project(one, IterateSettings(rounds=1, map_iterations=2, group_size=1), executor=ex)
    _assert_same(one, project["ref"], rounds=(1,))


def test_driver_killed_mid_round_resumes_to_the_uninterrupted_result(project, cluster):
    ray.shutdown()  # the driver starts (and takes down with it) a cluster of its own
    work = _copy(project, "killed-driver")
    env = dict(os.environ, PYTHONPATH=str(ROOT), **ENV)
    cmd = [sys.executable, "-m", "spcwarp.cli.main", "project", "iterate", str(work), *ROUNDS]
    ray_args = ["--executor", "ray", "--workers", "2", "--json"]
    proc = subprocess.Popen(
        cmd + ray_args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    db = work / "catalog.sqlite"

    def stored() -> tuple[int, int]:
        """(task results stored, rounds done)."""
        if not db.exists():
            return 0, 0
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            has = con.execute("SELECT name FROM sqlite_master WHERE name = 'task_results'").fetchone()
            n = con.execute("SELECT COUNT(*) FROM task_results").fetchone()[0] if has else 0
            done = con.execute("SELECT COUNT(*) FROM rounds WHERE status = 'done'").fetchone()[0]
            return int(n), int(done)
        except sqlite3.OperationalError:
            return 0, 0
        finally:
            con.close()

    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and stored()[0] == 0:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and everything it started
    proc.wait()
    n, done = stored()
    assert n > 0 and done < 2, "the kill did not land in the middle of a round"
    left = 2 - done
    rerun = [*cmd[:6], "--rounds", str(left), *ROUNDS[2:], *ray_args]
    res = subprocess.run(rerun, env=env, capture_output=True, text=True, timeout=150)
    assert res.returncode == 0, res.stderr[-2000:]
    summaries = json.loads(res.stdout)
    first = summaries[0]["tasks"]
    assert first["reused"] >= 1 and first["reused"] + first["ran"] == first["groups"] == 4, first
    _assert_same(work, project["ref"])
    # and the scores of the solution are those of the uninterrupted run
    from spcwarp.project.work import score_project

    a = score_project(work, project["scene"], device="cpu")
    b = score_project(project["ref"], project["scene"], device="cpu")
    assert json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True, default=str)
