"""The device-resident outer L-map iteration (spcwarp.lmap.loop): it equals the host path it replaced,
reads back only per-map scalars, allocates nothing after the first iteration, and its captured graphs
replay the same launches."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from spcwarp.bench.lmap import _plane_shape, _terrain, synthetic_campaign
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import TriangleMesh
from spcwarp.lmap.extract import ImageStack
from spcwarp.lmap.loop import NSTAT, MapLoop
from spcwarp.lmap.mapping import MappingSettings, build_lmaps
from spcwarp.lmap.reference import HostLoopReference, build_lmaps_reference

K_IMAGES, IMAGE_SIZE = 6, 64


@pytest.fixture(scope="module")
def scene():
    images = synthetic_campaign(K_IMAGES, size=IMAGE_SIZE)
    shape = TriangleMesh(*_plane_shape(IMAGE_SIZE * 0.75, 2.0))
    return images, shape


def _maps(specs):
    """Maps on the benchmark terrain: (centre x, centre y, Q, fraction of the true relief to start from)."""
    out = []
    for cx, cy, q, frac in specs:
        c = np.array([cx, cy, 0.0])
        lm = LMap(center=c, axes=np.eye(3), scale=1.0, half_size=q)
        x1, x2 = lm.coordinates()
        h, _, _ = _terrain(x1 + c[0], x2 + c[1])
        out.append(lm.replace(heights=frac * h))
    return out


# two sizes (two device batches); the map started at the true heights converges first and is frozen
SPECS = [(-4.0, 2.0, 6, 0.5), (3.0, -1.0, 6, 1.0), (1.0, 4.0, 6, 0.2), (0.0, 0.0, 4, 0.5)]


@pytest.mark.parametrize("integration", ["multigrid", "jacobi"])
def test_device_loop_equals_host_path(scene, device, integration):
    images, shape = scene
    cfg = MappingSettings(max_iterations=4, height_tolerance=0.002, integration=integration)
    maps0 = _maps(SPECS)
    got, hg = build_lmaps(maps0, images, shape, settings=cfg, device=device)
    ref, hr = build_lmaps_reference(maps0, images, shape, settings=cfg, device=device)
    lengths = [len(h.iterations) for h in hg]
    assert lengths == [len(h.iterations) for h in hr]
    assert min(lengths) < max(lengths), "the test wants a map frozen before the others"
    for a, b, ha, hb, m0 in zip(got, ref, hg, hr, maps0, strict=True):
        s = m0.scale
        np.testing.assert_allclose(a.heights, b.heights, rtol=0, atol=2e-6 * s)
        np.testing.assert_allclose(a.albedo, b.albedo, rtol=0, atol=2e-6)
        np.testing.assert_allclose(a.slopes, b.slopes, rtol=0, atol=2e-6)
        np.testing.assert_array_equal(a.valid, b.valid)
        fin = np.isfinite(b.sigma_h)
        np.testing.assert_array_equal(np.isfinite(a.sigma_h), fin)
        np.testing.assert_allclose(a.sigma_h[fin], b.sigma_h[fin], rtol=1e-5)
        np.testing.assert_allclose(ha.gain, hb.gain, rtol=1e-6)
        np.testing.assert_allclose(ha.background, hb.background, rtol=1e-6, atol=1e-9)
        assert ha.converged == hb.converged
        for ra, rb in zip(ha.iterations, hb.iterations, strict=True):
            assert (ra.iteration, ra.images, ra.integration_sweeps) == (
                rb.iteration,
                rb.images,
                rb.integration_sweeps,
            )
            for key in ("residual_rms", "residual_rms_dn", "height_change_rms_gsd", "height_change_max_gsd"):
                assert getattr(ra, key) == pytest.approx(getattr(rb, key), rel=1e-5, abs=1e-9), key
            assert ra.solved_fraction == rb.solved_fraction
        assert a.metadata["iterations"] == len(ha.iterations)


def _loop(scene, specs, device, cls=MapLoop, **kw):
    images, shape = scene
    maps = _maps(specs)
    n = maps[0].size
    cfg = MappingSettings(height_tolerance=1e-300)
    stack = ImageStack(images, device=device)
    bvh = shape.bvh(device, origin=np.zeros(3))
    m = len(maps)
    return cls(
        maps, stack, bvh, [list(range(K_IMAGES))] * m, [lm.heights for lm in maps],
        [np.full((n, n), 1e-3) for _ in maps], [np.zeros(K_IMAGES)] * m, cfg, device=device, **kw,
    )  # fmt: skip


def test_an_iteration_reads_back_only_per_map_scalars(scene, device, monkeypatch):
    """After the first iteration nothing is allocated or uploaded from host data, and the only reads
    are the (M, NSTAT) scalars (and, on CUDA, the one-int convergence flags)."""
    specs = [s for s in SPECS if s[2] == 6]
    loop = _loop(scene, specs, device)
    loop.iterate()
    reads: list[int] = []
    made: list[str] = []
    real_numpy = wp.array.numpy
    real_copy = wp.copy
    real_new = wp.array._init_new
    real_data = wp.array._init_from_data

    def numpy(self, *a, **k):  # a read of a loop array (a copy from the GPU, or a view on CPU)
        if str(self.device) == device:
            reads.append(self.size)
        return real_numpy(self, *a, **k)

    def copy(dest, src, *a, **k):  # device-to-host copies
        if str(dest.device) == "cpu" and str(src.device) != "cpu":
            reads.append(src.size if len(a) < 3 else a[2])
        return real_copy(dest, src, *a, **k)

    def init_new(self, *a, **k):
        made.append("device allocation")
        return real_new(self, *a, **k)

    def init_data(self, *a, **k):
        made.append("upload of host data")
        return real_data(self, *a, **k)

    monkeypatch.setattr(wp.array, "numpy", numpy)
    monkeypatch.setattr(wp, "copy", copy)
    monkeypatch.setattr(wp.array, "_init_new", init_new)
    monkeypatch.setattr(wp.array, "_init_from_data", init_data)
    for _ in range(3):
        out = loop.iterate()
    monkeypatch.undo()
    assert set(out) >= {"residual_rms", "height_change_rms_gsd", "images", "solved_fraction"}
    m = len(specs)
    assert reads and max(reads) <= m * NSTAT, reads
    assert reads.count(m * NSTAT) == 3  # one stats read per iteration; the rest are 1-int flags
    assert not made, made


def test_frozen_maps_keep_their_state(scene, device):
    specs = [s for s in SPECS if s[2] == 6]
    loop = _loop(scene, specs, device)
    loop.iterate()
    before = loop.batch.to_numpy()
    loop.set_active(np.array([True, False, True]))
    out = loop.iterate()
    after = loop.batch.to_numpy()
    for key in before:
        np.testing.assert_array_equal(after[key][1], before[key][1], err_msg=key)
    assert not np.array_equal(after["heights"][0], before["heights"][0])
    assert out["height_change_rms_gsd"][0] > 0


def test_captured_graphs_replay_the_same_launches(scene, device):
    """The CUDA-graph path (forced on CPU where Warp can capture there) gives the direct launches' numbers."""
    specs = [s for s in SPECS if s[2] == 6]
    direct = _loop(scene, specs, device, use_graphs=False)
    graphed = _loop(scene, specs, device, use_graphs=True)
    graphed.use_graphs = True  # on CPU too: the same code path as CUDA's
    for _ in range(3):
        a = direct.iterate()
        b = graphed.iterate()
        for key in a:
            if device == "cpu":
                np.testing.assert_array_equal(a[key], b[key], err_msg=key)
            else:  # CUDA's float atomic sums add in no fixed order (measured on an H200: 3e-16)
                np.testing.assert_allclose(a[key], b[key], rtol=1e-12, atol=1e-12, err_msg=key)
    assert (
        graphed.use_graphs and graphed._graphs is not None
    )  # captured (it falls back to launches otherwise)
    fa, fb = direct.batch.to_numpy(), graphed.batch.to_numpy()
    for key in fa:
        if device == "cpu":
            np.testing.assert_array_equal(fa[key], fb[key], err_msg=key)
        else:  # the state after those sums (an H200: gains 1e-15 relative apart)
            np.testing.assert_allclose(fa[key], fb[key], rtol=1e-12, atol=1e-12, err_msg=key)


