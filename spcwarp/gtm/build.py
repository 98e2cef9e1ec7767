"""The global topography model (GTM, Eq. 12): an ICQ model built from the L-maps of a project.

Method (docs/gtm.md)
--------------------
One stage at resolution q, repeated ``passes`` times:

1. **Move along the normal.** For every distinct ICQ vector v (6 q^2 + 2 of them, seams shared) with
   outward normal n of the current model (:func:`spcwarp.shape.icq.vertex_normals`), the L-maps whose
   centre lies within their reach of v (footprint diagonal plus the largest move) are found on the
   device in a ``wp.HashGrid`` of the map centres, built once per build. One Warp kernel, a thread per
   vector, loops over those (vector, map) pairs: it intersects the line v + t n with the map's
   bilinear height surface (Newton steps in the map frame, float32 map-local coordinates) and sums
   w t and w in float64, with w the map's bilinear 1 / sigma_h^2 times a tent that falls to 0 at the
   map border (so that neighbouring maps blend without seams). The vector moves to
   v + (sum w t / sum w) n.
2. **Redistribute evenly over each face.** The moved vectors, as the closed triangle mesh of the ICQ
   grid, are resampled along the ICQ directions from the body-frame origin (the outermost crossing
   of each radial line, :func:`spcwarp.shape.icq.import_mesh`): every face again carries the even
   cube-point layout of its q x q cells, and each distinct vector is computed once, so the labels
   along seams agree exactly (6 q^2 + 2 distinct vectors).
3. **Uncovered cells** (no map pair with a valid hit) keep their previous vector exactly and are
   flagged.

The densify chain runs q_0 -> 2 q_0 -> ... -> q (q_0 = ``start_q``, 32 by default: each stage's model
is :func:`spcwarp.shape.icq.densify`-ed and the maps are sampled again at the new vectors).

Precision: vector and map-centre geometry float64 (differences rounded to float32 map-local
coordinates in the kernel), map heights and weights float32, per-vector sums float64.

Examples
--------
>>> import numpy as np
>>> from spcwarp.core.lmaptype import LMap
>>> from spcwarp.core.shapemodel import ShapeModel
>>> from spcwarp.gtm.build import GTMSettings, build_gtm
>>> sphere = ShapeModel.ellipsoid(4, 100.0, 100.0, 100.0)
>>> k = np.arange(-6, 7) * 5.0
>>> x1, x2 = np.meshgrid(k, k)
>>> cap = LMap([0.0, 0.0, 102.0], np.eye(3), 5.0, 6, heights=np.sqrt(102.0**2 - x1**2 - x2**2) - 102.0,
...            sigma_h=np.full((13, 13), 0.5))
>>> res = build_gtm([cap], sphere, q=4, settings=GTMSettings(start_q=4), device="cpu")
>>> round(float(res.model.vectors[0, 2, 2, 2]), 3), int(res.uncovered.sum()) < res.uncovered.size
(102.0, True)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.runtime import init, resolve_device
from spcwarp.core.shapemodel import ShapeModel, _distinct_index
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.shape.icq import MAX_Q, densify, import_mesh, vertex_normals


@dataclass(frozen=True)
class GTMSettings:
    """Settings of :func:`build_gtm` (``spcwarp gtm build`` reads its defaults here).

    Attributes
    ----------
    start_q : int, first q of the densify chain q_0 -> 2 q_0 -> ... -> q, 1 .. 1024 (a q below it is
        built in one stage)
    passes : int, move-and-redistribute passes per stage, 1 .. 10 (the second uses the normals of the
        moved model)
    iterations : int, Newton steps of each normal-line / map-surface intersection, 1 .. 50
    min_cos : float, pairs whose normal makes more than acos(min_cos) with the map's u3 are skipped
        (far side of the body, steep walls), 0 .. 1
    max_offset : float, most a vector may move along its normal, as a fraction of the map half-width
        Q s, (0, 10]
    unknown_sigma : float, map pixels; the height sigma used for valid pixels whose ``sigma_h`` is
        infinite (maps built without formal errors), (0, 1e6]
    sigma_floor : float, map pixels; smallest sigma used in the weights, (0, 1e6]
    taper : bool, multiply the weights by a tent falling to 0 at each map's border
    radial_pass : bool, end every stage with one pass along the ICQ directions themselves: each
        covered vector moves along its own radial line to the weighted map height there, with no
        redistribution after it, so the GTM vectors lie on the map surfaces rather than on the
        linear interpolation between the normal-moved points (the pairs it skips by ``min_cos``, at
        the long ends of elongated bodies, keep the result of the normal passes). Measured on a
        rubble pile (q = 32 from 89 maps of 1 m): radial RMS 0.49 -> 0.47 m, volume -0.56 -> -0.49 %.
    """

    start_q: int = bounded(32, lo=1, hi=MAX_Q, integer=True, doc="first q of the densify chain")
    passes: int = bounded(2, lo=1, hi=10, integer=True, doc="move-and-redistribute passes per stage")
    iterations: int = bounded(8, lo=1, hi=50, integer=True, doc="Newton steps per intersection")
    min_cos: float = bounded(0.5, lo=0.0, hi=1.0, doc="least cosine between normal and map u3")
    max_offset: float = bounded(
        0.5, lo=0.0, lo_open=True, hi=10.0, doc="largest move, fraction of the map half-width"
    )
    unknown_sigma: float = bounded(
        1.0, lo=0.0, lo_open=True, hi=1e6, doc="sigma where sigma_h is unknown", unit="map pixels"
    )
    sigma_floor: float = bounded(0.01, lo=0.0, lo_open=True, hi=1e6, doc="least sigma", unit="map pixels")
    taper: bool = True
    radial_pass: bool = True

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass(frozen=True)
class GTMStage:
    """What one stage of the densify chain did (its last pass).

    Attributes
    ----------
    q : int
    pairs : int, (vector, candidate map) pairs sampled
    covered : int, distinct vectors with at least one valid map hit in some pass (of 6 q^2 + 2)
    rms_offset_m, max_offset_m : float, metres, RMS and largest move of the vectors covered in the last
        pass (along the radial lines with ``radial_pass``, else along the normals)
    rms_spread_m : float, metres, RMS over covered vectors of the weighted spread of the maps' offsets
        (how much overlapping maps disagree)
    """

    q: int
    pairs: int
    covered: int
    rms_offset_m: float
    max_offset_m: float
    rms_spread_m: float


@dataclass(frozen=True)
class GTMResult:
    """Result of :func:`build_gtm`.

    Attributes
    ----------
    model : ShapeModel, the GTM at q, in metres
    uncovered : (6, q + 1, q + 1) bool, labels no L-map covered in any pass of the last stage (they
        keep the previous model: the densified one of the stage before, or the starting model)
    stages : tuple of GTMStage, one per stage of the chain
    """

    model: ShapeModel
    uncovered: np.ndarray
    stages: tuple[GTMStage, ...]

    @property
    def covered_fraction(self) -> float:
        """Fraction of labels covered by maps at the last stage."""
        return float(1.0 - self.uncovered.mean())


def chain(q: int, start_q: int) -> list[int]:
    """The densify chain ending at q: halve q while it is even and stays >= ``start_q``.

    Examples
    --------
    >>> from spcwarp.gtm.build import chain
    >>> chain(512, 32), chain(32, 32), chain(48, 32), chain(16, 32)
    ([32, 64, 128, 256, 512], [32], [48], [16])
    """
    if int(q) != q or q < 1 or q > MAX_Q:
        raise SpcwarpError(f"q: must be an integer in [1, {MAX_Q}], got {q!r}")
    qs = [int(q)]
    while qs[0] % 2 == 0 and qs[0] // 2 >= start_q:
        qs.insert(0, qs[0] // 2)
    return qs


def pixel_weights(lmap: LMap, settings: GTMSettings) -> np.ndarray:
    """Per-pixel weights 1 / sigma^2 (1/m^2) of a map: 0 where not valid, float64 (N, N).

    Where ``sigma_h`` is infinite the sigma is ``unknown_sigma`` map pixels; sigma is at least
    ``sigma_floor`` map pixels.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.gtm.build import GTMSettings, pixel_weights
    >>> m = LMap(np.zeros(3), np.eye(3), 2.0, 1, valid=np.eye(3, dtype=bool))
    >>> pixel_weights(m, GTMSettings())[0].tolist()  # unknown sigma: one pixel, 2 m
    [0.25, 0.0, 0.0]
    """
    s = lmap.scale
    sig = np.where(np.isfinite(lmap.sigma_h), lmap.sigma_h, settings.unknown_sigma * s)
    sig = np.maximum(sig, settings.sigma_floor * s)
    return np.where(lmap.valid, 1.0 / sig**2, 0.0)


class MapStack:
    """The L-maps on a device, flat (heights, weights) plus per-map geometry: uploaded once per build.

    Parameters
    ----------
    lmaps : sequence of LMap (metres)
    settings : GTMSettings
    device : str

    Attributes
    ----------
    centers : (M, 3) float64, metres; axes : (M, 3, 3) float64; scales : (M,) float64;
    half_sizes : (M,) int64; reach : (M,) float64, metres, the radius around a centre in which a vector
        can meet the map (footprint diagonal plus the largest move)
    grid : wp.HashGrid of the map centres (float32, cell size :attr:`search`, the largest reach),
        queried by the sampling kernel
    """

    def __init__(self, lmaps: Sequence[LMap], settings: GTMSettings, device: str) -> None:
        init()
        if len(lmaps) == 0:
            raise SpcwarpError("no L-maps to build from")
        self.device = device
        self.m = len(lmaps)
        self.centers = np.array([lm.center for lm in lmaps], dtype=np.float64)
        self.axes = np.array([lm.axes for lm in lmaps], dtype=np.float64)
        self.scales = np.array([lm.scale for lm in lmaps], dtype=np.float64)
        self.half_sizes = np.array([lm.half_size for lm in lmaps], dtype=np.int64)
        self.max_offset = settings.max_offset * self.half_sizes * self.scales
        self.reach = (self.half_sizes + 1) * self.scales * np.sqrt(2.0) + self.max_offset
        sizes = (2 * self.half_sizes + 1) ** 2
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        if int(sizes.sum()) >= 2**31:
            raise SpcwarpError(
                f"{int(sizes.sum())} map pixels: more than a 32-bit index holds; build in parts"
            )
        h = np.concatenate([lm.heights.reshape(-1) for lm in lmaps]).astype(np.float32)
        w = np.concatenate([pixel_weights(lm, settings).reshape(-1) for lm in lmaps]).astype(np.float32)
        with wp.ScopedDevice(device):
            self.w_centers = wp.array(self.centers, dtype=wp.vec3d)
            self.w_u1 = wp.array(self.axes[:, 0].astype(np.float32), dtype=wp.vec3)
            self.w_u2 = wp.array(self.axes[:, 1].astype(np.float32), dtype=wp.vec3)
            self.w_u3 = wp.array(self.axes[:, 2].astype(np.float32), dtype=wp.vec3)
            self.w_scales = wp.array(self.scales.astype(np.float32), dtype=float)
            self.w_half = wp.array(self.half_sizes.astype(np.int32), dtype=wp.int32)
            self.w_offsets = wp.array(offsets.astype(np.int32), dtype=wp.int32)
            self.w_heights = wp.array(h, dtype=float)
            self.w_weights = wp.array(w, dtype=float)
            self.w_max_offset = wp.array(self.max_offset.astype(np.float32), dtype=float)
            self.w_reach = wp.array(self.reach.astype(np.float32), dtype=float)
            self.search = float(self.reach.max())
            dim = int(np.clip(np.ceil(np.ptp(self.centers, axis=0).max() / self.search) + 1, 1, 128))
            self.grid = wp.HashGrid(dim, dim, dim)
            self.w_grid_points = wp.array(self.centers.astype(np.float32), dtype=wp.vec3)  # kept alive
            self.grid.build(self.w_grid_points, self.search)


def normal_offsets(
    vertices: np.ndarray,
    normals: np.ndarray,
    stack: MapStack,
    settings: GTMSettings,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Weighted mean offset along the normal of every vector to the L-map surfaces (one Warp launch:
    a thread per vector, its maps found in the stack's hash grid of map centres).

    Parameters
    ----------
    vertices : (n, 3) float64, metres; normals : (n, 3) float, unit
    stack : MapStack (its device is used)
    settings : GTMSettings

    Returns
    -------
    offset : (n,) float64, metres (0 where no map covers the vector)
    weight : (n,) float64, 1/m^2, the sum of the pair weights (0: uncovered)
    spread : (n,) float64, metres, weighted standard deviation of the maps' offsets
    pairs : int, (vector, map) pairs within reach that were sampled

    References
    ----------
    Gaskell et al. (2008), Eq. 12.
    """
    from spcwarp.kernels.gtm.build import normal_offsets_kernel

    v = np.ascontiguousarray(vertices, dtype=np.float64)
    n = v.shape[0]
    with wp.ScopedDevice(stack.device):
        swt = wp.zeros(n, dtype=wp.float64)
        sw = wp.zeros(n, dtype=wp.float64)
        swtt = wp.zeros(n, dtype=wp.float64)
        cand = wp.zeros(n, dtype=wp.int32)
        wp.launch(
            normal_offsets_kernel,
            dim=n,
            inputs=[
                stack.grid.id, stack.search, wp.array(v, dtype=wp.vec3d),
                wp.array(np.asarray(normals, dtype=np.float32), dtype=wp.vec3), stack.w_centers, stack.w_u1,
                stack.w_u2, stack.w_u3, stack.w_scales, stack.w_half, stack.w_offsets, stack.w_heights,
                stack.w_weights, stack.w_max_offset, stack.w_reach, float(settings.min_cos),
                int(settings.iterations), int(bool(settings.taper)),
            ],
            outputs=[swt, sw, swtt, cand],
        )  # fmt: skip
        wt, w, wtt = swt.numpy(), sw.numpy(), swtt.numpy()
        pairs = int(cand.numpy().astype(np.int64).sum())
    has = w > 0
    t = np.where(has, wt / np.where(has, w, 1.0), 0.0)
    var = np.where(has, wtt / np.where(has, w, 1.0) - t * t, 0.0)
    return t, w, np.sqrt(np.maximum(var, 0.0)), pairs


