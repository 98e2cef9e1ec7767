"""Gravity over ICQ cells (SPEC.md Eq. 13-17) against analytic fields, the exact polyhedron and the float64 reference."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from spcwarp.core.shapemodel import ShapeModel
from spcwarp.gravity.cells import (
    G,
    GravityCellModel,
    GravitySettings,
    bilinear_triangulation,
    centrifugal_acceleration,
    gravity_field,
    rotational_potential,
    spin_vector,
    surface_gravity,
)
from spcwarp.gravity.polyhedron import polyhedron_field, prism_potential
from spcwarp.gravity.reference import gravity_field_reference

RHO = 2000.0


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    if a.ndim == 2:
        return np.linalg.norm(a - b, axis=1) / np.linalg.norm(b, axis=1)
    return np.abs(a - b) / np.abs(b)


def ellipsoid_potential(p, a, b, c, rho=RHO):
    """Exact potential of a homogeneous ellipsoid (J/kg, < 0): -pi G rho abc int_lam^inf (1 - sum x^2/(a^2+s)) ds / Delta."""
    s0 = max(a, b, c)
    x, y, z = np.asarray(p, dtype=float) / s0
    a, b, c = a / s0, b / s0, c / s0

    def f(lam):
        return x * x / (a * a + lam) + y * y / (b * b + lam) + z * z / (c * c + lam) - 1

    lam = 0.0 if f(0.0) <= 0 else brentq(f, 0.0, 10 * (x * x + y * y + z * z) + 10, xtol=1e-15)

    def g(s):
        return (1 - x * x / (a * a + s) - y * y / (b * b + s) - z * z / (c * c + s)) / np.sqrt(
            (a * a + s) * (b * b + s) * (c * c + s)
        )

    val, _ = quad(lambda t: g(lam + 1 / t**2 - 1) * 2 / t**3, 0, 1, epsabs=1e-14, epsrel=1e-13, limit=200)
    return -np.pi * G * rho * a * b * c * val * s0**2


def bilinear_oracle(cells, pts, m=8):
    """Exact field of the bilinear-patch body: polyhedra of m x m and 2m x 2m refinements, Richardson (O(m^-4))."""
    v1, f1 = bilinear_triangulation(cells, m)
    v2, f2 = bilinear_triangulation(cells, 2 * m)
    p1 = polyhedron_field(v1, f1, pts, density=RHO)
    p2 = polyhedron_field(v2, f2, pts, density=RHO)
    return (4 * p2.potential - p1.potential) / 3, (4 * p2.acceleration - p1.acceleration) / 3


def _test_points(shape, cells, rng, n=4):
    """Far (3 x radius), one third of a cell outside and half a cell inside the surface, on the surface."""
    verts, _ = shape.distinct_vertices()
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # radius of the model along d: nearest vertex direction is enough at these q (points stay off-surface
    # by a fraction of a cell either way)
    vd = verts / np.linalg.norm(verts, axis=1, keepdims=True)
    k = np.argmax(d @ vd.T, axis=1)
    dirs = vd[k]
    rad = np.linalg.norm(verts[k], axis=1)
    h = cells.size.mean()
    far = dirs * (3 * rad)[:, None]
    out = dirs * (rad + h / 3)[:, None]
    inn = dirs * (rad - h / 2)[:, None]
    surf = verts[rng.choice(len(verts), n, replace=False)]
    return {"far": far, "near_out": out, "near_in": inn, "surface": surf}


# ------------------------------------------------------------------------------------------------
# cell coefficients


def test_cell_area_vector_is_eq13_and_outward(shared_data):
    """The integral of Eq. 17 da over a cell equals the Eq. 13 dA computed from the corners, outward."""
    from spcwarp.io.mesh import read_mesh
    from spcwarp.shape.icq import import_mesh

    ell = ShapeModel.ellipsoid(8, 1000.0, 800.0, 600.0)
    ito = import_mesh(read_mesh(shared_data / "itokawa" / "sbgat_itokawa_16.obj"), 8, unit="km", device="cpu")
    for shape in (ell, ito):
        cells = GravityCellModel.from_shape(shape)
        verts, index = shape.distinct_vertices()
        grid = (verts * (1000.0 if shape.unit == "km" else 1.0))[index]
        d13 = 0.5 * np.cross(
            grid[:, 1:, 1:] - grid[:, :-1, :-1], grid[:, :-1, 1:] - grid[:, 1:, :-1]
        ).reshape(-1, 3)
        np.testing.assert_allclose(cells.area_vector, d13, rtol=1e-12, atol=1e-9 * np.abs(d13).max())
        # outward: flux of the position vector through each cell positive on these star-shaped bodies
        cen = cells.centre
        assert np.all(np.einsum("ij,ij->i", cen, cells.area_vector) > 0)
        # closed surface: vector area sums to zero; volume = V0 . dA + [V1 V2 V3] / 4 summed / 3
        assert np.abs(cells.area_vector.sum(axis=0)).max() < 1e-9 * np.abs(d13).sum()
        assert cells.volume() > 0


def test_bilinear_volume_matches_refined_triangulation():
    cells = GravityCellModel.from_shape(ShapeModel.ellipsoid(4, 1000.0, 800.0, 600.0))
    from spcwarp.gravity.polyhedron import polyhedron_volume

    vols = [polyhedron_volume(*bilinear_triangulation(cells, m)) for m in (1, 2, 4, 8)]
    # the triangulation's volume error is exactly c / m^2 (see gravity.py), so Richardson is exact
    np.testing.assert_allclose((4 * vols[3] - vols[2]) / 3, cells.volume(), rtol=1e-12)
    np.testing.assert_allclose((4 * vols[1] - vols[0]) / 3, cells.volume(), rtol=1e-12)


# ------------------------------------------------------------------------------------------------
# analytic bodies


def test_sphere_outside_and_interior_parabola():
    a = 1000.0
    d = np.array([0.36, 0.48, 0.8])
    r_out = np.array([1500.0, 2000.0, 5000.0])
    r_in = np.array([0.0, 300.0, 600.0, 850.0])
    errs_out, errs_in = [], []
    for q in (8, 16):
        cells = GravityCellModel.from_shape(ShapeModel.ellipsoid(q, a, a, a))
        M = RHO * cells.volume()
        pts = np.concatenate([r_out, r_in])[:, None] * d
        f = gravity_field_reference(cells, pts, density=RHO)
        errs_out.append(_rel(f.potential[:3], -G * M / r_out).max())
        errs_in.append(_rel(f.potential[3:], -(2 / 3) * np.pi * G * RHO * (3 * a**2 - r_in**2)).max())
        np.testing.assert_allclose(np.linalg.norm(f.acceleration[:3], axis=1), G * M / r_out**2, rtol=1e-3)
    # the sampled sphere is a sphere to O(h^2): errors small and falling ~4x per doubling of q
    assert errs_out[1] < 3e-5 and errs_in[1] < 6e-3
    assert errs_out[0] / errs_out[1] > 3.5 and errs_in[0] / errs_in[1] > 3.5


def test_ellipsoid_far_field_and_inside_against_exact_ellipsoid():
    a, b, c = 1000.0, 800.0, 600.0
    pts = np.array([[3000.0, 1000.0, 500.0], [0.0, 0.0, 4000.0], [200.0, 100.0, 100.0]])
    exact = np.array([ellipsoid_potential(p, a, b, c) for p in pts])
    errs = []
    for q in (8, 16):
        cells = GravityCellModel.from_shape(ShapeModel.ellipsoid(q, a, b, c))
        f = gravity_field_reference(cells, pts, density=RHO)
        errs.append(_rel(f.potential, exact))
    assert np.all(errs[1] < 7e-3) and np.all(errs[0] / errs[1] > 3.5)


def test_cube_icq_model_matches_closed_form_prism():
    """The cube points are exact, so the ICQ cube is the cube: against Nagy's closed form."""
    half = 500.0
    q = 4
    cells = GravityCellModel.from_shape(ShapeModel.from_cube(q, half))
    hc = 2 * half / q
    pts = {
        "far": np.array([[3000.0, 1000.0, 500.0], [-2000.0, 1500.0, -2500.0]]),
        "near": np.array(
            [
                [half + 0.3 * hc, 100.0, -200.0],
                [half - 0.3 * hc, 100.0, -200.0],
                [half + 20.0, half + 20.0, 10.0],
                [0.0, 0.0, 0.0],
            ]
        ),
        "surface": np.array([[half, 120.0, -260.0], [half, half, half], [half, 0.0, 0.0]]),
    }
    tol = {"far": 1e-6, "near": 1e-4, "surface": 1e-4}
    for key, p in pts.items():
        f = gravity_field_reference(cells, p, density=RHO)
        U, g = prism_potential([-half] * 3, [half] * 3, p, density=RHO)
        assert _rel(f.potential, U).max() < tol[key], key
        gscale = np.maximum(np.linalg.norm(g, axis=1), 1e-3 * np.abs(g).max() + 1e-30)
        assert (np.linalg.norm(f.acceleration - g, axis=1) / gscale).max() < tol[key], key


