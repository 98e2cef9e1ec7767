"""L-map construction (docs/method.md sections 2-5): the outer SPC iteration that turns images into an L-map.

One outer iteration is: extract (ortho-rectify every selected image onto the map grid at the current
heights) -> alternate the per-image gain/background (Lambda_k, Phi_k) estimate with the per-pixel
slope/albedo solve -> integrate the slopes into heights (Eq. 5, with constraining heights h_c of
weight w_c) -> refit the map's BVH with the new heights -> re-extract. It stops when the RMS
height change of an iteration falls below ``MappingSettings.height_tolerance`` (in map pixels s), or
after ``max_iterations``; every iteration is recorded in a :class:`History`.

The iteration runs on the device (:class:`spcwarp.lmap.loop.MapLoop`, one per map size): the maps'
state and their samples stay there across iterations, and each iteration reads back only per-map
scalars for the convergence test and the :class:`IterationRecord`. The host path it replaced is kept
as the reference :class:`spcwarp.lmap.reference.HostLoopReference`.

This module is host code only: the kernels live in the stage modules it calls
(:mod:`spcwarp.lmap.loop`, :mod:`spcwarp.lmap.extract`, :mod:`spcwarp.lmap.slopes`,
:mod:`spcwarp.lmap.integrate`, :mod:`spcwarp.lmap.grid`). It never imports the renderer.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import MeshBVH
from spcwarp.core.runtime import init, resolve_device
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.lmap.extract import (
    ImageStack,
    SelectionSettings,
    select_table,
)
from spcwarp.lmap.grid import cast_heights, shape_bvh
from spcwarp.lmap.loop import MapLoop

# ---------------------------------------------------------------------------------------------------
# settings and history
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MappingSettings:
    """Settings of the outer L-map iteration.

    Numeric fields carry their valid ranges (:func:`spcwarp.core.validate.bounded`, checked on creation).

    Attributes
    ----------
    max_iterations : int, 1 .. 1000
        Upper bound on outer iterations (extract -> solve -> integrate).
    height_tolerance : float, map pixels
        Stop once the RMS height change of an iteration, sqrt(mean(dh^2)) / s over the map, is below
        this. (The largest change is recorded too but is not the criterion: a few pixels on boulder
        edges and in shadow keep moving by a few hundredths of s long after the map has settled.)
    integration : str
        ``"multigrid"`` (default: V-cycles with the red-black smoother) or ``"jacobi"`` (red-black Jacobi,
        the reference solver).
    integration_tolerance : float
        Convergence tolerance handed to the height integrator: relative residual ||b - A h|| / ||b||
        of the Eq. 5 system.
    integration_max_sweeps : int
        Cap on sweeps (Jacobi) or V-cycles (multigrid) per integration.
    constraint_weight : float
        w_c of Eq. 5, dimensionless: the weight of h_c relative to one neighbour term. Used where
        ``constraint_sigma`` is None. Height features shorter than about 2 pi s / sqrt(w_c) (200 s for
        the default 1e-3) follow the slopes, longer ones the constraint; with w_c = 0.01 and h_c from
        a shape smoothed to 8 s, the terrain tests lost half their accuracy to the constraint.
    constraint_sigma : float or None, metres
        Uncertainty of the constraining heights; when set, w_c = (slope_sigma * s / constraint_sigma)^2,
        i.e. the neighbour terms of Eq. 5 (height differences s * t of uncertainty slope_sigma * s)
        and the constraint are weighted by their inverse variances.
    slope_sigma : float, dimensionless
        Nominal uncertainty of one solved slope, used only to turn ``constraint_sigma`` into w_c.
    gain_rounds : int
        Alternations of the Lambda/Phi estimate and the per-pixel solve in each outer iteration.
    solve_iterations : int
        Gauss-Newton steps of the per-pixel slope/albedo solve per round.
    fit_background : bool
        Refit Phi_k with Lambda_k (default False: Phi_k stays at its prior, the sensor's calibrated
        background level from the image metadata, 0 when none). A constant offset is nearly
        equivalent to a change of albedo: in development an unconstrained (Lambda, Phi) refit with a
        free map tilt drifted to Phi = -1000 DN and heights worse than the start. The refit of
        :func:`spcwarp.lmap.slopes.solve_photometry` used here (Phi >= 0, tilt from the nominal slopes) is
        stable: on the noise-free terrain it gives 0.032 s height RMS against 0.039 s with Phi fixed.
    sigma_floor : float, DN
        Sample weights use max(sigma, sigma_floor): noise-free images have sigma = 0, which the
        per-pixel solve would treat as unusable.
    selection : object or None
        Image-selection settings handed to :func:`spcwarp.lmap.extract.select_images` (None: its defaults).
    extraction : object or None
        Extraction settings handed to :func:`spcwarp.lmap.extract.extract` (None: its defaults).
    cuda_graphs : bool
        On CUDA devices, capture the launch sequence of an iteration (and the multigrid V-cycle) as
        CUDA graphs and replay them (default True); no effect on CPU. The results do not depend on it.
    keep_level : bool
        Shift the constraining heights h_c by a constant so that their mean over the map's valid
        pixels equals the mean of the map's starting heights (default False: h_c as cast from the
        shape). With the default w_c the integration takes the map's mean height from h_c alone, so
        a map rebuilt on a shape that sits lower or higher than the map (a shape draped over maps
        sags towards its undraped neighbours at every map edge) moves vertically with each rebuild.
        The SPC loop sets it: there the map's position is the landmark solution's, and a rebuild
        changes the map's relief, never its level. Measured on the CI terrain from nominal
        geometry: without it one map sank 1.5 m per rebuild while the landmark solve lifted it back
        each round, and its registrations, made at the wrong height, were off by 1-2 image pixels.
    fill_unsolved : int, map pixels, 0 .. 8
        Where the photometric solve fails at a pixel (shadow, grazing view, too few samples), the
        integration of Eq. 5 uses, instead of the pixel's nominal slopes (those of the current
        heights), the mean solved slope within this radius; 0 (default) keeps the nominal slopes. With
        nominal slopes an unsolved pixel reproduces whatever step the current heights have there, so a
        spurious cliff, once made, is never undone by the later iterations or rebuilds. Pixels with no
        solved pixel within the radius keep their nominal slopes. The SPC loop sets 1. Measured on a
        rubble pile after 14 rounds from nominal geometry: the worst maps had 4 m steps along lines of
        unsolved pixels that the truth does not have.

    Examples
    --------
    >>> from spcwarp.lmap.mapping import MappingSettings
    >>> s = MappingSettings(max_iterations=3)
    >>> s.max_iterations, s.integration, s.w_c(1.0)
    (3, 'multigrid', 0.001)
    >>> MappingSettings(constraint_sigma=0.5, slope_sigma=0.02).w_c(5.0)  # (0.02 * 5 / 0.5)^2
    0.04...
    """

    max_iterations: int = bounded(
        8, lo=1, hi=1000, integer=True, doc="maximum outer iterations", option="--iterations"
    )
    height_tolerance: float = bounded(0.01, lo=0.0, lo_open=True, hi=1e6, doc="height tolerance", unit="s")
    integration: str = "multigrid"
    integration_tolerance: float = bounded(1e-4, lo=0.0, lo_open=True, hi=1.0)
    integration_max_sweeps: int = bounded(20000, lo=1, hi=10_000_000, integer=True)
    constraint_weight: float = bounded(1e-3, lo=0.0, hi=1e12)
    constraint_sigma: float | None = bounded(
        None,
        lo=0.0,
        lo_open=True,
        hi=1e9,
        doc="uncertainty of the constraining heights (sets w_c; default: w_c = 1e-3)",
        unit="m",
    )
    slope_sigma: float = bounded(0.02, lo=0.0, lo_open=True, hi=1e3)
    gain_rounds: int = bounded(3, lo=1, hi=1000, integer=True)
    solve_iterations: int = bounded(20, lo=1, hi=10000, integer=True)
    fit_background: bool = False
    sigma_floor: float = bounded(1.0, lo=0.0, lo_open=True, hi=1e12, unit="DN")
    selection: object | None = None
    extraction: object | None = None
    cuda_graphs: bool = True
    keep_level: bool = False
    fill_unsolved: int = bounded(0, lo=0, hi=8, integer=True, doc="slope fill radius", unit="map pixels")

    def __post_init__(self) -> None:
        check_bounds(self)
        if self.integration not in ("multigrid", "jacobi"):
            raise SpcwarpError(f"integration must be 'multigrid' or 'jacobi' (got {self.integration!r})")

    def w_c(self, scale: float) -> float:
        """The constraint weight w_c of Eq. 5 for a map of ``scale`` metres per pixel."""
        if self.constraint_sigma is None:
            return float(self.constraint_weight)
        return float((self.slope_sigma * scale / self.constraint_sigma) ** 2)


@dataclass(frozen=True)
class IterationRecord:
    """One outer iteration of :func:`build_lmap`.

    Attributes
    ----------
    iteration : int, 1-based
    images : int, images used (selected and with valid samples)
    residual_rms : float
        RMS of (E - I) / sigma over valid samples after the solve (1 means residuals at the noise level).
    residual_rms_dn : float, image units
        RMS of E - I over valid samples.
    height_change_rms_gsd, height_change_max_gsd : float, map pixels
        RMS and largest |h_new - h_old| / s over the map.
    integration_sweeps : int
        Red-black sweeps (Jacobi) or V-cycles (multigrid) the height integration used.
    solved_fraction : float
        Fraction of map pixels whose slope/albedo solve succeeded (the rest keep nominal values).
    seconds : float, wall time of the iteration
    """

    iteration: int
    images: int
    residual_rms: float
    residual_rms_dn: float
    height_change_rms_gsd: float
    height_change_max_gsd: float
    integration_sweeps: int
    solved_fraction: float
    seconds: float


@dataclass
class History:
    """The residual history of one L-map's outer iteration.

    Attributes
    ----------
    iterations : list of IterationRecord
    converged : bool, True when the height change fell below the tolerance
    selected : list of int, indices (into the ``images`` argument) of the images used
    rejected : dict int -> str, the images dropped by selection and why
    gain : (K,) float, final Lambda_k of the selected images
    background : (K,) float, final Phi_k
    """

    iterations: list[IterationRecord] = field(default_factory=list)
    converged: bool = False
    selected: list[int] = field(default_factory=list)
    rejected: dict[int, str] = field(default_factory=dict)
    gain: np.ndarray = field(default_factory=lambda: np.zeros(0))
    background: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {
            "converged": bool(self.converged),
            "iterations": [asdict(r) for r in self.iterations],
            "selected": [int(k) for k in self.selected],
            "rejected": {str(k): v for k, v in self.rejected.items()},
            "gain": [float(v) for v in np.asarray(self.gain).ravel()],
            "background": [float(v) for v in np.asarray(self.background).ravel()],
        }


# ---------------------------------------------------------------------------------------------------
# constraining shape
# ---------------------------------------------------------------------------------------------------


def smooth_mesh(
    vertices: np.ndarray, triangles: np.ndarray, *, resolution: float, steps: int = 4
) -> np.ndarray:
    """Low-pass a triangle mesh to a stated resolution: implicit Laplacian (heat-equation) smoothing.

    Each of ``steps`` implicit steps solves (D + tau (D - A)) v' = D v with A the vertex adjacency and
    D its degree matrix, tau = 4 t / e^2 (e the mean edge length, so that D^-1 (A - D) ~ e^2/4 times
    the surface Laplacian on a regular mesh), and total diffusion time t = resolution^2 / 2: a
    Gaussian-like low-pass in which features of wavelength ~ 2 pi resolution and shorter are damped by
    more than a factor e. The system is symmetric positive definite and solved by conjugate gradients
    in float64.

    Parameters
    ----------
    vertices : (n, 3) float, metres
    triangles : (m, 3) int
    resolution : float, metres; the smoothing length (Gaussian sigma of the equivalent filter)
    steps : int, implicit steps the diffusion time is split into

    Returns
    -------
    (n, 3) float64, smoothed vertices (same topology)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene import make_scene
    >>> from spcwarp.lmap.mapping import smooth_mesh
    >>> body = make_scene("terrain", seed=0, size=40, resolution=1.0).body
    >>> smoothed = smooth_mesh(body.vertices, body.triangles, resolution=4.0)
    >>> smoothed.shape == body.vertices.shape, bool(smoothed[:, 2].std() < body.vertices[:, 2].std())
    (True, True)
    """
    import scipy.sparse as sp
    from scipy.sparse.linalg import cg

    v = np.asarray(vertices, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or tri.ndim != 2 or tri.shape[1] != 3:
        raise SpcwarpError("smooth_mesh: vertices must be (n, 3) and triangles (m, 3)")
    if not resolution > 0:
        return v.copy()
    n = v.shape[0]
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    edge_len = float(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean())
    a = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), (n, n))
    a = a.tocsr()
    deg = np.asarray(a.sum(axis=1)).ravel()
    d = sp.diags(deg)
    t = 0.5 * resolution**2
    tau = 4.0 * (t / max(1, steps)) / edge_len**2
    m = (d + tau * (d - a)).tocsr()
    precond = sp.diags(1.0 / m.diagonal())
    out = v.copy()
    for _ in range(max(1, steps)):
        rhs = deg[:, None] * out
        new = np.empty_like(out)
        for c in range(3):
            sol, info = cg(m, rhs[:, c], x0=out[:, c], rtol=1e-10, maxiter=2000, M=precond)
            if info < 0:
                raise RuntimeError("smooth_mesh: conjugate gradients failed")
            new[:, c] = sol
        out = new
    return out


def constraint_weight_map(
    h_c: np.ndarray | None, valid_c: np.ndarray | None, w_c: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel h_c and w_c arrays for the integrator: w_c where a constraining height exists, else 0.

    Parameters
    ----------
    h_c : (N, N) float or None, metres along u3
    valid_c : (N, N) bool or None, where h_c exists (default: where it is finite)
    w_c : float

    Returns
    -------
    h_c : (N, N) float64, zeros where missing (never NaN)
    w : (N, N) float64
    """
    if h_c is None:
        raise SpcwarpError("constraint_weight_map: no constraining heights")
    h = np.asarray(h_c, dtype=np.float64)
    ok = np.isfinite(h) if valid_c is None else (np.asarray(valid_c, bool) & np.isfinite(h))
    return np.where(ok, h, 0.0), np.where(ok, float(w_c), 0.0)


