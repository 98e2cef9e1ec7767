"""The SPC project folder (docs/formats.md, "SPC project"): catalog, map files, resumable rounds.

Layout of ``WORK``::

    WORK/catalog.sqlite          the catalog (spcwarp.io.catalog: images, landmarks, observations,
                                 rounds and steps; WAL mode)
    WORK/start_shape.ply         the starting shape, in metres (copied at init)
    WORK/maps/r000/NAME.lmap     the landmark maps of each round (r000: as tiled)

Every step is idempotent: its results are computed first, its files written atomically into a round
folder, and the catalog records them and marks the step done in one transaction. A step killed
before that transaction is redone from the previous round's state on the next run; one killed after
it is not repeated. Inside a round, each group of landmarks (:func:`spcwarp.project.spc.landmark_block`)
is stored in the catalog as it finishes, under its task key (landmark names, input hash, code
version): a round killed half-way takes the finished groups from there on the next run instead of
running them again, whichever executor (``local`` or ``ray``) ran them. The whole folder is locked (:class:`spcwarp.core.atomic.OutputLock`) while a
command writes it.
"""

from __future__ import annotations

import gc
import os
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from spcwarp.core.atomic import OutputLock
from spcwarp.core.errors import InputFileError, SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.spin import Spin
from spcwarp.geometry.overlap import landmark_points
from spcwarp.io.catalog import (
    Catalog,
    ImageRecord,
    LandmarkRecord,
    ObservationTable,
    catalog_path,
    pack_lmaps,
    unpack_lmaps,
)
from spcwarp.io.images import read_campaign, read_campaign_rotation
from spcwarp.io.lmapfile import read_lmap, write_lmap
from spcwarp.project.drape import refine_mesh
from spcwarp.project.spc import BlockResult, BlockTask, IterateSettings, SpcState, run_round
from spcwarp.project.tile import TileSettings, tile_landmarks

START_SHAPE = "start_shape.ply"
"""File name of the starting shape inside the project folder."""

MAPS = "maps"
"""Folder of the per-round map files inside the project folder."""


def _round_dir(work: Path, r: int) -> Path:
    return work / MAPS / f"r{r:03d}"


def read_start_shape(path: str | os.PathLike, *, unit: str = "m") -> TriangleMesh:
    """The starting shape from an ICQ model or a triangle mesh file, in metres.

    Parameters
    ----------
    path : ICQ file or a mesh (OBJ, PLY, STL, OFF)
    unit : ``"m"`` or ``"km"``, keyword-only; the unit of the file's coordinates

    Returns
    -------
    TriangleMesh, metres
    """
    from spcwarp.io.icq import read_icq
    from spcwarp.io.mesh import is_mesh_path, read_mesh

    if unit not in ("m", "km"):
        raise SpcwarpError(f"--unit must be 'm' or 'km', got {unit!r}")
    factor = 1000.0 if unit == "km" else 1.0
    if not Path(path).is_file():
        raise InputFileError(str(path), "no such shape file")
    if is_mesh_path(path):
        tm = read_mesh(path)
        return TriangleMesh(np.asarray(tm.vertices, dtype=np.float64) * factor, np.asarray(tm.faces))
    model = read_icq(path, unit=unit)
    return model.to_mesh(unit="m")


def _open(work: str | os.PathLike) -> Catalog:
    path = catalog_path(work)
    if not path.is_file():
        raise InputFileError(str(work), f"not an spcwarp project (no {path.name}; run spcwarp project init)")
    return Catalog.open(path)


