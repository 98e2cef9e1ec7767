"""``spcwarp demo``: render an embedded terrain scene, build several L-maps, score them, draw figures.

Nothing is downloaded: the scene is generated on the fly by :func:`spcwarp.scene.generate.make_scene`
(a 200 m lunar-style terrain patch with craters, boulders and fractal roughness, 0.5 m mesh), 12
images are rendered (Sun from 4 azimuths, incidence 30-70 deg, emission 0-40 deg, GSD 1 m, shot and
read noise of the default sensor), and L-maps of 1 m scale are built on a grid of centres with the
truth mesh smoothed to 8 m as the constraining shape. Each map is scored against the full-resolution
truth (:func:`spcwarp.lmap.truth.score_lmap`: the same numbers and keys as ``spcwarp lmap score``).

Figures (PNG, into the output folder): per map ``lmap_NN.png`` (heights, truth heights, relief,
albedo, height error, as the paper's Fig. 4) and ``images_NN.png`` (extracted image patches above
the same views predicted from the solved map, as the paper's Fig. 2); ``convergence.png`` (residual
and height change per iteration). The renderer is used only to make the synthetic images.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.validate import bounded, check_bounds

DEMO_FORMAT = "spcwarp-demo"
"""``format`` of the ``demo.json`` that marks a demo output folder (only such a folder is replaced)."""

MAX_TERRAIN_M = 1200.0
"""Largest terrain patch side, metres, the demo generates (0.5 m mesh: 5.8 million vertices, a few GiB
while smoothing and rendering); the settings that set it are refused together above it."""


@dataclass(frozen=True)
class DemoSettings:
    """What the demo does; numeric fields carry their valid ranges (checked on creation).

    Attributes
    ----------
    maps : int, 1 .. 64, number of L-maps (centres on a square grid around the patch centre)
    half_size : int, 4 .. 128, Q of each map (49: 99 x 99 pixels)
    scale : float, 0.1 .. 4, metres per map pixel (= image GSD)
    images : int, 3 .. 64, rendered images
    image_size : int, 32 .. 1024, pixels per image side
    seed : int, 0 .. 2^32 - 1, seeds the terrain and the campaign
    smooth_resolution : float, metres, (0, 1000]; smoothing of the truth mesh that gives the
        constraining shape
    noise : bool, apply the sensor's shot and read noise
    geometry_rounds : int, 0 .. 20; default 3. The campaign starts from nominal geometry (1 mrad pointing,
        0.5 % of range position errors, seeded): this many rounds of :func:`spcwarp.project.spc.run_round`
        estimate the cameras before the maps are built and scored; 0 builds with the true cameras

    The terrain patch these imply (:meth:`terrain_size`) may not exceed :data:`MAX_TERRAIN_M`.

    Examples
    --------
    >>> from spcwarp.demo import DemoSettings
    >>> s = DemoSettings()
    >>> s.layout(), s.terrain_size()  # map side and centre spacing (m), maps per grid side; patch (m)
    ((99.0, 34.65, 2), 344.85)
    >>> DemoSettings(maps=64, half_size=128, scale=4.0)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: maps 64, half-size 128, scale 4 m and image size 192 need a 4391 m terrain patch; ...
    """

    maps: int = bounded(4, lo=1, hi=64, integer=True, doc="number of L-maps")
    half_size: int = bounded(49, lo=4, hi=128, integer=True, doc="Q of each map (49: 99 x 99 pixels)")
    scale: float = bounded(1.0, lo=0.1, hi=4.0, doc="metres per map pixel (= image GSD)", unit="m")
    images: int = bounded(12, lo=3, hi=64, integer=True, doc="rendered images")
    image_size: int = bounded(192, lo=32, hi=1024, integer=True, doc="pixels per image side")
    seed: int = bounded(0, lo=0, hi=2**32 - 1, integer=True, doc="seed of the terrain and the campaign")
    smooth_resolution: float = bounded(
        8.0, lo=0.0, lo_open=True, hi=1000.0, doc="smoothing of the constraining shape", unit="m"
    )
    noise: bool = True
    geometry_rounds: int = bounded(
        3,
        lo=0,
        hi=20,
        integer=True,
        doc="rounds of geometry estimation from nominal cameras (0: use the true ones)",
    )

    def __post_init__(self) -> None:
        check_bounds(self)
        size = self.terrain_size()
        if size > MAX_TERRAIN_M:
            raise SpcwarpError(
                f"maps {self.maps}, half-size {self.half_size}, scale {self.scale:g} m and image size "
                f"{self.image_size} need a {size:.0f} m terrain patch; at most {MAX_TERRAIN_M:.0f} m "
                "(fewer or smaller maps)"
            )

    def layout(self) -> tuple[float, float, int]:
        """``(map side m, centre spacing m, maps per grid side)``."""
        map_side = (2 * self.half_size + 1) * self.scale
        return map_side, 0.35 * map_side, int(np.ceil(np.sqrt(self.maps)))

    def terrain_size(self) -> float:
        """Side of the square terrain patch, metres: every map and the image footprints around them."""
        map_side, spacing, side = self.layout()
        return max(200.0, map_side + (side - 1) * spacing + 2.2 * self.image_size * self.scale * 0.5)


def map_centres(n: int, spacing: float) -> np.ndarray:
    """``n`` centres (x, y, 0) on a square grid of ``spacing`` metres around the origin, (n, 3).

    Examples
    --------
    >>> from spcwarp.demo import map_centres
    >>> map_centres(3, 10.0).tolist()  # the first 3 of a 2 x 2 grid
    [[-5.0, -5.0, 0.0], [5.0, -5.0, 0.0], [-5.0, 5.0, 0.0]]
    """
    side = int(np.ceil(np.sqrt(n)))
    k = (np.arange(side) - (side - 1) / 2.0) * spacing
    xx, yy = np.meshgrid(k, k)
    pts = np.stack([xx.ravel(), yy.ravel(), np.zeros(side * side)], axis=1)
    return pts[:n]


def run_demo(
    out: str | os.PathLike = "spcwarp-demo",
    *,
    settings: DemoSettings | None = None,
    device: str | None = None,
    progress: bool = False,
    log=print,
    overwrite: bool = False,
) -> dict:
    """Run the demo; returns a JSON-ready dict (settings, timings, per-map scores and histories).

    The output folder is checked and locked before any work (:func:`spcwarp.core.atomic.output_directory`):
    it is never ``.`` or an ancestor of the working directory, and an existing one is replaced only
    with ``overwrite`` and only when it is an earlier demo output (its ``demo.json`` has ``"format":
    "spcwarp-demo"``). Everything is written into a hidden temporary folder that replaces ``out`` only
    when complete; on an error or a signal it is deleted and an earlier output stays as it was.

    Parameters
    ----------
    out : folder for the PNG figures and ``demo.json``
    settings : DemoSettings
    device : Warp device
    progress : tqdm bars for rendering and iterations
    log : callable for progress lines (``None``: silent)
    overwrite : bool, replace an earlier demo output

    Returns
    -------
    dict, also written to ``out/demo.json``: ``settings``, ``device``, ``scene``, ``timings``, ``maps``
    (per map: height and albedo errors against truth, iterations, history) and ``figures``.

    References
    ----------
    Gaskell et al. (2008): the L-maps of Eq. 2-5, the figures of its Fig. 2 and Fig. 4.

    Examples
    --------
    A small demo (one 49 x 49 map from 6 images; about 15 s on 2 CPU cores, so not run here):

    >>> import pathlib, tempfile
    >>> from spcwarp.demo import DemoSettings, run_demo
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "demo"
    >>> summary = run_demo(out, settings=DemoSettings(maps=1, half_size=24, images=6), device="cpu",
    ...                    log=None)  # doctest: +SKIP
    >>> summary["figures"], sorted(summary["maps"][0])[:4]  # doctest: +SKIP
    (['convergence.png', 'images_00.png', 'lmap_00.png'], ['albedo_rms', 'center_m', 'converged', 'height_rms_gsd'])
    """
    from spcwarp.core.atomic import output_directory

    cfg = settings or DemoSettings()
    names = [f"{kind}_{k:02d}.png" for k in range(cfg.maps) for kind in ("lmap", "images")]
    with output_directory(
        out,
        kind=DEMO_FORMAT,
        marker="demo.json",
        overwrite=overwrite,
        expect=[*names, "convergence.png"],
    ) as tmp:
        return _run_demo(tmp, cfg, device=device, progress=progress, log=log)


def _estimate_geometry(images, lmaps0, smooth, body, cfg: DemoSettings, dev: str, say) -> tuple:
    """Perturb the campaign's cameras, estimate them (SPC rounds), return the stack with the estimates."""
    import dataclasses

    from spcwarp.geometry.overlap import landmark_points
    from spcwarp.geometry.perturb import PerturbSettings, draw_image_errors, error_range, nominal_view
    from spcwarp.lmap.extract import ImageStack
    from spcwarp.project.score import score_solution
    from spcwarp.project.spc import IterateSettings, SpcState, run_round

    ps = PerturbSettings(pointing_mrad=1.0, position_frac=0.005, seed=cfg.seed)
    true_metas = [m for _, m in images]
    nominal = []
    for m in true_metas:
        rng_m = error_range(m.camera)
        cam, sun = nominal_view(m.camera, m.sun_direction, m.time_s, draw_image_errors(ps, m.name, rng_m))
        nominal.append(
            dataclasses.replace(
                m, camera=cam, sun_direction=sun, sigma_position_m=ps.position_frac * rng_m,
                sigma_pointing_rad=ps.pointing_rad,
            )
        )  # fmt: skip
    pixels = [img for img, _ in images]
    state = SpcState(
        images=pixels,
        nominal=nominal,
        cameras=[m.camera for m in nominal],
        rotation=None,
        nominal_rotation=None,
        lmaps=list(lmaps0),
        shape=smooth,
    )
    settings = IterateSettings(rounds=cfg.geometry_rounds, update_shape=False)
    for _ in range(cfg.geometry_rounds):
        s = run_round(state, settings=settings, device=dev)
        say(
            f"geometry round {s['round']}: {s['accepted']}/{s['pairs']} registrations, residual "
            f"{s['rms_px'] or float('nan'):.3f} px"
        )
    o = state.observations
    used = o["used"]
    X = landmark_points(state.lmaps)
    scores = score_solution(
        cameras=state.cameras,
        start_cameras=[m.camera for m in nominal],
        true_cameras=[m.camera for m in true_metas],
        landmarks=X,
        landmark_covariance=state.landmark_covariance,
        lmaps=state.lmaps,
        start_lmaps=lmaps0,
        obs_image=o["image"][used],
        obs_landmark=o["landmark"][used],
        obs_pixel=o["pixel"][used],
        truth=body,
        device=dev,
    )
    say(
        f"geometry: camera error {scores['camera_error_px']:.3f} px (nominal {scores['start_camera_error_px']:.3f} px)"
    )
    metas = [dataclasses.replace(m, camera=c) for m, c in zip(nominal, state.cameras, strict=True)]
    stack = ImageStack(list(zip(pixels, metas, strict=True)), device=dev)
    return stack, {"rounds": state.rounds, "scores": scores}


