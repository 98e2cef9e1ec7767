"""Seeding landmarks over the surface the images see: :func:`tile_landmarks` (docs/method.md sections 2 and 6).

Map centres sit on a lattice with spacing ``d = (1 - F)(2Q + 1) S`` (:attr:`TileSettings.spacing`):
two neighbouring maps of ``2Q + 1`` pixels of ``S`` metres then overlap by the fraction ``F`` of their
width. The lattice (:func:`lattice_points`) depends on the kind of surface:

- **terrain patch** (an open mesh, a height field seen from ``+z``): a square grid in ``x, y``,
  centred on the patch's bounding box, with as many nodes along each axis as fit a whole map
  footprint (half-width ``e = (Q + 1/2) S``) on the patch: ``n = floor((L - 2e) / d) + 1`` (at least 1)
  for a patch ``L`` metres wide; heights from rays cast along ``-z`` onto the mesh.
- **closed body** (every edge shared by two triangles): points drawn uniformly over the surface
  (:func:`surface_samples`, seeded; ``6 / (0.7 d)^2`` per square metre), thinned in farthest-point
  order (:func:`farthest_point_order`, from the highest point) until the farthest remaining sample
  is closer than ``0.7 d`` to a chosen one. The chosen centres are at least ``0.7 d`` apart, every
  point of the surface has one within about ``0.7 d``, nearest neighbours lie ``0.7 d`` to about
  ``d`` apart (so neighbouring maps overlap by ``F`` or more), and the density is the same on any
  shape, also under overhangs: a body of area ``A`` gets about ``1.1 A / d^2`` centres
  (``4.4 pi R^2 / d^2`` on a sphere of radius ``R``).

A candidate is kept when its centre is seen by at least ``min_images`` cameras: in front of the
camera (positive depth), in frame (``0 <= sample < width``, ``0 <= line < height``), not hidden (the
ray from the camera to the centre meets no triangle more than half a map pixel before it) and facing
the camera, ``(W - V) . u3 > 0`` with ``u3`` the map's up vector from
:func:`spcwarp.lmap.grid.create_lmap`. When more candidates remain than ``max_maps``, the maps are
chosen by :func:`capped_order`: first the well-seen candidates (a map there lies wholly in the
frame of at least half as many images as for the best-seen one, :func:`framed_counts`) in
farthest-point order from the best-seen one, which keeps them evenly spread, then the others. The maps are created with :func:`~spcwarp.lmap.grid.create_lmap`
(``u3`` the surface normal, axes from :func:`~spcwarp.lmap.grid.map_axes`) and named
``"AA0001"``, ``"AA0002"``, ... (:func:`landmark_name`) in lattice order. Everything is
deterministic.

Precision: candidates, projections and the selection are float64 on the host; rays are float32 on
the device relative to the mesh's bounding-box centre (:meth:`spcwarp.core.mesh.MeshBVH.ray_distances`),
and every map is created on that one BVH (no BVH per map), so map centres and heights carry float32
precision relative to that centre (0.1 mm at 1 km).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import MeshBVH, TriangleMesh
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.lmap.grid import create_lmap

MAX_CANDIDATES = 2_000_000
"""The most candidate points :func:`lattice_points` draws (beyond: raise the scale or lower the overlap)."""

CLOSED_RADIUS = 0.7
"""On closed bodies, map centres are at least ``CLOSED_RADIUS * spacing`` apart (see the module docstring)."""

CLOSED_SAMPLES = 6.0
"""Surface samples per ``(CLOSED_RADIUS * spacing)^2`` of area from which closed-body centres are chosen."""


@dataclass(frozen=True)
class TileSettings:
    """How landmarks are seeded over a surface (see the module docstring).

    Attributes
    ----------
    scale : float in (0, inf), metres per map pixel; default 1.0
        The map scale S.
    half_size : int in [1, 1000]; default 49
        The map half-size Q (maps of 2Q + 1 pixels, 99 by default as in SPC).
    overlap : float in [0, 0.9]; default 0.3
        The overlap fraction F of neighbouring maps: centres are ``(1 - F)(2Q + 1) S`` apart.
    max_maps : int in [1, 1000000]; default 10000
        At most this many maps (chosen in farthest-point order, see the module docstring).

    Examples
    --------
    >>> from spcwarp.project.tile import TileSettings
    >>> s = TileSettings(scale=0.5, half_size=49, overlap=0.3)
    >>> round(s.spacing, 6), s.extent
    (34.65, 24.75)
    >>> TileSettings(overlap=1.0)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --overlap: must be a number in [0, 0.9], got 1.0
    """

    scale: float = bounded(1.0, lo=0.0, lo_open=True, doc="map scale S", option="--scale", unit="m/pixel")
    half_size: int = bounded(
        49, lo=1, hi=1000, integer=True, doc="map half-size Q (maps of 2Q+1 pixels)", option="--half-size"
    )
    overlap: float = bounded(
        0.3, lo=0.0, hi=0.9, doc="overlap fraction F of neighbouring maps", option="--overlap"
    )
    max_maps: int = bounded(
        10000, lo=1, hi=1_000_000, integer=True, doc="at most this many maps", option="--max-maps"
    )

    def __post_init__(self) -> None:
        check_bounds(self)

    @property
    def spacing(self) -> float:
        """Distance between neighbouring map centres, metres: ``(1 - F)(2Q + 1) S``."""
        return (1.0 - self.overlap) * (2 * self.half_size + 1) * self.scale

    @property
    def extent(self) -> float:
        """Half-width of a map's footprint, metres: ``(Q + 1/2) S`` (:attr:`LMap.extent`)."""
        return (self.half_size + 0.5) * self.scale


