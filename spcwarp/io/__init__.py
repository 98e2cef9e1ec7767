"""Every file format spcwarp reads or writes, and nothing else: ICQ and triangle meshes, USD scenes, images with their JSON sidecars and truth layers, L-map files, SHADR gravity tables.

Public API (loaded on first use, so importing the package is cheap and free of cycles):

- ``images``: ``SIDECAR_FORMAT``, ``SIDECAR_VERSION``, ``IMAGE_EXTENSIONS``, ``TRUTH_LAYERS``, ``SensorModel``, ``ImageMeta``, ``is_plain_name``, ``sidecar_path``, ``truth_path``, ``write_image``, ``read_meta``, ``read_image``, ``read_image_raw``, ``read_truth``, ``read_campaign``
- ``usd``: ``DEFAULT_RESOLUTION``, ``PHOTOMETRY_ATTR``, ``ROLE_ATTR``, ``METADATA_KEY``, ``BodyMesh``, ``Spin``, ``View``, ``Scene``, ``read_scene``, ``SCENE_SUFFIXES``, ``write_scene``, ``with_views``, ``load_usd``
"""

from __future__ import annotations

import importlib
from typing import Any

_API = {
    "SIDECAR_FORMAT": "images",
    "SIDECAR_VERSION": "images",
    "IMAGE_EXTENSIONS": "images",
    "TRUTH_LAYERS": "images",
    "SensorModel": "images",
    "ImageMeta": "images",
    "is_plain_name": "images",
    "sidecar_path": "images",
    "truth_path": "images",
    "write_image": "images",
    "read_meta": "images",
    "read_image": "images",
    "read_image_raw": "images",
    "read_truth": "images",
    "read_campaign": "images",
    "DEFAULT_RESOLUTION": "usd",
    "PHOTOMETRY_ATTR": "usd",
    "ROLE_ATTR": "usd",
    "METADATA_KEY": "usd",
    "BodyMesh": "usd",
    "Spin": "usd",
    "View": "usd",
    "Scene": "usd",
    "read_scene": "usd",
    "SCENE_SUFFIXES": "usd",
    "write_scene": "usd",
    "with_views": "usd",
    "load_usd": "usd",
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
