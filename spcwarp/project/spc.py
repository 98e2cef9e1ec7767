"""The SPC loop in memory (docs/method.md section 6): maps, registration, geometry, landmarks, shape.

One round, from the current cameras, rotation model, landmark maps and working shape:

1. **maps**: every landmark map is rebuilt from the images under the CURRENT cameras
   (:func:`spcwarp.lmap.mapping.build_lmaps`); its starting heights are its previous heights, its
   constraint heights come from the working shape (the starting shape in the first round, the shape
   draped over the solved maps after it), never from truth;
2. **registration**: each map is registered in every image that passes selection
   (:func:`spcwarp.geometry.register.register`);
3. **geometry**: images, landmarks and (closed bodies) the rotation model are solved together in
   float64 (:func:`spcwarp.geometry.solve.solve_geometry`) with priors towards the nominal states,
   overlap terms between neighbouring maps (:func:`spcwarp.geometry.overlap.overlap_terms`) and
   LIDAR-like ranges where the sidecars have them;
4. **update**: each map moves rigidly with its landmark, the cameras and the body-frame Sun
   directions follow the new geometry, and the working shape is draped over the maps
   (:func:`spcwarp.project.drape.drape_shape`).

:class:`SpcState` holds what the next round needs; :mod:`spcwarp.project.work` keeps it in the
project folder (catalog and map files) so that ``spcwarp project iterate`` resumes after a kill.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from spcwarp.core.camera import Camera
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.spin import Spin
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.geometry.overlap import OverlapSettings, landmark_points, overlap_terms
from spcwarp.geometry.register import RegistrationSettings, pairs_for, register
from spcwarp.geometry.solve import GeometryProblem, Overlaps, Ranges, SolveSettings, solve_geometry
from spcwarp.lmap.extract import SelectionSettings
from spcwarp.lmap.mapping import MappingSettings, build_lmaps
from spcwarp.project.drape import drape_shape


@dataclass(frozen=True)
class IterateSettings:
    """Settings of one ``spcwarp project iterate`` run (the stage settings are nested).

    Attributes
    ----------
    rounds : int in [1, 1000]; default 3
        Rounds of maps -> registration -> geometry -> update.
    map_iterations : int in [1, 1000]; default 4
        Outer L-map iterations per round (``MappingSettings.max_iterations``).
    landmark_sigma_gsd : float in (0, 1e9]; default 1000
        Prior sigma of a landmark towards its current position, in map pixels (large: free).
    overlaps : bool; default False
        Use overlap terms between neighbouring maps (:mod:`spcwarp.geometry.overlap`). Off by
        default: measured on maps that were built under wrong cameras, the terms made the landmark
        solution drift from round to round on the terrain benchmark (BENCHMARKS.md).
    update_shape : bool; default True
        Drape the working shape over the solved maps after each round.
    pyramid : tuple of int in [1, 16]; default (2, 2, 2, 1)
        Coarse-to-fine map levels, one factor per round (the last repeats): round r builds and
        registers the maps at ``factor`` times their scale and ``1 / factor`` of their half-size (at
        least :data:`MIN_LEVEL_HALF_SIZE`), so the same footprint with coarser pixels. Nominal errors of
        several image pixels are then about one map pixel, where maps built under the nominal cameras
        are still sharp enough to register (the same reason SPC starts from low-resolution maps).
        The heights solved at a coarse level are resampled onto the landmark maps.
    folds : int in [1, 16]; default 4
        Images are split into this many interleaved folds; each fold is registered against maps
        built from the other folds only. A map built from an image contains that image's content at
        its own (wrong) location, and registering the image against it finds mostly itself: with
        nominal errors of several pixels this self-match holds each camera near its nominal error.
        1 = register against the maps built from all images (faster, biased towards the start).
    folds_from_round : int in [1, 1000]; default 2
        The first round that uses folds. Maps built from half of images that are still several
        pixels apart are too blurred to correlate, so the first round registers against maps from
        all images (its self-match bias is what the later rounds remove).
    mapping, registration, solve, selection, overlap : the stage settings
    """

    rounds: int = bounded(3, lo=1, hi=1000, integer=True, option="--rounds")
    map_iterations: int = bounded(4, lo=1, hi=1000, integer=True, option="--map-iterations")
    landmark_sigma_gsd: float = bounded(
        1000.0, lo=0.0, lo_open=True, hi=1e9, option="IterateSettings.landmark_sigma_gsd"
    )
    overlaps: bool = False
    update_shape: bool = True
    pyramid: tuple[int, ...] = bounded((2, 2, 2, 1), lo=1, hi=16, integer=True, option="--pyramid")
    folds: int = bounded(4, lo=1, hi=16, integer=True, option="--folds")
    folds_from_round: int = bounded(2, lo=1, hi=1000, integer=True, option="IterateSettings.folds_from_round")
    mapping: MappingSettings = field(default_factory=MappingSettings)
    registration: RegistrationSettings = field(default_factory=RegistrationSettings)
    solve: SolveSettings = field(default_factory=SolveSettings)
    selection: SelectionSettings = field(default_factory=SelectionSettings)
    overlap: OverlapSettings = field(default_factory=OverlapSettings)

    def __post_init__(self) -> None:
        check_bounds(self)


MIN_LEVEL_HALF_SIZE = 6
"""Smallest half-size of a coarse pyramid level (maps of 13 x 13 pixels)."""


def resample_lmap(lmap: LMap, scale: float, half_size: int) -> LMap:
    """The map on another grid over the same centre and axes: heights and albedo bilinear, clamped at the edge.

    Parameters
    ----------
    lmap : LMap
    scale : float, metres per pixel of the new grid
    half_size : int, Q of the new grid

    Returns
    -------
    LMap (``valid`` where the four source pixels are valid; slopes dropped)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.project.spc import resample_lmap
    >>> x = np.arange(-8, 9) * 1.0
    >>> lm = LMap([0.0, 0.0, 0.0], np.eye(3), 1.0, 8, heights=np.tile(0.5 * x, (17, 1)))  # a 0.5 slope along u1
    >>> coarse = resample_lmap(lm, 2.0, 4)
    >>> coarse.heights[0].tolist()
    [-4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0]
    """
    q0 = lmap.half_size
    n0 = 2 * q0 + 1
    k = (np.arange(-half_size, half_size + 1) * float(scale)) / lmap.scale + q0
    k = np.clip(k, 0.0, n0 - 1.0)
    i0 = np.clip(np.floor(k).astype(np.int64), 0, n0 - 2)
    f = k - i0

    def sample(a: np.ndarray) -> np.ndarray:
        rows = a[i0] * (1 - f)[:, None] + a[i0 + 1] * f[:, None]
        return rows[:, i0] * (1 - f)[None, :] + rows[:, i0 + 1] * f[None, :]

    valid = lmap.valid.astype(np.float64)
    ok = sample(valid) > 0.999
    return LMap(
        lmap.center,
        lmap.axes,
        float(scale),
        int(half_size),
        heights=sample(lmap.heights),
        albedo=sample(lmap.albedo),
        valid=ok,
        name=lmap.name,
        metadata=dict(lmap.metadata),
    )


def level_factor(settings: IterateSettings, round_no: int) -> int:
    """The pyramid factor of round ``round_no`` (1-based; the last factor repeats)."""
    p = tuple(settings.pyramid) or (1,)
    return int(p[min(round_no - 1, len(p) - 1)])


def level_maps(lmaps: Sequence[LMap], factor: int) -> list[LMap]:
    """The maps of a pyramid level: ``factor`` times coarser, the same footprint (see IterateSettings)."""
    if factor == 1:
        return list(lmaps)
    out = []
    for lm in lmaps:
        q = max(MIN_LEVEL_HALF_SIZE, int(round(lm.half_size / factor)))
        out.append(resample_lmap(lm, lm.scale * lm.half_size / q, q))
    return out


@dataclass
class SpcState:
    """What one round of the SPC loop reads and writes.

    Attributes
    ----------
    images : list of (H, W) DN arrays, one per image
    nominal : list of ImageMeta, the nominal metadata (priors; their ``camera`` is the nominal camera
        in the body frame of the nominal rotation model)
    cameras : list of Camera, the current estimates (body frame of ``rotation``)
    rotation : Spin or None, the current rotation model (None: terrain patch, body frame inertial)
    nominal_rotation : Spin or None
    lmaps : list of LMap, the current maps (one per landmark)
    shape : TriangleMesh, the working shape
    landmark_covariance : (M, 3, 3) float64, m^2, from the last solve (None before)
    rounds : list of dict, one summary per finished round
    observations : dict of arrays of the last round (``image``, ``landmark``, ``pixel``, ...)
    """

    images: list
    nominal: list
    cameras: list
    rotation: Spin | None
    nominal_rotation: Spin | None
    lmaps: list
    shape: TriangleMesh
    landmark_covariance: np.ndarray | None = None
    rounds: list = field(default_factory=list)
    observations: dict = field(default_factory=dict)

    def metas(self) -> list:
        """The ImageMeta of every image under the current geometry (camera and body-frame Sun)."""
        out = []
        for meta, cam in zip(self.nominal, self.cameras, strict=True):
            sun = body_sun(meta, self.nominal_rotation, self.rotation)
            out.append(dataclasses.replace(meta, camera=cam, sun_direction=sun))
        return out


def body_sun(meta: Any, nominal: Spin | None, current: Spin | None) -> np.ndarray:
    """Body-frame Sun direction of an image under the ``current`` rotation model.

    The nominal body-frame Sun is carried to the inertial frame by the nominal model and back by the
    current one: ``R_cur(t)^T R_nom(t) s_nom``.

    Parameters
    ----------
    meta : ImageMeta (its ``sun_direction`` and ``time_s``)
    nominal, current : Spin or None

    Returns
    -------
    (3,) float64 unit vector
    """
    s = np.asarray(meta.sun_direction, dtype=np.float64)
    if nominal is None or current is None:
        return s
    t = float(meta.time_s)
    v = current.rotation(t).T @ (nominal.rotation(t) @ s)
    return v / np.linalg.norm(v)


def camera_in_frame(camera: Camera, time_s: float, source: Spin | None, target: Spin | None) -> Camera:
    """A body-frame camera of rotation model ``source`` expressed in the body frame of ``target``.

    The physical (inertial) state is unchanged: ``W' = R_t(t)^T R_s(t) W`` and
    ``A' = A R_s(t)^T R_t(t)``. Without two models the camera is returned as it is.

    Parameters
    ----------
    camera : Camera
    time_s : float, seconds
    source, target : Spin or None

    Returns
    -------
    Camera
    """
    if source is None or target is None:
        return camera
    m = target.rotation(time_s).T @ source.rotation(time_s)
    return dataclasses.replace(camera, position=m @ camera.position, axes=camera.axes @ m.T)


def _problem(state: SpcState, reg: Any, lmaps: Sequence[LMap], settings: IterateSettings) -> GeometryProblem:
    X = landmark_points(lmaps)
    n_img = len(state.nominal)
    prior = [
        camera_in_frame(m.camera, m.time_s, state.nominal_rotation, state.rotation) for m in state.nominal
    ]
    sig_p = np.array(
        [m.sigma_position_m if m.sigma_position_m is not None else np.inf for m in state.nominal],
        dtype=np.float64,
    )
    sig_a = np.array(
        [m.sigma_pointing_rad if m.sigma_pointing_rad is not None else np.inf for m in state.nominal],
        dtype=np.float64,
    )
    # a prior sigma is per component: the nominal errors were drawn with these as 3-D RMS values
    sig_p = sig_p / np.sqrt(3.0)
    sig_a = sig_a / np.sqrt(3.0)
    scales = np.array([lm.scale for lm in lmaps])
    ok = reg.accepted
    overlaps = None
    if settings.overlaps and len(lmaps) > 1:
        ov = overlap_terms(lmaps, settings=settings.overlap)
        if len(ov):
            overlaps = Overlaps(ov.pairs[:, 0], ov.pairs[:, 1], ov.normal, ov.offset, ov.sigma)
    return GeometryProblem(
        cameras=list(state.cameras),
        times_s=np.array([m.time_s for m in state.nominal], dtype=np.float64),
        sigma_position_m=sig_p.reshape(n_img),
        sigma_pointing_rad=sig_a.reshape(n_img),
        landmarks=X,
        landmark_sigma_m=settings.landmark_sigma_gsd * scales,
        obs_image=reg.pairs[ok, 1],
        obs_landmark=reg.pairs[ok, 0],
        obs_pixel=reg.pixel[ok],
        obs_information=reg.information[ok],
        prior_cameras=prior,
        overlaps=overlaps,
        ranges=_ranges(state, lmaps),
        rotation=state.rotation,
    )


def _ranges(state: SpcState, lmaps: Sequence[LMap]) -> Ranges | None:
    """LIDAR-like ranges: each image's boresight range, tied to the map whose footprint it meets."""
    rows = []
    X = landmark_points(lmaps)
    for i, (meta, cam) in enumerate(zip(state.nominal, state.cameras, strict=True)):
        r = getattr(meta, "lidar_range_m", None)
        if r is None:
            continue
        sigma = getattr(meta, "lidar_sigma_m", None) or 1.0
        # the map whose footprint the boresight meets, nearest to the camera
        best, best_d = -1, np.inf
        for j, lm in enumerate(lmaps):
            n = lm.u3
            den = float(n @ cam.axes[2])
            if abs(den) < 1e-6:
                continue
            d = float(n @ (X[j] - cam.position)) / den
            if d <= 0:
                continue
            p = cam.position + d * cam.axes[2] - lm.center
            if max(abs(p @ lm.u1), abs(p @ lm.u2)) <= lm.half_size * lm.scale and d < best_d:
                best, best_d = j, d
        if best >= 0:
            rows.append((i, best, lmaps[best].u3, float(r), float(sigma)))
    if not rows:
        return None
    return Ranges(
        np.array([r[0] for r in rows]),
        np.array([r[1] for r in rows]),
        np.array([r[2] for r in rows]),
        np.array([r[3] for r in rows]),
        np.array([r[4] for r in rows]),
    )


