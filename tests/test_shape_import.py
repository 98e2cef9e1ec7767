"""Import of closed triangle meshes into ICQ form by radial ray casting (Warp kernel vs float64 reference)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.shapemodel import ShapeModel, icq_directions
from spcwarp.io.mesh import read_mesh, write_mesh
from spcwarp.shape.icq import check_closed, import_mesh
from spcwarp.shape.properties import mesh_properties, properties
from spcwarp.shape.reference import import_mesh_reference

DATA = Path(__file__).parent / "data"
ITOKAWA8 = DATA / "itokawa_q8_sbgat.obj"


def test_kernel_matches_reference_on_real_model(device):
    mesh = read_mesh(ITOKAWA8)
    m, rep = import_mesh(mesh, 6, unit="km", device=device, return_report=True)
    r, rrep = import_mesh_reference(mesh, 6, unit="km", return_report=True)
    scale = np.linalg.norm(mesh.vertices, axis=1).max()
    np.testing.assert_allclose(m.vectors, r.vectors, atol=2e-6 * scale, rtol=0)
    assert m.unit == "km" and m.q == 6
    np.testing.assert_allclose(rep.center, mesh_properties(mesh.vertices, mesh.faces).center_of_mass)
    assert rep.n_rays == 6 * 36 + 2 and rep.n_multiple == rrep.n_multiple
    assert m.seam_report(rtol=1e-12).ok  # seams come out identical


def test_round_trip_icq_obj_icq_exact_directions(tmp_path, device):
    # an ICQ model whose vectors lie along the ICQ directions comes back through OBJ when cast from the
    # origin: every ray passes exactly through a mesh vertex (watertight ray-triangle test needed)
    m = ShapeModel.ellipsoid(7, 3.0, 2.0, 1.5, unit="km")
    p = tmp_path / "e.obj"
    write_mesh(m, p)
    back = import_mesh(read_mesh(p), 7, unit="km", center=(0, 0, 0), device=device)
    np.testing.assert_allclose(back.vectors, m.vectors, rtol=0, atol=3e-6 * 3.0)


def test_imported_points_lie_on_the_surface(device):
    a, b, c = 3.0, 2.0, 1.5
    fine = ShapeModel.ellipsoid(40, a, b, c).to_trimesh()
    m = import_mesh(fine, 5, unit="m", device=device)
    v = m.vectors.reshape(-1, 3)
    # on the fine polyhedron: inside the ellipsoid by at most its chord error, along the ICQ directions
    level = (v[:, 0] / a) ** 2 + (v[:, 1] / b) ** 2 + (v[:, 2] / c) ** 2
    assert np.all(level <= 1 + 1e-5) and np.all(level > 1 - 5e-3)
    d = v / np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_allclose(d, icq_directions(5).reshape(-1, 3), atol=1e-6)  # centroid ~ origin


def test_outermost_hit_fills_overhangs(device):
    # two closed components: a sphere and a small satellite sphere beyond it along +x; radial lines
    # through the satellite cross the surface three times; the outermost (far side of it) is kept
    body = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    moon = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    moon.apply_translation([1.6, 0, 0])
    both = trimesh.util.concatenate([body, moon])
    m, rep = import_mesh(both, 8, unit="m", center=(0, 0, 0), device=device, return_report=True)
    assert rep.n_multiple > 0 and rep.max_gap == pytest.approx(0.9, abs=0.02)
    r = np.linalg.norm(m.vectors, axis=-1)
    assert r.max() == pytest.approx(1.9, abs=0.01)  # far side of the satellite along +x
    assert r[4, 4, 4] == pytest.approx(1.9, abs=0.01)  # face 5 centre is +x
    ref = import_mesh_reference(both, 8, unit="m", center=(0, 0, 0))
    np.testing.assert_allclose(m.vectors, ref.vectors, atol=1e-5)


def test_misses_are_a_clear_error(device):
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    with pytest.raises(SpcwarpError, match="never meet the mesh"):
        import_mesh(sphere, 4, unit="m", center=(3.0, 0, 0), device=device)
    torus = trimesh.creation.torus(major_radius=2.0, minor_radius=0.5)
    with pytest.raises(SpcwarpError, match="centre is outside"):
        import_mesh(torus, 4, unit="m", device=device)
    with pytest.raises(SpcwarpError, match="never meet"):
        import_mesh_reference(torus, 3, unit="m")


def test_bad_arguments():
    sphere = trimesh.creation.icosphere(subdivisions=1)
    with pytest.raises(ValueError, match="q must be a positive integer"):
        import_mesh(sphere, 0, unit="m", device="cpu")
    with pytest.raises(ValueError, match="unknown length unit"):
        import_mesh(sphere, 2, unit="inch", device="cpu")
    with pytest.raises(ValueError, match="unknown device"):
        import_mesh(sphere, 2, unit="m", device="tpu:3")


def test_check_closed():
    sphere = trimesh.creation.icosphere(subdivisions=1)
    check_closed(sphere)
    holed = trimesh.Trimesh(sphere.vertices, sphere.faces[1:], process=False)
    with pytest.raises(SpcwarpError, match="not closed"):
        check_closed(holed, name="holed.obj")
    inward = trimesh.Trimesh(sphere.vertices, sphere.faces[:, ::-1], process=False)
    with pytest.raises(SpcwarpError, match="inward"):
        check_closed(inward)


def test_itokawa_import_at_own_q(shared_data):
    """Resampling a published model at its own q along the ICQ directions (the files' vectors are not
    radial: Gaskell's vertices moved along their normals) loses the chord error of two linear
    interpolations; the loss falls with q and is within 1 % (area 1.5 %) at q = 32 and below 0.5 % at 2q."""
    errors = []
    for q in (8, 16, 32):
        mesh = read_mesh(shared_data / f"itokawa/sbgat_itokawa_{q}.obj")
        ref = mesh_properties(mesh.vertices, mesh.faces, unit="km")
        p = properties(import_mesh(mesh, q, unit="km", device="cpu"), device="cpu")
        errors.append(
            [
                abs(p.volume / ref.volume - 1),
                abs(p.area / ref.area - 1),
                np.abs(p.principal_moments_per_mass / ref.principal_moments_per_mass - 1).max(),
            ]
        )
        if q == 32:
            p64 = properties(import_mesh(mesh, 64, unit="km", device="cpu"), device="cpu")
            assert p64.volume == pytest.approx(ref.volume, rel=5e-3)
            assert p64.area == pytest.approx(ref.area, rel=5e-3)
            np.testing.assert_allclose(
                p64.principal_moments_per_mass, ref.principal_moments_per_mass, rtol=5e-3
            )
    errors = np.array(errors)
    assert np.all(errors[2] < [0.01, 0.015, 0.01]), errors
    assert np.all(errors[0] > errors[1]) and np.all(errors[1] > errors[2]), errors


# ------------------------------------------------------------------ exact recovery of ICQ meshes


def test_recover_icq_from_shuffled_mesh():
    from spcwarp.shape.icq import recover_icq

    m = ShapeModel.ellipsoid(7, 3.0, 2.0, 1.5)
    t = m.to_trimesh()
    rng = np.random.default_rng(3)
    perm = rng.permutation(len(t.vertices))
    inv = np.argsort(perm)
    faces = inv[np.asarray(t.faces)].reshape(-1, 2, 3)[rng.permutation(len(t.faces) // 2)].reshape(-1, 3)
    r = recover_icq(trimesh.Trimesh(t.vertices[perm], faces, process=False), unit="km")
    assert r is not None and r.unit == "km"
    np.testing.assert_array_equal(r.vectors, m.vectors)  # same labels, same orientation


def test_recover_icq_rejects_other_meshes(shared_data):
    from spcwarp.shape.icq import recover_icq

    assert recover_icq(read_mesh(shared_data / "bennu/sbg_bennu_nolan2013.obj"), unit="km") is None
    assert recover_icq(trimesh.creation.icosphere(subdivisions=2), unit="m") is None
    # an ICQ mesh with its triangles out of order is still recognised (pairs by longest edge) ...
    m = ShapeModel.ellipsoid(3, 1, 1, 1).to_trimesh()
    f = np.asarray(m.faces).copy()
    f[[1, 2]] = f[[2, 1]]
    assert recover_icq(trimesh.Trimesh(m.vertices, f, process=False), unit="m") is not None
    # ... but right counts (q = 3: 56 vertices, 108 triangles) with one edge flipped across two cells
    # is not an ICQ grid
    f = np.asarray(m.faces).copy()
    x, y, z = f[0]
    k = next(
        k
        for k in range(2, len(f))
        for r in range(3)
        if (f[k, r], f[k, (r + 1) % 3]) in ((y, x), (z, y), (x, z))
    )
    a, b, c = f[k]
    shared = {int(x), int(y), int(z)} & {int(a), int(b), int(c)}
    (u,) = {int(x), int(y), int(z)} - shared
    (w,) = {int(a), int(b), int(c)} - shared
    t0 = [int(v) for v in f[0]]
    i = t0.index(u)
    p1, p2 = t0[(i + 1) % 3], t0[(i + 2) % 3]  # triangle (u, p1, p2); the other is (p2, p1, w)
    f[0], f[k] = (u, p1, w), (u, w, p2)
    flipped = trimesh.Trimesh(m.vertices, f, process=False)
    assert flipped.is_watertight and flipped.is_winding_consistent
    assert recover_icq(flipped, unit="m") is None


def test_itokawa_recovered_at_own_q_within_quad_triangle_difference(shared_data):
    from spcwarp.shape.icq import recover_icq

    for q in (8, 16, 32):
        mesh = read_mesh(shared_data / f"itokawa/sbgat_itokawa_{q}.obj")
        ref = mesh_properties(mesh.vertices, mesh.faces, unit="km")
        m = recover_icq(mesh, unit="km")
        assert m is not None and m.q == q
        p = properties(m, device="cpu")
        tol = 3e-3  # the files split each cell along the other diagonal: that difference only
        assert p.volume == pytest.approx(ref.volume, rel=tol)
        assert p.area == pytest.approx(ref.area, rel=tol)
        np.testing.assert_allclose(p.principal_moments_per_mass, ref.principal_moments_per_mass, rtol=tol)
        # the bilinear cell volume (Eq. 13-14) is the mean of both splits, so it lies between them
        lo, hi = sorted([p.volume, ref.volume])
        assert lo <= p.cell_volume <= hi