def _run_demo(out: Path, cfg: DemoSettings, *, device: str | None, progress: bool, log) -> dict:
    """The demo's work, written into the (temporary) folder ``out``."""
    from spcwarp.core.mesh import TriangleMesh
    from spcwarp.core.runtime import resolve_device
    from spcwarp.io.jsonfile import write_json
    from spcwarp.lmap.extract import ImageStack, extract
    from spcwarp.lmap.grid import create_lmap
    from spcwarp.lmap.mapping import MappingSettings, build_lmaps, smooth_mesh
    from spcwarp.lmap.slopes import predict_brightness
    from spcwarp.lmap.truth import score_lmap
    from spcwarp.render.raycast import RenderSettings, render_scene
    from spcwarp.scene.generate import Campaign, make_scene
    from spcwarp.viz.figures import comparison_figure, history_figure, lmap_figure

    dev = resolve_device(device)
    say = log or (lambda *_a, **_k: None)
    timings = {}

    t0 = time.perf_counter()
    _, spacing, side = cfg.layout()
    size = cfg.terrain_size()
    campaign = Campaign(
        n_images=cfg.images,
        image_size=(cfg.image_size + int((side - 1) * spacing / cfg.scale),) * 2,
        gsd_m=cfg.scale,
        focal_length=0.012,  # 1 mrad pixels: nominal errors of a few pixels, as the geometry step expects
    )
    scene = make_scene("terrain", seed=cfg.seed, size=size, campaign=campaign)
    say(f"scene: terrain {size:.0f} m, {scene.body.n_triangles} triangles, {len(scene.views)} views")
    rendered = render_scene(
        scene, settings=RenderSettings(samples=2, noise=cfg.noise), device=dev, progress=progress
    )
    # uploaded once: every call below that takes images gets this stack
    host = [(r.image, r.meta) for r in rendered]
    images = ImageStack(host, device=dev)
    del rendered
    timings["render_s"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    body = scene.body  # the truth: one TriangleMesh, so its BVHs are cached across renders and scores
    smooth = TriangleMesh(
        smooth_mesh(body.vertices, body.triangles, resolution=cfg.smooth_resolution), body.triangles
    )
    centres = map_centres(cfg.maps, spacing)
    lmaps0 = [
        create_lmap(smooth, c, scale=cfg.scale, half_size=cfg.half_size, name=f"map{k:02d}", device=dev)
        for k, c in enumerate(centres)
    ]
    timings["setup_s"] = time.perf_counter() - t1
    geometry = None
    if cfg.geometry_rounds > 0:
        t3 = time.perf_counter()
        images, geometry = _estimate_geometry(host, lmaps0, smooth, body, cfg, dev, say)
        timings["geometry_s"] = time.perf_counter() - t3
    t2 = time.perf_counter()
    lmaps, hists = build_lmaps(
        lmaps0, images, smooth, settings=MappingSettings(), device=dev, progress=progress
    )
    timings["build_s"] = time.perf_counter() - t2
    say(f"built {len(lmaps)} L-maps of {lmaps[0].size}x{lmaps[0].size} pixels in {timings['build_s']:.1f} s")

    results = []
    for k, (lm0, lm, hist) in enumerate(zip(lmaps0, lmaps, hists, strict=True)):
        sc = score_lmap(lm, body, device=dev)
        sc0 = score_lmap(lm0, body, device=dev)
        x1, x2 = lm.coordinates()
        d = sc.to_dict()
        entry = {
            "name": lm.name,
            "center_m": [float(v) for v in lm.center],
            "scale_m": lm.scale,
            **{key: d[key] for key in ("height_rms_gsd", "height_rms_m", "albedo_rms", "valid_fraction")},
            "initial_height_rms_gsd": sc0.height_rms_gsd,
            "iterations": len(hist.iterations),
            "converged": hist.converged,
            "images": len(hist.selected),
            "history": hist.to_dict(),
        }
        results.append(entry)
        say(
            f"  {lm.name}: height RMS {sc.height_rms_gsd:.3f} s ({sc.height_rms_m:.3f} m; start "
            f"{sc0.height_rms_gsd:.3f} s), albedo RMS {100 * sc.albedo_rms:.2f} %, valid "
            f"{100 * sc.valid_fraction:.1f} %, {len(hist.iterations)} iterations"
        )
        lmap_figure(
            out / f"lmap_{k:02d}.png",
            lm.heights,
            lm.albedo,
            scale=lm.scale,
            valid=lm.valid,
            height_error=np.nan_to_num(sc.height_error),
            truth_heights=sc.truth.heights + sc.plane[0] + sc.plane[1] * x1 + sc.plane[2] * x2,
            title=f"{lm.name}: height RMS {sc.height_rms_gsd:.3f} s, albedo RMS {100 * sc.albedo_rms:.1f} %",
        )
        ex = extract(lm, images, hist.selected, shape=smooth, device=dev)
        pred = predict_brightness(
            ex.sun, ex.view, np.moveaxis(lm.slopes, 0, -1), lm.albedo, hist.gain, hist.background,
            model=ex.models, device=dev,
        )  # fmt: skip
        comparison_figure(
            out / f"images_{k:02d}.png",
            ex.brightness,
            pred,
            valid=ex.valid > 0,
            labels=[images.metas[i].name for i in hist.selected],
            title=f"{lm.name}: extracted images (top) and the same views from the solved map (bottom)",
        )
    history_figure(
        out / "convergence.png", [r["history"] for r in results], labels=[r["name"] for r in results]
    )
    timings["total_s"] = time.perf_counter() - t0
    summary = {
        "format": DEMO_FORMAT,
        "version": 1,
        "settings": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
        "device": dev,
        "scene": {
            "kind": "terrain",
            "size_m": size,
            "triangles": int(body.n_triangles),
            "images": len(images),
        },
        "timings": timings,
        "geometry": geometry,
        "maps": results,
        "figures": sorted(p.name for p in out.glob("*.png")),
    }
    write_json(out / "demo.json", summary)
    return summary
