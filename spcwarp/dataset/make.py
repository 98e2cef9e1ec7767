"""``spcwarp dataset make``: many seeded bodies, many views each, rendered with truth layers in batches.

Each body ``b`` of a dataset is drawn from its own generator, ``numpy.random.default_rng([seed, b, 1])``
(:func:`draw_body`): kind (the ``kinds`` cycled, so every kind appears), size, shape parameters
(boulders, craters), albedo variation, photometric model, sensor (gain, background, read noise) and
the camera distance, each uniform in a range of :class:`DatasetSettings`. The body and its survey
campaign (:func:`spcwarp.scene.generate.design_views`: Sun incidence, emission and local azimuth
stratified over the views, cameras aimed at the body centre or down at the terrain patch) are written
once as a USD stage, read back, and its views rendered from what was read: a view of the dataset is
exactly frame ``k`` of ``spcwarp render DS/bodies/BODY/scene.usda``.

The device renders batches (:func:`spcwarp.dataset.batch.render_batch`) while writer threads take the
finished views from a bounded queue, encode and write them (:func:`spcwarp.io.images.write_image`), so
the device is not idle during encoding and memory stays bounded. Output rules (docs/cli.md): the
dataset is built in the hidden ``.DS.partial`` (its state file first), each view's sidecar last, the
index and the manifest at the end, then the folder is renamed to ``DS``; ``--resume`` finishes an
interrupted run, rendering only the views that are not complete, and gives the same bytes as an
uninterrupted run.
"""

from __future__ import annotations

import contextlib
import os
import queue
import secrets
import shutil
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

import spcwarp
from spcwarp.core.atomic import (
    PARTIAL_TAG,
    OutputLock,
    check_output,
    check_partial_folder,
    read_marker,
    remove_stray_temporaries,
    replace_directory,
)
from spcwarp.core.errors import OutputError, SpcwarpError
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.photometry import MODELS, model_id
from spcwarp.core.runtime import init, resolve_device
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.dataset.batch import BatchTimes, render_batch
from spcwarp.io.dataset import (
    DATASET_FORMAT,
    INDEX_NAME,
    MANIFEST_NAME,
    STAGE_NAME,
    STATE_FORMAT,
    STATE_NAME,
    checksums,
    complete_sidecar,
    read_state,
    write_index,
    write_manifest,
    write_state,
)
from spcwarp.io.images import SensorModel, write_image
from spcwarp.io.usd import Scene, read_scene, write_scene
from spcwarp.render.raycast import RenderSettings
from spcwarp.scene.generate import KINDS, MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE, Campaign, design_views, make_body

__all__ = [
    "FORMATS",
    "BodySpec",
    "DatasetSettings",
    "MakeReport",
    "body_id",
    "body_scene",
    "draw_body",
    "make_dataset",
    "partial_directory",
]

FORMATS = {"png": ".png", "tiff": ".tif", "tif": ".tif", "exr": ".exr", "fits": ".fits"}
"""Image formats (``--format``) and their extensions, as ``spcwarp render`` writes them."""

_PARAMS = 1
"""Component id of the per-body parameter generator ``default_rng([seed, body, _PARAMS])``."""


def _pair(value, name: str, *, integer: bool = False) -> tuple:
    if isinstance(value, str) or not hasattr(value, "__len__") or len(value) != 2:
        raise SpcwarpError(f"{name}: expected MIN,MAX, got {value!r}")
    lo, hi = (int(v) if integer else float(v) for v in value)
    if not lo <= hi:
        raise SpcwarpError(f"{name}: must satisfy MIN <= MAX, got ({lo:g}, {hi:g})")
    return (lo, hi)


