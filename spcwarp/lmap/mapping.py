"""L-map construction (docs/method.md sections 2-5): the outer SPC iteration that turns images into an L-map.

One outer iteration is: extract (ortho-rectify every selected image onto the map grid at the current
heights) -> alternate the per-image gain/background (Lambda_k, Phi_k) estimate with the per-pixel
slope/albedo solve -> integrate the slopes into heights (Eq. 5, with constraining heights h_c of
weight w_c) -> refit the map's BVH with the new heights -> re-extract. It stops when the RMS
height change of an iteration falls below ``MappingSettings.height_tolerance`` (in map pixels s), or
after ``max_iterations``; every iteration is recorded in a :class:`History`.

This module is host code only: the kernels live in the stage modules it calls
(:mod:`spcwarp.lmap.extract`, :mod:`spcwarp.lmap.slopes`, :mod:`spcwarp.lmap.integrate`, :mod:`spcwarp.lmap.grid`).
It never imports the renderer.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.runtime import init, resolve_device
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.lmap.extract import (
    ExtractionSettings,
    ImageStack,
    SelectionSettings,
    accepted_indices,
    extract_many,
    select_images,
)
from spcwarp.lmap.grid import MapSurface, ShapeBVH, cast_heights
from spcwarp.lmap.integrate import integrate_heights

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


def constraint_heights(lmap: LMap, shape: Any, *, device: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Constraining heights h_c of a map from a (smoothed) global shape: rays along -u3 onto its BVH.

    Parameters
    ----------
    lmap : LMap (its centre, axes, scale and size)
    shape : ShapeBVH or any triangle shape (see :func:`spcwarp.lmap.grid.shape_triangles`)

    Returns
    -------
    h_c : (N, N) float64, metres along u3 relative to the map's plane through V (0 where no hit)
    hit : (N, N) bool, where the ray met the shape
    """
    bvh = shape if isinstance(shape, ShapeBVH) else ShapeBVH(shape, origin=lmap.center, device=device)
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
    """Build many L-maps together: every stage runs as one batched launch over all maps.

    The maps iterate in lock-step; a map whose height change fell below the tolerance is frozen
    (kept, no longer extracted) while the others go on.

    Parameters
    ----------
    lmaps : M LMap, created on the global shape (their heights are the starting heights)
    images : ``(image, meta)`` pairs ((H, W) DN arrays and ImageMeta), or an ImageStack
    shape : the global shape (ShapeBVH or triangles, e.g. a smoothed scene body): occluder of the
        visibility and shadow rays outside the map footprints, and the source of h_c where not given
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
    """
    init()
    cfg = settings or MappingSettings()
    dev = resolve_device(device)
    lmaps = list(lmaps)
    m_count = len(lmaps)
    if m_count == 0:
        return [], []
    stack = images if isinstance(images, ImageStack) else ImageStack(list(images), device=dev)
    bvh = (
        shape
        if isinstance(shape, ShapeBVH)
        else ShapeBVH(shape, origin=np.mean([m.center for m in lmaps], axis=0), device=dev)
    )
    sel_cfg = cfg.selection if cfg.selection is not None else SelectionSettings()
    ext_cfg = cfg.extraction if cfg.extraction is not None else ExtractionSettings()

    histories = [History() for _ in lmaps]
    indices = []
    for lm, hist in zip(lmaps, histories, strict=True):
        sel = select_images(lm, stack.metas, sel_cfg)
        ix = accepted_indices(sel)
        hist.selected = ix
        hist.rejected = {s.index: s.reason for s in sel if not s.accepted}
        if len(ix) < 3:
            raise SpcwarpError(
                f"L-map {lm.name or '(unnamed)'}: only {len(ix)} images pass selection (need >= 3); "
                + "; ".join(f"{k}: {r}" for k, r in list(hist.rejected.items())[:6])
            )
        indices.append(ix)

    # constraining heights
    hcs, wcs = [], []
    for mi, lm in enumerate(lmaps):
        given = None if h_c is None else h_c[mi]
        if given is None:
            hc, hit = constraint_heights(lm, bvh)
            hc, w = constraint_weight_map(hc, hit, cfg.w_c(lm.scale))
        else:
            hc, w = constraint_weight_map(given, None, cfg.w_c(lm.scale))
        hcs.append(hc)
        wcs.append(w)

    surfaces = [MapSurface(lm, device=dev) for lm in lmaps]
    state = [_MapState(lm, lm.heights.copy(), lm.albedo.copy()) for lm in lmaps]
    for st, ix in zip(state, indices, strict=True):
        st.background = np.array([_prior_background(stack.metas[k]) for k in ix], np.float64)
    active = list(range(m_count))
    bar = None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=cfg.max_iterations, desc="L-map iterations", unit="it", leave=False)
    try:
        for it in range(1, cfg.max_iterations + 1):
            t0 = time.perf_counter()
            current = [
                state[i].lmap.replace(heights=state[i].heights, albedo=state[i].albedo) for i in active
            ]
            exts = extract_many(
                current,
                stack,
                [indices[i] for i in active],
                shape=bvh,
                surfaces=[surfaces[i] for i in active],
                settings=ext_cfg,
                device=dev,
            )
            # group the active maps by size: one batched solve and integration per group
            groups: dict[int, list[int]] = {}
            for pos, i in enumerate(active):
                groups.setdefault(lmaps[i].size, []).append(pos)
            done = []
            for poss in groups.values():
                ids = [active[p] for p in poss]
                gexts = [exts[p] for p in poss]
                kmax = max(ex.n_images for ex in gexts)
                t_nom = np.stack([np.moveaxis(current[p].finite_difference_slopes(), 0, -1) for p in poss])
                alb0 = np.stack([state[i].albedo for i in ids])
                gain0 = np.ones((len(ids), kmax))
                bg0 = np.zeros((len(ids), kmax))
                for r, i in enumerate(ids):
                    k = gexts[r].n_images
                    bg0[r, :k] = state[i].background
                    if state[i].gain is not None:
                        gain0[r, :k] = state[i].gain
                if it == 1:
                    gain0 = _initial_gain(gexts, t_nom, alb0, bg0, cfg, dev)
                sol = _solve_maps(gexts, t_nom, alb0, gain0, bg0, cfg, dev)
                res = integrate_heights(
                    sol["slopes"],
                    scale=np.array([lmaps[i].scale for i in ids]),
                    h_c=np.stack([hcs[i] for i in ids]),
                    w_c=np.stack([wcs[i] for i in ids]),
                    h0=np.stack([state[i].heights for i in ids]),
                    method=cfg.integration,
                    tol=cfg.integration_tolerance,
                    max_sweeps=cfg.integration_max_sweeps,
                    device=dev,
                )
                sweeps = res.cycles if cfg.integration == "multigrid" else res.sweeps
                new_h = np.asarray(res.heights, dtype=np.float64)
                for r, i in enumerate(ids):
                    st, ex, lm = state[i], gexts[r], lmaps[i]
                    k = ex.n_images
                    dh = np.abs(new_h[r] - st.heights) / lm.scale
                    st.heights = new_h[r].copy()
                    st.albedo = sol["albedo"][r].copy()
                    st.gain = sol["gain"][r, :k].copy()
                    st.background = sol["background"][r, :k].copy()
                    st.ok = sol["ok"][r].copy()
                    st.slopes = np.moveaxis(sol["slopes"][r], -1, 0).copy()
                    st.sigma_t = sol["sigma_t"][r].copy()
                    surfaces[i].update(st.heights)
                    rec = IterationRecord(
                        iteration=it,
                        images=int(np.count_nonzero(ex.valid.reshape(k, -1).any(axis=1))),
                        residual_rms=float(sol["residual_rms"][r]),
                        residual_rms_dn=float(sol["residual_rms_dn"][r]),
                        height_change_rms_gsd=float(np.sqrt(np.mean(dh**2))),
                        height_change_max_gsd=float(dh.max()),
                        integration_sweeps=int(sweeps),
                        solved_fraction=float(st.ok.mean()),
                        seconds=0.0,
                    )
                    histories[i].iterations.append(rec)
                    if rec.height_change_rms_gsd < cfg.height_tolerance:
                        histories[i].converged = True
                        done.append(i)
            dt = (time.perf_counter() - t0) / max(1, len(active))
            for i in active:
                r = histories[i].iterations[-1]
                histories[i].iterations[-1] = IterationRecord(**{**asdict(r), "seconds": dt})
            active = [i for i in active if i not in done]
            if bar is not None:
                bar.update(1)
                bar.set_postfix(maps_left=len(active))
            elif callable(progress):
                progress(it, cfg.max_iterations)
            if not active:
                break
    finally:
        if bar is not None:
            bar.close()

    out = []
    for i, lm in enumerate(lmaps):
        st = state[i]
        histories[i].gain = np.asarray(st.gain)
        histories[i].background = np.asarray(st.background)
        out.append(st.final(lm, histories[i]))
    return out, histories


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
class _MapState:
    lmap: LMap
    heights: np.ndarray
    albedo: np.ndarray
    gain: np.ndarray | None = None
    background: np.ndarray | None = None
    ok: np.ndarray | None = None
    slopes: np.ndarray | None = None
    sigma_t: np.ndarray | None = None

    def final(self, lm: LMap, hist: History) -> LMap:
        ok = (np.zeros((lm.size, lm.size), bool) if self.ok is None else self.ok) & lm.valid
        sigma_h = np.full((lm.size, lm.size), np.inf)
        if self.sigma_t is not None:
            sigma_h = np.where(ok & np.isfinite(self.sigma_t), self.sigma_t * lm.scale, np.inf)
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
            heights=self.heights,
            albedo=self.albedo,
            valid=ok,
            sigma_h=sigma_h,
            slopes=self.slopes if self.slopes is not None else lm.finite_difference_slopes(self.heights),
            metadata=meta,
        )


