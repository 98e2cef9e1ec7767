"""SPC files laid out exactly as the real writers lay them out, read value for value.

Each fixture is built here with the writer's own format strings (GIANT ``stereophotoclinometry.py``:
``Summary``, ``Nominal``, ``Landmark``, ``Maplet``; Terrasaur ``SumFile.toString``; SPC's Fortran
``WRITE`` formats and ``WRITE_MAP``), plus the things real files do to a reader: CRLF and CR line
ends, tabs, trailing blanks, touching fixed-width numbers, Fortran exponents without a sign or a
letter, integers where floats are expected, lowercase labels, missing sections and lines.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from spcwarp.core.errors import InputFileError
from spcwarp.io.spc import (
    LmkFile,
    MapFile,
    NomFile,
    SumFile,
    map_file_size,
    parse_number,
    spc_info,
    split_fields,
)


def _fd(value: float, width: int = 20, digits: int = 10) -> str:
    """Fortran ``Dw.d``: ``0.ddddddddddD+ee``, right-justified (written here independently of spc.py)."""
    if value == 0.0:
        return f"0.{'0' * digits}D+00".rjust(width)
    exp = int(np.floor(np.log10(abs(value)))) + 1
    mant = abs(value) / 10.0**exp
    if round(mant, digits) >= 1.0:
        mant, exp = mant / 10.0, exp + 1
    sign = "-" if value < 0 else ""
    text = f"{sign}0.{round(mant * 10**digits):0{digits}d}"
    ee = f"{'+' if exp >= 0 else '-'}{abs(exp):02d}"
    return (text + ("D" + ee if abs(exp) < 100 else ee)).rjust(width)


SC, CX, CY, CZ, SZ = (1.5, -2.25, 3.125), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0), (0.6, 0.0, 0.8)


# -- SUM -------------------------------------------------------------------------------------------
def _terrasaur_sum(kmat=(117.647, 0.0, 0.0, 0.0, -117.636, 0.0)) -> str:
    """``SumFile.toString`` (Java ``%20.10e`` = lowercase ``e``, ``%10.4f`` K, ``%15.5f`` DISTORTION)."""
    v3 = "{:20.10e}{:20.10e}{:20.10e}{:>20s}\n"
    return "".join(
        [
            "M605862153F5\n",
            "2019 MAR 14 19:01:23.961\n",
            "{:6d}{:6d}{:6d}{:6d}{:>56s}\n".format(1024, 1024, 0, 4095, "  NPX, NLN, THRSH   "),
            v3.format(125.2, 512.5, 512.5, "  MMFL, CTR         "),
            v3.format(*SC, "  SCOBJ             "),
            v3.format(*CX, "  CX                "),
            v3.format(*CY, "  CY                "),
            v3.format(*CZ, "  CZ                "),
            v3.format(*SZ, "  SZ                "),
            ("{:10.4f}" * 6 + "{:>20s}\n").format(*kmat, "  K-MATRIX          "),
            ("{:15.5f}" * 4 + "{:>20s}\n").format(0, 0, 0, 0, "  DISTORTION        "),
            v3.format(1e-3, 2e-3, 3e-3, "  SIGMA_VSO                "),
            v3.format(1e-5, 2e-5, 3e-5, "  SIGMA_PTG                "),
            "LANDMARKS\nLIMB FITS\nEND FILE\n",
        ]
    )


def test_terrasaur_sum_with_touching_k_matrix_fields():
    kmat = (1176.47, 12.5, 0.0, -3.25, -1176.36, 0.0)  # %10.4f of -1176.3600 fills all 10 columns
    text = _terrasaur_sum(kmat)
    assert "-3.2500-1176.3600" in text  # the fields do touch
    s = SumFile.parse(text, "M605862153F5.SUM")
    assert s.kmat == kmat and s.sigma_ptg == (1e-5, 2e-5, 3e-5) and s.sigma_vso == (1e-3, 2e-3, 3e-3)
    assert (s.scobj, s.cx, s.cy, s.cz, s.sz) == (SC, CX, CY, CZ, SZ)
    assert (s.npx, s.nln, s.t1, s.t2, s.ctr) == (1024, 1024, 0, 4095, (512.5, 512.5))
    assert s.landmarks == [] and s.limbs == []


def _spc_sum_lines(limb_sigma: bool = True) -> list[str]:
    """SPC's own layout: 80 columns, ``3D20.10`` vectors, ``6F10.5`` K, ``4D15.5`` DISTORTION."""
    v = lambda xs, label: ("".join(_fd(x) for x in xs) + "   " + label).ljust(80)  # noqa: E731
    limb = "{:<6s}{:10.2f}{:10.2f}" + ("{:10.2f}" if limb_sigma else "")
    return [
        "N2395699".ljust(80),
        "2005 SEP 21 10:44:07.352".ljust(80),
        (f"{1024:6d}{1024:6d}{10:6d}{255:6d}" + " " * 39 + "NPX, NLN, THRSH").ljust(80),
        v((120.8, 512.5, 512.5), "MMFL, CTR"),
        v(SC, "SCOBJ"),
        v(CX, "CX"),
        v(CY, "CY"),
        v(CZ, "CZ"),
        v(SZ, "SZ"),
        ("{:10.5f}" * 6).format(83.333, 0.0, 0.0, 0.0, 83.333, 0.0).ljust(63) + "K-MATRIX",
        ("".join(_fd(x, 15, 5) for x in (0.0, 1e-5, 0.0, 0.0)) + "   DISTORTION").ljust(80),
        v((1e-3, 2e-3, 3e-3), "SIGMA_VSO"),
        v((1e-5, 2e-5, 3e-5), "SIGMA_PTG"),
        "LANDMARKS".ljust(80),
        "{:<6s}{:10.2f}{:10.2f}".format("AA0001", 534.39, 20.5).ljust(80),
        "LIMB FITS".ljust(80),
        (limb.format("AB0002", 3.0, 4.0, 0.25) if limb_sigma else limb.format("AB0002", 3.0, 4.0)).ljust(80),
        "END FILE".ljust(80),
    ]