@dataclass(frozen=True)
class DatasetSettings:
    """What a dataset holds: bodies, views, and the ranges each body's parameters are drawn from.

    Every ``(MIN, MAX)`` pair is a uniform range (integers for counts); a body draws one value of each.
    Valid ranges are declared on the fields and checked on construction; messages name the
    ``spcwarp dataset make`` option.

    Attributes
    ----------
    kinds : tuple of str; default all of :data:`spcwarp.scene.generate.KINDS`
        Body kinds, cycled over the bodies (body ``b`` is ``kinds[b % len(kinds)]``).
    bodies : int in [1, 100000]; default 3
    views : int in [1, 10000]; default 4. Views per body (a survey campaign of that many images).
    seed : int in [0, 2**53]; default 0. Seeds every body, campaign and sensor.
    image_size : (width, height) pixels, each in [1, 16384]; default (256, 256)
    subdivisions : int in [0, 8]; default 4. Icosphere level of the closed bodies (2562 vertices).
    terrain_cells : int in [2, 4096]; default 128. Grid cells per side of a terrain patch.
    rubble_length_m : (min, max) metres; default (300, 800). Length of a rubble pile.
    elongated_length_m : (min, max) metres; default (1000, 4000). Length of an elongated body.
    terrain_side_m : (min, max) metres; default (50, 200). Side of a terrain patch.
    boulders : (min, max) int; default (50, 200). Boulders of a rubble pile.
    craters : (min, max) int; default (20, 150). Craters of an elongated body or a terrain patch (none on a
        patch too coarse for the generator's smallest crater, 4 grid spacings or 3 m, to fit below a
        third of its side).
    albedo_variation : (min, max) in [0, 1); default (0.05, 0.25). Maximum relative albedo deviation.
    photometry : tuple of str; default every model of :data:`spcwarp.core.photometry.MODELS`.
        One is drawn per body.
    incidence_deg : (min, max) degrees in [0, 90); default (30, 70). Sun incidence at the targets.
    emission_deg : (min, max) degrees in [0, 90); default (0, 40). Emission at the targets.
    fill : (min, max) in (0, 10]; default (0.5, 0.9). Closed bodies: fraction of the shorter image side
        the body's bounding diameter spans at the nearest camera distance.
    footprint : (min, max) in (0, 10]; default (0.3, 0.6). Terrain: fraction of the patch side the
        shorter image side spans at the nearest camera distance.
    range_spread : float in [1, 100]; default 1.5. Each view's camera distance is uniform between the
        nearest distance and ``range_spread`` times it.
    gain : (min, max) DN; default (1500, 4000). Sensor gain (DN per unit albedo x reflectance).
    background : (min, max) DN; default (0, 50).
    read_noise : (min, max) DN rms; default (0.5, 3).
    electrons_per_dn : float in [0, 1e6]; default 20. Shot-noise conversion gain (every body).
    bit_depth : int in [1, 16]; default 12. Sensor bits (every body).
    format : ``png``, ``tiff``, ``exr`` or ``fits``; default ``png`` (16-bit DN)
    render : RenderSettings; default ``RenderSettings()`` (samples, shading, shadows, noise, layers)

    Examples
    --------
    >>> from spcwarp.dataset.make import DatasetSettings
    >>> s = DatasetSettings(bodies=2, views=3, image_size=(64, 64))
    >>> s.kinds, s.to_dict()["render"]["samples"]
    (('rubble-pile', 'elongated', 'terrain'), 2)
    >>> DatasetSettings(kinds=("comet",))
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --kinds: unknown kind 'comet'; use rubble-pile, elongated, terrain
    """

    kinds: tuple[str, ...] = KINDS
    bodies: int = bounded(3, lo=1, hi=100_000, integer=True, doc="number of bodies", option="--bodies")
    views: int = bounded(4, lo=1, hi=10_000, integer=True, doc="views per body", option="--views")
    seed: int = bounded(0, lo=0, hi=2**53, integer=True, doc="random seed", option="--seed")
    image_size: tuple[int, int] = bounded(
        (256, 256), lo=1, hi=MAX_IMAGE_SIDE, integer=True, option="--image-size", unit="pixels"
    )
    subdivisions: int = bounded(
        4, lo=0, hi=8, integer=True, doc="icosphere level of closed bodies", option="--subdivisions"
    )
    terrain_cells: int = bounded(
        128, lo=2, hi=4096, integer=True, doc="grid cells per terrain side", option="--terrain-cells"
    )
    rubble_length_m: tuple[float, float] = bounded(
        (300.0, 800.0), lo=0.01, hi=1e6, option="--rubble-length", unit="m"
    )
    elongated_length_m: tuple[float, float] = bounded(
        (1000.0, 4000.0), lo=0.01, hi=1e6, option="--elongated-length", unit="m"
    )
    terrain_side_m: tuple[float, float] = bounded(
        (50.0, 200.0), lo=0.01, hi=1e4, option="--terrain-side", unit="m"
    )
    boulders: tuple[int, int] = bounded((50, 200), lo=0, hi=10_000, integer=True, option="--boulders")
    craters: tuple[int, int] = bounded((20, 150), lo=0, hi=100_000, integer=True, option="--craters")
    albedo_variation: tuple[float, float] = bounded(
        (0.05, 0.25), lo=0.0, hi=1.0, hi_open=True, option="--albedo-variation"
    )
    photometry: tuple[str, ...] = tuple(MODELS)
    incidence_deg: tuple[float, float] = bounded(
        (30.0, 70.0), lo=0.0, hi=90.0, hi_open=True, option="--incidence", unit="degrees"
    )
    emission_deg: tuple[float, float] = bounded(
        (0.0, 40.0), lo=0.0, hi=90.0, hi_open=True, option="--emission", unit="degrees"
    )
    fill: tuple[float, float] = bounded((0.5, 0.9), lo=0.0, lo_open=True, hi=10.0, option="--fill")
    footprint: tuple[float, float] = bounded((0.3, 0.6), lo=0.0, lo_open=True, hi=10.0, option="--footprint")
    range_spread: float = bounded(
        1.5, lo=1.0, hi=100.0, doc="farthest / nearest camera distance", option="--range-spread"
    )
    gain: tuple[float, float] = bounded((1500.0, 4000.0), lo=0.0, hi=1e9, option="--gain", unit="DN")
    background: tuple[float, float] = bounded((0.0, 50.0), lo=0.0, hi=1e9, option="--background", unit="DN")
    read_noise: tuple[float, float] = bounded(
        (0.5, 3.0), lo=0.0, hi=1e6, option="--read-noise", unit="DN rms"
    )
    electrons_per_dn: float = bounded(
        20.0, lo=0.0, hi=1e6, doc="electrons per DN for shot noise; 0 = none", option="--electrons-per-dn"
    )
    bit_depth: int = bounded(12, lo=1, hi=16, integer=True, doc="sensor bits per pixel", option="--bit-depth")
    format: str = "png"
    render: RenderSettings = field(default_factory=RenderSettings)

    def __post_init__(self) -> None:
        kinds = self.kinds.split(",") if isinstance(self.kinds, str) else list(self.kinds)
        kinds = [str(k).strip().lower().replace("_", "-") for k in kinds if str(k).strip()]
        if not kinds:
            raise SpcwarpError("--kinds: give at least one kind")
        for k in kinds:
            if k not in KINDS:
                raise SpcwarpError(f"--kinds: unknown kind {k!r}; use {', '.join(KINDS)}")
        object.__setattr__(self, "kinds", tuple(kinds))
        models = self.photometry.split(",") if isinstance(self.photometry, str) else list(self.photometry)
        models = [str(m).strip() for m in models if str(m).strip()]
        if not models:
            raise SpcwarpError("--photometry: give at least one model")
        for m in models:
            try:
                model_id(m)
            except SpcwarpError as exc:
                raise SpcwarpError(f"--photometry: {exc}") from None
        object.__setattr__(self, "photometry", tuple(models))
        pairs = {
            "image_size": ("--image-size", True),
            "rubble_length_m": ("--rubble-length", False),
            "elongated_length_m": ("--elongated-length", False),
            "terrain_side_m": ("--terrain-side", False),
            "boulders": ("--boulders", True),
            "craters": ("--craters", True),
            "albedo_variation": ("--albedo-variation", False),
            "incidence_deg": ("--incidence", False),
            "emission_deg": ("--emission", False),
            "fill": ("--fill", False),
            "footprint": ("--footprint", False),
            "gain": ("--gain", False),
            "background": ("--background", False),
            "read_noise": ("--read-noise", False),
        }
        for name, (opt, integer) in pairs.items():
            v = getattr(self, name)
            if name == "image_size":
                if isinstance(v, str) or not hasattr(v, "__len__") or len(v) != 2:
                    raise SpcwarpError(f"{opt}: expected W,H, got {v!r}")
                object.__setattr__(self, name, tuple(int(x) for x in v))
            else:
                object.__setattr__(self, name, _pair(v, opt, integer=integer))
        check_bounds(self)
        for name in ("bodies", "views", "seed", "subdivisions", "terrain_cells", "bit_depth"):
            object.__setattr__(self, name, int(getattr(self, name)))
        object.__setattr__(self, "range_spread", float(self.range_spread))
        object.__setattr__(self, "electrons_per_dn", float(self.electrons_per_dn))
        w, h = self.image_size
        if w * h > MAX_IMAGE_PIXELS:
            raise SpcwarpError(
                f"--image-size: {w} x {h} = {w * h} pixels is too large to render; at most {MAX_IMAGE_PIXELS}"
            )
        fmt = str(self.format).lower().lstrip(".")
        if fmt not in FORMATS:
            raise SpcwarpError(f"--format: unknown image format {self.format!r}; use png, tiff, exr or fits")
        object.__setattr__(self, "format", fmt)
        if not isinstance(self.render, RenderSettings):
            raise SpcwarpError("render settings must be a RenderSettings")

    @property
    def extension(self) -> str:
        """The image file extension (``.png``, ``.tif``, ``.exr``, ``.fits``)."""
        return FORMATS[self.format]

    def to_dict(self) -> dict:
        """JSON-ready dict of every field (the render settings as a dict)."""
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        d["render"] = self.render.to_dict()
        return d


