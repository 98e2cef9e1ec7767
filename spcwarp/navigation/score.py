"""Scores of a navigation solution against the synthetic truth of its images (``spcwarp nav score``).

The only reader of the images' truth in the navigation stage: the true camera of each image
(``meta["truth"]`` of its sidecar, :func:`spcwarp.io.images.read_true_geometry`; an image without one is
its own truth) and its truth layers (``point``, ``visible``, ``range``). Positions are compared in the
body frame the solution is given in, which is the true one when the project's rotation model is.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from spcwarp.core.camera import Camera
from spcwarp.core.errors import InputFileError

__all__ = ["nav_cameras", "score_navigation"]

_POINTS = 400
"""Truth surface points per image for the pointing score (a seeded sample of the visible pixels)."""


def nav_cameras(records: list[dict], metas: list[Any]) -> list[Camera]:
    """The solved cameras of navigation records: their position and axes with the metadata's intrinsics.

    Parameters
    ----------
    records : list of dict, the ``images`` of a navigation file (``position_m``, ``axes``)
    metas : list of ImageMeta, the same images (focal length, pitch, size, principal point)

    Returns
    -------
    list of Camera (body frame)
    """
    import dataclasses

    out = []
    for r, m in zip(records, metas, strict=True):
        out.append(
            dataclasses.replace(
                m.camera,
                position=np.asarray(r["position_m"], dtype=np.float64),
                axes=np.asarray(r["axes"], dtype=np.float64),
            )
        )
    return out


def _rms(v: list[float]) -> float | None:
    a = np.asarray([x for x in v if x is not None and np.isfinite(x)], dtype=np.float64)
    return float(np.sqrt(np.mean(a**2))) if len(a) else None


def score_navigation(nav: dict, images_dir: str | os.PathLike) -> dict:
    """Position, pointing and LIDAR scores of a navigation solution against the images' truth.

    Parameters
    ----------
    nav : dict, a navigation file's content (``spcwarp nav solve``: ``images`` records)
    images_dir : the folder of the images (sidecars with ``meta.truth`` and truth layers)

    Returns
    -------
    dict: ``position_rms_m`` (RMS 3-D position error of the solved images), ``position_rms_frac``
    (RMS of each error over the true boresight range), ``pointing_rms_px`` (RMS over the solved images
    of each image's RMS displacement of true visible surface points between the solved and the true
    camera, :func:`spcwarp.project.score.camera_errors_px`), ``lidar_rms_m`` (RMS of predicted minus
    measured range), ``n_solved``, ``n_flagged``, ``start_position_rms_m`` (the nominal cameras'),
    and per image ``images``: ``name``, ``time_s``, ``solved``, ``position_error_m``,
    ``true_range_m``, ``pointing_error_px``, ``lidar_residual_m``, ``true_position_m``

    Raises
    ------
    InputFileError
        When an image of the solution has no sidecar in ``images_dir``.
    """
    from spcwarp.geometry.perturb import centre_range
    from spcwarp.io.images import read_meta, read_true_geometry, read_truth, sidecar_path
    from spcwarp.project.score import camera_errors_px

    folder = Path(images_dir)
    recs = list(nav.get("images", []))
    metas, trues, points, ranges = [], [], [], []
    rng = np.random.default_rng(0)
    for r in recs:
        side = sidecar_path(folder / f"{r['name']}.json")
        if not side.is_file():
            raise InputFileError(str(side), f"missing: the navigation solution has image {r['name']!r}")
        meta = read_meta(side)
        tg = read_true_geometry(side)
        true = meta.camera if tg is None else tg["camera"]
        layers = read_truth(side, layers=["point", "visible", "range"])
        pts = np.zeros((0, 3))
        if "point" in layers:
            p = np.asarray(layers["point"], dtype=np.float64).reshape(-1, 3)
            vis = np.all(np.isfinite(p), axis=1)
            if "visible" in layers:
                vis &= np.asarray(layers["visible"]).reshape(-1).astype(bool)
            idx = np.nonzero(vis)[0]
            if len(idx):
                pts = p[rng.choice(idx, size=min(_POINTS, len(idx)), replace=False)]
        rr = float("nan")
        if "range" in layers and np.asarray(layers["range"]).ndim == 2:
            rr = centre_range(np.asarray(layers["range"], dtype=np.float64), true.principal_point)
        metas.append(meta)
        trues.append(true)
        points.append(pts)
        ranges.append(rr)
    cams = nav_cameras(recs, metas)
    pointing = camera_errors_px(cams, trues, points) if recs else np.zeros(0)
    per = []
    pos_err, frac, point_err, lidar_res, start_err = [], [], [], [], []
    for k, r in enumerate(recs):
        e = float(np.linalg.norm(cams[k].position - trues[k].position))
        e0 = float(np.linalg.norm(metas[k].camera.position - trues[k].position))
        rng_true = ranges[k] if np.isfinite(ranges[k]) else None
        lres = None
        if r.get("predicted_range_m") is not None and r.get("lidar_range_m") is not None:
            lres = float(r["predicted_range_m"]) - float(r["lidar_range_m"])
        solved = bool(r.get("solved"))
        if solved:
            pos_err.append(e)
            if rng_true:
                frac.append(e / rng_true)
            point_err.append(float(pointing[k]) if np.isfinite(pointing[k]) else None)
            lidar_res.append(lres)
            start_err.append(e0)
        per.append(
            {
                "name": r["name"],
                "time_s": r.get("time_s"),
                "solved": solved,
                "position_error_m": e if solved else None,
                "start_position_error_m": e0,
                "true_range_m": rng_true,
                "pointing_error_px": float(pointing[k]) if solved and np.isfinite(pointing[k]) else None,
                "lidar_residual_m": lres if solved else None,
                "true_position_m": [float(v) for v in trues[k].position],
            }
        )
    return {
        "position_rms_m": _rms(pos_err),
        "position_rms_frac": _rms(frac),
        "pointing_rms_px": _rms(point_err),
        "lidar_rms_m": _rms(lidar_res),
        "n_solved": sum(1 for r in recs if r.get("solved")),
        "n_flagged": sum(1 for r in recs if not r.get("solved")),
        "start_position_rms_m": _rms(start_err),
        "images": per,
    }