@pytest.mark.parametrize("limb_sigma", [True, False])
@pytest.mark.parametrize("ending", ["\n", "\r\n", "\r"])
def test_spc_sum_with_any_line_end_and_limb_rows_with_or_without_sigma(limb_sigma, ending):
    text = ending.join(_spc_sum_lines(limb_sigma)) + ending
    s = SumFile.parse(text, "N2395699.SUM")
    assert s.name == "N2395699" and s.utc == "2005 SEP 21 10:44:07.352"
    assert s.mmfl == 120.8 and s.distortion == (0.0, 1e-5, 0.0, 0.0)
    assert s.landmarks == [("AA0001", 534.39, 20.5)]
    assert s.limbs == [("AB0002", 3.0, 4.0, 0.25 if limb_sigma else None)]
    assert SumFile.parse(s.format(), "again.SUM") == s  # ours writes it back value for value


def test_sum_without_distortion_line_reads_zeros():
    """SPC's own readers take D1-D4 = 0 when line 11 is not the DISTORTION line (older SUMFILEs)."""
    lines = _spc_sum_lines()
    del lines[10]
    s = SumFile.parse("\n".join(lines), "OLD.SUM")
    assert s.distortion == (0.0, 0.0, 0.0, 0.0)
    assert s.sigma_vso == (1e-3, 2e-3, 3e-3) and s.sigma_ptg == (1e-5, 2e-5, 3e-5)
    assert s.landmarks == [("AA0001", 534.39, 20.5)]
    # the full file still needs its DISTORTION line's 4 numbers: 3 on it is an error naming the line
    bad = _spc_sum_lines()
    bad[10] = "  0.0D+00  0.0D+00  0.0D+00   DISTORTION"
    with pytest.raises(InputFileError, match=r"BAD\.SUM:11: 'DISTORTION' is not a number"):
        SumFile.parse("\n".join(bad), "BAD.SUM")


