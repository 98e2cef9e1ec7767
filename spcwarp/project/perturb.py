"""Nominal campaigns on disk: a rendered campaign copied with seeded errors in its geometry.

``spcwarp campaign perturb`` calls :func:`perturb_campaign`. The errors themselves are the pure
functions of :mod:`spcwarp.geometry.perturb`; the files are read and written through
:mod:`spcwarp.io` (layouts in docs/formats.md, output rules in docs/cli.md).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import shutil
from collections.abc import Callable
from pathlib import Path

from spcwarp.core.atomic import check_output, output_directory
from spcwarp.core.errors import InputFileError, OutputError, SpcwarpError
from spcwarp.core.spin import Spin
from spcwarp.geometry.perturb import (
    PerturbSettings,
    centre_range,
    draw_image_errors,
    error_range,
    nominal_spin,
    nominal_view,
)
from spcwarp.io.images import (
    CAMPAIGN_FORMAT,
    CAMPAIGN_MANIFEST_NAME,
    ImageMeta,
    is_plain_name,
    read_campaign_manifest,
    read_meta,
    read_true_geometry,
    read_truth,
    rewrite_sidecar,
    sidecar_files,
    sidecar_path,
)
from spcwarp.io.jsonfile import write_json

__all__ = ["perturb_campaign"]


@dataclasses.dataclass(frozen=True)
class _Plan:
    sidecar: Path
    files: tuple[str, ...]
    meta: ImageMeta
    truth: dict


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _link_or_copy(src: Path, dst: Path) -> None:
    """Hard-link a regular file (the source is never modified: spcwarp replaces files by rename), or
    copy it (a link's target, or where the file system has no hard links)."""
    if not src.is_symlink():
        try:
            os.link(src, dst)
            return
        except OSError:
            pass
    shutil.copy2(src, dst)


def _scene_spin(
    manifest: dict, renders: Path, settings: PerturbSettings, warn: Callable[[str], None] | None
) -> tuple[Spin | None, Path | None]:
    """The true spin of the campaign's scene (None: terrain, or the scene is gone and no pole error)."""
    from spcwarp.io.usd import read_scene

    mpath = renders / CAMPAIGN_MANIFEST_NAME
    name = manifest.get("scene")
    scene = Path(name) if isinstance(name, str) and name else None
    if scene is None or not scene.is_file():
        what = f"the scene {scene}" if scene is not None else "the scene (field 'scene' missing)"
        if settings.pole_deg > 0:
            raise InputFileError(
                str(mpath), f"{what} is not found; --pole-deg needs the spin of the scene it names"
            )
        if warn is not None:
            warn(
                f"{what} named by {mpath} is not found: no rotation is recorded and the position and "
                "pointing errors are applied in the body frame"
            )
        return None, None
    sha = manifest.get("scene_sha256")
    if isinstance(sha, str) and sha and _sha256(scene) != sha:
        raise InputFileError(
            str(scene),
            f"changed since {renders} was rendered (SHA-256 differs from {mpath}); render the campaign again",
        )
    sc = read_scene(scene)
    terrain = sc.spin is None or str(sc.metadata.get("kind", "")) == "terrain"
    if terrain:
        if settings.pole_deg > 0:
            raise SpcwarpError(
                f"--pole-deg: {scene} is a terrain patch without a spin; a pole error needs a closed body "
                "(give --pole-deg 0)"
            )
        return None, scene
    return sc.spin, scene


def _plan_images(
    renders: Path,
    manifest: dict,
    settings: PerturbSettings,
    spin: Spin | None,
    nominal: Spin | None,
    warn: Callable[[str], None] | None,
) -> list[_Plan]:
    mpath = renders / CAMPAIGN_MANIFEST_NAME
    images = manifest.get("images")
    if not isinstance(images, list) or not images or not all(is_plain_name(n) for n in images):
        raise InputFileError(str(mpath), "field 'images' must be a non-empty list of plain file names")
    plans: list[_Plan] = []
    names: set[str] = set()
    no_range = 0
    for image in images:
        sidecar = sidecar_path(renders / image)
        if not sidecar.is_file():
            raise InputFileError(str(sidecar), f"missing: {mpath} lists {image}, the campaign is incomplete")
        meta = read_meta(sidecar)
        if read_true_geometry(sidecar) is not None:
            raise InputFileError(
                str(sidecar), "already holds nominal geometry (meta.truth); perturb the rendered campaign"
            )
        if meta.name in names:
            raise InputFileError(str(sidecar), f"image name {meta.name!r} appears twice in the campaign")
        names.add(meta.name)
        files = tuple(sidecar_files(sidecar))
        for f in files:
            if not (renders / f).is_file():
                raise InputFileError(str(renders / f), f"missing (named by {sidecar.name})")
        layer = read_truth(sidecar, layers=["range"]).get("range")
        if layer is not None and layer.ndim != 2:
            raise InputFileError(
                str(sidecar), f"truth layer 'range' must have one channel, got {layer.shape}"
            )
        rng_m = error_range(meta.camera, layer)
        errors = draw_image_errors(settings, meta.name, rng_m)
        lidar = None
        lidar_sigma = settings.lidar_sigma_m
        if meta.lidar_range_m is not None and settings.lidar_sigma_m == 0:
            lidar, lidar_sigma = meta.lidar_range_m, meta.lidar_sigma_m  # the scene's own draw (descent)
        elif settings.lidar_sigma_m > 0:
            r = centre_range(layer, meta.camera.principal_point) if layer is not None else math.nan
            if math.isfinite(r):
                lidar = r + errors.lidar_noise_m
            else:
                no_range += 1
        camera, sun = nominal_view(
            meta.camera, meta.sun_direction, meta.time_s, errors, spin=spin, nominal=nominal
        )
        new = dataclasses.replace(
            meta,
            camera=camera,
            sun_direction=sun,
            sigma_position_m=settings.position_frac * rng_m,
            sigma_pointing_rad=settings.pointing_rad,
            lidar_range_m=lidar,
            lidar_sigma_m=lidar_sigma if lidar is not None else None,
        )
        truth = {"camera": meta.camera, "sun_direction": meta.sun_direction}
        plans.append(_Plan(sidecar, files, new, truth))
    if no_range and warn is not None:
        warn(
            f"{no_range} of {len(plans)} image(s) have no truth range at the principal point "
            "(no 'range' layer, or the boresight misses the body): no LIDAR range for them"
        )
    return plans


def perturb_campaign(
    renders: str | os.PathLike,
    out: str | os.PathLike,
    settings: PerturbSettings,
    *,
    overwrite: bool = False,
    warn: Callable[[str], None] | None = None,
) -> Path:
    """Copy a rendered campaign with nominal geometry: seeded pointing, position and pole errors.

    The images and truth layers are hard-linked (or copied) unchanged; each sidecar gets the nominal
    camera and Sun direction (:func:`spcwarp.geometry.perturb.nominal_view`), the prior sigmas
    ``sigma_position_m = F range`` and ``sigma_pointing_rad = P / 1000``, optionally a LIDAR range
    (true range at the principal point plus noise), and keeps the true geometry under
    ``meta["truth"]`` for scoring (:func:`spcwarp.io.images.read_true_geometry`). The manifest keeps
    the campaign format, so every command that reads a campaign reads this one, and gains the
    ``nominal`` and ``truth`` sections (docs/formats.md). A closed body's spin comes from the scene file
    the manifest names (checked against its SHA-256); a pole error needs it, and a terrain patch
    (no spin) takes none.

    Output rules (docs/cli.md): ``out`` is checked before any work; it may not be ``renders`` or lie
    inside it; an existing ``out`` is replaced only with ``overwrite`` and only when it is a spcwarp
    campaign; the folder is written under a hidden temporary name and renamed when complete, so an
    interrupted run leaves nothing half-written. ``renders`` is never modified.

    Parameters
    ----------
    renders : folder written by ``spcwarp render`` (not itself a nominal campaign)
    out : the new campaign folder
    settings : PerturbSettings (errors and seed)
    overwrite : bool, keyword-only; replace an earlier campaign ``out``
    warn : callable, optional, keyword-only; receives one line per warning (scene not found, images
        without a LIDAR range)

    Returns
    -------
    Path of the finished folder.

    Raises
    ------
    InputFileError
        For a missing or broken campaign, a changed or (with a pole error) missing scene.
    SpcwarpError
        For a pole error on a terrain patch.
    OutputError
        For an output path the rules refuse.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from spcwarp.geometry.perturb import PerturbSettings
    >>> from spcwarp.io.images import read_campaign, read_campaign_rotation, read_meta, read_true_geometry
    >>> from spcwarp.io.usd import write_scene
    >>> from spcwarp.project.perturb import perturb_campaign
    >>> from spcwarp.render.raycast import render_campaign
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> scene = make_scene("terrain", seed=0, size=20, resolution=1.0,
    ...                    campaign=Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0))
    >>> renders = render_campaign(write_scene(scene, folder / "patch.usda"), folder / "renders",
    ...                           device="cpu", progress=False)
    >>> out = perturb_campaign(renders, folder / "nominal",
    ...                        PerturbSettings(pointing_mrad=1.0, position_frac=0.01, seed=0))
    >>> len(read_campaign(out)), read_campaign_rotation(out) is None  # terrain: no spin
    (3, True)
    >>> meta = read_meta(out / "Camera_0000.json")
    >>> meta.sigma_pointing_rad, bool(meta.sigma_position_m > 0)
    (0.001, True)
    >>> true = read_true_geometry(out / "Camera_0000.json")["camera"]
    >>> bool(abs(true.position - meta.camera.position).max() > 0)
    True
    """
    if not isinstance(settings, PerturbSettings):
        raise SpcwarpError("settings must be a spcwarp.geometry.perturb.PerturbSettings")
    src = Path(renders)
    if not src.exists():
        raise InputFileError(str(src), "no such folder (a campaign written by spcwarp render)")
    if not src.is_dir():
        raise InputFileError(str(src), "not a folder (a campaign written by spcwarp render)")
    text = os.fspath(out) if out is not None else ""
    if str(text).strip():
        real_out = Path(os.path.realpath(os.path.abspath(text)))
        real_src = Path(os.path.realpath(src))
        if real_out == real_src or real_src in real_out.parents:
            raise OutputError(
                f"{text}: is the input campaign {src} or inside it; choose a folder outside it (--out)"
            )
    check = dict(overwrite=overwrite, directory=True, marker=CAMPAIGN_MANIFEST_NAME, kind=CAMPAIGN_FORMAT)
    target = check_output(out, inputs=[src], **check)
    # -- every input read and every value computed before the output folder is made -----------------
    manifest = read_campaign_manifest(src)
    if "nominal" in manifest:
        source = manifest["nominal"].get("source") if isinstance(manifest["nominal"], dict) else None
        raise InputFileError(
            str(src / CAMPAIGN_MANIFEST_NAME),
            f"already a nominal campaign (perturbed from {source}); perturb the rendered campaign",
        )
    spin, scene = _scene_spin(manifest, src, settings, warn)
    nominal = nominal_spin(spin, settings) if spin is not None else None
    plans = _plan_images(src, manifest, settings, spin, nominal, warn)
    record = dict(manifest)
    record["nominal"] = {
        **settings.to_dict(),
        "source": str(src.resolve()),
        "rotation": nominal.to_dict() if nominal is not None else None,
    }
    record["truth"] = {"rotation": spin.to_dict() if spin is not None else None}
    expect = [name for p in plans for name in (*p.files, p.sidecar.name)]
    inputs = [src] + ([scene] if scene is not None else [])
    with output_directory(
        out,
        kind=CAMPAIGN_FORMAT,
        marker=CAMPAIGN_MANIFEST_NAME,
        inputs=inputs,
        overwrite=overwrite,
        expect=expect,
    ) as tmp:
        for p in plans:
            for name in p.files:
                _link_or_copy(src / name, tmp / name)
            rewrite_sidecar(p.sidecar, tmp / p.sidecar.name, p.meta, true_geometry=p.truth)  # last
        write_json(tmp / CAMPAIGN_MANIFEST_NAME, record, indent=1)
    return target
