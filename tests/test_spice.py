"""SPICE: a synthetic campaign written as kernels and read back, DSK type 2 round trips, bad input.

Acceptance (issue 12, item 3): a campaign written to SPICE kernels and read back gives the same cameras
to 1e-9 relative and the same Sun directions; a DSK written from a GTM and read back gives the same
plates. The campaigns here are a few 8 x 6 images with sidecars (no rendering needed: only geometry).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from faults import no_strays, one_error, run

from spcwarp.core.camera import Camera
from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.core.spin import Spin
from spcwarp.io.fits import FitsHeader, write_fits
from spcwarp.io.icq import write_icq
from spcwarp.io.images import ImageMeta, read_campaign, write_image
from spcwarp.io.jsonfile import read_json_object, write_json
from spcwarp.io.spice import (
    metakernel_files,
    read_dsk_shape,
    read_spice_geometry,
    spice_pool,
    write_campaign_kernels,
    write_dsk,
)

spiceypy = pytest.importorskip("spiceypy")

SPIN = Spin.from_ra_dec(33.0, -67.0, period_s=4.3 * 3600.0, phase_deg=20.0)
TIMES = [0.0, 600.0, 1300.0, 3700.0, 9000.0]
READ = dict(instrument="SPCWARP_CAMERA", body="SPCWARP_BODY")


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _views(seed: int = 0) -> tuple[list[Camera], np.ndarray, list[float]]:
    rng = np.random.default_rng(seed)
    cams, suns, dists = [], [], []
    for _ in TIMES:
        pos = rng.normal(size=3) * 3000.0 + np.array([8000.0, 0.0, 0.0])
        cams.append(Camera(pos, _random_rotation(rng), 0.35, 7.4e-6, 8, 6, (3.7, 2.9)))
        s = rng.normal(size=3)
        suns.append(s / np.linalg.norm(s))
        dists.append(float(rng.uniform(0.9, 3.0)))
    return cams, np.array(suns), dists


@pytest.fixture
def campaign(tmp_path) -> Path:
    """A nominal-style campaign folder: 5 sidecar images, a manifest with the body's rotation."""
    folder = tmp_path / "campaign"
    cams, suns, dists = _views()
    names = []
    for k, (cam, sun, d, t) in enumerate(zip(cams, suns, dists, TIMES, strict=True)):
        meta = ImageMeta(name=f"Camera_{k:04d}", time_s=t, camera=cam, sun_direction=sun, sun_distance_au=d)
        write_image(folder / f"{meta.name}.png", np.full((6, 8), k, np.uint16), meta)
        names.append(f"{meta.name}.png")
    manifest = {
        "format": "spcwarp-campaign",
        "version": 1,
        "images": names,
        "nominal": {"rotation": SPIN.to_dict()},
    }
    write_json(folder / "manifest.json", manifest, indent=1)
    return folder


def _assert_same_camera(a: Camera, b: Camera, tol: float = 1e-9) -> None:
    assert (a.width, a.height) == (b.width, b.height)
    assert np.linalg.norm(a.position - b.position) <= tol * np.linalg.norm(b.position)
    assert np.abs(a.axes - b.axes).max() <= tol
    for x, y in (
        (a.focal_length, b.focal_length),
        (a.pixel_pitch, b.pixel_pitch),
        *zip(a.principal_point, b.principal_point, strict=True),
    ):
        assert abs(x - y) <= tol * abs(y)


