"""ICQ shape models (docs/method.md section 7): labels, cube points, seams, facets and the ``ShapeModel`` type.

Grid layout used everywhere in spcwarp: ``vectors[f - 1, j, i]`` is v(i, j, f), shape
``(6, q + 1, q + 1, 3)``; flattening that array in C order gives label order
``Lv(i, j, f) - 1 = i + (q + 1) j + (q + 1)^2 (f - 1)`` (i fastest), which is the file order.

Contents: ICQ files (:func:`read_icq` with a :class:`SeamReport`, :func:`write_icq`); seam deduplication
(:func:`distinct_index`, ``ShapeModel.distinct_vertices``); facets and triangles; per-vertex normals
(:func:`vertex_normals`, corners included); densification q -> 2q (:func:`densify`); triangle-mesh
files (:func:`read_mesh`, :func:`write_mesh`, :func:`check_closed`); import of a closed mesh at any q
by radial ray casting on the device (:func:`import_mesh`, float64 numpy reference
:func:`spcwarp.shape.reference.import_mesh_reference`); exact relabelling of an ICQ model that was written as a triangle mesh
(:func:`recover_icq`). Physical properties are in :mod:`spcwarp.shape.properties`.

Units: an ICQ file records none, so every reader takes ``unit`` ("m" or "km"); published Gaskell models
are in km.
"""

from __future__ import annotations

import functools
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from spcwarp.core.atomic import atomic_path
from spcwarp.core.errors import InputFileError, SpcwarpError

if TYPE_CHECKING:
    from spcwarp.core.mesh import TriangleMesh

UNITS: dict[str, float] = {"m": 1.0, "km": 1000.0}
"""Length units an ICQ model may be stated in, with their size in metres."""


def unit_scale(unit: str) -> float:
    """Metres per ``unit`` (``"m"`` or ``"km"``); raises ``ValueError`` for anything else."""
    if unit not in UNITS:
        raise SpcwarpError(f"unknown length unit {unit!r}; use one of {', '.join(UNITS)}")
    return UNITS[unit]


def label(i: int | np.ndarray, j: int | np.ndarray, f: int | np.ndarray, q: int) -> int | np.ndarray:
    """Vector label Lv(i, j, f) = 1 + i + (q + 1) j + (q + 1)^2 (f - 1) (1-based, faces 1..6)."""
    return 1 + i + (q + 1) * j + (q + 1) ** 2 * (f - 1)


def cube_points_int(q: int) -> np.ndarray:
    """Cube points scaled by q, exactly, as integers: ``(6, q + 1, q + 1, 3)`` int64 with entries in [-q, q].

    With A = q a = 2 i - q and B = q b = 2 j - q the faces are (docs/method.md section 7):
    f1 = (A, -B, q), f2 = (A, -q, -B), f3 = (-q, -A, -B), f4 = (-A, q, -B), f5 = (q, A, -B),
    f6 = (A, B, -q).
    """
    if int(q) <= 0:
        raise SpcwarpError(f"q must be a positive integer, got {q}")
    q = int(q)
    j, i = np.meshgrid(np.arange(q + 1), np.arange(q + 1), indexing="ij")
    A = 2 * i - q
    B = 2 * j - q
    Q = np.full_like(A, q)
    faces = [
        (A, -B, Q),
        (A, -Q, -B),
        (-Q, -A, -B),
        (-A, Q, -B),
        (Q, A, -B),
        (A, B, -Q),
    ]
    return np.stack([np.stack(f, axis=-1) for f in faces]).astype(np.int64)


def cube_points(q: int) -> np.ndarray:
    """Cube points of every label on the cube [-1, 1]^3: ``(6, q + 1, q + 1, 3)`` float64."""
    return cube_points_int(q).astype(np.float64) / q


def distinct_index(q: int) -> tuple[np.ndarray, int]:
    """Seam deduplication: the distinct-vertex id of every label (a fresh copy; see :func:`_distinct_index`).

    Returns
    -------
    index : (6, q + 1, q + 1) int64
        Id in 0 .. n - 1 of the distinct vector each label stands for (labels sharing a cube point
        share an id; ids follow the first label at which each cube point appears).
    n : int
        Number of distinct vectors, 6 q^2 + 2.
    """
    index, n = _distinct_index(int(q))
    return index.copy(), n


