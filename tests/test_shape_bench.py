"""Smoke test of the shape benchmark cases (records well formed; no timing is asserted)."""

from __future__ import annotations

from spcwarp.bench import shape as bench_shape


def test_quick_benchmark_records(device):
    recs = bench_shape.run(device, quick=True)
    names = {r["name"] for r in recs}
    assert names == {"shape.properties", "shape.properties_end_to_end", "shape.import"}
    assert sorted({r["sizes"]["q"] for r in recs}) == [16, 32]
    for r in recs:
        assert r["device"] == device and r["time_s"] > 0 and r["throughput"] > 0
        assert r["device_name"]
    props = [r for r in recs if r["name"] == "shape.properties"]
    assert all("ratio_to_baseline" in r for r in props)
    # the kernel and the float64 numpy baseline computed the same volume
    assert all(r["volume_rel_diff_to_baseline"] < 1e-12 for r in props)
