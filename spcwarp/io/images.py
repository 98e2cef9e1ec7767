"""Images on disk: per-image metadata, the sensor model, image and truth-layer files (OpenImageIO).

Layout of one image ``DIR/NAME.EXT`` (EXT one of ``png``, ``tif``/``tiff``, ``exr``, ``fits``):

- ``DIR/NAME.EXT``: the image, one channel, ``[line, sample]`` = ``[row, col]`` order (row 0 at the top,
  the pixel convention of :mod:`spcwarp.core.camera`), values in DN.
- ``DIR/NAME.json``: the JSON sidecar: ``{"format": "spcwarp-image", "version": 1, "image": file name,
  "dtype", "shape", "meta": ImageMeta.to_dict(), "truth": {layer: {"file", "dtype", "channels"}}}``.
  It is the authority for the metadata and lists the truth layers; floats are written by ``json`` with
  full (round-trip) precision, so :func:`read_image` gives back exactly the :class:`ImageMeta` written.
- ``DIR/NAME.truth.LAYER.exr`` (float16/float32 layers) or ``DIR/NAME.truth.LAYER.tif`` (float64, bool,
  uint8, uint16 layers): one file per truth layer, written losslessly in the dtype given; see
  :data:`TRUTH_LAYERS` for the standard names and units.

Which image dtypes each format stores losslessly (anything else raises ``ValueError``):

========== ============================================================================
``png``    uint16 (and uint8) DN images
``tif``    uint16, uint8, float32, float64
``exr``    float16, float32
``fits``   float32, float64; uint16/uint8 DN images are stored as float32 (exact: OpenImageIO's
           FITS writer turns uint16 into int16 with an offset that is not lossless). Rows are
           stored in the FITS convention (the first stored row is the bottom line), so FITS viewers
           show the image upright; ``astropy.io.fits.getdata`` returns ``np.flipud`` of the spcwarp
           ``[line, sample]`` array.
========== ============================================================================

All files are written atomically (temporary file, then rename); the sidecar is written last, so an
image without its sidecar is an incomplete write and :func:`read_campaign` ignores it.
Note for OpenImageIO users: a 2-D numpy array handed to ``ImageOutput.write_image`` is not read as
(height, width); this module always passes ``(height, width, channels)``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from spcwarp.core.atomic import atomic_path, write_text
from spcwarp.core.camera import Camera
from spcwarp.core.errors import FieldError, InputFileError, SpcwarpError
from spcwarp.core.photometry import model_id
from spcwarp.core.spin import Spin
from spcwarp.core.validate import bounded, check_bounds

SIDECAR_FORMAT = "spcwarp-image"
"""Value of the ``format`` key of every image sidecar."""

SIDECAR_VERSION = 1
"""Version of the sidecar layout written by :func:`write_image`."""

IMAGE_EXTENSIONS = (".png", ".tif", ".tiff", ".exr", ".fits")
"""File extensions :func:`write_image` and :func:`read_image` accept."""

TRUTH_LAYERS: dict[str, tuple[int, str]] = {
    "range": (1, "metres from the camera centre W to the surface point; NaN where no surface"),
    "incidence": (1, "incidence angle i at the surface point, radians (angle between normal and Sun)"),
    "emission": (1, "emission angle e, radians (angle between normal and the direction to the camera)"),
    "phase": (1, "phase angle alpha, radians (angle between the Sun and camera directions)"),
    "normal": (3, "unit outward surface normal, body frame (x, y, z)"),
    "point": (3, "body-frame surface point, metres (x, y, z); float64 recommended"),
    "shadow": (1, "True where the surface point is not lit: cast shadow or facing away from the Sun"),
    "visible": (1, "True where the pixel sees the body surface"),
    "albedo": (1, "interpolated relative albedo at the surface point"),
}
"""Standard truth-layer names: name -> (channels, meaning and unit). Other names are allowed too."""

_TRUTH_EXT = {
    np.dtype(np.float16): ".exr",
    np.dtype(np.float32): ".exr",
    np.dtype(np.float64): ".tif",
    np.dtype(np.bool_): ".tif",
    np.dtype(np.uint8): ".tif",
    np.dtype(np.uint16): ".tif",
}

_OIIO_TYPE = {
    np.dtype(np.uint8): "uint8",
    np.dtype(np.uint16): "uint16",
    np.dtype(np.float16): "half",
    np.dtype(np.float32): "float",
    np.dtype(np.float64): "double",
}

_FORMAT_DTYPES = {
    ".png": {np.dtype(np.uint8), np.dtype(np.uint16)},
    ".tif": {np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32), np.dtype(np.float64)},
    ".tiff": {np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32), np.dtype(np.float64)},
    ".exr": {np.dtype(np.float16), np.dtype(np.float32)},
    ".fits": {np.dtype(np.float32), np.dtype(np.float64)},
}


# ---------------------------------------------------------------------------------------------------
# Sensor model
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SensorModel:
    """How scene brightness becomes DN (docs/method.md section 3: I = Lambda a R + Phi, plus noise).

    The expected signal of a pixel is ``gain * a * R + background`` DN, with ``a`` the surface albedo
    and ``R`` the reflectance of the photometric model (``gain`` already includes the exposure time,
    the solar flux and the optics). Noise and quantisation are then applied in this order:
    shot noise (Poisson in electrons, on the whole expected signal), read noise (Gaussian, DN rms),
    rounding to integers (when ``bit_depth > 0``), clipping to ``[0, saturation]``.

    Valid ranges are declared on the fields (:func:`spcwarp.core.validate.bounded`) and checked on
    construction; the messages name the ``spcwarp scene make`` option that sets each field.

    Attributes
    ----------
    gain : float, DN per unit (albedo x reflectance), in [0, 1e9]; default 3000.0
        Lambda: the DN of a surface with a R = 1.
    background : float, DN, in [0, 1e9]; default 20.0
        Phi >= 0: a uniform offset added to every pixel (scattered light, bias).
    read_noise : float, DN rms, in [0, 1e6]; default 1.0
        Standard deviation of the Gaussian read noise; 0 = none.
    electrons_per_dn : float, electrons per DN, in [0, 1e6]; default 20.0
        Conversion gain for shot noise: a pixel of expected value x DN collects x * electrons_per_dn
        electrons, drawn from a Poisson law. 0 = no shot noise.
    bit_depth : int in [0, 16]; default 12
        Integer output with values 0 .. 2**bit_depth - 1 (stored as uint16, so at most 16);
        0 = a float image (no rounding).
    saturation : float, DN, in [0, 1e12]; default 0.0
        Full-well / saturation level: values are clipped to ``[0, saturation]``. 0 means the default:
        ``2**bit_depth - 1`` for integer images, no upper clip for float images.
    seed : int in [-2**53, 2**53] (stored as a USD int64); default 0
        Seed of the noise generator (the renderer combines it with the image index), so the same
        seed gives identical images.

    References
    ----------
    Gaskell et al. (2008), Eq. 2 (I = Lambda a R + Phi).

    Examples
    --------
    >>> from spcwarp.io.images import SensorModel
    >>> sensor = SensorModel(gain=1000.0, background=10.0, bit_depth=12)
    >>> sensor.max_dn, sensor.dtype
    (4095.0, dtype('uint16'))
    >>> sensor.expected_dn([0.0, 0.5, 1.0]).tolist()  # gain * albedo * R + background
    [10.0, 510.0, 1010.0]
    >>> SensorModel(gain=-1.0)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --gain: ...
    """

    gain: float = bounded(
        3000.0, lo=0.0, hi=1e9, doc="DN per unit albedo x reflectance", option="--gain", unit="DN"
    )
    background: float = bounded(20.0, lo=0.0, hi=1e9, doc="uniform offset", option="--background", unit="DN")
    read_noise: float = bounded(1.0, lo=0.0, hi=1e6, doc="read noise", option="--read-noise", unit="DN rms")
    electrons_per_dn: float = bounded(
        20.0, lo=0.0, hi=1e6, doc="electrons per DN for shot noise; 0 = none", option="--electrons-per-dn"
    )
    bit_depth: int = bounded(
        12, lo=0, hi=16, integer=True, doc="bits per pixel; 0 = float images", option="--bit-depth"
    )
    saturation: float = bounded(
        0.0, lo=0.0, hi=1e12, doc="clip level; 0 = 2**bit_depth - 1", option="--saturation", unit="DN"
    )
    seed: int = bounded(
        0, lo=-(2**53), hi=2**53, integer=True, doc="sensor noise seed", option="--noise-seed"
    )

    def __post_init__(self) -> None:
        for name in ("gain", "background", "read_noise", "electrons_per_dn", "saturation"):
            if getattr(self, name) is None:
                raise SpcwarpError(f"sensor field {name!r} must be a number, got None")
        check_bounds(self)
        for name in ("gain", "background", "read_noise", "electrons_per_dn", "saturation"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "bit_depth", int(self.bit_depth))
        object.__setattr__(self, "seed", int(self.seed))

    @property
    def max_dn(self) -> float:
        """The upper clip level in DN (``inf`` for a float image without saturation)."""
        if self.saturation > 0:
            return self.saturation
        return float(2**self.bit_depth - 1) if self.bit_depth > 0 else math.inf

    @property
    def dtype(self) -> np.dtype:
        """The image dtype this sensor produces: uint16 for ``bit_depth > 0``, else float32."""
        return np.dtype(np.uint16) if self.bit_depth > 0 else np.dtype(np.float32)

    def expected_dn(self, signal: np.ndarray) -> np.ndarray:
        """Noise-free DN ``gain * signal + background`` for ``signal`` = albedo x reflectance (float64).

        References
        ----------
        Gaskell et al. (2008), Eq. 2, with Lambda = ``gain`` and Phi = ``background``.

        Examples
        --------
        >>> from spcwarp.io.images import SensorModel
        >>> SensorModel(gain=1000.0, background=10.0).expected_dn([[0.0, 0.25]]).tolist()
        [[10.0, 260.0]]
        """
        return self.gain * np.asarray(signal, dtype=np.float64) + self.background

    def sigma(self, expected_dn: np.ndarray) -> np.ndarray:
        """Noise standard deviation (DN) of a pixel whose expected value is ``expected_dn`` (any shape).

        sqrt(read_noise^2 + max(x, 0) / electrons_per_dn + q^2 / 12), q = 1 DN for integer images
        (quantisation), 0 for float images; the shot-noise term is absent when electrons_per_dn = 0.

        Examples
        --------
        >>> from spcwarp.io.images import SensorModel
        >>> sensor = SensorModel(read_noise=2.0, electrons_per_dn=0.0, bit_depth=0)
        >>> sensor.sigma([0.0, 1000.0]).tolist()  # read noise only
        [2.0, 2.0]
        >>> round(float(SensorModel(read_noise=0.0, electrons_per_dn=4.0, bit_depth=0).sigma(100.0)), 6)
        5.0
        """
        x = np.maximum(np.asarray(expected_dn, dtype=np.float64), 0.0)
        var = np.full_like(x, self.read_noise**2)
        if self.electrons_per_dn > 0:
            var = var + x / self.electrons_per_dn
        if self.bit_depth > 0:
            var = var + 1.0 / 12.0
        return np.sqrt(var)

    def apply_reference(self, signal: np.ndarray, *, seed: int | None = None) -> np.ndarray:
        """Float64 numpy reference of the sensor: signal (albedo x reflectance) -> DN image.

        Parameters
        ----------
        signal : (H, W) float, albedo x reflectance (0 off the body)
        seed : int, optional; the noise seed (default ``self.seed``)

        Returns
        -------
        (H, W) ``self.dtype``: uint16 DN for integer sensors, float32 DN otherwise.

        References
        ----------
        Gaskell et al. (2008), Eq. 2, plus shot noise, read noise, quantisation and clipping.

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.io.images import SensorModel
        >>> sensor = SensorModel(gain=1000.0, background=10.0, read_noise=0.0, electrons_per_dn=0.0)
        >>> sensor.apply_reference(np.array([[0.0, 0.5], [1.0, 9.0]]))  # 9 saturates at 2**12 - 1
        array([[  10,  510],
               [1010, 4095]], dtype=uint16)
        >>> noisy = SensorModel(seed=3).apply_reference(np.full((4, 4), 0.5))
        >>> np.array_equal(noisy, SensorModel(seed=3).apply_reference(np.full((4, 4), 0.5)))  # seeded
        True
        """
        rng = np.random.default_rng(self.seed if seed is None else int(seed))
        x = self.expected_dn(signal)
        if self.electrons_per_dn > 0:
            x = rng.poisson(np.maximum(x, 0.0) * self.electrons_per_dn) / self.electrons_per_dn
        if self.read_noise > 0:
            x = x + rng.normal(0.0, self.read_noise, size=x.shape)
        if self.bit_depth > 0:
            x = np.rint(x)
        x = np.clip(x, 0.0, self.max_dn)
        return x.astype(self.dtype)

    def to_dict(self) -> dict:
        """JSON-ready dict of every field."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict) -> SensorModel:
        """Inverse of :meth:`to_dict`; missing fields take their defaults, unknown ones raise ``KeyError``."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise FieldError(f"unknown sensor field(s) {sorted(unknown)}")
        return cls(**d)


# ---------------------------------------------------------------------------------------------------
# Image metadata
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImageMeta:
    """Everything known about one image (docs/method.md section 1), all geometry in the body frame.

    Attributes
    ----------
    name : str
        Image name (the file stem by default), e.g. ``"Camera_0003"``.
    time_s : float, seconds
        Observation time (seconds from the scene epoch: USD time code / timeCodesPerSecond).
    camera : spcwarp.core.camera.Camera
        Pose (W, c1..c3 in the body frame), focal length, pixel pitch, principal point, size.
    sun_direction : (3,) float64
        Unit vector from the body towards the Sun, body frame.
    exposure_s : float, seconds; default 1.0
        Exposure time (informational: ``sensor.gain`` already includes it).
    photometric_model : str; default ``"gaskell"``
        A name of :data:`spcwarp.core.photometry.MODELS`.
    sensor : SensorModel
        The sensor that produced the DN.
    time_code : float or None
        The USD time code the image came from (None for a static stage / not from USD).
    sun_distance_au : float or None
        Sun-body distance in astronomical units, if known.
    extra : dict
        Free JSON-serialisable extras (renderer settings, scene path, ...).
    sigma_position_m : float or None, metres; default None
        Prior standard deviation of the camera position ``W`` (SPC's ``SIGMA_VSO``): the RMS 3-D error
        of a nominal position. Written by ``spcwarp campaign perturb``; None when unknown.
    sigma_pointing_rad : float or None, radians; default None
        Prior standard deviation of the camera pointing (SPC's ``SIGMA_PTG``): the RMS rotation angle
        of the nominal camera axes.
    lidar_range_m : float or None, metres; default None
        A measured (LIDAR-like) range from ``W`` along the boresight through the principal point.
    lidar_sigma_m : float or None, metres; default None
        Standard deviation of ``lidar_range_m``.

    The four prior and LIDAR fields are serialised only when set, so older sidecars read unchanged. The
    true geometry of a nominal campaign (``meta["truth"]`` in its sidecars, docs/formats.md) is not
    part of the metadata: :meth:`from_dict` ignores it and only :func:`read_true_geometry` reads it.

    Examples
    --------
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.images import ImageMeta
    >>> camera = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                         pixel_pitch=1e-5, width=8, height=6)
    >>> meta = ImageMeta(name="Camera_0000", time_s=0.0, camera=camera, sun_direction=[0.0, 0.6, 0.8])
    >>> meta.camera.width, meta.photometric_model, meta.sensor.bit_depth
    (8, 'gaskell', 12)
    >>> ImageMeta.from_dict(meta.to_dict()).to_dict() == meta.to_dict()  # lossless through JSON
    True
    >>> "sigma_position_m" in meta.to_dict()  # unset prior fields are not written
    False
    >>> nominal = ImageMeta(name="Camera_0000", time_s=0.0, camera=camera, sun_direction=[0.0, 0.6, 0.8],
    ...                     sigma_position_m=5.0, sigma_pointing_rad=1e-3)
    >>> ImageMeta.from_dict(nominal.to_dict()).sigma_pointing_rad
    0.001
    """

    name: str
    time_s: float
    camera: Camera
    sun_direction: np.ndarray
    exposure_s: float = 1.0
    photometric_model: str = "gaskell"
    sensor: SensorModel = field(default_factory=SensorModel)
    time_code: float | None = None
    sun_distance_au: float | None = None
    extra: dict = field(default_factory=dict)
    sigma_position_m: float | None = None
    sigma_pointing_rad: float | None = None
    lidar_range_m: float | None = None
    lidar_sigma_m: float | None = None

    def __post_init__(self) -> None:
        s = np.asarray(self.sun_direction, dtype=np.float64).reshape(3)
        n = float(np.linalg.norm(s))
        if not math.isfinite(n) or abs(n - 1.0) > 1e-9:
            raise SpcwarpError(f"sun_direction must be a unit vector, got {s.tolist()} (norm {n})")
        object.__setattr__(self, "sun_direction", s)
        if not isinstance(self.camera, Camera):
            raise SpcwarpError("camera must be a spcwarp.core.camera.Camera")
        model_id(self.photometric_model)
        object.__setattr__(self, "time_s", float(self.time_s))
        object.__setattr__(self, "exposure_s", float(self.exposure_s))
        if self.time_code is not None:
            object.__setattr__(self, "time_code", float(self.time_code))
        if self.sun_distance_au is not None:
            object.__setattr__(self, "sun_distance_au", float(self.sun_distance_au))
        object.__setattr__(self, "name", str(self.name))
        object.__setattr__(self, "extra", dict(self.extra))
        for name in _OPTIONAL_META:
            value = getattr(self, name)
            if value is None:
                continue
            try:
                v = float(value)
            except (TypeError, ValueError):
                v = math.nan
            if isinstance(value, bool) or not math.isfinite(v) or (name != "lidar_range_m" and v < 0):
                what = "a finite number" if name == "lidar_range_m" else "a finite number >= 0"
                raise SpcwarpError(f"image metadata field {name!r} must be {what} or None, got {value!r}")
            object.__setattr__(self, name, v)

    def to_dict(self) -> dict:
        """JSON-ready dict (lossless with ``json``); the prior and LIDAR fields only when set."""
        d = {
            "name": self.name,
            "time_s": self.time_s,
            "time_code": self.time_code,
            "camera": self.camera.to_dict(),
            "sun_direction": [float(v) for v in self.sun_direction],
            "sun_distance_au": self.sun_distance_au,
            "exposure_s": self.exposure_s,
            "photometric_model": self.photometric_model,
            "sensor": self.sensor.to_dict(),
            "extra": self.extra,
        }
        for name in _OPTIONAL_META:
            if getattr(self, name) is not None:
                d[name] = getattr(self, name)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ImageMeta:
        """Inverse of :meth:`to_dict`; raises ``KeyError``/``ValueError`` naming the bad field.

        Keys it does not know are ignored, among them ``truth`` (the true geometry of a nominal
        campaign's image, which estimators never see; :func:`read_true_geometry` reads it).
        """
        for key in ("name", "time_s", "camera", "sun_direction"):
            if key not in d:
                raise FieldError(f"image metadata field {key!r} missing")
        return cls(
            name=d["name"],
            time_s=d["time_s"],
            camera=Camera.from_dict(d["camera"]),
            sun_direction=np.array(d["sun_direction"], dtype=np.float64),
            exposure_s=d.get("exposure_s", 1.0),
            photometric_model=d.get("photometric_model", "gaskell"),
            sensor=SensorModel.from_dict(d.get("sensor", {})),
            time_code=d.get("time_code"),
            sun_distance_au=d.get("sun_distance_au"),
            extra=d.get("extra", {}),
            **{name: d.get(name) for name in _OPTIONAL_META},
        )


_OPTIONAL_META = ("sigma_position_m", "sigma_pointing_rad", "lidar_range_m", "lidar_sigma_m")
"""The :class:`ImageMeta` fields written only when set (priors and LIDAR range of nominal campaigns)."""


# ---------------------------------------------------------------------------------------------------
# Low-level OpenImageIO helpers
# ---------------------------------------------------------------------------------------------------
def _oiio_write(path: Path, array: np.ndarray, *, compress: bool = True) -> None:
    """Write (H, W) or (H, W, C) ``array`` to ``path`` (atomically) in its own dtype (zip-compressed TIFF/EXR)."""
    arr = np.ascontiguousarray(array if array.ndim == 3 else array[:, :, None])
    h, w, c = arr.shape
    with atomic_path(path) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None:
            raise OSError(f"{path}: OpenImageIO has no writer for this file type: {oiio.geterror()}")
        spec = oiio.ImageSpec(w, h, c, _OIIO_TYPE[arr.dtype])
        # no timestamp: OpenImageIO writes the current time into TIFF/EXR headers (DateTime, XMP
        # CreateDate) unless DateTime is set; an empty value omits it, so the same pixels give the
        # same bytes (renders are reproducible file for file)
        spec.attribute("DateTime", "")
        if path.suffix.lower() in (".tif", ".tiff", ".exr"):
            spec.attribute("compression", "zip" if compress else "none")
        ok = out.open(str(tmp), spec) and out.write_image(arr)
        err = out.geterror()
        out.close()
        if not ok:
            raise OSError(f"{path}: OpenImageIO write failed: {err}")


def _oiio_read(path: Path) -> np.ndarray:
    """Read an image file in its stored dtype as (H, W, C); raises InputFileError on failure."""
    if not path.is_file():
        raise InputFileError(str(path), "no such file")
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InputFileError(str(path), f"cannot open as an image: {oiio.geterror()}")
    try:
        spec = inp.spec()
        data = inp.read_image(spec.format)
        if data is None:
            raise InputFileError(str(path), f"cannot read pixels: {inp.geterror()}")
    finally:
        inp.close()
    data = np.asarray(data)
    if data.ndim == 2:
        data = data[:, :, None]
    return data


def is_plain_name(name: object) -> bool:
    """True when ``name`` is a bare file name: a non-empty string without a folder part.

    Sidecars name their image and truth files relative to their own folder; a name that is absolute
    or holds a path separator, ``.`` or ``..`` (a path outside that folder) is never trusted.

    Examples
    --------
    >>> from spcwarp.io.images import is_plain_name
    >>> is_plain_name("Camera_0000.png"), is_plain_name("../secret.png"), is_plain_name("/tmp/a.png")
    (True, False, False)
    """
    if not isinstance(name, str) or name in ("", ".", "..") or "\x00" in name:
        return False
    if "/" in name or "\\" in name or os.sep in name or (os.altsep and os.altsep in name):
        return False
    return not os.path.isabs(name)


def _plain(name: object, sidecar: Path, what: str) -> str:
    if not is_plain_name(name):
        raise InputFileError(
            str(sidecar), f"{what} {name!r} is not a plain file name in the sidecar's folder; not reading it"
        )
    return str(name)


def sidecar_path(image_path: str | os.PathLike) -> Path:
    """The JSON sidecar of an image: ``DIR/NAME.EXT`` -> ``DIR/NAME.json``.

    Examples
    --------
    >>> from spcwarp.io.images import sidecar_path
    >>> sidecar_path("images/Camera_0003.png").as_posix()
    'images/Camera_0003.json'
    """
    p = Path(image_path)
    return p.with_suffix(".json")


def truth_path(image_path: str | os.PathLike, layer: str, dtype: np.dtype) -> Path:
    """File of truth layer ``layer`` of an image: ``DIR/NAME.truth.LAYER.exr`` or ``.tif`` by dtype.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.io.images import truth_path
    >>> truth_path("images/Camera_0003.png", "range", np.float32).as_posix()
    'images/Camera_0003.truth.range.exr'
    >>> truth_path("images/Camera_0003.png", "point", np.float64).name
    'Camera_0003.truth.point.tif'
    """
    p = Path(image_path)
    return p.with_name(f"{p.stem}.truth.{layer}{_TRUTH_EXT[np.dtype(dtype)]}")


# ---------------------------------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------------------------------
def write_image(
    path: str | os.PathLike,
    image: np.ndarray,
    meta: ImageMeta,
    *,
    truth: dict[str, np.ndarray] | None = None,
    compress: bool = True,
) -> Path:
    """Write an image, its truth layers and its JSON sidecar (all atomically, sidecar last).

    Parameters
    ----------
    path : str or Path
        ``DIR/NAME.png|tif|tiff|exr|fits``; the format follows the extension.
    image : (H, W) uint8/uint16/float16/float32/float64, DN
        Must match ``meta.camera`` (H = height, W = width); the dtype must be one the format stores
        losslessly (see the module docstring).
    meta : ImageMeta
    truth : dict of name -> (H, W) or (H, W, C) array, optional
        Truth layers (see :data:`TRUTH_LAYERS`), each written in its own dtype (float16/float32 ->
        EXR, float64/bool/uint8/uint16 -> TIFF).
    compress : bool, default True
        Zip (deflate) compression of TIFF and EXR files (lossless). Smooth truth layers shrink ~4x, but
        zip on a 1024 x 1024 x 3 float64 TIFF costs ~2.5 s on one CPU core; pass False for speed.

    Returns
    -------
    Path of the sidecar.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.images import ImageMeta, write_image
    >>> camera = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                         pixel_pitch=1e-5, width=8, height=6)
    >>> meta = ImageMeta(name="Camera_0000", time_s=0.0, camera=camera, sun_direction=[0.0, 0.6, 0.8])
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> image = np.arange(48, dtype=np.uint16).reshape(6, 8)
    >>> sidecar = write_image(folder / "Camera_0000.png", image, meta,
    ...                       truth={"range": np.full((6, 8), 1000.0, np.float32)})
    >>> sidecar.name, sorted(p.name for p in folder.iterdir())
    ('Camera_0000.json',
     ['Camera_0000.json', 'Camera_0000.png', 'Camera_0000.truth.range.exr'])
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in IMAGE_EXTENSIONS:
        raise SpcwarpError(f"{path}: unsupported image extension {ext!r}; use one of {IMAGE_EXTENSIONS}")
    image = np.asarray(image)
    if image.ndim != 2:
        raise SpcwarpError(f"{path}: image must be 2-D (H, W), got shape {image.shape}")
    if image.shape != (meta.camera.height, meta.camera.width):
        raise SpcwarpError(
            f"{path}: image shape {image.shape} does not match the camera "
            f"({meta.camera.height}, {meta.camera.width})"
        )
    dtype = image.dtype
    stored = image
    if ext == ".fits" and dtype in (np.dtype(np.uint8), np.dtype(np.uint16)):
        stored = image.astype(np.float32)
    if stored.dtype not in _FORMAT_DTYPES[ext]:
        raise SpcwarpError(
            f"{path}: {ext} cannot store {dtype} images losslessly; "
            f"allowed: {sorted(str(d) for d in _FORMAT_DTYPES[ext])}"
        )
    # validate everything and serialise the sidecar before writing any file
    truth_table: dict[str, dict] = {}
    layers: list[tuple[Path, np.ndarray]] = []
    for name, layer in (truth or {}).items():
        if not name or not all(ch.isalnum() or ch in "_-" for ch in name):
            raise SpcwarpError(f"truth layer name {name!r} must be letters, digits, '_' or '-'")
        arr = np.asarray(layer)
        if arr.ndim not in (2, 3) or arr.shape[:2] != image.shape:
            raise SpcwarpError(f"truth layer {name!r}: shape {arr.shape} does not match image {image.shape}")
        if arr.dtype not in _TRUTH_EXT:
            raise SpcwarpError(
                f"truth layer {name!r}: dtype {arr.dtype} not supported (float16/32/64, bool, uint8, uint16)"
            )
        tp = truth_path(path, name, arr.dtype)
        layers.append((tp, arr.astype(np.uint8) if arr.dtype == np.bool_ else arr))
        truth_table[name] = {
            "file": tp.name,
            "dtype": str(arr.dtype),
            "channels": 1 if arr.ndim == 2 else int(arr.shape[2]),
        }
    side = {
        "format": SIDECAR_FORMAT,
        "version": SIDECAR_VERSION,
        "image": path.name,
        "dtype": str(dtype),
        "shape": list(image.shape),
        "meta": meta.to_dict(),
        "truth": truth_table,
    }
    try:
        text = json.dumps(side, indent=1, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise SpcwarpError(
            f"{path}: image metadata is not JSON-serialisable (NaN/inf or objects in 'extra'?): {exc}"
        ) from None
    for tp, arr in layers:
        _oiio_write(tp, arr, compress=compress)
    _oiio_write(path, stored, compress=compress)
    sp = sidecar_path(path)
    write_text(sp, text)
    return sp


def _read_sidecar(path: Path) -> dict:
    sp = sidecar_path(path) if path.suffix.lower() != ".json" else path
    if not sp.is_file():
        raise InputFileError(str(sp), "image sidecar missing (every spcwarp image has NAME.json beside it)")
    try:
        side = json.loads(sp.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        line = getattr(exc, "lineno", None)
        raise InputFileError(str(sp), f"not valid JSON: {exc}", line) from None
    if not isinstance(side, dict) or side.get("format") != SIDECAR_FORMAT:
        raise InputFileError(str(sp), f"not a spcwarp image sidecar (field 'format' != {SIDECAR_FORMAT!r})")
    for key in ("image", "dtype", "shape", "meta"):
        if key not in side:
            raise InputFileError(str(sp), f"field {key!r} missing")
    _plain(side["image"], sp, "image file")
    truth = side.get("truth", {})
    if not isinstance(truth, dict):
        raise InputFileError(str(sp), "field 'truth' must be an object")
    for name, entry in truth.items():
        _plain(entry.get("file") if isinstance(entry, dict) else None, sp, f"truth layer {name!r} file")
    return side


def _image_of(path: Path, side: dict) -> Path:
    return path.with_name(side["image"]) if path.suffix.lower() == ".json" else path


def read_meta(path: str | os.PathLike) -> ImageMeta:
    """The :class:`ImageMeta` of an image (``path`` is the image or its sidecar), without the pixels.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.images import ImageMeta, read_meta, write_image
    >>> camera = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                         pixel_pitch=1e-5, width=8, height=6)
    >>> meta = ImageMeta(name="Camera_0000", time_s=0.0, camera=camera, sun_direction=[0.0, 0.6, 0.8])
    >>> sidecar = write_image(pathlib.Path(tempfile.mkdtemp()) / "Camera_0000.tif",
    ...                       np.zeros((6, 8), np.float32), meta)
    >>> read_meta(sidecar).name, read_meta(sidecar).camera.height
    ('Camera_0000', 6)
    """
    path = Path(path)
    side = _read_sidecar(path)
    try:
        return ImageMeta.from_dict(side["meta"])
    except (KeyError, ValueError, TypeError) as exc:
        raise InputFileError(str(sidecar_path(path)), f"bad field in 'meta': {exc}") from None


def read_image(path: str | os.PathLike) -> tuple[np.ndarray, ImageMeta]:
    """Read an image written by :func:`write_image`.

    Parameters
    ----------
    path : the image file (or its ``.json`` sidecar)

    Returns
    -------
    image : (H, W) float64, DN (exactly the values written)
    meta : ImageMeta

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.images import ImageMeta, read_image, write_image
    >>> camera = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                         pixel_pitch=1e-5, width=8, height=6)
    >>> meta = ImageMeta(name="Camera_0000", time_s=0.0, camera=camera, sun_direction=[0.0, 0.6, 0.8])
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "Camera_0000.png"
    >>> _ = write_image(path, np.arange(48, dtype=np.uint16).reshape(6, 8), meta)
    >>> image, back = read_image(path)
    >>> image.dtype, image[1, :3].tolist(), back.sun_direction.tolist()
    (dtype('float64'), [8.0, 9.0, 10.0], [0.0, 0.6, 0.8])
    """
    path = Path(path)
    side = _read_sidecar(path)
    meta = read_meta(path)
    ipath = _image_of(path, side)
    data = _oiio_read(ipath)
    if data.shape[2] != 1:
        raise InputFileError(str(ipath), f"expected a single-channel image, found {data.shape[2]} channels")
    img = data[:, :, 0].astype(np.float64)
    if list(img.shape) != list(side["shape"]) or img.shape != (meta.camera.height, meta.camera.width):
        raise InputFileError(
            str(ipath),
            f"image size {img.shape} disagrees with its sidecar "
            f"(shape {side['shape']}, camera {meta.camera.height}x{meta.camera.width})",
        )
    return img, meta


def read_image_raw(path: str | os.PathLike) -> np.ndarray:
    """The pixels in the dtype they were written with (e.g. uint16), shape (H, W).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.images import ImageMeta, read_image_raw, write_image
    >>> camera = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                         pixel_pitch=1e-5, width=8, height=6)
    >>> meta = ImageMeta(name="Camera_0000", time_s=0.0, camera=camera, sun_direction=[0.0, 0.6, 0.8])
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "Camera_0000.png"
    >>> _ = write_image(path, np.full((6, 8), 4095, np.uint16), meta)
    >>> raw = read_image_raw(path)
    >>> raw.dtype, raw.shape, int(raw.max())
    (dtype('uint16'), (6, 8), 4095)
    """
    path = Path(path)
    side = _read_sidecar(path)
    ipath = _image_of(path, side)
    data = _oiio_read(ipath)[:, :, 0]
    return data.astype(np.dtype(side["dtype"]))


def read_truth(path: str | os.PathLike, *, layers: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """The truth layers of an image: name -> (H, W) or (H, W, C) array in the dtype written.

    Parameters
    ----------
    path : the image file (or its ``.json`` sidecar)
    layers : iterable of str, optional, keyword-only
        Read only these layers (those the sidecar lists; names it lacks are left out); None = all.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.images import ImageMeta, read_truth, write_image
    >>> camera = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                         pixel_pitch=1e-5, width=8, height=6)
    >>> meta = ImageMeta(name="Camera_0000", time_s=0.0, camera=camera, sun_direction=[0.0, 0.6, 0.8])
    >>> truth = {"visible": np.ones((6, 8), bool), "normal": np.zeros((6, 8, 3), np.float32)}
    >>> sidecar = write_image(pathlib.Path(tempfile.mkdtemp()) / "Camera_0000.png",
    ...                       np.zeros((6, 8), np.uint16), meta, truth=truth)
    >>> layers = read_truth(sidecar)
    >>> sorted(layers), layers["visible"].dtype, layers["normal"].shape
    (['normal', 'visible'], dtype('bool'), (6, 8, 3))
    """
    path = Path(path)
    side = _read_sidecar(path)
    out: dict[str, np.ndarray] = {}
    wanted = None if layers is None else set(layers)
    for name, entry in side.get("truth", {}).items():
        if wanted is not None and name not in wanted:
            continue
        try:
            tp = path.with_name(entry["file"])
            dtype = np.dtype(entry["dtype"])
            ch = int(entry["channels"])
        except (KeyError, TypeError) as exc:
            raise InputFileError(
                str(sidecar_path(path)), f"truth layer {name!r}: bad entry ({exc})"
            ) from None
        data = _oiio_read(tp)
        if data.shape[2] != ch or list(data.shape[:2]) != list(side["shape"]):
            raise InputFileError(
                str(tp), f"truth layer {name!r} has shape {data.shape}, sidecar says {side['shape']}x{ch}"
            )
        arr = data.astype(dtype) if dtype != np.bool_ else data != 0
        out[name] = arr[:, :, 0] if ch == 1 else arr
    return out


def read_campaign(
    directory: str | os.PathLike,
    *,
    skip_bad: bool = False,
    warn: Callable[[str], None] | None = None,
    skipped: list[str] | None = None,
) -> list[tuple[np.ndarray, ImageMeta]]:
    """Every image of a rendered folder with its sidecar, sorted by (time, name); bad sidecars are errors.

    Each ``*.json`` in the folder is read: one that is not valid JSON (empty, truncated, binary) or a
    spcwarp image sidecar (``"format": "spcwarp-image"``) whose image cannot be read is an error naming
    the file, unless ``skip_bad``: then it is left out, reported through ``warn`` and counted. Valid
    JSON files of another kind (the campaign's ``manifest.json``) and spcwarp temporaries are not
    sidecars and are passed over.

    Parameters
    ----------
    directory : folder written by the renderer
    skip_bad : bool, keyword-only
        Leave out bad sidecars instead of failing.
    warn : callable, keyword-only
        Receives one line per sidecar left out.
    skipped : list, optional, keyword-only
        Receives the paths of the sidecars left out.

    Returns
    -------
    list of (image (H, W) float64 DN, ImageMeta)

    Raises
    ------
    InputFileError
        For a bad sidecar (without ``skip_bad``), a folder that is not one, or one without images.

    Examples
    --------
    >>> import dataclasses, pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.images import ImageMeta, read_campaign, write_image
    >>> camera = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                         pixel_pitch=1e-5, width=8, height=6)
    >>> meta = ImageMeta(name="Camera_0000", time_s=0.0, camera=camera, sun_direction=[0.0, 0.6, 0.8])
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> for k in (1, 0):
    ...     m = dataclasses.replace(meta, name=f"Camera_{k:04d}", time_s=60.0 * k)
    ...     _ = write_image(folder / f"{m.name}.png", np.full((6, 8), k, np.uint16), m)
    >>> _ = (folder / "Camera_0002.json").write_text("{")  # a cut sidecar
    >>> skipped = []
    >>> images = read_campaign(folder, skip_bad=True, skipped=skipped)
    >>> [m.name for _, m in images], [pathlib.Path(p).name for p in skipped]  # sorted by time
    (['Camera_0000', 'Camera_0001'], ['Camera_0002.json'])
    """

    from spcwarp.core.atomic import is_temporary

    d = Path(directory)
    if not d.is_dir():
        raise InputFileError(str(d), "not a directory")
    items: list[tuple[np.ndarray, ImageMeta]] = []
    if skipped is None:
        skipped = []

    def bad(path: Path, why: str) -> None:
        if not skip_bad:
            raise InputFileError(
                str(path), f"{why}; fix or remove it, or give --skip-bad to leave bad sidecars out"
            )
        skipped.append(str(path))
        if warn is not None:
            warn(f"{path}: {why}; skipped (--skip-bad)")

    for sp in sorted(d.glob("*.json")):
        if is_temporary(sp.name) or not sp.is_file():
            continue
        try:
            side = json.loads(sp.read_bytes().decode("utf-8"))
        except UnicodeDecodeError:
            bad(sp, "not a text (UTF-8) JSON file")
            continue
        except json.JSONDecodeError as exc:
            bad(sp, f"not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})")
            continue
        if not isinstance(side, dict) or side.get("format") != SIDECAR_FORMAT:
            continue
        try:
            items.append(read_image(sp))
        except SpcwarpError as exc:
            if not skip_bad:
                raise SpcwarpError(f"{exc}; give --skip-bad to leave bad sidecars out") from None
            bad(sp, f"cannot read it or its image ({exc})")
        except OSError as exc:
            if not skip_bad:
                raise
            bad(sp, f"cannot read it or its image ({exc})")
    if not items:
        raise InputFileError(str(d), "no spcwarp images (NAME.EXT with a NAME.json sidecar) found")
    items.sort(key=lambda im: (im[1].time_s, im[1].name))
    return items


# ---------------------------------------------------------------------------------------------------
# Nominal campaigns: sidecars with a true geometry, the campaign manifest's rotation models
# ---------------------------------------------------------------------------------------------------
CAMPAIGN_MANIFEST_NAME = "manifest.json"
"""The manifest of a campaign folder (the same file as ``spcwarp.render.raycast.MANIFEST_NAME``)."""

CAMPAIGN_FORMAT = "spcwarp-campaign"
"""The ``format`` of a campaign manifest, rendered or nominal (``spcwarp.render.raycast.CAMPAIGN_FORMAT``)."""


def sidecar_files(path: str | os.PathLike) -> list[str]:
    """The file names a sidecar names: its image first, then its truth layers (in the sidecar's order).

    Parameters
    ----------
    path : the image file (or its ``.json`` sidecar)

    Returns
    -------
    list of str, plain file names in the sidecar's folder (the sidecar itself not included)

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.images import ImageMeta, sidecar_files, write_image
    >>> camera = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                         pixel_pitch=1e-5, width=8, height=6)
    >>> meta = ImageMeta(name="Camera_0000", time_s=0.0, camera=camera, sun_direction=[0.0, 0.6, 0.8])
    >>> sidecar = write_image(pathlib.Path(tempfile.mkdtemp()) / "Camera_0000.png",
    ...                       np.zeros((6, 8), np.uint16), meta,
    ...                       truth={"range": np.full((6, 8), 1000.0, np.float32)})
    >>> sidecar_files(sidecar)
    ['Camera_0000.png', 'Camera_0000.truth.range.exr']
    """
    side = _read_sidecar(Path(path))
    return [str(side["image"]), *(str(entry["file"]) for entry in side.get("truth", {}).values())]


def _true_geometry_dict(true_geometry: dict) -> dict:
    try:
        camera, sun = true_geometry["camera"], true_geometry["sun_direction"]
    except (KeyError, TypeError):
        raise SpcwarpError("true geometry must be a dict with 'camera' and 'sun_direction'") from None
    if not isinstance(camera, Camera):
        raise SpcwarpError("true geometry: 'camera' must be a spcwarp.core.camera.Camera")
    s = np.asarray(sun, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(s))
    if not math.isfinite(n) or abs(n - 1.0) > 1e-9:
        raise SpcwarpError(f"true geometry: sun_direction must be a unit vector, got {s.tolist()}")
    return {"camera": camera.to_dict(), "sun_direction": [float(v) for v in s]}


def rewrite_sidecar(
    source: str | os.PathLike,
    dest: str | os.PathLike,
    meta: ImageMeta,
    *,
    true_geometry: dict | None = None,
) -> Path:
    """Write the sidecar of ``source`` to ``dest`` with new metadata (the image and truth files unchanged).

    The new sidecar names the same image and truth-layer files as ``source`` (copy or link them beside
    ``dest`` first: the sidecar is written last, as :func:`write_image` does) and holds ``meta``; with
    ``true_geometry`` it also keeps the true camera and Sun direction under ``meta["truth"]``
    (docs/formats.md), which :meth:`ImageMeta.from_dict` ignores and :func:`read_true_geometry` reads.
    Written atomically.

    Parameters
    ----------
    source : an image or its ``.json`` sidecar (read and checked as :func:`read_meta` does)
    dest : the new sidecar (``NAME.json``; ``NAME`` as in ``source``)
    meta : ImageMeta; its camera must have the image's size
    true_geometry : dict, optional, keyword-only
        ``{"camera": Camera, "sun_direction": (3,) unit vector}``, body frame.

    Returns
    -------
    Path of the written sidecar.

    Raises
    ------
    InputFileError
        For a bad ``source`` sidecar.
    SpcwarpError
        When ``meta`` does not fit the image or ``dest`` is not the sidecar name of the same image.

    Examples
    --------
    >>> import dataclasses, pathlib, shutil, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.images import (ImageMeta, read_meta, read_true_geometry, rewrite_sidecar,
    ...                                sidecar_files, write_image)
    >>> camera = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                         pixel_pitch=1e-5, width=8, height=6)
    >>> meta = ImageMeta(name="Camera_0000", time_s=0.0, camera=camera, sun_direction=[0.0, 0.6, 0.8])
    >>> a, b = pathlib.Path(tempfile.mkdtemp()), pathlib.Path(tempfile.mkdtemp())
    >>> sidecar = write_image(a / "Camera_0000.png", np.zeros((6, 8), np.uint16), meta)
    >>> for name in sidecar_files(sidecar):
    ...     _ = shutil.copy2(a / name, b / name)
    >>> moved = dataclasses.replace(meta, camera=Camera.look_at([0.0, 10.0, 1000.0], [0.0, 0.0, 0.0],
    ...     focal_length=0.1, pixel_pitch=1e-5, width=8, height=6), sigma_position_m=10.0)
    >>> new = rewrite_sidecar(sidecar, b / "Camera_0000.json", moved,
    ...                       true_geometry={"camera": camera, "sun_direction": meta.sun_direction})
    >>> read_meta(new).camera.position.tolist(), read_meta(new).sigma_position_m
    ([0.0, 10.0, 1000.0], 10.0)
    >>> read_true_geometry(new)["camera"].position.tolist()
    [0.0, 0.0, 1000.0]
    """
    src = Path(source)
    dest = Path(dest)
    side = dict(_read_sidecar(src))
    if dest.name != sidecar_path(_image_of(src, side)).name:
        raise SpcwarpError(f"{dest}: the new sidecar must keep the name {sidecar_path(side['image']).name!r}")
    if not isinstance(meta, ImageMeta):
        raise SpcwarpError("meta must be a spcwarp.io.images.ImageMeta")
    if list(side["shape"]) != [meta.camera.height, meta.camera.width]:
        raise SpcwarpError(
            f"{dest}: camera {meta.camera.height}x{meta.camera.width} does not match the image "
            f"(shape {side['shape']})"
        )
    meta_dict = meta.to_dict()
    if true_geometry is not None:
        meta_dict["truth"] = _true_geometry_dict(true_geometry)
    side["meta"] = meta_dict
    try:
        text = json.dumps(side, indent=1, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise SpcwarpError(f"{dest}: image metadata is not JSON-serialisable: {exc}") from None
    write_text(dest, text)
    return dest


def read_true_geometry(path: str | os.PathLike) -> dict | None:
    """The true geometry of an image of a nominal campaign, for scoring only; None for any other image.

    ``spcwarp campaign perturb`` keeps the rendered (true) camera and Sun direction in each sidecar
    under ``meta["truth"]`` while the metadata proper holds the nominal geometry. Estimators read the
    nominal one (:func:`read_meta`); scorers compare it with this. A rendered (unperturbed) image has
    no true geometry apart from its camera: scorers use that camera itself when this returns None.

    Parameters
    ----------
    path : the image file (or its ``.json`` sidecar)

    Returns
    -------
    dict ``{"camera": Camera, "sun_direction": (3,) float64 unit vector}`` (body frame), or None

    Raises
    ------
    InputFileError
        For a bad sidecar or a malformed ``meta["truth"]``.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.io.images import ImageMeta, read_true_geometry, write_image
    >>> camera = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                         pixel_pitch=1e-5, width=8, height=6)
    >>> meta = ImageMeta(name="Camera_0000", time_s=0.0, camera=camera, sun_direction=[0.0, 0.6, 0.8])
    >>> sidecar = write_image(pathlib.Path(tempfile.mkdtemp()) / "Camera_0000.png",
    ...                       np.zeros((6, 8), np.uint16), meta)
    >>> read_true_geometry(sidecar) is None  # a rendered image: its camera is the truth
    True
    """
    path = Path(path)
    side = _read_sidecar(path)
    meta = side["meta"]
    truth = meta.get("truth") if isinstance(meta, dict) else None
    if truth is None:
        return None
    where = str(sidecar_path(path) if path.suffix.lower() != ".json" else path)
    try:
        camera = Camera.from_dict(truth["camera"])
        sun = np.array(truth["sun_direction"], dtype=np.float64).reshape(3)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputFileError(where, f"bad field in 'meta.truth': {exc}") from None
    n = float(np.linalg.norm(sun))
    if not math.isfinite(n) or abs(n - 1.0) > 1e-9:
        raise InputFileError(where, f"'meta.truth.sun_direction' must be a unit vector, got {sun.tolist()}")
    return {"camera": camera, "sun_direction": sun}


def read_campaign_manifest(directory: str | os.PathLike) -> dict:
    """The ``manifest.json`` of a campaign folder (rendered or nominal), checked to be one.

    Parameters
    ----------
    directory : a campaign folder (``spcwarp render --out`` or ``spcwarp campaign perturb --out``)

    Returns
    -------
    dict, the manifest (docs/formats.md)

    Raises
    ------
    InputFileError
        For a missing folder or manifest, a manifest that is not JSON, or one of another ``format``.

    Examples
    --------
    >>> import json, pathlib, tempfile
    >>> from spcwarp.io.images import read_campaign_manifest
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (folder / "manifest.json").write_text(json.dumps({"format": "spcwarp-campaign", "images": []}))
    >>> read_campaign_manifest(folder)["format"]
    'spcwarp-campaign'
    """
    d = Path(directory)
    if not d.is_dir():
        raise InputFileError(str(d), "not a folder (a campaign folder written by spcwarp render)")
    mp = d / CAMPAIGN_MANIFEST_NAME
    if not mp.is_file():
        raise InputFileError(
            str(d), f"no {CAMPAIGN_MANIFEST_NAME}: not a complete spcwarp campaign (spcwarp render --out)"
        )
    try:
        data = json.loads(mp.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise InputFileError(str(mp), "not a text (UTF-8) JSON file") from None
    except json.JSONDecodeError as exc:
        raise InputFileError(str(mp), f"not valid JSON: {exc.msg}", exc.lineno) from None
    if not isinstance(data, dict) or data.get("format") != CAMPAIGN_FORMAT:
        raise InputFileError(
            str(mp), f"not a spcwarp campaign manifest (field 'format' != {CAMPAIGN_FORMAT!r})"
        )
    return data


def _manifest_spin(directory: str | os.PathLike, section: str) -> Spin | None:
    data = read_campaign_manifest(directory)
    part = data.get(section)
    if part is None:
        return None
    where = str(Path(directory) / CAMPAIGN_MANIFEST_NAME)
    if not isinstance(part, dict):
        raise InputFileError(where, f"field {section!r} must be an object")
    rot = part.get("rotation")
    if rot is None:
        return None
    try:
        return Spin.from_dict(rot)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputFileError(where, f"bad field '{section}.rotation': {exc}") from None


def read_campaign_rotation(directory: str | os.PathLike) -> Spin | None:
    """The nominal rotation model of a campaign: what estimators start from (None when not recorded).

    A nominal campaign (``spcwarp campaign perturb``) of a closed body records its nominal spin (the
    true one with the pole error applied) under ``nominal.rotation`` of its manifest. Terrain patches
    and rendered campaigns (whose manifests record no spin) give None.

    Parameters
    ----------
    directory : a campaign folder

    Returns
    -------
    spcwarp.core.spin.Spin or None

    Raises
    ------
    InputFileError
        For a folder that is not a campaign or a malformed rotation.

    Examples
    --------
    >>> import json, pathlib, tempfile
    >>> from spcwarp.io.images import read_campaign_rotation, read_true_rotation
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> manifest = {"format": "spcwarp-campaign",
    ...             "nominal": {"rotation": {"pole": [0.0, 0.0, 1.0], "rate": 1e-4, "phase": 0.0}},
    ...             "truth": {"rotation": {"pole": [0.0, 0.1, 1.0], "rate": 1e-4, "phase": 0.0}}}
    >>> _ = (folder / "manifest.json").write_text(json.dumps(manifest))
    >>> read_campaign_rotation(folder).rate, round(float(read_true_rotation(folder).pole[1]), 4)
    (0.0001, 0.0995)
    """
    return _manifest_spin(directory, "nominal")


def read_true_rotation(directory: str | os.PathLike) -> Spin | None:
    """The true rotation model of a nominal campaign (``truth.rotation`` of its manifest), for scoring only.

    None for terrain patches and rendered campaigns (see also :func:`read_campaign_rotation`).

    Parameters
    ----------
    directory : a campaign folder

    Returns
    -------
    spcwarp.core.spin.Spin or None

    Examples
    --------
    >>> import json, pathlib, tempfile
    >>> from spcwarp.io.images import read_true_rotation
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (folder / "manifest.json").write_text(json.dumps({"format": "spcwarp-campaign"}))
    >>> read_true_rotation(folder) is None  # a rendered campaign records no spin
    True
    """
    return _manifest_spin(directory, "truth")
