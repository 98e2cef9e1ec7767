"""The vectorised host code of the SPC round against the per-pair formulas it replaced.

Image selection (:func:`spcwarp.lmap.extract.select_table`), the extraction plan's Sun table,
registration's pair geometry, first-pass offsets and covariances (:mod:`spcwarp.geometry.register`),
the camera-shift summary and the LIDAR map search of :mod:`spcwarp.project.spc` run numpy over all
(map, image) pairs; the per-pair Python formulas are kept in the ``reference`` modules (or here).
On random maps and cameras (pinhole and distorted, points behind the camera, limb pairs, bad
peaks) the results must be the same float64 numbers bit for bit, not merely close.
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from spcwarp.core.camera import Camera, Distortion
from spcwarp.core.lmaptype import LMap
from spcwarp.geometry import register as reg
from spcwarp.geometry.reference import finish_reference, first_offset_reference, pair_geometry_reference
from spcwarp.io.images import ImageMeta
from spcwarp.lmap.extract import (
    ExtractionPlan,
    ExtractionSettings,
    SelectionSettings,
    project_stacked,
    select_images,
    select_table,
)
from spcwarp.lmap.reference import select_images_reference
from spcwarp.project import spc


def _same(a, b) -> bool:
    """Equal arrays, bit for bit: same shape and dtype, equal values (NaN where NaN), same zero signs."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind in "fc":
        both_nan = np.isnan(a) & np.isnan(b)
        return bool(np.all((a == b) | both_nan) and np.all(np.signbit(a) == np.signbit(b)))
    return bool(np.array_equal(a, b))


def _unit(v):
    return v / np.linalg.norm(v)


def _maps(rng, n):
    out = []
    for i in range(n):
        ax, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        ax = ax.T if np.linalg.det(ax) > 0 else -ax.T
        if i % 3 == 0:  # mostly facing up, as on terrain
            ax = np.eye(3)
        q = int(rng.integers(2, 7))
        h = rng.normal(size=(2 * q + 1, 2 * q + 1)) * rng.uniform(0.1, 3.0)
        valid = rng.random(h.shape) > 0.1
        out.append(
            LMap(
                rng.normal(size=3) * 40,
                ax,
                float(rng.uniform(0.5, 3.0)),
                q,
                heights=h,
                valid=valid,
                name=f"m{i}",
            )
        )
    return out


def _metas(rng, n, *, distorted=False):
    out = []
    for k in range(n):
        pos = _unit(rng.normal(size=3) + [0, 0, 1.5]) * rng.uniform(300, 3000)
        if k == 1:
            pos = np.array([0.0, 0.0, 20.0])  # inside the map cloud: some points behind the camera
        cam = Camera.look_at(
            pos,
            rng.normal(size=3) * 30,
            focal_length=0.1,
            pixel_pitch=1e-4 * rng.uniform(0.3, 3),
            width=256,
            height=200,
        )
        if distorted and k % 2 == 0:
            cam = dataclasses.replace(cam, distortion=Distortion(radial=(1e-3, -2e-4, 0.0)))
        out.append(
            ImageMeta(
                name=f"i{k}", time_s=0.0, camera=cam, sun_direction=_unit(rng.normal(size=3) + [0, 0, 1])
            )
        )
    return out


@pytest.mark.parametrize("distorted", [False, True])
def test_select_table_matches_per_image_formula(distorted):
    rng = np.random.default_rng(1)
    maps, metas = _maps(rng, 40), _metas(rng, 12, distorted=distorted)
    for cfg in (
        SelectionSettings(),
        SelectionSettings(
            full_coverage=False, max_incidence_deg=89.0, resolution_factor=30.0, max_emission_deg=80.0
        ),
    ):
        table = select_table(maps, metas, cfg)
        ref = [select_images_reference(lm, metas, cfg) for lm in maps]
        assert [
            table.selections(m) for m in range(len(maps))
        ] == ref  # dataclass ==: exact floats and reasons
        assert [select_images(lm, metas, cfg) for lm in maps[:5]] == ref[:5]
        acc = np.array([[s.accepted for s in r] for r in ref])
        assert _same(table.accepted, acc)
        assert _same(table.counts(), acc.sum(axis=1).astype(np.int64))
        assert table.pairs().tolist() == [
            [m, k] for m in range(len(maps)) for k in range(len(metas)) if acc[m, k]
        ]
        # the random set exercises several outcomes (accepted and different rejections)
        assert len(np.unique(table.code)) >= 4
    # (image, meta) pairs are accepted as the reference accepts them
    pairs = [(None, m) for m in metas]
    assert select_table(maps[:3], pairs).selections(2) == select_images_reference(maps[2], pairs)
    assert reg.pairs_for(maps, metas).tolist() == select_table(maps, metas).pairs().tolist()


