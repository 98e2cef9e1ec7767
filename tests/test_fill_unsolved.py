"""Slopes of unsolved pixels from their solved neighbours (MappingSettings.fill_unsolved)."""

import numpy as np
import pytest
import warp as wp
from spcwarp.kernels.lmap import loop as kloop

from spcwarp.lmap.integrate import integrate_heights
from spcwarp.lmap.mapping import MappingSettings
from spcwarp.lmap.reference import fill_unsolved_slopes_reference


def _fill(slopes: np.ndarray, ok: np.ndarray, radius: int, device: str, active=None) -> tuple:
    m, n = ok.shape[0], ok.shape[1]
    p = n * n
    act = np.ones(m, np.uint8) if active is None else np.asarray(active, np.uint8)
    s64 = wp.array(slopes.reshape(m, p, 2), dtype=wp.vec2d, device=device)
    s32 = wp.array(slopes.reshape(m, p, 2).astype(np.float32), dtype=wp.vec2, device=device)
    wp.launch(
        kloop.fill_unsolved_slopes_kernel,
        dim=(m, p),
        inputs=[
            wp.array(act, dtype=wp.uint8, device=device),
            wp.array(ok.reshape(m, p).astype(np.uint8), dtype=wp.uint8, device=device),
            n,
            radius,
            s64,
            s32,
        ],
        device=device,
    )
    return s64.numpy().reshape(m, n, n, 2), s32.numpy().reshape(m, n, n, 2)


@pytest.mark.parametrize("radius", [1, 2])
def test_kernel_equals_reference(device, radius):
    rng = np.random.default_rng(4)
    t = rng.normal(size=(3, 17, 17, 2))
    ok = rng.random((3, 17, 17)) > 0.3
    ok[1, :8] = False  # a block with pixels far from any solved one (kept) and a border ring (filled)
    ok[2] = False  # nothing solved: the map is unchanged
    got64, got32 = _fill(t, ok, radius, device, active=[1, 1, 1])
    ref = fill_unsolved_slopes_reference(t, ok, radius=radius)
    np.testing.assert_allclose(got64, ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got32, ref, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(got64[ok], t[ok])  # solved pixels untouched
    np.testing.assert_array_equal(got64[2], t[2])
    far = np.zeros((17, 17), bool)
    far[: 8 - radius] = True  # rows of map 1 with no solved pixel within the radius
    np.testing.assert_array_equal(got64[1][far], t[1][far])
    assert not np.allclose(got64[1][8 - radius : 8], t[1][8 - radius : 8])


def test_inactive_map_untouched(device):
    rng = np.random.default_rng(1)
    t = rng.normal(size=(2, 9, 9, 2))
    ok = rng.random((2, 9, 9)) > 0.5
    got, _ = _fill(t, ok, 1, device, active=[0, 1])
    np.testing.assert_array_equal(got[0], t[0])
    assert not np.array_equal(got[1], t[1])


def test_fill_removes_a_step_carried_by_unsolved_pixels(device):
    """A line of unsolved pixels whose nominal slopes hold a 4 m cliff: kept, the integration keeps
    the cliff; filled from the solved neighbours (true slopes of a tilted plane), it is gone."""
    n, s = 33, 1.0
    k = np.arange(n) - n // 2
    x1, x2 = np.meshgrid(k * s, k * s)  # [row = x2, col = x1]
    truth = 0.1 * x1 - 0.05 * x2
    t_true = np.stack([np.full((n, n), 0.1), np.full((n, n), -0.05)], -1)
    ok = np.ones((1, n, n), bool)
    ok[0, :, 16] = False  # one column of unsolved pixels
    nominal = t_true.copy()
    nominal[:, 16, 0] += 4.0 / s  # their nominal slopes: a 4 m step across the column
    slopes = np.where(ok[0][..., None], t_true, nominal)[None]
    filled, _ = _fill(slopes, ok, 1, device)
    wc = np.full((n, n), 1e-3)
    res = {}
    for name, t in (("kept", slopes[0]), ("filled", filled[0])):
        h = integrate_heights(t, scale=s, h_c=truth, w_c=wc, tol=1e-10, device=device).heights
        h = np.asarray(h, np.float64).reshape(n, n)
        res[name] = float(np.sqrt(np.mean((h - h.mean() - (truth - truth.mean())) ** 2)))
    assert res["kept"] > 1.0  # about half the 4 m step on each side
    assert res["filled"] < 1e-4


def test_setting_bounds():
    assert MappingSettings().fill_unsolved == 0
    assert MappingSettings(fill_unsolved=2).fill_unsolved == 2
    with pytest.raises(ValueError):
        MappingSettings(fill_unsolved=-1)
    with pytest.raises(ValueError):
        MappingSettings(fill_unsolved=9)
