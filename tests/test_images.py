"""Image files, sidecars and truth layers: lossless round trips, campaign reading, sensor model, errors."""

from __future__ import annotations

import json
from dataclasses import fields, replace

import numpy as np
import pytest

from spcwarp.core.camera import Camera
from spcwarp.core.errors import InputFileError
from spcwarp.io.images import (
    ImageMeta,
    SensorModel,
    read_campaign,
    read_image,
    read_image_raw,
    read_meta,
    read_truth,
    sidecar_path,
    write_image,
)

H, W = 7, 5


def _meta(name="img", t=1.5, **kw) -> ImageMeta:
    cam = Camera.look_at(
        [1234.5678901234, -3.25, 17.0],
        [0.1, 0.2, 0.3],
        focal_length=0.1234567,
        pixel_pitch=1.3e-5,
        width=W,
        height=H,
        principal_point=(2.4, 3.6),
    )
    s = np.array([0.3, -0.4, 0.5])
    return ImageMeta(
        name=name,
        time_s=t,
        camera=cam,
        sun_direction=s / np.linalg.norm(s),
        exposure_s=0.0123,
        photometric_model="lommel-seeliger",
        sensor=SensorModel(gain=1234.5, seed=99, bit_depth=14),
        time_code=t,
        sun_distance_au=1.324,
        extra={"scene": "x.usda", "supersample": 4},
        **kw,
    )


RNG = np.random.default_rng(7)
CASES = [
    ("png", RNG.integers(0, 65536, (H, W)).astype(np.uint16)),
    ("png", RNG.integers(0, 256, (H, W)).astype(np.uint8)),
    ("tif", RNG.integers(0, 65536, (H, W)).astype(np.uint16)),
    ("tiff", (RNG.random((H, W)) * 4000).astype(np.float32)),
    ("tif", RNG.random((H, W)) * 4000),
    ("exr", (RNG.random((H, W)) * 4000).astype(np.float32)),
    ("exr", (RNG.random((H, W)) * 4000).astype(np.float16)),
    ("fits", (RNG.random((H, W)) * 4000).astype(np.float32)),
    ("fits", RNG.random((H, W)) * 4000),
    ("fits", RNG.integers(0, 65536, (H, W)).astype(np.uint16)),
]


@pytest.mark.parametrize("ext,image", CASES, ids=[f"{e}-{a.dtype}" for e, a in CASES])
def test_image_round_trip_is_exact(tmp_path, ext, image):
    meta = _meta()
    p = tmp_path / f"img.{ext}"
    write_image(p, image, meta)
    img, m = read_image(p)
    assert img.dtype == np.float64 and img.shape == (H, W)
    assert np.array_equal(img, image.astype(np.float64))
    raw = read_image_raw(p)
    assert raw.dtype == image.dtype and np.array_equal(raw, image)
    assert m.to_dict() == meta.to_dict()
    for f in fields(ImageMeta):
        a, b = getattr(m, f.name), getattr(meta, f.name)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b)
        elif isinstance(a, Camera):
            assert np.array_equal(a.position, b.position) and np.array_equal(a.axes, b.axes)
            assert a.to_dict() == b.to_dict()
        else:
            assert a == b, f.name
    # reading through the sidecar path works too
    img2, _ = read_image(sidecar_path(p))
    assert np.array_equal(img2, img)


def test_pixel_orientation(tmp_path):
    """Row 0 is the top line: [row, col] order is kept by every format."""
    img = np.zeros((H, W), np.uint16)
    img[0, W - 1] = 1000
    img[H - 1, 0] = 2000
    for ext in ("png", "tif", "fits"):
        p = tmp_path / f"o.{ext}"
        write_image(p, img, _meta())
        back, _ = read_image(p)
        assert back[0, W - 1] == 1000 and back[H - 1, 0] == 2000


