"""The SQLite catalog of an SPC project folder (``WORK/catalog.sqlite``): :class:`Catalog`.

One embedded SQLite database holds everything a project knows between runs except the bulky arrays
(L-map heights live in their own ``.npz`` files, :mod:`spcwarp.io.lmapfile`; images in the images
folder): the project settings, the images with their nominal and current cameras, the landmarks with
their current positions, the observations of each round, and the history of rounds and steps.

File and connection
-------------------
- SQLite 3, ``PRAGMA application_id = 0x53504357`` ("SPCW") and ``PRAGMA user_version`` = the schema
  version; the table ``spcwarp_schema`` repeats both in words (``format = "spcwarp-catalog"``).
  :meth:`Catalog.open` refuses, with one line naming the file, anything else: a missing file, a file
  that is not SQLite, an SQLite database of another program, a newer schema.
- Write-ahead log (``journal_mode = WAL``, ``synchronous = NORMAL``), foreign keys on. Readers never
  block the writer nor each other; a second writer waits up to ``timeout_s`` (SQLite's busy timeout)
  and then gets a :class:`~spcwarp.core.errors.SpcwarpError` saying the catalog is busy. Keep the
  catalog on a local file system (WAL needs shared memory). One writer per project is the lead's
  business: commands hold :class:`spcwarp.core.atomic.OutputLock` on the project folder.
- Every method that writes runs in one transaction (``BEGIN IMMEDIATE``); :meth:`Catalog.transaction`
  groups several calls into one (nested blocks become savepoints). A process killed at any point
  (SIGKILL included) leaves the catalog as it was before the transaction or after it, never between:
  SQLite rolls an unfinished transaction back the next time the file is opened.

Schema (version 1)
------------------
==============  ==========================================================================================
table           columns
==============  ==========================================================================================
spcwarp_schema  ``format`` TEXT, ``version`` INTEGER, ``created`` TEXT (UTC ISO 8601), ``writer`` TEXT
project         ``key`` TEXT PRIMARY KEY, ``value`` TEXT (JSON): the settings (unit, shape path, images
                folder, rotation model, ...), free keys chosen by the caller
images          ``id`` INTEGER PRIMARY KEY, ``name`` TEXT UNIQUE, ``file`` TEXT, ``time_s`` REAL,
                ``nominal_camera`` TEXT, ``camera`` TEXT (JSON of :meth:`Camera.to_dict
                <spcwarp.core.camera.Camera.to_dict>`: the a-priori and the current camera),
                ``sigma_position_m`` REAL, ``sigma_pointing_rad`` REAL, ``flags`` INTEGER,
                ``round_updated`` INTEGER
landmarks       ``id`` INTEGER PRIMARY KEY, ``name`` TEXT UNIQUE (SPC's 6-character names, "AA0001"),
                ``map_file`` TEXT (relative to the project folder), ``center_x/y/z`` REAL (V, m),
                ``scale_m`` REAL, ``half_size`` INTEGER, ``position_x/y/z`` REAL (current position, m),
                ``covariance`` TEXT (JSON 3 x 3, m^2, or NULL), ``status`` TEXT, ``round_created``
                INTEGER, ``round_updated`` INTEGER, ``flags`` INTEGER
observations    ``round``, ``landmark_id`` (references landmarks), ``image_id`` (references images),
                ``sample``, ``line``, ``predicted_sample``, ``predicted_line`` REAL (pixels),
                ``info_ss``, ``info_sl``, ``info_ll`` REAL (the symmetric 2 x 2 information matrix,
                1/pixel^2), ``correlation`` REAL, ``flags`` INTEGER, ``used`` INTEGER (0/1);
                PRIMARY KEY (round, landmark_id, image_id): one row per landmark and image in a round;
                index ``observations_by_image`` on (round, image_id)
rounds          ``round`` INTEGER PRIMARY KEY, ``status`` TEXT ('running' or 'done'), ``started``,
                ``finished`` TEXT (UTC ISO 8601), ``summary`` TEXT (JSON)
steps           ``round``, ``name`` (PRIMARY KEY together), ``status`` ('running' or 'done'),
                ``started``, ``finished``, ``attempts`` INTEGER, ``summary`` TEXT (JSON)
==============  ==========================================================================================

Numbers: positions, centres, times and pixel coordinates are SQLite REAL (IEEE float64), cameras and
covariances JSON written with Python's shortest round-trip ``repr``: float64 values come back bit for
bit (except ``-0.0``, which SQLite may store as ``0.0``). SQLite has no NaN: a NaN in a nullable
column (predicted positions, correlation, measured positions) is stored as NULL and read back as NaN;
summaries are written by :func:`spcwarp.core.jsonsafe.dumps` (non-finite values become ``null`` and
are listed under ``"nonfinite"``).

Task results (``task_results``, made on first use: catalogs of version 1 without it stay valid):
``round`` INTEGER, ``task`` INTEGER (PRIMARY KEY together), ``key`` TEXT (the task key: landmark
names, input hash and code version), ``landmarks`` TEXT (JSON list of names), ``payload`` BLOB (an
uncompressed ``.npz`` archive of named arrays), ``written`` TEXT. They hold the finished parts of a
round that is still running, one transaction per result (:meth:`Catalog.put_task_result`), so a
round interrupted half-way is resumed without repeating them; the round's commit clears them.

Observations are kept per round: :meth:`Catalog.replace_observations` deletes every row of the
round and writes the new ones in one transaction, so the rows of a round are always one complete
measurement and earlier rounds stay for the history.

Making steps idempotent
-----------------------
A step of the iterate loop (``"correlate"``, ``"solve-cameras"``, ...) of round ``r`` runs as::

    if catalog.begin_step("correlate", r):          # False: done in an earlier run, skip it
        rows = measure(...)                          # long work, writes nothing to the catalog
        with catalog.transaction():                  # the results and the "done" mark together
            catalog.replace_observations(r, rows)
            catalog.finish_step("correlate", r, {"observations": len(rows)})

A run killed before the transaction commits leaves the step ``running`` with the previous rows; the
next run's :meth:`Catalog.begin_step` returns True again (``attempts`` counts the tries) and the step
is redone from its inputs. For that to be safe, a step must (1) read only what earlier, finished
steps wrote, (2) write its results with replace semantics (``replace_observations`` of its round,
``set_landmark_positions`` / ``update_cameras`` with absolute values, never increments), (3) write
files (L-maps) atomically under new or per-round names before the transaction that records them, and
(4) call :meth:`Catalog.finish_step` inside the same transaction as its last catalog write.

Examples
--------
>>> import pathlib, tempfile
>>> import numpy as np
>>> from spcwarp.core.camera import Camera
>>> from spcwarp.io.catalog import Catalog, ImageRecord, LandmarkRecord, ObservationTable
>>> work = pathlib.Path(tempfile.mkdtemp())
>>> cam = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
...                      width=64, height=64)
>>> with Catalog.create(work / "catalog.sqlite", {"unit": "m", "images_dir": "images"}) as cat:
...     [image_id] = cat.add_images([ImageRecord("Camera_0000", "Camera_0000.png", 0.0, cam, 5.0, 1e-4)])
...     [lm_id] = cat.add_landmarks([LandmarkRecord("AA0001", "maps/AA0001.npz", [1.0, 2.0, 0.5], 0.5, 49)])
...     if cat.begin_step("correlate", 1):
...         with cat.transaction():
...             _ = cat.replace_observations(1, ObservationTable([lm_id], [image_id], [[30.25, 33.5]]))
...             cat.finish_step("correlate", 1)
...     cat.begin_step("correlate", 1)  # done: a second run skips it
False
>>> with Catalog.open(work / "catalog.sqlite") as cat:
...     s = cat.status()
...     s["images"], s["landmarks"], s["observations"], cat.observations(1).measured.tolist()
(1, 1, 1, [[30.25, 33.5]])
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import json
import math
import os
import sqlite3
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from spcwarp.core import jsonsafe
from spcwarp.core.atomic import atomic_path
from spcwarp.core.camera import Camera
from spcwarp.core.errors import InputFileError, OutputError, SpcwarpError

CATALOG_NAME = "catalog.sqlite"
"""File name of the catalog inside a project folder."""

FORMAT_NAME = "spcwarp-catalog"
"""``spcwarp_schema.format`` of a catalog."""

SCHEMA_VERSION = 1
"""The schema version this module writes and the newest it reads."""

APPLICATION_ID = 0x53504357
"""``PRAGMA application_id`` of a catalog ("SPCW")."""

STEP_STATUSES = ("running", "done")
"""Values of ``rounds.status`` and ``steps.status``."""

_SQLITE_MAGIC = b"SQLite format 3\x00"

_TASKS_SCHEMA = """CREATE TABLE IF NOT EXISTS task_results (
    round INTEGER NOT NULL,
    task INTEGER NOT NULL,
    key TEXT NOT NULL,
    landmarks TEXT NOT NULL,
    payload BLOB NOT NULL,
    written TEXT NOT NULL,
    PRIMARY KEY (round, task)
)"""

_SCHEMA = """
CREATE TABLE spcwarp_schema (
    format TEXT NOT NULL,
    version INTEGER NOT NULL,
    created TEXT NOT NULL,
    writer TEXT NOT NULL
);
CREATE TABLE project (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE images (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    file TEXT NOT NULL,
    time_s REAL NOT NULL,
    nominal_camera TEXT NOT NULL,
    camera TEXT NOT NULL,
    sigma_position_m REAL NOT NULL,
    sigma_pointing_rad REAL NOT NULL,
    flags INTEGER NOT NULL DEFAULT 0,
    round_updated INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE landmarks (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    map_file TEXT NOT NULL,
    center_x REAL NOT NULL,
    center_y REAL NOT NULL,
    center_z REAL NOT NULL,
    scale_m REAL NOT NULL CHECK (scale_m > 0),
    half_size INTEGER NOT NULL CHECK (half_size >= 1),
    position_x REAL NOT NULL,
    position_y REAL NOT NULL,
    position_z REAL NOT NULL,
    covariance TEXT,
    status TEXT NOT NULL DEFAULT 'active',
    round_created INTEGER NOT NULL DEFAULT 0,
    round_updated INTEGER NOT NULL DEFAULT 0,
    flags INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE observations (
    round INTEGER NOT NULL,
    landmark_id INTEGER NOT NULL REFERENCES landmarks (id) ON DELETE CASCADE,
    image_id INTEGER NOT NULL REFERENCES images (id) ON DELETE CASCADE,
    sample REAL,
    line REAL,
    predicted_sample REAL,
    predicted_line REAL,
    info_ss REAL NOT NULL,
    info_sl REAL NOT NULL,
    info_ll REAL NOT NULL,
    correlation REAL,
    flags INTEGER NOT NULL DEFAULT 0,
    used INTEGER NOT NULL DEFAULT 1 CHECK (used IN (0, 1)),
    PRIMARY KEY (round, landmark_id, image_id)
) WITHOUT ROWID;
CREATE INDEX observations_by_image ON observations (round, image_id);
CREATE TABLE rounds (
    round INTEGER PRIMARY KEY,
    status TEXT NOT NULL CHECK (status IN ('running', 'done')),
    started TEXT NOT NULL,
    finished TEXT,
    summary TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE steps (
    round INTEGER NOT NULL,
    name TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('running', 'done')),
    started TEXT NOT NULL,
    finished TEXT,
    attempts INTEGER NOT NULL DEFAULT 1,
    summary TEXT NOT NULL DEFAULT '{}',
    PRIMARY KEY (round, name)
);
"""


# ---------------------------------------------------------------------------------------------------
# helpers


def catalog_path(work_dir: str | os.PathLike) -> Path:
    """The catalog file of a project folder: ``WORK/catalog.sqlite``.

    Examples
    --------
    >>> from spcwarp.io.catalog import catalog_path
    >>> catalog_path("/data/eros").as_posix()
    '/data/eros/catalog.sqlite'
    """
    return Path(work_dir) / CATALOG_NAME


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")


def _json_default(obj: Any) -> Any:
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")


def _strict_json(obj: Any, what: str) -> str:
    """JSON text of ``obj`` (exact float64 through repr); non-finite numbers are refused."""
    try:
        return json.dumps(obj, allow_nan=False, default=_json_default)
    except (TypeError, ValueError) as exc:
        raise SpcwarpError(f"{what}: cannot be stored as JSON ({exc})") from None


def _summary_json(obj: Any, what: str) -> str:
    if obj is None:
        obj = {}
    if not isinstance(obj, Mapping):
        raise SpcwarpError(f"{what}: must be a dict, got {type(obj).__name__}")
    try:
        return jsonsafe.dumps(dict(obj), default=_json_default)
    except (TypeError, ValueError) as exc:
        raise SpcwarpError(f"{what}: cannot be stored as JSON ({exc})") from None


def _round(value: Any, what: str = "round") -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < 0:
        raise SpcwarpError(f"{what}: must be an integer >= 0, got {value!r}")
    return int(value)


def _name(value: Any, what: str) -> str:
    if not isinstance(value, str) or not value.strip() or value != value.strip():
        raise SpcwarpError(f"{what}: must be a non-empty name without surrounding spaces, got {value!r}")
    return value


def _finite_vector(value: Any, n: int, what: str) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != (n,):
        raise SpcwarpError(f"{what}: must have shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise SpcwarpError(f"{what}: must be finite, got {a.tolist()}")
    return a.copy()


def _sigma(value: Any, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SpcwarpError(f"{what}: must be a number >= 0, got {value!r}") from None
    if math.isnan(v) or v < 0:
        raise SpcwarpError(f"{what}: must be a number >= 0 (inf allowed), got {value!r}")
    return v


def _covariance(value: Any, what: str) -> np.ndarray | None:
    if value is None:
        return None
    c = np.asarray(value, dtype=np.float64)
    if c.shape != (3, 3) or not np.all(np.isfinite(c)):
        raise SpcwarpError(f"{what}: must be a finite 3 x 3 matrix (m^2), got shape {c.shape}")
    return c.copy()


def _flags(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise SpcwarpError(f"{what}: must be an integer bit mask, got {value!r}")
    return int(value)


def _camera_json(camera: Camera, what: str) -> str:
    if not isinstance(camera, Camera):
        raise SpcwarpError(f"{what}: must be a spcwarp.core.camera.Camera, got {type(camera).__name__}")
    return _strict_json(camera.to_dict(), what)


# ---------------------------------------------------------------------------------------------------
# records


@dataclass(frozen=True)
class ImageRecord:
    """One image of a project as the catalog stores it.

    Attributes
    ----------
    name : str
        Unique image name (the sidecar's ``name``, e.g. ``"Camera_0003"``).
    file : str
        The image file, relative to the project's images folder (the ``images_dir`` setting).
    time_s : float, seconds
        Observation time (:attr:`spcwarp.io.images.ImageMeta.time_s`).
    nominal_camera : Camera
        The a-priori camera (pose from the sidecar).
    sigma_position_m : float, metres, >= 0 (inf: unconstrained)
        A-priori 1-sigma uncertainty of the spacecraft position W, per axis.
    sigma_pointing_rad : float, radians, >= 0 (inf: unconstrained)
        A-priori 1-sigma uncertainty of the pointing, per axis.
    camera : Camera, optional
        The current (solved) camera; defaults to ``nominal_camera``.
    flags : int
        A bit mask for the caller (0: none).
    round_updated : int
        The round that last changed ``camera`` (0: never).
    id : int or None
        The catalog's id (set by :meth:`Catalog.add_images`; None before).

    Examples
    --------
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.catalog import ImageRecord
    >>> cam = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
    ...                      width=64, height=64)
    >>> rec = ImageRecord("Camera_0000", "Camera_0000.png", 0.0, cam, 5.0, 1e-4)
    >>> rec.camera is rec.nominal_camera, rec.id
    (True, None)
    """

    name: str
    file: str
    time_s: float
    nominal_camera: Camera
    sigma_position_m: float
    sigma_pointing_rad: float
    camera: Camera | None = None
    flags: int = 0
    round_updated: int = 0
    id: int | None = None

    def __post_init__(self) -> None:
        name = _name(self.name, "image name")
        _name(self.file, f"image {name}: file")
        t = float(self.time_s)
        if not math.isfinite(t):
            raise SpcwarpError(f"image {name}: time_s must be finite, got {self.time_s!r}")
        for key in ("nominal_camera", "camera"):
            value = getattr(self, key)
            if value is not None and not isinstance(value, Camera):
                raise SpcwarpError(f"image {name}: {key} must be a Camera, got {type(value).__name__}")
        object.__setattr__(self, "time_s", t)
        object.__setattr__(
            self, "sigma_position_m", _sigma(self.sigma_position_m, f"image {name}: sigma_position_m")
        )
        object.__setattr__(
            self, "sigma_pointing_rad", _sigma(self.sigma_pointing_rad, f"image {name}: sigma_pointing_rad")
        )
        if self.camera is None:
            object.__setattr__(self, "camera", self.nominal_camera)
        object.__setattr__(self, "flags", _flags(self.flags, f"image {name}: flags"))
        object.__setattr__(self, "round_updated", _round(self.round_updated, f"image {name}: round_updated"))

    @classmethod
    def from_meta(
        cls,
        meta: Any,
        *,
        file: str,
        sigma_position_m: float,
        sigma_pointing_rad: float,
    ) -> ImageRecord:
        """The record of an image from its metadata (:class:`spcwarp.io.images.ImageMeta`).

        Parameters
        ----------
        meta : ImageMeta (its ``name``, ``time_s`` and ``camera`` are used)
        file : str, the image file relative to the images folder
        sigma_position_m : float, metres; sigma_pointing_rad : float, radians (a-priori uncertainties)

        Returns
        -------
        ImageRecord
        """
        return cls(meta.name, file, meta.time_s, meta.camera, sigma_position_m, sigma_pointing_rad)


@dataclass(frozen=True)
class LandmarkRecord:
    """One landmark of a project as the catalog stores it (its L-map arrays live in ``map_file``).

    Attributes
    ----------
    name : str
        Unique name (SPC's 6-character names: ``"AA0001"``).
    map_file : str
        The L-map file (:func:`spcwarp.io.lmapfile.write_lmap`), relative to the project folder
        (forward slashes; absolute paths are refused so that a project folder can move).
    center : (3,) float64, metres
        The map centre V (body frame) the map was created at.
    scale : float, metres per map pixel
    half_size : int, Q
    position : (3,) float64, metres, optional
        The landmark's current position (solved); defaults to ``center``.
    covariance : (3, 3) float64, m^2, or None
        Formal covariance of ``position``.
    status : str
        ``"active"`` by default; any non-empty word the caller uses (``"rejected"``, ...).
    round_created, round_updated : int
        Rounds that created the landmark and last changed ``position``/``status``.
    flags : int
        A bit mask for the caller.
    id : int or None
        The catalog's id (set by :meth:`Catalog.add_landmarks`).

    Examples
    --------
    >>> from spcwarp.io.catalog import LandmarkRecord
    >>> rec = LandmarkRecord("AA0001", "maps/AA0001.npz", [1.0, 2.0, 3.0], 0.5, 49)
    >>> rec.position.tolist(), rec.status
    ([1.0, 2.0, 3.0], 'active')
    """

    name: str
    map_file: str
    center: np.ndarray
    scale: float
    half_size: int
    position: np.ndarray | None = None
    covariance: np.ndarray | None = None
    status: str = "active"
    round_created: int = 0
    round_updated: int = 0
    flags: int = 0
    id: int | None = None

    def __post_init__(self) -> None:
        name = _name(self.name, "landmark name")
        mf = _name(self.map_file, f"landmark {name}: map_file")
        if os.path.isabs(mf) or PurePosixPath(mf.replace("\\", "/")).is_absolute():
            raise SpcwarpError(
                f"landmark {name}: map_file must be relative to the project folder, got {mf!r}"
            )
        object.__setattr__(self, "map_file", PurePosixPath(mf.replace("\\", "/")).as_posix())
        center = _finite_vector(self.center, 3, f"landmark {name}: center")
        position = (
            center.copy()
            if self.position is None
            else _finite_vector(self.position, 3, f"landmark {name}: position")
        )
        scale = float(self.scale)
        if not (math.isfinite(scale) and scale > 0):
            raise SpcwarpError(
                f"landmark {name}: scale must be a positive number of metres per pixel, got {self.scale!r}"
            )
        if (
            isinstance(self.half_size, bool)
            or int(self.half_size) != self.half_size
            or int(self.half_size) < 1
        ):
            raise SpcwarpError(f"landmark {name}: half_size must be an integer >= 1, got {self.half_size!r}")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "half_size", int(self.half_size))
        object.__setattr__(self, "covariance", _covariance(self.covariance, f"landmark {name}: covariance"))
        object.__setattr__(self, "status", _name(self.status, f"landmark {name}: status"))
        object.__setattr__(
            self, "round_created", _round(self.round_created, f"landmark {name}: round_created")
        )
        object.__setattr__(
            self, "round_updated", _round(self.round_updated, f"landmark {name}: round_updated")
        )
        object.__setattr__(self, "flags", _flags(self.flags, f"landmark {name}: flags"))

    @classmethod
    def from_lmap(cls, lmap: Any, map_file: str, *, round: int = 0) -> LandmarkRecord:
        """The record of a new landmark from its L-map (:class:`spcwarp.core.lmaptype.LMap`).

        Parameters
        ----------
        lmap : LMap (``name``, ``center``, ``scale``, ``half_size`` are used; the name must be set)
        map_file : str, where the map is (or will be) written, relative to the project folder
        round : int, keyword-only; the round that creates it (``round_created`` and ``round_updated``)

        Returns
        -------
        LandmarkRecord

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.core.lmaptype import LMap
        >>> from spcwarp.io.catalog import LandmarkRecord
        >>> m = LMap(center=[0.0, 0.0, 10.0], axes=np.eye(3), scale=0.5, half_size=4, name="AA0001")
        >>> LandmarkRecord.from_lmap(m, "maps/AA0001.npz").center.tolist()
        [0.0, 0.0, 10.0]
        """
        return cls(
            lmap.name,
            map_file,
            lmap.center,
            lmap.scale,
            lmap.half_size,
            round_created=round,
            round_updated=round,
        )


def _column(value: Any, n: int, dtype: Any, what: str, default: Any) -> np.ndarray:
    if value is None:
        return np.full(n, default, dtype=dtype)
    a = np.asarray(value)
    if a.shape != (n,):
        raise SpcwarpError(f"observations: {what} must have shape ({n},), got {a.shape}")
    return a.astype(dtype, copy=True)


@dataclass(frozen=True)
class ObservationTable:
    """Observations of landmarks in images, column by column (one row per landmark and image).

    Parameters
    ----------
    landmark_id, image_id : (n,) int64
        Catalog ids (:attr:`LandmarkRecord.id`, :attr:`ImageRecord.id`).
    measured : (n, 2) float64, pixels
        The measured (sample, line) of the landmark's centre in the image (NaN allowed: stored NULL).
    predicted : (n, 2) float64, pixels, optional
        (sample, line) predicted from the current camera and landmark position; default NaN.
    information : (n, 2, 2) float64, 1/pixel^2, optional
        Symmetric information (inverse covariance) of ``measured``; default the identity.
    correlation : (n,) float64, optional
        Correlation score of the measurement; default NaN.
    flags : (n,) int64, optional; default 0
    used : (n,) bool, optional; whether the solves use the row; default True
    round : (n,) int64, optional
        The round of each row: filled by :meth:`Catalog.observations`; ignored by
        :meth:`Catalog.replace_observations`, which takes the round as its argument.

    Examples
    --------
    >>> from spcwarp.io.catalog import ObservationTable
    >>> obs = ObservationTable([1, 1], [3, 4], [[10.5, 20.25], [11.0, 19.0]])
    >>> len(obs), obs.information[0].tolist(), bool(obs.used.all())
    (2, [[1.0, 0.0], [0.0, 1.0]], True)
    """

    landmark_id: np.ndarray
    image_id: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray | None = None
    information: np.ndarray | None = None
    correlation: np.ndarray | None = None
    flags: np.ndarray | None = None
    used: np.ndarray | None = None
    round: np.ndarray | None = None

    def __post_init__(self) -> None:
        lid = np.asarray(self.landmark_id)
        n = lid.shape[0] if lid.ndim == 1 else -1
        if n < 0:
            raise SpcwarpError(f"observations: landmark_id must be one-dimensional, got shape {lid.shape}")
        for key in ("landmark_id", "image_id"):
            a = np.asarray(getattr(self, key))
            if a.shape != (n,) or (n and not np.issubdtype(a.dtype, np.integer)):
                raise SpcwarpError(
                    f"observations: {key} must be ({n},) integers, got shape {a.shape} {a.dtype}"
                )
            object.__setattr__(self, key, a.astype(np.int64, copy=True))
        measured = (
            np.asarray(self.measured, dtype=np.float64).reshape(-1, 2)
            if n == 0
            else np.asarray(self.measured, dtype=np.float64)
        )
        if measured.shape != (n, 2):
            raise SpcwarpError(f"observations: measured must have shape ({n}, 2), got {measured.shape}")
        predicted = (
            np.full((n, 2), np.nan) if self.predicted is None else np.asarray(self.predicted, np.float64)
        )
        if n == 0:
            predicted = predicted.reshape(0, 2)
        if predicted.shape != (n, 2):
            raise SpcwarpError(f"observations: predicted must have shape ({n}, 2), got {predicted.shape}")
        if self.information is None:
            info = np.broadcast_to(np.eye(2), (n, 2, 2)).copy()
        else:
            info = np.asarray(self.information, dtype=np.float64)
            if n == 0:
                info = info.reshape(0, 2, 2)
        if info.shape != (n, 2, 2):
            raise SpcwarpError(f"observations: information must have shape ({n}, 2, 2), got {info.shape}")
        if not np.all(np.isfinite(info)):
            raise SpcwarpError("observations: information must be finite")
        off = np.abs(info[:, 0, 1] - info[:, 1, 0])
        if n and np.any(off > 1e-9 * np.maximum(np.abs(info).reshape(n, -1).max(axis=1), 1e-300)):
            raise SpcwarpError("observations: information matrices must be symmetric")
        object.__setattr__(self, "measured", measured.copy())
        object.__setattr__(self, "predicted", predicted.copy())
        object.__setattr__(self, "information", info.copy())
        object.__setattr__(
            self, "correlation", _column(self.correlation, n, np.float64, "correlation", np.nan)
        )
        object.__setattr__(self, "flags", _column(self.flags, n, np.int64, "flags", 0))
        object.__setattr__(self, "used", _column(self.used, n, bool, "used", True))
        if self.round is not None:
            object.__setattr__(self, "round", _column(self.round, n, np.int64, "round", 0))
        for key in ("measured", "predicted", "correlation"):
            if np.any(np.isinf(getattr(self, key))):
                raise SpcwarpError(f"observations: {key} must not be infinite (NaN marks a missing value)")

    def __len__(self) -> int:
        return int(self.landmark_id.shape[0])

    @classmethod
    def empty(cls) -> ObservationTable:
        """A table with no rows.

        Examples
        --------
        >>> from spcwarp.io.catalog import ObservationTable
        >>> len(ObservationTable.empty())
        0
        """
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)))

    def select(self, mask: np.ndarray) -> ObservationTable:
        """The rows where ``mask`` (an (n,) bool array or index array) holds.

        Examples
        --------
        >>> from spcwarp.io.catalog import ObservationTable
        >>> obs = ObservationTable([1, 2, 3], [5, 5, 6], [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
        >>> obs.select(obs.image_id == 5).landmark_id.tolist()
        [1, 2]
        """
        changes = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            changes[f.name] = None if v is None else v[mask]
        return ObservationTable(**changes)


# ---------------------------------------------------------------------------------------------------
# the catalog


def _is_busy(exc: sqlite3.Error) -> bool:
    text = str(exc).lower()
    return "locked" in text or "busy" in text


class Catalog:
    """An open project catalog (see the module docstring for the file, the schema and the rules).

    Make one with :meth:`create` or :meth:`open`; use it as a context manager (or call
    :meth:`close`). Not shared between threads: open one per thread or process.

    Attributes
    ----------
    path : Path, the catalog file
    timeout_s : float, seconds a writer waits for another writer's transaction (busy timeout)
    """

    def __init__(self, path: Path, connection: sqlite3.Connection, timeout_s: float) -> None:
        self.path = path
        self.timeout_s = timeout_s
        self._db: sqlite3.Connection | None = connection
        self._depth = 0

    # -- opening ------------------------------------------------------------------------------------
    @classmethod
    def create(
        cls, path: str | os.PathLike, settings: Mapping[str, Any], *, timeout_s: float = 5.0
    ) -> Catalog:
        """Create a new catalog file with the project ``settings`` and open it.

        The file is built under a temporary name and renamed into place when complete
        (:func:`spcwarp.core.atomic.atomic_path`); an existing file is never replaced.

        Parameters
        ----------
        path : path of the new file (``WORK/catalog.sqlite``, :func:`catalog_path`)
        settings : dict of str -> JSON-serialisable value
            Project settings (``unit``, ``shape``, ``images_dir``, ``rotation``, ...); paths
            (``os.PathLike``) are stored as strings, numpy values as lists and numbers.
        timeout_s : float, keyword-only; see :meth:`open`

        Returns
        -------
        Catalog

        Raises
        ------
        OutputError
            When ``path`` exists.
        SpcwarpError
            When a setting cannot be stored as JSON (its key named).
        """
        path = Path(path)
        if path.exists() or path.is_symlink():
            raise OutputError(f"{path}: exists; a project catalog is never replaced (open it instead)")
        values = cls._settings_rows(settings)
        with atomic_path(path) as tmp:
            db = sqlite3.connect(os.fspath(tmp), isolation_level=None)
            try:
                db.execute("BEGIN")
                for statement in _SCHEMA.split(";"):  # not executescript, which commits
                    if statement.strip():
                        db.execute(statement)
                db.execute(
                    "INSERT INTO spcwarp_schema (format, version, created, writer) VALUES (?, ?, ?, ?)",
                    (FORMAT_NAME, SCHEMA_VERSION, _now(), "spcwarp.io.catalog"),
                )
                db.executemany("INSERT INTO project (key, value) VALUES (?, ?)", values)
                db.execute("COMMIT")
                db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            finally:
                db.close()
        return cls.open(path, timeout_s=timeout_s)

    @classmethod
    def open(cls, path: str | os.PathLike, *, timeout_s: float = 5.0) -> Catalog:
        """Open an existing catalog for reading and writing.

        Parameters
        ----------
        path : the catalog file
        timeout_s : float, seconds, keyword-only
            How long a write waits for another process's write transaction before it fails with
            "busy" (SQLite's busy timeout).

        Returns
        -------
        Catalog

        Raises
        ------
        InputFileError
            One line naming the file: missing, a folder, not SQLite, not a spcwarp catalog, a damaged
            file, or a schema newer than :data:`SCHEMA_VERSION`.

        Examples
        --------
        >>> import pathlib, tempfile
        >>> from spcwarp.io.catalog import Catalog
        >>> bad = pathlib.Path(tempfile.mkdtemp()) / "catalog.sqlite"
        >>> _ = bad.write_text("not a database")
        >>> Catalog.open(bad)
        Traceback (most recent call last):
        ...
        spcwarp.core.errors.InputFileError: ...catalog.sqlite: not an SQLite database, so not a spcwarp catalog
        """
        path = Path(path)
        shown = os.fspath(path)
        if not path.exists():
            raise InputFileError(shown, "no such catalog file")
        if path.is_dir():
            raise InputFileError(shown, "is a folder, not a catalog file")
        try:
            with open(path, "rb") as fh:
                head = fh.read(len(_SQLITE_MAGIC))
        except OSError as exc:
            raise InputFileError(shown, f"cannot be read ({exc.strerror or exc})") from None
        if head != _SQLITE_MAGIC:
            raise InputFileError(shown, "not an SQLite database, so not a spcwarp catalog")
        timeout_s = float(timeout_s)
        if not (math.isfinite(timeout_s) and timeout_s >= 0):
            raise SpcwarpError(f"timeout_s: must be a number >= 0, got {timeout_s!r}")
        uri = Path(os.path.abspath(path)).as_uri() + "?mode=rw"
        try:
            db = sqlite3.connect(uri, uri=True, isolation_level=None, timeout=timeout_s)
        except sqlite3.Error as exc:
            raise InputFileError(shown, f"cannot be opened as an SQLite database ({exc})") from None
        try:
            db.execute(f"PRAGMA busy_timeout = {int(timeout_s * 1000)}")
            app = db.execute("PRAGMA application_id").fetchone()[0]
            if app != APPLICATION_ID:
                raise InputFileError(shown, "an SQLite database of another program, not a spcwarp catalog")
            try:
                rows = db.execute("SELECT format, version FROM spcwarp_schema").fetchall()
            except sqlite3.OperationalError:
                rows = []
            if len(rows) != 1 or rows[0][0] != FORMAT_NAME or not isinstance(rows[0][1], int):
                raise InputFileError(shown, "has no valid spcwarp_schema table; not a spcwarp catalog")
            version = rows[0][1]
            if version > SCHEMA_VERSION:
                raise InputFileError(
                    shown,
                    f"catalog schema version {version} is newer than this spcwarp reads ({SCHEMA_VERSION}); "
                    "upgrade spcwarp",
                )
            if version < 1:
                raise InputFileError(shown, f"unknown catalog schema version {version}")
            mode = db.execute("PRAGMA journal_mode = WAL").fetchone()[0]
            if str(mode).lower() != "wal":
                raise InputFileError(shown, f"cannot switch the catalog to write-ahead logging (mode {mode})")
            db.execute("PRAGMA synchronous = NORMAL")
            db.execute("PRAGMA foreign_keys = ON")
            db.execute("PRAGMA cache_size = -65536")  # 64 MiB: rounds of a million observations
        except InputFileError:
            db.close()
            raise
        except sqlite3.Error as exc:
            db.close()
            if _is_busy(exc):
                raise SpcwarpError(
                    f"{shown}: the catalog is busy (another process is writing it); try again"
                ) from None
            raise InputFileError(shown, f"damaged or unreadable SQLite database ({exc})") from None
        return cls(path, db, timeout_s)

    def close(self) -> None:
        """Close the connection (idempotent); an open transaction is rolled back."""
        if self._db is not None:
            with contextlib.suppress(sqlite3.Error):
                if self._db.in_transaction:
                    self._db.execute("ROLLBACK")
            self._db.close()
            self._db = None
            self._depth = 0

    def __enter__(self) -> Catalog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._db is None else "open"
        return f"Catalog({os.fspath(self.path)!r}, {state})"

    # -- transactions ---------------------------------------------------------------------------------
    @property
    def db(self) -> sqlite3.Connection:
        """The ``sqlite3`` connection (autocommit mode; use :meth:`transaction` for writes)."""
        if self._db is None:
            raise SpcwarpError(f"{self.path}: the catalog is closed")
        return self._db

    @contextlib.contextmanager
    def _errors(self) -> Iterator[None]:
        try:
            yield
        except sqlite3.IntegrityError as exc:
            raise SpcwarpError(f"{self.path}: {exc}") from None
        except sqlite3.OperationalError as exc:
            if _is_busy(exc):
                raise SpcwarpError(
                    f"{self.path}: the catalog is busy (another process has been writing it for more than "
                    f"{self.timeout_s:g} s); try again when it has finished"
                ) from None
            raise
        except sqlite3.DatabaseError as exc:
            if "malformed" in str(exc) or "not a database" in str(exc):
                raise InputFileError(os.fspath(self.path), f"damaged SQLite database ({exc})") from None
            raise

    @contextlib.contextmanager
    def transaction(self, *, write: bool = True) -> Iterator[Catalog]:
        """One transaction around the block: every change in it is committed together or not at all.

        An exception (``KeyboardInterrupt`` and :class:`~spcwarp.core.errors.Interrupted` included)
        rolls the block back and propagates. Blocks nest: an inner block is a savepoint, rolled back
        alone when it fails. Every writing method of the catalog runs in its own transaction, or in
        the caller's when called inside this block.

        Parameters
        ----------
        write : bool, keyword-only
            True (default): ``BEGIN IMMEDIATE``, taking the write lock at once (waiting up to
            ``timeout_s`` for another writer). False: a read transaction, one consistent snapshot for
            several reads.

        Yields
        ------
        Catalog, this catalog

        Examples
        --------
        >>> import pathlib, tempfile
        >>> from spcwarp.io.catalog import Catalog
        >>> cat = Catalog.create(pathlib.Path(tempfile.mkdtemp()) / "catalog.sqlite", {"unit": "m"})
        >>> try:
        ...     with cat.transaction():
        ...         cat.update_settings({"unit": "km"})
        ...         raise RuntimeError("killed half-way")
        ... except RuntimeError:
        ...     pass
        >>> cat.settings()["unit"]  # rolled back
        'm'
        >>> cat.close()
        """
        db = self.db
        with self._errors():
            if self._depth == 0:
                db.execute("BEGIN IMMEDIATE" if write else "BEGIN DEFERRED")
                savepoint = None
            else:
                savepoint = f"sp{self._depth}"
                db.execute(f"SAVEPOINT {savepoint}")
            self._depth += 1
            try:
                yield self
            except BaseException:
                self._depth -= 1
                with contextlib.suppress(sqlite3.Error):
                    if savepoint is None:
                        db.execute("ROLLBACK")
                    else:
                        db.execute(f"ROLLBACK TO {savepoint}")
                        db.execute(f"RELEASE {savepoint}")
                raise
            self._depth -= 1
            if savepoint is None:
                try:
                    db.execute("COMMIT")
                except BaseException:
                    with contextlib.suppress(sqlite3.Error):
                        db.execute("ROLLBACK")
                    raise
            else:
                db.execute(f"RELEASE {savepoint}")

    def _read(self) -> contextlib.AbstractContextManager:
        return self.transaction(write=False) if self._depth == 0 else contextlib.nullcontext(self)

    # -- project settings ---------------------------------------------------------------------------
    @staticmethod
    def _settings_rows(settings: Mapping[str, Any]) -> list[tuple[str, str]]:
        if not isinstance(settings, Mapping):
            raise SpcwarpError(f"project settings must be a dict, got {type(settings).__name__}")
        rows = []
        for key, value in settings.items():
            _name(key, "project setting name")
            rows.append((key, _strict_json(value, f"project setting {key!r}")))
        return rows

    def settings(self) -> dict[str, Any]:
        """The project settings, key -> value (as stored: JSON types, paths as strings).

        Returns
        -------
        dict
        """
        with self._errors(), self._read():
            rows = self.db.execute("SELECT key, value FROM project ORDER BY key").fetchall()
        return {k: json.loads(v) for k, v in rows}

    def update_settings(self, changes: Mapping[str, Any]) -> None:
        """Set (add or replace) project settings; other keys are kept.

        Parameters
        ----------
        changes : dict of str -> JSON-serialisable value
        """
        rows = self._settings_rows(changes)
        with self.transaction():
            self.db.executemany(
                "INSERT INTO project (key, value) VALUES (?, ?) ON CONFLICT (key) DO UPDATE SET value = excluded.value",
                rows,
            )

    # -- images -------------------------------------------------------------------------------------
    def add_images(self, records: Sequence[ImageRecord]) -> list[int]:
        """Add images (all or none); their ``id`` fields are ignored.

        Parameters
        ----------
        records : sequence of ImageRecord with names new to the catalog

        Returns
        -------
        list of int, the new ids, in the order of ``records``

        Raises
        ------
        SpcwarpError
            When a name is already in the catalog or repeated in ``records``.
        """
        records = list(records)
        for r in records:
            if not isinstance(r, ImageRecord):
                raise SpcwarpError(f"add_images: expected ImageRecord, got {type(r).__name__}")
        names = [r.name for r in records]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise SpcwarpError(f"add_images: image name {dup[0]!r} given more than once")
        rows = [
            (
                r.name,
                r.file,
                r.time_s,
                _camera_json(r.nominal_camera, f"image {r.name}: nominal_camera"),
                _camera_json(r.camera, f"image {r.name}: camera"),
                r.sigma_position_m,
                r.sigma_pointing_rad,
                r.flags,
                r.round_updated,
            )
            for r in records
        ]
        with self.transaction():
            existing = self._ids("images", names)
            if existing:
                raise SpcwarpError(f"{self.path}: image {next(iter(existing))!r} is already in the catalog")
            ids = []
            for row in rows:
                cur = self.db.execute(
                    "INSERT INTO images (name, file, time_s, nominal_camera, camera, sigma_position_m, "
                    "sigma_pointing_rad, flags, round_updated) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    row,
                )
                ids.append(int(cur.lastrowid))
        return ids

    def _ids(self, table: str, names: Sequence[str]) -> dict[str, int]:
        """Ids of the given names in ``table`` (those present)."""
        found: dict[str, int] = {}
        names = list(names)
        for start in range(0, len(names), 500):
            chunk = names[start : start + 500]
            marks = ",".join("?" * len(chunk))
            for name, i in self.db.execute(f"SELECT name, id FROM {table} WHERE name IN ({marks})", chunk):
                found[name] = int(i)
        return found

    def _resolve(self, table: str, keys: Sequence[int | str], what: str) -> list[int]:
        """Catalog ids of ``keys`` (ids or names) of ``table``; unknown ones are an error."""
        keys = list(keys)
        names = [k for k in keys if isinstance(k, str)]
        by_name = self._ids(table, names)
        known = {int(i) for (i,) in self.db.execute(f"SELECT id FROM {table}")}
        out = []
        for k in keys:
            if isinstance(k, str):
                if k not in by_name:
                    raise SpcwarpError(f"{self.path}: no {what} named {k!r} in the catalog")
                out.append(by_name[k])
            elif isinstance(k, (int, np.integer)) and not isinstance(k, bool):
                if int(k) not in known:
                    raise SpcwarpError(f"{self.path}: no {what} with id {int(k)} in the catalog")
                out.append(int(k))
            else:
                raise SpcwarpError(f"{what} key must be an id (int) or a name (str), got {k!r}")
        return out

    def images(self) -> list[ImageRecord]:
        """Every image, in id order.

        Returns
        -------
        list of ImageRecord (``id`` set; cameras rebuilt exactly from their JSON)
        """
        with self._errors(), self._read():
            rows = self.db.execute(
                "SELECT id, name, file, time_s, nominal_camera, camera, sigma_position_m, sigma_pointing_rad, "
                "flags, round_updated FROM images ORDER BY id"
            ).fetchall()
        return [
            ImageRecord(
                name,
                file,
                t,
                Camera.from_dict(json.loads(nominal)),
                sp,
                sa,
                camera=Camera.from_dict(json.loads(current)),
                flags=flags,
                round_updated=ru,
                id=int(i),
            )
            for i, name, file, t, nominal, current, sp, sa, flags, ru in rows
        ]

    def update_cameras(self, cameras: Mapping[int | str, Camera], *, round: int | None = None) -> None:
        """Set the current cameras of some images (all or none); the nominal cameras never change.

        Parameters
        ----------
        cameras : dict of image id (int) or name (str) -> Camera
        round : int, keyword-only, optional
            The round that solved them (stored as ``round_updated``); None leaves that column.

        Raises
        ------
        SpcwarpError
            When an image is not in the catalog.
        """
        items = list(cameras.items())
        jsons = [_camera_json(c, f"camera of image {k!r}") for k, c in items]
        r = None if round is None else _round(round)
        with self.transaction():
            ids = self._resolve("images", [k for k, _ in items], "image")
            if r is None:
                self.db.executemany(
                    "UPDATE images SET camera = ? WHERE id = ?", list(zip(jsons, ids, strict=True))
                )
            else:
                self.db.executemany(
                    "UPDATE images SET camera = ?, round_updated = ? WHERE id = ?",
                    [(j, r, i) for j, i in zip(jsons, ids, strict=True)],
                )

    # -- landmarks ----------------------------------------------------------------------------------
    def add_landmarks(self, records: Sequence[LandmarkRecord]) -> list[int]:
        """Add landmarks (all or none); their ``id`` fields are ignored.

        Parameters
        ----------
        records : sequence of LandmarkRecord with names new to the catalog

        Returns
        -------
        list of int, the new ids, in the order of ``records``
        """
        records = list(records)
        for r in records:
            if not isinstance(r, LandmarkRecord):
                raise SpcwarpError(f"add_landmarks: expected LandmarkRecord, got {type(r).__name__}")
        names = [r.name for r in records]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise SpcwarpError(f"add_landmarks: landmark name {dup[0]!r} given more than once")
        rows = [
            (
                r.name,
                r.map_file,
                *(float(v) for v in r.center),
                r.scale,
                r.half_size,
                *(float(v) for v in r.position),
                None if r.covariance is None else _strict_json(r.covariance.tolist(), f"landmark {r.name}"),
                r.status,
                r.round_created,
                r.round_updated,
                r.flags,
            )
            for r in records
        ]
        with self.transaction():
            existing = self._ids("landmarks", names)
            if existing:
                raise SpcwarpError(
                    f"{self.path}: landmark {next(iter(existing))!r} is already in the catalog"
                )
            ids = []
            for row in rows:
                cur = self.db.execute(
                    "INSERT INTO landmarks (name, map_file, center_x, center_y, center_z, scale_m, half_size, "
                    "position_x, position_y, position_z, covariance, status, round_created, round_updated, flags) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    row,
                )
                ids.append(int(cur.lastrowid))
        return ids

    def landmarks(self, *, status: str | None = None) -> list[LandmarkRecord]:
        """The landmarks, in id order.

        Parameters
        ----------
        status : str, keyword-only, optional; only those with this status (default all)

        Returns
        -------
        list of LandmarkRecord (``id`` set)
        """
        sql = (
            "SELECT id, name, map_file, center_x, center_y, center_z, scale_m, half_size, position_x, "
            "position_y, position_z, covariance, status, round_created, round_updated, flags FROM landmarks"
        )
        args: tuple = ()
        if status is not None:
            sql += " WHERE status = ?"
            args = (status,)
        with self._errors(), self._read():
            rows = self.db.execute(sql + " ORDER BY id", args).fetchall()
        return [
            LandmarkRecord(
                name,
                mf,
                np.array([cx, cy, cz]),
                scale,
                q,
                position=np.array([px, py, pz]),
                covariance=None if cov is None else np.array(json.loads(cov), dtype=np.float64),
                status=st,
                round_created=rc,
                round_updated=ru,
                flags=flags,
                id=int(i),
            )
            for i, name, mf, cx, cy, cz, scale, q, px, py, pz, cov, st, rc, ru, flags in rows
        ]

    def set_landmark_positions(
        self,
        landmarks: Sequence[int | str],
        positions: np.ndarray,
        *,
        covariances: np.ndarray | None = None,
        round: int,
    ) -> None:
        """Set the current positions (and covariances) of some landmarks, all or none.

        Parameters
        ----------
        landmarks : sequence of n landmark ids (int) or names (str)
        positions : (n, 3) float, metres, body frame (stored exactly)
        covariances : (n, 3, 3) float, m^2, optional, keyword-only; None leaves the stored covariances
        round : int, keyword-only; stored as ``round_updated``
        """
        keys = list(landmarks)
        n = len(keys)
        p = (
            np.asarray(positions, dtype=np.float64).reshape(-1, 3)
            if n == 0
            else np.asarray(positions, np.float64)
        )
        if p.shape != (n, 3) or not np.all(np.isfinite(p)):
            raise SpcwarpError(
                f"set_landmark_positions: positions must be finite ({n}, 3), got shape {p.shape}"
            )
        cov_json: list[str] | None = None
        if covariances is not None:
            c = np.asarray(covariances, dtype=np.float64)
            if n == 0:
                c = c.reshape(0, 3, 3)
            if c.shape != (n, 3, 3) or not np.all(np.isfinite(c)):
                raise SpcwarpError(
                    f"set_landmark_positions: covariances must be finite ({n}, 3, 3), got shape {c.shape}"
                )
            cov_json = [_strict_json(ci.tolist(), "covariance") for ci in c]
        r = _round(round)
        with self.transaction():
            ids = self._resolve("landmarks", keys, "landmark")
            if cov_json is None:
                self.db.executemany(
                    "UPDATE landmarks SET position_x = ?, position_y = ?, position_z = ?, round_updated = ? WHERE id = ?",
                    [(*pi, r, i) for pi, i in zip(p.tolist(), ids, strict=True)],
                )
            else:
                self.db.executemany(
                    "UPDATE landmarks SET position_x = ?, position_y = ?, position_z = ?, covariance = ?, "
                    "round_updated = ? WHERE id = ?",
                    [(*pi, cj, r, i) for pi, cj, i in zip(p.tolist(), cov_json, ids, strict=True)],
                )

    def set_landmark_status(self, landmarks: Sequence[int | str], status: str, *, round: int) -> None:
        """Set the status (``"active"``, ``"rejected"``, ...) of some landmarks, all or none.

        Parameters
        ----------
        landmarks : sequence of landmark ids or names
        status : str, non-empty
        round : int, keyword-only; stored as ``round_updated``
        """
        status = _name(status, "landmark status")
        r = _round(round)
        with self.transaction():
            ids = self._resolve("landmarks", list(landmarks), "landmark")
            self.db.executemany(
                "UPDATE landmarks SET status = ?, round_updated = ? WHERE id = ?",
                [(status, r, i) for i in ids],
            )

    # -- observations -------------------------------------------------------------------------------
    def replace_observations(self, round: int, rows: ObservationTable) -> int:
        """Replace every observation of ``round`` by ``rows``, in one transaction.

        Parameters
        ----------
        round : int >= 0
        rows : ObservationTable (at most one row per landmark and image; its ``round`` is ignored)

        Returns
        -------
        int, the number of rows written

        Raises
        ------
        SpcwarpError
            When a landmark or image id is not in the catalog, or a (landmark, image) pair repeats.
        """
        r = _round(round)
        if not isinstance(rows, ObservationTable):
            raise SpcwarpError(
                f"replace_observations: expected an ObservationTable, got {type(rows).__name__}"
            )
        n = len(rows)
        if n:
            if len(np.unique(np.stack([rows.landmark_id, rows.image_id], axis=1), axis=0)) != n:
                raise SpcwarpError(f"replace_observations: a (landmark, image) pair repeats in round {r}")
        rows = rows.select(np.lexsort((rows.image_id, rows.landmark_id)))  # primary-key order: fast inserts
        info = rows.information

        def _opt(a: np.ndarray) -> list:
            return [None if math.isnan(v) else v for v in a.tolist()]

        columns = (
            [r] * n,
            rows.landmark_id.tolist(),
            rows.image_id.tolist(),
            _opt(rows.measured[:, 0]),
            _opt(rows.measured[:, 1]),
            _opt(rows.predicted[:, 0]),
            _opt(rows.predicted[:, 1]),
            info[:, 0, 0].tolist(),
            info[:, 0, 1].tolist(),
            info[:, 1, 1].tolist(),
            _opt(rows.correlation),
            rows.flags.tolist(),
            rows.used.astype(np.int64).tolist(),
        )
        with self.transaction():
            for table, ids, what in (
                ("landmarks", rows.landmark_id, "landmark"),
                ("images", rows.image_id, "image"),
            ):
                known = np.array([i for (i,) in self.db.execute(f"SELECT id FROM {table}")], dtype=np.int64)
                missing = ~np.isin(ids, known)
                if missing.any():
                    raise SpcwarpError(
                        f"{self.path}: observations of round {r} name {what} id {int(ids[missing][0])}, "
                        "which is not in the catalog"
                    )
            self.db.execute("DELETE FROM observations WHERE round = ?", (r,))
            self.db.executemany(
                "INSERT INTO observations (round, landmark_id, image_id, sample, line, predicted_sample, "
                "predicted_line, info_ss, info_sl, info_ll, correlation, flags, used) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                zip(*columns, strict=True),
            )
        return n

    def observations(self, round: int | None = None) -> ObservationTable:
        """Stored observations, ordered by (round, landmark id, image id).

        Parameters
        ----------
        round : int, optional; only this round (default: every round; see :attr:`ObservationTable.round`)

        Returns
        -------
        ObservationTable with ``round`` filled (NULLs read back as NaN)
        """
        sql = (
            "SELECT round, landmark_id, image_id, sample, line, predicted_sample, predicted_line, info_ss, "
            "info_sl, info_ll, correlation, flags, used FROM observations"
        )
        args: tuple = ()
        if round is not None:
            sql += " WHERE round = ?"
            args = (_round(round),)
        with self._errors(), self._read():
            rows = self.db.execute(sql + " ORDER BY round, landmark_id, image_id", args).fetchall()
        if not rows:
            t = ObservationTable.empty()
            return dataclasses.replace(t, round=np.zeros(0, np.int64))
        ints = np.array([(a, b, c, f, u) for a, b, c, *_, f, u in rows], dtype=np.int64)
        reals = np.array([row[3:11] for row in rows], dtype=np.float64)  # None -> NaN
        info = np.empty((len(rows), 2, 2))
        info[:, 0, 0] = reals[:, 4]
        info[:, 0, 1] = info[:, 1, 0] = reals[:, 5]
        info[:, 1, 1] = reals[:, 6]
        return ObservationTable(
            ints[:, 1],
            ints[:, 2],
            reals[:, 0:2],
            predicted=reals[:, 2:4],
            information=info,
            correlation=reals[:, 7],
            flags=ints[:, 3],
            used=ints[:, 4].astype(bool),
            round=ints[:, 0],
        )

    def observation_rounds(self) -> list[int]:
        """The rounds that hold observations, ascending."""
        with self._errors(), self._read():
            return [
                int(r) for (r,) in self.db.execute("SELECT DISTINCT round FROM observations ORDER BY round")
            ]

    # -- task results -------------------------------------------------------------------------------
    def _has_tasks(self) -> bool:
        row = self.db.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table' AND name = 'task_results'"
        ).fetchone()
        return row is not None

    def put_task_result(
        self,
        round: int,
        task: int,
        key: str,
        arrays: Mapping[str, np.ndarray],
        *,
        landmarks: Sequence[str] = (),
    ) -> None:
        """Store (or replace) the result of task ``task`` of ``round``, in one transaction.

        Parameters
        ----------
        round : int >= 0
        task : int >= 0, the task's number in the round
        key : str, the task key (a repeated task with the same key writes the same result)
        arrays : dict of str -> numpy array (no object arrays)
        landmarks : sequence of str, keyword-only; the landmark names of the task
        """
        import io

        r = _round(round)
        t = _round(task, "task")
        key = _name(key, "task key")
        buf = io.BytesIO()
        try:
            np.savez(buf, **{str(k): np.asarray(v) for k, v in arrays.items()})
        except (TypeError, ValueError) as exc:
            raise SpcwarpError(f"task {t} of round {r}: result cannot be stored ({exc})") from None
        names = json.dumps([str(n) for n in landmarks])
        with self.transaction():
            self.db.execute(_TASKS_SCHEMA)
            self.db.execute(
                "INSERT INTO task_results (round, task, key, landmarks, payload, written) "
                "VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT (round, task) DO UPDATE SET key = excluded.key, "
                "landmarks = excluded.landmarks, payload = excluded.payload, written = excluded.written",
                (r, t, key, names, sqlite3.Binary(buf.getvalue()), _now()),
            )

    def task_result(self, round: int, task: int) -> tuple[str, dict[str, np.ndarray]] | None:
        """``(key, arrays)`` of a stored task result, or None when there is none.

        Parameters
        ----------
        round, task : int >= 0

        Returns
        -------
        tuple of (str, dict of str -> numpy array), or None
        """
        import io

        r = _round(round)
        t = _round(task, "task")
        with self._errors(), self._read():
            if not self._has_tasks():
                return None
            row = self.db.execute(
                "SELECT key, payload FROM task_results WHERE round = ? AND task = ?", (r, t)
            ).fetchone()
        if row is None:
            return None
        try:
            with np.load(io.BytesIO(row[1]), allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception as exc:  # a damaged payload: treated as missing (the task runs again)
            raise InputFileError(
                os.fspath(self.path), f"task {t} of round {r}: damaged result ({exc})"
            ) from None
        return str(row[0]), arrays

    def task_results(self, round: int) -> list[tuple[int, str]]:
        """``(task, key)`` of every stored task result of ``round``, by task."""
        with self._errors(), self._read():
            if not self._has_tasks():
                return []
            rows = self.db.execute(
                "SELECT task, key FROM task_results WHERE round = ? ORDER BY task", (_round(round),)
            ).fetchall()
        return [(int(t), str(k)) for t, k in rows]

    def clear_task_results(self, round: int | None = None) -> int:
        """Delete the stored task results of ``round`` (default: all); returns how many were deleted."""
        with self.transaction():
            if not self._has_tasks():
                return 0
            if round is None:
                cur = self.db.execute("DELETE FROM task_results")
            else:
                cur = self.db.execute("DELETE FROM task_results WHERE round = ?", (_round(round),))
        return int(cur.rowcount)

    # -- steps and rounds ---------------------------------------------------------------------------
    def begin_step(self, name: str, round: int) -> bool:
        """Mark step ``name`` of ``round`` as running, unless it is done already.

        Parameters
        ----------
        name : str, the step (``"correlate"``, ``"solve-cameras"``, ...)
        round : int >= 0

        Returns
        -------
        bool
            False when the step is done (skip it); True when it must run: it was never begun, or a
            previous run left it ``running`` (killed or failed; ``attempts`` is incremented).
        """
        name = _name(name, "step name")
        r = _round(round)
        with self.transaction():
            row = self.db.execute(
                "SELECT status FROM steps WHERE round = ? AND name = ?", (r, name)
            ).fetchone()
            if row is not None and row[0] == "done":
                return False
            if row is None:
                self.db.execute(
                    "INSERT INTO steps (round, name, status, started, attempts) VALUES (?, ?, 'running', ?, 1)",
                    (r, name, _now()),
                )
            else:
                self.db.execute(
                    "UPDATE steps SET status = 'running', started = ?, attempts = attempts + 1 "
                    "WHERE round = ? AND name = ?",
                    (_now(), r, name),
                )
        return True

    def finish_step(self, name: str, round: int, summary: Mapping[str, Any] | None = None) -> None:
        """Mark step ``name`` of ``round`` as done, with an optional JSON summary.

        Call it inside the same :meth:`transaction` as the step's last catalog write (see "Making steps
        idempotent" in the module docstring).

        Raises
        ------
        SpcwarpError
            When the step was not begun (:meth:`begin_step`) or is done already.
        """
        name = _name(name, "step name")
        r = _round(round)
        text = _summary_json(summary, f"summary of step {name!r}")
        with self.transaction():
            row = self.db.execute(
                "SELECT status FROM steps WHERE round = ? AND name = ?", (r, name)
            ).fetchone()
            if row is None:
                raise SpcwarpError(f"step {name!r} of round {r} was not begun (call begin_step first)")
            if row[0] == "done":
                raise SpcwarpError(f"step {name!r} of round {r} is done already")
            self.db.execute(
                "UPDATE steps SET status = 'done', finished = ?, summary = ? WHERE round = ? AND name = ?",
                (_now(), text, r, name),
            )

    def step_status(self, name: str, round: int) -> str | None:
        """``"running"``, ``"done"`` or None (never begun) for step ``name`` of ``round``."""
        with self._errors(), self._read():
            row = self.db.execute(
                "SELECT status FROM steps WHERE round = ? AND name = ?", (_round(round), name)
            ).fetchone()
        return None if row is None else str(row[0])

    def record_round(
        self, round: int, summary: Mapping[str, Any] | None = None, *, status: str = "done"
    ) -> None:
        """Record a round of the solve: its status and JSON summary (RMS residuals, counts, ...).

        The first call sets ``started``; ``status="done"`` sets ``finished``; a later call replaces the
        summary and status (call it with ``status="running"`` when a round starts, ``"done"`` when it
        ends).

        Parameters
        ----------
        round : int >= 0
        summary : dict, optional (non-finite numbers become null, see the module docstring)
        status : ``"running"`` or ``"done"``, keyword-only
        """
        r = _round(round)
        if status not in STEP_STATUSES:
            raise SpcwarpError(f"round status must be one of {list(STEP_STATUSES)}, got {status!r}")
        text = _summary_json(summary, f"summary of round {r}")
        now = _now()
        finished = now if status == "done" else None
        with self.transaction():
            self.db.execute(
                "INSERT INTO rounds (round, status, started, finished, summary) VALUES (?, ?, ?, ?, ?) "
                "ON CONFLICT (round) DO UPDATE SET status = excluded.status, finished = excluded.finished, "
                "summary = excluded.summary",
                (r, status, now, finished, text),
            )

    def history(self) -> list[dict[str, Any]]:
        """The rounds and their steps, ascending by round.

        Returns
        -------
        list of dict, one per round that was recorded or has steps: ``round``, ``status`` (None when
        only steps exist), ``started``, ``finished``, ``summary`` (dict), ``steps``: a list of dicts
        ``name``, ``status``, ``started``, ``finished``, ``attempts``, ``summary`` in start order
        """
        with self._errors(), self._read():
            rounds = self.db.execute(
                "SELECT round, status, started, finished, summary FROM rounds"
            ).fetchall()
            steps = self.db.execute(
                "SELECT round, name, status, started, finished, attempts, summary FROM steps ORDER BY round, started, name"
            ).fetchall()
        out: dict[int, dict[str, Any]] = {}
        for r, st, started, finished, summary in rounds:
            out[r] = {
                "round": r,
                "status": st,
                "started": started,
                "finished": finished,
                "summary": json.loads(summary),
                "steps": [],
            }
        for r, name, st, started, finished, attempts, summary in steps:
            entry = out.setdefault(
                r, {"round": r, "status": None, "started": None, "finished": None, "summary": {}, "steps": []}
            )
            entry["steps"].append(
                {
                    "name": name,
                    "status": st,
                    "started": started,
                    "finished": finished,
                    "attempts": attempts,
                    "summary": json.loads(summary),
                }
            )
        return [out[r] for r in sorted(out)]

    def status(self) -> dict[str, Any]:
        """A summary of the catalog for ``project status`` (one consistent snapshot).

        Returns
        -------
        dict with ``path``, ``schema_version``, ``images``, ``landmarks``, ``landmarks_by_status``
        (dict), ``observations`` (all rounds), ``observation_rounds`` (list), ``last_round`` (the
        highest round recorded ``done``, or None), ``last_summary`` (its summary dict, or None),
        ``running_rounds`` (list of rounds recorded ``running``) and ``running_steps`` (list of
        ``[round, name]`` left running: interrupted, redone by the next run)
        """
        with self._errors(), self._read():
            db = self.db
            version = db.execute("SELECT version FROM spcwarp_schema").fetchone()[0]
            n_images = db.execute("SELECT COUNT(*) FROM images").fetchone()[0]
            n_landmarks = db.execute("SELECT COUNT(*) FROM landmarks").fetchone()[0]
            by_status = dict(
                db.execute("SELECT status, COUNT(*) FROM landmarks GROUP BY status ORDER BY status")
            )
            n_obs = db.execute("SELECT COUNT(*) FROM observations").fetchone()[0]
            obs_rounds = [
                int(r) for (r,) in db.execute("SELECT DISTINCT round FROM observations ORDER BY round")
            ]
            last = db.execute(
                "SELECT round, summary FROM rounds WHERE status = 'done' ORDER BY round DESC LIMIT 1"
            ).fetchone()
            running_rounds = [
                int(r)
                for (r,) in db.execute("SELECT round FROM rounds WHERE status = 'running' ORDER BY round")
            ]
            running = [
                [int(r), n]
                for r, n in db.execute(
                    "SELECT round, name FROM steps WHERE status = 'running' ORDER BY round, name"
                )
            ]
        return {
            "path": os.fspath(self.path),
            "schema_version": int(version),
            "images": int(n_images),
            "landmarks": int(n_landmarks),
            "landmarks_by_status": {str(k): int(v) for k, v in by_status.items()},
            "observations": int(n_obs),
            "observation_rounds": obs_rounds,
            "last_round": None if last is None else int(last[0]),
            "last_summary": None if last is None else json.loads(last[1]),
            "running_rounds": running_rounds,
            "running_steps": running,
        }


def pack_lmaps(lmaps: Sequence[Any], prefix: str = "m") -> dict[str, np.ndarray]:
    """Named arrays holding L-maps exactly (for :meth:`Catalog.put_task_result`); see :func:`unpack_lmaps`.

    Parameters
    ----------
    lmaps : sequence of LMap
    prefix : str, the array-name prefix

    Returns
    -------
    dict of str -> numpy array (``{prefix}.count``, and per map ``{prefix}{i}.header`` (JSON of
    :func:`spcwarp.io.lmapfile.lmap_header`), ``.heights``, ``.albedo``, ``.valid``, ``.sigma_h``,
    ``.center``, ``.axes`` and ``.slopes`` where the map has them)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.io.catalog import pack_lmaps, unpack_lmaps
    >>> m = LMap(center=[0.0, 0.0, 0.1], axes=np.eye(3), scale=0.5, half_size=2, name="AA0001")
    >>> [back] = unpack_lmaps(pack_lmaps([m]))
    >>> back.name, np.array_equal(back.heights, m.heights), back.scale
    ('AA0001', True, 0.5)
    """
    from spcwarp.io.lmapfile import lmap_header

    out: dict[str, np.ndarray] = {f"{prefix}.count": np.array(len(lmaps), np.int64)}
    for i, lm in enumerate(lmaps):
        p = f"{prefix}{i}."
        out[p + "header"] = np.array(jsonsafe.dumps(lmap_header(lm)))
        out[p + "center"] = np.asarray(lm.center, np.float64)
        out[p + "axes"] = np.asarray(lm.axes, np.float64)
        for name in ("heights", "albedo", "valid", "sigma_h"):
            out[p + name] = getattr(lm, name)
        if lm.slopes is not None:
            out[p + "slopes"] = lm.slopes
    return out


def unpack_lmaps(arrays: Mapping[str, np.ndarray], prefix: str = "m") -> list[Any]:
    """The L-maps of :func:`pack_lmaps` (centre and axes bit for bit, not through JSON)."""
    from spcwarp.core.lmaptype import LMap

    n = int(arrays[f"{prefix}.count"])
    out = []
    for i in range(n):
        p = f"{prefix}{i}."
        header = json.loads(str(arrays[p + "header"]))
        out.append(
            LMap(
                center=arrays[p + "center"],
                axes=arrays[p + "axes"],
                scale=float(header["scale_m"]),
                half_size=int(header["half_size"]),
                heights=arrays[p + "heights"],
                albedo=arrays[p + "albedo"],
                valid=arrays[p + "valid"],
                sigma_h=arrays[p + "sigma_h"],
                slopes=arrays.get(p + "slopes"),
                name=str(header.get("name", "")),
                metadata=dict(header.get("metadata", {})),
            )
        )
    return out
