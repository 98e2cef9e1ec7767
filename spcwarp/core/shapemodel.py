"""The ICQ shape model type (docs/method.md section 7): labels, cube points, seams and :class:`ShapeModel`.

Grid layout used everywhere in spcwarp: ``vectors[f - 1, j, i]`` is v(i, j, f), shape
``(6, q + 1, q + 1, 3)``; flattening that array in C order gives label order
``Lv(i, j, f) - 1 = i + (q + 1) j + (q + 1)^2 (f - 1)`` (i fastest), which is the file order.

This is the data type the ICQ reader returns (:func:`spcwarp.io.icq.read_icq`), so it sits in
``spcwarp.core`` below the readers: labels and cube points, seam deduplication (:func:`distinct_index`,
``ShapeModel.distinct_vertices``) and the seam check that every ICQ read runs (:func:`seam_report`),
facets and triangles, and the conversion to the one triangle-mesh type (``ShapeModel.to_mesh``). The
algorithms on a model (vertex normals, densification, grid neighbours, mesh import, exact ICQ
recovery, properties) are in :mod:`spcwarp.shape`; the file formats in :mod:`spcwarp.io.icq` and
:mod:`spcwarp.io.mesh` (docs/formats.md).

Units: an ICQ file records none, so every model states its ``unit`` ("m" or "km"); published Gaskell
models are in km.

Examples
--------
>>> from spcwarp.core.shapemodel import ShapeModel
>>> m = ShapeModel.ellipsoid(4, 3.0, 2.0, 1.0, unit="km")
>>> m.q, m.n_vertices, m.n_triangles
(4, 98, 192)
>>> mesh = m.to_mesh(unit="m")
>>> mesh.n_vertices, float(abs(mesh.vertices).max()) == 3000.0
(98, True)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from spcwarp.core.errors import SpcwarpError

if TYPE_CHECKING:
    from spcwarp.core.mesh import TriangleMesh

UNITS: dict[str, float] = {"m": 1.0, "km": 1000.0}
"""Length units an ICQ model may be stated in, with their size in metres."""


def unit_scale(unit: str) -> float:
    """Metres per ``unit`` (``"m"`` or ``"km"``); raises ``SpcwarpError`` (a ``ValueError``) for anything else.

    Examples
    --------
    >>> from spcwarp.core.shapemodel import unit_scale
    >>> unit_scale("km"), unit_scale("m")
    (1000.0, 1.0)
    >>> unit_scale("au")
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: unknown length unit 'au'; use one of m, km
    """
    if unit not in UNITS:
        raise SpcwarpError(f"unknown length unit {unit!r}; use one of {', '.join(UNITS)}")
    return UNITS[unit]


def label(i: int | np.ndarray, j: int | np.ndarray, f: int | np.ndarray, q: int) -> int | np.ndarray:
    """Vector label Lv(i, j, f) = 1 + i + (q + 1) j + (q + 1)^2 (f - 1) (1-based, faces 1..6).

    Examples
    --------
    >>> from spcwarp.core.shapemodel import label
    >>> label(0, 0, 1, q=4), label(4, 4, 6, q=4)  # first and last of 6 (q + 1)^2 = 150 labels
    (1, 150)
    """
    return 1 + i + (q + 1) * j + (q + 1) ** 2 * (f - 1)


def cube_points_int(q: int) -> np.ndarray:
    """Cube points scaled by q, exactly, as integers: ``(6, q + 1, q + 1, 3)`` int64 with entries in [-q, q].

    With A = q a = 2 i - q and B = q b = 2 j - q the faces are (docs/method.md section 7):
    f1 = (A, -B, q), f2 = (A, -q, -B), f3 = (-q, -A, -B), f4 = (-A, q, -B), f5 = (q, A, -B),
    f6 = (A, B, -q).

    Examples
    --------
    >>> from spcwarp.core.shapemodel import cube_points_int
    >>> p = cube_points_int(2)
    >>> p.shape, p[0, 0, 0].tolist(), p[0, 2, 2].tolist()  # face 1 is z = +q
    ((6, 3, 3, 3), [-2, 2, 2], [2, -2, 2])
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
    """Cube points of every label on the cube [-1, 1]^3: ``(6, q + 1, q + 1, 3)`` float64.

    Examples
    --------
    >>> from spcwarp.core.shapemodel import cube_points
    >>> cube_points(2)[0, 0, 0].tolist(), cube_points(2)[0, 1, 1].tolist()
    ([-1.0, 1.0, 1.0], [0.0, 0.0, 1.0])
    """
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

    Examples
    --------
    >>> from spcwarp.core.shapemodel import distinct_index
    >>> index, n = distinct_index(2)
    >>> index.shape, n
    ((6, 3, 3), 26)
    >>> int(index[0, 2, 0]) == int(index[1, 0, 0])  # v(0, q, 1) and v(0, 0, 2) share a cube point
    True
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

    Examples
    --------
    >>> from spcwarp.core.shapemodel import quad_labels
    >>> quad_labels(2).shape, quad_labels(2)[0, 0, 0].tolist()  # facet (1, 1, 1)
    ((6, 2, 2, 4), [4, 1, 0, 3])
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

    Notes
    -----
    Read and written by :func:`spcwarp.io.icq.read_icq` / :func:`spcwarp.io.icq.write_icq` (and as
    triangles by :mod:`spcwarp.io.mesh`); vertex normals and densification are
    :func:`spcwarp.shape.icq.vertex_normals` and :func:`spcwarp.shape.icq.densify`.

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> m = ShapeModel.from_cube(3, 0.5)
    >>> m.vectors.shape, m.unit, float(m.in_unit("km").vectors.max())
    ((6, 4, 4, 3), 'm', 0.0005)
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
        """The same model with vectors expressed in ``unit``.

        Examples
        --------
        >>> from spcwarp.core.shapemodel import ShapeModel
        >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
        >>> m.in_unit("m").unit, float(m.in_unit("m").vectors.max())
        ('m', 1000.0)
        """
        s = unit_scale(self.unit) / unit_scale(unit)
        return ShapeModel(self.vectors * s, unit, self.albedo)

    @classmethod
    def ellipsoid(cls, q: int, a: float, b: float, c: float, *, unit: str = "m") -> ShapeModel:
        """Tri-axial ellipsoid x^2/a^2 + y^2/b^2 + z^2/c^2 = 1 sampled along the ICQ directions.

        Parameters
        ----------
        q : int, grid resolution
        a, b, c : float, semi-axes in ``unit``
        unit : ``"m"`` or ``"km"``, keyword-only

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.core.shapemodel import ShapeModel
        >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
        >>> m.q, m.n_vertices, m.unit
        (4, 98, 'km')
        >>> x, y, z = m.vectors.reshape(-1, 3).T
        >>> bool(np.allclose(x**2 + (y / 0.8) ** 2 + (z / 0.6) ** 2, 1.0))  # every vector on the surface
        True
        """
        if min(a, b, c) <= 0:
            raise SpcwarpError("ellipsoid semi-axes must be positive")
        d = cube_points(q)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        r = 1.0 / np.sqrt((d[..., 0] / a) ** 2 + (d[..., 1] / b) ** 2 + (d[..., 2] / c) ** 2)
        return cls(d * r[..., None], unit)

    @classmethod
    def from_cube(cls, q: int, half_size: float, *, unit: str = "m") -> ShapeModel:
        """An axis-aligned cube of half-edge ``half_size``: the cube points scaled (exact).

        Examples
        --------
        >>> from spcwarp.core.shapemodel import ShapeModel
        >>> cube = ShapeModel.from_cube(2, 0.5, unit="km")
        >>> cube.vectors[0, 0, 0].tolist(), cube.n_facets
        ([-0.5, 0.5, 0.5], 24)
        """
        return cls(cube_points(q) * float(half_size), unit)

    def distinct_vertices(self) -> tuple[np.ndarray, np.ndarray]:
        """Deduplicated vertices: ``(vertices (6q^2+2, 3) float64, index (6, q+1, q+1) int64)``.

        Each distinct vertex is the mean of the labels that share its cube point (published models
        differ slightly along seams); ``index`` maps every label to its vertex.

        Examples
        --------
        >>> from spcwarp.core.shapemodel import ShapeModel
        >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
        >>> vertices, index = m.distinct_vertices()
        >>> vertices.shape, index.shape, int(index.max()) + 1
        ((98, 3), (6, 5, 5), 98)
        """
        index, n = distinct_index(self.q)
        flat = index.reshape(-1)
        v = self.vectors.reshape(-1, 3)
        sums = np.stack([np.bincount(flat, weights=v[:, k], minlength=n) for k in range(3)], axis=1)
        counts = np.bincount(flat, minlength=n).astype(np.float64)
        return sums / counts[:, None], index

    def quads(self) -> np.ndarray:
        """Facets as distinct-vertex indices in right-hand order: ``(6 q^2, 4)`` int64.

        Examples
        --------
        >>> from spcwarp.core.shapemodel import ShapeModel
        >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
        >>> m.quads().shape
        (96, 4)
        """
        index, _ = _distinct_index(self.q)
        return index.reshape(-1)[_quad_labels(self.q).reshape(-1, 4)]

    def triangles(self) -> np.ndarray:
        """Facets split along the (corner 0, corner 2) diagonal: ``(12 q^2, 3)`` int64, outward.

        Examples
        --------
        >>> from spcwarp.core.shapemodel import ShapeModel
        >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
        >>> m.triangles().shape
        (192, 3)
        """
        qd = self.quads()
        t = np.empty((qd.shape[0], 2, 3), dtype=np.int64)
        t[:, 0] = qd[:, [0, 1, 2]]
        t[:, 1] = qd[:, [0, 2, 3]]
        return t.reshape(-1, 3)

    def distinct_albedo(self, index: np.ndarray | None = None) -> np.ndarray | None:
        """Albedo per distinct vertex (the mean of the labels that share it), ``(6 q^2 + 2,)`` float64;
        None when the model has no albedo. ``index`` is that of :meth:`distinct_vertices` (default: computed).

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.core.shapemodel import ShapeModel
        >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
        >>> ShapeModel(m.vectors, "km", albedo=np.full((6, 5, 5), 0.9)).distinct_albedo().shape
        (98,)
        >>> m.distinct_albedo() is None
        True
        """
        if self.albedo is None:
            return None
        if index is None:
            index, _ = _distinct_index(self.q)
        n = self.n_vertices
        flat = np.asarray(index).reshape(-1)
        sums = np.bincount(flat, weights=self.albedo.reshape(-1), minlength=n)
        return sums / np.bincount(flat, minlength=n)

    def to_mesh(self, *, unit: str = "m", albedo: bool = True) -> TriangleMesh:
        """The model as the spcwarp triangle mesh: THE conversion of an ICQ model to triangles.

        Parameters
        ----------
        unit : ``"m"`` (default) or ``"km"``, keyword-only
            Length unit of the mesh vertices (the model's own vectors are converted; a
            :class:`~spcwarp.core.mesh.TriangleMesh` handed to a stage is in metres).
        albedo : bool, keyword-only
            Carry the model's albedo column (it must then be finite and >= 0); False for geometry only.

        Returns
        -------
        TriangleMesh
            Vertices: the model's ``6 q^2 + 2`` distinct vertices (:meth:`distinct_vertices`), in
            ``unit``; triangles: :meth:`triangles` (``12 q^2``, outward); albedo: the mean albedo of the
            labels of each vertex when the model has one (:meth:`distinct_albedo`), else None.

        Examples
        --------
        >>> from spcwarp.core.shapemodel import ShapeModel
        >>> mesh = ShapeModel.from_cube(2, 1.0, unit="km").to_mesh()
        >>> mesh.n_triangles, round(mesh.volume() / 1e9, 12)
        (48, 8.0)
        """
        from spcwarp.core.mesh import TriangleMesh

        verts, index = self.distinct_vertices()
        scale = unit_scale(self.unit) / unit_scale(unit)
        return TriangleMesh(verts * scale, self.triangles(), self.distinct_albedo(index) if albedo else None)

    def to_trimesh(self):
        """The triangulated model as a ``trimesh.Trimesh`` (distinct vertices, in ``unit``), for code
        that works with trimesh (mesh files, containment tests); spcwarp's stages take :meth:`to_mesh`.

        Examples
        --------
        >>> from spcwarp.core.shapemodel import ShapeModel
        >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
        >>> tm = m.to_trimesh()
        >>> tm.is_watertight, len(tm.faces), round(float(tm.volume), 4)  # km^3
        (True, 192, 1.8285)
        """
        import trimesh

        verts, _ = self.distinct_vertices()
        return trimesh.Trimesh(verts, self.triangles(), process=False)

    def seam_report(self, *, rtol: float = 1e-3) -> SeamReport:
        """Duplicated seam vectors that disagree by more than ``rtol`` x mean radius (see :class:`SeamReport`).

        Examples
        --------
        >>> from spcwarp.core.shapemodel import ShapeModel
        >>> m = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
        >>> m.seam_report().ok
        True
        """
        return seam_report(self, rtol=rtol)