def landmark_name(index: int) -> str:
    """SPC's 6-character landmark name of the ``index``-th map (0-based): two letters, four digits.

    ``AA0001`` .. ``AA9999``, then ``AB0001`` .. ``AZ9999``, ``BA0001``, ... up to ``ZZ9999``
    (6 759 324 names).

    Examples
    --------
    >>> from spcwarp.project.tile import landmark_name
    >>> landmark_name(0), landmark_name(9998), landmark_name(9999), landmark_name(26 * 9999)
    ('AA0001', 'AA9999', 'AB0001', 'BA0001')
    """
    i = int(index)
    if i < 0 or i >= 26 * 26 * 9999:
        raise SpcwarpError(f"landmark index must lie in [0, {26 * 26 * 9999 - 1}], got {index}")
    prefix, number = divmod(i, 9999)
    return f"{chr(65 + prefix // 26)}{chr(65 + prefix % 26)}{number + 1:04d}"


def is_closed(mesh: TriangleMesh) -> bool:
    """Whether every edge of the mesh is shared by exactly two triangles (a closed body).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.project.tile import is_closed
    >>> v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    >>> is_closed(TriangleMesh(v, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    True
    >>> is_closed(TriangleMesh(v, [[0, 2, 1], [0, 1, 3]]))
    False
    """
    t = mesh.triangles.astype(np.int64)
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges[:, 0] * (int(t.max()) + 1) + edges[:, 1], return_counts=True)
    return bool(np.all(counts == 2))


def _surface_area(mesh: TriangleMesh) -> float:
    tri = mesh.vertices[mesh.triangles]
    return float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())


def _terrain_lattice(mesh: TriangleMesh, bvh: MeshBVH, spacing: float, extent: float) -> np.ndarray:
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    axes = []
    for k in (0, 1):
        length = hi[k] - lo[k]
        n = max(1, int(math.floor((length - 2.0 * extent) / spacing + 1e-9)) + 1)
        if n * n > MAX_CANDIDATES:
            raise SpcwarpError(
                f"the tiling would need more than {MAX_CANDIDATES} maps; raise --scale or lower --overlap"
            )
        c = 0.5 * (lo[k] + hi[k])
        axes.append(c + (np.arange(n) - 0.5 * (n - 1)) * spacing)
    if len(axes[0]) * len(axes[1]) > MAX_CANDIDATES:
        raise SpcwarpError(
            f"the tiling would need more than {MAX_CANDIDATES} maps; raise --scale or lower --overlap"
        )
    y, x = np.meshgrid(axes[1], axes[0], indexing="ij")  # rows along y, x fastest
    top = hi[2] + max(hi[2] - lo[2], spacing)
    starts = np.stack([x.ravel(), y.ravel(), np.full(x.size, top)], axis=1)
    down = np.tile([0.0, 0.0, -1.0], (len(starts), 1))
    t = bvh.ray_distances(starts, down, max_distance=2.0 * (top - lo[2]) + spacing)
    ok = np.isfinite(t)
    pts = starts.copy()
    pts[:, 2] = top - t
    return pts[ok]


