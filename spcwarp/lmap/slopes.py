"""Per-pixel slope and albedo solve of an L-map, and the per-image gain/background (docs/method.md sections 3, 4).

At every map pixel the three unknowns (t1, t2, a) minimise sum_k (E_k - I_k)^2 / sigma_k^2 over the
usable samples k, with I_k = Lambda_k a R(cos i, cos e, alpha) + Phi_k and

    cos i = (s3 - s1 t1 - s2 t2) / sqrt(1 + t1^2 + t2^2),   cos e = (e3 - e1 t1 - e2 t2) / sqrt(...),

s the unit vector to the Sun (per image), e the unit vector from the surface point to the spacecraft
(per sample), both in map axes (components along u1, u2, u3), and alpha = acos(s . e) the phase angle.
R and its partials dR/dmu0, dR/dmu are the shared photometry (:mod:`spcwarp.kernels.core.photometry`).

The solve is Gauss-Newton started at (linearised about) the nominal slopes and albedo: each iteration
builds the closed-form 3x3 normal equations J^T W J d = J^T W r in the kernel, solves them through the
unit-diagonal scaling C = D A D (D = diag(A)^-1/2) and takes the step, halving it (up to 12 times)
until chi^2 does not grow and the albedo stays positive. Float32 is used in the kernel: the scaling
makes the 3x3 solve well-behaved, and ``cond_limit`` (on det C, which lies in (0, 1]) rejects the
systems whose float32 solution would not be trustworthy.

Flags (bitfield, uint8):

- ``FLAG_FEW_SAMPLES`` (1): fewer than ``min_valid`` (at least 3) usable samples;
- ``FLAG_ILL_CONDITIONED`` (2): det C < ``cond_limit`` (or a zero diagonal, e.g. R = 0 everywhere)
  at the start or at the end of the iteration;
- ``FLAG_NOT_CONVERGED`` (4): steps still larger than ``xtol`` after ``iterations`` iterations.

Pixels flagged 1 or 2 keep their nominal slopes and albedo and get a zero covariance and chi^2; a pixel
flagged 4 keeps its last (improved) iterate. Nothing is ever NaN: samples with non-finite brightness or
sigma, sigma <= 0 or ``valid == 0`` are simply not used.

Gain and background: :func:`estimate_gain_background` refits (Lambda_k, Phi_k) of every image from all
usable samples of the map's unflagged pixels (weighted linear least squares in two unknowns, float64
sums, Phi >= 0 enforced); :func:`normalize_albedo` rescales the albedo to mean 1 and Lambda by the
inverse; :func:`solve_photometry` alternates the three.

Array convention (all L-map code): pixel (i, j), i, j in -Q..Q, is element ``[j + Q, i + Q]``; slopes
``[..., 0]`` = t1 = dh/dx1 (along columns), ``[..., 1]`` = t2 = dh/dx2 (along rows). A leading map axis
``M`` is optional on every array (all or none); one launch serves all maps. Numpy inputs give numpy
outputs (computed on ``device``); when ``brightness`` is a ``wp.array`` the outputs are ``wp.array`` on
its device (slopes as ``wp.vec2``, covariance as ``wp.mat33``, shaped ``(M, N*N)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, overload

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.photometry import MODELS, model_id
from spcwarp.core.runtime import init
from spcwarp.kernels.lmap import slopes as kslopes

if TYPE_CHECKING:
    from spcwarp.core.lmaptype import LMap
    from spcwarp.lmap.extract import Extraction

FLAG_FEW_SAMPLES = 1
"""Fewer than ``min_valid`` usable samples: nominal slopes and albedo kept."""
FLAG_ILL_CONDITIONED = 2
"""Ill-conditioned 3x3 normal equations: nominal slopes and albedo kept."""
FLAG_NOT_CONVERGED = 4
"""Gauss-Newton did not meet ``xtol`` within ``iterations``: last iterate kept."""


@dataclass(frozen=True)
class SlopeSolution:
    """Result of the per-pixel solve; leading map axis M present when the inputs had one.

    slopes : (M?, N, N, 2) float32, (t1, t2), dimensionless
    albedo : (M?, N, N) float32, relative albedo a
    flags : (M?, N, N) uint8, bitfield of ``FLAG_*`` (0 = solved)
    n_valid : (M?, N, N) int32, usable samples per pixel
    covariance : (M?, N, N, 3, 3) float32, formal covariance (J^T W J)^-1 of (t1, t2, a) from the
        samples' sigma (not rescaled by chi2); zero where flagged 1 or 2
    chi2 : (M?, N, N) float32, reduced chi^2 = sum_k r_k^2 / sigma_k^2 / (n_valid - 3); 0 where
        n_valid <= 3 or flagged 1 or 2

    With ``wp.array`` inputs each field is a ``wp.array`` of shape (M, N*N) (slopes ``wp.vec2``,
    covariance ``wp.mat33``).
    """

    slopes: np.ndarray | wp.array
    albedo: np.ndarray | wp.array
    flags: np.ndarray | wp.array
    n_valid: np.ndarray | wp.array
    covariance: np.ndarray | wp.array
    chi2: np.ndarray | wp.array

    @property
    def sigma(self) -> np.ndarray:
        """(M?, N, N, 3) formal standard deviations of (t1, t2, a) (numpy results only)."""
        return np.sqrt(np.maximum(np.diagonal(np.asarray(self.covariance), axis1=-2, axis2=-1), 0.0))


@dataclass(frozen=True)
class PhotometrySolution:
    """Result of :func:`solve_photometry`.

    solution : SlopeSolution, of the last round, albedo normalised to mean 1 over unflagged pixels
    gain : (M?, K) float64, Lambda_k, consistent with the normalised albedo
    background : (M?, K) float64, Phi_k >= 0
    rounds : int, alternations done
    """

    solution: SlopeSolution
    gain: np.ndarray
    background: np.ndarray
    rounds: int


# --------------------------------------------------------------------------------------------------
# input preparation


def _model_ids(model, m: int, k: int) -> np.ndarray:
    """Photometric model(s) as an (M, K) int32 array: one name/id for all images, or one per image."""

    def one(x) -> int:
        x = x.item() if isinstance(x, np.generic) else x
        if isinstance(x, str):
            return model_id(x)
        if int(x) not in MODELS.values():
            raise SpcwarpError(f"model: unknown photometric model id {x}; known: {sorted(MODELS.values())}")
        return int(x)

    if isinstance(model, (str, int, np.integer)):
        return np.full((m, k), one(model), np.int32)
    a = np.asarray(model, dtype=object)
    ids = np.vectorize(one, otypes=[np.int32])(a) if a.size else np.zeros(a.shape, np.int32)
    try:
        ids = np.broadcast_to(ids, (m, k)) if ids.ndim == 2 else np.broadcast_to(ids, (k,))[None].repeat(m, 0)
    except ValueError:
        raise SpcwarpError(
            f"model: per-image models of shape {ids.shape} do not match (M, K) = ({m}, {k})"
        ) from None
    return np.ascontiguousarray(ids, dtype=np.int32)


class _Samples:
    """Sample arrays of M maps on one device, flattened to (M, K, P)."""

    def __init__(self, brightness, sigma, valid, sun, view, device: str | None):
        init()
        if isinstance(brightness, wp.array):
            shape = tuple(brightness.shape)
            self.device = str(brightness.device)
            self.warp_out = True
        else:
            shape = np.shape(brightness)
            self.device = str(wp.get_device(device))
            self.warp_out = False
        if len(shape) == 3:
            self.had_m = False
            self.m, (self.k, self.nr, self.nc) = 1, shape
        elif len(shape) == 4:
            self.had_m = True
            self.m, self.k, self.nr, self.nc = shape
        else:
            raise SpcwarpError(f"brightness: expected shape (K, N, N) or (M, K, N, N), got {shape}")
        self.p = self.nr * self.nc
        mkp = (self.m, self.k, self.p)
        self.brightness = self.field(brightness, "brightness", wp.float32, (self.k, self.nr, self.nc), mkp)
        self.sigma = self.field(sigma, "sigma", wp.float32, (self.k, self.nr, self.nc), mkp)
        self.valid = self.field(valid, "valid", wp.uint8, (self.k, self.nr, self.nc), mkp)
        self.sun = self.field(sun, "sun", wp.vec3, (self.k,), (self.m, self.k), check_unit=True)
        self.view = self.field(view, "view", wp.vec3, (self.k, self.nr, self.nc), mkp)

    def field(
        self, x, name: str, dtype, natural: tuple, flat: tuple, *, check_unit: bool = False
    ) -> wp.array:
        """One argument as a wp.array of ``flat`` shape; numpy may omit the map axis or broadcast."""
        inner = (3,) if dtype == wp.vec3 else (2,) if dtype == wp.vec2 else ()
        if isinstance(x, wp.array):
            if x.dtype != dtype:
                raise SpcwarpError(f"{name}: wp.array must have dtype {dtype.__name__}, got {x.dtype}")
            if x.size != int(np.prod(flat)):
                raise SpcwarpError(f"{name}: wp.array of shape {x.shape} does not match {flat}")
            if str(x.device) != self.device:
                raise SpcwarpError(f"{name}: on {x.device}, expected {self.device}")
            return x.reshape(flat)
        npdt = {wp.uint8: np.uint8}.get(dtype, np.float32)
        a = np.asarray(x)
        if a.dtype == bool:
            a = a.astype(np.uint8)
        a = a.astype(npdt, copy=False)
        want = (self.m, *natural, *inner)
        if self.had_m or a.ndim == len(want):
            try:
                a = np.broadcast_to(a, want)
            except ValueError:
                raise SpcwarpError(f"{name}: shape {a.shape} does not match {want}") from None
        else:
            try:
                a = np.broadcast_to(a, want[1:])[None]
            except ValueError:
                raise SpcwarpError(f"{name}: shape {a.shape} does not match {want[1:]}") from None
        if npdt == np.float32 and name not in ("brightness", "sigma", "view") and not np.all(np.isfinite(a)):
            raise SpcwarpError(f"{name}: {int(np.sum(~np.isfinite(a)))} non-finite values")
        if check_unit and not np.allclose(np.linalg.norm(a, axis=-1), 1.0, atol=1e-4):
            raise SpcwarpError(f"{name}: expected unit vectors")
        a = np.ascontiguousarray(a.reshape(*flat, *inner))
        return wp.array(a, dtype=dtype, device=self.device)

    def arrays(self) -> tuple[wp.array, ...]:
        """(brightness, sigma, valid, sun, view) as the kernels take them."""
        return (self.brightness, self.sigma, self.valid, self.sun, self.view)

    def models(self, model) -> wp.array:
        return wp.array(_model_ids(model, self.m, self.k), dtype=wp.int32, device=self.device)

    def per_image(self, x, name: str) -> wp.array:
        return self.field(x, name, wp.float32, (self.k,), (self.m, self.k))

    def per_pixel(self, x, name: str) -> wp.array:
        return self.field(x, name, wp.float32, (self.nr, self.nc), (self.m, self.p))

    def per_pixel_slopes(self, x, name: str) -> wp.array:
        return self.field(x, name, wp.vec2, (self.nr, self.nc), (self.m, self.p))

    def pixel_mask(self, x, name: str) -> wp.array:
        if x is None:
            return wp.full((self.m, self.p), wp.uint8(1), dtype=wp.uint8, device=self.device)
        return self.field(x, name, wp.uint8, (self.nr, self.nc), (self.m, self.p))

    def out_pixels(self, a: wp.array, inner: tuple = ()) -> np.ndarray | wp.array:
        """A (M, P) result as the user's shape: wp as is, numpy (M?, N, N, *inner)."""
        if self.warp_out:
            return a
        x = a.numpy().reshape(self.m, self.nr, self.nc, *inner)
        return x if self.had_m else x[0]

    def out_images(self, x: np.ndarray) -> np.ndarray:
        return x if self.had_m else x[0]


