"""Figures of the geometry solve (spcwarp.viz.geometry): valid PNGs of the stated size, NaN refused with
one clear error, empty inputs drawn as a note."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from spcwarp.core.errors import SpcwarpError
from spcwarp.viz.geometry import (
    CONVERGENCE_SIZE,
    DPI,
    LANDMARK_SIZE,
    RESIDUAL_SIZE,
    convergence_figure,
    landmark_error_figure,
    residual_vectors_figure,
)


def _png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    assert data[-8:-4] == b"IEND"  # complete
    return struct.unpack(">II", data[16:24])


def _expected(size) -> tuple[int, int]:
    return round(size[0] * DPI), round(size[1] * DPI)


def _no_temporaries(folder) -> None:
    assert [p.name for p in folder.iterdir() if "spcwarp-tmp" in p.name] == []


def test_residual_vectors(tmp_path):
    rng = np.random.default_rng(0)
    pred = rng.random((50, 2)) * [512, 384]
    meas = pred + rng.normal(0, 0.4, (50, 2))
    path = tmp_path / "res.png"
    scale = residual_vectors_figure(path, "Camera_0001", meas, pred, 512, 384)
    assert _png_size(path) == _expected(RESIDUAL_SIZE)
    assert scale in (10.0, 20.0, 50.0, 100.0)  # a 1-2-5 number
    assert residual_vectors_figure(path, "Camera_0001", meas, pred, 512, 384, scale=3.0) == 3.0
    empty = tmp_path / "empty.png"
    assert residual_vectors_figure(empty, "Camera_0002", np.zeros((0, 2)), [], 512, 384) == 1.0
    assert _png_size(empty) == _expected(RESIDUAL_SIZE)
    zero = tmp_path / "zero.png"
    assert residual_vectors_figure(zero, "Camera_0003", pred, pred, 512, 384) == 1.0  # no residual at all
    _no_temporaries(tmp_path)


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda m, p: (np.where(np.arange(10)[:, None] == 3, np.nan, m), p), "measured: must be finite"),
        (lambda m, p: (m, np.where(np.arange(10)[:, None] == 0, np.inf, p)), "predicted: must be finite"),
        (lambda m, p: (m[:5], p), "same shape"),
        (lambda m, p: (m[:, :1], p), r"measured: must have shape \(n, 2\)"),
    ],
)
def test_residual_vectors_refuses_bad_input(tmp_path, change, match):
    rng = np.random.default_rng(1)
    m, p = change(rng.random((10, 2)), rng.random((10, 2)))
    path = tmp_path / "bad.png"
    with pytest.raises(SpcwarpError, match=match) as info:
        residual_vectors_figure(path, "x", m, p, 64, 64)
    assert "\n" not in str(info.value) and not path.exists()


def test_residual_vectors_refuses_bad_size_and_scale(tmp_path):
    m = np.zeros((2, 2))
    with pytest.raises(SpcwarpError, match="width and height"):
        residual_vectors_figure(tmp_path / "a.png", "x", m, m, 0, 64)
    with pytest.raises(SpcwarpError, match="scale"):
        residual_vectors_figure(tmp_path / "a.png", "x", m, m, 64, 64, scale=float("nan"))
    assert not (tmp_path / "a.png").exists()


def test_landmark_errors(tmp_path):
    rng = np.random.default_rng(2)
    patch = np.column_stack([rng.uniform(-50, 50, (40, 2)), rng.normal(0, 1, 40)])
    err = np.abs(rng.normal(0, 0.3, 40))
    path = tmp_path / "lm.png"
    assert landmark_error_figure(path, patch, err, title="round 2") == "xy"
    assert _png_size(path) == _expected(LANDMARK_SIZE)
    u = rng.normal(size=(200, 3))
    body = 300.0 * u / np.linalg.norm(u, axis=1, keepdims=True)
    assert landmark_error_figure(path, body, None) == "lonlat"
    assert landmark_error_figure(path, body, np.zeros(200), view="xy") == "xy"
    assert _png_size(path) == _expected(LANDMARK_SIZE)
    empty = tmp_path / "none.png"
    assert landmark_error_figure(empty, np.zeros((0, 3)), np.zeros(0)) in ("xy", "lonlat")
    assert _png_size(empty) == _expected(LANDMARK_SIZE)
    _no_temporaries(tmp_path)


def test_landmark_errors_refuse_bad_input(tmp_path):
    xyz = np.ones((4, 3))
    path = tmp_path / "bad.png"
    for pos, err, match in [
        (np.where(np.arange(4)[:, None] == 1, np.nan, xyz), None, "positions: must be finite"),
        (xyz, np.array([0.1, np.nan, 0.2, 0.3]), "errors: must be finite"),
        (xyz, np.array([0.1, 0.2]), r"errors: must have shape \(4,\)"),
        (xyz, np.array([0.1, -0.2, 0.2, 0.3]), ">= 0"),
        (xyz[:, :2], None, "positions"),
    ]:
        with pytest.raises(SpcwarpError, match=match):
            landmark_error_figure(path, pos, err)
    with pytest.raises(SpcwarpError, match="view"):
        landmark_error_figure(path, xyz, None, view="side")
    assert not path.exists()


def test_convergence(tmp_path):
    rounds = [
        {
            "round": k,
            "camera_rms_px": 3.0 / k,
            "landmark_rms_m": 0.5**k,
            "truth_landmark_rms_m": 1.0 / k,
            "truth_camera_position_rms_m": 4.0 / k,
            "observations": 1000,
        }
        for k in range(1, 6)
    ]
    rounds[2]["landmark_rms_m"] = None  # a summary read back from the catalog: NaN became None
    rounds[3]["landmark_rms_m"] = 0.0
    path = tmp_path / "conv.png"
    drawn = convergence_figure(path, rounds)
    assert drawn == ["camera_rms_px", "landmark_rms_m", "truth_camera_position_rms_m", "truth_landmark_rms_m"]
    assert _png_size(path) == _expected(CONVERGENCE_SIZE)
    no_truth = [{"camera_rms_px": 1.0}, {"camera_rms_px": 0.5}]  # no round numbers: list index
    assert convergence_figure(path, no_truth) == ["camera_rms_px"]
    empty = tmp_path / "empty.png"
    assert convergence_figure(empty, []) == []
    assert _png_size(empty) == _expected(CONVERGENCE_SIZE)
    _no_temporaries(tmp_path)


def test_convergence_refuses_bad_values(tmp_path):
    path = tmp_path / "bad.png"
    with pytest.raises(SpcwarpError, match=r"rounds\[1\]\.camera_rms_px: must be finite"):
        convergence_figure(path, [{"camera_rms_px": 1.0}, {"camera_rms_px": float("nan")}])
    with pytest.raises(SpcwarpError, match=r"rounds\[0\]\.truth_landmark_rms_m: must be finite"):
        convergence_figure(path, [{"truth_landmark_rms_m": float("inf")}])
    with pytest.raises(SpcwarpError, match="must be a number"):
        convergence_figure(path, [{"landmark_rms_m": "0.1"}])
    with pytest.raises(SpcwarpError, match=r"rounds\[0\]: must be a dict"):
        convergence_figure(path, [3.0])
    with pytest.raises(SpcwarpError, match="round: must be an integer"):
        convergence_figure(path, [{"round": 1.5, "camera_rms_px": 1.0}])
    assert not path.exists()