def test_campaign_round_trip_through_the_cli(campaign, tmp_path, capsys):
    kernels, out = tmp_path / "kernels", tmp_path / "spice"
    rc, _, err = run(capsys, "campaign", "to-spice", campaign, "--out", kernels)
    assert rc == 0, err
    marker = read_json_object(kernels / "kernels.json")
    assert marker["format"] == "spcwarp-spice-kernels" and len(marker["images"]) == len(TIMES)
    rc, _, err = run(capsys, "campaign", "from-spice", kernels / "campaign.tm", "--images", campaign,
                     "--instrument", "SPCWARP_CAMERA", "--body", "SPCWARP_BODY", "--out", out)  # fmt: skip
    assert rc == 0, err
    before = {m.name: m for _, m in read_campaign(campaign)}
    after = read_campaign(out)
    assert len(after) == len(before)
    worst = 0.0
    for image, meta in after:
        ref = before[meta.name]
        _assert_same_camera(meta.camera, ref.camera)
        worst = max(
            worst,
            np.linalg.norm(meta.camera.position - ref.camera.position) / np.linalg.norm(ref.camera.position),
        )
        assert np.abs(meta.sun_direction - ref.sun_direction).max() <= 1e-9
        assert abs(meta.sun_distance_au - ref.sun_distance_au) <= 1e-9 * ref.sun_distance_au
        assert meta.time_s == ref.time_s
        assert image[0, 0] == int(meta.name[-1])  # the images came along unchanged
    assert worst < 1e-12  # float64 rounding, far inside the 1e-9 of the acceptance
    no_strays(tmp_path)
    # the kernel folder is a spcwarp output: replaced only with --overwrite
    rc, _, err = run(capsys, "campaign", "to-spice", campaign, "--out", kernels)
    one_error(rc, err, "--overwrite")
    rc, _, err = run(capsys, "campaign", "to-spice", campaign, "--out", kernels, "--overwrite")
    assert rc == 0, err


def test_the_kernels_mean_what_they_say(tmp_path):
    """Not only self-consistent: the PCK body frame is the Spin, the SPK is R(t) W in J2000, the IK the camera."""
    cams, suns, dists = _views(1)
    files = write_campaign_kernels(tmp_path, cams, TIMES, suns, SPIN, sun_distances_au=dists)
    with spice_pool(metakernel_files(files["metakernel"])) as sp:
        for t, et, cam, sun, d in zip(TIMES, files["ets"], cams, suns, dists, strict=True):
            r = SPIN.rotation(t)
            assert np.abs(sp.pxform("J2000", "SPCWARP_BODY_FIXED", et) - r.T).max() < 1e-13
            pos, _ = sp.spkpos("SPCWARP_SC", et, "J2000", "NONE", "SPCWARP_BODY")
            assert np.linalg.norm(1000.0 * pos - r @ cam.position) < 1e-12 * np.linalg.norm(cam.position)
            sun_j2000, _ = sp.spkpos("SUN", et, "J2000", "NONE", "SPCWARP_BODY")
            assert np.linalg.norm(sun_j2000 / (d * 149597870.7) - r @ sun) < 1e-12
            assert np.abs(sp.pxform("SPCWARP_BODY_FIXED", "SPCWARP_CAMERA", et) - cam.axes).max() < 1e-12
        assert sp.gdpool("INS-999100_FOCAL_LENGTH", 0, 1)[0] == pytest.approx(350.0, rel=1e-15)
        assert sp.et2utc(files["ets"][0], "ISOC", 3) == "2025-01-01T00:00:00.000"
    assert spiceypy.ktotal("ALL") == 0  # the pool is cleared on exit