def surface_samples(mesh: TriangleMesh, n: int, *, seed: int = 0) -> np.ndarray:
    """``n`` points drawn uniformly over the mesh's surface area (seeded, so deterministic), float64.

    Parameters
    ----------
    mesh : TriangleMesh
    n : int >= 0
    seed : int, keyword-only

    Returns
    -------
    (n, 3) float64, metres

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.project.tile import surface_samples
    >>> plane = TriangleMesh([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    >>> p = surface_samples(plane, 1000)
    >>> p.shape, bool(p[:, 0].max() <= 2 and p[:, 1].max() <= 1), round(float(p[:, 0].mean()), 1)
    ((1000, 3), True, 1.0)
    """
    tri = mesh.vertices[mesh.triangles]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    face = rng.choice(len(tri), size=int(n), p=area / area.sum())
    r1, r2 = rng.random(int(n)), rng.random(int(n))
    s = np.sqrt(r1)
    w = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
    return np.einsum("nk,nkc->nc", w, tri[face])


def farthest_point_order(points: np.ndarray, *, first: int = 0, radius: float = 0.0) -> Iterator[int]:
    """Indices of ``points`` in farthest-point order, lazily.

    Starts at ``first``; each next index is the point farthest from all chosen so far; stops when
    that distance falls below ``radius`` (or the points run out). The chosen points are then at least
    ``radius`` apart and every point lies within ``radius`` of one of them. Deterministic (ties go
    to the lowest index).

    Parameters
    ----------
    points : (n, 3) float, metres
    first : int, keyword-only
    radius : float, metres, keyword-only

    Yields
    ------
    int

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.project.tile import farthest_point_order
    >>> x = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [4, 0, 0]])
    >>> list(farthest_point_order(x)), list(farthest_point_order(x, radius=1.5))
    ([0, 4, 2, 1, 3], [0, 4, 2])
    """
    import heapq

    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n == 0:
        return
    d = np.linalg.norm(points - points[first], axis=1)
    d[first] = 0.0
    yield int(first)
    heap = list(zip((-d).tolist(), range(n), strict=True))  # keys are upper bounds of the distances
    heapq.heapify(heap)
    tree = None
    chosen = 1
    while heap:
        key, i = heapq.heappop(heap)
        di = float(d[i])
        if di == 0.0:  # chosen, or a duplicate of a chosen point
            continue
        if -key != di:  # stale: the point came closer since it was pushed
            heapq.heappush(heap, (-di, i))
            continue
        if di < radius:
            return
        yield i
        chosen += 1
        if chosen < 64:  # far-reaching updates early on: all points at once
            d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
        else:
            if tree is None:
                tree = cKDTree(points)
            near = np.asarray(tree.query_ball_point(points[i], di), dtype=np.intp)
            d[near] = np.minimum(d[near], np.linalg.norm(points[near] - points[i], axis=1))
        d[i] = 0.0


WELL_SEEN_FRACTION = 0.5
"""With ``max_maps`` capping the tile, candidates seen by at least this fraction of the best-seen
candidate's image count are chosen first (:func:`capped_order`)."""


def framed_counts(
    points: np.ndarray, cameras: Sequence[Camera], seen: np.ndarray, *, radius: float
) -> np.ndarray:
    """How many cameras see each point with a map of half-width ``radius`` metres all in frame.

    A camera counts for a point when ``seen`` says it sees the point and the point projects at least
    ``radius / (depth * ifov)`` pixels inside every edge of the frame (the map's half-width in
    that image's pixels at the point's depth; the footprint test of image selection,
    ``SelectionSettings.full_coverage``, for a map facing the camera).

    Parameters
    ----------
    points : (n, 3) float, metres, body frame
    cameras : m Camera
    seen : (n, m) bool, from :func:`visible_from`
    radius : float, metres, keyword-only

    Returns
    -------
    (n,) int64
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    framed = np.zeros(seen.shape, dtype=bool)
    for j, cam in enumerate(cameras):
        s, l, depth = cam.project(points).T
        with np.errstate(invalid="ignore", divide="ignore"):
            m = radius / (np.abs(depth) * cam.ifov)
            ok = (s >= m) & (s <= cam.width - m) & (l >= m) & (l <= cam.height - m)
        framed[:, j] = seen[:, j] & ok
    return framed.sum(axis=1)


def capped_order(points: np.ndarray, counts: np.ndarray) -> Iterator[int]:
    """Order in which capped tiling takes candidates: well-seen ones first, each group evenly spread.

    Candidates seen by at least ``WELL_SEEN_FRACTION`` times the largest count come first, in
    farthest-point order from the best-seen one; the others follow, in farthest-point order among
    themselves. Plain farthest-point order over all candidates would start with the extremes of the
    seen area, the border strips that only two or three images reach, so that a small
    ``--max-maps`` would give maps that hardly constrain any camera.

    Parameters
    ----------
    points : (n, 3) float, metres, the candidate centres
    counts : (n,) int, how many images see each candidate

    Yields
    ------
    int, indices into ``points``, each once

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.project.tile import capped_order
    >>> pts = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [10, 0, 0]])
    >>> list(capped_order(pts, np.array([8, 8, 7, 2])))
    [0, 2, 1, 3]
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    counts = np.asarray(counts).reshape(-1)
    if not len(points):
        return
    well = counts >= WELL_SEEN_FRACTION * counts.max()
    for group in (np.flatnonzero(well), np.flatnonzero(~well)):
        if group.size:
            first = int(np.argmax(counts[group]))
            for k in farthest_point_order(points[group], first=first):
                yield int(group[k])


