"""Height integration (Eq. 5): direct sparse solve vs an explicit Eq. 5 loop, iterative solvers vs direct,
analytic surfaces, many maps per launch, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from spcwarp.lmap.integrate import integrate_heights
from spcwarp.lmap.reference import assemble_system, solve_direct


def eq5_update(h, t, s, w, hc):
    """Right-hand side of Eq. 5 at every pixel, written as literally as possible (pure Python loops)."""
    nr, nc = h.shape
    out = np.empty_like(h)
    for r in range(nr):
        for c in range(nc):
            acc = 0.0
            n = 0
            # d_k in metres along (x1, x2) = (columns, rows)
            for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0)):
                rq, cq = r + dr, c + dc
                if 0 <= rq < nr and 0 <= cq < nc:
                    d = np.array([dc * s, dr * s])
                    acc += h[rq, cq] - d @ (t[r, c] + t[rq, cq]) / 2
                    n += 1
            out[r, c] = (acc + w[r, c] * hc[r, c]) / (w[r, c] + n)
    return out


def random_problem(rng, n, *, constrained: bool):
    t = rng.normal(size=(n, n, 2)).astype(np.float32)
    if constrained:
        w = np.where(rng.random((n, n)) < 0.5, 0.0, rng.uniform(0.001, 0.05, (n, n)))
        hc = rng.normal(scale=5.0, size=(n, n))
    else:
        w, hc = 0.0, None
    return t, w, hc


def test_direct_solution_is_fixed_point_of_eq5():
    rng = np.random.default_rng(1)
    n, s = 7, 1.7
    t, w, hc = random_problem(rng, n, constrained=True)
    h = solve_direct(t, scale=s, h_c=hc, w_c=w)
    np.testing.assert_allclose(eq5_update(h, t.astype(np.float64), s, w, hc), h, atol=1e-10)
    # and A is symmetric with the stated diagonal (w + number of neighbours)
    a, _ = assemble_system(t, scale=s, h_c=hc, w_c=w)
    assert abs(a - a.T).max() == 0
    nb = np.full((n, n), 4.0)
    nb[0, :] -= 1
    nb[-1, :] -= 1
    nb[:, 0] -= 1
    nb[:, -1] -= 1
    np.testing.assert_allclose(a.diagonal(), (w + nb).ravel())


def test_unconstrained_direct_keeps_mean_of_h0():
    rng = np.random.default_rng(2)
    t, _, _ = random_problem(rng, 9, constrained=False)
    h0 = rng.normal(loc=3.0, size=(9, 9))
    h = solve_direct(t, scale=1.0, h0=h0)
    assert h.mean() == pytest.approx(h0.mean(), abs=1e-12)
    np.testing.assert_allclose(
        eq5_update(h, t.astype(np.float64), 1.0, np.zeros((9, 9)), np.zeros((9, 9))), h, atol=1e-9
    )


@pytest.mark.parametrize("constrained", [False, True])
def test_jacobi_matches_direct(device, constrained):
    rng = np.random.default_rng(3)
    n, s = 25, 2.0
    t, w, hc = random_problem(rng, n, constrained=constrained)
    ref = solve_direct(t, scale=s, h_c=hc, w_c=w)
    res = integrate_heights(t, scale=s, h_c=hc, w_c=w, method="jacobi", tol=1e-10, device=device)
    assert res.converged.all() and res.cycles == 0
    assert np.abs(res.heights - ref).max() <= 1e-5 * np.ptp(ref)


@pytest.mark.parametrize("n", [2, 3, 8, 33, 64, 65, 99, 100, 199])
@pytest.mark.parametrize("constrained", [False, True])
def test_multigrid_matches_direct(device, n, constrained):
    rng = np.random.default_rng(n)
    t, w, hc = random_problem(rng, n, constrained=constrained)
    h0 = rng.normal(size=(n, n))
    ref = solve_direct(t, scale=0.5, h_c=hc, w_c=w, h0=h0)
    res = integrate_heights(t, scale=0.5, h_c=hc, w_c=w, h0=h0, method="multigrid", device=device)
    assert res.converged.all()
    assert np.abs(res.heights - ref).max() <= 1e-5 * np.ptp(ref)
    # multigrid needs few cycles independently of N (about one decade of residual per V-cycle)
    assert res.cycles <= 15


def test_multigrid_needs_far_fewer_sweeps_than_jacobi(device):
    rng = np.random.default_rng(5)
    t, w, hc = random_problem(rng, 33, constrained=False)
    kw = dict(scale=1.0, h_c=hc, w_c=w, tol=1e-8, device=device)
    jac = integrate_heights(t, method="jacobi", **kw)
    mg = integrate_heights(t, method="multigrid", **kw)
    assert jac.converged.all() and mg.converged.all()
    assert mg.sweeps * 20 < jac.sweeps
    np.testing.assert_allclose(mg.heights, jac.heights, atol=1e-5 * np.ptp(mg.heights))
    # the history starts with the initial guess and ends below tol
    assert mg.residual_history[0, 0] == pytest.approx(1.0) and mg.residual_history[-1, 0] <= 1e-8


def gaussian_hill(x, y):
    a, sig = 20.0, 15.0
    h = a * np.exp(-(x**2 + y**2) / (2 * sig**2))
    return h, -x / sig**2 * h, -y / sig**2 * h


def crater(x, y):
    depth, rad = 10.0, 20.0
    u = (x**2 + y**2) / rad**2
    h = depth * (u - 1) * np.exp(-(u**2))
    fu = depth * np.exp(-(u**2)) * (1 - 2 * u * (u - 1))
    return h, fu * 2 * x / rad**2, fu * 2 * y / rad**2


@pytest.mark.parametrize("surface", [gaussian_hill, crater])
def test_analytic_surface_to_discretisation_error(device, surface):
    """Exact slopes of a smooth surface integrate back to it with an O(s^2) error."""
    errs = []
    for q, s in ((24, 2.0), (49, 1.0)):
        i = np.arange(-q, q + 1) * s
        x1, x2 = np.meshgrid(i, i)  # x1 along columns, x2 along rows
        h, t1, t2 = surface(x1, x2)
        slopes = np.stack([t1, t2], axis=-1)
        res = integrate_heights(slopes, scale=s, h0=h, method="multigrid", device=device)
        errs.append(np.abs(res.heights - h).max() / np.ptp(h))
    assert errs[1] < 2e-3
    assert 3.0 < errs[0] / errs[1] < 5.0  # second order


def test_constraint_pulls_to_hc(device):
    rng = np.random.default_rng(6)
    t = rng.normal(scale=0.01, size=(15, 15, 2))
    hc = rng.normal(size=(15, 15))
    res = integrate_heights(t, scale=1.0, h_c=hc, w_c=1e6, device=device)
    np.testing.assert_allclose(res.heights, hc, atol=1e-4)


def test_many_maps_match_single_maps(device):
    rng = np.random.default_rng(7)
    m, n = 3, 20
    t = rng.normal(size=(m, n, n, 2)).astype(np.float32)
    hc = rng.normal(size=(m, n, n))
    w = np.array([0.0, 0.01, 0.1])[:, None, None] * np.ones((m, n, n))
    scale = np.array([1.0, 2.0, 0.5])
    both = integrate_heights(t, scale=scale, h_c=hc, w_c=w, device=device)
    assert both.heights.shape == (m, n, n) and both.residual_history.shape[1] == m
    for k in range(m):
        one = solve_direct(t[k], scale=scale[k], h_c=hc[k], w_c=w[k])
        assert np.abs(both.heights[k] - one).max() <= 1e-6 * np.ptp(one)


def test_warp_arrays_in_warp_arrays_out(device):
    rng = np.random.default_rng(8)
    t = rng.normal(size=(11, 11, 2)).astype(np.float32)
    tw = wp.array(t, dtype=wp.vec2, device=device)
    res = integrate_heights(tw, scale=1.0)
    assert isinstance(res.heights, wp.array) and res.heights.shape == (11, 11)
    assert str(res.heights.device) == device
    np.testing.assert_allclose(res.heights.numpy(), solve_direct(t, scale=1.0), atol=1e-6)


def test_integrator_is_reused_and_its_graph_replays_the_cycles(device):
    """A HeightIntegrator keeps its levels across solves; the V-cycle replayed as a captured graph
    (CUDA; forced here on CPU where Warp can capture there) gives the directly launched result."""
    from spcwarp.lmap.integrate import HeightIntegrator

    rng = np.random.default_rng(9)
    m, n = 2, 17
    w = np.array([0.0, 0.02])[:, None, None] * np.ones((m, n, n))
    hc = rng.normal(size=(m, n, n))
    problems = [
        (rng.normal(size=(m, n, n, 2)).astype(np.float32), rng.normal(size=(m, n, n))) for _ in range(2)
    ]
    fw = lambda x: wp.array(np.ascontiguousarray(x, np.float64), dtype=wp.float64, device=device)  # noqa: E731
    for graphs in (False, True):
        solver = HeightIntegrator(m, n, n, device=device, max_checks=61)
        solver.use_graphs = graphs
        solver.set_weights(fw(w))
        for t, h0 in problems:
            solver.solve(
                wp.array(t, dtype=wp.vec2, device=device), fw([1.0, 0.5]), fw(hc), h0=fw(h0), tol=1e-8
            )
            ref = integrate_heights(
                t, scale=np.array([1.0, 0.5]), h_c=hc, w_c=w, h0=h0, tol=1e-8, device=device
            )
            if device == "cpu":
                np.testing.assert_array_equal(solver.heights.numpy(), ref.heights)
            else:  # CUDA's float64 atomic sums add in no fixed order (measured on an H200: 2e-16)
                np.testing.assert_allclose(solver.heights.numpy(), ref.heights, rtol=1e-12, atol=1e-12)
            assert int(solver.counts.numpy()[0]) == ref.cycles > 0
        if graphs and device == "cpu" and not solver.use_graphs:
            pytest.skip("this Warp cannot capture graphs on CPU (the solver fell back to launches)")
        assert solver.use_graphs == graphs  # the capture worked (it falls back to launches otherwise)


def test_bad_input():
    t = np.zeros((5, 5, 2))
    t[2, 2, 0] = np.nan
    with pytest.raises(ValueError, match="slopes"):
        integrate_heights(t, scale=1.0)
    with pytest.raises(ValueError, match="h_c"):
        integrate_heights(np.zeros((5, 5, 2)), scale=1.0, w_c=1.0)
    with pytest.raises(ValueError, match="scale"):
        integrate_heights(np.zeros((5, 5, 2)), scale=0.0)
    with pytest.raises(ValueError, match="method"):
        integrate_heights(np.zeros((5, 5, 2)), scale=1.0, method="sor")
    with pytest.raises(ValueError, match="slopes"):
        integrate_heights(np.zeros((5, 5, 3)), scale=1.0)


def test_single_pixel_and_zero_slopes(device):
    res = integrate_heights(np.zeros((1, 1, 2)), scale=1.0, h0=np.full((1, 1), 4.0), device=device)
    assert res.heights[0, 0] == 4.0
    res = integrate_heights(np.zeros((6, 6, 2)), scale=1.0, device=device)
    assert np.all(res.heights == 0.0) and res.converged.all()