def _start_model(shape: Any, q0: int, device: str) -> ShapeModel:
    """The current model at the first q of the chain, in metres."""
    if isinstance(shape, ShapeModel):
        m = shape.in_unit("m")
        while m.q < q0 and q0 % (2 * m.q) == 0 and (q0 // m.q) & (q0 // m.q - 1) == 0:
            m = densify(m)
        if m.q == q0:
            return m
        mesh = m.to_mesh(unit="m", albedo=False)
    else:
        mesh = TriangleMesh.coerce(shape)
    return import_mesh(
        SimpleNamespace(vertices=mesh.vertices, faces=mesh.triangles),
        q0,
        unit="m",
        center=np.zeros(3),
        device=device,
    )


def _redistribute(model: ShapeModel, moved: np.ndarray, device: str) -> np.ndarray:
    """Distinct vectors resampled along the ICQ directions on the mesh of the moved vectors."""
    out = import_mesh(
        SimpleNamespace(vertices=moved, faces=model.triangles()),
        model.q,
        unit="m",
        center=np.zeros(3),
        device=device,
    )
    verts, _ = out.distinct_vertices()
    return verts


def gtm_stage(
    model: ShapeModel, stack: MapStack, settings: GTMSettings, *, device: str
) -> tuple[ShapeModel, np.ndarray, GTMStage]:
    """One stage of :func:`build_gtm` at the model's q: ``settings.passes`` move-and-redistribute passes
    (then, with ``settings.radial_pass``, one pass along the ICQ directions).

    Parameters
    ----------
    model : ShapeModel, metres
    stack : MapStack
    settings : GTMSettings
    device : str, keyword-only

    Returns
    -------
    model : ShapeModel, metres, the same q
    covered : (6 q^2 + 2,) bool, distinct vectors with a map hit in some pass (the others kept
        their place exactly)
    stage : GTMStage

    References
    ----------
    Gaskell et al. (2008), Eq. 12.
    """
    index, _ = _distinct_index(model.q)
    _, first = np.unique(index.reshape(-1), return_index=True)
    ever = np.zeros(first.size, dtype=bool)
    for _ in range(settings.passes):
        verts, _ = model.distinct_vertices()
        normals = vertex_normals(model).reshape(-1, 3)[first]
        t, w, spread, pairs = normal_offsets(verts, normals, stack, settings)
        covered = w > 0
        ever |= covered
        moved = verts + t[:, None] * normals
        new = _redistribute(model, moved, device)
        new[~covered] = verts[~covered]
        model = ShapeModel(new[index], "m")
    if settings.radial_pass:
        verts, _ = model.distinct_vertices()
        radial = verts / np.linalg.norm(verts, axis=1)[:, None]
        t, w, spread, pairs = normal_offsets(verts, radial, stack, settings)
        covered = w > 0
        ever |= covered
        new = verts.copy()
        new[covered] += t[covered, None] * radial[covered]
        model = ShapeModel(new[index], "m")
    tc = t[covered]
    stage = GTMStage(
        q=model.q,
        pairs=pairs,
        covered=int(ever.sum()),
        rms_offset_m=float(np.sqrt(np.mean(tc**2))) if tc.size else 0.0,
        max_offset_m=float(np.abs(tc).max()) if tc.size else 0.0,
        rms_spread_m=float(np.sqrt(np.mean(spread[covered] ** 2))) if tc.size else 0.0,
    )
    return model, ever, stage


def build_gtm(
    lmaps: Sequence[LMap],
    shape: Any,
    *,
    q: int,
    settings: GTMSettings | None = None,
    device: str | None = None,
) -> GTMResult:
    """Build the global topography model (Eq. 12) from L-maps, along the densify chain up to q.

    Parameters
    ----------
    lmaps : sequence of LMap (metres; heights, valid, sigma_h are used)
    shape : the current model: a ShapeModel (any unit) or a closed triangle mesh in metres
        (TriangleMesh, trimesh, ``(vertices, triangles)``), star-shaped about the body-frame origin;
        resampled to the chain's first q where needed
    q : int, the final resolution (1 .. 1024), keyword-only
    settings : GTMSettings, keyword-only (default ``GTMSettings()``)
    device : Warp device, keyword-only (default Warp's default)

    Returns
    -------
    GTMResult (model in metres; ``res.model.in_unit("km")`` for published-style files)

    References
    ----------
    Gaskell et al. (2008), Eq. 12 (the GTM from the landmark maps).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.gtm.build import GTMSettings, build_gtm
    >>> flat = LMap([0.0, 0.0, 101.0], np.eye(3), 4.0, 5, sigma_h=np.full((11, 11), 1.0))  # a plane z = 101
    >>> res = build_gtm([flat], ShapeModel.ellipsoid(2, 100.0, 100.0, 100.0), q=4,
    ...                 settings=GTMSettings(start_q=2), device="cpu")
    >>> [s.q for s in res.stages], round(float(res.model.vectors[0, 2, 2, 2]), 3)
    ([2, 4], 101.0)
    """
    settings = GTMSettings() if settings is None else settings
    init()
    dev = resolve_device(device)
    qs = chain(q, settings.start_q)
    stack = MapStack(lmaps, settings, dev)
    model = _start_model(shape, qs[0], dev)
    stages = []
    covered = None
    for k in range(len(qs)):
        if k > 0:
            model = densify(model)
        model, covered, st = gtm_stage(model, stack, settings, device=dev)
        stages.append(st)
    index, _ = _distinct_index(model.q)
    uncovered = ~covered[index]
    return GTMResult(model=model, uncovered=uncovered, stages=tuple(stages))