def _solve(
    s: _Samples,
    gain: wp.array,
    background: wp.array,
    slopes0: wp.array,
    albedo0: wp.array,
    *,
    model: wp.array,
    iterations: int,
    min_valid: int,
    cond_limit: float,
    xtol: float,
) -> tuple[wp.array, ...]:
    ws = PhotometryWorkspace(s.m, s.k, s.p, device=s.device)
    ws.solve_pixels(
        s.arrays(), model, slopes0, albedo0, gain, background,
        iterations=iterations, min_valid=min_valid, cond_limit=cond_limit, xtol=xtol,
    )  # fmt: skip
    return ws.outputs


def _to_solution(s: _Samples, out: tuple[wp.array, ...]) -> SlopeSolution:
    t, a, f, n, c, chi = out
    return SlopeSolution(
        s.out_pixels(t, (2,)),
        s.out_pixels(a),
        s.out_pixels(f),
        s.out_pixels(n),
        s.out_pixels(c, (3, 3)),
        s.out_pixels(chi),
    )


def _check_options(iterations: int, min_valid: int, cond_limit: float) -> None:
    if int(iterations) < 1:
        raise SpcwarpError(f"iterations: must be >= 1, got {iterations}")
    if int(min_valid) < 3:
        raise SpcwarpError(f"min_valid: must be >= 3 (three unknowns per pixel), got {min_valid}")
    if not 0.0 < float(cond_limit) < 1.0:
        raise SpcwarpError(f"cond_limit: must lie in (0, 1), got {cond_limit}")