def _pad_samples(exts: Sequence[Any], sigma_floor: float) -> dict[str, np.ndarray]:
    """Stack M extractions into (M, Kmax, ...) arrays (padding images are invalid); sigma floored."""
    m = len(exts)
    kmax = max(ex.n_images for ex in exts)
    n = exts[0].brightness.shape[-1]
    out = {
        "brightness": np.zeros((m, kmax, n, n), np.float32),
        "sigma": np.ones((m, kmax, n, n), np.float32),
        "valid": np.zeros((m, kmax, n, n), np.uint8),
        "sun": np.tile(np.array([0.0, 0.0, 1.0], np.float32), (m, kmax, 1)),
        "view": np.tile(np.array([0.0, 0.0, 1.0], np.float32), (m, kmax, n, n, 1)),
        "models": np.zeros((m, kmax), np.int32),
    }
    for i, ex in enumerate(exts):
        k = ex.n_images
        out["brightness"][i, :k] = ex.brightness
        out["sigma"][i, :k] = np.maximum(ex.sigma, sigma_floor)
        out["valid"][i, :k] = ex.valid
        sun = np.asarray(ex.sun, np.float32)
        out["sun"][i, :k] = sun / np.linalg.norm(sun, axis=-1, keepdims=True)
        out["view"][i, :k] = ex.view
        out["models"][i, :k] = ex.models
        if k:
            out["models"][i, k:] = ex.models[0]
    return out


