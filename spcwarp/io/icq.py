"""ICQ shape-model files (docs/formats.md, "ICQ shape models"): :func:`read_icq` and :func:`write_icq`.

An ICQ file holds q on its first line, then the 6 (q + 1)^2 vectors "x y z [albedo]" of the labels in
label order (:mod:`spcwarp.core.shapemodel`); it records no length unit, so the reader takes ``unit``
("m" or "km"; published Gaskell models are in km). Every read checks the duplicated seam vectors
(:func:`spcwarp.core.shapemodel.seam_report`).

Examples
--------
>>> import tempfile, pathlib
>>> from spcwarp.core.shapemodel import ShapeModel
>>> from spcwarp.io.icq import read_icq, write_icq
>>> path = pathlib.Path(tempfile.mkdtemp()) / "body.icq"
>>> write_icq(ShapeModel.ellipsoid(4, 3.0, 2.0, 1.0, unit="km"), path)
>>> read_icq(path, unit="km").q
4
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from spcwarp.core.atomic import atomic_path
from spcwarp.core.errors import InputFileError
from spcwarp.core.shapemodel import DEFAULT_SEAM_RTOL, SeamReport, ShapeModel, seam_report, unit_scale


def _fields_per_line(text: str, n: int) -> np.ndarray:
    """Whitespace-separated fields on each of the ``n`` lines of ``text`` (vectorised over bytes)."""
    b = np.frombuffer(text.encode(), dtype=np.uint8)
    ws = (b == 32) | (b == 9) | (b == 10) | (b == 13) | (b == 11) | (b == 12)
    starts = np.flatnonzero(~ws & np.concatenate(([True], ws[:-1])))
    newlines = np.flatnonzero(b == 10)
    return np.bincount(np.searchsorted(newlines, starts), minlength=n)[:n]


def _parse_floats(text: str, count: int) -> np.ndarray | None:
    """All ``count`` numbers of ``text`` as float64, or None when some field is not a number."""
    import warnings as _w

    with _w.catch_warnings():
        _w.simplefilter("ignore")
        try:
            values = np.fromstring(text, dtype=np.float64, sep=" ")
        except ValueError:
            values = None
    if values is None or values.size != count:
        try:
            values = np.array(text.split(), dtype=np.float64)
        except ValueError:
            return None
    return values if values.size == count else None


def read_icq(
    path: str | os.PathLike,
    *,
    unit: str,
    return_report: bool = False,
    seam_rtol: float = DEFAULT_SEAM_RTOL,
) -> ShapeModel | tuple[ShapeModel, SeamReport]:
    """Read an ICQ file: q on the first line, then 6 (q+1)^2 vectors "x y z [albedo]" in label order.

    Fortran ``D`` exponents (``1.0D+00``) are accepted; a fourth column is kept as ``albedo``.

    Parameters
    ----------
    path : path of the file
    unit : ``"m"`` or ``"km"``, the length unit the file is written in (ICQ files carry none;
        published Gaskell models are in km)
    return_report : bool, also return the :class:`SeamReport`; otherwise a ``UserWarning`` is issued
        when duplicated seam vectors disagree
    seam_rtol : float, seam tolerance as a fraction of the mean radius

    Returns
    -------
    ShapeModel, or (ShapeModel, SeamReport) when ``return_report``

    Raises
    ------
    InputFileError
        Naming the file and line: empty or truncated file, wrong vector count for the stated q,
        q not a positive integer, wrong number of fields, non-numeric fields, NaN or infinite values.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.io.icq import read_icq, write_icq
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "ellipsoid.icq"
    >>> write_icq(ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km"), path)
    >>> model, report = read_icq(path, unit="km", return_report=True)
    >>> model.q, model.unit, model.vectors.shape, report.ok
    (4, 'km', (6, 5, 5, 3), True)
    """
    unit_scale(unit)
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        raise InputFileError(path, f"not a text ICQ file ({exc.reason})") from None
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise InputFileError(path, "empty first line; an ICQ file starts with q", 1)
    head = lines[0].split()
    if len(head) != 1:
        raise InputFileError(path, f"the first line must hold q alone, found {lines[0].strip()!r}", 1)
    try:
        q = int(head[0])
    except ValueError:
        raise InputFileError(path, f"q must be a positive integer, found {head[0]!r}", 1) from None
    if q <= 0:
        raise InputFileError(path, f"q must be a positive integer, found {q}", 1)
    n = 6 * (q + 1) ** 2
    body = lines[1:]
    while body and not body[-1].strip():
        body.pop()
    if len(body) < n:
        raise InputFileError(
            path,
            f"truncated: q = {q} needs {n} vectors, the file ends after {len(body)}",
            len(body) + 1,
        )
    if len(body) > n:
        raise InputFileError(
            path,
            f"wrong vector count: q = {q} needs {n} vectors, found {len(body)} lines of vectors "
            f"(first extra line shown)",
            n + 2,
        )
    text_body = "\n".join(body).replace("D", "E").replace("d", "e") + "\n"
    ncols = _fields_per_line(text_body, n)
    ncol = int(ncols[0])
    if ncol not in (3, 4):
        raise InputFileError(path, f"expected 3 fields (x y z) or 4 (x y z albedo), found {ncol}", 2)
    odd = np.nonzero(ncols != ncol)[0]
    if odd.size:
        k = int(odd[0])
        raise InputFileError(path, f"expected {ncol} fields like line 2, found {ncols[k]}", k + 2)
    values = _parse_floats(text_body, n * ncol)
    if values is None:  # locate the first field that is not a number
        for k, row in enumerate(text_body.split("\n")):
            for c, x in enumerate(row.split()):
                try:
                    float(x)
                except ValueError:
                    raise InputFileError(
                        path, f"field {c + 1} is not a number: {body[k].split()[c]!r}", k + 2
                    ) from None
        raise InputFileError(path, "cannot parse the vectors as numbers")
    values = values.reshape(n, ncol)
    bad = np.nonzero(~np.isfinite(values).all(axis=1))[0]
    if bad.size:
        k = int(bad[0])
        raise InputFileError(path, f"NaN or infinite value: {body[k].strip()!r}", k + 2)
    vectors = values[:, :3].reshape(6, q + 1, q + 1, 3)
    albedo = values[:, 3].reshape(6, q + 1, q + 1) if ncol == 4 else None
    model = ShapeModel(vectors, unit, albedo)
    report = seam_report(model, rtol=seam_rtol)
    if return_report:
        return model, report
    if not report.ok:
        warnings.warn(f"{path}: {report.summary()}", UserWarning, stacklevel=2)
    return model


def write_icq(model: ShapeModel, path: str | os.PathLike) -> None:
    """Write ``model`` as an ICQ file (atomically): q, then 6 (q+1)^2 lines "x y z [albedo]".

    Values are written with 17 significant digits (``%.16e``), so a read gives back the same float64
    numbers; the file is in ``model.unit`` (not recorded in the file).

    Parameters
    ----------
    model : ShapeModel
    path : the file to write

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.shapemodel import ShapeModel
    >>> from spcwarp.io.icq import read_icq, write_icq
    >>> model = ShapeModel.ellipsoid(4, 1.0, 0.8, 0.6, unit="km")
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "ellipsoid.icq"
    >>> write_icq(model, path)
    >>> lines = path.read_text().splitlines()
    >>> len(lines), lines[0].strip()  # q, then 6 (q + 1)^2 vectors
    (151, '4')
    >>> np.array_equal(read_icq(path, unit="km").vectors, model.vectors)  # exact round trip
    True
    """
    q = model.q
    data = model.vectors.reshape(-1, 3)
    if model.albedo is not None:
        data = np.column_stack([data, model.albedo.reshape(-1)])
    with atomic_path(path) as tmp:
        line = " ".join(["% .16e"] * data.shape[1]) + "\n"
        with open(tmp, "w") as f:
            f.write(f"{q:10d}\n")
            for s in range(0, data.shape[0], 65536):
                block = data[s : s + 65536]
                f.write((line * block.shape[0]) % tuple(block.ravel()))
