"""ICQ shape models (SPEC.md section 7): labels, cube points, seams, facets and the ``ShapeModel`` type.

Grid layout used everywhere in spcwarp: ``vectors[f - 1, j, i]`` is v(i, j, f), shape
``(6, q + 1, q + 1, 3)``; flattening that array in C order gives label order
``Lv(i, j, f) - 1 = i + (q + 1) j + (q + 1)^2 (f - 1)`` (i fastest), which is the file order.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

UNITS: dict[str, float] = {"m": 1.0, "km": 1000.0}
"""Length units an ICQ model may be stated in, with their size in metres."""


def unit_scale(unit: str) -> float:
    """Metres per ``unit`` (``"m"`` or ``"km"``); raises ``ValueError`` for anything else."""
    if unit not in UNITS:
        raise ValueError(f"unknown length unit {unit!r}; use one of {', '.join(UNITS)}")
    return UNITS[unit]


def label(i: int | np.ndarray, j: int | np.ndarray, f: int | np.ndarray, q: int) -> int | np.ndarray:
    """Vector label Lv(i, j, f) = 1 + i + (q + 1) j + (q + 1)^2 (f - 1) (1-based, faces 1..6)."""
    return 1 + i + (q + 1) * j + (q + 1) ** 2 * (f - 1)


def cube_points_int(q: int) -> np.ndarray:
    """Cube points scaled by q, exactly, as integers: ``(6, q + 1, q + 1, 3)`` int64 with entries in [-q, q].

    With A = q a = 2 i - q and B = q b = 2 j - q the faces are (SPEC.md section 7):
    f1 = (A, -B, q), f2 = (A, -q, -B), f3 = (-q, -A, -B), f4 = (-A, q, -B), f5 = (q, A, -B),
    f6 = (A, B, -q).
    """
    if int(q) <= 0:
        raise ValueError(f"q must be a positive integer, got {q}")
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
    ids = rank[inverse]
    return ids.reshape(6, q + 1, q + 1).astype(np.int64), int(order.size)


def quad_labels(q: int) -> np.ndarray:
    """Facet corners in right-hand (outward) order: ``(6, q, q, 4)`` 0-based labels.

    Facet (i, j, f), i, j = 1..q, has corners Lv(i, j), Lv(i, j - 1), Lv(i - 1, j - 1), Lv(i - 1, j);
    entry ``[f - 1, j - 1, i - 1]`` holds them as 0-based label indices (``Lv - 1``).
    """
    f, j, i = np.meshgrid(np.arange(1, 7), np.arange(1, q + 1), np.arange(1, q + 1), indexing="ij")
    corners = [label(i, j, f, q), label(i, j - 1, f, q), label(i - 1, j - 1, f, q), label(i - 1, j, f, q)]
    return np.stack(corners, axis=-1).astype(np.int64) - 1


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
            raise ValueError(f"ICQ vectors must have shape (6, q+1, q+1, 3), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("ICQ vectors contain NaN or infinite values")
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
            raise ValueError("ellipsoid semi-axes must be positive")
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
        sums = np.zeros((n, 3))
        np.add.at(sums, flat, self.vectors.reshape(-1, 3))
        counts = np.bincount(flat, minlength=n).astype(np.float64)
        return sums / counts[:, None], index

    def quads(self) -> np.ndarray:
        """Facets as distinct-vertex indices in right-hand order: ``(6 q^2, 4)`` int64."""
        index, _ = distinct_index(self.q)
        return index.reshape(-1)[quad_labels(self.q).reshape(-1, 4)]

    def triangles(self) -> np.ndarray:
        """Facets split along the (corner 0, corner 2) diagonal: ``(12 q^2, 3)`` int64, outward."""
        qd = self.quads()
        t = np.empty((qd.shape[0], 2, 3), dtype=np.int64)
        t[:, 0] = qd[:, [0, 1, 2]]
        t[:, 1] = qd[:, [0, 2, 3]]
        return t.reshape(-1, 3)

    def to_trimesh(self):
        """The triangulated model as a ``trimesh.Trimesh`` (distinct vertices, in ``unit``)."""
        import trimesh

        verts, _ = self.distinct_vertices()
        return trimesh.Trimesh(verts, self.triangles(), process=False)
