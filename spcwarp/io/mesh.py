"""Triangle-mesh files (OBJ, PLY, STL, OFF; docs/formats.md, "Triangle meshes"), read and written by trimesh.

A file whose suffix is in :data:`MESH_SUFFIXES` is a triangle mesh (:func:`is_mesh_path`); any other
shape file is an ICQ file (:mod:`spcwarp.io.icq`). Mesh files record no length unit. Checking that a
mesh is closed is geometry, not format: :func:`spcwarp.shape.icq.check_closed`.

Examples
--------
>>> import tempfile, pathlib
>>> from spcwarp.core.shapemodel import ShapeModel
>>> from spcwarp.io.mesh import read_mesh, write_mesh
>>> path = pathlib.Path(tempfile.mkdtemp()) / "body.obj"
>>> write_mesh(ShapeModel.ellipsoid(3, 3.0, 2.0, 1.0), path)
>>> len(read_mesh(path).faces)
108
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from spcwarp.core.atomic import atomic_path
from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.core.shapemodel import ShapeModel

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off")
"""File suffixes read and written as triangle meshes (by trimesh); any other file is an ICQ file."""


def is_mesh_path(path: str | os.PathLike) -> bool:
    """True when ``path`` names a triangle-mesh file (by suffix, see :data:`MESH_SUFFIXES`).

    Examples
    --------
    >>> from spcwarp.io.mesh import is_mesh_path
    >>> is_mesh_path("bennu.OBJ"), is_mesh_path("itokawa.icq")
    (True, False)
    """
    return Path(path).suffix.lower() in MESH_SUFFIXES


def _utf8(data: bytes) -> bytes:
    """``data`` itself when it is valid UTF-8, else the same text with each undecodable byte as U+FFFD."""
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("utf-8", errors="replace").encode("utf-8")
    return data


def _mesh_text_bytes(data: bytes, suffix: str) -> bytes:
    """The bytes of a mesh file with the text parts (comments, headers) made valid UTF-8.

    trimesh decodes text as UTF-8 and, when that fails, asks the optional ``charset_normalizer`` for
    the encoding (or, for PLY headers, fails outright). Mesh geometry is ASCII in every text format,
    so a byte that is not UTF-8 can only sit in a comment or a name: it is replaced by U+FFFD here and
    the numbers are untouched. Binary parts (binary PLY bodies, binary STL triangles) are left as they
    are; only the 80-byte header of a binary STL is text. Returns ``data`` itself when nothing changed.
    """
    if suffix == ".stl":
        if len(data) >= 84:
            count = int.from_bytes(data[80:84], "little")
            if len(data) == 84 + 50 * count:  # binary STL: only the header is text
                head = bytes(b if b < 0x80 else 0x20 for b in data[:80])
                return data if head == data[:80] else head + data[80:]
        return _utf8(data)
    if suffix == ".ply":
        end = data.find(b"end_header")
        if end < 0:
            return _utf8(data)
        eol = data.find(b"\n", end)
        eol = len(data) if eol < 0 else eol + 1
        head = data[:eol]
        if b"ascii" in head[:200].lower():
            return _utf8(data)
        clean = _utf8(head)
        return data if clean is head else clean + data[eol:]
    return _utf8(data)  # OBJ, OFF: text


def read_mesh(path: str | os.PathLike):
    """Read a triangle mesh (OBJ, PLY, STL, OFF) as a ``trimesh.Trimesh``, vertices as stored.

    Comments and headers may be in any encoding (bytes that are not UTF-8 are replaced, see
    :func:`_mesh_text_bytes`); the geometry must be readable.

    Raises
    ------
    InputFileError
        When trimesh cannot read the file, it has no triangles, or it holds NaN/inf coordinates.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.io.mesh import read_mesh, write_mesh
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "ellipsoid.ply"
    >>> write_mesh(ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km"), path)
    >>> mesh = read_mesh(path)
    >>> mesh.vertices.shape, mesh.faces.shape  # 6 q^2 + 2 vertices, 12 q^2 triangles
    ((98, 3), (192, 3))
    """
    import io

    import trimesh

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such file", str(path))
    data = path.read_bytes()
    suffix = path.suffix.lower()
    clean = _mesh_text_bytes(data, suffix)
    try:
        if clean is data:
            mesh = trimesh.load(str(path), force="mesh", process=False)
        else:
            mesh = trimesh.load(
                io.BytesIO(clean),
                file_type=suffix.lstrip("."),
                force="mesh",
                process=False,
                resolver=trimesh.resolvers.FilePathResolver(str(path)),
            )
    except Exception as exc:  # trimesh raises many types for bad files
        raise InputFileError(path, f"cannot read as a triangle mesh: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputFileError(path, "no triangles found")
    if not np.all(np.isfinite(mesh.vertices)):
        raise InputFileError(path, "vertex coordinates contain NaN or infinite values")
    return mesh


def write_mesh(shape, path: str | os.PathLike) -> None:
    """Write a triangle mesh to OBJ/PLY/STL/OFF, atomically; the format follows the suffix of ``path``.

    Parameters
    ----------
    shape : ShapeModel, TriangleMesh or ``trimesh.Trimesh``
        A ``ShapeModel`` is written triangulated on its distinct vertices (in the model's unit); a
        ``TriangleMesh`` (or anything with ``to_trimesh()``) as its vertices and triangles.
    path : path with a suffix of :data:`MESH_SUFFIXES`

    Raises
    ------
    SpcwarpError
        When the suffix is not a mesh suffix.

    Notes
    -----
    Mesh files record no length unit.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.io.mesh import write_mesh
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> mesh = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km").to_mesh()  # metres
    >>> write_mesh(mesh, folder / "ellipsoid.obj")
    >>> sum(line.startswith("f ") for line in (folder / "ellipsoid.obj").read_text().splitlines())
    192
    """
    if not is_mesh_path(path):
        raise SpcwarpError(f"{path}: not a mesh file suffix; use one of {', '.join(MESH_SUFFIXES)}")
    mesh = shape.to_trimesh() if isinstance(shape, ShapeModel) or hasattr(shape, "to_trimesh") else shape
    suffix = Path(path).suffix.lower()
    with atomic_path(path) as tmp:
        if suffix in (".obj", ".ply"):
            _write_exact(mesh.vertices, mesh.faces, tmp, suffix)
        else:
            mesh.export(str(tmp))


def _write_exact(vertices: np.ndarray, faces: np.ndarray, path: Path, suffix: str) -> None:
    """OBJ with shortest round-trip decimal vertices, or binary PLY with float64 vertices: reading the
    file back gives the vertices bit for bit (trimesh's own writers round to 8 decimals / float32)."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if suffix == ".obj":
        lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in v.tolist()]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f.tolist()]
        Path(path).write_text("\n".join(lines) + "\n", encoding="ascii")
        return
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(v)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    rec = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rec["n"] = 3
    rec["i"] = f
    Path(path).write_bytes(header.encode("ascii") + v.astype("<f8").tobytes() + rec.tobytes())
