"""Geometry solves (docs/method.md section 6, Eq. 6-11): a float64 bundle adjustment of image states,
landmark positions and the rotation model from landmark image locations.

Unknowns
--------
- per image (Eq. 6): a position correction ``dp`` (3, metres) and a small rotation ``dtheta``
  (3, radians) of the camera axes, ``c_i -> c_i + dtheta x c_i``, both in the **correction frame**:
  the inertial (stage) frame when the problem has a rotation model, else the body frame;
- per landmark (Eq. 7): a position correction (3, metres, body frame);
- with a rotation model and ``SolveSettings.solve_rotation`` (Eq. 8-11): pole right ascension and
  declination (rad), spin rate (rad/s) and phase (rad).

With a rotation model ``R(t) = R_pole Rz(phase + rate t)`` (:class:`spcwarp.core.spin.Spin`), an
image's physical state is inertial: position ``p = R(t) W``, axes ``A_in = A R(t)^T``; the body-frame
camera under the estimated rotation is ``W = R(t)^T p``, ``A = A_in R(t)``. A change of the rotation
moves the body-frame cameras of all images in a pattern the per-image priors resist, which is what
makes the rotation separable from the image states. Without a rotation model (a terrain patch) the
body frame is taken as inertial.

Cameras may carry a K-matrix and SPC / Brown-Conrady distortion (docs/camera.md): the projection and
its Jacobians then follow that chain exactly (float64); the plain pinhole keeps Eq. 1 as it was.

Observations are measured ``(sample, line)`` locations ``y`` of landmarks with information matrices
``M`` (1/px^2); a limb observation has rank-1 ``M = n n^T / sigma^2``. Further terms: priors towards
the nominal image states and landmark positions, ties between image positions, overlaps between
landmarks, ranges from the camera to a landmark's tangent plane, and an optional rotation prior.

Each Gauss-Newton step linearises every observation on the device (two float64 Warp kernels in
:mod:`spcwarp.kernels.geometry.solve`: residual and Jacobians, then normal-equation blocks), adds the
other terms on the host, eliminates the landmarks (Schur complement, Eq. 9-11 extended to the image
states) and solves the reduced dense system of size ``6 n_images + 4`` by Cholesky. The float64
numpy reference of the linearisation and a dense solve without Schur are in
:mod:`spcwarp.geometry.reference`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import warp as wp
from scipy.spatial.transform import Rotation

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.jsonsafe import sanitize
from spcwarp.core.runtime import init, resolve_device
from spcwarp.core.spin import Spin
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.kernels.core import camera as kcam
from spcwarp.kernels.geometry import solve as ksolve

# ---------------------------------------------------------------------------------------------------
# flags
# ---------------------------------------------------------------------------------------------------

FLAG_FEW_OBSERVATIONS = 1
"""Image or landmark not estimated: too few landmarks (image) or images (landmark); it keeps its prior."""
FLAG_ILL_CONDITIONED = 2
"""Image or landmark not estimated: its normal block is (nearly) singular; it keeps its prior."""
FLAG_OUTLIERS = 4
"""Some of the observations of this image or landmark were rejected as outliers (it is still solved)."""
FLAG_NAMES = {
    FLAG_FEW_OBSERVATIONS: "few_observations",
    FLAG_ILL_CONDITIONED: "ill_conditioned",
    FLAG_OUTLIERS: "outliers_rejected",
}
"""Names of the image / landmark flag bits."""

OBS_OUTLIER = 1
"""Observation rejected: its residual exceeded the outlier threshold."""
OBS_BEHIND_CAMERA = 2
"""Observation unused: the landmark is behind the camera (at the start or at the end), or beyond a fold of
the camera's lens model (where ``Camera.project`` is NaN, docs/camera.md)."""
OBS_FROZEN = 4
"""Observation unused: its image or landmark is not estimated for lack of data (flagged there)."""
OBS_NO_INFORMATION = 8
"""Observation unused: its information matrix is zero."""
OBS_FLAG_NAMES = {
    OBS_OUTLIER: "outlier",
    OBS_BEHIND_CAMERA: "behind_camera",
    OBS_FROZEN: "frozen",
    OBS_NO_INFORMATION: "no_information",
}
"""Names of the per-observation flag bits."""

_COND_LIMIT = 1e-10
"""Relative smallest eigenvalue below which a landmark 3 x 3 or image 6 x 6 block counts as singular."""
_PIVOT_LIMIT = 1e-14
"""Smallest Cholesky pivot of the unit-diagonal reduced system accepted as non-singular."""
_CHUNK = 4_000_000
"""Elements of the dense temporaries of the Schur elimination (32 MB of float64)."""
_DENSE_W = 0.02
"""Fill of the image-landmark coupling above which the Schur products use dense chunks."""


def flag_names(flags: int, names: dict[int, str] | None = None) -> list[str]:
    """Names of the bits set in ``flags`` (image/landmark flags by default, or ``OBS_FLAG_NAMES``).

    Parameters
    ----------
    flags : int, a bit field of ``FLAG_*`` (or ``OBS_*``) values
    names : dict of int to str, optional; the bit names (default ``FLAG_NAMES``)

    Returns
    -------
    list of str, in increasing bit order

    References
    ----------
    Gaskell et al. (2008), Eq. 6-11 (the flags of the geometry solves).

    Examples
    --------
    >>> from spcwarp.geometry.solve import OBS_FLAG_NAMES, flag_names
    >>> flag_names(5), flag_names(2, OBS_FLAG_NAMES)
    (['few_observations', 'outliers_rejected'], ['behind_camera'])
    """
    names = FLAG_NAMES if names is None else names
    return [name for bit, name in sorted(names.items()) if int(flags) & bit]


# ---------------------------------------------------------------------------------------------------
# input validation helpers
# ---------------------------------------------------------------------------------------------------