def _closed_lattice(mesh: TriangleMesh, spacing: float) -> np.ndarray:
    rho = CLOSED_RADIUS * spacing
    n = int(math.ceil(CLOSED_SAMPLES * _surface_area(mesh) / rho**2))
    if n > MAX_CANDIDATES:
        raise SpcwarpError(
            f"the tiling would need more than {MAX_CANDIDATES // 12} maps; raise --scale or lower --overlap"
        )
    samples = surface_samples(mesh, max(n, 1))
    order = farthest_point_order(samples, first=int(np.argmax(samples[:, 2])), radius=rho)
    return samples[list(order)]


def lattice_points(
    shape: Any, settings: TileSettings | None = None, *, closed: bool | None = None, device: str | None = None
) -> np.ndarray:
    """Candidate map centres on the surface: the lattice of the module docstring, in lattice order.

    Parameters
    ----------
    shape : TriangleMesh or anything :meth:`TriangleMesh.coerce` accepts (metres, body frame)
    settings : TileSettings, optional (defaults)
    closed : bool, keyword-only, optional
        Treat the shape as a closed body (True) or a terrain patch (False); default
        :func:`is_closed`.
    device : str, optional, keyword-only (Warp's default)

    Returns
    -------
    (n, 3) float64, metres: surface points (terrain: rows along ``y``, ``x`` fastest; closed: the
    farthest-point order)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.project.tile import TileSettings, lattice_points
    >>> plane = TriangleMesh([[-20, -20, 0], [20, -20, 0], [20, 20, 0], [-20, 20, 0]], [[0, 1, 2], [0, 2, 3]])
    >>> p = lattice_points(plane, TileSettings(scale=1.0, half_size=4, overlap=0.3), device="cpu")
    >>> len(p), np.round(np.diff(np.unique(p[:, 0])), 3).tolist()  # floor((40 - 9) / 6.3) + 1 = 5 per axis
    (25, [6.3, 6.3, 6.3, 6.3])
    """
    settings = TileSettings() if settings is None else settings
    mesh = TriangleMesh.coerce(shape)
    bvh = mesh.bvh(device)
    if closed is None:
        closed = is_closed(mesh)
    if closed:
        return _closed_lattice(mesh, settings.spacing)
    return _terrain_lattice(mesh, bvh, settings.spacing, settings.extent)


