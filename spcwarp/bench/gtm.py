"""Benchmarks of the global and regional topography: the GTM build (Eq. 12) and the HRTM integration (Eq. 5).

Cases (full / ``quick`` sizes):

- ``gtm.sample``: one sampling pass at q = 512 (quick 128): every distinct ICQ vector against every
  candidate L-map (host KD-tree binning plus the Warp pair kernel,
  :func:`spcwarp.gtm.build.normal_offsets`, maps found in a device hash grid) for 10^4 maps of 99 x 99
  pixels (quick 1000 of 25 x 25) on a sphere of radius 10 km: maps of 7.5 m/pixel, a quarter of the
  q = 512 spacing, about 4.4 maps over every point (quick: 80 m, 3.2 maps). Heights are the exact
  sphere cap, so the offsets come out as the bilinear sag, < s^2 / (4 R) (reported). Baseline, same
  run: the same call on the CPU when the device is a GPU.
- ``gtm.build``: :func:`spcwarp.gtm.build.build_gtm` along the chain 32 -> ... -> 512 (quick 128), two
  passes per stage, from a sphere 20 m too small; the RMS radial error of the result is reported.
- ``hrtm.integrate``: the multigrid Eq. 5 solve of an HRTM to a relative residual of 1e-6 at 1025^2 and
  4097^2 (quick 257^2 and 513^2), one constraint in 8 x 8 pixels (:class:`spcwarp.lmap.integrate.HeightIntegrator`,
  levels allocated once, solve timed); time per solve and per V-cycle are reported.
- ``hrtm.build``: :func:`spcwarp.gtm.hrtm.build_hrtm` of a 1025^2 (quick 257^2) region of the same
  sphere at 2 m/pixel (quick 40 m; averaging every covering map, constraints, integration).
"""

from __future__ import annotations

import numpy as np

from spcwarp.bench.runner import record, time_call
from spcwarp.core.lmaptype import LMap

RADIUS = 10_000.0
"""Radius of the benchmark sphere, metres."""


def _fib(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], 1)


def sphere_maps(n: int, half_size: int, scale: float) -> list[LMap]:
    """``n`` maps on the sphere of :data:`RADIUS` with exact cap heights and sigma 0.5 m."""
    from spcwarp.lmap.grid import map_axes

    size = 2 * half_size + 1
    k = np.arange(-half_size, half_size + 1) * scale
    x1, x2 = np.meshgrid(k, k)
    h = np.sqrt(RADIUS**2 - x1**2 - x2**2) - RADIUS
    sig = np.full((size, size), 0.5)
    return [LMap(RADIUS * d, map_axes(d), scale, half_size, heights=h, sigma_h=sig) for d in _fib(n)]


def _sizes(quick: bool) -> dict:
    if quick:
        return {"q": 128, "maps": 1000, "half": 12, "scale": 80.0, "hrtm": (257, 513), "hrtm_build": 257}
    return {"q": 512, "maps": 10_000, "half": 49, "scale": 7.5, "hrtm": (1025, 4097), "hrtm_build": 1025}


def _gtm_records(device: str, sz: dict) -> list[dict]:
    from spcwarp.core.shapemodel import ShapeModel, _distinct_index
    from spcwarp.gtm.build import GTMSettings, MapStack, build_gtm, normal_offsets
    from spcwarp.shape.icq import vertex_normals

    q = sz["q"]
    maps = sphere_maps(sz["maps"], sz["half"], sz["scale"])
    settings = GTMSettings()
    model = ShapeModel.ellipsoid(q, RADIUS, RADIUS, RADIUS)
    verts, index = model.distinct_vertices()
    _, first = np.unique(index.reshape(-1), return_index=True)
    normals = vertex_normals(model).reshape(-1, 3)[first]
    stack = MapStack(maps, settings, device)
    out = normal_offsets(verts, normals, stack, settings)
    t = time_call(lambda: normal_offsets(verts, normals, stack, settings), device, repeats=3)
    pairs = out[3]
    extra = {
        "pairs": pairs,
        "covered_fraction": float(np.mean(out[1] > 0)),
        "max_abs_offset_m": float(np.abs(out[0]).max()),
        "seconds": t.seconds,
    }
    base, base_thr = None, None
    if device != "cpu":
        cpu_stack = MapStack(maps, settings, "cpu")
        tb = time_call(lambda: normal_offsets(verts, normals, cpu_stack, settings), "cpu", repeats=1)
        base, base_thr = "the same sampling on the cpu", pairs / tb.seconds
        extra["baseline_time_s"] = tb.seconds
    recs = [
        record(
            "gtm.sample",
            device,
            sizes={
                "q": q,
                "vectors": int(verts.shape[0]),
                "maps": len(maps),
                "map_pixels": (2 * sz["half"] + 1) ** 2,
            },
            timing=t,
            work=pairs,
            unit="pairs/s",
            baseline=base,
            baseline_throughput=base_thr,
            extra=extra,
        )  # fmt: skip
    ]
    start = ShapeModel.ellipsoid(32, RADIUS - 20.0, RADIUS - 20.0, RADIUS - 20.0)
    res = build_gtm(maps, start, q=q, settings=settings, device=device)
    tb = time_call(lambda: build_gtm(maps, start, q=q, settings=settings, device=device), device, repeats=1)
    v, _ = res.model.distinct_vertices()
    err = np.linalg.norm(v, axis=1) - RADIUS
    _, n = _distinct_index(q)
    recs.append(
        record(
            "gtm.build",
            device,
            sizes={"q": q, "maps": len(maps), "chain": [s.q for s in res.stages]},
            timing=tb,
            work=n,
            unit="vectors/s",
            extra={
                "rms_radial_error_m": float(np.sqrt(np.mean(err**2))),
                "covered_fraction": res.covered_fraction,
                "seconds": tb.seconds,
            },
        )  # fmt: skip
    )
    return recs


