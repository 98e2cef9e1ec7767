"""Navigation from known landmarks: the position and pointing of new images (Gaskell et al. 2008, Eq. 6).

With a project's landmarks and shape fixed, each new image is navigated by the machinery of the
geometry stage, not by a new solver:

1. **register** every landmark map the image passes L-map selection for
   (:func:`spcwarp.geometry.register.pairs_for`, :func:`spcwarp.geometry.register.register`), with
   the image's current camera;
2. **solve** Eq. 6 for the image alone: :func:`spcwarp.geometry.solve.solve_geometry` with the
   landmarks and the rotation model frozen (``solve_landmarks=False``, ``solve_rotation=False``), the
   image's nominal state as its prior (``sigma_position_m``, ``sigma_pointing_rad`` of its sidecar, per
   component ``/ sqrt(3)`` as in the project loop), float64 Gauss-Newton with outlier rejection. With
   the landmarks frozen the normal equations separate per image, so solving all images in one problem
   is the same as one solve per image;
3. repeat from 1 with the solved cameras (``NavSettings.passes``): registration measures where a map
   lies relative to the current camera, and a camera closer to the truth gives a sharper prediction.

An image that keeps fewer than ``NavSettings.min_landmarks`` distinct landmarks after the last pass is
not solved: it keeps its nominal state and is flagged (``"few_landmarks"``); one whose solve is
singular is flagged ``"ill_conditioned"``. The LIDAR range of an
image (its sidecar's ``lidar_range_m``) is not used by the solve, so that the range predicted from the
solved state and the shape (:func:`predicted_ranges`, ray along the boresight) is an independent check.

Everything is in the project's body frame (its current rotation model); the images' nominal cameras
are carried into it from the rotation model of their own campaign
(:func:`spcwarp.project.spc.camera_in_frame`).
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.spin import Spin
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.geometry.overlap import landmark_points
from spcwarp.geometry.register import RegistrationSettings, pairs_for, register
from spcwarp.geometry.solve import (
    FLAG_FEW_OBSERVATIONS,
    FLAG_ILL_CONDITIONED,
    GeometryProblem,
    SolveSettings,
    solve_geometry,
)
from spcwarp.lmap.extract import SelectionSettings

__all__ = [
    "NAV_FORMAT",
    "FLAG_FEW_LANDMARKS",
    "FLAG_ILL_CONDITIONED_NAME",
    "NavSettings",
    "MappedBody",
    "load_mapped_body",
    "predicted_ranges",
    "navigate",
]

NAV_FORMAT = "spcwarp-navigation"
"""``format`` of the file ``spcwarp nav solve`` writes (docs/navigation.md)."""

FLAG_FEW_LANDMARKS = "few_landmarks"
"""Flag of an image that kept fewer than ``NavSettings.min_landmarks`` landmarks (not solved)."""

FLAG_ILL_CONDITIONED_NAME = "ill_conditioned"
"""Flag of an image with enough landmarks whose solve was singular (not solved, nominal state kept)."""


def _nav_solve_settings() -> SolveSettings:
    return SolveSettings(
        solve_landmarks=False, solve_rotation=False, min_landmarks_per_image=1, outlier_sigma=3.0
    )


@dataclass(frozen=True)
class NavSettings:
    """Settings of :func:`navigate` (``spcwarp nav solve``).

    Attributes
    ----------
    min_landmarks : int in [1, 1000]; default 3 (``--min-landmarks``)
        Fewest distinct landmarks an image must keep to be solved; with fewer it is flagged and keeps
        its nominal state.
    passes : int in [1, 20]; default 3 (``--passes``)
        Registration + solve passes, each from the cameras of the previous one.
    first_search_radius : int in [1, 64]; default 12 (``--first-search-radius``)
        Correlation search radius (map pixels) of the first pass, which starts from the nominal
        cameras (errors of several pixels); later passes use ``registration.search_radius``.
    dynamics : bool; default False (``--dynamics``)
        Tie the solved images in time through the dynamics: fit a ballistic arc in the gravity of the
        shape (:func:`spcwarp.navigation.fit.fit_trajectory`, GM free) to the solved positions, then solve
        each image again with the arc's position (and its formal covariance) as the position prior.
    icq_q : int in [2, 512]; default 16 (``--icq-q``), ICQ resolution of the shape's cell model
        (``dynamics`` only)
    registration : RegistrationSettings; selection : SelectionSettings
    solve : SolveSettings; default: landmarks and rotation frozen, every image with a landmark estimated
        (``min_landmarks`` decides which images are kept), and observations whose normalised residual
        exceeds 3 rejected (``outlier_sigma=3``) besides the 3-pixel rule: with the landmarks frozen
        one bad registration moves its image directly (on the test descent this took the position
        RMS from 2.0 to 1.4 m and the LIDAR RMS from 2.2 to 1.6 m)

    Examples
    --------
    >>> from spcwarp.navigation.solve import NavSettings
    >>> s = NavSettings()
    >>> s.min_landmarks, s.solve.solve_landmarks, s.solve.solve_rotation
    (3, False, False)
    """

    min_landmarks: int = bounded(
        3, lo=1, hi=1000, integer=True, doc="fewest landmarks of a solved image", option="--min-landmarks"
    )
    passes: int = bounded(3, lo=1, hi=20, integer=True, doc="registration + solve passes", option="--passes")
    first_search_radius: int = bounded(
        12,
        lo=1,
        hi=64,
        integer=True,
        doc="search radius of the first pass (map pixels; the nominal errors)",
        option="--first-search-radius",
    )
    dynamics: bool = False
    icq_q: int = bounded(
        16, lo=2, hi=512, integer=True, doc="ICQ resolution of the dynamics' cell model", option="--icq-q"
    )
    registration: RegistrationSettings = field(default_factory=RegistrationSettings)
    selection: SelectionSettings = field(default_factory=SelectionSettings)
    solve: SolveSettings = field(default_factory=_nav_solve_settings)

    def __post_init__(self) -> None:
        check_bounds(self)
        if self.solve.solve_landmarks or self.solve.solve_rotation:
            raise SpcwarpError("NavSettings.solve: navigation keeps the landmarks and the rotation fixed")


@dataclass
class MappedBody:
    """What navigation takes from a project: landmark maps, shape and rotation model (body frame).

    Attributes
    ----------
    lmaps : list of LMap, the project's current maps (their centre surface points are the landmarks)
    shape : TriangleMesh, metres, the working shape (the GTM)
    rotation : Spin or None, the project's current rotation model (None: terrain, inertial body frame)
    names : list of str, landmark names
    """

    lmaps: list
    shape: TriangleMesh
    rotation: Spin | None
    names: list = field(default_factory=list)

    @property
    def landmarks(self) -> np.ndarray:
        """(M, 3) float64, metres: the landmark points."""
        return landmark_points(self.lmaps)


def load_mapped_body(work: str | os.PathLike) -> MappedBody:
    """The landmarks, shape and rotation of an SPC project (``spcwarp project``), read only.

    The shape is the project's starting shape, draped over the current maps once a round is done
    (as :func:`spcwarp.project.work.load_state` does); the rotation is the project's current one.

    Parameters
    ----------
    work : project folder

    Returns
    -------
    MappedBody

    Raises
    ------
    InputFileError
        When ``work`` is not a project.
    SpcwarpError
        When it has no landmarks yet.
    """
    from spcwarp.io.lmapfile import read_lmap
    from spcwarp.project.drape import drape_shape, refine_mesh
    from spcwarp.project.work import START_SHAPE, check_project, read_start_shape

    work = Path(work).absolute()
    with check_project(work) as cat:
        st = cat.settings()
        lms = [r for r in cat.landmarks() if r.status == "active"]
        done = [h["round"] for h in cat.history() if h.get("status") == "done"]
    if not lms:
        raise SpcwarpError(f"{work}: the project has no landmarks (run spcwarp project tile first)")
    lmaps = [read_lmap(work / r.map_file) for r in lms]
    shape = read_start_shape(work / START_SHAPE)
    if done:
        scale = float(st.get("tile", {}).get("scale", lmaps[0].scale))
        shape = drape_shape(refine_mesh(shape, 2.0 * scale), lmaps)
    rot = st.get("rotation")
    return MappedBody(
        lmaps=lmaps,
        shape=shape,
        rotation=None if rot is None else Spin.from_dict(rot),
        names=[r.name for r in lms],
    )


def predicted_ranges(cameras: list[Camera], shape: Any, *, device: str | None = None) -> np.ndarray:
    """Range from each camera along its boresight to the shape (the model of a LIDAR range).

    Parameters
    ----------
    cameras : list of Camera (body frame)
    shape : TriangleMesh (metres)
    device : Warp device, keyword-only

    Returns
    -------
    (n,) float64, metres; NaN where the boresight misses the shape

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.navigation.solve import predicted_ranges
    >>> plane = TriangleMesh([[-9, -9, 0], [9, -9, 0], [9, 9, 0], [-9, 9, 0]], [[0, 1, 2], [0, 2, 3]])
    >>> cam = Camera.look_at([0.0, 0.0, 50.0], [0.0, 0.0, 0.0], focal_length=0.01, pixel_pitch=1e-5,
    ...                      width=8, height=8)
    >>> predicted_ranges([cam], plane, device="cpu").tolist()
    [50.0]
    """
    if not cameras:
        return np.zeros(0)
    mesh = TriangleMesh.coerce(shape)
    bvh = mesh.bvh(device or "cpu")
    starts = np.array([c.position for c in cameras], dtype=np.float64)
    dirs = np.array([c.axes[2] for c in cameras], dtype=np.float64)
    r = bvh.ray_distances(starts, dirs)
    return np.where(np.isfinite(r), r, np.nan)


def _sigmas(metas: list) -> tuple[np.ndarray, np.ndarray]:
    sp = np.array([m.sigma_position_m if m.sigma_position_m is not None else np.inf for m in metas])
    sa = np.array([m.sigma_pointing_rad if m.sigma_pointing_rad is not None else np.inf for m in metas])
    return sp / math.sqrt(3.0), sa / math.sqrt(3.0)  # the sidecar sigmas are 3-D RMS values


def navigate(
    images: list[tuple[np.ndarray, Any]],
    body: MappedBody,
    *,
    nominal_rotation: Spin | None = None,
    settings: NavSettings | None = None,
    device: str | None = None,
) -> list[dict]:
    """Position and pointing of new images from the fixed landmarks of ``body`` (Eq. 6 per image).

    Parameters
    ----------
    images : list of (image (H, W) DN, ImageMeta) with nominal geometry (e.g. ``spcwarp campaign
        perturb``); the metadata's prior sigmas weight the nominal state
    body : MappedBody (landmark maps, shape, rotation; :func:`load_mapped_body`)
    nominal_rotation : Spin or None, keyword-only; the rotation model of the images' campaign (their
        body-frame cameras are carried into the frame of ``body.rotation``)
    settings : NavSettings, keyword-only
    device : Warp device, keyword-only

    Returns
    -------
    list of dict, one per image in the order given: ``name``, ``time_s``, ``solved`` (bool),
    ``flags`` (list of str), ``position_m`` (3, body frame), ``axes`` (3 x 3, rows c1..c3),
    ``covariance`` (6 x 6, position m and pointing rad), ``sigma_position_m`` (sqrt of the trace of
    the position block), ``n_landmarks`` (distinct landmarks used), ``n_observations``,
    ``residual_rms_px``, ``tied`` (position tied to the dynamics' arc), ``lidar_range_m`` and
    ``lidar_sigma_m`` (sidecar, or None),
    ``predicted_range_m`` (boresight range to the shape from the solved state, or None)

    References
    ----------
    Gaskell et al. (2008), Eq. 6 (the image's state from its landmark locations), and the navigation of
    Hayabusa's descent from landmark images.
    """
    from spcwarp.project.spc import body_sun, camera_in_frame

    cfg = settings or NavSettings()
    n = len(images)
    if n == 0:
        return []
    metas0 = [m for _, m in images]
    rot = body.rotation
    nominal = [camera_in_frame(m.camera, m.time_s, nominal_rotation, rot) for m in metas0]
    suns = [body_sun(m, nominal_rotation, rot) for m in metas0]
    sig_p, sig_a = _sigmas(metas0)
    X = body.landmarks
    cams = list(nominal)
    cov = np.full((n, 6, 6), np.nan)
    rms = np.zeros(n)
    n_lm = np.zeros(n, dtype=np.int64)
    n_obs = np.zeros(n, dtype=np.int64)
    solved = np.zeros(n, dtype=bool)
    ill = np.zeros(n, dtype=bool)
    first = dataclasses.replace(
        cfg.registration, search_radius=max(cfg.registration.search_radius, cfg.first_search_radius)
    )
    for k in range(cfg.passes):
        metas = [
            dataclasses.replace(m, camera=c, sun_direction=s)
            for m, c, s in zip(metas0, cams, suns, strict=True)
        ]
        pairs = pairs_for(body.lmaps, metas, selection=cfg.selection)
        stack = [(img, m) for (img, _), m in zip(images, metas, strict=True)]
        reg_cfg = first if k == 0 else cfg.registration
        reg = register(body.lmaps, stack, pairs, body.shape, settings=reg_cfg, device=device)
        ok = reg.accepted
        oi, ol = reg.pairs[ok, 1], reg.pairs[ok, 0]
        if not len(oi):
            solved[:] = False
            break
        problem = GeometryProblem(
            cameras=cams,
            times_s=np.array([m.time_s for m in metas0], dtype=np.float64),
            sigma_position_m=sig_p,
            sigma_pointing_rad=sig_a,
            landmarks=X,
            landmark_sigma_m=np.inf,
            obs_image=oi,
            obs_landmark=ol,
            obs_pixel=reg.pixel[ok],
            obs_information=reg.information[ok],
            prior_cameras=nominal,
            rotation=None,
        )
        sol = solve_geometry(problem, settings=cfg.solve, device=device)
        used = np.asarray(sol.used, dtype=bool)
        for i in range(n):
            sel = used & (oi == i)
            n_lm[i] = len(np.unique(ol[sel]))
            n_obs[i] = int(sel.sum())
        estimated = (np.asarray(sol.image_flags) & (FLAG_FEW_OBSERVATIONS | FLAG_ILL_CONDITIONED)) == 0
        finite = np.all(np.isfinite(np.asarray(sol.image_covariance).reshape(n, -1)), axis=1)
        ill = (n_lm >= cfg.min_landmarks) & ~(estimated & finite)
        solved = (n_lm >= cfg.min_landmarks) & estimated & finite
        cams = [sol.cameras[i] if solved[i] else nominal[i] for i in range(n)]
        cov = np.asarray(sol.image_covariance, dtype=np.float64)
        rms = np.asarray(sol.image_rms_px, dtype=np.float64)
    tied = np.zeros(n, dtype=bool)
    if cfg.dynamics and int(solved.sum()) >= 3 and len(oi):
        cams, cov, rms, tied = _tie(cams, cov, rms, solved, metas0, problem, body, cfg, device)
    pred = predicted_ranges(cams, body.shape, device=device)
    out = []
    for i, m in enumerate(metas0):
        c = cams[i]
        ci = cov[i] if solved[i] else np.full((6, 6), np.nan)
        sp = float(np.sqrt(np.trace(ci[:3, :3]))) if solved[i] else None
        out.append(
            {
                "name": m.name,
                "time_s": float(m.time_s),
                "solved": bool(solved[i]),
                "flags": [] if solved[i] else [FLAG_ILL_CONDITIONED_NAME if ill[i] else FLAG_FEW_LANDMARKS],
                "position_m": [float(v) for v in c.position],
                "axes": [[float(v) for v in row] for row in c.axes],
                "covariance": ci.tolist() if solved[i] else None,
                "sigma_position_m": sp,
                "n_landmarks": int(n_lm[i]),
                "n_observations": int(n_obs[i]),
                "residual_rms_px": float(rms[i]) if solved[i] else None,
                "tied": bool(tied[i]),
                "lidar_range_m": m.lidar_range_m,
                "lidar_sigma_m": m.lidar_sigma_m,
                "predicted_range_m": float(pred[i]) if solved[i] and np.isfinite(pred[i]) else None,
            }
        )
    return out


def _tie(cams, cov, rms, solved, metas, problem, body, cfg, device):
    """The dynamics tie (see :class:`NavSettings`): the arc through the solved positions becomes each
    solved image's position prior, and the images are solved again from the same observations."""
    from spcwarp.navigation.fit import fit_trajectory, unit_field

    idx = np.flatnonzero(solved)
    idx = idx[np.argsort([metas[i].time_s for i in idx], kind="stable")]
    times = np.array([metas[i].time_s for i in idx], dtype=np.float64)
    if np.any(np.diff(times) <= 0):
        raise SpcwarpError("--dynamics: the solved images need distinct times")
    field = unit_field(body.shape, q=cfg.icq_q, device=None)
    fit = fit_trajectory(
        times,
        np.array([cams[i].position for i in idx]),
        np.array([cov[i][:3, :3] for i in idx]),
        field,
        body.rotation,
    )
    arc = np.asarray(fit["positions_m"], dtype=np.float64)
    arc_cov = np.asarray(fit["position_covariance_m2"], dtype=np.float64)
    priors = list(problem.prior_cameras)
    sig_p = np.array(problem.sigma_position_m, dtype=np.float64).reshape(-1).copy()
    for k, i in enumerate(idx):
        priors[i] = dataclasses.replace(cams[i], position=arc[k])
        sig_p[i] = math.sqrt(max(float(np.trace(arc_cov[k])) / 3.0, 1e-12))
    tied_problem = dataclasses.replace(
        problem,
        cameras=[priors[i] if solved[i] else cams[i] for i in range(len(cams))],
        prior_cameras=priors,
        sigma_position_m=sig_p,
    )
    sol = solve_geometry(tied_problem, settings=cfg.solve, device=device)
    out = [sol.cameras[i] if solved[i] else cams[i] for i in range(len(cams))]
    tied = np.zeros(len(cams), dtype=bool)
    tied[idx] = True
    return out, np.asarray(sol.image_covariance, dtype=np.float64), np.asarray(sol.image_rms_px), tied
