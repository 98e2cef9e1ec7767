"""Dataset benchmarks: views per second of ``spcwarp dataset make`` with every truth layer, and where the time goes.

One rubble-pile body (icosphere level 5, 20480 triangles, the :class:`spcwarp.dataset.make.DatasetSettings`
defaults otherwise) and a survey of ``views`` views (full mode: 512^2 and 1024^2 images, 32 views on CUDA and
4 on the CPU; quick mode: 128^2, 4 views), every truth layer of
:data:`spcwarp.render.raycast.DISK_TRUTH_LAYERS`, PNG images:

- ``dataset.views``: the whole pipeline (:func:`spcwarp.dataset.make.make_dataset`: device batches, writer
  threads behind a bounded queue, index and manifest, zip-compressed TIFF/EXR truth layers as
  ``spcwarp render`` writes them); work = views, time excludes the one-off body generation. One record
  with zip (``compress: true``) and, in full mode, one without. ``split_s_per_view`` gives the phases
  measured one by one: ``render`` (ray casting with truth layers), ``sensor`` (noise, quantisation),
  ``readback`` (device-to-host copies), ``encode`` (:func:`spcwarp.io.images.write_image` into a memory file
  system, ``/dev/shm``, when there is one: PNG/EXR/TIFF encoding and zip), ``encode_nozip`` (the same without zip), ``write``
  (copying the zip-encoded files to the output disk with ``fsync``). ``bound`` names the slowest phase per view; with the writers
  in parallel threads, the pipeline approaches the slowest of (device phases, encode / writers, write).
- Baseline, same run and same stage: ``spcwarp render`` (:func:`spcwarp.render.raycast.render_campaign`: one
  view at a time, rendering and writing in turn).

No hardware limit is given: the bound is one of the measured phases (device, encoder, disk).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

from spcwarp.bench.runner import Timing, record
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.runtime import init, resolve_device
from spcwarp.dataset.batch import BatchTimes, render_batch
from spcwarp.dataset.make import DatasetSettings, body_scene, draw_body, make_dataset
from spcwarp.io.images import write_image
from spcwarp.io.usd import read_scene, write_scene
from spcwarp.render.raycast import RenderSettings, render_campaign

FULL_IMAGES = (512, 1024)
QUICK_IMAGES = (128,)
CUDA_VIEWS = 32
CPU_VIEWS = 4
QUICK_VIEWS = 4
SUBDIVISIONS = 5
BATCH = 8
WRITERS = 4


def _memory_dir() -> Path | None:
    shm = Path("/dev/shm")
    return shm if shm.is_dir() and os.access(shm, os.W_OK) else None


def _split(device: str, settings: DatasetSettings, work: Path) -> dict:
    """Per-view seconds of each phase, measured one phase at a time, and the bytes per view."""
    spec = draw_body(settings, 0)
    stage = write_scene(body_scene(spec), work / "split.usda")
    scene = read_scene(stage)
    model = TriangleMesh.coerce(scene.body).bvh(device, origin="center")
    views = list(scene.views)
    render_batch(model, views[:1], [0], settings=settings.render)  # compile and warm up
    times = BatchTimes(sync=True)
    results = []
    for k in range(0, len(views), BATCH):
        chunk = list(range(k, min(k + BATCH, len(views))))
        results += render_batch(
            model, [views[i] for i in chunk], chunk, settings=settings.render, times=times
        )
    mem = _memory_dir()
    enc_dir = Path(tempfile.mkdtemp(prefix="spcwarp-bench-", dir=mem)) if mem else work / "encoded"
    disk_dir = work / "disk"
    disk_dir.mkdir()
    try:
        t0 = time.perf_counter()
        for r in results:
            truth = {k: v for k, v in r.truth.items() if k in settings.render.truth_layers}
            write_image(enc_dir / f"{r.meta.name}.png", r.dn, r.meta, truth=truth)
        encode = time.perf_counter() - t0
        raw_dir = enc_dir / "nozip"
        t0 = time.perf_counter()
        for r in results:
            truth = {k: v for k, v in r.truth.items() if k in settings.render.truth_layers}
            write_image(raw_dir / f"{r.meta.name}.png", r.dn, r.meta, truth=truth, compress=False)
        encode_raw = time.perf_counter() - t0
        files = sorted(p for p in enc_dir.iterdir() if p.is_file())
        nbytes = sum(p.stat().st_size for p in files)
        t0 = time.perf_counter()
        for p in files:
            dst = disk_dir / p.name
            shutil.copyfile(p, dst)
            fd = os.open(dst, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        write = time.perf_counter() - t0
    finally:
        if mem:
            shutil.rmtree(enc_dir, ignore_errors=True)
    n = len(views)
    split = {
        "render": times.render / n,
        "sensor": times.sensor / n,
        "readback": times.readback / n,
        "encode": encode / n,
        "encode_nozip": encode_raw / n,
        "write": write / n,
    }
    return {
        "split_s_per_view": split,
        "bytes_per_view": nbytes / n,
        "encode_in": "memory file system /dev/shm" if mem else "the output disk (no /dev/shm)",
        "stage": stage,
        "triangles": scene.body.n_triangles,
    }


def run(device: str, *, quick: bool) -> list[dict]:
    """Benchmark records (see the module docstring) on ``device``."""
    init()
    device = resolve_device(device)
    cuda = device.startswith("cuda")
    sizes = QUICK_IMAGES if quick else FULL_IMAGES
    n_views = QUICK_VIEWS if quick else (CUDA_VIEWS if cuda else CPU_VIEWS)
    records = []
    for size in sizes:
        settings = DatasetSettings(
            kinds=("rubble-pile",),
            bodies=1,
            views=n_views,
            image_size=(size, size),
            subdivisions=SUBDIVISIONS,
            render=RenderSettings(),
        )
        with tempfile.TemporaryDirectory(prefix="spcwarp-bench-dataset-") as tmp:
            work = Path(tmp)
            split = _split(device, settings, work)
            stage = split.pop("stage")
            t0 = time.perf_counter()
            render_campaign(stage, work / "baseline", device=device, progress=False)
            base_s = time.perf_counter() - t0
            base_thr = n_views / base_s
            slowest = max(split["split_s_per_view"], key=split["split_s_per_view"].get)
            for compress in (True,) if quick else (True, False):
                out = work / f"ds-{int(compress)}"
                rep = make_dataset(
                    out, settings, device=device, batch=BATCH, writers=WRITERS, compress=compress
                )
                secs = max(rep.seconds - rep.generate_s, 1e-9)
                shutil.rmtree(out, ignore_errors=True)
                records.append(
                    record(
                        "dataset.views",
                        device,
                        sizes={
                            "width": size,
                            "height": size,
                            "views": n_views,
                            "triangles": split["triangles"],
                            "compress": compress,
                        },
                        timing=Timing(secs, secs, 1),
                        work=n_views,
                        unit="views/s",
                        baseline="spcwarp render (render_campaign: sequential render and write, zip)",
                        baseline_throughput=base_thr,
                        extra={
                            **split,
                            "bound": slowest,
                            "truth_layers": list(settings.render.truth_layers),
                            "batch": BATCH,
                            "writers": WRITERS,
                            "pipeline_phases_s": {
                                **rep.render.to_dict(),
                                "encode_write_s": rep.encode_write_s,
                            },
                            "cpu_count": os.cpu_count(),
                        },
                    )
                )
    return records