def test_stage_times_cover_the_iteration(scene, device):
    from spcwarp.lmap.loop import STAGES

    for cls in (MapLoop, HostLoopReference):
        loop = _loop(scene, SPECS[:2], device, cls=cls)
        loop.iterate()
        times: dict[str, float] = {}
        loop.iterate(stage_times=times)
        assert set(times) <= set(STAGES) and {"extract", "solve", "integrate"} <= set(times)
        assert all(t >= 0 for t in times.values())


def test_build_lmaps_builds_the_global_bvh_once(scene, device):
    """The global shape's BVH is built once per (mesh, device, origin), not per iteration or per map."""
    from spcwarp.core.mesh import MeshBVH

    images, _ = scene
    shape = TriangleMesh(*_plane_shape(IMAGE_SIZE * 0.75, 2.0))
    cfg = MappingSettings(max_iterations=3, height_tolerance=1e-300)
    maps0 = _maps(SPECS[:2])
    before = MeshBVH.builds
    build_lmaps(maps0, images, shape, settings=cfg, device=device)
    assert MeshBVH.builds == before + 1
    build_lmaps(maps0, images, shape, settings=cfg, device=device)  # same mesh, device and origin: cached
    assert MeshBVH.builds == before + 1


def _saturated(images, box, n_images):
    """The campaign with the image pixels over the map-plane square ``box`` (x0, x1, y0, y1, metres)
    saturated in the first ``n_images`` images (a sensor clip level above every pixel): the map pixels
    there keep fewer than 3 valid samples and go unsolved."""
    import dataclasses

    top = max(float(img.max()) for img, _ in images) + 1.0
    out = []
    for k, (img, meta) in enumerate(images):
        meta = dataclasses.replace(meta, sensor=dataclasses.replace(meta.sensor, saturation=top))
        img = img.copy()
        if k < n_images:
            x0, x1, y0, y1 = box
            xs, ys = np.meshgrid(np.linspace(x0, x1, 9), np.linspace(y0, y1, 9))
            corners = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], 1)
            pix = meta.camera.project(corners)[:, :2]
            (c0, r0), (c1, r1) = np.floor(pix.min(0)).astype(int), np.ceil(pix.max(0)).astype(int)
            img[max(r0, 0) : r1 + 1, max(c0, 0) : c1 + 1] = top
        out.append((img, meta))
    return out


