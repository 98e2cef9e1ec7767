"""Rendered stereo pairs and red-cyan anaglyphs of a shape model (uses the renderer, :mod:`spcwarp.render`).

Two cameras look at ``target`` from ``distance`` metres along ``view``, separated by ``baseline_deg``
about the image's vertical axis (the parallax is horizontal, as the eyes see it); both are lit by the
same Sun, by default ``sun_phase_deg`` from the view towards image-left and up. The model is
ray-cast (:func:`spcwarp.render.raycast.render_radiance`, no sensor noise); the anaglyph puts the
left image in red and the right one in green and blue, on one common brightness scale.

Examples
--------
>>> import tempfile
>>> from spcwarp.core.shapemodel import ShapeModel
>>> from spcwarp.viz.stereo import stereo_figures
>>> files = stereo_figures(tempfile.mkdtemp(), ShapeModel.ellipsoid(8, 300.0, 200.0, 150.0), size=32, device="cpu")
>>> files
['left.png', 'right.png', 'anaglyph.png']
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from spcwarp.core.atomic import atomic_path
from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.mesh import TriangleMesh

STEREO_FILES = ("left.png", "right.png", "anaglyph.png")
"""Files :func:`stereo_figures` writes."""


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    return v * np.cos(angle) + np.cross(k, v) * np.sin(angle) + k * (k @ v) * (1 - np.cos(angle))


def stereo_cameras(
    target, view, distance: float, *, baseline_deg: float, size: int, fov_deg: float, up=(0.0, 0.0, 1.0)
) -> tuple[Camera, Camera]:
    """Left and right cameras ``distance`` metres from ``target`` along ``view``, ``baseline_deg`` apart.

    Returns
    -------
    (Camera, Camera), square images of ``size`` pixels over ``fov_deg`` degrees
    """
    t = np.asarray(target, dtype=np.float64)
    v = np.asarray(view, dtype=np.float64)
    if not np.linalg.norm(v) > 0 or not distance > 0:
        raise SpcwarpError("stereo: the view direction must be non-zero and the distance positive")
    v = v / np.linalg.norm(v)
    u = np.asarray(up, dtype=np.float64)
    if abs(u @ v) > 0.99:
        u = np.array([1.0, 0.0, 0.0]) if abs(v[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    vert = u - (u @ v) * v
    vert /= np.linalg.norm(vert)
    focal = 0.05
    pitch = 2 * focal * np.tan(np.radians(fov_deg) / 2) / size
    cams = []
    for sign in (-1.0, 1.0):  # left eye to image-left: positive rotation about "up" moves it right
        d = _rotate(v, vert, sign * np.radians(baseline_deg) / 2)
        cams.append(Camera.look_at(t + distance * d, t, up=vert, focal_length=focal, pixel_pitch=pitch,
                                   width=size, height=size))  # fmt: skip
    return cams[0], cams[1]


def stereo_pair(
    model: Any,
    *,
    target=None,
    view=None,
    distance: float | None = None,
    baseline_deg: float = 6.0,
    sun_phase_deg: float = 40.0,
    size: int = 512,
    device: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Render the left and right images of a stereo pair of a model.

    Parameters
    ----------
    model : ShapeModel, TriangleMesh (metres) or anything :meth:`TriangleMesh.coerce` accepts
    target : (3,) metres, keyword-only; default the vertex centroid
    view : (3,) direction from the target to the cameras, keyword-only; default +x
    distance : float, metres, keyword-only; default 4 x the largest vertex distance from the target
    baseline_deg : float, degrees between the two views, keyword-only
    sun_phase_deg : float, degrees between view and Sun, keyword-only
    size : int, pixels a side, keyword-only
    device : Warp device, keyword-only

    Returns
    -------
    left, right : (size, size) float32 radiance (albedo x reflectance, no sensor)
    """
    from spcwarp.render.raycast import render_radiance

    mesh = TriangleMesh.coerce(model)
    c = mesh.vertices.mean(axis=0) if target is None else np.asarray(target, dtype=np.float64)
    radius = float(np.linalg.norm(mesh.vertices - c, axis=1).max())
    dist = 4.0 * radius if distance is None else float(distance)
    v = np.array([1.0, 0.0, 0.0]) if view is None else np.asarray(view, dtype=np.float64)
    fov = 2.0 * np.degrees(np.arcsin(min(1.0, 1.15 * radius / dist)))
    left, right = stereo_cameras(c, v, dist, baseline_deg=baseline_deg, size=int(size), fov_deg=fov)
    up_img = -left.axes[1]
    side = -left.axes[0]
    vn = v / np.linalg.norm(v)
    sun = _rotate(vn, np.cross(vn, up_img + side), np.radians(sun_phase_deg))
    bvh = mesh.bvh(device, origin="center")
    out = []
    for cam in (left, right):
        r = render_radiance(bvh, cam, sun / np.linalg.norm(sun))
        out.append(r["radiance"].numpy())
    return out[0], out[1]


def anaglyph(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Red-cyan anaglyph: (H, W, 3) uint8 with red = left, green = blue = right (common scale).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.viz.stereo import anaglyph
    >>> a = anaglyph(np.ones((2, 2)), np.zeros((2, 2)))
    >>> a.shape, a[0, 0].tolist()
    ((2, 2, 3), [255, 0, 0])
    """
    a, b = np.asarray(left, np.float64), np.asarray(right, np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise SpcwarpError(f"anaglyph: two images of one 2-D shape needed, got {a.shape} and {b.shape}")
    vals = np.concatenate([a[np.isfinite(a)], b[np.isfinite(b)]])
    top = float(np.percentile(vals, 99.5)) if vals.size else 1.0
    top = top if top > 0 else 1.0

    def u8(x):
        return np.clip(np.nan_to_num(x / top) * 255.0 + 0.5, 0, 255).astype(np.uint8)

    return np.stack([u8(a), u8(b), u8(b)], axis=-1)


def _write_png(path: Path, rgb_or_grey: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        kw = {} if rgb_or_grey.ndim == 3 else {"cmap": "gray", "vmin": 0, "vmax": 255}
        plt.imsave(tmp, rgb_or_grey, format="png", **kw)


def stereo_figures(directory: str | os.PathLike, model: Any, **kwargs: Any) -> list[str]:
    """Write ``left.png``, ``right.png`` and ``anaglyph.png`` of ``model`` into ``directory``.

    Parameters
    ----------
    directory : existing folder
    model : as :func:`stereo_pair`; ``kwargs`` are passed to it

    Returns
    -------
    list of str, :data:`STEREO_FILES`
    """
    left, right = stereo_pair(model, **kwargs)
    ana = anaglyph(left, right)
    d = Path(directory)
    _write_png(d / STEREO_FILES[0], ana[..., 0])
    _write_png(d / STEREO_FILES[1], ana[..., 1])
    _write_png(d / STEREO_FILES[2], ana)
    return list(STEREO_FILES)
