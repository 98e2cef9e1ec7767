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

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.photometry import MODELS, model_id
from spcwarp.core.runtime import init
from spcwarp.kernels.lmap import slopes as kslopes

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
    dev = s.device
    shape = (s.m, s.p)
    out = (
        wp.empty(shape, dtype=wp.vec2, device=dev),
        wp.empty(shape, dtype=wp.float32, device=dev),
        wp.empty(shape, dtype=wp.uint8, device=dev),
        wp.empty(shape, dtype=wp.int32, device=dev),
        wp.empty(shape, dtype=wp.mat33, device=dev),
        wp.empty(shape, dtype=wp.float32, device=dev),
    )
    wp.launch(
        kslopes.solve_slopes_kernel,
        dim=shape,
        inputs=[
            model,
            int(iterations),
            int(min_valid),
            float(cond_limit),
            float(xtol),
            s.brightness,
            s.sigma,
            s.valid,
            s.sun,
            s.view,
            gain,
            background,
            slopes0,
            albedo0,
            *out,
        ],
        device=dev,
    )
    return out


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


def _gain_from_sums(
    sums: np.ndarray, gain0: np.ndarray, bg0: np.ndarray, fit_background: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Solve the (M, K) 2x2 weighted least-squares problems E = Lambda x + Phi, Phi >= 0 (float64).

    With ``fit_background=False`` Phi stays at ``bg0`` and Lambda alone is fitted.
    """
    s1, sx, sxx, se, sxe = (sums[..., i] for i in range(5))
    gain = np.array(gain0, dtype=np.float64, copy=True)
    bg = np.array(bg0, dtype=np.float64, copy=True)
    has = (s1 > 0) & (sxx > 0)
    det = sxx * s1 - sx * sx
    # x must vary over the map for Lambda and Phi to be separable
    sep = has & (det > 1e-9 * sxx * s1) & fit_background
    with np.errstate(divide="ignore", invalid="ignore"):
        lam2 = (s1 * sxe - sx * se) / det
        phi2 = (sxx * se - sx * sxe) / det
        phi_keep = np.maximum(bg, 0.0)
        lam_keep = (sxe - phi_keep * sx) / sxx
        lam0 = sxe / sxx
    phi = np.where(sep, phi2, phi_keep)
    lam = np.where(sep, lam2, lam_keep)
    neg = phi < 0
    phi = np.where(neg, 0.0, phi)
    lam = np.where(neg, lam0, lam)
    if not fit_background:
        phi, lam = bg, lam_keep
    gain = np.where(has, lam, gain)
    bg = np.where(has, phi, bg)
    return gain, bg


def _gain_sums(s: _Samples, slopes: wp.array, albedo: wp.array, ok: wp.array, model: wp.array) -> np.ndarray:
    sums = wp.zeros((s.m, s.k, 5), dtype=wp.float64, device=s.device)
    wp.launch(
        kslopes.gain_sums_kernel,
        dim=(s.m, s.k, s.p),
        inputs=[model, s.brightness, s.sigma, s.valid, s.sun, s.view, slopes, albedo, ok, sums],
        device=s.device,
    )
    return sums.numpy()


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
    mid = s.models(model)
    sums = _gain_sums(
        s,
        s.per_pixel_slopes(slopes, "slopes"),
        s.per_pixel(albedo, "albedo"),
        s.pixel_mask(pixel_mask, "pixel_mask"),
        mid,
    )
    g0 = np.broadcast_to(np.asarray(1.0 if gain0 is None else gain0, np.float64), (s.m, s.k))
    b0 = np.broadcast_to(np.asarray(0.0 if background0 is None else background0, np.float64), (s.m, s.k))
    gain, bg = _gain_from_sums(sums, g0, b0, fit_background)
    return s.out_images(gain), s.out_images(bg)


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
    """
    _check_options(iterations, min_valid, cond_limit)
    s = _Samples(brightness, sigma, valid, sun, view, device)
    mid = s.models(model)
    t0 = s.per_pixel_slopes(slopes0, "slopes0")
    a0 = s.per_pixel(albedo0, "albedo0")
    gain = np.array(np.broadcast_to(np.asarray(gain0, np.float64), (s.m, s.k)))
    bg = np.array(np.broadcast_to(np.asarray(background0, np.float64), (s.m, s.k)))
    if tilt not in ("nominal", "free"):
        raise SpcwarpError(f"tilt: expected 'nominal' or 'free', got {tilt!r}")
    opts = dict(model=mid, iterations=iterations, min_valid=min_valid, cond_limit=cond_limit, xtol=xtol)
    ok = wp.empty((s.m, s.p), dtype=wp.uint8, device=s.device)
    sums = wp.zeros((s.m, 2), dtype=wp.float64, device=s.device)

    def solve_and_normalise():
        nonlocal gain
        out = _solve(s, s.per_image(gain, "gain"), s.per_image(bg, "background"), t0, a0, **opts)
        wp.launch(kslopes.flags_ok_kernel, dim=(s.m, s.p), inputs=[out[2], ok], device=s.device)
        sums.zero_()
        wp.launch(kslopes.albedo_sum_kernel, dim=(s.m, s.p), inputs=[out[1], ok, sums], device=s.device)
        sm = sums.numpy()
        mean = np.where(sm[:, 1] > 0, sm[:, 0] / np.maximum(sm[:, 1], 1.0), 1.0)
        mean = np.where(mean > 0, mean, 1.0)
        factor = wp.array((1.0 / mean).astype(np.float32), dtype=wp.float32, device=s.device)
        wp.launch(kslopes.scale_albedo_kernel, dim=(s.m, s.p), inputs=[out[1], factor], device=s.device)
        gain = gain * mean[:, None]
        return out

    shifted = wp.empty((s.m, s.p), dtype=wp.vec2, device=s.device)
    tsum = wp.zeros((s.m, 3), dtype=wp.float64, device=s.device)
    for _ in range(int(rounds)):
        out = solve_and_normalise()
        t_fit = out[0]
        if tilt == "nominal":
            tsum.zero_()
            dim = (s.m, s.p)
            wp.launch(
                kslopes.slope_offset_sum_kernel, dim=dim, inputs=[out[0], t0, ok, tsum], device=s.device
            )
            wp.launch(kslopes.shift_slopes_kernel, dim=dim, inputs=[out[0], tsum, shifted], device=s.device)
            t_fit = shifted
        gain, bg = _gain_from_sums(_gain_sums(s, t_fit, out[1], ok, mid), gain, bg, fit_background)
    out = solve_and_normalise()
    return PhotometrySolution(_to_solution(s, out), s.out_images(gain), s.out_images(bg), int(rounds))


def predict_brightness(
    sun, view, slopes, albedo, gain, background, *, model: int | str = "gaskell", device: str | None = None
) -> np.ndarray:
    """Model brightness I_k = Lambda_k a R + Phi_k of every sample with the Warp kernel (float32).

    Parameters
    ----------
    sun : (M?, K, 3), view : (M?, K, N, N, 3), slopes : (M?, N, N, 2), albedo : (M?, N, N),
    gain, background : (M?, K); as in :func:`solve_slopes_albedo` (numpy)

    Returns
    -------
    (M?, K, N, N) float32 (numpy)
    """
    v = np.asarray(view)
    shape = v.shape[:-1]
    s = _Samples(
        np.zeros(shape, np.float32), np.ones(shape, np.float32), np.ones(shape, np.uint8), sun, view, device
    )
    out = wp.empty((s.m, s.k, s.p), dtype=wp.float32, device=s.device)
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
            out,
        ],
        device=s.device,
    )
    x = out.numpy().reshape(s.m, s.k, s.nr, s.nc)
    return x if s.had_m else x[0]


def sample_pass_bytes(m: int, k: int, n: int) -> int:
    """Bytes read by one pass of the solve kernel over the samples of M maps of N x N pixels, K images.

    Per sample: brightness and sigma (float32), valid (uint8) and view (3 float32) = 21 bytes. The
    kernel makes 2 + (accepted and rejected Gauss-Newton trials) passes per pixel (a count, the
    normal equations at the start, one per trial step), so ``(2 + iterations) * sample_pass_bytes``
    bounds the traffic of a solve that converges in ``iterations`` full steps; for bandwidth figures.
    """
    return int(m) * int(k) * int(n) * int(n) * 21


# --------------------------------------------------------------------------------------------------
# float64 numpy reference of the same algorithm
