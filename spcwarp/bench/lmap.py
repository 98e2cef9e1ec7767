"""L-map benchmarks: extraction, slope solve, integration, the whole outer iteration and its stages.

Sizes (every one can be changed, see :data:`SIZES` and ``spcwarp bench lmap --size KEY=VALUE``):
99 x 99 maps (Q = 49; ``quick``: Q = 12) with 30 images (``quick``: 8) for the stage cases, batching
1, 16 and 64 maps per launch (``quick``: 1 and 4); the whole iteration at 64 and 1024 maps per launch
(``quick``: 4 and 16 maps of 33 x 33 pixels, 12 images). Records report maps per second, extraction
also (map pixel, image) samples per second. The slope solve also reports its achieved memory
bandwidth (bytes read + written per call / time) against the device's limit: on CPU a numpy
streaming copy measured in the same run, on CUDA the card's nominal bandwidth (H100 SXM 3.35 TB/s,
H100 PCIe 2.0 TB/s, H200 4.8 TB/s, by device name). Baselines measured in the same run: the float64
numpy reference of the per-pixel solve, red-black Jacobi against multigrid, and for the whole
iteration the host path it replaced (:class:`spcwarp.lmap.reference.HostLoopReference`).

Cases:

- ``lmap.extract``: :func:`~spcwarp.lmap.extract.extract_many` (device launch plus the copy to
  numpy ``Extraction`` objects), maps/s;
- ``lmap.extract.samples``: one extraction launch into a device-resident sample stack
  (:func:`~spcwarp.lmap.extract.extract_into`: footprint sampling and both occlusion rays per
  sample), (map pixel, image) samples/s;
- ``lmap.solve_slopes``, ``lmap.integrate.jacobi``, ``lmap.integrate.multigrid``: the stages alone;
- ``lmap.iteration``: one steady-state outer iteration of :class:`~spcwarp.lmap.loop.MapLoop`
  (after the first; on CUDA the captured graphs), maps/s, against one iteration of the host path on
  the same maps in the same run;
- ``lmap.iteration.stages``: the per-stage split of one device iteration (extract, solve, predict,
  integrate, refit, host; each stage synchronised, no graphs) and of the host path's;
- ``lmap.build``: :func:`~spcwarp.lmap.mapping.build_lmaps` with one iteration, set-up included.

The scene is synthetic and built here without the renderer: images of a smooth sinusoidal terrain
are made by the float64 reference photometry on the map grid itself (no file I/O), so the timings
are of the solver stages only. In the iteration cases every map keeps iterating (no convergence stop).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from spcwarp.bench.runner import Timing, memory_limit, record, time_call


def _timing_from(seconds: float) -> Timing:
    return Timing(seconds, seconds, 1)


# ---------------------------------------------------------------------------------------------------
# synthetic inputs (no renderer): a gentle sinusoidal terrain seen by nadir-ish cameras
# ---------------------------------------------------------------------------------------------------


def _terrain(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heights (m), slopes (dh/dx, dh/dy) and albedo of the benchmark terrain at (x, y) metres."""
    k1, k2 = 2 * np.pi / 23.0, 2 * np.pi / 31.0
    h = 0.8 * np.sin(k1 * x) * np.cos(k2 * y)
    hx = 0.8 * k1 * np.cos(k1 * x) * np.cos(k2 * y)
    hy = -0.8 * k2 * np.sin(k1 * x) * np.sin(k2 * y)
    a = 1.0 + 0.1 * np.sin(2 * np.pi * (x + 0.5 * y) / 17.0)
    return h, np.stack([hx, hy], -1), a