@pytest.mark.parametrize("distorted", [False, True])
def test_project_stacked_is_per_set_projection(distorted):
    rng = np.random.default_rng(2)
    cam = _metas(rng, 1, distorted=distorted)[0].camera
    pts = rng.normal(size=(300, 5, 3)) * 400
    pts[:20] += cam.position  # some around and behind the camera
    want = np.stack([cam.project(p) for p in pts])
    assert _same(project_stacked(cam, pts), want)
    one = rng.normal(size=(300, 1, 3)) * 400
    assert _same(project_stacked(cam, one), np.stack([cam.project(p) for p in one]))


def _pairs(rng, nm, nk):
    acc = rng.random((nm, nk)) < 0.6
    return np.argwhere(acc).astype(np.int64)


@pytest.mark.parametrize("distorted", [False, True])
def test_pair_geometry_matches_per_pair_formula(distorted):
    rng = np.random.default_rng(3)
    maps, metas = _maps(rng, 30), _metas(rng, 10, distorted=distorted)
    stack = SimpleNamespace(metas=metas)
    pairs = _pairs(rng, len(maps), len(metas))
    got, want = reg._geometry(maps, stack, pairs), pair_geometry_reference(maps, stack, pairs)
    for f in dataclasses.fields(got):
        if f.name == "plane":
            assert got.plane.keys() == want.plane.keys()
            assert all(_same(got.plane[m], want.plane[m]) for m in want.plane)
        else:
            assert _same(getattr(got, f.name), getattr(want, f.name)), f.name
    assert 0 < got.visible.sum() < len(pairs)  # both kinds of pair are covered
    empty = reg._geometry(maps, stack, pairs[:0])
    assert empty.point.shape == (0, 3)


