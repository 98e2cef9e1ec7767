"""Tests of spcwarp.lmap.mapping pieces that need no images: settings, constraint weights, mesh smoothing."""

from __future__ import annotations

import numpy as np
import pytest

from spcwarp.lmap.mapping import History, IterationRecord, MappingSettings, constraint_weight_map, smooth_mesh


def _grid_mesh(n: int, spacing: float, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.meshgrid(np.arange(n) * spacing, np.arange(n) * spacing)
    idx = np.arange(n * n).reshape(n, n)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tri = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return np.stack([x.ravel(), y.ravel(), z.ravel()], 1), tri


def test_settings_validate_and_weight():
    s = MappingSettings()
    assert s.integration == "multigrid"
    assert s.w_c(2.0) == pytest.approx(s.constraint_weight)
    # w_c from the constraint sigma: inverse-variance ratio of a neighbour term (slope_sigma * s)^2
    s2 = MappingSettings(constraint_sigma=0.5, slope_sigma=0.05)
    assert s2.w_c(2.0) == pytest.approx((0.05 * 2.0 / 0.5) ** 2)
    for bad in (
        {"max_iterations": 0},
        {"height_tolerance": 0.0},
        {"integration": "sor"},
        {"constraint_weight": -1.0},
        {"constraint_sigma": 0.0},
        {"gain_rounds": 0},
    ):
        with pytest.raises(ValueError):
            MappingSettings(**bad)


def test_constraint_weight_map_never_nan():
    h = np.array([[1.0, np.nan], [2.0, 3.0]])
    hc, w = constraint_weight_map(h, None, 0.1)
    assert np.all(np.isfinite(hc))
    np.testing.assert_array_equal(w, [[0.1, 0.0], [0.1, 0.1]])
    hc, w = constraint_weight_map(h, np.array([[True, True], [False, True]]), 0.2)
    np.testing.assert_array_equal(w, [[0.2, 0.0], [0.0, 0.2]])


@pytest.mark.parametrize(
    "wavelength_over_sigma, expected",
    [(2.0, 0.007), (2 * np.pi, np.exp(-0.5)), (20.0, np.exp(-0.5 * (2 * np.pi / 20) ** 2))],
)
def test_smooth_mesh_is_a_gaussian_like_low_pass(wavelength_over_sigma, expected):
    """A sinusoid of wavelength lambda is damped about like a Gaussian filter of sigma = resolution."""
    n, sigma = 121, 3.0
    x = np.arange(n)[None, :] * np.ones((n, 1))
    k = 2 * np.pi / (wavelength_over_sigma * sigma)
    z = np.sin(k * x)
    v, tri = _grid_mesh(n, 1.0, z)
    out = smooth_mesh(v, tri, resolution=sigma)
    zz = out[:, 2].reshape(n, n)[30:-30, 30:-30]
    z0 = z[30:-30, 30:-30]
    gain = float((zz * z0).sum() / (z0 * z0).sum())
    if expected < 0.05:
        assert gain < 0.1
    else:
        assert gain == pytest.approx(expected, abs=0.04)
    # a plane is kept exactly away from the border (the Laplacian of a linear function vanishes)
    v2, _ = _grid_mesh(n, 1.0, 0.3 * x + 2.0)
    out2 = smooth_mesh(v2, tri, resolution=sigma)
    err = np.abs(out2 - v2).reshape(n, n, 3)[30:-30, 30:-30].max()
    assert err < 1e-3


def test_history_to_dict_round_trips_json():
    import json

    h = History(selected=[0, 2], rejected={1: "unlit"}, gain=np.array([1.0, 2.0]), background=np.zeros(2))
    h.iterations.append(IterationRecord(1, 2, 1.1, 3.0, 0.5, 0.9, 12, 0.98, 0.1))
    d = json.loads(json.dumps(h.to_dict()))
    assert d["rejected"] == {"1": "unlit"}
    assert d["iterations"][0]["height_change_max_gsd"] == 0.9


def test_lmap_benchmark_quick_records():
    """The quick L-map benchmark runs every stage and reports throughput, baselines and bandwidth."""
    from spcwarp.bench.lmap import bench_sizes, memory_limit, run
    from spcwarp.lmap.loop import STAGES

    # the whole-iteration cases at reduced sizes (the --size mechanism); the stage cases as quick
    small = {"iteration_maps": "2,3", "baseline_maps": "2", "extract_maps": "2", "build_maps": "2"}
    recs = run("cpu", quick=True, sizes=small)
    names = {r["name"] for r in recs}
    assert {"lmap.extract", "lmap.solve_slopes", "lmap.integrate.jacobi", "lmap.integrate.multigrid"} <= names
    assert {"lmap.iteration", "lmap.iteration.stages", "lmap.extract.samples", "lmap.build"} <= names
    for r in recs:
        unit = "samples/s" if r["name"] == "lmap.extract.samples" else "maps/s"
        assert r["throughput"] > 0 and r["throughput_unit"] == unit
        assert "cpu" in r["device_name"]
    solve = [r for r in recs if r["name"] == "lmap.solve_slopes"]
    assert all(r["bandwidth_bytes_per_s"] > 0 and r["ratio_to_baseline"] > 0 for r in solve)
    mg = [r for r in recs if r["name"] == "lmap.integrate.multigrid"]
    jac = [r for r in recs if r["name"] == "lmap.integrate.jacobi"]
    assert all(r["converged"] for r in mg)
    # multigrid reaches the tolerance in far fewer fine-grid sweeps than red-black Jacobi
    assert max(r["sweeps"] for r in mg) * 20 < min(r["sweeps"] for r in jac)
    label, bw = memory_limit("cpu")
    assert bw > 1e8 and "measured" in label
    # the whole iteration: the host path as the in-run baseline where asked for, and the stage split
    it = {r["sizes"]["maps"]: r for r in recs if r["name"] == "lmap.iteration"}
    assert set(it) == {2, 3} and it[2]["ratio_to_baseline"] > 0 and "ratio_to_baseline" not in it[3]
    for r in recs:
        if r["name"] == "lmap.iteration.stages":
            assert set(r["stage_seconds"]) == set(STAGES)
            assert abs(sum(r["stage_fractions"].values()) - 1.0) < 1e-9
    assert bench_sizes(False)["iteration_maps"] == (64, 1024)
    with pytest.raises(ValueError, match="unknown size"):
        bench_sizes(True, {"maps": "3"})
