"""Benchmarks run by ``spcwarp bench``: the runner and one case module per stage.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.bench.runner``: ``NOMINAL_BANDWIDTH``, ``_MEMORY_LIMITS``, ``CASE_MODULES``, ``Timing``, ``time_call``, ``memory_limit``, ``record``, ``run_benchmarks``, ``to_json``, ``load_result``, ``to_markdown``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "NOMINAL_BANDWIDTH": "spcwarp.bench.runner",
    "_MEMORY_LIMITS": "spcwarp.bench.runner",
    "CASE_MODULES": "spcwarp.bench.runner",
    "Timing": "spcwarp.bench.runner",
    "time_call": "spcwarp.bench.runner",
    "memory_limit": "spcwarp.bench.runner",
    "record": "spcwarp.bench.runner",
    "run_benchmarks": "spcwarp.bench.runner",
    "to_json": "spcwarp.bench.runner",
    "load_result": "spcwarp.bench.runner",
    "to_markdown": "spcwarp.bench.runner",
}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
