"""Campaigns and SPICE kernels on disk: a campaign folder from a meta-kernel and images, and the kernels
of a campaign (docs/spice-fits.md).

``spcwarp campaign from-spice`` calls :func:`campaign_from_spice` and ``spcwarp campaign to-spice``
calls :func:`campaign_to_spice`. SPICE and FITS themselves are :mod:`spcwarp.io.spice` and
:mod:`spcwarp.io.fits`; the outputs follow the rules of docs/cli.md (checked before any work, written
under a temporary name, renamed when complete).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from spcwarp.core.atomic import check_output, output_directory
from spcwarp.core.errors import InputFileError, OutputError, SpcwarpError
from spcwarp.core.spin import Spin
from spcwarp.io.images import (
    CAMPAIGN_FORMAT,
    CAMPAIGN_MANIFEST_NAME,
    SIDECAR_FORMAT,
    ImageMeta,
    is_plain_name,
    read_campaign_manifest,
    read_campaign_rotation,
    read_meta,
    read_true_geometry,
    rewrite_sidecar,
    sidecar_files,
    sidecar_path,
    write_image,
)
from spcwarp.io.jsonfile import read_json_object, write_json
from spcwarp.io.spice import (
    DEFAULT_EPOCH_UTC,
    KERNELS_FORMAT,
    KERNELS_MARKER,
    SpiceNames,
    read_spice_geometry,
    utc_to_et,
    write_campaign_kernels,
)

__all__ = ["SpiceCampaignSettings", "campaign_from_spice", "campaign_to_spice"]

_FITS_SUFFIXES = (".fits", ".fit", ".fts")


@dataclasses.dataclass(frozen=True)
class SpiceCampaignSettings:
    """How ``spcwarp campaign from-spice`` reads the geometry of each image from SPICE.

    Attributes
    ----------
    instrument : str
        NAIF name or code of the camera (its IK gives focal length, pixel size and image size).
    body : str
        NAIF name or code of the target body.
    body_frame : str or None; default None
        The body-fixed frame (None: the body's own frame, ``cidfrm``).
    observer : str or None; default None
        The spacecraft (None: the instrument code // 1000).
    abcorr : str; default ``"NONE"``
        SPICE aberration correction (``NONE``, ``LT``, ``LT+S``, ...).
    epoch_utc : str; default :data:`spcwarp.io.spice.DEFAULT_EPOCH_UTC`
        UTC of time 0 of images whose time is a sidecar's ``time_s`` (seconds from this epoch).
    pixel_size_unit : str; default ``"um"``
        Unit of the IK's ``PIXEL_SIZE`` (``"um"`` or ``"mm"``).
    """

    instrument: str
    body: str
    body_frame: str | None = None
    observer: str | None = None
    abcorr: str = "NONE"
    epoch_utc: str = DEFAULT_EPOCH_UTC
    pixel_size_unit: str = "um"

    def __post_init__(self) -> None:
        for name in ("instrument", "body"):
            if not str(getattr(self, name)).strip():
                raise SpcwarpError(f"--{name}: must not be empty")
        if self.pixel_size_unit not in ("um", "mm"):
            raise SpcwarpError(f"--pixel-size-unit: 'um' or 'mm', got {self.pixel_size_unit!r}")

    def to_dict(self) -> dict:
        """JSON-ready dict of every field."""
        return dataclasses.asdict(self)


@dataclasses.dataclass
class _Input:
    name: str
    source: Path  # a sidecar, or a FITS file without one
    time: str | float  # UTC string or ET
    meta: ImageMeta | None
    files: tuple[str, ...]
    shape: tuple[int, int]  # (height, width)
    fits: Any = None  # (pixels, FitsHeader) of a FITS image without a sidecar


def _is_sidecar(path: Path) -> bool:
    side = read_json_object(path)
    return isinstance(side, dict) and side.get("format") == SIDECAR_FORMAT


def _fits_date(path: Path) -> str | None:
    from spcwarp.io.fits import read_fits

    return read_fits(path)[1].date_obs


def _gather(images: Path, epoch_et: float) -> list[_Input]:
    from spcwarp.core.atomic import is_temporary
    from spcwarp.io.fits import read_fits

    found: list[_Input] = []
    claimed: set[str] = set()
    for sp in sorted(images.glob("*.json")):
        if is_temporary(sp.name) or not sp.is_file() or not _is_sidecar(sp):
            continue
        meta = read_meta(sp)
        files = tuple(sidecar_files(sp))
        for f in files:
            if not (images / f).is_file():
                raise InputFileError(str(images / f), f"missing (named by {sp.name})")
        image = images / files[0]
        date = _fits_date(image) if image.suffix.lower() in _FITS_SUFFIXES else None
        time: str | float = date if date is not None else epoch_et + meta.time_s
        shape = (meta.camera.height, meta.camera.width)
        found.append(_Input(meta.name, sp, time, meta, files, shape))
        claimed.update(files)
    for p in sorted(images.iterdir()):
        if p.suffix.lower() not in _FITS_SUFFIXES or p.name in claimed or is_temporary(p.name):
            continue
        if sidecar_path(p).is_file():
            continue
        pixels, header = read_fits(p)
        if header.date_obs is None:
            raise InputFileError(
                str(p), "no DATE-OBS in its header and no sidecar: the image time is unknown"
            )
        found.append(_Input(p.stem, p, header.date_obs, None, (), pixels.shape, (pixels, header)))
    if not found:
        raise InputFileError(str(images), "no images (spcwarp sidecars or FITS files with DATE-OBS) found")
    names = [f.name for f in found]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputFileError(str(images), f"image name(s) {dup} appear twice")
    return found


def _link_or_copy(src: Path, dst: Path) -> None:
    if not src.is_symlink():
        try:
            os.link(src, dst)
            return
        except OSError:
            pass
    shutil.copy2(src, dst)


def _stored(pixels: np.ndarray) -> np.ndarray:
    """A FITS image in a dtype a TIFF stores losslessly."""
    if pixels.dtype in (np.uint8, np.uint16, np.float32, np.float64):
        return pixels
    if pixels.dtype in (np.int8, np.int16):
        return pixels.astype(np.float32)
    return pixels.astype(np.float64)


def campaign_from_spice(
    metakernel: str | os.PathLike,
    images: str | os.PathLike,
    out: str | os.PathLike,
    settings: SpiceCampaignSettings,
    *,
    overwrite: bool = False,
) -> Path:
    """A campaign folder whose sidecars carry the SPICE geometry of each image.

    The images are the spcwarp images of ``images`` (``NAME.EXT`` with a ``NAME.json`` sidecar; their
    files are hard-linked or copied unchanged) and the FITS files without a sidecar (their pixels are
    written as ``NAME.tif`` in their own dtype, upright, :func:`spcwarp.io.fits.read_fits`). The time
    of an image is its FITS ``DATE-OBS`` (UTC) when it has one, else ``epoch_utc + time_s`` of its
    sidecar. Each sidecar gets the camera (position, axes and intrinsics from the IK) and Sun
    direction of :func:`spcwarp.io.spice.read_spice_geometry`, ``time_s`` = ET - ET(epoch) for FITS
    images, and ``extra["spice"]`` = ``{"utc", "et"}``; a nominal campaign's true geometry
    (``meta.truth``) is carried over. ``manifest.json`` records the settings and the meta-kernel.

    Parameters
    ----------
    metakernel : a SPICE meta-kernel
    images : folder of images
    out : the new campaign folder (docs/cli.md rules)
    settings : SpiceCampaignSettings
    overwrite : bool, keyword-only; replace an earlier campaign ``out`` (``out`` may not be ``images``
        or lie inside it)

    Returns
    -------
    Path of the finished folder.

    Raises
    ------
    InputFileError
        For a missing meta-kernel, kernel or image, or an image without a time.
    SpcwarpError
        For unknown names, missing IK keywords or SPICE coverage (one line), images of sizes the IK
        does not give.
    OutputError
        For an output path the rules refuse.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.images import ImageMeta, read_campaign, write_image
    >>> from spcwarp.io.jsonfile import read_json_object, write_json
    >>> from spcwarp.project.spicecampaign import (SpiceCampaignSettings, campaign_from_spice,
    ...                                           campaign_to_spice)
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> for k in range(2):
    ...     cam = Camera.look_at([4000.0, 500.0 * k, 0.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                          pixel_pitch=1e-5, width=8, height=6)
    ...     meta = ImageMeta(name=f"Camera_{k:04d}", time_s=60.0 * k, camera=cam, sun_direction=[0, 0.6, 0.8])
    ...     _ = write_image(folder / "renders" / f"{meta.name}.png", np.zeros((6, 8), np.uint16), meta)
    >>> write_json(folder / "renders" / "manifest.json", {"format": "spcwarp-campaign",
    ...            "images": ["Camera_0000.png", "Camera_0001.png"]})
    >>> kernels = campaign_to_spice(folder / "renders", folder / "kernels")
    >>> out = campaign_from_spice(kernels / "campaign.tm", folder / "renders", folder / "spice",
    ...     SpiceCampaignSettings(instrument="SPCWARP_CAMERA", body="SPCWARP_BODY"))
    >>> [(m.name, (np.round(m.camera.position, 6) + 0.0).tolist()) for _, m in read_campaign(out)]
    [('Camera_0000', [4000.0, 0.0, 0.0]), ('Camera_0001', [4000.0, 500.0, 0.0])]
    """
    if not isinstance(settings, SpiceCampaignSettings):
        raise SpcwarpError("settings must be a spcwarp.project.spicecampaign.SpiceCampaignSettings")
    mk = Path(metakernel)
    if not mk.is_file():
        raise InputFileError(str(mk), "no such file (a SPICE meta-kernel)")
    src = Path(images)
    if not src.is_dir():
        raise InputFileError(str(src), "not a folder of images")
    text = os.fspath(out) if out is not None else ""
    if str(text).strip():
        real_out, real_src = Path(os.path.realpath(os.path.abspath(text))), Path(os.path.realpath(src))
        if real_out == real_src or real_src in real_out.parents:
            raise OutputError(
                f"{text}: is the images folder {src} or inside it; choose a folder outside it (--out)"
            )
    check = dict(overwrite=overwrite, directory=True, marker=CAMPAIGN_MANIFEST_NAME, kind=CAMPAIGN_FORMAT)
    target = check_output(out, inputs=[src, mk], **check)
    # -- every input read and every value computed before the output folder is made -----------------
    (epoch_et,) = utc_to_et([settings.epoch_utc])
    inputs = _gather(src, epoch_et)
    sizes = {(i.shape[1], i.shape[0]) for i in inputs}
    if len(sizes) > 1:
        raise SpcwarpError(f"{src}: images of several sizes {sorted(sizes)}; one instrument, one size")
    views = read_spice_geometry(
        mk,
        [i.time for i in inputs],
        instrument=settings.instrument,
        body=settings.body,
        body_frame=settings.body_frame,
        observer=settings.observer,
        abcorr=settings.abcorr,
        size=next(iter(sizes)),
        pixel_size_unit=settings.pixel_size_unit,
    )
    plans = []
    for item, view in zip(inputs, views, strict=True):
        spice = {"utc": view.utc, "et": view.et}
        if item.meta is not None:
            meta = dataclasses.replace(
                item.meta,
                camera=view.camera,
                sun_direction=view.sun_direction,
                sun_distance_au=view.sun_distance_au,
                extra={**item.meta.extra, "spice": spice},
            )
            truth = read_true_geometry(item.source)
        else:
            pixels, header = item.fits
            fields: dict[str, Any] = {}
            if header.exposure_s is not None:
                fields["exposure_s"] = header.exposure_s
            fits_info = {k: v for k, v in (("instrument", header.instrument), ("target", header.target)) if v}
            meta = ImageMeta(
                name=item.name,
                time_s=view.et - epoch_et,
                camera=view.camera,
                sun_direction=view.sun_direction,
                sun_distance_au=view.sun_distance_au,
                extra={"spice": spice, "fits": {"file": item.source.name, **fits_info}},
                **fields,
            )
            truth = None
        plans.append((item, meta, truth))
    names = [f"{p[0].name}.tif" if p[0].meta is None else p[0].files[0] for p in plans]
    expect = []
    for (item, _, _), image in zip(plans, names, strict=True):
        expect += [*(item.files or (image,)), f"{item.name}.json"]
    manifest = {
        "format": CAMPAIGN_FORMAT,
        "version": 1,
        "images": names,
        "source": str(src.resolve()),
        "spice": {"metakernel": str(mk.resolve()), **settings.to_dict()},
    }
    with output_directory(
        out, kind=CAMPAIGN_FORMAT, marker=CAMPAIGN_MANIFEST_NAME, inputs=[src, mk],
        overwrite=overwrite, expect=expect,
    ) as tmp:  # fmt: skip
        for item, meta, truth in plans:
            if item.meta is not None:
                for name in item.files:
                    _link_or_copy(src / name, tmp / name)
                rewrite_sidecar(item.source, tmp / item.source.name, meta, true_geometry=truth)  # last
            else:
                write_image(tmp / f"{item.name}.tif", _stored(item.fits[0]), meta)
        write_json(tmp / CAMPAIGN_MANIFEST_NAME, manifest, indent=1)
    return target


def _campaign_spin(campaign: Path, manifest: dict, warn: Callable[[str], None] | None) -> Spin | None:
    spin = read_campaign_rotation(campaign)
    if spin is not None:
        return spin
    scene = manifest.get("scene")
    if isinstance(scene, str) and scene and Path(scene).is_file():
        from spcwarp.io.usd import read_scene

        return read_scene(scene).spin
    if warn is not None:
        warn(f"{campaign}: no rotation recorded and no scene found; the body is written as not rotating")
    return None


def campaign_to_spice(
    campaign: str | os.PathLike,
    out: str | os.PathLike,
    *,
    epoch_utc: str = DEFAULT_EPOCH_UTC,
    names: SpiceNames | None = None,
    shape: Any = None,
    overwrite: bool = False,
    warn: Callable[[str], None] | None = None,
) -> Path:
    """Write the SPICE kernels of a campaign (:func:`spcwarp.io.spice.write_campaign_kernels`).

    The geometry is what the sidecars hold (a nominal campaign: its nominal geometry); the body's
    rotation is the manifest's nominal rotation, else the spin of the scene the manifest names, else
    none (a static body: the body frame is J2000). Image ``time_s`` is seconds from ``epoch_utc``.

    Parameters
    ----------
    campaign : a campaign folder (``spcwarp render --out`` or ``spcwarp campaign perturb --out``)
    out : the new kernel folder (docs/cli.md rules; marker :data:`spcwarp.io.spice.KERNELS_MARKER`)
    epoch_utc : str, keyword-only
    names : SpiceNames, keyword-only (default names and codes)
    shape : ShapeModel, TriangleMesh or (vertices m, plates), optional, keyword-only; written as a DSK
    overwrite : bool, keyword-only
    warn : callable, optional, keyword-only; receives one line when no rotation is known

    Returns
    -------
    Path of the finished folder (its meta-kernel is ``campaign.tm``).

    Raises
    ------
    InputFileError
        For a missing or broken campaign.
    OutputError
        For an output path the rules refuse.

    Examples
    --------
    See :func:`campaign_from_spice`.
    """
    src = Path(campaign)
    manifest = read_campaign_manifest(src)
    check = dict(overwrite=overwrite, directory=True, marker=KERNELS_MARKER, kind=KERNELS_FORMAT)
    target = check_output(out, inputs=[src], **check)
    mpath = src / CAMPAIGN_MANIFEST_NAME
    images = manifest.get("images")
    if not isinstance(images, list) or not images or not all(is_plain_name(n) for n in images):
        raise InputFileError(str(mpath), "field 'images' must be a non-empty list of plain file names")
    metas = []
    for image in images:
        sc = sidecar_path(src / image)
        if not sc.is_file():
            raise InputFileError(str(sc), f"missing: {mpath} lists {image}, the campaign is incomplete")
        metas.append(read_meta(sc))
    spin = _campaign_spin(src, manifest, warn)
    (epoch_et,) = utc_to_et([epoch_utc])  # checks the epoch before the folder is made
    files = [
        "naif0012.tls", "campaign.tf", "camera.ti", "body.tpc", "spacecraft.tsc", "campaign.bsp",
        "campaign.bc", "campaign.tm",
    ] + (["body.bds"] if shape is not None else [])  # fmt: skip
    with output_directory(
        out, kind=KERNELS_FORMAT, marker=KERNELS_MARKER, inputs=[src], overwrite=overwrite, expect=files
    ) as tmp:
        write_campaign_kernels(
            tmp,
            [m.camera for m in metas],
            [m.time_s for m in metas],
            [m.sun_direction for m in metas],
            spin,
            epoch_utc=epoch_utc,
            sun_distances_au=[m.sun_distance_au for m in metas],
            names=names,
            image_names=[m.name for m in metas],
            shape=shape,
            path_value=target,
        )
    return target