def test_tabs_lowercase_labels_unsigned_exponents_and_integers():
    lines = _spc_sum_lines()
    lines[2] = "1024\t1024\t10.0\t255"  # integers written as floats where whole, tabs between fields
    lines[3] = "\t1.208D2   512.5\t512 \t  mmfl, ctr  "
    lines[4] = "0.15D1 -0.225d+01 3.125E0\tscobj"
    lines[9] = "83.333 0 0 0 83.333 0"
    lines[13] = "landmarks"
    lines[15] = "Limb Fits   "
    lines[17] = "end file\t"
    s = SumFile.parse("\n".join(lines), "LOW.SUM")
    assert (s.npx, s.nln, s.t1, s.t2) == (1024, 1024, 10, 255)
    assert (s.mmfl, s.ctr, s.scobj) == (120.8, (512.5, 512.0), SC)
    assert s.kmat == (83.333, 0.0, 0.0, 0.0, 83.333, 0.0) and len(s.limbs) == 1


def test_touching_d_fields_and_letterless_three_digit_exponents():
    assert split_fields("-0.1234D+01-0.5678D+00  0.1000000000-100") == [
        "-0.1234D+01",
        "-0.5678D+00",
        "0.1000000000-100",
    ]
    assert parse_number("0.1000000000-100") == 1e-101 and parse_number("0.25+101") == 2.5e100
    assert parse_number("1.0D0") == 1.0 and parse_number("7") == 7.0 and parse_number(".5e-1") == 0.05
    assert split_fields("1024-32768 0.00000-117.63600") == ["1024", "-32768", "0.00000", "-117.63600"]
    lines = _spc_sum_lines()
    lines[4] = "".join(_fd(x) for x in (-1.5, -2.25, -3.125)).replace(" ", "") + "   SCOBJ"  # no blanks left
    lines[11] = "".join(_fd(x) for x in (1e-3, 1e-101, 3e-3)) + "   SIGMA_VSO"
    assert "0.1000000000-100" in lines[11]  # Fortran drops the D of a three-digit exponent
    s = SumFile.parse("\n".join(lines), "T.SUM")
    assert s.scobj == (-1.5, -2.25, -3.125) and s.sigma_vso == (1e-3, 1e-101, 3e-3)


def test_empty_and_missing_sum_sections():
    lines = _spc_sum_lines()
    no_landmarks = lines[:14] + lines[15:]  # LANDMARKS heading with no rows
    s = SumFile.parse("\n".join(no_landmarks), "E.SUM")
    assert s.landmarks == [] and len(s.limbs) == 1
    only_end = lines[:13] + [lines[-1]]  # neither section written
    s = SumFile.parse("\n".join(only_end), "E.SUM")
    assert s.landmarks == [] and s.limbs == []
    with pytest.raises(InputFileError, match=r"E\.SUM:.*no END FILE"):
        SumFile.parse("\n".join(lines[:-1]), "E.SUM")


# -- NOM -------------------------------------------------------------------------------------------
def _giant_nom(ending: str) -> str:
    """GIANT ``Nominal.write``: ``{0:20.10E} {1:19.10E} {2:19.10E}   `` with E -> D, then ``ending``."""
    vec = "{0:20.10E} {1:19.10E} {2:19.10E}   "
    out = ["P0001\n", vec.format(0.6, -0.8, 0.0).replace("E", "D") + "BOD_FRAME\n"]
    for values, label in ((SC, "SCOBJ"), ((1.0, 2.0, 3.0), "SIGMA_VSO"), (CX, "CX"), (CY, "CY"), (CZ, "CZ"),
                          ((1e-3, 2e-3, 3e-3), "SIGMA_PTG")):  # fmt: skip
        out.append(vec.format(*values).replace("E", "D") + label + "\n")
    return "".join(out) + ending


