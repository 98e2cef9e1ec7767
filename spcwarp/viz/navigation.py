"""PNG figures of a navigation solution (matplotlib, no display needed): trajectory and ranges against time.

Like :mod:`spcwarp.viz.geometry`, the functions take plain dicts (a navigation file's content and the
scores of :func:`spcwarp.navigation.score.score_navigation`), draw a placeholder note when there is
nothing to draw, and write one PNG atomically at a fixed size (inches at 110 dots per inch).
"""

from __future__ import annotations

import os

import numpy as np

from spcwarp.viz.figures import _pyplot, _save

TRAJECTORY_SIZE = (10.8, 4.4)
"""Figure size of :func:`trajectory_figure`, inches."""

RANGES_SIZE = (8.8, 5.2)
"""Figure size of :func:`ranges_figure`, inches."""


def _f(v) -> float:
    return float("nan") if v is None else float(v)


def trajectory_figure(path: str | os.PathLike, nav: dict, scores: dict | None = None) -> None:
    """The solved positions (body frame, two projections) and, with scores, the true ones and the errors.

    Parameters
    ----------
    path : PNG to write
    nav : dict, a navigation file's content (``images`` with ``position_m``, ``solved``, ``time_s``)
    scores : dict, optional; :func:`~spcwarp.navigation.score.score_navigation` (true positions, errors)

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.viz.navigation import trajectory_figure
    >>> nav = {"images": [{"name": "a", "time_s": 0.0, "solved": True, "position_m": [1.0, 2.0, 3.0]},
    ...                   {"name": "b", "time_s": 9.0, "solved": False, "position_m": [0.0, 1.0, 2.0]}]}
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "trajectory.png"
    >>> trajectory_figure(p, nav); p.stat().st_size > 0
    True
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=TRAJECTORY_SIZE)
    recs = list(nav.get("images", []))
    pos = np.array([r["position_m"] for r in recs], dtype=np.float64).reshape(-1, 3)
    ok = np.array([bool(r.get("solved")) for r in recs], dtype=bool)
    t = np.array([_f(r.get("time_s")) for r in recs])
    per = {p["name"]: p for p in (scores or {}).get("images", [])}
    true = np.array(
        [per[r["name"]]["true_position_m"] if r["name"] in per else [np.nan] * 3 for r in recs],
        dtype=np.float64,
    ).reshape(-1, 3)
    for ax, (i, j, lab) in zip(axes[:2], ((0, 1, "x-y"), (0, 2, "x-z")), strict=True):
        if len(pos):
            if np.isfinite(true).any():
                ax.plot(true[:, i], true[:, j], "-", color="0.6", label="truth")
            ax.plot(pos[ok, i], pos[ok, j], "o", ms=4, label="solved")
            if (~ok).any():
                ax.plot(pos[~ok, i], pos[~ok, j], "x", color="r", label="flagged (nominal)")
            ax.plot([0], [0], "+", color="k", ms=10)
            ax.set_aspect("equal", adjustable="datalim")
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no images", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(f"positions, body frame ({lab}, m)", fontsize=9)
    ax = axes[2]
    err = np.array([_f(per.get(r["name"], {}).get("position_error_m")) for r in recs])
    sig = np.array([_f(r.get("sigma_position_m")) for r in recs])
    if np.isfinite(err).any() or np.isfinite(sig).any():
        ax.semilogy(t, err, "o-", ms=4, label="|error| (truth)")
        ax.semilogy(t, sig, "s--", ms=3, label="formal sigma")
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no position errors", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("time (s)")
    ax.set_title("position error and sigma (m)", fontsize=9)
    fig.tight_layout()
    _save(fig, path)


def ranges_figure(path: str | os.PathLike, nav: dict, scores: dict | None = None) -> None:
    """LIDAR and predicted ranges against time (top) and their difference (bottom).

    Parameters
    ----------
    path : PNG to write
    nav : dict, a navigation file's content (``lidar_range_m``, ``predicted_range_m``, ``time_s``)
    scores : dict, optional; adds the true boresight range

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.viz.navigation import ranges_figure
    >>> nav = {"images": [{"name": "a", "time_s": 0.0, "lidar_range_m": 800.0, "predicted_range_m": 801.0}]}
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "ranges.png"
    >>> ranges_figure(p, nav); p.stat().st_size > 0
    True
    """
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=RANGES_SIZE, sharex=True)
    recs = list(nav.get("images", []))
    t = np.array([_f(r.get("time_s")) for r in recs])
    lidar = np.array([_f(r.get("lidar_range_m")) for r in recs])
    pred = np.array([_f(r.get("predicted_range_m")) for r in recs])
    per = {p["name"]: p for p in (scores or {}).get("images", [])}
    true = np.array([_f(per.get(r["name"], {}).get("true_range_m")) for r in recs])
    if np.isfinite(lidar).any() or np.isfinite(pred).any():
        top.plot(t, lidar, "o", ms=4, label="LIDAR")
        top.plot(t, pred, "s", ms=3, mfc="none", label="predicted (solved state + shape)")
        if np.isfinite(true).any():
            top.plot(t, true, "-", color="0.6", label="truth")
        top.legend(fontsize=7)
        bottom.plot(t, pred - lidar, "o-", ms=4)
        bottom.axhline(0.0, color="0.5", lw=0.8)
    else:
        top.text(0.5, 0.5, "no ranges", ha="center", va="center", transform=top.transAxes)
    top.set_ylabel("range (m)")
    bottom.set_ylabel("predicted - LIDAR (m)")
    bottom.set_xlabel("time (s)")
    fig.tight_layout()
    _save(fig, path)