def test_read_options_utc_axes_and_a_moved_folder(tmp_path):
    cams, suns, _ = _views(2)
    files = write_campaign_kernels(tmp_path / "k", cams, TIMES, suns, SPIN)
    moved = tmp_path / "elsewhere"
    shutil.move(tmp_path / "k", moved)  # PATH_VALUES now points nowhere: found beside the meta-kernel
    a = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # a camera looking along -Z
    views = read_spice_geometry(moved / "campaign.tm", files["utc"], axes=a, **READ)
    for v, cam in zip(views, cams, strict=True):  # UTC strings with ns: positions to ~1e-9 s of motion
        assert np.abs(v.camera.axes - a @ cam.axes).max() < 1e-9
        assert np.linalg.norm(v.camera.position - cam.position) < 1e-6
    with pytest.raises(SpcwarpError, match="proper rotation"):
        read_spice_geometry(moved / "campaign.tm", files["ets"], axes=-np.eye(3), **READ)
    with pytest.raises(
        SpcwarpError, match=r"SPICE\(SPKINSUFFDATA\)|SPICE\(CKINSUFFDATA\)|insufficient|Insufficient"
    ):
        read_spice_geometry(moved / "campaign.tm", [files["ets"][-1] + 3600.0], **READ)
    with pytest.raises(SpcwarpError, match="NO_SUCH_CAMERA"):
        read_spice_geometry(
            moved / "campaign.tm", files["ets"], instrument="NO_SUCH_CAMERA", body="SPCWARP_BODY"
        )
    assert spiceypy.ktotal("ALL") == 0  # errors leave the pool clear too


def test_one_image_and_repeated_times(tmp_path):
    cams, suns, _ = _views(3)
    files = write_campaign_kernels(tmp_path / "one", cams[:1], [5.0], suns[:1], SPIN)
    (view,) = read_spice_geometry(files["metakernel"], files["ets"], **READ)
    _assert_same_camera(view.camera, cams[0], 1e-12)
    with pytest.raises(SpcwarpError, match="same time"):
        write_campaign_kernels(tmp_path / "two", cams[:2], [5.0, 5.0], suns[:2], SPIN)


def test_dsk_round_trip_gives_the_same_plates(tmp_path):
    model = ShapeModel.ellipsoid(6, 1.3, 0.9, 0.7, unit="km")
    path = write_dsk(tmp_path / "gtm.bds", model, body="EROS", frame="IAU_EROS")
    vertices, plates = read_dsk_shape(path, unit="km")
    mesh = model.to_mesh(unit="km")
    assert np.array_equal(plates, model.triangles())
    assert np.array_equal(vertices, mesh.vertices)  # stored as float64 km: exact
    v_m, _ = read_dsk_shape(path)
    assert np.allclose(v_m, 1000.0 * mesh.vertices, rtol=1e-15, atol=0)
    # a general triangle mesh (metres) too
    tet = (
        np.array([[0, 0, 0], [900.0, 0, 0], [0, 800.0, 0], [0, 0, 700.0]]),
        np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]),
    )
    v2, p2 = read_dsk_shape(write_dsk(tmp_path / "tet.bds", tet, body=2000433, frame="IAU_EROS"))
    assert np.array_equal(p2, tet[1]) and np.allclose(v2, tet[0], rtol=1e-15, atol=1e-12)


def test_to_spice_exports_the_gtm_as_a_dsk(campaign, tmp_path, capsys):
    model = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    icq = tmp_path / "gtm.icq"
    write_icq(model, icq)
    rc, _, err = run(
        capsys, "campaign", "to-spice", campaign, "--out", tmp_path / "k", "--shape", icq, "--unit", "km"
    )
    assert rc == 0, err
    vertices, plates = read_dsk_shape(tmp_path / "k" / "body.bds", unit="km")
    assert np.array_equal(plates, model.triangles())
    assert np.allclose(
        vertices, model.to_mesh(unit="km").vertices, rtol=1e-12, atol=0
    )  # through the ICQ text
    with spice_pool(metakernel_files(tmp_path / "k" / "campaign.tm")) as sp:  # listed and loadable
        assert sp.ktotal("DSK") == 1