def test_giant_nom_without_end_file_and_with_dynamics():
    n = NomFile.parse(_giant_nom(""), "P0001.NOM")  # a Nominal GIANT made itself has no END FILE
    assert (n.velocity, n.frame, n.scobj, n.sigma_vso) == ((0.6, -0.8, 0.0), "BOD_FRAME", SC, (1.0, 2.0, 3.0))
    assert (n.cx, n.cy, n.cz, n.sigma_ptg) == (CX, CY, CZ, (1e-3, 2e-3, 3e-3)) and n.extra == []
    dynamics = ["DYNAMICS", "P0000   -0.1000D+02   0.2000D+01", "P0002    0.1000D+02  -0.2000D+01"]
    n = NomFile.parse(_giant_nom("\r\n".join(dynamics) + "\r\nEND FILE\r\n"), "P0001.NOM")
    assert n.extra == dynamics and n.scobj == SC
    again = NomFile.parse(n.format(), "again.NOM")
    assert again == n and again.format() == n.format()
    info = spc_info_text(n.format(), "P0001.NOM")
    assert set(info) == {"kind", "name", "scobj_km", "cx", "cy", "cz", "sigma_vso_km", "sigma_ptg_rad"}
    assert info["sigma_vso_km"] == [1.0, 2.0, 3.0] and info["sigma_ptg_rad"] == [1e-3, 2e-3, 3e-3]


def spc_info_text(text: str | bytes, name: str) -> dict:
    import pathlib
    import tempfile

    path = pathlib.Path(tempfile.mkdtemp()) / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode("ascii"))
    return json.loads(json.dumps(spc_info(path)))  # JSON-ready: survives a dump


# -- LMK -------------------------------------------------------------------------------------------
def _spc_lmk(bigmap: bool) -> str:
    """SPC's Fortran formats (bigmap's LMK writer; lithos writes the same sections and widths)."""
    first = "{:<6s}   {:1s}    {:8.4f}{:8.4f}".format("BG0001", "T", 0.25, 0.05) if bigmap else "AA0001   T"
    lines = [
        first.ljust(80),
        (f"{49:8d}{0.0012345:12.7f}" + " " * 40 + "  SIZE, SCALE(KM)  ").ljust(80),
        (f"{-1:10d}" * 4 + " " * 20 + "  HORIZON          ").ljust(80),
        (_fd(0.5 * 0.0012345) + _fd(0.0) + " " * 20 + "  SIGKM, RMSLMK    ").ljust(80),
        "".join(_fd(x) for x in (0.1, -0.2, 0.3)) + "  VLM               ",
        "".join(_fd(x) for x in CY) + "  UX                ",
        "".join(_fd(x) for x in CX) + "  UY                ",
        "".join(_fd(x) for x in (0.0, 0.0, 1.0)) + "  UZ                ",
        "".join(_fd(x) for x in (1e-4, 2e-4, 3e-4)) + "  SIGMA_LMK         ",
        "PICTURES".ljust(80),
        "{:<12s}{:10.2f}{:10.2f}".format("P0001", 512.25, 100.5).ljust(80),
        "{:<12s}{:10.2f}{:10.2f}  *".format("P0002", 12.0, 1000.75).ljust(80),  # a flagged picture
        "MAP OVERLAPS".ljust(80),
        "AA0002   1.5  -0.25  3".ljust(80),
        "LIMB FITS".ljust(80),
        "P0003        10.25   20.5  0.5".ljust(80),
        "END FILE".ljust(80),
    ]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("bigmap", [False, True])
