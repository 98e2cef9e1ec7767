"""GM and initial state from the image-derived trajectory (``spcwarp nav fit``).

The positions a navigation solve gives (body frame, with their formal covariances) are fitted by a
ballistic arc in the gravity of the GTM: the project's shape resampled to an ICQ model, its cell model
(:func:`spcwarp.gravity.cells.gravity_field`, Gaskell et al. 2008 Eq. 15) for a homogeneous body,
scaled to the GM being fitted. The arc is integrated in the stage (inertial) frame,
``x'' = GM R(t) f(R(t)^T x)`` with ``f`` the field per unit GM and ``R(t)`` the project's rotation
model, together with its variational equations (state transition matrix and the sensitivity to GM;
the gravity gradient by central differences of the field), with :func:`scipy.integrate.solve_ivp`
(DOP853). The seven parameters (stage-frame position and velocity at the first solved image's time,
GM) minimise the whitened residuals ``L^-1 (W_model - W)`` (``C = L L^T`` the position covariance of
each image) with :func:`scipy.optimize.least_squares`; the formal covariance is
``(J^T J)^-1``, scaled by ``chi2 / dof`` (:attr:`FitSettings.scale_covariance`). The field is per unit
GM of the ICQ body (so the fitted GM is the body's whatever the resampling does to the volume); the
density is ``GM / (G V)`` with ``V`` the volume of the GTM (the shape mesh).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.spin import Spin
from spcwarp.core.validate import bounded, check_bounds

__all__ = ["FitSettings", "UnitField", "unit_field", "fit_trajectory"]


@dataclass(frozen=True)
class FitSettings:
    """Settings of :func:`fit_trajectory` (``spcwarp nav fit``).

    Attributes
    ----------
    icq_q : int in [2, 512]; default 16 (``--icq-q``), resolution of the ICQ model of the GTM whose
        cell model gives the field
    rtol : float in [1e-13, 1e-5]; default 1e-10, relative tolerance of the integration
    atol_m : float in (0, 1]; default 1e-6, absolute tolerance (metres, m/s and the variational terms)
    density_guess_kg_m3 : float in (0, 1e5]; default 2000, the density the GM starts from
    max_evaluations : int in [1, 1000]; default 60, most model evaluations of the least-squares fit
    scale_covariance : bool; default True, multiply the covariance by chi2 / dof when dof > 0
    """

    icq_q: int = bounded(
        16, lo=2, hi=512, integer=True, doc="ICQ resolution of the GTM's cell model", option="--icq-q"
    )
    rtol: float = bounded(1e-10, lo=1e-13, hi=1e-5, option="FitSettings.rtol")
    atol_m: float = bounded(1e-6, lo=0.0, lo_open=True, hi=1.0, option="FitSettings.atol_m")
    density_guess_kg_m3: float = bounded(
        2000.0, lo=0.0, lo_open=True, hi=1e5, option="FitSettings.density_guess_kg_m3"
    )
    max_evaluations: int = bounded(60, lo=1, hi=1000, integer=True, option="FitSettings.max_evaluations")
    scale_covariance: bool = True

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass
class UnitField:
    """The GTM's field per unit GM: ``f(x) = g(x; density 1) / (G V)``.

    Attributes
    ----------
    model : GravityCellModel
    volume_m3 : float, the cell model's volume (the field is per unit GM of this body)
    shape_volume_m3 : float, the volume of the shape it was resampled from (the GTM's volume)
    device : str, Warp device
    """

    model: Any
    volume_m3: float
    shape_volume_m3: float
    device: str = "cpu"

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """``(n, 3)`` body-frame points, m -> ``(n, 3)`` acceleration per unit GM, 1/m^2."""
        from spcwarp.gravity.cells import G, gravity_field

        g = gravity_field(self.model, points, density=1.0, device=self.device, threads=1).acceleration
        return g / (G * self.volume_m3)


def unit_field(shape: Any, *, q: int = 16, device: str | None = None) -> UnitField:
    """The field per unit GM of a closed shape (TriangleMesh, metres), through its ICQ cell model.

    Parameters
    ----------
    shape : TriangleMesh, closed, metres, body frame
    q : int, keyword-only; ICQ resolution
    device : Warp device, keyword-only (default ``cpu``: a handful of points per call)

    Returns
    -------
    UnitField

    Examples
    --------
    Far away the field is that of a point mass of GM 1:

    >>> import numpy as np
    >>> from spcwarp.scene.generate import icosphere
    >>> from spcwarp.core.mesh import TriangleMesh
    >>> from spcwarp.navigation.fit import unit_field
    >>> v, f = icosphere(3)
    >>> field = unit_field(TriangleMesh(100.0 * v, f), q=8, device="cpu")
    >>> a = field(np.array([[0.0, 0.0, 10000.0]]))
    >>> round(float(-a[0, 2] * 1e8), 4)
    1.0
    """
    from spcwarp.core.mesh import TriangleMesh
    from spcwarp.gravity.cells import GravityCellModel
    from spcwarp.shape.icq import import_mesh

    mesh = TriangleMesh.coerce(shape)
    dev = device or "cpu"
    model = GravityCellModel.from_shape(import_mesh(mesh.to_trimesh(), int(q), unit="m", device=dev))
    vol = float(model.volume())
    if not (vol > 0 and math.isfinite(vol)):
        raise SpcwarpError("the GTM's cell model has no positive volume (is the shape closed and outward?)")
    return UnitField(model=model, volume_m3=vol, shape_volume_m3=float(mesh.volume()), device=dev)


class _Rotation:
    """``R(t)`` of a spin (body to stage) with the pole matrix computed once (the integrator calls it
    for every evaluation); identity without a spin."""

    def __init__(self, spin: Spin | None) -> None:
        self.spin = spin
        self.pole = None if spin is None else spin.pole_matrix()

    def __call__(self, t: float) -> np.ndarray:
        if self.spin is None:
            return np.eye(3)
        w = self.spin.phase + self.spin.rate * float(t)
        c, s = math.cos(w), math.sin(w)
        return self.pole @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


_STEPS = np.vstack([np.eye(3), -np.eye(3)])


def _positions(
    params: np.ndarray, times: np.ndarray, field: UnitField, spin: Spin | None, cfg: FitSettings
) -> np.ndarray:
    """Stage-frame positions (n, 3) at ``times`` of the arc of ``params`` (tight tolerances)."""
    from scipy.integrate import solve_ivp

    gm = float(params[6])
    rot = _Rotation(spin)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        r = rot(t)
        return np.concatenate([y[3:], gm * (r @ field((r.T @ y[:3])[None])[0])])

    if len(times) == 1:
        return np.asarray(params[:3], dtype=np.float64)[None]
    sol = solve_ivp(
        rhs,
        (float(times[0]), float(times[-1])),
        params[:6],
        method="DOP853",
        t_eval=times,
        rtol=cfg.rtol,
        atol=cfg.atol_m,
    )
    if not sol.success or not np.all(np.isfinite(sol.y)):
        raise SpcwarpError(f"the trajectory integration failed: {sol.message}")
    return sol.y.T[:, :3]


_JACOBIAN_RTOL = 1e-7
"""Relative tolerance of the variational equations (they only give the fit's Jacobian and covariance;
the finite-difference gravity gradient of the float32 field is not smooth enough for tighter ones)."""

_GRADIENT_STEP = 1e-2
"""Step of the central-difference gravity gradient, relative to the distance from the body centre."""


def _cell_gradient(field: UnitField):
    """``xb -> (f, df/dx)`` of the cell model (body frame; the gradient by central differences)."""

    def fg(xb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = _GRADIENT_STEP * max(1.0, float(np.linalg.norm(xb)))
        f = field(np.vstack([xb[None], xb + h * _STEPS]))
        return f[0], (f[1:4] - f[4:7]).T / (2.0 * h)

    return fg


def _point_mass_gradient(xb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(f, df/dx)`` of a point mass of unit GM at the origin."""
    r = float(np.linalg.norm(xb))
    return -xb / r**3, (3.0 * np.outer(xb, xb) / r**2 - np.eye(3)) / r**3


def _variational(
    params: np.ndarray, times: np.ndarray, fg, spin: Spin | None, rtol: float, atol: float
) -> tuple[np.ndarray, np.ndarray]:
    """Stage-frame positions (n, 3) at ``times`` and their (n, 3, 7) partials w.r.t. the parameters
    (the variational equations; ``fg``: body-frame ``xb -> (f, df/dx)`` per unit GM)."""
    from scipy.integrate import solve_ivp

    gm = float(params[6])
    a = np.zeros((6, 6))
    a[:3, 3:] = np.eye(3)
    rot = _Rotation(spin)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        r = rot(t)
        fb, grad_b = fg(r.T @ y[:3])
        f_in = r @ fb
        a[3:, :3] = gm * (r @ grad_b @ r.T)
        phi = y[6:42].reshape(6, 6)
        dpsi = a @ y[42:48]
        dpsi[3:] += f_in
        return np.concatenate([y[3:6], gm * f_in, (a @ phi).ravel(), dpsi])

    y0 = np.concatenate([params[:6], np.eye(6).ravel(), np.zeros(6)])
    if len(times) == 1:
        ys = y0[None]
    else:
        sol = solve_ivp(
            rhs,
            (float(times[0]), float(times[-1])),
            y0,
            method="DOP853",
            t_eval=times,
            rtol=rtol,
            atol=np.concatenate([np.full(6, atol), np.full(42, 1e-6)]),
        )
        if not sol.success:
            raise SpcwarpError(f"the trajectory integration failed: {sol.message}")
        ys = sol.y.T
    if not np.all(np.isfinite(ys)):
        raise SpcwarpError("the trajectory integration produced non-finite states (a path through the body?)")
    pos = ys[:, :3]
    part = np.concatenate([ys[:, 6:42].reshape(-1, 6, 6)[:, :3, :], ys[:, 42:45][:, :, None]], axis=2)
    return pos, part


def fit_trajectory(
    times_s: np.ndarray,
    positions_m: np.ndarray,
    covariances_m2: np.ndarray,
    field: UnitField,
    spin: Spin | None,
    *,
    settings: FitSettings | None = None,
) -> dict:
    """Fit the initial state and GM of a ballistic arc to body-frame positions (see the module docstring).

    Parameters
    ----------
    times_s : (n,) float64, seconds, increasing, n >= 3
    positions_m : (n, 3) float64, metres, body frame
    covariances_m2 : (n, 3, 3) float64, m^2, symmetric positive definite
    field : UnitField (:func:`unit_field` of the GTM)
    spin : Spin or None, the rotation model of the body frame
    settings : FitSettings, keyword-only

    Returns
    -------
    dict: ``gm_m3_s2``, ``gm_sigma_m3_s2``, ``density_kg_m3``, ``density_sigma_kg_m3``, ``volume_m3``,
    ``residual_rms_m`` (RMS 3-D position residual), ``chi2``, ``dof``, ``n_images``,
    ``state0_stage`` (position m and velocity m/s at ``times_s[0]``), ``state0_sigma`` (6),
    ``residuals_m`` (n, 3, body frame: model minus given), ``positions_m`` (n, 3: the fitted arc at
    ``times_s``, body frame), ``position_covariance_m2`` (n, 3, 3: their formal covariance),
    ``covariance`` (7 x 7 of the parameters), ``evaluations`` (cell-model integrations)

    Raises
    ------
    SpcwarpError
        With fewer than 3 positions, a non-positive-definite covariance, or a failed fit.

    References
    ----------
    Gaskell et al. (2008), Eq. 15 (the cell model), and the GM of Itokawa from the descent trajectory.
    """
    from scipy.optimize import least_squares

    from spcwarp.gravity.cells import G

    cfg = settings or FitSettings()
    t = np.asarray(times_s, dtype=np.float64).reshape(-1)
    w = np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)
    c = np.asarray(covariances_m2, dtype=np.float64).reshape(-1, 3, 3)
    n = len(t)
    if n < 3 or len(w) != n or len(c) != n:
        raise SpcwarpError(f"the gravity fit needs at least 3 solved positions with covariances, got {n}")
    if np.any(np.diff(t) <= 0):
        raise SpcwarpError("the gravity fit needs strictly increasing image times")
    try:
        chol = np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        raise SpcwarpError("a position covariance is not positive definite") from None
    inv_l = np.linalg.inv(chol)
    rot = _Rotation(spin)
    stage = np.array([rot(tk) @ wk for tk, wk in zip(t, w, strict=True)])
    # start: a weighted quadratic through the stage-frame positions, and the guessed density
    tt = t - t[0]
    basis = np.stack([np.ones(n), tt, 0.5 * tt**2], axis=1)
    coef, *_ = np.linalg.lstsq(basis, stage, rcond=None)
    gm0 = G * cfg.density_guess_kg_m3 * field.shape_volume_m3
    p0 = np.concatenate([coef[0], coef[1], [gm0]])
    count = [0]
    rts = np.array([rot(tk).T for tk in t])

    def least(p0: np.ndarray, fg, rtol: float, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

        def model(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            key = np.asarray(p, dtype=np.float64).tobytes()
            if key not in cache:
                count[0] += 1
                cache.clear()
                cache[key] = _variational(p, t, fg, spin, rtol, cfg.atol_m)
            return cache[key]

        def residuals(p: np.ndarray) -> np.ndarray:
            body = np.einsum("kij,kj->ki", rts, model(p)[0])
            return np.einsum("kij,kj->ki", inv_l, body - w).ravel()

        def jacobian(p: np.ndarray) -> np.ndarray:
            jb = np.einsum("kij,kjp->kip", rts, model(p)[1])
            return np.einsum("kij,kjp->kip", inv_l, jb).reshape(3 * n, 7)

        scale = np.concatenate([np.full(3, 1.0), np.full(3, 1e-3), [abs(p0[6])]])
        res = least_squares(
            residuals,
            p0,
            jac=jacobian,
            method="lm",
            x_scale=scale,
            max_nfev=cfg.max_evaluations,
            xtol=tol,
            ftol=tol,
        )
        if res.status <= 0 or not np.all(np.isfinite(res.x)):
            raise SpcwarpError(f"the gravity fit did not converge: {res.message}")
        return res.x, residuals(res.x), jacobian(res.x)

    # a point mass first (cheap), then the GTM's cell model from there
    p_pm, _, _ = least(p0, _point_mass_gradient, 1e-9, 1e-10)
    n_pm = count[0]
    if not p_pm[6] > 0:
        p_pm = np.concatenate([p_pm[:6], [gm0]])
    p, r, j = least(p_pm, _cell_gradient(field), max(cfg.rtol, _JACOBIAN_RTOL), 1e-5)
    chi2 = float(r @ r)
    dof = 3 * n - 7
    try:
        cov = np.linalg.inv(j.T @ j)
    except np.linalg.LinAlgError:
        raise SpcwarpError("the gravity fit is singular (too few positions or no curvature)") from None
    if cfg.scale_covariance and dof > 0:
        cov = cov * (chi2 / dof)
    pos = _positions(p, t, field, spin, cfg)
    body = np.array([rot(tk).T @ pk for tk, pk in zip(t, pos, strict=True)])
    resid = body - w
    jb = np.einsum("kij,kjp->kip", chol, j.reshape(n, 3, 7))  # unwhitened body-frame partials
    arc_cov = np.einsum("kip,pq,kjq->kij", jb, cov, jb)
    gm = float(p[6])
    sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    gv = G * field.shape_volume_m3
    return {
        "gm_m3_s2": gm,
        "gm_sigma_m3_s2": float(sig[6]),
        "density_kg_m3": gm / gv,
        "density_sigma_kg_m3": float(sig[6]) / gv,
        "volume_m3": field.shape_volume_m3,
        "residual_rms_m": float(np.sqrt(np.mean(np.sum(resid**2, axis=1)))),
        "chi2": chi2,
        "dof": dof,
        "n_images": n,
        "state0_stage": [float(v) for v in p[:6]],
        "state0_sigma": [float(v) for v in sig[:6]],
        "residuals_m": resid.tolist(),
        "positions_m": body.tolist(),
        "position_covariance_m2": arc_cov.tolist(),
        "covariance": cov.tolist(),
        "evaluations": int(count[0] - n_pm),
    }
