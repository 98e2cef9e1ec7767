"""Height integration of L-map slopes (docs/method.md section 5, Eq. 5): red-black Jacobi, multigrid, direct.

Eq. 5 relaxes every map pixel towards

    h(x) = [ sum_k ( h(x + d_k) - d_k . (t(x) + t(x + d_k)) / 2 ) + w_c h_c(x) ] / (w_c + n)

where the sum runs over the n <= 4 neighbours x + d_k that exist (n = 3 on an edge, 2 at a corner),
d_k are the neighbour offsets in metres (scale s), t = (t1, t2) = (dh/dx1, dh/dx2) the slopes and
h_c, w_c the constraining heights and their weight (w_c = 0 where there is no constraint). Its fixed
point is the solution of the sparse symmetric linear system A h = b with

    A_pp = w_c(p) + n_p,   A_pq = -1 for each existing neighbour q,
    b_p  = sum_q -d_pq . (t_p + t_q) / 2 + w_c(p) h_c(p),

which :func:`spcwarp.lmap.reference.assemble_system` builds (scipy) and :func:`spcwarp.lmap.reference.solve_direct` solves (``spsolve``). Two
iterative Warp solvers reach the same answer:

- ``"jacobi"``: red-black relaxation of Eq. 5 (all pixels with i + j even, then all odd) -- the
  reference solver; it needs O(N^2) sweeps.
- ``"multigrid"``: V-cycles with the same red-black smoother, cell-centred coarsening
  N -> ceil(N/2) (any N, odd or even, e.g. SPC's 99), mean-of-children restriction of the residual,
  bilinear prolongation of the correction between cell centres, and coarse operators
  rediscretised as finite volumes (edge coefficient = face length / centre distance, so partial
  cells of odd sizes are exact; w_c and the residual summed over the children, which keeps the
  coarse problems consistent in the singular case), down to a grid of at most ``coarsest`` pixels
  a side (default 1: the coarsest problem, the map mean, is then solved exactly where w_c > 0),
  relaxed there by ``coarse_sweeps`` sweeps.

Singular case: where w_c = 0 over a whole map, A is singular up to a constant (b always sums to
zero, so the system is consistent); the solvers then return the solution whose mean equals the
mean of ``h0`` (0 when ``h0`` is not given).

Precision: heights, right-hand sides and residual norms are float64 on the device (slopes arrive as
float32). The Neumann operator has condition number ~N^2 (~1e4 at N = 99), which can amplify
float32 rounding (6e-8) of the heights towards the 1e-5 agreement asked of the solvers; float64
keeps multigrid within ~1e-7 of the height range of the direct solve (measured at N = 99, 199). Convergence is measured by the relative residual ||b - A h|| / ||b|| per map (RMS over the
map, float64), or relative to the initial residual where b = 0.

Array convention (all L-map code): map pixel (i, j), i, j in -Q..Q, is element ``[j + Q, i + Q]``;
slopes ``[..., 0]`` = t1 = dh/dx1 (along columns), ``[..., 1]`` = t2 = dh/dx2 (along rows); heights
in metres along u3. A leading axis ``(M, N, N)`` holds many maps, solved by the same launches.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.runtime import init
from spcwarp.kernels.lmap import integrate as kint

METHODS = ("jacobi", "multigrid")
"""Iterative solvers of :func:`integrate_heights`."""


@dataclass(frozen=True)
class IntegrationResult:
    """Result of :func:`integrate_heights`.

    heights : (N, N) or (M, N, N) float64, metres along u3 (numpy, or a float64 ``wp.array`` on the
        slopes' device when the slopes were a ``wp.array``); same leading shape as the slopes
    sweeps : int, red-black sweeps (one red plus one black half-sweep) done on the map grid
    cycles : int, multigrid V-cycles (0 for ``"jacobi"``)
    residual_history : (n_checks, M) float64, relative residual ||b - A h|| / ||b|| of every map at
        every convergence check (first row: the initial guess)
    converged : (M,) bool, relative residual <= tol at the end
    """

    heights: np.ndarray | wp.array
    sweeps: int
    cycles: int
    residual_history: np.ndarray
    converged: np.ndarray


# --------------------------------------------------------------------------------------------------
# input handling


def _maps_shape(slopes) -> tuple[int, int, int, bool]:
    """(M, rows, cols, had_map_axis) of a slopes array (numpy (.., N, N, 2) or wp vec2 (.., N, N))."""
    if isinstance(slopes, wp.array):
        if slopes.dtype != wp.vec2:
            raise SpcwarpError(f"slopes: wp.array must have dtype wp.vec2, got {slopes.dtype}")
        shape = slopes.shape
    else:
        a = np.asarray(slopes)
        if a.ndim not in (3, 4) or a.shape[-1] != 2:
            raise SpcwarpError(f"slopes: expected shape (N, N, 2) or (M, N, N, 2), got {a.shape}")
        shape = a.shape[:-1]
    if len(shape) == 2:
        return 1, shape[0], shape[1], False
    if len(shape) == 3:
        return shape[0], shape[1], shape[2], True
    raise SpcwarpError(f"slopes: expected 2 or 3 map dimensions, got shape {shape}")


def _slopes_to_wp(slopes, m: int, nr: int, nc: int, device: str) -> wp.array:
    if isinstance(slopes, wp.array):
        return slopes.reshape((m, nr, nc))
    a = np.asarray(slopes, dtype=np.float32).reshape(m, nr, nc, 2)
    if not np.all(np.isfinite(a)):
        raise SpcwarpError(f"slopes: {int(np.sum(~np.isfinite(a)))} non-finite values")
    return wp.array(np.ascontiguousarray(a), dtype=wp.vec2, device=device)


def _field_to_wp(x, name: str, m: int, nr: int, nc: int, device: str, default: float = 0.0) -> wp.array:
    """A per-pixel float64 field (scalar, (N, N), (M, N, N), numpy or float64 wp.array) as (M, N, N)."""
    if x is None:
        x = default
    if isinstance(x, wp.array):
        if x.dtype != wp.float64:
            raise SpcwarpError(f"{name}: wp.array must be float64, got {x.dtype}")
        if x.size != m * nr * nc:
            raise SpcwarpError(f"{name}: wp.array of shape {x.shape} does not match maps ({m}, {nr}, {nc})")
        if str(x.device) != device:
            raise SpcwarpError(f"{name}: on {x.device}, expected {device}")
        return x.reshape((m, nr, nc))
    a = np.asarray(x, dtype=np.float64)
    try:
        a = np.broadcast_to(a, (m, nr, nc))
    except ValueError:
        raise SpcwarpError(f"{name}: shape {a.shape} does not broadcast to maps ({m}, {nr}, {nc})") from None
    if not np.all(np.isfinite(a)):
        raise SpcwarpError(f"{name}: {int(np.sum(~np.isfinite(a)))} non-finite values")
    return wp.array(np.ascontiguousarray(a), dtype=wp.float64, device=device)


def _scale_to_wp(scale, m: int, device: str) -> wp.array:
    s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (m,))
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise SpcwarpError(f"scale: must be positive and finite (m/pixel), got {scale!r}")
    return wp.array(np.ascontiguousarray(s), dtype=wp.float64, device=device)


def _map_sums(x: wp.array) -> np.ndarray:
    sums = wp.zeros(x.shape[0], dtype=wp.float64, device=x.device)
    wp.launch(kint.map_sum_kernel, dim=x.shape, inputs=[x, sums], device=x.device)
    return sums.numpy()


# --------------------------------------------------------------------------------------------------
# levels


class _Axis:
    """Cell widths and centres along one axis of a level, in map pixels (float64, host and device)."""

    def __init__(self, widths: np.ndarray, centres: np.ndarray, device: str):
        self.widths = widths
        self.centres = centres
        dist = np.diff(centres)
        self.d_widths = wp.array(widths, dtype=wp.float64, device=device)
        self.d_centres = wp.array(centres, dtype=wp.float64, device=device)
        # inverse centre distances of the n - 1 edges (one dummy entry when n == 1)
        self.d_inv_dist = wp.array(1.0 / dist if dist.size else np.ones(1), dtype=wp.float64, device=device)

    @staticmethod
    def fine(n: int, device: str) -> _Axis:
        return _Axis(np.ones(n), np.arange(n, dtype=np.float64), device)

    def coarsen(self, device: str) -> _Axis:
        n = self.widths.size
        nc = (n + 1) // 2
        w = np.zeros(nc)
        wx = np.zeros(nc)
        np.add.at(w, np.arange(n) // 2, self.widths)
        np.add.at(wx, np.arange(n) // 2, self.widths * self.centres)
        return _Axis(w, wx / w, device)


class _Level:
    """Arrays of one grid level: solution/correction h, rhs b, weight w, residual scratch, geometry."""

    def __init__(self, m: int, ax: _Axis, ay: _Axis, device: str, w: wp.array | None = None):
        self.shape = (m, ay.widths.size, ax.widths.size)
        self.ax, self.ay = ax, ay
        self.h = wp.zeros(self.shape, dtype=wp.float64, device=device)
        self.b = wp.zeros(self.shape, dtype=wp.float64, device=device)
        self.w = w if w is not None else wp.zeros(self.shape, dtype=wp.float64, device=device)
        self.res = wp.zeros(self.shape, dtype=wp.float64, device=device)
        self.norms = wp.zeros((m, 2), dtype=wp.float64, device=device)
        self.device = device

    def _geometry(self) -> list:
        return [self.ax.d_widths, self.ax.d_inv_dist, self.ay.d_widths, self.ay.d_inv_dist]

    def sweep(self, n: int = 1, order: tuple[int, int] = (0, 1)) -> None:
        m, nr, nc = self.shape
        dim = (m, nr, (nc + 1) // 2)
        geo = self._geometry()
        for _ in range(n):
            for color in order:
                wp.launch(
                    kint.rb_sweep_kernel,
                    dim=dim,
                    inputs=[self.h, self.b, self.w, *geo, color],
                    device=self.device,
                )

    def residual(self, norms: bool = True) -> None:
        """``res = b - A h``; with ``norms`` also ``self.norms`` = per map (||res||^2, ||b||^2)."""
        wp.launch(
            kint.residual_kernel,
            dim=self.shape,
            inputs=[self.h, self.b, self.w, *self._geometry(), self.res],
            device=self.device,
        )
        if norms:
            self.norms.zero_()
            wp.launch(
                kint.norms_kernel,
                dim=self.shape[:2],
                inputs=[self.res, self.b, self.norms],
                device=self.device,
            )


def _build_levels(fine: _Level, coarsest: int) -> list[_Level]:
    levels = [fine]
    m = fine.shape[0]
    while max(levels[-1].shape[1], levels[-1].shape[2]) > coarsest:
        prev = levels[-1]
        lev = _Level(m, prev.ax.coarsen(fine.device), prev.ay.coarsen(fine.device), fine.device)
        wp.launch(kint.restrict_kernel, dim=lev.shape, inputs=[prev.w, lev.w], device=fine.device)
        levels.append(lev)
    return levels


def _vcycle(levels: list[_Level], li: int, pre: int, post: int, coarse_sweeps: int) -> None:
    lev = levels[li]
    if li == len(levels) - 1:
        lev.sweep(coarse_sweeps)
        return
    lev.sweep(pre, (0, 1))
    lev.residual(norms=False)  # the V-cycle restricts the residual; only the check needs its norm
    nxt = levels[li + 1]
    wp.launch(kint.restrict_kernel, dim=nxt.shape, inputs=[lev.res, nxt.b], device=lev.device)
    nxt.h.zero_()
    _vcycle(levels, li + 1, pre, post, coarse_sweeps)
    wp.launch(
        kint.prolong_add_kernel,
        dim=lev.shape,
        inputs=[nxt.h, lev.h, lev.ax.d_centres, nxt.ax.d_centres, lev.ay.d_centres, nxt.ay.d_centres],
        device=lev.device,
    )
    lev.sweep(post, (1, 0))


# --------------------------------------------------------------------------------------------------
# the device solver


def _capturing(device: str) -> bool:
    d = wp.get_device(device)
    return bool(d.is_cuda and d.is_capturing)


class HeightIntegrator:
    """Eq. 5 for M maps of one size on a device: every level allocated once, solved many times.

    The outer L-map iteration keeps one per map batch ("allocate once, launch many"); every array
    (heights, right-hand sides, residuals, the multigrid levels, the convergence state) stays on the
    device, and a convergence check reads back one int (:func:`warp.capture_while` on ``cond``). On
    CUDA, one V-cycle with its residual and convergence test is captured as a CUDA graph the first
    time it runs (``use_graphs``) and replayed for every later cycle; inside an enclosing capture the
    whole loop becomes a conditional graph node (CUDA 12.4+). On CPU the same launches run directly.

    Parameters
    ----------
    m, rows, cols : int, maps and their size
    method : ``"multigrid"`` or ``"jacobi"``
    coarsest, pre_sweeps, post_sweeps, coarse_sweeps : see :func:`integrate_heights`
    max_checks : int, rows of :attr:`history` (convergence checks recorded)
    device : str
    use_graphs : bool, capture the V-cycle as a CUDA graph (CUDA only; ignored on CPU)

    Attributes
    ----------
    heights : wp.array float64 (M, rows, cols), metres: the solution of the last :meth:`solve`
    counts : wp.array int32 (2,): V-cycles (multigrid) or sweeps (jacobi) done, and convergence checks
    history : wp.array float64 (max_checks, M), relative residuals per check (row 0: the initial guess)

    References
    ----------
    Gaskell et al. (2008), Eq. 5.

    Examples
    --------
    >>> import numpy as np
    >>> import warp as wp
    >>> from spcwarp.lmap.integrate import HeightIntegrator
    >>> slopes = np.ascontiguousarray(np.broadcast_to([0.1, -0.2], (1, 7, 7, 2)))
    >>> integ = HeightIntegrator(1, 7, 7, device="cpu")
    >>> integ.set_weights(wp.zeros((1, 7, 7), dtype=wp.float64, device="cpu"))  # no constraint
    >>> integ.solve(
    ...     wp.array(slopes, dtype=wp.vec2, device="cpu"), wp.array([2.0], dtype=wp.float64, device="cpu"),
    ...     wp.zeros((1, 7, 7), dtype=wp.float64, device="cpu"),
    ... )
    >>> h = integ.heights.numpy()[0]
    >>> round(float(h[3, 4] - h[3, 3]), 4), round(float(h[4, 3] - h[3, 3]), 4)  # s t1, s t2
    (0.2, -0.4)
    """

    def __init__(
        self,
        m: int,
        rows: int,
        cols: int,
        *,
        method: str = "multigrid",
        coarsest: int = 1,
        pre_sweeps: int = 2,
        post_sweeps: int = 2,
        coarse_sweeps: int = 4,
        max_checks: int = 64,
        device: str | None = None,
        use_graphs: bool = True,
    ) -> None:
        init()
        if method not in METHODS:
            raise SpcwarpError(f"method: unknown {method!r}; known: {', '.join(METHODS)}")
        self.device = str(wp.get_device(device))
        self.m, self.rows, self.cols = int(m), int(rows), int(cols)
        self.method = method
        self.pre, self.post, self.coarse_sweeps = int(pre_sweeps), int(post_sweeps), int(coarse_sweeps)
        dev = self.device
        self.fine = _Level(self.m, _Axis.fine(self.cols, dev), _Axis.fine(self.rows, dev), dev)
        self.levels = (
            _build_levels(self.fine, max(1, int(coarsest))) if method == "multigrid" else [self.fine]
        )
        self.heights = self.fine.h
        self.denom = wp.zeros(self.m, dtype=wp.float64, device=dev)
        self.counts = wp.zeros(2, dtype=wp.int32, device=dev)
        self.cond = wp.zeros(1, dtype=wp.int32, device=dev)
        self.history = wp.zeros((max(1, int(max_checks)), self.m), dtype=wp.float64, device=dev)
        self.all_maps = wp.ones(self.m, dtype=wp.uint8, device=dev)
        self.singular = wp.zeros(self.m, dtype=wp.uint8, device=dev)
        self.any_singular = False
        self._sums = wp.zeros(self.m, dtype=wp.float64, device=dev)
        self._target = wp.zeros(self.m, dtype=wp.float64, device=dev)
        self.use_graphs = bool(use_graphs) and wp.get_device(dev).is_cuda
        self._graphs: dict[tuple, Any] = {}
        self._sweeps_done = 0

    # -- set-up ------------------------------------------------------------------------------------
    def set_weights(self, w: wp.array) -> None:
        """Take the constraint weights w_c (float64 (M, rows, cols), >= 0) and restrict them to the
        coarse levels; maps with w_c = 0 everywhere are singular (their mean is kept from h0). Reads
        back M sums once."""
        wp.copy(self.fine.w, w.reshape(self.fine.shape))
        for prev, lev in zip(self.levels[:-1], self.levels[1:], strict=True):
            wp.launch(kint.restrict_kernel, dim=lev.shape, inputs=[prev.w, lev.w], device=self.device)
        sums = _map_sums(self.fine.w)
        sing = sums <= 0.0
        self.any_singular = bool(np.any(sing))
        self.singular.assign(sing.astype(np.uint8))

    # -- one solve -----------------------------------------------------------------------------------
    def _check(self, active: wp.array, tol: float, first: bool, increment: int, limit: int) -> None:
        self.fine.residual()
        wp.launch(
            kint.convergence_kernel,
            dim=1,
            inputs=[
                self.fine.norms, active, wp.float64(tol), int(first), int(increment), int(limit), self.denom,
                self.counts, self.history, self.cond,
            ],
            device=self.device,
        )  # fmt: skip

    def _cycle(self, active: wp.array, tol: float, limit: int) -> None:
        _vcycle(self.levels, 0, self.pre, self.post, self.coarse_sweeps)
        self._check(active, tol, False, 1, limit)

    def _cycle_graph(self, active: wp.array, tol: float, limit: int) -> Any:
        """The captured graph of one V-cycle and its check (captured once per (mask, tol, limit));
        None when capture fails here (then the cycles are launched directly from now on)."""
        key = (active.ptr, float(tol), int(limit))
        graph = self._graphs.get(key)
        if graph is None:
            try:
                # the module was loaded by set_weights and the first check: nothing to load in capture
                with wp.ScopedCapture(device=self.device, force_module_load=False) as cap:
                    self._cycle(active, tol, limit)
            except Exception as exc:
                import warnings

                warnings.warn(f"CUDA graph capture failed ({exc}); launching directly", stacklevel=3)
                self.use_graphs = False
                return None
            graph = self._graphs[key] = cap.graph
        return graph

    def solve(
        self,
        slopes: wp.array,
        scale: wp.array,
        h_c: wp.array,
        *,
        h0: wp.array | None = None,
        tol: float = 1e-9,
        max_sweeps: int = 200_000,
        max_cycles: int = 60,
        check_every: int = 25,
        active: wp.array | None = None,
    ) -> None:
        """Solve Eq. 5 into :attr:`heights` (device arrays only; launches, one int read per check).

        Parameters
        ----------
        slopes : wp.array vec2 (M, rows, cols) (or (M, rows * cols)), (t1, t2)
        scale : wp.array float64 (M,), metres per pixel
        h_c : wp.array float64 (M, rows, cols), metres (the weights are those of :meth:`set_weights`)
        h0 : wp.array float64 (M, rows, cols), metres, initial heights (None: 0)
        tol, max_sweeps, max_cycles, check_every : see :func:`integrate_heights`
        active : wp.array uint8 (M,), the maps whose residuals decide convergence (default all);
            all maps are iterated alike
        """
        dev = self.device
        fine = self.fine
        act = self.all_maps if active is None else active
        t = slopes.reshape(fine.shape)
        if h0 is None:
            fine.h.zero_()
        else:
            wp.copy(fine.h, h0.reshape(fine.shape))
        wp.launch(
            kint.rhs_kernel,
            dim=fine.shape,
            inputs=[t, scale, fine.w, h_c.reshape(fine.shape), fine.b],
            device=dev,
        )
        if self.any_singular:
            self._target.zero_()
            wp.launch(kint.map_sum_kernel, dim=fine.shape, inputs=[fine.h, self._target], device=dev)
        if self.method == "jacobi":
            self._check(act, tol, True, 0, max_sweeps)
            self._sweeps_done = 0

            def body() -> None:
                n = min(int(check_every), int(max_sweeps) - self._sweeps_done)
                fine.sweep(n)
                self._sweeps_done += n
                self._check(act, tol, False, n, max_sweeps)

            wp.capture_while(self.cond, body)
        else:
            self._check(act, tol, True, 0, max_cycles)
            graph = (
                self._cycle_graph(act, tol, max_cycles) if self.use_graphs and not _capturing(dev) else None
            )
            if graph is not None:
                wp.capture_while(self.cond, graph)
            else:
                wp.capture_while(self.cond, self._cycle, active=act, tol=tol, limit=max_cycles)
        if self.any_singular:
            self._sums.zero_()
            wp.launch(kint.map_sum_kernel, dim=fine.shape, inputs=[fine.h, self._sums], device=dev)
            wp.launch(
                kint.mean_shift_kernel,
                dim=fine.shape,
                inputs=[fine.h, self._target, self._sums, self.singular, wp.float64(self.rows * self.cols)],
                device=dev,
            )


# --------------------------------------------------------------------------------------------------
# public API


def integrate_heights(
    slopes,
    *,
    scale,
    h_c=None,
    w_c=0.0,
    h0=None,
    method: str = "multigrid",
    tol: float = 1e-9,
    max_sweeps: int = 200_000,
    max_cycles: int = 60,
    check_every: int = 25,
    pre_sweeps: int = 2,
    post_sweeps: int = 2,
    coarsest: int = 1,
    coarse_sweeps: int = 4,
    device: str | None = None,
) -> IntegrationResult:
    """Integrate slopes into heights by Eq. 5 with red-black Jacobi or multigrid (Warp kernels).

    Everything runs on the device (:class:`HeightIntegrator`): the V-cycles and red-black sweeps
    never leave it and each convergence check reads back one int. Given ``wp.array`` slopes, the
    heights come back as a device array (and every other ``wp.array`` input is used in place).

    Parameters
    ----------
    slopes : (N, N, 2) or (M, N, N, 2) float (numpy), or ``wp.array`` of ``wp.vec2`` (N, N) / (M, N, N)
        (t1, t2) = (dh/dx1, dh/dx2), dimensionless; element ``[j + Q, i + Q]`` is map pixel (i, j)
    scale : float or (M,) float, metres per pixel (s)
    h_c : None, float, (N, N) or (M, N, N) float, metres
        Constraining heights; None means none (then ``w_c`` must be 0).
    w_c : float, (N, N) or (M, N, N) float, dimensionless, >= 0
        Weight of the constraint per pixel (0 where there is none); relative to the weight 1 of each
        neighbour in Eq. 5.
    h0 : None, float, (N, N) or (M, N, N) float, metres
        Initial heights (default 0). Where w_c = 0 over a whole map the solution keeps h0's mean.
    method : "jacobi" or "multigrid"
    tol : float, stop when every map's relative residual ||b - A h|| / ||b|| <= tol
    max_sweeps : int, most red-black sweeps of ``"jacobi"``
    max_cycles : int, most V-cycles of ``"multigrid"``
    check_every : int, ``"jacobi"`` sweeps between residual checks (each check synchronises)
    pre_sweeps, post_sweeps : int, smoothing sweeps before/after the coarse correction per level
    coarsest : int, coarsening stops at a grid of at most this many pixels a side
    coarse_sweeps : int, red-black sweeps on the coarsest grid
    device : str, Warp device when the slopes are numpy (default: Warp's default device); a
        ``wp.array`` input runs on its own device. Other ``wp.array`` inputs must be float64.

    Returns
    -------
    IntegrationResult

    References
    ----------
    Gaskell et al. (2008), Eq. 5.

    Examples
    --------
    Constant slopes give a plane; with no constraint the mean of ``h0`` (here 0) is kept:

    >>> import numpy as np
    >>> from spcwarp.lmap.integrate import integrate_heights
    >>> slopes = np.broadcast_to([0.1, -0.2], (7, 7, 2))
    >>> res = integrate_heights(slopes, scale=2.0, device="cpu")
    >>> h = res.heights
    >>> h.shape, round(float(h.mean()), 6), bool(res.converged.all())
    ((7, 7), 0.0, True)
    >>> round(float(h[3, 4] - h[3, 3]), 4), round(float(h[4, 3] - h[3, 3]), 4)  # s t1 along x1, s t2 along x2
    (0.2, -0.4)
    >>> res = integrate_heights(slopes, scale=2.0, h_c=0.0, w_c=1.0, method="jacobi", device="cpu")
    >>> round(float(res.heights[3, 3]), 4), res.cycles  # held at h_c = 0 around the centre
    (0.0, 0)
    """
    init()
    if method not in METHODS:
        raise SpcwarpError(f"method: unknown {method!r}; known: {', '.join(METHODS)}")
    m, nr, nc, had_m = _maps_shape(slopes)
    if isinstance(slopes, wp.array):
        dev = str(slopes.device)
    else:
        dev = str(wp.get_device(device))
    if h_c is None and not (np.isscalar(w_c) and float(w_c) == 0.0):
        raise SpcwarpError("w_c: a non-zero constraint weight needs constraining heights h_c")
    if np.isscalar(w_c) and float(w_c) < 0:
        raise SpcwarpError(f"w_c: must be >= 0, got {w_c}")
    if not isinstance(w_c, wp.array) and np.any(np.asarray(w_c, dtype=np.float64) < 0):
        raise SpcwarpError("w_c: must be >= 0 everywhere")

    t = _slopes_to_wp(slopes, m, nr, nc, dev)
    s = _scale_to_wp(scale, m, dev)
    w = _field_to_wp(w_c, "w_c", m, nr, nc, dev)
    hc = _field_to_wp(h_c, "h_c", m, nr, nc, dev)
    h0w = None if h0 is None else _field_to_wp(h0, "h0", m, nr, nc, dev)
    checks = (max_sweeps // max(1, check_every) + 2) if method == "jacobi" else max_cycles + 1
    solver = HeightIntegrator(
        m, nr, nc, method=method, coarsest=coarsest, pre_sweeps=pre_sweeps, post_sweeps=post_sweeps,
        coarse_sweeps=coarse_sweeps, max_checks=checks, device=dev,
    )  # fmt: skip
    solver.set_weights(w)
    solver.solve(
        t, s, hc, h0=h0w, tol=tol, max_sweeps=max_sweeps, max_cycles=max_cycles, check_every=check_every
    )
    counts = solver.counts.numpy()
    n_checks = int(counts[1]) + 1
    hist = solver.history.numpy()[:n_checks]
    converged = hist[-1] <= tol
    if method == "jacobi":
        sweeps, cycles = int(counts[0]), 0
    else:
        cycles = int(counts[0])
        sweeps = cycles * (pre_sweeps + post_sweeps)
    if isinstance(slopes, wp.array):
        heights = solver.heights if had_m else solver.heights.reshape((nr, nc))
    else:
        heights = solver.heights.numpy()
        if not had_m:
            heights = heights[0]
    return IntegrationResult(heights, sweeps, cycles, hist, converged)
