"""Property-based checks (hypothesis) of invariants that must hold for every input, not just chosen ones."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from spcwarp.core.camera import Camera
from spcwarp.core.photometry import MODELS
from spcwarp.core.reference import reflectance_reference
from spcwarp.core.shapemodel import ShapeModel, distinct_index
from spcwarp.io.icq import read_icq, write_icq
from spcwarp.shape.icq import densify

FAST = settings(max_examples=25, deadline=None)


@FAST
@given(q=st.integers(1, 24))
def test_seams_leave_six_q_squared_plus_two_vectors(q):
    index, n = distinct_index(q)
    assert n == 6 * q * q + 2
    assert index.min() == 0 and index.max() == n - 1
    counts = np.bincount(index.ravel(), minlength=n)
    # interior labels are unique, edge vectors appear twice, the 8 cube corners three times
    assert np.sum(counts == 3) == 8
    assert np.sum(counts == 2) == 12 * (q - 1)
    assert np.all((counts >= 1) & (counts <= 3))


@FAST
@given(
    q=st.integers(1, 10),
    axes=st.tuples(*[st.floats(0.2, 5.0)] * 3),
    unit=st.sampled_from(["m", "km"]),
)
def test_icq_write_read_round_trip_is_exact(tmp_path_factory, q, axes, unit):
    model = ShapeModel.ellipsoid(q, *axes, unit=unit)
    path = tmp_path_factory.mktemp("icq") / "m.icq"
    write_icq(model, path)
    back = read_icq(path, unit=unit)
    assert back.q == q and back.unit == unit
    np.testing.assert_array_equal(back.vectors, model.vectors)


@FAST
@given(q=st.integers(1, 8), axes=st.tuples(*[st.floats(0.3, 3.0)] * 3))
def test_densify_keeps_old_points_and_closes(q, axes):
    model = ShapeModel.ellipsoid(q, *axes)
    fine = densify(model)
    assert fine.q == 2 * q
    np.testing.assert_array_equal(fine.vectors[:, ::2, ::2], model.vectors)
    mesh = fine.to_trimesh()
    assert mesh.is_watertight and mesh.volume > 0


@FAST
@given(
    pos=st.tuples(*[st.floats(-1e4, 1e4)] * 3),
    look=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    px=st.tuples(st.floats(0.0, 640.0), st.floats(0.0, 480.0)),
    depth=st.floats(1.0, 1e5),
)
def test_camera_ray_then_projection_returns_the_pixel(pos, look, px, depth):
    d = np.array(look)
    if np.linalg.norm(d) < 1e-3:
        d = np.array([0.0, 0.0, 1.0])
    cam = Camera.look_at(
        np.array(pos), np.array(pos) + d, focal_length=0.1, pixel_pitch=1e-5, width=640, height=480
    )
    ray = cam.rays(np.array([px]))[0]
    back = cam.project(cam.position + depth * ray)[0]
    np.testing.assert_allclose(back[:2], px, atol=1e-6 * max(1.0, depth / 1e3))
    assert back[2] > 0


@FAST
@given(
    name=st.sampled_from(list(MODELS)),
    mu0=st.floats(-1.0, 1.0),
    mu=st.floats(-1.0, 1.0),
    alpha=st.floats(0.0, np.pi),
)
def test_reflectance_is_finite_nonnegative_and_zero_when_dark(name, mu0, mu, alpha):
    r = float(reflectance_reference(MODELS[name], mu0, mu, alpha))
    assert np.isfinite(r) and r >= 0.0
    if mu0 <= 0 or mu <= 0:
        assert r == 0.0