def init_project(
    work: str | os.PathLike,
    images_dir: str | os.PathLike,
    shape_path: str | os.PathLike,
    *,
    unit: str = "m",
) -> dict:
    """Create a project folder: the catalog with every image, and the starting shape.

    Parameters
    ----------
    work : a new folder (refused if it exists and is not empty)
    images_dir : a campaign folder (images with sidecars, e.g. from ``spcwarp campaign perturb``)
    shape_path : the starting shape (ICQ or a mesh)
    unit : unit of the shape file, keyword-only

    Returns
    -------
    dict, the project's status (:func:`project_status`)
    """
    from spcwarp.io.mesh import write_mesh

    work = Path(work).absolute()
    images_dir = Path(images_dir).absolute()
    cwd = Path.cwd().absolute()
    if work == cwd or work in cwd.parents:
        raise SpcwarpError(f"{work}: the project folder must not be the working directory or one above it")
    if work.exists() and (not work.is_dir() or any(work.iterdir())):
        raise SpcwarpError(
            f"{work}: exists and is not an empty folder (a project is created in a new folder)"
        )
    if work == images_dir or images_dir in work.parents:
        raise SpcwarpError(f"{work}: the project folder must not be inside the images folder")
    images = read_campaign(images_dir)
    if not images:
        raise InputFileError(str(images_dir), "no images with sidecars")
    shape = read_start_shape(shape_path, unit=unit)
    rotation = read_campaign_rotation(images_dir)
    tmp = work.with_name(f".{work.name}.spcwarp-tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        write_mesh(shape, tmp / START_SHAPE)
        settings = {
            "images_dir": str(images_dir),
            "shape_source": str(Path(shape_path).absolute()),
            "unit": unit,
            "nominal_rotation": None if rotation is None else rotation.to_dict(),
            "rotation": None if rotation is None else rotation.to_dict(),
        }
        records = []
        for _, meta in images:
            files = sorted(p.name for p in images_dir.glob(f"{meta.name}.*") if p.suffix != ".json")
            records.append(
                ImageRecord.from_meta(
                    meta,
                    file=files[0] if files else meta.name,
                    sigma_position_m=np.inf if meta.sigma_position_m is None else meta.sigma_position_m,
                    sigma_pointing_rad=np.inf if meta.sigma_pointing_rad is None else meta.sigma_pointing_rad,
                )
            )
        with Catalog.create(catalog_path(tmp), settings) as cat:
            cat.add_images(records)
        if work.exists():
            work.rmdir()
        os.replace(tmp, work)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return project_status(work)


def _metas(cat: Catalog, images: list) -> list:
    names = [r.name for r in cat.images()]
    by_name = {m.name: (img, m) for img, m in images}
    missing = [n for n in names if n not in by_name]
    if missing:
        raise InputFileError("images folder", f"lacks {len(missing)} catalogued images, e.g. {missing[0]}")
    return [by_name[n] for n in names]


MAX_MAP_FRACTION = 0.3
"""On a closed body, a map half-width (Q S) above this fraction of the body's equivalent radius is
warned about by ``project tile`` (docs/method.md section 6)."""


def map_size_warnings(shape: TriangleMesh, settings: TileSettings) -> list[str]:
    """Warnings about maps too large for a closed body (an empty list for terrain patches).

    A map is a height field over a plane: on a body of equivalent radius R (that of the sphere of the
    same volume) a map of half-width w = Q S departs from its plane by about R - sqrt(R^2 - w^2) at its
    edges, and where w approaches R it hangs off the body. Measured on a rubble pile of R = 42 m, maps of
    w = 24 m (0.57 R) built from the TRUE cameras went to 14-450 GSD; maps of w = 12 m (0.29 R) improved.

    Parameters
    ----------
    shape : TriangleMesh, metres
    settings : TileSettings

    Returns
    -------
    list of str, one line each
    """
    from spcwarp.project.tile import is_closed

    if not is_closed(shape):
        return []
    r = (3.0 * abs(float(shape.volume())) / (4.0 * np.pi)) ** (1.0 / 3.0)
    w = settings.half_size * settings.scale
    if r > 0 and w > MAX_MAP_FRACTION * r:
        q = max(1, int(MAX_MAP_FRACTION * r / settings.scale))
        return [
            f"maps of half-width {w:g} m are {w / r:.2f} of the body's equivalent radius {r:.3g} m; "
            f"above {MAX_MAP_FRACTION:g} they leave the body's curvature (try --half-size {q} or a smaller --scale)"
        ]
    return []


def _selected_tiles(
    shape: Any,
    metas: Sequence[Any],
    settings: TileSettings,
    *,
    min_images: int,
    away_from: np.ndarray | None = None,
    min_distance: float = 0.0,
    device: str | None = None,
) -> list[LMap]:
    """The lattice maps on ``shape`` that ``min_images`` images select, optionally at least
    ``min_distance`` metres from every point of ``away_from`` ((k, 3)), capped at ``settings.max_maps``:
    well-selected maps first (at least half the best count), each group evenly spread."""
    import dataclasses
    import itertools

    from scipy.spatial import cKDTree

    from spcwarp.lmap.extract import select_table
    from spcwarp.project.tile import capped_order

    every = dataclasses.replace(settings, max_maps=1_000_000)
    maps = tile_landmarks(shape, metas, settings=every, min_images=min_images, device=device)
    if not maps:
        return []
    counts = np.asarray(select_table(maps, metas).counts())
    good = counts >= min_images
    if away_from is not None and len(away_from):
        dist, _ = cKDTree(np.asarray(away_from, dtype=np.float64)).query(np.array([lm.center for lm in maps]))
        good &= dist >= min_distance
    maps = [lm for lm, g in zip(maps, good, strict=True) if g]
    if len(maps) > settings.max_maps:
        centres = np.array([lm.center for lm in maps])
        keep = sorted(itertools.islice(capped_order(centres, counts[good]), settings.max_maps))
        maps = [maps[k] for k in keep]
    return maps


def tile_project(
    work: str | os.PathLike, settings: TileSettings, *, min_images: int = 3, device: str | None = None
) -> dict:
    """Seed the landmarks (round 0): maps over the part of the starting shape the images see.

    A map is kept when at least ``min_images`` images pass L-map selection for it. Under
    ``settings.max_maps``, maps that at least half as many images select as the best-selected one
    come first, evenly spread (:func:`spcwarp.project.tile.capped_order`), so a small cap keeps the
    well-observed maps rather than the border of the seen area. Re-running is a no-op once the tiles
    exist.

    Parameters
    ----------
    work : project folder
    settings : TileSettings (scale, half-size, overlap, max maps)
    min_images : int, keyword-only
    device : Warp device, keyword-only

    Returns
    -------
    dict: ``landmarks`` (number), ``created`` (False when the tiles existed)
    """
    work = Path(work).absolute()
    with OutputLock(work), _open(work) as cat:
        if not cat.begin_step("tile", 0):
            return {"landmarks": len(cat.landmarks()), "created": False}
        images = _metas(cat, read_campaign(cat.settings()["images_dir"]))
        metas = [m for _, m in images]
        shape = read_start_shape(work / START_SHAPE)
        base = refine_mesh(shape, 2.0 * settings.scale)
        maps = _selected_tiles(base, metas, settings, min_images=min_images, device=device)
        if not maps:
            raise SpcwarpError(
                f"no landmark map of scale {settings.scale:g} m and half-size {settings.half_size} is seen by "
                f">= {min_images} images that pass selection; try another --scale or a smaller --half-size"
            )
        folder = _round_dir(work, 0)
        folder.mkdir(parents=True, exist_ok=True)
        records = []
        for lm in maps:
            write_lmap(folder / f"{lm.name}.lmap", lm)
            records.append(LandmarkRecord.from_lmap(lm, f"{MAPS}/r000/{lm.name}.lmap", round=0))
        with cat.transaction():
            cat.add_landmarks(records)
            cat.update_settings({"tile": {"scale": settings.scale, "half_size": settings.half_size}})
            cat.finish_step("tile", 0, {"landmarks": len(records)})
        return {"landmarks": len(records), "created": True, "warnings": map_size_warnings(shape, settings)}


def _free_prefix(names: Sequence[str]) -> str:
    """The first two-letter name prefix ("AA", "AB", ... "ZZ") that no landmark name starts with."""
    used = {n[:2] for n in names}
    for a in "ABCDEFGHIJKLMNOPQRSTUVWXYZ":
        for b in "ABCDEFGHIJKLMNOPQRSTUVWXYZ":
            if a + b not in used:
                return a + b
    raise SpcwarpError("no free two-letter landmark name prefix is left (676 in use)")


def add_tiles(
    work: str | os.PathLike,
    settings: TileSettings,
    *,
    min_distance: float | None = None,
    min_images: int = 3,
    device: str | None = None,
) -> dict:
    """Add landmarks between a project's existing ones: a denser tiling of the current shape.

    The new lattice (``settings.overlap``, usually larger than the first tiling's) is laid over the
    project's current working shape (the newest stored GTM, else the starting shape draped over the
    solved maps) with the current cameras; a lattice map is added where at least ``min_images`` images
    pass selection and no existing landmark lies within ``min_distance`` of its centre. New maps start
    from the working shape, like the first tiles, and are named with the first free two-letter prefix
    (``AB0001``, ...). Their starting maps are written with the first tiles' (``maps/r000``), so
    ``project score`` reports their starting errors too. One step per finished round: running it again
    before the next round is a no-op; a killed run leaves nothing in the catalog and is redone.

    On a closed rubble pile (42 m, 25 m maps) the first tiling at overlap 0.3 leaves 8.9 % of the
    q = 64 GTM vectors uncovered, where the GTM keeps the coarse starting shape; adding maps at overlap
    0.5 with a minimum distance of 7 m after 61 rounds (92 -> 187 landmarks; the same procedure, run
    as a script before this function) covered 98.5 % of them and took the GTM's radial RMS from 0.49
    to 0.41 m after 10 more rounds (docs/method.md section 6). Under a ``max_maps`` cap the added maps
    are taken as :func:`tile_project` takes its first ones.

    Parameters
    ----------
    work : project folder (tiled, see :func:`tile_project`)
    settings : TileSettings; ``scale`` and ``half_size`` must be the project's (one map size per
        project), ``max_maps`` caps the number added
    min_distance : float, metres, keyword-only; default half the new lattice spacing,
        ``(1 - F)(2Q + 1) S / 2``
    min_images : int, keyword-only
    device : Warp device, keyword-only

    Returns
    -------
    dict: ``landmarks`` (the number now), ``added`` (0 when the step was done already), ``created``
    (False when it was), ``round`` (the last finished round)

    Raises
    ------
    SpcwarpError
        When the project has no tiles yet, or ``scale`` / ``half_size`` differ from the project's.
    """
    work = Path(work).absolute()
    with OutputLock(work), _open(work) as cat:
        tile = cat.settings().get("tile")
        lms = cat.landmarks()
        if not tile or not lms:
            raise SpcwarpError(f"{work}: no landmarks to add to (run spcwarp project tile first)")
        if not (
            np.isclose(float(tile["scale"]), settings.scale) and int(tile["half_size"]) == settings.half_size
        ):
            raise SpcwarpError(
                f"--add: the project's maps have --scale {tile['scale']:g} and --half-size "
                f"{tile['half_size']}; added maps must have the same (got {settings.scale:g} and {settings.half_size})"
            )
        state, _base, last = load_state(work, cat)
        step = "tile-add"
        if not cat.begin_step(step, last):
            return {"landmarks": len(lms), "added": 0, "created": False, "round": last}
        spacing = (1.0 - settings.overlap) * (2 * settings.half_size + 1) * settings.scale
        dmin = 0.5 * spacing if min_distance is None else float(min_distance)
        cand = _selected_tiles(
            state.shape, state.metas(), settings, min_images=min_images,
            away_from=np.array([lm.center for lm in state.lmaps]), min_distance=dmin, device=device,
        )  # fmt: skip
        prefix = _free_prefix([x.name for x in lms])
        folder = _round_dir(work, 0)
        folder.mkdir(parents=True, exist_ok=True)
        records = []
        for k, lm in enumerate(cand):
            lm = lm.replace(name=f"{prefix}{k + 1:04d}")
            write_lmap(folder / f"{lm.name}.lmap", lm)
            records.append(LandmarkRecord.from_lmap(lm, f"{MAPS}/r000/{lm.name}.lmap", round=last))
        with cat.transaction():
            if records:
                cat.add_landmarks(records)
            cat.finish_step(step, last, {"added": len(records), "min_distance_m": dmin})
        return {"landmarks": len(lms) + len(records), "added": len(records), "created": True, "round": last}


def load_state(work: str | os.PathLike, cat: Catalog) -> tuple[SpcState, TriangleMesh, int]:
    """The SPC state of the last finished round (or of the tiles), the refined base shape, the round."""
    work = Path(work)
    st = cat.settings()
    images = _metas(cat, read_campaign(st["images_dir"]))
    recs = cat.images()
    lms = cat.landmarks()
    if not lms:
        raise SpcwarpError(f"{work}: no landmarks yet (run spcwarp project tile first)")
    lmaps = [read_lmap(work / r.map_file) for r in lms]
    scale = float(st.get("tile", {}).get("scale", lmaps[0].scale))
    shape = read_start_shape(work / START_SHAPE)
    base = refine_mesh(shape, 2.0 * scale)
    done = [h["round"] for h in cat.history() if h.get("status") == "done"]
    last = max(done) if done else 0
    nominal_rot = None if st.get("nominal_rotation") is None else Spin.from_dict(st["nominal_rotation"])
    rot = None if st.get("rotation") is None else Spin.from_dict(st["rotation"])
    cams = [r.camera if r.camera is not None else r.nominal_camera for r in recs]
    from spcwarp.gtm.work import newest_gtm
    from spcwarp.project.drape import drape_shape

    gtm = newest_gtm(work)  # a GTM stored with `spcwarp gtm build --store` is the next round's shape
    state = SpcState(
        images=[img for img, _ in images],
        nominal=[m for _, m in images],
        cameras=cams,
        rotation=rot,
        nominal_rotation=nominal_rot,
        lmaps=lmaps,
        shape=gtm if gtm is not None else (drape_shape(base, lmaps) if last > 0 else base),
        image_paths=[str(Path(st["images_dir"]) / r.file) for r in recs],
    )
    cov = [r.covariance for r in lms]
    if all(c is not None for c in cov):
        state.landmark_covariance = np.array(cov, dtype=np.float64)
    state.rounds = [h.get("summary") or {} for h in cat.history() if h.get("status") == "done"]
    return state, base, last


def _pack_result(result: BlockResult) -> dict:
    from dataclasses import fields

    from spcwarp.geometry.register import Registration

    out = pack_lmaps(result.maps)
    out["indices"] = np.asarray(result.indices, np.int64)
    out["active"] = np.asarray(result.active, bool)
    out["parts"] = np.array(len(result.parts), np.int64)
    names = [f.name for f in fields(Registration) if f.name != "settings"]
    for k, part in enumerate(result.parts):
        for name in names:
            out[f"p{k}.{name}"] = np.asarray(getattr(part, name))
    out["seconds"] = np.array([result.seconds.get("maps", 0.0), result.seconds.get("registration", 0.0)])
    return out


def _unpack_result(arrays: dict, settings: IterateSettings) -> BlockResult:
    from dataclasses import fields

    from spcwarp.geometry.register import Registration

    names = [f.name for f in fields(Registration) if f.name != "settings"]
    parts = [
        Registration(settings=settings.registration, **{n: arrays[f"p{k}.{n}"] for n in names})
        for k in range(int(arrays["parts"]))
    ]
    sec = arrays["seconds"]
    return BlockResult(
        np.asarray(arrays["indices"], np.int64),
        unpack_lmaps(arrays),
        np.asarray(arrays["active"], bool),
        parts,
        {"maps": float(sec[0]), "registration": float(sec[1])},
    )


class _CatalogStore:
    """The results of a round's landmark groups in the catalog: one transaction per result."""

    def __init__(self, cat: Catalog, round_no: int, settings: IterateSettings) -> None:
        self.cat, self.round, self.settings = cat, round_no, settings

    def load(self, task: BlockTask) -> BlockResult | None:
        got = self.cat.task_result(self.round, task.group)
        if got is None or got[0] != task.key:
            return None
        return _unpack_result(got[1], self.settings)

    def save(self, task: BlockTask, result: BlockResult) -> None:
        self.cat.put_task_result(
            self.round, task.group, str(task.key), _pack_result(result), landmarks=list(task.names)
        )


def iterate_project(
    work: str | os.PathLike,
    settings: IterateSettings,
    *,
    device: str | None = None,
    progress: Callable[[dict], None] | None = None,
    executor: Any = None,
) -> list[dict]:
    """Run ``settings.rounds`` more rounds of the SPC loop, each committed as one step.

    The landmark groups of a round are stored in the catalog as they finish (see the module
    docstring), so a run killed in the middle of a round repeats none of its finished groups.

    Parameters
    ----------
    work : project folder (tiled)
    settings : IterateSettings
    device : Warp device, keyword-only (of the local executor)
    progress : callable receiving each round's summary, keyword-only
    executor : keyword-only; runs the landmark groups (:mod:`spcwarp.project.executor`: a
        ``LocalExecutor`` or a ``RayExecutor``); default: in this process on ``device``

    Returns
    -------
    list of the new rounds' summaries (each with ``tasks``: groups, reused, ran; not stored)
    """
    work = Path(work).absolute()
    out = []
    with OutputLock(work), _open(work) as cat:
        state, base, last = load_state(work, cat)
        recs = cat.images()
        lms = cat.landmarks()
        for r in range(last + 1, last + 1 + settings.rounds):
            cat.begin_step("round", r)
            store = _CatalogStore(cat, r, settings)
            summary = run_round(
                state, settings=settings, device=device, base_shape=base, executor=executor, store=store
            )
            tasks = summary.pop("tasks", None)
            summary["round"] = r
            folder = _round_dir(work, r)
            if folder.exists():
                shutil.rmtree(folder)
            folder.mkdir(parents=True)
            for lm in state.lmaps:
                write_lmap(folder / f"{lm.name}.lmap", lm)
            o = state.observations
            ids_img = np.array([recs[i].id for i in o["image"]], dtype=np.int64)
            ids_lm = np.array([lms[j].id for j in o["landmark"]], dtype=np.int64)
            table = ObservationTable(
                ids_lm,
                ids_img,
                o["pixel"],
                predicted=o["predicted"],
                information=o["information"],
                correlation=o["correlation"],
                flags=o["flags"],
                used=o["used"],
            )
            positions = landmark_points(state.lmaps)
            with cat.transaction():
                cat.update_cameras(
                    {rec.id: cam for rec, cam in zip(recs, state.cameras, strict=True)}, round=r
                )
                cat.set_landmark_positions(
                    [x.id for x in lms], positions, covariances=state.landmark_covariance, round=r
                )
                cat.db.executemany(
                    "UPDATE landmarks SET map_file = ?, center_x = ?, center_y = ?, center_z = ? WHERE id = ?",
                    [
                        (f"{MAPS}/r{r:03d}/{lm.name}.lmap", *map(float, lm.center), rec.id)
                        for lm, rec in zip(state.lmaps, lms, strict=True)
                    ],
                )
                cat.replace_observations(r, table)
                if state.rotation is not None:
                    cat.update_settings({"rotation": state.rotation.to_dict()})
                cat.record_round(r, summary)
                cat.finish_step("round", r, summary)
                cat.clear_task_results(r)
            # the round before the previous one is no longer needed
            old = _round_dir(work, r - 2)
            if r - 2 > 0 and old.exists():
                shutil.rmtree(old, ignore_errors=True)
            summary = dict(summary, tasks=tasks)
            out.append(summary)
            # a TriangleMesh and the BVHs it caches refer to each other, so a round's shapes are
            # freed by the cycle collector only; their Warp arrays are native memory, which does not
            # count towards its thresholds (a 20-image terrain run grew by about 0.5 GB a round)
            gc.collect()
            if progress is not None:
                progress(summary)
    return out


def project_status(work: str | os.PathLike) -> dict:
    """The project's counts and its last round (JSON-ready).

    Parameters
    ----------
    work : project folder

    Returns
    -------
    dict (the catalog's ``status()`` plus ``work``)
    """
    with _open(work) as cat:
        st = cat.status()
    st["work"] = str(Path(work).absolute())
    return st


def score_project(
    work: str | os.PathLike,
    scene_path: str | os.PathLike,
    *,
    device: str | None = None,
    figures: str | os.PathLike | None = None,
) -> dict:
    """Scores of the project's current solution against the synthetic truth of its scene.

    Truth comes from the scene (the true body), from each sidecar's ``meta.truth`` (the true
    cameras; a sidecar without one is its own truth) and from the campaign's manifest (the true
    rotation). See :func:`spcwarp.project.score.score_solution` for the keys.

    Parameters
    ----------
    work : project folder
    scene_path : the scene the campaign was rendered from
    device : Warp device, keyword-only
    figures : folder for the figures (residual vectors per image, landmark errors, convergence), optional

    Returns
    -------
    dict of scores
    """
    scores = _score_project(work, scene_path, device=device, figures=figures)
    gc.collect()  # the scene's and the state's meshes with their BVHs (see iterate_project)
    return scores


def _score_project(
    work: str | os.PathLike,
    scene_path: str | os.PathLike,
    *,
    device: str | None,
    figures: str | os.PathLike | None,
) -> dict:
    """:func:`score_project` without the final collection."""
    from spcwarp.io.images import read_true_geometry, read_true_rotation, read_truth
    from spcwarp.io.usd import read_scene
    from spcwarp.project.score import measured_snr, score_solution

    work = Path(work).absolute()
    scene = read_scene(scene_path)
    with _open(work) as cat:
        state, _base, last = load_state(work, cat)
        st = cat.settings()
        images_dir = Path(st["images_dir"])
        recs = cat.images()
        lms = cat.landmarks()
        start = [read_lmap(_round_dir(work, 0) / f"{x.name}.lmap") for x in lms]
        obs = cat.observations(last) if last > 0 else ObservationTable.empty()
        history = cat.history()
    slot_img = {rec.id: k for k, rec in enumerate(recs)}
    slot_lm = {x.id: k for k, x in enumerate(lms)}
    used = np.asarray(obs.used, dtype=bool) if len(obs) else np.zeros(0, bool)
    o_img = (
        np.array([slot_img[int(i)] for i in obs.image_id], dtype=np.int64)[used]
        if len(obs)
        else np.zeros(0, int)
    )
    o_lm = (
        np.array([slot_lm[int(i)] for i in obs.landmark_id], dtype=np.int64)[used]
        if len(obs)
        else np.zeros(0, int)
    )
    o_pix = np.asarray(obs.measured, dtype=np.float64)[used] if len(obs) else np.zeros((0, 2))
    true_cams, points, snr = [], [], []
    rng = np.random.default_rng(0)
    for rec, img, meta in zip(recs, state.images, state.nominal, strict=True):
        path = images_dir / rec.file
        tg = read_true_geometry(path)
        true_cams.append(meta.camera if tg is None else tg["camera"])
        layers = read_truth(path, layers=["point", "visible"])
        if "point" in layers:
            p = np.asarray(layers["point"], dtype=np.float64).reshape(-1, 3)
            vis = np.all(np.isfinite(p), axis=1)
            if "visible" in layers:
                vis &= np.asarray(layers["visible"]).reshape(-1).astype(bool)
            idx = np.nonzero(vis)[0]
            points.append(p[rng.choice(idx, size=min(400, len(idx)), replace=False)] if len(idx) else p[:0])
        else:
            points.append(None)
        snr.append(measured_snr(img, meta))
    image_points = points if all(p is not None for p in points) else None
    true_rot = read_true_rotation(images_dir)
    X = landmark_points(state.lmaps)
    scores = score_solution(
        cameras=state.cameras,
        start_cameras=[m.camera for m in state.nominal],
        true_cameras=true_cams,
        landmarks=X,
        landmark_covariance=state.landmark_covariance,
        lmaps=state.lmaps,
        start_lmaps=start,
        obs_image=o_img,
        obs_landmark=o_lm,
        obs_pixel=o_pix,
        truth=scene.body,
        image_points=image_points,
        pole=None if state.rotation is None else state.rotation.pole,
        true_pole=None if true_rot is None else true_rot.pole,
        snr=snr,
        device=device,
    )
    scores["rounds"] = last
    if figures is not None:
        _figures(Path(figures), state, recs, o_img, o_lm, o_pix, X, history)
    return scores


def _figures(folder: Path, state: SpcState, recs: list, o_img, o_lm, o_pix, X, history) -> None:
    from spcwarp.viz.geometry import convergence_figure, landmark_error_figure, residual_vectors_figure

    folder.mkdir(parents=True, exist_ok=True)
    for i, rec in enumerate(recs):
        sel = o_img == i
        if not sel.any():
            continue
        cam = state.cameras[i]
        pred = np.stack([cam.project(X[j][None])[0, :2] for j in o_lm[sel]])
        residual_vectors_figure(
            folder / f"residuals_{rec.name}.png", rec.name, o_pix[sel], pred, cam.width, cam.height
        )
    sigma = None
    if state.landmark_covariance is not None:
        sigma = np.sqrt(np.clip(np.trace(state.landmark_covariance, axis1=1, axis2=2), 0, None))
        sigma = np.where(np.isfinite(sigma), sigma, 0.0)
    landmark_error_figure(folder / "landmarks.png", X, sigma, title="landmarks (colour: formal sigma, m)")
    rounds = []
    for h in history:
        s = h.get("summary") or {}
        rounds.append(
            {
                "round": h["round"],
                "camera_rms_px": s.get("rms_px"),
                "landmark_rms_m": s.get("landmark_shift_m"),
            }
        )
    convergence_figure(folder / "convergence.png", rounds)


def check_project(work: str | os.PathLike) -> Any:
    """Open the project's catalog (InputFileError when ``work`` is not a project); for the CLI."""
    return _open(work)
