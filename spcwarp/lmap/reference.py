"""Float64 numpy (and scipy) references of the L-map stages: extraction, brightness prediction, the per-pixel slope/albedo solve, the direct sparse solve of Eq. 5, and the host path of the outer iteration that the device loop replaced.

The production code never calls these; tests check the Warp kernels against them and benchmarks time them as baselines.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.photometry import model_id
from spcwarp.core.reference import reflectance_reference
from spcwarp.lmap.extract import (
    FLAG_OUT_OF_FRAME,
    FLAG_SATURATED,
    FLAG_UNLIT,
    FLAG_UNSEEN,
    Extraction,
    ExtractionSettings,
    ImageSelection,
    SelectionSettings,
    _noise_params,
    _subsamples,
    footprint_geometry,
)
from spcwarp.lmap.slopes import (
    FLAG_FEW_SAMPLES,
    FLAG_ILL_CONDITIONED,
    FLAG_NOT_CONVERGED,
    SlopeSolution,
    _check_options,
    _map_slopes,
    _model_ids,
    _predict_args,
)


def _bilinear_reference(image: np.ndarray, s: np.ndarray, l: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h, w = image.shape
    fx, fy = s - 0.5, l - 0.5
    x0, y0 = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
    wx, wy = fx - x0, fy - y0
    xa, xb = np.clip(x0, 0, w - 1), np.clip(x0 + 1, 0, w - 1)
    ya, yb = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
    v00, v01, v10, v11 = image[ya, xa], image[ya, xb], image[yb, xa], image[yb, xb]
    v = (1 - wy) * ((1 - wx) * v00 + wx * v01) + wy * ((1 - wx) * v10 + wx * v11)
    return v, np.maximum(np.maximum(v00, v01), np.maximum(v10, v11))


def extract_reference(
    lmap: LMap,
    images: Sequence[Any],
    indices: Sequence[int] | None = None,
    *,
    settings: ExtractionSettings | None = None,
) -> Extraction:
    """Float64 numpy reference of :func:`extract` without the visibility and shadow rays.

    Same footprint sampling, frame / cos i / cos e / saturation masks and noise model; the
    ``FLAG_HIDDEN`` and ``FLAG_SHADOWED`` bits are never set. For tests of the kernel.

    Parameters
    ----------
    lmap : LMap
    images : ``(image, meta)`` pairs
    indices : image indices (default all)
    settings : ExtractionSettings, optional

    Returns
    -------
    Extraction (float64 arrays where the kernel gives float32)
    """
    cfg = settings or ExtractionSettings()
    pairs = list(images)
    ix = list(range(len(pairs))) if indices is None else list(indices)
    n, s = lmap.size, lmap.scale
    x1, x2 = lmap.coordinates()
    t1, t2 = lmap.finite_difference_slopes()
    nrm = lmap.u3 - t1[..., None] * lmap.u1 - t2[..., None] * lmap.u2
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    P = lmap.local_points()
    out = {k: [] for k in ("b", "sg", "v", "f", "vw", "ph", "gsd", "ns")}
    from scipy.interpolate import RegularGridInterpolator

    grid = np.arange(n, dtype=np.float64)
    interp = RegularGridInterpolator((grid, grid), lmap.heights)
    for k in ix:
        img, meta = pairs[k]
        img = np.asarray(img, np.float64)
        cam = meta.camera
        step, area, gsd = footprint_geometry(lmap, cam)
        nsub = _subsamples(step, cfg)
        W = cam.position - lmap.center
        to_cam = W - P
        dist = np.linalg.norm(to_cam, axis=-1, keepdims=True)
        e = to_cam / dist
        sun = meta.sun_direction / np.linalg.norm(meta.sun_direction)
        mu0 = nrm @ sun
        mu = np.sum(nrm * e, axis=-1)
        flags = np.zeros((n, n), np.uint8)
        flags |= np.where(mu0 <= 0, FLAG_UNLIT, 0).astype(np.uint8)
        flags |= np.where(mu <= 0, FLAG_UNSEEN, 0).astype(np.uint8)
        acc = np.zeros((n, n))
        peak = np.zeros((n, n))
        inside = np.ones((n, n), bool)
        rows, cols = np.meshgrid(grid, grid, indexing="ij")
        for a in range(nsub):
            for b in range(nsub):
                du = (a + 0.5) / nsub - 0.5
                dv = (b + 0.5) / nsub - 0.5
                if nsub > 1:
                    hs = interp(np.stack([np.clip(rows + dv, 0, n - 1), np.clip(cols + du, 0, n - 1)], -1))
                else:
                    hs = lmap.heights
                ps = (
                    (x1 + du * s)[..., None] * lmap.u1
                    + (x2 + dv * s)[..., None] * lmap.u2
                    + hs[..., None] * lmap.u3
                )
                pix = cam.project(ps.reshape(-1, 3) + lmap.center).reshape(n, n, 3)
                ok = (
                    np.isfinite(pix[..., 0])
                    & (pix[..., 0] >= 0)
                    & (pix[..., 1] >= 0)
                    & (pix[..., 0] < cam.width)
                    & (pix[..., 1] < cam.height)
                )
                inside &= ok
                val, pk = _bilinear_reference(img, np.nan_to_num(pix[..., 0]), np.nan_to_num(pix[..., 1]))
                acc += np.where(ok, val, 0.0)
                peak = np.maximum(peak, np.where(ok, pk, 0.0))
        acc = np.where(inside, acc / nsub**2, 0.0)
        rv, ie, qv, mx = _noise_params(getattr(meta, "sensor", None))
        flags |= np.where(~inside, FLAG_OUT_OF_FRAME, 0).astype(np.uint8)
        flags |= np.where(inside & (peak >= mx), FLAG_SATURATED, 0).astype(np.uint8)
        scale = 1.0 / math.sqrt(max(1.0, area)) if nsub > 1 else 1.0
        out["b"].append(acc)
        out["sg"].append(np.sqrt(rv + np.maximum(acc, 0) * ie + qv) * scale)
        out["f"].append(flags)
        out["v"].append((flags == 0).astype(np.uint8))
        out["vw"].append(e @ lmap.axes.T)
        out["ph"].append(np.arccos(np.clip(e @ sun, -1, 1)))
        out["gsd"].append(gsd)
        out["ns"].append(nsub)
    metas = [pairs[k][1] for k in ix]
    return Extraction(
        image_indices=np.array(ix, np.int64),
        brightness=np.array(out["b"]).reshape(len(ix), n, n),
        sigma=np.array(out["sg"]).reshape(len(ix), n, n),
        valid=np.array(out["v"], np.uint8).reshape(len(ix), n, n),
        flags=np.array(out["f"], np.uint8).reshape(len(ix), n, n),
        sun=np.array(
            [lmap.axes @ (m.sun_direction / np.linalg.norm(m.sun_direction)) for m in metas]
        ).reshape(len(ix), 3),
        view=np.array(out["vw"]).reshape(len(ix), n, n, 3),
        phase=np.array(out["ph"]).reshape(len(ix), n, n),
        gsd=np.array(out["gsd"], np.float64),
        subsamples=np.array(out["ns"], np.int32),
        models=np.array([model_id(getattr(m, "photometric_model", "gaskell")) for m in metas], np.int32),
    )


def predict_brightness_reference(
    lmap: LMap,
    extraction: Extraction,
    gain: Any,
    background: Any,
    *,
    model: str | int | None = None,
    slopes: np.ndarray | None = None,
) -> np.ndarray:
    """Float64 numpy version of :func:`predict_brightness` (same arguments), for tests."""
    gain, background, models = _predict_args(extraction, gain, background, model)
    t1, t2 = _map_slopes(lmap, slopes)
    norm = np.sqrt(1 + t1**2 + t2**2)
    out = np.zeros(extraction.brightness.shape)
    for k in range(extraction.n_images):
        s = np.asarray(extraction.sun[k], np.float64)
        e = np.asarray(extraction.view[k], np.float64)
        mu0 = (s[2] - s[0] * t1 - s[1] * t2) / norm
        mu = (e[..., 2] - e[..., 0] * t1 - e[..., 1] * t2) / norm
        r = reflectance_reference(int(models[k]), mu0, mu, np.asarray(extraction.phase[k], np.float64))
        out[k] = gain[k] * lmap.albedo * r + background[k]
    return out


def _reflectance_per_image(models: np.ndarray, mu0, mu, alpha) -> np.ndarray:
    """reflectance_reference with an (M, K) model id per image on (M, K, P) arrays."""
    out = np.zeros(np.broadcast_shapes(np.shape(mu0), np.shape(mu), np.shape(alpha)))
    for mid in np.unique(models):
        sel = (models == mid)[..., None]
        out = np.where(sel, reflectance_reference(int(mid), mu0, mu, alpha), out)
    return out


def _partials_reference(model: np.ndarray, s: np.ndarray, e: np.ndarray, t: np.ndarray):
    """(R, dR/dt1, dR/dt2) in float64; dR/dmu0, dR/dmu by central differences of reflectance_reference.

    model: (M, K) ids, s: (M, K, 1, 3), e: (M, K, P, 3), t: (M, 1, P, 2) -> three (M, K, P) arrays.
    """
    refl = functools.partial(_reflectance_per_image, model)
    n = np.sqrt(1.0 + t[..., 0] ** 2 + t[..., 1] ** 2)
    mu0 = (s[..., 2] - s[..., 0] * t[..., 0] - s[..., 1] * t[..., 1]) / n
    mu = (e[..., 2] - e[..., 0] * t[..., 0] - e[..., 1] * t[..., 1]) / n
    alpha = np.arccos(np.clip(np.sum(s * e, axis=-1), -1.0, 1.0))
    ok = (mu0 > 0) & (mu > 0)
    r = refl(mu0, mu, alpha)
    hd = 1e-6
    # one-sided where a central step would cross mu = 0 (where R is cut off)
    a0 = np.maximum(mu0 - hd, 1e-300)
    a1 = np.maximum(mu - hd, 1e-300)
    d0 = (refl(mu0 + hd, mu, alpha) - refl(a0, mu, alpha)) / (mu0 + hd - a0)
    d1 = (refl(mu0, mu + hd, alpha) - refl(mu0, a1, alpha)) / (mu + hd - a1)
    d0 = np.where(ok, d0, 0.0)
    d1 = np.where(ok, d1, 0.0)
    r = np.where(ok, r, 0.0)
    out = [r]
    for comp in range(2):
        dmu0 = -(s[..., comp] + mu0 * t[..., comp] / n) / n
        dmu = -(e[..., comp] + mu * t[..., comp] / n) / n
        out.append(d0 * dmu0 + d1 * dmu)
    return out


def solve_slopes_albedo_reference(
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
) -> SlopeSolution:
    """Float64 numpy implementation of the same Gauss-Newton (same steps, halving, tests, flags).

    Arguments and result as :func:`solve_slopes_albedo` (numpy only; covariance float64). Partials of
    R are central differences of :func:`spcwarp.core.reference.reflectance_reference` (~1e-9 accurate), so
    the photometric formulas exist once. Meant as the test oracle: slow for large problems.
    """
    _check_options(iterations, min_valid, cond_limit)
    e_ = np.asarray(brightness, np.float64)
    had_m = e_.ndim == 4
    if not had_m:
        e_ = e_[None]
    m, k, nr, nc = e_.shape
    mid = _model_ids(model, m, k)
    p = nr * nc

    def full(x, natural, inner=()):
        a = np.asarray(x, np.float64)
        want = (m, *natural, *inner)
        a = np.broadcast_to(a, want) if (had_m or a.ndim == len(want)) else np.broadcast_to(a, want[1:])[None]
        return a

    E = e_.reshape(m, k, p)
    sg = full(sigma, (k, nr, nc)).reshape(m, k, p)
    vd = full(valid, (k, nr, nc)).reshape(m, k, p)
    sun_ = full(sun, (k,), (3,)).reshape(m, k, 1, 3)
    view_ = full(view, (k, nr, nc), (3,)).reshape(m, k, p, 3)
    lam = full(gain, (k,)).reshape(m, k, 1)
    phi = full(background, (k,)).reshape(m, k, 1)
    t0 = full(slopes0, (nr, nc), (2,)).reshape(m, p, 2)
    a0 = full(albedo0, (nr, nc)).reshape(m, p)

    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        use = (vd != 0) & np.isfinite(sg) & np.isfinite(E) & (sg > 0)
        W = np.where(use, 1.0 / np.where(use, sg, 1.0) ** 2, 0.0)
    Ez = np.where(use, E, 0.0)
    view_ = np.where(use[..., None], view_, 0.0)

    def chi2_at(t, a):
        r, _, _ = _partials_reference(mid, sun_, view_, t[:, None])
        res = Ez - (lam * a[:, None] * r + phi)
        return np.sum(W * res * res, axis=1)

    def normal(t, a):
        r, d1, d2 = _partials_reference(mid, sun_, view_, t[:, None])
        res = Ez - (lam * a[:, None] * r + phi)
        j = np.stack([lam * a[:, None] * d1, lam * a[:, None] * d2, lam * r], axis=-1)  # (m, k, p, 3)
        A = np.einsum("mkp,mkpi,mkpj->mpij", W, j, j)
        g = np.einsum("mkp,mkp,mkpi->mpi", W, res, j)
        return A, g, np.sum(W * res * res, axis=1)

    def scaled_inverse(A):
        dg = np.diagonal(A, axis1=-2, axis2=-1)
        good = np.all(dg > 0, axis=-1)
        d = 1.0 / np.sqrt(np.where(good[..., None], dg, 1.0))
        C = A * d[..., :, None] * d[..., None, :]
        det = np.linalg.det(C)
        good &= np.isfinite(det) & (det >= cond_limit)
        Cs = np.where(good[..., None, None], C, np.eye(3))
        inv = np.linalg.inv(Cs) * d[..., :, None] * d[..., None, :]
        return np.where(good[..., None, None], inv, 0.0), good

    n = use.sum(axis=1)
    few = n < min_valid
    t = t0.copy()
    a = a0.copy()
    A, g, chi = normal(t, a)
    active = ~few
    ill = np.zeros((m, p), bool)
    conv = np.zeros((m, p), bool)
    for _ in range(int(iterations)):
        if not active.any():
            break
        Ai, good = scaled_inverse(A)
        ill |= active & ~good
        active &= good
        delta = np.einsum("mpij,mpj->mpi", Ai, g)
        step = np.ones((m, p))
        acc = np.zeros((m, p), bool)
        tn, an = t.copy(), a.copy()
        pending = active.copy()
        for _ls in range(12):
            tt = t + step[..., None] * delta[..., :2]
            aa = a + step * delta[..., 2]
            chn = chi2_at(tt, aa)
            ok = pending & (aa > 0) & (chn <= chi)
            tn = np.where(ok[..., None], tt, tn)
            an = np.where(ok, aa, an)
            acc |= ok
            pending &= ~ok
            step = np.where(pending, step * 0.5, step)
        stuck = active & ~acc
        conv |= stuck
        active &= acc
        small = (
            (np.abs(step * delta[..., 0]) <= xtol)
            & (np.abs(step * delta[..., 1]) <= xtol)
            & (np.abs(step * delta[..., 2]) <= xtol * np.maximum(an, 1.0))
        )
        t = np.where(active[..., None], tn, t)
        a = np.where(active, an, a)
        A2, g2, chi2n = normal(t, a)
        A = np.where(active[..., None, None], A2, A)
        g = np.where(active[..., None], g2, g)
        chi = np.where(active, chi2n, chi)
        conv |= active & small
        active &= ~small
    Ai, good = scaled_inverse(A)
    ill |= ~few & ~good
    keep = few | ill
    flags = np.where(few, FLAG_FEW_SAMPLES, np.where(ill, FLAG_ILL_CONDITIONED, 0)).astype(np.uint8)
    flags |= np.where(~keep & ~conv, FLAG_NOT_CONVERGED, 0).astype(np.uint8)
    t = np.where(keep[..., None], t0, t)
    a = np.where(keep, a0, a)
    cov = np.where(keep[..., None, None], 0.0, Ai)
    chi2 = np.where(~keep & (n > 3), chi / np.maximum(n - 3, 1), 0.0)

    def shape(x, inner=()):
        x = x.reshape(m, nr, nc, *inner)
        return x if had_m else x[0]

    return SlopeSolution(
        shape(t, (2,)), shape(a), shape(flags), shape(n.astype(np.int32)), shape(cov, (3, 3)), shape(chi2)
    )


def assemble_system(
    slopes: np.ndarray, *, scale: float, h_c=None, w_c=0.0
) -> tuple[sp.csr_matrix, np.ndarray]:
    """Eq. 5 of one map as the sparse linear system A h = b (float64 numpy/scipy reference).

    Parameters
    ----------
    slopes : (N, N, 2) float, (t1, t2), element ``[j + Q, i + Q]``
    scale : float, metres per pixel
    h_c : None, float or (N, N) float, metres
    w_c : float or (N, N) float, >= 0

    Returns
    -------
    A : (N*N, N*N) scipy.sparse.csr_matrix, row/column index ``row * N + col``
    b : (N*N,) float64, metres
    """
    t = np.asarray(slopes, dtype=np.float64)
    if t.ndim != 3 or t.shape[-1] != 2:
        raise SpcwarpError(f"slopes: expected shape (N, N, 2), got {t.shape}")
    nr, nc = t.shape[:2]
    w = np.broadcast_to(np.asarray(w_c, dtype=np.float64), (nr, nc))
    hc = np.broadcast_to(np.asarray(0.0 if h_c is None else h_c, dtype=np.float64), (nr, nc))
    idx = np.arange(nr * nc).reshape(nr, nc)
    diag = w.copy()
    b = w * hc
    rows, cols = [], []
    # neighbour (dr, dc) and offset d = (dc * s, dr * s); the slope component along d
    for dr, dc, comp in ((0, 1, 0), (0, -1, 0), (1, 0, 1), (-1, 0, 1)):
        rs = slice(max(0, -dr), nr - max(0, dr))
        cs = slice(max(0, -dc), nc - max(0, dc))
        rq = slice(max(0, dr), nr - max(0, -dr))
        cq = slice(max(0, dc), nc - max(0, -dc))
        diag[rs, cs] += 1.0
        d = scale * (dc if comp == 0 else dr)
        b[rs, cs] -= d * 0.5 * (t[rs, cs, comp] + t[rq, cq, comp])
        rows.append(idx[rs, cs].ravel())
        cols.append(idx[rq, cq].ravel())
    rows = np.concatenate(rows)
    cols = np.concatenate(cols)
    n = nr * nc
    a = sp.coo_matrix((-np.ones(rows.size), (rows, cols)), shape=(n, n)) + sp.diags(diag.ravel())
    return a.tocsr(), b.ravel()


def solve_direct(slopes: np.ndarray, *, scale, h_c=None, w_c=0.0, h0=None) -> np.ndarray:
    """Direct sparse solve (``scipy.sparse.linalg.spsolve``) of Eq. 5 for one map or many.

    Where w_c = 0 over a whole map, one pixel is pinned and the solution then shifted so that its
    mean equals the mean of ``h0`` (0 when not given), as :func:`integrate_heights` does.

    Parameters
    ----------
    slopes : (N, N, 2) or (M, N, N, 2) float
    scale : float or (M,) float, metres per pixel
    h_c, w_c, h0 : as in :func:`integrate_heights` (numpy or scalars)

    Returns
    -------
    (N, N) or (M, N, N) float64 heights, metres
    """
    t = np.asarray(slopes, dtype=np.float64)
    one = t.ndim == 3
    if one:
        t = t[None]
    m, nr, nc = t.shape[:3]
    sc = np.broadcast_to(np.asarray(scale, dtype=np.float64), (m,))
    w = np.broadcast_to(np.asarray(w_c, dtype=np.float64), (m, nr, nc))
    hc = np.broadcast_to(np.asarray(0.0 if h_c is None else h_c, dtype=np.float64), (m, nr, nc))
    h0a = np.broadcast_to(np.asarray(0.0 if h0 is None else h0, dtype=np.float64), (m, nr, nc))
    out = np.empty((m, nr, nc))
    for k in range(m):
        a, b = assemble_system(t[k], scale=float(sc[k]), h_c=hc[k], w_c=w[k])
        singular = not np.any(w[k] > 0)
        if singular:
            a = a.tolil()
            a[0, :] = 0.0
            a[0, 0] = 1.0
            a = a.tocsr()
            b = b.copy()
            b[0] = 0.0
        h = spla.spsolve(a.tocsc(), b).reshape(nr, nc)
        if singular:
            h += h0a[k].mean() - h.mean()
        out[k] = h
    return out[0] if one else out


# --------------------------------------------------------------------------------------------------
# the host path of the outer iteration (before the device loop), for tests and benchmark baselines


def _pad_samples(exts: Sequence[Extraction], sigma_floor: float) -> dict[str, np.ndarray]:
    """Stack M extractions into (M, Kmax, ...) arrays (padding images are invalid); sigma floored."""
    m = len(exts)
    kmax = max(ex.n_images for ex in exts)
    n = exts[0].brightness.shape[-1]
    out = {
        "brightness": np.zeros((m, kmax, n, n), np.float32),
        "sigma": np.ones((m, kmax, n, n), np.float32),
        "valid": np.zeros((m, kmax, n, n), np.uint8),
        "sun": np.tile(np.array([0.0, 0.0, 1.0], np.float32), (m, kmax, 1)),
        "view": np.tile(np.array([0.0, 0.0, 1.0], np.float32), (m, kmax, n, n, 1)),
        "models": np.zeros((m, kmax), np.int32),
    }
    for i, ex in enumerate(exts):
        k = ex.n_images
        out["brightness"][i, :k] = ex.brightness
        out["sigma"][i, :k] = np.maximum(ex.sigma, sigma_floor)
        out["valid"][i, :k] = ex.valid
        sun = np.asarray(ex.sun, np.float32)
        out["sun"][i, :k] = sun / np.linalg.norm(sun, axis=-1, keepdims=True)
        out["view"][i, :k] = ex.view
        out["models"][i, :k] = ex.models
        if k:
            out["models"][i, k:] = ex.models[0]
    return out


def fill_unsolved_slopes_reference(slopes: np.ndarray, ok: np.ndarray, *, radius: int) -> np.ndarray:
    """Unsolved pixels take the mean slope of the solved pixels in their (2 r + 1)^2 window.

    The float64 reference of ``fill_unsolved_slopes_kernel`` (:attr:`MappingSettings.fill_unsolved`):
    solved pixels and unsolved ones without a solved pixel in the window are unchanged.

    Parameters
    ----------
    slopes : (M, N, N, 2) float, dimensionless (t1, t2)
    ok : (M, N, N) bool, solved pixels
    radius : int, keyword-only, window half-width in map pixels (>= 1)

    Returns
    -------
    (M, N, N, 2) float64

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.lmap.reference import fill_unsolved_slopes_reference
    >>> t = np.zeros((1, 3, 3, 2)); t[0, :, 0, 0] = 1.0; t[0, 1, 1] = 9.0
    >>> ok = np.ones((1, 3, 3), bool); ok[0, 1, 1] = False
    >>> fill_unsolved_slopes_reference(t, ok, radius=1)[0, 1, 1].tolist()  # 3 of the 8 have t1 = 1
    [0.375, 0.0]
    """
    t = np.asarray(slopes, np.float64)
    ok = np.asarray(ok, bool)
    m, n = ok.shape[0], ok.shape[1]
    w = np.pad(ok.astype(np.float64), ((0, 0), (radius, radius), (radius, radius)))
    tw = np.pad(t * ok[..., None], ((0, 0), (radius, radius), (radius, radius), (0, 0)))
    acc = np.zeros_like(t)
    cnt = np.zeros((m, n, n))
    for dr in range(2 * radius + 1):
        for dc in range(2 * radius + 1):
            acc += tw[:, dr : dr + n, dc : dc + n]
            cnt += w[:, dr : dr + n, dc : dc + n]
    fill = ~ok & (cnt > 0)
    out = t.copy()
    out[fill] = acc[fill] / cnt[fill][:, None]
    return out


def _solve_maps(
    smp: dict[str, np.ndarray],
    t_nom: np.ndarray,
    albedo: np.ndarray,
    gain: np.ndarray,
    background: np.ndarray,
    cfg: Any,
    device: str,
) -> dict[str, np.ndarray]:
    """The photometric solve of one outer iteration for M maps on host arrays (the host path).

    :func:`spcwarp.lmap.slopes.solve_photometry` from the nominal slopes and the previous albedo,
    then flagged pixels keep the nominal slopes and the previous albedo; the prediction and the
    residuals (in float32 numpy, as the host path did).

    Returns
    -------
    dict with slopes (M, N, N, 2), albedo (M, N, N), ok (M, N, N) bool, gain, background (M, Kmax),
    sigma_t (M, N, N), residual_rms (M,) in sigma units and residual_rms_dn (M,) over valid samples
    """
    from spcwarp.lmap.slopes import predict_brightness, solve_photometry

    sol = solve_photometry(
        smp["brightness"],
        smp["sigma"],
        smp["valid"],
        smp["sun"],
        smp["view"],
        t_nom,
        albedo,
        gain,
        background,
        model=smp["models"],
        rounds=cfg.gain_rounds,
        iterations=cfg.solve_iterations,
        fit_background=cfg.fit_background,
        device=device,
    )
    ps = sol.solution
    ok = np.asarray(ps.flags) == 0
    slopes = np.where(ok[..., None], np.asarray(ps.slopes, np.float64), t_nom)
    if getattr(cfg, "fill_unsolved", 0) > 0:
        slopes = fill_unsolved_slopes_reference(slopes, ok, radius=int(cfg.fill_unsolved))
    alb = np.where(ok, np.asarray(ps.albedo, np.float64), albedo)
    sig = np.asarray(ps.sigma, np.float64)
    sigma_t = np.where(ok, np.sqrt(0.5 * (sig[..., 0] ** 2 + sig[..., 1] ** 2)), np.inf)
    pred = predict_brightness(
        smp["sun"], smp["view"], slopes, alb, sol.gain, sol.background, model=smp["models"], device=device
    )
    v = smp["valid"] > 0
    d = np.where(v, smp["brightness"] - pred, 0.0)
    cnt = np.maximum(v.sum(axis=(1, 2, 3)), 1)
    rms_dn = np.sqrt((d**2).sum(axis=(1, 2, 3)) / cnt)
    rms = np.sqrt(((d / smp["sigma"]) ** 2).sum(axis=(1, 2, 3)) / cnt)
    return {
        "slopes": slopes,
        "albedo": alb,
        "ok": ok,
        "gain": np.asarray(sol.gain, np.float64),
        "background": np.asarray(sol.background, np.float64),
        "sigma_t": sigma_t,
        "residual_rms": rms,
        "residual_rms_dn": rms_dn,
    }


def _initial_gain(
    smp: dict[str, np.ndarray], t_nom: np.ndarray, albedo: np.ndarray, background: np.ndarray, device: str
) -> np.ndarray:
    """Lambda_k of the first iteration: fitted to the nominal slopes and albedo with Phi_k held at its prior."""
    from spcwarp.lmap.slopes import estimate_gain_background

    gain, _ = estimate_gain_background(
        smp["brightness"],
        smp["sigma"],
        smp["valid"],
        smp["sun"],
        smp["view"],
        t_nom,
        albedo,
        model=smp["models"],
        gain0=np.ones_like(background),
        background0=background,
        fit_background=False,
        device=device,
    )
    return np.asarray(gain, np.float64)


class HostLoopReference:
    """The outer iteration as it ran before the device loop: numpy state on the host, every stage's
    inputs uploaded and its outputs copied back (extraction to numpy :class:`Extraction`, padding,
    the photometric solve, the prediction and residuals, the integration, the BVH refit from host
    heights). Same arguments and results as :class:`spcwarp.lmap.loop.MapLoop`; for the equivalence
    tests and as the benchmark baseline.
    """

    def __init__(
        self,
        lmaps: Sequence[LMap],
        stack: Any,
        shape: Any,
        indices: Sequence[Sequence[int]],
        h_c: Sequence[np.ndarray],
        w_c: Sequence[np.ndarray],
        backgrounds: Sequence[np.ndarray],
        settings: Any,
        *,
        device: str,
        use_graphs: bool | None = None,
    ) -> None:
        from spcwarp.lmap.grid import MapSurface

        self.lmaps = list(lmaps)
        self.stack = stack
        self.shape = shape
        self.indices = [list(ix) for ix in indices]
        self.h_c = [np.asarray(h, np.float64) for h in h_c]
        self.w_c = [np.asarray(w, np.float64) for w in w_c]
        self.cfg = settings
        self.ext_cfg = settings.extraction if settings.extraction is not None else ExtractionSettings()
        self.device = device
        self.m = len(self.lmaps)
        self.surfaces = [MapSurface(lm, device=device) for lm in self.lmaps]
        self.heights = [lm.heights.copy() for lm in self.lmaps]
        self.albedo = [lm.albedo.copy() for lm in self.lmaps]
        self.gain: list[np.ndarray | None] = [None] * self.m
        self.background = [np.asarray(b, np.float64).copy() for b in backgrounds]
        self.ok: list[np.ndarray | None] = [None] * self.m
        self.slopes: list[np.ndarray | None] = [None] * self.m
        self.sigma_t: list[np.ndarray | None] = [None] * self.m
        self._active = np.ones(self.m, bool)
        self.iterations = 0

    def set_active(self, mask: np.ndarray) -> None:
        """Freeze the maps with ``mask[m] == False``."""
        self._active = np.asarray(mask, bool).copy()

    def iterate(self, stage_times: dict[str, float] | None = None) -> dict[str, np.ndarray]:
        """One outer iteration of the active maps by the host path (see :meth:`MapLoop.iterate`)."""
        import time

        from spcwarp.lmap.extract import extract_many
        from spcwarp.lmap.integrate import integrate_heights

        self.iterations += 1
        cfg, dev = self.cfg, self.device
        times = {} if stage_times is None else stage_times
        clock = [time.perf_counter()]

        def lap(name: str) -> None:
            import warp as wp

            if stage_times is not None:
                wp.synchronize_device(dev)
            now = time.perf_counter()
            times[name] = times.get(name, 0.0) + now - clock[0]
            clock[0] = now

        act = np.flatnonzero(self._active)
        current = [self.lmaps[i].replace(heights=self.heights[i], albedo=self.albedo[i]) for i in act]
        lap("host")
        exts = extract_many(
            current,
            self.stack,
            [self.indices[i] for i in act],
            shape=self.shape,
            surfaces=[self.surfaces[i] for i in act],
            settings=self.ext_cfg,
            device=dev,
        )
        lap("extract")
        kmax = max(ex.n_images for ex in exts)
        t_nom = np.stack([np.moveaxis(c.finite_difference_slopes(), 0, -1) for c in current])
        alb0 = np.stack([self.albedo[i] for i in act])
        gain0 = np.ones((len(act), kmax))
        bg0 = np.zeros((len(act), kmax))
        for r, i in enumerate(act):
            k = exts[r].n_images
            bg0[r, :k] = self.background[i]
            if self.gain[i] is not None:
                gain0[r, :k] = self.gain[i]
        smp = _pad_samples(exts, cfg.sigma_floor)
        lap("host")
        if self.iterations == 1:
            gain0 = _initial_gain(smp, t_nom, alb0, bg0, dev)
        sol = _solve_maps(smp, t_nom, alb0, gain0, bg0, cfg, dev)
        lap("solve")
        res = integrate_heights(
            sol["slopes"],
            scale=np.array([self.lmaps[i].scale for i in act]),
            h_c=np.stack([self.h_c[i] for i in act]),
            w_c=np.stack([self.w_c[i] for i in act]),
            h0=np.stack([self.heights[i] for i in act]),
            method=cfg.integration,
            tol=cfg.integration_tolerance,
            max_sweeps=cfg.integration_max_sweeps,
            device=dev,
        )
        lap("integrate")
        sweeps = res.cycles if cfg.integration == "multigrid" else res.sweeps
        new_h = np.asarray(res.heights, dtype=np.float64)
        out = {
            key: np.zeros(self.m, dt)
            for key, dt in (
                ("images", np.int64),
                ("residual_rms", np.float64),
                ("residual_rms_dn", np.float64),
                ("height_change_rms_gsd", np.float64),
                ("height_change_max_gsd", np.float64),
                ("integration_sweeps", np.int64),
                ("solved_fraction", np.float64),
            )
        }
        for r, i in enumerate(act):
            ex, lm = exts[r], self.lmaps[i]
            k = ex.n_images
            dh = np.abs(new_h[r] - self.heights[i]) / lm.scale
            self.heights[i] = new_h[r].copy()
            self.albedo[i] = sol["albedo"][r].copy()
            self.gain[i] = sol["gain"][r, :k].copy()
            self.background[i] = sol["background"][r, :k].copy()
            self.ok[i] = sol["ok"][r].copy()
            self.slopes[i] = np.moveaxis(sol["slopes"][r], -1, 0).copy()
            self.sigma_t[i] = sol["sigma_t"][r].copy()
            self.surfaces[i].update(self.heights[i])
            out["images"][i] = int(np.count_nonzero(ex.valid.reshape(k, -1).any(axis=1)))
            out["residual_rms"][i] = float(sol["residual_rms"][r])
            out["residual_rms_dn"][i] = float(sol["residual_rms_dn"][r])
            out["height_change_rms_gsd"][i] = float(np.sqrt(np.mean(dh**2)))
            out["height_change_max_gsd"][i] = float(dh.max())
            out["integration_sweeps"][i] = int(sweeps)
            out["solved_fraction"][i] = float(self.ok[i].mean())
        lap("refit")
        return out

    def final(self) -> list[dict[str, np.ndarray]]:
        """The final state of every map (see :meth:`MapLoop.final`)."""
        out = []
        for i, lm in enumerate(self.lmaps):
            ok = np.zeros((lm.size, lm.size), bool) if self.ok[i] is None else self.ok[i]
            sig = np.full((lm.size, lm.size), np.inf) if self.sigma_t[i] is None else self.sigma_t[i]
            slopes = (
                lm.finite_difference_slopes(self.heights[i]) if self.slopes[i] is None else self.slopes[i]
            )
            gain = np.ones(len(self.indices[i])) if self.gain[i] is None else self.gain[i]
            out.append(
                {
                    "heights": self.heights[i],
                    "albedo": self.albedo[i],
                    "ok": ok,
                    "sigma_t": sig,
                    "slopes": slopes,
                    "gain": gain,
                    "background": self.background[i],
                }
            )
        return out


def build_lmaps_reference(
    lmaps: Sequence[LMap],
    images: Any,
    shape: Any,
    *,
    h_c: Sequence[np.ndarray | None] | None = None,
    settings: Any = None,
    device: str | None = None,
) -> tuple[list[LMap], list]:
    """:func:`spcwarp.lmap.mapping.build_lmaps` driven by the host path (:class:`HostLoopReference`).

    Same arguments (``settings`` a MappingSettings) and results; for tests of the device loop.
    """
    from spcwarp.lmap.mapping import _build

    return _build(
        lmaps,
        images,
        shape,
        h_c=h_c,
        settings=settings,
        device=device,
        progress=False,
        loop_type=HostLoopReference,
    )


def select_images_reference(
    lmap: LMap, metas: Sequence[Any], settings: SelectionSettings | None = None
) -> list[ImageSelection]:
    """The per-image selection formula (one map, a Python loop over the images): the reference of
    :func:`spcwarp.lmap.extract.select_images` and :func:`spcwarp.lmap.extract.select_table`, which
    must give the same verdicts and the same float64 numbers bit for bit.

    Parameters
    ----------
    lmap : LMap
    metas : sequence of ImageMeta-like objects (or ``(image, meta)`` pairs)
    settings : SelectionSettings, optional

    Returns
    -------
    list of ImageSelection, one per image

    References
    ----------
    Gaskell et al. (2008), Eq. 1 and Eq. 3.
    """
    cfg = settings or SelectionSettings()
    out = []
    q, s = lmap.half_size, lmap.scale
    corners = [(0, 0), (-q, -q), (q, -q), (q, q), (-q, q)]
    pts = np.array(
        [
            lmap.center + i * s * lmap.u1 + j * s * lmap.u2 + lmap.heights[j + q, i + q] * lmap.u3
            for i, j in corners
        ]
    )
    if not cfg.full_coverage:
        pts = pts[:1]
    for k, meta in enumerate(metas):
        meta = meta[1] if isinstance(meta, tuple) else meta
        cam = meta.camera
        sun = np.asarray(meta.sun_direction, dtype=np.float64)
        sun = sun / np.linalg.norm(sun)
        to_cam = cam.position - lmap.center
        rng = float(np.linalg.norm(to_cam))
        e = to_cam / rng
        inc = math.degrees(math.acos(np.clip(sun @ lmap.u3, -1, 1)))
        emi = math.degrees(math.acos(np.clip(e @ lmap.u3, -1, 1)))
        pha = math.degrees(math.acos(np.clip(sun @ e, -1, 1)))
        gsd = rng * cam.ifov
        pix = cam.project(pts)
        m = cfg.margin_pixels
        reason = ""
        if np.any(~np.isfinite(pix[:, 0])):
            reason = "behind the camera"
        elif np.any(
            (pix[:, 0] < m) | (pix[:, 1] < m) | (pix[:, 0] > cam.width - m) | (pix[:, 1] > cam.height - m)
        ):
            reason = "out of frame" if cfg.full_coverage else "centre out of frame"
        elif inc >= 90:
            reason = f"unlit (incidence {inc:.1f} deg)"
        elif inc > cfg.max_incidence_deg:
            reason = f"incidence {inc:.1f} deg > {cfg.max_incidence_deg:g}"
        elif emi > cfg.max_emission_deg:
            reason = f"emission {emi:.1f} deg > {cfg.max_emission_deg:g}"
        elif gsd > s * cfg.resolution_factor:
            reason = f"too coarse (GSD {gsd:.4g} m > {cfg.resolution_factor:g} x scale {s:.4g} m)"
        elif gsd < s / cfg.resolution_factor:
            reason = f"too fine (GSD {gsd:.4g} m < scale {s:.4g} m / {cfg.resolution_factor:g})"
        out.append(ImageSelection(k, reason == "", reason, inc, emi, pha, gsd))
    return out