@dataclass(frozen=True)
class BodySpec:
    """The drawn parameters of one body of a dataset (see :func:`draw_body`).

    Attributes
    ----------
    index : int, body number in the dataset
    id : str, ``body_NNNN`` (its folder under ``DS/bodies``)
    kind : str, a scene kind
    seed : int, seeds the generator of the body and of its campaign
    size_m : float, metres, body length or patch side
    resolution : int or float, icosphere subdivisions or terrain vertex spacing (metres)
    body_options : dict, further generator keywords (boulders, craters, albedo variation)
    photometric_model : str
    sensor : SensorModel
    campaign : Campaign (survey, ``views`` images)
    """

    index: int
    id: str
    kind: str
    seed: int
    size_m: float
    resolution: float
    body_options: dict
    photometric_model: str
    sensor: SensorModel
    campaign: Campaign

    def to_dict(self) -> dict:
        """JSON-ready dict (what the manifest records for each body)."""
        return {
            "index": self.index,
            "id": self.id,
            "kind": self.kind,
            "seed": self.seed,
            "size_m": self.size_m,
            "resolution": self.resolution,
            "body_options": dict(self.body_options),
            "photometric_model": self.photometric_model,
            "sensor": self.sensor.to_dict(),
            "range_m": list(self.campaign.range_m) if self.campaign.range_m else None,
        }


