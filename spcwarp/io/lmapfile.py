"""L-map files (docs/formats.md, "L-map files"): :func:`write_lmap` and :func:`read_lmap`.

File format (``.npz``, version 1)
---------------------------------
A NumPy ``.npz`` archive (written atomically, read with ``allow_pickle=False``) holding

- ``header``: a 0-d unicode array with a JSON object ``{"format": "spcwarp-lmap", "version": 1,
  "name": str, "center_m": [3 floats], "axes": [[3 floats] x 3], "scale_m": float, "half_size": int,
  "metadata": {...}}`` (:func:`lmap_header`; JSON Schema ``docs/schemas/lmap-header.schema.json``).
  Floats are written by ``json`` with full round-trip precision (repr), so the float64 geometry is
  lossless.
- ``heights`` (N, N) float64 metres, ``albedo`` (N, N) float64 (mean 1 over valid pixels),
  ``valid`` (N, N) bool, ``sigma_h`` (N, N) float64 metres (formal height uncertainty; ``inf`` where
  unknown), and optionally ``slopes`` (2, N, N) float64.

The map type is :class:`spcwarp.core.lmaptype.LMap`.

Examples
--------
>>> import tempfile, pathlib
>>> import numpy as np
>>> from spcwarp.core.lmaptype import LMap
>>> from spcwarp.io.lmapfile import read_lmap, write_lmap
>>> m = LMap(center=np.zeros(3), axes=np.eye(3), scale=2.0, half_size=3, name="L0001")
>>> path = write_lmap(pathlib.Path(tempfile.mkdtemp()) / "L0001.npz", m)
>>> read_lmap(path).name, read_lmap(path).size
('L0001', 7)
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from spcwarp.core import jsonsafe
from spcwarp.core.atomic import atomic_path
from spcwarp.core.errors import InputFileError
from spcwarp.core.lmaptype import LMap

FORMAT_NAME = "spcwarp-lmap"
"""``header.format`` of an L-map file."""

FORMAT_VERSION = 1
"""``header.version`` of the L-map files this module writes and reads."""


def lmap_header(lmap: LMap) -> dict:
    """The JSON header of an L-map file (geometry, name, metadata) as a dict.

    Parameters
    ----------
    lmap : LMap

    Returns
    -------
    dict with ``format``, ``version``, ``name``, ``center_m`` (3 floats, metres), ``axes`` (3 x 3),
    ``scale_m`` (metres per pixel), ``half_size`` and ``metadata``

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.io.lmapfile import lmap_header
    >>> h = lmap_header(LMap(center=[0.0, 0.0, 10.0], axes=np.eye(3), scale=0.5, half_size=4, name="L0001"))
    >>> h["format"], h["version"], h["center_m"], h["scale_m"], h["half_size"]
    ('spcwarp-lmap', 1, [0.0, 0.0, 10.0], 0.5, 4)
    """
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "name": lmap.name,
        "center_m": [float(v) for v in lmap.center],
        "axes": [[float(v) for v in row] for row in lmap.axes],
        "scale_m": lmap.scale,
        "half_size": lmap.half_size,
        "metadata": lmap.metadata,
    }


def write_lmap(path: str | os.PathLike, lmap: LMap) -> Path:
    """Write ``lmap`` to ``path`` (the ``.npz`` format above), atomically.

    The header is strict JSON: a non-finite number in the metadata (a residual of a failed
    iteration) is written as ``null`` and its key listed under ``"nonfinite"``
    (:func:`spcwarp.core.jsonsafe.dumps`). Commands write to the temporary of
    :func:`spcwarp.core.atomic.output_file`, which checks and locks the user's path first.

    Parameters
    ----------
    path : the file (any suffix; ``.npz`` by convention)
    lmap : LMap

    Returns
    -------
    Path, ``path``

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.io.lmapfile import write_lmap
    >>> m = LMap(center=[0.0, 0.0, 10.0], axes=np.eye(3), scale=0.5, half_size=4, name="L0001")
    >>> path = write_lmap(pathlib.Path(tempfile.mkdtemp()) / "L0001.npz", m)
    >>> sorted(np.load(path).files)
    ['albedo', 'header', 'heights', 'sigma_h', 'valid']
    """
    path = Path(path)
    arrays = {
        "header": np.array(jsonsafe.dumps(lmap_header(lmap))),
        "heights": lmap.heights,
        "albedo": lmap.albedo,
        "valid": lmap.valid,
        "sigma_h": lmap.sigma_h,
    }
    if lmap.slopes is not None:
        arrays["slopes"] = lmap.slopes
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)
    return path


def read_lmap(path: str | os.PathLike) -> LMap:
    """Read a map written by :func:`write_lmap`.

    Parameters
    ----------
    path : the ``.npz`` file

    Returns
    -------
    LMap

    Raises
    ------
    InputFileError
        When the file is missing, not an npz archive, of another format/version, or has a
        missing or malformed field (the message names the field).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.io.lmapfile import read_lmap, write_lmap
    >>> heights = np.outer(np.arange(9.0), np.ones(9))  # a slope along u2
    >>> m = LMap(center=[0.0, 0.0, 10.0], axes=np.eye(3), scale=0.5, half_size=4, heights=heights)
    >>> back = read_lmap(write_lmap(pathlib.Path(tempfile.mkdtemp()) / "L0001.npz", m))
    >>> back.size, back.scale, np.array_equal(back.heights, heights)
    (9, 0.5, True)
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(str(path), "no such L-map file")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile.BadZipFile, ValueError, OSError ...
        raise InputFileError(str(path), f"not an L-map .npz archive ({exc})") from exc
    if "header" not in data:
        raise InputFileError(str(path), "field 'header' missing (not an spcwarp L-map file)")
    try:
        header = json.loads(str(data["header"]))
    except (json.JSONDecodeError, TypeError) as exc:
        raise InputFileError(str(path), f"field 'header' is not valid JSON ({exc})") from exc
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise InputFileError(str(path), f"field 'header.format' is not {FORMAT_NAME!r}")
    if header.get("version") != FORMAT_VERSION:
        raise InputFileError(
            str(path),
            f"unsupported L-map format version {header.get('version')!r} (reads {FORMAT_VERSION})",
        )
    for key in ("center_m", "axes", "scale_m", "half_size"):
        if key not in header:
            raise InputFileError(str(path), f"field 'header.{key}' missing")
    for key in ("heights", "albedo", "valid", "sigma_h"):
        if key not in data:
            raise InputFileError(str(path), f"field {key!r} missing")
    try:
        return LMap(
            center=np.array(header["center_m"], dtype=np.float64),
            axes=np.array(header["axes"], dtype=np.float64),
            scale=float(header["scale_m"]),
            half_size=int(header["half_size"]),
            heights=data["heights"],
            albedo=data["albedo"],
            valid=data["valid"],
            sigma_h=data["sigma_h"],
            slopes=data.get("slopes"),
            name=str(header.get("name", "")),
            metadata=dict(header.get("metadata", {})),
        )
    except (ValueError, TypeError) as exc:
        raise InputFileError(str(path), str(exc)) from exc
