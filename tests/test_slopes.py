"""Per-pixel slope/albedo solve: synthetic truth, kernel vs float64 reference, adversarial inputs,
noise statistics (chi2 and formal covariance vs Monte-Carlo scatter), gain/background refit."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from spcwarp.core.photometry import MODELS
from spcwarp.core.reference import reflectance_reference
from spcwarp.lmap import reference as lref
from spcwarp.lmap import slopes as S


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def geometry(rng, n, k):
    """Sun from k azimuths (incidence 30-70 deg), views with emission 0-40 deg, per-pixel jitter."""
    az = np.linspace(0, 2 * np.pi, k, endpoint=False) + rng.uniform(0, 0.3, k)
    inc = np.radians(rng.uniform(30, 70, k))
    sun = np.stack([np.sin(inc) * np.cos(az), np.sin(inc) * np.sin(az), np.cos(inc)], -1)
    eaz = rng.uniform(0, 2 * np.pi, k)
    emi = np.radians(rng.uniform(0, 40, k))
    e0 = np.stack([np.sin(emi) * np.cos(eaz), np.sin(emi) * np.sin(eaz), np.cos(emi)], -1)
    view = unit(e0[:, None, None, :] + rng.normal(scale=0.01, size=(k, n, n, 3)))
    return sun, view


def render(model, sun, view, t, a, gain, bg):
    """Float64 brightness from reflectance_reference, and the lit-and-seen mask."""
    nn = np.sqrt(1 + t[..., 0] ** 2 + t[..., 1] ** 2)
    s = sun[..., :, None, None, :]
    mu0 = (s[..., 2] - s[..., 0] * t[..., None, :, :, 0] - s[..., 1] * t[..., None, :, :, 1]) / nn[
        ..., None, :, :
    ]
    mu = (view[..., 2] - view[..., 0] * t[..., None, :, :, 0] - view[..., 1] * t[..., None, :, :, 1]) / nn[
        ..., None, :, :
    ]
    alpha = np.arccos(np.clip(np.sum(s * view, -1), -1, 1))
    e = (
        gain[..., None, None] * a[..., None, :, :] * reflectance_reference(model, mu0, mu, alpha)
        + bg[..., None, None]
    )
    return e, (mu0 > 0) & (mu > 0)


def synth(rng, *, n=7, k=12, model=0, noise=0.0):
    sun, view = geometry(rng, n, k)
    t = rng.uniform(-0.3, 0.3, (n, n, 2))
    a = rng.uniform(0.8, 1.2, (n, n))
    gain = rng.uniform(0.5, 2.0, k)
    bg = rng.uniform(0, 0.02, k)
    e, valid = render(model, sun, view, t, a, gain, bg)
    sigma = np.full(e.shape, noise if noise > 0 else 0.01)
    if noise > 0:
        e = e + rng.normal(scale=noise, size=e.shape)
    d = dict(brightness=e, sigma=sigma, valid=valid, sun=sun, view=view)
    return d, t, a, gain, bg


def args(d, t0, a0, gain, bg):
    return [d["brightness"], d["sigma"], d["valid"], d["sun"], d["view"], t0, a0, gain, bg]


@pytest.mark.parametrize("model", list(MODELS))
def test_recovers_truth_without_noise(device, model):
    rng = np.random.default_rng(MODELS[model])
    d, t, a, gain, bg = synth(rng, model=MODELS[model], k=10)
    a_in = args(d, np.zeros_like(t), np.ones_like(a), gain, bg)
    sol = S.solve_slopes_albedo(*a_in, model=model, device=device)
    assert np.all(sol.flags == 0)
    assert np.abs(sol.slopes - t).max() < 1e-5
    assert np.abs(sol.albedo - a).max() < 1e-5
    assert np.all(sol.n_valid == d["valid"].sum(axis=0))
    ref = lref.solve_slopes_albedo_reference(*a_in, model=model)
    assert np.all(ref.flags == 0)
    assert np.abs(ref.slopes - t).max() < 1e-9 and np.abs(ref.albedo - a).max() < 1e-9


def test_kernel_matches_reference_with_noise(device):
    rng = np.random.default_rng(11)
    d, t, a, gain, bg = synth(rng, n=9, k=20, noise=0.01)
    a_in = args(d, t + rng.normal(scale=0.05, size=t.shape), np.ones_like(a), gain, bg)
    sol = S.solve_slopes_albedo(*a_in, device=device)
    ref = lref.solve_slopes_albedo_reference(*a_in)
    np.testing.assert_array_equal(sol.flags, ref.flags)
    np.testing.assert_allclose(sol.slopes, ref.slopes, atol=2e-5)
    np.testing.assert_allclose(sol.albedo, ref.albedo, atol=2e-5)
    np.testing.assert_allclose(sol.covariance, ref.covariance, rtol=1e-3, atol=1e-9)
    np.testing.assert_allclose(sol.chi2, ref.chi2, rtol=1e-3)


def test_many_maps_in_one_launch(device):
    rng = np.random.default_rng(12)
    maps = [synth(rng, n=5, k=8) for _ in range(3)]
    stack = {key: np.stack([m[0][key] for m in maps]) for key in maps[0][0]}
    t = np.stack([m[1] for m in maps])
    gain = np.stack([m[3] for m in maps])
    bg = np.stack([m[4] for m in maps])
    sol = S.solve_slopes_albedo(
        *args(stack, np.zeros_like(t), np.ones(t.shape[:-1]), gain, bg), device=device
    )
    assert sol.slopes.shape == (3, 5, 5, 2) and sol.covariance.shape == (3, 5, 5, 3, 3)
    for i, (d, ti, ai, gi, bi) in enumerate(maps):
        one = S.solve_slopes_albedo(*args(d, np.zeros_like(ti), np.ones_like(ai), gi, bi), device=device)
        np.testing.assert_array_equal(sol.slopes[i], one.slopes)
        np.testing.assert_allclose(sol.albedo[i], ai, atol=1e-5)


def test_adversarial_inputs_flag_and_never_nan(device):
    rng = np.random.default_rng(13)
    n, k = 6, 8
    d, t, a, gain, bg = synth(rng, n=n, k=k)
    t0 = rng.uniform(-0.1, 0.1, (n, n, 2))
    a0 = np.full((n, n), 0.9)
    e = d["brightness"].copy()
    valid = d["valid"].copy()
    sigma = d["sigma"].copy()
    view = d["view"].copy()
    sun = d["sun"].copy()
    valid[:, 0, :] = False  # row 0: no valid sample
    valid[2:, 1, :] = False  # row 1: two valid samples
    e[:, 2, 0] = np.nan  # pixel (row 2, col 0): NaN brightness -> those samples unused
    sigma[:, 2, 1] = 0.0  # sigma 0 -> unused
    e[:, 2, 2] = np.inf
    sun[:] = sun[0]  # one Sun direction and one view for every image: rank 1
    view[:] = view[0]
    sol = S.solve_slopes_albedo(e, sigma, valid, sun, view, t0, a0, gain, bg, device=device)
    for f in (sol.slopes, sol.albedo, sol.covariance, sol.chi2):
        assert np.all(np.isfinite(f))
    assert np.all(sol.flags[0] == S.FLAG_FEW_SAMPLES) and np.all(sol.n_valid[0] == 0)
    assert np.all(sol.flags[1] == S.FLAG_FEW_SAMPLES) and np.all(sol.n_valid[1] == 2)
    assert np.all(sol.flags[2, :3] == S.FLAG_FEW_SAMPLES)
    assert np.all(sol.flags[3:] == S.FLAG_ILL_CONDITIONED)
    # flagged pixels keep the nominal values and carry no covariance
    np.testing.assert_array_equal(sol.slopes, t0.astype(np.float32))
    np.testing.assert_array_equal(sol.albedo, a0.astype(np.float32))
    assert np.all(sol.covariance == 0) and np.all(sol.chi2 == 0)
    ref = lref.solve_slopes_albedo_reference(e, sigma, valid, sun, view, t0, a0, gain, bg)
    np.testing.assert_array_equal(ref.flags, sol.flags)


def test_zero_brightness_and_zero_geometry_stay_finite(device):
    n, k = 4, 5
    zeros = np.zeros((k, n, n))
    sun = np.tile([0.0, 0.0, 1.0], (k, 1))
    view = np.zeros((k, n, n, 3))  # degenerate view vectors: cos e = 0, R = 0
    sol = S.solve_slopes_albedo(
        zeros, np.ones_like(zeros), np.ones_like(zeros, bool), sun, view, np.zeros((n, n, 2)), np.ones((n, n)),
        np.ones(k), np.zeros(k), device=device,
    )  # fmt: skip
    assert np.all(sol.flags == S.FLAG_ILL_CONDITIONED)
    assert np.all(np.isfinite(sol.slopes)) and np.all(sol.albedo == 1.0)
    # all-zero brightness with a good geometry: albedo driven towards 0, never negative or NaN
    rng = np.random.default_rng(14)
    sun, view = geometry(rng, n, 10)
    z = np.zeros((10, n, n))
    sol = S.solve_slopes_albedo(
        z, np.full_like(z, 0.01), np.ones_like(z, bool), sun, view, np.zeros((n, n, 2)), np.ones((n, n)),
        np.ones(10), np.zeros(10), device=device,
    )  # fmt: skip
    assert np.all(np.isfinite(sol.slopes)) and np.all(np.isfinite(sol.albedo)) and np.all(sol.albedo > 0)


def test_noise_statistics_chi2_and_covariance(device):
    """One pixel geometry, 600 noise realisations solved as 600 maps in one launch."""
    rng = np.random.default_rng(15)
    k, reps, noise = 16, 600, 0.004
    sun, view = geometry(rng, 1, k)
    t = np.array([[[0.15, -0.1]]])
    a = np.array([[1.05]])
    gain, bg = np.full(k, 1.0), np.full(k, 0.01)
    e, valid = render(0, sun, view, t, a, gain, bg)
    assert valid.all()
    en = e[None] + rng.normal(scale=noise, size=(reps, *e.shape))
    sol = S.solve_slopes_albedo(
        en, np.full(en.shape, noise), np.ones(en.shape, bool), np.broadcast_to(sun, (reps, k, 3)),
        np.broadcast_to(view, (reps, *view.shape)), np.zeros((reps, 1, 1, 2)), np.ones((reps, 1, 1)),
        np.broadcast_to(gain, (reps, k)), np.broadcast_to(bg, (reps, k)), device=device,
    )  # fmt: skip
    assert np.all(sol.flags == 0)
    est = np.concatenate([sol.slopes[:, 0, 0], sol.albedo[:, 0, 0, None]], axis=1)  # (reps, 3)
    # unbiased to within the Monte-Carlo error
    formal = np.sqrt(np.diagonal(sol.covariance[:, 0, 0], axis1=-2, axis2=-1)).mean(axis=0)
    truth = np.array([0.15, -0.1, 1.05])
    assert np.all(np.abs(est.mean(axis=0) - truth) < 4 * formal / np.sqrt(reps))
    # formal sigma matches the scatter (std error of a std with 600 samples ~3 %)
    scatter = est.std(axis=0, ddof=1)
    np.testing.assert_allclose(scatter / formal, 1.0, atol=0.12)
    # full covariance: correlation coefficients too
    emp = np.cov(est.T)
    form = sol.covariance[:, 0, 0].mean(axis=0)
    corr = lambda c: c / np.sqrt(np.outer(np.diag(c), np.diag(c)))  # noqa: E731
    np.testing.assert_allclose(corr(emp), corr(form), atol=0.1)
    # reduced chi2 averages to 1 (dof = 13 per pixel)
    assert sol.chi2.mean() == pytest.approx(1.0, abs=0.05)
    np.testing.assert_allclose(sol.sigma[:, 0, 0].mean(axis=0), formal, rtol=1e-6)


def test_gain_background_recovered_from_truth(device):
    rng = np.random.default_rng(16)
    d, t, a, gain, bg = synth(rng, n=9, k=12)
    g, b = S.estimate_gain_background(
        d["brightness"], d["sigma"], d["valid"], d["sun"], d["view"], t, a, device=device
    )
    np.testing.assert_allclose(g, gain, rtol=1e-4)
    np.testing.assert_allclose(b, bg, atol=1e-5)
    # Phi >= 0: a negative best-fit background is clipped and Lambda refitted alone
    e = d["brightness"] - 0.05
    g2, b2 = S.estimate_gain_background(e, d["sigma"], d["valid"], d["sun"], d["view"], t, a, device=device)
    assert np.all(b2 == 0) and np.all(np.isfinite(g2))
    # no usable sample in an image: keeps the previous values
    valid = d["valid"].copy()
    valid[3] = False
    g3, b3 = S.estimate_gain_background(
        d["brightness"], d["sigma"], valid, d["sun"], d["view"], t, a, gain0=np.full(12, 7.0),
        background0=np.full(12, 0.5), device=device,
    )  # fmt: skip
    assert g3[3] == 7.0 and b3[3] == 0.5
    np.testing.assert_allclose(np.delete(g3, 3), np.delete(gain, 3), rtol=1e-4)


def test_normalize_albedo():
    rng = np.random.default_rng(17)
    a = rng.uniform(0.5, 2, (2, 5, 5))
    g = rng.uniform(0.5, 2, (2, 4))
    mask = rng.random((2, 5, 5)) < 0.7
    an, gn = S.normalize_albedo(a, g, mask=mask)
    for m in range(2):
        assert an[m][mask[m]].mean() == pytest.approx(1.0)
    np.testing.assert_allclose(an[:, :, :, None] * gn[:, None, None, :], a[..., None] * g[:, None, None, :])


def test_alternation_recovers_per_image_gains(device):
    """Wrong gains (+-20 % per image): the alternation with the map tilt from the nominal slopes and
    Phi held recovers gains, slopes and albedo; with the tilt left free the gain errors turn into tilt."""
    rng = np.random.default_rng(18)
    d, t, a, gain, bg = synth(rng, n=11, k=14)
    a = a / a.mean()  # truth normalised to mean 1
    d["brightness"], _ = render(0, d["sun"], d["view"], t, a, gain, np.zeros_like(bg))
    g0 = gain * rng.uniform(0.8, 1.2, gain.size)
    t0 = np.zeros_like(t) + t.mean(axis=(0, 1))  # nominal heights: flat, with the right mean tilt
    a_in = args(d, t0, np.ones_like(a), g0, np.zeros_like(bg))
    res = S.solve_photometry(*a_in, rounds=5, fit_background=False, device=device)
    sol = res.solution
    assert np.all(sol.flags == 0) and res.rounds == 5
    assert sol.albedo.mean() == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(res.gain, gain, rtol=1e-5)
    assert np.all(res.background == 0)
    assert np.abs(sol.slopes - t).max() < 1e-5 and np.abs(sol.albedo - a).max() < 1e-5
    # background refit too: a much better fit than the first solve, Phi >= 0, but Phi is weakly determined
    res_b = S.solve_photometry(*a_in, rounds=5, device=device)
    first = S.solve_photometry(*a_in, rounds=0, device=device)
    assert res_b.solution.chi2.mean() < 1e-3 * first.solution.chi2.mean()
    assert np.all(res_b.background >= 0)
    assert np.abs(res_b.solution.slopes - t).max() < 0.02
    # free tilt: the solved map tilts to absorb the gain errors
    free = S.solve_photometry(*a_in, rounds=5, fit_background=False, tilt="free", device=device)
    tilt_err = np.abs(free.solution.slopes.mean(axis=(0, 1)) - t.mean(axis=(0, 1))).max()
    assert tilt_err > 10 * np.abs(sol.slopes.mean(axis=(0, 1)) - t.mean(axis=(0, 1))).max()


def test_alternation_keeps_truth_fixed(device):
    rng = np.random.default_rng(22)
    d, t, a, gain, bg = synth(rng, n=9, k=12)
    a = a / a.mean()
    d["brightness"], _ = render(0, d["sun"], d["view"], t, a, gain, bg)
    res = S.solve_photometry(*args(d, t, a, gain * 1.3, bg), rounds=3, device=device)
    np.testing.assert_allclose(res.gain, gain, rtol=1e-5)
    np.testing.assert_allclose(res.background, bg, atol=1e-6)
    assert np.abs(res.solution.slopes - t).max() < 1e-5


def test_predict_brightness_matches_reference(device):
    rng = np.random.default_rng(19)
    for model in MODELS.values():
        d, t, a, gain, bg = synth(rng, n=5, k=6, model=model)
        pred = S.predict_brightness(d["sun"], d["view"], t, a, gain, bg, model=model, device=device)
        np.testing.assert_allclose(pred, d["brightness"], atol=2e-6)


def test_warp_arrays_in_warp_arrays_out(device):
    rng = np.random.default_rng(20)
    d, t, a, gain, bg = synth(rng, n=5, k=8)

    def w(x, dt):
        return wp.array(
            np.ascontiguousarray(x, dtype=np.uint8 if dt == wp.uint8 else np.float32), dtype=dt, device=device
        )

    sol = S.solve_slopes_albedo(
        w(d["brightness"][None], wp.float32), w(d["sigma"][None], wp.float32), w(d["valid"][None], wp.uint8),
        w(d["sun"][None], wp.vec3), w(d["view"][None], wp.vec3), np.zeros((5, 5, 2)), np.ones((5, 5)), gain, bg,
    )  # fmt: skip
    assert isinstance(sol.slopes, wp.array) and sol.slopes.shape == (1, 25)
    assert str(sol.slopes.device) == device
    np.testing.assert_allclose(sol.slopes.numpy().reshape(5, 5, 2), t, atol=1e-5)


def test_bad_input_messages():
    rng = np.random.default_rng(21)
    d, t, a, gain, bg = synth(rng, n=4, k=5)
    good = args(d, np.zeros_like(t), np.ones_like(a), gain, bg)
    with pytest.raises(ValueError, match="min_valid"):
        S.solve_slopes_albedo(*good, min_valid=2)
    bad = list(good)
    bad[3] = d["sun"] * 2
    with pytest.raises(ValueError, match="sun"):
        S.solve_slopes_albedo(*bad)
    bad = list(good)
    bad[4] = d["view"][:, :3]
    with pytest.raises(ValueError, match="view"):
        S.solve_slopes_albedo(*bad)
    bad = list(good)
    bad[6] = np.full_like(a, np.nan)
    with pytest.raises(ValueError, match="albedo0"):
        S.solve_slopes_albedo(*bad)
    with pytest.raises(ValueError, match="unknown photometric model"):
        S.solve_slopes_albedo(*good, model="hapke")


def test_per_image_photometric_models(device):
    rng = np.random.default_rng(23)
    n, k = 6, 12
    sun, view = geometry(rng, n, k)
    t = rng.uniform(-0.3, 0.3, (n, n, 2))
    a = rng.uniform(0.8, 1.2, (n, n))
    gain, bg = rng.uniform(0.5, 2.0, k), np.zeros(k)
    models = ["gaskell", "lambert", "lunar-lambert", "lommel-seeliger"] * 3
    e = np.empty((k, n, n))
    for i, name in enumerate(models):
        e[i : i + 1], valid_i = render(
            MODELS[name], sun[i : i + 1], view[i : i + 1], t, a, gain[i : i + 1], bg[:1]
        )
    d = dict(brightness=e, sigma=np.full(e.shape, 0.01), valid=np.ones(e.shape, bool), sun=sun, view=view)
    a_in = args(d, np.zeros_like(t), np.ones_like(a), gain, bg)
    sol = S.solve_slopes_albedo(*a_in, model=models, device=device)
    assert np.all(sol.flags == 0) and np.abs(sol.slopes - t).max() < 1e-5
    ref = lref.solve_slopes_albedo_reference(*a_in, model=[MODELS[x] for x in models])
    assert np.abs(ref.slopes - t).max() < 1e-9
    # one model for all images is then wrong for most of them
    wrong = S.solve_slopes_albedo(*a_in, model="lambert", device=device)
    assert np.abs(wrong.slopes - t).max() > 1e-3
    pred = S.predict_brightness(sun, view, t, a, gain, bg, model=models, device=device)
    np.testing.assert_allclose(pred, e, atol=2e-6)
    with pytest.raises(ValueError, match="model"):
        S.solve_slopes_albedo(*a_in, model=models[:5], device=device)
    with pytest.raises(ValueError, match="model"):
        S.solve_slopes_albedo(*a_in, model=9, device=device)