def test_fits_images_without_sidecars_take_their_date_obs(tmp_path, capsys):
    cams, suns, _ = _views(4)
    files = write_campaign_kernels(tmp_path / "k", cams, TIMES, suns, SPIN)
    images = tmp_path / "fits"
    pixels = np.arange(48, dtype=np.uint16).reshape(6, 8)
    write_fits(images / "frame_b.fits", pixels, FitsHeader(date_obs=files["utc"][3], exposure_s=0.25))
    rc, _, err = run(capsys, "campaign", "from-spice", files["metakernel"], "--images", images,
                     "--instrument", "SPCWARP_CAMERA", "--body", "SPCWARP_BODY", "--out", tmp_path / "out")  # fmt: skip
    assert rc == 0, err
    ((image, meta),) = read_campaign(tmp_path / "out")
    assert meta.name == "frame_b" and meta.exposure_s == 0.25
    assert np.array_equal(image, pixels)  # upright, values unchanged
    assert meta.time_s == pytest.approx(TIMES[3], abs=1e-6)
    assert np.linalg.norm(meta.camera.position - cams[3].position) < 1e-6  # UTC to the nanosecond


def test_bad_input_is_one_clear_error(campaign, tmp_path, capsys):
    missing = tmp_path / "nowhere" / "campaign.tm"
    rc, _, err = run(capsys, "campaign", "from-spice", missing, "--images", campaign,
                     "--instrument", "SPCWARP_CAMERA", "--body", "SPCWARP_BODY", "--out", tmp_path / "o")  # fmt: skip
    one_error(rc, err, str(missing), "meta-kernel")
    bad = tmp_path / "bad.tm"
    bad.write_text("KPL/MK\n\\begindata\nKERNELS_TO_LOAD = ( 'gone/naif0012.tls' )\n\\begintext\n")
    rc, _, err = run(capsys, "campaign", "from-spice", bad, "--images", campaign,
                     "--instrument", "SPCWARP_CAMERA", "--body", "SPCWARP_BODY", "--out", tmp_path / "o")  # fmt: skip
    one_error(rc, err, str(bad), "gone/naif0012.tls")
    rc, _, err = run(capsys, "campaign", "to-spice", campaign, "--out", tmp_path / "k")
    assert rc == 0, err
    rc, _, err = run(capsys, "campaign", "from-spice", tmp_path / "k" / "campaign.tm", "--images", campaign,
                     "--instrument", "SPCWARP_CAMERA", "--body", "NOT_A_BODY", "--out", tmp_path / "o")  # fmt: skip
    one_error(rc, err, "--body", "NOT_A_BODY")
    rc, _, err = run(
        capsys, "campaign", "to-spice", campaign, "--out", tmp_path / "k2", "--epoch", "not a time"
    )
    one_error(rc, err, "not a time")
    assert not (tmp_path / "o").exists() and not (tmp_path / "k2").exists()
    no_strays(tmp_path)
    with pytest.raises(InputFileError, match="no such file"):
        read_dsk_shape(tmp_path / "none.bds")
    assert spiceypy.ktotal("ALL") == 0


def test_dsk_of_a_real_shape_model(shared_data, tmp_path):
    """Itokawa (Gaskell SPC model at q = 8, a closed mesh in km) through a DSK: the same plates."""
    from spcwarp.io.mesh import read_mesh

    mesh = read_mesh(shared_data / "itokawa" / "sbgat_itokawa_8.obj")
    pair = (np.asarray(mesh.vertices), np.asarray(mesh.faces))
    path = write_dsk(tmp_path / "itokawa.bds", pair, body="ITOKAWA", frame="IAU_ITOKAWA", unit="km")
    vertices, plates = read_dsk_shape(path, unit="km")
    assert plates.shape == (768, 3) and np.array_equal(plates, pair[1])
    assert np.array_equal(vertices, pair[0])
    with spice_pool() as sp:  # SPICE itself sees a closed body: a ray from +x towards the centre hits it
        handle = sp.dasopr(str(path))
        try:
            _, hit, found = sp.dskx02(handle, sp.dlabfs(handle), [10.0, 0.0, 0.0], [-1.0, 0.0, 0.0])
        finally:
            sp.dascls(handle)
    assert found and 0.1 < hit[0] < 0.4  # km: Itokawa's long semi-axis is ~0.27 km
