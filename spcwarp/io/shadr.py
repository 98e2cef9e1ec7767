"""SHADR gravity tables (docs/formats.md, "SHADR gravity tables"): :func:`read_shadr`, :func:`format_shadr`,
:func:`write_shadr`.

PDS SHADR-style text: a header line (reference radius km, GM km^3/s^2, sigma GM, degree, order,
normalisation state, reference longitude and latitude), then one row ``n, m, C, S[, sigma C, sigma S]``
per coefficient, comma or whitespace separated. The reader returns a
:class:`spcwarp.core.harmonicfield.HarmonicField` in SI units, fully normalised.

Examples
--------
>>> import tempfile, pathlib
>>> import numpy as np
>>> from spcwarp.core.harmonicfield import HarmonicField
>>> from spcwarp.io.shadr import read_shadr, write_shadr
>>> path = pathlib.Path(tempfile.mkdtemp()) / "field.tab"
>>> write_shadr(path, HarmonicField(gm=4.0e5, ref_radius=300.0, C=np.eye(3), S=np.zeros((3, 3))))
>>> g = read_shadr(path)
>>> g.degree, g.gm, g.ref_radius
(2, 400000.0, 300.0)
"""

from __future__ import annotations

import math
import os
import re
import warnings
from pathlib import Path

import numpy as np

from spcwarp.core.atomic import write_text
from spcwarp.core.errors import InputFileError
from spcwarp.core.harmonicfield import HarmonicField, normalisation

MAX_TABLE_DEGREE = 2000
"""Highest degree :func:`read_shadr` accepts: its five (N + 1)^2 float64 tables then take 160 MB."""

TABLE_UNITS = {"km": (1e3, 1e9), "m": (1.0, 1.0)}
"""Units of a table: name -> (metres per radius unit, m^3/s^2 per GM unit). PDS SHADR tables are in km."""

MAX_ESCAPE_SPEED = 1e5
"""m/s: a table whose escape speed sqrt(2 GM / R) at its reference radius exceeds this (above every
planet's, 60 km/s for Jupiter) is refused as read in the wrong unit (SI read as km gives 1000 times the
true speed)."""

RADIUS_FACTOR = 10.0
"""With the shape given, the table's reference radius must lie within this factor of its largest radius."""

DENSITY_RANGE = (100.0, 30000.0)
"""kg/m^3: with the shape's volume given, GM / (G volume) must lie in this range."""

_G = 6.67430e-11  # m^3 kg^-1 s^-2 (CODATA 2018), for the density plausibility check only

_SPLIT = re.compile(r"[,\s]+")


def _numbers(text: str, path: str, line: int, what: str) -> list[float]:
    parts = [s for s in _SPLIT.split(text.strip()) if s]
    try:
        vals = [float(s.replace("D", "E").replace("d", "e")) for s in parts]
    except ValueError as exc:
        raise InputFileError(path, f"{what}: not a number ({exc})", line) from None
    if not all(math.isfinite(v) for v in vals):
        raise InputFileError(path, f"{what}: non-finite value", line)
    return vals


def _integer(value: float, path: str, line: int, name: str) -> int:
    if value != int(value):
        raise InputFileError(path, f"{name} must be an integer, got {value}", line)
    return int(value)


class TruncatedTableWarning(UserWarning):
    """A SHADR table read with ``allow_truncated=True`` lacks coefficients (they were set to zero)."""


def _missing_text(missing: list[tuple[int, int]], degree: int, order: int, required: int) -> str:
    first = ", ".join(f"({n}, {m})" for n, m in missing[:3]) + (", ..." if len(missing) > 3 else "")
    return (
        f"{len(missing)} of the {required} coefficients of degrees 2..{degree} (order {order}) that the "
        f"header announces are missing: {first}"
    )


