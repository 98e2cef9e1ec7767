"""The geometry solves (docs/method.md section 6, Eq. 6-11): kernel vs reference and finite differences,
Schur vs dense, recovery of the truth, covariances, the rotation model, outliers, degenerate cases, ranges
and ties."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.spin import Spin
from spcwarp.geometry.reference import dense_solve_reference, observation_jacobians_reference
from spcwarp.geometry.solve import (
    FLAG_FEW_OBSERVATIONS,
    FLAG_OUTLIERS,
    OBS_BEHIND_CAMERA,
    OBS_FROZEN,
    OBS_OUTLIER,
    GeometryProblem,
    Overlaps,
    Ranges,
    SolveSettings,
    Ties,
    normal_system,
    observation_jacobians,
    residual_report,
    rotation_partials,
    solve_geometry,
    solve_normal_system,
)

F, PITCH, SIZE = 0.1, 2e-5, 1024  # f/p = 5000 px: about 1 m per pixel at 5 km


def _camera(position, target, up=(0.0, 0.0, 1.0)) -> Camera:
    return Camera.look_at(position, target, up=up, focal_length=F, pixel_pitch=PITCH, width=SIZE, height=SIZE)


def _perturb(cam: Camera, rng, sigma_pos: float, sigma_ang: float) -> Camera:
    rot = Rotation.from_rotvec(rng.normal(0.0, sigma_ang, 3)).as_matrix()
    return Camera(
        cam.position + rng.normal(0.0, sigma_pos, 3),
        cam.axes @ rot.T,
        F,
        PITCH,
        SIZE,
        SIZE,
        cam.principal_point,
    )


def _observe(cams, X, rng=None, noise=0.0, visible=None):
    oi, ol, px = [], [], []
    for i, cam in enumerate(cams):
        idx = np.arange(len(X)) if visible is None else np.flatnonzero(visible[i])
        p = cam.project(X[idx])[:, :2]
        if noise:
            p = p + rng.normal(0.0, noise, p.shape)
        oi.append(np.full(len(idx), i))
        ol.append(idx)
        px.append(p)
    return np.concatenate(oi), np.concatenate(ol), np.concatenate(px)


def _terrain(seed: int, n_img: int = 10, n_lm: int = 40):
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-400, 400, (n_lm, 2)), rng.uniform(-40, 40, n_lm)]
    cams = []
    for k in range(n_img):
        az, off = 2 * math.pi * k / n_img + rng.uniform(0, 0.3), math.radians(rng.uniform(5, 30))
        d = np.array([math.sin(off) * math.cos(az), math.sin(off) * math.sin(az), math.cos(off)])
        up = (math.cos(az + 1.0), math.sin(az + 1.0), 0.0)
        cams.append(_camera(5000.0 * d, rng.uniform(-50, 50, 3) * [1, 1, 0], up=up))
    return rng, X, cams


def _angle_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(Rotation.from_matrix(a.T @ b).as_rotvec()))


def _reprojection_error(sol_cams, true_cams, X) -> float:
    return max(
        float(np.abs(s.project(X)[:, :2] - t.project(X)[:, :2]).max())
        for s, t in zip(sol_cams, true_cams, strict=True)
    )


def _sphere(seed: int, n_img: int = 16, n_lm: int = 60, pole_off_deg: float = 1.0):
    """Cameras around a spinning sphere over one rotation; nominal body-frame cameras from a wrong pole."""
    rng = np.random.default_rng(seed)
    k = np.arange(n_lm) + 0.5
    z = 1 - 2 * k / n_lm
    lon = math.pi * (1 + 5**0.5) * k
    X = 1000.0 * np.c_[np.sqrt(1 - z**2) * np.cos(lon), np.sqrt(1 - z**2) * np.sin(lon), z]
    period = 10 * 3600.0
    true = Spin.from_ra_dec(30.0, 60.0, period_s=period, phase_deg=20.0)
    nominal = Spin.from_ra_dec(30.0, 60.0 + pole_off_deg, period_s=period, phase_deg=20.0)
    times = np.sort(rng.uniform(0, period, n_img))
    inertial = []
    for _ in range(n_img):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        inertial.append(_camera(4000.0 * d, np.zeros(3), up=rng.normal(size=3)))

    def body(spin):
        out = []
        for cam, t in zip(inertial, times, strict=True):
            r = spin.rotation(t)
            out.append(Camera(r.T @ cam.position, cam.axes @ r, F, PITCH, SIZE, SIZE))
        return out

    true_cams = body(true)
    vis = np.array(
        [
            np.einsum(
                "ni,ni->n", X / 1000.0, (c.position - X) / np.linalg.norm(c.position - X, axis=1)[:, None]
            )
            > 0.3
            for c in true_cams
        ]
    )
    return rng, X, times, true, nominal, true_cams, body(nominal), vis


# ---------------------------------------------------------------------------------------------------
# linearisation
# ---------------------------------------------------------------------------------------------------


def _rotation_case():
    rng, X, times, true, nominal, true_cams, nom_cams, vis = _sphere(1, n_img=6, n_lm=30)
    oi, ol, px = _observe(true_cams, X, rng, 0.5, vis)
    frames = np.stack([nominal.rotation(t).T for t in times])
    omegas = rotation_partials(nominal, times, epoch_s=1000.0)
    return nom_cams, X + rng.normal(0, 1.0, X.shape), oi, ol, px, frames, omegas, times, nominal


def test_kernel_matches_reference(device):
    cams, X, oi, ol, px, frames, omegas, _, _ = _rotation_case()
    got = observation_jacobians(cams, X, oi, ol, px, frames=frames, omegas=omegas, device=device)
    ref = observation_jacobians_reference(cams, X, oi, ol, px, frames=frames, omegas=omegas)
    assert got.valid.all() and ref.valid.all() and len(oi) > 30
    for a, b in [
        (got.residual, ref.residual),
        (got.image, ref.image),
        (got.landmark, ref.landmark),
        (got.rotation, ref.rotation),
    ]:
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10 * np.abs(b).max())


def test_behind_camera_is_flagged_by_the_kernel(device):
    cam = _camera([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0])
    X = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 2000.0]])
    got = observation_jacobians([cam], X, [0, 0], [0, 1], [[512.0, 512.0], [1.0, 1.0]], device=device)
    assert got.valid.tolist() == [True, False]
    assert not np.any(got.image[1]) and np.all(np.isfinite(got.residual))


def test_jacobians_match_finite_differences(device):
    """Kernel Jacobians against central differences of Camera.project under the rotation model."""
    cams, X, oi, ol, px, _, _, times, spin = _rotation_case()
    epoch = 0.0
    rot = np.stack([spin.rotation(t) for t in times])
    p_in = np.einsum("nij,nj->ni", rot, [c.position for c in cams])
    a_in = np.array([c.axes for c in cams]) @ np.swapaxes(rot, 1, 2)
    jac = observation_jacobians(
        cams,
        X,
        oi,
        ol,
        px,
        frames=np.swapaxes(rot, 1, 2),
        omegas=rotation_partials(spin, times, epoch_s=epoch),
        device=device,
    )

    def predict(p_in, a_in, X, spin):
        out = np.zeros((len(oi), 2))
        for i in range(len(cams)):
            r = spin.rotation(times[i])
            cam = Camera(r.T @ p_in[i], a_in[i] @ r, F, PITCH, SIZE, SIZE)
            sel = oi == i
            out[sel] = cam.project(X[ol[sel]])[:, :2]
        return out

    def fd(fun, h):
        return (fun(h) - fun(-h)) / (2 * h)

    i0 = 2
    sel = oi == i0
    for c in range(3):  # inertial position

        def f(h, c=c):
            p = p_in.copy()
            p[i0, c] += h
            return predict(p, a_in, X, spin)

        np.testing.assert_allclose(jac.image[sel, :, c], fd(f, 1e-2)[sel], rtol=1e-6, atol=1e-6)
    for c in range(3):  # inertial pointing: c_i -> R(h e_c) c_i

        def f(h, c=c):
            a = a_in.copy()
            a[i0] = a[i0] @ Rotation.from_rotvec(h * np.eye(3)[c]).as_matrix().T
            return predict(p_in, a, X, spin)

        np.testing.assert_allclose(jac.image[sel, :, 3 + c], fd(f, 1e-6)[sel], rtol=1e-5, atol=1e-3)
    k0 = ol[sel][0]
    for c in range(3):  # landmark

        def f(h, c=c):
            x = X.copy()
            x[k0, c] += h
            return predict(p_in, a_in, x, spin)

        rows = ol == k0
        np.testing.assert_allclose(jac.landmark[rows, :, c], fd(f, 1e-2)[rows], rtol=1e-6, atol=1e-6)
    ra, dec = spin.ra_dec_deg
    spins = {
        0: lambda h: Spin.from_ra_dec(ra + math.degrees(h), dec, spin.period_s, math.degrees(spin.phase)),
        1: lambda h: Spin.from_ra_dec(ra, dec + math.degrees(h), spin.period_s, math.degrees(spin.phase)),
        2: lambda h: Spin(spin.pole, spin.rate + h, spin.phase),
        3: lambda h: Spin(spin.pole, spin.rate, spin.phase + h),
    }
    steps = {0: 1e-7, 1: 1e-7, 2: 1e-12, 3: 1e-7}
    for c in range(4):
        num = fd(lambda h, c=c: predict(p_in, a_in, X, spins[c](h)), steps[c])
        scale = np.abs(jac.rotation[:, :, c]).max()
        np.testing.assert_allclose(jac.rotation[:, :, c], num, rtol=1e-5, atol=2e-5 * scale)


def test_rotation_partials_match_the_spin():
    """omega_k = vee(R^T dR/dg_k) for (RA, Dec, rate, phase at the epoch), against differences of Spin.rotation."""
    spin = Spin.from_ra_dec(200.0, -35.0, period_s=5000.0, phase_deg=40.0)
    times = np.array([0.0, 1234.0, 4000.0])
    epoch = 700.0
    om = rotation_partials(spin, times, epoch_s=epoch)
    ra, dec = spin.ra_dec_deg
    period, phase = spin.period_s, math.degrees(spin.phase)
    variants = [
        lambda h: Spin.from_ra_dec(ra + math.degrees(h), dec, period, phase),
        lambda h: Spin.from_ra_dec(ra, dec + math.degrees(h), period, phase),
        lambda h: Spin(spin.pole, spin.rate + h, spin.phase - h * epoch),  # the phase at the epoch held
        lambda h: Spin(spin.pole, spin.rate, spin.phase + h),
    ]
    for c, make in enumerate(variants):
        h = 1e-10 if c == 2 else 1e-7
        for k, t in enumerate(times):
            d = (make(h).rotation(t) - make(-h).rotation(t)) / (2 * h)
            w = spin.rotation(t).T @ d
            np.testing.assert_allclose(w, -w.T, atol=1e-6 * max(1.0, abs(t - epoch)))  # skew
            np.testing.assert_allclose(
                [w[2, 1], w[0, 2], w[1, 0]], om[k, c], atol=1e-6 * max(1.0, abs(t - epoch))
            )


# ---------------------------------------------------------------------------------------------------
# Schur vs dense
# ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("overlaps, dense_w", [(False, 0.02), (False, 2.0), (True, 0.02)])
def test_schur_matches_dense(overlaps, dense_w, monkeypatch):
    """Block-diagonal landmarks with dense or sparse Schur products, and overlap-coupled landmarks (splu)."""
    import spcwarp.geometry.solve as solve_module

    monkeypatch.setattr(solve_module, "_DENSE_W", dense_w)
    monkeypatch.setattr(solve_module, "_CHUNK", 500)  # several chunks
    rng, X, times, true, nominal, true_cams, nom_cams, vis = _sphere(2, n_img=8, n_lm=30)
    oi, ol, px = _observe(true_cams, X, rng, 0.3, vis)
    info = np.tile(np.eye(2) / 0.09, (len(oi), 1, 1))
    n = np.array([0.6, 0.8])
    info[::7] = np.outer(n, n) / 0.04  # limb observations: rank 1
    rot = np.stack([true.rotation(t) for t in times])
    p_in = np.einsum("nij,nj->ni", rot, [c.position for c in true_cams])
    ties = Ties(np.arange(7), np.arange(1, 8), p_in[1:] - p_in[:-1], 2.0)
    ranges = Ranges(
        [0, 3],
        [int(ol[oi == 0][0]), int(ol[oi == 3][0])],
        X[[ol[oi == 0][0], ol[oi == 3][0]]],
        [3000.0, 3000.0],
        1.0,
    )
    seen = np.flatnonzero(np.bincount(ol, minlength=len(X)) >= 2)
    ov = (
        Overlaps(seen[[0, 4]], seen[[1, 5]], [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], [0.5, -0.3], 0.2)
        if overlaps
        else None
    )
    start = [_perturb(c, rng, 10.0, 1e-3) for c in nom_cams]
    p = GeometryProblem(
        start,
        times,
        20.0,
        1e-3,
        X + rng.normal(0, 2.0, X.shape),
        np.where(np.arange(len(X)) < 5, 3.0, np.inf),
        oi,
        ol,
        px,
        info,
        prior_cameras=nom_cams,
        ties=ties,
        overlaps=ov,
        ranges=ranges,
        rotation=nominal,
        rotation_sigma=[0.1, 0.1, np.inf, 0.05],
    )
    ns = normal_system(p, device="cpu")
    assert ns.n_rotation == 4 and ns.n_landmarks_solved > 12 and ns.n_images_solved == 8
    e = ns.extra_jacobian.tocoo()
    lm_col = e.col >= ns.n_reduced
    coupled = [len(set((e.col[lm_col & (e.row == r)] - ns.n_reduced) // 3)) > 1 for r in np.unique(e.row)]
    assert sum(coupled) == (2 if overlaps else 0)  # overlap rows couple two landmarks: sparse path
    schur = solve_normal_system(ns, covariance=True)
    dense = dense_solve_reference(ns, covariance=True)
    scale = np.abs(dense.step).max()
    np.testing.assert_allclose(schur.step, dense.step, rtol=1e-9, atol=1e-9 * scale)
    for a, b in [
        (schur.reduced_covariance, dense.reduced_covariance),
        (schur.landmark_covariance, dense.landmark_covariance),
    ]:
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-9 * np.abs(b).max())


# ---------------------------------------------------------------------------------------------------
# recovery of the truth
# ---------------------------------------------------------------------------------------------------


def test_priors_at_truth_return_the_truth(device):
    rng, X, cams = _terrain(3)
    oi, ol, px = _observe(cams, X)
    info = np.tile(np.eye(2), (len(oi), 1, 1))
    info[::5] = np.outer([1.0, 0.0], [1.0, 0.0]) / 0.25  # a few limb-like rank-1 observations
    start = [_perturb(c, rng, 25.0, 1e-3) for c in cams]
    p = GeometryProblem(
        start,
        np.zeros(len(cams)),
        25.0,
        1e-3,
        X + rng.normal(0, 2, X.shape),
        np.inf,
        oi,
        ol,
        px,
        info,
        prior_cameras=cams,
    )
    sol = solve_geometry(p, device=device)
    assert sol.converged and sol.iterations <= 10
    assert sol.used.all() and not sol.image_flags.any() and not sol.landmark_flags.any()
    assert np.abs(sol.landmarks - X).max() < 1e-6
    for s, t in zip(sol.cameras, cams, strict=True):
        assert np.abs(s.position - t.position).max() < 1e-6
        assert _angle_error(s.axes, t.axes) < 1e-10
    assert _reprojection_error(sol.cameras, cams, X) < 1e-6
    assert sol.chi2 < 1e-12 and np.abs(sol.residuals).max() < 1e-7


def test_a_few_tight_priors_fix_the_gauge():
    rng, X, cams = _terrain(4)
    oi, ol, px = _observe(cams, X)
    nominal = [_perturb(c, rng, 25.0, 1e-3) for c in cams]
    priors = [cams[i] if i < 3 else nominal[i] for i in range(len(cams))]
    sig_p = np.where(np.arange(len(cams)) < 3, 1e-3, 1e3)
    sig_a = np.where(np.arange(len(cams)) < 3, 1e-8, 1.0)
    p = GeometryProblem(
        nominal,
        np.zeros(len(cams)),
        sig_p,
        sig_a,
        X + rng.normal(0, 2, X.shape),
        np.inf,
        oi,
        ol,
        px,
        np.eye(2),
        prior_cameras=priors,
    )
    sol = solve_geometry(p, device="cpu")
    assert sol.converged
    assert _reprojection_error(sol.cameras, cams, X) < 0.01
    assert np.abs(sol.landmarks - X).max() < 0.01


def test_covariances_match_the_errors():
    """Monte Carlo: standardised errors of images and landmarks have RMS ~1; sigma0 ~1; scaling by sigma0^2."""
    z_all, maha, sigma0 = [], [], []
    for seed in range(8):
        rng, X, cams = _terrain(10 + seed, n_img=8, n_lm=30)
        oi, ol, px = _observe(cams, X, rng, 0.1)
        sp_, sa_, sl_ = 5.0, 1e-3, 5.0
        priors = [_perturb(c, rng, sp_, sa_) for c in cams]
        lm0 = X + rng.normal(0, sl_, X.shape)
        p = GeometryProblem(priors, np.zeros(len(cams)), sp_, sa_, lm0, sl_, oi, ol, px, np.eye(2) / 0.01)
        sol = solve_geometry(p, settings=SolveSettings(scale_covariance=False), device="cpu")
        assert sol.converged and sol.used.all()
        sigma0.append(sol.sigma0)
        for i, (s, t) in enumerate(zip(sol.cameras, cams, strict=True)):
            e = np.r_[s.position - t.position, Rotation.from_matrix(s.axes.T @ t.axes).as_rotvec()]
            z_all.append(e / np.sqrt(np.diag(sol.image_covariance[i])))
            maha.append(e @ np.linalg.solve(sol.image_covariance[i], e) / 6.0)
        e = sol.landmarks - X
        z_all.append((e / np.sqrt(np.einsum("nii->ni", sol.landmark_covariance))).reshape(-1))
        if seed == 0:
            scaled = solve_geometry(p, device="cpu")
            np.testing.assert_allclose(
                scaled.image_covariance, sol.image_covariance * sol.sigma0**2, rtol=1e-6
            )
    z = np.concatenate([np.ravel(v) for v in z_all])
    rms = float(np.sqrt(np.mean(z**2)))
    assert 0.7 < rms < 1.35, rms
    assert 0.6 < np.mean(maha) < 1.5, np.mean(maha)
    assert 0.85 < np.mean(sigma0) < 1.15, sigma0


# ---------------------------------------------------------------------------------------------------
# the rotation model
# ---------------------------------------------------------------------------------------------------


def test_rotation_recovered_from_a_wrong_pole():
    rng, X, times, true, nominal, true_cams, nom_cams, vis = _sphere(5)
    oi, ol, px = _observe(true_cams, X, visible=vis)
    p = GeometryProblem(
        nom_cams,
        times,
        20.0,
        1e-3,
        X + rng.normal(0, 1.0, X.shape),
        100.0,
        oi,
        ol,
        px,
        np.eye(2),
        rotation=nominal,
    )
    sol = solve_geometry(p, device="cpu")
    assert sol.converged
    pole_err = math.degrees(math.acos(min(1.0, float(sol.rotation.pole @ true.pole))))
    start_err = math.degrees(math.acos(min(1.0, float(nominal.pole @ true.pole))))
    assert start_err > 0.99 and pole_err < 0.01, pole_err
    assert abs(sol.rotation.rate / true.rate - 1.0) < 1e-5
    assert sol.rotation_covariance.shape == (4, 4) and np.all(np.isfinite(sol.rotation_covariance))
    # without the rotation solve the pole error stays and the fit is poor
    fixed = solve_geometry(p, settings=SolveSettings(solve_rotation=False, outlier_px=None), device="cpu")
    assert fixed.chi2 > 1e3 * max(sol.chi2, 1e-6)


def test_rotation_with_landmark_priors_at_truth_returns_the_truth():
    rng, X, times, true, nominal, true_cams, nom_cams, vis = _sphere(6, n_img=12, n_lm=50)
    oi, ol, px = _observe(true_cams, X, visible=vis)
    p = GeometryProblem(nom_cams, times, 20.0, 1e-3, X, 10.0, oi, ol, px, np.eye(2), rotation=nominal)
    sol = solve_geometry(p, device="cpu")
    assert sol.converged
    assert np.degrees(np.arccos(min(1.0, sol.rotation.pole @ true.pole))) < 1e-6
    assert abs(_wrap(sol.rotation.phase - true.phase)) < 1e-8
    assert np.abs(sol.landmarks - X).max() < 1e-5
    assert _reprojection_error(sol.cameras, true_cams, X) < 1e-5


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


# ---------------------------------------------------------------------------------------------------
# outliers, degenerate cases, bad input
# ---------------------------------------------------------------------------------------------------


def test_outliers_are_rejected_without_bias():
    rng, X, cams = _terrain(7)
    oi, ol, px = _observe(cams, X, rng, 0.1)
    bad = rng.choice(len(oi), 5, replace=False)
    px_bad = px.copy()
    px_bad[bad] += rng.choice([-1.0, 1.0], (5, 2)) * 20.0 / math.sqrt(2)
    priors = [_perturb(c, rng, 5.0, 1e-3) for c in cams]
    common = (priors, np.zeros(len(cams)), 5.0, 1e-3, X + rng.normal(0, 5.0, X.shape), 5.0, oi, ol)
    sol = solve_geometry(GeometryProblem(*common, px_bad, np.eye(2) / 0.01), device="cpu")
    info = np.tile(np.eye(2) / 0.01, (len(oi), 1, 1))
    info[bad] = 0.0
    clean = solve_geometry(GeometryProblem(*common, px, info), device="cpu")
    rejected = np.flatnonzero(sol.obs_flags & OBS_OUTLIER)
    assert sorted(rejected.tolist()) == sorted(bad.tolist())
    assert sol.used.sum() == len(oi) - 5 and sol.rejection_rounds >= 1
    assert np.all(sol.image_flags[oi[bad]] & FLAG_OUTLIERS)
    np.testing.assert_allclose(sol.landmarks, clean.landmarks, atol=1e-6)
    assert _reprojection_error(sol.cameras, clean.cameras, X) < 1e-5
    assert np.abs(sol.residuals[bad]).max() > 10.0


def test_degenerate_cases_are_flagged_without_nan():
    rng, X, cams = _terrain(8, n_img=6, n_lm=20)
    X = np.vstack(
        [X, [[10.0, 20.0, 5.0], [-30.0, 5.0, 0.0], [0.0, 0.0, 9000.0]]]
    )  # 20: one image, 21: none, 22: behind
    oi, ol, px = _observe(cams, X[:20])
    lone = cams[0].project(X[20:21])[0, :2]
    cams.append(_camera([300.0, 0.0, 4000.0], [0.0, 0.0, 0.0]))  # image 6 sees one landmark only
    extra_img = cams[6].project(X[3:4])[0, :2]
    behind = [[500.0, 500.0]]
    oi = np.r_[oi, 0, 6, 1]
    ol = np.r_[ol, 20, 3, 22]
    px = np.vstack([px, lone, extra_img, behind])
    start = [_perturb(c, rng, 5.0, 1e-3) for c in cams]
    p = GeometryProblem(
        start, np.zeros(len(cams)), 25.0, 1e-3, X, np.inf, oi, ol, px, np.eye(2), prior_cameras=cams
    )
    sol = solve_geometry(p, device="cpu")
    assert sol.landmark_flags[20] & FLAG_FEW_OBSERVATIONS and sol.landmark_flags[21] & FLAG_FEW_OBSERVATIONS
    assert sol.landmark_flags[22] & FLAG_FEW_OBSERVATIONS
    assert sol.image_flags[6] & FLAG_FEW_OBSERVATIONS and not sol.image_flags[:6].any()
    assert not sol.landmark_flags[:20].any()
    assert sol.obs_flags[-3] & OBS_FROZEN and sol.obs_flags[-2] & OBS_FROZEN
    assert sol.obs_flags[-1] & OBS_BEHIND_CAMERA and not sol.used[-3:].any()
    np.testing.assert_array_equal(sol.landmarks[20:], X[20:])  # they keep their prior
    np.testing.assert_allclose(sol.cameras[6].position, cams[6].position)
    for arr in (
        sol.landmarks,
        sol.image_covariance,
        sol.landmark_covariance,
        sol.residuals,
        sol.image_rms_px,
        sol.landmark_rms_px,
    ):
        assert not np.isnan(arr).any()
    assert not any(np.isnan(c.position).any() or np.isnan(c.axes).any() for c in sol.cameras)
    assert np.isinf(sol.landmark_covariance[21, 0, 0]) and sol.landmark_covariance[21, 0, 1] == 0.0
    assert _reprojection_error(sol.cameras[:6], cams[:6], X[:20]) < 1e-6
    rep = residual_report(sol, landmark_names=[f"L{k:03d}" for k in range(len(X))])
    text = json.dumps(rep, allow_nan=False)
    assert '"few_observations"' in text and rep["landmarks"][21]["sigma_m"] == [None, None, None]
    assert rep["images"][6]["flags"] == ["few_observations"] and rep["n_used"] == len(oi) - 3


def test_a_free_gauge_is_refused():
    rng, X, cams = _terrain(9, n_img=4, n_lm=10)
    oi, ol, px = _observe(cams, X)
    p = GeometryProblem(cams, np.zeros(4), np.inf, np.inf, X, np.inf, oi, ol, px, np.eye(2))
    with pytest.raises(SpcwarpError, match="gauge"):
        solve_geometry(p, device="cpu")


@pytest.mark.parametrize(
    "change, message",
    [
        ({"sigma_position_m": -1.0}, "sigma_position_m"),
        ({"obs_information": np.array([[1.0, 0.5], [0.0, 1.0]])}, "symmetric"),
        ({"obs_information": -np.eye(2)}, "semi-definite"),
        ({"obs_image": np.full(20, 7)}, "obs_image"),
        ({"obs_pixel": np.full((20, 2), np.nan)}, "obs_pixel"),
        ({"times_s": [0.0]}, "times_s"),
    ],
)
def test_bad_input_raises_one_line(change, message):
    rng, X, cams = _terrain(9, n_img=2, n_lm=10)
    oi, ol, px = _observe(cams, X)
    args = dict(
        cameras=cams,
        times_s=np.zeros(2),
        sigma_position_m=1.0,
        sigma_pointing_rad=1e-3,
        landmarks=X,
        landmark_sigma_m=np.inf,
        obs_image=oi,
        obs_landmark=ol,
        obs_pixel=px,
        obs_information=np.eye(2),
    )
    args.update(change)
    with pytest.raises(SpcwarpError, match=message) as exc:
        GeometryProblem(**args)
    assert "\n" not in str(exc.value)


def test_ties_without_sigma_are_refused():
    rng, X, cams = _terrain(9, n_img=2, n_lm=10)
    oi, ol, px = _observe(cams, X)
    p = GeometryProblem(
        cams, np.zeros(2), 1.0, 1e-3, X, np.inf, oi, ol, px, np.eye(2), ties=Ties([0], [1], [[1.0, 0, 0]])
    )
    with pytest.raises(SpcwarpError, match="tie_sigma_m"):
        solve_geometry(p, device="cpu")
    sol = solve_geometry(p, settings=SolveSettings(tie_sigma_m=1.0), device="cpu")
    assert sol.tie_residuals_m.shape == (1, 3)


# ---------------------------------------------------------------------------------------------------
# ranges and ties
# ---------------------------------------------------------------------------------------------------


def _spread(X: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((X - X.mean(axis=0)) ** 2, axis=1))))


def test_ranges_fix_the_scale():
    rng, X, cams = _terrain(11)
    oi, ol, px = _observe(cams, X)
    scaled = [Camera(1.02 * c.position, c.axes, F, PITCH, SIZE, SIZE) for c in cams]  # nominal scale off 2 %
    k = np.argsort(np.linalg.norm(X[:, :2], axis=1))[: len(cams)]
    normal = np.tile([0.0, 0.0, 1.0], (len(cams), 1))
    true_range = np.array(
        [normal[i] @ (X[k[i]] - c.position) / (normal[i] @ c.axes[2]) for i, c in enumerate(cams)]
    )
    common = (scaled, np.zeros(len(cams)), 250.0, 1e-3, X, np.inf, oi, ol, px, np.eye(2))
    free = solve_geometry(GeometryProblem(*common), device="cpu")
    ranges = Ranges(np.arange(len(cams)), k, normal, true_range, 0.5)
    fixed = solve_geometry(GeometryProblem(*common, ranges=ranges), device="cpu")
    assert free.converged and fixed.converged
    assert abs(_spread(free.landmarks) / _spread(X) - 1.0) > 0.015
    assert abs(_spread(fixed.landmarks) / _spread(X) - 1.0) < 2e-4
    assert np.abs(fixed.range_residuals_m).max() < 0.05


def test_ties_reduce_the_position_error():
    """Known landmarks (control points): each image's position along the lateral/pointing correlation is
    weakly determined by the relief; ties between consecutive images average those errors down."""
    errs = {False: [], True: []}
    for seed in range(3):
        rng, X, cams = _terrain(20 + seed, n_img=10, n_lm=30)
        oi, ol, px = _observe(cams, X, rng, 0.1)
        priors = [_perturb(c, rng, 25.0, 5e-3) for c in cams]
        pos = np.array([c.position for c in cams])
        ties = Ties(np.arange(9), np.arange(1, 10), pos[1:] - pos[:-1], 0.05)
        for with_ties in (False, True):
            p = GeometryProblem(
                priors,
                np.zeros(10),
                25.0,
                5e-3,
                X,
                0.01,
                oi,
                ol,
                px,
                np.eye(2) / 0.01,
                ties=ties if with_ties else None,
            )
            sol = solve_geometry(p, device="cpu")
            est = np.array([c.position for c in sol.cameras])
            errs[with_ties].append(np.sqrt(np.mean(np.sum((est - pos) ** 2, axis=1))))
    assert np.mean(errs[True]) < 0.6 * np.mean(errs[False]), errs


def test_extra_rows_match_finite_differences():
    """Pointing priors, ties, overlaps and ranges (with the rotation partials) against central differences."""
    rng, X, times, true, nominal, true_cams, nom_cams, vis = _sphere(3, n_img=6, n_lm=40)
    oi, ol, px = _observe(true_cams, X, rng, 0.3, vis)
    rot = np.stack([nominal.rotation(t) for t in times])
    start = [_perturb(c, rng, 20.0, 3e-3) for c in nom_cams]
    p_in = np.einsum("nij,nj->ni", rot, [c.position for c in start])
    a_in = np.array([c.axes for c in start]) @ np.swapaxes(rot, 1, 2)
    X0 = X + rng.normal(0, 3.0, X.shape)
    seen = np.flatnonzero(np.bincount(ol, minlength=len(X)) >= 2)
    lm_r = [int(ol[oi == i][0]) for i in range(3)]
    normals = X[lm_r] / 1000.0 + [[0.1, 0.0, 0.0], [0.0, -0.1, 0.0], [0.05, 0.05, 0.0]]
    ranges = Ranges([0, 1, 2], lm_r, normals, [3000.0, 3100.0, 2900.0], 1.0)
    overlaps = Overlaps(seen[[0]], seen[[1]], [[0.3, 0.4, 0.5]], [0.7], 0.2)
    ties = Ties([0, 2], [1, 4], [[100.0, 50.0, 0.0], [0.0, 30.0, -20.0]], 2.0)

    def system(p_in, a_in, X0, spin):
        r = np.stack([spin.rotation(t) for t in times])
        cams = [Camera(r[i].T @ p_in[i], a_in[i] @ r[i], F, PITCH, SIZE, SIZE) for i in range(len(times))]
        priors = [
            Camera(r[i].T @ c.position, c.axes @ r[i], F, PITCH, SIZE, SIZE) for i, c in enumerate(true_cams)
        ]
        prob = GeometryProblem(
            cams,
            times,
            20.0,
            1e-3,
            X0,
            np.inf,
            oi,
            ol,
            px,
            np.eye(2),
            prior_cameras=priors,
            ties=ties,
            overlaps=overlaps,
            ranges=ranges,
            rotation=spin,
        )
        return normal_system(prob, device="cpu")

    base = system(p_in, a_in, X0, nominal)
    n_img = len(times)
    assert base.n_images_solved == n_img and base.n_rotation == 4
    n_rows = base.extra_jacobian.shape[0]
    assert n_rows == 6 * n_img + 6 + 1 + 3  # position and pointing priors, ties, overlap, ranges
    jac = base.extra_jacobian.toarray()
    rows = np.arange(3 * n_img, n_rows)  # the position-prior rows are trivially linear

    def check(col, make, h):
        num = -(make(h).extra_residual - make(-h).extra_residual) / (2 * h)
        np.testing.assert_allclose(
            num[rows], jac[rows, col], rtol=1e-5, atol=1e-6 * np.abs(jac[rows, col]).max() + 1e-9
        )

    for i in (0, 2):
        s = int(base.image_slot[i])
        for c in range(3):

            def pos(h, i=i, c=c):
                q = p_in.copy()
                q[i, c] += h
                return system(q, a_in, X0, nominal)

            def att(h, i=i, c=c):
                a = a_in.copy()
                a[i] = a[i] @ Rotation.from_rotvec(h * np.eye(3)[c]).as_matrix().T
                return system(p_in, a, X0, nominal)

            check(6 * s + c, pos, 1e-3)
            check(6 * s + 3 + c, att, 1e-6)
    for k in (lm_r[0], int(seen[1])):
        q = int(base.landmark_slot[k])
        for c in range(3):

            def lm(h, k=k, c=c):
                x = X0.copy()
                x[k, c] += h
                return system(p_in, a_in, x, nominal)

            check(base.n_reduced + 3 * q + c, lm, 1e-3)
    epoch = float(times.mean())
    ra, dec = (math.radians(v) for v in nominal.ra_dec_deg)

    def spin(dra=0.0, ddec=0.0, drate=0.0, dphase=0.0):
        pole = [
            math.cos(dec + ddec) * math.cos(ra + dra),
            math.cos(dec + ddec) * math.sin(ra + dra),
            math.sin(dec + ddec),
        ]
        return Spin(
            pole, nominal.rate + drate, nominal.phase + dphase - drate * epoch
        )  # phase at the epoch held

    c0 = 6 * n_img
    check(c0 + 0, lambda h: system(p_in, a_in, X0, spin(dra=h)), 1e-7)
    check(c0 + 1, lambda h: system(p_in, a_in, X0, spin(ddec=h)), 1e-7)
    check(c0 + 2, lambda h: system(p_in, a_in, X0, spin(drate=h)), 1e-11)
    check(c0 + 3, lambda h: system(p_in, a_in, X0, spin(dphase=h)), 1e-7)
