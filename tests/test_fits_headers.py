"""FITS images with headers (spcwarp.io.fits): pixels and header values round-trip, rows in the order
the header says, the same orientation as the OpenImageIO path of spcwarp.io.images, SPICE quaternions."""

from __future__ import annotations

import numpy as np
import pytest

from spcwarp.core.camera import Camera
from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.io.fits import FitsHeader, matrix_to_quaternion, quaternion_to_matrix, read_fits, write_fits
from spcwarp.io.images import ImageMeta, read_image, write_image

fits = pytest.importorskip("astropy.io.fits")

CAMERA = Camera.look_at(
    [1234.5678901234567, -987.6543210987654, 4321.0],
    [0.0, 0.0, 0.0],
    focal_length=0.350001,
    pixel_pitch=7.4e-6,
    width=5,
    height=3,
    principal_point=(2.25, 1.75),
)
SUN = np.array([0.36, 0.48, 0.8])


@pytest.mark.parametrize("dtype", ["uint8", "int16", "uint16", "int32", "uint32", "float32", "float64"])
def test_pixels_and_header_round_trip(tmp_path, dtype):
    rng = np.random.default_rng(0)
    info = np.iinfo(dtype) if np.dtype(dtype).kind in "ui" else None
    image = (
        rng.integers(info.min, info.max, size=(3, 5), endpoint=True).astype(dtype)
        if info is not None
        else rng.normal(size=(3, 5)).astype(dtype)
    )
    header = FitsHeader.from_camera(
        CAMERA,
        SUN,
        date_obs="2025-03-04T05:06:07.123456",
        exposure_s=0.0125,
        instrument="SPCWARP_CAMERA",
        target="BENNU",
        body_frame="IAU_BENNU",
        extra={"FILTER": "PAN", "GAIN": 2.5},
    )
    path = write_fits(tmp_path / "img.fits", image, header)
    back, h = read_fits(path)
    assert back.dtype == np.dtype(dtype) and back.dtype.isnative
    assert np.array_equal(back, image)  # exactly, also the extremes of unsigned types (BZERO)
    assert (h.date_obs, h.exposure_s, h.instrument, h.target, h.body_frame) == (
        "2025-03-04T05:06:07.123456", 0.0125, "SPCWARP_CAMERA", "BENNU", "IAU_BENNU",
    )  # fmt: skip
    assert h.extra["FILTER"] == "PAN" and h.extra["GAIN"] == 2.5
    cam = h.camera(5, 3)
    assert np.linalg.norm(cam.position - CAMERA.position) <= 1e-15 * np.linalg.norm(CAMERA.position)
    assert np.abs(cam.axes - CAMERA.axes).max() < 1e-15
    assert cam.focal_length == CAMERA.focal_length and cam.pixel_pitch == CAMERA.pixel_pitch
    assert cam.principal_point == CAMERA.principal_point
    assert np.abs(h.sun_direction - SUN).max() < 1e-15


def test_rows_follow_the_header(tmp_path):
    image = np.arange(15, dtype=np.float32).reshape(3, 5)  # row 0 at the top
    up = write_fits(tmp_path / "up.fits", image)  # FITS convention: first stored row at the bottom
    assert np.array_equal(fits.getdata(up), np.flipud(image))
    assert fits.getheader(up)["ROWORDER"] == "BOTTOM-UP"
    down = write_fits(tmp_path / "down.fits", image, row_order="top-down")
    assert np.array_equal(fits.getdata(down), image)
    assert fits.getheader(down)["ROWORDER"] == "TOP-DOWN"
    for path in (up, down):
        back, h = read_fits(path)
        assert np.array_equal(back, image)
    assert read_fits(down)[1].row_order == "top-down"
    # a file of another tool without ROWORDER: the FITS convention, unless the caller says otherwise
    plain = tmp_path / "plain.fits"
    fits.PrimaryHDU(image).writeto(plain)
    assert np.array_equal(read_fits(plain)[0], np.flipud(image))
    assert np.array_equal(read_fits(plain, row_order="top-down")[0], image)
    # an explicit keyword of another tool is obeyed
    hdu = fits.PrimaryHDU(image)
    hdu.header["ROWORDER"] = "TOP-DOWN"
    hdu.writeto(tmp_path / "td.fits")
    assert np.array_equal(read_fits(tmp_path / "td.fits")[0], image)


def test_same_orientation_as_the_openimageio_path(tmp_path):
    image = np.arange(15, dtype=np.float32).reshape(3, 5)
    meta = ImageMeta(name="Camera_0000", time_s=0.0, camera=CAMERA, sun_direction=SUN)
    write_image(tmp_path / "Camera_0000.fits", image, meta)  # OpenImageIO writes the pixels
    mine, _ = read_fits(tmp_path / "Camera_0000.fits")
    theirs, _ = read_image(tmp_path / "Camera_0000.fits")
    assert np.array_equal(mine, image) and np.array_equal(theirs, image)
    write_fits(tmp_path / "b.fits", image)  # and OpenImageIO reads ours upright
    from spcwarp.io.images import _oiio_read

    assert np.array_equal(_oiio_read(tmp_path / "b.fits")[:, :, 0], image)


def test_quaternions_are_spice_quaternions():
    sp = pytest.importorskip("spiceypy")
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        m = np.asarray(sp.q2m(q))
        assert np.abs(quaternion_to_matrix(q) - m).max() < 1e-15
        mine = matrix_to_quaternion(m)
        theirs = np.asarray(sp.m2q(m))
        assert np.abs(mine - theirs * np.sign(theirs[0])).max() < 1e-14


def test_bad_files_and_values(tmp_path):
    (tmp_path / "text.fits").write_text("not a FITS file\n")
    with pytest.raises(InputFileError, match="text.fits"):
        read_fits(tmp_path / "text.fits")
    with pytest.raises(InputFileError, match="no such file"):
        read_fits(tmp_path / "none.fits")
    hdu = fits.PrimaryHDU(np.zeros((2, 2), np.float32))
    hdu.header["ROWORDER"] = "SIDEWAYS"
    hdu.writeto(tmp_path / "side.fits")
    with pytest.raises(InputFileError, match="ROWORDER"):
        read_fits(tmp_path / "side.fits")
    hdu = fits.PrimaryHDU(np.zeros((2, 2), np.float32))
    hdu.header["DATE-OBS"] = "yesterday"
    hdu.writeto(tmp_path / "date.fits")
    with pytest.raises(InputFileError, match="DATE-OBS"):
        read_fits(tmp_path / "date.fits")
    with pytest.raises(SpcwarpError, match="2-D"):
        write_fits(tmp_path / "cube.fits", np.zeros((2, 2, 2), np.float32))
    with pytest.raises(SpcwarpError, match="losslessly"):
        write_fits(tmp_path / "c.fits", np.zeros((2, 2), np.complex64))
    with pytest.raises(SpcwarpError, match="unit quaternion"):
        FitsHeader(quaternion=[1.0, 1.0, 0.0, 0.0])
    assert not list(tmp_path.glob(".*"))  # nothing half-written
