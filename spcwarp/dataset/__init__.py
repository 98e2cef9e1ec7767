"""Synthetic image datasets at scale: many seeded bodies and views per run, rendered with truth layers in batches, an index (index.jsonl, dataset.json) and a loader that iterates samples as numpy arrays.

Public API (loaded on first use, so importing the package is cheap and free of cycles):
"""

from __future__ import annotations

import importlib
from typing import Any

_API: dict[str, str] = {}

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