# --------------------------------------------------------------------------------------------------
# public API


def solve_slopes_albedo(
    brightness,
    sigma,
    valid,
    sun,
    view,
    slopes0,
    albedo0,
    gain,
    background,
    *,
    model: int | str = "gaskell",
    iterations: int = 20,
    min_valid: int = 3,
    cond_limit: float = 1e-5,
    xtol: float = 1e-6,
    device: str | None = None,
) -> SlopeSolution:
    """Per-pixel Gauss-Newton solve of (t1, t2, a) with the Warp kernel (float32).

    Parameters
    ----------
    brightness : (K, N, N) or (M, K, N, N) float, extracted image brightness E_k of every pixel
    sigma : same shape, float, noise sigma of each sample (same units); <= 0 or non-finite: unused
    valid : same shape, bool/uint8, sample usable (in frame, visible, lit)
    sun : (K, 3) or (M, K, 3) float, unit vector to the Sun per image, map axes (u1, u2, u3)
    view : (K, N, N, 3) or (M, K, N, N, 3) float, unit vector from the surface point to the
        spacecraft, map axes; the phase angle is acos(sun . view)
    slopes0 : (N, N, 2) or (M, N, N, 2) float, nominal slopes (t1, t2) (finite differences of the
        current heights): start of the iteration and fallback of flagged pixels
    albedo0 : (N, N) or (M, N, N) float, nominal albedo (e.g. ones, or the previous solution)
    gain : (K,) or (M, K) float, Lambda_k
    background : (K,) or (M, K) float, Phi_k
    model : photometric model name or id (:data:`spcwarp.core.photometry.MODELS`) for every image, or a
        sequence of them per image, (K,) or (M, K)
    iterations : int, most Gauss-Newton iterations
    min_valid : int >= 3, fewest usable samples to solve a pixel
    cond_limit : float in (0, 1), smallest det of the unit-diagonal scaled normal matrix
    xtol : float, convergence when |dt1|, |dt2| <= xtol and |da| <= xtol max(a, 1)
    device : Warp device for numpy inputs (default Warp's default); wp.array inputs run on theirs

    Returns
    -------
    SlopeSolution

    References
    ----------
    Gaskell et al. (2008), Eq. 2 (the brightness model), Eq. 3 (cos i, cos e from the slopes) and
    Eq. 4 (the reflectance R).

    Examples
    --------
    Four images of a tilted patch, Sun at 45 deg incidence from four azimuths, seen from straight above:

    >>> import numpy as np
    >>> from spcwarp.lmap.slopes import predict_brightness, solve_slopes_albedo
    >>> az = np.radians([0, 90, 180, 270])
    >>> sun = np.stack([np.cos(az), np.sin(az), np.ones(4)], axis=1) / np.sqrt(2)
    >>> view = np.broadcast_to([0.0, 0.0, 1.0], (4, 3, 3, 3))
    >>> true_slopes, gain, background = np.broadcast_to([0.1, -0.05], (3, 3, 2)), np.full(4, 100.0), np.zeros(4)
    >>> b = predict_brightness(sun, view, true_slopes, np.full((3, 3), 0.8), gain, background, device="cpu")
    >>> sol = solve_slopes_albedo(
    ...     b, np.ones_like(b), np.ones(b.shape, bool), sun, view, np.zeros((3, 3, 2)), np.ones((3, 3)),
    ...     gain, background, device="cpu",
    ... )
    >>> np.round(sol.slopes[1, 1].astype(float), 4).tolist(), round(float(sol.albedo[1, 1]), 4)
    ([0.1, -0.05], 0.8)
    >>> int(sol.flags.max()), int(sol.n_valid[1, 1])
    (0, 4)
    """
    _check_options(iterations, min_valid, cond_limit)
    s = _Samples(brightness, sigma, valid, sun, view, device)
    out = _solve(
        s,
        s.per_image(gain, "gain"),
        s.per_image(background, "background"),
        s.per_pixel_slopes(slopes0, "slopes0"),
        s.per_pixel(albedo0, "albedo0"),
        model=s.models(model),
        iterations=iterations,
        min_valid=min_valid,
        cond_limit=cond_limit,
        xtol=xtol,
    )
    return _to_solution(s, out)


