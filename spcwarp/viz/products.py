"""PNG figures of the topography products (matplotlib, no display needed): DEM heights, the Laplacian of
heights, ortho-images, GTM slope / gravity maps and the GTM's uncovered cells.

DEM-like arrays follow the L-map array convention (pixel (i, j) is element ``[j + Q, i + Q]``; row 0
is drawn at the bottom so that u2 points up and u1 right); every function writes PNGs atomically.
The numbers come from :mod:`spcwarp.gtm.products` and :mod:`spcwarp.gtm.hrtm`.

Examples
--------
>>> import tempfile, pathlib
>>> import numpy as np
>>> from spcwarp.viz.products import laplacian_figure
>>> path = pathlib.Path(tempfile.mkdtemp()) / "lap.png"
>>> laplacian_figure(path, np.random.default_rng(0).normal(size=(9, 9)), scale=1.0)
>>> path.read_bytes()[:4] == b"\\x89PNG"
True
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from spcwarp.viz.figures import _extent, _hillshade, _pyplot, _robust_limits, _save

PRODUCT_FIGURES = ("heights.png", "laplacian.png")
"""Files :func:`dem_figures` writes."""


def dem_figure(
    path: str | os.PathLike, heights: np.ndarray, *, scale: float, valid=None, title: str = ""
) -> None:
    """Heights of a DEM (L-map or HRTM): shaded relief and colour-coded heights side by side.

    Parameters
    ----------
    path : PNG to write
    heights : (N, N) float, metres; scale : float, metres per pixel, keyword-only
    valid : (N, N) bool, optional, keyword-only (invalid pixels are greyed out)
    title : str, keyword-only
    """
    plt = _pyplot()
    h = np.asarray(heights, dtype=np.float64)
    v = np.ones(h.shape, bool) if valid is None else np.asarray(valid, bool)
    ext = _extent(h.shape[0], scale)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.6), dpi=110)
    a1.imshow(
        np.ma.masked_where(~v, _hillshade(h, scale)), origin="lower", extent=ext, cmap="gray", vmin=0, vmax=1
    )
    a1.set_title("shaded relief")
    lo, hi = _robust_limits(h, v)
    im = a2.imshow(np.ma.masked_where(~v, h), origin="lower", extent=ext, cmap="terrain", vmin=lo, vmax=hi)
    a2.set_title("height along u3, m")
    fig.colorbar(im, ax=a2, shrink=0.85, label="m")
    for a in (a1, a2):
        a.set_xlabel("x1 (u1, east), m")
        a.set_ylabel("x2 (u2, north), m")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)


def laplacian_figure(
    path: str | os.PathLike, lap: np.ndarray, *, scale: float, ok=None, title: str = ""
) -> None:
    """The Laplacian of heights (1/m; :func:`spcwarp.gtm.products.laplacian`), symmetric colour scale:
    craters (bowls, > 0) and boulders or rims (< 0) stand out."""
    plt = _pyplot()
    a = np.asarray(lap, dtype=np.float64)
    m = np.ones(a.shape, bool) if ok is None else np.asarray(ok, bool)
    lo, hi = _robust_limits(a, m)
    lim = max(abs(lo), abs(hi), 1e-12)
    fig, ax = plt.subplots(figsize=(5.6, 4.8), dpi=110)
    im = ax.imshow(np.ma.masked_where(~m, a), origin="lower", extent=_extent(a.shape[0], scale), cmap="RdBu_r",
                   vmin=-lim, vmax=lim)  # fmt: skip
    fig.colorbar(im, ax=ax, shrink=0.85, label="1/m")
    ax.set_title(title or "Laplacian of heights")
    ax.set_xlabel("x1, m")
    ax.set_ylabel("x2, m")
    fig.tight_layout()
    _save(fig, path)


def ortho_figure(
    path: str | os.PathLike, values: np.ndarray, *, scale: float, ok=None, title: str = ""
) -> None:
    """An ortho-image (:func:`spcwarp.gtm.products.ortho_image`) in map coordinates, grey scale."""
    plt = _pyplot()
    a = np.asarray(values, dtype=np.float64)
    m = np.ones(a.shape, bool) if ok is None else np.asarray(ok, bool)
    lo, hi = _robust_limits(a, m, pct=0.5)
    fig, ax = plt.subplots(figsize=(5.6, 4.8), dpi=110)
    ax.imshow(np.ma.masked_where(~m, a), origin="lower", extent=_extent(a.shape[0], scale), cmap="gray",
              vmin=lo, vmax=hi)  # fmt: skip
    ax.set_title(title or "ortho-image")
    ax.set_xlabel("x1, m")
    ax.set_ylabel("x2, m")
    fig.tight_layout()
    _save(fig, path)


def dem_figures(
    directory: str | os.PathLike, dem: Any, lap: np.ndarray, ok: np.ndarray, *, title: str = ""
) -> list[str]:
    """``heights.png`` and ``laplacian.png`` of a DEM (an LMap: ``heights``, ``valid``, ``scale``) and its
    Laplacian (``lap``, ``ok`` from :func:`spcwarp.gtm.products.laplacian`) into ``directory``; returns
    the file names (:data:`PRODUCT_FIGURES`)."""
    d = Path(directory)
    dem_figure(d / PRODUCT_FIGURES[0], dem.heights, scale=dem.scale, valid=dem.valid, title=title)
    laplacian_figure(
        d / PRODUCT_FIGURES[1], lap, scale=dem.scale, ok=ok, title=f"{title} Laplacian of heights".strip()
    )
    return list(PRODUCT_FIGURES)


def gtm_figures(
    directory: str | os.PathLike, surface: Any, *, uncovered=None, model=None, title: str = ""
) -> list[str]:
    """Slope and potential maps of a GTM (``slope.png``, ``potential.png``: :func:`spcwarp.viz.gravity.surface_figures`
    of a :class:`spcwarp.gtm.products.GTMSurface`) and, given the GTM's ``uncovered`` flags and its
    ``model``, ``uncovered.png``: where no L-map covered the model."""
    from spcwarp.viz.gravity import surface_figures

    d = Path(directory)
    files = surface_figures(d, surface.surface, surface.lon, surface.lat, title=title)
    if uncovered is not None and model is not None:
        plt = _pyplot()
        v = model.vectors.reshape(-1, 3)
        f = np.asarray(uncovered, bool).reshape(-1)
        r = np.linalg.norm(v, axis=1)
        lon = np.degrees(np.arctan2(v[:, 1], v[:, 0]))
        lat = np.degrees(np.arcsin(np.clip(v[:, 2] / r, -1, 1)))
        fig, ax = plt.subplots(figsize=(9, 4.8), dpi=110)
        ax.scatter(lon[~f], lat[~f], s=1, c="0.75", label="covered by L-maps")
        ax.scatter(lon[f], lat[f], s=2, c="crimson", label=f"uncovered ({int(f.sum())} labels)")
        ax.set_xlim(-180, 180)
        ax.set_ylim(-90, 90)
        ax.set_aspect("equal")
        ax.set_xlabel("longitude, degrees")
        ax.set_ylabel("latitude, degrees")
        ax.legend(loc="lower left", fontsize=8)
        ax.set_title(f"{title}GTM cells without L-map coverage (kept from the previous model)")
        fig.tight_layout()
        _save(fig, d / "uncovered.png")
        files.append("uncovered.png")
    return files
