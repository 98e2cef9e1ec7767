"""Sensor model kernel: noise statistics, seeding, quantisation and saturation, against the float64 model."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from spcwarp.core.runtime import devices
from spcwarp.io.images import SensorModel
from spcwarp.render.sensor import apply_sensor, apply_sensor_device, image_seed

N = 256  # 65536 pixels per level: the sample mean has sigma ~ sqrt(var / 65536)


@pytest.mark.parametrize("signal", [0.0, 0.002, 0.05, 0.6])
def test_noise_statistics_match_model(device, signal):
    """Mean = gain a R + background and variance = read^2 + mean / (e/DN) + 1/12, within sampling error."""
    sensor = SensorModel(
        gain=3000.0, background=20.0, read_noise=1.5, electrons_per_dn=8.0, bit_depth=14, seed=5
    )
    dn = apply_sensor(np.full((N, N), signal, np.float32), sensor, device=device).astype(np.float64)
    m = float(sensor.expected_dn(signal))
    var = float(sensor.sigma(m) ** 2)
    n = dn.size
    assert abs(dn.mean() - m) < 5.0 * np.sqrt(var / n)
    # variance of the sample variance ~ 2 var^2 / n (Gaussian-like); 6 sigma
    assert abs(dn.var() - var) < 6.0 * var * np.sqrt(2.0 / n)
    assert np.all(dn == np.rint(dn))


def test_low_count_poisson(device):
    """At a few electrons per pixel the shot noise is Poisson (mean = variance in electrons, P(0) = e^-lam)."""
    sensor = SensorModel(gain=1.0, background=0.0, read_noise=0.0, electrons_per_dn=1.0, bit_depth=16, seed=1)
    lam = 3.0
    dn = apply_sensor(np.full((N, N), lam, np.float32), sensor, device=device).astype(np.float64)
    n = dn.size
    assert abs(dn.mean() - lam) < 5 * np.sqrt(lam / n)
    assert abs(dn.var() - lam) < 6 * lam * np.sqrt(2.0 / n) * 1.5
    p0 = (dn == 0).mean()
    assert abs(p0 - np.exp(-lam)) < 5 * np.sqrt(np.exp(-lam) / n)


def test_same_seed_identical_different_seed_differs(device):
    sensor = SensorModel(seed=42)
    rad = np.random.default_rng(0).uniform(0, 0.5, (64, 80)).astype(np.float32)
    a = apply_sensor(rad, sensor, device=device)
    b = apply_sensor(rad, sensor, device=device)
    c = apply_sensor(rad, sensor, seed=43, device=device)
    np.testing.assert_array_equal(a, b)
    assert (a != c).mean() > 0.5
    # the noise of a pixel depends only on the seed and its index: a sub-image of a wider render
    # with the same width gives the same rows
    rows = apply_sensor(rad[:16], sensor, device=device)
    np.testing.assert_array_equal(rows, a[:16])


@pytest.mark.skipif("cuda:0" not in devices(), reason="needs a CUDA device to compare with the CPU")
def test_same_seed_same_image_on_cpu_and_cuda():
    sensor = SensorModel(seed=7)
    rad = np.random.default_rng(1).uniform(0, 0.5, (128, 128)).astype(np.float32)
    a = apply_sensor(rad, sensor, device="cpu").astype(np.int64)
    b = apply_sensor(rad, sensor, device="cuda:0").astype(np.int64)
    # the same random stream on both devices: identical up to the last-ulp differences of the devices'
    # exp/log/sqrt, which can flip a rounding or a rejection step of the Poisson sampler in some pixels
    # (measured on an H100: 99.5 % of pixels identical); what differs must stay statistically the same
    assert (a == b).mean() > 0.99
    assert abs(a.mean() - b.mean()) < 3 * a.std() / np.sqrt(a.size) * 2
    assert a.std() == pytest.approx(b.std(), rel=0.02)


def test_noise_free_matches_float64_reference(device):
    """Without noise the kernel equals SensorModel.apply_reference (rounding and clipping included)."""
    sensor = SensorModel(gain=4000.0, background=30.0, read_noise=0.0, electrons_per_dn=0.0, bit_depth=12)
    rad = np.random.default_rng(2).uniform(-0.01, 1.2, (50, 70)).astype(np.float32)
    got = apply_sensor(rad, sensor, device=device)
    ref = sensor.apply_reference(rad.astype(np.float64))
    assert got.dtype == np.uint16
    diff = np.abs(got.astype(np.int64) - ref.astype(np.int64))
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-3  # float32 vs float64 at .5 boundaries only
    assert got.max() == 4095  # saturated: 4000 * 1.2 + 30 > 4095
    # noise=False drops the noise of a noisy sensor but keeps rounding and clipping
    noisy = SensorModel(gain=4000.0, background=30.0, read_noise=3.0, electrons_per_dn=5.0, bit_depth=12)
    np.testing.assert_array_equal(apply_sensor(rad, noisy, noise=False, device=device), got)


def test_quantisation_and_saturation(device):
    sensor = SensorModel(
        gain=300.0, background=0.0, read_noise=0.7, electrons_per_dn=50.0, bit_depth=8, seed=3
    )
    rad = np.linspace(0.0, 1.5, 64 * 64, dtype=np.float32).reshape(64, 64)
    dn = apply_sensor(rad, sensor, device=device)
    assert dn.dtype == np.uint16
    assert dn.min() >= 0 and dn.max() == 255
    assert np.all(dn[rad * 300 > 300] == 255)  # far above full scale: saturated
    sat = SensorModel(
        gain=300.0, background=0.0, read_noise=0.0, electrons_per_dn=0.0, bit_depth=12, saturation=200.0
    )
    assert apply_sensor(rad, sat, device=device).max() == 200


def test_float_sensor_is_not_quantised(device):
    sensor = SensorModel(
        gain=100.0, background=1.0, read_noise=0.3, electrons_per_dn=0.0, bit_depth=0, seed=9
    )
    rad = np.full((32, 32), 0.123, np.float32)
    dn = apply_sensor(rad, sensor, device=device)
    assert dn.dtype == np.float32
    assert np.mean(dn != np.rint(dn)) > 0.9
    assert abs(dn.mean() - 13.3) < 5 * 0.3 / 32
    out = apply_sensor_device(wp.array(rad, dtype=wp.float32, device=device), sensor)
    assert out.device == wp.get_device(device)
    np.testing.assert_array_equal(out.numpy(), dn)


def test_negative_signal_clips_at_zero(device):
    sensor = SensorModel(gain=1.0, background=0.0, read_noise=5.0, electrons_per_dn=0.0, bit_depth=0, seed=2)
    dn = apply_sensor(np.zeros((32, 32), np.float32), sensor, device=device)
    assert dn.min() == 0.0 and (dn == 0).mean() > 0.3


def test_image_seed():
    assert image_seed(0, 0) == image_seed(0, 0)
    seeds = {image_seed(s, i) for s in range(4) for i in range(50)}
    assert len(seeds) == 200
    assert all(0 <= s < 2**31 for s in seeds)
    assert image_seed(-5, 3) != image_seed(5, 3)
    with pytest.raises(ValueError):
        image_seed(0, -1)


def test_bad_radiance():
    with pytest.raises(ValueError, match="2-D"):
        apply_sensor(np.zeros(5, np.float32), SensorModel(), device="cpu")
    with pytest.raises(ValueError, match="NaN"):
        apply_sensor(np.full((2, 2), np.nan, np.float32), SensorModel(), device="cpu")