GAIN_SUM_CHUNKS = 256
"""Most threads per (map, image) of the gain/background sums (each sums every chunks-th pixel)."""


class PhotometryWorkspace:
    """Device arrays of the photometric solve of M maps x K images x P pixels, allocated once.

    The outer L-map iteration keeps one and calls :meth:`solve` every iteration ("allocate once,
    launch many"); :func:`solve_photometry` makes one per call. Everything stays on the device: the
    per-image (Lambda_k, Phi_k) are float64 device arrays updated in place, the albedo normalisation
    and the gain/background refit are kernels, nothing is read back.

    Parameters
    ----------
    m, k, p : int, maps, images (per map, padded), pixels per map
    device : str

    Attributes
    ----------
    slopes : wp.array vec2 (M, P); albedo : float32 (M, P); flags : uint8 (M, P);
    n_valid : int32 (M, P); covariance : mat33 (M, P); chi2 : float32 (M, P)
        the per-pixel solution (see :class:`SlopeSolution`), albedo normalised after :meth:`solve`
    ok : uint8 (M, P), 1 where ``flags == 0``
    gain32, background32 : float32 (M, K), the float32 (Lambda_k, Phi_k) the kernels last used
    """

    def __init__(self, m: int, k: int, p: int, *, device: str) -> None:
        init()
        self.m, self.k, self.p = int(m), int(k), int(p)
        self.device = str(device)
        dev, shape = self.device, (self.m, self.p)
        self.slopes = wp.zeros(shape, dtype=wp.vec2, device=dev)
        self.albedo = wp.zeros(shape, dtype=wp.float32, device=dev)
        self.flags = wp.zeros(shape, dtype=wp.uint8, device=dev)
        self.n_valid = wp.zeros(shape, dtype=wp.int32, device=dev)
        self.covariance = wp.zeros(shape, dtype=wp.mat33, device=dev)
        self.chi2 = wp.zeros(shape, dtype=wp.float32, device=dev)
        self.ok = wp.zeros(shape, dtype=wp.uint8, device=dev)
        self.shifted = wp.zeros(shape, dtype=wp.vec2, device=dev)
        self.albedo_sums = wp.zeros((self.m, 2), dtype=wp.float64, device=dev)
        self.tilt_sums = wp.zeros((self.m, 3), dtype=wp.float64, device=dev)
        self.gain_sums = wp.zeros((self.m, self.k, 5), dtype=wp.float64, device=dev)
        self.gain32 = wp.zeros((self.m, self.k), dtype=wp.float32, device=dev)
        self.background32 = wp.zeros((self.m, self.k), dtype=wp.float32, device=dev)
        self.all_maps = wp.ones(self.m, dtype=wp.uint8, device=dev)
        self._all_pixels: wp.array | None = None

    @property
    def outputs(self) -> tuple[wp.array, ...]:
        """(slopes, albedo, flags, n_valid, covariance, chi2), the order of :class:`SlopeSolution`."""
        return (self.slopes, self.albedo, self.flags, self.n_valid, self.covariance, self.chi2)

    def all_pixels(self) -> wp.array:
        """A (M, P) uint8 mask of ones (allocated on first use)."""
        if self._all_pixels is None:
            self._all_pixels = wp.ones((self.m, self.p), dtype=wp.uint8, device=self.device)
        return self._all_pixels

    def cast_gain(self, gain: wp.array, background: wp.array) -> None:
        """:attr:`gain32`, :attr:`background32` from float64 (M, K) device arrays."""
        wp.launch(
            kslopes.cast_gain_kernel,
            dim=(self.m, self.k),
            inputs=[gain, background, self.gain32, self.background32],
            device=self.device,
        )

    def solve_pixels(
        self,
        samples: tuple[wp.array, ...],
        model: wp.array,
        slopes0: wp.array,
        albedo0: wp.array,
        gain32: wp.array,
        background32: wp.array,
        *,
        iterations: int,
        min_valid: int,
        cond_limit: float,
        xtol: float,
        active: wp.array | None = None,
    ) -> None:
        """One launch of the per-pixel Gauss-Newton solve (results in :attr:`outputs`).

        Parameters
        ----------
        samples : (brightness, sigma, valid) float32/float32/uint8 (M, K, P), sun vec3 (M, K), view vec3 (M, K, P)
        model : int32 (M, K); slopes0 : vec2 (M, P); albedo0 : float32 (M, P)
        gain32, background32 : float32 (M, K)
        iterations, min_valid, cond_limit, xtol : see :func:`solve_slopes_albedo`
        active : uint8 (M,), maps to solve (default all); the others keep their outputs
        """
        wp.launch(
            kslopes.solve_slopes_kernel,
            dim=(self.m, self.p),
            inputs=[
                self.all_maps if active is None else active, model, int(iterations), int(min_valid),
                float(cond_limit), float(xtol), *samples, gain32, background32, slopes0, albedo0, *self.outputs,
            ],
            device=self.device,
        )  # fmt: skip

    def gain_background(
        self,
        samples: tuple[wp.array, ...],
        model: wp.array,
        slopes: wp.array,
        albedo: wp.array,
        pixel_ok: wp.array,
        gain: wp.array,
        background: wp.array,
        *,
        fit_background: bool,
    ) -> None:
        """Refit float64 (Lambda_k, Phi_k) in place from the usable samples of the ``pixel_ok`` pixels.

        See :func:`estimate_gain_background` (two launches: float64 sums, then the 2x2 solves).
        """
        chunks = max(1, min(self.p, GAIN_SUM_CHUNKS))
        self.gain_sums.zero_()
        wp.launch(
            kslopes.gain_sums_kernel,
            dim=(self.m, self.k, chunks),
            inputs=[model, *samples, slopes, albedo, pixel_ok, chunks, self.gain_sums],
            device=self.device,
        )
        wp.launch(
            kslopes.gain_from_sums_kernel,
            dim=(self.m, self.k),
            inputs=[self.gain_sums, int(bool(fit_background)), gain, background],
            device=self.device,
        )

    def solve(
        self,
        samples: tuple[wp.array, ...],
        model: wp.array,
        slopes0: wp.array,
        albedo0: wp.array,
        gain: wp.array,
        background: wp.array,
        *,
        rounds: int,
        iterations: int,
        min_valid: int,
        cond_limit: float,
        xtol: float,
        tilt: str,
        fit_background: bool,
        active: wp.array | None = None,
    ) -> None:
        """The alternation of :func:`solve_photometry` on device arrays; launches only.

        Parameters
        ----------
        samples, model, slopes0, albedo0 : as in :meth:`solve_pixels`
        gain, background : float64 (M, K) device arrays, the starting (Lambda_k, Phi_k), updated in
            place to the final ones (consistent with the normalised albedo in :attr:`albedo`)
        rounds, iterations, min_valid, cond_limit, xtol, tilt, fit_background : see :func:`solve_photometry`
        active : uint8 (M,), maps whose pixels are solved (default all)
        """
        dim = (self.m, self.p)
        dev = self.device
        opts = dict(
            iterations=iterations, min_valid=min_valid, cond_limit=cond_limit, xtol=xtol, active=active
        )

        def solve_and_normalise() -> None:
            self.cast_gain(gain, background)
            self.solve_pixels(samples, model, slopes0, albedo0, self.gain32, self.background32, **opts)
            wp.launch(kslopes.flags_ok_kernel, dim=dim, inputs=[self.flags, self.ok], device=dev)
            self.albedo_sums.zero_()
            wp.launch(
                kslopes.albedo_sum_kernel,
                dim=dim,
                inputs=[self.albedo, self.ok, self.albedo_sums],
                device=dev,
            )
            wp.launch(
                kslopes.normalise_albedo_kernel, dim=dim, inputs=[self.albedo, self.albedo_sums], device=dev
            )
            wp.launch(
                kslopes.scale_gain_kernel, dim=(self.m, self.k), inputs=[gain, self.albedo_sums], device=dev
            )

        for _ in range(int(rounds)):
            solve_and_normalise()
            t_fit = self.slopes
            if tilt == "nominal":
                self.tilt_sums.zero_()
                wp.launch(
                    kslopes.slope_offset_sum_kernel,
                    dim=dim,
                    inputs=[self.slopes, slopes0, self.ok, self.tilt_sums],
                    device=dev,
                )
                wp.launch(
                    kslopes.shift_slopes_kernel,
                    dim=dim,
                    inputs=[self.slopes, self.tilt_sums, self.shifted],
                    device=dev,
                )
                t_fit = self.shifted
            self.gain_background(
                samples, model, t_fit, self.albedo, self.ok, gain, background, fit_background=fit_background
            )
        solve_and_normalise()


