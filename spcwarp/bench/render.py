"""Renderer benchmarks: rays per second against mesh size and image size.

Body: a lat-long sphere of radius 1 km with radial bumps (2 nlat nlon triangles, nlon = 2 nlat, so the size
is set to the triangle) seen from 3 km by a camera whose field of view the body fills (~60 % of the rays hit);
Sun at 45 deg phase, so about half the hits cast a shadow ray.

Cases (full mode: 10^4, 10^5, 10^6, 10^7 triangles, with 10^7 skipped on CPU where building and casting
take minutes and 2 GB; images 256^2 and 1024^2. Quick mode: 10^4 triangles, 256^2 only):

- ``render.image``: :func:`spcwarp.render.raycast.render_radiance` on a prepared
  :class:`spcwarp.core.mesh.MeshBVH` (``TriangleMesh.bvh``): one primary ray
  per pixel (closest hit, shading, truth layers) plus one shadow ray (any hit) per lit hit; work =
  primary + shadow rays.
- ``render.primary``: the same primary rays, closest hit only (:func:`spcwarp.kernels.render.raycast.primary_hits_kernel`
  on precomputed ray arrays), to compare like with like with the baseline.
- ``render.bvh_build``: building the device mesh (``TriangleMesh.bvh``: host float64 vertex normals, upload,
  ``wp.Mesh`` BVH; one timed build of a fresh mesh); work = triangles.

On CUDA every case runs with both BVH builders (``sizes["bvh"]``: ``lbvh``, Warp's GPU default, and ``sah``,
built on the CPU, slower to build but usually faster to trace); on the CPU with ``sah`` (Warp's CPU default).

Baseline, measured in the same run on the CPU: Embree (embreex 4, through trimesh's ``RayMeshIntersector``,
scene built beforehand) casting the same primary rays with ``intersects_first`` (closest hit: triangle index).
It is the baseline of both ``render.image`` and ``render.primary``. No hardware limit applies. Warp's CPU
backend runs a launch on one thread; Embree uses every core (the record names the core count).
"""

from __future__ import annotations

import os
import time

import numpy as np
import warp as wp

from spcwarp.bench.runner import Timing, record, time_call
from spcwarp.core.camera import Camera
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.runtime import init
from spcwarp.kernels.render import raycast as krender
from spcwarp.render.raycast import render_radiance

FULL_TRIANGLES = (10**4, 10**5, 10**6, 10**7)
CPU_MAX_TRIANGLES = 10**6
FULL_IMAGES = (256, 1024)