# ------------------------------------------------------------------------------------------------
# convergence to the exact polyhedron


@pytest.mark.parametrize("q, m", [(8, 8), (16, 4)])
def test_icq_sum_matches_polyhedron_of_bilinear_surface(q, m):
    """Default settings: far field 1e-6 relative, within a cell of the surface (and on it) 1e-4."""
    shape = ShapeModel.ellipsoid(q, 1000.0, 800.0, 600.0)
    cells = GravityCellModel.from_shape(shape)
    groups = _test_points(shape, cells, np.random.default_rng(q), n=3)
    pts = np.concatenate(list(groups.values()))
    U, g = bilinear_oracle(cells, pts, m=m)
    f = gravity_field_reference(cells, pts, density=RHO)
    eu, eg = _rel(f.potential, U), _rel(f.acceleration, g)
    n = 3
    assert eu[:n].max() < 1e-6 and eg[:n].max() < 1e-6
    assert eu[n:].max() < 1e-4 and eg[n:].max() < 1e-4


def test_one_point_rule_is_biased_far_away_gauss_is_not():
    """Why 2 x 2 Gauss: the one-point Eq. 15 sum (dA at the cell centre) is O(h^2) off even at 3 radii."""
    pts = np.array([[3000.0, 1000.0, 500.0], [0.0, -2500.0, 1500.0]])
    errs1, errs4 = [], []
    for q, m in ((8, 8), (16, 4)):
        cells = GravityCellModel.from_shape(ShapeModel.ellipsoid(q, 1000.0, 800.0, 600.0))
        U, _ = bilinear_oracle(cells, pts, m=m)
        d = cells.centre[None] - (pts - cells.origin)[:, None]
        u1 = np.einsum("pck,ck->pc", d, cells.area_vector) / np.linalg.norm(d, axis=-1)
        errs1.append(_rel(-0.5 * G * RHO * u1.sum(1), U).max())
        errs4.append(_rel(gravity_field_reference(cells, pts, density=RHO).potential, U).max())
    assert errs1[0] > 1e-4 and 3.5 < errs1[0] / errs1[1] < 4.5  # second order
    assert errs4[0] < 2e-7 and errs4[0] / errs4[1] > 10  # fourth order


