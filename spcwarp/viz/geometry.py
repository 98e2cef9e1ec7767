"""PNG figures of the geometry solve (matplotlib, no display needed): residual vectors, landmark errors, convergence.

Like :mod:`spcwarp.viz.figures`, every function takes plain numpy arrays and dicts (never the
solver's objects), refuses NaN and infinite inputs with one :class:`~spcwarp.core.errors.SpcwarpError`
line naming the argument, draws a placeholder note when there is nothing to draw, and writes one PNG
atomically at a fixed size (the ``*_SIZE`` constants, inches at 110 dots per inch). Pixel coordinates
follow docs/conventions.md: ``(sample, line)``, sample to the right, line down; positions are
body-frame metres.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from spcwarp.core.errors import SpcwarpError
from spcwarp.viz.figures import _pyplot, _save

DPI = 110
"""Dots per inch of every PNG (as :mod:`spcwarp.viz.figures`)."""

RESIDUAL_SIZE = (6.4, 5.6)
"""Figure size of :func:`residual_vectors_figure`, inches (704 x 616 pixels)."""

LANDMARK_SIZE = (7.2, 4.8)
"""Figure size of :func:`landmark_error_figure`, inches (792 x 528 pixels)."""

CONVERGENCE_SIZE = (10.8, 3.4)
"""Figure size of :func:`convergence_figure`, inches (1188 x 374 pixels)."""

CONVERGENCE_KEYS = {
    "camera_rms_px": "RMS image residual (pixels)",
    "landmark_rms_m": "RMS landmark correction (m)",
}
"""Keys of a round's dict that :func:`convergence_figure` draws in its first two panels, and their labels.
Every key that starts with ``truth_`` and ends with ``_m`` goes into the third panel (errors against
truth, metres), e.g. ``truth_landmark_rms_m``, ``truth_camera_position_rms_m``."""


def _finite(a: Any, shape: tuple, what: str) -> np.ndarray:
    """``a`` as float64 of ``shape`` (-1 for any length), finite everywhere, or one clear error."""
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise SpcwarpError(f"{what}: must be numbers") from None
    if arr.size == 0 and len(shape) > 1:
        arr = arr.reshape((0, *shape[1:]))
    if arr.ndim != len(shape) or any(s not in (-1, t) for s, t in zip(shape, arr.shape, strict=True)):
        want = (
            "("
            + ", ".join("n" if s == -1 else str(s) for s in shape)
            + ("," if len(shape) == 1 else "")
            + ")"
        )
        raise SpcwarpError(f"{what}: must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise SpcwarpError(f"{what}: must be finite (no NaN or inf); drop the missing rows first")
    return arr


def _nice(x: float) -> float:
    """The 1-2-5 number nearest below ``x`` (> 0)."""
    e = math.floor(math.log10(x))
    m = x / 10**e
    return (5.0 if m >= 5 else 2.0 if m >= 2 else 1.0) * 10**e


def _note(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=9, color="0.4")


def residual_vectors_figure(
    path: str | os.PathLike,
    image_name: str,
    measured: np.ndarray,
    predicted: np.ndarray,
    width: int,
    height: int,
    *,
    scale: float | None = None,
) -> float:
    """Residual vectors of one image: from each predicted landmark position towards the measured one.

    The vectors ``measured - predicted`` are drawn ``scale`` times longer than they are, inside the
    image frame (sample right, line down); the title gives their number, RMS length and the scale.

    Parameters
    ----------
    path : PNG file to write
    image_name : str, for the title
    measured : (n, 2) float, pixels, (sample, line) measured
    predicted : (n, 2) float, pixels, (sample, line) predicted from the current geometry
    width, height : int, image size in pixels
    scale : float > 0, keyword-only, optional
        Exaggeration of the vectors; default: the 1-2-5 number that draws the RMS residual as about
        5 % of the image diagonal (1 when there are no residuals).

    Returns
    -------
    float, the scale used

    Raises
    ------
    SpcwarpError
        On NaN or infinite coordinates, mismatched shapes or a bad size or scale.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.viz.geometry import residual_vectors_figure
    >>> predicted = np.random.default_rng(0).random((40, 2)) * [256, 192]
    >>> measured = predicted + [0.3, -0.1]  # a small shift of the whole image
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "residuals.png"
    >>> residual_vectors_figure(path, "Camera_0000", measured, predicted, 256, 192)
    50.0
    >>> path.read_bytes()[:4]
    b'\\x89PNG'
    """
    m = _finite(measured, (-1, 2), "measured")
    p = _finite(predicted, (-1, 2), "predicted")
    if m.shape != p.shape:
        raise SpcwarpError(f"measured and predicted must have the same shape, got {m.shape} and {p.shape}")
    if isinstance(width, bool) or isinstance(height, bool) or int(width) != width or int(height) != height:
        raise SpcwarpError(f"width and height must be whole pixels, got {width!r} x {height!r}")
    w, h = int(width), int(height)
    if w < 1 or h < 1:
        raise SpcwarpError(f"width and height must be >= 1 pixel, got {w} x {h}")
    r = m - p
    rms = float(np.sqrt((r * r).sum(axis=1).mean())) if len(r) else 0.0
    if scale is None:
        scale = _nice(0.05 * math.hypot(w, h) / rms) if rms > 0 else 1.0
    scale = float(scale)
    if not (math.isfinite(scale) and scale > 0):
        raise SpcwarpError(f"scale: must be a positive number, got {scale!r}")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=RESIDUAL_SIZE)
    ax.add_patch(plt.Rectangle((0, 0), w, h, fill=False, edgecolor="0.3", linewidth=1.0))
    if len(r):
        ax.plot(p[:, 0], p[:, 1], ".", color="0.5", markersize=3, label="predicted")
        ax.quiver(
            p[:, 0],
            p[:, 1],
            scale * r[:, 0],
            scale * r[:, 1],
            angles="xy",
            scale_units="xy",
            scale=1.0,
            color="tab:red",
            width=0.004,
            label="measured - predicted",
        )
        ax.legend(fontsize=7, loc="upper right")
        ax.set_title(f"{image_name}: {len(r)} residuals, RMS {rms:.3g} px (vectors x{scale:g})", fontsize=9)
    else:
        _note(ax, "no observations")
        ax.set_title(f"{image_name}: no residuals", fontsize=9)
    pad = 0.03 * max(w, h)
    ax.set_xlim(-pad, w + pad)
    ax.set_ylim(h + pad, -pad)  # line grows downwards
    ax.set_aspect("equal")
    ax.set_xlabel("sample (px)", fontsize=8)
    ax.set_ylabel("line (px)", fontsize=8)
    ax.tick_params(labelsize=7)
    fig.tight_layout()
    _save(fig, path)
    return scale


def _projection(xyz: np.ndarray, view: str) -> tuple[np.ndarray, np.ndarray, str, str, str]:
    if view == "auto":
        span = np.ptp(xyz, axis=0) if len(xyz) else np.zeros(3)
        view = "xy" if span[2] <= 0.25 * max(span[0], span[1], 1e-300) else "lonlat"
    if view == "xy":
        return xyz[:, 0], xyz[:, 1], "x (m)", "y (m)", "xy"
    if view == "lonlat":
        r = np.linalg.norm(xyz, axis=1)
        lon = np.degrees(np.arctan2(xyz[:, 1], xyz[:, 0]))
        lat = np.degrees(np.arcsin(np.clip(xyz[:, 2] / np.where(r > 0, r, 1.0), -1.0, 1.0)))
        return lon, lat, "east longitude (deg)", "latitude (deg)", "lonlat"
    raise SpcwarpError(f"view: must be 'auto', 'xy' or 'lonlat', got {view!r}")


def landmark_error_figure(
    path: str | os.PathLike,
    positions: np.ndarray,
    errors: np.ndarray | None,
    *,
    title: str = "",
    view: str = "auto",
) -> str:
    """Landmarks on a map of the body, coloured by their error (metres) when errors are given.

    Parameters
    ----------
    path : PNG file to write
    positions : (n, 3) float, metres, body frame
    errors : (n,) float >= 0, metres, or None (landmarks drawn in one colour)
    title : str, keyword-only
    view : ``"auto"``, ``"xy"`` or ``"lonlat"``, keyword-only
        The 2-D projection: ``"xy"`` seen from ``+z`` (a terrain patch), ``"lonlat"`` the
        longitude and latitude of the directions from the body-frame origin (a closed body);
        ``"auto"`` takes ``"xy"`` when the ``z`` spread is at most a quarter of the ``x, y`` spread.

    Returns
    -------
    str, the view drawn (``"xy"`` or ``"lonlat"``)

    Raises
    ------
    SpcwarpError
        On NaN or infinite values, negative errors or mismatched shapes.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.viz.geometry import landmark_error_figure
    >>> rng = np.random.default_rng(1)
    >>> xyz = np.column_stack([rng.uniform(-50, 50, (30, 2)), rng.normal(0, 1, 30)])  # a terrain patch
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "landmarks.png"
    >>> landmark_error_figure(path, xyz, np.abs(rng.normal(0, 0.2, 30)), title="round 3")
    'xy'
    """
    xyz = _finite(positions, (-1, 3), "positions")
    err = None
    if errors is not None:
        err = _finite(errors, (len(xyz),), "errors")
        if np.any(err < 0):
            raise SpcwarpError("errors: must be >= 0 metres (lengths of the error vectors)")
    u, v, xlabel, ylabel, view = _projection(xyz, view)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=LANDMARK_SIZE)
    n = len(xyz)
    size = float(np.clip(4000.0 / max(n, 1), 4.0, 60.0))
    head = title or "landmarks"
    if n == 0:
        _note(ax, "no landmarks")
        ax.set_title(f"{head}: none", fontsize=9)
    elif err is None:
        ax.scatter(u, v, s=size, color="tab:blue", edgecolors="none")
        ax.set_title(f"{head}: {n} landmarks", fontsize=9)
    else:
        hi = float(np.percentile(err, 99)) if err.max() > 0 else 1.0
        sc = ax.scatter(u, v, c=err, s=size, cmap="viridis", vmin=0.0, vmax=max(hi, 1e-12), edgecolors="none")
        fig.colorbar(sc, ax=ax, fraction=0.046, pad=0.04, label="error (m)").ax.tick_params(labelsize=7)
        rms = float(np.sqrt((err * err).mean()))
        ax.set_title(f"{head}: {n} landmarks, RMS error {rms:.3g} m, max {err.max():.3g} m", fontsize=9)
    if view == "lonlat":
        ax.set_xlim(-180, 180)
        ax.set_ylim(-90, 90)
        ax.set_xticks(range(-180, 181, 60))
        ax.set_yticks(range(-90, 91, 30))
    ax.set_aspect("equal" if view == "xy" else "auto")
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)
    return view


def _series(rounds: Sequence[Mapping[str, Any]], key: str) -> tuple[list[float], list[float]]:
    xs, ys = [], []
    for k, r in enumerate(rounds):
        value = r.get(key)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise SpcwarpError(f"rounds[{k}].{key}: must be a number or None, got {value!r}")
        if not math.isfinite(float(value)):
            raise SpcwarpError(f"rounds[{k}].{key}: must be finite, got {value!r} (use None when missing)")
        xs.append(float(r.get("round", k)))
        ys.append(max(float(value), 1e-12))
    return xs, ys


def convergence_figure(path: str | os.PathLike, rounds: Sequence[Mapping[str, Any]]) -> list[str]:
    """Convergence of the SPC rounds: image residuals, landmark corrections and, when known, truth errors.

    Three panels, log scale: ``camera_rms_px`` (RMS image residual of the geometry solve, pixels),
    ``landmark_rms_m`` (RMS landmark position correction of the round, metres) and every
    ``truth_*_m`` key (errors against truth, metres; the panel says so when there is none). Values
    that are missing or None are left out (a round summary read back from the catalog has None
    where the solve gave NaN); 0 is drawn at 1e-12.

    Parameters
    ----------
    path : PNG file to write
    rounds : list of dict, one per round: ``round`` (int; default the list index) and the keys above

    Returns
    -------
    list of str, the keys drawn

    Raises
    ------
    SpcwarpError
        On NaN, infinite or non-numeric values (naming the round and key).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.viz.geometry import convergence_figure
    >>> rounds = [{"round": k, "camera_rms_px": 2.0 / (k + 1), "landmark_rms_m": 0.5**k,
    ...            "truth_landmark_rms_m": 1.0 / (k + 1)} for k in range(1, 5)]
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "convergence.png"
    >>> convergence_figure(path, rounds)
    ['camera_rms_px', 'landmark_rms_m', 'truth_landmark_rms_m']
    """
    rounds = list(rounds)
    for k, r in enumerate(rounds):
        if not isinstance(r, Mapping):
            raise SpcwarpError(f"rounds[{k}]: must be a dict, got {type(r).__name__}")
        if "round" in r and (isinstance(r["round"], bool) or not isinstance(r["round"], (int, np.integer))):
            raise SpcwarpError(f"rounds[{k}].round: must be an integer, got {r['round']!r}")
    truth = sorted({key for r in rounds for key in r if key.startswith("truth_") and key.endswith("_m")})
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=CONVERGENCE_SIZE)
    drawn: list[str] = []
    panels = [
        (axes[0], ["camera_rms_px"], CONVERGENCE_KEYS["camera_rms_px"]),
        (axes[1], ["landmark_rms_m"], CONVERGENCE_KEYS["landmark_rms_m"]),
        (axes[2], truth, "error against truth (m)"),
    ]
    for ax, keys, label in panels:
        any_drawn = False
        for key in keys:
            xs, ys = _series(rounds, key)
            if xs:
                ax.semilogy(xs, ys, "o-", markersize=4, label=key if len(keys) > 1 or ax is axes[2] else None)
                drawn.append(key)
                any_drawn = True
        if not any_drawn:
            _note(ax, "no truth" if ax is axes[2] else ("no rounds yet" if not rounds else "not recorded"))
        elif ax is axes[2]:
            ax.legend(fontsize=7)
        ax.set_xlabel("round", fontsize=8)
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(which="both", labelsize=7)
        ax.grid(alpha=0.3, which="both")
        ax.xaxis.get_major_locator().set_params(integer=True)
    fig.tight_layout()
    _save(fig, path)
    return drawn