@pytest.mark.parametrize("radius", [1, 2])
def test_slope_fill_equals_the_host_path_on_unsolved_pixels(scene, device, radius):
    """With unsolved pixels in the maps (saturated in 4 of 6 images), the device loop with the slope
    fill (MappingSettings.fill_unsolved) equals the float64 host path, and the fill changes the maps."""
    images, shape = scene
    sat = _saturated(images, (-2.5, 0.5, -0.5, 2.5), 4)
    specs = [(-1.0, 1.0, 6, 0.5), (2.0, -1.0, 6, 0.5)]
    maps0 = _maps(specs)
    cfg = MappingSettings(max_iterations=3, height_tolerance=1e-300, fill_unsolved=radius)
    got, _ = build_lmaps(maps0, sat, shape, settings=cfg, device=device)
    ref, _ = build_lmaps_reference(maps0, sat, shape, settings=cfg, device=device)
    plain, _ = build_lmaps(maps0, sat, shape, settings=MappingSettings(max_iterations=3, height_tolerance=1e-300),
                           device=device)  # fmt: skip
    unsolved = [int((~b.valid).sum()) for b in ref]
    assert unsolved[0] >= 4, unsolved  # the saturated square leaves pixels of the first map unsolved
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a.valid, b.valid)
        np.testing.assert_allclose(a.heights, b.heights, rtol=0, atol=2e-6)
        np.testing.assert_allclose(a.slopes, b.slopes, rtol=0, atol=2e-6)
    # the fill acted: the unsolved pixels' slopes differ from the unfilled build's
    off = ~ref[0].valid
    assert np.abs(got[0].slopes[:, off] - plain[0].slopes[:, off]).max() > 1e-3