def test_error_falls_as_subdivision_angle_shrinks():
    shape = ShapeModel.ellipsoid(8, 1000.0, 800.0, 600.0)
    cells = GravityCellModel.from_shape(shape)
    groups = _test_points(shape, cells, np.random.default_rng(5), n=3)
    pts = np.concatenate([groups["near_out"], groups["near_in"]])
    U, g = bilinear_oracle(cells, pts)
    errs = []
    for angle in (1.0, 0.5, 0.25, 0.125):
        f = gravity_field_reference(cells, pts, density=RHO, settings=GravitySettings(angle=angle))
        errs.append(max(_rel(f.potential, U).max(), _rel(f.acceleration, g).max()))
    assert all(e2 < e1 / 2 for e1, e2 in zip(errs, errs[1:], strict=False)), errs
    # without any subdivision the near field is far off
    f0 = gravity_field_reference(cells, pts, density=RHO, settings=GravitySettings(max_depth=0))
    assert _rel(f0.acceleration, g).max() > 10 * errs[1]


def test_converges_to_planar_polyhedron_as_q_grows():
    """Against the polyhedron of the model's own triangles, the difference is O(cell curvature): ~q^-2."""
    pts = np.array([[3000.0, 1000.0, 500.0], [100.0, 200.0, 50.0]])
    diffs = []
    for q in (8, 16, 32):
        shape = ShapeModel.ellipsoid(q, 1000.0, 800.0, 600.0)
        verts, _ = shape.distinct_vertices()
        P = polyhedron_field(verts, shape.triangles(), pts, density=RHO)
        f = gravity_field_reference(shape, pts, density=RHO)
        assert _rel(f.potential, P.potential).max() < 1e-6
        diffs.append(_rel(f.acceleration, P.acceleration))
    assert np.all(diffs[2] < 1e-5)
    assert np.all(diffs[0] / diffs[1] > 3.5) and np.all(diffs[1] / diffs[2] > 3.5)


