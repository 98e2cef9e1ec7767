"""Werner & Scheeres polyhedron (Warp kernel and numpy reference) and the closed-form prism: against each other and analytic fields."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from spcwarp.gravity.polyhedron import G, face_integrals, polyhedron_volume, prism_potential
from spcwarp.gravity.polyhedron import polyhedron_field as _warp_field
from spcwarp.gravity.reference import polyhedron_field_reference

RHO = 2500.0


@pytest.fixture(params=["warp", "reference"])
def polyhedron_field(request):
    """The Warp kernel (on the CPU) and the numpy reference: both must pass the analytic tests."""
    if request.param == "reference":
        return polyhedron_field_reference
    return lambda v, f, p, **kw: _warp_field(v, f, p, device="cpu", **kw)


def _box(half=(1.0, 1.5, 0.7)):
    m = trimesh.creation.box(extents=2 * np.asarray(half))
    return np.asarray(m.vertices), np.asarray(m.faces)


def _points(rng, n, scale):
    return rng.uniform(-scale, scale, size=(n, 3))


def test_box_polyhedron_matches_prism_closed_form(polyhedron_field):
    half = np.array([1.0, 1.5, 0.7])
    v, f = _box(half)
    rng = np.random.default_rng(0)
    pts = np.concatenate(
        [
            _points(rng, 40, 3.0),  # inside and outside
            [[1.0, 0.2, 0.1], [0.3, 1.5, -0.2], [1.0, 1.5, 0.7], [1.0, 1.5, 0.0]],  # on face, edge, corner
        ]
    )
    P = polyhedron_field(v, f, pts, density=RHO)
    U, g = prism_potential(-half, half, pts, density=RHO)
    np.testing.assert_allclose(P.potential, U, rtol=1e-11, atol=0)
    scale = np.abs(g).max()
    np.testing.assert_allclose(P.acceleration, g, rtol=0, atol=1e-11 * scale)


def test_prism_point_mass_far_away_and_direction():
    half = np.array([2.0, 1.0, 0.5])
    M = RHO * 8 * half.prod()
    # far enough for the quadrupole (~(a/r)^2 / 3) to be < 1e-4, near enough for the corner sums'
    # cancellation (~(r/a)^3 x 1e-16) to stay harmless
    pts = np.array([[300.0, 0, 0], [0, -120.0, 160.0], [150.0, 150.0, -150.0]])
    U, g = prism_potential(-half, half, pts, density=RHO)
    r = np.linalg.norm(pts, axis=1)
    np.testing.assert_allclose(U, -G * M / r, rtol=1e-4)
    np.testing.assert_allclose(g, -G * M * pts / r[:, None] ** 3, rtol=0, atol=2e-4 * G * M / r.min() ** 2)


def test_polyhedron_point_mass_far_away(polyhedron_field):
    m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    V = polyhedron_volume(m.vertices, m.faces)
    np.testing.assert_allclose(V, m.volume, rtol=1e-12)
    pts = np.array([[1e3, 2e3, -5e2], [0.0, 0.0, 5e3]])
    P = polyhedron_field(m.vertices, m.faces, pts, density=RHO)
    r = np.linalg.norm(pts, axis=1)
    np.testing.assert_allclose(P.potential, -G * RHO * V / r, rtol=1e-8)
    gm = -G * RHO * V * pts / r[:, None] ** 3
    np.testing.assert_allclose(P.acceleration, gm, rtol=0, atol=1e-6 * np.abs(gm).max())


def test_polyhedron_sphere_outside_and_interior_parabola(polyhedron_field):
    a = 1.0
    m = trimesh.creation.icosphere(subdivisions=4, radius=a)
    V = polyhedron_volume(m.vertices, m.faces)
    M = RHO * V
    r_out = np.array([1.2, 2.0, 4.0])
    r_in = np.array([0.0, 0.3, 0.6, 0.9])
    d = np.array([0.36, 0.48, 0.8])
    P = polyhedron_field(m.vertices, m.faces, np.concatenate([r_out, r_in])[:, None] * d, density=RHO)
    # the icosphere is within 0.1 % of the sphere in volume: analytic fields to that order
    np.testing.assert_allclose(P.potential[:3], -G * M / r_out, rtol=2e-4)
    a_eff = (3 * V / (4 * np.pi)) ** (1 / 3)
    inner = -(2.0 / 3.0) * np.pi * G * RHO * (3 * a_eff**2 - r_in**2)
    np.testing.assert_allclose(P.potential[3:], inner, rtol=2e-3)
    # inside a sphere g = -(4/3) pi G rho r
    g_in = -(4.0 / 3.0) * np.pi * G * RHO * r_in[:, None] * d
    np.testing.assert_allclose(P.acceleration[3:], g_in, atol=3e-3 * 4 / 3 * np.pi * G * RHO * a)


def test_solid_angle_inside_flag_and_laplacian(polyhedron_field):
    v, f = _box()
    pts = np.array([[0.1, 0.2, 0.3], [5.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.9, 1.4, 0.6]])
    P = polyhedron_field(v, f, pts, density=RHO)
    np.testing.assert_allclose(P.solid_angle, [4 * np.pi, 0.0, 2 * np.pi, 4 * np.pi], atol=1e-12)
    assert P.inside.tolist() == [True, False, False, True]
    assert P.on_surface.tolist() == [False, False, True, False]
    np.testing.assert_allclose(P.laplacian(RHO)[[0, 1]], [4 * np.pi * G * RHO, 0.0], atol=1e-20)


@pytest.mark.parametrize("which", ["polyhedron", "prism"])
def test_acceleration_is_minus_gradient(which, polyhedron_field):
    half = np.array([1.0, 1.5, 0.7])
    v, f = _box(half)

    def field(p):
        if which == "polyhedron":
            P = polyhedron_field(v, f, p, density=RHO)
            return P.potential, P.acceleration
        return prism_potential(-half, half, p, density=RHO)

    pts = np.array([[2.0, 0.5, 0.3], [0.2, -0.4, 0.1], [1.1, 1.6, -0.9]])
    _, g = field(pts)
    step = 1e-5
    for k in range(3):
        e = np.zeros(3)
        e[k] = step
        up, _ = field(pts + e)
        um, _ = field(pts - e)
        np.testing.assert_allclose(-(up - um) / (2 * step), g[:, k], rtol=1e-6, atol=1e-7 * np.abs(g).max())


def test_face_integrals_sum_to_polyhedron(polyhedron_field):
    """Per-face exact integrals (used by the ICQ sum's deepest pieces) add up to the polyhedron's field."""
    m = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    pts = np.array([[0.1, 0.2, -0.3], [2.0, 1.0, 0.5], v[3], 0.5 * (v[f[0, 0]] + v[f[0, 1]])])
    u, w = face_integrals(*(v[f[:, k]][None] - pts[:, None] for k in range(3)))
    P = polyhedron_field(v, f, pts, density=RHO)
    np.testing.assert_allclose(-0.5 * G * RHO * u.sum(1), P.potential, rtol=1e-12)
    np.testing.assert_allclose(
        -G * RHO * w.sum(1), P.acceleration, rtol=0, atol=1e-12 * np.abs(P.acceleration).max()
    )
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(w))


def test_chunking_does_not_change_result():
    m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    pts = np.random.default_rng(3).normal(size=(17, 3))
    a = polyhedron_field_reference(m.vertices, m.faces, pts, density=RHO)
    b = polyhedron_field_reference(m.vertices, m.faces, pts, density=RHO, chunk_elements=500)
    np.testing.assert_allclose(a.potential, b.potential, rtol=1e-13)
    np.testing.assert_allclose(a.acceleration, b.acceleration, rtol=1e-12)


def test_bad_mesh_input(polyhedron_field):
    with pytest.raises(ValueError, match="faces"):
        polyhedron_field(np.zeros((3, 3)), np.zeros((1, 4), int), np.zeros((1, 3)), density=1.0)
    with pytest.raises(ValueError, match="out of range"):
        polyhedron_field(np.zeros((3, 3)), np.array([[0, 1, 5]]), np.zeros((1, 3)), density=1.0)