def body_id(index: int) -> str:
    """The folder name of body ``index``: ``body_0000`` (at least 4 digits).

    Examples
    --------
    >>> from spcwarp.dataset.make import body_id
    >>> body_id(7), body_id(12345)
    ('body_0007', 'body_12345')
    """
    return f"body_{int(index):04d}"


def _u(rng: np.random.Generator, lo_hi: tuple) -> float:
    lo, hi = lo_hi
    return float(lo + (hi - lo) * rng.random())


def _ui(rng: np.random.Generator, lo_hi: tuple) -> int:
    lo, hi = lo_hi
    return int(rng.integers(int(lo), int(hi) + 1))


def draw_body(settings: DatasetSettings, index: int) -> BodySpec:
    """The parameters of body ``index`` of a dataset, drawn from ``default_rng([seed, index, 1])``.

    The draws are made in a fixed order whatever the kind, so a body's parameters depend only on the
    dataset seed, its index and the ranges.

    Parameters
    ----------
    settings : DatasetSettings
    index : int, 0 .. bodies - 1

    Returns
    -------
    BodySpec

    Examples
    --------
    >>> from spcwarp.dataset.make import DatasetSettings, draw_body
    >>> s = DatasetSettings(bodies=3, image_size=(64, 64))
    >>> [draw_body(s, b).kind for b in range(3)]
    ['rubble-pile', 'elongated', 'terrain']
    >>> draw_body(s, 1) == draw_body(s, 1)
    True
    """
    s = settings
    rng = np.random.default_rng([int(s.seed), int(index), _PARAMS])
    kind = s.kinds[int(index) % len(s.kinds)]
    body_seed = int(rng.integers(0, 2**31))
    sizes = {"rubble-pile": s.rubble_length_m, "elongated": s.elongated_length_m, "terrain": s.terrain_side_m}
    size = _u(rng, sizes[kind])
    boulders = _ui(rng, s.boulders)
    craters = _ui(rng, s.craters)
    albedo = _u(rng, s.albedo_variation)
    model = s.photometry[int(rng.integers(len(s.photometry)))]
    sensor = SensorModel(
        gain=_u(rng, s.gain),
        background=_u(rng, s.background),
        read_noise=_u(rng, s.read_noise),
        electrons_per_dn=s.electrons_per_dn,
        bit_depth=s.bit_depth,
        seed=body_seed,
    )
    fill = _u(rng, s.fill)
    footprint = _u(rng, s.footprint)
    w, h = s.image_size
    pixel_pitch, focal = 12e-6, 0.12
    fov = min(w, h) * pixel_pitch / focal  # radians across the shorter side (small-angle)
    if kind == "terrain":
        resolution: float = size / s.terrain_cells
        if max(4.0 * resolution, 3.0) >= size / 3.0:  # the generator's crater sizes do not fit
            craters = 0
        options = {"albedo_variation": albedo, "n_craters": craters}
        near = footprint * size / fov
    else:
        resolution = s.subdivisions
        options = {"albedo_variation": albedo}
        options["n_boulders" if kind == "rubble-pile" else "n_craters"] = (
            boulders if kind == "rubble-pile" else craters
        )
        # the bounding radius is at most ~0.6 length for these generators; the camera stays outside it
        near = max(size / (fill * fov), 1.5 * size)
    campaign = Campaign(
        n_images=s.views,
        image_size=(w, h),
        focal_length=focal,
        pixel_pitch=pixel_pitch,
        incidence_deg=s.incidence_deg,
        emission_deg=s.emission_deg,
        range_m=(near, near * s.range_spread),
        photometric_model=model,
        sensor=sensor,
    )
    return BodySpec(
        index=int(index),
        id=body_id(index),
        kind=kind,
        seed=body_seed,
        size_m=size,
        resolution=resolution,
        body_options=options,
        photometric_model=model,
        sensor=sensor,
        campaign=campaign,
    )