# ------------------------------------------------------------------------------------------------
# consistency


def test_acceleration_is_minus_gradient_of_potential():
    cells = GravityCellModel.from_shape(ShapeModel.ellipsoid(8, 1000.0, 800.0, 600.0))
    pts = np.array([[1800.0, 300.0, -200.0], [100.0, -150.0, 80.0], [0.0, 0.0, 1500.0]])
    fine = GravitySettings(angle=0.15)  # quadrature error (not smooth in R) well below the check
    f = gravity_field_reference(cells, pts, density=RHO, settings=fine)
    step = 0.5
    for k in range(3):
        e = np.zeros(3)
        e[k] = step
        up = gravity_field_reference(cells, pts + e, density=RHO, settings=fine).potential
        um = gravity_field_reference(cells, pts - e, density=RHO, settings=fine).potential
        np.testing.assert_allclose(
            -(up - um) / (2 * step), f.acceleration[:, k], rtol=0, atol=1e-5 * np.abs(f.acceleration).max()
        )


def test_kernel_matches_float64_reference(device):
    shape = ShapeModel.ellipsoid(8, 1000.0, 800.0, 600.0, unit="m")
    cells = GravityCellModel.from_shape(shape)
    groups = _test_points(shape, cells, np.random.default_rng(11), n=4)
    pts = np.concatenate(list(groups.values()))
    ref = gravity_field_reference(cells, pts, density=RHO)
    got = gravity_field(cells, pts, density=RHO, device=device)
    # float32 terms, float64 sums: ~1e-7 relative
    assert _rel(got.potential, ref.potential).max() < 2e-6
    assert _rel(got.acceleration, ref.acceleration).max() < 2e-5
    # far points only: no subdivision decisions near a tie
    assert _rel(got.potential[:4], ref.potential[:4]).max() < 3e-7


def test_kernel_many_points_and_km_unit(device):
    """Unit handling (km model, SI results) and more points than one block; the same body in m and km."""
    sm = ShapeModel.ellipsoid(6, 1.0, 0.8, 0.6, unit="km")
    pts = np.random.default_rng(2).normal(size=(300, 3)) * 3000.0
    a = gravity_field(sm, pts, density=RHO, device=device)
    b = gravity_field(sm.in_unit("m"), pts, density=RHO, device=device)
    np.testing.assert_allclose(a.potential, b.potential, rtol=1e-6)
    ref = gravity_field_reference(sm, pts[:20], density=RHO)
    assert _rel(a.potential[:20], ref.potential).max() < 2e-6


def test_cpu_threads_split_cells_without_changing_the_sum():
    cells = GravityCellModel.from_shape(ShapeModel.ellipsoid(12, 1000.0, 800.0, 600.0))
    pts = np.array([[2500.0, 100.0, -40.0], [0.0, 0.0, 0.0], [990.0, 10.0, 20.0]])
    one = gravity_field(cells, pts, density=RHO, device="cpu", threads=1)
    three = gravity_field(cells, pts, density=RHO, device="cpu", threads=3)
    np.testing.assert_allclose(three.potential, one.potential, rtol=1e-13)
    np.testing.assert_allclose(three.acceleration, one.acceleration, rtol=1e-12, atol=1e-20)