def test_truth_layers_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    truth = {
        "range": (rng.random((H, W)) * 1e4).astype(np.float32),
        "incidence": rng.random((H, W)).astype(np.float32),
        "normal": rng.normal(size=(H, W, 3)).astype(np.float32),
        "point": rng.normal(size=(H, W, 3)) * 1.7e6,  # float64: lunar radius, kept exactly
        "shadow": rng.random((H, W)) > 0.5,
        "visible": rng.random((H, W)) > 0.2,
        "albedo": rng.random((H, W)).astype(np.float16),
        "label": rng.integers(0, 65535, (H, W)).astype(np.uint16),
    }
    truth["range"][0, 0] = np.nan  # no surface
    for compress in (True, False):
        p = tmp_path / f"t{int(compress)}.tif"
        write_image(p, np.zeros((H, W), np.uint16), _meta(), truth=truth, compress=compress)
        back = read_truth(p)
        assert set(back) == set(truth)
        for k, v in truth.items():
            assert back[k].dtype == v.dtype and back[k].shape == v.shape, k
            assert np.array_equal(back[k], v, equal_nan=True), k


def test_read_campaign_sorted_and_filtered(tmp_path):
    for i, t in enumerate([30.0, 10.0, 20.0]):
        write_image(tmp_path / f"im{i}.png", np.full((H, W), i, np.uint16), _meta(f"im{i}", t))
    (tmp_path / "notes.json").write_text(json.dumps({"hello": 1}))  # not a sidecar: ignored
    items = read_campaign(tmp_path)
    assert [m.name for _, m in items] == ["im1", "im2", "im0"]
    (tmp_path / "broken.json").write_text("{")  # a sidecar that cannot be parsed is an error ...
    with pytest.raises(InputFileError, match=r"broken\.json: not valid JSON.*--skip-bad"):
        read_campaign(tmp_path)
    warned, skipped = [], []  # ... or, asked for, a counted warning
    items = read_campaign(tmp_path, skip_bad=True, warn=warned.append, skipped=skipped)
    assert [m.name for _, m in items] == ["im1", "im2", "im0"]
    assert skipped == [str(tmp_path / "broken.json")] and len(warned) == 1
    assert [img[0, 0] for img, _ in items] == [1.0, 2.0, 0.0]
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputFileError, match="no spcwarp images"):
        read_campaign(tmp_path / "empty")
    with pytest.raises(InputFileError, match="not a directory"):
        read_campaign(tmp_path / "none")


def test_write_rejects_lossy_or_wrong_input(tmp_path):
    meta = _meta()
    with pytest.raises(ValueError, match="losslessly"):
        write_image(tmp_path / "a.png", np.zeros((H, W), np.float32), meta)
    with pytest.raises(ValueError, match="losslessly"):
        write_image(tmp_path / "a.exr", np.zeros((H, W), np.uint16), meta)
    with pytest.raises(ValueError, match="does not match the camera"):
        write_image(tmp_path / "a.tif", np.zeros((H + 1, W), np.uint16), meta)
    with pytest.raises(ValueError, match="extension"):
        write_image(tmp_path / "a.jpg", np.zeros((H, W), np.uint8), meta)
    with pytest.raises(ValueError, match="truth layer"):
        write_image(tmp_path / "a.tif", np.zeros((H, W), np.uint16), meta, truth={"x": np.zeros((2, 2))})
    with pytest.raises(ValueError, match="dtype"):
        write_image(
            tmp_path / "a.tif", np.zeros((H, W), np.uint16), meta, truth={"x": np.zeros((H, W), np.int64)}
        )
    good = {"range": np.zeros((H, W), np.float32)}
    with pytest.raises(ValueError, match="truth layer"):
        write_image(
            tmp_path / "a.tif", np.zeros((H, W), np.uint16), meta, truth={**good, "x": np.zeros((2, 2))}
        )
    with pytest.raises(ValueError, match="JSON"):
        write_image(
            tmp_path / "a.tif", np.zeros((H, W), np.uint16), replace(meta, extra={"o": object()}), truth=good
        )
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_bad_files_raise_input_file_error(tmp_path):
    p = tmp_path / "a.png"
    write_image(p, np.zeros((H, W), np.uint16), _meta())
    sp = sidecar_path(p)
    good = sp.read_text()
    sp.write_text(good[:-20])
    with pytest.raises(InputFileError, match="not valid JSON") as ei:
        read_image(p)
    assert str(sp) in str(ei.value)
    d = json.loads(good)
    d["format"] = "other"
    sp.write_text(json.dumps(d))
    with pytest.raises(InputFileError, match="format"):
        read_image(p)
    d = json.loads(good)
    del d["meta"]["camera"]["axes"]
    sp.write_text(json.dumps(d))
    with pytest.raises(InputFileError, match="axes"):
        read_meta(p)
    d = json.loads(good)
    d["meta"]["camera"]["width"] = W + 1
    sp.write_text(json.dumps(d))
    with pytest.raises(InputFileError, match="disagrees"):
        read_image(p)
    sp.write_text(good)
    p.write_bytes(b"not a png at all")
    with pytest.raises(InputFileError, match="cannot"):
        read_image(p)
    sp.unlink()
    with pytest.raises(InputFileError, match="sidecar missing"):
        read_image(p)