def estimate_gain_background(
    brightness,
    sigma,
    valid,
    sun,
    view,
    slopes,
    albedo,
    *,
    model: int | str = "gaskell",
    pixel_mask=None,
    gain0=None,
    background0=None,
    fit_background: bool = True,
    device: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Re-estimate (Lambda_k, Phi_k) of every image from all usable samples of the map (float64 sums).

    Weighted linear least squares of E = Lambda x + Phi with x = a R(t) over the pixels of
    ``pixel_mask``; where the fit gives Phi < 0, Phi = 0 and Lambda is refitted alone. Where x does not
    vary enough to separate the two, Phi keeps ``background0`` (clipped at 0); an image with no usable
    sample keeps ``gain0``/``background0``.

    Parameters
    ----------
    brightness, sigma, valid, sun, view : as in :func:`solve_slopes_albedo`
    slopes : (M?, N, N, 2) float, albedo : (M?, N, N) float, current per-pixel solution
    model : photometric model name or id
    pixel_mask : (M?, N, N) bool, pixels to use (default all), e.g. ``flags == 0``
    gain0, background0 : (M?, K) float, previous values (default 1 and 0)
    fit_background : bool, False keeps Phi = background0 and fits Lambda alone
    device : Warp device for numpy inputs

    Returns
    -------
    gain : (M?, K) float64, background : (M?, K) float64
    """
    s = _Samples(brightness, sigma, valid, sun, view, device)
    g0 = np.broadcast_to(np.asarray(1.0 if gain0 is None else gain0, np.float64), (s.m, s.k))
    b0 = np.broadcast_to(np.asarray(0.0 if background0 is None else background0, np.float64), (s.m, s.k))
    gain = wp.array(np.ascontiguousarray(g0), dtype=wp.float64, device=s.device)
    bg = wp.array(np.ascontiguousarray(b0), dtype=wp.float64, device=s.device)
    ws = PhotometryWorkspace(s.m, s.k, s.p, device=s.device)
    ws.gain_background(
        s.arrays(),
        s.models(model),
        s.per_pixel_slopes(slopes, "slopes"),
        s.per_pixel(albedo, "albedo"),
        s.pixel_mask(pixel_mask, "pixel_mask"),
        gain,
        bg,
        fit_background=fit_background,
    )
    return s.out_images(gain.numpy()), s.out_images(bg.numpy())


def normalize_albedo(albedo: np.ndarray, gain: np.ndarray, *, mask=None) -> tuple[np.ndarray, np.ndarray]:
    """Albedo scaled to mean 1 over ``mask`` (default all pixels) and gain scaled inversely (numpy).

    Parameters
    ----------
    albedo : (N, N) or (M, N, N) float
    gain : (K,) or (M, K) float
    mask : (N, N) or (M, N, N) bool or None

    Returns
    -------
    albedo, gain : the rescaled copies (predictions gain * albedo unchanged); a map without any
    masked pixel, or with a non-positive mean, is left unchanged
    """
    a = np.asarray(albedo, dtype=np.float64)
    g = np.asarray(gain, dtype=np.float64)
    one = a.ndim == 2
    a3 = a[None] if one else a
    g2 = g[None] if one else g
    mk = np.ones(a3.shape, bool) if mask is None else np.broadcast_to(np.asarray(mask, bool), a3.shape)
    cnt = mk.sum(axis=(1, 2))
    mean = np.where(cnt > 0, (a3 * mk).sum(axis=(1, 2)) / np.maximum(cnt, 1), 1.0)
    mean = np.where(mean > 0, mean, 1.0)
    a3 = a3 / mean[:, None, None]
    g2 = g2 * mean[:, None]
    return (a3[0], g2[0]) if one else (a3, g2)


def solve_photometry(
    brightness,
    sigma,
    valid,
    sun,
    view,
    slopes0,
    albedo0,
    gain0,
    background0,
    *,
    model: int | str = "gaskell",
    rounds: int = 4,
    iterations: int = 20,
    min_valid: int = 3,
    cond_limit: float = 1e-5,
    xtol: float = 1e-6,
    tilt: str = "nominal",
    fit_background: bool = True,
    device: str | None = None,
) -> PhotometrySolution:
    """Alternate the per-pixel solve, the albedo normalisation and the gain/background refit.

    Each round: per-pixel solve with the current (Lambda, Phi) from the nominal ``slopes0``/``albedo0``
    -> albedo /= its mean over unflagged pixels, Lambda *= that mean -> refit (Lambda, Phi) from the
    unflagged pixels. A final per-pixel solve and normalisation follow the last round, so the returned
    solution, gain and background are consistent. Arguments as in :func:`solve_slopes_albedo`;
    ``rounds`` >= 0 refits (0: one solve with the given gain and background, then normalisation).
    Every step runs on the device (:class:`PhotometryWorkspace`); gain and background are read back
    once at the end.

    ``tilt``: a tilt of the whole map changes every image's brightness by a factor that depends on
    its Sun direction, exactly like errors of the per-image gains, so photometry alone cannot tell
    the two apart. With ``"nominal"`` (default) the gains are refitted from the solved slopes shifted
    so that their mean over the map equals the mean nominal slope: the map's tilt comes from the
    nominal heights (the constraining shape), as in SPC. ``"free"`` refits from the solved slopes as
    they are (the tilt then absorbs gain errors). The background Phi is weakly determined (a constant
    offset is nearly equivalent to a change of albedo and slopes), so it converges slowly and, with
    gain errors, to a biased value; start it at the best prior value (0 for images of an airless body
    against black sky) or hold it there with ``fit_background=False`` (then only Lambda is refitted).

    Returns
    -------
    PhotometrySolution

    References
    ----------
    Gaskell et al. (2008), Eq. 2-4 (the brightness model with the per-image Lambda_k and Phi_k).

    Examples
    --------
    The same patch as in :func:`solve_slopes_albedo`, started with gains 10 % high; the albedo is
    normalised to mean 1 and the gains take the scale:

    >>> import numpy as np
    >>> from spcwarp.lmap.slopes import predict_brightness, solve_photometry
    >>> az = np.radians([0, 90, 180, 270])
    >>> sun = np.stack([np.cos(az), np.sin(az), np.ones(4)], axis=1) / np.sqrt(2)
    >>> view = np.broadcast_to([0.0, 0.0, 1.0], (4, 3, 3, 3))
    >>> slopes = np.broadcast_to([0.1, -0.05], (3, 3, 2))
    >>> b = predict_brightness(sun, view, slopes, np.full((3, 3), 0.8), np.full(4, 100.0), np.zeros(4), device="cpu")
    >>> res = solve_photometry(
    ...     b, np.ones_like(b), np.ones(b.shape, bool), sun, view, slopes, np.ones((3, 3)),
    ...     np.full(4, 110.0), np.zeros(4), fit_background=False, device="cpu",
    ... )
    >>> round(float(res.solution.albedo.mean()), 4), np.round(res.gain, 2).tolist(), res.rounds
    (1.0, [80.0, 80.0, 80.0, 80.0], 4)
    """
    _check_options(iterations, min_valid, cond_limit)
    if tilt not in ("nominal", "free"):
        raise SpcwarpError(f"tilt: expected 'nominal' or 'free', got {tilt!r}")
    s = _Samples(brightness, sigma, valid, sun, view, device)
    mid = s.models(model)
    t0 = s.per_pixel_slopes(slopes0, "slopes0")
    a0 = s.per_pixel(albedo0, "albedo0")
    gain = wp.array(
        np.ascontiguousarray(np.broadcast_to(np.asarray(gain0, np.float64), (s.m, s.k))),
        dtype=wp.float64,
        device=s.device,
    )
    bg = wp.array(
        np.ascontiguousarray(np.broadcast_to(np.asarray(background0, np.float64), (s.m, s.k))),
        dtype=wp.float64,
        device=s.device,
    )
    ws = PhotometryWorkspace(s.m, s.k, s.p, device=s.device)
    ws.solve(
        s.arrays(), mid, t0, a0, gain, bg, rounds=rounds, iterations=iterations, min_valid=min_valid,
        cond_limit=cond_limit, xtol=xtol, tilt=tilt, fit_background=fit_background,
    )  # fmt: skip
    return PhotometrySolution(
        _to_solution(s, ws.outputs), s.out_images(gain.numpy()), s.out_images(bg.numpy()), int(rounds)
    )


@overload
def predict_brightness(
    lmap: LMap,
    extraction: Extraction,
    gain: float | np.ndarray,
    background: float | np.ndarray,
    *,
    model: str | int | None = None,
    slopes: np.ndarray | None = None,
    device: str | None = None,
) -> np.ndarray: ...


@overload
def predict_brightness(
    sun: np.ndarray | wp.array,
    view: np.ndarray | wp.array,
    slopes: np.ndarray | wp.array,
    albedo: np.ndarray | wp.array,
    gain: np.ndarray | wp.array,
    background: np.ndarray | wp.array,
    *,
    model: int | str | np.ndarray | wp.array = "gaskell",
    device: str | None = None,
    out: wp.array | None = None,
) -> np.ndarray | wp.array: ...


def predict_brightness(*args: Any, **kwargs: Any) -> np.ndarray | wp.array:
    """Model brightness I_k = Lambda_k a R(cos i, cos e, alpha) + Phi_k of every sample (docs/method.md
    section 3): the "render the L-map" of the solver side, no renderer involved. One function and one
    Warp kernel (float32) serve the outer iteration, the figures and the tests.

    cos i, cos e come from the slopes and the Sun/view vectors in map axes, alpha = acos(s . e); R = 0
    (I = Phi_k) where unlit or unseen. Two call forms:

    ``predict_brightness(lmap, extraction, gain, background, *, model=None, slopes=None, device=None)``
        lmap : LMap (its albedo, and slopes: ``slopes`` (2, N, N) if given, else ``lmap.slopes``,
        else finite differences of its heights); extraction : Extraction (its ``sun``, ``view``,
        ``models``); gain, background : float or (K,) float, DN; model : a name/id for every image
        (default each image's own). Returns (K, N, N) float32 numpy, DN.

    ``predict_brightness(sun, view, slopes, albedo, gain, background, *, model="gaskell", device=None, out=None)``
        sun (M?, K, 3), view (M?, K, N, N, 3), slopes (M?, N, N, 2), albedo (M?, N, N), gain and
        background (M?, K), model a name/id or per-image ids (K,) or (M, K): numpy, as in
        :func:`solve_slopes_albedo`; returns (M?, K, N, N) float32 numpy. Or device arrays in the
        kernels' layout (no copies): sun vec3 (M, K), view vec3 (M, K, P), slopes vec2 (M, P),
        albedo float32 (M, P), gain and background float32 (M, K), model int32 (M, K); writes and
        returns ``out`` (float32 (M, K, P), allocated when None).

    References
    ----------
    Gaskell et al. (2008), Eq. 2 (I = Lambda a R + Phi), Eq. 3 (the angles from the slopes) and Eq. 4 (R).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.lmap.slopes import predict_brightness
    >>> sun = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])  # overhead; 36.9 deg incidence
    >>> view = np.broadcast_to([0.0, 0.0, 1.0], (2, 1, 1, 3))
    >>> b = predict_brightness(sun, view, np.zeros((1, 1, 2)), np.ones((1, 1)), [100.0, 100.0], [0.0, 5.0], device="cpu")
    >>> b.shape, np.round(b[:, 0, 0].astype(float), 2).tolist()  # DN; the second includes Phi = 5
    ((2, 1, 1), [50.0, 65.77])
    """
    if args and hasattr(args[0], "finite_difference_slopes"):
        return _predict_map(*args, **kwargs)
    return _predict_samples(*args, **kwargs)


def _map_slopes(lmap: LMap, slopes: np.ndarray | None) -> np.ndarray:
    """(2, N, N) float64 slopes of a map: ``slopes`` if given, else ``lmap.slopes``, else finite differences."""
    if slopes is not None:
        t = np.asarray(slopes, dtype=np.float64)
    elif lmap.slopes is not None:
        t = lmap.slopes
    else:
        t = lmap.finite_difference_slopes()
    if t.shape != (2, lmap.size, lmap.size):
        raise SpcwarpError(f"slopes must have shape {(2, lmap.size, lmap.size)}, got {t.shape}")
    return t


def _predict_args(
    extraction: Extraction, gain: Any, background: Any, model: str | int | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K,) float64 gain and background and (K,) int32 model ids of the map call form."""
    k = extraction.n_images
    gain = np.broadcast_to(np.asarray(gain, np.float64), (k,))
    background = np.broadcast_to(np.asarray(background, np.float64), (k,))
    if model is None:
        models = np.asarray(extraction.models, np.int32)
    else:
        models = np.full(k, model_id(model) if isinstance(model, str) else int(model), np.int32)
    return gain, background, models