def bumpy_sphere(n_triangles: int, radius: float = 1000.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A closed lat-long sphere of about ``n_triangles`` triangles with smooth radial bumps (metres).

    Returns
    -------
    vertices : (n, 3) float64, metres
    triangles : (m, 3) int64, outward (counter-clockwise seen from outside)
    """
    nlat = max(2, int(round(np.sqrt(n_triangles / 4.0))))
    nlon = 2 * nlat
    rng = np.random.default_rng(seed)
    th = np.linspace(0.0, np.pi, nlat + 1)[1:-1]  # interior rings; poles separately
    ph = np.linspace(0.0, 2.0 * np.pi, nlon, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    dirs = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], axis=-1).reshape(-1, 3)
    dirs = np.concatenate([[[0.0, 0.0, 1.0]], dirs, [[0.0, 0.0, -1.0]]])
    k = rng.normal(size=(12, 3)) * 3.0
    amp = rng.uniform(0.005, 0.02, 12)
    r = radius * (1.0 + (amp[None, :] * np.sin(dirs @ k.T)).sum(axis=1))
    verts = dirs * r[:, None]
    ring = lambda i: 1 + i * nlon  # noqa: E731 - first vertex of interior ring i
    j = np.arange(nlon)
    jn = (j + 1) % nlon
    tris = [np.stack([np.zeros(nlon, int), ring(0) + j, ring(0) + jn], axis=1)]
    for i in range(nlat - 2):
        a, b = ring(i) + j, ring(i) + jn
        c, d = ring(i + 1) + j, ring(i + 1) + jn
        tris += [np.stack([a, c, d], axis=1), np.stack([a, d, b], axis=1)]
    south = len(verts) - 1
    last = ring(nlat - 2)
    tris.append(np.stack([np.full(nlon, south), last + jn, last + j], axis=1))
    return verts, np.concatenate(tris).astype(np.int64)


def _camera(size: int) -> Camera:
    # body (R = 1 km at 3 km: angular radius 0.34 rad) fills ~60 % of a square image
    half = 0.40
    pitch = 1.0e-5
    focal = pitch * (size / 2.0) / np.tan(half)
    return Camera.look_at(
        (3000.0, 0.0, 0.0), (0.0, 0.0, 0.0), focal_length=focal, pixel_pitch=pitch, width=size, height=size
    )


SUN = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])


def _embree(vertices, triangles):
    try:
        import trimesh
        from trimesh.ray.ray_pyembree import RayMeshIntersector
    except ImportError:  # embreex is the optional "bench" extra
        return None
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    inter = RayMeshIntersector(mesh)
    inter.intersects_first(np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]))  # builds the Embree scene
    return inter


def run(device: str, *, quick: bool) -> list[dict]:
    """Benchmark records (see the module docstring) on ``device``."""
    init()
    dev = wp.get_device(device)
    tri_sizes = (10**4,) if quick else FULL_TRIANGLES
    img_sizes = (256,) if quick else FULL_IMAGES
    note = None
    if dev.is_cpu and not quick:
        tri_sizes = tuple(n for n in tri_sizes if n <= CPU_MAX_TRIANGLES)
        note = (
            f"CPU run capped at {CPU_MAX_TRIANGLES:.0e} triangles (10^7 takes minutes on one Warp CPU thread)"
        )
    builders = ("lbvh", "sah") if dev.is_cuda else ("sah",)
    TriangleMesh(*bumpy_sphere(200)).bvh(device)  # load Warp's mesh code before timing builds
    records: list[dict] = []
    for n_req in tri_sizes:
        v, t = bumpy_sphere(n_req)
        embree = _embree(v, t)
        baseline: dict[int, tuple[float, np.ndarray]] = {}  # image size -> (rays/s, first-hit faces)
        for bvh in builders:
            records.extend(_cases(device, v, t, bvh, img_sizes, embree, baseline, note))
    return records


def _cases(device, v, t, bvh, img_sizes, embree, baseline, note) -> list[dict]:
    """Records of one mesh and one BVH builder; ``baseline`` caches the Embree timing per image size."""
    base_name = f"embree (embreex via trimesh, CPU x{os.cpu_count()}, closest hit of the same primary rays)"
    ntri = len(t)
    extra_note = {"note": note} if note else {}
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    model = TriangleMesh(v, t).bvh(device, origin="center", bvh_constructor=bvh)
    wp.synchronize_device(device)
    build_s = time.perf_counter() - t0
    records = [
        record(
            "render.bvh_build",
            device,
            sizes={"triangles": ntri, "bvh": bvh},
            timing=Timing(build_s, build_s, 1),
            work=ntri,
            unit="triangles/s",
            extra=extra_note,
        )
    ]
    for size in img_sizes:
        cam = _camera(size)
        dirs = cam.rays(cam.pixel_centers().reshape(-1, 2))
        n_rays = len(dirs)
        origins = np.repeat(cam.position[None, :], n_rays, axis=0)  # Embree: absolute body frame
        out = render_radiance(model, cam, SUN, photometric_model="lambert")
        code = out["shadow_code"].numpy()
        vis = out["visible"].numpy().astype(bool)
        shadow = int((vis & (code != 2)).sum())  # one shadow ray per hit facing the Sun
        timing = time_call(
            lambda cam=cam: render_radiance(model, cam, SUN, photometric_model="lambert"), device, repeats=3
        )
        if embree is not None and size not in baseline:
            e_time = time_call(lambda d=dirs, o=origins: embree.intersects_first(o, d), "cpu", repeats=3)
            baseline[size] = (n_rays / e_time.seconds, embree.intersects_first(origins, dirs))
        base_thr, base_faces = baseline.get(size, (None, None))
        sizes = {"triangles": ntri, "width": size, "height": size, "bvh": bvh}
        common = {"primary_rays": n_rays, "hit_fraction": float(vis.mean()), **extra_note}
        records.append(
            record(
                "render.image",
                device,
                sizes=sizes,
                timing=timing,
                work=n_rays + shadow,
                unit="rays/s",
                baseline=base_name if base_thr else None,
                baseline_throughput=base_thr,
                extra={**common, "shadow_rays": shadow, "samples_per_pixel": 1},
            )
        )
        o_w = wp.array((origins - model.origin).astype(np.float32), dtype=wp.vec3, device=device)
        d_w = wp.array(dirs.astype(np.float32), dtype=wp.vec3, device=device)
        t_w = wp.empty(n_rays, dtype=wp.float32, device=device)
        f_w = wp.empty(n_rays, dtype=wp.int32, device=device)
        max_t = float(np.linalg.norm(cam.position - model.origin) + 2.0 * model.radius)
        args = [model.mesh.id, o_w, d_w, max_t, t_w, f_w]

        def cast(args=args, n=n_rays):
            wp.launch(krender.primary_hits_kernel, dim=n, inputs=args, device=device)

        timing_p = time_call(cast, device, repeats=3)
        extra_p = dict(common)
        if base_faces is not None:
            cast()
            # same rays, same triangles (up to float32 ties on shared edges)
            extra_p["face_agreement_with_baseline"] = float((f_w.numpy() == base_faces).mean())
        records.append(
            record(
                "render.primary",
                device,
                sizes=sizes,
                timing=timing_p,
                work=n_rays,
                unit="rays/s",
                baseline=base_name if base_thr else None,
                baseline_throughput=base_thr,
                extra=extra_p,
            )
        )
    return records