def synthetic_campaign(n_images: int, *, size: int = 256, gsd: float = 1.0, seed: int = 0):
    """Images of the benchmark terrain by an analytic float64 numpy model (ray to the plane z = 0,
    brightness from the terrain's slopes and albedo there, Gaskell photometry): timing inputs only.

    Returns
    -------
    list of (image (size, size) float32 DN, ImageMeta)
    """
    from spcwarp.core.camera import Camera
    from spcwarp.core.reference import reflectance_reference
    from spcwarp.io.images import ImageMeta, SensorModel

    rng = np.random.default_rng(seed)
    sensor = SensorModel(read_noise=1.0, electrons_per_dn=20.0, bit_depth=0)
    f, pitch = 0.1, gsd * 0.1 / 1000.0
    out = []
    for k in range(n_images):
        inc = np.radians(30 + 40 * rng.random())
        az = np.radians(90 * (k % 4) + 45 + rng.uniform(-10, 10))
        sun = np.array([np.sin(inc) * np.cos(az), np.sin(inc) * np.sin(az), np.cos(inc)])
        emi, caz = np.radians(25 * rng.random()), rng.uniform(0, 2 * np.pi)
        pos = 1000.0 * np.array([np.sin(emi) * np.cos(caz), np.sin(emi) * np.sin(caz), np.cos(emi)])
        cam = Camera.look_at(
            pos, np.zeros(3), up=(0, 1, 0), focal_length=f, pixel_pitch=pitch, width=size, height=size
        )
        d = cam.rays(cam.pixel_centers().reshape(-1, 2))
        t = -pos[2] / d[:, 2]
        p = pos + t[:, None] * d
        _, slope, alb = _terrain(p[:, 0], p[:, 1])
        n = np.stack([-slope[:, 0], -slope[:, 1], np.ones(len(p))], -1)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        e = -d
        mu0, mu = n @ sun, np.sum(n * e, axis=1)
        alpha = np.arccos(np.clip(e @ sun, -1, 1))
        r = reflectance_reference(0, mu0, mu, alpha)
        img = (sensor.expected_dn(alb * r)).reshape(size, size).astype(np.float32)
        meta = ImageMeta(name=f"bench{k:02d}", time_s=float(k), camera=cam, sun_direction=sun, sensor=sensor)
        out.append((img, meta))
    return out


