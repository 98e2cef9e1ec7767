"""Precision at any distance, both paths (exact polyhedron kernel, ICQ cell kernel): the float64 references
near the body, the exact far-field series matched to the direct sums at the switch, and the point-mass limit
(at the centre of mass) from 1e5 km to 1e9 body radii; the potential is never positive."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

from spcwarp.gravity.cells import GravityCellModel, gravity_field
from spcwarp.gravity.constants import FAR_FIELD_RADII, G
from spcwarp.gravity.polyhedron import PolyhedronModel
from spcwarp.gravity.reference import gravity_field_reference, polyhedron_field_reference
from spcwarp.io.icq import read_icq

RHO = 2670.0
KM = 1e3


@pytest.fixture(scope="module")
def eros_mesh(shared_data):
    m = trimesh.load(str(shared_data / "eros" / "sbgat_eros_64.obj"), process=False)
    return np.asarray(m.vertices) * KM, np.asarray(m.faces)


@pytest.fixture(scope="module")
def eros_cells(shared_data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # seam disagreements, averaged by the cell model
        shape = read_icq(
            shared_data / "eros" / "DERIVED_eros_gaskell_q64_ICQ_from_vertex_order.txt", unit="km"
        )
    return shape, GravityCellModel.from_shape(shape)


def _directions(n, seed=0):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _mass_centre(vertices, faces):
    """Centre of mass and volume of a closed mesh (signed tetrahedra), independent of the code under test."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    return (det[:, None] * (a + b + c)).sum(0) / (4 * det.sum()), det.sum() / 6


def _rel(a, b):
    return np.abs(np.asarray(a) / np.asarray(b) - 1.0)


def _far_points(centre, radius):
    """1e5 km and 1e7 km from the body and 1e9 body radii, in four directions each."""
    d = _directions(4, seed=5)
    dist = np.array([1e5 * KM, 1e7 * KM, 1e9 * radius])
    return (centre + d[None] * dist[:, None, None]).reshape(-1, 3), np.repeat(dist, 4)


def test_polyhedron_near_the_body_matches_float64_reference(eros_mesh):
    v, f = eros_mesh
    model = PolyhedronModel.from_mesh(v, f)
    d = _directions(3)
    pts = np.concatenate(
        [model.centre + d * model.radius * k for k in (1.05, 4.0, 16.0, 0.9 * FAR_FIELD_RADII)]
    )
    got = model.field(pts, density=RHO, device="cpu")
    ref = polyhedron_field_reference(v, f, pts, density=RHO)
    assert _rel(got.potential, ref.potential).max() < 1e-11


def test_polyhedron_series_is_matched_to_the_direct_sum_at_the_switch(eros_mesh):
    v, f = eros_mesh
    model = PolyhedronModel.from_mesh(v, f)
    d = _directions(4, seed=1)
    pts = np.concatenate([model.centre + d * model.radius * FAR_FIELD_RADII * k for k in (0.99, 1.01, 1.5)])
    series = model.field(pts[4:], density=RHO, device="cpu")  # beyond the switch: the series
    direct = model.field(pts, density=RHO, device="cpu", far_radii=None)
    assert _rel(series.potential, direct.potential[4:]).max() < 1e-9
    g_rel = np.linalg.norm(series.acceleration - direct.acceleration[4:], axis=1) / np.linalg.norm(
        direct.acceleration[4:], axis=1
    )
    assert g_rel.max() < 1e-8
    # the switch itself is seamless: just inside (direct) and just outside (series) differ by the field's change
    both = model.field(pts[:8], density=RHO, device="cpu")
    assert _rel(both.potential, direct.potential[:8]).max() < 1e-9


def test_polyhedron_far_field_is_the_point_mass_at_any_distance(eros_mesh):
    v, f = eros_mesh
    model = PolyhedronModel.from_mesh(v, f)
    com, volume = _mass_centre(v, f)
    pts, dist = _far_points(model.centre, model.radius)
    got = model.field(pts, density=RHO, device="cpu")
    r = np.linalg.norm(pts - com, axis=1)
    gm = G * RHO * volume
    # the next term (quadrupole about the centre of mass) is below (R / r)^2 of the monopole
    assert np.all(_rel(got.potential, -gm / r) <= (model.radius / dist) ** 2 + 1e-12)
    g_pm = -gm * (pts - com) / r[:, None] ** 3
    g_rel = np.linalg.norm(got.acceleration - g_pm, axis=1) / np.linalg.norm(g_pm, axis=1)
    assert np.all(g_rel <= 3 * (model.radius / dist) ** 2 + 1e-12)
    # the direct sum alone is far off there (cancellation of the face terms): the series is what saves it
    direct = model.field(pts[:1], density=RHO, device="cpu", far_radii=None)
    assert _rel(direct.potential, -gm / r[:1])[0] > 1e-6