def test_meta_validation():
    with pytest.raises(ValueError, match="unit"):
        ImageMeta("a", 0.0, _meta().camera, [0, 0, 2])
    with pytest.raises(ValueError, match="photometric"):
        ImageMeta("a", 0.0, _meta().camera, [0, 0, 1], photometric_model="hapke-ish")
    with pytest.raises(KeyError, match="unknown sensor"):
        SensorModel.from_dict({"gain": 1.0, "bogus": 2})
    with pytest.raises(ValueError, match=r"bit.depth.*\[0, 16\]"):
        SensorModel(bit_depth=17)
    with pytest.raises(ValueError, match="read.noise"):
        SensorModel(read_noise=-1)


def test_sensor_noise_statistics():
    """Mean and variance of the reference sensor match expected_dn and sigma (Poisson + Gaussian + rounding)."""
    s = SensorModel(gain=1000.0, background=30.0, read_noise=3.0, electrons_per_dn=4.0, bit_depth=16, seed=5)
    sig = np.full((400, 500), 0.45)
    img = s.apply_reference(sig).astype(np.float64)
    mu = s.expected_dn(0.45)
    sd = float(s.sigma(mu))
    n = img.size
    assert abs(img.mean() - mu) < 5 * sd / np.sqrt(n)
    assert img.std() == pytest.approx(sd, rel=5 * np.sqrt(2 / n) + 1e-3)
    assert np.array_equal(img, s.apply_reference(sig).astype(np.float64))  # same seed, same image
    assert not np.array_equal(img, s.apply_reference(sig, seed=6).astype(np.float64))
    # quantisation and clipping
    sat = SensorModel(gain=1e4, background=0.0, read_noise=0.0, electrons_per_dn=0.0, bit_depth=12)
    out = sat.apply_reference(np.array([[0.0, 0.1, 1.0]]))
    assert out.dtype == np.uint16 and out.tolist() == [[0, 1000, 4095]]
    flt = SensorModel(read_noise=0.0, electrons_per_dn=0.0, bit_depth=0, gain=2.0, background=0.5)
    out = flt.apply_reference(np.array([[0.25, 1.0]]))
    assert out.dtype == np.float32 and out.tolist() == [[1.0, 2.5]]
    assert float(flt.sigma(10.0)) == 0.0


def test_fits_rows_follow_the_fits_convention(tmp_path):
    """The first data row in a FITS file is the bottom image line (what FITS viewers expect)."""
    img = np.zeros((H, W), np.float32)
    img[0, :] = 1.0  # top line
    img[H - 1, :] = 2.0  # bottom line
    p = tmp_path / "f.fits"
    write_image(p, img, _meta())
    raw = p.read_bytes()
    header = raw[:2880].decode("ascii")
    assert "BITPIX  =                  -32" in header
    data = np.frombuffer(raw[2880 : 2880 + 4 * H * W], ">f4").reshape(H, W)
    assert np.array_equal(data, np.flipud(img))
