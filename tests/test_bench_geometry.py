"""The geometry benchmarks run, name their device, and compare with the float64 reference in the same run."""

from __future__ import annotations

from spcwarp.bench.runner import run_benchmarks


def test_quick_geometry_benchmarks():
    result = run_benchmarks(["cpu"], only=["geometry"], quick=True, progress=False)
    recs = {(r["name"], r["sizes"].get("landmarks")): r for r in result["records"]}
    for n in (100, 1000):
        lin = recs[("geometry.linearize", n)]
        assert lin["device"] == "cpu" and lin["throughput"] > 0 and lin["ratio_to_baseline"] > 0
        assert lin["max_residual_diff_px"] < 1e-9  # kernel and reference agree
        sol = recs[("geometry.solve", n)]
        assert sol["throughput"] > 0 and sol["sigma0"] < 2.0  # 0.1 px noise, weights of 0.1 px
    reg = recs[("geometry.register", None)]
    assert reg["sizes"]["pairs"] > 0 and reg["throughput"] > 0