def read_shadr(
    path: str | os.PathLike,
    *,
    unit: str = "km",
    allow_truncated: bool = False,
    body_radius: float | None = None,
    body_volume: float | None = None,
) -> HarmonicField:
    """Read a gravity field from a PDS SHADR-style text table.

    Format: a header line ``R (km), GM (km^3/s^2), sigma GM, degree, order, normalisation state
    (1 = fully normalised, 0 = unnormalised), reference longitude, reference latitude`` (the last two
    optional), then one row per coefficient ``n, m, C, S[, sigma C, sigma S]``, comma or whitespace
    separated (Fortran ``D`` exponents accepted). Degrees 0 and 1 may be left out (C_00 = 1 and the
    degree-1 terms zero unless given, as many published tables do); every other coefficient the header
    announces, ``2 <= n <= degree``, ``m <= min(n, order)``, must be present: a table that lacks some
    (a file cut short, most often) is refused unless ``allow_truncated``, and then they are zero and a
    :class:`TruncatedTableWarning` says how many. Unnormalised tables are converted to fully normalised
    ones.

    The unit of R and GM is stated, not guessed: ``unit="km"`` (PDS SHADR: km, km^3/s^2) or ``"m"`` (SI:
    m, m^3/s^2, as some published tables are). A table is refused when its numbers are implausible for
    that unit: an escape speed sqrt(2 GM / R) above :data:`MAX_ESCAPE_SPEED`; with ``body_radius``, a
    reference radius not within :data:`RADIUS_FACTOR` of it; with ``body_volume``, a bulk density
    GM / (G volume) outside :data:`DENSITY_RANGE`.

    Parameters
    ----------
    path : the table
    unit : ``"km"`` or ``"m"``, keyword-only, unit of the header's R (and GM in unit^3/s^2)
    allow_truncated : bool, keyword-only
        Accept a table with missing coefficients (read as zero, with a warning).
    body_radius : float or None, keyword-only, metres, largest radius of the body's shape (checks R)
    body_volume : float or None, keyword-only, m^3, volume of the body's shape (checks GM)

    Returns
    -------
    HarmonicField in SI units.

    Raises
    ------
    InputFileError naming the file and line of a malformed header or row, or naming the missing
    coefficients of a truncated table, or a reference radius or GM implausible for ``unit``.

    Examples
    --------
    A degree-2 table in km and km^3/s^2, written by hand (degrees 0 and 1 left out):

    >>> import pathlib, tempfile
    >>> from spcwarp.io.shadr import read_shadr
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "field.tab"
    >>> _ = path.write_text(
    ...     "0.3, 2.4e-9, 0.0, 2, 2, 1, 0.0, 0.0\\n"
    ...     "2, 0, -0.05, 0.0\\n"
    ...     "2, 1, 0.0, 0.0\\n"
    ...     "2, 2, 0.02, 0.0\\n"
    ... )
    >>> field = read_shadr(path)
    >>> field.degree, field.ref_radius, round(field.gm, 6)  # SI units
    (2, 300.0, 2.4)
    >>> field.C[:, 0].tolist(), field.C[2].tolist()  # C_00 = 1 and the degree-1 terms 0 when left out
    ([1.0, 0.0, -0.05], [-0.05, 0.0, 0.02])
    """
    path = str(path)
    if unit not in TABLE_UNITS:
        raise ValueError(f"unit must be one of {sorted(TABLE_UNITS)}, got {unit!r}")
    try:
        text = Path(path).read_text()
    except UnicodeDecodeError:
        raise InputFileError(path, "not a text file") from None
    lines = text.splitlines()
    header_line = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if header_line is None:
        raise InputFileError(path, "empty file")
    h = _numbers(lines[header_line], path, header_line + 1, "header")
    if len(h) < 6:
        raise InputFileError(
            path,
            f"header has {len(h)} fields; need reference radius, GM, sigma GM, degree, order, normalisation",
            header_line + 1,
        )
    radius_km, gm_km, sgm_km = h[0], h[1], h[2]
    degree = _integer(h[3], path, header_line + 1, "degree")
    order = _integer(h[4], path, header_line + 1, "order")
    state = _integer(h[5], path, header_line + 1, "normalisation state")
    if not radius_km > 0:
        raise InputFileError(path, f"reference radius must be positive, got {radius_km}", header_line + 1)
    if degree < 0 or order < 0 or order > degree:
        raise InputFileError(path, f"bad degree/order {degree}/{order}", header_line + 1)
    if degree > MAX_TABLE_DEGREE:
        raise InputFileError(
            path, f"degree {degree} is above the {MAX_TABLE_DEGREE} that spcwarp reads", header_line + 1
        )
    if state not in (0, 1):
        raise InputFileError(path, f"normalisation state must be 0 or 1, got {state}", header_line + 1)
    size = degree + 1
    c = np.zeros((size, size))
    s = np.zeros((size, size))
    sc = np.zeros((size, size))
    ss = np.zeros((size, size))
    seen = np.zeros((size, size), dtype=bool)
    for i in range(header_line + 1, len(lines)):
        if not lines[i].strip():
            continue
        vals = _numbers(lines[i], path, i + 1, "row")
        if len(vals) not in (4, 6):
            raise InputFileError(
                path, f"row has {len(vals)} fields; expected n, m, C, S[, sigma C, sigma S]", i + 1
            )
        n = _integer(vals[0], path, i + 1, "degree n")
        m = _integer(vals[1], path, i + 1, "order m")
        if not (0 <= m <= n <= degree) or m > order:
            raise InputFileError(path, f"(n, m) = ({n}, {m}) outside degree {degree} / order {order}", i + 1)
        if seen[n, m]:
            raise InputFileError(path, f"duplicate coefficient (n, m) = ({n}, {m})", i + 1)
        seen[n, m] = True
        c[n, m], s[n, m] = vals[2], vals[3]
        if len(vals) == 6:
            sc[n, m], ss[n, m] = vals[4], vals[5]
    required = [(n, m) for n in range(2, size) for m in range(min(n, order) + 1)]
    missing = [(n, m) for n, m in required if not seen[n, m]]
    if missing:
        text = _missing_text(missing, degree, order, len(required))
        if not allow_truncated:
            raise InputFileError(
                path,
                f"truncated table: {text}; pass --allow-truncated (allow_truncated=True) to read them as zero",
            )
        warnings.warn(f"{path}: truncated table: {text}; read as zero", TruncatedTableWarning, stacklevel=2)
    if not seen[0, 0]:
        c[0, 0] = 1.0
    if state == 0:
        for n in range(size):
            for m in range(n + 1):
                k = normalisation(n, m)
                c[n, m] /= k
                s[n, m] /= k
                sc[n, m] /= k
                ss[n, m] /= k
    r_scale, gm_scale = TABLE_UNITS[unit]
    _check_plausible(
        path, header_line + 1, unit, radius_km * r_scale, gm_km * gm_scale, body_radius, body_volume
    )
    lon = h[6] if len(h) > 6 else 0.0
    lat = h[7] if len(h) > 7 else 0.0
    try:
        return HarmonicField(
            gm=gm_km * gm_scale,
            ref_radius=radius_km * r_scale,
            C=c,
            S=s,
            sigma_gm=sgm_km * gm_scale,
            sigma_C=sc,
            sigma_S=ss,
            ref_lon=lon,
            ref_lat=lat,
        )
    except ValueError as exc:
        raise InputFileError(path, str(exc)) from None


