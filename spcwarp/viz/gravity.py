"""PNG figures of gravity products (matplotlib, no display needed): surface maps and the Bouguer anomaly map.

The surface maps (like Gaskell et al. 2008 Fig. 11-12) colour longitude and latitude of the vertex
directions from the body centre, interpolating linearly between vertices; the anomaly map (the
paper's Fig. 10) is an equirectangular lon/lat image in mGal. Every function takes the numbers from
:mod:`spcwarp.gravity` (by their attributes) and writes PNGs atomically; the tables beside them are
written by :mod:`spcwarp.io.gravityfiles`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from spcwarp.core.harmonicfield import MGAL
from spcwarp.viz.figures import _pyplot, _save

SURFACE_MAPS = ("potential.png", "slope.png")
"""The files :func:`surface_figures` writes."""


def _wrapped_triangulation(lon: np.ndarray, lat: np.ndarray):
    """Delaunay over (lon, lat) with the points near longitude +-180 repeated one turn over, so the map
    has no gap at the date line; a vertex at a pole is repeated along the pole's edge of the map.
    Returns the triangulation and the vertex index of each of its points."""
    from matplotlib.tri import Triangulation

    near = np.abs(lon) > 150.0
    plon = np.concatenate([lon, lon[near] - 360.0 * np.sign(lon[near])])
    plat = np.concatenate([lat, lat[near]])
    idx = np.concatenate([np.arange(len(lon)), np.nonzero(near)[0]])
    for pole in (90.0, -90.0):
        k = np.nonzero(np.abs(lat - pole) < 1e-9)[0]
        if len(k):
            extra = np.linspace(-200.0, 200.0, 21)
            plon = np.concatenate([plon, extra])
            plat = np.concatenate([plat, np.full(extra.size, pole)])
            idx = np.concatenate([idx, np.full(extra.size, k[0])])
    return Triangulation(plon, plat), idx


def surface_figures(
    directory: str | os.PathLike,
    surface: Any,
    lon: np.ndarray,
    lat: np.ndarray,
    *,
    title: str = "",
) -> list[str]:
    """Write ``potential.png`` (total potential, J/kg) and ``slope.png`` (degrees) into ``directory``.

    Parameters
    ----------
    directory : path of an existing directory (the temporary of
        :func:`spcwarp.core.atomic.output_directory`)
    surface : SurfaceGravity (:func:`spcwarp.gravity.cells.surface_gravity`): ``potential`` (n,) J/kg and
        ``slope`` (n,) degrees per distinct vertex
    lon, lat : (n,) float, degrees, of the vertex directions (:func:`spcwarp.gravity.cells.surface_lonlat`)
    title : str, keyword-only, figure title prefix

    Returns
    -------
    list of str, the file names written (:data:`SURFACE_MAPS`)

    Examples
    --------
    >>> import tempfile, types
    >>> import numpy as np
    >>> lon, lat = np.meshgrid(np.linspace(-170, 170, 8), np.linspace(-60, 60, 5))
    >>> s = types.SimpleNamespace(potential=lat.ravel() * 1.0, slope=np.abs(lon.ravel()) / 10)
    >>> surface_figures(tempfile.mkdtemp(), s, lon.ravel(), lat.ravel())
    ['potential.png', 'slope.png']
    """
    plt = _pyplot()
    d = Path(directory)
    t, idx = _wrapped_triangulation(np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64))
    files = []
    for name, values, label, cmap in (
        (SURFACE_MAPS[0], surface.potential, "total potential (gravity + rotation), J/kg", "viridis"),
        (SURFACE_MAPS[1], surface.slope, "slope relative to local gravity, degrees", "magma"),
    ):
        fig, ax = plt.subplots(figsize=(9, 4.8), dpi=110)
        im = ax.tripcolor(t, np.asarray(values)[idx], shading="gouraud", cmap=cmap)
        ax.set_xlim(-180, 180)
        ax.set_ylim(-90, 90)
        ax.set_xlabel("longitude of vertex direction, degrees")
        ax.set_ylabel("latitude, degrees")
        ax.set_title(f"{title}{label}")
        ax.set_aspect("equal")
        fig.colorbar(im, ax=ax, shrink=0.8, label=label.split(",")[-1].strip())
        fig.tight_layout()
        _save(fig, d / name)
        files.append(name)
    return files


def anomaly_figure(path: str | os.PathLike, amap: Any, *, title: str = "Bouguer anomaly") -> None:
    """PNG of a Bouguer anomaly map in mGal (equirectangular lon/lat), written atomically.

    Parameters
    ----------
    path : the PNG file
    amap : AnomalyMap (:func:`spcwarp.gravity.harmonics.bouguer_anomaly`): ``anomaly`` (nlat, nlon)
        m/s^2, ``radius`` metres, ``degree``
    title : str, keyword-only, title prefix

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.gravity.harmonics import AnomalyMap, sphere_grid
    >>> from spcwarp.viz.gravity import anomaly_figure
    >>> lon, lat, _ = sphere_grid(3000.0, step_deg=30.0)
    >>> g = 1e-5 * np.cos(np.radians(lat))[:, None] * np.ones(lon.size)  # up to 1 mGal
    >>> amap = AnomalyMap(lon=lon, lat=lat, radius=3000.0, measured=g, model=0.0 * g, degree=2)
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "anomaly.png"
    >>> anomaly_figure(path, amap)
    >>> path.read_bytes()[:4]
    b'\\x89PNG'
    """
    plt = _pyplot()
    a = amap.anomaly / MGAL
    lim = float(np.max(np.abs(a))) or 1.0
    fig, ax = plt.subplots(figsize=(8, 4.4))
    im = ax.imshow(
        a, origin="lower", extent=[-180, 180, -90, 90], cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="auto"
    )
    ax.set_xlabel("east longitude (deg)")
    ax.set_ylabel("latitude (deg)")
    ax.set_title(f"{title}, r = {amap.radius / 1e3:.4g} km, degree {amap.degree}")
    fig.colorbar(im, ax=ax, label="measured - homogeneous (mGal)")
    fig.tight_layout()
    _save(fig, path)
