"""ICQ files, seams, normals, densification and mesh files (SPEC.md section 7)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from spcwarp.core.errors import InputFileError
from spcwarp.core.shapemodel import ShapeModel, cube_points_int, distinct_index, icq_directions
from spcwarp.io.icq import read_icq, write_icq
from spcwarp.io.mesh import read_mesh, write_mesh
from spcwarp.shape.icq import densify, grid_neighbours, vertex_normals


def _write_lines(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def _icq_lines(model: ShapeModel, fmt="{: .10e}") -> list[str]:
    v = model.vectors.reshape(-1, 3)
    return [f"{model.q:6d}"] + [" ".join(fmt.format(x) for x in row) for row in v]


# ------------------------------------------------------------------ read/write


def test_write_read_round_trip_exact(tmp_path):
    m = ShapeModel.ellipsoid(5, 3.0, 2.0, 1.25, unit="km")
    p = tmp_path / "e.icq"
    write_icq(m, p)
    r = read_icq(p, unit="km")
    assert r.q == 5 and r.unit == "km"
    np.testing.assert_array_equal(r.vectors, m.vectors)
    assert r.albedo is None
    lines = p.read_text().splitlines()
    assert lines[0].strip() == "5" and len(lines) == 1 + 6 * 36
    assert not list(tmp_path.glob(".*"))  # no temporary left behind


def test_albedo_column_kept(tmp_path):
    m0 = ShapeModel.ellipsoid(3, 1.0, 1.0, 1.0)
    alb = np.linspace(0.1, 0.9, m0.vectors[..., 0].size).reshape(m0.vectors.shape[:3])
    m = ShapeModel(m0.vectors, "m", alb)
    p = tmp_path / "a.icq"
    write_icq(m, p)
    r = read_icq(p, unit="m")
    np.testing.assert_array_equal(r.albedo, alb)
    assert len(p.read_text().splitlines()[1].split()) == 4


def test_fortran_d_exponents(tmp_path):
    m = ShapeModel.ellipsoid(2, 2.0, 1.5, 1.0)
    lines = _icq_lines(m, "{: .12E}")
    lines = [lines[0]] + [ln.replace("E", "D") for ln in lines[1:]]
    lines[1] = lines[1].replace("D", "d")
    r = read_icq(_write_lines(tmp_path / "d.icq", lines), unit="m")
    np.testing.assert_allclose(r.vectors, m.vectors, rtol=1e-12)


def test_unit_is_explicit(tmp_path):
    p = tmp_path / "u.icq"
    write_icq(ShapeModel.ellipsoid(2, 1, 1, 1), p)
    with pytest.raises(TypeError):
        read_icq(p)  # unit is required
    with pytest.raises(ValueError, match="unknown length unit"):
        read_icq(p, unit="au")
    assert read_icq(p, unit="km").in_unit("m").vectors.max() == pytest.approx(1000.0)


@pytest.mark.parametrize(
    "edit, line, match",
    [
        (lambda L: L[:-5], 217 - 5, "truncated"),
        (lambda L: L + ["1 2 3"], 218, "wrong vector count"),
        (lambda L: ["   0"] + L[1:], 1, "positive integer"),
        (lambda L: ["  -3"] + L[1:], 1, "positive integer"),
        (lambda L: ["  5.5"] + L[1:], 1, "positive integer"),
        (lambda L: ["abc"] + L[1:], 1, "positive integer"),
        (lambda L: ["5 7"] + L[1:], 1, "q alone"),
        (lambda L: [""] + L[1:], 1, "starts with q"),
        (lambda L: L[:10] + ["1.0 x2 3.0"] + L[11:], 11, "field 2 is not a number: 'x2'"),
        (lambda L: L[:20] + ["1.0 nan 3.0"] + L[21:], 21, "NaN or infinite"),
        (lambda L: L[:30] + ["1.0 2.0 inf"] + L[31:], 31, "NaN or infinite"),
        (lambda L: L[:40] + ["1.0 2.0"] + L[41:], 41, "expected 3 fields"),
        (lambda L: L[:1] + ["1 2"] + L[2:], 2, "expected 3 fields"),
        (lambda L: L[:50] + [""] + L[51:], 51, "expected 3 fields"),
    ],
)
def test_reader_rejects_bad_files(tmp_path, edit, line, match):
    m = ShapeModel.ellipsoid(5, 3.0, 2.0, 1.0)
    lines = edit(_icq_lines(m))
    p = _write_lines(tmp_path / "bad.icq", lines)
    with pytest.raises(InputFileError, match=match) as ei:
        read_icq(p, unit="km")
    assert ei.value.line == line
    assert str(ei.value).startswith(f"{p}:{line}:")


def test_reader_rejects_empty_and_binary(tmp_path):
    p = tmp_path / "empty.icq"
    p.write_text("")
    with pytest.raises(InputFileError, match="starts with q"):
        read_icq(p, unit="km")
    b = tmp_path / "bin.icq"
    b.write_bytes(b"\xff\xfe\x00\x81" * 10)
    with pytest.raises(InputFileError, match="not a text"):
        read_icq(b, unit="km")


# ------------------------------------------------------------------ seams


def test_seam_report_flags_disagreeing_duplicates(tmp_path):
    m = ShapeModel.ellipsoid(4, 2.0, 2.0, 2.0)
    lines = _icq_lines(m)
    # label Lv(0, 0, 2) (face 2, i = j = 0) duplicates a face-1 label; move it by 1e-2 of the radius
    lv = 1 + 0 + 0 + 25 * 1
    v = m.vectors[1, 0, 0] * (1 + 1e-2)
    lines[lv] = " ".join(f"{x:.10e}" for x in v)
    # and a tiny published-model-like disagreement (5e-5 of radius) elsewhere, below tolerance
    lv2 = 1 + 4 + 25 * 2  # Lv(4, 0, 3)
    lines[lv2] = " ".join(f"{x:.10e}" for x in m.vectors[2, 0, 4] * (1 + 5e-5))
    p = _write_lines(tmp_path / "s.icq", lines)
    model, rep = read_icq(p, unit="m", return_report=True)
    assert not rep.ok
    assert rep.n_duplicates == 6 * 25 - (6 * 16 + 2)
    assert len(rep.mismatches) == 1
    lab, first, dist = rep.mismatches[0]
    assert lab == lv and dist == pytest.approx(2e-2, rel=1e-6)
    assert 0 < first < lab
    assert rep.max_difference == pytest.approx(2e-2, rel=1e-6)
    assert f"line {lv + 1}" in rep.summary()
    with pytest.warns(UserWarning, match="disagree"):
        read_icq(p, unit="m")
    # a looser tolerance accepts it
    _, rep2 = read_icq(p, unit="m", return_report=True, seam_rtol=2e-2)
    assert rep2.ok


def test_consistent_model_reads_without_warning(tmp_path):
    p = tmp_path / "ok.icq"
    write_icq(ShapeModel.ellipsoid(6, 3, 2, 1), p)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m, rep = read_icq(p, unit="km", return_report=True)
        read_icq(p, unit="km")
    assert rep.ok and rep.max_difference == 0.0


def test_distinct_vertices_and_facets():
    q = 6
    m = ShapeModel.ellipsoid(q, 3, 2, 1)
    verts, idx = m.distinct_vertices()
    assert verts.shape == (6 * q * q + 2, 3)
    np.testing.assert_allclose(verts[idx], m.vectors, atol=1e-15)
    quads = m.quads()
    assert quads.shape == (6 * q * q, 4) and m.triangles().shape == (12 * q * q, 3)
    # every edge of the quad mesh is used by exactly two facets in opposite directions (closed, consistent)
    e = np.concatenate([quads[:, [k, (k + 1) % 4]] for k in range(4)])
    fwd = {tuple(x) for x in e}
    assert len(fwd) == e.shape[0]
    assert all((b, a) in fwd for a, b in fwd)
    # distinct_index returns a copy that callers may modify
    i1, _ = distinct_index(q)
    i1[:] = 0
    assert distinct_index(q)[0].max() == 6 * q * q + 1


# ------------------------------------------------------------------ normals


def _ellipsoid_normals(m, a, b, c):
    n = m.vectors / np.array([a * a, b * b, c * c])
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def test_grid_neighbours_are_one_step_away():
    q = 5
    cp = cube_points_int(q)
    idx, _ = distinct_index(q)
    pts = np.zeros((6 * q * q + 2, 3), dtype=np.int64)
    pts[idx.reshape(-1)] = cp.reshape(-1, 3)
    nb = grid_neighbours(q)
    d = np.abs(pts[nb] - cp[..., None, :]).sum(axis=-1)  # L1 distance in units of 1/q
    # one grid step (2 / q on the cube) everywhere, also across edges: (q, y, q) -> (q, y, q - 2)
    assert np.all(d == 2)
    # corner vertices: exactly three distinct neighbours
    corner = np.all(np.abs(cp) == q, axis=-1)
    assert corner.sum() == 24
    for f, j, i in zip(*np.nonzero(corner), strict=True):
        assert len(set(nb[f, j, i])) == 3
    assert all(len(set(r)) == 4 for r in nb[~corner])


def test_normals_outward_and_converge_on_ellipsoid():
    a, b, c = 3.0, 2.0, 1.5
    errs = []
    for q in (8, 16, 32):
        m = ShapeModel.ellipsoid(q, a, b, c)
        n = vertex_normals(m)
        np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-14)
        ref = _ellipsoid_normals(m, a, b, c)
        cosang = np.einsum("...k,...k", n, ref)
        assert cosang.min() > 0.99  # outward everywhere, corners included
        errs.append(np.degrees(np.arccos(np.clip(cosang, -1, 1))).max())
        # labels sharing a cube point have the same normal
        _, idx = m.distinct_vertices()
        first = np.zeros((6 * q * q + 2, 3))
        first[idx.reshape(-1)] = n.reshape(-1, 3)
        np.testing.assert_allclose(first[idx], n, atol=1e-12)
    assert errs[0] / errs[1] > 3.0 and errs[1] / errs[2] > 3.0


def test_normals_of_sphere_are_radial_at_symmetric_points():
    m = ShapeModel.ellipsoid(4, 1.0, 1.0, 1.0)
    n = vertex_normals(m)
    d = icq_directions(4)
    # face centres and cube corners are symmetric: the discrete normal is exactly radial there
    np.testing.assert_allclose(n[:, 2, 2], d[:, 2, 2], atol=1e-14)
    np.testing.assert_allclose(n[:, 0, 0], d[:, 0, 0], atol=1e-14)


# ------------------------------------------------------------------ densify


def test_densify_keeps_old_points_and_bilinear():
    m = ShapeModel.ellipsoid(4, 3, 2, 1)
    alb = np.arange(m.vectors[..., 0].size, dtype=float).reshape(m.vectors.shape[:3])
    m = ShapeModel(m.vectors, "m", alb)
    d = densify(m)
    assert d.q == 8
    np.testing.assert_array_equal(d.vectors[:, ::2, ::2], m.vectors)
    np.testing.assert_allclose(d.vectors[:, 1, 0], 0.5 * (m.vectors[:, 0, 0] + m.vectors[:, 1, 0]))
    np.testing.assert_allclose(d.vectors[:, 3, 5], m.vectors[:, 1:3, 2:4].reshape(6, 4, 3).mean(axis=1))
    np.testing.assert_allclose(d.albedo[:, 1, 1], m.albedo[:, 0:2, 0:2].reshape(6, 4).mean(axis=1))
    # seams stay consistent: duplicated labels of the densified model coincide
    assert d.seam_report(rtol=1e-14).ok
    # a planar model (cube) densifies onto the same surface: volume unchanged
    from spcwarp.shape.reference import properties_reference

    c = ShapeModel.from_cube(3, 2.0)
    assert properties_reference(densify(c)).volume == pytest.approx(64.0, rel=1e-13)


# ------------------------------------------------------------------ conversion to the triangle mesh


def test_to_mesh_is_the_triangle_mesh_of_the_distinct_vertices():
    from spcwarp.core.mesh import TriangleMesh
    from spcwarp.shape.reference import properties_reference

    m0 = ShapeModel.ellipsoid(4, 3.0, 2.0, 1.25, unit="km")
    alb = np.linspace(0.5, 1.5, m0.vectors[..., 0].size).reshape(m0.vectors.shape[:3])
    m = ShapeModel(m0.vectors, "km", alb)
    verts, index = m.distinct_vertices()
    mesh = m.to_mesh()  # metres by default
    assert isinstance(mesh, TriangleMesh)
    assert mesh.n_vertices == m.n_vertices and mesh.n_triangles == m.n_triangles
    np.testing.assert_allclose(mesh.vertices, verts * 1000.0, rtol=1e-15)
    np.testing.assert_array_equal(mesh.triangles, m.triangles())
    # albedo: the mean of the labels that share each vertex (seam labels included)
    expect = np.array([alb.reshape(-1)[index.reshape(-1) == k].mean() for k in range(m.n_vertices)])
    np.testing.assert_allclose(mesh.albedo, expect, rtol=1e-14)
    # outward triangles: the enclosed volume is the model's (in m^3)
    assert mesh.volume() == pytest.approx(properties_reference(m.in_unit("m")).volume, rel=1e-12)
    # in the model's own unit, and without albedo
    km = m0.to_mesh(unit="km")
    np.testing.assert_array_equal(km.vertices, verts)
    assert km.albedo is None
    # what every stage gets from a ShapeModel
    np.testing.assert_array_equal(TriangleMesh.coerce(m).vertices, mesh.vertices)
    with pytest.raises(ValueError, match="unknown length unit"):
        m.to_mesh(unit="au")


# ------------------------------------------------------------------ mesh files


@pytest.mark.parametrize("suffix", [".obj", ".ply"])
def test_mesh_file_round_trip(tmp_path, suffix):
    m = ShapeModel.ellipsoid(5, 3, 2, 1, unit="km")
    p = tmp_path / f"m{suffix}"
    write_mesh(m, p)
    mesh = read_mesh(p)
    verts, _ = m.distinct_vertices()
    assert len(mesh.vertices) == m.n_vertices and len(mesh.faces) == m.n_triangles
    np.testing.assert_allclose(mesh.vertices, verts, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(mesh.faces, m.triangles())
    assert not [x for x in tmp_path.iterdir() if x.name.startswith(".")]


def test_write_mesh_rejects_unknown_suffix(tmp_path):
    with pytest.raises(ValueError, match="suffix"):
        write_mesh(ShapeModel.ellipsoid(2, 1, 1, 1), tmp_path / "x.icq")


def test_read_mesh_errors(tmp_path):
    bad = tmp_path / "bad.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(InputFileError, match="bad.obj"):
        read_mesh(bad)
    with pytest.raises(FileNotFoundError):
        read_mesh(tmp_path / "none.obj")
