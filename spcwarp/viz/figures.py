"""PNG figures of L-maps (matplotlib, no display needed): heights, albedo, errors, data vs. model.

The figures follow the paper (Gaskell et al. 2008): Fig. 2 shows the extracted image patches of an
L-map next to the same views rendered from the solved map, Fig. 4 a map's heights and albedo.
Every function takes plain numpy arrays in the L-map array convention (map pixel (i, j) is element
``[j + Q, i + Q]``: rows along u2, columns along u1; row 0 is drawn at the bottom so that u2 points
up and u1 right) and writes one PNG atomically.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from spcwarp.core.atomic import atomic_path
from spcwarp.core.errors import SpcwarpError


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _extent(n: int, scale: float) -> list[float]:
    q = (n - 1) / 2.0
    return [(-q - 0.5) * scale, (q + 0.5) * scale, (-q - 0.5) * scale, (q + 0.5) * scale]


def _robust_limits(a: np.ndarray, mask: np.ndarray | None = None, pct: float = 1.0) -> tuple[float, float]:
    vals = a[mask] if mask is not None else a.ravel()
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        return 0.0, 1.0
    lo, hi = np.percentile(vals, [pct, 100.0 - pct])
    if hi <= lo:
        hi = lo + 1e-12
    return float(lo), float(hi)


def lmap_figure(
    path: str | os.PathLike,
    heights: np.ndarray,
    albedo: np.ndarray,
    *,
    scale: float,
    valid: np.ndarray | None = None,
    height_error: np.ndarray | None = None,
    truth_heights: np.ndarray | None = None,
    title: str = "",
) -> None:
    """Heights (shaded relief), albedo and, when given, truth heights and the height error map.

    Parameters
    ----------
    path : PNG file to write
    heights : (N, N) float, metres along u3
    albedo : (N, N) float, relative albedo (mean 1)
    scale : float, metres per map pixel (axes are labelled in metres)
    valid : (N, N) bool, optional; invalid pixels are greyed out
    height_error : (N, N) float, optional, metres (solved minus truth after mean/plane removal)
    truth_heights : (N, N) float, optional, metres
    title : str

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.viz.figures import lmap_figure
    >>> x = np.linspace(-4.0, 4.0, 9)
    >>> heights = -np.exp(-(x[None, :] ** 2 + x[:, None] ** 2) / 4.0)  # a small crater, 9 x 9 pixels
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "lmap.png"
    >>> lmap_figure(path, heights, np.ones((9, 9)), scale=0.5, height_error=0.01 * heights, title="L0001")
    >>> path.read_bytes()[:4]
    b'\\x89PNG'
    """
    plt = _pyplot()
    heights = np.asarray(heights, dtype=np.float64)
    albedo = np.asarray(albedo, dtype=np.float64)
    n = heights.shape[0]
    ext = _extent(n, scale)
    panels = [("heights (m)", heights, "terrain")]
    if truth_heights is not None:
        panels.append(("truth heights (m)", np.asarray(truth_heights, np.float64), "terrain"))
    panels.append(("relief (shaded)", _hillshade(heights, scale), "gray"))
    panels.append(("albedo (relative)", albedo, "gray"))
    if height_error is not None:
        panels.append(("height error (m)", np.asarray(height_error, np.float64), "RdBu_r"))
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.6), squeeze=False)
    mask = None if valid is None else np.asarray(valid, bool)
    for ax, (name, arr, cmap) in zip(axes[0], panels, strict=True):
        if cmap == "RdBu_r":
            lim = max(abs(v) for v in _robust_limits(arr, mask))
            vmin, vmax = -lim, lim
        elif name.startswith("truth") or name.startswith("heights"):
            vmin, vmax = _robust_limits(np.concatenate([p[1].ravel() for p in panels[:2]]), None, 0.5)
        else:
            vmin, vmax = _robust_limits(arr, mask)
        shown = np.ma.masked_array(arr, mask=~mask) if mask is not None else arr
        im = ax.imshow(shown, origin="lower", extent=ext, cmap=cmap, vmin=vmin, vmax=vmax)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("x1 (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04).ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("x2 (m)", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def comparison_figure(
    path: str | os.PathLike,
    extracted: np.ndarray,
    predicted: np.ndarray,
    *,
    valid: np.ndarray | None = None,
    labels: Sequence[str] | None = None,
    max_images: int = 8,
    title: str = "",
) -> None:
    """Extracted image patches (top row) next to the same views rendered from the solved map (bottom).

    Parameters
    ----------
    path : PNG file to write
    extracted : (K, N, N) float, ortho-rectified brightness E_k of each image on the map grid
    predicted : (K, N, N) float, I_k predicted from the solved heights and albedo
    valid : (K, N, N) bool, optional; invalid samples (out of frame, hidden, shadowed) drawn black
    labels : K strings, optional (image names)
    max_images : int, at most this many images (evenly chosen) are drawn

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.viz.figures import comparison_figure
    >>> extracted = np.random.default_rng(0).random((3, 9, 9))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "images.png"
    >>> comparison_figure(path, extracted, 0.9 * extracted, valid=extracted > 0.1, labels=["a", "b", "c"])
    >>> path.is_file()
    True
    """
    plt = _pyplot()
    extracted = np.asarray(extracted, np.float64)
    predicted = np.asarray(predicted, np.float64)
    k = extracted.shape[0]
    if k == 0:
        raise SpcwarpError("comparison_figure: no images to draw")
    pick = np.unique(np.linspace(0, k - 1, min(k, max_images)).round().astype(int))
    fig, axes = plt.subplots(2, len(pick), figsize=(2.2 * len(pick), 4.6), squeeze=False)
    cmap = plt.get_cmap("gray").with_extremes(bad="black")
    for col, kk in enumerate(pick):
        m = None if valid is None else np.asarray(valid[kk], bool)
        vmin, vmax = _robust_limits(extracted[kk], m if m is not None and m.any() else None)
        for row, arr in enumerate((extracted[kk], predicted[kk])):
            shown = np.where(m, arr, np.nan) if m is not None else arr
            ax = axes[row][col]
            ax.imshow(shown, origin="lower", cmap=cmap, vmin=vmin, vmax=vmax)
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title(labels[kk] if labels is not None else f"image {kk}", fontsize=7)
        axes[0][0].set_ylabel("extracted", fontsize=8)
        axes[1][0].set_ylabel("from map", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def history_figure(path: str | os.PathLike, histories: Sequence[dict], *, labels: Sequence[str]) -> None:
    """Convergence of the outer iteration: RMS brightness residual and RMS height change per iteration.

    Parameters
    ----------
    path : PNG file to write
    histories : list of ``History.to_dict()`` results
    labels : one name per history

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.viz.figures import history_figure
    >>> rows = [{"iteration": k, "residual_rms": 2.0 / (k + 1), "height_change_rms_gsd": 0.5**k} for k in range(4)]
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "convergence.png"
    >>> history_figure(path, [{"iterations": rows}], labels=["L0001"])
    >>> path.is_file()
    True
    """
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(8, 3.2))
    for hist, lab in zip(histories, labels, strict=True):
        its = [r["iteration"] for r in hist["iterations"]]
        a1.semilogy(its, [max(r["residual_rms"], 1e-12) for r in hist["iterations"]], "o-", label=lab)
        a2.semilogy(its, [max(r["height_change_rms_gsd"], 1e-12) for r in hist["iterations"]], "o-")
    a1.set_xlabel("iteration")
    a1.set_ylabel("RMS residual (sigma units)")
    a2.set_xlabel("iteration")
    a2.set_ylabel("RMS height change (map pixels)")
    a1.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)


def _hillshade(h: np.ndarray, scale: float, azimuth_deg: float = 315.0, elevation_deg: float = 35.0):
    gy, gx = np.gradient(h, scale)
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    s = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    norm = np.sqrt(1.0 + gx**2 + gy**2)
    return np.clip((-gx * s[0] - gy * s[1] + s[2]) / norm, 0.0, 1.0)


def _save(fig, path: str | os.PathLike) -> None:
    """Write ``fig`` as a PNG atomically; the figure is closed also when writing fails."""
    plt = _pyplot()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
