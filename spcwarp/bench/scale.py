"""The lunar-style benchmark: one SPC iteration over many landmarks and images (``spcwarp bench scale``).

A synthetic terrain patch (kilometres across at the full size) is made and its campaign rendered on
the benchmark device in memory: no image is written to disk. Landmark maps of ``2 q + 1`` pixels at
the images' ground sample distance are created on a lattice over the centre of the patch, where
every image sees them (the maps overlap: the case measures throughput, not coverage), on a smoothed
copy of the terrain (the starting shape). Then one round of the SPC loop runs
(:func:`spcwarp.project.spc.run_round`, true cameras as the nominal ones with priors of 0.1 % of the
range and 0.1 mrad, single level, no folds),
timed by stage: ``maps`` (L-map building), ``registration``, ``solve`` (the float64 geometry solve)
and ``other`` (moving the maps, draping the shape, bookkeeping).

Records:

- ``scale.iteration``: the whole round in one process (the local executor); throughput maps/s, with
  the stage split, maps/s of the map stage alone, and on CUDA the peak of Warp's memory pool per map
  (``gpu_memory_per_map_bytes``: the pool's high-water mark during the round less its use before it
  (images' BVH, the starting shape), divided by the maps; None where the round did not set a new
  high-water mark, which cannot be reset);
- ``scale.ray``: with ``--size workers=1,2,...`` the per-landmark part (maps and registration) of the
  same round on that many Ray actors (one GPU each where Ray sees GPUs, CPU actors otherwise): maps
  per second and the speed-up over the first worker count. The cluster is local (dashboard off).

Sizes (``--size KEY=VALUE``; full / quick): ``maps`` 10000 / 16, ``images`` 30 / 8, ``q`` 49 / 8
(99 x 99 / 17 x 17 maps), ``image_size`` 1024 / 96 pixels, ``gsd`` 2 / 1 m, ``group_size`` 1024 / 4
landmarks per group, ``map_iterations`` 2 / 2, ``workers`` none (e.g. ``1,2,4``). The terrain is 1.6
image footprints across at a mesh resolution of one GSD (3.3 km at the full size).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from spcwarp.bench.runner import Timing, record

SIZES: dict[str, tuple] = {
    "maps": (10000, 16),
    "images": (30, 8),
    "q": (49, 8),
    "image_size": (1024, 96),
    "gsd": (2.0, 1.0),
    "group_size": (1024, 4),
    "map_iterations": (2, 2),
    "workers": ((), ()),
}
"""Benchmark sizes: key -> (full, quick) default (see the module docstring)."""


def scale_sizes(quick: bool, sizes: dict | None = None) -> dict:
    """The sizes of a run: :data:`SIZES` defaults with ``sizes`` overrides (strings from ``--size``).

    Examples
    --------
    >>> from spcwarp.bench.scale import scale_sizes
    >>> s = scale_sizes(True, {"maps": "9", "workers": "1,2"})
    >>> s["maps"], s["workers"], s["q"]
    (9, (1, 2), 8)
    """
    from spcwarp.core.errors import SpcwarpError

    out = {k: v[1] if quick else v[0] for k, v in SIZES.items()}
    for key, val in (sizes or {}).items():
        if key not in SIZES:
            raise SpcwarpError(f"--size {key}: unknown for bench scale (known: {', '.join(SIZES)})")
        text = str(val).strip()
        try:
            if key == "workers":
                out[key] = tuple(int(v) for v in text.split(",") if v.strip())
            elif key == "gsd":
                out[key] = float(text)
            else:
                out[key] = int(text)
        except ValueError:
            raise SpcwarpError(f"--size {key}={val}: not a number") from None
        bad = out[key] if key == "workers" else (out[key],)
        if any(not (v > 0) for v in bad):
            raise SpcwarpError(f"--size {key}={val}: must be > 0")
    return out


def make_problem(device: str, sz: dict, *, seed: int = 0):
    """The benchmark's SPC state: rendered images, maps on the smoothed terrain, the starting shape.

    Parameters
    ----------
    device : Warp device (rendering and map creation)
    sz : dict, the sizes (:func:`scale_sizes`)
    seed : int, keyword-only

    Returns
    -------
    (SpcState, dict of setup facts: terrain size, triangles, seconds to render and to create maps)
    """
    from spcwarp.core.mesh import TriangleMesh
    from spcwarp.lmap.grid import create_lmap, shape_bvh
    from spcwarp.lmap.mapping import smooth_mesh
    from spcwarp.project.spc import SpcState
    from spcwarp.project.tile import landmark_name
    from spcwarp.render import render_scene
    from spcwarp.scene import Campaign, make_scene

    gsd, npx = float(sz["gsd"]), int(sz["image_size"])
    footprint = gsd * npx
    size = 1.6 * footprint
    t0 = time.perf_counter()
    campaign = Campaign(
        n_images=int(sz["images"]), image_size=(npx, npx), gsd_m=gsd, target_spread=0.02, emission_deg=(0, 25)
    )
    scene = make_scene("terrain", seed=seed, size=size, resolution=gsd, campaign=campaign)
    rendered = render_scene(scene, device=device, progress=False)
    t_render = time.perf_counter() - t0
    body = scene.body
    start = TriangleMesh(smooth_mesh(body.vertices, body.triangles, resolution=4.0 * gsd), body.triangles)
    q = int(sz["q"])
    m = int(sz["maps"])
    # a lattice over the part of the centre every image sees (its footprint less a map and a margin)
    half = max(0.5 * (0.45 * footprint - (q + 2) * gsd), gsd)
    side = int(np.ceil(np.sqrt(m)))
    xs = np.linspace(-half, half, side)
    pts = np.array([[x, y, 0.0] for y in xs for x in xs])[:m]
    t0 = time.perf_counter()
    # one BVH of the starting shape for every map, as `project tile` does (a mesh passed instead
    # would give each map a BVH of its own, at its own origin)
    bvh = shape_bvh(start, origin=pts.mean(axis=0), device=device)
    lmaps = [
        create_lmap(bvh, p, scale=gsd, half_size=q, name=landmark_name(k), device=device)
        for k, p in enumerate(pts)
    ]
    t_maps = time.perf_counter() - t0
    # the true cameras are the nominal ones, with priors that fix the gauge (0.1 % of range, 0.1 mrad)
    metas = [
        dataclasses.replace(
            r.meta,
            sigma_position_m=1e-3 * float(np.linalg.norm(r.meta.camera.position)),
            sigma_pointing_rad=1e-4,
        )
        for r in rendered
    ]
    state = SpcState(
        images=[np.asarray(r.image) for r in rendered],
        nominal=metas,
        cameras=[mt.camera for mt in metas],
        rotation=None,
        nominal_rotation=None,
        lmaps=lmaps,
        shape=start,
    )
    facts = {
        "terrain_m": size,
        "triangles": int(body.n_triangles),
        "render_s": t_render,
        "create_maps_s": t_maps,
    }
    return state, facts


def _settings(sz: dict):
    from spcwarp.project.spc import IterateSettings

    return IterateSettings(
        rounds=1,
        map_iterations=int(sz["map_iterations"]),
        pyramid=(1,),
        folds=1,
        group_size=int(sz["group_size"]),
    )


def _copy_state(state):
    from spcwarp.project.spc import SpcState

    return SpcState(
        images=state.images,
        nominal=state.nominal,
        cameras=list(state.cameras),
        rotation=state.rotation,
        nominal_rotation=state.nominal_rotation,
        lmaps=list(state.lmaps),
        shape=state.shape,
    )


def run(device: str, *, quick: bool, sizes: dict | None = None) -> list[dict]:
    """The ``scale.*`` records on ``device`` (see the module docstring).

    Parameters
    ----------
    device : Warp device
    quick : bool, the CI sizes
    sizes : dict, optional, overrides of :data:`SIZES`

    Returns
    -------
    list of record dicts
    """
    import warp as wp

    from spcwarp.core.runtime import init
    from spcwarp.project.spc import run_round

    init()
    sz = scale_sizes(quick, sizes)
    state, facts = make_problem(device, sz)
    cfg = _settings(sz)
    base = {k: sz[k] for k in ("maps", "images", "q", "image_size", "gsd", "group_size", "map_iterations")}
    cuda = wp.get_device(device).is_cuda
    # a first round on a few maps compiles and loads the kernels (not timed)
    warm = _copy_state(state)
    warm.lmaps = warm.lmaps[: min(len(warm.lmaps), 2)]
    run_round(warm, settings=cfg, device=device)
    wp.synchronize_device(device)
    if cuda and wp.is_mempool_enabled(device):
        wp.set_mempool_release_threshold(device, 0)
        wp.synchronize_device(device)
    before = wp.get_mempool_used_mem_current(device) if cuda else 0
    high0 = wp.get_mempool_used_mem_high(device) if cuda else 0
    st = _copy_state(state)
    t0 = time.perf_counter()
    summary = run_round(st, settings=cfg, device=device)
    wp.synchronize_device(device)
    total = time.perf_counter() - t0
    # the pool's high-water mark cannot be reset: the round's peak is known when it set a new one
    high1 = wp.get_mempool_used_mem_high(device) if cuda else 0
    peak = high1 if cuda and high1 > high0 else None
    sec = dict(summary["seconds"])
    stages = {
        "maps": sec.get("maps", 0.0),
        "registration": sec.get("registration", 0.0),
        "solve": sec.get("solve", 0.0),
    }
    stages["other"] = max(0.0, total - sum(stages.values()))
    m = len(state.lmaps)
    extra = {
        "stages_s": stages,
        "maps_per_s_map_stage": m / stages["maps"] if stages["maps"] > 0 else None,
        "pairs": summary["pairs"],
        "accepted": summary["accepted"],
        "built": summary["maps"],
        "rms_px": summary["rms_px"],
        "gpu_memory_per_map_bytes": None if peak is None else max(0, peak - before) / m,
        "gpu_memory_peak_bytes": None if peak is None else peak,
        "gpu_memory_baseline_bytes": before if cuda else None,
        "setup": facts,
        "executor": "local",
    }
    out = [
        record(
            "scale.iteration",
            device,
            sizes=base,
            timing=Timing(total, total, 1),
            work=m,
            unit="maps/s",
            extra=extra,
        )
    ]
    if sz["workers"]:
        out.extend(_ray_records(state, cfg, device, sz, base))
    return out


def _ray_records(state, cfg, device: str, sz: dict, base: dict) -> list[dict]:
    """``scale.ray``: the per-landmark work of the same round on 1, 2, ... Ray actors."""
    import os

    import ray

    from spcwarp.project.executor import RayExecutor, RaySettings
    from spcwarp.project.spc import run_round

    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    started = False
    if not ray.is_initialized():
        ray.init(include_dashboard=False, log_to_driver=False)
        started = True
    out = []
    first = None
    try:
        dev = "cpu" if device == "cpu" else None
        for n in sz["workers"]:
            with RayExecutor(RaySettings(workers=n, device=dev)) as ex:
                warm = _copy_state(state)
                warm.lmaps = warm.lmaps[: min(len(warm.lmaps), 2 * n)]
                run_round(warm, settings=cfg, device=device, executor=ex)
                st = _copy_state(state)
                summary = run_round(st, settings=cfg, device=device, executor=ex)
                kind = ex.kind
            wall = float(summary["seconds"]["blocks_wall"])
            m = len(state.lmaps)
            thr = m / wall
            first = first or (n, thr)
            out.append(
                record(
                    "scale.ray",
                    device,
                    sizes={**base, "workers": n},
                    timing=Timing(wall, wall, 1),
                    work=m,
                    unit="maps/s",
                    extra={
                        "workers": n,
                        "worker_kind": kind,
                        "maps_per_s_per_worker": thr / n,
                        "speedup": thr / first[1],
                        "speedup_over_workers": first[0],
                        "solve_s": summary["seconds"].get("solve"),
                        "accepted": summary["accepted"],
                    },
                )
            )
    finally:
        if started:
            ray.shutdown()
    return out
