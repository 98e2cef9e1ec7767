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
from spcwarp.core.errors import SpcwarpError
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
        On a closed body (a rotation model) the rotation also has a prior, towards the NOMINAL model
        (the geometry problem is posed in its body frame): pole 1 deg per axis (RA sigma scaled by
        1/cos Dec; the default nominal pole error of a perturbed campaign, which records ``pole_deg``
        in its manifest but not in the project), rate 1e-4 relative (a period from lightcurves; over a
        campaign of N rotations a rate error e turns the body frame by 2 pi N e rad at its end, so the
        images still determine the rate), phase at t = 0 1e-5 rad. The phase fixes a gauge: a phase
        change plus a turn of all landmarks about the pole changes neither the images nor the
        inertial camera priors.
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
    group_size : int in [1, 1e6]; default 256
        Landmarks per group: the unit of the per-landmark work (:func:`landmark_block`). Groups are
        consecutive landmarks in catalog order; the maps of a group are built in one batch, whose
        height integration iterates the group in lock-step, so a map's result depends on its group
        (a fixed function of the landmark order), never on how groups are handed to workers. 1 makes
        every landmark independent (slow on a GPU).
    update_step : float in (0, 1]; default 0.5
        Fraction of the solved correction applied each round, to the cameras (position, and the
        rotation angle about the solved axis) and to the landmarks alike; 1 applies the full
        correction. The maps of the next round are built under the updated cameras, so a full step
        over-corrects: registered against maps built from the other folds, the cameras of one fold
        swing past the consensus and back, and the camera error oscillates from round to round
        (CI terrain from 1 mrad / 0.5 % errors, 16 maps: 3.2, 2.9, 2.5, 2.4, 2.5, 2.4 px with 1;
        3.3, 1.7, 1.5, 1.3, 1.3, 1.3 px with 0.5). With a rotation model (a closed body) the full
        correction is applied: the cameras are then re-expressed under the new rotation.
    min_solved_fraction : float in [0, 1]; default 0.5
        A map is registered only when at least this fraction of its pixels was solved in the
        round's build; the others sit out the round (``inactive_maps`` in its summary) and their
        landmarks keep their place. Unsolved pixels keep their starting heights, and a map that is
        mostly unsolved (partly off the edge of a terrain patch, on the terminator) registers on
        those: on a 240 m terrain patch from nominal geometry a border map with 28 % solved, seen
        by 4 images, went 6.8 m off vertically and moved the cameras with it.
    register_selection : SelectionSettings or None; default None
        The images a map is registered in (None: ``selection``, the images it is built from). A
        map is built only where at least 3 images pass ``selection``; registration may take more
        oblique views, so that an image that sees few maps within the building limit still gets
        landmarks (``--register-max-emission``).
    mapping, registration, solve, selection, overlap : the stage settings
        The loop's maps keep their level when rebuilt (``MappingSettings.keep_level``, off in the
        stage's own default): a map's position is the landmark solution's, so the shape's constraint
        heights give a rebuild its relief only. Unsolved pixels take their solved neighbours' mean
        slope (``MappingSettings.fill_unsolved = 1``, 0 in the stage's default), so that a step the
        heights once got there is not carried from rebuild to rebuild.
        The loop's solve estimates a landmark only when at least 3 images observe it
        (``SolveSettings.min_observations_per_landmark``, 2 in the stage's own default): two images
        give a landmark one redundant number, so a bad registration in either cannot be seen; on a
        terrain run at SNR 44 such a landmark (a border map seen twice) went 26 m off vertically in
        one round. Maps are built from at least 3 images for the same reason.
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
    group_size: int = bounded(
        256,
        lo=1,
        hi=1_000_000,
        integer=True,
        option="--group-size",
        doc="landmarks per group of the per-landmark work",
    )
    update_step: float = bounded(
        0.5,
        lo=0.0,
        lo_open=True,
        hi=1.0,
        doc="fraction of the solved camera and landmark correction applied each round",
        option="--update-step",
    )
    mapping: MappingSettings = field(
        default_factory=lambda: MappingSettings(keep_level=True, fill_unsolved=1)
    )
    registration: RegistrationSettings = field(default_factory=RegistrationSettings)
    solve: SolveSettings = field(default_factory=lambda: SolveSettings(min_observations_per_landmark=3))
    min_solved_fraction: float = bounded(
        0.5, lo=0.0, hi=1.0, option="IterateSettings.min_solved_fraction", doc="solved fraction a map needs"
    )
    selection: SelectionSettings = field(default_factory=SelectionSettings)
    register_selection: SelectionSettings | None = None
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
    image_paths : list of str or None, the image files (one per image) where the images came from
        files: Ray workers read the pixels from them instead of receiving them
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
    image_paths: list | None = None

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


def rotation_prior_sigma(nominal: Spin) -> np.ndarray:
    """Prior sigmas of the rotation model towards the nominal one, in the solver's parameter order.

    Pole: 1 degree of angle per axis (the nominal pole error of a perturbed campaign), the RA sigma
    scaled by 1 / cos(Dec) so that it is an angle on the sky; rate: 1e-4 of the rate (a period from
    lightcurves; infinite, no prior, for a body that does not spin); phase at t = 0: 1e-5 rad. The
    phase fixes a gauge: a phase change plus a turn of every landmark about the pole changes neither
    the images nor the inertial camera priors, so without it only the weak landmark priors hold it.

    Parameters
    ----------
    nominal : Spin
        The nominal rotation model (pole unit vector, rate rad/s).

    Returns
    -------
    (4,) float64: pole RA (rad), pole Dec (rad), rate (rad/s), phase (rad), as
    ``GeometryProblem.rotation_sigma``

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.spin import Spin
    >>> from spcwarp.project.spc import rotation_prior_sigma
    >>> s = rotation_prior_sigma(Spin(pole=np.array([0.0, 0.0, 1.0]), rate=1e-4))
    >>> [round(float(np.rad2deg(s[1])), 6), float(s[2]), float(s[3])]
    [1.0, 1e-08, 1e-05]
    """
    pole_sig = np.deg2rad(1.0)
    cos_dec = max(float(np.sqrt(max(0.0, 1.0 - float(nominal.pole[2]) ** 2))), 1e-3)
    rate_sig = 1e-4 * abs(float(nominal.rate)) if nominal.rate != 0 else np.inf
    return np.array([pole_sig / cos_dec, pole_sig, rate_sig, 1e-5], dtype=np.float64)


def _problem(state: SpcState, reg: Any, lmaps: Sequence[LMap], settings: IterateSettings) -> GeometryProblem:
    X = landmark_points(lmaps)
    n_img = len(state.nominal)
    # With a rotation model the problem is posed under the NOMINAL rotation, so that the solver's
    # rotation prior (towards ``GeometryProblem.rotation``) pulls towards the nominal model, not the
    # last round's estimate: the start cameras are the current body-frame cameras (observations
    # unchanged), the camera priors the nominal ones (inertial states under the nominal model).
    rot_nom = state.nominal_rotation if state.rotation is not None else None
    frame = state.rotation if rot_nom is None else rot_nom
    prior = [camera_in_frame(m.camera, m.time_s, state.nominal_rotation, frame) for m in state.nominal]
    rot_sigma = None if rot_nom is None else rotation_prior_sigma(rot_nom)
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
    # a zero sigma (geometry given as exact, e.g. a campaign perturbed by 0) is a tight prior, not an error
    sig_p = np.maximum(sig_p, EXACT_POSITION_SIGMA_M)
    sig_a = np.maximum(sig_a, EXACT_POINTING_SIGMA_RAD)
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
        rotation=frame,
        rotation_sigma=rot_sigma,
    )


def _boresight_map(cam: Camera, X: np.ndarray, geo: tuple) -> int:
    """Index of the map whose footprint ``cam``'s boresight meets nearest to the camera (-1: none)."""
    from spcwarp.lmap.extract import _dots

    u1, u2, u3, centers, half = geo
    c3 = np.ascontiguousarray(np.broadcast_to(cam.axes[2], u3.shape))
    den = _dots(u3, c3)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = _dots(u3, X - cam.position) / den
    p = cam.position + d[:, None] * cam.axes[2] - centers
    a, b = np.abs(_dots(p, u1)), np.abs(_dots(p, u2))
    ext = np.where(b > a, b, a)  # Python's max(a, b)
    ok = ~(np.abs(den) < 1e-6) & ~(d <= 0) & (ext <= half)
    if not ok.any():
        return -1
    dd = np.where(ok, d, np.inf)
    j = int(np.argmin(dd))
    return j if ok[j] and dd[j] < np.inf else -1


def _ranges(state: SpcState, lmaps: Sequence[LMap]) -> Ranges | None:
    """LIDAR-like ranges: each image's boresight range, tied to the map whose footprint it meets."""
    rows = []
    X = landmark_points(lmaps)
    geo = None
    if any(getattr(m, "lidar_range_m", None) is not None for m in state.nominal) and len(lmaps):
        axes = np.array([lm.axes for lm in lmaps], np.float64)
        geo = (
            np.ascontiguousarray(axes[:, 0]),
            np.ascontiguousarray(axes[:, 1]),
            np.ascontiguousarray(axes[:, 2]),
            np.array([lm.center for lm in lmaps], np.float64),
            np.array([lm.half_size * lm.scale for lm in lmaps], np.float64),
        )
    for i, (meta, cam) in enumerate(zip(state.nominal, state.cameras, strict=True)):
        r = getattr(meta, "lidar_range_m", None)
        if r is None:
            continue
        sigma = getattr(meta, "lidar_sigma_m", None) or 1.0
        # the map whose footprint the boresight meets, nearest to the camera (numpy over the maps;
        # the same numbers as the formula map by map, the first of equal distances wins)
        best = _boresight_map(cam, X, geo) if len(lmaps) else -1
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


RESULT_VERSION = 1
"""Version of the per-landmark work (:func:`landmark_block`) and its results; part of every task key."""


@dataclass(frozen=True)
class RoundContext:
    """What every landmark group of one round shares besides the images and the shape (small, picklable).

    Attributes
    ----------
    round_no : int, the round (1-based)
    factor : int, the round's pyramid factor (:func:`level_factor`)
    folds : int, the image folds registration uses (0: every map against the maps built from all images)
    settings : IterateSettings
    """

    round_no: int
    factor: int
    folds: int
    settings: IterateSettings

    @property
    def mapping(self) -> MappingSettings:
        """The mapping settings of the round (``max_iterations`` = ``settings.map_iterations``)."""
        return dataclasses.replace(self.settings.mapping, max_iterations=self.settings.map_iterations)


def round_context(settings: IterateSettings, round_no: int, n_images: int) -> RoundContext:
    """The :class:`RoundContext` of round ``round_no`` (1-based) of a project with ``n_images`` images.

    Folds are used from ``settings.folds_from_round`` on, when there are at least two images per fold.
    """
    cfg = settings
    use = cfg.folds > 1 and n_images >= 2 * cfg.folds and round_no >= cfg.folds_from_round
    return RoundContext(int(round_no), level_factor(cfg, round_no), int(cfg.folds) if use else 0, cfg)


def landmark_groups(n_landmarks: int, group_size: int) -> list[np.ndarray]:
    """Consecutive groups of at most ``group_size`` landmark indices (the last may be shorter).

    Examples
    --------
    >>> from spcwarp.project.spc import landmark_groups
    >>> [g.tolist() for g in landmark_groups(5, 2)]
    [[0, 1], [2, 3], [4]]
    """
    g = max(1, int(group_size))
    return [np.arange(a, min(int(n_landmarks), a + g), dtype=np.int64) for a in range(0, int(n_landmarks), g)]


class RoundImages:
    """The images of one round with their current metadata; device stacks of image subsets made once.

    Parameters
    ----------
    pixels : K (H, W) DN arrays
    metas : K ImageMeta under the round's geometry (:meth:`SpcState.metas`)
    device : Warp device, keyword-only

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.images import ImageMeta
    >>> from spcwarp.project.spc import RoundImages
    >>> cam = Camera.look_at([0.0, 0.0, 100.0], [0.0, 0.0, 0.0], focal_length=0.01, pixel_pitch=1e-5,
    ...                      width=8, height=8)
    >>> metas = [ImageMeta(name=f"i{k}", time_s=float(k), camera=cam, sun_direction=[0.0, 0.0, 1.0])
    ...          for k in range(3)]
    >>> ri = RoundImages([np.ones((8, 8))] * 3, metas, device="cpu")
    >>> len(ri), len(ri.stack([0, 2])), ri.stack([0, 2]) is ri.stack((0, 2))
    (3, 2, True)
    """

    def __init__(self, pixels: Sequence[np.ndarray], metas: Sequence[Any], *, device: str | None = None):
        from spcwarp.core.runtime import resolve_device

        if len(pixels) != len(metas):
            raise SpcwarpError(f"{len(pixels)} images but {len(metas)} metadata records")
        self.pixels = list(pixels)
        self.metas = list(metas)
        self.device = resolve_device(device)
        self._stacks: dict = {}

    def __len__(self) -> int:
        return len(self.metas)

    def stack(self, subset: Sequence[int] | None = None) -> Any:
        """The :class:`~spcwarp.lmap.extract.ImageStack` of all images or of ``subset`` (made once)."""
        from spcwarp.lmap.extract import ImageStack

        key = None if subset is None else tuple(int(i) for i in subset)
        hit = self._stacks.get(key)
        if hit is None:
            ids = range(len(self.metas)) if key is None else key
            hit = ImageStack([(self.pixels[i], self.metas[i]) for i in ids], device=self.device)
            self._stacks[key] = hit
        return hit


@dataclass
class BlockResult:
    """The per-landmark results of one group of landmarks (:func:`landmark_block`).

    Attributes
    ----------
    indices : (b,) int64, the group's landmarks (indices into the round's maps)
    maps : b LMap at the round's level: built where ``active``, else as resampled
    active : (b,) bool, built (at least 3 images pass selection) and registered (solved enough)
    parts : list of Registration, one per fold in fold order (one when folds are off); ``pairs`` are
        (landmark index, image index) of the whole round
    seconds : dict, wall seconds of ``maps`` and ``registration`` where it ran
    """

    indices: np.ndarray
    maps: list
    active: np.ndarray
    parts: list
    seconds: dict = field(default_factory=dict)


def _globalise(reg: Any, pairs: np.ndarray) -> Any:
    from spcwarp.geometry.register import Registration

    return Registration.concatenate([pairs], [reg])


def landmark_block(
    lmaps: Sequence[LMap],
    indices: Sequence[int] | np.ndarray,
    images: RoundImages | Sequence[tuple[np.ndarray, Any]],
    shape: Any,
    *,
    context: RoundContext,
    device: str | None = None,
) -> BlockResult:
    """The per-landmark work of a round for one group of landmarks: maps, then registration.

    A pure function of its inputs: the group's maps, the images with their current metadata, the
    working shape and the round's context. Each map is resampled to the round's level, built from
    every image that passes selection (:func:`spcwarp.lmap.mapping.build_lmaps`) when at least 3 do,
    and, when at least ``min_solved_fraction`` of it was solved, registered in the images that pass
    the registration selection (:func:`spcwarp.geometry.register.register`); with folds, each
    fold's images against the group's maps built from the other folds only. Each call's BVH of the
    shape has its float32 origin at the mean centre of the group's maps in that call, so nothing
    depends on the other groups of the round, on the order groups run in, or on the worker. A round
    run as one group is the loop as it was before groups.

    Parameters
    ----------
    lmaps : b LMap, the group's current maps (fine level)
    indices : (b,) int, their indices in the round (the landmark index of the registration pairs)
    images : RoundImages, or ``(image, meta)`` pairs under the current geometry
    shape : the working shape (TriangleMesh, or a ``(vertices, triangles)`` tuple), metres
    context : RoundContext, keyword-only
    device : Warp device, keyword-only (ignored when ``images`` is a RoundImages: its device)

    Returns
    -------
    BlockResult

    References
    ----------
    Gaskell et al. (2008), Eq. 1-5 (maps) and Eq. 6-7 (the landmark image locations).
    """
    from spcwarp.lmap.extract import select_table

    cfg = context.settings
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    if len(idx) != len(lmaps):
        raise SpcwarpError(f"landmark_block: {len(lmaps)} maps but {len(idx)} indices")
    if not isinstance(images, RoundImages):
        pairs_in = list(images)
        images = RoundImages([a for a, _ in pairs_in], [m for _, m in pairs_in], device=device)
    dev = images.device
    metas = images.metas
    mapping = context.mapping
    t0 = time.perf_counter()
    level = level_maps(lmaps, context.factor)
    if not level:
        return BlockResult(idx, [], np.zeros(0, bool), [], {"maps": 0.0, "registration": 0.0})
    counts = select_table(level, metas, cfg.selection).counts()  # every (map, image) verdict at once
    active = np.array([c >= 3 for c in counts.tolist()], dtype=bool)
    # one mesh for the block, so each BVH (origin: the mean centre of the maps of the call) is built once
    bvh = TriangleMesh.coerce(shape)
    on = np.flatnonzero(active)
    if len(on):
        built, _hist = build_lmaps([level[j] for j in on], images.stack(), bvh, settings=mapping, device=dev)
        for j, lm in zip(on, built, strict=True):
            level[j] = lm
        # a map that its images leave mostly unsolved (off the terrain's edge, on the terminator)
        # keeps its starting heights there, and registering it matches those
        solved = np.array([float(np.mean(level[j].valid)) for j in on])
        active[on[solved < cfg.min_solved_fraction]] = False
        on = np.flatnonzero(active)
    t1 = time.perf_counter()
    reg_sel = cfg.register_selection if cfg.register_selection is not None else cfg.selection
    pairs = pairs_for(level, metas, selection=reg_sel)
    pairs = pairs[np.isin(pairs[:, 0], on)] if len(pairs) else pairs
    full = images.stack()
    parts = []
    if not context.folds:
        r = register(level, full, pairs, bvh, settings=cfg.registration, device=dev)
        parts.append(_globalise(r, np.stack([idx[pairs[:, 0]], pairs[:, 1]], axis=1)))
    else:
        fold = np.arange(len(metas)) % context.folds
        for f in range(context.folds):
            sel = pairs[fold[pairs[:, 1]] == f]
            others = [i for i in range(len(metas)) if fold[i] != f]
            sub = [metas[i] for i in others]
            cand = np.unique(sel[:, 0])
            sub_counts = select_table([level[int(j)] for j in cand], sub, cfg.selection).counts()
            buildable = [int(j) for j, c in zip(cand.tolist(), sub_counts.tolist(), strict=True) if c >= 3]
            if not buildable:
                parts.append(register(level, full, pairs[:0], bvh, settings=cfg.registration, device=dev))
                continue
            fb, _ = build_lmaps(
                [level[j] for j in buildable], images.stack(others), bvh, settings=mapping, device=dev
            )
            sel = sel[np.isin(sel[:, 0], buildable)]
            # each pair's slot in the sorted buildable list
            slots = np.searchsorted(np.asarray(buildable, np.int64), sel[:, 0])
            local = np.stack([slots, sel[:, 1]], axis=1).astype(np.int64)
            r = register(fb, full, local, bvh, settings=cfg.registration, device=dev)
            parts.append(_globalise(r, np.stack([idx[sel[:, 0]], sel[:, 1]], axis=1)))
    t2 = time.perf_counter()
    return BlockResult(idx, level, active, parts, {"maps": t1 - t0, "registration": t2 - t1})


def assemble_registration(results: Sequence[BlockResult], context: RoundContext) -> Any:
    """The round's Registration from its groups' results, in the order of one unblocked run.

    Rows come fold by fold (one part without folds), within a fold by landmark, then image: the
    order the solve sums them in, so the solution does not depend on the blocking either.
    """
    from spcwarp.geometry.register import Registration, register

    n = max(1, int(context.folds))
    parts = [res.parts[f] for f in range(n) for res in results if len(res.parts) > f]
    if not parts:
        return register([], [], np.zeros((0, 2), np.int64), None, settings=context.settings.registration)
    return Registration.concatenate([p.pairs for p in parts], parts)


@dataclass
class BlockTask:
    """One group of landmarks to run: its index in the round, landmarks, maps and task key.

    Attributes
    ----------
    group : int, the group's position in the round
    indices : (b,) int64, landmark indices
    maps : b LMap, the group's current (fine) maps
    names : tuple of str, the landmark names
    key : str or None, ``sha256`` of the landmark names, the inputs and :data:`RESULT_VERSION`
        (None when no result store is used)
    """

    group: int
    indices: np.ndarray
    maps: list
    names: tuple
    key: str | None = None


@dataclass
class RoundInputs:
    """The inputs every group of a round shares: context, current image metadata, shape and images.

    Attributes
    ----------
    context : RoundContext
    metas : K ImageMeta under the round's geometry
    shape : TriangleMesh, the working shape
    pixels : K (H, W) arrays, the images
    image_paths : K str or None, the image files (workers read the pixels from them)
    key : str, ``sha256`` of all of it (images by path, size and modification time where files)
    """

    context: RoundContext
    metas: list
    shape: Any
    pixels: list
    image_paths: list | None = None
    key: str = ""

    def for_workers(self) -> RoundInputs:
        """A copy to send to workers: the shape as ``(vertices, triangles)``, pixels dropped where files."""
        v = np.asarray(self.shape.vertices, dtype=np.float64)
        f = np.asarray(self.shape.triangles)
        return RoundInputs(
            self.context,
            list(self.metas),
            (v, f),
            [] if self.image_paths else list(self.pixels),
            self.image_paths,
            self.key,
        )


def _digest_array(h: Any, a: Any) -> None:
    a = np.ascontiguousarray(np.asarray(a))
    h.update(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())


def _digest_lmap(h: Any, lm: LMap) -> None:
    import json

    h.update(f"{lm.name}|{lm.scale!r}|{lm.half_size}".encode())
    for a in (lm.center, lm.axes, lm.heights, lm.albedo, lm.valid, lm.sigma_h):
        _digest_array(h, a)
    if lm.slopes is not None:
        _digest_array(h, lm.slopes)
    h.update(json.dumps(lm.metadata, sort_keys=True, default=repr).encode())


def inputs_key(inputs: RoundInputs) -> str:
    """``sha256`` hex digest of a round's shared inputs (see :class:`RoundInputs`)."""
    import hashlib
    import json
    import os

    import spcwarp

    h = hashlib.sha256()
    h.update(f"spcwarp {spcwarp.__version__} result {RESULT_VERSION}|{inputs.context!r}".encode())
    for meta in inputs.metas:
        h.update(json.dumps(meta.to_dict(), sort_keys=True, default=repr).encode())
        _digest_array(h, np.asarray(meta.camera.position, dtype=np.float64))
        _digest_array(h, np.asarray(meta.camera.axes, dtype=np.float64))
        _digest_array(h, np.asarray(meta.sun_direction, dtype=np.float64))
    shape = inputs.shape
    _digest_array(h, np.asarray(shape.vertices, dtype=np.float64))
    _digest_array(h, np.asarray(shape.triangles))
    if inputs.image_paths:
        for p in inputs.image_paths:
            st = os.stat(p)
            h.update(f"{os.path.abspath(p)}|{st.st_size}|{st.st_mtime_ns}".encode())
    else:
        for a in inputs.pixels:
            _digest_array(h, a)
    return h.hexdigest()


def block_tasks(lmaps: Sequence[LMap], group_size: int, inputs: RoundInputs | None = None) -> list[BlockTask]:
    """The round's groups as tasks; with ``inputs`` (whose ``key`` is set), each with its task key.

    The key is the ``sha256`` of the landmark names, the group's maps (every array and the
    metadata), the shared inputs' key and :data:`RESULT_VERSION`: a task repeated with the same
    inputs has the same key, so its stored result can be taken instead of running it again.
    """
    import hashlib

    out = []
    for g, ids in enumerate(landmark_groups(len(lmaps), group_size)):
        maps = [lmaps[int(i)] for i in ids]
        key = None
        if inputs is not None:
            h = hashlib.sha256(f"{inputs.key}|{RESULT_VERSION}|group {g}".encode())
            for lm in maps:
                _digest_lmap(h, lm)
            key = h.hexdigest()
        out.append(BlockTask(g, ids, maps, tuple(lm.name for lm in maps), key))
    return out


def run_blocks_local(
    inputs: RoundInputs,
    tasks: Sequence[BlockTask],
    done: Callable[[BlockTask, BlockResult], None],
    *,
    device: str | None = None,
) -> None:
    """Run ``tasks`` one after the other in this process (the local executor); ``done`` gets each result."""
    images = RoundImages(inputs.pixels, inputs.metas, device=device)
    for task in tasks:
        done(task, landmark_block(task.maps, task.indices, images, inputs.shape, context=inputs.context))


def camera_shifts(
    old: Sequence[Camera], new: Sequence[Camera], points: np.ndarray, image: np.ndarray, landmark: np.ndarray
) -> np.ndarray:
    """Squared image shift of each observed landmark caused by a camera update, numpy over the observations.

    Row ``n`` is ``sum((old[i].project(X[j])[:2] - new[i].project(X[j])[:2]) ** 2)`` with
    ``i, j = image[n], landmark[n]``, the same float64 numbers bit for bit as that formula pair by
    pair (one stacked projection per image).

    Parameters
    ----------
    old, new : K Camera, before and after the update
    points : (M, 3) float64, metres, the landmarks
    image, landmark : (n,) int, the observations' image and landmark indices

    Returns
    -------
    (n,) float64, pixels^2

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.project.spc import camera_shifts
    >>> a = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
    ...                    width=100, height=100)
    >>> b = Camera.look_at([0.0, 0.0, 1000.0], [1.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
    ...                    width=100, height=100)
    >>> np.round(camera_shifts([a], [b], np.zeros((1, 3)), np.array([0]), np.array([0])), 3).tolist()
    [100.0]
    """
    image = np.asarray(image, np.int64).reshape(-1)
    landmark = np.asarray(landmark, np.int64).reshape(-1)
    out = np.zeros(len(image))
    X = np.asarray(points, np.float64)
    for k in np.unique(image).tolist():
        rows = np.flatnonzero(image == k)
        pts = X[landmark[rows]][:, None, :]
        sides = []
        for cam in (old[k], new[k]):
            if cam.is_pinhole:
                sides.append(cam.project(pts)[:, 0, :2])
            else:
                sides.append(np.stack([cam.project(p)[0, :2] for p in pts]))
        out[rows] = np.sum((sides[0] - sides[1]) ** 2, axis=1)
    return out


EXACT_POSITION_SIGMA_M = 1e-6
"""Prior sigma (metres, per component) that an image's zero ``sigma_position_m`` stands for."""

EXACT_POINTING_SIGMA_RAD = 1e-9
"""Prior sigma (radians, per component) that an image's zero ``sigma_pointing_rad`` stands for."""


def damped_camera(old: Camera, new: Camera, step: float) -> Camera:
    """The camera a fraction ``step`` of the way from ``old`` to ``new``.

    Parameters
    ----------
    old, new : Camera (body frame)
    step : float in [0, 1]; 0 gives ``old``, 1 gives ``new``

    Returns
    -------
    Camera with position ``old + step (new - old)`` (metres) and axes ``exp(step phi) old.axes`` in the
    sense of :func:`scipy.spatial.transform.Rotation`, ``phi`` the rotation vector taking ``old.axes`` to
    ``new.axes`` (radians); float64

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.project.spc import damped_camera
    >>> a = Camera.look_at([0, 0, 100.0], [0, 0, 0], focal_length=0.1, pixel_pitch=1e-5, width=64, height=64)
    >>> b = Camera.look_at([2.0, 0, 100.0], [2.0, 0, 0], focal_length=0.1, pixel_pitch=1e-5, width=64, height=64)
    >>> damped_camera(a, b, 0.5).position.tolist()
    [1.0, 0.0, 100.0]
    """
    from scipy.spatial.transform import Rotation

    a0 = np.asarray(old.axes, dtype=np.float64)
    a1 = np.asarray(new.axes, dtype=np.float64)
    phi = Rotation.from_matrix(a1 @ a0.T).as_rotvec()
    axes = Rotation.from_rotvec(step * phi).as_matrix() @ a0
    pos = np.asarray(old.position, dtype=np.float64)
    pos = pos + step * (np.asarray(new.position, dtype=np.float64) - pos)
    return dataclasses.replace(new, position=pos, axes=axes)


def run_round(
    state: SpcState,
    *,
    settings: IterateSettings | None = None,
    device: str | None = None,
    progress: Callable[[str], None] | None = None,
    base_shape: TriangleMesh | None = None,
    executor: Any = None,
    store: Any = None,
) -> dict:
    """One round of the SPC loop on ``state`` (updated in place); returns the round's summary.

    The per-landmark work (maps and registration) runs group by group (:func:`landmark_block`,
    groups of ``settings.group_size`` landmarks) through ``executor``; the global work (the geometry
    solve, moving the maps, draping the shape) runs here. Results are the same whatever runs the
    groups and in whatever order they finish (:func:`assemble_registration`).

    Parameters
    ----------
    state : SpcState
    settings : IterateSettings, keyword-only
    device : Warp device, keyword-only
    progress : callable taking a stage name, keyword-only (e.g. to advance a progress bar)
    base_shape : TriangleMesh, keyword-only; the refined starting shape the working shape is draped
        from (default: the current working shape)
    executor : keyword-only; an object with ``run_blocks(inputs, tasks, done)``
        (:mod:`spcwarp.project.executor`); default: the groups one after the other in this process
    store : keyword-only; an object with ``load(task) -> BlockResult | None`` and
        ``save(task, result)``: results already stored under a task's key are taken instead of run,
        and each new result is saved as it arrives (the project folder's catalog,
        :mod:`spcwarp.project.work`)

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
    round_no = len(state.rounds) + 1
    context = round_context(cfg, round_no, len(metas))
    factor = context.factor
    fine = list(state.lmaps)
    inputs = RoundInputs(context, metas, state.shape, list(state.images), state.image_paths)
    if store is not None:
        inputs.key = inputs_key(inputs)
    tasks = block_tasks(fine, cfg.group_size, inputs if store is not None else None)
    results: dict[int, BlockResult] = {}
    todo = []
    for task in tasks:
        hit = store.load(task) if store is not None else None
        if hit is not None:
            results[task.group] = hit
        else:
            todo.append(task)
    reused = len(results)

    def done(task: BlockTask, result: BlockResult) -> None:
        if store is not None:
            store.save(task, result)
        results[task.group] = result

    if todo:
        if executor is None:
            run_blocks_local(inputs, todo, done, device=device)
        else:
            executor.run_blocks(inputs, todo, done)
    missing = [t.group for t in tasks if t.group not in results]
    if missing:
        raise RuntimeError(f"round {round_no}: no result for landmark groups {missing[:5]}")
    ordered = [results[t.group] for t in tasks]
    lmaps = [lm for res in ordered for lm in res.maps]
    active = [int(i) for res in ordered for i in res.indices[res.active]]
    reg = assemble_registration(ordered, context)
    times["maps"] = float(sum(res.seconds.get("maps", 0.0) for res in ordered))
    times["registration"] = float(sum(res.seconds.get("registration", 0.0) for res in ordered))
    times["blocks_wall"] = time.perf_counter() - t0
    note("maps")
    note("registration")
    t0 = time.perf_counter()
    problem = _problem(state, reg, lmaps, cfg)
    sol = solve_geometry(problem, settings=cfg.solve, device=device)
    times["solve"] = time.perf_counter() - t0
    note("solve")
    X0 = problem.landmarks
    X1 = np.asarray(sol.landmarks, dtype=np.float64)
    active_set = set(active)
    if factor != 1:  # the coarse heights go back onto the landmark maps' own grids
        lifted = []
        for j, (lm, f) in enumerate(zip(lmaps, fine, strict=True)):
            if j in active_set:
                up = resample_lmap(lm, f.scale, f.half_size)
                f = f.replace(heights=up.heights, albedo=up.albedo, valid=up.valid, slopes=None)
            lifted.append(f)
        X0f = landmark_points(lifted)
        X0c = X0
        # the landmark is the fine map's centre point; move it by the solved correction
        lmaps = lifted
        X0 = X0f
        X1 = X0f + (X1 - X0c)
    new_cams = list(sol.cameras)
    if cfg.update_step < 1.0 and sol.rotation is None:
        X1 = X0 + cfg.update_step * (X1 - X0)
        new_cams = [
            damped_camera(a, b, cfg.update_step) for a, b in zip(state.cameras, new_cams, strict=True)
        ]
    moved = [lm.replace(center=lm.center + (x1 - x0)) for lm, x0, x1 in zip(lmaps, X0, X1, strict=True)]
    old_cams = state.cameras
    state.cameras = new_cams
    state.rotation = sol.rotation if sol.rotation is not None else state.rotation
    state.lmaps = moved
    state.landmark_covariance = np.asarray(sol.landmark_covariance, dtype=np.float64)
    if cfg.update_shape:
        state.shape = drape_shape(base_shape if base_shape is not None else state.shape, moved)
    ok = reg.accepted
    used = np.asarray(sol.used, dtype=bool)
    img_idx, lm_idx = reg.pairs[ok, 1], reg.pairs[ok, 0]
    shifts = camera_shifts(old_cams, state.cameras, X1, img_idx, lm_idx)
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
        "inactive_maps": [lm.name for j, lm in enumerate(lmaps) if j not in active_set],
        "pairs": len(reg.pairs),
        "accepted": int(ok.sum()),
        "used": int(used.sum()),
        "rejected": int((~used).sum()),
        "rms_px": rms_px,
        "camera_shift_px": float(np.sqrt(np.mean(shifts))) if len(shifts) else None,
        "landmark_shift_m": float(np.sqrt(np.mean(np.sum((X1 - X0) ** 2, axis=1)))) if len(X0) else None,
        "sigma0": float(sol.sigma0) if np.isfinite(sol.sigma0) else None,
        "seconds": times,
        "tasks": {"groups": len(tasks), "reused": reused, "ran": len(todo)},
    }
    if state.rotation is not None:
        ra, dec = state.rotation.ra_dec_deg
        summary["pole_ra_dec_deg"] = [ra, dec]
    state.rounds.append(summary)
    return summary
