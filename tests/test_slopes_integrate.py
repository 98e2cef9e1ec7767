"""Per-pixel solve followed by height integration on a synthetic map: brightness rendered from an analytic
surface with reflectance_reference, solved from flat nominal heights, integrated back, scored against truth."""

from __future__ import annotations

import numpy as np
import pytest

from spcwarp.core.reference import reflectance_reference
from spcwarp.lmap import slopes as S
from spcwarp.lmap.integrate import integrate_heights


def surface(q: int, s: float):
    """Gaussian hill plus a smooth crater; heights, slopes (t1 along columns, t2 along rows), albedo."""
    x = np.arange(-q, q + 1) * s
    x1, x2 = np.meshgrid(x, x)
    h = 6.0 * np.exp(-((x1 - 8) ** 2 + (x2 + 5) ** 2) / (2 * 9.0**2))
    t1 = -(x1 - 8) / 9.0**2 * h
    t2 = -(x2 + 5) / 9.0**2 * h
    u = ((x1 + 10) ** 2 + (x2 - 8) ** 2) / 8.0**2
    hc = 3.0 * (u - 1) * np.exp(-(u**2))
    fu = 3.0 * np.exp(-(u**2)) * (1 - 2 * u * (u - 1))
    h, t1, t2 = h + hc, t1 + fu * 2 * (x1 + 10) / 8.0**2, t2 + fu * 2 * (x2 - 8) / 8.0**2
    albedo = 1.0 + 0.15 * np.sin(x1 / 7.0) * np.cos(x2 / 5.0)
    return h, np.stack([t1, t2], -1), albedo / albedo.mean()


def campaign(rng, k: int):
    az = np.linspace(0, 2 * np.pi, k, endpoint=False)
    inc = np.radians(rng.uniform(30, 70, k))
    sun = np.stack([np.sin(inc) * np.cos(az), np.sin(inc) * np.sin(az), np.cos(inc)], -1)
    eaz = rng.uniform(0, 2 * np.pi, k)
    emi = np.radians(rng.uniform(0, 40, k))
    view = np.stack([np.sin(emi) * np.cos(eaz), np.sin(emi) * np.sin(eaz), np.cos(emi)], -1)
    return sun, view


def render(sun, view, t, a, gain, bg, n):
    k = sun.shape[0]
    v = np.broadcast_to(view[:, None, None, :], (k, n, n, 3))
    nn = np.sqrt(1 + t[..., 0] ** 2 + t[..., 1] ** 2)
    mu0 = (sun[:, None, None, 2] - sun[:, None, None, 0] * t[..., 0] - sun[:, None, None, 1] * t[..., 1]) / nn
    mu = (v[..., 2] - v[..., 0] * t[..., 0] - v[..., 1] * t[..., 1]) / nn
    alpha = np.arccos(np.clip(np.sum(sun[:, None, None, :] * v, -1), -1, 1))
    e = gain[:, None, None] * a * reflectance_reference(0, mu0, mu, alpha) + bg[:, None, None]
    return e, (mu0 > 0) & (mu > 0), v


@pytest.mark.parametrize("noise", [0.0, 0.01])
def test_solve_then_integrate_recovers_surface(device, noise):
    rng = np.random.default_rng(40)
    q, s, k = 24, 1.0, 16
    n = 2 * q + 1
    h, t, a = surface(q, s)
    sun, view = campaign(rng, k)
    gain, bg = rng.uniform(0.8, 1.2, k), np.zeros(k)
    e, valid, v = render(sun, view, t, a, gain, bg, n)
    sigma = np.full(e.shape, max(noise, 1e-3))
    e = e + rng.normal(scale=noise, size=e.shape) if noise else e
    sol = S.solve_slopes_albedo(
        e, sigma, valid, sun, v, np.zeros((n, n, 2)), np.ones((n, n)), gain, bg, device=device
    )
    assert np.all(sol.flags == 0)
    res = integrate_heights(sol.slopes, scale=s, h0=np.full((n, n), h.mean()), device=device)
    assert res.converged.all()
    err = res.heights - h
    if noise == 0:
        assert np.abs(sol.slopes - t).max() < 1e-5
        assert np.abs(sol.albedo - a).max() < 1e-5
        # Eq. 5 (trapezoidal slopes) on this 9 m-wide hill and 8 m crater: O(s^2) discretisation error
        assert np.abs(err).max() < 0.02 * np.ptp(h)
    else:
        # normalised slope errors are unit-variance: the formal sigma is right
        z = (sol.slopes - t) / sol.sigma[..., :2]
        assert np.sqrt(np.mean(z**2)) == pytest.approx(1.0, abs=0.08)
        assert np.mean(sol.chi2) == pytest.approx(1.0, abs=0.05)
        assert np.sqrt(np.mean(err**2)) < 0.1 * s
        assert np.sqrt(np.mean((sol.albedo - a) ** 2)) < 0.01