def _floats(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        raise SpcwarpError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise SpcwarpError(f"{name} must be finite")
    return a.copy()


def _sigmas(name: str, value: Any, n: int, *, allow_inf: bool = True) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise SpcwarpError(f"{name} must be a number or have shape ({n},), got {a.shape}")
    bad = np.isnan(a) | (a <= 0) | (~np.isfinite(a) if not allow_inf else False)
    if np.any(bad):
        what = "positive (inf: no prior)" if allow_inf else "positive and finite"
        raise SpcwarpError(f"{name} must be {what}; entry {int(np.argmax(bad))} is {a[np.argmax(bad)]!r}")
    return a.copy()


def _indices(name: str, value: Any, n: int, limit: int, what: str) -> np.ndarray:
    a = np.asarray(value)
    if a.shape != (n,):
        raise SpcwarpError(f"{name} must have shape ({n},), got {a.shape}")
    if n and (not np.issubdtype(a.dtype, np.integer)):
        if not np.all(np.isfinite(a.astype(np.float64))) or np.any(a != np.round(a)):
            raise SpcwarpError(f"{name} must hold integer {what} indices")
    a = a.astype(np.int64)
    if n and (a.min() < 0 or a.max() >= limit):
        raise SpcwarpError(f"{name} must hold {what} indices in [0, {limit - 1}]")
    return a


def _unit_rows(name: str, value: Any, n: int) -> np.ndarray:
    a = _floats(name, value, (n, 3))
    norm = np.linalg.norm(a, axis=1) if n else np.zeros(0)
    if np.any(norm == 0):
        raise SpcwarpError(f"{name} must hold non-zero vectors")
    return a / norm[:, None] if n else a


# ---------------------------------------------------------------------------------------------------
# problem terms
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ties:
    """Known position differences between images (the dynamical term of Eq. 6).

    Residual ``delta - (p_j - p_i)`` per tie, 3 components of standard deviation ``sigma``.

    Attributes
    ----------
    image_i, image_j : (n,) int, image indices
    delta_m : (n, 3) float64, metres
        ``p_j - p_i`` in the correction frame: the inertial (stage) frame when the problem has a
        rotation model, else the body frame.
    sigma_m : (n,) float64 or float or None, metres
        Per-component standard deviation; None: ``SolveSettings.tie_sigma_m`` (which, when set,
        replaces these values in any case).

    References
    ----------
    Gaskell et al. (2008), Eq. 6.

    Examples
    --------
    >>> from spcwarp.geometry.solve import Ties
    >>> t = Ties([0, 1], [1, 2], [[10.0, 0.0, 0.0], [10.0, 0.0, 0.0]], 0.5)
    >>> len(t), t.sigma_m.tolist()
    (2, [0.5, 0.5])
    """

    image_i: np.ndarray
    image_j: np.ndarray
    delta_m: np.ndarray
    sigma_m: np.ndarray | float | None = None

    def __post_init__(self) -> None:
        n = int(np.asarray(self.image_i).reshape(-1).shape[0])
        object.__setattr__(self, "image_i", np.asarray(self.image_i).reshape(-1))
        object.__setattr__(self, "image_j", np.asarray(self.image_j).reshape(-1))
        object.__setattr__(self, "delta_m", _floats("ties.delta_m", self.delta_m, (n, 3)))
        if self.sigma_m is not None:
            object.__setattr__(self, "sigma_m", _sigmas("ties.sigma_m", self.sigma_m, n, allow_inf=False))

    def __len__(self) -> int:
        return int(self.image_i.shape[0])


@dataclass(frozen=True)
class Overlaps:
    """Measured offsets between overlapping landmarks (the overlap term of Eq. 7).

    Model ``n . (X_j - X_k) = offset`` per term, of standard deviation ``sigma``.

    Attributes
    ----------
    landmark_j, landmark_k : (n,) int, landmark indices
    normal : (n, 3) float64, body frame (normalised on creation)
    offset_m : (n,) float64, metres
    sigma_m : (n,) float64 or float, metres

    References
    ----------
    Gaskell et al. (2008), Eq. 7.

    Examples
    --------
    >>> from spcwarp.geometry.solve import Overlaps
    >>> o = Overlaps([0], [1], [[0.0, 0.0, 2.0]], [0.3], 0.1)
    >>> o.normal.tolist(), len(o)
    ([[0.0, 0.0, 1.0]], 1)
    """

    landmark_j: np.ndarray
    landmark_k: np.ndarray
    normal: np.ndarray
    offset_m: np.ndarray
    sigma_m: np.ndarray | float

    def __post_init__(self) -> None:
        n = int(np.asarray(self.landmark_j).reshape(-1).shape[0])
        object.__setattr__(self, "landmark_j", np.asarray(self.landmark_j).reshape(-1))
        object.__setattr__(self, "landmark_k", np.asarray(self.landmark_k).reshape(-1))
        object.__setattr__(self, "normal", _unit_rows("overlaps.normal", self.normal, n))
        object.__setattr__(self, "offset_m", _floats("overlaps.offset_m", self.offset_m, (n,)))
        object.__setattr__(self, "sigma_m", _sigmas("overlaps.sigma_m", self.sigma_m, n, allow_inf=False))

    def __len__(self) -> int:
        return int(self.landmark_j.shape[0])


@dataclass(frozen=True)
class Ranges:
    """Ranges (LIDAR-like) from an image's camera to a landmark's tangent plane along the boresight.

    Model ``r = n . (X - W) / (n . c3)`` (body frame: landmark ``X``, camera position ``W``,
    boresight ``c3``, landmark normal ``n``), of standard deviation ``sigma``. Ranges fix the scale
    that images alone leave free.

    Attributes
    ----------
    image : (n,) int; landmark : (n,) int
    normal : (n, 3) float64, body frame (normalised on creation)
    range_m : (n,) float64, metres
    sigma_m : (n,) float64 or float, metres

    References
    ----------
    Gaskell et al. (2008), "Geometry estimation" (scale from ranges).

    Examples
    --------
    >>> from spcwarp.geometry.solve import Ranges
    >>> r = Ranges([0], [3], [[0.0, 0.0, 1.0]], [5000.0], 1.0)
    >>> len(r), r.range_m.tolist()
    (1, [5000.0])
    """

    image: np.ndarray
    landmark: np.ndarray
    normal: np.ndarray
    range_m: np.ndarray
    sigma_m: np.ndarray | float

    def __post_init__(self) -> None:
        n = int(np.asarray(self.image).reshape(-1).shape[0])
        object.__setattr__(self, "image", np.asarray(self.image).reshape(-1))
        object.__setattr__(self, "landmark", np.asarray(self.landmark).reshape(-1))
        object.__setattr__(self, "normal", _unit_rows("ranges.normal", self.normal, n))
        object.__setattr__(self, "range_m", _floats("ranges.range_m", self.range_m, (n,)))
        object.__setattr__(self, "sigma_m", _sigmas("ranges.sigma_m", self.sigma_m, n, allow_inf=False))

    def __len__(self) -> int:
        return int(self.image.shape[0])


@dataclass(frozen=True)
class GeometryProblem:
    """Inputs of :func:`solve_geometry`: images, landmarks, observations and constraints, float64.

    Attributes
    ----------
    cameras : sequence of n_img :class:`~spcwarp.core.camera.Camera`
        Current body-frame cameras (under the nominal ``rotation`` when one is given): the start.
    times_s : (n_img,) float64, seconds
        Image times (used with a rotation model).
    sigma_position_m : (n_img,) float64 or float, metres
        Prior standard deviation of each position component (SPC's SIGMA_VSO); ``inf``: no prior.
    sigma_pointing_rad : (n_img,) float64 or float, radians
        Prior standard deviation of each pointing angle (SPC's SIGMA_PTG); ``inf``: no prior.
    landmarks : (n_lm, 3) float64, metres, body frame
        Current landmark positions: the start, and the centre of their priors.
    landmark_sigma_m : (n_lm,) float64 or float, metres
        Prior standard deviation towards the current position; ``inf``: free.
    obs_image, obs_landmark : (n_obs,) int
        Image and landmark of each observation.
    obs_pixel : (n_obs, 2) float64, pixels
        Measured (sample, line) of the landmark in the image.
    obs_information : (n_obs, 2, 2) or (2, 2) float64, 1/px^2
        Inverse covariance of each measurement, symmetric positive semi-definite; rank 1 for a limb
        observation (``n n^T / sigma^2`` along the limb normal ``n``); zero: unused.
    prior_cameras : sequence of Camera or None
        Nominal states the priors pull towards (same frame as ``cameras``); default ``cameras``.
    ties : :class:`Ties` or None
    overlaps : :class:`Overlaps` or None
    ranges : :class:`Ranges` or None
    rotation : :class:`~spcwarp.core.spin.Spin` or None
        Nominal rotation model; None for a terrain patch (body frame = inertial frame).
    rotation_sigma : (4,) float64 or None
        Prior standard deviations of (pole RA rad, pole Dec rad, rate rad/s, phase rad) towards
        ``rotation``; ``inf`` entries or None: no prior.

    References
    ----------
    Gaskell et al. (2008), Eq. 6-11.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.geometry.solve import GeometryProblem
    >>> cam = Camera.look_at([0.0, 0.0, 5000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                      pixel_pitch=1e-5, width=1024, height=1024)
    >>> X = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]])
    >>> p = GeometryProblem([cam], [0.0], 25.0, 1e-3, X, np.inf, [0, 0], [0, 1],
    ...                     cam.project(X)[:, :2], np.eye(2))
    >>> p.n_images, p.n_landmarks, p.n_observations, p.obs_information.shape
    (1, 2, 2, (2, 2, 2))
    """

    cameras: Sequence[Camera]
    times_s: np.ndarray
    sigma_position_m: np.ndarray | float
    sigma_pointing_rad: np.ndarray | float
    landmarks: np.ndarray
    landmark_sigma_m: np.ndarray | float
    obs_image: np.ndarray
    obs_landmark: np.ndarray
    obs_pixel: np.ndarray
    obs_information: np.ndarray
    prior_cameras: Sequence[Camera] | None = None
    ties: Ties | None = None
    overlaps: Overlaps | None = None
    ranges: Ranges | None = None
    rotation: Spin | None = None
    rotation_sigma: np.ndarray | None = None

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        if not all(isinstance(c, Camera) for c in cams):
            raise SpcwarpError("cameras must be spcwarp.core.camera.Camera objects")
        n_img = len(cams)
        priors = cams if self.prior_cameras is None else tuple(self.prior_cameras)
        if len(priors) != n_img or not all(isinstance(c, Camera) for c in priors):
            raise SpcwarpError(f"prior_cameras must be {n_img} Camera objects, one per image")
        object.__setattr__(self, "cameras", cams)
        object.__setattr__(self, "prior_cameras", priors)
        object.__setattr__(self, "times_s", _floats("times_s", self.times_s, (n_img,)))
        object.__setattr__(
            self, "sigma_position_m", _sigmas("sigma_position_m", self.sigma_position_m, n_img)
        )
        object.__setattr__(
            self, "sigma_pointing_rad", _sigmas("sigma_pointing_rad", self.sigma_pointing_rad, n_img)
        )
        lm = np.asarray(self.landmarks, dtype=np.float64)
        if lm.ndim != 2 or lm.shape[1] != 3:
            raise SpcwarpError(f"landmarks must have shape (n_lm, 3), got {lm.shape}")
        n_lm = lm.shape[0]
        object.__setattr__(self, "landmarks", _floats("landmarks", lm, (n_lm, 3)))
        object.__setattr__(self, "landmark_sigma_m", _sigmas("landmark_sigma_m", self.landmark_sigma_m, n_lm))
        n_obs = int(np.asarray(self.obs_image).reshape(-1).shape[0])
        object.__setattr__(self, "obs_image", _indices("obs_image", self.obs_image, n_obs, n_img, "image"))
        object.__setattr__(
            self, "obs_landmark", _indices("obs_landmark", self.obs_landmark, n_obs, n_lm, "landmark")
        )
        object.__setattr__(self, "obs_pixel", _floats("obs_pixel", self.obs_pixel, (n_obs, 2)))
        info = np.asarray(self.obs_information, dtype=np.float64)
        if info.shape == (2, 2):
            info = np.broadcast_to(info, (n_obs, 2, 2))
        info = _floats("obs_information", info, (n_obs, 2, 2))
        scale = np.abs(info).reshape(n_obs, 4).max(axis=1) if n_obs else np.zeros(0)
        if np.any(np.abs(info[:, 0, 1] - info[:, 1, 0]) > 1e-9 * scale):
            raise SpcwarpError("obs_information must be symmetric")
        info = 0.5 * (info + np.swapaxes(info, 1, 2))
        if n_obs and np.any(np.linalg.eigvalsh(info)[:, 0] < -1e-9 * scale):
            raise SpcwarpError("obs_information must be positive semi-definite")
        object.__setattr__(self, "obs_information", info)
        if self.ties is not None:
            if not isinstance(self.ties, Ties):
                raise SpcwarpError("ties must be a Ties object")
            _indices("ties.image_i", self.ties.image_i, len(self.ties), n_img, "image")
            _indices("ties.image_j", self.ties.image_j, len(self.ties), n_img, "image")
        if self.overlaps is not None:
            if not isinstance(self.overlaps, Overlaps):
                raise SpcwarpError("overlaps must be an Overlaps object")
            _indices("overlaps.landmark_j", self.overlaps.landmark_j, len(self.overlaps), n_lm, "landmark")
            _indices("overlaps.landmark_k", self.overlaps.landmark_k, len(self.overlaps), n_lm, "landmark")
        if self.ranges is not None:
            if not isinstance(self.ranges, Ranges):
                raise SpcwarpError("ranges must be a Ranges object")
            _indices("ranges.image", self.ranges.image, len(self.ranges), n_img, "image")
            _indices("ranges.landmark", self.ranges.landmark, len(self.ranges), n_lm, "landmark")
        if self.rotation is not None and not isinstance(self.rotation, Spin):
            raise SpcwarpError("rotation must be a spcwarp.core.spin.Spin or None")
        if self.rotation_sigma is not None:
            object.__setattr__(self, "rotation_sigma", _sigmas("rotation_sigma", self.rotation_sigma, 4))

    @property
    def n_images(self) -> int:
        """Number of images."""
        return len(self.cameras)

    @property
    def n_landmarks(self) -> int:
        """Number of landmarks."""
        return int(self.landmarks.shape[0])

    @property
    def n_observations(self) -> int:
        """Number of observations."""
        return int(self.obs_image.shape[0])


@dataclass(frozen=True)
class SolveSettings:
    """Settings of :func:`solve_geometry`.

    Numeric fields carry their valid ranges (:func:`spcwarp.core.validate.bounded`, checked on creation).

    Attributes
    ----------
    max_iterations : int
        Gauss-Newton steps per solve (a solve is repeated after each outlier rejection).
    tolerance : float
        Converged when the last step changed no residual by more than this: observations in pixels,
        the other terms (priors, ties, overlaps, ranges) in units of their sigma.
    outlier_px : float or None, pixels
        Reject an observation whose residual along its measured directions (``|r|``; the component
        along the limb normal for a rank-1 observation) exceeds this after a solve; None: off.
    outlier_sigma : float or None
        Reject an observation whose normalised residual ``sqrt(r^T M r)`` exceeds this; None: off.
    max_rejection_rounds : int
        Outlier rejection rounds; each rejects the observations above the threshold and above half
        the worst score, at most one per landmark (the worst), then solves again; 0: no rejection.
    min_observations_per_landmark : int
        A landmark seen in fewer distinct images (ranges and overlaps count one each) is not
        estimated: it keeps its prior and is flagged ``FLAG_FEW_OBSERVATIONS``.
    min_landmarks_per_image : int
        An image with fewer distinct landmarks is not estimated: it keeps its prior, flagged.
    solve_rotation, solve_landmarks, solve_images : bool
        Which unknowns are estimated (the others stay at their current values).
    scale_covariance : bool
        Multiply the covariances by the a-posteriori variance factor chi2 / dof when dof > 0.
    tie_sigma_m : float or None, metres
        When set, the standard deviation of every tie component (replacing ``Ties.sigma_m``).

    References
    ----------
    Gaskell et al. (2008), Eq. 6-11.

    Examples
    --------
    >>> from spcwarp.geometry.solve import SolveSettings
    >>> SolveSettings(max_iterations=5).outlier_px
    3.0
    >>> SolveSettings(outlier_px=-1.0)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --outlier-px: must be a number in (0, 1e+09], got -1.0
    """

    max_iterations: int = bounded(10, lo=1, hi=1000, integer=True, doc="Gauss-Newton steps per solve")
    tolerance: float = bounded(
        1e-6, lo=0.0, lo_open=True, hi=1e3, doc="largest residual change of a converged step", unit="px"
    )
    outlier_px: float | None = bounded(
        3.0, lo=0.0, lo_open=True, hi=1e9, doc="outlier threshold on the residual", unit="px"
    )
    outlier_sigma: float | None = bounded(
        None, lo=0.0, lo_open=True, hi=1e9, doc="outlier threshold on the normalised residual"
    )
    max_rejection_rounds: int = bounded(10, lo=0, hi=1000, integer=True, doc="outlier rejection rounds")
    min_observations_per_landmark: int = bounded(
        2, lo=1, hi=1_000_000, integer=True, doc="fewest images of an estimated landmark"
    )
    min_landmarks_per_image: int = bounded(
        2, lo=1, hi=1_000_000, integer=True, doc="fewest landmarks of an estimated image"
    )
    solve_rotation: bool = True
    solve_landmarks: bool = True
    solve_images: bool = True
    scale_covariance: bool = True
    tie_sigma_m: float | None = bounded(
        None, lo=0.0, lo_open=True, hi=1e12, doc="standard deviation of every tie component", unit="m"
    )

    def __post_init__(self) -> None:
        check_bounds(self)


# ---------------------------------------------------------------------------------------------------
# rotation helpers
# ---------------------------------------------------------------------------------------------------


def _wrap(angle: np.ndarray | float) -> np.ndarray | float:
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi


def _spin_params(spin: Spin, epoch: float) -> np.ndarray:
    """(ra, dec, rate, phase at ``epoch``), radians and rad/s."""
    p = spin.pole
    ra = math.atan2(p[1], p[0])
    dec = math.asin(max(-1.0, min(1.0, float(p[2]))))
    return np.array([ra, dec, spin.rate, spin.phase + spin.rate * epoch])


def _spin_from_params(g: np.ndarray, epoch: float) -> Spin:
    ra, dec, rate, phase_e = (float(v) for v in g)
    pole = np.array([math.cos(dec) * math.cos(ra), math.cos(dec) * math.sin(ra), math.sin(dec)])
    return Spin(pole, rate, float(_wrap(phase_e - rate * epoch)))


def _rotations(g: np.ndarray, times: np.ndarray, epoch: float) -> np.ndarray:
    """(n, 3, 3) body-to-inertial R(t) = R_pole Rz(phase + rate t) of the parameters ``g``."""
    rp = _spin_from_params(g, epoch).pole_matrix()
    w = g[3] + g[2] * (times - epoch)
    c, s = np.cos(w), np.sin(w)
    rz = np.zeros((len(times), 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    return rp[None] @ rz


def _partials(g: np.ndarray, times: np.ndarray, epoch: float) -> np.ndarray:
    """(n, 4, 3) body-frame rotation vectors R^T dR/dg_k for g = (ra, dec, rate, phase at epoch)."""
    dec = g[1]
    w = g[3] + g[2] * (times - epoch)
    c, s = np.cos(w), np.sin(w)
    out = np.zeros((len(times), 4, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 0, 2] = s * math.cos(dec), c * math.cos(dec), math.sin(dec)
    out[:, 1, 0], out[:, 1, 1] = -c, s
    out[:, 2, 2] = times - epoch
    out[:, 3, 2] = 1.0
    return out


def rotation_partials(spin: Spin, times_s: np.ndarray, *, epoch_s: float = 0.0) -> np.ndarray:
    """Body-frame rotation vectors of the four rotation parameters at each time.

    With ``R(t) = R_pole(ra, dec) Rz(phase + rate t)`` (:class:`~spcwarp.core.spin.Spin`), a change
    ``dg_k`` of parameter ``k`` turns the body frame by ``R^T dR = [omega_k dg_k]x``: seen from an
    inertial camera, a body-fixed point ``P`` moves by ``omega_k x P dg_k`` in body coordinates.
    The phase is counted at ``epoch_s`` (``phase(epoch) = phase + rate epoch``), so the rate
    partial is ``(t - epoch) z``.

    Parameters
    ----------
    spin : Spin
        Its pole must not be a celestial pole (RA is undefined there).
    times_s : (n,) float, seconds
    epoch_s : float, seconds, keyword-only

    Returns
    -------
    (n, 4, 3) float64
        ``omega`` for (pole RA, pole Dec, rate, phase), per radian (per rad/s for the rate).

    References
    ----------
    Gaskell et al. (2008), Eq. 8-11.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.spin import Spin
    >>> from spcwarp.geometry.solve import rotation_partials
    >>> spin = Spin.from_ra_dec(30.0, 60.0, period_s=3600.0)
    >>> om = rotation_partials(spin, [0.0, 900.0])
    >>> om[1, 3].tolist(), om[1, 2].tolist()  # phase: body z; rate: t times body z
    ([0.0, 0.0, 1.0], [0.0, 0.0, 900.0])
    >>> bool(np.allclose(spin.rotation(900.0) @ om[1, 0], [0.0, 0.0, 1.0]))  # RA: about inertial z
    True
    """
    times = np.asarray(times_s, dtype=np.float64).reshape(-1)
    return _partials(_spin_params(spin, float(epoch_s)), times, float(epoch_s))


def _skew(v: np.ndarray) -> np.ndarray:
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _left_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    """(n, 3, 3) J_l^-1(phi): log(exp(dtheta) exp(phi)) = phi + J_l^-1(phi) dtheta + O(dtheta^2)."""
    th = np.linalg.norm(phi, axis=-1)
    k = _skew(phi)
    small = th < 1e-4
    ths = np.where(small, 1.0, th)
    coef = np.where(
        small, 1.0 / 12.0 + th**2 / 720.0, 1.0 / ths**2 - (1.0 + np.cos(ths)) / (2.0 * ths * np.sin(ths))
    )
    return np.eye(3) - 0.5 * k + coef[:, None, None] * (k @ k)


def _rotvec(r: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(r).as_rotvec() if len(r) else np.zeros((0, 3))


def _expm(v: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(v).as_matrix() if len(v) else np.zeros((0, 3, 3))


# ---------------------------------------------------------------------------------------------------
# the device linearisation
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ObservationJacobians:
    """Residuals and Jacobian blocks of observations (output of :func:`observation_jacobians`).

    Attributes
    ----------
    residual : (n_obs, 2) float64, pixels
        Measured minus predicted (sample, line); 0 where ``valid`` is False.
    image : (n_obs, 2, 6) float64
        d(sample, line) / d(dp (m), dtheta (rad)) of the image correction in its correction frame.
    landmark : (n_obs, 2, 3) float64, pixels per metre
        d(sample, line) / dX, body frame.
    rotation : (n_obs, 2, 4) float64
        d(sample, line) / d(ra, dec, rate, phase): pixels per rad (per rad/s for the rate).
    valid : (n_obs,) bool
        False where the landmark is behind the camera, or beyond a fold of the camera's K-matrix /
        distortion model (all blocks zero).

    References
    ----------
    Gaskell et al. (2008), Eq. 1 and Eq. 6-11.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.geometry.solve import ObservationJacobians
    >>> z = np.zeros
    >>> ObservationJacobians(z((1, 2)), z((1, 2, 6)), z((1, 2, 3)), z((1, 2, 4)), np.ones(1, bool)).image.shape
    (1, 2, 6)
    """

    residual: np.ndarray
    image: np.ndarray
    landmark: np.ndarray
    rotation: np.ndarray
    valid: np.ndarray


def _lens_records(cameras: Sequence[Camera]) -> np.ndarray:
    """(n,) float64 ``LensModel64`` records of the cameras' chains (docs/camera.md), SI units.

    Filled for every camera (a pinhole gets its default K-matrix and zero distortion); the kernel
    reads them only where the camera is not :attr:`~spcwarp.core.camera.Camera.is_pinhole`.
    """
    cams = list(cameras)
    rec = np.zeros(len(cams), dtype=kcam.LensModel64.numpy_dtype())
    for i, c in enumerate(cams):
        k = c.k_matrix
        dist = c.distortion
        rec["focal_length"][i] = c.focal_length
        rec["k1"][i], rec["k2"][i] = k[0], k[1]
        if dist is not None:
            rec["spc"][i], rec["radial"][i], rec["tangential"][i] = dist.spc, dist.radial, dist.tangential
    return rec


class _Linearizer:
    """Device arrays of the observations and the two kernel launches."""

    def __init__(self, cameras: Sequence[Camera], obs_image, obs_landmark, obs_pixel, device: str) -> None:
        init()
        self.device = device
        self.n = int(len(obs_image))
        self.n_img = len(cameras)
        d = device
        self.obs_image = wp.array(np.asarray(obs_image, dtype=np.int32), dtype=wp.int32, device=d)
        self.obs_landmark = wp.array(np.asarray(obs_landmark, dtype=np.int32), dtype=wp.int32, device=d)
        self.obs_pixel = wp.array(
            np.asarray(obs_pixel, dtype=np.float64).reshape(-1, 2), dtype=wp.vec2d, device=d
        )
        intr = np.array(
            [[c.focal_length / c.pixel_pitch, c.principal_point[0], c.principal_point[1]] for c in cameras],
            dtype=np.float64,
        ).reshape(-1, 3)
        self.intr = wp.array(intr, dtype=wp.vec3d, device=d)
        self.model = wp.array(
            np.array([0 if c.is_pinhole else 1 for c in cameras], dtype=np.int32), dtype=wp.int32, device=d
        )
        self.lens = wp.array(_lens_records(cameras), dtype=kcam.LensModel64, device=d)
        n = self.n
        self.residual = wp.zeros(n, dtype=wp.vec2d, device=d)
        self.j_image = wp.zeros((n, 2, 6), dtype=wp.float64, device=d)
        self.j_landmark = wp.zeros((n, 2, 3), dtype=wp.float64, device=d)
        self.j_rotation = wp.zeros((n, 2, 4), dtype=wp.float64, device=d)
        self.status = wp.zeros(n, dtype=wp.int32, device=d)

    def linearize(self, positions, axes, frames, omegas, landmarks) -> ObservationJacobians:
        d = self.device
        if self.n:
            wp.launch(
                ksolve.linearize_kernel,
                dim=self.n,
                inputs=[
                    self.obs_image,
                    self.obs_landmark,
                    self.obs_pixel,
                    wp.array(np.ascontiguousarray(positions, dtype=np.float64), dtype=wp.vec3d, device=d),
                    wp.array(np.ascontiguousarray(axes, dtype=np.float64), dtype=wp.mat33d, device=d),
                    self.intr,
                    self.model,
                    self.lens,
                    wp.array(np.ascontiguousarray(frames, dtype=np.float64), dtype=wp.mat33d, device=d),
                    wp.array(np.ascontiguousarray(omegas, dtype=np.float64), dtype=wp.vec3d, device=d),
                    wp.array(np.ascontiguousarray(landmarks, dtype=np.float64), dtype=wp.vec3d, device=d),
                    self.residual,
                    self.j_image,
                    self.j_landmark,
                    self.j_rotation,
                    self.status,
                ],
                device=d,
            )
        return ObservationJacobians(
            self.residual.numpy().reshape(self.n, 2).astype(np.float64),
            self.j_image.numpy(),
            self.j_landmark.numpy(),
            self.j_rotation.numpy(),
            self.status.numpy() == 1,
        )

    def accumulate(self, image_slot, landmark_slot, weight, n_rot: int, n_s: int, m_s: int) -> dict:
        """Normal-equation blocks of the last linearisation (see :func:`accumulate_kernel`)."""
        d = self.device
        z = lambda *shape: wp.zeros(shape, dtype=wp.float64, device=d)  # noqa: E731
        out = {
            "image_hh": z(max(n_s, 1), 6, 6),
            "image_b": z(max(n_s, 1), 6),
            "image_hr": z(max(n_s, 1), 6, 4),
            "landmark_hh": z(max(m_s, 1), 3, 3),
            "landmark_b": z(max(m_s, 1), 3),
            "landmark_hr": z(max(m_s, 1), 3, 4),
            "rotation_hh": z(max(self.n_img, 1), 4, 4),
            "rotation_b": z(max(self.n_img, 1), 4),
            "cross": z(self.n, 6, 3),
        }
        if self.n:
            wp.launch(
                ksolve.accumulate_kernel,
                dim=self.n,
                inputs=[
                    self.obs_image,
                    wp.array(np.asarray(image_slot, dtype=np.int32), dtype=wp.int32, device=d),
                    wp.array(np.asarray(landmark_slot, dtype=np.int32), dtype=wp.int32, device=d),
                    wp.array(np.ascontiguousarray(weight, dtype=np.float64), dtype=wp.mat22d, device=d),
                    self.residual,
                    self.j_image,
                    self.j_landmark,
                    self.j_rotation,
                    int(n_rot),
                    *out.values(),
                ],
                device=d,
            )
        host = {k: v.numpy() for k, v in out.items()}
        for k in ("image_hh", "image_b", "image_hr"):
            host[k] = host[k][:n_s]
        for k in ("landmark_hh", "landmark_b", "landmark_hr"):
            host[k] = host[k][:m_s]
        host["rotation_hh"] = host["rotation_hh"].sum(axis=0)
        host["rotation_b"] = host["rotation_b"].sum(axis=0)
        return host


def observation_jacobians(
    cameras: Sequence[Camera],
    landmarks: np.ndarray,
    obs_image: np.ndarray,
    obs_landmark: np.ndarray,
    obs_pixel: np.ndarray,
    *,
    frames: np.ndarray | None = None,
    omegas: np.ndarray | None = None,
    device: str | None = None,
) -> ObservationJacobians:
    """Residuals and Jacobians of landmark observations, float64 Warp kernel (Eq. 1, any camera model, linearised).

    Parameters
    ----------
    cameras : sequence of n_img Camera, body frame
    landmarks : (n_lm, 3) float, metres, body frame
    obs_image, obs_landmark : (n_obs,) int
    obs_pixel : (n_obs, 2) float, measured (sample, line), pixels
    frames : (n_img, 3, 3) float, keyword-only
        T per image: the correction frame to the body frame (``dW = T dp``); default identity.
        With a rotation model T = R(t)^T.
    omegas : (n_img, 4, 3) float, keyword-only
        Body-frame rotation vectors of the rotation parameters (:func:`rotation_partials`);
        default zero (no rotation blocks).
    device : str, keyword-only
        Warp device (default Warp's default device).

    Returns
    -------
    ObservationJacobians

    References
    ----------
    Gaskell et al. (2008), Eq. 1 and Eq. 6-11.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.geometry.solve import observation_jacobians
    >>> cam = Camera.look_at([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                      pixel_pitch=1e-5, width=100, height=100)
    >>> jac = observation_jacobians([cam], np.zeros((1, 3)), [0], [0], [[51.0, 50.0]], device="cpu")
    >>> jac.residual.tolist(), np.round(jac.landmark[0] @ cam.axes[0], 6).tolist()
    ([[1.0, 0.0]], [10.0, 0.0])
    """
    cams = list(cameras)
    n_img = len(cams)
    lm = np.asarray(landmarks, dtype=np.float64).reshape(-1, 3)
    n_obs = int(np.asarray(obs_image).reshape(-1).shape[0])
    oi = _indices("obs_image", np.asarray(obs_image).reshape(-1), n_obs, n_img, "image")
    ol = _indices("obs_landmark", np.asarray(obs_landmark).reshape(-1), n_obs, lm.shape[0], "landmark")
    px = _floats("obs_pixel", obs_pixel, (n_obs, 2))
    frames = np.broadcast_to(np.eye(3), (n_img, 3, 3)) if frames is None else np.asarray(frames, np.float64)
    omegas = np.zeros((n_img, 4, 3)) if omegas is None else np.asarray(omegas, np.float64)
    if frames.shape != (n_img, 3, 3) or omegas.shape != (n_img, 4, 3):
        raise SpcwarpError(f"frames must be ({n_img}, 3, 3) and omegas ({n_img}, 4, 3)")
    lin = _Linearizer(cams, oi, ol, px, resolve_device(device))
    return lin.linearize(
        np.array([c.position for c in cams]).reshape(-1, 3),
        np.array([c.axes for c in cams]).reshape(-1, 3, 3),
        frames,
        omegas,
        lm,
    )


# ---------------------------------------------------------------------------------------------------
# the linear system of one Gauss-Newton step and its Schur solve
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NormalSystem:
    """The linearised least-squares problem of one Gauss-Newton step.

    Parameter vector ``x = [images (6 per solved image: dp, dtheta) | rotation (n_rotation) |
    landmarks (3 per solved landmark)]``; the first ``n_reduced = 6 n_images_solved + n_rotation``
    entries form the reduced (Schur) system. The step minimises
    ``sum_obs (r - J x)^T weight (r - J x) + |extra_residual - extra_jacobian x|^2``.

    Attributes
    ----------
    image_slot : (n_img,) int, solved slot of each image or -1
    landmark_slot : (n_lm,) int, solved slot of each landmark or -1
    n_rotation : int, 0 or 4
    obs_image, obs_image_slot, obs_landmark_slot : (n_obs,) int
    weight : (n_obs, 2, 2) float64, information of used observations (zero for unused), 1/px^2
    residual : (n_obs, 2) float64, pixels
    j_image, j_landmark, j_rotation : (n_obs, 2, 6), (n_obs, 2, 3), (n_obs, 2, 4) float64
    image_hh, image_b, image_hr : (n_s, 6, 6), (n_s, 6), (n_s, 6, 4) accumulated observation blocks
    landmark_hh, landmark_b, landmark_hr : (m_s, 3, 3), (m_s, 3), (m_s, 3, 4)
    rotation_hh, rotation_b : (4, 4), (4,)
    cross : (n_obs, 6, 3) per-observation ``J_image^T M J_landmark``
    extra_jacobian : scipy.sparse.csr_matrix (n_rows, n_parameters), whitened
    extra_residual : (n_rows,) float64, whitened (priors, ties, overlaps, ranges)

    References
    ----------
    Gaskell et al. (2008), Eq. 9-10 (the normal equations).

    Examples
    --------
    See :func:`normal_system`, which builds one:

    >>> from spcwarp.geometry.solve import NormalSystem
    >>> [f for f in NormalSystem.__dataclass_fields__][:3]
    ['image_slot', 'landmark_slot', 'n_rotation']
    """

    image_slot: np.ndarray
    landmark_slot: np.ndarray
    n_rotation: int
    obs_image: np.ndarray
    obs_image_slot: np.ndarray
    obs_landmark_slot: np.ndarray
    weight: np.ndarray
    residual: np.ndarray
    j_image: np.ndarray
    j_landmark: np.ndarray
    j_rotation: np.ndarray
    image_hh: np.ndarray
    image_b: np.ndarray
    image_hr: np.ndarray
    landmark_hh: np.ndarray
    landmark_b: np.ndarray
    landmark_hr: np.ndarray
    rotation_hh: np.ndarray
    rotation_b: np.ndarray
    cross: np.ndarray
    extra_jacobian: sp.csr_matrix
    extra_residual: np.ndarray

    @property
    def n_images_solved(self) -> int:
        """Number of estimated images."""
        return int((self.image_slot >= 0).sum())

    @property
    def n_landmarks_solved(self) -> int:
        """Number of estimated landmarks."""
        return int((self.landmark_slot >= 0).sum())

    @property
    def n_reduced(self) -> int:
        """Size of the reduced system: 6 per estimated image plus the rotation parameters."""
        return 6 * self.n_images_solved + self.n_rotation

    @property
    def n_parameters(self) -> int:
        """Size of the parameter vector."""
        return self.n_reduced + 3 * self.n_landmarks_solved

    def chi2(self) -> float:
        """Weighted sum of squares of the residuals at the linearisation point."""
        r = self.residual
        obs = float(np.einsum("ni,nij,nj->", r, self.weight, r)) if len(r) else 0.0
        return obs + float(self.extra_residual @ self.extra_residual)


@dataclass(frozen=True)
class NormalStep:
    """Solution of a :class:`NormalSystem`.

    Attributes
    ----------
    step : (n_parameters,) float64, the Gauss-Newton correction
    reduced_covariance : (n_reduced, n_reduced) float64 or None, inverse of the reduced normal matrix
        (the image and rotation marginal covariance)
    landmark_covariance : (m_s, 3, 3) float64 or None, marginal covariance blocks of the landmarks

    References
    ----------
    Gaskell et al. (2008), Eq. 9-11.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.geometry.solve import NormalStep
    >>> NormalStep(np.zeros(3), None, None).step.tolist()
    [0.0, 0.0, 0.0]
    """

    step: np.ndarray
    reduced_covariance: np.ndarray | None
    landmark_covariance: np.ndarray | None


def _singular(system: NormalSystem, s: np.ndarray | None) -> SpcwarpError:
    where = ""
    if s is not None and 0 < s.shape[0] <= 3000:
        d = np.sqrt(np.abs(np.diag(s)))
        d[d == 0] = 1.0
        vec = np.linalg.eigh(s / d[:, None] / d[None, :])[1][:, 0]
        k = int(np.argmax(np.abs(vec)))
        n6 = 6 * system.n_images_solved
        if k < n6:
            img = int(np.flatnonzero(system.image_slot == k // 6)[0])
            where = f" (weakest: image {img} {'position' if k % 6 < 3 else 'pointing'})"
        else:
            where = f" (weakest: rotation {('pole RA', 'pole Dec', 'rate', 'phase')[k - n6]})"
    return SpcwarpError(
        "the reduced normal matrix is singular: the priors do not fix the gauge (translation, rotation, "
        "scale, spin phase) or a rotation parameter is unobservable" + where + "; give finite "
        "sigma_position_m / sigma_pointing_rad, landmark_sigma_m or rotation_sigma"
    )


def _cholesky(s: np.ndarray, system: NormalSystem) -> tuple[tuple, np.ndarray]:
    d = np.diag(s).copy()
    if np.any(~(d > 0)):
        raise _singular(system, s)
    scale = 1.0 / np.sqrt(d)
    ss = s * scale[:, None] * scale[None, :]
    try:
        c = sla.cho_factor(ss, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        raise _singular(system, s) from None
    piv = np.diag(c[0]) ** 2
    if not np.all(np.isfinite(piv)) or piv.min() < _PIVOT_LIMIT * piv.max():
        raise _singular(system, s)
    return c, scale


def _landmark_diagonal(system: NormalSystem, ete: sp.csr_matrix) -> tuple[np.ndarray, sp.coo_matrix | None]:
    """Full landmark diagonal blocks (observations + extra rows) and the off-block coupling (or None)."""
    r = system.n_reduced
    m_s = system.n_landmarks_solved
    vd = system.landmark_hh.copy()
    vx = ete[r:, r:].tocoo()
    on = (vx.row // 3) == (vx.col // 3)
    np.add.at(vd, (vx.row[on] // 3, vx.row[on] % 3, vx.col[on] % 3), vx.data[on])
    off = None
    if np.any(~on & (vx.data != 0)):
        keep = ~on & (vx.data != 0)
        off = sp.coo_matrix((vx.data[keep], (vx.row[keep], vx.col[keep])), shape=(3 * m_s, 3 * m_s))
    return vd, off


def _block_diag(blocks: np.ndarray) -> sp.bsr_matrix:
    m = blocks.shape[0]
    return sp.bsr_matrix((blocks, np.arange(m), np.arange(m + 1)), shape=(3 * m, 3 * m))


def solve_normal_system(system: NormalSystem, *, covariance: bool = False) -> NormalStep:
    """Solve a :class:`NormalSystem` with the landmarks eliminated (Schur complement, Eq. 9-11).

    The normal matrix ``[[U, W], [W^T, V]]`` (``U``: images and rotation, ``V``: landmarks) is
    reduced to ``S = U - W V^-1 W^T``, solved densely (Cholesky of the unit-diagonal scaled ``S``),
    and the landmark corrections are back-substituted, ``dX = V^-1 (b_V - W^T dU)``. ``V`` is
    block-diagonal (3 x 3 blocks) unless overlap terms couple landmarks; then it is factorised
    sparsely (``scipy.sparse.linalg.splu``).

    Parameters
    ----------
    system : NormalSystem
    covariance : bool, keyword-only
        Also return ``S^-1`` and the landmark marginal blocks of ``V^-1 + V^-1 W^T S^-1 W V^-1``.

    Returns
    -------
    NormalStep

    Raises
    ------
    SpcwarpError
        When the reduced matrix is singular (the priors do not fix the gauge).

    References
    ----------
    Gaskell et al. (2008), Eq. 9-11.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.geometry.solve import GeometryProblem, normal_system, solve_normal_system
    >>> cams = [Camera.look_at([x, 0.0, 5000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
    ...                        width=1024, height=1024) for x in (-500.0, 500.0)]
    >>> X = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 10.0], [-80.0, 60.0, -5.0]])
    >>> oi, ol = np.repeat([0, 1], 3), np.tile([0, 1, 2], 2)
    >>> px = np.concatenate([c.project(X)[:, :2] for c in cams])
    >>> p = GeometryProblem(cams, [0.0, 0.0], 1.0, 1e-4, X, np.inf, oi, ol, px + 0.1, np.eye(2))
    >>> sol = solve_normal_system(normal_system(p, device="cpu"), covariance=True)
    >>> sol.step.shape, sol.reduced_covariance.shape, sol.landmark_covariance.shape
    ((21,), (12, 12), (3, 3, 3))
    """
    n_s, m_s, nr = system.n_images_solved, system.n_landmarks_solved, system.n_rotation
    r = 6 * n_s + nr
    m = 3 * m_s
    u = np.zeros((r, r))
    bu = np.zeros(r)
    if n_s:
        ii = (6 * np.arange(n_s))[:, None, None] + np.arange(6)[None, :, None]
        jj = (6 * np.arange(n_s))[:, None, None] + np.arange(6)[None, None, :]
        u[ii, jj] += system.image_hh
        bu[: 6 * n_s] = system.image_b.reshape(-1)
    if nr:
        u[6 * n_s :, 6 * n_s :] += system.rotation_hh[:nr, :nr]
        bu[6 * n_s :] = system.rotation_b[:nr]
        if n_s:
            hr = system.image_hr[:, :, :nr].reshape(6 * n_s, nr)
            u[: 6 * n_s, 6 * n_s :] += hr
            u[6 * n_s :, : 6 * n_s] += hr.T
    e_jac, e_res = system.extra_jacobian, system.extra_residual
    ete = (e_jac.T @ e_jac).tocsr()
    etr = e_jac.T @ e_res
    u += ete[:r, :r].toarray()
    bu += etr[:r]
    bv = (system.landmark_b.reshape(-1) if m_s else np.zeros(0)) + etr[r:]
    # the image/rotation - landmark coupling W (r x m)
    rows, cols, vals = [], [], []
    sel = (system.obs_image_slot >= 0) & (system.obs_landmark_slot >= 0)
    sel &= np.abs(system.weight).reshape(-1, 4).sum(axis=1) > 0
    if np.any(sel) and r and m:
        s_, q_ = system.obs_image_slot[sel], system.obs_landmark_slot[sel]
        rows.append(np.broadcast_to((6 * s_)[:, None, None] + np.arange(6)[None, :, None], (len(s_), 6, 3)))
        cols.append(np.broadcast_to((3 * q_)[:, None, None] + np.arange(3)[None, None, :], (len(s_), 6, 3)))
        vals.append(system.cross[sel])
    if nr and m_s:
        q_ = np.arange(m_s)
        rows.append(np.broadcast_to(6 * n_s + np.arange(nr)[None, :, None], (m_s, nr, 3)))
        cols.append(np.broadcast_to((3 * q_)[:, None, None] + np.arange(3)[None, None, :], (m_s, nr, 3)))
        vals.append(np.swapaxes(system.landmark_hr[:, :, :nr], 1, 2))
    w = sp.coo_matrix(
        (
            np.concatenate([v.reshape(-1) for v in vals]) if vals else np.zeros(0),
            (
                np.concatenate([v.reshape(-1) for v in rows]) if rows else np.zeros(0, int),
                np.concatenate([v.reshape(-1) for v in cols]) if cols else np.zeros(0, int),
            ),
        ),
        shape=(r, m),
    ).tocsr()
    w = (w + ete[:r, r:]).tocsr()
    vd, off = _landmark_diagonal(system, ete)
    step = np.zeros(r + m)
    if off is None:
        try:
            vinv_blocks = np.linalg.inv(vd) if m_s else np.zeros((0, 3, 3))
        except np.linalg.LinAlgError:
            raise SpcwarpError("a landmark normal block is singular (flag it before solving)") from None
        vinv = _block_diag(vinv_blocks)
        apply_vinv = lambda b: vinv @ b  # noqa: E731
        w_csc = w.tocsc()
        # dense chunks of W (r x 3c) when W is not sparse, sparse products otherwise
        dense = r > 0 and m > 0 and w.nnz > _DENSE_W * r * m
        y_sparse = None if dense or not (r and m) else (vinv @ w.T.tocsc()).tocsr()  # V^-1 W^T (m x r)

        def y_chunks():
            """(k0, k1, W[:, landmarks k0..k1] dense or None, (V^-1 W^T)[rows of k0..k1] dense)."""
            c = max(1, int(_CHUNK // max(3 * r, 1)))
            for k0 in range(0, m_s, c):
                k1 = min(m_s, k0 + c)
                if dense:
                    wc = w_csc[:, 3 * k0 : 3 * k1].toarray()
                    yc = np.einsum("kab,rkb->kar", vinv_blocks[k0:k1], wc.reshape(r, k1 - k0, 3))
                    yield k0, k1, wc, yc.reshape(3 * (k1 - k0), r)
                else:
                    yield k0, k1, None, y_sparse[3 * k0 : 3 * k1].toarray()

        if dense:
            s = u.copy()
            for _, _, wc, yc in y_chunks():
                s -= wc @ yc
        elif r and m:
            s = u - (w @ y_sparse).toarray()
        else:
            s = u
    else:
        v = (_block_diag(vd).tocsc() + off.tocsc()).tocsc()
        try:
            lu = spla.splu(v)
        except RuntimeError:
            raise SpcwarpError("the landmark normal matrix is singular (overlap-coupled landmarks)") from None
        apply_vinv = lu.solve
        s = u.copy()
        c = max(1, int(_CHUNK // max(m, 1)))
        wt = w.T.tocsc()
        for c0 in range(0, r, c):
            c1 = min(r, c0 + c)
            s[:, c0:c1] -= w @ lu.solve(wt[:, c0:c1].toarray())

        def y_chunks():
            """As above, from rows of V^-1 (V is symmetric): (V^-1 W^T)[rows] = (W V^-1[:, rows])^T."""
            c = max(1, int(_CHUNK // max(3 * m, 1)))
            for k0 in range(0, m_s, c):
                k1 = min(m_s, k0 + c)
                e = np.zeros((m, 3 * (k1 - k0)))
                e[3 * k0 + np.arange(3 * (k1 - k0)), np.arange(3 * (k1 - k0))] = 1.0
                cols = lu.solve(e)  # V^-1[:, rows]
                yield k0, k1, cols, np.asarray(w @ cols).T if r else np.zeros((3 * (k1 - k0), 0))

    s = 0.5 * (s + s.T)
    vb = apply_vinv(bv) if m else np.zeros(0)
    cov_u = None
    if r:
        b_red = bu - w @ vb if m else bu
        c, scale = _cholesky(s, system)
        du = scale * sla.cho_solve(c, scale * b_red, check_finite=False)
        step[:r] = du
        if covariance:
            cov_u = scale[:, None] * sla.cho_solve(c, np.diag(scale), check_finite=False)
            cov_u = 0.5 * (cov_u + cov_u.T)
    else:
        du = np.zeros(0)
        cov_u = np.zeros((0, 0)) if covariance else None
    if m:
        step[r:] = apply_vinv(bv - w.T @ du) if r else vb
    cov_v = None
    if covariance:
        cov_v = np.zeros((m_s, 3, 3))
        if off is None and m_s:
            cov_v += vinv_blocks
        for k0, k1, cols, yc in y_chunks() if m_s else ():
            if off is not None:  # the V^-1 diagonal blocks
                idx = np.arange(k1 - k0)
                cov_v[k0:k1] += cols[3 * k0 : 3 * k1].reshape(k1 - k0, 3, k1 - k0, 3)[idx, :, idx, :]
            if r:
                z = yc @ cov_u
                cov_v[k0:k1] += np.einsum("kar,kbr->kab", z.reshape(-1, 3, r), yc.reshape(-1, 3, r))
        cov_v = 0.5 * (cov_v + np.swapaxes(cov_v, 1, 2))
    return NormalStep(step, cov_u, cov_v)


# ---------------------------------------------------------------------------------------------------
# the solver
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GeometrySolution:
    """Result of :func:`solve_geometry`.

    Attributes
    ----------
    cameras : list of n_img Camera
        Updated body-frame cameras under the estimated rotation (images not estimated: their prior).
    landmarks : (n_lm, 3) float64, metres, body frame
    rotation : Spin or None
        Estimated rotation model (the nominal one when not estimated).
    image_covariance : (n_img, 6, 6) float64
        Covariance of each image's (position m, pointing rad) in the correction frame (inertial
        with a rotation model, else body); the prior (diagonal, ``inf`` where none) for images not
        estimated.
    landmark_covariance : (n_lm, 3, 3) float64, m^2, body frame
        Marginal covariances (the prior for landmarks not estimated).
    rotation_covariance : (4, 4) float64 or None
        Of (pole RA rad, pole Dec rad, rate rad/s, phase rad); the prior when not estimated.
    residuals : (n_obs, 2) float64, pixels
        Measured minus predicted (sample, line) at the solution (0 behind the camera).
    normalized_residuals : (n_obs,) float64
        ``sqrt(r^T M r)``.
    used : (n_obs,) bool
        Observations in the final solve (after outlier rejection and freezing).
    obs_flags : (n_obs,) uint8, ``OBS_*`` bits
    image_rms_px, image_n_obs, image_flags : (n_img,) float64, int64, uint8
        RMS over the image's used observations of the residual along their measured directions
        (pixels; 0 without any), their number, ``FLAG_*`` bits.
    landmark_rms_px, landmark_n_obs, landmark_flags : (n_lm,) float64, int64, uint8
        The same per landmark (like SPC's RESIDUALS file).
    tie_residuals_m : (n_ties, 3) float64; overlap_residuals_m : (n_overlaps,); range_residuals_m :
        (n_ranges,) float64, measured minus model (0 for terms that could not be evaluated)
    chi2 : float
        Weighted sum of squares of all residuals (observations, priors, ties, overlaps, ranges).
    dof : int
        Number of residuals (observation ranks plus other rows) minus number of unknowns.
    sigma0 : float
        ``sqrt(chi2 / dof)`` (1.0 when dof <= 0).
    iterations : int
        Gauss-Newton steps over all solves.
    rejection_rounds : int
    converged : bool
        The last solve's last step changed no residual by more than ``SolveSettings.tolerance``.

    References
    ----------
    Gaskell et al. (2008), Eq. 6-11.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.geometry.solve import GeometryProblem, solve_geometry
    >>> cams = [Camera.look_at([x, 0.0, 5000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
    ...                        width=1024, height=1024) for x in (-500.0, 500.0)]
    >>> X = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 10.0], [-80.0, 60.0, -5.0], [5.0, 5.0, 500.0]])
    >>> oi, ol = np.r_[0, 0, 0, 1, 1, 1, 0], np.r_[0, 1, 2, 0, 1, 2, 3]
    >>> px = np.concatenate([c.project(X[:3])[:, :2] for c in cams] + [cams[0].project(X[3:])[:, :2]])
    >>> sol = solve_geometry(GeometryProblem(cams, [0.0, 0.0], 1.0, 1e-4, X, np.inf, oi, ol, px, np.eye(2)),
    ...                      device="cpu")
    >>> sol.landmark_flags.tolist(), sol.used.tolist()  # landmark 3 is seen once: not estimated
    ([0, 0, 0, 1], [True, True, True, True, True, True, False])
    >>> bool(np.isinf(sol.landmark_covariance[3, 0, 0])), sol.landmark_n_obs.tolist()
    (True, [2, 2, 2, 0])
    """

    cameras: list[Camera]
    landmarks: np.ndarray
    rotation: Spin | None
    image_covariance: np.ndarray
    landmark_covariance: np.ndarray
    rotation_covariance: np.ndarray | None
    residuals: np.ndarray
    normalized_residuals: np.ndarray
    used: np.ndarray
    obs_flags: np.ndarray
    image_rms_px: np.ndarray
    image_n_obs: np.ndarray
    image_flags: np.ndarray
    landmark_rms_px: np.ndarray
    landmark_n_obs: np.ndarray
    landmark_flags: np.ndarray
    tie_residuals_m: np.ndarray
    overlap_residuals_m: np.ndarray
    range_residuals_m: np.ndarray
    chi2: float
    dof: int
    sigma0: float
    iterations: int
    rejection_rounds: int
    converged: bool


@dataclass
class _State:
    position: np.ndarray  # (n_img, 3) correction frame
    axes: np.ndarray  # (n_img, 3, 3) rows c_i in the correction frame
    landmarks: np.ndarray  # (n_lm, 3) body
    rotation: np.ndarray | None  # (4,) ra, dec, rate, phase at epoch

    def copy(self) -> _State:
        return _State(
            self.position.copy(),
            self.axes.copy(),
            self.landmarks.copy(),
            None if self.rotation is None else self.rotation.copy(),
        )


def _diag_cov(values: np.ndarray, k: int) -> np.ndarray:
    """(n, k, k) diagonal matrices with ``values`` (n, k) on the diagonal (inf kept, no NaN)."""
    out = np.zeros((values.shape[0], k, k))
    idx = np.arange(k)
    out[:, idx, idx] = values
    return out


class _Solver:
    def __init__(self, problem: GeometryProblem, settings: SolveSettings, device: str) -> None:
        self.p = problem
        self.s = settings
        n_img, n_lm, n_obs = problem.n_images, problem.n_landmarks, problem.n_observations
        self.n_img, self.n_lm, self.n_obs = n_img, n_lm, n_obs
        self.has_rot = problem.rotation is not None
        self.solve_rot = self.has_rot and settings.solve_rotation
        self.epoch = float(problem.times_s.mean()) if (self.has_rot and n_img) else 0.0
        self.g_nom = _spin_params(problem.rotation, self.epoch) if self.has_rot else None
        if self.solve_rot and math.cos(self.g_nom[1]) < 1e-6:
            raise SpcwarpError(
                "the rotation pole lies at a celestial pole, where its right ascension is undefined; "
                "solve with solve_rotation=False"
            )
        if problem.ties is not None and len(problem.ties):
            if settings.tie_sigma_m is None and problem.ties.sigma_m is None:
                raise SpcwarpError("ties need a sigma: give Ties.sigma_m or SolveSettings.tie_sigma_m")
        r_nom = (
            _rotations(self.g_nom, problem.times_s, self.epoch)
            if self.has_rot
            else np.broadcast_to(np.eye(3), (n_img, 3, 3)).copy()
        )
        w = np.array([c.position for c in problem.cameras]).reshape(-1, 3)
        a = np.array([c.axes for c in problem.cameras]).reshape(-1, 3, 3)
        wp_ = np.array([c.position for c in problem.prior_cameras]).reshape(-1, 3)
        ap_ = np.array([c.axes for c in problem.prior_cameras]).reshape(-1, 3, 3)
        self.state = _State(
            np.einsum("nij,nj->ni", r_nom, w),
            a @ np.swapaxes(r_nom, 1, 2),
            problem.landmarks.copy(),
            None if not self.has_rot else self.g_nom.copy(),
        )
        self.prior_position = np.einsum("nij,nj->ni", r_nom, wp_)
        self.prior_axes = ap_ @ np.swapaxes(r_nom, 1, 2)
        # observations
        info = problem.obs_information
        evals, evecs = np.linalg.eigh(info) if n_obs else (np.zeros((0, 2)), np.zeros((0, 2, 2)))
        top = evals.max(axis=1) if n_obs else np.zeros(0)
        keep = evals > 1e-12 * top[:, None]
        keep &= top[:, None] > 0
        self.rank = keep.sum(axis=1)
        self.projector = np.einsum("nik,nk,njk->nij", evecs, keep.astype(float), evecs)
        self.obs_flags = np.zeros(n_obs, dtype=np.uint8)
        self.obs_flags[self.rank == 0] |= OBS_NO_INFORMATION
        self.img_flags = np.zeros(n_img, dtype=np.uint8)
        self.lm_flags = np.zeros(n_lm, dtype=np.uint8)
        self.frozen_img = np.zeros(n_img, dtype=bool)
        self.frozen_lm = np.zeros(n_lm, dtype=bool)
        self.lin = _Linearizer(
            problem.cameras, problem.obs_image, problem.obs_landmark, problem.obs_pixel, device
        )
        self.tie_sigma = None
        if problem.ties is not None and len(problem.ties):
            self.tie_sigma = (
                np.full(len(problem.ties), settings.tie_sigma_m)
                if settings.tie_sigma_m is not None
                else problem.ties.sigma_m
            )

    # -- frames ----------------------------------------------------------------------------------
    def rotations(self, state: _State) -> np.ndarray:
        if not self.has_rot:
            return np.broadcast_to(np.eye(3), (self.n_img, 3, 3)).copy()
        return _rotations(state.rotation, self.p.times_s, self.epoch)

    def body(self, state: _State, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.einsum("nji,nj->ni", rot, state.position), state.axes @ rot

    # -- which unknowns are estimated -------------------------------------------------------------
    def usable(self) -> np.ndarray:
        return (self.obs_flags & (OBS_OUTLIER | OBS_BEHIND_CAMERA | OBS_NO_INFORMATION)) == 0

    def refreeze(self, state: _State) -> None:
        """Freeze images / landmarks without enough data (fixpoint); frozen ones go to their prior."""
        p, s = self.p, self.s
        usable = self.usable()
        while True:
            active = usable & ~self.frozen_img[p.obs_image] & ~self.frozen_lm[p.obs_landmark]
            changed = False
            if s.solve_landmarks:
                pairs = np.unique(np.stack([p.obs_landmark[active], p.obs_image[active]], axis=1), axis=0)
                count = (
                    np.bincount(pairs[:, 0], minlength=self.n_lm) if len(pairs) else np.zeros(self.n_lm, int)
                )
                if p.ranges is not None and len(p.ranges):
                    ok = ~self.frozen_img[p.ranges.image]
                    count = count + np.bincount(p.ranges.landmark[ok], minlength=self.n_lm)
                if p.overlaps is not None and len(p.overlaps):
                    ok = ~self.frozen_lm[p.overlaps.landmark_j] & ~self.frozen_lm[p.overlaps.landmark_k]
                    count = count + np.bincount(p.overlaps.landmark_j[ok], minlength=self.n_lm)
                    count = count + np.bincount(p.overlaps.landmark_k[ok], minlength=self.n_lm)
                new = ~self.frozen_lm & (count < s.min_observations_per_landmark)
                if np.any(new):
                    self.frozen_lm |= new
                    self.lm_flags[new] |= FLAG_FEW_OBSERVATIONS
                    changed = True
            if s.solve_images:
                active = usable & ~self.frozen_img[p.obs_image] & ~self.frozen_lm[p.obs_landmark]
                pairs = np.unique(np.stack([p.obs_image[active], p.obs_landmark[active]], axis=1), axis=0)
                count = (
                    np.bincount(pairs[:, 0], minlength=self.n_img)
                    if len(pairs)
                    else np.zeros(self.n_img, int)
                )
                new = ~self.frozen_img & (count < s.min_landmarks_per_image)
                if np.any(new):
                    self.frozen_img |= new
                    self.img_flags[new] |= FLAG_FEW_OBSERVATIONS
                    changed = True
            if not changed:
                break
        state.position[self.frozen_img] = self.prior_position[self.frozen_img]
        state.axes[self.frozen_img] = self.prior_axes[self.frozen_img]
        state.landmarks[self.frozen_lm] = self.p.landmarks[self.frozen_lm]

    def slots(self) -> tuple[np.ndarray, np.ndarray]:
        img = np.full(self.n_img, -1, dtype=np.int64)
        if self.s.solve_images:
            sel = ~self.frozen_img
            img[sel] = np.arange(int(sel.sum()))
        lm = np.full(self.n_lm, -1, dtype=np.int64)
        if self.s.solve_landmarks:
            sel = ~self.frozen_lm
            lm[sel] = np.arange(int(sel.sum()))
        return img, lm

    # -- the extra rows (priors, ties, overlaps, ranges) ----------------------------------------------
    def extra(self, state, rot, wb, ab, omegas, img_slot, lm_slot, r_size) -> tuple:
        p = self.p
        n_s = int((img_slot >= 0).sum())
        nr = 4 if self.solve_rot else 0
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []
        res: list[np.ndarray] = []
        n_rows = 0

        def add(r_idx, c_idx, v):
            r_idx, c_idx, v = np.broadcast_arrays(
                np.asarray(r_idx), np.asarray(c_idx), np.asarray(v, np.float64)
            )
            rows.append(r_idx.reshape(-1))
            cols.append(c_idx.reshape(-1))
            vals.append(v.reshape(-1))

        eye3 = np.arange(3)
        # image priors
        solved = img_slot >= 0
        for kind in ("position", "pointing"):
            sig = p.sigma_position_m if kind == "position" else p.sigma_pointing_rad
            sel = np.flatnonzero(solved & np.isfinite(sig))
            if not len(sel):
                continue
            k = len(sel)
            rr = n_rows + 3 * np.arange(k)[:, None] + eye3[None, :]
            inv = 1.0 / sig[sel]
            if kind == "position":
                add(rr, 6 * img_slot[sel][:, None] + eye3, np.broadcast_to(inv[:, None], (k, 3)))
                res.append(((self.prior_position[sel] - state.position[sel]) * inv[:, None]).reshape(-1))
            else:
                phi = _rotvec(np.swapaxes(state.axes[sel], 1, 2) @ self.prior_axes[sel])
                jl = _left_jacobian_inverse(phi) * inv[:, None, None]
                add(
                    np.broadcast_to(rr[:, :, None], (k, 3, 3)),
                    np.broadcast_to((6 * img_slot[sel] + 3)[:, None, None] + eye3[None, None, :], (k, 3, 3)),
                    jl,
                )
                res.append((-phi * inv[:, None]).reshape(-1))
            n_rows += 3 * k
        # landmark priors
        sel = np.flatnonzero((lm_slot >= 0) & np.isfinite(p.landmark_sigma_m))
        if len(sel):
            k = len(sel)
            inv = 1.0 / p.landmark_sigma_m[sel]
            add(
                n_rows + 3 * np.arange(k)[:, None] + eye3[None, :],
                r_size + 3 * lm_slot[sel][:, None] + eye3,
                np.broadcast_to(inv[:, None], (k, 3)),
            )
            res.append(((p.landmarks[sel] - state.landmarks[sel]) * inv[:, None]).reshape(-1))
            n_rows += 3 * k
        # rotation prior
        if nr and p.rotation_sigma is not None:
            g, g0 = state.rotation, self.g_nom
            c0 = 6 * n_s
            for c in range(4):
                sg = p.rotation_sigma[c]
                if not np.isfinite(sg):
                    continue
                if c < 3:
                    add([n_rows], [c0 + c], [1.0 / sg])
                    diff = g0[c] - g[c]
                    res.append(np.array([(_wrap(diff) if c == 0 else diff) / sg]))
                else:  # the phase at t = 0: g3 - g2 epoch
                    add([n_rows, n_rows], [c0 + 2, c0 + 3], [-self.epoch / sg, 1.0 / sg])
                    diff = (g0[3] - g0[2] * self.epoch) - (g[3] - g[2] * self.epoch)
                    res.append(np.array([_wrap(diff) / sg]))
                n_rows += 1
        # ties
        tie_res = np.zeros((0, 3))
        if p.ties is not None and len(p.ties):
            t = p.ties
            ii, jj = t.image_i.astype(np.int64), t.image_j.astype(np.int64)
            tie_res = t.delta_m - (state.position[jj] - state.position[ii])
            ok = np.flatnonzero(~self.frozen_img[ii] & ~self.frozen_img[jj])
            k = len(ok)
            inv = 1.0 / self.tie_sigma[ok]
            rr = n_rows + 3 * np.arange(k)[:, None] + eye3[None, :]
            for ends, sign in ((jj, 1.0), (ii, -1.0)):
                slot = img_slot[ends[ok]]
                m = slot >= 0
                add(
                    rr[m],
                    6 * slot[m][:, None] + eye3,
                    np.broadcast_to(sign * inv[m][:, None], (int(m.sum()), 3)),
                )
            res.append((tie_res[ok] * inv[:, None]).reshape(-1))
            n_rows += 3 * k
        # overlaps
        ov_res = np.zeros(0)
        if p.overlaps is not None and len(p.overlaps):
            o = p.overlaps
            j, kk = o.landmark_j.astype(np.int64), o.landmark_k.astype(np.int64)
            ov_res = o.offset_m - np.einsum("ni,ni->n", o.normal, state.landmarks[j] - state.landmarks[kk])
            ok = np.flatnonzero(~self.frozen_lm[j] & ~self.frozen_lm[kk])
            k = len(ok)
            inv = 1.0 / o.sigma_m[ok]
            rr = n_rows + np.arange(k)
            for ends, sign in ((j, 1.0), (kk, -1.0)):
                slot = lm_slot[ends[ok]]
                m = slot >= 0
                add(
                    np.broadcast_to(rr[m][:, None], (int(m.sum()), 3)),
                    r_size + 3 * slot[m][:, None] + eye3,
                    sign * o.normal[ok][m] * inv[m][:, None],
                )
            res.append(ov_res[ok] * inv)
            n_rows += k
        # ranges
        rng_res = np.zeros(0)
        if p.ranges is not None and len(p.ranges):
            g_ = p.ranges
            ii, kk = g_.image.astype(np.int64), g_.landmark.astype(np.int64)
            x, w, c3 = state.landmarks[kk], wb[ii], ab[ii, 2]
            nrm = g_.normal
            nc = np.einsum("ni,ni->n", nrm, c3)
            valid = np.abs(nc) > 1e-6
            ncs = np.where(valid, nc, 1.0)
            model = np.einsum("ni,ni->n", nrm, x - w) / ncs
            rng_res = np.where(valid, g_.range_m - model, 0.0)
            ok = np.flatnonzero(valid & ~self.frozen_img[ii] & ~self.frozen_lm[kk])
            k = len(ok)
            inv = 1.0 / g_.sigma_m[ok]
            rr = n_rows + np.arange(k)
            n_, nc_, mod_, x_, w_, c3_ = nrm[ok], ncs[ok], model[ok], x[ok], w[ok], c3[ok]
            # body-frame partials; the correction frame is T = R^T, so J_frame = R J_body
            t_ = rot[ii[ok]]
            dpos = np.einsum("kij,kj->ki", t_, -n_ / nc_[:, None])
            datt = np.einsum("kij,kj->ki", t_, -mod_[:, None] * np.cross(c3_, n_) / nc_[:, None])
            slot = img_slot[ii[ok]]
            m = slot >= 0
            add(
                np.broadcast_to(rr[m][:, None], (int(m.sum()), 6)),
                6 * slot[m][:, None] + np.arange(6),
                np.concatenate([dpos, datt], axis=1)[m] * inv[m][:, None],
            )
            slot = lm_slot[kk[ok]]
            m = slot >= 0
            add(
                np.broadcast_to(rr[m][:, None], (int(m.sum()), 3)),
                r_size + 3 * slot[m][:, None] + eye3,
                n_[m] / nc_[m][:, None] * inv[m][:, None],
            )
            if nr and k:
                om = omegas[ii[ok]]  # (k, 4, 3)
                wn = np.cross(om, n_[:, None, :])
                d = (
                    np.einsum("kci,ki->kc", np.cross(om, x_[:, None, :]), n_)
                    + np.einsum("kci,ki->kc", wn, x_ - w_)
                    - mod_[:, None] * np.einsum("kci,ki->kc", wn, c3_)
                ) / nc_[:, None]
                add(
                    np.broadcast_to(rr[:, None], (k, 4)),
                    np.broadcast_to(6 * n_s + np.arange(4), (k, 4)),
                    d * inv[:, None],
                )
            res.append(rng_res[ok] * inv)
            n_rows += k
        n_par = r_size + 3 * int((lm_slot >= 0).sum())
        jac = sp.coo_matrix(
            (
                np.concatenate(vals) if vals else np.zeros(0),
                (
                    np.concatenate(rows) if rows else np.zeros(0, int),
                    np.concatenate(cols) if cols else np.zeros(0, int),
                ),
            ),
            shape=(n_rows, n_par),
        ).tocsr()
        e = np.concatenate(res) if res else np.zeros(0)
        return jac, e, tie_res, ov_res, rng_res

    # -- one linearisation ---------------------------------------------------------------------------
    def system(self, state: _State) -> tuple[NormalSystem, dict]:
        while True:
            rot = self.rotations(state)
            wb, ab = self.body(state, rot)
            frames = np.swapaxes(rot, 1, 2)
            omegas = (
                _partials(state.rotation, self.p.times_s, self.epoch)
                if self.solve_rot
                else np.zeros((self.n_img, 4, 3))
            )
            jac = self.lin.linearize(wb, ab, frames, omegas, state.landmarks)
            img_slot, lm_slot = self.slots()
            n_s, m_s = int((img_slot >= 0).sum()), int((lm_slot >= 0).sum())
            nr = 4 if self.solve_rot else 0
            r_size = 6 * n_s + nr
            used = (
                self.usable()
                & jac.valid
                & ~self.frozen_img[self.p.obs_image]
                & ~self.frozen_lm[self.p.obs_landmark]
            )
            weight = self.p.obs_information * used[:, None, None]
            oi_slot = img_slot[self.p.obs_image]
            ol_slot = lm_slot[self.p.obs_landmark]
            blocks = self.lin.accumulate(oi_slot, ol_slot, weight, nr, n_s, m_s)
            e_jac, e_res, tie_res, ov_res, rng_res = self.extra(
                state, rot, wb, ab, omegas, img_slot, lm_slot, r_size
            )
            system = NormalSystem(
                image_slot=img_slot,
                landmark_slot=lm_slot,
                n_rotation=nr,
                obs_image=self.p.obs_image,
                obs_image_slot=oi_slot,
                obs_landmark_slot=ol_slot,
                weight=weight,
                residual=jac.residual,
                j_image=jac.image,
                j_landmark=jac.landmark,
                j_rotation=jac.rotation,
                extra_jacobian=e_jac,
                extra_residual=e_res,
                **blocks,
            )
            if not self.check_blocks(system, state):
                continue
            return system, {
                "valid": jac.valid,
                "used": used,
                "ties": tie_res,
                "overlaps": ov_res,
                "ranges": rng_res,
            }

    def check_blocks(self, system: NormalSystem, state: _State) -> bool:
        """Freeze landmarks / images whose normal block is (nearly) singular; False if any was frozen."""
        ete = (system.extra_jacobian.T @ system.extra_jacobian).tocsr()
        bad_any = False
        if system.n_landmarks_solved:
            vd, _ = _landmark_diagonal(system, ete)
            ev = np.linalg.eigvalsh(vd)
            bad = ~(ev[:, 0] > _COND_LIMIT * ev[:, 2]) | ~(ev[:, 2] > 0)
            if np.any(bad):
                idx = np.flatnonzero(system.landmark_slot >= 0)[bad]
                self.frozen_lm[idx] = True
                self.lm_flags[idx] |= FLAG_ILL_CONDITIONED
                bad_any = True
        n_s = system.n_images_solved
        if n_s:
            blocks = system.image_hh.copy()
            ii = (6 * np.arange(n_s))[:, None, None] + np.arange(6)[None, :, None]
            jj = (6 * np.arange(n_s))[:, None, None] + np.arange(6)[None, None, :]
            blocks += ete[: 6 * n_s, : 6 * n_s].toarray()[ii, jj]
            # scale positions and angles alike before comparing eigenvalues
            d = np.sqrt(np.abs(np.einsum("nii->ni", blocks)))
            d[d == 0] = 1.0
            ev = np.linalg.eigvalsh(blocks / d[:, :, None] / d[:, None, :])
            bad = ~(ev[:, 0] > _COND_LIMIT * ev[:, 5]) | ~(ev[:, 5] > 0)
            if np.any(bad):
                idx = np.flatnonzero(system.image_slot >= 0)[bad]
                self.frozen_img[idx] = True
                self.img_flags[idx] |= FLAG_ILL_CONDITIONED
                bad_any = True
        if bad_any:
            self.refreeze(state)
        return not bad_any

    def apply(self, state: _State, system: NormalSystem, step: np.ndarray) -> _State:
        new = state.copy()
        img = np.flatnonzero(system.image_slot >= 0)
        n_s = len(img)
        if n_s:
            d = step[: 6 * n_s].reshape(n_s, 6)
            new.position[img] += d[:, :3]
            new.axes[img] = new.axes[img] @ np.swapaxes(_expm(d[:, 3:]), 1, 2)
        if system.n_rotation:
            new.rotation = new.rotation + step[6 * n_s : 6 * n_s + 4]
            new.rotation[3] = float(_wrap(new.rotation[3]))
        lm = np.flatnonzero(system.landmark_slot >= 0)
        if len(lm):
            new.landmarks[lm] += step[system.n_reduced :].reshape(-1, 3)
        return new

    # -- Gauss-Newton ---------------------------------------------------------------------------------
    def gauss_newton(self, state: _State) -> tuple[_State, NormalSystem, dict, bool, int]:
        s = self.s
        prev = None  # (cost, residual, extra residual, used) at the base state
        base = state
        step = None
        halvings = 0
        it = 0
        while True:
            system, info = self.system(state)
            cost = system.chi2()
            if prev is not None:
                comparable = len(prev[2]) == len(system.extra_residual) and np.array_equal(
                    prev[3], info["used"]
                )
                finite = math.isfinite(cost)
                worse = not finite or cost > prev[0] * (1.0 + 1e-9) + 1e-12
                if (comparable or not finite) and worse and halvings < 12:
                    halvings += 1
                    step = 0.5 * step
                    state = self.apply(base, prev[4], step)
                    continue
                if not finite:  # no finite state along the step: stay at the base
                    state = base
                    system, info = self.system(state)
                    return state, system, info, False, it
                if comparable:
                    u = info["used"]
                    change = np.abs(system.residual[u] - prev[1][u]).max(initial=0.0)
                    change = max(change, np.abs(system.extra_residual - prev[2]).max(initial=0.0))
                    if change <= s.tolerance:
                        return state, system, info, True, it
            if it >= s.max_iterations:
                return state, system, info, False, it
            step = solve_normal_system(system).step
            prev = (cost, system.residual, system.extra_residual, info["used"], system)
            base = state
            state = self.apply(base, system, step)
            halvings = 0
            it += 1

    def outliers(self, system: NormalSystem, used: np.ndarray) -> np.ndarray:
        """Indices of observations to reject in this round."""
        s = self.s
        r = system.residual
        score = np.zeros(self.n_obs)
        if s.outlier_px is not None:
            meas = np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", r, self.projector, r), 0.0))
            score = np.maximum(score, meas / s.outlier_px)
        if s.outlier_sigma is not None:
            norm = np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", r, self.p.obs_information, r), 0.0))
            score = np.maximum(score, norm / s.outlier_sigma)
        score[~used] = 0.0
        worst = score.max(initial=0.0)
        if worst <= 1.0:
            return np.zeros(0, dtype=np.int64)
        cand = np.flatnonzero((score > 1.0) & (score >= 0.5 * worst))
        # at most one per landmark per round: an outlier drags its landmark, which inflates the residuals
        # of that landmark's good observations; they recover once the outlier is gone
        cand = cand[np.argsort(-score[cand], kind="stable")]
        _, first = np.unique(self.p.obs_landmark[cand], return_index=True)
        return np.sort(cand[first])

    def run(self) -> GeometrySolution:
        s = self.s
        state = self.state
        # landmarks behind the camera at the start are unusable
        rot = self.rotations(state)
        wb, ab = self.body(state, rot)
        jac0 = self.lin.linearize(
            wb, ab, np.swapaxes(rot, 1, 2), np.zeros((self.n_img, 4, 3)), state.landmarks
        )
        self.obs_flags[~jac0.valid] |= OBS_BEHIND_CAMERA
        total, rounds = 0, 0
        while True:
            self.refreeze(state)
            state, system, info, converged, it = self.gauss_newton(state)
            total += it
            if rounds >= s.max_rejection_rounds or (s.outlier_px is None and s.outlier_sigma is None):
                break
            bad = self.outliers(system, info["used"])
            if not len(bad):
                break
            self.obs_flags[bad] |= OBS_OUTLIER
            rounds += 1
        return self.finish(state, system, info, converged, total, rounds)

    def finish(self, state, system, info, converged, iterations, rounds) -> GeometrySolution:
        p, s = self.p, self.s
        used = info["used"]
        self.obs_flags[~info["valid"]] |= OBS_BEHIND_CAMERA
        frozen_obs = (self.frozen_img[p.obs_image] | self.frozen_lm[p.obs_landmark]) & self.usable()
        self.obs_flags[frozen_obs] |= OBS_FROZEN
        chi2 = system.chi2()
        n_rows = int(self.rank[used].sum()) + len(system.extra_residual)
        dof = n_rows - system.n_parameters
        sigma0 = math.sqrt(chi2 / dof) if dof > 0 else 1.0
        factor = chi2 / dof if (s.scale_covariance and dof > 0) else 1.0
        sol = solve_normal_system(system, covariance=True)
        n_s = system.n_images_solved
        # image covariances
        img_cov = _diag_cov(
            np.concatenate(
                [
                    np.repeat(p.sigma_position_m[:, None] ** 2, 3, 1),
                    np.repeat(p.sigma_pointing_rad[:, None] ** 2, 3, 1),
                ],
                axis=1,
            ),
            6,
        )
        idx = np.flatnonzero(system.image_slot >= 0)
        if len(idx):
            blocks = sol.reduced_covariance[: 6 * n_s, : 6 * n_s].reshape(n_s, 6, n_s, 6)
            img_cov[idx] = blocks[np.arange(n_s), :, np.arange(n_s), :] * factor
        lm_cov = _diag_cov(np.repeat(p.landmark_sigma_m[:, None] ** 2, 3, 1), 3)
        idx = np.flatnonzero(system.landmark_slot >= 0)
        if len(idx):
            lm_cov[idx] = sol.landmark_covariance * factor
        rot_cov = None
        spin = None
        if self.has_rot:
            spin = _spin_from_params(state.rotation, self.epoch)
            if self.solve_rot:
                c = sol.reduced_covariance[6 * n_s :, 6 * n_s :] * factor
                j = np.eye(4)
                j[3, 2] = -self.epoch
                rot_cov = j @ c @ j.T
            else:
                sg = np.full(4, np.inf) if p.rotation_sigma is None else p.rotation_sigma
                rot_cov = _diag_cov((sg**2)[None], 4)[0]
        rot = self.rotations(state)
        wb, ab = self.body(state, rot)
        cams = [replace(c, position=wb[i], axes=ab[i]) for i, c in enumerate(p.cameras)]
        r = system.residual
        meas2 = np.maximum(np.einsum("ni,nij,nj->n", r, self.projector, r), 0.0)
        norm = np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", r, p.obs_information, r), 0.0))

        def per(index, n):
            cnt = np.bincount(index[used], minlength=n).astype(np.int64)
            ss = np.bincount(index[used], weights=meas2[used], minlength=n)
            rms = np.sqrt(ss / np.maximum(cnt, 1))
            rej = np.bincount(index, weights=(self.obs_flags & OBS_OUTLIER) > 0, minlength=n) > 0
            return rms, cnt, rej

        img_rms, img_n, img_rej = per(p.obs_image, self.n_img)
        lm_rms, lm_n, lm_rej = per(p.obs_landmark, self.n_lm)
        self.img_flags[img_rej] |= FLAG_OUTLIERS
        self.lm_flags[lm_rej] |= FLAG_OUTLIERS
        return GeometrySolution(
            cameras=cams,
            landmarks=state.landmarks.copy(),
            rotation=spin,
            image_covariance=img_cov,
            landmark_covariance=lm_cov,
            rotation_covariance=rot_cov,
            residuals=r.copy(),
            normalized_residuals=norm,
            used=used.copy(),
            obs_flags=self.obs_flags.copy(),
            image_rms_px=img_rms,
            image_n_obs=img_n,
            image_flags=self.img_flags.copy(),
            landmark_rms_px=lm_rms,
            landmark_n_obs=lm_n,
            landmark_flags=self.lm_flags.copy(),
            tie_residuals_m=np.asarray(info["ties"], dtype=np.float64).reshape(-1, 3),
            overlap_residuals_m=np.asarray(info["overlaps"], dtype=np.float64),
            range_residuals_m=np.asarray(info["ranges"], dtype=np.float64),
            chi2=float(chi2),
            dof=int(dof),
            sigma0=float(sigma0),
            iterations=int(iterations),
            rejection_rounds=int(rounds),
            converged=bool(converged),
        )


def _solver(problem: GeometryProblem, settings: SolveSettings | None, device: str | None) -> _Solver:
    if not isinstance(problem, GeometryProblem):
        raise SpcwarpError("problem must be a GeometryProblem")
    settings = SolveSettings() if settings is None else settings
    if not isinstance(settings, SolveSettings):
        raise SpcwarpError("settings must be a SolveSettings")
    return _Solver(problem, settings, resolve_device(device))


def normal_system(
    problem: GeometryProblem, *, settings: SolveSettings | None = None, device: str | None = None
) -> NormalSystem:
    """The linear system of the first Gauss-Newton step of :func:`solve_geometry` (at the start).

    Images and landmarks without enough data are left out (as :func:`solve_geometry` does);
    ``solve_normal_system`` solves it with the Schur complement,
    :func:`spcwarp.geometry.reference.dense_solve_reference` without.

    Parameters
    ----------
    problem : GeometryProblem
    settings : SolveSettings, keyword-only
    device : str, keyword-only
        Warp device of the linearisation kernels.

    Returns
    -------
    NormalSystem

    References
    ----------
    Gaskell et al. (2008), Eq. 6-11.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.geometry.solve import GeometryProblem, normal_system
    >>> cams = [Camera.look_at([x, 0.0, 5000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
    ...                        width=1024, height=1024) for x in (-500.0, 500.0)]
    >>> X = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 10.0], [-80.0, 60.0, -5.0]])
    >>> oi, ol = np.repeat([0, 1], 3), np.tile([0, 1, 2], 2)
    >>> px = np.concatenate([c.project(X)[:, :2] for c in cams])
    >>> p = GeometryProblem(cams, [0.0, 0.0], 1.0, 1e-4, X, np.inf, oi, ol, px, np.eye(2))
    >>> ns = normal_system(p, device="cpu")
    >>> ns.n_reduced, ns.n_parameters, ns.extra_jacobian.shape, float(np.abs(ns.residual).max()) < 1e-9
    (12, 21, (12, 21), True)
    """
    solver = _solver(problem, settings, device)
    state = solver.state
    rot = solver.rotations(state)
    wb, ab = solver.body(state, rot)
    jac0 = solver.lin.linearize(
        wb, ab, np.swapaxes(rot, 1, 2), np.zeros((solver.n_img, 4, 3)), state.landmarks
    )
    solver.obs_flags[~jac0.valid] |= OBS_BEHIND_CAMERA
    solver.refreeze(state)
    return solver.system(state)[0]


def solve_geometry(
    problem: GeometryProblem, *, settings: SolveSettings | None = None, device: str | None = None
) -> GeometrySolution:
    """Estimate image states, landmark positions and the rotation model (Gauss-Newton, float64).

    Minimises the weighted sum of squares of the image-space residuals ``y - x`` of every used
    observation (information ``M``) and of the prior, tie, overlap and range terms (see the module
    docstring and :class:`GeometryProblem`). Each step solves the normal equations with the
    landmarks eliminated (Schur complement: 3 x 3 landmark blocks, or a sparse factorisation when
    overlap terms couple landmarks); the reduced system of the image corrections and the rotation
    parameters, of size ``6 n_images + 4``, is solved densely (Cholesky). After each solve,
    observations above the outlier thresholds are rejected and the solve is repeated.

    **Gauge.** Images and landmarks alone determine the configuration only up to a similarity
    transformation (a common translation, rotation and scale: 7 degrees of freedom) and, with a
    rotation model, a turn of the body frame about its spin axis traded against the spin phase.
    The solver imposes no constraint of its own: the priors fix the gauge, and the solution lies
    in the gauge of the priors. They must together fix

    - translation and rotation: finite ``sigma_position_m`` on at least two images and finite
      ``sigma_pointing_rad`` on at least one (or finite ``landmark_sigma_m`` on three
      non-collinear landmarks);
    - the scale: finite position priors on images at different positions, ties, or ranges;
    - with ``solve_rotation``: the longitude, by finite ``landmark_sigma_m`` on some landmarks or
      a phase prior (``rotation_sigma[3]``).

    Where they do not, the reduced system is singular and :class:`SpcwarpError` is raised. With
    noise-free observations and priors centred on the true states, the truth is the solution.

    **Degenerate cases** never give NaN: a landmark seen in fewer than
    ``min_observations_per_landmark`` images (ranges and overlaps counting one each), an image with
    fewer than ``min_landmarks_per_image`` landmarks, and any landmark or image whose normal block
    is singular are not estimated: they keep their prior (input landmark position; prior camera),
    their covariance is the prior's (``inf`` where there is none) and they are flagged
    (``FLAG_FEW_OBSERVATIONS``, ``FLAG_ILL_CONDITIONED``); their observations are unused
    (``OBS_FROZEN``). Observations behind the camera are unused (``OBS_BEHIND_CAMERA``).

    Parameters
    ----------
    problem : GeometryProblem
    settings : SolveSettings, keyword-only
        Default ``SolveSettings()``.
    device : str, keyword-only
        Warp device of the per-observation linearisation (default Warp's default device); the
        reduced solve runs on the host.

    Returns
    -------
    GeometrySolution
        Per-image corrections and covariances are in the correction frame (inertial when the
        problem has a rotation model, else body); cameras are returned in the body frame under
        the estimated rotation.

    Raises
    ------
    SpcwarpError
        Bad input, ties without a sigma, a pole at a celestial pole with ``solve_rotation``, or a
        gauge the priors leave free.

    References
    ----------
    Gaskell et al. (2008), Eq. 6-11; docs/method.md section 6.

    Examples
    --------
    Three images of a small patch, started 1 mrad and 10 m off, priors at the truth:

    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.geometry.solve import GeometryProblem, solve_geometry
    >>> rng = np.random.default_rng(0)
    >>> X = np.c_[rng.uniform(-300, 300, (12, 2)), rng.uniform(-20, 20, 12)]
    >>> truth = [Camera.look_at([x, y, 5000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
    ...                         width=1024, height=1024) for x, y in ((-800, 0), (800, 0), (0, 700))]
    >>> oi, ol = np.repeat(np.arange(3), 12), np.tile(np.arange(12), 3)
    >>> px = np.concatenate([c.project(X)[:, :2] for c in truth])
    >>> from scipy.spatial.transform import Rotation
    >>> tilt = Rotation.from_rotvec([0.0, 1e-3, 0.0]).as_matrix()
    >>> start = [Camera(c.position + 10.0, c.axes @ tilt.T, 0.1, 1e-5, 1024, 1024) for c in truth]
    >>> p = GeometryProblem(start, np.zeros(3), 25.0, 1e-3, X + 1.0, np.inf, oi, ol, px, np.eye(2),
    ...                     prior_cameras=truth)
    >>> sol = solve_geometry(p, device="cpu")
    >>> sol.converged, round(float(np.abs(sol.landmarks - X).max()), 6)
    (True, 0.0)
    >>> float(np.abs(sol.residuals).max()) < 1e-6, sol.image_covariance.shape
    (True, (3, 6, 6))
    """
    return _solver(problem, settings, device).run()


def residual_report(
    solution: GeometrySolution,
    image_names: Sequence[str] | None = None,
    landmark_names: Sequence[str] | None = None,
) -> dict:
    """A JSON-ready summary of a solution: totals, per-image and per-landmark residuals and flags.

    Like SPC's RESIDUALS file: per landmark and per image the RMS residual (pixels, along the
    measured directions), the number of used and rejected observations and the flags by name.
    Non-finite values (``inf`` prior covariances) become ``None``
    (:func:`spcwarp.core.jsonsafe.sanitize`).

    Parameters
    ----------
    solution : GeometrySolution
    image_names, landmark_names : sequence of str, optional
        Default ``"0", "1", ...``.

    Returns
    -------
    dict
        ``chi2``, ``dof``, ``sigma0``, ``iterations``, ``rejection_rounds``, ``converged``,
        ``n_observations``, ``n_used``, ``n_rejected``, ``rms_px``; ``images`` and ``landmarks``:
        lists of ``{name, rms_px, n_obs, flags, sigma...}``; ``rotation`` when there is a model.

    References
    ----------
    Gaskell et al. (2008), Eq. 6-11.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.geometry.solve import GeometryProblem, residual_report, solve_geometry
    >>> cams = [Camera.look_at([x, 0.0, 5000.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
    ...                        width=1024, height=1024) for x in (-500.0, 500.0)]
    >>> X = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 10.0], [-80.0, 60.0, -5.0]])
    >>> oi, ol = np.repeat([0, 1], 3), np.tile([0, 1, 2], 2)
    >>> px = np.concatenate([c.project(X)[:, :2] for c in cams])
    >>> p = GeometryProblem(cams, [0.0, 0.0], 1.0, 1e-4, X, np.inf, oi, ol, px, np.eye(2))
    >>> rep = residual_report(solve_geometry(p, device="cpu"), image_names=["a", "b"])
    >>> rep["images"][1]["name"], rep["images"][1]["n_obs"], rep["n_used"], rep["converged"]
    ('b', 3, 6, True)
    """
    sol = solution
    n_img, n_lm = len(sol.image_rms_px), len(sol.landmark_rms_px)
    image_names = [str(i) for i in range(n_img)] if image_names is None else [str(n) for n in image_names]
    landmark_names = (
        [str(i) for i in range(n_lm)] if landmark_names is None else [str(n) for n in landmark_names]
    )
    if len(image_names) != n_img or len(landmark_names) != n_lm:
        raise SpcwarpError(f"residual_report needs {n_img} image names and {n_lm} landmark names")
    used = sol.used
    n_used = int(sol.image_n_obs.sum())
    total = float(np.sum(sol.image_rms_px**2 * sol.image_n_obs))
    images = []
    for i in range(n_img):
        images.append(
            {
                "name": image_names[i],
                "rms_px": float(sol.image_rms_px[i]),
                "n_obs": int(sol.image_n_obs[i]),
                "flags": flag_names(int(sol.image_flags[i])),
                "sigma_position_m": np.sqrt(np.diag(sol.image_covariance[i])[:3]),
                "sigma_pointing_rad": np.sqrt(np.diag(sol.image_covariance[i])[3:]),
            }
        )
    landmarks = []
    for k in range(n_lm):
        landmarks.append(
            {
                "name": landmark_names[k],
                "rms_px": float(sol.landmark_rms_px[k]),
                "n_obs": int(sol.landmark_n_obs[k]),
                "flags": flag_names(int(sol.landmark_flags[k])),
                "sigma_m": np.sqrt(np.diag(sol.landmark_covariance[k])),
            }
        )
    out: dict[str, Any] = {
        "chi2": sol.chi2,
        "dof": sol.dof,
        "sigma0": sol.sigma0,
        "iterations": sol.iterations,
        "rejection_rounds": sol.rejection_rounds,
        "converged": sol.converged,
        "n_observations": int(len(used)),
        "n_used": int(used.sum()),
        "n_rejected": int(((sol.obs_flags & OBS_OUTLIER) > 0).sum()),
        "rms_px": math.sqrt(total / n_used) if n_used else 0.0,
        "images": images,
        "landmarks": landmarks,
    }
    if sol.rotation is not None:
        ra, dec = sol.rotation.ra_dec_deg
        sig = np.sqrt(np.diag(sol.rotation_covariance))
        out["rotation"] = {
            "pole_ra_deg": ra,
            "pole_dec_deg": dec,
            "rate_rad_s": sol.rotation.rate,
            "phase_rad": sol.rotation.phase,
            "sigma": {
                "ra_deg": math.degrees(sig[0]),
                "dec_deg": math.degrees(sig[1]),
                "rate_rad_s": sig[2],
                "phase_rad": sig[3],
            },
        }
    return sanitize(out)