def icq_directions(q: int) -> np.ndarray:
    """Unit direction of every label (the normalised cube point): ``(6, q + 1, q + 1, 3)`` float64.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import icq_directions
    >>> d = icq_directions(2)
    >>> d.shape, d[0, 1, 1].tolist(), bool(np.allclose(np.linalg.norm(d, axis=-1), 1.0))
    ((6, 3, 3, 3), [0.0, 0.0, 1.0], True)
    """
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

    Examples
    --------
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> report = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km").seam_report()
    >>> report.ok, report.n_duplicates, report.summary()
    (True, 52, 'seams agree: 52 duplicated vectors within 0.000765 (max difference 0)')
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

    Examples
    --------
    A torn seam: label 1, v(0, 0, 1), moved by 10 m off the two labels that repeat its cube point.

    >>> from spcwarp.core.shapemodel import ShapeModel, seam_report
    >>> v = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km").vectors.copy()
    >>> v[0, 0, 0] += 0.01
    >>> report = seam_report(ShapeModel(v, "km"))
    >>> report.ok, [(lab, first) for lab, first, _ in report.mismatches]
    (False, [(51, 1), (80, 1)])
    >>> report.summary()
    '2 of 52 duplicated seam vectors disagree by more than 0.000765 (0.001 x mean radius); max 0.0173, ...'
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