def test_spc_lmk_with_all_sections_and_bigmap_first_line(bigmap):
    lmk = LmkFile.parse(_spc_lmk(bigmap), "X.LMK")
    assert lmk.name == ("BG0001" if bigmap else "AA0001") and lmk.hflag == "T"
    assert lmk.head_extra == (["0.2500", "0.0500"] if bigmap else [])
    assert (lmk.q, lmk.scale, lmk.sigkm, lmk.rmslmk) == (49, 0.0012345, 0.5 * 0.0012345, 0.0)
    assert (lmk.vlm, lmk.ux, lmk.uy, lmk.uz, lmk.sigma_lmk) == ((0.1, -0.2, 0.3), CY, CX, (0.0, 0.0, 1.0),
                                                                 (1e-4, 2e-4, 3e-4))  # fmt: skip
    assert lmk.pictures == [("P0001", 512.25, 100.5), ("P0002", 12.0, 1000.75)]
    assert lmk.picture_tails == {"P0002": "*"}
    assert lmk.overlaps == [("AA0002", (1.5, -0.25, 3.0))] and lmk.limbs == [("P0003", (10.25, 20.5, 0.5))]
    again = LmkFile.parse(lmk.format(), "again.LMK")
    assert again == lmk and again.format() == lmk.format()  # ours: value for value, then byte for byte
    info = spc_info_text(_spc_lmk(bigmap), "X.LMK")
    assert set(info) == {"kind", "name", "q", "scale_km", "vlm_km", "ux", "uy", "uz", "pictures", "overlaps"}
    assert info["pictures"] == [["P0001", 512.25, 100.5], ["P0002", 12.0, 1000.75]]
    assert info["overlaps"] == [["AA0002", 1.5, -0.25, 3.0]] and info["vlm_km"] == [0.1, -0.2, 0.3]


def test_lmk_with_missing_and_empty_sections_and_crlf():
    lines = _spc_lmk(False).splitlines()
    only_end = lines[:9] + [lines[-1]]
    lmk = LmkFile.parse("\r\n".join(only_end), "A.LMK")
    assert lmk.pictures == [] and lmk.overlaps == [] and lmk.limbs == []
    empty_pictures = lines[:10] + lines[12:]
    lmk = LmkFile.parse("\r\n".join(empty_pictures), "A.LMK")
    assert lmk.pictures == [] and len(lmk.overlaps) == 1
    bad = lines[:10] + ["P0001   12.5"] + lines[12:]
    with pytest.raises(InputFileError, match=r"A\.LMK:11: PICTURES row"):
        LmkFile.parse("\n".join(bad), "A.LMK")


# -- MAP -------------------------------------------------------------------------------------------
def _giant_maplet(q: int, label: bytes, double: bool, rng) -> tuple[bytes, dict]:
    """GIANT ``Maplet.write`` byte for byte (``struct`` calls as there)."""
    import struct

    n = 2 * q + 1
    v = rng.normal(size=3)
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))  # columns UX, UY, UZ (rotation_maplet2body)
    hscale = 2.5e-4
    heights = rng.normal(size=(n, n)) * 3.0
    albedo = np.clip(1.0 + 0.2 * rng.normal(size=(n, n)), 0.05, 2.5)
    albedo[0, 1] = 0.0  # no data: albedo byte 0 (height stored anyway)
    p = "d" if double else "f"
    out = label + struct.pack(">f", 0.0015) + struct.pack("<H", q) + struct.pack(">xxx" + p * 3, *v)
    out += rot.T.astype(">f8" if double else ">f4").tobytes() + struct.pack(">f" + "x" * 5, hscale)
    data = np.rec.fromarrays([np.rint(heights / hscale).ravel(), np.rint(albedo * 100).ravel()],
                             dtype=[("h", ">i2"), ("a", "u1")])  # fmt: skip
    pad = 72 * int(np.ceil(n * n * 3 / 72)) - n * n * 3
    out += data.tobytes() + b"\x00" * pad
    truth = {"v": v, "ux": rot[:, 0], "uy": rot[:, 1], "uz": rot[:, 2], "hscale": hscale,
             "raw_h": np.rint(heights / hscale), "raw_a": np.rint(albedo * 100)}  # fmt: skip
    return out, truth


