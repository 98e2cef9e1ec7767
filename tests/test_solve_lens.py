"""The geometry solve with K-matrix and distorted cameras (docs/camera.md, docs/method.md section 6).

The float64 kernel's residuals and Jacobians against the reference (``Camera.project`` and
``Camera.jacobians``) and against central differences of ``Camera.project``; the fold of a model;
recovery of the truth from perturbed distorted cameras, as well as for the pinhole.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spcwarp.core.camera import Camera, Distortion
from spcwarp.geometry.reference import observation_jacobians_reference
from spcwarp.geometry.solve import GeometryProblem, observation_jacobians, solve_geometry

F, PITCH, SIZE = 0.1, 2e-5, 1024  # f/p = 5000 px; the image corner is at 0.145 in normalised coordinates

MODELS = {
    "pinhole": {},
    "brown": {"distortion": Distortion(radial=(2.0, -5.0, 10.0), tangential=(1e-3, -8e-4))},
    "spc": {"distortion": Distortion(spc=(0.02, 100.0, -0.5, 0.8))},
    "kmatrix": {"kmatrix": [[1.01 / PITCH, 0.02 / PITCH, 5.0e4], [-0.01 / PITCH, -0.99 / PITCH, -4.0e4]]},
    "all": {
        "kmatrix": [[1.0 / PITCH, 0.01 / PITCH, 3.0e4], [0.0, -1.0 / PITCH, -3.0e4]],
        "distortion": Distortion(
            spc=(-0.01, 80.0, 0.3, -0.4), radial=(-3.0, 4.0, 0.0), tangential=(-8e-4, 1e-3)
        ),
    },
}
LENSES = [m for m in MODELS if m != "pinhole"]


def _camera(position, target, up, model: str) -> Camera:
    return Camera.look_at(position, target, up=up, focal_length=F, pixel_pitch=PITCH, width=SIZE, height=SIZE,
                          principal_point=(515.3, 508.9), **MODELS[model])  # fmt: skip


def _terrain(seed: int, model: str, n_img: int = 8, n_lm: int = 30):
    """Landmarks on a 800 m patch seen from 5 km, 5-30 degrees off nadir, all cameras with one model."""
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-400, 400, (n_lm, 2)), rng.uniform(-40, 40, n_lm)]
    cams = []
    for k in range(n_img):
        az, off = 2 * math.pi * k / n_img + rng.uniform(0, 0.3), math.radians(rng.uniform(5, 30))
        d = np.array([math.sin(off) * math.cos(az), math.sin(off) * math.sin(az), math.cos(off)])
        up = (math.cos(az + 1.0), math.sin(az + 1.0), 0.0)
        cams.append(_camera(5000.0 * d, rng.uniform(-50, 50, 3) * [1, 1, 0], up, model))
    return rng, X, cams


def _perturb(cam: Camera, rng, sigma_pos: float, sigma_ang: float) -> Camera:
    rot = Rotation.from_rotvec(rng.normal(0.0, sigma_ang, 3)).as_matrix()
    return dataclasses.replace(
        cam, position=cam.position + rng.normal(0.0, sigma_pos, 3), axes=cam.axes @ rot.T
    )


def _observe(cams, X):
    oi = np.repeat(np.arange(len(cams)), len(X))
    ol = np.tile(np.arange(len(X)), len(cams))
    return oi, ol, np.concatenate([c.project(X)[:, :2] for c in cams])


def _shift(cam: Camera, X) -> float:
    """Largest displacement (pixels) of the model from the plain pinhole of the same pose at points X."""
    pin = dataclasses.replace(cam, kmatrix=None, distortion=None)
    return float(np.abs(cam.project(X)[:, :2] - pin.project(X)[:, :2]).max())


def _frames_omegas(rng, n_img: int):
    frames = Rotation.from_rotvec(rng.normal(0.0, 0.5, (n_img, 3))).as_matrix()
    return frames, rng.normal(0.0, 1.0, (n_img, 4, 3))


# ---------------------------------------------------------------------------------------------------
# linearisation
# ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("model", LENSES)
def test_kernel_matches_the_reference_to_float64_precision(model, device):
    rng, X, cams = _terrain(1, model, n_img=4)
    oi, ol, px = _observe(cams, X)
    px = px + rng.normal(0.0, 0.5, px.shape)
    lm = X + rng.normal(0.0, 1.0, X.shape)
    frames, omegas = _frames_omegas(rng, len(cams))
    assert min(_shift(c, X) for c in cams) > 3.0  # every model moves the landmarks by pixels
    got = observation_jacobians(cams, lm, oi, ol, px, frames=frames, omegas=omegas, device=device)
    ref = observation_jacobians_reference(cams, lm, oi, ol, px, frames=frames, omegas=omegas)
    assert got.valid.all() and ref.valid.all()
    # residuals: measured 1.1e-13 px, about one rounding of a pixel coordinate near 1000
    assert np.abs(got.residual - ref.residual).max() < 1e-11
    for a, b in [  # Jacobians: measured <= 8e-16 of the largest entry
        (got.image, ref.image),
        (got.landmark, ref.landmark),
        (got.rotation, ref.rotation),
    ]:
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    # the pinhole linearisation of the same poses is wrong by the size of the model
    pin = [dataclasses.replace(c, kmatrix=None, distortion=None) for c in cams]
    wrong = observation_jacobians(pin, lm, oi, ol, px, frames=frames, omegas=omegas, device=device)
    assert np.abs(wrong.residual - ref.residual).max() > 3.0


def _moved(cam: Camera, pts: np.ndarray, column: int, h: float) -> np.ndarray:
    """Camera.project after moving by h along one of the 9 kernel columns (landmark, position, attitude)."""
    e = np.eye(3)[column % 3]
    if column < 3:
        return cam.project(pts + h * e)[:, :2]
    if column < 6:
        return dataclasses.replace(cam, position=cam.position + h * e).project(pts)[:, :2]
    rot = Rotation.from_rotvec(h * e).as_matrix()  # c_i -> R c_i = c_i + h e x c_i to first order
    return dataclasses.replace(cam, axes=cam.axes @ rot.T).project(pts)[:, :2]


@pytest.mark.parametrize("model", ["brown", "all"])
def test_kernel_jacobians_match_finite_differences_of_project(model, device):
    """Landmark, position and attitude columns against central differences of Camera.project."""
    rng, X, cams = _terrain(2, model, n_img=2, n_lm=12)
    oi, ol, px = _observe(cams, X)
    jac = observation_jacobians(cams, X, oi, ol, px, device=device)
    for i, cam in enumerate(cams):
        sel = oi == i
        pts = X[ol[sel]]
        kernel = np.concatenate([jac.landmark[sel], jac.image[sel]], axis=2)  # (n, 2, 9)
        for c in range(9):
            h, tol = (1e-2, 1e-9) if c < 6 else (1e-7, 1e-7)  # metres / radians; measured 4e-11 / 1e-9
            num = (_moved(cam, pts, c, h) - _moved(cam, pts, c, -h)) / (2.0 * h)
            assert np.abs(kernel[:, :, c] - num).max() <= tol * np.abs(num).max(), (c, num)


def test_points_beyond_a_fold_of_the_model_are_unused(device):
    """Barrel k1 = -5 folds at r = 1 / sqrt(15) = 0.26, outside the image (corner 0.145)."""
    cam = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=F, pixel_pitch=PITCH, width=SIZE,
                         height=SIZE, distortion=Distortion(radial=(-5.0, 0.0, 0.0)))  # fmt: skip
    X = np.array([[10.0, 20.0, 0.0], [400.0, 0.0, 0.0], [0.0, 0.0, 2000.0]])  # in view, r = 0.4, behind
    px = np.full((3, 2), 512.0)
    got = observation_jacobians([cam], X, [0, 0, 0], [0, 1, 2], px, device=device)
    ref = observation_jacobians_reference([cam], X, [0, 0, 0], [0, 1, 2], px)
    assert got.valid.tolist() == ref.valid.tolist() == [True, False, False]
    assert np.all(np.isfinite(got.residual)) and not np.any(got.image[1:]) and not np.any(got.landmark[1:])


# ---------------------------------------------------------------------------------------------------
# the solve
# ---------------------------------------------------------------------------------------------------


def _angle_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(Rotation.from_matrix(a.T @ b).as_rotvec()))


@pytest.mark.parametrize("model", ["pinhole", "all"])
def test_priors_at_truth_return_the_truth(model, device):
    """Perturbed start (25 m, 1 mrad), exact observations, priors at the truth: the truth, exactly."""
    rng, X, cams = _terrain(3, model)
    oi, ol, px = _observe(cams, X)
    start = [_perturb(c, rng, 25.0, 1e-3) for c in cams]
    p = GeometryProblem(start, np.zeros(len(cams)), 25.0, 1e-3, X + rng.normal(0, 2, X.shape), np.inf, oi, ol,
                        px, np.eye(2), prior_cameras=cams)  # fmt: skip
    sol = solve_geometry(p, device=device)
    assert sol.converged and sol.iterations <= 10 and sol.used.all()
    assert np.abs(sol.landmarks - X).max() < 1e-6
    for s, t in zip(sol.cameras, cams, strict=True):
        assert np.array_equal(s.k_matrix, t.k_matrix) and s.distortion == t.distortion  # the model is kept
        assert np.abs(s.position - t.position).max() < 1e-6 and _angle_error(s.axes, t.axes) < 1e-10
    assert sol.chi2 < 1e-12 and np.abs(sol.residuals).max() < 1e-7


def _noisy_solve(model: str) -> tuple[float, float, float]:
    """Landmark RMS error (m), largest position error (m), RMS residual (px) from one noisy solve."""
    rng, X, cams = _terrain(7, model)
    oi, ol, px = _observe(cams, X)
    noise = np.random.default_rng(70)
    px = px + noise.normal(0.0, 0.2, px.shape)
    start = [_perturb(c, noise, 5.0, 1e-3) for c in cams]
    lm0 = X + noise.normal(0.0, 5.0, X.shape)
    p = GeometryProblem(start, np.zeros(len(cams)), 5.0, 1e-3, lm0, 5.0, oi, ol, px, np.eye(2) / 0.04)
    sol = solve_geometry(p, device="cpu")
    assert sol.converged and sol.used.all()
    pos = max(float(np.abs(s.position - t.position).max()) for s, t in zip(sol.cameras, cams, strict=True))
    return float(np.sqrt(np.mean((sol.landmarks - X) ** 2))), pos, float(np.sqrt(np.mean(sol.residuals**2)))


def test_noisy_solve_recovers_distorted_cameras_as_well_as_pinholes():
    """Same poses, same noise: the distorted solve's errors match the pinhole's (and its residual is noise)."""
    lm_pin, pos_pin, res_pin = _noisy_solve("pinhole")
    lm_all, pos_all, res_all = _noisy_solve("all")
    assert lm_all < 1.2 * lm_pin + 0.05 and pos_all < 1.2 * pos_pin + 0.05, (lm_all, lm_pin, pos_all, pos_pin)
    assert 0.1 < res_all < 0.25 and abs(res_all - res_pin) < 0.1 * res_pin, (res_all, res_pin)