@pytest.mark.parametrize("surface", ["plane", "grid"])
def test_first_offsets_match_per_pair_formula(surface):
    rng = np.random.default_rng(4)
    maps, metas = _maps(rng, 25), _metas(rng, 8, distorted=True)
    stack = SimpleNamespace(metas=metas)
    pairs = _pairs(rng, len(maps), len(metas))
    geo = reg._geometry(maps, stack, pairs)
    ids = rng.permutation(len(pairs))[: len(pairs) // 2 + 3]
    shift = rng.uniform(-6, 6, size=(len(ids), 2))
    got = reg._first_offsets(maps, stack, pairs, geo, ids, shift, surface, 6)
    want = np.array(
        [first_offset_reference(maps, stack, pairs, geo, i, shift[j], surface, 6) for j, i in enumerate(ids)]
    )
    assert _same(got, want)
    assert np.any(got != 0)


def test_finish_matches_per_pair_formula():
    rng = np.random.default_rng(5)
    maps, metas = _maps(rng, 30), _metas(rng, 10)
    stack = SimpleNamespace(metas=metas)
    pairs = _pairs(rng, len(maps), len(metas))
    geo = reg._geometry(maps, stack, pairs)
    n = len(pairs)
    h = rng.normal(size=(n, 3))
    h[:, 0] = -np.abs(h[:, 0]) - 0.2
    h[:, 2] = -np.abs(h[:, 2]) - 0.2
    h[rng.random(n) < 0.1] *= -1  # not a maximum
    res = {
        "shift": rng.normal(size=(n, 2)),
        "peak": np.where(rng.random(n) < 0.1, -1.0, rng.uniform(-0.2, 1.0, n)),
        "hessian": h,
        "gain": rng.uniform(10, 100, n),
        "background": rng.normal(size=n),
        "count": rng.integers(0, 200, n).astype(np.float64),
        "flags": rng.integers(0, 4, n).astype(np.int32) * (rng.random(n) < 0.2),
        "map_valid": rng.integers(0, 100, n).astype(np.float64),
        "terminator": rng.integers(0, 100, n).astype(np.float64),
        "sky": rng.integers(0, 4, n).astype(np.int64),
        "min_count": rng.uniform(10, 60, n),
        "offset": rng.normal(size=(n, 2)) * 3,
        "step": rng.uniform(0, 0.4, n),
        "nsub": rng.integers(1, 3, n).astype(np.float64),
    }
    for cfg in (
        reg.RegistrationSettings(),
        reg.RegistrationSettings(limb_emission_deg=20.0, limb_sky_rays=1),
    ):
        got = reg._finish(maps, stack, pairs, geo, {k: v.copy() for k, v in res.items()}, cfg)
        want = finish_reference(maps, stack, pairs, geo, {k: v.copy() for k, v in res.items()}, cfg)
        for f in dataclasses.fields(got):
            if f.name != "settings":
                assert _same(getattr(got, f.name), getattr(want, f.name)), f.name
        assert 0 < got.accepted.sum() < n
        assert np.any((got.flags & reg.FLAG_LIMB) != 0) or cfg.limb_sky_rays == 2


def test_extraction_plan_sun_table_matches_per_pair_formula():
    rng = np.random.default_rng(6)
    maps = [LMap(lm.center, lm.axes, lm.scale, 4, name=lm.name) for lm in _maps(rng, 8)]  # one size
    metas = _metas(rng, 6)
    stack = SimpleNamespace(metas=metas)
    indices = [sorted(rng.choice(6, size=int(rng.integers(1, 7)), replace=False).tolist()) for _ in maps]
    plan = ExtractionPlan(maps, stack, indices, ExtractionSettings(), device="cpu")
    for mi, (lm, ix) in enumerate(zip(maps, indices, strict=True)):
        k = len(ix)
        sun = np.array([lm.axes @ metas[kk].sun_direction for kk in ix], dtype=np.float32)
        assert _same(plan.sun[mi, :k], sun)
        assert _same(plan.sun_unit[mi, :k], sun / np.linalg.norm(sun, axis=-1, keepdims=True))
        assert plan.image[mi, :k].tolist() == ix and np.all(plan.image[mi, k:] == -1)
        assert np.all(plan.models[mi] == plan.models[mi, 0])


def test_camera_shifts_and_boresight_match_per_pair_formulas():
    rng = np.random.default_rng(8)
    maps, old = _maps(rng, 40), _metas(rng, 6, distorted=True)
    new = [dataclasses.replace(m.camera, position=m.camera.position + rng.normal(size=3)) for m in old]
    old = [m.camera for m in old]
    X = np.array([lm.center for lm in maps])
    img, lmk = rng.integers(0, 6, 200), rng.integers(0, 40, 200)
    want = []
    for i, j in zip(img, lmk, strict=True):
        a = old[i].project(X[j][None])[0, :2]
        b = new[i].project(X[j][None])[0, :2]
        want.append(np.sum((a - b) ** 2))
    got = spc.camera_shifts(old, new, X, img, lmk)
    assert _same(got, np.array(want))
    assert _same(np.mean(got), np.mean(want)) and np.isfinite(got).sum() > 100

    # the boresight's map: per map as in the round before, numpy now
    flat = [
        LMap(np.array([x, y, 0.0]), np.eye(3), 1.0, 5, name="f") for x in (-20, 0, 20) for y in (-20, 0, 20)
    ]
    cams = [Camera.look_at([x, 3.0, 500.0], [x, 3.0, 0.0], focal_length=0.1, pixel_pitch=1e-4, width=64, height=64)
            for x in (0.0, 21.0, 300.0)]  # fmt: skip
    for lms in (flat, maps):
        Xs = np.array([lm.center for lm in lms])
        for cam in cams + old:
            best, best_d = -1, np.inf
            for j, lm in enumerate(lms):
                den = float(lm.u3 @ cam.axes[2])
                if abs(den) < 1e-6:
                    continue
                d = float(lm.u3 @ (Xs[j] - cam.position)) / den
                if d <= 0:
                    continue
                p = cam.position + d * cam.axes[2] - lm.center
                if max(abs(p @ lm.u1), abs(p @ lm.u2)) <= lm.half_size * lm.scale and d < best_d:
                    best, best_d = j, d
            axes = np.array([lm.axes for lm in lms])
            geo = (
                np.ascontiguousarray(axes[:, 0]), np.ascontiguousarray(axes[:, 1]), np.ascontiguousarray(axes[:, 2]),
                Xs, np.array([lm.half_size * lm.scale for lm in lms]),
            )  # fmt: skip
            assert spc._boresight_map(cam, Xs, geo) == best
            if lms is flat and cam is cams[0]:
                assert best == 4  # the boresight meets the centre map
            if lms is flat and cam is cams[2]:
                assert best == -1  # and misses every map


def test_camera_view_records_equal_field_by_field_records():
    from spcwarp.core.camera import Camera, Distortion, camera_view_records

    rng = np.random.default_rng(0)
    cams = [
        Camera.look_at(
            rng.normal(size=3) * 1000 + [0, 0, 5000.0],
            [0, 0, 0],
            focal_length=0.1,
            pixel_pitch=1e-5,
            width=64,
            height=48,
        )
        for _ in range(5)
    ]
    cams.append(
        Camera.look_at(
            [0, 0, 4000.0], [0, 0, 0], focal_length=0.1, pixel_pitch=1e-5, width=64, height=48,
            distortion=Distortion(radial=(0.01, 0.0, 0.0)),
        )
    )  # fmt: skip
    seq = [cams[i] for i in rng.integers(0, len(cams), size=300)]
    origins = rng.normal(size=(300, 3)) * 300
    got = camera_view_records(seq, origins)
    ref = np.zeros(len(seq), dtype=got.dtype)
    for i, (cam, o) in enumerate(zip(seq, origins, strict=True)):
        for name, value in cam.view_fields(o).items():
            ref[name][i] = value
    for name in got.dtype.names:
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)
