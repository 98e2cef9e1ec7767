"""Physical properties (SPEC.md section 8, Eq. 13-14): Warp kernel vs float64 reference, analytic and published."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.special import ellipeinc, ellipkinc

from spcwarp.core.shapemodel import ShapeModel
from spcwarp.io.mesh import read_mesh
from spcwarp.shape.properties import cell_geometry, mesh_properties, properties
from spcwarp.shape.reference import cell_geometry_reference, properties_reference

A, B, C = 3.0, 2.0, 1.5

README = {  # ../shared/data/README.md: volume km^3, area km^2, I/M km^2 ascending
    "itokawa/sbgat_itokawa_8.obj": (0.01728868, 0.3858808, (0.00620337, 0.0204461, 0.0215356)),
    "itokawa/sbgat_itokawa_16.obj": (0.01761598, 0.3923518, (0.00627979, 0.0210393, 0.0221216)),
    "itokawa/sbgat_itokawa_32.obj": (0.01770200, 0.3966175, (0.00630384, 0.0212038, 0.0222840)),
    "bennu/sbg_bennu_nolan2013.obj": (0.06226565, 0.7854677, (0.0232430, 0.0241489, 0.0260693)),
}


def ellipsoid_area(a: float, b: float, c: float) -> float:
    """Surface area of the ellipsoid a > b > c (Legendre's elliptic-integral formula)."""
    phi = np.arccos(c / a)
    m = a * a * (b * b - c * c) / (b * b * (a * a - c * c))
    s = np.sin(phi)
    return 2 * np.pi * c * c + 2 * np.pi * a * b / s * (
        ellipeinc(phi, m) * s * s + ellipkinc(phi, m) * np.cos(phi) ** 2
    )


def _bumpy(q: int) -> ShapeModel:
    """A non-symmetric star-shaped model (off-centre, bumps) whose cells are not planar."""
    m = ShapeModel.ellipsoid(q, A, B, C)
    d = m.vectors / np.linalg.norm(m.vectors, axis=-1, keepdims=True)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    bump = 0.15 * np.sin(3 * x + 1) * np.cos(2 * y - 0.4) + 0.05 * np.sin(2 * z + 0.3) * (1 + x * y)
    r = np.linalg.norm(m.vectors, axis=-1) * (1 + bump)
    return ShapeModel(d * r[..., None] + np.array([0.3, -0.2, 0.1]), "km")


def test_ellipsoid_area_formula_reduces_to_sphere():
    assert ellipsoid_area(1.0 + 1e-7, 1.0, 1.0 - 1e-7) == pytest.approx(4 * np.pi, rel=1e-6)


def test_kernel_matches_float64_reference(device):
    m = _bumpy(12)
    p = properties(m, device=device)
    r = properties_reference(m)
    assert p.unit == "km"
    for name in ("volume", "area", "cell_area", "cell_volume"):
        assert getattr(p, name) == pytest.approx(getattr(r, name), rel=1e-13), name
    np.testing.assert_allclose(p.center_of_mass, r.center_of_mass, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(p.inertia_per_mass, r.inertia_per_mass, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(p.principal_moments_per_mass, r.principal_moments_per_mass, rtol=1e-12)
    np.testing.assert_allclose(p.principal_axes, r.principal_axes, atol=1e-10)


def test_kernel_grid_stride_rows_do_not_change_sums(device):
    import warp as wp

    from spcwarp.shape.properties import property_sums

    m = _bumpy(6)
    verts, _ = m.distinct_vertices()
    wv = wp.array(verts, dtype=wp.vec3d, device=device)
    wq = wp.array(m.quads().astype(np.int32), dtype=wp.vec4i, device=device)
    s1 = property_sums(wv, wq, rows=1)
    s7 = property_sums(wv, wq, rows=7)
    sall = property_sums(wv, wq)
    np.testing.assert_allclose(s7, s1, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(sall, s1, rtol=1e-13, atol=1e-16)


def test_cell_geometry_kernel_matches_reference(device):
    m = _bumpy(8)
    da, om, vb = cell_geometry(m, device=device)
    rda, rom, rvb = cell_geometry_reference(m)
    np.testing.assert_allclose(da, rda, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(om, rom, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(vb, rvb, rtol=1e-14)
    # Eq. 13 with the SPEC's own indexing: dA = (V(i+1,j+1) - V(i,j)) x (V(i+1,j) - V(i,j+1)) / 2
    v = m.vectors
    spec = 0.5 * np.cross(v[:, 1:, 1:] - v[:, :-1, :-1], v[:, :-1, 1:] - v[:, 1:, :-1])
    np.testing.assert_allclose(da, spec.reshape(-1, 3), rtol=1e-12, atol=1e-14)
    # outward, and solid angles of a star-shaped body seen from inside cover the sphere
    assert np.all(np.einsum("ij,ij->i", da, vb - np.array([0.3, -0.2, 0.1])) > 0)
    err = []
    for q in (8, 16, 32):
        _, oms, _ = cell_geometry_reference(ShapeModel.ellipsoid(q, A, B, C))
        assert oms.min() > 0
        err.append(abs(oms.sum() - 4 * np.pi))
    assert err[2] < 1e-3 * 4 * np.pi and err[0] / err[1] > 3.5 and err[1] / err[2] > 3.5


def test_ellipsoid_converges_to_analytic():
    vol = 4 / 3 * np.pi * A * B * C
    area = ellipsoid_area(A, B, C)
    moments = np.sort([(B * B + C * C) / 5, (A * A + C * C) / 5, (A * A + B * B) / 5])
    errs = []
    for q in (8, 16, 32):
        p = properties_reference(ShapeModel.ellipsoid(q, A, B, C))
        e = [
            abs(p.volume - vol) / vol,
            abs(p.area - area) / area,
            np.abs(p.principal_moments_per_mass - moments).max() / moments.max(),
            abs(p.cell_area - area) / area,
        ]
        assert np.linalg.norm(p.center_of_mass) < 1e-12
        np.testing.assert_allclose(np.abs(p.principal_axes), np.eye(3), atol=1e-10)
        errs.append(e)
    errs = np.array(errs)
    assert np.all(errs[2] < [2.5e-3, 1.5e-3, 3e-3, 1.5e-3])
    ratio = errs[:-1] / errs[1:]
    assert np.all(ratio > 3.4) and np.all(ratio < 4.6), ratio  # second order: ~4x per doubling of q


def test_cube_is_exact():
    p = properties_reference(ShapeModel.from_cube(3, 2.0))
    assert p.volume == pytest.approx(64.0, rel=1e-14)
    assert p.area == pytest.approx(96.0, rel=1e-14)
    assert p.cell_area == pytest.approx(96.0, rel=1e-14)
    np.testing.assert_allclose(p.principal_moments_per_mass, [2 * 4.0**2 / 12] * 3, rtol=1e-13)


def test_icq_equals_trimesh_triangle_integrals():
    m = _bumpy(10)
    p = properties_reference(m)
    t = m.to_trimesh()
    assert p.volume == pytest.approx(t.volume, rel=1e-12)
    assert p.area == pytest.approx(t.area, rel=1e-12)
    np.testing.assert_allclose(p.center_of_mass, t.center_mass, rtol=1e-11)
    np.testing.assert_allclose(p.inertia_per_mass, t.moment_inertia / t.volume, rtol=1e-10, atol=1e-12)
    # cell (quad) sums vs triangles: the bilinear cone volume sum Vbar.dA/3 is the mean of the two
    # diagonal splits of each cell, so it differs from the triangles by half the sum of the cells'
    # corner-tetrahedron volumes (the quad-vs-triangle difference), exactly
    verts, _ = m.distinct_vertices()
    qd = m.quads()
    t2 = np.concatenate([qd[:, [0, 1, 3]], qd[:, [1, 2, 3]]])
    other = mesh_properties(verts, t2).volume
    assert p.cell_volume == pytest.approx(0.5 * (p.volume + other), rel=1e-13)
    assert abs(p.cell_volume - p.volume) > 1e-9 * p.volume  # non-planar cells: the difference is real
    # and it shrinks as O(h^2) relative to the volume
    d = [
        abs(properties_reference(_bumpy(q)).cell_volume - properties_reference(_bumpy(q)).volume)
        for q in (8, 16)
    ]
    assert d[0] / d[1] > 3.0
    # the Eq. 13 area |dA| is never larger than the two triangles' area
    assert p.cell_area <= p.area


@pytest.mark.parametrize("name", sorted(README))
def test_shared_models_match_readme(shared_data, name):
    mesh = read_mesh(shared_data / name)
    p = mesh_properties(mesh.vertices, mesh.faces, unit="km")
    vol, area, im = README[name]
    assert p.volume == pytest.approx(vol, rel=1e-6)
    assert p.area == pytest.approx(area, rel=1e-6)
    np.testing.assert_allclose(p.principal_moments_per_mass, im, rtol=1e-5)  # README gives 6 digits
    assert p.volume == pytest.approx(mesh.volume, rel=1e-12)
    np.testing.assert_allclose(p.inertia_per_mass, mesh.moment_inertia / mesh.volume, rtol=1e-9, atol=1e-15)


def test_bennu_matches_published_polyhedron_properties(shared_data):
    mesh = read_mesh(shared_data / "bennu/sbg_bennu_nolan2013.obj")
    p = mesh_properties(mesh.vertices, mesh.faces, unit="km")
    # SmallBodyGravity.jl: volume 0.062265648667955024 km^3, mass 7.329e10 kg, inertia (kg km^2) of the
    # mesh moved to its centre of mass and principal axes (diagonal); its own two versions of that
    # computation differ by 4e-8, hence rtol 1e-6 on the moments
    assert p.volume == pytest.approx(0.062265648667955024, rel=1e-12)
    diag = np.array([1.7034824864278016e9, 1.7698721547961793e9, 1.91062060925109e9]) / 7.329e10
    np.testing.assert_allclose(p.principal_moments_per_mass, diag, rtol=1e-6)


def test_rotation_and_translation_move_results_exactly(device):
    m = _bumpy(8)
    p = properties(m, device=device)
    rot = Rotation.from_euler("zyx", [0.7, -0.3, 1.9]).as_matrix()
    t = np.array([12.5, -3.0, 7.25])
    moved = ShapeModel(m.vectors @ rot.T + t, m.unit)
    pm = properties(moved, device=device)
    assert pm.volume == pytest.approx(p.volume, rel=1e-12)
    assert pm.area == pytest.approx(p.area, rel=1e-12)
    np.testing.assert_allclose(pm.center_of_mass, rot @ p.center_of_mass + t, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pm.inertia_per_mass, rot @ p.inertia_per_mass @ rot.T, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(pm.principal_moments_per_mass, p.principal_moments_per_mass, rtol=1e-10)
    # principal axes rotate with the body (up to the sign convention)
    cos = np.abs(np.einsum("ik,ik->k", pm.principal_axes, rot @ p.principal_axes))
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)
    assert np.linalg.det(pm.principal_axes) == pytest.approx(1.0)


def test_units_scale_results():
    m = _bumpy(6)
    pk = properties_reference(m)
    pm = properties_reference(m.in_unit("m"))
    assert pm.volume == pytest.approx(pk.volume * 1e9, rel=1e-12)
    assert pm.area == pytest.approx(pk.area * 1e6, rel=1e-12)
    np.testing.assert_allclose(pm.principal_moments_per_mass, pk.principal_moments_per_mass * 1e6, rtol=1e-12)
    pc = pk.in_unit("m")
    assert pc.volume == pytest.approx(pm.volume, rel=1e-12) and pc.unit == "m"


def test_inward_or_open_surface_is_rejected():
    m = ShapeModel.ellipsoid(4, 1, 1, 1)
    verts, _ = m.distinct_vertices()
    with pytest.raises(ValueError, match="non-positive volume"):
        mesh_properties(verts, m.triangles()[:, ::-1])
