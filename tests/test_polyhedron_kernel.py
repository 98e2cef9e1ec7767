"""The float64 Warp polyhedron kernel against the numpy reference, the ESA analytic cube and the peer library."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from spcwarp.gravity.polyhedron import PolyhedronModel, polyhedron_field
from spcwarp.gravity.reference import polyhedron_field_reference

RHO = 2000.0


def _mesh(shared_data, name):
    m = trimesh.load(str(shared_data / name), process=False)
    return np.asarray(m.vertices) * 1e3, np.asarray(m.faces)  # km -> m


def _surface_points(v, f, n, seed=0):
    """Vertices, edge midpoints and face centroids of the mesh (n of each)."""
    rng = np.random.default_rng(seed)
    fi = rng.choice(len(f), n, replace=False)
    verts = v[f[fi, 0]]
    mids = 0.5 * (v[f[fi, 1]] + v[f[fi, 2]])
    cents = v[f[fi]].mean(axis=1)
    return np.concatenate([verts, mids, cents])


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    if a.ndim == 2:
        return np.linalg.norm(a - b, axis=1) / np.linalg.norm(b, axis=1)
    return np.abs(a - b) / np.abs(b)


def test_kernel_matches_reference_outside_inside_and_on_the_surface(device, shared_data):
    v, f = _mesh(shared_data, "itokawa/sbgat_itokawa_16.obj")
    model = PolyhedronModel.from_mesh(v, f)
    rng = np.random.default_rng(1)
    d = rng.normal(size=(8, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    outside = model.centre + d * model.radius * rng.uniform(1.1, 20, size=(8, 1))
    inside = model.centre + 0.1 * d * model.radius  # near the centre of the body
    surface = _surface_points(v, f, 6)
    pts = np.concatenate([outside, inside, surface])
    got = model.field(pts, density=RHO, device=device)
    ref = polyhedron_field_reference(v, f, pts, density=RHO)
    assert np.all(np.isfinite(got.potential)) and np.all(np.isfinite(got.acceleration))
    assert _rel(got.potential, ref.potential).max() < 1e-12
    assert _rel(got.acceleration, ref.acceleration).max() < 1e-11
    np.testing.assert_allclose(got.solid_angle, ref.solid_angle, atol=1e-9)
    assert got.on_surface.tolist() == ref.on_surface.tolist() == [False] * 16 + [True] * 18
    assert got.inside.tolist() == [False] * 8 + [True] * 8 + [False] * 18
    assert np.all(got.potential < 0)


def test_kernel_matches_esa_analytic_cube(device, shared_data):
    refs = shared_data / "polyhedral_gravity_refs"
    nodes = np.loadtxt(refs / "esa_cube.node", comments="#", skiprows=2)[:, 1:]
    faces = np.loadtxt(refs / "esa_cube.face", comments="#", skiprows=2, dtype=int)[:, 1:]
    table = np.loadtxt(refs / "esa_analytic_cube_solution_density42.txt", skiprows=1)
    rho = 42.0
    rows = table[:: max(1, len(table) // 600)]  # ~600 grid points, outside, inside and on the cube
    got = polyhedron_field(nodes, faces, rows[:, :3], density=rho, device=device)
    # the table: V > 0, a = grad V (towards the body); spcwarp: U = -V, the same acceleration
    np.testing.assert_allclose(-got.potential, rows[:, 3], rtol=1e-12, atol=0)
    scale = np.abs(rows[:, 4:]).max()
    np.testing.assert_allclose(got.acceleration, rows[:, 4:], rtol=0, atol=1e-12 * scale)
    inner = np.all(np.abs(rows[:, :3]) < 1, axis=1)
    on = np.all(np.abs(rows[:, :3]) <= 1, axis=1) & ~inner
    assert got.inside.tolist() == inner.tolist() and got.on_surface.tolist() == on.tolist()


def test_cpu_threads_and_point_chunks_do_not_change_the_sum(shared_data, monkeypatch):
    import spcwarp.gravity.polyhedron as poly

    v, f = _mesh(shared_data, "itokawa/sbgat_itokawa_8.obj")
    pts = np.concatenate([_surface_points(v, f, 3), np.random.default_rng(2).normal(size=(7, 3)) * 300.0])
    one = polyhedron_field(v, f, pts, density=RHO, device="cpu", threads=1)
    two = polyhedron_field(v, f, pts, density=RHO, device="cpu", threads=2)
    monkeypatch.setattr(poly, "SCRATCH_BYTES_CPU", 8 * 3 * 3000)  # a few points per launch
    small = polyhedron_field(v, f, pts, density=RHO, device="cpu", threads=2)
    for other in (two, small):
        np.testing.assert_allclose(other.potential, one.potential, rtol=1e-14)
        np.testing.assert_allclose(other.acceleration, one.acceleration, rtol=1e-13, atol=1e-20)
        assert other.on_surface.tolist() == one.on_surface.tolist()


def test_face_data_stays_on_the_device(device):
    box = trimesh.creation.box(extents=(2.0, 3.0, 1.4))
    model = PolyhedronModel.from_mesh(box.vertices, box.faces)
    view = model.view(device)
    model.field([[5.0, 0.0, 0.0]], density=RHO, device=device)
    assert model.view(device) is view  # built once, reused by every call
    assert view.n == 12 and view.edges.shape[0] == 18  # shared edges computed once per point


def test_field_is_continuous_across_faces_edges_and_vertices(device):
    box = trimesh.creation.box(extents=(2.0, 3.0, 1.4))
    model = PolyhedronModel.from_mesh(box.vertices, box.faces)
    on = np.array([[1.0, 0.3, 0.2], [1.0, 1.5, 0.0], [1.0, 1.5, 0.7]])  # face, edge, vertex
    step = np.array([1e-7, 0.0, 0.0])
    f0 = model.field(on, density=RHO, device=device)
    assert np.all(np.isfinite(f0.acceleration)) and np.all(np.isfinite(f0.potential))
    for side in (-1, 1):  # a volume density: potential and acceleration are continuous
        f1 = model.field(on + side * step, density=RHO, device=device)
        np.testing.assert_allclose(f1.potential, f0.potential, rtol=1e-6)
        scale = np.abs(f0.acceleration).max()
        np.testing.assert_allclose(f1.acceleration, f0.acceleration, rtol=0, atol=1e-5 * scale)
        assert f1.inside.tolist() == [side < 0, False, False]  # only the face point goes inside
    assert f0.on_surface.all() and not f0.inside.any()


def test_matches_the_peer_where_it_is_finite_and_is_finite_where_it_is_not(shared_data):
    pg = pytest.importorskip("polyhedral_gravity")
    v, f = _mesh(shared_data, "eros/sbgat_eros_64.obj")
    model = PolyhedronModel.from_mesh(v, f)
    rng = np.random.default_rng(3)
    d = rng.normal(size=(10, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = np.concatenate([model.centre + d * model.radius * 1.5, v[rng.choice(len(v), 10, replace=False)]])
    got = model.field(pts, density=RHO, device="cpu")
    poly = pg.Polyhedron((v, f), RHO, pg.NormalOrientation.OUTWARDS, pg.PolyhedronIntegrity.DISABLE)
    res = pg.evaluate(poly, pts, parallel=True)
    u_peer = -np.array([r[0] for r in res])
    g_peer = np.array([r[1] for r in res])
    ok = np.isfinite(u_peer) & np.all(np.isfinite(g_peer), axis=1)
    assert ok[:10].all()  # off the surface the peer is finite
    assert _rel(got.potential[ok], u_peer[ok]).max() < 1e-10
    assert _rel(got.acceleration[ok], g_peer[ok]).max() < 1e-8
    assert np.all(np.isfinite(got.potential)) and np.all(np.isfinite(got.acceleration))
    assert got.on_surface[10:].all() and not got.on_surface[:10].any()


def test_bad_input():
    from spcwarp.core.errors import SpcwarpError

    box = trimesh.creation.box()
    with pytest.raises(SpcwarpError, match="NaN"):
        polyhedron_field(box.vertices, box.faces, [[np.nan, 0, 0]], density=1.0, device="cpu")
    with pytest.raises(SpcwarpError, match="density"):
        polyhedron_field(box.vertices, box.faces, [[2.0, 0, 0]], density=0.0, device="cpu")
    with pytest.raises(SpcwarpError, match="no faces"):
        PolyhedronModel.from_mesh(box.vertices, np.zeros((0, 3), int))