def level_constraint(h_c: np.ndarray, has_c: np.ndarray, lmap: LMap) -> np.ndarray:
    """``h_c`` shifted by a constant so that its mean equals the mean of the map's own heights.

    Both means are taken over the pixels that are valid in the map and have a constraining height
    (:attr:`MappingSettings.keep_level`); with no such pixel ``h_c`` comes back unchanged. Float64.

    Parameters
    ----------
    h_c : (N, N) float, metres along u3; has_c : (N, N) bool, where h_c exists
    lmap : LMap, whose ``heights`` (metres) and ``valid`` give the level to keep

    Returns
    -------
    (N, N) float64, metres; zeros where ``has_c`` is False

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.lmap.mapping import level_constraint
    >>> lm = LMap([0.0, 0.0, 0.0], np.eye(3), 1.0, 1, heights=np.full((3, 3), 2.0))
    >>> level_constraint(np.arange(9.0).reshape(3, 3), np.ones((3, 3), bool), lm)[1].tolist()
    [1.0, 2.0, 3.0]
    """
    hc = np.asarray(h_c, dtype=np.float64)
    heights = np.asarray(lmap.heights, dtype=np.float64)
    both = np.asarray(has_c, bool) & np.asarray(lmap.valid, bool) & np.isfinite(heights) & np.isfinite(hc)
    if not both.any():
        return np.where(has_c, hc, 0.0)
    shift = float(heights[both].mean() - hc[both].mean())
    return np.where(has_c, hc + shift, 0.0)


