"""Synthetic image datasets at scale: many seeded bodies and views per run, rendered with truth layers in batches, an index (index.jsonl, dataset.json) and a loader that iterates samples as numpy arrays.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.dataset.batch``: ``BatchTimes``, ``render_batch``
- ``spcwarp.dataset.loader``: ``Dataset``, ``Sample``, ``open``
- ``spcwarp.dataset.make``: ``FORMATS``, ``BodySpec``, ``DatasetSettings``, ``MakeReport``, ``body_id``, ``body_scene``, ``draw_body``, ``make_dataset``, ``partial_directory``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "BatchTimes": "spcwarp.dataset.batch",
    "render_batch": "spcwarp.dataset.batch",
    "Dataset": "spcwarp.dataset.loader",
    "Sample": "spcwarp.dataset.loader",
    "open": "spcwarp.dataset.loader",
    "FORMATS": "spcwarp.dataset.make",
    "BodySpec": "spcwarp.dataset.make",
    "DatasetSettings": "spcwarp.dataset.make",
    "MakeReport": "spcwarp.dataset.make",
    "body_id": "spcwarp.dataset.make",
    "body_scene": "spcwarp.dataset.make",
    "draw_body": "spcwarp.dataset.make",
    "make_dataset": "spcwarp.dataset.make",
    "partial_directory": "spcwarp.dataset.make",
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
