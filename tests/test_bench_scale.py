"""``spcwarp bench scale`` at CI size on the CPU: one SPC iteration over rendered-in-memory images, timed by
stage; with true cameras every map is built and registered to a fraction of a pixel."""

from __future__ import annotations

import pytest

from spcwarp.bench.scale import scale_sizes
from spcwarp.core.errors import SpcwarpError

SMALL = {"maps": "6", "images": "6", "image_size": "64", "q": "6", "group_size": "4"}


def test_scale_iteration_on_the_cpu():
    from spcwarp.bench import scale

    [rec] = [r for r in scale.run("cpu", quick=True, sizes=SMALL) if r["name"] == "scale.iteration"]
    assert rec["device"] == "cpu" and rec["sizes"]["maps"] == 6 and rec["throughput"] > 0
    st = rec["stages_s"]
    assert set(st) == {"maps", "registration", "solve", "other"} and all(v >= 0 for v in st.values())
    assert st["maps"] > 0 and st["registration"] > 0 and st["solve"] > 0
    assert sum(st.values()) == pytest.approx(rec["time_s"], rel=1e-6)
    # true cameras: every map is built, every pair registered, the residual a fraction of a pixel
    assert rec["built"] == 6 and rec["pairs"] >= 6 * 3 and rec["accepted"] == rec["pairs"]
    assert rec["rms_px"] < 0.5, rec["rms_px"]
    assert rec["gpu_memory_per_map_bytes"] is None  # a CPU run has no device memory pool
    assert rec["setup"]["terrain_m"] > 0.0 and rec["setup"]["triangles"] > 0


def test_scale_sizes_are_checked():
    assert scale_sizes(False)["maps"] == 10000 and scale_sizes(False)["q"] == 49  # lunar size: 99 x 99 maps
    with pytest.raises(SpcwarpError, match="--size maps=0"):
        scale_sizes(True, {"maps": "0"})
    with pytest.raises(SpcwarpError, match="unknown"):
        scale_sizes(True, {"nope": "1"})
    with pytest.raises(SpcwarpError, match="not a number"):
        scale_sizes(True, {"workers": "1,x"})
