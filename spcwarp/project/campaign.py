"""L-maps from files on disk: a USD scene (for its global shape) and a folder of rendered images.

This is the one place where the solver meets the scene files: :mod:`spcwarp.lmap` itself reads no
file format and knows nothing of USD. ``spcwarp lmap build`` calls :func:`build_lmap_from_campaign`.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np

from spcwarp.core.lmaptype import LMap
from spcwarp.io.images import read_campaign
from spcwarp.lmap.mapping import History, MappingSettings, build_lmap, smooth_mesh


def build_lmap_from_campaign(
    scene_path: str | os.PathLike,
    images_dir: str | os.PathLike,
    center: np.ndarray,
    *,
    scale: float | None = None,
    half_size: int = 49,
    smooth_resolution: float | None = None,
    settings: MappingSettings | None = None,
    device: str | None = None,
    progress: bool = False,
    skip_bad: bool = False,
    warn: Callable[[str], None] | None = None,
) -> tuple[LMap, History, dict]:
    """One L-map from files: a scene (for its global shape) and a folder of rendered images.

    The scene's body mesh, smoothed by :func:`spcwarp.lmap.mapping.smooth_mesh` to ``smooth_resolution`` metres, is the
    constraining shape (h_c by rays along -u3) and the occluder outside the map; the full-resolution
    body is not used. The map is created on the smoothed shape at the surface point closest to
    ``center`` (:func:`spcwarp.lmap.grid.create_lmap`); the images and their geometry come from the
    sidecars in ``images_dir`` (:func:`spcwarp.io.images.read_campaign`: a sidecar that cannot be read is an
    error, or with ``skip_bad`` left out and counted).

    Parameters
    ----------
    scene_path : USD scene file
    images_dir : folder of images with JSON sidecars
    center : (3,) float, metres, body frame, a point near the wanted map centre
    scale : float, metres per pixel (default: the median GSD of the images at the map centre)
    half_size : int, Q
    smooth_resolution : float, metres (default 8 s)
    settings, device, progress : see :func:`spcwarp.lmap.mapping.build_lmap`
    skip_bad, warn : see :func:`spcwarp.io.images.read_campaign`

    Returns
    -------
    lmap, history, info (dict: ``scale_m``, ``smooth_resolution_m``, ``images`` total,
    ``skipped_sidecars`` count and ``skipped_sidecar_files``); the map's metadata records the
    skipped sidecars too.

    References
    ----------
    Gaskell et al. (2008), Eq. 1-5 (extraction, photometry, slopes and heights of one L-map).

    Examples
    --------
    A 13 x 13 map from four rendered images of a small terrain patch:

    >>> import pathlib, tempfile
    >>> from spcwarp.io.usd import write_scene
    >>> from spcwarp.project.campaign import build_lmap_from_campaign
    >>> from spcwarp.render.raycast import render_campaign
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> scene = make_scene("terrain", seed=0, size=40, resolution=1.0,
    ...                    campaign=Campaign(n_images=4, image_size=(32, 32), gsd_m=1.0))
    >>> scene_path = write_scene(scene, folder / "patch.usda")
    >>> images = render_campaign(scene_path, folder / "images", device="cpu", progress=False)
    >>> lmap, history, info = build_lmap_from_campaign(scene_path, images, [0.0, 0.0, 0.0], half_size=6,
    ...                                                device="cpu")
    >>> lmap.size, info["images"], round(info["scale_m"], 2), len(history.selected) >= 3
    (13, 4, 1.0, True)
    """
    from spcwarp.core.errors import SpcwarpError
    from spcwarp.core.mesh import TriangleMesh
    from spcwarp.io.usd import read_scene
    from spcwarp.lmap.grid import create_lmap

    scene = read_scene(scene_path)
    skipped: list[str] = []
    images = read_campaign(images_dir, skip_bad=skip_bad, warn=warn, skipped=skipped)
    center = np.asarray(center, dtype=np.float64).reshape(3)
    if scale is None:
        gsd = [np.linalg.norm(m.camera.position - center) * m.camera.ifov for _, m in images]
        scale = float(np.median(gsd))
    if not scale > 0:
        raise SpcwarpError(f"map scale must be positive (got {scale})")
    res = 8.0 * scale if smooth_resolution is None else float(smooth_resolution)
    body = scene.body
    smooth = TriangleMesh(smooth_mesh(body.vertices, body.triangles, resolution=res), body.triangles)
    try:
        lm0 = create_lmap(smooth, center, scale=scale, half_size=half_size, device=device)
    except SpcwarpError as exc:  # bad input only; anything else is a bug and propagates
        raise SpcwarpError(f"--center {center.tolist()}: {exc}") from exc
    lmap, history = build_lmap(lm0, images, smooth, settings=settings, device=device, progress=progress)
    meta = dict(lmap.metadata)
    meta.update(
        {
            "scene": str(scene_path),
            "images_dir": str(images_dir),
            "smooth_resolution_m": res,
            "skipped_sidecars": len(skipped),
            "skipped_sidecar_files": skipped,
        }
    )
    lmap = lmap.replace(metadata=meta)
    info = {
        "scale_m": float(scale),
        "smooth_resolution_m": res,
        "images": len(images),
        "skipped_sidecars": len(skipped),
        "skipped_sidecar_files": skipped,
    }
    return lmap, history, info