@pytest.mark.parametrize(
    "label, double", [(b"SINGLE", False), (b"DOUBLE", True), (b"DOUBLE", False)]
)  # GIANT also writes DOUBLE over the single layout when no precision was set
def test_giant_maplets_read_value_for_value(label, double):
    rng = np.random.default_rng(7)
    q = 3
    data, t = _giant_maplet(q, label, double, rng)
    assert (len(data) == map_file_size(q)) != double
    m = MapFile.parse(data, "GM0001.MAP")
    assert m.precision == ("double" if double else "single") and m.q == q and m.label == label
    cast = np.float64 if double else np.float32
    for key in ("v", "ux", "uy", "uz"):
        assert np.array_equal(np.array(getattr(m, key)), np.asarray(t[key]).astype(cast).astype(np.float64))
    assert m.hscale == float(np.float32(t["hscale"])) and m.scale == float(np.float32(0.0015))
    assert np.array_equal(m.raw_heights, t["raw_h"]) and np.array_equal(m.raw_albedo, t["raw_a"])
    # albedo byte 0 is no data (SPC READ_MAP, GIANT): height 0 there, null in info
    assert m.missing[0, 1] and m.raw_heights[0, 1] != 0 and m.heights[0, 1] == 0.0
    assert m.to_bytes() == data  # written back in its own layout
    info = spc_info_text(data, "GM0001.MAP")
    assert info["heights_km"][0][1] is None and info["albedo"][0][1] is None
    k = (2, 5)
    assert info["heights_km"][k[0]][k[1]] == pytest.approx(t["raw_h"][k] * m.hscale * m.scale, rel=1e-12)
    assert info["albedo"][k[0]][k[1]] == t["raw_a"][k] / 100.0


def test_map_heights_km_are_raw_times_hscale_times_scale_and_positions_follow():
    """READ_MAP: HT = HSCALE * i16, in SCALE units (GET_HEIGHTS: P = V + SCALE (I UY + J UX + HT UZ));
    Terrasaur Maplet2FITS: h_km = i16 * hscale * scale."""
    rng = np.random.default_rng(2)
    data, t = _giant_maplet(2, b"UNUSED", False, rng)
    m = MapFile.parse(data, "H.MAP")
    j, i = 4, 1  # file order [J + Q, I + Q]
    h_km = float(t["raw_h"][j, i]) * m.hscale * m.scale
    assert m.heights_km[j, i] == pytest.approx(h_km, rel=1e-15)
    p = m.positions()[j, i]
    expect = (
        np.array(m.v)
        + m.scale * ((i - 2) * np.array(m.uy) + (j - 2) * np.array(m.ux))
        + h_km * np.array(m.uz)
    )
    assert np.allclose(p, expect, rtol=0, atol=1e-13)


def test_terrasaur_ola_maplet_negative_byte_72():
    rng = np.random.default_rng(5)
    data, t = _giant_maplet(2, b"UNUSED", False, rng)
    head = bytearray(data)
    head[0:4] = np.array([0.125, 2.0], "<f2").tobytes()  # intensity min and range (float16, little-endian)
    head[71] = 0xFE  # -2 as a signed byte: OLA
    m = MapFile.parse(bytes(head), "OLA.MAP")
    assert m.is_ola and m.flag == 0xFE and m.to_bytes() == bytes(head)
    k = (3, 3)
    assert m.albedo[k] == pytest.approx(0.125 + t["raw_a"][k] / 199.0 * 2.0, rel=1e-12)
    spc = MapFile.parse(data, "SPC.MAP")
    assert not spc.is_ola and spc.albedo[k] == t["raw_a"][k] / 100.0


def test_map_writer_marks_dark_valid_pixels_as_data():
    n = 5
    albedo = np.ones((n, n))
    albedo[1, 1] = 0.001  # rounds to byte 0, which SPC would read as no data
    valid = np.ones((n, n), bool)
    valid[2, 3] = False
    m = MapFile.from_heights("D0001", scale=0.001, v=(1, 0, 0), ux=(0, 1, 0), uy=(0, 0, 1), uz=(1, 0, 0),
                             heights=np.full((n, n), 0.5), albedo=albedo, valid=valid)  # fmt: skip
    assert m.raw_albedo[1, 1] == 1 and not m.missing[1, 1]
    assert m.missing[2, 3] and m.raw_heights[2, 3] == 0 and m.raw_albedo[2, 3] == 0
    back = MapFile.parse(m.to_bytes(), "D0001.MAP")
    assert back.to_bytes() == m.to_bytes() and np.array_equal(back.missing, m.missing)


