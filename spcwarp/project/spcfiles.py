"""SPC working folders in and out of spcwarp projects (docs/spc-files.md): ``spcwarp spc import|export``.

:func:`import_spc` makes a project folder (docs/formats.md, "SPC project folder") from an SPC
folder: every SUMFILE becomes an image of the catalog (its camera; the NOM file's pose, when there
is one, is the a-priori camera), every MAP and LMK file a landmark with its L-map in
``maps/r000/``, the LANDMARKS rows of the SUMFILEs the observations of round 0, SHAPE.TXT the
starting shape. Images are optional: a project of geometry and maps alone can be inspected,
scored and exported; rendering and iterating need a campaign folder (``--images``). The SPC files
themselves are kept in ``WORK/spc/`` (written again by spcwarp), so that an export gives back what
the project did not change, value for value.

:func:`export_spc` writes the project's current state as an SPC folder: the cameras' poses into
the SUMFILEs, the landmarks' positions and axes into the LMK files, the L-maps into MAP files
(a map that is unchanged since import is written as it was read), the latest observations as the
LANDMARKS and PICTURES rows, plus PICTLIST.TXT, LMRKLIST.TXT, SHAPE.TXT and the NOM files kept
from the import.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from spcwarp.core.atomic import output_directory
from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.io.catalog import Catalog, ImageRecord, LandmarkRecord, ObservationTable, catalog_path
from spcwarp.io.jsonfile import write_json
from spcwarp.io.lmapfile import read_lmap, write_lmap
from spcwarp.io.spc import LmkFile, LmrkList, PictList
from spcwarp.io.spcconvert import (
    lmap_to_lmk,
    lmap_to_map,
    map_to_lmap,
    meta_to_sum,
    pixel_to_spc,
    spc_to_pixel,
    sum_to_camera,
    utc_to_seconds,
    with_pose,
)
from spcwarp.io.spcfolder import SpcFolder, read_spc_folder, write_spc_folder
from spcwarp.project.work import MAPS, START_SHAPE

SPC_IMPORT_KIND = "spcwarp-spc-import"
"""``format`` of the marker of a project folder made by :func:`import_spc`."""

SPC_IMPORT_MARKER = "spc-import.json"
"""The marker file of an imported project (the source folder and the counts)."""

SPC_EXPORT_KIND = "spcwarp-spc-export"
"""``format`` of the marker of an SPC folder written by :func:`export_spc`."""

SPC_EXPORT_MARKER = "spcwarp-export.json"
"""The marker file :func:`export_spc` writes into the SPC folder."""

SPC_KEPT = "spc"
"""Sub-folder of an imported project that keeps the SPC files as read (written again by spcwarp)."""


__all__ = [
    "SPC_IMPORT_KIND",
    "SPC_IMPORT_MARKER",
    "SPC_EXPORT_KIND",
    "SPC_EXPORT_MARKER",
    "SPC_KEPT",
    "import_spc",
    "export_spc",
]


def _rms(values) -> float:
    return float(np.sqrt(np.mean(np.square(np.asarray(values, dtype=np.float64)))))


def _flat_lmap(lmk: LmkFile) -> LMap:
    from spcwarp.io.spcconvert import nearest_rotation

    axes = lmk.axes
    if np.abs(axes @ axes.T - np.eye(3)).max() > 1e-9:
        axes = nearest_rotation(axes)
    n = 2 * lmk.q + 1
    return LMap(
        center=1000.0 * np.asarray(lmk.vlm, dtype=np.float64),
        axes=axes,
        scale=1000.0 * lmk.scale,
        half_size=lmk.q,
        valid=np.zeros((n, n), bool),
        name=lmk.name,
        metadata={"created_from": "spc-lmk"},
    )


def _image_file(images_dir: Path | None, name: str) -> str:
    """The image file of ``name`` in the campaign folder (``NAME.EXT`` beside ``NAME.json``), else the name."""
    if images_dir is None:
        return name
    files = sorted(
        p.name for p in images_dir.glob(f"{name}.*") if p.suffix != ".json" and ".truth." not in p.name
    )
    return files[0] if files else name


def _landmark_names(spc: SpcFolder) -> list[str]:
    names = set(spc.maps) | set(spc.lmks)
    order = [n for n in (spc.lmrklist.names if spc.lmrklist else []) if n in names]
    return order + sorted(names - set(order))


def _image_names(spc: SpcFolder) -> list[str]:
    def key(n: str):
        try:
            return (utc_to_seconds(spc.sums[n].utc), n)
        except SpcwarpError as exc:
            raise InputFileError(f"SUMFILES/{n}.SUM", str(exc), 2) from None

    return sorted(spc.sums, key=key)


def import_spc(
    spcdir: str | os.PathLike,
    work: str | os.PathLike,
    *,
    images: str | os.PathLike | None = None,
    overwrite: bool = False,
) -> dict:
    """Make a project folder from an SPC working folder (see the module docstring).

    Parameters
    ----------
    spcdir : the SPC folder (SUMFILES/, NOMINALS/, LMKFILES/, MAPFILES/, the lists, SHAPE.TXT)
    work : the new project folder
    images : a campaign folder with the images (spcwarp images with sidecars), optional, keyword-only
    overwrite : replace an earlier import at ``work``, keyword-only

    Returns
    -------
    dict: ``work``, ``images``, ``landmarks``, ``observations``, ``shape`` (bool) and ``source``

    Raises
    ------
    InputFileError
        For a folder without SPC files or a bad file (naming file and line).
    """
    spcdir = Path(spcdir).absolute()
    spc = read_spc_folder(spcdir)
    if not (spc.sums or spc.maps or spc.lmks):
        raise InputFileError(str(spcdir), "no SUMFILES, MAPFILES or LMKFILES to import")
    images_dir = Path(images).absolute() if images is not None else None
    if images_dir is not None and not images_dir.is_dir():
        raise InputFileError(str(images_dir), "not a folder (--images)")
    work = Path(work).absolute()

    records = []
    for name in _image_names(spc):
        s = spc.sums[name]
        nom = spc.noms.get(name)
        where = f"SUMFILES/{name}.SUM"
        try:
            camera = sum_to_camera(s)
            nominal = sum_to_camera(s, nominal=nom) if nom is not None else camera
        except SpcwarpError as exc:
            raise InputFileError(str(spcdir / where), str(exc)) from None
        prior = nom if nom is not None else s
        records.append(
            ImageRecord(
                name,
                _image_file(images_dir, name),
                utc_to_seconds(s.utc),
                nominal,
                1000.0 * _rms(prior.sigma_vso),
                _rms(prior.sigma_ptg),
                camera=camera,
            )
        )
    lmaps = []
    positions = []
    for name in _landmark_names(spc):
        lmk = spc.lmks.get(name)
        try:
            lm = map_to_lmap(spc.maps[name], lmk=lmk, name=name) if name in spc.maps else _flat_lmap(lmk)
        except SpcwarpError as exc:
            raise InputFileError(str(spcdir / f"MAPFILES/{name}.MAP"), str(exc)) from None
        lmaps.append(lm)
        positions.append(None if lmk is None else 1000.0 * np.asarray(lmk.vlm, dtype=np.float64))

    with output_directory(
        work,
        kind=SPC_IMPORT_KIND,
        marker=SPC_IMPORT_MARKER,
        inputs=[spcdir] + ([images_dir] if images_dir else []),
        overwrite=overwrite,
        expect=[catalog_path(work).name],
        option="WORK",
    ) as tmp:
        kept = SpcFolder(
            sums=spc.sums,
            noms=spc.noms,
            lmks=spc.lmks,
            maps=spc.maps,
            pictlist=spc.pictlist,
            lmrklist=spc.lmrklist,
            shape=spc.shape,
        )
        (tmp / SPC_KEPT).mkdir()
        write_spc_folder(kept, tmp / SPC_KEPT)
        if spc.shape is not None:
            from spcwarp.io.mesh import write_mesh

            write_mesh(spc.shape.to_mesh(unit="m"), tmp / START_SHAPE)
        folder = tmp / MAPS / "r000"
        folder.mkdir(parents=True)
        lm_records = []
        for lm, pos in zip(lmaps, positions, strict=True):
            write_lmap(folder / f"{lm.name}.lmap", lm)
            rec = LandmarkRecord.from_lmap(lm, f"{MAPS}/r000/{lm.name}.lmap", round=0)
            if pos is not None:
                rec = LandmarkRecord(
                    rec.name, rec.map_file, rec.center, rec.scale, rec.half_size, position=pos
                )
            lm_records.append(rec)
        settings = {
            "images_dir": str(images_dir if images_dir is not None else work / "images"),
            "unit": "m",
            "nominal_rotation": None,
            "rotation": None,
            "spc_source": str(spcdir),
        }
        if lmaps:
            settings["tile"] = {
                "scale": float(np.median([lm.scale for lm in lmaps])),
                "half_size": int(max(lm.half_size for lm in lmaps)),
            }
        n_obs = 0
        with Catalog.create(catalog_path(tmp), settings) as cat:
            img_ids = dict(zip([r.name for r in records], cat.add_images(records), strict=True))
            lm_ids = dict(zip([r.name for r in lm_records], cat.add_landmarks(lm_records), strict=True))
            rows_l, rows_i, rows_p = [], [], []
            for name, s in spc.sums.items():
                seen = set()
                for lname, px, ln in s.landmarks:
                    if lname in lm_ids and lname not in seen:
                        seen.add(lname)
                        rows_l.append(lm_ids[lname])
                        rows_i.append(img_ids[name])
                        rows_p.append(spc_to_pixel(px, ln))
            table = ObservationTable(
                np.array(rows_l, np.int64), np.array(rows_i, np.int64), np.array(rows_p).reshape(-1, 2)
            )
            with cat.transaction():
                if len(table):
                    n_obs = cat.replace_observations(0, table)
                cat.begin_step("tile", 0)
                cat.finish_step("tile", 0, {"landmarks": len(lm_records), "source": "spc import"})
        summary = {
            "format": SPC_IMPORT_KIND,
            "source": str(spcdir),
            "images": len(records),
            "landmarks": len(lm_records),
            "observations": n_obs,
            "shape": spc.shape is not None,
        }
        write_json(tmp / SPC_IMPORT_MARKER, summary)
    return {"work": str(work), **{k: v for k, v in summary.items() if k != "format"}}


def _meta_for(cat: Catalog, rec: ImageRecord):
    """The sidecar metadata of an image of a project made by ``project init`` (for its Sun and time)."""
    from spcwarp.io.images import read_meta

    images_dir = cat.settings().get("images_dir")
    path = Path(images_dir or "") / rec.file
    try:
        return read_meta(path)
    except (SpcwarpError, OSError):
        raise SpcwarpError(
            f"image {rec.name}: no SUMFILE from an import and no sidecar at {path} to take the Sun "
            "direction from; cannot write its SUMFILE"
        ) from None


def export_spc(work: str | os.PathLike, spcdir: str | os.PathLike, *, overwrite: bool = False) -> dict:
    """Write a project's current state as an SPC folder (see the module docstring).

    Parameters
    ----------
    work : a project folder (made by ``spcwarp spc import`` or ``spcwarp project init``)
    spcdir : the SPC folder to write (new, or an earlier export with ``overwrite``)
    overwrite : keyword-only

    Returns
    -------
    dict: ``spcdir``, ``files`` (the number written), ``images``, ``landmarks``, ``maps_kept``
    (maps written as imported) and ``maps_written`` (maps converted from their L-maps)
    """
    work = Path(work).absolute()
    path = catalog_path(work)
    if not path.is_file():
        raise InputFileError(str(work), f"not an spcwarp project (no {path.name})")
    kept_dir = work / SPC_KEPT
    kept = read_spc_folder(kept_dir) if kept_dir.is_dir() else SpcFolder()
    out = SpcFolder(noms=dict(kept.noms), shape=kept.shape)
    with Catalog.open(path) as cat:
        recs = cat.images()
        lms = cat.landmarks()
        rounds = cat.observation_rounds()
        last = rounds[-1] if rounds else None
        obs = cat.observations(last) if last is not None else ObservationTable.empty()
        img_name = {r.id: r.name for r in recs}
        lm_name = {r.id: r.name for r in lms}
        fresh = last is not None and last > 0  # observations newer than the imported rows
        rows_by_image: dict[str, list] = {}
        rows_by_landmark: dict[str, list] = {}
        for lid, iid, (smp, ln), used in zip(
            obs.landmark_id, obs.image_id, obs.measured, obs.used, strict=True
        ):
            if not used or not (np.isfinite(smp) and np.isfinite(ln)):
                continue
            px, pl = pixel_to_spc(round(float(smp), 6), round(float(ln), 6))
            px, pl = round(px, 6), round(pl, 6)
            rows_by_image.setdefault(img_name[int(iid)], []).append((lm_name[int(lid)], px, pl))
            rows_by_landmark.setdefault(lm_name[int(lid)], []).append((img_name[int(iid)], px, pl))
        for rec in recs:
            template = kept.sums.get(rec.name)
            if template is not None:
                s = with_pose(template, rec.camera)
                if fresh:
                    s.landmarks = rows_by_image.get(rec.name, [])
            else:
                meta = _meta_for(cat, rec)
                s = meta_to_sum(meta, camera=rec.camera, landmarks=rows_by_image.get(rec.name, []))
            out.sums[rec.name] = s
        kept_maps = written_maps = 0
        for rec in lms:
            lm = read_lmap(work / rec.map_file)
            if not lm.name:
                lm = lm.replace(name=rec.name)
            template = kept.lmks.get(rec.name)
            lmk = _lmk_of(lm, rec, template)
            if template is not None and fresh:
                lmk.pictures = rows_by_landmark.get(rec.name, [])
            elif template is None:
                lmk.pictures = rows_by_landmark.get(rec.name, [])
            out.lmks[rec.name] = lmk
            old = kept.maps.get(rec.name)
            if old is not None and _same_map(map_to_lmap(old, lmk=template, name=rec.name), lm):
                out.maps[rec.name] = old
                kept_maps += 1
            elif bool(np.any(lm.valid)):
                out.maps[rec.name] = lmap_to_map(lm)
                written_maps += 1
        out.pictlist = kept.pictlist if kept.pictlist is not None else PictList([(" ", r.name) for r in recs])
        out.lmrklist = kept.lmrklist if kept.lmrklist is not None else LmrkList([r.name for r in lms])
    spcdir = Path(spcdir).absolute()
    with output_directory(
        spcdir,
        kind=SPC_EXPORT_KIND,
        marker=SPC_EXPORT_MARKER,
        inputs=[work],
        overwrite=overwrite,
        option="SPCDIR",
    ) as tmp:
        files = write_spc_folder(out, tmp)
        write_json(
            tmp / SPC_EXPORT_MARKER,
            {"format": SPC_EXPORT_KIND, "project": str(work), "files": len(files)},
        )
    return {
        "spcdir": str(spcdir),
        "files": len(files),
        "images": len(out.sums),
        "landmarks": len(out.lmks),
        "maps_kept": kept_maps,
        "maps_written": written_maps,
    }


def _lmk_of(lm: LMap, rec: LandmarkRecord, template: LmkFile | None) -> LmkFile:
    """The LMK file of a landmark: the template's numbers where the project has not changed them."""
    return lmap_to_lmk(lm, position_m=rec.position, template=template)


def _same_map(a: LMap, b: LMap) -> bool:
    return (
        a.half_size == b.half_size
        and a.scale == b.scale
        and np.array_equal(a.center, b.center)
        and np.array_equal(a.axes, b.axes)
        and np.array_equal(a.valid, b.valid)
        and np.array_equal(a.heights[a.valid], b.heights[b.valid])
        and np.array_equal(a.albedo[a.valid], b.albedo[b.valid])
    )