def constraint_heights(lmap: LMap, shape: Any, *, device: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Constraining heights h_c of a map from a (smoothed) global shape: rays along -u3 onto its BVH.

    Parameters
    ----------
    lmap : LMap (its centre, axes, scale and size)
    shape : MeshBVH or any triangle shape (see :func:`spcwarp.lmap.grid.shape_bvh`; its BVH is taken
        with origin at the map centre)
    device : str, optional

    Returns
    -------
    h_c : (N, N) float64, metres along u3 relative to the map's plane through V (0 where no hit)
    hit : (N, N) bool, where the ray met the shape
    """
    bvh = shape_bvh(shape, origin=lmap.center, device=device)
    return cast_heights(bvh, lmap.center, lmap.axes, lmap.scale, lmap.half_size)


# ---------------------------------------------------------------------------------------------------
# the outer iteration
# ---------------------------------------------------------------------------------------------------


def build_lmaps(
    lmaps: Sequence[LMap],
    images: Sequence[tuple[np.ndarray, Any]] | ImageStack,
    shape: Any,
    *,
    h_c: Sequence[np.ndarray | None] | None = None,
    settings: MappingSettings | None = None,
    device: str | None = None,
    progress: bool | Callable[[int, int], None] = False,
) -> tuple[list[LMap], list[History]]:
    """Build many L-maps together: every stage runs as one batched launch over all maps of a size.

    The maps iterate in lock-step; a map whose height change fell below the tolerance is frozen
    (kept, no longer extracted) while the others go on. All state lives on the device across the
    iterations (:class:`spcwarp.lmap.loop.MapLoop`, one per map size): an iteration reads back only
    per-map scalars for the convergence test and the history records.

    Parameters
    ----------
    lmaps : M LMap, created on the global shape (their heights are the starting heights)
    images : ``(image, meta)`` pairs ((H, W) DN arrays and ImageMeta), or an ImageStack
    shape : the global shape (a TriangleMesh, a MeshBVH, or any triangle shape that
        :func:`spcwarp.lmap.grid.shape_bvh` accepts, e.g. a smoothed scene body): occluder of the
        visibility and shadow rays outside the map footprints, and the source of h_c where not given;
        its BVH is built once per build (origin: the mean map centre), or taken as is from a MeshBVH
    h_c : per map (N, N) constraining heights in metres along u3 (None: cast from ``shape``)
    settings : MappingSettings
    device : Warp device
    progress : True for a tqdm bar over iterations, or a callable ``(iteration, max_iterations)``

    Returns
    -------
    lmaps : M LMap with solved heights (metres along u3), albedo (mean 1 over the solved pixels),
        slopes (the per-pixel solution; nominal slopes where flagged), ``valid`` (solved in the last
        iteration and hit by the creation ray cast) and ``sigma_h`` = s * sigma_t, the local (relative
        to the neighbours) height uncertainty from the formal slope covariance (``inf`` where not
        solved); ``metadata`` records the iterations, convergence, images and final residual.
    histories : M History

    Raises
    ------
    ValueError
        When fewer than 3 images pass the selection for a map (the message lists rejection reasons).

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (extraction), Eq. 2-4 (the per-pixel photometric solve) and Eq. 5
    (the height integration).

    Examples
    --------
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.scene import Campaign, make_scene
    >>> from spcwarp.render import render_scene
    >>> from spcwarp.lmap.grid import create_lmap
    >>> from spcwarp.lmap.mapping import MappingSettings, build_lmaps, smooth_mesh
    >>> scene = make_scene("terrain", seed=0, size=40, resolution=1.0, campaign=Campaign(n_images=4, image_size=(48, 48), gsd_m=1.0))
    >>> images = [(r.image, r.meta) for r in render_scene(scene, device="cpu", progress=False)]
    >>> body = scene.body
    >>> shape = TriangleMesh(smooth_mesh(body.vertices, body.triangles, resolution=4.0), body.triangles)
    >>> maps = [create_lmap(shape, p, scale=1.0, half_size=6, device="cpu") for p in ([0, 0, 0], [5, 5, 0])]
    >>> solved, histories = build_lmaps(maps, images, shape, settings=MappingSettings(max_iterations=3), device="cpu")
    >>> [m.heights.shape for m in solved], [h.selected for h in histories]
    ([(13, 13), (13, 13)], [[0, 1, 2, 3], [0, 1, 2, 3]])
    """
    return _build(lmaps, images, shape, h_c=h_c, settings=settings, device=device, progress=progress)


def build_lmap(
    lmap: LMap,
    images: Sequence[tuple[np.ndarray, Any]] | ImageStack,
    shape: Any,
    *,
    h_c: np.ndarray | None = None,
    settings: MappingSettings | None = None,
    device: str | None = None,
    progress: bool | Callable[[int, int], None] = False,
) -> tuple[LMap, History]:
    """Build one L-map by the outer SPC iteration (see the module docstring and :func:`build_lmaps`).

    Parameters
    ----------
    lmap : LMap created on the global shape (e.g. :func:`spcwarp.lmap.grid.create_lmap`); its heights
        start the iteration
    images : ``(image, meta)`` pairs ((H, W) DN arrays, ImageMeta) or an ImageStack
    shape : the global shape (a smoothed body mesh): occluder outside the map and source of h_c
    h_c : (N, N) float, metres along u3, optional; constraining heights (default: rays along -u3 onto
        ``shape``)
    settings : MappingSettings
    device : Warp device
    progress : True for a tqdm bar, or a callable ``(iteration, max_iterations)``

    Returns
    -------
    lmap : LMap with solved heights (m), albedo (mean 1 over valid pixels), slopes, valid, sigma_h
    history : History

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (extraction), Eq. 2-4 (the per-pixel photometric solve) and Eq. 5
    (the height integration).

    Examples
    --------
    A map started on a smoothed shape gets closer to the truth (:func:`spcwarp.lmap.truth.score_lmap`):

    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.scene import Campaign, make_scene
    >>> from spcwarp.render import render_scene
    >>> from spcwarp.lmap.grid import create_lmap
    >>> from spcwarp.lmap.mapping import MappingSettings, build_lmap, smooth_mesh
    >>> from spcwarp.lmap.truth import score_lmap
    >>> scene = make_scene("terrain", seed=0, size=40, resolution=1.0, campaign=Campaign(n_images=4, image_size=(48, 48), gsd_m=1.0))
    >>> images = [(r.image, r.meta) for r in render_scene(scene, device="cpu", progress=False)]
    >>> body = scene.body
    >>> shape = TriangleMesh(smooth_mesh(body.vertices, body.triangles, resolution=4.0), body.triangles)
    >>> start = create_lmap(shape, [0, 0, 0], scale=1.0, half_size=6, device="cpu")
    >>> lmap, history = build_lmap(start, images, shape, settings=MappingSettings(max_iterations=3), device="cpu")
    >>> len(history.iterations), history.selected
    (2, [0, 1, 2, 3])
    >>> before = score_lmap(start, body, device="cpu").height_rms_gsd
    >>> after = score_lmap(lmap, body, device="cpu").height_rms_gsd
    >>> bool(after < 0.5 * before)
    True
    """
    maps, hists = build_lmaps(
        [lmap],
        images,
        shape,
        h_c=None if h_c is None else [h_c],
        settings=settings,
        device=device,
        progress=progress,
    )
    return maps[0], hists[0]


@dataclass
class _Setup:
    """What every outer-iteration driver needs besides the maps (made once by :func:`_prepare`)."""

    stack: ImageStack
    bvh: MeshBVH
    histories: list[History]
    indices: list[list[int]]
    h_c: list[np.ndarray]
    w_c: list[np.ndarray]
    backgrounds: list[np.ndarray]


def _prepare(
    lmaps: list[LMap],
    images: Sequence[tuple[np.ndarray, Any]] | ImageStack,
    shape: Any,
    h_c: Sequence[np.ndarray | None] | None,
    cfg: MappingSettings,
    dev: str,
) -> _Setup:
    """Images on the device, the global shape's BVH (built once), selection, constraints, priors."""
    stack = images if isinstance(images, ImageStack) else ImageStack(list(images), device=dev)
    bvh = shape_bvh(shape, origin=np.mean([m.center for m in lmaps], axis=0), device=dev)
    sel_cfg = cfg.selection if cfg.selection is not None else SelectionSettings()
    histories = [History() for _ in lmaps]
    indices = []
    table = select_table(lmaps, stack.metas, sel_cfg)  # every (map, image) verdict at once
    for mi, (lm, hist) in enumerate(zip(lmaps, histories, strict=True)):
        acc = table.accepted[mi]
        ix = np.flatnonzero(acc).tolist()
        hist.selected = ix
        hist.rejected = {int(k): table.reason(mi, int(k)) for k in np.flatnonzero(~acc)}
        if len(ix) < 3:
            raise SpcwarpError(
                f"L-map {lm.name or '(unnamed)'}: only {len(ix)} images pass selection (need >= 3); "
                + "; ".join(f"{k}: {r}" for k, r in list(hist.rejected.items())[:6])
            )
        indices.append(ix)
    hcs, wcs = [], []
    for mi, lm in enumerate(lmaps):
        given = None if h_c is None else h_c[mi]
        if given is None:
            hc, hit = constraint_heights(lm, bvh)
            hc, w = constraint_weight_map(hc, hit, cfg.w_c(lm.scale))
        else:
            hc, w = constraint_weight_map(given, None, cfg.w_c(lm.scale))
        if cfg.keep_level:
            hc = level_constraint(hc, w > 0, lm)
        hcs.append(hc)
        wcs.append(w)
    per_image = np.array([_prior_background(meta) for meta in stack.metas], np.float64)  # once per image
    backgrounds = [per_image[np.asarray(ix, np.int64)] for ix in indices]
    return _Setup(stack, bvh, histories, indices, hcs, wcs, backgrounds)


def _build(
    lmaps: Sequence[LMap],
    images: Sequence[tuple[np.ndarray, Any]] | ImageStack,
    shape: Any,
    *,
    h_c: Sequence[np.ndarray | None] | None,
    settings: MappingSettings | None,
    device: str | None,
    progress: bool | Callable[[int, int], None],
    loop_type: Callable[..., Any] = MapLoop,
) -> tuple[list[LMap], list[History]]:
    """The outer iteration of :func:`build_lmaps`, driving one ``loop_type`` per map size.

    ``loop_type`` is :class:`spcwarp.lmap.loop.MapLoop` (the device loop) or, for tests and the
    benchmark baseline, :class:`spcwarp.lmap.reference.HostLoopReference` (the host path); both
    take the same arguments and give the same per-map records.
    """
    init()
    cfg = settings or MappingSettings()
    dev = resolve_device(device)
    lmaps = list(lmaps)
    if not lmaps:
        return [], []
    setup = _prepare(lmaps, images, shape, h_c, cfg, dev)
    histories = setup.histories
    groups: dict[int, list[int]] = {}
    for i, lm in enumerate(lmaps):
        groups.setdefault(lm.size, []).append(i)
    loops = []
    for ids in groups.values():
        loop = loop_type(
            [lmaps[i] for i in ids],
            setup.stack,
            setup.bvh,
            [setup.indices[i] for i in ids],
            [setup.h_c[i] for i in ids],
            [setup.w_c[i] for i in ids],
            [setup.backgrounds[i] for i in ids],
            cfg,
            device=dev,
        )
        loops.append((ids, loop))
    active = np.ones(len(lmaps), bool)
    bar = None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=cfg.max_iterations, desc="L-map iterations", unit="it", leave=False)
    try:
        for it in range(1, cfg.max_iterations + 1):
            t0 = time.perf_counter()
            running = np.flatnonzero(active)
            for ids, loop in loops:
                mask = active[ids]
                if not mask.any():
                    continue
                loop.set_active(mask)
                res = loop.iterate()
                for r, i in enumerate(ids):
                    if not active[i]:
                        continue
                    rec = IterationRecord(
                        iteration=it,
                        images=int(res["images"][r]),
                        residual_rms=float(res["residual_rms"][r]),
                        residual_rms_dn=float(res["residual_rms_dn"][r]),
                        height_change_rms_gsd=float(res["height_change_rms_gsd"][r]),
                        height_change_max_gsd=float(res["height_change_max_gsd"][r]),
                        integration_sweeps=int(res["integration_sweeps"][r]),
                        solved_fraction=float(res["solved_fraction"][r]),
                        seconds=0.0,
                    )
                    histories[i].iterations.append(rec)
                    if rec.height_change_rms_gsd < cfg.height_tolerance:
                        histories[i].converged = True
                        active[i] = False
            dt = (time.perf_counter() - t0) / max(1, len(running))
            for i in running:
                r = histories[i].iterations[-1]
                histories[i].iterations[-1] = IterationRecord(**{**asdict(r), "seconds": dt})
            if bar is not None:
                bar.update(1)
                bar.set_postfix(maps_left=int(active.sum()))
            elif callable(progress):
                progress(it, cfg.max_iterations)
            if not active.any():
                break
    finally:
        if bar is not None:
            bar.close()

    out: list[LMap | None] = [None] * len(lmaps)
    for ids, loop in loops:
        for i, st in zip(ids, loop.final(), strict=True):
            histories[i].gain = np.asarray(st["gain"])
            histories[i].background = np.asarray(st["background"])
            out[i] = _final_lmap(lmaps[i], histories[i], st)
    return out, histories  # type: ignore[return-value]