def body_scene(spec: BodySpec) -> Scene:
    """The scene of a drawn body: its mesh, survey views and spin (as :func:`spcwarp.scene.generate.make_scene`).

    Parameters
    ----------
    spec : BodySpec

    Returns
    -------
    Scene; its metadata records the kind, seed, generator options, campaign and the dataset body id.

    Examples
    --------
    >>> from spcwarp.dataset.make import DatasetSettings, body_scene, draw_body
    >>> s = DatasetSettings(bodies=3, views=2, image_size=(32, 32), subdivisions=2, terrain_cells=16)
    >>> scene = body_scene(draw_body(s, 2))
    >>> scene.metadata["kind"], len(scene.views), scene.body.n_vertices
    ('terrain', 2, 289)
    """
    body = make_body(
        spec.kind, seed=spec.seed, size=spec.size_m, resolution=spec.resolution, **spec.body_options
    )
    views, spin = design_views(body, spec.campaign, kind=spec.kind, seed=spec.seed)
    meta = {
        "kind": spec.kind,
        "seed": spec.seed,
        "generator": "spcwarp.scene.generate",
        "size": spec.size_m,
        "resolution": spec.resolution,
        "body_options": dict(spec.body_options),
        "campaign": spec.campaign.to_dict(),
        "n_vertices": body.n_vertices,
        "n_triangles": body.n_triangles,
        "dataset_body": spec.id,
    }
    return Scene(body=body, views=views, metadata=meta, spin=spin, meters_per_unit=1.0, up_axis="Z")


def partial_directory(out_dir: str | os.PathLike) -> Path:
    """The hidden sibling ``.NAME.partial`` a dataset is built in before it is renamed to ``NAME``."""
    p = Path(os.path.abspath(os.fspath(out_dir)))
    return p.parent / f".{p.name}.partial"


@dataclass
class MakeReport:
    """What :func:`make_dataset` did.

    Attributes
    ----------
    path : Path, the finished dataset folder
    bodies : int, bodies in the dataset
    views : int, views in the dataset
    rendered : int, views rendered by this run (fewer on a resume)
    seconds : float, wall time of the run
    render : BatchTimes, device phases (render, sensor, readback)
    encode_write_s : float, seconds the writer threads spent encoding and writing (summed over threads)
    generate_s : float, seconds spent generating, writing and reading body stages
    device : str
    """

    path: Path
    bodies: int
    views: int
    rendered: int
    seconds: float
    render: BatchTimes
    encode_write_s: float
    generate_s: float
    device: str

    @property
    def views_per_second(self) -> float:
        """Views rendered and written by this run per second of wall time."""
        return self.rendered / self.seconds if self.seconds > 0 else float("inf")


# ---------------------------------------------------------------------------------------------------
# the writer
# ---------------------------------------------------------------------------------------------------
_STAT_LAYERS = ("incidence", "emission", "phase", "range")
"""Truth layers the index's summary numbers come from (copied back even when not written)."""


def _stats(truth: dict, camera) -> dict:
    """Per-view summary numbers (degrees, metres) for the index and the loader's filters."""
    vis = truth["visible"]
    out: dict = {"visible_fraction": float(vis.mean())}
    for key, name in (("incidence", "incidence_deg"), ("emission", "emission_deg"), ("phase", "phase_deg")):
        if key in truth and vis.any():
            out[name] = float(np.degrees(np.median(truth[key][vis].astype(np.float64))))
        else:
            out[name] = None
    out["range_m"] = (
        float(np.median(truth["range"][vis].astype(np.float64))) if "range" in truth and vis.any() else None
    )
    out["camera_distance_m"] = float(np.linalg.norm(camera.position))
    return out


