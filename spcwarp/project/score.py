"""Scores of an SPC geometry solution against synthetic truth (docs/method.md section 6, "Scores").

Images alone cannot fix a common rotation, translation and scale of the whole solution (the gauge:
docs/method.md section 6); the priors pin it only to the mean of the nominal errors. Every score is
therefore taken after the best-fit similarity transform ``Y = s R X + t`` that carries the estimated
landmarks onto their true positions (:func:`similarity_transform`, reported with the scores), and
the same transform is applied to the estimated cameras and maps.

The true position of a landmark is the true surface point its measured image locations
(registration) depict under the TRUE cameras: the least-squares intersection of the true-camera rays
through them, carried along the mean line of sight onto the true body (:func:`true_landmark_points`),
or, for a landmark seen once or along nearly parallel rays, the first hit of those rays on the true
body, averaged. This uses the estimated geometry nowhere, so a wrong camera cannot hide a wrong
landmark.

``camera_error_px`` is the measure the pointing/position trade-off cannot fool: per image, the RMS
over true surface points seen by the image of the distance between their projection with the true
camera and with the estimated (similarity-transformed) camera; then the RMS over images.

This module reads the truth only through its arguments; :mod:`spcwarp.project.spc` passes what
:func:`spcwarp.io.images.read_true_geometry` returns. No estimator calls it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import TriangleMesh
from spcwarp.geometry.overlap import landmark_points


def similarity_transform(
    source: np.ndarray, target: np.ndarray, *, weights: np.ndarray | None = None
) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity ``target ~ s R source + t`` (Umeyama 1991), float64.

    Parameters
    ----------
    source, target : (n, 3) float, metres; n >= 3 points, not all on one line
    weights : (n,) float, optional, keyword-only

    Returns
    -------
    s : float, scale (1 = none)
    R : (3, 3) float64, proper rotation
    t : (3,) float64, metres

    Raises
    ------
    SpcwarpError
        Fewer than 3 points or a degenerate (collinear) set.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.project.score import similarity_transform
    >>> x = np.random.default_rng(0).normal(size=(10, 3))
    >>> c, s_ = np.cos(0.1), np.sin(0.1)
    >>> r = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    >>> s, R, t = similarity_transform(x, 2.0 * x @ r.T + [1.0, 2.0, 3.0])
    >>> round(s, 9), bool(np.allclose(R, r)), np.round(t, 9).tolist()
    (2.0, True, [1.0, 2.0, 3.0])
    """
    x = np.asarray(source, dtype=np.float64).reshape(-1, 3)
    y = np.asarray(target, dtype=np.float64).reshape(-1, 3)
    if len(x) != len(y) or len(x) < 3:
        raise SpcwarpError(f"a similarity transform needs >= 3 point pairs, got {len(x)} and {len(y)}")
    w = np.ones(len(x)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    w = w / w.sum()
    mx, my = w @ x, w @ y
    dx, dy = x - mx, y - my
    cov = (dy * w[:, None]).T @ dx
    u, d, vt = np.linalg.svd(cov)
    var = float(w @ (dx * dx).sum(axis=1))
    if var <= 0 or d[1] <= 1e-12 * max(d[0], 1e-300):
        raise SpcwarpError("similarity transform: the points are collinear or coincide")
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    rot = u @ sign @ vt
    s = float(np.trace(np.diag(d) @ sign) / var)
    t = my - s * rot @ mx
    return s, rot, t


def transform_camera(camera: Camera, s: float, rot: np.ndarray, t: np.ndarray) -> Camera:
    """The camera carried by the similarity ``Y = s R X + t`` (the image it takes is unchanged).

    Parameters
    ----------
    camera : Camera
    s, rot, t : the transform of :func:`similarity_transform`

    Returns
    -------
    Camera at ``s R W + t`` with axes ``A R^T``

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.project.score import transform_camera
    >>> cam = Camera.look_at([0, 0, 100.0], [0, 0, 0], focal_length=0.1, pixel_pitch=1e-5, width=64, height=64)
    >>> moved = transform_camera(cam, 2.0, np.eye(3), np.array([1.0, 0.0, 0.0]))
    >>> np.round(moved.project([[1.0, 0.0, 0.0]]) - cam.project([[0.0, 0.0, 0.0]]), 9)[0, :2].tolist()
    [0.0, 0.0]
    """
    rot = np.asarray(rot, dtype=np.float64)
    return replace(
        camera, position=s * rot @ camera.position + np.asarray(t, dtype=np.float64), axes=camera.axes @ rot.T
    )


SNAP_BACK = 0.1
"""Fraction of the median camera distance in front of a landmark's ray intersection from which
:func:`true_landmark_points` casts its mean line of sight onto the true body."""

TRIANGULATION_COND = 1e6
"""Largest condition number of a landmark's ray normal matrix for :func:`true_landmark_points` to
intersect its rays (1e6: two rays at least about 2e-3 rad apart); above it, the mean of the surface hits."""


def true_landmark_points(
    obs_image: np.ndarray,
    obs_landmark: np.ndarray,
    obs_pixel: np.ndarray,
    true_cameras: Sequence[Camera],
    truth: TriangleMesh,
    n_landmarks: int,
    *,
    device: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """True surface point of every landmark from the true-camera rays through its measured image locations.

    The rays' least-squares intersection X (float64; two or more rays whose normal matrix
    ``sum (I - d d^T)`` has a condition number below :data:`TRIANGULATION_COND`) is where the true
    cameras put the measured feature; the landmark, a map's centre surface point, is then the first
    hit on the true body of the mean line of sight through X, cast from
    :data:`SNAP_BACK` x the median camera distance in front of X (within twice that; else X itself).
    A landmark seen once, or along nearly parallel rays, takes the mean of its rays' first hits.
    Intersecting first keeps one ray that passes a boulder's edge (and hits metres behind it) from
    moving the point: on a rubble pile the hits of a landmark's rays lay up to 3.9 m apart. Snapping
    to the surface keeps the score of a landmark network that sits below or above the true surface:
    there the measurements themselves intersect off the surface (0.13 m below it in the median on
    that rubble pile), which the intersection alone would not count.

    Parameters
    ----------
    obs_image, obs_landmark : (n_obs,) int
    obs_pixel : (n_obs, 2) float, measured (sample, line), pixels
    true_cameras : the true camera of every image
    truth : TriangleMesh of the true body
    n_landmarks : int
    device : Warp device, keyword-only

    Returns
    -------
    points : (n_landmarks, 3) float64, metres (0 where no ray)
    found : (n_landmarks,) bool, the landmark has a point

    Examples
    --------
    Two views of a point on a plane, one measured a pixel off: the point stays on the plane, a few
    centimetres from the truth; the first view alone gives its own hit.

    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.project.score import true_landmark_points
    >>> plane = TriangleMesh([[-50, -50, 0], [50, -50, 0], [50, 50, 0], [-50, 50, 0]], [[0, 1, 2], [0, 2, 3]])
    >>> cams = [Camera.look_at([x, 0, 100.0], [0, 0, 0], focal_length=0.1, pixel_pitch=1e-4, width=64, height=64)
    ...         for x in (-30.0, 30.0)]
    >>> pix = np.concatenate([c.project([[3.0, -2.0, 0.0]])[:, :2] for c in cams]) + [[1.0, 0.0], [0.0, 0.0]]
    >>> pts, found = true_landmark_points([0, 1], [0, 0], pix, cams, plane, 1, device="cpu")
    >>> bool(abs(pts[0, 2]) < 1e-4), bool(np.linalg.norm(pts[0] - [3.0, -2.0, 0.0]) < 0.1), found.tolist()
    (True, True, [True])
    """
    obs_image = np.asarray(obs_image, dtype=np.int64).reshape(-1)
    obs_landmark = np.asarray(obs_landmark, dtype=np.int64).reshape(-1)
    obs_pixel = np.asarray(obs_pixel, dtype=np.float64).reshape(-1, 2)
    sums = np.zeros((n_landmarks, 3))
    counts = np.zeros(n_landmarks)
    points = np.zeros((n_landmarks, 3))
    if not len(obs_image):
        return points, counts > 0
    starts = np.stack([true_cameras[i].position for i in obs_image])
    dirs = np.concatenate([true_cameras[i].rays(p[None]) for i, p in zip(obs_image, obs_pixel, strict=True)])
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    bvh = truth.bvh(device, origin=truth.bounding_center())
    t = bvh.ray_distances(starts, dirs)
    hit = np.isfinite(t)
    pts = starts + t[:, None] * dirs
    np.add.at(sums, obs_landmark[hit], pts[hit])
    np.add.at(counts, obs_landmark[hit], 1.0)
    found = counts > 0
    points[found] = sums[found] / counts[found, None]
    # least-squares intersection: sum (I - d d^T) X = sum (I - d d^T) C over each landmark's rays
    proj = np.eye(3)[None] - dirs[:, :, None] * dirs[:, None, :]
    normal = np.zeros((n_landmarks, 3, 3))
    rhs = np.zeros((n_landmarks, 3))
    mean_dir = np.zeros((n_landmarks, 3))
    np.add.at(normal, obs_landmark, proj)
    np.add.at(rhs, obs_landmark, np.einsum("nij,nj->ni", proj, starts))
    np.add.at(mean_dir, obs_landmark, dirs)
    rays = np.bincount(obs_landmark, minlength=n_landmarks)
    cross = [k for k in np.flatnonzero(rays >= 2) if np.linalg.cond(normal[k]) < TRIANGULATION_COND]
    if not cross:
        return points, found
    cross = np.asarray(cross, dtype=np.int64)
    x = np.linalg.solve(normal[cross], rhs[cross][..., None])[..., 0]
    d = mean_dir[cross] / np.linalg.norm(mean_dir[cross], axis=1, keepdims=True)
    x_all = np.zeros((n_landmarks, 3))
    x_all[cross] = x
    # each landmark's camera distances, grouped by landmark (one sort, no per-landmark scan)
    dist = np.linalg.norm(starts - x_all[obs_landmark], axis=1)
    groups = np.split(dist[np.argsort(obs_landmark, kind="stable")], np.cumsum(rays)[:-1])
    back = SNAP_BACK * np.array([np.median(groups[k]) for k in cross])
    t = bvh.ray_distances(x - back[:, None] * d, d, max_distance=float(2.0 * back.max()))
    on = np.isfinite(t) & (t < 2.0 * back)
    points[cross] = np.where(on[:, None], x + (t - back)[:, None] * d, x)
    found[cross] = True
    return points, found


def camera_errors_px(
    cameras: Sequence[Camera], true_cameras: Sequence[Camera], points: Sequence[np.ndarray]
) -> np.ndarray:
    """Per image, RMS image displacement (pixels) of true points between the estimated and true camera.

    Parameters
    ----------
    cameras, true_cameras : one Camera per image (the estimated ones already in the true frame)
    points : per image an (m_i, 3) float array of true surface points it sees, metres

    Returns
    -------
    (n_images,) float64, pixels; NaN where an image has no point (the caller leaves it out)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.project.score import camera_errors_px
    >>> cam = Camera.look_at([0, 0, 100.0], [0, 0, 0], focal_length=0.1, pixel_pitch=1e-5, width=64, height=64)
    >>> off = Camera.look_at([0.01, 0, 100.0], [0.01, 0, 0], focal_length=0.1, pixel_pitch=1e-5, width=64, height=64)
    >>> np.round(camera_errors_px([off], [cam], [np.zeros((4, 3))]), 6).tolist()  # 1 cm at 1 cm/pixel
    [1.0]
    """
    out = np.full(len(cameras), np.nan)
    for i, (cam, true) in enumerate(zip(cameras, true_cameras, strict=True)):
        p = np.asarray(points[i], dtype=np.float64).reshape(-1, 3)
        if len(p) == 0:
            continue
        d = cam.project(p)[:, :2] - true.project(p)[:, :2]
        ok = np.all(np.isfinite(d), axis=1)
        if ok.any():
            out[i] = float(np.sqrt(np.mean(np.sum(d[ok] ** 2, axis=1))))
    return out


def rotation_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (radians) of the rotation between two sets of camera axes (rows), ``A B^T``."""
    m = np.asarray(a, dtype=np.float64) @ np.asarray(b, dtype=np.float64).T
    return float(math.acos(max(-1.0, min(1.0, 0.5 * (np.trace(m) - 1.0)))))


def transform_lmap(lmap: LMap, s: float, rot: np.ndarray, t: np.ndarray) -> LMap:
    """The L-map carried by the similarity ``Y = s R X + t`` (centre, axes, scale and heights)."""
    rot = np.asarray(rot, dtype=np.float64)
    return lmap.replace(
        center=s * rot @ lmap.center + t,
        axes=lmap.axes @ rot.T,
        scale=lmap.scale * s,
        heights=lmap.heights * s,
        sigma_h=lmap.sigma_h * s,
        slopes=lmap.slopes,
    )


def lmap_height_errors(
    lmaps: Sequence[LMap], truth: TriangleMesh, *, device: str | None = None, margin: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Height RMS (GSD) of every map against the true body, with EVERY pixel counted.

    Unsolved pixels keep whatever heights the map has (its starting heights) and are scored too;
    the error is taken after removing its least-squares plane (the map's position and tilt belong to
    the landmark solution, scored separately), as :func:`spcwarp.lmap.truth.score_arrays` does.

    Parameters
    ----------
    lmaps : maps, already in the true frame
    truth : TriangleMesh of the true body
    device : Warp device, keyword-only
    margin : int, border pixels left out

    Returns
    -------
    rms_gsd : (M,) float64, map pixels (NaN where the truth is not under the map)
    solved_fraction : (M,) float64, fraction of the scored pixels that the map solved
    """
    from spcwarp.lmap.grid import shape_bvh
    from spcwarp.lmap.truth import score_arrays, truth_for_lmap

    rms = np.full(len(lmaps), np.nan)
    solved = np.full(len(lmaps), np.nan)
    if not len(lmaps):
        return rms, solved
    # one truth BVH per cell of BVH_CELL_GSD map pixels (float32 relative to the cell's mean centre,
    # so at most 1e-3 of a pixel off), instead of one per map: each BVH is a copy of the whole truth
    # mesh, and a TriangleMesh keeps every BVH it made (16 maps on a 460k-triangle terrain: 0.6 GB)
    cell = BVH_CELL_GSD * float(np.median([lm.scale for lm in lmaps]))
    cells: dict[tuple, list[int]] = {}
    for k, lm in enumerate(lmaps):
        cells.setdefault(tuple(np.floor(np.asarray(lm.center) / cell).astype(np.int64).tolist()), []).append(
            k
        )
    bvh_of = {}
    for ks in cells.values():
        origin = np.mean([lmaps[k].center for k in ks], axis=0)
        b = shape_bvh(truth, origin=origin, device=device)
        bvh_of.update({k: b for k in ks})
    for k, lm in enumerate(lmaps):
        tr = truth_for_lmap(lm, bvh_of[k], device=device)
        every = np.ones_like(lm.valid)
        out = score_arrays(
            lm.heights, lm.albedo, every, tr.heights, tr.albedo, tr.hit, lm.scale, margin=margin
        )
        rms[k] = out[1]
        if tr.hit.any():
            solved[k] = float(lm.valid[tr.hit].mean())
    return rms, solved


def measured_snr(image: np.ndarray, meta: Any) -> float | None:
    """Median signal-to-noise ratio of the lit pixels of an image under its sensor's noise model.

    Signal is ``DN - background`` and the noise sigma is the sensor's (shot + read) at that DN; lit
    pixels are those more than 5 read-noise sigmas above the background. None for a noise-free render.

    Parameters
    ----------
    image : (H, W) DN
    meta : ImageMeta (its ``sensor`` and ``extra["render"]["noise"]``)

    Returns
    -------
    float or None
    """
    render = (meta.extra or {}).get("render", {})
    if render.get("noise") is False:
        return None
    sensor = meta.sensor
    dn = np.asarray(image, dtype=np.float64)
    signal = dn - sensor.background
    floor = 5.0 * max(sensor.read_noise, 1e-9)
    lit = signal > floor
    if not lit.any():
        return None
    sigma = np.asarray(sensor.sigma(dn[lit]), dtype=np.float64)
    ok = sigma > 0
    if not ok.any():
        return None
    return float(np.median(signal[lit][ok] / sigma[ok]))


def _rms(v: np.ndarray) -> float | None:
    v = np.asarray(v, dtype=np.float64)
    v = v[np.isfinite(v)]
    return None if len(v) == 0 else float(np.sqrt(np.mean(v**2)))


def _median(v: np.ndarray) -> float | None:
    v = np.asarray(v, dtype=np.float64)
    v = v[np.isfinite(v)]
    return None if len(v) == 0 else float(np.median(v))


def similarity_weights(landmark_covariance: np.ndarray | None, n_landmarks: int) -> np.ndarray:
    """Weights of the landmarks in the scoring similarity: ``1 / trace(C)``, normalised to mean 1.

    The similarity that takes the gauge out of a solution is a weighted fit (a weighted Helmert
    transformation): a landmark that few images constrain (formal sigma metres, where the others have
    centimetres) would otherwise turn the whole network and carry its own error into every camera
    and landmark score. Landmarks without a finite positive covariance get the median weight; with no
    covariance at all every weight is 1.

    Parameters
    ----------
    landmark_covariance : (n, 3, 3) float64, m^2, or None
    n_landmarks : int

    Returns
    -------
    (n,) float64

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.project.score import similarity_weights
    >>> cov = np.stack([np.eye(3) * 0.01, np.eye(3) * 0.01, np.eye(3) * 1.0])
    >>> np.round(similarity_weights(cov, 3), 3).tolist()
    [1.493, 1.493, 0.015]
    """
    if landmark_covariance is None or not n_landmarks:
        return np.ones(n_landmarks)
    cov = np.asarray(landmark_covariance, dtype=np.float64).reshape(n_landmarks, 3, 3)
    tr = np.trace(cov, axis1=1, axis2=2)
    ok = np.isfinite(tr) & (tr > 0)
    if not ok.any():
        return np.ones(n_landmarks)
    w = np.empty(n_landmarks)
    w[ok] = 1.0 / tr[ok]
    w[~ok] = np.median(w[ok])
    return w / w.mean()


MIN_OBSERVED_LANDMARKS = 3
"""An image counts for ``camera_error_observed_px`` when at least this many landmarks were used in it."""

BVH_CELL_GSD = 1e4
"""Maps within one cell of this many map pixels share one truth BVH in :func:`lmap_height_errors`."""

MIN_SCORED_OBSERVATIONS = 3
"""A map counts for ``lmap_height_rms_gsd`` when at least this many observations of its landmark were
used (the loop's solve estimates such landmarks; a map no image registered is not a product of it)."""

ROBUST_K = 3.0
"""Huber threshold of :func:`robust_similarity`, in robust standard deviations (1.4826 x MAD)."""

TUKEY_C = 4.685
"""Tukey biweight constant of the second phase of :func:`robust_similarity`, in robust standard
deviations: points beyond it get weight 0 (4.685: 95 % efficiency for Gaussian residuals)."""


def robust_similarity(
    source: np.ndarray, target: np.ndarray, *, weights: np.ndarray | None = None, iterations: int = 10
) -> tuple[float, np.ndarray, np.ndarray]:
    """:func:`similarity_transform` with Huber weights on the point residuals (IRLS), float64.

    The gauge of a solution is a property of the whole network: one landmark that went metres off
    (a bad registration on a map seen by few images) must show in the landmark score, not turn the
    network and with it every camera. Each iteration refits with the given weights times Huber
    weights ``min(1, k sigma / r)`` of the residual distances ``r``, with ``sigma`` = 1.4826 x their
    median absolute value and ``k`` = :data:`ROBUST_K`; from that start, Tukey biweights
    ``(1 - (r / (c sigma))^2)^2`` (0 beyond ``c sigma``, ``c`` = :data:`TUKEY_C`) take the remaining
    pull of a far outlier away (a Huber weight bounds it at ``k sigma`` per point, which on a terrain
    patch of 9 landmarks with one 5 m off still tilted the gauge enough to move every camera score
    by 0.5 px). With no outliers the result is close to the plain weighted fit.

    Parameters
    ----------
    source, target : (n, 3) float, metres; n >= 3 points, not all on one line
    weights : (n,) float, optional, keyword-only
    iterations : int, keyword-only; default 10

    Returns
    -------
    s : float; R : (3, 3) float64; t : (3,) float64, metres

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.project.score import robust_similarity, similarity_transform
    >>> rng = np.random.default_rng(0)
    >>> x = rng.uniform(-50, 50, (12, 3))
    >>> y = x + rng.normal(0, 0.01, x.shape)
    >>> y[0] += [0.0, 0.0, 30.0]  # one landmark far off
    >>> s, R, t = robust_similarity(x, y)
    >>> bool(abs(s - 1) < 1e-3 and np.abs(t).max() < 0.05)
    True
    >>> s2, R2, t2 = similarity_transform(x, y)
    >>> bool(np.abs(t2).max() > 0.5)
    True
    """
    source = np.asarray(source, dtype=np.float64).reshape(-1, 3)
    target = np.asarray(target, dtype=np.float64).reshape(-1, 3)
    base = np.ones(len(source)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    w = base.copy()
    s, rot, t = similarity_transform(source, target, weights=w)
    for _ in range(int(iterations)):
        r = np.linalg.norm(source @ rot.T * s + t - target, axis=1)
        sigma = 1.4826 * float(np.median(r))
        if not sigma > 0:
            break
        huber = np.minimum(1.0, ROBUST_K * sigma / np.maximum(r, 1e-300))
        w_new = base * huber
        if np.allclose(w_new, w, rtol=1e-6, atol=0.0):
            break
        w = w_new
        s, rot, t = similarity_transform(source, target, weights=w)
    for _ in range(int(iterations)):
        r = np.linalg.norm(source @ rot.T * s + t - target, axis=1)
        sigma = 1.4826 * float(np.median(r))
        if not sigma > 0:
            break
        u = r / (TUKEY_C * sigma)
        w_new = base * np.where(u < 1.0, (1.0 - u**2) ** 2, 0.0)
        if np.count_nonzero(w_new) < 3 or np.allclose(w_new, w, rtol=1e-6, atol=0.0):
            break
        try:
            fit = similarity_transform(source, target, weights=w_new)
        except SpcwarpError:  # the points left are collinear: keep the Huber fit
            break
        w = w_new
        s, rot, t = fit
    return s, rot, t


def score_solution(
    *,
    cameras: Sequence[Camera],
    start_cameras: Sequence[Camera],
    true_cameras: Sequence[Camera],
    landmarks: np.ndarray,
    landmark_covariance: np.ndarray | None,
    lmaps: Sequence[LMap],
    start_lmaps: Sequence[LMap],
    obs_image: np.ndarray,
    obs_landmark: np.ndarray,
    obs_pixel: np.ndarray,
    truth: TriangleMesh,
    image_points: Sequence[np.ndarray] | None = None,
    pole: np.ndarray | None = None,
    true_pole: np.ndarray | None = None,
    snr: Sequence[float | None] = (),
    device: str | None = None,
) -> dict:
    """Every score of a geometry solution against synthetic truth (the keys of ``project score``).

    Every score is taken after the similarity ``Y = s R X + t`` fitted from the estimated to the true
    landmark points (:func:`robust_similarity` with :func:`similarity_weights`; it removes the gauge,
    see docs/method.md section 6); ``formal_over_true`` is the exception (see Returns).

    Parameters
    ----------
    cameras : the estimated camera of every image (body frame of the solution)
    start_cameras : the nominal cameras (the starting point; scored without any transform)
    true_cameras : the true cameras
    landmarks : (n, 3) float64, metres, estimated landmark positions
    landmark_covariance : (n, 3, 3) float64, m^2, formal covariances, or None
    lmaps, start_lmaps : the estimated maps and the maps before the first round (one per landmark)
    obs_image, obs_landmark : (n_obs,) int; obs_pixel : (n_obs, 2) measured (sample, line) of the
        used observations
    truth : TriangleMesh of the true body
    image_points : per image an (m, 3) array of true surface points it sees (e.g. from the truth
        ``point`` layer); default: the true points of the landmarks it observed
    pole, true_pole : (3,) unit spin poles in the inertial frame (closed bodies), or None
    snr : measured SNR per image (:func:`measured_snr`), None entries for noise-free images
    device : Warp device

    Returns
    -------
    dict with ``camera_error_px`` (every image), ``camera_error_observed_px`` and
    ``n_images_observed`` (the images in which at least :data:`MIN_OBSERVED_LANDMARKS` landmarks were
    used; the others keep their nominal cameras), ``start_camera_error_px``, ``pointing_rms_mrad``,
    ``position_rms_m``, ``landmark_rms_m``, ``landmark_rms_gsd``, ``start_landmark_rms_gsd``,
    ``lmap_height_rms_gsd`` (median over the maps whose landmark has at least
    :data:`MIN_SCORED_OBSERVATIONS` used observations, every pixel of each counted; ``n_maps_scored``
    of them; ``lmap_height_rms_gsd_all_maps`` over every map), ``start_height_rms_gsd`` and
    ``lmap_solved_fraction`` (over the same maps),
    ``pole_error_deg``, ``formal_over_true`` (median over landmarks of the formal sigma, the root
    of the trace of its covariance, over the true error, both in the solution's own frame: the
    covariance holds the gauge that the priors fix, so the error keeps it too),
    ``formal_over_true_after_similarity`` (the same ratio to the error after the similarity),
    ``similarity`` (``scale``, ``rotation_deg``, ``rotation`` (the 3 x 3 matrix R),
    ``translation_m``), ``snr`` (median), ``n_images``, ``n_landmarks``, ``n_observations``; a score
    that cannot be computed is None, never NaN.

    References
    ----------
    Gaskell et al. (2008), Eq. 6-11 (the quantities estimated).
    """
    n_lm = len(landmarks)
    landmarks = np.asarray(landmarks, dtype=np.float64).reshape(-1, 3)
    obs_image = np.asarray(obs_image, dtype=np.int64).reshape(-1)
    obs_landmark = np.asarray(obs_landmark, dtype=np.int64).reshape(-1)
    true_pts, found = true_landmark_points(
        obs_image, obs_landmark, obs_pixel, true_cameras, truth, n_lm, device=device
    )
    s, rot, t = 1.0, np.eye(3), np.zeros(3)
    weights = similarity_weights(landmark_covariance, n_lm)
    if found.sum() >= 3:
        try:
            s, rot, t = robust_similarity(landmarks[found], true_pts[found], weights=weights[found])
        except SpcwarpError:
            pass
    moved = landmarks @ rot.T * s + t
    err = np.linalg.norm(moved - true_pts, axis=1)
    err[~found] = np.nan
    scales = np.array([lm.scale for lm in lmaps]) if len(lmaps) else np.ones(n_lm)
    est_cams = [transform_camera(c, s, rot, t) for c in cameras]
    if image_points is None:
        image_points = [true_pts[np.unique(obs_landmark[(obs_image == i)])] for i in range(len(cameras))]
        image_points = [p[np.all(np.isfinite(p), axis=1)] for p in image_points]
    cam_err = camera_errors_px(est_cams, true_cameras, image_points)
    n_lm_per_image = np.array(
        [len(np.unique(obs_landmark[obs_image == i])) for i in range(len(cameras))], dtype=np.int64
    )
    observed = n_lm_per_image >= MIN_OBSERVED_LANDMARKS
    start_err = camera_errors_px(list(start_cameras), true_cameras, image_points)
    pointing = np.array(
        [rotation_angle(c.axes, tc.axes) for c, tc in zip(est_cams, true_cameras, strict=True)]
    )
    position = np.array(
        [np.linalg.norm(c.position - tc.position) for c, tc in zip(est_cams, true_cameras, strict=True)]
    )
    start_lm = landmark_points(start_lmaps)
    start_lm_err = (
        np.linalg.norm(start_lm - true_pts, axis=1) if len(start_lmaps) == n_lm else np.full(n_lm, np.nan)
    )
    start_lm_err[~found] = np.nan
    moved_maps = [transform_lmap(lm, s, rot, t) for lm in lmaps]
    h_rms, solved = lmap_height_errors(moved_maps, truth, device=device)
    h0_rms, _ = lmap_height_errors(list(start_lmaps), truth, device=device)
    n_obs_lm = np.bincount(obs_landmark[(obs_landmark >= 0) & (obs_landmark < n_lm)], minlength=n_lm)
    scored = n_obs_lm[: len(h_rms)] >= MIN_SCORED_OBSERVATIONS
    if len(h0_rms) != len(h_rms):
        h0_rms = np.full(len(h_rms), np.nan)
    formal = formal_sim = None
    if landmark_covariance is not None and n_lm:
        cov = np.asarray(landmark_covariance, dtype=np.float64).reshape(n_lm, 3, 3)
        sig = np.sqrt(np.clip(np.trace(cov, axis1=1, axis2=2), 0.0, None))
        # the formal covariance lives in the solution's own frame (the one the priors fix, gauge
        # included), so it is compared with the error in that frame; the ratio to the error after the
        # similarity (which removes the gauge from the error but not from the sigma) is kept beside it
        err_frame = np.linalg.norm(landmarks - true_pts, axis=1)
        ok = found & np.isfinite(sig) & (err_frame > 0)
        if ok.any():
            formal = float(np.median(sig[ok] / err_frame[ok]))
        ok = found & np.isfinite(sig) & (err > 0)
        if ok.any():
            formal_sim = float(np.median(sig[ok] * s / err[ok]))
    pole_err = None
    if pole is not None and true_pole is not None:
        c = float(np.clip(np.dot(pole, true_pole) / np.linalg.norm(pole) / np.linalg.norm(true_pole), -1, 1))
        pole_err = math.degrees(math.acos(c))
    rot_deg = rotation_angle(rot, np.eye(3))
    snr_v = np.array([v for v in snr if v is not None], dtype=np.float64)
    mean_scale = float(np.mean(scales)) if len(scales) else 1.0
    lm_rms = _rms(err)
    start_lm_rms = _rms(start_lm_err)
    return {
        "camera_error_px": _rms(cam_err),
        "camera_error_observed_px": _rms(cam_err[observed]) if observed.any() else None,
        "n_images_observed": int(observed.sum()),
        "start_camera_error_px": _rms(start_err),
        "pointing_rms_mrad": None if not len(pointing) else 1e3 * _rms(pointing),
        "position_rms_m": _rms(position),
        "landmark_rms_m": lm_rms,
        "landmark_rms_gsd": None if lm_rms is None else lm_rms / mean_scale,
        "start_landmark_rms_gsd": None if start_lm_rms is None else start_lm_rms / mean_scale,
        "lmap_height_rms_gsd": _median(h_rms[scored]),
        "lmap_height_rms_gsd_all_maps": _median(h_rms),
        "n_maps_scored": int(scored.sum()),
        "start_height_rms_gsd": _median(h0_rms[scored]),
        "lmap_solved_fraction": _median(solved[scored]),
        "pole_error_deg": pole_err,
        "formal_over_true": formal,
        "formal_over_true_after_similarity": formal_sim,
        "similarity": {
            "scale": float(s),
            "rotation_deg": math.degrees(rot_deg),
            "rotation": [[float(x) for x in row] for row in np.asarray(rot)],
            "translation_m": [float(v) for v in t],
        },
        "snr": None if not len(snr_v) else float(np.median(snr_v)),
        "n_images": len(cameras),
        "n_landmarks": int(n_lm),
        "n_observations": int(len(obs_image)),
    }
