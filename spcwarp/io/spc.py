"""Gaskell SPC working files, read and written (docs/spc-files.md): one class per file kind.

:class:`SumFile` (``SUMFILES/PIC.SUM``), :class:`NomFile` (``NOMINALS/PIC.NOM``), :class:`LmkFile`
(``LMKFILES/NAME.LMK``), :class:`MapFile` (``MAPFILES/NAME.MAP``, binary), :class:`PictList`
(``PICTLIST.TXT``) and :class:`LmrkList` (``LMRKLIST.TXT``). SHAPE.TXT is an ICQ model:
:mod:`spcwarp.io.icq`. Conversions to the project's types are in :mod:`spcwarp.io.spcconvert`.

Every class has ``read(path)`` / ``parse(text_or_bytes, name)`` and ``write(path)`` / ``format()``.
The classes keep the file's own units (km, mm, px/mm) and its 1-based pixel coordinates; each
attribute's docstring names the line (or bytes) of the file it comes from.

Rules the ASCII readers follow, as real SPC files need them:

- Lines are read **by position** (the labels at their ends differ between writers and are ignored);
  fields are separated by blanks or tabs, trailing blanks (SPC pads lines to 80 columns) are dropped,
  lines may end in LF, CRLF or CR, and section keywords (``LANDMARKS``...) are matched in any case.
- Numbers may use a ``D``, ``d``, ``E`` or ``e`` exponent, mixed in one file, or none (``1.0D0``,
  ``117``); a three-digit exponent written without its letter (Fortran's ``0.1234567890-100``) is
  read too. Fixed-width fields that touch (``0.00000-117.63600``, ``-0.1234D+01-0.5678D+00``) are
  split where a sign follows a digit.
- In SUM, NOM and LMK text a ``#`` at the start of a line or after a blank starts a note, not read
  (annotated copies add them).
- Bad input raises :class:`~spcwarp.core.errors.InputFileError` naming ``file:line``.

What this module writes: SPC's own layout (blank-padded 80-column lines, ``D`` exponents with ten
significant digits, pixel rows with two decimals), with more digits only where a value needs them to
read back exactly (:func:`format_lossless`, :func:`format_fixed`), so a file written here reads back
to the same values and writes again to the same bytes, and a file of another writer read and written
here keeps every value.

Examples
--------
>>> from spcwarp.io.spc import SumFile
>>> s = SumFile(name="P0001", utc="2020 JAN 01 00:00:00.000", npx=64, nln=48,
...             mmfl=100.0, ctr=(32.5, 24.5), scobj=(0.0, 0.0, -10.0),
...             cx=(1.0, 0.0, 0.0), cy=(0.0, 1.0, 0.0), cz=(0.0, 0.0, 1.0), sz=(0.0, 0.6, 0.8),
...             kmat=(100.0, 0.0, 0.0, 0.0, 100.0, 0.0), landmarks=[("AA0001", 30.25, 20.5)])
>>> text = s.format()
>>> text.splitlines()[4].split()[:3]
['0.0000000000D+00', '0.0000000000D+00', '-0.1000000000D+02']
>>> back = SumFile.parse(text, "P0001.SUM")
>>> back.format() == text, back.landmarks
(True, [('AA0001', 30.25, 20.5)])
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from spcwarp.core.atomic import atomic_path
from spcwarp.core.errors import InputFileError, SpcwarpError

SPC_LINE_WIDTH = 80
"""SPC pads every ASCII line with blanks to this many columns; so does this module."""

SPC_LABEL_COLUMN = 63
"""Column (0-based) where this module writes the label of a value line (``SCOBJ``, ``CX``...)."""

MAP_RECORD = 72
"""Bytes per record of a MAP file."""

MAP_PIXELS_PER_RECORD = 24
"""Pixels per MAP data record (a big-endian int16 height and an albedo byte each)."""

MAP_HEIGHT_RANGE = 30000.0
"""HSCALE = max(|h|, 1) / MAP_HEIGHT_RANGE: the largest height is stored as +-30000."""

# A Fortran number: a mantissa, then an exponent written with D, d, E or e, or (Fortran's form when
# the exponent has three digits, ``0.1234567890-100``) a sign and three digits after a mantissa with a
# decimal point and no letter.
_FLOAT = r"[+-]?(?:(?:\d+\.\d*|\.\d+)(?:[DdEe][+-]?\d+|[+-]\d{3}(?![\d.]))?|\d+(?:[DdEe][+-]?\d+)?)"
_NUMBER = re.compile(f"^{_FLOAT}$")
_RUN = re.compile(_FLOAT)
_LETTERLESS = re.compile(r"(?<=[\d.])([+-]\d{3})$")
_COMMENT = re.compile(r"(^|[ \t])#.*$")

__all__ = [
    "SPC_LINE_WIDTH",
    "SPC_LABEL_COLUMN",
    "MAP_RECORD",
    "MAP_PIXELS_PER_RECORD",
    "MAP_HEIGHT_RANGE",
    "SPC_KINDS",
    "parse_number",
    "split_fields",
    "format_d",
    "format_lossless",
    "format_fixed",
    "parse_utc",
    "format_utc",
    "map_file_size",
    "SumFile",
    "NomFile",
    "LmkFile",
    "MapFile",
    "PictList",
    "LmrkList",
    "read_spc_file",
    "spc_info",
]


def split_fields(text: str) -> list[str]:
    """The blank-separated fields of a line, with run-together fixed-width numbers split.

    Fortran ``F10.5`` fields of negative numbers touch (``0.00000-117.63600``); such a field is split
    where a sign follows a digit. A field that is not made of numbers is kept whole (a label).

    Examples
    --------
    >>> from spcwarp.io.spc import split_fields
    >>> split_fields("  117.64700   0.00000-117.63600   K-MATRIX")
    ['117.64700', '0.00000', '-117.63600', 'K-MATRIX']
    """
    out: list[str] = []
    for token in text.split():
        if _NUMBER.match(token):
            out.append(token)
            continue
        parts = _RUN.findall(token)
        out.extend(parts if parts and "".join(parts) == token else [token])
    return out


# ---------------------------------------------------------------------------------------------------
# numbers and lines
# ---------------------------------------------------------------------------------------------------
def parse_number(token: str, path: str = "<text>", line: int | None = None) -> float:
    """A Fortran number (``D``, ``d``, ``E`` or ``e`` exponent) as float64.

    Parameters
    ----------
    token : str
    path, line : where it came from (for the error message)

    Raises
    ------
    InputFileError
        When ``token`` is not a number, naming ``path:line``.

    Examples
    --------
    >>> from spcwarp.io.spc import parse_number
    >>> parse_number("0.1204711641E+03"), parse_number("-0.4173827993D+00"), parse_number("1.5d-3")
    (120.4711641, -0.4173827993, 0.0015)
    """
    t = token.strip()
    m = _NUMBER.match(t)
    if not m:
        raise InputFileError(path, f"{token!r} is not a number", line)
    value = float(_LETTERLESS.sub(r"E\1", t.replace("D", "E").replace("d", "e")))
    if not math.isfinite(value):
        raise InputFileError(path, f"{token!r} is not a finite number", line)
    return value


def format_d(value: float, digits: int = 10, width: int = 20) -> str:
    """``value`` in Fortran ``Dw.d`` form (``0.1234567890D+03``), right-aligned in ``width`` columns.

    Examples
    --------
    >>> from spcwarp.io.spc import format_d
    >>> format_d(-13.70861202), format_d(0.0, 5, 15)
    ('   -0.1370861202D+02', '    0.00000D+00')
    """
    v = float(value)
    if not math.isfinite(v):
        raise SpcwarpError(f"cannot write {value!r} to an SPC file (not a finite number)")
    if v == 0.0:
        return f"0.{'0' * digits}D+00".rjust(width)
    m, e = f"{abs(v):.{digits - 1}e}".split("e")
    exp = int(e) + 1
    sign = "-" if v < 0 else ""
    return f"{sign}0.{m.replace('.', '')}D{'+' if exp >= 0 else '-'}{abs(exp):02d}".rjust(width)


def format_lossless(value: float) -> str:
    """``value`` in ``D`` form with 10 significant digits, or more (up to 17) when 10 do not read back
    to the same float64; right-aligned with at least three blanks before it.

    Examples
    --------
    >>> from spcwarp.io.spc import format_lossless
    >>> format_lossless(0.5125e3), format_lossless(1.4378777439)
    ('    0.5125000000D+03', '    0.14378777439D+01')
    """
    v = float(value)
    for digits in range(10, 18):
        text = format_d(v, digits, digits + 10)
        if digits == 17 or float(text.replace("D", "E")) == v:
            return text
    raise AssertionError("unreachable")  # pragma: no cover


def format_fixed(value: float, decimals: int = 2, width: int = 10) -> str:
    """``value`` with ``decimals`` decimals (SPC's pixel columns), or more (up to 6) when needed to
    read back the same number, in at least ``width`` columns with a blank before it.

    Examples
    --------
    >>> from spcwarp.io.spc import format_fixed
    >>> format_fixed(534.39), format_fixed(10.125), format_fixed(1 / 3)
    ('    534.39', '    10.125', '  0.333333')
    """
    v = float(value)
    if not math.isfinite(v):
        raise SpcwarpError(f"cannot write {value!r} to an SPC file (not a finite number)")
    for d in range(decimals, 7):
        if float(f"{v:.{d}f}") == v:
            break
    text = f"{v:.{d}f}"
    return (" " + text).rjust(width)


def _exact(values: Sequence[float], fmt: str) -> bool:
    return all(float(format(float(v), fmt)) == float(v) for v in values)


def _short(value: float) -> str:
    """Shortest text that reads back to ``value`` (integers without a point)."""
    v = float(value)
    return str(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)


def _pad(text: str) -> str:
    return text.ljust(SPC_LINE_WIDTH) + "\n"


def _labelled(data: str, label: str) -> str:
    if not label:
        return _pad(data)
    return _pad(
        data.ljust(SPC_LABEL_COLUMN) + label if len(data) <= SPC_LABEL_COLUMN - 3 else f"{data}   {label}"
    )


def _vector_line(values: Sequence[float], label: str) -> str:
    return _labelled("".join(format_lossless(v) for v in values), label)


class _Lines:
    """The lines of one text file with a cursor, for position-based parsing."""

    def __init__(self, text: str, path: str, *, comments: bool = False) -> None:
        self.path = path
        if text.startswith("\ufeff"):
            text = text[1:]
        # LF, CRLF or CR line ends; trailing blanks, tabs, NULs and a DOS end-of-file mark dropped
        lines = re.split(r"\r\n|\n|\r", text)
        if comments:  # annotated copies (the SPC wiki's) add "# ..." after a blank
            lines = [_COMMENT.sub("", ln) for ln in lines]
        self.lines = [ln.rstrip(" \t\x00\x1a\x0c") for ln in lines]
        while self.lines and not self.lines[-1].strip():
            self.lines.pop()
        self.i = 0

    @property
    def number(self) -> int:
        return self.i  # 1-based number of the line read last

    def more(self) -> bool:
        return self.i < len(self.lines)

    def next(self, what: str) -> str:
        if self.i >= len(self.lines):
            raise InputFileError(self.path, f"file ends early: {what} expected", self.i + 1)
        self.i += 1
        return self.lines[self.i - 1]

    def peek(self) -> str | None:
        return self.lines[self.i] if self.i < len(self.lines) else None

    def numbers(self, count: int, what: str) -> tuple[list[float], list[str]]:
        """``count`` numbers at the start of the next line, and the words after them (a label)."""
        text = self.next(what)
        tokens = split_fields(text)
        if len(tokens) < count:
            raise InputFileError(
                self.path, f"{what}: {count} numbers expected, found {len(tokens)} fields", self.i
            )
        values = [parse_number(t, self.path, self.i) for t in tokens[:count]]
        return values, tokens[count:]

    def integers(self, count: int, what: str) -> list[int]:
        values, _ = self.numbers(count, what)
        for v in values:
            if not v.is_integer():
                raise InputFileError(self.path, f"{what}: {v!r} is not an integer", self.i)
        return [int(v) for v in values]

    def error(self, message: str) -> InputFileError:
        return InputFileError(self.path, message, self.i)


def _is(line: str | None, keyword: str) -> bool:
    return line is not None and " ".join(line.split()).upper() == keyword


def _rows(
    lines: _Lines,
    stops: Sequence[str],
    what: str,
    minimum: int,
    maximum: int | None,
    *,
    tail: bool = False,
) -> list[tuple[str, list[float], str]]:
    """Rows ``NAME v1 v2 ... [words]`` until one of the ``stops`` keywords (not consumed).

    Each row gives ``(name, numbers, tail)``. With ``tail``, the numbers are the first ``minimum``
    fields and the tail is the rest of the row, fields joined by single blanks (more numbers, or a
    flag such as ``*``); without it every field after the name must be a number and the tail is empty.
    """
    rows = []
    while True:
        peek = lines.peek()
        if peek is None:
            raise InputFileError(lines.path, f"file ends inside {what} (no END FILE)", lines.number + 1)
        if any(_is(peek, s) for s in stops):
            return rows
        text = lines.next(what)
        words = text.split()
        if not words:
            continue
        tokens = [words[0], *split_fields(" ".join(words[1:]))]
        rest = ""
        if tail and len(tokens) - 1 > minimum:
            rest = " ".join(tokens[minimum + 1 :])
            tokens = tokens[: minimum + 1]
        if len(tokens) - 1 < minimum or (maximum is not None and len(tokens) - 1 > maximum):
            shown = f"{minimum}" if maximum == minimum else f"{minimum} to {maximum or 'more'}"
            raise lines.error(f"{what} row {text.strip()!r}: a name and {shown} numbers expected")
        values = [parse_number(t, lines.path, lines.number) for t in tokens[1:]]
        rows.append((tokens[0], values, rest))


def _vec(values: Sequence[float], n: int, name: str) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if len(out) != n:
        raise SpcwarpError(f"{name} must have {n} values, got {len(out)}")
    return out


def _read_text(path: str | os.PathLike) -> str:
    p = Path(path)
    if not p.is_file():
        raise InputFileError(str(p), "no such file")
    data = p.read_bytes()
    if data.startswith(b"\xef\xbb\xbf"):  # a UTF-8 byte-order mark some editors add
        data = data[3:]
    try:
        return data.decode("ascii")
    except UnicodeDecodeError:
        try:
            return data.decode("latin-1")
        except UnicodeDecodeError:  # pragma: no cover - latin-1 decodes every byte
            raise InputFileError(str(p), "not a text file") from None


def _write_text(path: str | os.PathLike, text: str) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(text.encode("ascii"))
    return path


def _check_name(name: str, what: str) -> str:
    name = str(name).strip()
    if not name or any(ch.isspace() for ch in name):
        raise SpcwarpError(f"{what} {name!r} must be one word without blanks")
    return name


# ---------------------------------------------------------------------------------------------------
# SUM
# ---------------------------------------------------------------------------------------------------
@dataclass
class SumFile:
    """One SPC summary file (``SUMFILES/PIC.SUM``): an image's geometry and its measurements.

    Attributes
    ----------
    name : str
        Line 1: the image name (up to 12 characters; blanks stripped).
    utc : str
        Line 2: the UTC of the image, as written (``2005 SEP 21 10:44:07.352``); :meth:`time` parses it.
    npx, nln : int
        Line 3, fields 1-2: samples and lines of the image.
    t1, t2 : int
        Line 3, fields 3-4: the low and high DN thresholds.
    mmfl : float, mm
        Line 4, field 1: focal length.
    ctr : (2,) float, px
        Line 4, fields 2-3: principal point (CTR1 sample, CTR2 line), 1-based pixels.
    scobj : (3,) float, km
        Line 5: vector from the spacecraft to the body centre, body frame.
    cx, cy, cz : (3,) float
        Lines 6-8: the camera's sample axis, line axis and boresight in the body frame (the rows of
        the body-to-camera matrix).
    sz : (3,) float
        Line 9: unit vector from the body towards the Sun, body frame.
    kmat : (6,) float
        Line 10: K11 K12 K13 K21 K22 K23, px/mm (K13, K23: px/mm^2, the X*Y cross terms).
    distortion : (4,) float
        Line 11: D1 (dimensionless), D2 (per mm^2), D3, D4 (per mm). Older SUMFILEs have no line 11
        (two value lines, not three, before ``LANDMARKS``); SPC's own readers then take zeros, and so
        does :meth:`parse` (the lines after it move up by one).
    sigma_vso : (3,) float, km
        Line 12: a-priori sigma of SCOBJ.
    sigma_ptg : (3,) float, rad
        Line 13: a-priori sigma of the pointing.
    landmarks : list of (name, sample, line)
        Rows after ``LANDMARKS``: measured landmark centres, 1-based pixels.
    limbs : list of (name, sample, line, sigma or None)
        Rows after ``LIMB FITS``: limb landmarks, 1-based pixels and the fit sigma when written.

    References
    ----------
    Gaskell et al. (2008), section 2 (the image's camera model and landmark measurements).
    """

    name: str
    utc: str
    npx: int
    nln: int
    mmfl: float
    ctr: tuple[float, float]
    scobj: tuple[float, float, float]
    cx: tuple[float, float, float]
    cy: tuple[float, float, float]
    cz: tuple[float, float, float]
    sz: tuple[float, float, float]
    kmat: tuple[float, ...]
    t1: int = 0
    t2: int = 65535
    distortion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    sigma_vso: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sigma_ptg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    landmarks: list[tuple[str, float, float]] = field(default_factory=list)
    limbs: list[tuple[str, float, float, float | None]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.name = _check_name(self.name, "SUM image name")
        self.utc = str(self.utc).strip()
        self.npx, self.nln, self.t1, self.t2 = (int(v) for v in (self.npx, self.nln, self.t1, self.t2))
        self.mmfl = float(self.mmfl)
        self.ctr = _vec(self.ctr, 2, "CTR")
        for key in ("scobj", "cx", "cy", "cz", "sz", "sigma_vso", "sigma_ptg"):
            setattr(self, key, _vec(getattr(self, key), 3, key.upper()))
        self.kmat = _vec(self.kmat, 6, "K-MATRIX")
        self.distortion = _vec(self.distortion, 4, "DISTORTION")
        self.landmarks = [(_check_name(n, "landmark"), float(s), float(ln)) for n, s, ln in self.landmarks]
        self.limbs = [
            (_check_name(n, "limb landmark"), float(s), float(ln), None if sg is None else float(sg))
            for n, s, ln, sg in self.limbs
        ]

    # -- reading -----------------------------------------------------------------------------------
    @classmethod
    def read(cls, path: str | os.PathLike) -> SumFile:
        """Read a SUM file (see :meth:`parse`)."""
        return cls.parse(_read_text(path), str(path))

    @classmethod
    def parse(cls, text: str, name: str = "<SUM>") -> SumFile:
        """Parse the text of a SUM file; ``name`` is the file named in error messages.

        Raises
        ------
        InputFileError
            Naming ``file:line`` for a missing or malformed line.
        """
        ln = _Lines(text, name, comments=True)
        pic = ln.next("the image name").strip()
        if not pic or len(pic.split()) != 1:
            raise ln.error(f"the image name must be one word, got {pic!r}")
        utc = ln.next("the UTC").strip()
        if not utc:
            raise ln.error("the UTC line is empty")
        npx, nln, t1, t2 = ln.integers(4, "NPX, NLN, T1, T2")
        (mmfl, c1, c2), _ = ln.numbers(3, "MMFL, CTR")
        vectors = {}
        for key in ("SCOBJ", "CX", "CY", "CZ", "SZ"):
            vectors[key], _ = ln.numbers(3, key)
        kmat, _ = ln.numbers(6, "K-MATRIX")
        # Older SUMFILEs have no DISTORTION line (SPC's own readers then take D1-D4 as 0): two value
        # lines, not three, before the first section keyword.
        ahead = [ln.lines[k] for k in range(ln.i, min(ln.i + 3, len(ln.lines)))]
        if len(ahead) == 3 and any(_is(ahead[2], key) for key in _SUM_SECTIONS):
            dist = [0.0, 0.0, 0.0, 0.0]
        else:
            dist, _ = ln.numbers(4, "DISTORTION")
        svso, _ = ln.numbers(3, "SIGMA_VSO")
        sptg, _ = ln.numbers(3, "SIGMA_PTG")
        landmarks: list = []
        limbs: list = []
        seen: set[str] = set()
        while True:
            head = ln.next("LANDMARKS, LIMB FITS or END FILE")
            if _is(head, "END FILE"):
                break
            if _is(head, "LANDMARKS") and "LANDMARKS" not in seen:
                seen.add("LANDMARKS")
                rows = _rows(ln, ("LIMB FITS", "END FILE"), "LANDMARKS", 2, 2)
                landmarks = [(n, v[0], v[1]) for n, v, _ in rows]
            elif _is(head, "LIMB FITS") and "LIMB FITS" not in seen:
                seen.add("LIMB FITS")
                rows = _rows(ln, ("LANDMARKS", "END FILE"), "LIMB FITS", 2, 3)
                limbs = [(n, v[0], v[1], v[2] if len(v) > 2 else None) for n, v, _ in rows]
            elif not head.strip():
                continue
            else:
                raise ln.error(f"LANDMARKS, LIMB FITS or END FILE expected, got {head.strip()!r}")
        try:
            return cls(
                name=pic,
                utc=utc,
                npx=npx,
                nln=nln,
                t1=t1,
                t2=t2,
                mmfl=mmfl,
                ctr=(c1, c2),
                scobj=vectors["SCOBJ"],
                cx=vectors["CX"],
                cy=vectors["CY"],
                cz=vectors["CZ"],
                sz=vectors["SZ"],
                kmat=kmat,
                distortion=dist,
                sigma_vso=svso,
                sigma_ptg=sptg,
                landmarks=landmarks,
                limbs=limbs,
            )
        except SpcwarpError as exc:
            raise InputFileError(name, str(exc)) from None

    # -- writing -----------------------------------------------------------------------------------
    def format(self) -> str:
        """The file's text in SPC's layout (80-column lines, ``D`` exponents, 10 significant digits)."""
        out = [_pad(self.name), _pad(self.utc)]
        out.append(_labelled(f"{self.npx:6d}{self.nln:6d}{self.t1:6d}{self.t2:6d}", "NPX, NLN, THRSH"))
        out.append(_vector_line((self.mmfl, *self.ctr), "MMFL, CTR"))
        for key in ("scobj", "cx", "cy", "cz", "sz"):
            out.append(_vector_line(getattr(self, key), key.upper()))
        if _exact(self.kmat, ".5f") and all(abs(v) < 1e6 for v in self.kmat):
            out.append(
                _labelled(
                    "".join(f"{v:10.5f}".rjust(11 if len(f"{v:.5f}") > 9 else 10) for v in self.kmat),
                    "K-MATRIX",
                )
            )
        else:
            out.append(_labelled("".join(format_lossless(v) for v in self.kmat), "K-MATRIX"))
        if _exact(self.distortion, ".4e"):
            out.append(_labelled("".join(format_d(v, 5, 15) for v in self.distortion), "DISTORTION"))
        else:
            out.append(_labelled("".join(format_lossless(v) for v in self.distortion), "DISTORTION"))
        out.append(_vector_line(self.sigma_vso, "SIGMA_VSO"))
        out.append(_vector_line(self.sigma_ptg, "SIGMA_PTG"))
        out.append(_pad("LANDMARKS"))
        out.extend(_pad(f"{n:<6s}{format_fixed(s)}{format_fixed(ln)}") for n, s, ln in self.landmarks)
        out.append(_pad("LIMB FITS"))
        for n, s, ln, sg in self.limbs:
            sig = "" if sg is None else format_fixed(sg)
            out.append(_pad(f"{n:<6s}{format_fixed(s)}{format_fixed(ln)}{sig}"))
        out.append(_pad("END FILE"))
        return "".join(out)

    def write(self, path: str | os.PathLike) -> Path:
        """Write :meth:`format` to ``path`` (atomically); returns the path."""
        return _write_text(path, self.format())

    # -- values ------------------------------------------------------------------------------------
    def time(self):
        """The UTC of line 2 as a naive :class:`datetime.datetime` (UTC).

        Raises
        ------
        SpcwarpError
            When line 2 is not ``YYYY MON DD HH:MM:SS[.fff]``.
        """
        return parse_utc(self.utc)

    @property
    def kmatrix(self) -> np.ndarray:
        """(2, 3) float64, line 10 as rows (sample, line), px/mm (column 3: px/mm^2)."""
        return np.array(self.kmat, dtype=np.float64).reshape(2, 3)

    @property
    def axes(self) -> np.ndarray:
        """(3, 3) float64, rows CX, CY, CZ (lines 6-8): the body-to-camera rotation."""
        return np.array([self.cx, self.cy, self.cz], dtype=np.float64)

    def info(self) -> dict:
        """The file's content as a JSON-ready dict in the file's units (``spcwarp spc info``)."""
        return {
            "kind": "sum",
            "name": self.name,
            "utc": self.utc,
            "npx": self.npx,
            "nln": self.nln,
            "t1": self.t1,
            "t2": self.t2,
            "mmfl": self.mmfl,
            "ctr": list(self.ctr),
            "scobj_km": list(self.scobj),
            "cx": list(self.cx),
            "cy": list(self.cy),
            "cz": list(self.cz),
            "sz": list(self.sz),
            "kmat": list(self.kmat),
            "distortion": list(self.distortion),
            "sigma_vso_km": list(self.sigma_vso),
            "sigma_ptg_rad": list(self.sigma_ptg),
            "landmarks": [[n, s, ln] for n, s, ln in self.landmarks],
            "limbs": [[n, s, ln] for n, s, ln, _ in self.limbs],
        }


_SUM_SECTIONS = ("LANDMARKS", "LIMB FITS", "END FILE")

_MONTHS = ("JAN", "FEB", "MAR", "APR", "MAY", "JUN", "JUL", "AUG", "SEP", "OCT", "NOV", "DEC")


def parse_utc(text: str):
    """``YYYY MON DD HH:MM:SS[.ffffff]`` (SPC's UTC lines) as a naive UTC :class:`datetime.datetime`.

    Examples
    --------
    >>> from spcwarp.io.spc import parse_utc
    >>> parse_utc("2005 SEP 21 10:44:07.352").isoformat()
    '2005-09-21T10:44:07.352000'
    """
    import datetime

    m = re.match(r"^\s*(\d{4})\s+([A-Za-z]{3})\s+(\d{1,2})\s+(\d{1,2}):(\d{2}):(\d{2})(\.\d*)?\s*$", text)
    if not m or m.group(2).upper() not in _MONTHS:
        raise SpcwarpError(f"UTC {text!r} is not 'YYYY MON DD HH:MM:SS.fff'")
    frac = m.group(7) or ""
    micro = round(float(frac) * 1e6) if len(frac) > 1 else 0
    base = datetime.datetime(
        int(m.group(1)),
        _MONTHS.index(m.group(2).upper()) + 1,
        int(m.group(3)),
        int(m.group(4)),
        int(m.group(5)),
        int(m.group(6)),
    )
    return base + datetime.timedelta(microseconds=micro)


def format_utc(moment) -> str:
    """A :class:`datetime.datetime` (UTC) as SPC writes it: ``2005 SEP 21 10:44:07.352`` (milliseconds).

    Examples
    --------
    >>> import datetime
    >>> from spcwarp.io.spc import format_utc
    >>> format_utc(datetime.datetime(2019, 3, 14, 19, 1, 23, 961000))
    '2019 MAR 14 19:01:23.961'
    """
    import datetime

    ms = round(moment.microsecond / 1000)
    moment = moment.replace(microsecond=0) + datetime.timedelta(milliseconds=ms)
    return (
        f"{moment.year:04d} {_MONTHS[moment.month - 1]} {moment.day:02d} "
        f"{moment.hour:02d}:{moment.minute:02d}:{moment.second:02d}.{moment.microsecond // 1000:03d}"
    )


# ---------------------------------------------------------------------------------------------------
# NOM
# ---------------------------------------------------------------------------------------------------
@dataclass
class NomFile:
    """One SPC nominal file (``NOMINALS/PIC.NOM``): the a-priori state of an image.

    Attributes
    ----------
    name : str
        Line 1: the image name.
    velocity : (3,) float
        Line 2, fields 1-3: the spacecraft velocity unit vector.
    frame : str
        Line 2, the words after the velocity: the frame label of SIGMA_VSO (``BOD_FRAME``...).
    scobj : (3,) float, km
        Line 3: nominal spacecraft-to-body-centre vector, body frame.
    sigma_vso : (3,) float, km
        Line 4: its sigma.
    cx, cy, cz : (3,) float
        Lines 5-7: nominal camera axes in the body frame.
    sigma_ptg : (3,) float, rad
        Line 8: pointing sigma.
    extra : list of str
        Lines 9 up to ``END FILE`` (the DYNAMICS entries), kept as written (trailing blanks dropped).
    """

    name: str
    scobj: tuple[float, float, float]
    cx: tuple[float, float, float]
    cy: tuple[float, float, float]
    cz: tuple[float, float, float]
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame: str = "BOD_FRAME"
    sigma_vso: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sigma_ptg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    extra: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.name = _check_name(self.name, "NOM image name")
        for key in ("velocity", "scobj", "cx", "cy", "cz", "sigma_vso", "sigma_ptg"):
            setattr(self, key, _vec(getattr(self, key), 3, key.upper()))
        self.frame = " ".join(str(self.frame).split())
        self.extra = [str(x).rstrip() for x in self.extra]

    @classmethod
    def read(cls, path: str | os.PathLike) -> NomFile:
        """Read a NOM file (see :meth:`parse`)."""
        return cls.parse(_read_text(path), str(path))

    @classmethod
    def parse(cls, text: str, name: str = "<NOM>") -> NomFile:
        """Parse the text of a NOM file; errors name ``file:line``."""
        ln = _Lines(text, name, comments=True)
        pic = ln.next("the image name").strip()
        if not pic or len(pic.split()) != 1:
            raise ln.error(f"the image name must be one word, got {pic!r}")
        vel, frame = ln.numbers(3, "the velocity and frame")
        values = {}
        for key in ("SCOBJ", "SIGMA_VSO", "CX", "CY", "CZ", "SIGMA_PTG"):
            values[key], _ = ln.numbers(3, key)
        extra = []
        # GIANT's Nominal writer ends a file it did not read with SIGMA_PTG (no END FILE): the end of
        # the text ends the file too.
        while ln.more():
            line = ln.next("END FILE")
            if _is(line, "END FILE"):
                break
            extra.append(line)
        try:
            return cls(
                name=pic,
                velocity=vel,
                frame=" ".join(frame),
                scobj=values["SCOBJ"],
                sigma_vso=values["SIGMA_VSO"],
                cx=values["CX"],
                cy=values["CY"],
                cz=values["CZ"],
                sigma_ptg=values["SIGMA_PTG"],
                extra=extra,
            )
        except SpcwarpError as exc:
            raise InputFileError(name, str(exc)) from None

    def format(self) -> str:
        """The file's text in SPC's layout."""
        out = [_pad(self.name), _vector_line(self.velocity, self.frame)]
        for key, label in (
            ("scobj", "SCOBJ"),
            ("sigma_vso", "SIGMA_VSO"),
            ("cx", "CX"),
            ("cy", "CY"),
            ("cz", "CZ"),
            ("sigma_ptg", "SIGMA_PTG"),
        ):
            out.append(_vector_line(getattr(self, key), label))
        out.extend(_pad(x) for x in self.extra)
        out.append(_pad("END FILE"))
        return "".join(out)

    def write(self, path: str | os.PathLike) -> Path:
        """Write :meth:`format` to ``path`` (atomically)."""
        return _write_text(path, self.format())

    @property
    def axes(self) -> np.ndarray:
        """(3, 3) float64, rows CX, CY, CZ (lines 5-7)."""
        return np.array([self.cx, self.cy, self.cz], dtype=np.float64)

    def info(self) -> dict:
        """JSON-ready content under the SUMFILE's key names (``spcwarp spc info``)."""
        return {
            "kind": "nom",
            "name": self.name,
            "scobj_km": list(self.scobj),
            "cx": list(self.cx),
            "cy": list(self.cy),
            "cz": list(self.cz),
            "sigma_vso_km": list(self.sigma_vso),
            "sigma_ptg_rad": list(self.sigma_ptg),
        }


# ---------------------------------------------------------------------------------------------------
# LMK
# ---------------------------------------------------------------------------------------------------
@dataclass
class LmkFile:
    """One SPC landmark file (``LMKFILES/NAME.LMK``).

    Attributes
    ----------
    name : str
        Line 1, field 1: the landmark name (6 characters in SPC).
    hflag : str
        Line 1, field 2: ``T`` or ``F``.
    head_extra : list of str
        Line 1, further fields (bigmaps add some), kept as words.
    q : int
        Line 2, field 1: QSZ, the half-size; the map has 2 Q + 1 pixels a side.
    scale : float, km per map pixel
        Line 2, field 2.
    horizon : (4,) float
        Line 3 (``-1 -1 -1 -1``: unused).
    sigkm, rmslmk : float, km
        Line 4.
    vlm : (3,) float, km
        Line 5: the landmark's body-fixed position.
    ux, uy, uz : (3,) float
        Lines 6-8: the map axes in the body frame; UZ is the local normal.
    sigma_lmk : (3,) float, km
        Line 9.
    pictures : list of (picture, sample, line)
        Rows after ``PICTURES``: where the landmark was measured, 1-based pixels.
    overlaps : list of (name, tuple of float)
        Rows after ``MAP OVERLAPS`` (three numbers whose meaning SPC does not document; kept).
    limbs : list of (picture, tuple of float)
        Rows after ``LIMB FITS``.
    picture_tails : dict of str to str
        For a ``PICTURES`` row with fields after its sample and line (a flag such as ``*``, or more
        numbers), those fields by picture name, kept as written (single blanks) and written back.
    """

    name: str
    q: int
    scale: float
    vlm: tuple[float, float, float]
    ux: tuple[float, float, float]
    uy: tuple[float, float, float]
    uz: tuple[float, float, float]
    hflag: str = "T"
    head_extra: list[str] = field(default_factory=list)
    horizon: tuple[float, float, float, float] = (-1.0, -1.0, -1.0, -1.0)
    sigkm: float = 0.0
    rmslmk: float = 0.0
    sigma_lmk: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pictures: list[tuple[str, float, float]] = field(default_factory=list)
    overlaps: list[tuple[str, tuple[float, ...]]] = field(default_factory=list)
    limbs: list[tuple[str, tuple[float, ...]]] = field(default_factory=list)
    picture_tails: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.name = _check_name(self.name, "LMK landmark name")
        self.picture_tails = {
            str(k): " ".join(str(v).split()) for k, v in self.picture_tails.items() if str(v).strip()
        }
        self.hflag = str(self.hflag).strip() or "T"
        self.head_extra = [str(x) for x in self.head_extra]
        self.q = int(self.q)
        self.scale = float(self.scale)
        self.horizon = _vec(self.horizon, 4, "HORIZON")
        self.sigkm, self.rmslmk = float(self.sigkm), float(self.rmslmk)
        for key in ("vlm", "ux", "uy", "uz", "sigma_lmk"):
            setattr(self, key, _vec(getattr(self, key), 3, key.upper()))
        self.pictures = [(_check_name(n, "picture"), float(s), float(ln)) for n, s, ln in self.pictures]
        self.overlaps = [(_check_name(n, "overlap"), tuple(float(v) for v in vs)) for n, vs in self.overlaps]
        self.limbs = [(_check_name(n, "limb picture"), tuple(float(v) for v in vs)) for n, vs in self.limbs]

    @classmethod
    def read(cls, path: str | os.PathLike) -> LmkFile:
        """Read an LMK file (see :meth:`parse`)."""
        return cls.parse(_read_text(path), str(path))

    @classmethod
    def parse(cls, text: str, name: str = "<LMK>") -> LmkFile:
        """Parse the text of an LMK file; errors name ``file:line``."""
        ln = _Lines(text, name, comments=True)
        head = ln.next("NAME HFLAG").split()
        if not head:
            raise ln.error("the first line must hold the landmark name")
        (q, scale), _ = ln.numbers(2, "QSZ, SCALE")
        if not q.is_integer() or q < 1:
            raise ln.error(f"QSZ must be an integer >= 1, got {q!r}")
        if not scale > 0:
            raise ln.error(f"SCALE must be positive, got {scale!r}")
        horizon, _ = ln.numbers(4, "HORIZON")
        (sigkm, rmslmk), _ = ln.numbers(2, "SIGKM, RMSLMK")
        values = {}
        for key in ("VLM", "UX", "UY", "UZ", "SIGMA_LMK"):
            values[key], _ = ln.numbers(3, key)
        sections: dict[str, list] = {}
        stops = ("PICTURES", "MAP OVERLAPS", "LIMB FITS", "END FILE")
        while True:
            line = ln.next("PICTURES, MAP OVERLAPS, LIMB FITS or END FILE")
            key = " ".join(line.split()).upper()
            if key == "END FILE":
                break
            if key in stops and key not in sections:
                if key == "PICTURES":
                    sections[key] = _rows(ln, stops, key, 2, None, tail=True)
                else:
                    sections[key] = _rows(ln, stops, key, 0, None)
            elif not key:
                continue
            else:
                raise ln.error(
                    f"PICTURES, MAP OVERLAPS, LIMB FITS or END FILE expected, got {line.strip()!r}"
                )
        try:
            return cls(
                name=head[0],
                hflag=head[1] if len(head) > 1 else "T",
                head_extra=head[2:],
                q=int(q),
                scale=scale,
                horizon=horizon,
                sigkm=sigkm,
                rmslmk=rmslmk,
                vlm=values["VLM"],
                ux=values["UX"],
                uy=values["UY"],
                uz=values["UZ"],
                sigma_lmk=values["SIGMA_LMK"],
                pictures=[(n, v[0], v[1]) for n, v, _ in sections.get("PICTURES", [])],
                picture_tails={n: t for n, _, t in sections.get("PICTURES", []) if t},
                overlaps=[(n, tuple(v)) for n, v, _ in sections.get("MAP OVERLAPS", [])],
                limbs=[(n, tuple(v)) for n, v, _ in sections.get("LIMB FITS", [])],
            )
        except SpcwarpError as exc:
            raise InputFileError(name, str(exc)) from None

    def format(self) -> str:
        """The file's text in SPC's layout."""
        head = " ".join([f"{self.name:<6s}", f"  {self.hflag}", *self.head_extra])
        out = [_pad(head)]
        out.append(_labelled(f"{self.q:8d}" + format_lossless(self.scale), "SIZE, SCALE(KM)"))
        if _exact(self.horizon, ".0f"):
            out.append(_labelled("".join(f"{int(v):10d}" for v in self.horizon), "HORIZON"))
        else:
            out.append(_labelled("".join(format_lossless(v) for v in self.horizon), "HORIZON"))
        out.append(_labelled(format_lossless(self.sigkm) + format_lossless(self.rmslmk), "SIGKM, RMSLMK"))
        for key in ("vlm", "ux", "uy", "uz", "sigma_lmk"):
            out.append(_vector_line(getattr(self, key), key.upper()))
        out.append(_pad("PICTURES"))
        tails = self.picture_tails
        out.extend(
            _pad(f"{n:<12s}{format_fixed(s)}{format_fixed(ln)}" + (f"  {tails[n]}" if tails.get(n) else ""))
            for n, s, ln in self.pictures
        )
        out.append(_pad("MAP OVERLAPS"))
        out.extend(_pad(" ".join([f"{n:<6s}", *(_short(v) for v in vs)])) for n, vs in self.overlaps)
        out.append(_pad("LIMB FITS"))
        out.extend(_pad(" ".join([f"{n:<12s}", *(_short(v) for v in vs)])) for n, vs in self.limbs)
        out.append(_pad("END FILE"))
        return "".join(out)

    def write(self, path: str | os.PathLike) -> Path:
        """Write :meth:`format` to ``path`` (atomically)."""
        return _write_text(path, self.format())

    @property
    def axes(self) -> np.ndarray:
        """(3, 3) float64, rows UX, UY, UZ (lines 6-8)."""
        return np.array([self.ux, self.uy, self.uz], dtype=np.float64)

    def info(self) -> dict:
        """JSON-ready content in the file's units (``spcwarp spc info``)."""
        return {
            "kind": "lmk",
            "name": self.name,
            "q": self.q,
            "scale_km": self.scale,
            "vlm_km": list(self.vlm),
            "ux": list(self.ux),
            "uy": list(self.uy),
            "uz": list(self.uz),
            "pictures": [[n, s, ln] for n, s, ln in self.pictures],
            "overlaps": [[n, *vs] for n, vs in self.overlaps],
        }


# ---------------------------------------------------------------------------------------------------
# MAP
# ---------------------------------------------------------------------------------------------------
_PIXEL = np.dtype([("h", ">i2"), ("a", "u1")])


_MAP_DOUBLE_HEADER = 120
"""Header bytes of GIANT's ``DOUBLE`` maplet: 6 + 4 + 2 + 3 + 12 x 8 + 4 + 5."""


def _double_layout_fits(size: int, q: int) -> bool:
    """A file of ``size`` bytes is GIANT's DOUBLE layout for half-size ``q`` (120 + whole records).

    GIANT labels a maplet ``DOUBLE`` also when it writes the single layout; the two sizes differ by
    48 bytes modulo 72, so the size decides.
    """
    n = 2 * int(q) + 1
    body = size - _MAP_DOUBLE_HEADER
    return body >= 3 * n * n and body % MAP_RECORD == 0 and body - 3 * n * n < MAP_RECORD


def map_file_size(q: int) -> int:
    """Bytes of a MAP file of half-size ``q``: ``72 (1 + ceil((2q + 1)^2 / 24))``.

    Examples
    --------
    >>> from spcwarp.io.spc import map_file_size
    >>> map_file_size(2), map_file_size(49)
    (216, 29520)
    """
    n = 2 * int(q) + 1
    return MAP_RECORD * (1 + -(-(n * n) // MAP_PIXELS_PER_RECORD))


@dataclass
class MapFile:
    """One SPC maplet (``MAPFILES/NAME.MAP``): a binary height and albedo grid, 72-byte records.

    Pixel ``(I, J)``, ``I, J`` in ``-Q..Q``, is array element ``[J + Q, I + Q]`` (file order: ``J``
    slow, ``I`` fast); its body-frame position is ``P = V + SCALE (I UY + J UX + h UZ)`` with ``h``
    in SCALE units (:meth:`positions`).

    Attributes
    ----------
    name : str
        The file name's stem (the file does not hold a name).
    label : bytes
        Bytes 1-6: unused (SPC writes ``b"UNUSED"``, GIANT ``b"SINGLE"`` or ``b"DOUBLE"``; Terrasaur's
        OLA maplets hold two float16 there, see :attr:`albedo`), kept.
    scale : float, km per pixel
        Bytes 7-10, big-endian float32.
    q : int
        Bytes 11-12: QSZ, **little-endian** uint16.
    direction : (3,) int
        Bytes 13-15: uncertainty direction bytes (50, 50, 50).
    v : (3,) float, km
        Bytes 16-27: the map centre, 3 big-endian float32.
    ux, uy, uz : (3,) float
        Bytes 28-39, 40-51, 52-63: the axes, big-endian float32 each.
    hscale : float
        Bytes 64-67: heights are ``raw * hscale`` in SCALE units; big-endian float32.
    sigma : float
        Bytes 68-71: an uncertainty magnitude (50.0), big-endian float32.
    flag : int
        Byte 72 (0..255): unused by SPC; Terrasaur reads it as a signed version byte, negative for an
        OLA maplet (:attr:`is_ola`). Kept.
    raw_heights : (2Q+1, 2Q+1) int16
        Data records: the stored heights, big-endian int16 ``round(h / hscale)``.
    raw_albedo : (2Q+1, 2Q+1) uint8
        Data records: ``round(100 albedo)``. A pixel with albedo byte 0 is missing (:attr:`missing`).
    precision : str
        ``"single"`` (the documented layout) or ``"double"``: GIANT's ``DOUBLE`` maplet, whose V and
        axes are 12 big-endian float64 in bytes 16-111, HSCALE in bytes 112-115 and 5 unused bytes
        after it, a 120-byte header before the pixels (data then padded to whole 72-byte records).
        :meth:`parse` tells the two apart by the file size; :meth:`to_bytes` writes the same layout.
    """

    name: str
    scale: float
    q: int
    v: tuple[float, float, float]
    ux: tuple[float, float, float]
    uy: tuple[float, float, float]
    uz: tuple[float, float, float]
    hscale: float
    raw_heights: np.ndarray
    raw_albedo: np.ndarray
    label: bytes = b"UNUSED"
    direction: tuple[int, int, int] = (50, 50, 50)
    sigma: float = 50.0
    flag: int = 0
    precision: str = "single"

    def __post_init__(self) -> None:
        self.name = str(self.name)
        self.precision = str(self.precision).lower()
        if self.precision not in ("single", "double"):
            raise SpcwarpError(
                f"MAP {self.name}: precision must be 'single' or 'double', got {self.precision!r}"
            )
        self.q = int(self.q)
        if not 1 <= self.q <= 32767:
            raise SpcwarpError(f"MAP {self.name}: QSZ must be in 1..32767, got {self.q}")
        n = 2 * self.q + 1
        f32 = np.float32
        self.scale = float(f32(self.scale))
        self.hscale = float(f32(self.hscale))
        self.sigma = float(f32(self.sigma))
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise SpcwarpError(f"MAP {self.name}: SCALE must be a positive number, got {self.scale!r}")
        if not math.isfinite(self.hscale):
            raise SpcwarpError(f"MAP {self.name}: HSCALE must be finite, got {self.hscale!r}")
        vdtype = np.float64 if self.precision == "double" else f32
        for key in ("v", "ux", "uy", "uz"):
            vals = tuple(float(x) for x in np.asarray(getattr(self, key), dtype=vdtype).reshape(-1))
            if len(vals) != 3 or not all(math.isfinite(x) for x in vals):
                raise SpcwarpError(f"MAP {self.name}: {key.upper()} must be 3 finite numbers")
            setattr(self, key, vals)
        label = bytes(self.label)[:6]
        self.label = label.ljust(6, b" ")
        self.direction = tuple(int(x) & 0xFF for x in self.direction)
        if len(self.direction) != 3:
            raise SpcwarpError(f"MAP {self.name}: direction must be 3 bytes")
        self.flag = int(self.flag) & 0xFF
        h = np.asarray(self.raw_heights)
        a = np.asarray(self.raw_albedo)
        if h.shape != (n, n) or a.shape != (n, n):
            raise SpcwarpError(f"MAP {self.name}: heights and albedo must be ({n}, {n}) for Q = {self.q}")
        if np.any((h < -32768) | (h > 32767)) or np.any((a < 0) | (a > 255)):
            raise SpcwarpError(f"MAP {self.name}: raw heights must fit int16 and albedo uint8")
        self.raw_heights = h.astype(np.int16)
        self.raw_albedo = a.astype(np.uint8)

    @property
    def size(self) -> int:
        """2 Q + 1, pixels a side."""
        return 2 * self.q + 1

    @property
    def missing(self) -> np.ndarray:
        """(N, N) bool, pixels without data: albedo byte 0.

        SPC's ``READ_MAP`` (and GIANT's ``Maplet.read``) skip a pixel whose albedo byte is 0 and
        leave its height 0, whatever height is stored; SPC's writers store such pixels as 0/0.
        """
        return self.raw_albedo == 0

    @property
    def is_ola(self) -> bool:
        """Byte 72 read as a signed byte is negative: Terrasaur's mark of an OLA (lidar) maplet."""
        return self.flag >= 128

    @property
    def heights(self) -> np.ndarray:
        """(N, N) float64, heights in SCALE units along UZ (``raw * hscale``; 0 where missing)."""
        return np.where(self.missing, 0.0, self.raw_heights.astype(np.float64) * self.hscale)

    @property
    def heights_km(self) -> np.ndarray:
        """(N, N) float64, heights in km along UZ (``raw * hscale * scale``)."""
        return self.heights * self.scale

    @property
    def albedo(self) -> np.ndarray:
        """(N, N) float64, albedo (``raw / 100``, 1 = average; 0 where missing).

        For an OLA maplet (:attr:`is_ola`) the byte is a relative intensity, ``min + raw / 199 range``,
        with ``min`` and ``range`` the little-endian float16 values of bytes 1-2 and 3-4 (Terrasaur's
        ``Maplet2FITS``).
        """
        raw = self.raw_albedo.astype(np.float64)
        if self.is_ola:
            lo, span = (float(x) for x in np.frombuffer(self.label[:4], "<f2"))
            value = lo + raw / 199.0 * span
        else:
            value = raw / 100.0
        return np.where(self.missing, 0.0, value)

    @property
    def axes(self) -> np.ndarray:
        """(3, 3) float64, rows UX, UY, UZ as stored (float32 precision)."""
        return np.array([self.ux, self.uy, self.uz], dtype=np.float64)

    def positions(self) -> np.ndarray:
        """(N, N, 3) float64 body-frame positions in km, ``P(I, J) = V + SCALE (I UY + J UX + h UZ)``.

        Element ``[J + Q, I + Q]`` is pixel ``(I, J)``; missing pixels are placed at ``h = 0``.

        References
        ----------
        Gaskell et al. (2008), section 2.3 (the maplet: heights over a local tangent plane).
        """
        k = np.arange(-self.q, self.q + 1, dtype=np.float64)
        jj, ii = np.meshgrid(k, k, indexing="ij")
        ux, uy, uz = (np.array(u, dtype=np.float64) for u in (self.ux, self.uy, self.uz))
        local = ii[..., None] * uy + jj[..., None] * ux + self.heights[..., None] * uz
        return np.array(self.v, dtype=np.float64) + self.scale * local

    @classmethod
    def from_heights(
        cls,
        name: str,
        *,
        scale: float,
        v: Sequence[float],
        ux: Sequence[float],
        uy: Sequence[float],
        uz: Sequence[float],
        heights: np.ndarray,
        albedo: np.ndarray,
        valid: np.ndarray | None = None,
    ) -> MapFile:
        """A maplet from heights (SCALE units) and albedo arrays in file order ``[J + Q, I + Q]``.

        HSCALE is ``max(|h| over valid pixels with albedo > 0.005, 1) / 30000`` (SPC's rule), heights
        are stored as ``round(h / HSCALE)`` and albedo as ``round(100 albedo)`` clipped to 0..255; a
        valid pixel whose albedo byte would be 0 (read as missing by SPC) gets albedo byte 1.

        Parameters
        ----------
        name : str
        scale : float, km per pixel, keyword-only
        v, ux, uy, uz : (3,) float, keyword-only; centre (km) and axes
        heights : (N, N) float, SCALE units, keyword-only
        albedo : (N, N) float, keyword-only
        valid : (N, N) bool, optional, keyword-only; invalid pixels are stored as 0/0

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.io.spc import MapFile
        >>> m = MapFile.from_heights("AA0001", scale=0.001, v=[1.0, 0.0, 0.0], ux=[0, 1, 0], uy=[0, 0, 1],
        ...                          uz=[1, 0, 0], heights=np.full((5, 5), 2.0), albedo=np.ones((5, 5)))
        >>> len(m.to_bytes()), int(m.raw_heights[0, 0]), round(float(m.heights[0, 0]), 6)
        (216, 30000, 2.0)
        """
        h = np.asarray(heights, dtype=np.float64)
        a = np.asarray(albedo, dtype=np.float64)
        n = h.shape[0]
        if h.ndim != 2 or h.shape != (n, n) or n % 2 == 0 or a.shape != h.shape:
            raise SpcwarpError(f"MAP {name}: heights and albedo must be the same (2Q+1, 2Q+1) shape")
        ok = np.ones(h.shape, bool) if valid is None else np.asarray(valid, dtype=bool)
        if not (np.all(np.isfinite(h[ok])) and np.all(np.isfinite(a[ok]))):
            raise SpcwarpError(f"MAP {name}: heights and albedo of valid pixels must be finite")
        lit = ok & (a > 0.005)
        hmax = max(float(np.abs(h[lit]).max()) if lit.any() else 0.0, 1.0)
        hscale = float(np.float32(hmax / MAP_HEIGHT_RANGE))
        raw_h = np.where(ok, np.rint(np.where(ok, h, 0.0) / hscale), 0.0)
        if np.abs(raw_h).max(initial=0) > 32767:
            raise SpcwarpError(
                f"MAP {name}: heights of dark pixels exceed the int16 range of HSCALE {hscale}"
            )
        raw_a = np.where(ok, np.clip(np.rint(np.where(ok, a, 0.0) * 100.0), 0, 255), 0)
        raw_a = np.where(ok & (raw_a == 0), 1, raw_a)
        return cls(
            name=name,
            scale=scale,
            q=(n - 1) // 2,
            v=tuple(v),
            ux=tuple(ux),
            uy=tuple(uy),
            uz=tuple(uz),
            hscale=hscale,
            raw_heights=raw_h.astype(np.int16),
            raw_albedo=raw_a.astype(np.uint8),
        )

    @classmethod
    def read(cls, path: str | os.PathLike) -> MapFile:
        """Read a MAP file (see :meth:`parse`); the name is the file's stem."""
        p = Path(path)
        if not p.is_file():
            raise InputFileError(str(p), "no such file")
        return cls.parse(p.read_bytes(), str(p))

    @classmethod
    def parse(cls, data: bytes, name: str = "<MAP>") -> MapFile:
        """Parse the bytes of a MAP file; ``name`` (a path) is used in messages and gives the stem.

        Raises
        ------
        InputFileError
            For a file shorter than its header says, or a header with impossible values.
        """
        if len(data) < MAP_RECORD:
            raise InputFileError(name, f"a MAP file has a 72-byte header; this file has {len(data)} bytes")
        head = data[:MAP_RECORD]
        q = int.from_bytes(head[10:12], "little")
        if q < 1:
            raise InputFileError(name, f"QSZ (bytes 11-12, little-endian) is {q}; expected >= 1")
        n = 2 * q + 1
        double = head[0:6] == b"DOUBLE" and _double_layout_fits(len(data), q)
        start = _MAP_DOUBLE_HEADER if double else MAP_RECORD
        need = start + 3 * n * n
        if len(data) < need:
            raise InputFileError(
                name,
                f"QSZ {q} needs {map_file_size(q)} bytes (72 (1 + ceil((2Q+1)^2 / 24))); "
                f"the file has {len(data)}",
            )
        f = np.frombuffer(head[6:10], ">f4")[0]
        if double:
            floats = np.frombuffer(data[15:111], ">f8").astype(np.float64)
            tail = np.frombuffer(data[111:115], ">f4").astype(np.float64)
            hscale, sigma, flag = float(tail[0]), 0.0, 0
            extra = bytes(data[115:120])
        else:
            floats = np.frombuffer(head[15:63], ">f4").astype(np.float64)
            hscale, sigma = (float(x) for x in np.frombuffer(head[63:71], ">f4"))
            flag = head[71]
            extra = b""
        pix = np.frombuffer(data[start:need], dtype=_PIXEL).reshape(n, n)
        stem = Path(name).stem if name and not name.startswith("<") else name
        try:
            m = cls(
                name=stem,
                label=head[0:6],
                scale=float(f),
                q=q,
                direction=tuple(head[12:15]),
                v=floats[0:3],
                ux=floats[3:6],
                uy=floats[6:9],
                uz=floats[9:12],
                hscale=hscale,
                sigma=sigma,
                flag=flag,
                raw_heights=pix["h"].astype(np.int16),
                raw_albedo=pix["a"].copy(),
                precision="double" if double else "single",
            )
        except SpcwarpError as exc:
            raise InputFileError(name, str(exc)) from None
        if extra.strip(b"\x00"):
            raise InputFileError(name, "bytes 116-120 of a DOUBLE maplet header are not zero")
        return m

    def to_bytes(self) -> bytes:
        """The file's bytes: the header record, then the pixels, the last record zero-padded."""
        n = self.size
        if self.precision == "double":
            return self._double_bytes()
        head = bytearray(MAP_RECORD)
        head[0:6] = self.label
        head[6:10] = np.array([self.scale], dtype=">f4").tobytes()
        head[10:12] = int(self.q).to_bytes(2, "little")
        head[12:15] = bytes(self.direction)
        vec = np.array([*self.v, *self.ux, *self.uy, *self.uz, self.hscale, self.sigma], dtype=">f4")
        head[15:71] = vec.tobytes()
        head[71] = self.flag
        pix = np.empty((n, n), dtype=_PIXEL)
        pix["h"] = self.raw_heights
        pix["a"] = self.raw_albedo
        body = pix.tobytes()
        total = map_file_size(self.q)
        return bytes(head) + body + bytes(total - MAP_RECORD - len(body))

    def _double_bytes(self) -> bytes:
        """GIANT's ``DOUBLE`` layout: a 120-byte header, the pixels padded to whole 72-byte records."""
        head = bytearray(_MAP_DOUBLE_HEADER)
        head[0:6] = self.label
        head[6:10] = np.array([self.scale], dtype=">f4").tobytes()
        head[10:12] = int(self.q).to_bytes(2, "little")
        head[12:15] = bytes(self.direction)
        head[15:111] = np.array([*self.v, *self.ux, *self.uy, *self.uz], dtype=">f8").tobytes()
        head[111:115] = np.array([self.hscale], dtype=">f4").tobytes()
        pix = np.empty((self.size, self.size), dtype=_PIXEL)
        pix["h"] = self.raw_heights
        pix["a"] = self.raw_albedo
        body = pix.tobytes()
        return bytes(head) + body + bytes(-len(body) % MAP_RECORD)

    def format(self) -> bytes:
        """Alias of :meth:`to_bytes` (the binary "text" of the file)."""
        return self.to_bytes()

    def write(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_bytes` to ``path`` (atomically)."""
        path = Path(path)
        with atomic_path(path) as tmp:
            tmp.write_bytes(self.to_bytes())
        return path

    def info(self) -> dict:
        """JSON-ready content in the file's units: heights_km and albedo in file order, null where missing."""
        miss = self.missing
        hk = self.heights_km
        al = self.albedo
        return {
            "kind": "map",
            "q": self.q,
            "scale_km": self.scale,
            "v_km": list(self.v),
            "ux": list(self.ux),
            "uy": list(self.uy),
            "uz": list(self.uz),
            "hscale": self.hscale,
            "heights_km": [
                [None if m else float(x) for x, m in zip(r, mr, strict=True)]
                for r, mr in zip(hk, miss, strict=True)
            ],
            "albedo": [
                [None if m else float(x) for x, m in zip(r, mr, strict=True)]
                for r, mr in zip(al, miss, strict=True)
            ],
        }


# ---------------------------------------------------------------------------------------------------
# PICTLIST, LMRKLIST
# ---------------------------------------------------------------------------------------------------
@dataclass
class PictList:
    """``PICTLIST.TXT``: the images SPC uses, one a line from column 2, then ``END``.

    Attributes
    ----------
    entries : list of (flag, name)
        One per line before ``END``: column 1 is the flag (``" "`` in use, ``"!"`` or ``"#"``
        skipped), the name starts in column 2. A line whose first column is not a blank, ``!`` or
        ``#`` is read whole as a name (with flag ``" "``).
    """

    entries: list[tuple[str, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        out = []
        for flag, name in self.entries:
            flag = str(flag) or " "
            if flag not in (" ", "!", "#"):
                raise SpcwarpError(f"PICTLIST flag must be ' ', '!' or '#', got {flag!r}")
            out.append((flag, _check_name(name, "PICTLIST image")))
        self.entries = out

    @property
    def names(self) -> list[str]:
        """Every image name, flagged or not."""
        return [n for _, n in self.entries]

    @property
    def active(self) -> list[str]:
        """Names of the images in use (flag blank)."""
        return [n for f, n in self.entries if f == " "]

    @classmethod
    def read(cls, path: str | os.PathLike) -> PictList:
        """Read a PICTLIST file."""
        return cls.parse(_read_text(path), str(path))

    @classmethod
    def parse(cls, text: str, name: str = "<PICTLIST>") -> PictList:
        """Parse the text; the list ends at ``END`` (required)."""
        ln = _Lines(text, name)
        entries = []
        while True:
            line = ln.next("END")
            if _is(line, "END"):
                break
            if not line.strip():
                continue
            flag, rest = (line[0], line[1:]) if line[0] in " !#" else (" ", line)
            words = rest.split()
            if len(words) != 1:
                raise ln.error(f"one image name expected, got {line.strip()!r}")
            entries.append((flag, words[0]))
        return cls(entries)

    def format(self) -> str:
        """The file's text: ``FLAG NAME`` lines, then ``END``."""
        return "".join(f"{f}{n}\n" for f, n in self.entries) + "END\n"

    def write(self, path: str | os.PathLike) -> Path:
        """Write :meth:`format` to ``path`` (atomically)."""
        return _write_text(path, self.format())


@dataclass
class LmrkList:
    """``LMRKLIST.TXT``: the landmark names, one a line, then ``END``.

    Attributes
    ----------
    names : list of str
        The lines before ``END``, blanks stripped.
    """

    names: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.names = [_check_name(n, "LMRKLIST landmark") for n in self.names]

    @classmethod
    def read(cls, path: str | os.PathLike) -> LmrkList:
        """Read an LMRKLIST file."""
        return cls.parse(_read_text(path), str(path))

    @classmethod
    def parse(cls, text: str, name: str = "<LMRKLIST>") -> LmrkList:
        """Parse the text; the list ends at ``END`` (required)."""
        ln = _Lines(text, name)
        names = []
        while True:
            line = ln.next("END")
            if _is(line, "END"):
                break
            words = line.split()
            if not words:
                continue
            if len(words) != 1:
                raise ln.error(f"one landmark name expected, got {line.strip()!r}")
            names.append(words[0])
        return cls(names)

    def format(self) -> str:
        """The file's text: one name a line, then ``END``."""
        return "".join(f"{n}\n" for n in self.names) + "END\n"

    def write(self, path: str | os.PathLike) -> Path:
        """Write :meth:`format` to ``path`` (atomically)."""
        return _write_text(path, self.format())


# ---------------------------------------------------------------------------------------------------
# any file
# ---------------------------------------------------------------------------------------------------
SPC_KINDS = {".SUM": SumFile, ".NOM": NomFile, ".LMK": LmkFile, ".MAP": MapFile}
"""File suffix (upper case) -> reader class, for :func:`read_spc_file`."""


def read_spc_file(path: str | os.PathLike) -> SumFile | NomFile | LmkFile | MapFile:
    """Read a SUM, NOM, LMK or MAP file, chosen by its suffix (any case).

    Raises
    ------
    InputFileError
        For another suffix or a bad file.
    """
    p = Path(path)
    cls = SPC_KINDS.get(p.suffix.upper())
    if cls is None:
        raise InputFileError(
            str(p), f"not an SPC file kind spcwarp reads (suffix one of {sorted(SPC_KINDS)})"
        )
    return cls.read(p)


def spc_info(path: str | os.PathLike) -> dict:
    """What one SUM, NOM, LMK or MAP file holds, as a JSON-ready dict in the file's units.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.io.spc import MapFile, spc_info
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "AA0001.MAP"
    >>> _ = MapFile.from_heights("AA0001", scale=0.001, v=[1.0, 0, 0], ux=[0, 1, 0], uy=[0, 0, 1], uz=[1, 0, 0],
    ...                          heights=np.zeros((5, 5)), albedo=np.ones((5, 5))).write(path)
    >>> info = spc_info(path)
    >>> info["kind"], info["q"], len(info["heights_km"]), info["albedo"][0][0]
    ('map', 2, 5, 1.0)
    """
    return read_spc_file(path).info()