def _solve_maps(
    exts: Sequence[Any],
    t_nom: np.ndarray,
    albedo: np.ndarray,
    gain: np.ndarray,
    background: np.ndarray,
    cfg: MappingSettings,
    device: str,
) -> dict[str, np.ndarray]:
    """The photometric solve of one outer iteration for M maps at once (D1's batched Warp kernels).

    :func:`spcwarp.lmap.slopes.solve_photometry` alternates the per-pixel Gauss-Newton solve of
    (t1, t2, a) started at the nominal (curl-free) slopes ``t_nom`` and the previous albedo, the
    albedo normalisation (mean 1 over solved pixels, Lambda_k rescaled) and the Lambda_k (and, if
    ``cfg.fit_background``, Phi_k) refit, ``cfg.gain_rounds`` times. The map's mean tilt is taken
    from the nominal slopes (``tilt="nominal"``): a tilt and the per-image gains cannot be told
    apart photometrically. Flagged pixels keep the nominal slopes and the previous albedo.

    Parameters
    ----------
    exts : M Extraction (may differ in K; padded)
    t_nom : (M, N, N, 2) nominal slopes; albedo : (M, N, N)
    gain, background : (M, Kmax) starting Lambda_k, Phi_k

    Returns
    -------
    dict with slopes (M, N, N, 2), albedo (M, N, N), ok (M, N, N) bool, gain, background (M, Kmax),
    sigma_t (M, N, N) (RMS of the two slope standard deviations; inf where unsolved),
    residual_rms (M,) in sigma units and residual_rms_dn (M,) over valid samples
    """
    from spcwarp.lmap.slopes import predict_brightness as predict_samples
    from spcwarp.lmap.slopes import solve_photometry

    smp = _pad_samples(exts, cfg.sigma_floor)
    sol = solve_photometry(
        smp["brightness"],
        smp["sigma"],
        smp["valid"],
        smp["sun"],
        smp["view"],
        t_nom,
        albedo,
        gain,
        background,
        model=smp["models"],
        rounds=cfg.gain_rounds,
        iterations=cfg.solve_iterations,
        fit_background=cfg.fit_background,
        device=device,
    )
    ps = sol.solution
    ok = np.asarray(ps.flags) == 0
    slopes = np.where(ok[..., None], np.asarray(ps.slopes, np.float64), t_nom)
    alb = np.where(ok, np.asarray(ps.albedo, np.float64), albedo)
    sig = np.asarray(ps.sigma, np.float64)
    sigma_t = np.where(ok, np.sqrt(0.5 * (sig[..., 0] ** 2 + sig[..., 1] ** 2)), np.inf)
    pred = predict_samples(
        smp["sun"], smp["view"], slopes, alb, sol.gain, sol.background, model=smp["models"], device=device
    )
    v = smp["valid"] > 0
    d = np.where(v, smp["brightness"] - pred, 0.0)
    cnt = np.maximum(v.sum(axis=(1, 2, 3)), 1)
    rms_dn = np.sqrt((d**2).sum(axis=(1, 2, 3)) / cnt)
    rms = np.sqrt(((d / smp["sigma"]) ** 2).sum(axis=(1, 2, 3)) / cnt)
    return {
        "slopes": slopes,
        "albedo": alb,
        "ok": ok,
        "gain": np.asarray(sol.gain, np.float64),
        "background": np.asarray(sol.background, np.float64),
        "sigma_t": sigma_t,
        "residual_rms": rms,
        "residual_rms_dn": rms_dn,
    }


def _prior_background(meta: Any) -> float:
    """Phi_k prior: the sensor's calibrated background level in the image metadata (0 if none)."""
    sensor = getattr(meta, "sensor", None)
    bg = float(getattr(sensor, "background", 0.0) or 0.0) if sensor is not None else 0.0
    return max(bg, 0.0)


def _initial_gain(
    exts: Sequence[Any],
    t_nom: np.ndarray,
    albedo: np.ndarray,
    background: np.ndarray,
    cfg: MappingSettings,
    device: str,
) -> np.ndarray:
    """Lambda_k of the first iteration: fitted to the nominal slopes and albedo with Phi_k held at its prior."""
    from spcwarp.lmap.slopes import estimate_gain_background

    smp = _pad_samples(exts, cfg.sigma_floor)
    gain, _ = estimate_gain_background(
        smp["brightness"],
        smp["sigma"],
        smp["valid"],
        smp["sun"],
        smp["view"],
        t_nom,
        albedo,
        model=smp["models"],
        gain0=np.ones_like(background),
        background0=background,
        fit_background=False,
        device=device,
    )
    return np.asarray(gain, np.float64)
