"""Benchmarks run by ``spcwarp bench``: the runner and one case module per stage.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``runner``: ``NOMINAL_BANDWIDTH``, ``_MEMORY_LIMITS``, ``CASE_MODULES``, ``Timing``, ``time_call``, ``memory_limit``, ``record``, ``run_benchmarks``, ``to_json``, ``load_result``, ``to_markdown``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "NOMINAL_BANDWIDTH": "runner",
    "_MEMORY_LIMITS": "runner",
    "CASE_MODULES": "runner",
    "Timing": "runner",
    "time_call": "runner",
    "memory_limit": "runner",
    "record": "runner",
    "run_benchmarks": "runner",
    "to_json": "runner",
    "load_result": "runner",
    "to_markdown": "runner",
}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
