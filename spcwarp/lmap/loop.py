"""The device-resident outer L-map iteration (docs/method.md sections 2-5).

:class:`MapLoop` runs the outer SPC iteration of M maps of one size with all of their state on the
device ("allocate once, launch many"): a :class:`MapBatch` (heights, albedo, solved mask, sigma,
slopes, gain and background per image, constraint heights and weights, the height-field BVHs) and a
:class:`~spcwarp.lmap.extract.SampleStack` (brightness, sigma, valid, flags, view, Sun and
photometric model of every (map, image, pixel) sample) are allocated once per build and reused by
every iteration; the images, the camera views, h_c and w_c are uploaded once. One iteration is

1. extract: one launch writes the padded (M, Kmax, P) samples of the active maps at their current
   heights (footprint taps and both occlusion rays; :func:`~spcwarp.lmap.extract.extract_into`);
2. solve: nominal slopes from the heights, (first iteration) the gains fitted to them, then the
   alternation of the per-pixel slope/albedo solve, the albedo normalisation and the gain refit
   (:class:`~spcwarp.lmap.slopes.PhotometryWorkspace`), then the new per-pixel state;
3. predict: the one prediction kernel (:func:`~spcwarp.lmap.slopes.predict_brightness`) and the
   residual sums;
4. integrate: Eq. 5 by multigrid or Jacobi (:class:`~spcwarp.lmap.integrate.HeightIntegrator`);
5. refit: the new heights and their change statistics, the vertices of every height field in one
   launch, the BVH refits.

Per iteration the host reads back one (M, 9) float64 array of per-map scalars (the ``STAT_*``
columns of :mod:`spcwarp.kernels.lmap.loop`: height change RMS and maximum, residual sums, sample,
image and solved-pixel counts, the centre height and the integration's cycle count) and, per
convergence check of the integration, one int; it writes two (M, Kmax) tables (footprint taps and
noise scale, which follow the centre heights) and, when a map converges, the (M,) active mask. On
CUDA the launch sequence of an iteration is captured as a CUDA graph once (from the second
iteration on; with CUDA 12.4+ conditional nodes the multigrid loop is inside it, otherwise the
V-cycle is a graph of its own) and replayed; on CPU the same launches run directly.

The numbers are those of the host path (:class:`spcwarp.lmap.reference.HostLoopReference`) to
float32 rounding: the same kernels on the same data, with the host's float64 numpy steps (padding,
normalisation, gain fits, residuals, change statistics) done by float64 kernels.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import MeshBVH
from spcwarp.core.runtime import init
from spcwarp.kernels.lmap import loop as kloop
from spcwarp.lmap.extract import (
    ExtractionPlan,
    ExtractionSettings,
    ImageStack,
    SampleStack,
    extract_into,
    map_views,
)
from spcwarp.lmap.grid import MapSurfaceBatch
from spcwarp.lmap.integrate import HeightIntegrator
from spcwarp.lmap.slopes import PhotometryWorkspace, predict_brightness

if TYPE_CHECKING:
    from spcwarp.lmap.mapping import MappingSettings

STAGES = ("extract", "solve", "predict", "integrate", "refit", "host")
"""The stages of one iteration, as timed by :meth:`MapLoop.iterate` (``stage_times``)."""

NSTAT = kloop.NSTAT
"""Columns of the per-map scalars an iteration reads back."""


@dataclass
class MapBatch:
    """The state of M maps of one size N that stays on the device across the outer iterations.

    Attributes
    ----------
    lmaps : list of M LMap (the geometry; their arrays are the starting state)
    heights : float64 (M, N, N), metres along u3
    heights32 : float32 (M * N * N,), the same as float32 (extraction and the height-field BVHs read it)
    albedo : float64 (M, P); albedo32 : float32 (M, P)
    valid : uint8 (M, P), 1 where the last slope/albedo solve succeeded
    sigma : float64 (M, P), sigma_t: RMS of the two formal slope standard deviations (inf where unsolved)
    slopes : vec2d (M, P), (t1, t2) of the last solve (nominal where unsolved); slopes32 : its float32
    nominal, nominal32 : vec2d / vec2 (M, P), the finite-difference slopes of the current iteration
    gain, background : float64 (M, Kmax), Lambda_k and Phi_k of each map's image slots
    image_indices : int32 (M, Kmax), image of each slot (-1: padding)
    h_c, w_c : float64 (M, N, N), constraining heights (metres) and weights
    scale : float64 (M,), metres per pixel
    active : uint8 (M,), maps still iterating
    surfaces : MapSurfaceBatch, the height-field BVHs (their heights are ``heights32``)
    """

    lmaps: list[LMap]
    device: str
    heights: wp.array
    heights32: wp.array
    albedo: wp.array
    albedo32: wp.array
    valid: wp.array
    sigma: wp.array
    slopes: wp.array
    slopes32: wp.array
    nominal: wp.array
    nominal32: wp.array
    gain: wp.array
    background: wp.array
    image_indices: wp.array
    h_c: wp.array
    w_c: wp.array
    scale: wp.array
    active: wp.array
    surfaces: MapSurfaceBatch

    @classmethod
    def allocate(
        cls,
        lmaps: Sequence[LMap],
        plan: ExtractionPlan,
        h_c: Sequence[np.ndarray],
        w_c: Sequence[np.ndarray],
        backgrounds: Sequence[np.ndarray],
        *,
        device: str,
    ) -> MapBatch:
        """Upload the starting state of M maps of one size (the only host-to-device copy of it).

        Parameters
        ----------
        lmaps : M LMap of one size (starting heights and albedo)
        plan : their ExtractionPlan (image slots)
        h_c, w_c : per map (N, N) float64 constraining heights (metres) and weights
        backgrounds : per map (K_m,) float64, prior Phi_k
        device : str

        Returns
        -------
        MapBatch
        """
        lmaps = list(lmaps)
        m, n = len(lmaps), lmaps[0].size
        p = n * n
        dev = str(device)
        heights = np.stack([lm.heights for lm in lmaps])
        albedo = np.stack([lm.albedo.ravel() for lm in lmaps])
        bg = np.zeros((m, plan.kmax))
        for i, b in enumerate(backgrounds):
            bg[i, : len(b)] = b
        heights32 = wp.array(heights.astype(np.float32).ravel(), dtype=wp.float32, device=dev)

        def f64(x: np.ndarray) -> wp.array:
            return wp.array(np.ascontiguousarray(x, np.float64), dtype=wp.float64, device=dev)

        return cls(
            lmaps=lmaps,
            device=dev,
            heights=f64(heights),
            heights32=heights32,
            albedo=f64(albedo),
            albedo32=wp.array(albedo.astype(np.float32), dtype=wp.float32, device=dev),
            valid=wp.zeros((m, p), dtype=wp.uint8, device=dev),
            sigma=wp.full((m, p), np.inf, dtype=wp.float64, device=dev),
            slopes=wp.zeros((m, p), dtype=wp.vec2d, device=dev),
            slopes32=wp.zeros((m, p), dtype=wp.vec2, device=dev),
            nominal=wp.zeros((m, p), dtype=wp.vec2d, device=dev),
            nominal32=wp.zeros((m, p), dtype=wp.vec2, device=dev),
            gain=wp.ones((m, plan.kmax), dtype=wp.float64, device=dev),
            background=f64(bg),
            image_indices=plan.d_image,
            h_c=f64(np.stack(h_c)),
            w_c=f64(np.stack(w_c)),
            scale=f64(np.array([lm.scale for lm in lmaps])),
            active=wp.ones(m, dtype=wp.uint8, device=dev),
            surfaces=MapSurfaceBatch(lmaps, heights32, device=dev),
        )

    def to_numpy(self) -> dict[str, np.ndarray]:
        """Host copies of the per-pixel and per-image state (one read of each array; for the end of a
        build, tests and figures, never inside the loop).

        Returns
        -------
        dict: ``heights`` (M, N, N) float64, ``albedo`` (M, N, N) float64, ``valid`` (M, N, N) bool,
        ``sigma_t`` (M, N, N) float64, ``slopes`` (M, 2, N, N) float64, ``gain``, ``background``
        (M, Kmax) float64
        """
        m, n = len(self.lmaps), self.lmaps[0].size

        def host(a: wp.array) -> np.ndarray:
            return np.array(a.numpy(), copy=True)  # on CPU .numpy() aliases the live array

        return {
            "heights": host(self.heights).reshape(m, n, n),
            "albedo": host(self.albedo).reshape(m, n, n),
            "valid": host(self.valid).reshape(m, n, n).astype(bool),
            "sigma_t": host(self.sigma).reshape(m, n, n),
            "slopes": np.ascontiguousarray(np.moveaxis(host(self.slopes).reshape(m, n, n, 2), -1, 1)),
            "gain": host(self.gain),
            "background": host(self.background),
        }


class MapLoop:
    """The outer iteration of M maps of one size with all state on the device.

    Parameters
    ----------
    lmaps : M LMap of one size (starting heights and albedo)
    stack : ImageStack on ``device``
    shape : MeshBVH of the global shape on ``device`` (occluder outside the footprints), or None
    indices : per map, the selected image indices (K_m >= 1)
    h_c, w_c : per map (N, N) float64 constraining heights (metres, 0 where none) and weights
    backgrounds : per map (K_m,) float64, the prior Phi_k of its images
    settings : MappingSettings
    device : str
    use_graphs : bool or None, capture CUDA graphs (default ``settings.cuda_graphs``; CPU: never)

    Attributes
    ----------
    batch : MapBatch; samples : SampleStack; plan : ExtractionPlan
    workspace : PhotometryWorkspace; integrator : HeightIntegrator
    stats : wp.array float64 (M, NSTAT), the per-map scalars of the last iteration

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (extraction), Eq. 2-4 (the photometric solve) and Eq. 5 (the heights).

    Examples
    --------
    One iteration of one map, with a weak constraint to zero heights:

    >>> import numpy as np
    >>> from spcwarp.scene import Campaign, make_scene
    >>> from spcwarp.render import render_scene
    >>> from spcwarp.lmap.grid import create_lmap
    >>> from spcwarp.lmap.extract import ImageStack
    >>> from spcwarp.lmap.mapping import MappingSettings
    >>> from spcwarp.lmap.loop import MapLoop
    >>> scene = make_scene("terrain", seed=0, size=40, resolution=1.0, campaign=Campaign(n_images=4, image_size=(48, 48), gsd_m=1.0))
    >>> stack = ImageStack([(r.image, r.meta) for r in render_scene(scene, device="cpu", progress=False)], device="cpu")
    >>> lmap = create_lmap(scene.body, [0, 0, 0], scale=1.0, half_size=6, device="cpu")
    >>> zeros, weights = np.zeros((13, 13)), np.full((13, 13), 1e-3)
    >>> loop = MapLoop([lmap], stack, None, [[0, 1, 2, 3]], [zeros], [weights], [np.zeros(4)], MappingSettings(), device="cpu")
    >>> record = loop.iterate()
    >>> loop.iterations, record["height_change_rms_gsd"].shape, loop.active.tolist()
    (1, (1,), [True])
    >>> sorted(loop.final()[0])
    ['albedo', 'background', 'gain', 'heights', 'ok', 'sigma_t', 'slopes']
    """

    def __init__(
        self,
        lmaps: Sequence[LMap],
        stack: ImageStack,
        shape: MeshBVH | None,
        indices: Sequence[Sequence[int]],
        h_c: Sequence[np.ndarray],
        w_c: Sequence[np.ndarray],
        backgrounds: Sequence[np.ndarray],
        settings: MappingSettings,
        *,
        device: str,
        use_graphs: bool | None = None,
    ) -> None:
        init()
        self.lmaps = list(lmaps)
        if not self.lmaps or any(lm.size != self.lmaps[0].size for lm in self.lmaps):
            raise SpcwarpError("MapLoop: needs one or more maps of one size")
        self.cfg = settings
        self.device = dev = str(wp.get_device(device))
        self.m = len(self.lmaps)
        self.n = self.lmaps[0].size
        self.q = self.lmaps[0].half_size
        self.p = self.n * self.n
        self.shape = shape
        self.stack = stack
        self.ext_cfg = settings.extraction if settings.extraction is not None else ExtractionSettings()
        self.plan = ExtractionPlan(self.lmaps, stack, indices, self.ext_cfg, device=dev)
        self.kmax = self.plan.kmax
        self.batch = MapBatch.allocate(self.lmaps, self.plan, h_c, w_c, backgrounds, device=dev)
        self.samples = SampleStack(self.m, self.kmax, self.p, device=dev)
        self.samples.set_images(self.plan)
        origin = shape.origin if shape is not None else np.zeros(3)
        self.maps = map_views(self.lmaps, [s.id for s in self.batch.surfaces.surfaces], origin, device=dev)
        self.workspace = PhotometryWorkspace(self.m, self.kmax, self.p, device=dev)
        self.workspace.all_pixels()
        self.gain_w = wp.zeros((self.m, self.kmax), dtype=wp.float64, device=dev)
        self.background_w = wp.zeros((self.m, self.kmax), dtype=wp.float64, device=dev)
        self.predicted = wp.zeros((self.m, self.kmax, self.p), dtype=wp.float32, device=dev)
        self.image_used = wp.zeros((self.m, self.kmax), dtype=wp.int32, device=dev)
        self.stats = wp.zeros((self.m, NSTAT), dtype=wp.float64, device=dev)
        is_cuda = wp.get_device(dev).is_cuda
        # the one per-iteration read lands in a pinned host buffer allocated here (CUDA)
        self._stats_host = (
            wp.zeros((self.m, NSTAT), dtype=wp.float64, device="cpu", pinned=True) if is_cuda else None
        )
        graphs = settings.cuda_graphs if use_graphs is None else bool(use_graphs)
        self.use_graphs = graphs and is_cuda
        self.integrator = HeightIntegrator(
            self.m, self.n, self.n, method=settings.integration, max_checks=1, device=dev,
            use_graphs=self.use_graphs,
        )  # fmt: skip
        self.integrator.set_weights(self.batch.w_c)
        self._centre = np.array([lm.heights[self.q, self.q] for lm in self.lmaps], np.float64)
        self._active = np.ones(self.m, bool)
        self._graphs: list[Any] | None = None
        self._whole = False
        self.iterations = 0

    # -- control ---------------------------------------------------------------------------------------
    @property
    def active(self) -> np.ndarray:
        """(M,) bool, the maps still iterating (a host copy of the device mask)."""
        return self._active.copy()

    def set_active(self, mask: np.ndarray) -> None:
        """Freeze the maps with ``mask[m] == False`` (their state is no longer written); M bytes up."""
        mask = np.asarray(mask, bool).reshape(self.m)
        if not np.array_equal(mask, self._active):
            self._active = mask.copy()
            self.batch.active.assign(mask.astype(np.uint8))

    # -- the stages ------------------------------------------------------------------------------------
    def _extract(self) -> None:
        self.stats.zero_()
        self.image_used.zero_()
        extract_into(
            self.samples, self.plan, self.stack, self.batch.heights32, self.maps, self.shape, self.ext_cfg,
            active=self.batch.active, sigma_floor=float(self.cfg.sigma_floor),
        )  # fmt: skip

    def _solve(self, first: bool) -> None:
        b, ws, cfg, dev = self.batch, self.workspace, self.cfg, self.device
        act = b.active
        wp.launch(
            kloop.nominal_slopes_kernel,
            dim=(self.m, self.n, self.n),
            inputs=[b.heights, b.scale, act, b.nominal, b.nominal32],
            device=dev,
        )
        wp.launch(
            kloop.copy_images_kernel,
            dim=(self.m, self.kmax),
            inputs=[act, b.gain, b.background, self.gain_w, self.background_w],
            device=dev,
        )
        samples = self.samples.arrays()
        models = self.samples.models
        if first:
            # Lambda_k of the first iteration: fitted to the nominal slopes and albedo, Phi_k at its prior
            ws.gain_background(
                samples, models, b.nominal32, b.albedo32, ws.all_pixels(), self.gain_w, self.background_w,
                fit_background=False,
            )  # fmt: skip
        ws.solve(
            samples, models, b.nominal32, b.albedo32, self.gain_w, self.background_w,
            rounds=cfg.gain_rounds, iterations=cfg.solve_iterations, min_valid=3, cond_limit=1e-5, xtol=1e-6,
            tilt="nominal", fit_background=cfg.fit_background, active=act,
        )  # fmt: skip
        wp.launch(
            kloop.finish_solve_kernel,
            dim=(self.m, self.p),
            inputs=[
                act, ws.flags, ws.slopes, ws.albedo, ws.covariance, b.nominal, b.albedo, b.albedo32, b.valid,
                b.slopes, b.slopes32, b.sigma, self.stats,
            ],
            device=dev,
        )  # fmt: skip
        if cfg.fill_unsolved > 0:
            wp.launch(
                kloop.fill_unsolved_slopes_kernel,
                dim=(self.m, self.p),
                inputs=[act, b.valid, self.n, int(cfg.fill_unsolved), b.slopes, b.slopes32],
                device=dev,
            )

    def _predict(self) -> None:
        b, ws, dev = self.batch, self.workspace, self.device
        ws.cast_gain(self.gain_w, self.background_w)
        predict_brightness(
            self.samples.sun, self.samples.view, b.slopes32, b.albedo32, ws.gain32, ws.background32,
            model=self.samples.models, out=self.predicted,
        )  # fmt: skip
        s = self.samples
        wp.launch(
            kloop.residual_kernel,
            dim=(self.m, self.p),
            inputs=[b.active, s.brightness, s.sigma, s.valid, self.predicted, self.image_used, self.stats],
            device=dev,
        )
        wp.launch(
            kloop.image_count_kernel, dim=self.m, inputs=[b.active, self.image_used, self.stats], device=dev
        )

    def _integrate(self) -> None:
        b, cfg = self.batch, self.cfg
        self.integrator.solve(
            b.slopes32, b.scale, b.h_c, h0=b.heights, tol=cfg.integration_tolerance,
            max_sweeps=cfg.integration_max_sweeps, active=b.active,
        )  # fmt: skip

    def _commit(self) -> None:
        b, dev = self.batch, self.device
        wp.launch(
            kloop.commit_heights_kernel,
            dim=(self.m, self.n, self.n),
            inputs=[b.active, self.integrator.heights, b.scale, b.heights, b.heights32, self.stats],
            device=dev,
        )
        wp.launch(
            kloop.copy_images_kernel,
            dim=(self.m, self.kmax),
            inputs=[b.active, self.gain_w, self.background_w, b.gain, b.background],
            device=dev,
        )
        wp.launch(
            kloop.record_count_kernel,
            dim=self.m,
            inputs=[b.active, self.integrator.counts, self.stats],
            device=dev,
        )
        b.surfaces.fill(b.active)

    def _launch(self, first: bool) -> None:
        self._extract()
        self._solve(first)
        self._predict()
        self._integrate()
        self._commit()

    def _capture(self) -> None:
        """Capture the launches of one (non-first) iteration: whole (the multigrid loop a conditional
        node), or two graphs around the integration (Jacobi, or no conditional nodes: CUDA < 12.4)."""
        dev = wp.get_device(self.device)
        cond = dev.is_cpu or wp.is_conditional_graph_supported()
        self._whole = self.cfg.integration == "multigrid" and cond
        # every module was loaded by the first iteration: nothing to load (or compile) during capture
        opts = {"device": self.device, "force_module_load": False}
        if self._whole:
            with wp.ScopedCapture(**opts) as cap:
                self._launch(False)
            self._graphs = [cap.graph]
        else:
            with wp.ScopedCapture(**opts) as cap1:
                self._extract()
                self._solve(False)
                self._predict()
            with wp.ScopedCapture(**opts) as cap2:
                self._commit()
            self._graphs = [cap1.graph, cap2.graph]

    def _replay(self) -> None:
        if self._graphs is None:
            try:
                self._capture()
            except Exception as exc:  # capture unavailable here: launch directly from now on
                import warnings

                warnings.warn(f"CUDA graph capture failed ({exc}); launching directly", stacklevel=3)
                self.use_graphs = False
                self._graphs = None
                self._launch(False)
                return
        assert self._graphs is not None
        if self._whole:
            wp.capture_launch(self._graphs[0])
        else:
            wp.capture_launch(self._graphs[0])
            self._integrate()
            wp.capture_launch(self._graphs[1])

    # -- one iteration ---------------------------------------------------------------------------------
    def iterate(self, stage_times: dict[str, float] | None = None) -> dict[str, np.ndarray]:
        """One outer iteration of the active maps on the device; reads back only per-map scalars.

        Parameters
        ----------
        stage_times : dict, optional
            When given, the stages run one by one, each followed by ``wp.synchronize_device``, without
            graphs, and their wall times (seconds) are added under the names of :data:`STAGES`.

        Returns
        -------
        dict of (M,) numpy arrays (the values of inactive maps are meaningless):
        ``images`` (int, images with a valid sample), ``residual_rms`` (RMS of (E - I) / sigma),
        ``residual_rms_dn`` (RMS of E - I, DN), ``height_change_rms_gsd``, ``height_change_max_gsd``
        (map pixels), ``integration_sweeps`` (V-cycles or sweeps), ``solved_fraction``
        """
        first = self.iterations == 0
        self.iterations += 1
        t_host = time.perf_counter()
        self.plan.update_footprints(self._centre)
        if stage_times is not None:
            wp.synchronize_device(self.device)
            host = time.perf_counter() - t_host
            for name, fn in (
                ("extract", self._extract),
                ("solve", lambda: self._solve(first)),
                ("predict", self._predict),
                ("integrate", self._integrate),
                ("refit", lambda: (self._commit(), self.batch.surfaces.refit_meshes(self._active))),
            ):
                t0 = time.perf_counter()
                fn()
                wp.synchronize_device(self.device)
                stage_times[name] = stage_times.get(name, 0.0) + time.perf_counter() - t0
            t_host = time.perf_counter()
        else:
            host = 0.0
            if self.use_graphs and not first:
                self._replay()
            else:
                self._launch(first)
            self.batch.surfaces.refit_meshes(self._active)
        out = self._records(self._read_stats())
        if stage_times is not None:
            stage_times["host"] = stage_times.get("host", 0.0) + host + time.perf_counter() - t_host
        return out

    def _read_stats(self) -> np.ndarray:
        """The (M, NSTAT) per-map scalars of the iteration: the one device-to-host copy (a copy)."""
        if self._stats_host is None:
            return np.array(self.stats.numpy(), copy=True)
        wp.copy(self._stats_host, self.stats)
        wp.synchronize_device(self.device)
        return np.array(self._stats_host.numpy(), copy=True)

    def _records(self, st: np.ndarray) -> dict[str, np.ndarray]:
        act = self._active
        self._centre = np.where(act, st[:, kloop.STAT_CENTRE], self._centre)
        cnt = np.maximum(st[:, kloop.STAT_SAMPLES], 1.0)
        return {
            "images": st[:, kloop.STAT_IMAGES].astype(np.int64),
            "residual_rms": np.sqrt(st[:, kloop.STAT_RES2] / cnt),
            "residual_rms_dn": np.sqrt(st[:, kloop.STAT_RES2_DN] / cnt),
            "height_change_rms_gsd": np.sqrt(st[:, kloop.STAT_DH2] / self.p),
            "height_change_max_gsd": st[:, kloop.STAT_DH_MAX],
            "integration_sweeps": st[:, kloop.STAT_COUNT].astype(np.int64),
            "solved_fraction": st[:, kloop.STAT_SOLVED] / self.p,
        }

    def final(self) -> list[dict[str, np.ndarray]]:
        """The final state of every map as host arrays (read once, after the last iteration).

        Returns
        -------
        list of M dicts: ``heights``, ``albedo``, ``sigma_t`` (N, N) float64, ``ok`` (N, N) bool,
        ``slopes`` (2, N, N) float64, ``gain``, ``background`` (K_m,) float64
        """
        a = self.batch.to_numpy()
        out = []
        for i in range(self.m):
            k = int(self.plan.n_images[i])
            out.append(
                {
                    "heights": a["heights"][i],
                    "albedo": a["albedo"][i],
                    "ok": a["valid"][i],
                    "sigma_t": a["sigma_t"][i],
                    "slopes": a["slopes"][i],
                    "gain": a["gain"][i, :k].copy(),
                    "background": a["background"][i, :k].copy(),
                }
            )
        return out
