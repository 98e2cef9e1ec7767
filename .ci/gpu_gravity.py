"""GPU gravity benchmark in steps, each record saved as soon as it exists (a q = 512 surface product is
minutes of work): python3 .ci/gpu_gravity.py OUT.json [surface q ...]."""

import json
import platform
import sys

import warp as wp

from spcwarp.bench import gravity as g
from spcwarp.core.runtime import init

out = sys.argv[1]
surface_qs = [int(a) for a in sys.argv[2:]] or [256, 512]
init()
result = {"host": platform.node(), "python": platform.python_version(), "warp_version": wp.config.version}
result.update(quick=False, records=[])
for k, q in enumerate(g.SIZES):
    result["records"].extend(g._field_records("cuda:0", q, first=k == 0))
    json.dump(result, open(out, "w"), indent=2)
    print("field", q, "done", flush=True)
for q in surface_qs:
    result["records"].append(g._surface_record("cuda:0", q))
    json.dump(result, open(out, "w"), indent=2)
    print("surface", q, "done", flush=True)
