"""Plain JSON documents that spcwarp writes beside its products (summaries, render state and manifests):
strict JSON written atomically, and a lenient reader for files that may be half-written or foreign.

The documents themselves are described in docs/formats.md (``summary.json`` of the gravity commands,
``manifest.json`` and ``render-state.json`` of a render campaign, ``demo.json``); image sidecars have
their own strict reader, :func:`spcwarp.io.images.read_meta`.

Examples
--------
>>> import tempfile, pathlib
>>> from spcwarp.io.jsonfile import read_json_object, write_json
>>> path = pathlib.Path(tempfile.mkdtemp()) / "summary.json"
>>> write_json(path, {"format": "example", "value": float("nan")})
>>> read_json_object(path)
{'format': 'example', 'value': None, 'nonfinite': ['value']}
>>> read_json_object(path.with_name("missing.json")) is None
True
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from spcwarp.core import jsonsafe
from spcwarp.core.atomic import write_text


def write_json(path: str | os.PathLike, data: Any, *, indent: int = 2) -> None:
    """Write ``data`` as strict JSON (non-finite numbers as ``null``, listed under ``"nonfinite"``,
    :func:`spcwarp.core.jsonsafe.dumps`) with a final newline, atomically.

    Parameters
    ----------
    path : the file (inside an output folder's temporary, or a path checked by
        :func:`spcwarp.core.atomic.output_file`)
    data : JSON-like object (dicts, lists, numbers, strings, numpy arrays and scalars)
    indent : int, keyword-only, indentation of the text

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.io.jsonfile import write_json
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "summary.json"
    >>> write_json(path, {"radius_m": np.float64(300.0), "misfit": np.inf}, indent=None)
    >>> path.read_text()
    '{"radius_m": 300.0, "misfit": null, "nonfinite": ["misfit"]}\\n'
    """
    write_text(path, jsonsafe.dumps(data, indent=indent) + "\n")


def read_json_object(path: str | os.PathLike) -> dict | None:
    """The JSON object in ``path``, or None when the file is missing, unreadable, not JSON (an
    interrupted write) or not an object. For checks that pass over what they cannot use (is this frame
    complete, was this folder rendered with the same settings); strict readers raise instead.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.io.jsonfile import read_json_object
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (folder / "state.json").write_text('{"format": "example", "frames": [0, 1]}')
    >>> _ = (folder / "cut.json").write_text('{"format": "exa')  # an interrupted write
    >>> read_json_object(folder / "state.json")
    {'format': 'example', 'frames': [0, 1]}
    >>> read_json_object(folder / "cut.json") is None, read_json_object(folder / "missing.json") is None
    (True, True)
    """
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return data if isinstance(data, dict) else None
