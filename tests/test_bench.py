"""The benchmark runner: records carry device, sizes, time, throughput and in-run baseline ratios."""

from __future__ import annotations

import json

import pytest

from spcwarp.bench.runner import Timing, record, run_benchmarks, time_call, to_markdown
from spcwarp.cli.main import main


def test_record_ratios_follow_throughput():
    rec = record(
        "x.case",
        "cpu",
        sizes={"n": 10},
        timing=Timing(0.5, 0.4, 3),
        work=100.0,
        unit="items/s",
        baseline="ref",
        baseline_throughput=50.0,
        limit="peak",
        limit_throughput=400.0,
    )
    assert rec["throughput"] == pytest.approx(200.0)
    assert rec["ratio_to_baseline"] == pytest.approx(4.0)
    assert rec["ratio_to_limit"] == pytest.approx(0.5)
    assert "cpu" in rec["device_name"]


def test_time_call_counts_calls(device):
    calls = []
    t = time_call(lambda: calls.append(1), device, repeats=4, warmup=2)
    assert len(calls) == 6 and t.repeats == 4 and 0 <= t.best <= t.seconds


def test_quick_run_json_and_markdown(tmp_path, capsys):
    result = run_benchmarks(["cpu"], only=["shape"], quick=True, progress=False)
    assert result["records"] and all(r["device"] == "cpu" for r in result["records"])
    table = to_markdown(result)
    assert table.count("\n") == len(result["records"]) + 1
    path = tmp_path / "b.json"
    path.write_text(json.dumps(result))
    assert main(["bench", "--markdown", str(path)]) == 0
    assert "shape.properties" in capsys.readouterr().out


def test_bad_inputs_are_one_line_errors(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["bench", "--markdown", str(bad)]) == 2
    assert "not a benchmark JSON file" in capsys.readouterr().err
    assert main(["bench", "nosuchstage", "--quick", "--device", "cpu"]) == 2
    assert "unknown benchmark 'nosuchstage'" in capsys.readouterr().err
    assert main(["bench", "lmap", "--quick", "--device", "cpu", "--size", "nosuchsize=3"]) == 2
    assert "unknown size 'nosuchsize'" in capsys.readouterr().err
    assert main(["bench", "lmap", "--quick", "--device", "cpu", "--size", "iteration_maps"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    assert main(["bench", "shape", "--quick", "--device", "cpu", "--size", "q=3"]) == 2
    assert "takes sizes" in capsys.readouterr().err