def test_bad_inputs():
    shape = ShapeModel.ellipsoid(2, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="density"):
        gravity_field_reference(shape, np.zeros((1, 3)), density=0.0)
    with pytest.raises(ValueError, match="points"):
        gravity_field_reference(shape, np.zeros((2, 2)), density=1.0)
    with pytest.raises(ValueError, match="angle"):
        GravitySettings(angle=-1.0)
    with pytest.raises(ValueError, match="max.depth"):
        GravitySettings(max_depth=13)
    with pytest.raises(ValueError, match="period"):
        spin_vector(0.0)


# ------------------------------------------------------------------------------------------------
# rotation and surface products


def test_rotational_potential_and_centrifugal_acceleration():
    w = spin_vector(2.0, (1.0, 1.0, 0.0))
    np.testing.assert_allclose(np.linalg.norm(w), 2 * np.pi / 7200.0)
    pts = np.array([[1000.0, -300.0, 200.0], [0.0, 0.0, 50.0]])
    phi = rotational_potential(pts, w)
    np.testing.assert_allclose(phi, -0.5 * np.linalg.norm(np.cross(w, pts), axis=1) ** 2)
    a = centrifugal_acceleration(pts, w)
    step = 1e-3
    for k in range(3):
        e = np.zeros(3)
        e[k] = step
        grad = (rotational_potential(pts + e, w) - rotational_potential(pts - e, w)) / (2 * step)
        np.testing.assert_allclose(-grad, a[:, k], rtol=1e-6, atol=1e-12)


def test_surface_gravity_of_spinning_sphere(device):
    """Sphere of radius a, spin w about z: slope = atan(w^2 a sin(lat) cos(lat) / (GM/a^2 - w^2 a cos^2(lat)))."""
    a = 1000.0
    shape = ShapeModel.ellipsoid(20, a, a, a)
    period = 6.0
    w = spin_vector(period)
    s = surface_gravity(shape, density=RHO, spin=w, device=device)
    M = RHO * GravityCellModel.from_shape(shape).volume()
    r = np.linalg.norm(s.vertices, axis=1)
    lat = np.arcsin(s.vertices[:, 2] / r)
    wn = np.linalg.norm(w)
    gm = G * M / r**2
    slope = np.degrees(np.arctan2(wn**2 * r * np.sin(lat) * np.cos(lat), gm - wn**2 * r * np.cos(lat) ** 2))
    assert slope.max() > 4.0  # a fast spin: slopes of several degrees at mid-latitudes
    # the discrete ICQ normals are radial to O(h^2): 0.22 degrees at q = 20
    np.testing.assert_allclose(s.slope, np.abs(slope), atol=0.35)
    pot = -G * M / r - 0.5 * wn**2 * r**2 * np.cos(lat) ** 2
    np.testing.assert_allclose(s.potential, pot, rtol=2e-3)
    np.testing.assert_allclose(s.potential - s.gravity_potential, rotational_potential(s.vertices, w))
    np.testing.assert_allclose(
        s.acceleration - s.gravity_acceleration, centrifugal_acceleration(s.vertices, w), rtol=1e-12
    )
    # normals: unit, outward
    np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0)
    assert np.all(np.einsum("ij,ij->i", s.normals, s.vertices) > 0.9 * r)


def test_surface_gravity_matches_exact_polyhedron_on_cube(device):
    """On-surface points (the vertices) of the cube: kernel with subdivision against the closed form."""
    half = 500.0
    shape = ShapeModel.from_cube(4, half)
    s = surface_gravity(shape, density=RHO, device=device)
    U, g = prism_potential([-half] * 3, [half] * 3, s.vertices, density=RHO)
    # measured 1.0e-6 and 2.0e-6 (the deepest pieces around each vertex are integrated exactly)
    assert _rel(s.potential, U).max() < 1e-5
    assert _rel(s.acceleration, g).max() < 1e-5
    # slope relative to gravity on a cube: 0 at face centres, larger towards the edges
    centre = np.argmin(np.linalg.norm(s.vertices - [0.0, 0.0, half], axis=1))
    assert s.slope[centre] < 0.1
    assert s.slope.max() > 15.0


