"""Smoke test of the gravity benchmark cases (records well formed, the peer compared when installed; no timing asserted)."""

from __future__ import annotations

import importlib.util

from spcwarp.bench import gravity as bench_gravity


def test_quick_benchmark_records(device):
    recs = bench_gravity.run(device, quick=True)
    names = [r["name"] for r in recs]
    assert names.count("gravity.polyhedron") == 1 and "gravity.surface" in names
    for r in recs:
        # the numpy reference records run on the CPU whatever the device (their names say so)
        want = "cpu" if r["name"].endswith("_numpy") else device
        assert r["device"] == want and r["time_s"] > 0 and r["throughput"] > 0, r["name"]
    poly = next(r for r in recs if r["name"] == "gravity.polyhedron")
    assert poly["sizes"]["faces"] == 12 * 16**2 and poly["ours_nonfinite_surface_points"] == 0
    assert poly["pairs_per_s_per_core"] > 0
    if importlib.util.find_spec("polyhedral_gravity") is not None:
        assert poly["ratio_to_baseline"] > 0 and poly["potential_max_rel_diff_to_peer"] < 1e-9
    else:
        assert "not installed" in poly["peer"]


def test_polyhedron_case_without_the_peer(monkeypatch):
    monkeypatch.setattr(bench_gravity, "_peer", lambda: None)
    rec = bench_gravity._polyhedron_record("cpu", 8)
    assert "not installed" in rec["peer"] and "baseline" not in rec and rec["throughput"] > 0
