"""SPC working files (spcwarp.io.spc, spcconvert, spcreference): real SUMFILEs of other writers read
value for value, this project's writer byte for byte, the documented MAP layout, clear errors, and
the geometry conversions (SUMFILE <-> Camera, MAP <-> LMap)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from spcwarp.core.camera import Camera
from spcwarp.core.errors import InputFileError
from spcwarp.core.lmaptype import LMap
from spcwarp.io.spc import (
    LmkFile,
    LmrkList,
    MapFile,
    NomFile,
    PictList,
    SumFile,
    map_file_size,
    parse_number,
    spc_info,
)
from spcwarp.io.spcconvert import (
    camera_to_sum,
    lmap_to_map,
    map_to_lmap,
    sum_to_camera,
    sum_to_meta,
    utc_to_seconds,
    with_pose,
)
from spcwarp.io.spcreference import sum_project

HAYABUSA = "spc/hayabusa/N2395699394.SUM"
OSIRIS = "spc/osiris-rex/M605862153F5.SUM"


def _numbers(line: str, n: int) -> list[float]:
    """The first ``n`` fields of a line read independently of the reader (Python float, D -> E)."""
    return [float(t.replace("D", "E").replace("d", "e")) for t in line.split()[:n]]


# -- real files of other writers ------------------------------------------------------------------
@pytest.mark.parametrize("rel", [HAYABUSA, OSIRIS])
def test_real_sumfile_values_match_the_file_text(shared_data, rel):
    path = shared_data / rel
    text = path.read_text().splitlines()
    s = SumFile.read(path)
    assert s.name == text[0].strip()
    assert s.utc == text[1].strip()
    assert [s.npx, s.nln, s.t1, s.t2] == [int(v) for v in text[2].split()[:4]]
    assert [s.mmfl, *s.ctr] == _numbers(text[3], 3)
    for k, key in enumerate(("scobj", "cx", "cy", "cz", "sz")):
        assert list(getattr(s, key)) == _numbers(text[4 + k], 3), key
    assert list(s.kmat) == _numbers(text[9], 6)
    assert list(s.distortion) == _numbers(text[10], 4)
    assert list(s.sigma_vso) == _numbers(text[11], 3)
    assert list(s.sigma_ptg) == _numbers(text[12], 3)
    assert s.sigma_vso != s.sigma_ptg  # a reader that takes one line for the other fails here
    i_lm, i_limb, i_end = (
        [i for i, t in enumerate(text) if t.strip() == k][0] for k in ("LANDMARKS", "LIMB FITS", "END FILE")
    )
    rows = [t.split() for t in text[i_lm + 1 : i_limb]]
    assert s.landmarks == [(r[0], float(r[1]), float(r[2])) for r in rows]
    limbs = [t.split() for t in text[i_limb + 1 : i_end]]
    assert s.limbs == [(r[0], float(r[1]), float(r[2]), float(r[3])) for r in limbs]


def test_real_sumfiles_known_values(shared_data):
    h = SumFile.read(shared_data / HAYABUSA)
    assert (h.name, h.npx, h.nln, h.t1, h.t2) == ("N2395699394", 1024, 1024, 10, 255)
    assert h.mmfl == 120.4711641 and h.ctr == (512.5, 512.5)  # an E-exponent line
    assert h.scobj == (-13.70861202, 12.34494052, -0.4173827993)  # a D-exponent line
    assert h.kmat == (83.33333, 0.0, 0.0, 0.0, 83.33333, 0.0)
    assert h.sigma_vso[0] == 0.8791206897e-03 and h.sigma_ptg[2] == 0.8337949617e-03
    assert len(h.landmarks) == 14 and len(h.limbs) == 68
    assert h.landmarks[0] == ("DN0001", 534.39, 458.93) and h.landmarks[-1] == ("FP0002", 490.63, 505.73)
    assert h.limbs[0] == ("BB0001", 571.13, 533.56, 0.03) and h.limbs[-1] == ("AC0001", 575.12, 519.37, 0.03)
    assert h.time().isoformat() == "2005-09-21T10:44:07.352000"
    o = SumFile.read(shared_data / OSIRIS)
    assert o.name == "M605862153F5" and (o.t1, o.t2) == (3000, 65535)
    assert o.kmat == (117.647, 0.0, 0.0, 0.0, -117.636, 0.0)  # lowercase e, K22 negative
    assert o.scobj == (1.4378777439, 3.5947718256, 0.16471213851)
    assert o.sigma_vso == (1.0, 1.0, 1.0) and o.sigma_ptg == (1e-3, 1e-3, 1e-3)
    assert o.landmarks == [] and o.limbs == []


@pytest.mark.parametrize("rel", [HAYABUSA, OSIRIS])
def test_real_sumfile_written_here_keeps_every_value(shared_data, rel, tmp_path):
    s = SumFile.read(shared_data / rel)
    s.write(tmp_path / "X.SUM")
    back = SumFile.read(tmp_path / "X.SUM")
    assert back == s  # value for value (the OSIRIS-REx file has 11 significant digits)
    assert (tmp_path / "X.SUM").read_bytes() == back.format().encode()  # and stable from then on


@pytest.mark.parametrize("rel", [HAYABUSA, OSIRIS])
def test_real_sumfile_projection_agrees_with_the_project_camera(shared_data, rel):
    s = SumFile.read(shared_data / rel)
    cam = sum_to_camera(s)
    rng = np.random.default_rng(0)
    body = rng.normal(size=(200, 3)) * 0.2  # km, around the body centre
    ref = sum_project(s, body)
    got = cam.project(body * 1000.0)[:, :2] + 0.5  # SPC 1-based pixel = continuous + 0.5
    assert np.abs(ref - got).max() < 1e-6
    # and the landmark rows: a point on each row's line of sight projects back onto the row
    for name, px, ln in s.landmarks:
        ray = cam.rays([[px - 0.5, ln - 0.5]])[0]
        point_km = (cam.position + 15_000.0 * ray) / 1000.0
        assert np.abs(sum_project(s, point_km[None])[0] - [px, ln]).max() < 1e-6, name


def test_projection_with_cross_terms_and_distortion_agrees_with_the_camera(shared_data):
    s = SumFile.read(shared_data / OSIRIS)
    s = dataclasses.replace(
        s, kmat=(117.647, 1.25, 0.02, -0.75, -117.636, -0.015), distortion=(1e-3, 2e-4, 1e-4, -2e-4)
    )
    cam = sum_to_camera(s)
    assert not cam.is_pinhole
    corners = np.array([[1.0, 1.0], [1024.0, 1.0], [1.0, 1024.0], [1024.0, 1024.0], [300.5, 700.25]])
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(100, 3)) * 0.2
    assert np.abs(sum_project(s, pts) - (cam.project(pts * 1000.0)[:, :2] + 0.5)).max() < 1e-6
    rays = cam.rays(corners - 0.5)
    back = sum_project(s, (cam.position + 4000.0 * rays) / 1000.0)
    assert np.abs(back - corners).max() < 1e-6


def test_plain_sumfile_camera_values(shared_data):
    s = SumFile.read(shared_data / HAYABUSA)
    cam = sum_to_camera(s)
    assert cam.is_pinhole
    assert np.array_equal(cam.position, -1000.0 * np.array(s.scobj))
    assert np.array_equal(cam.axes, np.array([s.cx, s.cy, s.cz]))
    assert cam.focal_length == pytest.approx(0.1204711641, rel=1e-15)
    assert cam.pixel_pitch == pytest.approx(1.0 / 83333.33, rel=1e-15)
    assert cam.principal_point == (512.0, 512.0)
    assert (cam.width, cam.height) == (1024, 1024)
    meta = sum_to_meta(s)
    assert meta.time_s == utc_to_seconds("2005 SEP 21 10:44:07.352")
    assert np.linalg.norm(meta.sun_direction) == pytest.approx(1.0, abs=1e-12)
    assert meta.sigma_position_m == pytest.approx(1000.0 * math.sqrt(np.mean(np.square(s.sigma_vso))))
    assert meta.extra["spc"]["sz"] == list(s.sz)
    assert with_pose(s, cam) == s  # the same pose keeps the file's numbers


@pytest.mark.parametrize("rel", [HAYABUSA, OSIRIS])
def test_sumfile_to_image_metadata_and_back(shared_data, rel):
    from spcwarp.io.images import ImageMeta
    from spcwarp.io.spcconvert import meta_to_sum

    s = SumFile.read(shared_data / rel)
    meta = ImageMeta.from_dict(sum_to_meta(s).to_dict())  # through the sidecar's JSON
    back = meta_to_sum(meta, landmarks=s.landmarks)
    assert back == dataclasses.replace(s, limbs=[])
    moved = dataclasses.replace(meta.camera, position=meta.camera.position + 10.0)
    assert np.allclose(meta_to_sum(meta, camera=moved).scobj, np.array(s.scobj) - 0.01, rtol=0, atol=1e-12)
    assert meta_to_sum(meta, camera=moved).kmat == s.kmat


def test_camera_to_sum_and_back():
    cam = Camera.look_at([3000.0, 200.0, -150.0], [0.0, 10.0, 0.0], focal_length=0.15, pixel_pitch=7e-6,
                         width=100, height=80, principal_point=(49.25, 40.75))  # fmt: skip
    s = camera_to_sum(cam, name="P0001", utc="2021 JAN 02 03:04:05.678", sz=[0.0, 0.6, 0.8])
    assert s.ctr == (49.75, 41.25) and s.mmfl == 150.0
    back = sum_to_camera(SumFile.parse(s.format(), "P0001.SUM"))
    assert np.abs(back.position - cam.position).max() == 0.0
    assert np.abs(back.axes - cam.axes).max() == 0.0
    assert back.pixel_pitch == pytest.approx(cam.pixel_pitch, rel=1e-15)
    pts = np.array([[0.0, 0.0, 0.0], [20.0, -30.0, 10.0]])
    assert np.abs(back.project(pts) - cam.project(pts)).max() < 1e-9
    moved = Camera.look_at([3100.0, 0.0, 0.0], [0.0, 0.0, 0.0], focal_length=0.15, pixel_pitch=7e-6,
                           width=100, height=80)  # fmt: skip
    assert with_pose(s, moved).scobj == pytest.approx((-3.1, 0.0, 0.0), abs=1e-15)


# -- this project's writer: byte for byte -----------------------------------------------------------
def _sum() -> SumFile:
    rng = np.random.default_rng(7)
    return SumFile(
        name="P0001",
        utc="2020 FEB 29 23:59:59.999",
        npx=1024,
        nln=512,
        t1=3,
        t2=4095,
        mmfl=float(rng.uniform(50, 200)),
        ctr=(512.5, 256.5),
        scobj=tuple(rng.normal(size=3) * 10),
        cx=(1.0, 0.0, 0.0),
        cy=(0.0, 1.0, 0.0),
        cz=(0.0, 0.0, 1.0),
        sz=tuple(rng.normal(size=3)),
        kmat=(100.0, 0.125, 1e-3, -0.25, -100.0, 0.0),
        distortion=(1e-4, 0.0, 0.0, 0.0),
        sigma_vso=(1e-3, 2e-3, 3e-3),
        sigma_ptg=(1e-4, 2e-4, 3e-4),
        landmarks=[("AA0001", 10.25, 20.5), ("AB0002", 1000.0, 3.125)],
        limbs=[("CC0003", 1.0, 2.0, 0.05), ("CC0004", 3.0, 4.0, None)],
    )


def test_sum_round_trips_byte_for_byte(tmp_path):
    s = _sum()
    first = s.write(tmp_path / "P0001.SUM").read_bytes()
    back = SumFile.read(tmp_path / "P0001.SUM")
    assert back == s
    assert back.write(tmp_path / "again.SUM").read_bytes() == first
    assert all(len(line) >= 80 for line in first.decode().splitlines())  # SPC's blank padding


def test_nom_lmk_lists_round_trip_byte_for_byte(tmp_path):
    nom = NomFile(name="P0001", velocity=(0.6, 0.8, 0.0), frame="BOD_FRAME", scobj=(1.0, 2.0, 3.0),
                  cx=(1.0, 0.0, 0.0), cy=(0.0, 1.0, 0.0), cz=(0.0, 0.0, 1.0), sigma_vso=(0.1, 0.2, 0.3),
                  sigma_ptg=(1e-3, 2e-3, 3e-3), extra=["DYNAMICS", "  P0000  P0002"])  # fmt: skip
    lmk = LmkFile(name="AA0001", q=49, scale=0.00025, vlm=(0.1, -0.2, 0.3), ux=(0.0, 1.0, 0.0),
                  uy=(0.0, 0.0, 1.0), uz=(1.0, 0.0, 0.0), sigkm=1e-4, rmslmk=2e-4, sigma_lmk=(1e-4, 1e-4, 2e-4),
                  pictures=[("P0001", 10.5, 20.25)], overlaps=[("AA0002", (0.5, 12.0, 1.0))],
                  limbs=[("P0002", (1.0, 2.0, 0.5))])  # fmt: skip
    for obj, cls, name in (
        (nom, NomFile, "P0001.NOM"),
        (lmk, LmkFile, "AA0001.LMK"),
        (PictList([(" ", "P0001"), ("!", "P0002")]), PictList, "PICTLIST.TXT"),
        (LmrkList(["AA0001", "AA0002"]), LmrkList, "LMRKLIST.TXT"),
    ):
        data = obj.write(tmp_path / name).read_bytes()
        back = cls.read(tmp_path / name)
        assert back == obj, name
        assert back.write(tmp_path / ("2" + name)).read_bytes() == data, name
    assert PictList.read(tmp_path / "PICTLIST.TXT").active == ["P0001"]


def test_mixed_exponents_and_touching_fields():
    text = _sum().format().splitlines(keepends=True)
    # rewrite lines 4-13 with a different exponent letter each, and Fortran F10.5 K values that touch
    letters = ["E", "d", "e", "D", "E", "e", "d", "E", "e", "D"]
    mixed = list(text)
    for k, letter in zip(range(3, 13), letters, strict=True):
        if k != 9:
            mixed[k] = text[k].replace("D", letter)
    mixed[9] = "  100.00000   0.12500   0.00100  -0.25000-100.00000   0.00000   K-MATRIX\n"
    s = SumFile.parse("".join(mixed), "mixed.SUM")
    assert s == _sum()
    assert parse_number("1.5d-3") == 1.5e-3 and parse_number("-2E+01") == -20.0


def test_other_writer_layouts_read():
    base = _sum()
    text = base.format()
    # unpadded lines, labels GIANT writes (SIG_VSO), no trailing newline after END FILE
    lines = [ln.rstrip() for ln in text.splitlines()]
    lines[11] = lines[11].replace("SIGMA_VSO", "SIG_VSO")
    assert SumFile.parse("\n".join(lines), "giant.SUM") == base
    # GIANT's LMK: label SIMGA_LMK, sections empty
    lmk = LmkFile(name="BB0001", q=10, scale=0.001, vlm=(1.0, 0.0, 0.0), ux=(0.0, 1.0, 0.0), uy=(0.0, 0.0, 1.0),
                  uz=(1.0, 0.0, 0.0))  # fmt: skip
    t = lmk.format().replace("SIGMA_LMK", "SIMGA_LMK").rstrip()
    assert LmkFile.parse(t, "giant.LMK") == lmk


@pytest.mark.parametrize(
    "edit, where",
    [
        (lambda ls: ls[:12], ":13: file ends early"),
        (
            lambda ls: ls[:4] + ["   0.12X3D+01  0.1D+00  0.2D+00   SCOBJ"] + ls[5:],
            ":5: '0.12X3D+01' is not a number",
        ),
        (lambda ls: ls[:9] + ["  83.33   0.0   K-MATRIX"] + ls[10:], ":10: K-MATRIX: 6 numbers expected"),
        (
            lambda ls: ls[:2] + ["  1024.5  1024  10  255"] + ls[3:],
            ":3: NPX, NLN, T1, T2: 1024.5 is not an integer",
        ),
        (lambda ls: ls[:-1], "no END FILE"),
        (lambda ls: ls[:14] + ["AA0001 10.0"] + ls[15:], ":15: LANDMARKS row"),
    ],
)
def test_bad_sum_names_file_and_line(tmp_path, edit, where):
    lines = _sum().format().splitlines()
    path = tmp_path / "BAD.SUM"
    path.write_text("\n".join(edit(lines)) + "\n")
    with pytest.raises(InputFileError) as info:
        SumFile.read(path)
    assert str(info.value).startswith(str(path))
    assert where in str(info.value)
    assert "\n" not in str(info.value)


def test_bad_lmk_and_map_name_the_file(tmp_path):
    lmk = LmkFile(
        name="AA0001", q=3, scale=0.001, vlm=(1.0, 0, 0), ux=(0, 1.0, 0), uy=(0, 0, 1.0), uz=(1.0, 0, 0)
    )
    lines = lmk.format().splitlines()
    (tmp_path / "A.LMK").write_text("\n".join([lines[0], "  3.5  0.001", *lines[2:]]))
    with pytest.raises(InputFileError, match=r"A\.LMK:2: QSZ must be an integer"):
        LmkFile.read(tmp_path / "A.LMK")
    m = _map(q=3)
    (tmp_path / "A.MAP").write_bytes(m.to_bytes()[:100])
    with pytest.raises(InputFileError, match=r"A\.MAP: QSZ 3 needs 288 bytes"):
        MapFile.read(tmp_path / "A.MAP")
    (tmp_path / "B.MAP").write_bytes(b"UNUSED")
    with pytest.raises(InputFileError, match=r"B\.MAP: a MAP file has a 72-byte header"):
        MapFile.read(tmp_path / "B.MAP")


# -- MAP files -----------------------------------------------------------------------------------------
def _rotation(seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q if np.linalg.det(q) > 0 else -q


def _map(q: int = 2, seed: int = 0) -> MapFile:
    rng = np.random.default_rng(seed)
    n = 2 * q + 1
    axes = _rotation(seed)
    valid = np.ones((n, n), bool)
    valid[0, 1] = False
    return MapFile.from_heights(
        "AA0001",
        scale=0.0005,
        v=tuple(axes[2] * 0.25),
        ux=tuple(axes[0]),
        uy=tuple(axes[1]),
        uz=tuple(axes[2]),
        heights=rng.normal(size=(n, n)) * 3.0,
        albedo=1.0 + 0.2 * rng.normal(size=(n, n)),
        valid=valid,
    )


def test_map_sizes_and_header_layout():
    m = _map(q=2)
    data = m.to_bytes()
    assert len(data) == 216  # Q = 2: 25 pixels, 2 data records
    for q in (1, 3, 7, 49, 64):
        n = 2 * q + 1
        assert map_file_size(q) == 72 * (1 + math.ceil(n * n / 24))
        assert len(_map(q=q).to_bytes()) == map_file_size(q)
    assert data[0:6] == b"UNUSED"
    assert np.frombuffer(data[6:10], ">f4")[0] == np.float32(0.0005)  # SCALE, big-endian float32
    assert data[10:12] == (2).to_bytes(2, "little")  # QSZ, little-endian uint16
    assert tuple(data[12:15]) == (50, 50, 50)
    assert np.array_equal(np.frombuffer(data[15:27], ">f4"), np.float32(m.v))
    assert np.frombuffer(data[63:67], ">f4")[0] == np.float32(m.hscale)
    assert np.frombuffer(data[67:71], ">f4")[0] == 50.0
    # pixel (I, J) is stream entry (J + Q) (2Q + 1) + (I + Q): I fastest
    q, n = 2, 5
    for i, j in ((-2, -2), (1, -2), (-2, 1), (2, 2)):
        k = (j + q) * n + (i + q)
        h = int(np.frombuffer(data[72 + 3 * k : 74 + 3 * k], ">i2")[0])
        assert h == int(m.raw_heights[j + q, i + q]) and data[74 + 3 * k] == m.raw_albedo[j + q, i + q]
    assert data[72 + 3 * 25 :] == bytes(216 - 72 - 75)  # the last record is zero-padded
    # missing = 0/0, and the largest lit height is stored as 30000
    assert m.missing[0, 1] and m.raw_heights[0, 1] == 0 and m.raw_albedo[0, 1] == 0
    assert np.abs(m.raw_heights).max() == 30000


def test_map_of_another_writer_round_trips_byte_for_byte():
    rng = np.random.default_rng(3)
    q, n = 3, 7
    head = bytearray(72)
    head[0:6] = b"SINGLE"  # GIANT's word
    head[6:10] = np.array([0.002], ">f4").tobytes()
    head[10:12] = q.to_bytes(2, "little")
    head[12:15] = bytes([10, 20, 30])
    head[15:71] = np.array([*rng.normal(size=12), 1e-4, 7.5], ">f4").tobytes()
    head[71] = 0xFF  # Terrasaur: negative means OLA
    pix = np.zeros(n * n, dtype=[("h", ">i2"), ("a", "u1")])
    pix["h"] = rng.integers(-32768, 32767, n * n)
    pix["a"] = rng.integers(0, 255, n * n)
    data = bytes(head) + pix.tobytes() + bytes(map_file_size(q) - 72 - 3 * n * n)
    m = MapFile.parse(data, "X.MAP")
    assert m.to_bytes() == data
    assert m.label == b"SINGLE" and m.flag == 255 and m.direction == (10, 20, 30) and m.sigma == 7.5
    assert m.heights_km[1, 2] == pytest.approx(float(pix["h"][7 + 2]) * np.float32(1e-4) * np.float32(0.002))


def test_map_positions_follow_the_documented_geometry():
    m = _map(q=3, seed=5)
    p = m.positions()
    q = 3
    ux, uy, uz, v = (np.array(x, dtype=np.float64) for x in (m.ux, m.uy, m.uz, m.v))
    for i, j in ((-3, 2), (1, -1), (3, 3), (0, 0)):
        h = m.raw_heights[j + q, i + q] * m.hscale  # SCALE units
        expect = v + m.scale * (i * uy + j * ux + h * uz)
        assert np.allclose(p[j + q, i + q], expect, rtol=0, atol=1e-15)


def test_map_positions_agree_with_the_lmap_built_from_it():
    m = _map(q=4, seed=2)
    lm = map_to_lmap(m)
    q = m.q
    p_map = 1000.0 * m.positions()  # [J + Q, I + Q], metres
    p_lmap = lm.heights_to_points()  # [j + Q, i + Q] with (i, j) = (J, I)
    extent = lm.extent
    valid = ~m.missing
    diff = np.linalg.norm(p_map - np.transpose(p_lmap, (1, 0, 2)), axis=-1)
    assert diff[valid].max() < 1e-6 * extent  # float32 axes made orthonormal: < 1e-6 of the size
    assert np.array_equal(lm.valid.T, valid)
    assert lm.scale == 1000.0 * m.scale and lm.half_size == q
    # and each L-map pixel is where the L-map's own convention puts it
    i, j = 2, -3
    x1, x2 = lm.coordinates()
    assert x1[j + q, i + q] == i * lm.scale and x2[j + q, i + q] == j * lm.scale
    assert np.linalg.norm(p_lmap[j + q, i + q] - p_map[i + q, j + q]) < 1e-6 * extent


def test_lmap_to_map_and_back_within_the_file_precision():
    rng = np.random.default_rng(4)
    q, n = 5, 11
    lm = LMap(center=[10_000.0, -2_000.0, 500.0], axes=_rotation(9), scale=1.5, half_size=q,
              heights=rng.normal(size=(n, n)) * 4.0, albedo=1.0 + 0.1 * rng.normal(size=(n, n)), name="AB0007")  # fmt: skip
    m = lmap_to_map(lm)
    back = map_to_lmap(m)
    hstep = m.hscale * m.scale * 1000.0  # metres per stored height unit
    assert np.abs(back.heights - lm.heights).max() <= 0.5 * hstep + 1e-9 * np.abs(lm.heights).max()
    assert np.abs(back.albedo - lm.albedo).max() <= 0.005 + 1e-12
    assert np.abs(back.center - lm.center).max() <= 1e-3  # float32 km at 10 km
    assert np.abs(back.axes - lm.axes).max() < 1e-7
    assert MapFile.parse(m.to_bytes(), "AB0007.MAP").to_bytes() == m.to_bytes()


# -- info ---------------------------------------------------------------------------------------------
SUM_KEYS = {"kind", "name", "utc", "npx", "nln", "t1", "t2", "mmfl", "ctr", "scobj_km", "cx", "cy", "cz",
            "sz", "kmat", "distortion", "sigma_vso_km", "sigma_ptg_rad", "landmarks", "limbs"}  # fmt: skip
MAP_KEYS = {"kind", "q", "scale_km", "v_km", "ux", "uy", "uz", "hscale", "heights_km", "albedo"}
LMK_KEYS = {"kind", "name", "q", "scale_km", "vlm_km", "ux", "uy", "uz", "pictures", "overlaps"}


def test_info_keys_and_values(tmp_path):
    s = _sum()
    info = spc_info(s.write(tmp_path / "P0001.SUM"))
    assert set(info) == SUM_KEYS and info["kind"] == "sum"
    assert info["landmarks"] == [["AA0001", 10.25, 20.5], ["AB0002", 1000.0, 3.125]]
    assert info["limbs"][0] == ["CC0003", 1.0, 2.0] and len(info["kmat"]) == 6
    m = _map(q=2)
    info = spc_info(m.write(tmp_path / "AA0001.MAP"))
    assert set(info) == MAP_KEYS and info["q"] == 2
    assert len(info["heights_km"]) == 5 and all(len(r) == 5 for r in info["heights_km"])
    assert info["heights_km"][0][1] is None and info["albedo"][0][1] is None  # missing pixel (I=-1, J=-2)
    assert info["heights_km"][3][4] == pytest.approx(float(m.heights_km[3, 4]))
    lmk = LmkFile(name="AA0001", q=2, scale=0.0005, vlm=(0.25, 0, 0), ux=(0, 1.0, 0), uy=(0, 0, 1.0),
                  uz=(1.0, 0, 0), pictures=[("P0001", 1.5, 2.5)], overlaps=[("AA0002", (1.0, 2.0, 3.0))])  # fmt: skip
    info = spc_info(lmk.write(tmp_path / "AA0001.LMK"))
    assert set(info) == LMK_KEYS and info["pictures"] == [["P0001", 1.5, 2.5]]
    assert info["overlaps"] == [["AA0002", 1.0, 2.0, 3.0]]
    nom = NomFile(name="P0001", scobj=(1.0, 2.0, 3.0), cx=(1.0, 0, 0), cy=(0, 1.0, 0), cz=(0, 0, 1.0))
    info = spc_info(nom.write(tmp_path / "P0001.NOM"))
    assert set(info) == {"kind", "name", "scobj_km", "cx", "cy", "cz", "sigma_vso_km", "sigma_ptg_rad"}
    with pytest.raises(InputFileError, match="not an SPC file kind"):
        spc_info(tmp_path / "x.txt")


def test_giant_style_sum_and_lmk_read_value_for_value():
    """Files laid out as GIANT's writers lay them out (widths, labels, no final newline)."""
    vec = "{0:20.10E} {1:19.10E} {2:19.10E}   "
    sc, cx, cy, cz, sz = (
        (1.5, -2.25, 3.125),
        (1.0, 0.0, 0.0),
        (0.0, -1.0, 0.0),
        (0.0, 0.0, -1.0),
        (0.6, 0.0, 0.8),
    )
    lines = [
        "IMG0001\n",
        "2019 MAR 14 19:01:23.961\n",
        f"  {2048:4d}  {1536:4d}   {0:3d} {4095:5d}" + " " * 39 + "NPX, NLN, THRSH\n",
        vec.format(125.2, 1024.5, 768.5).replace("E", "D") + "MMFL, CTR\n",
        *(vec.format(*v).replace("E", "D") + f"{k}\n" for v, k in ((sc, "SCOBJ"), (cx, "CX"), (cy, "CY"), (cz, "CZ"), (sz, "SZ"))),
        f"{117.647:10.5f} {0:9.5f} {0:9.5f} {0:9.5f} {-117.636:9.5f} {0:9.5f}   " + "K-MATRIX\n",
        f"{0:15.5E} {0:14.5E} {0:14.5E} {0:14.5E}   DISTORTION\n".replace("E", "D"),
        vec.format(1e-3, 2e-3, 3e-3).replace("E", "D") + "SIG_VSO\n",
        vec.format(1e-5, 2e-5, 3e-5).replace("E", "D") + "SIG_PTG\n",
        "LANDMARKS\n",
        "{:6s} {:9.2f} {:10.2f}\n".format("AA0001", 1000.25, 20.5),
        "LIMB FITS\n",
        "{:6s} {:9.2f} {:10.2f}\n".format("AB0002", 3.0, 4.0),
        "END FILE",
    ]  # fmt: skip
    s = SumFile.parse("".join(lines), "IMG0001.SUM")
    assert (s.npx, s.nln, s.t2, s.mmfl, s.ctr) == (2048, 1536, 4095, 125.2, (1024.5, 768.5))
    assert (s.scobj, s.cy, s.sz) == (sc, cy, sz)
    assert s.kmat == (117.647, 0.0, 0.0, 0.0, -117.636, 0.0)
    assert (s.sigma_vso, s.sigma_ptg) == ((1e-3, 2e-3, 3e-3), (1e-5, 2e-5, 3e-5))
    assert s.landmarks == [("AA0001", 1000.25, 20.5)] and s.limbs == [("AB0002", 3.0, 4.0, None)]
    assert SumFile.parse(s.format(), "again.SUM") == s
    vec3 = "   {:> 16.10e}   {:> 16.10e}   {:> 16.10e}   {}\n"
    lmk_text = "".join(
        [
            "AA0001   T\n",
            f"     {49:>3d}   {0.00025:.7f}                                           SIZE, SCALE(KM)\n",
            "        -1        -1        -1        -1                       HORIZON\n",
            f"   {1.5e-4:> 16.10e}   {2.5e-4:> 16.10e}                       SIGKM, RMSLMK\n".replace("e", "D"),
            *(vec3.format(*v, k).replace("e", "D") for v, k in (((0.1, -0.2, 0.3), "VLM"), (cy, "UX"), (cx, "UY"), ((0.0, 0.0, 1.0), "UZ"), ((1e-4, 2e-4, 3e-4), "SIMGA_LMK"))),
            "PICTURES\nMAP OVERLAPS\nLIMB FITS\nEND FILE",
        ]
    )  # fmt: skip
    lmk = LmkFile.parse(lmk_text, "AA0001.LMK")
    assert (lmk.name, lmk.hflag, lmk.q, lmk.scale, lmk.sigkm, lmk.rmslmk) == (
        "AA0001",
        "T",
        49,
        0.00025,
        1.5e-4,
        2.5e-4,
    )
    assert (lmk.vlm, lmk.ux, lmk.uy, lmk.sigma_lmk) == ((0.1, -0.2, 0.3), cy, cx, (1e-4, 2e-4, 3e-4))
    assert lmk.horizon == (-1.0, -1.0, -1.0, -1.0) and lmk.pictures == []