def _register_folds(
    lmaps: list,
    images: list,
    pairs: np.ndarray,
    shape: TriangleMesh,
    cfg: IterateSettings,
    mapping: Any,
    device: Any,
    round_no: int = 1,
) -> Any:
    """Registration of every pair; with folds, each image against maps built without its fold."""
    from spcwarp.geometry.register import Registration
    from spcwarp.lmap.extract import select_images

    if cfg.folds <= 1 or len(images) < 2 * cfg.folds or round_no < cfg.folds_from_round:
        return register(lmaps, images, pairs, shape, settings=cfg.registration, device=device)
    fold = np.arange(len(images)) % cfg.folds
    parts = []
    for f in range(cfg.folds):
        sel = pairs[fold[pairs[:, 1]] == f]
        others = [i for i in range(len(images)) if fold[i] != f]
        sub = [images[i] for i in others]
        metas = [m for _, m in sub]
        buildable = [
            j
            for j in np.unique(sel[:, 0])
            if sum(s.accepted for s in select_images(lmaps[j], metas, cfg.selection)) >= 3
        ]
        if not buildable:
            continue
        built, _ = build_lmaps([lmaps[j] for j in buildable], sub, shape, settings=mapping, device=device)
        slot = {int(j): k for k, j in enumerate(buildable)}
        sel = sel[np.isin(sel[:, 0], buildable)]
        local = np.stack([[slot[int(j)] for j in sel[:, 0]], sel[:, 1]], axis=1).astype(np.int64)
        r = register(built, images, local, shape, settings=cfg.registration, device=device)
        parts.append((sel, r))
    if not parts:
        return register(lmaps, images, pairs[:0], shape, settings=cfg.registration, device=device)
    return Registration.concatenate([p for p, _ in parts], [r for _, r in parts])


