"""Smoke test of the harmonics benchmark cases (records well formed; no timing is asserted)."""

from __future__ import annotations

from spcwarp.bench import harmonics as bench_harmonics


def test_quick_benchmark_records(device):
    recs = bench_harmonics.run(device, quick=True)
    coef = [r for r in recs if r["name"] == "harmonics.coefficients"]
    ev = [r for r in recs if r["name"] == "harmonics.evaluate"]
    assert len(coef) == (4 if device.startswith("cuda") else 2) and len(ev) == 1
    for r in recs:
        assert r["device"] == device and r["time_s"] > 0 and r["throughput"] > 0 and r["device_name"]
    assert {r["rule"] for r in coef} == {"auto", "exact"}
    assert all("ratio_to_baseline" in r for r in coef if r["rule"] == "exact")
    assert all(r["sizes"]["triangles"] == 12 * r["sizes"]["q"] ** 2 for r in coef)
    assert "ratio_to_baseline" in ev[0]