@functools.lru_cache(maxsize=8)
def _distinct_index(q: int) -> tuple[np.ndarray, int]:
    """Seam deduplication: the distinct-vertex id of every label.

    Returns
    -------
    index : (6, q + 1, q + 1) int64
        Id in 0 .. n - 1 of the distinct vector each label stands for (labels sharing a cube point
        share an id; ids follow the first label at which each cube point appears).
    n : int
        Number of distinct vectors, 6 q^2 + 2.
    """
    pts = cube_points_int(q).reshape(-1, 3)
    _, first, inverse = np.unique(pts, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # renumber so ids follow label order of first appearance
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    ids = rank[inverse].reshape(6, q + 1, q + 1).astype(np.int64)
    ids.setflags(write=False)
    return ids, int(order.size)


def quad_labels(q: int) -> np.ndarray:
    """Facet corners in right-hand (outward) order: ``(6, q, q, 4)`` 0-based labels.

    Facet (i, j, f), i, j = 1..q, has corners Lv(i, j), Lv(i, j - 1), Lv(i - 1, j - 1), Lv(i - 1, j);
    entry ``[f - 1, j - 1, i - 1]`` holds them as 0-based label indices (``Lv - 1``).
    """
    return _quad_labels(int(q)).copy()


@functools.lru_cache(maxsize=4)
def _quad_labels(q: int) -> np.ndarray:
    """Cached, read-only :func:`quad_labels`."""
    f, j, i = np.meshgrid(np.arange(1, 7), np.arange(1, q + 1), np.arange(1, q + 1), indexing="ij")
    corners = [label(i, j, f, q), label(i, j - 1, f, q), label(i - 1, j - 1, f, q), label(i - 1, j, f, q)]
    out = np.stack(corners, axis=-1).astype(np.int64) - 1
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class ShapeModel:
    """An ICQ shape model: the vectors of all labels, in a stated length unit.

    Attributes
    ----------
    vectors : (6, q + 1, q + 1, 3) float64, in ``unit``
        ``vectors[f - 1, j, i]`` = v(i, j, f), body frame (origin at the centre of figure).
    unit : str
        ``"m"`` or ``"km"``: the unit of ``vectors`` (and of every derived length).
    albedo : (6, q + 1, q + 1) float64 or None
        Optional fourth column of an ICQ file, kept through read/write.
    """

    vectors: np.ndarray
    unit: str = "m"
    albedo: np.ndarray | None = field(default=None)

    def __post_init__(self) -> None:
        v = np.asarray(self.vectors, dtype=np.float64)
        if v.ndim != 4 or v.shape[0] != 6 or v.shape[1] != v.shape[2] or v.shape[3] != 3 or v.shape[1] < 2:
            raise SpcwarpError(f"ICQ vectors must have shape (6, q+1, q+1, 3), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise SpcwarpError("ICQ vectors contain NaN or infinite values")
        unit_scale(self.unit)
        object.__setattr__(self, "vectors", v)
        if self.albedo is not None:
            a = np.asarray(self.albedo, dtype=np.float64).reshape(v.shape[:3])
            object.__setattr__(self, "albedo", a)

    @property
    def q(self) -> int:
        """Grid resolution q (each face has q x q facets)."""
        return self.vectors.shape[1] - 1

    @property
    def n_vertices(self) -> int:
        """Distinct vectors after seam deduplication, 6 q^2 + 2."""
        return 6 * self.q**2 + 2

    @property
    def n_facets(self) -> int:
        """Quadrilateral facets, 6 q^2."""
        return 6 * self.q**2

    @property
    def n_triangles(self) -> int:
        """Triangles when each facet is split along a diagonal, 12 q^2."""
        return 12 * self.q**2

    def in_unit(self, unit: str) -> ShapeModel:
        """The same model with vectors expressed in ``unit``."""
        s = unit_scale(self.unit) / unit_scale(unit)
        return ShapeModel(self.vectors * s, unit, self.albedo)

    @classmethod
    def ellipsoid(cls, q: int, a: float, b: float, c: float, *, unit: str = "m") -> ShapeModel:
        """Tri-axial ellipsoid x^2/a^2 + y^2/b^2 + z^2/c^2 = 1 sampled along the ICQ directions.

        Parameters
        ----------
        q : int, grid resolution
        a, b, c : float, semi-axes in ``unit``
        """
        if min(a, b, c) <= 0:
            raise SpcwarpError("ellipsoid semi-axes must be positive")
        d = cube_points(q)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        r = 1.0 / np.sqrt((d[..., 0] / a) ** 2 + (d[..., 1] / b) ** 2 + (d[..., 2] / c) ** 2)
        return cls(d * r[..., None], unit)

    @classmethod
    def from_cube(cls, q: int, half_size: float, *, unit: str = "m") -> ShapeModel:
        """An axis-aligned cube of half-edge ``half_size``: the cube points scaled (exact)."""
        return cls(cube_points(q) * float(half_size), unit)

    def distinct_vertices(self) -> tuple[np.ndarray, np.ndarray]:
        """Deduplicated vertices: ``(vertices (6q^2+2, 3) float64, index (6, q+1, q+1) int64)``.

        Each distinct vertex is the mean of the labels that share its cube point (published models
        differ slightly along seams); ``index`` maps every label to its vertex.
        """
        index, n = distinct_index(self.q)
        flat = index.reshape(-1)
        v = self.vectors.reshape(-1, 3)
        sums = np.stack([np.bincount(flat, weights=v[:, k], minlength=n) for k in range(3)], axis=1)
        counts = np.bincount(flat, minlength=n).astype(np.float64)
        return sums / counts[:, None], index

    def quads(self) -> np.ndarray:
        """Facets as distinct-vertex indices in right-hand order: ``(6 q^2, 4)`` int64."""
        index, _ = _distinct_index(self.q)
        return index.reshape(-1)[_quad_labels(self.q).reshape(-1, 4)]

    def triangles(self) -> np.ndarray:
        """Facets split along the (corner 0, corner 2) diagonal: ``(12 q^2, 3)`` int64, outward."""
        qd = self.quads()
        t = np.empty((qd.shape[0], 2, 3), dtype=np.int64)
        t[:, 0] = qd[:, [0, 1, 2]]
        t[:, 1] = qd[:, [0, 2, 3]]
        return t.reshape(-1, 3)

    def to_mesh(self, *, unit: str = "m") -> TriangleMesh:
        """The triangulated model as the one mesh type of spcwarp.

        Parameters
        ----------
        unit : str, keyword-only
            Length unit of the mesh's vertices (default metres, what every stage expects).

        Returns
        -------
        TriangleMesh
            The distinct (seam-deduplicated) vertices in ``unit`` and the triangles of the ICQ grid
            (:meth:`triangles`, outward), as :meth:`to_trimesh`; with the model's albedo per distinct
            vertex (the mean over the labels sharing it) when it has one that is finite and >= 0.
        """
        from spcwarp.core.mesh import TriangleMesh

        model = self if unit == self.unit else self.in_unit(unit)
        verts, index = model.distinct_vertices()
        albedo = None
        if model.albedo is not None and np.all(np.isfinite(model.albedo)) and model.albedo.min() >= 0:
            flat = index.reshape(-1)
            counts = np.bincount(flat, minlength=len(verts)).astype(np.float64)
            albedo = np.bincount(flat, weights=model.albedo.reshape(-1), minlength=len(verts)) / counts
        return TriangleMesh(verts, model.triangles(), albedo)

    def to_trimesh(self):
        """The triangulated model as a ``trimesh.Trimesh`` (distinct vertices, in ``unit``)."""
        import trimesh

        verts, _ = self.distinct_vertices()
        return trimesh.Trimesh(verts, self.triangles(), process=False)

    def vertex_normals(self) -> np.ndarray:
        """Outward unit normal at every label: ``(6, q + 1, q + 1, 3)`` float64 (see :func:`vertex_normals`)."""
        return vertex_normals(self)

    def densify(self) -> ShapeModel:
        """The model at 2q by bilinear interpolation within each cell (see :func:`densify`)."""
        return densify(self)

    def seam_report(self, *, rtol: float = 1e-3) -> SeamReport:
        """Duplicated seam vectors that disagree by more than ``rtol`` x mean radius (see :class:`SeamReport`)."""
        return seam_report(self, rtol=rtol)


def icq_directions(q: int) -> np.ndarray:
    """Unit direction of every label (the normalised cube point): ``(6, q + 1, q + 1, 3)`` float64."""
    d = cube_points(q)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


# ---------------------------------------------------------------------------------------------
# Seam check
# ---------------------------------------------------------------------------------------------

DEFAULT_SEAM_RTOL = 1e-3
"""Default seam tolerance, as a fraction of the model's mean radius.

Published Gaskell models repeat seam vectors that differ by up to ~1e-4 of the body radius (rounding
of the written digits and independent updates of the faces); 1e-3 lets those through and flags seams
that are really torn (a wrong face order, a corrupted file).
"""


@dataclass(frozen=True)
class SeamReport:
    """Duplicated seam vectors of an ICQ model that disagree with the first label of their cube point.

    Attributes
    ----------
    rtol : float
        Tolerance as a fraction of the mean radius.
    tolerance : float
        The same tolerance as a length, in the model's unit.
    n_duplicates : int
        Labels that repeat an earlier label's cube point (6 (q+1)^2 - (6 q^2 + 2)).
    max_difference : float
        Largest distance between a duplicate and the first label of its cube point, model unit.
    mismatches : tuple of (int, int, float)
        ``(label, first_label, distance)`` for every duplicate beyond ``tolerance``; labels are 1-based
        Lv numbers (the line of a vector in the file is Lv + 1).
    """

    rtol: float
    tolerance: float
    n_duplicates: int
    max_difference: float
    mismatches: tuple[tuple[int, int, float], ...]

    @property
    def ok(self) -> bool:
        """True when every duplicated seam vector agrees within the tolerance."""
        return not self.mismatches

    def summary(self) -> str:
        """One line describing the result."""
        if self.ok:
            return (
                f"seams agree: {self.n_duplicates} duplicated vectors within {self.tolerance:.3g} "
                f"(max difference {self.max_difference:.3g})"
            )
        lab, first, dist = self.mismatches[0]
        return (
            f"{len(self.mismatches)} of {self.n_duplicates} duplicated seam vectors disagree by more than "
            f"{self.tolerance:.3g} ({self.rtol:g} x mean radius); max {self.max_difference:.3g}, "
            f"first: label {lab} (line {lab + 1}) vs label {first} (line {first + 1}), {dist:.3g}"
        )


def seam_report(model: ShapeModel, *, rtol: float = DEFAULT_SEAM_RTOL) -> SeamReport:
    """Compare every duplicated seam vector with the first label of its cube point.

    Parameters
    ----------
    model : ShapeModel
    rtol : float, tolerance as a fraction of the mean radius of the distinct vertices

    Returns
    -------
    SeamReport
    """
    index, n = _distinct_index(model.q)
    flat = index.reshape(-1)
    _, first = np.unique(flat, return_index=True)
    v = model.vectors.reshape(-1, 3)
    ref_label = first[flat]
    dup = ref_label != np.arange(flat.size)
    dist = np.linalg.norm(v - v[ref_label], axis=1)
    mean_radius = float(np.mean(np.linalg.norm(v[first], axis=1)))
    tol = rtol * mean_radius
    bad = np.nonzero(dup & (dist > tol))[0]
    mism = tuple((int(b) + 1, int(ref_label[b]) + 1, float(dist[b])) for b in bad)
    return SeamReport(
        rtol=float(rtol),
        tolerance=tol,
        n_duplicates=int(dup.sum()),
        max_difference=float(dist[dup].max()) if dup.any() else 0.0,
        mismatches=mism,
    )


# ---------------------------------------------------------------------------------------------
# ICQ files
# ---------------------------------------------------------------------------------------------


def _fields_per_line(text: str, n: int) -> np.ndarray:
    """Whitespace-separated fields on each of the ``n`` lines of ``text`` (vectorised over bytes)."""
    b = np.frombuffer(text.encode(), dtype=np.uint8)
    ws = (b == 32) | (b == 9) | (b == 10) | (b == 13) | (b == 11) | (b == 12)
    starts = np.flatnonzero(~ws & np.concatenate(([True], ws[:-1])))
    newlines = np.flatnonzero(b == 10)
    return np.bincount(np.searchsorted(newlines, starts), minlength=n)[:n]


def _parse_floats(text: str, count: int) -> np.ndarray | None:
    """All ``count`` numbers of ``text`` as float64, or None when some field is not a number."""
    import warnings as _w

    with _w.catch_warnings():
        _w.simplefilter("ignore")
        try:
            values = np.fromstring(text, dtype=np.float64, sep=" ")
        except ValueError:
            values = None
    if values is None or values.size != count:
        try:
            values = np.array(text.split(), dtype=np.float64)
        except ValueError:
            return None
    return values if values.size == count else None


def read_icq(
    path: str | os.PathLike,
    *,
    unit: str,
    return_report: bool = False,
    seam_rtol: float = DEFAULT_SEAM_RTOL,
) -> ShapeModel | tuple[ShapeModel, SeamReport]:
    """Read an ICQ file: q on the first line, then 6 (q+1)^2 vectors "x y z [albedo]" in label order.

    Fortran ``D`` exponents (``1.0D+00``) are accepted; a fourth column is kept as ``albedo``.

    Parameters
    ----------
    path : path of the file
    unit : ``"m"`` or ``"km"``, the length unit the file is written in (ICQ files carry none;
        published Gaskell models are in km)
    return_report : bool, also return the :class:`SeamReport`; otherwise a ``UserWarning`` is issued
        when duplicated seam vectors disagree
    seam_rtol : float, seam tolerance as a fraction of the mean radius

    Returns
    -------
    ShapeModel, or (ShapeModel, SeamReport) when ``return_report``

    Raises
    ------
    InputFileError
        Naming the file and line: empty or truncated file, wrong vector count for the stated q,
        q not a positive integer, wrong number of fields, non-numeric fields, NaN or infinite values.
    """
    unit_scale(unit)
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        raise InputFileError(path, f"not a text ICQ file ({exc.reason})") from None
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise InputFileError(path, "empty first line; an ICQ file starts with q", 1)
    head = lines[0].split()
    if len(head) != 1:
        raise InputFileError(path, f"the first line must hold q alone, found {lines[0].strip()!r}", 1)
    try:
        q = int(head[0])
    except ValueError:
        raise InputFileError(path, f"q must be a positive integer, found {head[0]!r}", 1) from None
    if q <= 0:
        raise InputFileError(path, f"q must be a positive integer, found {q}", 1)
    n = 6 * (q + 1) ** 2
    body = lines[1:]
    while body and not body[-1].strip():
        body.pop()
    if len(body) < n:
        raise InputFileError(
            path,
            f"truncated: q = {q} needs {n} vectors, the file ends after {len(body)}",
            len(body) + 1,
        )
    if len(body) > n:
        raise InputFileError(
            path,
            f"wrong vector count: q = {q} needs {n} vectors, found {len(body)} lines of vectors "
            f"(first extra line shown)",
            n + 2,
        )
    text_body = "\n".join(body).replace("D", "E").replace("d", "e") + "\n"
    ncols = _fields_per_line(text_body, n)
    ncol = int(ncols[0])
    if ncol not in (3, 4):
        raise InputFileError(path, f"expected 3 fields (x y z) or 4 (x y z albedo), found {ncol}", 2)
    odd = np.nonzero(ncols != ncol)[0]
    if odd.size:
        k = int(odd[0])
        raise InputFileError(path, f"expected {ncol} fields like line 2, found {ncols[k]}", k + 2)
    values = _parse_floats(text_body, n * ncol)
    if values is None:  # locate the first field that is not a number
        for k, row in enumerate(text_body.split("\n")):
            for c, x in enumerate(row.split()):
                try:
                    float(x)
                except ValueError:
                    raise InputFileError(
                        path, f"field {c + 1} is not a number: {body[k].split()[c]!r}", k + 2
                    ) from None
        raise InputFileError(path, "cannot parse the vectors as numbers")
    values = values.reshape(n, ncol)
    bad = np.nonzero(~np.isfinite(values).all(axis=1))[0]
    if bad.size:
        k = int(bad[0])
        raise InputFileError(path, f"NaN or infinite value: {body[k].strip()!r}", k + 2)
    vectors = values[:, :3].reshape(6, q + 1, q + 1, 3)
    albedo = values[:, 3].reshape(6, q + 1, q + 1) if ncol == 4 else None
    model = ShapeModel(vectors, unit, albedo)
    report = seam_report(model, rtol=seam_rtol)
    if return_report:
        return model, report
    if not report.ok:
        warnings.warn(f"{path}: {report.summary()}", UserWarning, stacklevel=2)
    return model


def write_icq(model: ShapeModel, path: str | os.PathLike) -> None:
    """Write ``model`` as an ICQ file (atomically): q, then 6 (q+1)^2 lines "x y z [albedo]".

    Values are written with 17 significant digits (``%.16e``), so a read gives back the same float64
    numbers; the file is in ``model.unit`` (not recorded in the file).
    """
    q = model.q
    data = model.vectors.reshape(-1, 3)
    if model.albedo is not None:
        data = np.column_stack([data, model.albedo.reshape(-1)])
    with atomic_path(path) as tmp:
        line = " ".join(["% .16e"] * data.shape[1]) + "\n"
        with open(tmp, "w") as f:
            f.write(f"{q:10d}\n")
            for s in range(0, data.shape[0], 65536):
                block = data[s : s + 65536]
                f.write((line * block.shape[0]) % tuple(block.ravel()))


# ---------------------------------------------------------------------------------------------
# Normals and densification
# ---------------------------------------------------------------------------------------------

_FACE_NORMAL_AXIS = ((2, 1), (1, -1), (0, -1), (1, 1), (0, 1), (2, -1))
"""(axis, sign) of the outward normal of faces 1..6 of the cube."""


def _point_keys(p: np.ndarray, q: int) -> np.ndarray:
    """Integer key of integer cube points ``p`` (..., 3) with entries in [-q, q]."""
    m = 2 * q + 1
    p = p.astype(np.int64) + q
    return (p[..., 0] * m + p[..., 1]) * m + p[..., 2]


def grid_neighbours(q: int) -> np.ndarray:
    """Distinct-vertex ids of the four grid neighbours of every label, across edges where needed.

    Returns
    -------
    (6, q + 1, q + 1, 4) int64
        Ids of v(i + 1, j), v(i - 1, j), v(i, j + 1), v(i, j - 1) of the label's own face; a step
        over a face edge lands on the adjacent face's grid point one step from that edge. At the
        8 cube corners two of the four steps lead to the same vertex (a corner has three neighbours).
    """
    cp = cube_points_int(q)
    index, _ = _distinct_index(q)
    keys = _point_keys(cp, q).reshape(-1)
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    sorted_ids = index.reshape(-1)[order]
    out = np.empty((6, q + 1, q + 1, 4), dtype=np.int64)
    for f in range(6):
        di = cp[f, 0, 1] - cp[f, 0, 0]
        dj = cp[f, 1, 0] - cp[f, 0, 0]
        axis, sign = _FACE_NORMAL_AXIS[f]
        for k, step in enumerate((di, -di, dj, -dj)):
            p = cp[f] + step
            over = np.abs(p) > q
            overshoot = np.where(over, np.abs(p) - q, 0).sum(axis=-1)
            p = np.clip(p, -q, q)
            p[..., axis] -= sign * overshoot
            pos = np.searchsorted(sorted_keys, _point_keys(p, q))
            out[f, :, :, k] = sorted_ids[pos]
    return out


def vertex_normals(model: ShapeModel) -> np.ndarray:
    """Outward unit normal at every label (docs/method.md section 7), float64.

    n(i, j, f) is the direction of (v(i, j+1) - v(i, j-1)) x (v(i+1, j) - v(i-1, j)) computed on the
    seam-deduplicated vertices, with neighbours across an edge taken from the adjacent face; at a
    cube corner (three neighbours) it is the normal of the triangle of the three. Labels that share
    a cube point get the same normal.

    Returns
    -------
    (6, q + 1, q + 1, 3) float64, unit vectors
    """
    verts, _ = model.distinct_vertices()
    nb = grid_neighbours(model.q)
    n = np.cross(verts[nb[..., 2]] - verts[nb[..., 3]], verts[nb[..., 0]] - verts[nb[..., 1]])
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    if np.any(norm == 0):
        raise SpcwarpError("degenerate shape model: a vertex normal has zero length (coincident neighbours)")
    return n / norm


def _densify_grid(g: np.ndarray) -> np.ndarray:
    """Bilinear refinement of (6, q+1, q+1, ...) to (6, 2q+1, 2q+1, ...); even points are the old points."""
    q = g.shape[1] - 1
    out = np.empty((6, 2 * q + 1, 2 * q + 1) + g.shape[3:], dtype=np.float64)
    out[:, ::2, ::2] = g
    out[:, 1::2, ::2] = 0.5 * (g[:, :-1, :] + g[:, 1:, :])
    out[:, ::2, 1::2] = 0.5 * (g[:, :, :-1] + g[:, :, 1:])
    out[:, 1::2, 1::2] = 0.25 * (g[:, :-1, :-1] + g[:, 1:, :-1] + g[:, :-1, 1:] + g[:, 1:, 1:])
    return out


def densify(model: ShapeModel) -> ShapeModel:
    """The model at 2q: bilinear interpolation within each cell; even points of the new grid are the old points.

    Edge midpoints depend only on the two edge vectors, so seams stay consistent; albedo (if any) is
    interpolated the same way.
    """
    alb = None if model.albedo is None else _densify_grid(model.albedo)
    return ShapeModel(_densify_grid(model.vectors), model.unit, alb)


# ---------------------------------------------------------------------------------------------
# Triangle meshes (OBJ, PLY, ...)
# ---------------------------------------------------------------------------------------------

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off")
"""File suffixes read and written as triangle meshes (by trimesh); any other file is an ICQ file."""


def is_mesh_path(path: str | os.PathLike) -> bool:
    """True when ``path`` names a triangle-mesh file (by suffix, see :data:`MESH_SUFFIXES`)."""
    return Path(path).suffix.lower() in MESH_SUFFIXES


def read_mesh(path: str | os.PathLike):
    """Read a triangle mesh (OBJ, PLY, STL, OFF) as a ``trimesh.Trimesh``, vertices as stored.

    Raises
    ------
    InputFileError
        When trimesh cannot read the file, it has no triangles, or it holds NaN/inf coordinates.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such file", str(path))
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise InputFileError(path, f"cannot read as a triangle mesh: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputFileError(path, "no triangles found")
    if not np.all(np.isfinite(mesh.vertices)):
        raise InputFileError(path, "vertex coordinates contain NaN or infinite values")
    return mesh


def check_closed(mesh, *, name: str = "mesh") -> None:
    """Raise ``SpcwarpError`` unless the triangle mesh is closed (watertight after merging duplicate vertices)
    and faces outward (positive signed volume)."""
    import trimesh

    merged = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=True)
    if not merged.is_watertight:
        raise SpcwarpError(f"{name}: the triangle mesh is not closed (it has boundary or non-manifold edges)")
    if not merged.is_winding_consistent:
        raise SpcwarpError(f"{name}: the triangle mesh's faces are not consistently oriented")
    if merged.volume <= 0:
        raise SpcwarpError(f"{name}: the triangle mesh faces inward (negative volume); flip its faces")


def write_mesh(shape, path: str | os.PathLike) -> None:
    """Write a ``ShapeModel`` (triangulated, distinct vertices) or a ``trimesh.Trimesh`` to OBJ/PLY/STL/OFF.

    The format follows the suffix of ``path``; the file is written atomically. Coordinates are in the
    model's unit (mesh files record none).
    """
    if not is_mesh_path(path):
        raise SpcwarpError(f"{path}: not a mesh file suffix; use one of {', '.join(MESH_SUFFIXES)}")
    mesh = shape.to_trimesh() if isinstance(shape, ShapeModel) else shape
    kwargs = {"include_normals": False} if Path(path).suffix.lower() == ".obj" else {}
    with atomic_path(path) as tmp:
        mesh.export(str(tmp), **kwargs)


# ---------------------------------------------------------------------------------------------
# Mesh import (radial ray casting)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImportReport:
    """What :func:`import_mesh` found along the ICQ directions.

    Attributes
    ----------
    center : (3,) float64, the casting centre, in the model unit
    n_rays : int, radial lines cast (one per distinct vertex, 6 q^2 + 2)
    n_multiple : int, radial lines whose first crossing from the centre is not the outermost one
        (overhangs or caves: there the ICQ model keeps only the outer surface)
    max_gap : float, largest difference outer - first crossing radius, model unit
    """

    center: np.ndarray
    n_rays: int
    n_multiple: int
    max_gap: float


def _import_setup(mesh, q: int, center):
    """Shared set-up of :func:`import_mesh` and :func:`spcwarp.shape.reference.import_mesh_reference`."""
    if int(q) != q or q <= 0:
        raise SpcwarpError(f"q must be a positive integer, got {q}")
    q = int(q)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if center is None:
        from spcwarp.shape.properties import mesh_properties

        center = mesh_properties(verts, faces).center_of_mass
    center = np.asarray(center, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(center)):
        raise SpcwarpError(f"centre must be finite, got {center}")
    index, n = _distinct_index(q)
    _, first = np.unique(index.reshape(-1), return_index=True)
    dirs = icq_directions(q).reshape(-1, 3)[first]
    return q, verts - center, faces, center, dirs, index


def _import_finish(q, r_out, r_in, dirs, index, center, unit, tol, return_report):
    miss = np.nonzero(r_out < 0)[0]
    if miss.size:
        d = dirs[miss[0]]
        raise SpcwarpError(
            f"{miss.size} of {r_out.size} ICQ directions never meet the mesh from the centre "
            f"({center[0]:.6g}, {center[1]:.6g}, {center[2]:.6g}), first along ({d[0]:.4f}, {d[1]:.4f}, "
            f"{d[2]:.4f}): the centre is outside the body or the mesh is not closed"
        )
    pts = center + dirs * r_out[:, None]
    model = ShapeModel(pts[index], unit)
    if not return_report:
        return model
    gap = r_out - np.where(r_in >= 0, r_in, r_out)
    rep = ImportReport(center, int(r_out.size), int(np.sum(gap > tol)), float(gap.max()))
    return model, rep


def import_mesh(
    mesh,
    q: int,
    *,
    unit: str,
    center=None,
    device: str | None = None,
    return_report: bool = False,
) -> ShapeModel | tuple[ShapeModel, ImportReport]:
    """Resample a closed triangle mesh into an ICQ model of resolution q by radial ray casting (Warp).

    From the centre, a ray along the ICQ direction of every distinct vertex is cast through a
    ``wp.Mesh`` BVH and the OUTERMOST crossing kept: v = centre + r_max d. The ICQ model is a radial
    function, so overhangs are bridged and caves filled: wherever a radial line crosses the surface
    more than once, only the outer surface survives and the non-star-shaped part of the body is lost
    (the report counts such directions). Vectors stay in the mesh's own frame (not shifted to the centre).

    Parameters
    ----------
    mesh : trimesh.Trimesh (or anything with ``vertices`` (n, 3) and ``faces`` (m, 3)), closed, outward
    q : int, ICQ resolution
    unit : ``"m"`` or ``"km"``, the unit of the mesh coordinates (mesh files record none)
    center : (3,) float, casting centre in that unit; default the mesh's volume centroid
    device : Warp device (``"cpu"``, ``"cuda:0"``); default Warp's default device
    return_report : bool, also return an :class:`ImportReport`

    Returns
    -------
    ShapeModel (``unit``), or (ShapeModel, ImportReport)

    Raises
    ------
    SpcwarpError
        When some direction never meets the mesh (centre outside the body, or a mesh with holes).

    Notes
    -----
    Float32 on the device: mesh points relative to the centre, radii with ~1e-7 relative error.
    """
    import warp as wp

    from spcwarp.core.runtime import init, resolve_device
    from spcwarp.kernels.shape.icq import radial_hits_kernel

    init()
    unit_scale(unit)
    device = resolve_device(device)
    q, rel, faces, center, dirs, index = _import_setup(mesh, q, center)
    r_far = 1.01 * float(np.linalg.norm(rel, axis=1).max()) + 1e-30
    scale = r_far
    with wp.ScopedDevice(device):
        wmesh = wp.Mesh(
            points=wp.array((rel / scale).astype(np.float32), dtype=wp.vec3),
            indices=wp.array(faces.astype(np.int32).reshape(-1), dtype=wp.int32),
        )
        wdirs = wp.array(dirs.astype(np.float32), dtype=wp.vec3)
        outer = wp.empty(dirs.shape[0], dtype=float)
        inner = wp.empty(dirs.shape[0], dtype=float)
        wp.launch(
            radial_hits_kernel,
            dim=dirs.shape[0],
            inputs=[wmesh.id, wdirs, 1.0, 1e-5, outer, inner],
            outputs=[],
        )
        r_out = outer.numpy().astype(np.float64)
        r_in = inner.numpy().astype(np.float64)
    r_out = np.where(r_out >= 0, r_out * scale, -1.0)
    r_in = np.where(r_in >= 0, r_in * scale, -1.0)
    return _import_finish(q, r_out, r_in, dirs, index, center, unit, 1e-5 * scale, return_report)


# ---------------------------------------------------------------------------------------------
# Exact recovery of an ICQ model written as a triangle mesh
# ---------------------------------------------------------------------------------------------


def _cube_rotations() -> np.ndarray:
    """The 24 proper rotations of the cube as integer matrices, (24, 3, 3)."""
    import itertools

    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            m = np.zeros((3, 3), dtype=np.int64)
            m[np.arange(3), perm] = signs
            if round(np.linalg.det(m)) == 1:
                mats.append(m)
    return np.array(mats)


def _quads_from_pairs(t1: np.ndarray, t2: np.ndarray) -> np.ndarray | None:
    """Quads (x0, x1, w, x2) from triangle pairs (x0, x1, x2), (.., x2, x1, w) sharing one edge; None if not."""
    quads = np.full((t1.shape[0], 4), -1, dtype=np.int64)
    found = np.zeros(t1.shape[0], dtype=np.int64)
    for k in range(3):
        x0, x1, x2 = t1[:, k], t1[:, (k + 1) % 3], t1[:, (k + 2) % 3]
        for m in range(3):
            hit = (t2[:, m] == x2) & (t2[:, (m + 1) % 3] == x1)
            w = t2[:, (m + 2) % 3]
            quads[hit] = np.stack([x0, x1, w, x2], axis=1)[hit]
            found += hit
    if np.any(found != 1) or np.any(quads < 0):
        return None
    return quads


def _pair_triangles(faces: np.ndarray) -> list[np.ndarray]:
    """Candidate quad pairings of a triangulated quad mesh: consecutive triangles, then shared longest edges."""
    out = []
    if faces.shape[0] % 2 == 0:
        qd = _quads_from_pairs(faces[0::2], faces[1::2])
        if qd is not None:
            out.append(qd)
    return out


def _pair_by_longest_edge(faces: np.ndarray, verts: np.ndarray) -> np.ndarray | None:
    e = np.stack([faces, np.roll(faces, -1, axis=1)], axis=-1)  # (m, 3, 2) edges k: (f[k], f[k+1])
    length = np.linalg.norm(verts[e[..., 0]] - verts[e[..., 1]], axis=-1)
    k = np.argmax(length, axis=1)
    le = np.sort(e[np.arange(faces.shape[0]), k], axis=1)
    key = le[:, 0] * verts.shape[0] + le[:, 1]
    order = np.argsort(key, kind="stable")
    ks = key[order]
    if ks.size % 2 or np.any(ks[0::2] != ks[1::2]) or np.any(ks[1:-1:2] == ks[2::2]):
        return None
    return _quads_from_pairs(faces[order[0::2]], faces[order[1::2]])


def recover_icq(mesh, *, unit: str) -> ShapeModel | None:
    """Recover the ICQ model a triangle mesh was written from, exactly, or ``None`` if it is not one.

    A mesh with 6 q^2 + 2 vertices and 12 q^2 triangles that are the quads of an ICQ grid split along a
    diagonal (vertex and face order free) is relabelled: triangles are paired into quads (consecutive
    triangles, or the two sharing their longest edge), the quad grid is walked face by face from a cube
    corner (a vertex of three quads) in the ICQ face layout, and of the 24 rotations of the cube the
    one whose label directions best match the vertex directions (seen from the vertex centroid) is
    kept. The result has the mesh's vertices as its vectors (no resampling); a model of the other
    diagonal split differs from the mesh only by the quad-vs-triangle difference of each cell.

    Parameters
    ----------
    mesh : trimesh.Trimesh (``vertices`` (n, 3), ``faces`` (m, 3)), outward
    unit : ``"m"`` or ``"km"``, the unit of the mesh coordinates

    Returns
    -------
    ShapeModel or None
    """
    unit_scale(unit)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    nv = verts.shape[0]
    q = int(round(np.sqrt(max(nv - 2, 0) / 6)))
    if q < 1 or 6 * q * q + 2 != nv or faces.shape[0] != 12 * q * q:
        return None
    candidates = _pair_triangles(faces)
    if not candidates:
        qd = _pair_by_longest_edge(faces, verts)
        candidates = [] if qd is None else [qd]
    for quads in candidates:
        labels = _label_quad_grid(quads, q, nv)
        if labels is not None:
            return _best_rotation(labels, verts, q, unit)
    return None


def _label_quad_grid(quads: np.ndarray, q: int, nv: int) -> np.ndarray | None:
    """Mesh vertex of every ICQ label, (6, q+1, q+1) int64, for one cube orientation; None if the quads
    do not form an ICQ grid."""
    m = quads.shape[0]
    if m != 6 * q * q:
        return None
    a = quads.reshape(-1)
    b = np.roll(quads, -1, axis=1).reshape(-1)
    keys = a * nv + b
    order = np.argsort(keys)
    skeys = keys[order]
    if np.any(skeys[1:] == skeys[:-1]):
        return None
    count = np.bincount(a, minlength=nv)
    corners = np.nonzero(count == 3)[0]
    if corners.size != 8 or np.count_nonzero(count == 4) != nv - 8:
        return None

    def find(u, v):
        """(quad, position of u) of the quads holding directed edges u -> v; None if any is missing."""
        k = np.asarray(u, dtype=np.int64) * nv + np.asarray(v, dtype=np.int64)
        pos = np.searchsorted(skeys, k)
        pos = np.minimum(pos, skeys.size - 1)
        if np.any(skeys[pos] != k):
            return None
        e = order[pos]
        return e // 4, e % 4

    def corner_of(qi, p, s):
        return quads[qi, (p + s) % 4]

    G = np.full((6, q + 1, q + 1), -1, dtype=np.int64)  # G[f, j, i]

    def fill_face(f: int, g00: int, g10: int) -> bool:
        G[f, 0, 0], G[f, 0, 1] = g00, g10
        for j in range(q):  # walk up column 0 with the horizontal edge (G(1,j) -> G(0,j)) of cell (1, j+1)
            r = find(G[f, j, 1], G[f, j, 0])
            if r is None:
                return False
            qi, p = r
            G[f, j + 1, 0] = corner_of(qi, p, 2)
            G[f, j + 1, 1] = corner_of(qi, p, 3)
        for i in range(1, q):  # column i -> column i + 1 with edges (G(i,j-1) -> G(i,j)) of cells (i+1, j)
            r = find(G[f, :-1, i], G[f, 1:, i])
            if r is None:
                return False
            qi, p = r
            G[f, 1:, i + 1] = corner_of(qi, p, 2)
            G[f, :-1, i + 1] = corner_of(qi, p, 3)
        return True

    # face 1 from a corner and one of its quads: cell (1, 1) has cycle (1,1) (1,0) (0,0) (0,1)
    c = int(corners[0])
    qi = int(np.nonzero(np.any(quads == c, axis=1))[0][0])
    p = int(np.nonzero(quads[qi] == c)[0][0])
    if not fill_face(0, c, int(quads[qi, (p + 3) % 4])):
        return None
    # faces 2-5 start on face 1's edges, face 6 on face 2's: the first label of their (0,0) and (1,0)
    # cube points lies on a face already walked (distinct ids follow label order)
    index, n = _distinct_index(q)
    flat_i = index.reshape(-1)
    _, first = np.unique(flat_i, return_index=True)
    flat_g = G.reshape(-1)
    for f in (1, 2, 3, 4, 5):
        g00 = flat_g[first[index[f, 0, 0]]]
        g10 = flat_g[first[index[f, 0, 1]]]
        if g00 < 0 or g10 < 0 or not fill_face(f, int(g00), int(g10)):
            return None
    # every cube point one vertex, every vertex one cube point, and the quads are the mesh's quads
    vert_of = np.full(n, -1, dtype=np.int64)
    vert_of[flat_i] = flat_g
    if np.any(vert_of[flat_i] != flat_g) or np.unique(vert_of).size != nv:
        return None
    ql = G.reshape(-1)[quad_labels(q).reshape(-1, 4)]

    def canonical(x):
        x = np.sort(x, axis=1)
        return x[np.lexsort(x.T[::-1])]

    if not np.array_equal(canonical(ql), canonical(quads)):
        return None
    return G


def _best_rotation(G: np.ndarray, verts: np.ndarray, q: int, unit: str) -> ShapeModel:
    """Re-orient a labelling by the cube rotation that best aligns label directions with the vertices."""
    cp = cube_points_int(q)
    keys = _point_keys(cp, q).reshape(-1)
    order = np.argsort(keys)
    skeys, svert = keys[order], G.reshape(-1)[order]
    d = verts - verts.mean(axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    dirs = icq_directions(q).reshape(-1, 3)
    pts = cp.reshape(-1, 3)
    sample = np.arange(0, pts.shape[0], max(1, pts.shape[0] // 20000))  # scoring needs no more labels

    def labelling(R, rows):  # label L takes the vertex that sat at cube point R P_L
        return svert[np.searchsorted(skeys, _point_keys(pts[rows] @ R.T, q))]

    scores = [float(np.einsum("ij,ij->", d[labelling(R, sample)], dirs[sample])) for R in _cube_rotations()]
    best = labelling(_cube_rotations()[int(np.argmax(scores))], slice(None))
    return ShapeModel(verts[best].reshape(6, q + 1, q + 1, 3), unit)