class _Writer:
    """Writer threads fed by a bounded queue; the first error stops them and is re-raised by the caller."""

    def __init__(self, n_threads: int, depth: int, compress: bool) -> None:
        self.queue: queue.Queue = queue.Queue(maxsize=max(1, depth))
        self.error: BaseException | None = None
        self.busy = 0.0
        self.compress = compress
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.threads = [threading.Thread(target=self._loop, daemon=True) for _ in range(max(1, n_threads))]
        for t in self.threads:
            t.start()

    def _loop(self) -> None:
        while True:
            job = self.queue.get()
            try:
                if job is None or self._stop.is_set():
                    return
                t0 = time.perf_counter()
                path, image, meta, truth = job
                stats = _stats(truth, meta.camera)
                meta = replace(meta, extra={**meta.extra, "dataset": stats})
                keep = meta.extra["render"]["truth_layers"]
                truth = {k: v for k, v in truth.items() if k in keep}
                write_image(path, image, meta, truth=truth, compress=self.compress)
                with self._lock:
                    self.busy += time.perf_counter() - t0
            except BaseException as exc:  # noqa: BLE001 - handed to the main thread
                with self._lock:
                    if self.error is None:
                        self.error = exc
                self._stop.set()
            finally:
                self.queue.task_done()

    def check(self) -> None:
        if self.error is not None:
            raise self.error

    def put(self, job) -> None:
        while True:
            self.check()
            try:
                self.queue.put(job, timeout=0.05)
                return
            except queue.Full:
                continue

    def close(self) -> None:
        """Finish every queued job, stop the threads, re-raise the first error."""
        for _ in self.threads:
            self.put(None)
        for t in self.threads:
            t.join()
        self.check()

    def abort(self) -> None:
        """Stop after the file being written (it is completed or removed atomically); drop the rest."""
        self._stop.set()
        with contextlib.suppress(queue.Empty):
            while True:
                self.queue.get_nowait()
                self.queue.task_done()
        for _ in self.threads:
            with contextlib.suppress(queue.Full):
                self.queue.put_nowait(None)
        for t in self.threads:
            t.join(timeout=60)


# ---------------------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------------------
def _content(settings: DatasetSettings, device: str) -> dict:
    return {
        "format": STATE_FORMAT,
        "version": 1,
        "code_version": spcwarp.__version__,
        "device": device,
        "settings": settings.to_dict(),
    }


def _aside(path: Path) -> Path:
    stem = path.name[1:-8] if path.name.startswith(".") and path.name.endswith(".partial") else path.name
    return path.parent / f".{stem}.{secrets.token_hex(4)}{PARTIAL_TAG}"


def _discard(part: Path) -> None:
    if not part.is_dir() or part.is_symlink():
        return
    gone = _aside(part)
    os.replace(part, gone)
    shutil.rmtree(gone, ignore_errors=True)


def _check_partial(part: Path, out: Path) -> None:
    check_partial_folder(
        part, out=out, state_name=STATE_NAME, state_format=STATE_FORMAT, what="dataset", verb="write"
    )


def _batches(items: Sequence, size: int) -> Iterator[Sequence]:
    for k in range(0, len(items), size):
        yield items[k : k + size]


