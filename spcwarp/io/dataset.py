"""Files of a synthetic image dataset (``spcwarp dataset make``): the index, the manifest, the run state.

Layout of a dataset folder ``DS`` (docs/datasets.md):

- ``DS/bodies/BODY/scene.usda``: the body's USD stage (mesh, Sun, one camera per view), written once;
  ``spcwarp render DS/bodies/BODY/scene.usda`` re-renders every view of it.
- ``DS/bodies/BODY/images/NAME.EXT`` + ``NAME.json`` + ``NAME.truth.LAYER.*``: one rendered view, in the
  layout of :mod:`spcwarp.io.images` (the sidecar is written last: a view is complete when its sidecar
  and every file it names exist).
- ``DS/index.jsonl``: one JSON object per view (:data:`INDEX_NAME`), paths relative to ``DS``.
- ``DS/dataset.json``: the manifest (:data:`MANIFEST_NAME`, ``"format": "spcwarp-dataset"``): options,
  counts, code version, the SHA-256 of every other file. Written last; its presence marks ``DS`` as a
  finished dataset.
- ``DS/dataset-state.json``: the options, device and code version of the run (:data:`STATE_NAME`),
  written first into the hidden ``.DS.partial`` the dataset is built in and checked by ``--resume``;
  the partial folder is renamed to ``DS`` when complete.

Every file is written atomically (:func:`spcwarp.core.atomic.write_text`), JSON is strict (no NaN) with
keys in a fixed order, so the same options give the same bytes.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from spcwarp.core import jsonsafe
from spcwarp.core.atomic import write_text
from spcwarp.core.errors import InputFileError
from spcwarp.io.images import is_plain_name, sidecar_path
from spcwarp.io.jsonfile import read_json_object, write_json

DATASET_FORMAT = "spcwarp-dataset"
"""The ``format`` of a dataset manifest (the marker ``--overwrite`` and ``--resume`` look for)."""

MANIFEST_NAME = "dataset.json"
"""The manifest file of a dataset folder, written last."""

INDEX_NAME = "index.jsonl"
"""The per-view index file of a dataset folder (JSON Lines)."""

STATE_NAME = "dataset-state.json"
"""The state file of an unfinished dataset (in its partial folder), written first."""

STATE_FORMAT = "spcwarp-dataset-state"
"""The ``format`` of :data:`STATE_NAME`."""

STAGE_NAME = "scene.usda"
"""The USD stage of each body, ``DS/bodies/BODY/scene.usda``."""


def write_index(path: str | os.PathLike, records: Iterable[dict]) -> None:
    """Write ``records`` as JSON Lines (one compact strict-JSON object per line), atomically.

    Parameters
    ----------
    path : the index file
    records : iterable of JSON-like dicts (numpy values allowed; non-finite numbers become null)

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.io.dataset import read_index, write_index
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "index.jsonl"
    >>> write_index(path, [{"sample": 0, "kind": "terrain"}, {"sample": 1, "kind": "elongated"}])
    >>> path.read_text().splitlines()[0]
    '{"sample": 0, "kind": "terrain"}'
    >>> [r["kind"] for r in read_index(path)]
    ['terrain', 'elongated']
    """
    lines = [jsonsafe.dumps(r, indent=None) for r in records]
    write_text(path, "".join(line + "\n" for line in lines))


def read_index(path: str | os.PathLike) -> list[dict]:
    """The records of an index file; :class:`~spcwarp.core.errors.InputFileError` naming the line if bad.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.io.dataset import read_index
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "index.jsonl"
    >>> _ = path.write_text('{"sample": 0}\\nnot json\\n')
    >>> read_index(path)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.InputFileError: ...index.jsonl: line 2: not a JSON object
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputFileError(str(path), "no such file (not a finished spcwarp dataset?)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(str(path), f"cannot read: {exc}") from None
    out = []
    for k, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except ValueError:
            rec = None
        if not isinstance(rec, dict):
            raise InputFileError(f"{path}: line {k}", "not a JSON object")
        out.append(rec)
    return out


def write_manifest(path: str | os.PathLike, manifest: dict) -> None:
    """Write the dataset manifest (strict JSON, indented), atomically."""
    write_json(path, manifest, indent=1)


def read_manifest(directory: str | os.PathLike) -> dict:
    """The manifest of a finished dataset folder; :class:`~spcwarp.core.errors.InputFileError` if absent or foreign.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.io.dataset import read_manifest
    >>> read_manifest(pathlib.Path(tempfile.mkdtemp()))
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.InputFileError: ...dataset.json: missing or not JSON (not a finished spcwarp dataset)
    """
    path = Path(directory) / MANIFEST_NAME
    data = read_json_object(path)
    if data is None:
        raise InputFileError(str(path), "missing or not JSON (not a finished spcwarp dataset)")
    if data.get("format") != DATASET_FORMAT:
        raise InputFileError(str(path), f"'format' is {data.get('format')!r}, not {DATASET_FORMAT!r}")
    return data


def write_state(path: str | os.PathLike, state: dict) -> None:
    """Write the run state of an unfinished dataset, atomically."""
    write_json(path, state, indent=1)


def read_state(path: str | os.PathLike) -> dict | None:
    """The run state of an unfinished dataset, or None when missing or unreadable."""
    return read_json_object(path)


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file's bytes.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.io.dataset import file_sha256
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> _ = path.write_bytes(b"abc")
    >>> file_sha256(path)[:16]
    'ba7816bf8f01cfea'
    """
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def checksums(root: str | os.PathLike, *, skip: Sequence[str] = ()) -> dict[str, str]:
    """``relative posix path -> SHA-256`` of every regular file under ``root``, sorted by path.

    Parameters
    ----------
    root : folder
    skip : relative paths left out (the manifest itself)

    Symbolic links are never followed (a dataset folder holds none; one found raises
    :class:`~spcwarp.core.errors.InputFileError`).
    """
    root = Path(root)
    out: dict[str, str] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames.sort()
        for name in sorted(filenames + [d for d in dirnames if (Path(dirpath) / d).is_symlink()]):
            p = Path(dirpath) / name
            rel = p.relative_to(root).as_posix()
            if rel in skip:
                continue
            if p.is_symlink():
                raise InputFileError(str(p), "a symbolic link inside a dataset folder")
            out[rel] = file_sha256(p)
    return dict(sorted(out.items()))


def complete_sidecar(image_path: str | os.PathLike, layers: Sequence[str] = ()) -> dict | None:
    """The sidecar of a completely written image, or None.

    Complete: the image and its sidecar (written last) exist as regular files, the sidecar names this
    image, lists every truth layer of ``layers``, and every truth file it lists exists beside it. A file
    name with a folder part is never trusted (the view counts as incomplete).

    Parameters
    ----------
    image_path : ``DIR/NAME.EXT``
    layers : truth layers that must be listed

    Returns
    -------
    dict (the sidecar) or None
    """
    img = Path(image_path)
    sp = sidecar_path(img)
    if not (img.is_file() and not img.is_symlink() and sp.is_file() and not sp.is_symlink()):
        return None
    side = read_json_object(sp)
    if side is None or side.get("image") != img.name:
        return None
    truth = side.get("truth")
    if not isinstance(truth, dict) or any(k not in truth for k in layers):
        return None
    for entry in truth.values():
        f = entry.get("file") if isinstance(entry, dict) else None
        if not is_plain_name(f):
            return None
        p = img.parent / f
        if not p.is_file() or p.is_symlink():
            return None
    return side