def test_two_phase_sum_equals_single_launch(monkeypatch, device):
    """The GPU schedule (far cells, then the near pairs one thread each) gives the same sums; the pair
    list grows when too small (retry) and the points are halved when it cannot hold them."""
    import spcwarp.gravity.cells as gc

    shape = ShapeModel.ellipsoid(8, 300.0, 200.0, 150.0, unit="m")
    cells = GravityCellModel.from_shape(shape)
    verts, _ = shape.distinct_vertices()
    rel = np.concatenate([verts[::7], 0.9 * verts[:5], 3 * verts[:3]]) - cells.origin
    settings = GravitySettings()
    one = gc._cell_sum(cells, rel, RHO, settings, device, 1, two_phase=False, blocked=False)
    two = gc._cell_sum(cells, rel, RHO, settings, device, 1, two_phase=True, blocked=False)
    monkeypatch.setattr(gc, "NEAR_PAIRS_PER_POINT", 1)
    retry = gc._cell_sum(cells, rel, RHO, settings, device, 1, two_phase=True, blocked=False)
    monkeypatch.setattr(gc, "MAX_NEAR_PAIRS", 400)
    halves = gc._cell_sum(cells, rel, RHO, settings, device, 1, two_phase=True, blocked=False)
    # the terms are float32 (sums float64). On the CPU both schedules agree to 1e-13; on CUDA (an
    # H200) they agree to 7e-9 relative, within float32 rounding of the terms, which the two kernels
    # evidently round differently there (cause not isolated: likely multiply-add contraction)
    rtol = 1e-13 if device == "cpu" else 1e-6
    for got in (two, retry, halves):
        np.testing.assert_allclose(got[0], one[0], rtol=rtol)
        # acceleration components that nearly cancel (1e-12 of 1e-4) are judged against the largest
        atol = 1e-20 if device == "cpu" else rtol * float(np.abs(one[1]).max())
        np.testing.assert_allclose(got[1], one[1], rtol=max(rtol, 1e-12), atol=atol)


def test_blocked_series_schedule_matches_direct_sum_and_reference(monkeypatch, device):
    """Far blocks of cells by their exterior series (large models): the same field as the direct cell sum
    (to the float32 level), as close to the float64 reference, also when its pair lists must grow."""
    import spcwarp.gravity.cells as gc

    shape = ShapeModel.ellipsoid(32, 300.0, 200.0, 150.0, unit="m")  # blocks of 8 x 8 cells
    cells = GravityCellModel.from_shape(shape)
    assert gc.block_size(32) == 8 and cells.blocks(device) is not None
    verts, _ = shape.distinct_vertices()
    rng = np.random.default_rng(4)
    pick = verts[rng.choice(len(verts), 24, replace=False)]
    rel = np.concatenate([pick, 0.8 * pick[:6], 1.2 * pick[:6], 3.0 * pick[:6]]) - cells.origin
    settings = GravitySettings()
    direct = gc._cell_sum(cells, rel, RHO, settings, device, 1, two_phase=False, blocked=False)
    blocked = gc._cell_sum(cells, rel, RHO, settings, device, 2, blocked=True)
    monkeypatch.setattr(gc, "NEAR_PAIRS_PER_POINT", 1)
    monkeypatch.setattr(gc, "NEAR_BLOCKS_PER_POINT", 1)
    retry = gc._cell_sum(cells, rel, RHO, settings, device, 1, blocked=True)
    ref = gravity_field_reference(cells, rel + cells.origin, density=RHO)
    for got in (blocked, retry):
        assert _rel(got[0], direct[0]).max() < 1e-7
        assert _rel(got[1], direct[1]).max() < 3e-7
        assert _rel(got[0], ref.potential).max() <= 1.5 * _rel(direct[0], ref.potential).max() + 1e-8
        assert _rel(got[1], ref.acceleration).max() < 3e-6
    np.testing.assert_allclose(retry[0], blocked[0], rtol=1e-12)