def run_round(
    state: SpcState,
    *,
    settings: IterateSettings | None = None,
    device: str | None = None,
    progress: Callable[[str], None] | None = None,
    base_shape: TriangleMesh | None = None,
) -> dict:
    """One round of the SPC loop on ``state`` (updated in place); returns the round's summary.

    Parameters
    ----------
    state : SpcState
    settings : IterateSettings, keyword-only
    device : Warp device, keyword-only
    progress : callable taking a stage name, keyword-only (e.g. to advance a progress bar)
    base_shape : TriangleMesh, keyword-only; the refined starting shape the working shape is draped
        from (default: the current working shape)

    Returns
    -------
    dict: ``round``, ``maps`` (built), ``pairs``, ``accepted`` (registrations), ``rms_px`` (RMS
    residual of the used observations after the solve), ``camera_shift_px`` (RMS change of the
    landmark projections caused by the camera update), ``landmark_shift_m`` (RMS landmark correction),
    ``rejected`` (outliers), ``flags`` (counts), ``seconds`` per stage

    References
    ----------
    Gaskell et al. (2008), Eq. 1-5 (maps) and Eq. 6-11 (geometry).
    """
    cfg = settings or IterateSettings()
    note = progress or (lambda _stage: None)
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    metas = state.metas()
    images = list(zip(state.images, metas, strict=True))
    mapping = dataclasses.replace(cfg.mapping, max_iterations=cfg.map_iterations)
    from spcwarp.lmap.extract import select_images

    round_no = len(state.rounds) + 1
    factor = level_factor(cfg, round_no)
    fine = list(state.lmaps)
    lmaps = level_maps(fine, factor)
    counts = [sum(s.accepted for s in select_images(lm, metas, cfg.selection)) for lm in lmaps]
    active = [j for j, c in enumerate(counts) if c >= 3]
    if active:
        built, _hist = build_lmaps(
            [lmaps[j] for j in active], images, state.shape, settings=mapping, device=device
        )
        for j, lm in zip(active, built, strict=True):
            lmaps[j] = lm
    times["maps"] = time.perf_counter() - t0
    note("maps")
    t0 = time.perf_counter()
    pairs = pairs_for(lmaps, metas, selection=cfg.selection)
    pairs = pairs[np.isin(pairs[:, 0], active)] if len(pairs) else pairs
    reg = _register_folds(lmaps, images, pairs, state.shape, cfg, mapping, device, len(state.rounds) + 1)
    times["registration"] = time.perf_counter() - t0
    note("registration")
    t0 = time.perf_counter()
    problem = _problem(state, reg, lmaps, cfg)
    sol = solve_geometry(problem, settings=cfg.solve, device=device)
    times["solve"] = time.perf_counter() - t0
    note("solve")
    X0 = problem.landmarks
    X1 = np.asarray(sol.landmarks, dtype=np.float64)
    if factor != 1:  # the coarse heights go back onto the landmark maps' own grids
        lifted = []
        for j, (lm, f) in enumerate(zip(lmaps, fine, strict=True)):
            if j in set(active):
                up = resample_lmap(lm, f.scale, f.half_size)
                f = f.replace(heights=up.heights, albedo=up.albedo, valid=up.valid, slopes=None)
            lifted.append(f)
        X0f = landmark_points(lifted)
        X0c = X0
        # the landmark is the fine map's centre point; move it by the solved correction
        lmaps = lifted
        X0 = X0f
        X1 = X0f + (X1 - X0c)
    moved = [lm.replace(center=lm.center + (x1 - x0)) for lm, x0, x1 in zip(lmaps, X0, X1, strict=True)]
    old_cams = state.cameras
    state.cameras = list(sol.cameras)
    state.rotation = sol.rotation if sol.rotation is not None else state.rotation
    state.lmaps = moved
    state.landmark_covariance = np.asarray(sol.landmark_covariance, dtype=np.float64)
    if cfg.update_shape:
        state.shape = drape_shape(base_shape if base_shape is not None else state.shape, moved)
    ok = reg.accepted
    used = np.asarray(sol.used, dtype=bool)
    img_idx, lm_idx = reg.pairs[ok, 1], reg.pairs[ok, 0]
    shifts = []
    for i, j in zip(img_idx, lm_idx, strict=True):
        a = old_cams[i].project(X1[j][None])[0, :2]
        b = state.cameras[i].project(X1[j][None])[0, :2]
        shifts.append(np.sum((a - b) ** 2))
    res = np.asarray(sol.residuals, dtype=np.float64)
    rms_px = float(np.sqrt(np.mean(np.sum(res[used] ** 2, axis=1)))) if used.any() else None
    state.observations = {
        "image": img_idx,
        "landmark": lm_idx,
        "pixel": reg.pixel[ok],
        "predicted": reg.predicted_pixel[ok],
        "information": reg.information[ok],
        "correlation": reg.correlation[ok],
        "flags": reg.flags[ok],
        "used": used,
        "residual": res,
    }
    summary = {
        "round": len(state.rounds) + 1,
        "maps": len(active),
        "level": factor,
        "inactive_maps": [lm.name for j, lm in enumerate(lmaps) if j not in set(active)],
        "pairs": len(reg.pairs),
        "accepted": int(ok.sum()),
        "used": int(used.sum()),
        "rejected": int((~used).sum()),
        "rms_px": rms_px,
        "camera_shift_px": float(np.sqrt(np.mean(shifts))) if shifts else None,
        "landmark_shift_m": float(np.sqrt(np.mean(np.sum((X1 - X0) ** 2, axis=1)))) if len(X0) else None,
        "sigma0": float(sol.sigma0) if np.isfinite(sol.sigma0) else None,
        "seconds": times,
    }
    if state.rotation is not None:
        ra, dec = state.rotation.ra_dec_deg
        summary["pole_ra_dec_deg"] = [ra, dec]
    state.rounds.append(summary)
    return summary