def _plane_shape(half: float, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    n = int(2 * half / spacing) + 1
    xs = np.linspace(-half, half, n)
    x, y = np.meshgrid(xs, xs)
    h, _, _ = _terrain(x, y)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tri = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return np.stack([x.ravel(), y.ravel(), 0.2 * h.ravel()], 1), tri


# ---------------------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------------------
# sizes
# ---------------------------------------------------------------------------------------------------

SIZES = {
    "q": (49, 12),
    "images": (30, 8),
    "image_size": (256, 96),
    "batches": ((1, 16, 64), (1, 4)),
    "iteration_q": (49, 16),
    "iteration_images": (30, 12),
    "iteration_maps": ((64, 1024), (4, 16)),
    "baseline_maps": ((64, 1024), (4, 16)),
    "extract_maps": ((64,), (16,)),
    "build_maps": ((64,), (4,)),
    "repeats": (3, 2),
}
"""Benchmark sizes: key -> (full, quick) default. ``q``, ``images``, ``image_size``, ``batches``: the
stage cases (Q, images, image pixels a side, maps per launch); ``iteration_q``, ``iteration_images``,
``iteration_maps``: the whole-iteration cases (Q, images, maps per launch); ``baseline_maps``: those
of ``iteration_maps`` also timed by the host path; ``extract_maps``: maps of the device extraction
case (at the iteration sizes); ``build_maps``: maps of the end-to-end case; ``repeats``: timed repeats.
An empty list skips a case (``--size baseline_maps=``)."""


def bench_sizes(quick: bool, sizes: dict | None = None) -> dict:
    """The sizes of a run: :data:`SIZES` defaults with ``sizes`` overrides (ints or comma-separated lists).

    Raises
    ------
    SpcwarpError
        On an unknown key or a value that is not an integer (list).
    """
    from spcwarp.core.errors import SpcwarpError

    out = {key: val[1 if quick else 0] for key, val in SIZES.items()}
    for key, val in (sizes or {}).items():
        if key not in SIZES:
            raise SpcwarpError(f"bench lmap: unknown size {key!r}; known: {', '.join(SIZES)}")
        try:
            if isinstance(out[key], tuple):
                vals = val if isinstance(val, (list, tuple)) else str(val).split(",")
                out[key] = tuple(int(v) for v in vals if str(v).strip() != "")
            else:
                out[key] = int(val)
        except ValueError:
            raise SpcwarpError(f"bench lmap: size {key}={val!r} is not an integer (list)") from None
    return out


def _bench_maps(m: int, q: int, spread: float, seed: int = 3) -> list:
    """M maps of half-size Q on the benchmark terrain, centres within +-spread metres."""
    from spcwarp.core.lmaptype import LMap

    rng = np.random.default_rng(seed)
    lmaps = []
    for _ in range(m):
        c = np.array([*rng.uniform(-spread, spread, 2), 0.0])
        lm = LMap(center=c, axes=np.eye(3), scale=1.0, half_size=q)
        x1, x2 = lm.coordinates()
        h, _, _ = _terrain(x1 + c[0], x2 + c[1])
        lmaps.append(lm.replace(heights=0.5 * h))
    return lmaps


# ---------------------------------------------------------------------------------------------------
# cases
# ---------------------------------------------------------------------------------------------------


def run(device: str, *, quick: bool, sizes: dict | None = None) -> list[dict]:
    """L-map benchmarks on ``device`` (see the module docstring); list of :func:`record` dicts.

    Parameters
    ----------
    device : str
    quick : bool, the reduced sizes
    sizes : dict, optional, overrides of :data:`SIZES`
    """
    sz = bench_sizes(quick, sizes)
    return _stage_cases(device, sz) + _iteration_cases(device, sz)


def _stage_cases(device: str, sz: dict) -> list[dict]:
    """Extraction (to numpy), the slope solve and the two integrators, each alone."""
    from spcwarp.core.mesh import TriangleMesh
    from spcwarp.lmap.extract import ImageStack, extract_many
    from spcwarp.lmap.grid import MapSurface
    from spcwarp.lmap.integrate import integrate_heights
    from spcwarp.lmap.reference import solve_direct, solve_slopes_albedo_reference
    from spcwarp.lmap.slopes import sample_pass_bytes, solve_slopes_albedo

    q = sz["q"]
    n = 2 * q + 1
    k_images = sz["images"]
    batches = sz["batches"]
    repeats = sz["repeats"]
    size = sz["image_size"]
    quick = q <= 16
    records: list[dict] = []
    if not batches:
        return records
    images = synthetic_campaign(k_images, size=size)
    stack = ImageStack(images, device=device)
    shape = TriangleMesh(*_plane_shape(size * 0.75, 2.0)).bvh(device, origin=np.zeros(3))
    mmax = max(batches)
    lmaps = _bench_maps(mmax, q, 0.1 * size)
    surfaces = [MapSurface(lm, device=device) for lm in lmaps]
    idx = [list(range(k_images))] * mmax
    base = {"pixels": n * n, "images": k_images}

    # 1. extraction
    for m in batches:
        tm = time_call(
            lambda m=m: extract_many(lmaps[:m], stack, idx[:m], shape=shape, surfaces=surfaces[:m]), device,
            repeats=repeats,
        )  # fmt: skip
        records.append(
            record("lmap.extract", device, sizes={**base, "maps": m}, timing=tm, work=m, unit="maps/s",
                   extra={"samples_per_s": m * k_images * n * n / tm.seconds})
        )  # fmt: skip
    exts = extract_many(lmaps, stack, idx, shape=shape, surfaces=surfaces)

    # 2. slope solve (float32 Warp) against the float64 numpy reference; bandwidth against the limit
    def arrays(m):
        e = exts[:m]
        return (
            np.stack([x.brightness for x in e]),
            np.stack([np.maximum(x.sigma, 1.0) for x in e]),
            np.stack([x.valid for x in e]),
            np.stack([x.sun / np.linalg.norm(x.sun, axis=1, keepdims=True) for x in e]),
            np.stack([x.view for x in e]),
            np.stack([np.moveaxis(lm.finite_difference_slopes(), 0, -1) for lm in lmaps[:m]]),
            np.ones((m, n, n)),
            np.full((m, k_images), 3000.0),
            np.full((m, k_images), 20.0),
        )

    limit_name, limit_bw = memory_limit(device)
    iters = 5
    ref_arrays = arrays(1)
    t_ref = time_call(
        lambda: solve_slopes_albedo_reference(*ref_arrays, iterations=iters, xtol=0.0),
        "cpu",
        repeats=1,
        warmup=0,
    )
    ref_thr = 1.0 / t_ref.seconds
    for m in batches:
        arr = arrays(m)
        # every input on the device ((M, K, N, N) samples, flat (M, P) / (M, K) others): no copies timed
        p = n * n
        flat = [
            (arr[0], wp.float32),
            (arr[1], wp.float32),
            (arr[2], wp.uint8),
            (arr[3].reshape(m, k_images, 3), wp.vec3),
            (arr[4].reshape(m, k_images, p, 3), wp.vec3),
            (arr[5].reshape(m, p, 2), wp.vec2),
            (arr[6].reshape(m, p), wp.float32),
            (arr[7], wp.float32),
            (arr[8], wp.float32),
        ]
        dev_arr = [
            wp.array(
                np.ascontiguousarray(a, dtype=np.uint8 if dt == wp.uint8 else np.float32),
                dtype=dt,
                device=device,
            )
            for a, dt in flat
        ]
        tm = time_call(
            lambda dev_arr=dev_arr: solve_slopes_albedo(*dev_arr, iterations=iters, xtol=0.0, device=device),
            device,
            repeats=repeats,
        )
        nbytes = (2 + iters) * sample_pass_bytes(m, k_images, n) + m * n * n * (8 + 4 + 1 + 4 + 36 + 4)
        records.append(
            record(
                "lmap.solve_slopes", device, sizes={**base, "maps": m, "gauss_newton_iterations": iters},
                timing=tm, work=m, unit="maps/s",
                baseline="float64 numpy reference (1 map)", baseline_throughput=ref_thr,
                limit=limit_name if limit_bw else None,
                limit_throughput=(limit_bw * m / nbytes) if limit_bw else None,
                extra={
                    "bytes_per_call": nbytes,
                    "bandwidth_bytes_per_s": nbytes / tm.seconds,
                    "bandwidth_limit": limit_name,
                    "bandwidth_limit_bytes_per_s": limit_bw,
                    "ratio_to_bandwidth_limit": (nbytes / tm.seconds / limit_bw) if limit_bw else None,
                    "bytes_note": f"(2 + {iters}) passes over the samples (21 B each: brightness, sigma, "
                    "valid, view) plus per-pixel inputs/outputs (slopes0, albedo0, slopes, albedo, flags, "
                    "n_valid, covariance, chi2); all inputs are device arrays, outputs stay on the device",
                },
            )
        )  # fmt: skip

    # 3. height integration: red-black Jacobi (reference) vs multigrid, one batched call per M maps
    slopes = np.stack([np.moveaxis(lm.finite_difference_slopes(), 0, -1) for lm in lmaps])
    hc = np.stack([lm.heights for lm in lmaps])
    tol = 1e-6
    t_direct = time_call(lambda: solve_direct(slopes[0], scale=1.0, h_c=hc[0], w_c=1e-3), "cpu", repeats=1)
    jacobi_cap = 20000
    for m in batches:
        res = {}
        # Jacobi needs O(N^2) sweeps per digit: at N = 99 only the single-map case is timed (capped)
        methods = ("jacobi", "multigrid") if (quick or m == 1) else ("multigrid",)
        for method in methods:
            out = {}

            def call(m=m, method=method, out=out):
                out["r"] = integrate_heights(
                    slopes[:m], scale=1.0, h_c=hc[:m], w_c=1e-3, method=method, tol=tol,
                    max_sweeps=jacobi_cap, device=device,
                )  # fmt: skip

            tm = time_call(call, device, repeats=1 if method == "jacobi" else repeats, warmup=1)
            res[method] = (tm, out["r"])
        if "jacobi" in res:
            thr_j = m / res["jacobi"][0].seconds
            base_name = f"red-black Jacobi ({m} maps), same run"
        for method, (tm, r) in res.items():
            records.append(
                record(
                    f"lmap.integrate.{method}", device, sizes={**base, "maps": m, "tol": tol}, timing=tm, work=m,
                    unit="maps/s", baseline=base_name, baseline_throughput=thr_j,
                    extra={"sweeps": r.sweeps, "cycles": r.cycles, "converged": bool(np.all(r.converged)),
                           "final_relative_residual": float(np.max(r.residual_history[-1])),
                           "jacobi_sweep_cap": jacobi_cap,
                           "direct_scipy_maps_per_s": 1.0 / t_direct.seconds},
                )
            )  # fmt: skip

    return records


def _iteration_cases(device: str, sz: dict) -> list[dict]:
    """The whole outer iteration (device loop against the host path), its stage split, end to end."""
    from spcwarp.core.mesh import TriangleMesh
    from spcwarp.lmap.extract import (
        ExtractionPlan,
        ExtractionSettings,
        ImageStack,
        SampleStack,
        extract_into,
        map_views,
    )
    from spcwarp.lmap.grid import MapSurfaceBatch
    from spcwarp.lmap.loop import MapLoop
    from spcwarp.lmap.mapping import MappingSettings, build_lmaps
    from spcwarp.lmap.reference import HostLoopReference

    q = sz["iteration_q"]
    n = 2 * q + 1
    k_images = sz["iteration_images"]
    size = 256 if q > 16 else 128
    repeats = sz["repeats"]
    records: list[dict] = []
    if not (sz["iteration_maps"] or sz["extract_maps"] or sz["build_maps"]):
        return records
    images = synthetic_campaign(k_images, size=size)
    stack = ImageStack(images, device=device)
    shape = TriangleMesh(*_plane_shape(size * 0.75, 2.0)).bvh(device, origin=np.zeros(3))
    base = {"pixels": n * n, "images": k_images}
    # every map keeps iterating: a tolerance no height change reaches
    cfg = MappingSettings(height_tolerance=1e-300)
    w_c = cfg.w_c(1.0)

    def loop_of(kind, lmaps):
        m = len(lmaps)
        return kind(
            lmaps, stack, shape, [list(range(k_images))] * m, [lm.heights for lm in lmaps],
            [np.full((n, n), w_c) for _ in lmaps], [np.zeros(k_images)] * m, cfg, device=device,
        )  # fmt: skip

    # device extraction throughput: one launch into a persistent sample stack
    ext_cfg = ExtractionSettings()
    for m in sz["extract_maps"]:
        lmaps = _bench_maps(m, q, 0.1 * size)
        plan = ExtractionPlan(lmaps, stack, [list(range(k_images))] * m, ext_cfg, device=device)
        plan.update_footprints(np.array([lm.heights[q, q] for lm in lmaps]))
        heights = wp.array(
            np.concatenate([lm.heights.astype(np.float32).ravel() for lm in lmaps]),
            dtype=wp.float32,
            device=device,
        )
        surf = MapSurfaceBatch(lmaps, heights)
        views = map_views(lmaps, [s.id for s in surf.surfaces], shape.origin, device=device)
        samples = SampleStack(m, plan.kmax, n * n, device=device)
        active = wp.ones(m, dtype=wp.uint8, device=device)
        tm = time_call(
            lambda samples=samples, plan=plan, heights=heights, views=views, active=active: extract_into(
                samples, plan, stack, heights, views, shape, ext_cfg, active=active
            ),
            device,
            repeats=max(repeats, 3),
        )
        nsamp = m * k_images * n * n
        records.append(
            record(
                "lmap.extract.samples", device, sizes={**base, "maps": m}, timing=tm, work=nsamp,
                unit="samples/s",
                extra={"maps_per_s": m / tm.seconds, "samples": nsamp,
                       "mean_footprint_taps": float((plan.subsamples.astype(np.float64) ** 2).mean()),
                       "note": "footprint taps, a visibility and a shadow ray per sample against the map "
                       "height fields and the global shape; the samples stay on the device"},
            )
        )  # fmt: skip
        del samples, surf

    # the whole iteration, device loop vs host path, and the stage split
    for m in sz["iteration_maps"]:
        lmaps = _bench_maps(m, q, 0.1 * size)
        loop = loop_of(MapLoop, lmaps)
        loop.iterate()  # the first iteration (compiles, fits the first gains): untimed
        tm = time_call(loop.iterate, device, repeats=repeats, warmup=1)
        stages: dict[str, float] = {}
        loop.iterate(stage_times=stages)
        graphs = bool(loop.use_graphs)
        del loop
        base_thr, base_stages = None, None
        if m in sz["baseline_maps"]:
            ref = loop_of(HostLoopReference, lmaps)
            ref.iterate()
            t_ref = time_call(ref.iterate, device, repeats=1 if m > 64 else repeats, warmup=0)
            base_thr = m / t_ref.seconds
            base_stages = {}
            ref.iterate(stage_times=base_stages)
            del ref
        records.append(
            record(
                "lmap.iteration", device, sizes={**base, "maps": m}, timing=tm, work=m, unit="maps/s",
                baseline="host path (HostLoopReference), same maps, same run" if base_thr else None,
                baseline_throughput=base_thr,
                extra={"cuda_graphs": graphs, "note": "one steady-state outer iteration (extract, gain/solve "
                       "rounds, predict and residuals, integrate, refit) of every map, all state on the device"},
            )
        )  # fmt: skip
        total = sum(stages.values())
        records.append(
            record(
                "lmap.iteration.stages", device, sizes={**base, "maps": m}, timing=_timing_from(total), work=m,
                unit="maps/s",
                extra={"stage_seconds": stages, "stage_fractions": {k: v / total for k, v in stages.items()},
                       "baseline_stage_seconds": base_stages,
                       "note": "each stage followed by wp.synchronize_device, no CUDA graphs"},
            )
        )  # fmt: skip

    # end to end: build_lmaps with one iteration (set-up, selection, constraints, BVHs included)
    one = MappingSettings(max_iterations=1)
    for m in sz["build_maps"]:
        lmaps = _bench_maps(m, q, 0.1 * size)
        tm = time_call(
            lambda lmaps=lmaps: build_lmaps(lmaps, stack, shape, settings=one, device=device), device,
            repeats=repeats,
        )  # fmt: skip
        records.append(
            record("lmap.build", device, sizes={**base, "maps": m}, timing=tm, work=m, unit="maps/s",
                   extra={"note": "build_lmaps(max_iterations=1): set-up (selection, constraints, BVHs, "
                          "allocation) and one iteration"})
        )  # fmt: skip
    return records
