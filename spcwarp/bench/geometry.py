"""Benchmarks of the geometry stage: the float64 linearisation kernel, the whole solve, registration.

Cases (landmarks n = 100, 1000, 10000; quick mode 100, 1000):

- ``geometry.linearize``: the per-observation residuals and 2 x 13 Jacobian blocks of Eq. 6-11 (Warp
  float64 kernel, :func:`spcwarp.geometry.solve.observation_jacobians`). Baseline, same run: the
  numpy float64 reference of the same formula (:mod:`spcwarp.geometry.reference`) on the CPU.
- ``geometry.solve``: :func:`spcwarp.geometry.solve.solve_geometry` (Gauss-Newton with the Schur
  complement over the landmarks, covariances) on a synthetic problem: landmarks on a sphere of radius
  1 km seen by 60 cameras at 5 km (each landmark in about 10 images), observations with 0.1 px
  noise, cameras perturbed by 1 mrad and 0.5 % of range. Baseline: the same solve on the CPU when the
  device is a GPU.
- ``geometry.register``: registrations per second (:func:`spcwarp.geometry.register.register`) of 25 x 25
  maps in 96 x 96 images of a rendered terrain patch (all (map, image) pairs in one call).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from spcwarp.bench.runner import record, time_call
from spcwarp.core.camera import Camera

SIZES = (100, 1000, 10000)
QUICK_SIZES = (100, 1000)
N_CAMERAS = 60


def _problem(n: int, seed: int = 0):
    from spcwarp.geometry.solve import GeometryProblem

    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    X = 1000.0 * d / np.linalg.norm(d, axis=1, keepdims=True)
    c = rng.normal(size=(N_CAMERAS, 3))
    c = 5000.0 * c / np.linalg.norm(c, axis=1, keepdims=True)
    cams = [
        Camera.look_at(p, [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5, width=2048, height=2048)
        for p in c
    ]
    oi, ol, op = [], [], []
    for i, cam in enumerate(cams):
        facing = (X @ cam.position) / (np.linalg.norm(cam.position) * 1000.0) > 0.75
        pix = cam.project(X[facing])[:, :2]
        idx = np.nonzero(facing)[0]
        oi.append(np.full(len(idx), i))
        ol.append(idx)
        op.append(pix + rng.normal(scale=0.1, size=pix.shape))
    oi, ol, op = np.concatenate(oi), np.concatenate(ol), np.concatenate(op)
    nominal = []
    for cam in cams:
        w = rng.normal(scale=1e-3 / np.sqrt(3), size=3)
        th = np.linalg.norm(w)
        k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        r = np.eye(3) + np.sin(th) / max(th, 1e-300) * k + (1 - np.cos(th)) / max(th, 1e-300) ** 2 * k @ k
        pos = cam.position + rng.normal(scale=0.005 * 5000.0 / np.sqrt(3), size=3)
        nominal.append(replace(cam, position=pos, axes=cam.axes @ r.T))
    return GeometryProblem(
        nominal,
        np.zeros(N_CAMERAS),
        0.005 * 5000.0 / np.sqrt(3),
        1e-3 / np.sqrt(3),
        X + rng.normal(scale=2.0, size=X.shape),
        1e4,
        oi,
        ol,
        op,
        np.eye(2) / 0.01,
    )


def _linearize_records(device: str, n: int) -> list[dict]:
    from spcwarp.geometry.reference import observation_jacobians_reference
    from spcwarp.geometry.solve import observation_jacobians

    p = _problem(n)
    args = (p.cameras, p.landmarks, p.obs_image, p.obs_landmark, p.obs_pixel)
    t = time_call(lambda: observation_jacobians(*args, device=device), device, repeats=5)
    tref = time_call(lambda: observation_jacobians_reference(*args), "cpu", repeats=2)
    a = observation_jacobians(*args, device=device)
    b = observation_jacobians_reference(*args)
    diff = float(np.abs(a.residual - b.residual).max())
    m = int(p.n_observations)
    return [
        record(
            "geometry.linearize",
            device,
            sizes={"landmarks": n, "images": N_CAMERAS, "observations": m},
            timing=t,
            work=m,
            unit="observations/s",
            baseline="numpy float64 reference, same formula (cpu)",
            baseline_throughput=m / tref.seconds,
            extra={"baseline_time_s": tref.seconds, "max_residual_diff_px": diff},
        )
    ]


def _solve_records(device: str, n: int) -> list[dict]:
    from spcwarp.geometry.solve import SolveSettings, solve_geometry

    p = _problem(n)
    cfg = SolveSettings(max_iterations=5)
    big = n >= 10000
    t = time_call(lambda: solve_geometry(p, settings=cfg, device=device), device, repeats=1 if big else 3)
    base_name, base_thr, extra = None, None, {}
    if device != "cpu":
        tb = time_call(lambda: solve_geometry(p, settings=cfg, device="cpu"), "cpu", repeats=1)
        base_name, base_thr = "the same solve on the cpu", n / tb.seconds
        extra["baseline_time_s"] = tb.seconds
    sol = solve_geometry(p, settings=cfg, device=device)
    extra.update({"iterations": int(sol.iterations), "sigma0": float(sol.sigma0), "seconds": t.seconds})
    return [
        record(
            "geometry.solve",
            device,
            sizes={"landmarks": n, "images": N_CAMERAS, "observations": int(p.n_observations)},
            timing=t,
            work=n,
            unit="landmarks/s",
            baseline=base_name,
            baseline_throughput=base_thr,
            extra=extra,
        )
    ]


def _register_records(device: str) -> list[dict]:
    from spcwarp.geometry.register import pairs_for, register
    from spcwarp.lmap.grid import create_lmap
    from spcwarp.lmap.mapping import MappingSettings, build_lmaps
    from spcwarp.render.raycast import RenderSettings, render_scene
    from spcwarp.scene.generate import Campaign, make_scene

    scene = make_scene(
        "terrain",
        seed=0,
        size=100.0,
        resolution=0.5,
        campaign=Campaign(n_images=8, image_size=(96, 96), gsd_m=0.5, focal_length=0.024),
    )
    images = [
        (r.image, r.meta) for r in render_scene(scene, settings=RenderSettings(samples=1), device=device)
    ]
    metas = [m for _, m in images]
    body = scene.body
    centres = [(x, y, 0.0) for x in (-8.0, 0.0, 8.0) for y in (-8.0, 0.0, 8.0)]
    maps = [create_lmap(body, c, scale=0.5, half_size=12, device=device) for c in centres]
    maps, _ = build_lmaps(maps, images, body, settings=MappingSettings(max_iterations=2), device=device)
    pairs = pairs_for(maps, metas)
    t = time_call(lambda: register(maps, images, pairs, body, device=device), device, repeats=3)
    return [
        record(
            "geometry.register",
            device,
            sizes={"maps": len(maps), "images": len(images), "pairs": int(len(pairs)), "map_pixels": 25 * 25},
            timing=t,
            work=len(pairs),
            unit="registrations/s",
        )
    ]


def run(device: str, *, quick: bool) -> list[dict]:
    """All geometry-stage records on ``device`` (quick: 100 and 1000 landmarks)."""
    recs: list[dict] = []
    for n in QUICK_SIZES if quick else SIZES:
        recs.extend(_linearize_records(device, n))
        recs.extend(_solve_records(device, n))
    recs.extend(_register_records(device))
    return recs
