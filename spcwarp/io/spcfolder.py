"""A whole SPC working folder read and written at once (docs/spc-files.md, "SPC folders").

Layout (every part optional; names are case-insensitive on read and upper case on write)::

    SPCDIR/SUMFILES/PIC.SUM      one per image (:class:`spcwarp.io.spc.SumFile`)
    SPCDIR/NOMINALS/PIC.NOM      a-priori states (:class:`spcwarp.io.spc.NomFile`)
    SPCDIR/LMKFILES/NAME.LMK     landmarks (:class:`spcwarp.io.spc.LmkFile`)
    SPCDIR/MAPFILES/NAME.MAP     maplets (:class:`spcwarp.io.spc.MapFile`)
    SPCDIR/PICTLIST.TXT          image list (:class:`spcwarp.io.spc.PictList`)
    SPCDIR/LMRKLIST.TXT          landmark list (:class:`spcwarp.io.spc.LmrkList`)
    SPCDIR/SHAPE.TXT             the shape, an ICQ model in km (:mod:`spcwarp.io.icq`)

Other files and folders (IMAGEFILES, INIT_LITHOS.TXT, ...) are not read.

Examples
--------
>>> import pathlib, tempfile
>>> from spcwarp.io.spc import LmrkList
>>> from spcwarp.io.spcfolder import SpcFolder, read_spc_folder, write_spc_folder
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> write_spc_folder(SpcFolder(lmrklist=LmrkList(["AA0001"])), d)
['LMRKLIST.TXT']
>>> read_spc_folder(d).lmrklist.names
['AA0001']
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spcwarp.core.errors import InputFileError
from spcwarp.io.spc import LmkFile, LmrkList, MapFile, NomFile, PictList, SumFile

SPC_SUBFOLDERS = {"SUMFILES": ".SUM", "NOMINALS": ".NOM", "LMKFILES": ".LMK", "MAPFILES": ".MAP"}
"""Sub-folder -> file suffix of the per-image and per-landmark files."""

SPC_SHAPE_NAME = "SHAPE.TXT"
SPC_PICTLIST_NAME = "PICTLIST.TXT"
SPC_LMRKLIST_NAME = "LMRKLIST.TXT"

__all__ = [
    "SPC_SUBFOLDERS",
    "SPC_SHAPE_NAME",
    "SPC_PICTLIST_NAME",
    "SPC_LMRKLIST_NAME",
    "SpcFolder",
    "read_spc_folder",
    "write_spc_folder",
]


@dataclass
class SpcFolder:
    """The SPC files of one folder, keyed by image or landmark name.

    Attributes
    ----------
    sums : dict name -> SumFile (``SUMFILES/``; the key is line 1 of the file)
    noms : dict name -> NomFile (``NOMINALS/``)
    lmks : dict name -> LmkFile (``LMKFILES/``)
    maps : dict name -> MapFile (``MAPFILES/``; the key is the file's stem)
    pictlist : PictList or None
    lmrklist : LmrkList or None
    shape : ShapeModel (km) or None, from ``SHAPE.TXT``
    """

    sums: dict[str, SumFile] = field(default_factory=dict)
    noms: dict[str, NomFile] = field(default_factory=dict)
    lmks: dict[str, LmkFile] = field(default_factory=dict)
    maps: dict[str, MapFile] = field(default_factory=dict)
    pictlist: PictList | None = None
    lmrklist: LmrkList | None = None
    shape: Any = None

    @property
    def empty(self) -> bool:
        """True when the folder held none of the files."""
        return not (self.sums or self.noms or self.lmks or self.maps or self.pictlist or self.lmrklist) and (
            self.shape is None
        )


def _entries(folder: Path) -> dict[str, Path]:
    return {p.name.upper(): p for p in folder.iterdir()} if folder.is_dir() else {}


def read_spc_folder(path: str | os.PathLike) -> SpcFolder:
    """Read every SPC file of a folder (see the module docstring).

    Raises
    ------
    InputFileError
        For a folder that does not exist, a bad file (naming file and line), or two files of the
        same image or landmark.
    """
    from spcwarp.io.icq import read_icq

    root = Path(path)
    if not root.is_dir():
        raise InputFileError(str(root), "not a folder")
    top = _entries(root)
    out = SpcFolder()
    readers = {
        "SUMFILES": (SumFile, out.sums),
        "NOMINALS": (NomFile, out.noms),
        "LMKFILES": (LmkFile, out.lmks),
    }
    for sub, suffix in SPC_SUBFOLDERS.items():
        folder = top.get(sub)
        if folder is None or not folder.is_dir():
            continue
        for p in sorted(folder.iterdir()):
            if p.suffix.upper() != suffix or not p.is_file() or p.name.startswith("."):
                continue
            if sub == "MAPFILES":
                item, table, key = MapFile.read(p), out.maps, None
                key = item.name
            else:
                cls, table = readers[sub]
                item = cls.read(p)
                key = item.name
            if key in table:
                raise InputFileError(str(p), f"a second {suffix} file for {key!r}")
            table[key] = item
    if SPC_PICTLIST_NAME in top and top[SPC_PICTLIST_NAME].is_file():
        out.pictlist = PictList.read(top[SPC_PICTLIST_NAME])
    if SPC_LMRKLIST_NAME in top and top[SPC_LMRKLIST_NAME].is_file():
        out.lmrklist = LmrkList.read(top[SPC_LMRKLIST_NAME])
    if SPC_SHAPE_NAME in top and top[SPC_SHAPE_NAME].is_file():
        out.shape = read_icq(top[SPC_SHAPE_NAME], unit="km")
    return out


def write_spc_folder(folder: SpcFolder, path: str | os.PathLike) -> list[str]:
    """Write the files of ``folder`` into the existing folder ``path``; each file atomically.

    Returns
    -------
    list of str, the paths written relative to ``path`` (forward slashes)
    """
    from spcwarp.io.icq import write_icq

    root = Path(path)
    written = []
    for sub, table in (
        ("SUMFILES", folder.sums),
        ("NOMINALS", folder.noms),
        ("LMKFILES", folder.lmks),
        ("MAPFILES", folder.maps),
    ):
        if not table:
            continue
        (root / sub).mkdir(parents=True, exist_ok=True)
        for key in sorted(table):
            rel = f"{sub}/{key}{SPC_SUBFOLDERS[sub]}"
            table[key].write(root / rel)
            written.append(rel)
    if folder.pictlist is not None:
        folder.pictlist.write(root / SPC_PICTLIST_NAME)
        written.append(SPC_PICTLIST_NAME)
    if folder.lmrklist is not None:
        folder.lmrklist.write(root / SPC_LMRKLIST_NAME)
        written.append(SPC_LMRKLIST_NAME)
    if folder.shape is not None:
        write_icq(folder.shape, root / SPC_SHAPE_NAME)
        written.append(SPC_SHAPE_NAME)
    return written