def visible_from(
    bvh: MeshBVH, points: np.ndarray, cameras: Sequence[Camera], *, tolerance: float, occlusion: bool = True
) -> np.ndarray:
    """Which cameras see which points: in front, in frame and (with ``occlusion``) not hidden.

    Parameters
    ----------
    bvh : MeshBVH of the shape
    points : (n, 3) float, metres, body frame (on the surface)
    cameras : m Camera
    tolerance : float, metres, keyword-only
        A hit this close before the point does not hide it.
    occlusion : bool, keyword-only; cast the rays (default True)

    Returns
    -------
    (n, m) bool
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    seen = np.zeros((len(points), len(cameras)), dtype=bool)
    for j, cam in enumerate(cameras):
        s, l, depth = cam.project(points).T
        with np.errstate(invalid="ignore"):
            ok = (depth > 0) & (s >= 0) & (s < cam.width) & (l >= 0) & (l < cam.height)
        idx = np.flatnonzero(ok)
        if occlusion and idx.size:
            d = points[idx] - cam.position
            dist = np.linalg.norm(d, axis=1)
            t = bvh.ray_distances(
                np.broadcast_to(cam.position, d.shape), d, max_distance=float(dist.max()) * 1.01 + tolerance
            )
            ok[idx] = t >= dist - (tolerance + 1e-6 * dist)
        seen[:, j] = ok
    return seen


def _cameras(metas: Sequence[Any]) -> list[Camera]:
    cams = []
    for k, m in enumerate(metas):
        cam = getattr(m, "camera", m)
        if not isinstance(cam, Camera):
            raise SpcwarpError(f"image {k}: expected an ImageMeta or a Camera, got {type(m).__name__}")
        cams.append(cam)
    return cams


def tile_landmarks(
    shape: Any,
    metas: Sequence[Any],
    *,
    settings: TileSettings | None = None,
    min_images: int = 2,
    closed: bool | None = None,
    occlusion: bool = True,
    device: str | None = None,
) -> list[LMap]:
    """Seed L-maps over the part of the surface that at least ``min_images`` images see.

    See the module docstring for the lattice, the visibility tests, the cap and the names.

    Parameters
    ----------
    shape : TriangleMesh or anything :meth:`TriangleMesh.coerce` accepts (metres, body frame): the
        current shape model
    metas : sequence of :class:`spcwarp.io.images.ImageMeta` (only their cameras are used) or of
        :class:`~spcwarp.core.camera.Camera`
    settings : TileSettings, keyword-only, optional (defaults)
    min_images : int >= 1, keyword-only; default 2
    closed : bool, keyword-only, optional; see :func:`lattice_points`
    occlusion : bool, keyword-only; test that the shape hides no centre (default True)
    device : str, optional, keyword-only (Warp's default)

    Returns
    -------
    list of LMap, at most ``settings.max_maps``, named ``AA0001``... in lattice order; each map's
    ``metadata["tile"]`` holds ``images`` (how many cameras see it), ``index`` (its lattice index)
    and ``spacing_m``

    Raises
    ------
    SpcwarpError
        On a bad ``min_images`` or something other than cameras in ``metas``.

    References
    ----------
    Gaskell et al. (2008), section 2 (landmarks tile the surface with overlapping maps).

    Examples
    --------
    A 40 m terrain patch seen by two cameras: a 5 x 5 grid of 9 x 9-pixel maps, 6.3 m apart.

    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.project.tile import TileSettings, tile_landmarks
    >>> plane = TriangleMesh([[-20, -20, 0], [20, -20, 0], [20, 20, 0], [-20, 20, 0]], [[0, 1, 2], [0, 2, 3]])
    >>> cams = [Camera.look_at([x, 0.0, 200.0], [0.0, 0.0, 0.0], focal_length=0.05, pixel_pitch=1e-4,
    ...                        width=128, height=128) for x in (-20.0, 20.0)]
    >>> maps = tile_landmarks(plane, cams, settings=TileSettings(scale=1.0, half_size=4), device="cpu")
    >>> len(maps), maps[0].name, maps[-1].name, maps[0].size, maps[0].metadata["tile"]["images"]
    (25, 'AA0001', 'AA0025', 9, 2)
    """
    settings = TileSettings() if settings is None else settings
    if not isinstance(settings, TileSettings):
        raise SpcwarpError(f"settings must be TileSettings, got {type(settings).__name__}")
    if isinstance(min_images, bool) or not isinstance(min_images, (int, np.integer)) or min_images < 1:
        raise SpcwarpError(f"min_images: must be an integer >= 1, got {min_images!r}")
    cameras = _cameras(metas)
    mesh = TriangleMesh.coerce(shape)
    bvh = mesh.bvh(device)
    points = lattice_points(mesh, settings, closed=closed, device=device)
    if len(cameras) < min_images or len(points) == 0:
        return []
    seen = visible_from(bvh, points, cameras, tolerance=0.5 * settings.scale, occlusion=occlusion)
    keep = np.flatnonzero(seen.sum(axis=1) >= min_images)
    if keep.size == 0:
        return []
    positions = np.stack([c.position for c in cameras])
    if keep.size <= settings.max_maps:
        order: Iterator[int] = iter(range(keep.size))
    else:
        framed = framed_counts(points[keep], cameras, seen[keep], radius=settings.half_size * settings.scale)
        order = capped_order(points[keep], framed)
    made: list[tuple[int, LMap, int]] = []
    for k in order:
        i = int(keep[k])
        try:
            lm = create_lmap(
                bvh, points[i], scale=settings.scale, half_size=settings.half_size, device=device
            )
        except SpcwarpError:  # the ray along -u3 through the point missed: no map here
            continue
        facing = ((positions - lm.center) @ lm.u3) > 0
        n_seen = int(np.count_nonzero(seen[i] & facing))
        if n_seen < min_images:
            continue
        made.append((i, lm, n_seen))
        if len(made) >= settings.max_maps:
            break
    made.sort(key=lambda item: item[0])
    out = []
    for k, (i, lm, n_seen) in enumerate(made):
        meta = dict(lm.metadata)
        meta["tile"] = {"images": n_seen, "index": i, "spacing_m": settings.spacing}
        out.append(lm.replace(name=landmark_name(k), metadata=meta))
    return out
