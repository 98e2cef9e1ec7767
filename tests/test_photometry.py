"""Photometric models (SPEC.md section 3): Warp implementation vs float64 reference, closed forms, partials."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from spcwarp.core.photometry import MODELS, model_id, reflectance
from spcwarp.core.reference import reflectance_reference


def _samples(n: int, seed: int):
    rng = np.random.default_rng(seed)
    mu0 = rng.uniform(-0.2, 1.0, n)
    mu = rng.uniform(-0.2, 1.0, n)
    alpha = rng.uniform(0.0, np.pi * 0.9, n)
    return mu0, mu, alpha


@pytest.mark.parametrize("name", list(MODELS))
def test_kernel_matches_reference(device, name):
    mu0, mu, alpha = _samples(2000, 7)
    arrs = [wp.array(x.astype(np.float32), dtype=float, device=device) for x in (mu0, mu, alpha)]
    got = reflectance(name, *arrs).numpy()
    ref = reflectance_reference(MODELS[name], mu0, mu, alpha)
    np.testing.assert_allclose(got[:, 0], ref, atol=2e-6, rtol=2e-5)
    assert np.isfinite(got).all()
    # unlit or unseen: exactly zero, never NaN
    dark = (mu0 <= 0) | (mu <= 0)
    assert np.all(got[dark] == 0.0)


@pytest.mark.parametrize("name", list(MODELS))
def test_partials_match_finite_differences(device, name):
    rng = np.random.default_rng(8)
    mu0 = rng.uniform(0.1, 0.95, 500)
    mu = rng.uniform(0.1, 0.95, 500)
    alpha = rng.uniform(0.05, 2.0, 500)
    arrs = [wp.array(x.astype(np.float32), dtype=float, device=device) for x in (mu0, mu, alpha)]
    got = reflectance(name, *arrs).numpy()
    h = 1e-6
    m = MODELS[name]
    d0 = (reflectance_reference(m, mu0 + h, mu, alpha) - reflectance_reference(m, mu0 - h, mu, alpha)) / (
        2 * h
    )
    d1 = (reflectance_reference(m, mu0, mu + h, alpha) - reflectance_reference(m, mu0, mu - h, alpha)) / (
        2 * h
    )
    np.testing.assert_allclose(got[:, 1], d0, atol=1e-5)
    np.testing.assert_allclose(got[:, 2], d1, atol=1e-5)


def test_closed_forms():
    mu0, mu, alpha = 0.6, 0.8, np.radians(30.0)
    assert reflectance_reference(MODELS["lambert"], mu0, mu, alpha) == pytest.approx(0.6)
    assert reflectance_reference(MODELS["lommel-seeliger"], mu0, mu, alpha) == pytest.approx(0.6 / 1.4)
    L = np.exp(-0.5)  # alpha / 60 deg = 0.5
    assert reflectance_reference(MODELS["gaskell"], mu0, mu, alpha) == pytest.approx(
        (1 - L) * 0.6 + L * 0.6 / 1.4
    )
    a = 30.0
    Lm = 1 - 0.019 * a + 2.42e-4 * a**2 - 1.46e-6 * a**3
    assert reflectance_reference(MODELS["lunar-lambert"], mu0, mu, alpha) == pytest.approx(
        (1 - Lm) * 0.6 + 2 * Lm * 0.6 / 1.4
    )


def test_unknown_model_name_is_rejected():
    with pytest.raises(ValueError, match="unknown photometric model 'hapke'"):
        model_id("hapke")
    assert model_id("Lunar_Lambert") == MODELS["lunar-lambert"]