def _check_plausible(
    path: str,
    line: int,
    unit: str,
    radius: float,
    gm: float,
    body_radius: float | None,
    body_volume: float | None,
) -> None:
    """Refuse R (m) and GM (m^3/s^2) that cannot belong to the body in the stated unit (one line)."""
    hint = f"read in {unit}; check the table's unit (--field-unit km|m)"
    if not gm > 0:
        raise InputFileError(path, f"GM must be positive, got {gm:g} m^3/s^2 ({hint})", line)
    speed = math.sqrt(2.0 * gm / radius)
    if speed > MAX_ESCAPE_SPEED:
        raise InputFileError(
            path,
            f"R = {radius:g} m and GM = {gm:g} m^3/s^2 give an escape speed of {speed / 1e3:g} km/s, above "
            f"any planet's ({hint})",
            line,
        )
    if body_radius is not None and not (body_radius / RADIUS_FACTOR <= radius <= body_radius * RADIUS_FACTOR):
        raise InputFileError(
            path,
            f"reference radius {radius / 1e3:g} km is not within a factor {RADIUS_FACTOR:g} of the shape's "
            f"largest radius {body_radius / 1e3:g} km ({hint})",
            line,
        )
    if body_volume is not None:
        density = gm / (_G * body_volume)
        lo, hi = DENSITY_RANGE
        if not lo <= density <= hi:
            raise InputFileError(
                path,
                f"GM = {gm:g} m^3/s^2 and the shape's volume {body_volume / 1e9:g} km^3 imply a bulk density "
                f"of {density:g} kg/m^3, outside {lo:g}..{hi:g} ({hint})",
                line,
            )


def format_shadr(field: HarmonicField) -> str:
    """SHADR text of a field (fully normalised, km and km^3/s^2, 17 significant digits: exact round trip).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.harmonicfield import HarmonicField
    >>> from spcwarp.io.shadr import format_shadr
    >>> text = format_shadr(HarmonicField(gm=2.4, ref_radius=300.0, C=np.eye(2), S=np.zeros((2, 2))))
    >>> header = text.splitlines()[0].split(",")  # R km, GM km^3/s^2, sigma GM, degree, order, state, ...
    >>> [float(v) for v in header[:2]], [int(v) for v in header[3:6]]
    ([0.3, 2.4e-09], [1, 1, 1])
    >>> len(text.splitlines())  # the header and one row per (n, m), n <= 1
    4
    """

    def e(v: float) -> str:
        return f"{v: .16E}"

    n_deg = field.degree
    rows = [
        ",".join(
            [
                e(field.ref_radius / 1e3),
                e(field.gm / 1e9),
                e(field.sigma_gm / 1e9),
                f"{n_deg:5d}",
                f"{n_deg:5d}",
            ]
            + ["    1", e(field.ref_lon), e(field.ref_lat)]
        )
    ]
    sc = field.sigma_C if field.sigma_C is not None else np.zeros_like(field.C)
    ss = field.sigma_S if field.sigma_S is not None else np.zeros_like(field.S)
    for n in range(n_deg + 1):
        for m in range(n + 1):
            rows.append(
                ",".join([f"{n:5d}", f"{m:5d}", e(field.C[n, m]), e(field.S[n, m]), e(sc[n, m]), e(ss[n, m])])
            )
    return "\n".join(rows) + "\n"


def write_shadr(path: str | os.PathLike, field: HarmonicField) -> None:
    """Write ``field`` as a SHADR table (see :func:`read_shadr`), atomically.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.harmonicfield import HarmonicField
    >>> from spcwarp.io.shadr import read_shadr, write_shadr
    >>> field = HarmonicField(gm=2.4, ref_radius=300.0, C=np.eye(3), S=np.zeros((3, 3)))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "field.tab"
    >>> write_shadr(path, field)
    >>> back = read_shadr(path)
    >>> back.gm == field.gm, np.array_equal(back.C, field.C)  # exact round trip
    (True, True)
    """
    write_text(path, format_shadr(field))
