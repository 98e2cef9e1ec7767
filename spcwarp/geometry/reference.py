"""Float64 numpy references of the geometry solves (docs/method.md section 6, Eq. 6-11).

- :func:`observation_jacobians_reference`: the linearisation of the observations that
  :func:`spcwarp.geometry.solve.observation_jacobians` computes with a Warp kernel, here from
  :meth:`spcwarp.core.camera.Camera.project` and :meth:`~spcwarp.core.camera.Camera.jacobians`;
- :func:`pair_geometry_reference`, :func:`first_offset_reference`, :func:`finish_reference`: the per-pair
  host formulas of registration that :mod:`spcwarp.geometry.register` runs vectorised;
- :func:`dense_solve_reference`: the Gauss-Newton step of a
  :class:`~spcwarp.geometry.solve.NormalSystem` from the full dense normal matrix (no Schur
  complement), built from the per-observation Jacobians rather than the accumulated blocks.

The production code never calls these; tests check the kernels and the Schur solve against them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from spcwarp.core.camera import Camera
from spcwarp.core.lmaptype import LMap
from spcwarp.geometry.register import (
    BILINEAR_NOISE_FACTOR,
    FLAG_BAD_PEAK,
    FLAG_FEW_VALID,
    FLAG_LIMB,
    FLAG_LOW_CORRELATION,
    FLAG_NOT_VISIBLE,
    FLAG_OFF_IMAGE,
    FLAG_TERMINATOR,
    REJECT_FLAGS,
    Registration,
    RegistrationSettings,
    _bilinear,
    _Geometry,
    _peak_flags,
    _plane_slopes,
)
from spcwarp.geometry.solve import NormalStep, NormalSystem, ObservationJacobians
from spcwarp.lmap.extract import ImageStack


def observation_jacobians_reference(
    cameras: Sequence[Camera],
    landmarks: np.ndarray,
    obs_image: np.ndarray,
    obs_landmark: np.ndarray,
    obs_pixel: np.ndarray,
    *,
    frames: np.ndarray | None = None,
    omegas: np.ndarray | None = None,
) -> ObservationJacobians:
    """Float64 numpy reference of :func:`spcwarp.geometry.solve.observation_jacobians`.

    Parameters
    ----------
    cameras : sequence of n_img Camera, body frame
    landmarks : (n_lm, 3) float, metres, body frame
    obs_image, obs_landmark : (n_obs,) int
    obs_pixel : (n_obs, 2) float, measured (sample, line), pixels
    frames : (n_img, 3, 3) float, keyword-only; correction frame to body frame (default identity)
    omegas : (n_img, 4, 3) float, keyword-only; rotation partials (default zero)

    Returns
    -------
    ObservationJacobians
        With a K-matrix or distortion the chain of docs/camera.md is included (through
        ``Camera.project`` and ``Camera.jacobians``); ``valid`` is False behind the camera and
        where ``Camera.project`` is NaN (beyond a fold of the model).

    References
    ----------
    Gaskell et al. (2008), Eq. 1 and Eq. 6-11.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.geometry.reference import observation_jacobians_reference
    >>> cam = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                      pixel_pitch=1e-5, width=100, height=100)
    >>> jac = observation_jacobians_reference([cam], np.zeros((1, 3)), [0], [0], [[51.0, 50.0]])
    >>> jac.residual.tolist(), np.round(jac.image[0, :, :3] @ cam.axes[0], 6).tolist()
    ([[1.0, 0.0]], [-10.0, 0.0])
    """
    cams = list(cameras)
    n_img = len(cams)
    lm = np.asarray(landmarks, dtype=np.float64).reshape(-1, 3)
    oi = np.asarray(obs_image, dtype=np.int64).reshape(-1)
    ol = np.asarray(obs_landmark, dtype=np.int64).reshape(-1)
    px = np.asarray(obs_pixel, dtype=np.float64).reshape(-1, 2)
    frames = np.broadcast_to(np.eye(3), (n_img, 3, 3)) if frames is None else np.asarray(frames, np.float64)
    omegas = np.zeros((n_img, 4, 3)) if omegas is None else np.asarray(omegas, np.float64)
    n = len(oi)
    residual = np.zeros((n, 2))
    j_image = np.zeros((n, 2, 6))
    j_landmark = np.zeros((n, 2, 3))
    j_rotation = np.zeros((n, 2, 4))
    valid = np.zeros(n, dtype=bool)
    for i, cam in enumerate(cams):
        sel = np.flatnonzero(oi == i)
        if not len(sel):
            continue
        pts = lm[ol[sel]]
        proj = cam.project(pts)
        ok = (proj[:, 2] > 0) & np.isfinite(proj[:, 0])  # behind the camera, or beyond a fold of its model
        sel, pts, proj = sel[ok], pts[ok], proj[ok]
        if not len(sel):
            continue
        d_point, d_position, d_attitude = cam.jacobians(pts)
        valid[sel] = True
        residual[sel] = px[sel] - proj[:, :2]
        j_image[sel, :, :3] = d_position @ frames[i]
        j_image[sel, :, 3:] = d_attitude @ frames[i]
        j_landmark[sel] = d_point
        for k in range(4):
            j_rotation[sel, :, k] = np.einsum("nij,nj->ni", d_point, np.cross(omegas[i, k], pts))
    return ObservationJacobians(residual, j_image, j_landmark, j_rotation, valid)


def dense_solve_reference(system: NormalSystem, *, covariance: bool = False) -> NormalStep:
    """The Gauss-Newton step of ``system`` from the full dense normal equations (no Schur).

    ``N = sum_obs J^T M J + E^T E``, ``b = sum_obs J^T M r + E^T e`` over the parameter vector
    ``[images | rotation | landmarks]``, with ``J`` the observation's 2 x 13 Jacobian scattered into
    its image, rotation and landmark columns; ``step = N^-1 b`` (``numpy.linalg.solve``).

    Parameters
    ----------
    system : NormalSystem
    covariance : bool, keyword-only
        Also return the reduced (image and rotation) block of ``N^-1`` and its landmark 3 x 3
        diagonal blocks.

    Returns
    -------
    NormalStep

    References
    ----------
    Gaskell et al. (2008), Eq. 9-11.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.geometry.reference import dense_solve_reference
    >>> from spcwarp.geometry.solve import GeometryProblem, normal_system, solve_normal_system
    >>> cams = [Camera.look_at([x, 0.0, 5000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
    ...                        width=1024, height=1024) for x in (-500.0, 500.0)]
    >>> X = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 10.0], [-80.0, 60.0, -5.0]])
    >>> oi, ol = np.repeat([0, 1], 3), np.tile([0, 1, 2], 2)
    >>> px = np.concatenate([c.project(X)[:, :2] for c in cams])
    >>> p = GeometryProblem(cams, [0.0, 0.0], 1.0, 1e-4, X, np.inf, oi, ol, px + 0.1, np.eye(2))
    >>> ns = normal_system(p, device="cpu")
    >>> a, b = dense_solve_reference(ns).step, solve_normal_system(ns).step
    >>> bool(np.allclose(a, b, rtol=1e-9, atol=1e-12))
    True
    """
    n_s, nr = system.n_images_solved, system.n_rotation
    r = system.n_reduced
    n = system.n_parameters
    cols = np.full((len(system.obs_image), 13), -1, dtype=np.int64)
    s, q = system.obs_image_slot, system.obs_landmark_slot
    has_s, has_q = s >= 0, q >= 0
    cols[has_s, :6] = 6 * s[has_s, None] + np.arange(6)
    cols[has_q, 6:9] = r + 3 * q[has_q, None] + np.arange(3)
    if nr:
        cols[:, 9:13] = 6 * n_s + np.arange(4)
    jac = np.concatenate([system.j_image, system.j_landmark, system.j_rotation], axis=2)  # (n_obs, 2, 13)
    h = np.einsum("nra,nrs,nsb->nab", jac, system.weight, jac)
    g = np.einsum("nra,nrs,ns->na", jac, system.weight, system.residual)
    big = np.zeros((n + 1, n + 1))  # the last row/column collects the unused columns
    rhs = np.zeros(n + 1)
    c = np.where(cols >= 0, cols, n)
    np.add.at(big, (c[:, :, None], c[:, None, :]), h)
    np.add.at(rhs, c, g)
    e = system.extra_jacobian.toarray()
    big = big[:n, :n] + e.T @ e
    rhs = rhs[:n] + e.T @ system.extra_residual
    step = np.linalg.solve(big, rhs)
    if not covariance:
        return NormalStep(step, None, None)
    inv = np.linalg.inv(big)
    m_s = system.n_landmarks_solved
    lm = inv[r:, r:].reshape(m_s, 3, m_s, 3)[np.arange(m_s), :, np.arange(m_s), :]
    return NormalStep(step, inv[:r, :r], lm)


def pair_geometry_reference(lmaps: list[LMap], stack: ImageStack, pairs: np.ndarray) -> _Geometry:
    """The per-pair host geometry of registration (a Python loop over the pairs): the reference of
    ``spcwarp.geometry.register._geometry``, which must give the same float64 numbers bit for bit.

    Parameters
    ----------
    lmaps : M LMap
    stack : ImageStack (its ``metas``)
    pairs : (n, 2) int64, (map index, image index)

    Returns
    -------
    the private ``_Geometry`` record of :mod:`spcwarp.geometry.register`

    References
    ----------
    Gaskell et al. (2008), Eq. 1 and Eq. 6-7.
    """
    n = pairs.shape[0]
    g = _Geometry(
        np.zeros((n, 3)), np.zeros((n, 2)), np.zeros(n, bool), np.zeros(n, bool), np.zeros(n), np.zeros(n),
        np.tile(np.eye(2), (n, 1, 1)), np.zeros((n, 2)), {m: _plane_slopes(lmaps[m]) for m in set(pairs[:, 0].tolist())},
    )  # fmt: skip
    for i in range(n):
        m, k = int(pairs[i, 0]), int(pairs[i, 1])
        lm, meta = lmaps[m], stack.metas[k]
        cam = meta.camera
        q, s = lm.half_size, lm.scale
        x = lm.center + float(lm.heights[q, q]) * lm.u3
        g.point[i] = x
        to_cam = cam.position - x
        cos_e = float(lm.u3 @ to_cam) / max(float(np.linalg.norm(to_cam)), 1e-300)
        sun = np.asarray(meta.sun_direction, np.float64)
        sun = sun / np.linalg.norm(sun)
        g.emission[i] = math.degrees(math.acos(min(1.0, max(-1.0, cos_e))))
        g.incidence[i] = math.degrees(math.acos(min(1.0, max(-1.0, float(sun @ lm.u3)))))
        pr = cam.project(x[None])[0]
        front = bool(pr[2] > 0 and np.all(np.isfinite(pr[:2])))
        g.visible[i] = front and cos_e > 0
        if front:
            g.predicted[i] = pr[:2]
            g.in_frame[i] = bool(0 <= pr[0] < cam.width and 0 <= pr[1] < cam.height)
            jp = cam.jacobians(x[None])[0][0]  # (2, 3) pixels per metre
            t = g.plane[m]
            j = np.stack([jp @ (s * (lm.u1 + t[0] * lm.u3)), jp @ (s * (lm.u2 + t[1] * lm.u3))], axis=1)
            if np.all(np.isfinite(j)):
                g.jac[i] = j
                g.limb_dir[i] = jp @ lm.u3
    return g


def first_offset_reference(
    lmaps: list[LMap],
    stack: ImageStack,
    pairs: np.ndarray,
    geo: _Geometry,
    i: int,
    shift: np.ndarray,
    surface: str,
    r: int,
) -> np.ndarray:
    """Image-plane offset (pixels) of pair ``i``'s first-pass location, ``project(G(d)) - project(X)``
    (zeros if undefined), pair by pair: the reference of ``spcwarp.geometry.register._first_offsets``.

    Parameters
    ----------
    lmaps, stack, pairs, geo : as in registration
    i : int, the pair
    shift : (2,) float, map pixels
    surface : ``"plane"`` or ``"grid"``
    r : int, search radius, map pixels

    Returns
    -------
    (2,) float64, pixels
    """
    if not geo.visible[i]:
        return np.zeros(2)
    m, k = int(pairs[i, 0]), int(pairs[i, 1])
    lm = lmaps[m]
    q, s = lm.half_size, lm.scale
    a, b = float(shift[0]), float(shift[1])
    x = geo.point[i]
    if surface == "grid":
        dh = _bilinear(np.pad(lm.heights, r, mode="edge"), q + r + a, q + r + b) - float(lm.heights[q, q])
    else:
        t = geo.plane[m]
        dh = s * (t[0] * a + t[1] * b)
    pg = stack.metas[k].camera.project((x + s * a * lm.u1 + s * b * lm.u2 + dh * lm.u3)[None])[0]
    if not (pg[2] > 0 and np.all(np.isfinite(pg[:2]))):
        return np.zeros(2)
    return pg[:2] - geo.predicted[i]


def finish_reference(
    lmaps: list[LMap],
    stack: ImageStack,
    pairs: np.ndarray,
    geo: _Geometry,
    res: dict[str, np.ndarray],
    cfg: RegistrationSettings,
) -> Registration:
    """Host float64 measured locations, flags, covariances and information, pair by pair: the reference
    of ``spcwarp.geometry.register._finish`` (same numbers bit for bit).

    Parameters
    ----------
    lmaps, stack, pairs, geo : as in registration
    res : dict of per-pair device results
    cfg : RegistrationSettings

    Returns
    -------
    Registration
    """
    npairs = pairs.shape[0]
    flags = _peak_flags(res["flags"])
    flags |= np.where(geo.visible, 0, FLAG_NOT_VISIBLE)
    pixel = geo.predicted + res["offset"]
    for i in range(npairs):
        cam = stack.metas[int(pairs[i, 1])].camera
        if not (geo.in_frame[i] and 0 <= pixel[i, 0] < cam.width and 0 <= pixel[i, 1] < cam.height):
            flags[i] |= FLAG_OFF_IMAGE
    pixel = np.where(geo.visible[:, None], pixel, geo.predicted)
    rho, count = res["peak"], res["count"]
    flags |= np.where((count < res["min_count"]) | (rho <= -1.0), FLAG_FEW_VALID, 0)
    flags |= np.where(rho < cfg.min_correlation, FLAG_LOW_CORRELATION, 0)
    flags |= np.where(res["step"] > 0.25, FLAG_BAD_PEAK, 0)
    term = (res["map_valid"] > 0) & (res["terminator"] >= cfg.terminator_fraction * res["map_valid"])
    flags |= np.where(term, FLAG_TERMINATOR, 0)
    limb = (geo.emission >= cfg.limb_emission_deg) | (res["sky"] >= cfg.limb_sky_rays)
    flags |= np.where(limb, FLAG_LIMB, 0)

    # covariance: (1 - rho^2) / (N_eff rho) (-H)^-1 in map pixels, mapped by J, floored
    cov = np.tile(np.diag([np.inf, np.inf]), (npairs, 1, 1))
    info = np.zeros((npairs, 2, 2))
    floor2 = cfg.sigma_floor_px**2
    hh = res["hessian"]
    for i in range(npairs):
        neg_h = -np.array([[hh[i, 0], hh[i, 1]], [hh[i, 1], hh[i, 2]]])
        j = geo.jac[i]
        kappa = BILINEAR_NOISE_FACTOR if res["nsub"][i] <= 1 else 1.0
        n_eff = kappa * count[i] * min(1.0, abs(float(np.linalg.det(j))))
        if geo.visible[i] and rho[i] > 0 and n_eff > 0 and neg_h[0, 0] > 0 and np.linalg.det(neg_h) > 0:
            c_map = (1.0 - rho[i] ** 2) / (n_eff * rho[i]) * np.linalg.inv(neg_h)
            c = j @ c_map @ j.T + floor2 * np.eye(2)
            cov[i] = 0.5 * (c + c.T)
        elif (flags[i] & REJECT_FLAGS) == 0:
            flags[i] |= FLAG_BAD_PEAK
        if (flags[i] & REJECT_FLAGS) == 0:
            nl = geo.limb_dir[i]
            if flags[i] & FLAG_LIMB and np.linalg.norm(nl) > 1e-12:
                nn = nl / np.linalg.norm(nl)
                info[i] = np.outer(nn, nn) / float(nn @ cov[i] @ nn)
            else:
                info[i] = np.linalg.inv(cov[i])
    accepted = (flags & REJECT_FLAGS) == 0
    return Registration(
        pairs=pairs.copy(), point=geo.point, pixel=pixel, predicted_pixel=geo.predicted,
        shift_map_px=res["shift"].copy(), correlation=rho.copy(), information=info, covariance=cov,
        flags=flags.astype(np.int64), accepted=accepted, gain=res["gain"].copy(),
        background=res["background"].copy(), n_valid=np.rint(count).astype(np.int64),
        emission_deg=geo.emission, incidence_deg=geo.incidence, settings=cfg,
    )  # fmt: skip
