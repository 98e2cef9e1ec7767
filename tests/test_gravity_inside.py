"""``inside`` and ``on_surface`` flags: exact on faces, edges and vertices (convex and concave), a stated
tolerance off them, the potential's meaning inside (Poisson), the ICQ path, and the CLI outputs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from spcwarp.cli.main import main
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.gravity.cells import gravity_field
from spcwarp.gravity.constants import SURFACE_TOLERANCE
from spcwarp.gravity.polyhedron import G, PolyhedronModel, polyhedron_field
from spcwarp.gravity.reference import polyhedron_field_reference
from spcwarp.io.icq import write_icq
from spcwarp.io.mesh import read_mesh, write_mesh

RHO = 2000.0


def _both(v, f, pts, device):
    return (
        polyhedron_field(v, f, pts, density=RHO, device=device),
        polyhedron_field_reference(v, f, pts, density=RHO),
    )


def _l_block():
    """A non-convex L-shaped prism, z in [-0.5, 0.5] (concave edge along x = y = 0), outward triangles."""
    poly = np.array([[-1, -1], [1, -1], [1, 0], [0, 0], [0, 1], [-1, 1]], dtype=float)  # counter-clockwise
    n = len(poly)
    v = np.concatenate([np.c_[poly, np.full(n, -0.5)], np.c_[poly, np.full(n, 0.5)]])
    cap = [(0, 1, 2), (0, 2, 3), (0, 3, 4), (0, 4, 5)]  # a fan from the convex corner 0, inside the L
    faces = [(a + n, b + n, c + n) for a, b, c in cap] + [(a, c, b) for a, b, c in cap]
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, j + n), (i, j + n, i + n)]
    return v, np.array(faces)


def test_flags_on_faces_edges_vertices_of_a_box(device):
    box = trimesh.creation.box(extents=(2.0, 3.0, 1.4))
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    tri = v[f]
    centroids = tri.mean(axis=1)  # on faces (the case that read as inside before)
    midpoints = 0.5 * (tri[:, 0] + tri[:, 1])  # on edges, also the faces' diagonals
    pts = np.concatenate([centroids, midpoints, v, [[0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]])
    for res in _both(v, f, pts, device):
        assert res.on_surface[:-3].all() and not res.on_surface[-3:].any()
        assert not res.inside[:-3].any() and res.inside[-3:].tolist() == [True, True, False]
        assert np.all(np.isfinite(res.potential)) and np.all(np.isfinite(res.acceleration))
    # solid-angle sum: 2 pi on a face, pi on a (convex, right-angle) edge, pi / 2 at a corner
    res = polyhedron_field(
        v, f, [[1.0, 0.3, 0.1], [1.0, 1.5, 0.0], [1.0, 1.5, 0.7]], density=RHO, device=device
    )
    np.testing.assert_allclose(res.solid_angle, [2 * np.pi, np.pi, np.pi / 2], atol=1e-12)


def test_tolerance_off_the_surface():
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    model = PolyhedronModel.from_mesh(box.vertices, box.faces)
    tol = SURFACE_TOLERANCE * model.radius
    d = np.array([[1.0, 0.0, 0.0]])
    pts = np.concatenate([d * (1 - 0.5 * tol), d * (1 - 2 * tol), d * (1 + 0.5 * tol), d * (1 + 2 * tol)])
    res = model.field(pts, density=RHO, device="cpu")
    assert res.on_surface.tolist() == [True, False, True, False]
    assert res.inside.tolist() == [False, True, False, False]


def test_flags_on_a_concave_body(device):
    v, f = _l_block()
    pts = np.array(
        [
            [0.0, 0.0, 0.0],  # on the concave (270 deg) edge
            [0.0, 0.0, 0.5],  # the concave corner of the top face
            [0.5, 0.5, 0.0],  # outside, in the notch
            [-0.5, -0.5, 0.0],  # inside
            [0.5, 0.0, 0.2],  # on a face next to the notch
        ]
    )
    for res in _both(v, f, pts, device):
        assert res.on_surface.tolist() == [True, True, False, False, True]
        assert res.inside.tolist() == [False, False, False, True, False]
    res = polyhedron_field(v, f, pts[:1], density=RHO, device=device)
    np.testing.assert_allclose(res.solid_angle, [3 * np.pi], atol=1e-12)  # twice the 270 deg dihedral


def test_real_mesh_every_face_and_edge_is_on_the_surface(shared_data, device):
    m = trimesh.load(str(shared_data / "itokawa" / "sbgat_itokawa_8.obj"), process=False)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    c = tri.mean(axis=1)
    h = 1e-4 * np.linalg.norm(v, axis=1).max()
    pts = np.concatenate([c, 0.5 * (tri[:, 0] + tri[:, 2]), c - h * n, c + h * n])
    res = polyhedron_field(v, f, pts, density=RHO, device=device)
    k = len(f)
    assert res.on_surface[: 2 * k].all() and not res.inside[: 2 * k].any()
    assert not res.on_surface[2 * k :].any()
    assert res.inside[2 * k : 3 * k].all() and not res.inside[3 * k :].any()


def test_potential_inside_is_the_homogeneous_body(device):
    """Inside, the field is that of the body at the point: Laplacian 4 pi G rho (Poisson), negative, finite."""
    box = trimesh.creation.box(extents=(2.0, 3.0, 1.4))
    p0 = np.array([0.2, -0.3, 0.1])
    step = 1e-3
    offsets = np.concatenate([np.zeros((1, 3)), np.eye(3) * step, -np.eye(3) * step])
    res = polyhedron_field(box.vertices, box.faces, p0 + offsets, density=RHO, device=device)
    lap = (res.potential[1:].sum() - 6 * res.potential[0]) / step**2
    assert lap == pytest.approx(4 * np.pi * G * RHO, rel=1e-5)
    assert res.inside.all() and np.all(res.potential < 0)
    np.testing.assert_allclose(res.laplacian(RHO), 4 * np.pi * G * RHO, rtol=1e-12)


def test_icq_flags(device):
    shape = ShapeModel.ellipsoid(6, 300.0, 200.0, 150.0, unit="m")
    verts, _ = shape.distinct_vertices()
    pts = np.concatenate([verts[:20], 0.5 * verts[20:25], 1.5 * verts[25:30], [[1e9, 0.0, 0.0]]])
    res = gravity_field(shape, pts, density=RHO, device=device, flags=True)
    assert res.on_surface[:20].all() and not res.on_surface[20:].any()
    assert res.inside.tolist() == [False] * 20 + [True] * 5 + [False] * 6
    assert gravity_field(shape, pts[:2], density=RHO, device=device).inside is None  # only when asked


@pytest.mark.parametrize("kind", ["icq", "mesh"])
def test_cli_field_reports_inside_in_json_text_and_csv(tmp_path, capsys, kind):
    shape = ShapeModel.ellipsoid(6, 0.3, 0.2, 0.15, unit="km")
    path = tmp_path / ("body.icq" if kind == "icq" else "body.obj")
    if kind == "icq":
        write_icq(shape, path)
        vertex = shape.distinct_vertices()[0][7]
    else:
        write_mesh(shape, path)
        vertex = np.asarray(read_mesh(path).vertices)[7]  # as written (the file's digits)
    pts = tmp_path / "pts.csv"
    pts.write_text("x,y,z\n0.01,0.02,0\n" + ",".join(repr(float(c)) for c in vertex) + "\n2,0,0\n")
    base = ["gravity", "field", str(path), "--density", str(RHO), "--points", str(pts)]
    assert main([*base, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["inside"] == [True, False, False] and out["on_surface"] == [False, True, False]
    assert "inside" in out["inside_definition"]
    assert main([*base, "--out", str(tmp_path / "field.csv")]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[2].endswith("inside on_surface") and text[3].endswith(" 1 0") and text[4].endswith(" 0 1")
    rows = (tmp_path / "field.csv").read_text().splitlines()
    assert rows[0].split(",")[-2:] == ["inside", "on_surface"]
    assert [r.split(",")[-2:] for r in rows[1:]] == [["1", "0"], ["0", "1"], ["0", "0"]]
    assert float(rows[1].split(",")[3]) == pytest.approx(out["potential"][0], rel=1e-15)
    # the CSV is an output: not replaced without --overwrite
    assert main([*base, "--out", str(tmp_path / "field.csv")]) == 2
    assert main([*base, "--out", str(tmp_path / "field.csv"), "--overwrite"]) == 0
