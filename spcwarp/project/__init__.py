"""SPC projects: the working directory with its SQLite catalog, landmark tiling, the iterate loop, scores against truth, and the work that ties stages to files on disk.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``spcwarp.project.campaign``: ``build_lmap_from_campaign``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "build_lmap_from_campaign": "spcwarp.project.campaign",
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
