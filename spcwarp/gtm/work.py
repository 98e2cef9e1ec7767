"""GTMs of an SPC project folder (docs/formats.md, "SPC project"): build from its L-maps, store, and hand the
newest one to the project loop as the shape of its next round.

Files: ``WORK/gtm/gtm_rNNN_qQQQQ.icq`` -- the GTM built after round NNN at resolution QQQQ, in metres
(an ICQ file states no unit: these are always metres). The newest is the one of the highest round,
then the highest q. The maps are the catalog's current map files (``WORK/maps/rNNN/NAME.lmap``); the
current model is the newest stored GTM, else the project's starting shape (``WORK/start_shape.ply``).

The project loop takes the newest GTM through :func:`newest_gtm` (one call in
``spcwarp.project.work.load_state``; docs/gtm.md, "Project loop").
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.gtm.build import GTMResult, GTMSettings, build_gtm

GTM_DIR = "gtm"
"""Folder of the stored GTMs inside the project folder."""

START_SHAPE = "start_shape.ply"
"""The project's starting shape (metres), as ``spcwarp project init`` writes it."""

_NAME = re.compile(r"^gtm_r(\d{3,})_q(\d{4})\.icq$")


def gtm_file_name(round_no: int, q: int) -> str:
    """File name of a stored GTM: ``gtm_rNNN_qQQQQ.icq``.

    Examples
    --------
    >>> from spcwarp.gtm.work import gtm_file_name
    >>> gtm_file_name(3, 64)
    'gtm_r003_q0064.icq'
    """
    return f"gtm_r{int(round_no):03d}_q{int(q):04d}.icq"


def _catalog(work: Path):
    from spcwarp.io.catalog import Catalog, catalog_path

    path = catalog_path(work)
    if not path.is_file():
        raise InputFileError(str(work), f"not an spcwarp project (no {path.name}; run spcwarp project init)")
    return Catalog.open(path)


def project_lmaps(work: str | os.PathLike) -> tuple[list[LMap], int]:
    """The current L-maps of a project (the catalog's map files) and the last finished round (0: tiles).

    Raises
    ------
    InputFileError, SpcwarpError
        Not a project; no landmarks yet.
    """
    from spcwarp.io.lmapfile import read_lmap

    work = Path(work)
    with _catalog(work) as cat:
        recs = cat.landmarks()
        done = [h["round"] for h in cat.history() if h.get("status") == "done"]
    if not recs:
        raise SpcwarpError(f"{work}: no landmarks yet (run spcwarp project tile first)")
    return [read_lmap(work / r.map_file) for r in recs], (max(done) if done else 0)


def stored_gtms(work: str | os.PathLike) -> list[tuple[int, int, Path]]:
    """(round, q, path) of every stored GTM of a project, oldest first (by round, then q)."""
    folder = Path(work) / GTM_DIR
    out = []
    if folder.is_dir():
        for p in folder.iterdir():
            m = _NAME.match(p.name)
            if m:
                out.append((int(m.group(1)), int(m.group(2)), p))
    return sorted(out)


def newest_gtm(work: str | os.PathLike) -> TriangleMesh | None:
    """The newest stored GTM of a project as the working-shape mesh (metres), or None if there is none.

    The hook of the project loop: ``spcwarp.project.work.load_state`` uses it, when not None, as the
    shape of the next round instead of the draped starting shape.
    """
    from spcwarp.io.icq import read_icq

    found = stored_gtms(work)
    if not found:
        return None
    return read_icq(found[-1][2], unit="m").to_mesh(unit="m", albedo=False)


def current_model(work: str | os.PathLike) -> ShapeModel | TriangleMesh:
    """The model a new GTM starts from: the newest stored GTM (ShapeModel, m), else the starting shape."""
    from spcwarp.io.icq import read_icq
    from spcwarp.io.mesh import read_mesh

    found = stored_gtms(work)
    if found:
        return read_icq(found[-1][2], unit="m")
    path = Path(work) / START_SHAPE
    if not path.is_file():
        raise InputFileError(str(work), f"no {START_SHAPE} (not an spcwarp project folder?)")
    tm = read_mesh(path)
    return TriangleMesh(tm.vertices, tm.faces)


def build_project_gtm(
    work: str | os.PathLike, *, q: int, settings: GTMSettings | None = None, device: str | None = None
) -> tuple[GTMResult, int]:
    """Build a GTM from a project's current L-maps, starting from its current model.

    Parameters
    ----------
    work : project folder
    q : int, keyword-only; settings : GTMSettings, keyword-only; device : str, keyword-only

    Returns
    -------
    (GTMResult, the project's last finished round)

    References
    ----------
    Gaskell et al. (2008), Eq. 12.
    """
    lmaps, last = project_lmaps(work)
    return build_gtm(lmaps, current_model(work), q=q, settings=settings, device=device), last


def store_gtm(work: str | os.PathLike, model: ShapeModel, round_no: int) -> Path:
    """Write ``model`` (converted to metres) as ``WORK/gtm/gtm_rNNN_qQQQQ.icq`` under the project's lock.

    Returns
    -------
    Path of the file written
    """
    from spcwarp.core.atomic import OutputLock
    from spcwarp.io.icq import write_icq

    work = Path(work).absolute()
    with OutputLock(work):
        folder = work / GTM_DIR
        folder.mkdir(exist_ok=True)
        path = folder / gtm_file_name(round_no, model.q)
        write_icq(model.in_unit("m"), path)
    return path