def _final_lmap(lm: LMap, hist: History, st: dict[str, np.ndarray]) -> LMap:
    """The built LMap from a map's final state (``heights``, ``albedo``, ``ok``, ``sigma_t``, ``slopes``)."""
    ok = np.asarray(st["ok"], bool) & lm.valid
    sigma_t = st["sigma_t"]
    sigma_h = np.where(ok & np.isfinite(sigma_t), sigma_t * lm.scale, np.inf)
    last = hist.iterations[-1] if hist.iterations else None
    meta = dict(lm.metadata)
    meta.update(
        {
            "built_by": "spcwarp.lmap.mapping.build_lmap",
            "iterations": len(hist.iterations),
            "converged": bool(hist.converged),
            "images": [int(k) for k in hist.selected],
            "residual_rms": None if last is None else last.residual_rms,
        }
    )
    return lm.replace(
        heights=st["heights"],
        albedo=st["albedo"],
        valid=ok,
        sigma_h=sigma_h,
        slopes=st["slopes"],
        metadata=meta,
    )


def _prior_background(meta: Any) -> float:
    """Phi_k prior: the sensor's calibrated background level in the image metadata (0 if none)."""
    sensor = getattr(meta, "sensor", None)
    bg = float(getattr(sensor, "background", 0.0) or 0.0) if sensor is not None else 0.0
    return max(bg, 0.0)