def make_dataset(
    out_dir: str | os.PathLike,
    settings: DatasetSettings | None = None,
    *,
    device: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    batch: int = 8,
    queue_depth: int = 16,
    writers: int = 4,
    compress: bool = True,
    progress: bool = False,
    on_view: Callable[[int], None] | None = None,
) -> MakeReport:
    """Generate, render and index a dataset into ``out_dir`` (see the module docstring).

    Parameters
    ----------
    out_dir : path of the dataset folder (new, an earlier dataset with ``overwrite``, or one to resume)
    settings : DatasetSettings, optional
    device : str, optional; Warp device of the renderer
    resume : bool; finish an interrupted run (the options must be the same), or check a finished one
    overwrite : bool; replace an earlier dataset ``out_dir``
    batch : int >= 1; views rendered per device batch (affects speed, not the files)
    queue_depth : int >= 1; finished views waiting for the writers at most (bounds host memory)
    writers : int >= 1; writer threads (encoding and writing)
    compress : bool; zip compression of TIFF and EXR truth layers (lossless; ``spcwarp render`` uses it)
    progress : bool; a tqdm progress bar on stderr
    on_view : callable, optional; called with the number of views queued so far (tests)

    Returns
    -------
    MakeReport

    Raises
    ------
    OutputError
        For an output path it refuses, or one another process is writing.
    SpcwarpError
        For bad options, or a resume whose options differ from the interrupted run's.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.dataset.make import DatasetSettings, make_dataset
    >>> s = DatasetSettings(bodies=1, views=2, image_size=(16, 16), subdivisions=2, kinds=("terrain",),
    ...                     terrain_cells=16)
    >>> report = make_dataset(pathlib.Path(tempfile.mkdtemp()) / "ds", s, device="cpu")
    >>> report.views, sorted(p.name for p in report.path.iterdir())
    (2, ['bodies', 'dataset-state.json', 'dataset.json', 'index.jsonl'])
    """
    settings = settings or DatasetSettings()
    for name, v in (("--batch", batch), ("--queue", queue_depth), ("--writers", writers)):
        if isinstance(v, bool) or int(v) != v or not 1 <= int(v) <= 4096:
            raise SpcwarpError(f"{name}: must be an integer in [1, 4096], got {v!r}")
    init()
    device = resolve_device(device)
    check = dict(
        overwrite=overwrite, directory=True, marker=MANIFEST_NAME, kind=DATASET_FORMAT, resume=resume
    )
    out = check_output(out_dir, **check)
    part = partial_directory(out)
    with OutputLock(out):
        remove_stray_temporaries(out.parent, stem=out.name)
        check_output(out_dir, **check)
        _check_partial(part, out)
        opts = dict(batch=int(batch), depth=int(queue_depth), writers=int(writers), compress=compress)
        return _make_locked(out, part, settings, device, resume, progress, on_view, **opts)


def _make_locked(out, part, settings, device, resume, progress, on_view, *, batch, depth, writers, compress):
    from tqdm import tqdm

    t_start = time.perf_counter()
    state = _content(settings, device)
    if part.is_dir() and not part.is_symlink() and not any(part.iterdir()):
        part.rmdir()
    complete_out = out.is_dir() and read_marker(out, MANIFEST_NAME) == DATASET_FORMAT
    if resume and part.is_dir():
        old = read_state(part / STATE_NAME)
        if old != state:
            raise SpcwarpError(
                f"{part}: cannot resume: it was made with other options, device or code version "
                f"(compare {part / STATE_NAME}); rerun without --resume (with --overwrite)"
            )
    elif resume and complete_out:
        old = read_state(out / STATE_NAME)
        if old != state:
            raise SpcwarpError(
                f"{out}: cannot resume: the finished dataset was made with other options, device or code "
                "version; rerun without --resume (with --overwrite)"
            )
        return _report_finished(out, settings, device, t_start)
    elif part.exists():
        _discard(part)
    created = not part.exists()
    part.mkdir(parents=True, exist_ok=True)
    remove_stray_temporaries(part)
    write_state(part / STATE_NAME, state)
    ext = settings.extension
    layers = tuple(settings.render.truth_layers)
    wanted = tuple(dict.fromkeys((*layers, *_STAT_LAYERS)))  # the index's summary numbers need these
    times = BatchTimes()
    total = settings.bodies * settings.views
    rendered = 0
    gen_s = 0.0
    writer = _Writer(writers, depth, compress)
    bar = tqdm(total=total, disable=not progress, desc="dataset", unit="view", leave=False)
    try:
        bodies_meta = []
        for b in range(settings.bodies):
            t0 = time.perf_counter()
            spec = draw_body(settings, b)
            bdir = part / "bodies" / spec.id
            idir = bdir / "images"
            remove_stray_temporaries(bdir)
            remove_stray_temporaries(idir)
            stage = bdir / STAGE_NAME
            if not (stage.is_file() and not stage.is_symlink()):
                write_scene(body_scene(spec), stage)
            scene = read_scene(stage)
            views = list(scene.views)
            if len(views) != settings.views:
                raise OutputError(
                    f"{stage}: has {len(views)} views, expected {settings.views}; rerun with --overwrite"
                )
            gen_s += time.perf_counter() - t0
            bodies_meta.append((spec, views))
            todo = [
                i for i, v in enumerate(views) if complete_sidecar(idir / f"{v.name}{ext}", layers) is None
            ]
            bar.update(len(views) - len(todo))
            if not todo:
                continue
            idir.mkdir(parents=True, exist_ok=True)
            model = TriangleMesh.coerce(scene.body).bvh(device, origin="center")
            for chunk in _batches(todo, batch):
                results = render_batch(
                    model,
                    [views[i] for i in chunk],
                    chunk,
                    settings=settings.render,
                    layers=wanted,
                    times=times,
                )
                for r in results:
                    stored = r.image.astype(np.float32) if ext == ".exr" else r.dn
                    truth = dict(r.truth)
                    if "face" in truth:
                        truth["face"] = truth["face"].astype(np.float64)
                    writer.put((idir / f"{r.meta.name}{ext}", stored, r.meta, truth))
                    rendered += 1
                    bar.update(1)
                    if on_view is not None:
                        on_view(rendered)
        writer.close()
        # -- index and manifest, written last --------------------------------------------------
        records = []
        for spec, views in bodies_meta:
            idir = part / "bodies" / spec.id / "images"
            for i, v in enumerate(views):
                side = complete_sidecar(idir / f"{v.name}{ext}", layers)
                if side is None:
                    raise OutputError(
                        f"{part}: view {spec.id}/{v.name} incomplete after rendering (files removed "
                        f"meanwhile?); {out} not written; rerun with --resume"
                    )
                records.append(_record(len(records), spec, i, v, side, settings, ext))
        write_index(part / INDEX_NAME, records)
        remove_stray_temporaries(part)
        manifest = _manifest(part, settings, device, bodies_meta, records)
        write_manifest(part / MANIFEST_NAME, manifest)
        replace_directory(part, out)
    except BaseException as exc:
        writer.abort()
        bad_input = isinstance(exc, SpcwarpError) and not isinstance(exc, OutputError)
        if part.is_dir() and bad_input and created:
            _discard(part)
        if isinstance(exc, KeyboardInterrupt):
            exc.note = f"finished views kept in {part} (rerun with --resume)"
        raise
    finally:
        bar.close()
    return MakeReport(
        path=out,
        bodies=settings.bodies,
        views=total,
        rendered=rendered,
        seconds=time.perf_counter() - t_start,
        render=times,
        encode_write_s=writer.busy,
        generate_s=gen_s,
        device=device,
    )


