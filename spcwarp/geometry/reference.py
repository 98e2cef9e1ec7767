"""Float64 numpy references of the geometry solves (docs/method.md section 6, Eq. 6-11).

- :func:`observation_jacobians_reference`: the linearisation of the observations that
  :func:`spcwarp.geometry.solve.observation_jacobians` computes with a Warp kernel, here from
  :meth:`spcwarp.core.camera.Camera.project` and :meth:`~spcwarp.core.camera.Camera.jacobians`;
- :func:`dense_solve_reference`: the Gauss-Newton step of a
  :class:`~spcwarp.geometry.solve.NormalSystem` from the full dense normal matrix (no Schur
  complement), built from the per-observation Jacobians rather than the accumulated blocks.

The production code never calls these; tests check the kernels and the Schur solve against them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from spcwarp.core.camera import Camera
from spcwarp.geometry.solve import NormalStep, NormalSystem, ObservationJacobians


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