def _predict_map(
    lmap: LMap,
    extraction: Extraction,
    gain: Any,
    background: Any,
    *,
    model: str | int | None = None,
    slopes: np.ndarray | None = None,
    device: str | None = None,
) -> np.ndarray:
    g, b, models = _predict_args(extraction, gain, background, model)
    t = _map_slopes(lmap, slopes)
    k, n = extraction.n_images, lmap.size
    if k == 0:
        return np.zeros((0, n, n), np.float32)
    return _predict_samples(
        np.asarray(extraction.sun, np.float32).reshape(k, 3),
        extraction.view,
        np.moveaxis(t, 0, -1),
        lmap.albedo,
        g,
        b,
        model=models,
        device=device,
    )


def _predict_samples(
    sun, view, slopes, albedo, gain, background, *, model="gaskell", device: str | None = None, out=None
) -> np.ndarray | wp.array:
    init()
    if isinstance(view, wp.array):
        m, k, p = view.shape
        dev = str(view.device)
        if out is None:
            out = wp.empty((m, k, p), dtype=wp.float32, device=dev)
        if not isinstance(model, wp.array):
            model = wp.array(_model_ids(model, m, k), dtype=wp.int32, device=dev)
        wp.launch(
            kslopes.predict_kernel,
            dim=(m, k, p),
            inputs=[model, sun, view, slopes, albedo, gain, background, out],
            device=dev,
        )
        return out
    v = np.asarray(view)
    shape = v.shape[:-1]
    s = _Samples(
        np.zeros(shape, np.float32), np.ones(shape, np.float32), np.ones(shape, np.uint8), sun, view, device
    )
    res = wp.empty((s.m, s.k, s.p), dtype=wp.float32, device=s.device)
    wp.launch(
        kslopes.predict_kernel,
        dim=(s.m, s.k, s.p),
        inputs=[
            s.models(model),
            s.sun,
            s.view,
            s.per_pixel_slopes(slopes, "slopes"),
            s.per_pixel(albedo, "albedo"),
            s.per_image(gain, "gain"),
            s.per_image(background, "background"),
            res,
        ],
        device=s.device,
    )
    x = res.numpy().reshape(s.m, s.k, s.nr, s.nc)
    return x if s.had_m else x[0]


def sample_pass_bytes(m: int, k: int, n: int) -> int:
    """Bytes read by one pass of the solve kernel over the samples of M maps of N x N pixels, K images.

    Per sample: brightness and sigma (float32), valid (uint8) and view (3 float32) = 21 bytes. The
    kernel makes 2 + (accepted and rejected Gauss-Newton trials) passes per pixel (a count, the
    normal equations at the start, one per trial step), so ``(2 + iterations) * sample_pass_bytes``
    bounds the traffic of a solve that converges in ``iterations`` full steps; for bandwidth figures.
    """
    return int(m) * int(k) * int(n) * int(n) * 21