def test_never_a_positive_potential(eros_mesh, eros_cells):
    v, f = eros_mesh
    model = PolyhedronModel.from_mesh(v, f)
    d = _directions(3, seed=9)
    for centre, radius, field in (
        (model.centre, model.radius, lambda p: model.field(p, density=RHO, device="cpu")),
        (
            eros_cells[1].origin,
            eros_cells[1].radius,
            lambda p: gravity_field(eros_cells[1], p, density=RHO, device="cpu"),
        ),
    ):
        pts = np.concatenate([centre + d * k for k in (1e17 * KM, 1e12 * radius, 3.0 * radius)])
        res = field(pts)
        assert np.all(np.isfinite(res.potential)) and np.all(res.potential < 0)
        assert np.all(np.einsum("ij,ij->i", res.acceleration, pts - centre) < 0)  # towards the body


def test_cells_match_float64_reference_from_the_surface_region_to_far_away(eros_cells):
    shape, cells = eros_cells
    d = _directions(3, seed=2)
    near = [1.2, 4.0, 0.9 * FAR_FIELD_RADII]  # the float32 cell kernel
    far = [1.1 * FAR_FIELD_RADII, 300.0, 1e5 * KM / cells.radius]  # the series (1e5 km: ~5700 radii)
    pts = np.concatenate([cells.origin + d * cells.radius * k for k in near + far])
    got = gravity_field(cells, pts, density=RHO, device="cpu")
    ref = gravity_field_reference(cells, pts, density=RHO)
    rel = _rel(got.potential, ref.potential)
    assert rel[:9].max() < 2e-7  # float32 terms, float64 sums
    assert rel[9:].max() < 1e-9  # exact series of the same bilinear-patch body
    g_rel = np.linalg.norm(got.acceleration - ref.acceleration, axis=1) / np.linalg.norm(
        ref.acceleration, axis=1
    )
    assert g_rel.max() < 1e-6
    # without the series the float32 cell sum degrades with distance (1e5 km: ~1e-5, the bug this fixes)
    plain = gravity_field(cells, pts[-3:], density=RHO, device="cpu", far_radii=None)
    assert _rel(plain.potential, ref.potential[-3:]).max() > 1e-6


def test_cells_far_field_is_the_point_mass_at_any_distance(eros_cells):
    shape, cells = eros_cells
    verts, faces = cells.triangles()  # the two-triangle surface: centre of mass within O(h^2) of the patches'
    com, _ = _mass_centre(verts, faces)
    pts, dist = _far_points(cells.origin, cells.radius)
    got = gravity_field(cells, pts, density=RHO, device="cpu")
    r = np.linalg.norm(pts - cells.origin - com, axis=1)
    gm = G * RHO * cells.volume()  # the exact volume of the patch body
    assert np.all(
        _rel(got.potential, -gm / r) <= (cells.radius / dist) ** 2 + 1e-4 * cells.radius / dist + 1e-12
    )
    assert np.all(_rel(got.potential[4:], -gm / r[4:]) < 1e-9)  # 1e7 km and 1e9 radii


def test_cube_icq_far_field_and_near_analytic(shared_data):
    from spcwarp.gravity.polyhedron import prism_potential

    shape = read_icq(shared_data / "cube_q8_m.icq", unit="m")
    cells = GravityCellModel.from_shape(shape)
    pts = np.array([[3.0, 0.5, -0.2], [0.0, 1e9 * cells.radius, 0.0], [1e20, 1e20, 0.0]])
    got = gravity_field(cells, pts, density=1000.0, device="cpu")
    u, _ = prism_potential([-1, -1, -1], [1, 1, 1], pts[:1], density=1000.0)
    assert _rel(got.potential[0], u[0]) < 1e-6
    # a cube has no degree-2 terms: the point mass holds to (R / r)^4 far away
    np.testing.assert_allclose(got.potential[1:], -G * 8000.0 / np.linalg.norm(pts[1:], axis=1), rtol=1e-12)