def _report_finished(out: Path, settings: DatasetSettings, device: str, t_start: float) -> MakeReport:
    return MakeReport(
        path=out,
        bodies=settings.bodies,
        views=settings.bodies * settings.views,
        rendered=0,
        seconds=time.perf_counter() - t_start,
        render=BatchTimes(),
        encode_write_s=0.0,
        generate_s=0.0,
        device=device,
    )


def _record(
    sample: int, spec: BodySpec, i: int, view, side: dict, settings: DatasetSettings, ext: str
) -> dict:
    """The index line of one view (paths relative to the dataset folder)."""
    base = f"bodies/{spec.id}"
    meta = side["meta"]
    cam = view.camera
    fx = cam.focal_length / cam.pixel_pitch
    cx, cy = (float(c) for c in cam.principal_point)
    stats = meta.get("extra", {}).get("dataset", {})
    return {
        "sample": sample,
        "body": spec.id,
        "kind": spec.kind,
        "view": i,
        "name": view.name,
        "frame": i,
        "stage": f"{base}/{STAGE_NAME}",
        "image": f"{base}/images/{side['image']}",
        "sidecar": f"{base}/images/{view.name}.json",
        "truth": {k: f"{base}/images/{e['file']}" for k, e in side["truth"].items()},
        "camera": {**cam.to_dict(), "K": [[fx, 0.0, cx], [0.0, fx, cy], [0.0, 0.0, 1.0]]},
        "sun_direction": [float(x) for x in view.sun_direction],
        "time_s": float(view.time_s),
        "time_code": view.time_code,
        "photometric_model": view.photometric_model,
        "sensor": view.sensor.to_dict(),
        "noise_seed": meta["extra"]["noise_seed"],
        "body_seed": spec.seed,
        "seed": settings.seed,
        **{k: stats.get(k) for k in ("incidence_deg", "emission_deg", "phase_deg", "range_m")},
        "camera_distance_m": stats.get("camera_distance_m"),
        "visible_fraction": stats.get("visible_fraction"),
    }


def _manifest(part: Path, settings: DatasetSettings, device: str, bodies_meta, records) -> dict:
    by_kind: dict[str, int] = {}
    for r in records:
        by_kind[r["kind"]] = by_kind.get(r["kind"], 0) + 1
    return {
        "format": DATASET_FORMAT,
        "version": 1,
        "code_version": spcwarp.__version__,
        "device": device,
        "options": settings.to_dict(),
        "counts": {
            "bodies": len(bodies_meta),
            "views": len(records),
            "views_by_kind": dict(sorted(by_kind.items())),
            "truth_layers": list(settings.render.truth_layers),
        },
        "bodies": [spec.to_dict() for spec, _ in bodies_meta],
        "index": INDEX_NAME,
        "files": checksums(part, skip=(MANIFEST_NAME,)),
    }