def test_map_of_wrong_size_names_the_file():
    rng = np.random.default_rng(1)
    data, _ = _giant_maplet(3, b"DOUBLE", True, rng)
    with pytest.raises(InputFileError, match=r"S\.MAP: QSZ 3 needs"):
        MapFile.parse(data[:150], "S.MAP")


def test_sbmt_distributed_sum_layout_with_f10_4_k_matrix_and_cross_term():
    """The layout of SUMFILEs SBMT distributes (DART DRACO): ``F10.4`` K-matrix with K21 != 0,
    two blanks before each label, empty LIMB FITS."""
    v = lambda xs, label: "".join(_fd(x) for x in xs) + "  " + label  # noqa: E731
    text = "\n".join(
        [
            "D0000000001G",
            "2022 SEP 26 23:14:12.737",
            f"{1024:6d}{1024:6d}{9728:6d}{65535:6d}" + " " * 38 + "NPX, NLN, THRSH",
            v((2628.3343, 512.5, 512.5), "MMFL, CTR"),
            v(SC, " SCOBJ"),
            v(CX, " CX"),
            v(CY, " CY"),
            v(CZ, " CZ"),
            v(SZ, "SZ"),
            "".join(f"{x:10.4f}" for x in (76.9229, 0.0, 0.0, 0.0031, -76.9262, 0.0)) + "  K-MATRIX",
            "".join(_fd(0.0, 15, 5) for _ in range(4)) + "  DISTORTION",
            v((0.015, 0.015, 0.015), "SIGMA_VSO"),
            v((1e-4, 1e-4, 1e-4), "SIGMA_PTG"),
            "LANDMARKS",
            "EP0003    267.50    797.58",
            "EP0004    279.79    781.35",
            "LIMB FITS",
            "END FILE",
        ]
    )
    s = SumFile.parse(text + "\n", "D0000000001G.SUM")
    assert s.kmat == (76.9229, 0.0, 0.0, 0.0031, -76.9262, 0.0) and s.t1 == 9728 and s.mmfl == 2628.3343
    assert s.landmarks == [("EP0003", 267.5, 797.58), ("EP0004", 279.79, 781.35)] and s.limbs == []
    info = spc_info_text(text, "D0000000001G.SUM")
    assert info["kmat"] == [76.9229, 0.0, 0.0, 0.0031, -76.9262, 0.0]
    assert info["sigma_ptg_rad"] == [1e-4, 1e-4, 1e-4] and info["sigma_vso_km"] == [0.015, 0.015, 0.015]
    assert info["landmarks"] == [["EP0003", 267.5, 797.58], ["EP0004", 279.79, 781.35]]


def test_annotated_sum_with_hash_comments_reads_as_the_plain_file():
    """The SPC wiki shows SUMFILEs with ``# ...`` notes after the lines; they are not data."""
    plain = _spc_sum_lines()
    notes = [f"{line}   # note {k}" for k, line in enumerate(plain)]
    notes.insert(15, "# a whole-line note inside LANDMARKS")
    assert SumFile.parse("\n".join(notes), "W.SUM") == SumFile.parse("\n".join(plain), "W.SUM")


def test_bigmap_lmk_with_labels_on_line_1_and_on_a_pictures_row():
    """BIGFILES LMKs label line 1 (``NAME, HFLAG,``) and the first PICTURES row (SPC wiki)."""
    lines = _spc_lmk(True).splitlines()
    lines[0] = lines[0].rstrip() + "  NAME, HFLAG,"
    lines[10] = lines[10].rstrip() + "  IMAGE, PIXEL/LINE LOCATION OF BIGMAP"
    lmk = LmkFile.parse("\n".join(lines), "BG0001.LMK")
    assert lmk.head_extra == ["0.2500", "0.0500", "NAME,", "HFLAG,"]
    assert lmk.pictures[0] == ("P0001", 512.25, 100.5)
    assert lmk.picture_tails == {"P0001": "IMAGE, PIXEL/LINE LOCATION OF BIGMAP", "P0002": "*"}
    again = LmkFile.parse(lmk.format(), "again.LMK")
    assert again == lmk and again.format() == lmk.format()
