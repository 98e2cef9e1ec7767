"""Spherical harmonics of homogeneous polyhedra, harmonic field evaluation, SHADR tables, Bouguer maps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import factorial, lpmv

from spcwarp.core.errors import InputFileError
from spcwarp.core.harmonicfield import MGAL, HarmonicField, normalisation
from spcwarp.core.shapemodel import ShapeModel, cube_points
from spcwarp.gravity import harmonics as h
from spcwarp.gravity import reference as gref
from spcwarp.gravity.polyhedron import G, polyhedron_field
from spcwarp.io.gravityfiles import write_anomaly_csv
from spcwarp.io.shadr import read_shadr, write_shadr
from spcwarp.viz.gravity import anomaly_figure


def _mesh(shape):
    v, _ = shape.distinct_vertices()
    return v, shape.triangles()


def _box(q, a, b, c):
    """Rectangular box with half-edges a, b, c as an ICQ model (scaled cube points: exact)."""
    return ShapeModel(cube_points(q) * np.array([a, b, c]))


def _centroid(v, t):
    a, b, c = (v[t[:, i]] for i in range(3))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    return (det[:, None] * (a + b + c) / 4.0).sum(axis=0) / det.sum()


@pytest.fixture(scope="module")
def itokawa8(shared_data):
    import trimesh

    m = trimesh.load(str(shared_data / "itokawa" / "sbgat_itokawa_8.obj"), process=False)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


# -- building blocks ------------------------------------------------------------------------------
def test_solid_harmonics_match_scipy_legendre():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(40, 3)) * rng.uniform(0.3, 2.0, size=(40, 1))
    nmax = 14
    ec, es = gref.solid_harmonics_reference(p, nmax)
    r = np.linalg.norm(p, axis=1)
    t = p[:, 2] / r
    lam = np.arctan2(p[:, 1], p[:, 0])
    for n in range(nmax + 1):
        for m in range(n + 1):
            norm = math.sqrt((2 - (m == 0)) * (2 * n + 1) * factorial(n - m) / factorial(n + m))
            pbar = norm * (-1) ** m * lpmv(m, n, t)  # scipy carries the Condon-Shortley phase
            k = h.packed_index(n, m)
            np.testing.assert_allclose(ec[:, k] / r**n, pbar * np.cos(m * lam), rtol=1e-11, atol=1e-11)
            np.testing.assert_allclose(es[:, k] / r**n, pbar * np.sin(m * lam), rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("degree", [0, 1, 4, 9, 16])
def test_triangle_rule_exact_to_its_degree(degree):
    rule = h.triangle_rule(degree)
    assert rule[:, 2].sum() == pytest.approx(0.5, abs=1e-15)
    assert np.all(rule[:, :2] >= 0) and np.all(rule[:, 0] + rule[:, 1] <= 1)
    for i in range(degree + 1):
        for j in range(degree + 1 - i):
            exact = math.factorial(i) * math.factorial(j) / math.factorial(i + j + 2)
            got = np.sum(rule[:, 2] * rule[:, 0] ** i * rule[:, 1] ** j)
            assert got == pytest.approx(exact, rel=1e-12), (i, j)
    # one degree beyond: u^(k) with k = 2 * npts: no longer exact for the degree where it must fail
    k = 2 * (degree // 2 + 1)
    exact = math.factorial(k) / math.factorial(k + 2)
    assert abs(np.sum(rule[:, 2] * rule[:, 0] ** k) - exact) > 1e-9 * exact


# -- coefficients ---------------------------------------------------------------------------------
@pytest.mark.parametrize("kernel", ["column", "chunked"])
def test_kernel_matches_numpy_reference(device, kernel):
    shape = ShapeModel.ellipsoid(6, 1.4, 1.0, 0.7)
    v, t = _mesh(shape)
    v = v + np.array([0.05, -0.03, 0.02])  # off-centre: odd terms nonzero
    for degree, rule in ((10, "exact"), (10, 4), (12, "exact"), (1, "exact"), (0, "exact")):
        c, s = h.mesh_coefficients((v, t), degree, ref_radius=1.3, device=device, rule=rule, kernel=kernel)
        cr, sr = gref.mesh_coefficients_reference((v, t), degree, ref_radius=1.3, rule=rule)
        np.testing.assert_allclose(c, cr, rtol=0, atol=2e-15)
        np.testing.assert_allclose(s, sr, rtol=0, atol=2e-15)
        assert c[0, 0] == pytest.approx(1.0, abs=1e-14)
        if degree >= 1:
            assert np.abs(c[1:]).max() > 1e-3 and np.abs(s).max() > 1e-3
    with pytest.raises(ValueError, match="kernel"):
        h.mesh_coefficients((v, t), 2, ref_radius=1.3, device=device, kernel="fast")


def test_auto_rule_matches_exact(shared_data):
    import trimesh

    m = trimesh.load(str(shared_data / "itokawa" / "sbgat_itokawa_16.obj"), process=False)
    v, t = np.asarray(m.vertices), np.asarray(m.faces)
    R = np.linalg.norm(v, axis=1).max()
    ce, se = h.mesh_coefficients((v, t), 20, ref_radius=R, device="cpu", rule="exact")
    ca, sa = h.mesh_coefficients((v, t), 20, ref_radius=R, device="cpu", rule="auto")
    assert max(np.abs(ca - ce).max(), np.abs(sa - se).max()) < 2e-15
    c3, _ = h.mesh_coefficients((v, t), 20, ref_radius=R, device="cpu", rule=3)
    assert np.abs(c3 - ce).max() > 1e-10  # a low rule alone is visibly approximate
    for bad in ("fast", -1, 2.5, True):
        with pytest.raises(ValueError, match="rule"):
            h.mesh_coefficients((v, t), 4, ref_radius=R, device="cpu", rule=bad)


def test_box_is_exact(device):
    """A box (exact as an ICQ model) against closed forms: C20, C22, C40, C44 and zeros elsewhere."""
    a, b, c, R = 1.3, 0.9, 0.6, 1.1
    C, S = h.mesh_coefficients(_box(4, a, b, c), 6, ref_radius=R, device=device, rule="exact")
    c20 = (c * c - (a * a + b * b) / 2) / (3 * R * R) / math.sqrt(5)
    c22 = (a * a - b * b) / (12 * R * R) / math.sqrt(5 / 12)
    assert C[0, 0] == pytest.approx(1.0, abs=1e-14)
    assert C[2, 0] == pytest.approx(c20, rel=1e-13)
    assert C[2, 2] == pytest.approx(c22, rel=1e-13)
    # every odd degree and every odd order vanishes by the box's mirror symmetries
    odd = (np.add.outer(np.arange(7), np.zeros(7)) % 2 == 1) | (np.arange(7)[None, :] % 2 == 1)
    assert np.abs(C[odd]).max() < 1e-15
    assert np.abs(S).max() < 1e-15
    # cube: degree-4 cubic harmonic, C40 = -7/90 (a/R)^4, C44 = sqrt(5/7) C40
    A = 0.8
    C, S = h.mesh_coefficients(ShapeModel.from_cube(4, A), 8, ref_radius=1.0, device=device)
    assert C[4, 0] == pytest.approx(-7 / 90 * A**4, rel=1e-13)
    p44 = 105 * math.sqrt(18 / math.factorial(8))
    assert C[4, 4] == pytest.approx(p44 * (-4 / 15) / 9 * A**4, rel=1e-13)
    assert C[4, 4] == pytest.approx(math.sqrt(5 / 7) * C[4, 0], rel=1e-13)
    assert abs(C[2]).max() < 1e-15 and abs(C[4, 2]) < 1e-15


def test_sphere_has_only_c00():
    """ICQ sphere: C00 = 1 and every other coefficient shrinks like q^-2 (polyhedral facets)."""
    worst = []
    for q in (8, 16):
        C, S = h.mesh_coefficients(ShapeModel.ellipsoid(q, 2.0, 2.0, 2.0), 8, ref_radius=2.0, device="cpu")
        assert C[0, 0] == pytest.approx(1.0, abs=1e-14)
        rest = np.abs(np.concatenate([C.ravel()[1:], S.ravel()])).max()
        worst.append(rest)
    assert worst[1] < 1.5e-3
    assert 3.0 < worst[0] / worst[1] < 5.0


def test_ellipsoid_analytic_c20_c22_converge():
    a, b, c = 1.5, 1.0, 0.8
    R = a
    c20 = (2 * c * c - a * a - b * b) / (10 * R * R) / math.sqrt(5)
    c22 = (a * a - b * b) / (20 * R * R) / math.sqrt(2 * 5 / 24)
    got = {}
    for q in (16, 32):
        C, S = h.mesh_coefficients(ShapeModel.ellipsoid(q, a, b, c), 4, ref_radius=R, device="cpu")
        got[q] = (C[2, 0], C[2, 2])
        assert abs(C[2, 1]) < 1e-15 and abs(C[1]).max() < 1e-15  # symmetric about the origin
    for k, exact in enumerate((c20, c22)):
        e16, e32 = got[16][k] - exact, got[32][k] - exact
        assert abs(e32 / exact) < 6e-3
        assert 3.5 < e16 / e32 < 4.5  # second order in the facet size
        richardson = (4 * got[32][k] - got[16][k]) / 3
        assert abs(richardson / exact - 1) < 1e-4


def test_degree_one_is_centre_of_mass_and_translation(itokawa8):
    v, t = itokawa8
    R = 0.3
    C, S = h.mesh_coefficients((v, t), 3, ref_radius=R, device="cpu")
    com = math.sqrt(3) * R * np.array([C[1, 1], S[1, 1], C[1, 0]])
    np.testing.assert_allclose(com, _centroid(v, t), rtol=0, atol=1e-15)
    d = np.array([0.011, -0.023, 0.037])
    C2, S2 = h.mesh_coefficients((v + d, t), 3, ref_radius=R, device="cpu")
    com2 = math.sqrt(3) * R * np.array([C2[1, 1], S2[1, 1], C2[1, 0]])
    np.testing.assert_allclose(com2 - com, d, rtol=0, atol=1e-15)
    assert C2[0, 0] == pytest.approx(1.0, abs=1e-14)
    # the degree-2 terms of the shifted body follow from the inertia tensor shift (parallel axes):
    # unnormalised C20 changes by (d_z^2 - (d_x^2 + d_y^2) / 2 + 2 z_cm d_z - x_cm d_x - y_cm d_y) / R^2
    x, y, z = com
    dc20 = (d[2] ** 2 - (d[0] ** 2 + d[1] ** 2) / 2 + 2 * z * d[2] - x * d[0] - y * d[1]) / R**2
    assert (C2[2, 0] - C[2, 0]) * math.sqrt(5) == pytest.approx(dc20, rel=1e-11)


def test_harmonics_reproduce_exact_polyhedron(itokawa8):
    """Degree 16 at 2.5-3 Brillouin radii against Werner-Scheeres: far better than 1e-6 relative."""
    v, t = itokawa8
    v = v * 1000.0  # metres
    rb = np.linalg.norm(v, axis=1).max()
    rho = 1950.0
    field = h.homogeneous_field((v, t), 16, ref_radius=rb, density=rho, unit="m")
    assert field.gm == pytest.approx(G * rho * h.mesh_volume(v, t), rel=1e-14)
    rng = np.random.default_rng(3)
    d = rng.normal(size=(30, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = d * rb * rng.uniform(2.5, 3.0, size=(30, 1))
    exact = polyhedron_field(v, t, pts, density=rho)
    u, a = h.evaluate_field(field, pts, device="cpu")
    assert np.abs(u / exact.potential - 1).max() < 1e-9
    err = np.linalg.norm(a - exact.acceleration, axis=1) / np.linalg.norm(exact.acceleration, axis=1)
    assert err.max() < 1e-8
    # the truncation error falls with the degree: degree 4 is visibly worse
    u4, _ = h.evaluate_field(field, pts, degree=4, device="cpu")
    assert np.abs(u4 / exact.potential - 1).max() > 10 * np.abs(u / exact.potential - 1).max()


def test_degree_and_radius_checks():
    shape = ShapeModel.ellipsoid(4, 1.0, 1.0, 1.0)  # 98 vertices: degree <= 8
    assert h.max_model_degree(shape.n_vertices) == 8
    h.mesh_coefficients(shape, 8, ref_radius=1.0, device="cpu")
    with pytest.raises(ValueError, match="too high"):
        h.mesh_coefficients(shape, 9, ref_radius=1.0, device="cpu")
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="reference radius"):
            h.mesh_coefficients(shape, 2, ref_radius=bad, device="cpu")
    v, t = _mesh(shape)
    with pytest.raises(ValueError, match="outward"):
        h.mesh_coefficients((v, t[:, ::-1]), 2, ref_radius=1.0, device="cpu")


# -- field evaluation -----------------------------------------------------------------------------
def _random_field(degree, seed=0):
    rng = np.random.default_rng(seed)
    n = np.arange(degree + 1)[:, None]
    C = np.tril(rng.normal(size=(degree + 1, degree + 1)) * 0.3**n)
    S = np.tril(rng.normal(size=(degree + 1, degree + 1)) * 0.3**n)
    C[0, 0] = 1.0
    return HarmonicField(gm=3.2e5, ref_radius=500.0, C=C, S=S)


def test_field_kernel_matches_reference_and_gradient(device):
    f = _random_field(12)
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(25, 3)) * 900.0
    pts[0] = [0.0, 0.0, 1200.0]  # on the polar axis
    pts[1] = [0.0, 0.0, -1300.0]
    u, a = h.evaluate_field(f, pts, device=device)
    ur, ar = gref.evaluate_field_reference(f, pts)
    np.testing.assert_allclose(u, ur, rtol=1e-13)
    np.testing.assert_allclose(a, ar, rtol=0, atol=1e-13 * np.abs(ar).max())
    # truncating the series = evaluating a truncated field
    u5, a5 = h.evaluate_field(f, pts, degree=5, device=device)
    ut, at = h.evaluate_field(f.truncated(5), pts, device=device)
    np.testing.assert_array_equal(u5, ut)
    np.testing.assert_array_equal(a5, at)
    assert np.abs(u5 - u).max() > 1e-6 * np.abs(u).max()
    with pytest.raises(ValueError):
        f.truncated(13)
    # acceleration = -grad potential (central differences of the reference potential)
    eps = 1e-3
    for ax in range(3):
        e = np.zeros(3)
        e[ax] = eps
        up, _ = gref.evaluate_field_reference(f, pts + e)
        um, _ = gref.evaluate_field_reference(f, pts - e)
        np.testing.assert_allclose(-(up - um) / (2 * eps), ar[:, ax], rtol=0, atol=1e-7 * np.abs(ar).max())


def test_point_mass_and_single_c20():
    C = np.zeros((3, 3))
    C[0, 0] = 1.0
    f = HarmonicField(gm=5.0e4, ref_radius=100.0, C=C, S=np.zeros((3, 3)))
    p = np.array([[300.0, 40.0, -70.0], [0.0, 0.0, 250.0]])
    u, a = h.evaluate_field(f, p, device="cpu")
    r = np.linalg.norm(p, axis=1)
    np.testing.assert_allclose(u, -5.0e4 / r, rtol=1e-15)
    np.testing.assert_allclose(a, -5.0e4 * p / r[:, None] ** 3, rtol=1e-14)
    C[2, 0] = -0.01
    f = HarmonicField(gm=5.0e4, ref_radius=100.0, C=C, S=np.zeros((3, 3)))
    u, _ = h.evaluate_field(f, p, device="cpu")
    t = p[:, 2] / r
    p20 = math.sqrt(5) * (3 * t * t - 1) / 2
    np.testing.assert_allclose(u, -5.0e4 / r * (1 + (100.0 / r) ** 2 * -0.01 * p20), rtol=1e-14)


# -- SHADR ----------------------------------------------------------------------------------------
def test_shadr_round_trip(tmp_path):
    f = _random_field(9, seed=2)
    rng = np.random.default_rng(4)
    f = HarmonicField(
        gm=f.gm,
        ref_radius=f.ref_radius,
        C=f.C,
        S=f.S,
        sigma_gm=1.5e-3,
        sigma_C=np.abs(rng.normal(size=f.C.shape)) * 1e-9,
        sigma_S=np.abs(rng.normal(size=f.C.shape)) * 1e-9,
        ref_lon=12.5,
        ref_lat=-3.0,
    )
    path = tmp_path / "field.tab"
    write_shadr(path, f)
    g = read_shadr(path)
    assert g.degree == 9 and g.gm == f.gm and g.ref_radius == f.ref_radius and g.sigma_gm == f.sigma_gm
    assert (g.ref_lon, g.ref_lat) == (12.5, -3.0)
    for name in ("C", "S", "sigma_C", "sigma_S"):
        np.testing.assert_array_equal(getattr(g, name), getattr(f, name))
    assert not list(tmp_path.glob(".*"))  # no temporary left behind


def test_shadr_whitespace_unnormalised_and_implicit_c00(tmp_path):
    path = tmp_path / "u.tab"
    c20, c22 = -0.02, 0.004
    path.write_text(
        f"  0.25  1.2D-9  0.0  2  2  0\n\n2 0 {c20:.17g} 0.0\n2 1 0.0 0.0\n2   2   {c22:.17g}  1.0D-3  \n"
    )
    g = read_shadr(path)
    assert g.C[0, 0] == 1.0 and g.gm == pytest.approx(1.2) and g.ref_radius == 250.0
    assert g.C[2, 0] == pytest.approx(c20 / math.sqrt(5), rel=1e-15)
    assert g.C[2, 2] == pytest.approx(c22 / math.sqrt(5 / 12), rel=1e-14)
    assert g.S[2, 2] == pytest.approx(1e-3 / math.sqrt(5 / 12), rel=1e-14)
    assert normalisation(2, 2) == pytest.approx(math.sqrt(5 / 12))


@pytest.mark.parametrize(
    ("text", "line", "match"),
    [
        ("", None, "empty"),
        ("1.0, 2.0, 0.0, 2\n", 1, "header has 4 fields"),
        ("1.0, 2.0, 0.0, 2, 2, 1\n2, 0, 0.1, 0.0, 0, 0\n2, 1, abc, 0, 0, 0\n", 3, "not a number"),
        ("1.0, 2.0, 0.0, 2, 2, 1\n3, 0, 0.1, 0.0, 0, 0\n", 2, "outside degree"),
        ("1.0, 2.0, 0.0, 2, 2, 1\n1, 2, 0.1, 0.0, 0, 0\n", 2, "outside degree"),
        ("1.0, 2.0, 0.0, 2, 2, 1\n2, 0, 0.1, 0.0\n2, 0, 0.1, 0.0\n", 3, "duplicate"),
        ("1.0, 2.0, 0.0, 2, 2, 1\n2, 0, 0.1\n", 2, "row has 3 fields"),
        ("1.0, 2.0, 0.0, 2.5, 2, 1\n", 1, "degree must be an integer"),
        ("-1.0, 2.0, 0.0, 2, 2, 1\n", 1, "radius must be positive"),
        ("1.0, 2.0, 0.0, 2, 2, 7\n", 1, "normalisation state"),
        ("1.0, 2.0, 0.0, 2, 2, 1\n2, 0, nan, 0, 0, 0\n", 2, "non-finite"),
    ],
)
def test_shadr_rejects_malformed(tmp_path, text, line, match):
    path = tmp_path / "bad.tab"
    path.write_text(text)
    with pytest.raises(InputFileError, match=match) as err:
        read_shadr(path)
    where = f"{path}:{line}:" if line is not None else f"{path}:"
    assert str(err.value).startswith(where)
    assert err.value.line == line


# -- Bouguer anomaly ------------------------------------------------------------------------------
def test_bouguer_anomaly_of_a_c20_difference(tmp_path):
    C = np.zeros((5, 5))
    C[0, 0] = 1.0
    model = HarmonicField(gm=4.0e5, ref_radius=300.0, C=C, S=np.zeros((5, 5)))
    C2 = C.copy()
    C2[2, 0] = 2e-3
    C2[3, 1] = 1e-3  # above the common degree 2 used below: must not show
    measured = HarmonicField(gm=4.0e5, ref_radius=300.0, C=C2, S=np.zeros((5, 5)))
    r = 420.0
    amap = h.bouguer_anomaly(measured, model, radius=r, step_deg=15.0, degree=2, device="cpu")
    assert amap.anomaly.shape == (12, 24) and amap.lat[0] == -82.5 and amap.lon[-1] == 172.5
    t = np.sin(np.radians(amap.lat))[:, None]
    # g_r = GM / r^2 * (n + 1) (R / r)^n C20 Pbar20
    expect = 4.0e5 / r**2 * 3 * (300.0 / r) ** 2 * 2e-3 * math.sqrt(5) * (3 * t * t - 1) / 2
    np.testing.assert_allclose(amap.anomaly, np.broadcast_to(expect, amap.anomaly.shape), rtol=1e-12)
    np.testing.assert_allclose(amap.model, 4.0e5 / r**2, rtol=1e-14)
    png = tmp_path / "a.png"
    anomaly_figure(png, amap)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    csv = tmp_path / "a.csv"
    write_anomaly_csv(csv, amap)
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert rows.shape == (12 * 24, 5)
    np.testing.assert_allclose(rows[:, 4], amap.anomaly.ravel() / MGAL, rtol=1e-9)
    s = amap.summary()
    assert s["anomaly_max_mgal"] == pytest.approx(amap.anomaly.max() / MGAL)


def test_bouguer_of_identical_fields_is_zero():
    shape = ShapeModel.ellipsoid(6, 1200.0, 900.0, 700.0)
    model = h.homogeneous_field(shape, 6, ref_radius=1200.0, density=2000.0)
    amap = h.bouguer_anomaly(model, model, radius=2000.0, step_deg=30.0, device="cpu")
    assert amap.degree == 6
    assert np.abs(amap.anomaly).max() == 0.0
    assert np.all(amap.model > 0)