def _integrate_records(device: str, n: int) -> list[dict]:
    import warp as wp

    from spcwarp.lmap.integrate import HeightIntegrator

    s = 1.0
    k = (np.arange(n) - n // 2) * s
    x1, x2 = np.meshgrid(k, k)
    w = 2 * np.pi / (n * s / 4)
    h = 5.0 * np.sin(w * x1) * np.cos(0.7 * w * x2)
    t1 = 5.0 * w * np.cos(w * x1) * np.cos(0.7 * w * x2)
    t2 = -5.0 * 0.7 * w * np.sin(w * x1) * np.sin(0.7 * w * x2)
    wc = np.zeros((n, n))
    wc[4::8, 4::8] = 1.0
    with wp.ScopedDevice(device):
        slopes = wp.array(np.stack([t1, t2], -1)[None].astype(np.float32), dtype=wp.vec2)
        scale = wp.array([s], dtype=wp.float64)
        hc = wp.array(h[None], dtype=wp.float64)
        integ = HeightIntegrator(1, n, n, device=device)
        integ.set_weights(wp.array(wc[None], dtype=wp.float64))

        def solve():
            integ.solve(slopes, scale, hc, tol=1e-6, max_cycles=60)

        solve()
        t = time_call(solve, device, repeats=5)
        cycles = int(integ.counts.numpy()[0])
        err = integ.heights.numpy()[0] - h
    return [
        record(
            "hrtm.integrate",
            device,
            sizes={"pixels": f"{n}x{n}", "constraints": int(wc.sum())},
            timing=t,
            work=n * n,
            unit="pixels/s",
            extra={
                "cycles": cycles,
                "ms_per_solve": 1e3 * t.seconds,
                "ms_per_cycle": 1e3 * t.seconds / max(cycles, 1),
                "tol": 1e-6,
                "max_height_error_m": float(np.abs(err).max()),
            },
        )  # fmt: skip
    ]


def _hrtm_build_records(device: str, sz: dict) -> list[dict]:
    from spcwarp.gtm.hrtm import build_hrtm

    n = sz["hrtm_build"]
    scale = 2.0 if n > 300 else 40.0
    maps = [m for m in sphere_maps(sz["maps"], sz["half"], sz["scale"]) if m.center[2] > 0.8 * RADIUS]
    center = np.array([0.0, 0.0, RADIUS])

    def run() -> object:
        return build_hrtm(maps, center=center, scale=scale, size=n, device=device)

    res = run()
    t = time_call(run, device, repeats=2)
    return [
        record(
            "hrtm.build",
            device,
            sizes={"pixels": f"{n}x{n}", "maps": res.maps_used},
            timing=t,
            work=n * n,
            unit="pixels/s",
            extra={
                "cycles": res.cycles,
                "covered_fraction": float(res.hrtm.valid.mean()),
                "seconds": t.seconds,
            },
        )  # fmt: skip
    ]


def run(device: str, *, quick: bool, sizes: dict | None = None) -> list[dict]:
    """All GTM / HRTM records on ``device`` (quick: q = 128, 1000 maps, HRTM 257^2 and 513^2).

    ``sizes`` overrides entries of the size table: ``q``, ``maps``, ``half`` (map Q), ``scale`` (map
    m/pixel), ``hrtm`` (tuple of integration sizes), ``hrtm_build`` (HRTM size).
    """
    sz = _sizes(quick)
    sz.update(sizes or {})
    recs = _gtm_records(device, sz)
    for n in sz["hrtm"]:
        recs.extend(_integrate_records(device, n))
    recs.extend(_hrtm_build_records(device, sz))
    return recs
