"""Nominal geometry for synthetic campaigns: seeded errors on the true cameras and the spin pole.

A real mission knows its spacecraft positions, camera pointing and the body's rotation only roughly;
the geometry solve (docs/method.md section 6, Gaskell et al. 2008, Eq. 6-11) starts from these
*nominal* values and their prior sigmas. For a rendered campaign, whose sidecars hold the exact
geometry, this module makes nominal values with known, seeded errors. Pure float64 numpy: no files
(``spcwarp campaign perturb`` does the folder work, docs/cli.md).

Errors, per image (independent between images, keyed by the seed and the image name):

- pointing: the camera axes turned by a random rotation whose rotation vector has components
  ``N(0, P / sqrt(3))`` (radians), so the RMS rotation angle is ``P``; the boresight itself moves by
  ``P sqrt(2/3)`` RMS (the part of the rotation about the boresight does not move it);
- position: ``W`` moved by a vector with components ``N(0, F range / sqrt(3))``, RMS length
  ``F range`` (``range``: the distance to the surface at the image centre, see :func:`error_range`);
- LIDAR (optional): ``N(0, sigma)`` added to the true range at the principal point.

Both errors are applied in the inertial (stage) frame, ``x_stage = R_true(t) x_body``; the nominal
body frame is that of the nominal spin ``R_nom(t)``: ``x_nominal = R_nom(t)^T x_stage``. The nominal
spin has the true rate and phase and a pole turned by exactly ``D`` degrees in a random direction
(:func:`nominal_spin`), so a pole error turns every nominal camera and Sun direction by
``R_nom(t)^T R_true(t)``. Without a spin (terrain patches) both rotations are the identity and the
errors are applied in the body frame.

The random draws are made in a fixed order (three pointing, three position and one LIDAR normal
deviate per image), so switching LIDAR on or changing ``P`` or ``F`` does not change the direction
of the other errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.spin import Spin
from spcwarp.core.validate import bounded, check_bounds

__all__ = [
    "ImageErrors",
    "PerturbSettings",
    "centre_range",
    "draw_image_errors",
    "error_range",
    "image_rng",
    "nominal_pole",
    "nominal_spin",
    "nominal_view",
    "rotation_angle",
    "rotation_matrix",
]

SEED_RANGE = dict(lo=0, hi=2**53, integer=True)
"""Valid seeds: non-negative integers a float represents exactly (as ``scene make --seed``)."""

_IMAGE_STREAM, _POLE_STREAM = 0, 1


@dataclass(frozen=True)
class PerturbSettings:
    """How large the errors of a nominal campaign are, and their seed.

    Valid ranges are declared on the fields (:func:`spcwarp.core.validate.bounded`) and checked on
    construction; messages name the ``spcwarp campaign perturb`` option.

    Attributes
    ----------
    pointing_mrad : float, milliradians, in [0, 1000]; default 0
        RMS rotation angle of the nominal camera axes (``P``); the prior ``sigma_pointing_rad`` is
        ``P / 1000``.
    position_frac : float in [0, 1]; default 0
        RMS 3-D position error as a fraction of the range at the image centre (``F``); the prior
        ``sigma_position_m`` is ``F * range``.
    pole_deg : float, degrees, in [0, 180]; default 0
        Angle between the true and the nominal spin pole (exact; random direction). Closed bodies only.
    seed : int in [0, 2**53]; default 0
        Seeds every draw: the same seed gives the same nominal campaign.
    lidar_sigma_m : float, metres, in [0, 1e9]; default 0
        Noise of a LIDAR-like range at the principal point; 0 = no LIDAR ranges.

    Examples
    --------
    >>> from spcwarp.geometry.perturb import PerturbSettings
    >>> s = PerturbSettings(pointing_mrad=1.0, position_frac=0.01, seed=3)
    >>> s.pointing_mrad, s.pole_deg, s.to_dict()["seed"]
    (1.0, 0.0, 3)
    >>> PerturbSettings(pointing_mrad=-1.0)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --pointing-mrad: must be a number in [0, 1000], got -1.0
    """

    pointing_mrad: float = bounded(
        0.0,
        lo=0.0,
        hi=1000.0,
        doc="RMS pointing error (rotation angle)",
        option="--pointing-mrad",
        unit="mrad",
    )
    position_frac: float = bounded(
        0.0, lo=0.0, hi=1.0, doc="RMS position error, a fraction of the range", option="--position-frac"
    )
    pole_deg: float = bounded(
        0.0,
        lo=0.0,
        hi=180.0,
        doc="spin pole error (closed bodies), exact angle",
        option="--pole-deg",
        unit="deg",
    )
    seed: int = bounded(0, doc="random seed", option="--seed", **SEED_RANGE)
    lidar_sigma_m: float = bounded(
        0.0, lo=0.0, hi=1e9, doc="LIDAR range noise; 0 = no LIDAR ranges", option="--lidar-sigma", unit="m"
    )

    def __post_init__(self) -> None:
        check_bounds(self)
        for name in ("pointing_mrad", "position_frac", "pole_deg", "lidar_sigma_m"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "seed", int(self.seed))

    @property
    def pointing_rad(self) -> float:
        """RMS pointing error, radians (the prior ``sigma_pointing_rad``)."""
        return self.pointing_mrad / 1000.0

    def to_dict(self) -> dict:
        """JSON-ready dict (the manifest's ``nominal`` section uses these names)."""
        return {
            "pointing_mrad": self.pointing_mrad,
            "position_frac": self.position_frac,
            "pole_deg": self.pole_deg,
            "seed": self.seed,
            "lidar_sigma_m": self.lidar_sigma_m,
        }


@dataclass(frozen=True)
class ImageErrors:
    """The errors drawn for one image.

    Attributes
    ----------
    rotation_vector : (3,) float64, radians, inertial frame
        The pointing error: camera axes ``c_n -> Q c_n``, ``Q = rotation_matrix(rotation_vector)``.
    position_offset_m : (3,) float64, metres, inertial frame
        Added to the true spacecraft position.
    lidar_noise_m : float, metres
        Added to the true LIDAR range (0 without LIDAR).
    range_m : float, metres
        The range that scaled the position error (:func:`error_range`).

    Examples
    --------
    >>> from spcwarp.geometry.perturb import PerturbSettings, draw_image_errors
    >>> e = draw_image_errors(PerturbSettings(position_frac=0.1), "Camera_0000", 50.0)
    >>> e.range_m, e.rotation_vector.tolist()  # no pointing error asked for
    (50.0, [0.0, 0.0, 0.0])
    """

    rotation_vector: np.ndarray
    position_offset_m: np.ndarray
    lidar_noise_m: float
    range_m: float


def rotation_matrix(rotation_vector: np.ndarray) -> np.ndarray:
    """(3, 3) rotation by ``|v|`` radians about ``v / |v|`` (right-handed; Rodrigues' formula).

    Parameters
    ----------
    rotation_vector : (3,) float, radians

    Returns
    -------
    (3, 3) float64 proper rotation ``Q`` (column vectors: ``x' = Q @ x``)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.geometry.perturb import rotation_matrix
    >>> np.round(rotation_matrix([0.0, 0.0, np.pi / 2]) @ [1.0, 0.0, 0.0], 12).tolist()
    [0.0, 1.0, 0.0]
    """
    v = np.asarray(rotation_vector, dtype=np.float64).reshape(3)
    angle = float(np.linalg.norm(v))
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    if angle < 1e-8:  # series: exact to rounding for tiny angles
        return np.eye(3) + k + 0.5 * (k @ k)
    k = k / angle
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def rotation_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (radians, in [0, pi]) of the rotation between two rotation matrices (camera axes).

    Parameters
    ----------
    a, b : (3, 3) float, rotations (for example ``Camera.axes`` of a true and a nominal camera)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.geometry.perturb import rotation_angle, rotation_matrix
    >>> round(rotation_angle(np.eye(3), rotation_matrix([0.0, 3e-3, 4e-3])), 12)
    0.005
    """
    r = np.asarray(a, dtype=np.float64) @ np.asarray(b, dtype=np.float64).T
    # the skew part gives small angles to full precision, the trace large ones
    s = 0.5 * float(np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]))
    c = 0.5 * (float(np.trace(r)) - 1.0)
    return math.atan2(s, c)


def image_rng(seed: int, name: str) -> np.random.Generator:
    """The random generator of one image: keyed by the seed and the image name (independent images).

    Examples
    --------
    >>> from spcwarp.geometry.perturb import image_rng
    >>> a, b = image_rng(0, "Camera_0000").normal(), image_rng(0, "Camera_0001").normal()
    >>> a == image_rng(0, "Camera_0000").normal(), a == b
    (True, False)
    """
    key = int.from_bytes(b"\x01" + str(name).encode("utf-8"), "little")
    return np.random.default_rng([int(seed), _IMAGE_STREAM, key])


def centre_range(range_layer: np.ndarray, principal_point: tuple[float, float]) -> float:
    """The range at the principal point from a truth ``range`` layer (NaN when it sees no surface).

    Bilinear between the four pixel centres around ``(s0, l0)`` (array position
    ``(s0 - 0.5, l0 - 0.5)``, docs/conventions.md) when all four hit the surface, else the pixel that
    holds the principal point, else NaN.

    Parameters
    ----------
    range_layer : (H, W) float, metres, NaN off the body
    principal_point : (s0, l0), continuous pixels

    Returns
    -------
    float, metres, or NaN

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.geometry.perturb import centre_range
    >>> layer = np.array([[10.0, 20.0], [30.0, 40.0]])
    >>> centre_range(layer, (1.0, 1.0)), centre_range(layer, (0.5, 0.5))
    (25.0, 10.0)
    >>> centre_range(np.full((2, 2), np.nan), (1.0, 1.0))
    nan
    """
    r = np.asarray(range_layer, dtype=np.float64)
    if r.ndim != 2 or r.size == 0:
        raise SpcwarpError(f"range layer must be a 2-D array, got shape {r.shape}")
    h, w = r.shape
    x, y = float(principal_point[0]) - 0.5, float(principal_point[1]) - 0.5
    x0, y0 = math.floor(x), math.floor(y)
    fx, fy = x - x0, y - y0
    cols = [min(max(c, 0), w - 1) for c in (x0, x0 + 1)]
    rows = [min(max(c, 0), h - 1) for c in (y0, y0 + 1)]
    quad = r[np.ix_(rows, cols)]
    if np.all(np.isfinite(quad)):
        top = quad[0, 0] * (1 - fx) + quad[0, 1] * fx
        bottom = quad[1, 0] * (1 - fx) + quad[1, 1] * fx
        return float(top * (1 - fy) + bottom * fy)
    row = min(max(math.floor(principal_point[1]), 0), h - 1)
    col = min(max(math.floor(principal_point[0]), 0), w - 1)
    v = float(r[row, col])
    return v if math.isfinite(v) else math.nan


def error_range(camera: Camera, range_layer: np.ndarray | None = None) -> float:
    """The range that scales an image's position error: the surface at the image centre, or the origin.

    Parameters
    ----------
    camera : Camera, the true camera (body frame)
    range_layer : (H, W) float, metres, optional; the image's truth ``range`` layer

    Returns
    -------
    float, metres: :func:`centre_range` at the principal point when the layer is given and sees the
    surface there, else the distance from ``W`` to the body-frame origin.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.geometry.perturb import error_range
    >>> cam = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
    ...                      width=4, height=4)
    >>> error_range(cam), error_range(cam, np.full((4, 4), 990.0))
    (1000.0, 990.0)
    """
    if range_layer is not None:
        r = centre_range(range_layer, camera.principal_point)
        if math.isfinite(r) and r > 0:
            return r
    return float(np.linalg.norm(camera.position))


def draw_image_errors(settings: PerturbSettings, name: str, range_m: float) -> ImageErrors:
    """The seeded errors of one image (see the module docstring for their laws).

    Parameters
    ----------
    settings : PerturbSettings
    name : str, the image name (keys the image's generator, :func:`image_rng`)
    range_m : float, metres, > 0: scales the position error (:func:`error_range`)

    Returns
    -------
    ImageErrors

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.geometry.perturb import PerturbSettings, draw_image_errors
    >>> s = PerturbSettings(pointing_mrad=2.0, position_frac=0.01, seed=1)
    >>> e = draw_image_errors(s, "Camera_0000", 1000.0)
    >>> e.rotation_vector.shape, e.lidar_noise_m  # no LIDAR asked for
    ((3,), 0.0)
    >>> bool(np.array_equal(e.position_offset_m, draw_image_errors(s, "Camera_0000", 1000.0).position_offset_m))
    True
    """
    range_m = float(range_m)
    if not (math.isfinite(range_m) and range_m > 0):
        raise SpcwarpError(f"image {name!r}: range must be a positive number of metres, got {range_m}")
    rng = image_rng(settings.seed, name)
    z = rng.standard_normal(7)
    rot = z[0:3] * (settings.pointing_rad / math.sqrt(3.0)) + 0.0  # + 0.0: no -0.0 for zero errors
    dpos = z[3:6] * (settings.position_frac * range_m / math.sqrt(3.0)) + 0.0
    lidar = float(z[6]) * settings.lidar_sigma_m if settings.lidar_sigma_m > 0 else 0.0
    return ImageErrors(rotation_vector=rot, position_offset_m=dpos, lidar_noise_m=lidar, range_m=range_m)


def nominal_pole(pole: np.ndarray, angle_deg: float, rng: np.random.Generator) -> np.ndarray:
    """A unit vector at exactly ``angle_deg`` from ``pole``, in a uniformly random direction around it.

    Parameters
    ----------
    pole : (3,) float, the true pole (normalised here)
    angle_deg : float, degrees
    rng : numpy Generator (one uniform draw)

    Returns
    -------
    (3,) float64 unit vector

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.geometry.perturb import nominal_pole
    >>> p = nominal_pole([0.0, 0.0, 1.0], 5.0, np.random.default_rng(0))
    >>> round(float(np.degrees(np.arccos(p[2]))), 9), round(float(np.linalg.norm(p)), 12)
    (5.0, 1.0)
    """
    z = np.asarray(pole, dtype=np.float64).reshape(3)
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(z, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(z, e1)
    az = float(rng.uniform(0.0, 2.0 * math.pi))
    d = math.radians(float(angle_deg))
    p = math.cos(d) * z + math.sin(d) * (math.cos(az) * e1 + math.sin(az) * e2)
    return p / np.linalg.norm(p)


def nominal_spin(spin: Spin, settings: PerturbSettings) -> Spin:
    """The nominal rotation: ``spin`` with its pole turned by ``settings.pole_deg`` (same rate and phase).

    The direction of the pole error is seeded by ``settings.seed`` alone (one draw per campaign).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.spin import Spin
    >>> from spcwarp.geometry.perturb import PerturbSettings, nominal_spin
    >>> true = Spin.from_ra_dec(90.0, -67.0, period_s=12.132 * 3600.0)
    >>> nom = nominal_spin(true, PerturbSettings(pole_deg=2.0, seed=5))
    >>> round(float(np.degrees(np.arccos(nom.pole @ true.pole))), 9), nom.rate == true.rate
    (2.0, True)
    """
    if settings.pole_deg == 0.0:
        return Spin(spin.pole.copy(), spin.rate, spin.phase)
    rng = np.random.default_rng([settings.seed, _POLE_STREAM])
    return Spin(nominal_pole(spin.pole, settings.pole_deg, rng), spin.rate, spin.phase)


def nominal_view(
    camera: Camera,
    sun_direction: np.ndarray,
    time_s: float,
    errors: ImageErrors | None = None,
    *,
    spin: Spin | None = None,
    nominal: Spin | None = None,
) -> tuple[Camera, np.ndarray]:
    """The nominal camera and Sun direction of one image, body frame of the nominal spin.

    ``W_stage = R_true(t) W + dW``, ``c_n,stage = Q R_true(t) c_n``; then
    ``W_nom = R_nom(t)^T W_stage``, ``c_n,nom = R_nom(t)^T c_n,stage`` and
    ``s_nom = R_nom(t)^T R_true(t) s`` (``Q``, ``dW``: the image's errors; ``R``: :meth:`Spin.rotation`).

    Parameters
    ----------
    camera : Camera, the true camera (body frame)
    sun_direction : (3,) float, the true unit Sun direction (body frame)
    time_s : float, seconds, the image time
    errors : ImageErrors, optional; None = no position or pointing error
    spin : Spin, optional, keyword-only; the true rotation (None: identity, a terrain patch)
    nominal : Spin, optional, keyword-only; the nominal rotation (None: ``spin``)

    Returns
    -------
    camera : Camera, the nominal camera (lens and size unchanged)
    sun_direction : (3,) float64 unit vector

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.geometry.perturb import ImageErrors, nominal_view
    >>> cam = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
    ...                      width=4, height=4)
    >>> e = ImageErrors(np.zeros(3), np.array([3.0, 0.0, 4.0]), 0.0, 1000.0)
    >>> nom, sun = nominal_view(cam, [0.0, 0.6, 0.8], 0.0, e)
    >>> nom.position.tolist(), sun.tolist()
    ([3.0, 0.0, 1004.0], [0.0, 0.6, 0.8])
    """
    r_true = np.eye(3) if spin is None else spin.rotation(time_s)
    nom = nominal if nominal is not None else spin
    r_nom = np.eye(3) if nom is None else nom.rotation(time_s)
    w = r_true @ camera.position
    axes = camera.axes @ r_true.T  # rows c_n in the stage frame
    if errors is not None:
        w = w + np.asarray(errors.position_offset_m, dtype=np.float64).reshape(3)
        q = rotation_matrix(errors.rotation_vector)
        axes = axes @ q.T
    w_nom = r_nom.T @ w
    axes_nom = axes @ r_nom
    # re-orthonormalise (rounding of the products only): keeps Camera's rotation check far away
    u, _, vt = np.linalg.svd(axes_nom)
    axes_nom = u @ vt
    sun = r_nom.T @ (r_true @ np.asarray(sun_direction, dtype=np.float64).reshape(3))
    sun = sun / np.linalg.norm(sun)
    new = replace(camera, position=w_nom, axes=axes_nom)
    return new, sun
