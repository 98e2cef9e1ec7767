"""GTM (Eq. 12): a synthetic closed body rebuilt from L-maps made on its truth mesh, at q = 32 and at the q
of the map scale; the kernel against the float64 reference; uncovered cells; seams; file round trips."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import trimesh

from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.gtm.build import GTMSettings, MapStack, build_gtm, chain, normal_offsets
from spcwarp.gtm.reference import normal_offsets_reference
from spcwarp.io.icq import read_icq, write_icq
from spcwarp.io.mesh import read_mesh, write_mesh
from spcwarp.lmap.grid import create_lmap, shape_bvh
from spcwarp.shape.icq import import_mesh, recover_icq, vertex_normals

R = 1000.0
"""Mean radius of the synthetic body, metres."""
SCALE = 25.0
"""L-map scale, metres per pixel: the ICQ spacing at q = 64 (R pi / 2 / 64 = 24.5 m)."""
HALF = 11
N_MAPS = 90


@functools.lru_cache(maxsize=1)
def body() -> TriangleMesh:
    """A closed, star-shaped body: a tri-axial ellipsoid-like radius with 12 Gaussian hills and pits of
    25 m (width 120 m), on an icosphere of 81920 triangles (edges ~ 16 m)."""
    ico = trimesh.creation.icosphere(subdivisions=6)
    d = np.asarray(ico.vertices)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rng = np.random.default_rng(1)
    r = R * (1 + 0.1 * d[:, 0] ** 2 - 0.05 * d[:, 2] ** 2)
    cs = rng.normal(size=(12, 3))
    cs /= np.linalg.norm(cs, axis=1, keepdims=True)
    for c in cs:
        ang = np.arccos(np.clip(d @ c, -1, 1)) * R
        r += rng.choice([-1, 1]) * 25.0 * np.exp(-(ang**2) / (2 * 120.0**2))
    return TriangleMesh(d * r[:, None], np.asarray(ico.faces))


def fib_dirs(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], 1)


@functools.lru_cache(maxsize=1)
def maps() -> tuple:
    """90 overlapping 23 x 23 maps at 25 m made on the truth body (heights by ray casting), sigma 0.5 m."""
    bvh = shape_bvh(body(), origin=np.zeros(3), device="cpu")
    n = 2 * HALF + 1
    return tuple(
        create_lmap(bvh, 1.2 * R * d, scale=SCALE, half_size=HALF, device="cpu").replace(
            sigma_h=np.full((n, n), 0.5)
        )
        for d in fib_dirs(N_MAPS)
    )


@functools.lru_cache(maxsize=4)
def truth_at(q: int) -> ShapeModel:
    """The truth body resampled on the ICQ directions at q (radial casting from the origin)."""
    return import_mesh(body().to_trimesh(), q, unit="m", center=np.zeros(3), device="cpu")


def start_model() -> ShapeModel:
    """The starting model: the truth at q = 8 (200 m cells; the hills are not resolved)."""
    return truth_at(8)


def radial_errors(model: ShapeModel) -> np.ndarray:
    """Radius of every distinct GTM vector minus that of the truth along the same direction, metres."""
    v, _ = model.distinct_vertices()
    t, _ = truth_at(model.q).distinct_vertices()
    return np.linalg.norm(v, axis=1) - np.linalg.norm(t, axis=1)


def test_chain():
    assert chain(512, 32) == [32, 64, 128, 256, 512]
    assert chain(64, 32) == [32, 64]
    assert chain(20, 32) == [20]
    with pytest.raises(ValueError, match="q: must be an integer"):
        chain(0, 32)


def test_normal_offsets_match_float64_reference(device):
    settings = GTMSettings()
    model = truth_at(16).in_unit("m")
    # the model seen 12 m too low: every covered vector must move out by about 12 m
    v, _ = model.distinct_vertices()
    index = np.unique(model.distinct_vertices()[1].reshape(-1), return_index=True)[1]
    nrm = vertex_normals(model).reshape(-1, 3)[index]
    v = v - 12.0 * nrm
    sel = list(maps()[:30])
    stack = MapStack(sel, settings, device)
    t, w, spread, pairs = normal_offsets(v, nrm, stack, settings)
    t_ref, w_ref, spread_ref = normal_offsets_reference(v, nrm, sel, settings)
    both = (w > 0) & (w_ref > 0)
    assert pairs > 0 and both.sum() > 500
    assert np.count_nonzero((w > 0) != (w_ref > 0)) <= 0.01 * both.sum()  # borderline pixels only
    np.testing.assert_allclose(t[both], t_ref[both], atol=2e-3)
    np.testing.assert_allclose(w[both], w_ref[both], rtol=1e-3)
    np.testing.assert_allclose(spread[both], spread_ref[both], atol=2e-2)
    assert 10.0 < float(np.median(t[both])) < 14.0


@pytest.mark.parametrize("q", [32, 64])
def test_gtm_of_a_closed_body(device, q):
    """Acceptance: RMS radial error <= 0.25 map scale at q = 32 and at the map-scale q = 64, volume
    within 0.5 % of the truth resampled at q, 6 q^2 + 2 distinct vectors at every stage."""
    start = start_model()
    res = build_gtm(list(maps()), start, q=q, device=device)
    m = res.model
    assert m.q == q and m.unit == "m"
    assert [s.q for s in res.stages] == chain(q, 32)
    assert res.covered_fraction == 1.0 and not res.uncovered.any()
    err = radial_errors(m)
    rms = float(np.sqrt(np.mean(err**2)))
    assert rms <= 0.25 * SCALE, rms
    # the starting model (densified q = 8) is not that good: the maps did the work
    start_err = np.linalg.norm(import_mesh(start.to_trimesh(), q, unit="m", center=np.zeros(3), device="cpu")
                               .distinct_vertices()[0], axis=1) - np.linalg.norm(truth_at(q).distinct_vertices()[0], axis=1)  # fmt: skip
    assert rms < 0.1 * float(np.sqrt(np.mean(start_err**2)))
    vol, vol_truth = m.to_mesh().volume(), truth_at(q).to_mesh().volume()
    assert abs(vol / vol_truth - 1) <= 0.005
    # seams: every label repeating a cube point holds exactly the same vector
    assert len(np.unique(m.vectors.reshape(-1, 3), axis=0)) == 6 * q * q + 2
    assert m.seam_report(rtol=0.0).max_difference == 0.0
    for st in res.stages:
        assert st.covered == 6 * st.q**2 + 2


def test_seams_at_every_stage_of_the_chain(device):
    res = build_gtm(
        list(maps()[:20]), start_model(), q=64, settings=GTMSettings(start_q=16, passes=1), device=device
    )
    assert [s.q for s in res.stages] == [16, 32, 64]
    for q in (16, 32):  # the intermediate models, rebuilt to look at them
        mid = build_gtm(
            list(maps()[:20]), start_model(), q=q, settings=GTMSettings(start_q=16, passes=1), device=device
        )
        assert len(np.unique(mid.model.vectors.reshape(-1, 3), axis=0)) == 6 * q * q + 2
    assert len(np.unique(res.model.vectors.reshape(-1, 3), axis=0)) == 6 * 64 * 64 + 2


def test_uncovered_cells_keep_the_previous_model_and_are_flagged(device):
    north = [lm for lm in maps() if lm.center[2] < 0.3 * R]  # leave the north cap without maps
    start = truth_at(32)
    shifted = ShapeModel(start.vectors * 0.99, "m")  # 1 % too small everywhere
    res = build_gtm(north, shifted, q=32, device=device)
    flags = res.uncovered
    assert 0.05 < flags.mean() < 0.4
    np.testing.assert_array_equal(res.model.vectors[flags], shifted.vectors[flags])
    dirs = shifted.vectors / np.linalg.norm(shifted.vectors, axis=-1, keepdims=True)
    assert np.all(dirs[flags][:, 2] > 0.0)  # only around the north cap
    err = radial_errors(res.model)
    _, index = res.model.distinct_vertices()
    covered = ~flags.reshape(-1)
    cov_ids = np.unique(index.reshape(-1)[covered])
    unc_ids = np.unique(index.reshape(-1)[~covered])
    cov_ids = np.setdiff1d(cov_ids, unc_ids)
    assert np.sqrt(np.mean(err[cov_ids] ** 2)) <= 0.25 * SCALE
    assert np.all(np.abs(err[unc_ids]) > 4.0)  # kept 1 % (about 10 m) low


def test_gtm_obj_icq_round_trip(tmp_path):
    res = build_gtm(list(maps()), start_model(), q=32, device="cpu")
    model = res.model.in_unit("km")
    obj = tmp_path / "gtm.obj"
    write_mesh(model, obj)
    back = recover_icq(read_mesh(obj), unit="km")
    assert back is not None and back.q == 32
    # the same labelling and the same vectors, bit for bit (OBJ written with round-trip decimals)
    np.testing.assert_array_equal(back.vectors, model.vectors)
    np.testing.assert_array_equal(back.triangles(), model.triangles())
    icq = tmp_path / "gtm.icq"
    write_icq(back, icq)
    np.testing.assert_array_equal(read_icq(icq, unit="km").vectors, back.vectors)  # exact
    ply = tmp_path / "gtm.ply"
    write_mesh(model, ply)
    back_ply = recover_icq(read_mesh(ply), unit="km")
    np.testing.assert_array_equal(back_ply.vectors, model.vectors)  # PLY written with float64 vertices


def make_project(work, lmaps, start: TriangleMesh):
    """A minimal project folder: the catalog with the landmarks, their map files, the starting shape."""
    from spcwarp.io.catalog import Catalog, LandmarkRecord, catalog_path
    from spcwarp.io.lmapfile import write_lmap

    work.mkdir()
    (work / "maps" / "r000").mkdir(parents=True)
    write_mesh(start, work / "start_shape.ply")
    records = []
    for k, lm in enumerate(lmaps):
        lm = lm.replace(name=f"AA{k:04d}")
        write_lmap(work / "maps" / "r000" / f"{lm.name}.lmap", lm)
        records.append(LandmarkRecord.from_lmap(lm, f"maps/r000/{lm.name}.lmap", round=0))
    with Catalog.create(catalog_path(work), {"unit": "m"}) as cat, cat.transaction():
        cat.add_landmarks(records)
    return work


def test_gtm_build_cli_and_project_hook(tmp_path, capsys):
    from spcwarp.cli.main import main
    from spcwarp.gtm.work import current_model, newest_gtm, stored_gtms

    work = make_project(tmp_path / "work", maps(), start_model().to_mesh())
    assert newest_gtm(work) is None
    out = tmp_path / "gtm.icq"
    args = [
        "gtm",
        "build",
        str(work),
        "--q",
        "32",
        "--out",
        str(out),
        "--unit",
        "km",
        "--store",
        "--device",
        "cpu",
    ]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "GTM q = 32" in text and "100.0 % covered" in text
    model = read_icq(out, unit="km")
    assert model.q == 32 and np.sqrt(np.mean(radial_errors(model.in_unit("m")) ** 2)) <= 0.25 * SCALE
    (rnd, q, path), = stored_gtms(work)  # fmt: skip
    assert (rnd, q) == (0, 32) and path.name == "gtm_r000_q0032.icq"
    mesh = newest_gtm(work)  # what the project loop takes as its next shape
    assert mesh.n_vertices == 6 * 32 * 32 + 2
    np.testing.assert_allclose(mesh.vertices, model.in_unit("m").distinct_vertices()[0], rtol=1e-12)
    assert isinstance(current_model(work), ShapeModel)  # the next build starts from the stored GTM
    assert main(args) == 2  # --out exists
    assert "exists" in capsys.readouterr().err
    assert main(["gtm", "build", str(tmp_path), "--q", "32", "--out", str(tmp_path / "x.icq")]) == 2
    assert "not an spcwarp project" in capsys.readouterr().err
    assert main(["gtm", "build", str(work), "--q", "32", "--out", str(tmp_path / "x.txt")]) == 2
    assert main(["gtm", "build", str(work), "--q", "0", "--out", str(tmp_path / "y.icq")]) == 2
    assert "q: must be an integer in [1, 1024]" in capsys.readouterr().err
    assert not (tmp_path / "y.icq").exists()


def test_benchmark_cases_run_small():
    from spcwarp.bench.gtm import RADIUS, run

    sizes = {"q": 16, "maps": 150, "half": 6, "scale": 400.0, "hrtm": (65,), "hrtm_build": 65}
    recs = {r["name"]: r for r in run("cpu", quick=True, sizes=sizes)}
    assert sorted(recs) == ["gtm.build", "gtm.sample", "hrtm.build", "hrtm.integrate"]
    sample = recs["gtm.sample"]
    assert sample["covered_fraction"] == 1.0 and sample["pairs"] > sample["sizes"]["vectors"]
    assert sample["max_abs_offset_m"] < 400.0**2 / (2 * RADIUS)  # the exact cap: only the bilinear sag
    assert recs["gtm.build"]["rms_radial_error_m"] < 400.0**2 / (4 * RADIUS)  # from 20 m too small to the sag
    assert recs["hrtm.integrate"]["max_height_error_m"] < 0.1 and recs["hrtm.integrate"]["cycles"] > 0


def test_maps_are_weighted_by_their_height_sigma(device):
    """Two flat maps 1 m and 2 m above a vector, sigma 1 m and 2 m: the offset is (1 + 2/4) / (1 + 1/4)."""
    a = _flat_map(1.0, 1.0)
    b = _flat_map(2.0, 2.0)
    settings = GTMSettings(taper=False)
    v = np.zeros((1, 3))
    nrm = np.array([[0.0, 0.0, 1.0]])
    t, w, spread, pairs = normal_offsets(v, nrm, MapStack([a, b], settings, device), settings)
    assert pairs == 2
    assert t[0] == pytest.approx(1.2, abs=1e-6) and w[0] == pytest.approx(1.25, rel=1e-6)
    assert spread[0] == pytest.approx(np.sqrt(0.8 * 0.2**2 + 0.2 * 0.8**2), abs=1e-5)
    # a tilted normal meets the same planes farther away: t = h / cos
    tilt = np.array([[0.6, 0.0, 0.8]])
    t2, _, _, _ = normal_offsets(v, tilt, MapStack([a], settings, device), settings)
    assert t2[0] == pytest.approx(1.0 / 0.8, abs=1e-6)
    with pytest.raises(ValueError, match="no L-maps"):
        MapStack([], settings, device)


def _flat_map(height: float, sigma: float):
    """An 11 x 11 map at 1 m/pixel, flat at ``height`` above the origin (u3 = z), sigma_h ``sigma``."""
    from spcwarp.core.lmaptype import LMap

    return LMap([0.0, 0.0, height], np.eye(3), 1.0, 5, sigma_h=np.full((11, 11), sigma))


def test_the_radial_pass_leaves_the_vectors_on_the_map_surfaces(device):
    """With ``radial_pass`` every covered vector ends on the weighted map surface along its own ICQ
    direction (a further radial pass would not move it); the normal passes alone leave it on the
    linear interpolation between moved points, off the surface wherever the surface curves."""
    settings = GTMSettings()
    stack = MapStack(list(maps()), settings, device)
    moves = {}
    for on in (True, False):
        cfg = GTMSettings(radial_pass=on)
        m = build_gtm(list(maps()), start_model(), q=32, settings=cfg, device=device).model
        v, _ = m.distinct_vertices()
        d = v / np.linalg.norm(v, axis=1)[:, None]
        t, w, _, _ = normal_offsets(v, d, stack, settings)
        moves[on] = np.abs(t[w > 0])
        assert (w > 0).mean() > 0.99
    assert float(moves[True].max()) < 1e-3 * SCALE  # float32 map sampling only
    assert float(np.sqrt(np.mean(moves[False] ** 2))) > 20 * float(np.sqrt(np.mean(moves[True] ** 2)))
