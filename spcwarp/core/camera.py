"""The camera model (docs/camera.md, docs/method.md section 1, Eq. 1): one :class:`Camera` type for every stage.

The pixel convention is pinned in :mod:`spcwarp.kernels.core.camera`: ``sample = s0 + X1 / p``,
``line = l0 + X2 / p``, pixel ``[row, col]`` centred at ``(col + 0.5, row + 0.5)``, ``c1`` along
increasing sample, ``c2`` along increasing line, ``c3`` the boresight (``c1 x c2 = c3``).
A camera may carry SPC's K-matrix and distortion terms and a Brown-Conrady radial/tangential model
(:class:`Distortion`); docs/camera.md gives the chain. The float64 numpy methods here are the
reference; the Warp functions are what kernels use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from spcwarp.core.errors import FieldError, SpcwarpError
from spcwarp.core.runtime import init
from spcwarp.kernels.core import camera as kcam

NEWTON_MAX_ITERATIONS = 50
"""Most Newton iterations :meth:`Camera.undistort` takes per pixel (float64, host)."""

NEWTON_TOLERANCE_PX = 1e-9
"""Largest reprojection residual, pixels, for which :meth:`Camera.undistort` calls a pixel converged."""

_INVERTIBILITY_GRID = 17  # pixels per side of the grid on which a non-pinhole camera is checked
_INVERTIBLE: dict[tuple, tuple[float, float] | None] = {}  # intrinsics -> None (fine) or a failing pixel


def _float_tuple(value: Any, n: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise SpcwarpError(f"{what} must be {n} finite numbers") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise SpcwarpError(f"{what} must be {n} finite numbers")
    return vals


@dataclass(frozen=True)
class Distortion:
    """Lens distortion terms of a :class:`Camera` (docs/camera.md); all zero means no distortion.

    The Brown-Conrady terms act first, on normalised coordinates ``(a, b) = (x / f, y / f)``; the
    SPC terms then act on focal-plane metres (the SUMFILE ``DISTORTION`` line converted to SI).

    Attributes
    ----------
    spc : (4,) float
        SPC's (D1, D2, D3, D4): D1 dimensionless (> -1), D2 per square metre, D3 and D4 per metre.
        ``X = x (1 + D1)``, ``Y = y (1 + D1)``, then both times ``1 + D2 (X^2 + Y^2) + D3 Y + D4 X``.
    radial : (3,) float
        Brown-Conrady (k1, k2, k3), dimensionless: factor ``1 + k1 r^2 + k2 r^4 + k3 r^6``.
    tangential : (2,) float
        Brown-Conrady (p1, p2), dimensionless (the OpenCV convention).

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (the pinhole these terms perturb); Brown (1966), "Decentering
    distortion of lenses".

    Examples
    --------
    >>> from spcwarp.core.camera import Distortion
    >>> Distortion(radial=(0.1, 0.0, 0.0)).is_zero, Distortion().is_zero
    (False, True)
    >>> Distortion(spc=(-1.0, 0.0, 0.0, 0.0))
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: distortion field 'spc': D1 must be greater than -1
    """

    spc: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    radial: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tangential: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        for name, n in (("spc", 4), ("radial", 3), ("tangential", 2)):
            object.__setattr__(self, name, _float_tuple(getattr(self, name), n, f"distortion field {name!r}"))
        if not self.spc[0] > -1.0:
            raise SpcwarpError("distortion field 'spc': D1 must be greater than -1")

    @property
    def is_zero(self) -> bool:
        """True when every term is zero (the camera is then distortion-free)."""
        return not any(self.spc + self.radial + self.tangential)

    def to_dict(self) -> dict:
        """JSON-ready dict: ``spc`` (SI, as the attribute), ``radial``, ``tangential``."""
        return {"spc": list(self.spc), "radial": list(self.radial), "tangential": list(self.tangential)}

    @classmethod
    def from_dict(cls, d: dict) -> Distortion:
        """Inverse of :meth:`to_dict`; missing keys are zero, a bad value raises ``FieldError``.

        Examples
        --------
        >>> from spcwarp.core.camera import Distortion
        >>> Distortion.from_dict({"radial": [0.1, 0, 0]}) == Distortion(radial=(0.1, 0.0, 0.0))
        True
        """
        if not isinstance(d, dict):
            raise FieldError("camera field 'distortion' must be an object")
        unknown = set(d) - {"spc", "radial", "tangential"}
        if unknown:
            raise FieldError(f"camera field 'distortion' has unknown key {sorted(unknown)[0]!r}")
        try:
            return cls(**{k: tuple(v) for k, v in d.items()})
        except (SpcwarpError, TypeError) as exc:
            raise FieldError(f"camera field 'distortion': {exc}") from None


@dataclass(frozen=True)
class Camera:
    """A camera on a spacecraft, in the body-fixed frame: a pinhole, optionally with SPC's K-matrix
    and distortion terms and a Brown-Conrady radial/tangential model (docs/camera.md).

    Attributes
    ----------
    position : (3,) float64, metres
        Spacecraft position W in the body frame.
    axes : (3, 3) float64
        Rows c1, c2, c3: the body-to-camera rotation; c3 is the boresight.
    focal_length : float, metres
    pixel_pitch : float, metres per pixel (square pixels); sets the K-matrix when ``kmatrix`` is None
        and the :attr:`ifov`
    width, height : int, pixels
    principal_point : (2,) float, pixels
        (s0, l0) in continuous pixel coordinates; defaults to the image centre.
    kmatrix : (2, 3) float64 or None
        Rows (sample, line), columns (X, Y, X Y) of focal-plane metres: pixels per metre, pixels per
        metre, pixels per square metre. None means ``[[1/p, 0, 0], [0, 1/p, 0]]`` (the plain pinhole).
    distortion : Distortion or None
        None (or all zero) means none.

    A camera with a K-matrix or distortion is checked on construction: the pixel-to-ray inverse must
    converge, without the mapping folding, on a grid over the whole image.

    References
    ----------
    Gaskell et al. (2008), Eq. 1.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera, Distortion
    >>> cam = Camera([0.0, 0.0, 1000.0], np.diag([1.0, -1.0, -1.0]), 0.1, 1e-5, 64, 48)
    >>> cam.principal_point, cam.ifov, cam.is_pinhole
    ((32.0, 24.0), 0.0001, True)
    >>> Camera([0.0, 0.0, 1000.0], 2 * np.eye(3), 0.1, 1e-5, 64, 48)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: camera axes must be a proper rotation (orthonormal rows, det +1)
    >>> bent = Camera([0.0, 0.0, 1000.0], np.diag([1.0, -1.0, -1.0]), 0.1, 1e-5, 64, 48,
    ...               distortion=Distortion(radial=(-0.2, 0.0, 0.0)))
    >>> bent.is_pinhole
    False
    """

    position: np.ndarray
    axes: np.ndarray
    focal_length: float
    pixel_pitch: float
    width: int
    height: int
    principal_point: tuple[float, float] = field(default=(math.nan, math.nan))
    kmatrix: np.ndarray | None = None
    distortion: Distortion | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.position, dtype=np.float64).reshape(3)
        axes = np.asarray(self.axes, dtype=np.float64).reshape(3, 3)
        if not np.all(np.isfinite(pos)) or not np.all(np.isfinite(axes)):
            raise SpcwarpError("camera position and axes must be finite")
        if abs(np.linalg.det(axes) - 1.0) > 1e-6 or np.abs(axes @ axes.T - np.eye(3)).max() > 1e-6:
            raise SpcwarpError("camera axes must be a proper rotation (orthonormal rows, det +1)")
        if not (self.focal_length > 0 and self.pixel_pitch > 0):
            raise SpcwarpError("focal_length and pixel_pitch must be positive")
        if not (math.isfinite(self.focal_length) and math.isfinite(self.pixel_pitch)):
            raise SpcwarpError("focal_length and pixel_pitch must be finite")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise SpcwarpError("image width and height must be positive")
        pp = tuple(float(v) for v in self.principal_point)
        if math.isnan(pp[0]) or math.isnan(pp[1]):
            pp = (0.5 * int(self.width), 0.5 * int(self.height))
        if not (math.isfinite(pp[0]) and math.isfinite(pp[1])):
            raise SpcwarpError("camera principal_point must be finite")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "axes", axes)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "focal_length", float(self.focal_length))
        object.__setattr__(self, "pixel_pitch", float(self.pixel_pitch))
        object.__setattr__(self, "principal_point", pp)
        if self.kmatrix is not None:
            try:
                k = np.array(self.kmatrix, dtype=np.float64).reshape(2, 3)
            except (TypeError, ValueError):
                raise SpcwarpError("camera kmatrix must be a 2 x 3 array of numbers") from None
            if not np.all(np.isfinite(k)):
                raise SpcwarpError("camera kmatrix must be finite")
            if k[0, 0] * k[1, 1] - k[0, 1] * k[1, 0] == 0.0:
                raise SpcwarpError(
                    "camera kmatrix must have an invertible linear part (K11 K22 - K12 K21 != 0)"
                )
            k.setflags(write=False)
            object.__setattr__(self, "kmatrix", k)
        if self.distortion is not None and not isinstance(self.distortion, Distortion):
            raise SpcwarpError("camera distortion must be a Distortion (or None)")
        if not self.is_pinhole:
            self._check_invertible()

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def look_at(
        cls,
        position: np.ndarray,
        target: np.ndarray,
        *,
        up: np.ndarray = (0.0, 0.0, 1.0),
        focal_length: float,
        pixel_pitch: float,
        width: int,
        height: int,
        principal_point: tuple[float, float] = (math.nan, math.nan),
        kmatrix: np.ndarray | None = None,
        distortion: Distortion | None = None,
    ) -> Camera:
        """Camera at ``position`` (metres) looking at ``target`` with image "up" (-c2) near ``up``.

        Parameters
        ----------
        position, target : (3,) float, metres, body frame
        up : (3,) float, keyword-only; the body direction shown upwards in the image (replaced by
            the x or y axis when it is parallel to the boresight)
        focal_length, pixel_pitch : float, metres, keyword-only
        width, height : int, pixels, keyword-only
        principal_point : (2,) float, pixels, keyword-only; default the image centre
        kmatrix : (2, 3) float or None, keyword-only; see :class:`Camera`
        distortion : Distortion or None, keyword-only

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.core.camera import Camera
        >>> cam = Camera.look_at([1000.0, 0.0, 0.0], [0.0, 0.0, 0.0], focal_length=0.1,
        ...                      pixel_pitch=1e-5, width=100, height=100)
        >>> np.round(cam.axes, 6) + 0.0  # rows c1 (+y), c2 (-z: image up is +z), c3 (the boresight)
        array([[ 0.,  1.,  0.],
               [ 0.,  0., -1.],
               [-1.,  0.,  0.]])
        """
        position = np.asarray(position, dtype=np.float64)
        c3 = np.asarray(target, dtype=np.float64) - position
        n = np.linalg.norm(c3)
        if n == 0:
            raise SpcwarpError("camera position and target coincide")
        c3 /= n
        up = np.asarray(up, dtype=np.float64)
        if abs(np.dot(up, c3)) > 0.999 * np.linalg.norm(up):
            up = np.array([1.0, 0.0, 0.0]) if abs(c3[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        c2 = -(up - np.dot(up, c3) * c3)
        c2 /= np.linalg.norm(c2)
        c1 = np.cross(c2, c3)
        return cls(
            position,
            np.stack([c1, c2, c3]),
            focal_length,
            pixel_pitch,
            width,
            height,
            principal_point,
            kmatrix=kmatrix,
            distortion=distortion,
        )

    # -- properties ---------------------------------------------------------------------------
    @property
    def ifov(self) -> float:
        """Instantaneous field of view of one pixel, radians (``pixel_pitch / focal_length``)."""
        return self.pixel_pitch / self.focal_length

    def gsd(self, distance: float) -> float:
        """Ground sample distance (metres per pixel) at ``distance`` metres along the boresight.

        Examples
        --------
        >>> from spcwarp.core.camera import Camera
        >>> cam = Camera.look_at([1000.0, 0.0, 0.0], [0.0, 0.0, 0.0], focal_length=0.1,
        ...                      pixel_pitch=1e-5, width=100, height=100)
        >>> cam.gsd(1000.0), cam.gsd(250.0)
        (0.1, 0.025)
        """
        return distance * self.ifov

    @property
    def k_matrix(self) -> np.ndarray:
        """(2, 3) float64 K-matrix in effect (``kmatrix``, or the pinhole's ``[[1/p, 0, 0], [0, 1/p, 0]]``).

        Units: pixels per metre (columns X and Y), pixels per square metre (column X Y).
        """
        if self.kmatrix is not None:
            return np.array(self.kmatrix)
        return np.array([[1.0 / self.pixel_pitch, 0.0, 0.0], [0.0, 1.0 / self.pixel_pitch, 0.0]])

    @property
    def is_pinhole(self) -> bool:
        """True for the plain pinhole: no K-matrix (or exactly the default one) and no distortion.

        Such a camera takes the original formula everywhere (host and device), bit for bit.
        """
        k_default = self.kmatrix is None or np.array_equal(
            self.kmatrix, [[1.0 / self.pixel_pitch, 0.0, 0.0], [0.0, 1.0 / self.pixel_pitch, 0.0]]
        )
        return k_default and (self.distortion is None or self.distortion.is_zero)

    # -- float64 reference --------------------------------------------------------------------
    def _chain(
        self, a: np.ndarray, b: np.ndarray, *, jacobian: bool = False, parameters: bool = False
    ) -> dict:
        """Pixel offsets (sample - s0, line - l0) of normalised coordinates (a, b): the general chain.

        Returns a dict with ``offset`` (n, 2); with ``jacobian`` also ``J`` (n, 2, 2), d offset /
        d(a, b); with ``parameters`` also the partials of :meth:`parameter_jacobians`.
        """
        k = self.k_matrix
        dist = self.distortion or Distortion()
        k1, k2, k3 = dist.radial
        p1, p2 = dist.tangential
        d1, d2, d3, d4 = dist.spc
        f = self.focal_length
        r2 = a * a + b * b
        rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        ad = a * rad + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a)
        bd = b * rad + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b
        e = f * (1.0 + d1)
        u = e * ad
        v = e * bd
        g = 1.0 + d2 * (u * u + v * v) + d3 * v + d4 * u
        x = u * g
        y = v * g
        out = {
            "offset": np.stack(
                [k[0, 0] * x + k[0, 1] * y + k[0, 2] * x * y, k[1, 0] * x + k[1, 1] * y + k[1, 2] * x * y],
                axis=-1,
            )
        }
        if not (jacobian or parameters):
            return out
        n = a.shape[0]
        jk = np.empty((n, 2, 2))
        jk[:, 0, 0] = k[0, 0] + k[0, 2] * y
        jk[:, 0, 1] = k[0, 1] + k[0, 2] * x
        jk[:, 1, 0] = k[1, 0] + k[1, 2] * y
        jk[:, 1, 1] = k[1, 1] + k[1, 2] * x
        gu = 2.0 * d2 * u + d4
        gv = 2.0 * d2 * v + d3
        js = np.empty((n, 2, 2))
        js[:, 0, 0] = g + u * gu
        js[:, 0, 1] = u * gv
        js[:, 1, 0] = v * gu
        js[:, 1, 1] = g + v * gv
        juv = jk @ js  # d offset / d(u, v)
        if jacobian:
            drad = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)
            cross = 2.0 * a * b * drad + 2.0 * p1 * a + 2.0 * p2 * b
            jb = np.empty((n, 2, 2))
            jb[:, 0, 0] = rad + 2.0 * a * a * drad + 2.0 * p1 * b + 6.0 * p2 * a
            jb[:, 0, 1] = cross
            jb[:, 1, 0] = cross
            jb[:, 1, 1] = rad + 2.0 * b * b * drad + 6.0 * p1 * b + 2.0 * p2 * a
            out["J"] = juv @ (e * jb)
            # on the branch of the centre: every stage keeps its orientation and its scale factor positive
            out["branch"] = (
                (rad > 0)
                & (g > 0)
                & (np.linalg.det(jb) > 0)
                & (np.linalg.det(js) > 0)
                & (np.linalg.det(jk) * (k[0, 0] * k[1, 1] - k[0, 1] * k[1, 0]) > 0)
            )
        if parameters:

            def through(m: np.ndarray, du: np.ndarray, dv: np.ndarray) -> np.ndarray:
                return m @ np.stack([du, dv], axis=-1)[..., None]

            out["focal_length"] = through(juv, (1.0 + d1) * ad, (1.0 + d1) * bd)[..., 0]
            sq = u * u + v * v
            out["spc"] = np.concatenate(
                [
                    through(juv, f * ad, f * bd),
                    through(jk, u * sq, v * sq),
                    through(jk, u * v, v * v),
                    through(jk, u * u, v * u),
                ],
                axis=-1,
            )
            out["radial"] = np.concatenate(
                [through(juv, e * a * r2**i, e * b * r2**i) for i in (1, 2, 3)], axis=-1
            )
            out["tangential"] = np.concatenate(
                [
                    through(juv, e * 2.0 * a * b, e * (r2 + 2.0 * b * b)),
                    through(juv, e * (r2 + 2.0 * a * a), e * 2.0 * a * b),
                ],
                axis=-1,
            )
            dk = np.zeros((n, 2, 6))
            dk[:, 0, 0], dk[:, 0, 1], dk[:, 0, 2] = x, y, x * y
            dk[:, 1, 3], dk[:, 1, 4], dk[:, 1, 5] = x, y, x * y
            out["kmatrix"] = dk
        return out

    def _normalised(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Camera-frame coordinates of body-frame points: (d, x, z) with x = d @ axes.T, z = x[:, 2]."""
        d = np.atleast_2d(np.asarray(points, dtype=np.float64)) - self.position
        x = d @ self.axes.T
        return d, x, x[:, 2]

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project body-frame points (Eq. 1, then the K-matrix and distortion of docs/camera.md).

        Parameters
        ----------
        points : (n, 3) float, metres

        Returns
        -------
        (n, 3) float64
            (sample, line, depth); depth is (P - W) . c3 in metres, sample/line are NaN where
            depth <= 0 (behind the camera) and, with a K-matrix or distortion, where the point lies
            beyond a fold of the model (off the branch of the image centre, see :meth:`undistort`),
            where the polynomial would put it back into the image at a wrong place.

        References
        ----------
        Gaskell et al. (2008), Eq. 1.

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.core.camera import Camera
        >>> cam = Camera.look_at([1000.0, 0.0, 0.0], [0.0, 0.0, 0.0], focal_length=0.1,
        ...                      pixel_pitch=1e-5, width=100, height=100)
        >>> np.round(cam.project([[0.0, 0.0, 0.0], [0.0, 1.0, 0.5], [2000.0, 0.0, 0.0]]), 6).tolist()
        [[50.0, 50.0, 1000.0], [60.0, 45.0, 1000.0], [nan, nan, -1000.0]]
        """
        d = np.atleast_2d(np.asarray(points, dtype=np.float64)) - self.position
        z = d @ self.axes[2]
        if self.is_pinhole:
            with np.errstate(divide="ignore", invalid="ignore"):
                x1 = self.focal_length * (d @ self.axes[0]) / z
                x2 = self.focal_length * (d @ self.axes[1]) / z
            s = self.principal_point[0] + x1 / self.pixel_pitch
            l = self.principal_point[1] + x2 / self.pixel_pitch
        else:
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                out = self._chain((d @ self.axes[0]) / z, (d @ self.axes[1]) / z, jacobian=True)
            s = self.principal_point[0] + out["offset"][:, 0]
            l = self.principal_point[1] + out["offset"][:, 1]
            s[~out["branch"]] = np.nan
            l[~out["branch"]] = np.nan
        s[z <= 0] = np.nan
        l[z <= 0] = np.nan
        return np.stack([s, l, z], axis=-1)

    def _dsl_dx(self, x: np.ndarray) -> np.ndarray:
        """(n, 2, 3) d(sample, line) / d(camera-frame coordinates X1, X2, X3)."""
        n = len(x)
        if self.is_pinhole:
            k = self.focal_length / (self.pixel_pitch * x[:, 2])
            dsl_dx = np.zeros((n, 2, 3))
            dsl_dx[:, 0, 0] = k
            dsl_dx[:, 0, 2] = -k * x[:, 0] / x[:, 2]
            dsl_dx[:, 1, 1] = k
            dsl_dx[:, 1, 2] = -k * x[:, 1] / x[:, 2]
            return dsl_dx
        a, b = x[:, 0] / x[:, 2], x[:, 1] / x[:, 2]
        dab = np.zeros((n, 2, 3))
        dab[:, 0, 0] = 1.0 / x[:, 2]
        dab[:, 0, 2] = -a / x[:, 2]
        dab[:, 1, 1] = 1.0 / x[:, 2]
        dab[:, 1, 2] = -b / x[:, 2]
        return self._chain(a, b, jacobian=True)["J"] @ dab

    def jacobians(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Partial derivatives of the projection (Eq. 1, K-matrix and distortion included), float64.

        The attitude perturbation is a small rotation ``theta`` (radians, body frame) of the camera
        axes, ``c_i -> c_i + theta x c_i``, so ``dX_i/dtheta = c_i x (P - W)``. The partials with
        respect to the intrinsic parameters are :meth:`parameter_jacobians`.

        Parameters
        ----------
        points : (n, 3) float, metres, body frame (in front of the camera)

        Returns
        -------
        d_point : (n, 2, 3) float64, pixels per metre
            d(sample, line) / dP.
        d_position : (n, 2, 3) float64, pixels per metre
            d(sample, line) / dW (= -d_point).
        d_attitude : (n, 2, 3) float64, pixels per radian
            d(sample, line) / dtheta.

        References
        ----------
        Gaskell et al. (2008), Eq. 1 and the geometry solves of Eq. 6-11.

        Examples
        --------
        >>> cam = Camera.look_at([0, 0, 1000.0], [0, 0, 0], focal_length=0.1, pixel_pitch=1e-5,
        ...                      width=100, height=100)
        >>> dp, dw, da = cam.jacobians(np.zeros((1, 3)))
        >>> round(float(dp[0, 0] @ cam.axes[0]), 3)  # pixels per metre across the boresight
        10.0
        """
        d, x, _ = self._normalised(points)
        dsl_dx = self._dsl_dx(x)
        d_point = dsl_dx @ self.axes
        dx_dtheta = np.cross(self.axes[None, :, :], d[:, None, :])  # (n, 3, 3): row i = c_i x d
        d_attitude = dsl_dx @ dx_dtheta
        return d_point, -d_point, d_attitude

    def parameter_jacobians(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """Partials of (sample, line) with respect to the intrinsic parameters, float64.

        Parameters
        ----------
        points : (n, 3) float, metres, body frame (in front of the camera)

        Returns
        -------
        dict of float64 arrays, each (n, 2, m) with rows (sample, line):
            ``focal_length`` (n, 2), pixels per metre; ``principal_point`` (n, 2, 2), 1 (s0, l0);
            ``kmatrix`` (n, 2, 6) for (K11, K12, K13, K21, K22, K23), metres, metres, square metres;
            ``spc`` (n, 2, 4) for (D1, D2, D3, D4), pixels, pixels m^2, pixels m, pixels m;
            ``radial`` (n, 2, 3) and ``tangential`` (n, 2, 2), pixels. Derivatives are taken at the
            camera's values, zeros and the default K-matrix included.

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.core.camera import Camera
        >>> cam = Camera.look_at([0, 0, 1000.0], [0, 0, 0], focal_length=0.1, pixel_pitch=1e-5,
        ...                      width=100, height=100)
        >>> pj = cam.parameter_jacobians(np.array([[1.0, 0.0, 0.0]]))
        >>> np.round(pj["focal_length"], 6).tolist()  # 10 px above the centre: 100 px per metre of f
        [[0.0, -100.0]]
        """
        _, x, _ = self._normalised(points)
        out = self._chain(x[:, 0] / x[:, 2], x[:, 1] / x[:, 2], parameters=True)
        del out["offset"]
        out["principal_point"] = np.broadcast_to(np.eye(2), (len(x), 2, 2)).copy()
        return out

    def undistort(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised coordinates (a, b) = (X1 / X3, X2 / X3) of pixels: the projection inverted.

        Newton iteration on the whole chain (K-matrix with its cross term, SPC and Brown-Conrady
        distortion) from the K-affine, distortion-free guess, at most :data:`NEWTON_MAX_ITERATIONS`
        steps, to float64 round-off; the pinhole is inverted in closed form.

        Parameters
        ----------
        pixels : (n, 2) float, (sample, line) pixels

        Returns
        -------
        ab : (n, 2) float64, dimensionless
        converged : (n,) bool
            False where Newton did not bring the reprojection within :data:`NEWTON_TOLERANCE_PX`, or
            ended on a root beyond a fold (a stage of the chain reversed: a Brown radial factor or SPC
            factor <= 0, or a stage Jacobian whose determinant changed sign): the model is not
            invertible there, and ``ab`` is NaN.

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.core.camera import Camera, Distortion
        >>> cam = Camera.look_at([0, 0, 1000.0], [0, 0, 0], focal_length=0.1, pixel_pitch=1e-5,
        ...                      width=100, height=100, distortion=Distortion(radial=(0.5, 0.0, 0.0)))
        >>> ab, ok = cam.undistort([[90.0, 10.0]])
        >>> d = cam.position + 100.0 * cam.rays([[90.0, 10.0]])
        >>> bool(ok[0]), bool(np.abs(cam.project(d)[0, :2] - [90.0, 10.0]).max() < 1e-9)
        (True, True)
        """
        px = np.atleast_2d(np.asarray(pixels, dtype=np.float64))
        ts = px[:, 0] - self.principal_point[0]
        tl = px[:, 1] - self.principal_point[1]
        if self.is_pinhole:
            ab = np.stack([ts, tl], axis=-1) * (self.pixel_pitch / self.focal_length)
            return ab, np.isfinite(ab).all(axis=1)
        k = self.k_matrix
        dist = self.distortion or Distortion()
        e = self.focal_length * (1.0 + dist.spc[0])
        det = k[0, 0] * k[1, 1] - k[0, 1] * k[1, 0]
        a = (k[1, 1] * ts - k[0, 1] * tl) / (det * e)
        b = (k[0, 0] * tl - k[1, 0] * ts) / (det * e)
        target = np.stack([ts, tl], axis=-1)
        tol = 1e-3 * NEWTON_TOLERANCE_PX
        with np.errstate(all="ignore"):
            for _ in range(NEWTON_MAX_ITERATIONS):
                out = self._chain(a, b, jacobian=True)
                r = out["offset"] - target
                err = np.abs(r).max(axis=1)
                active = ~(err <= tol)  # NaN counts as active (and fails below)
                if not active.any():
                    break
                j = out["J"]
                dj = j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]
                da = (j[:, 1, 1] * r[:, 0] - j[:, 0, 1] * r[:, 1]) / dj
                db = (j[:, 0, 0] * r[:, 1] - j[:, 1, 0] * r[:, 0]) / dj
                a = np.where(active, a - da, a)
                b = np.where(active, b - db, b)
            out = self._chain(a, b, jacobian=True)
            err = np.abs(out["offset"] - target).max(axis=1)
        ok = (err <= NEWTON_TOLERANCE_PX) & out["branch"]
        ab = np.stack([a, b], axis=-1)
        ab[~ok] = np.nan
        return ab, ok

    def _check_invertible(self) -> None:
        """Raise SpcwarpError unless the inverse converges, without folding, on a grid over the image.

        The result depends on the intrinsic parameters alone, so it is remembered for them: cameras
        that differ only in pose (the geometry solves make many) are checked once.
        """
        dist = self.distortion or Distortion()
        key = (self.focal_length, self.pixel_pitch, self.width, self.height, self.principal_point,
               tuple(self.k_matrix.ravel()), dist.spc, dist.radial, dist.tangential)  # fmt: skip
        if key not in _INVERTIBLE:
            s, l = np.meshgrid(
                np.linspace(0.0, self.width, _INVERTIBILITY_GRID),
                np.linspace(0.0, self.height, _INVERTIBILITY_GRID),
            )
            px = np.stack([s.ravel(), l.ravel()], axis=-1)
            _, ok = self.undistort(px)  # converged on the centre's branch (no fold) at every grid pixel
            if len(_INVERTIBLE) >= 4096:
                _INVERTIBLE.clear()
            _INVERTIBLE[key] = (
                None if ok.all() else (float(px[np.argmin(ok), 0]), float(px[np.argmin(ok), 1]))
            )
        bad = _INVERTIBLE[key]
        if bad is not None:
            raise SpcwarpError(
                "camera kmatrix/distortion is not invertible over the image: the inverse fails or the mapping "
                f"folds near pixel ({bad[0]:.1f}, {bad[1]:.1f})"
            )

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """Unit ray directions (body frame) through continuous pixel coordinates.

        Parameters
        ----------
        pixels : (n, 2) float, (sample, line) pixels

        Returns
        -------
        (n, 3) float64 unit vectors

        Raises
        ------
        SpcwarpError
            Where the distortion cannot be inverted (see :meth:`undistort`; never inside the image
            of a camera that passed construction, whose grid check covers it).

        References
        ----------
        Gaskell et al. (2008), Eq. 1 (inverted: the line of sight of a pixel).

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.core.camera import Camera
        >>> cam = Camera.look_at([1000.0, 0.0, 0.0], [0.0, 0.0, 0.0], focal_length=0.1,
        ...                      pixel_pitch=1e-5, width=100, height=100)
        >>> np.round(cam.rays([[50.0, 50.0], [60.0, 45.0]]), 6).tolist()
        [[-1.0, 0.0, 0.0], [-0.999999, 0.001, 0.0005]]
        >>> np.round(cam.project(cam.position + 500.0 * cam.rays([[60.0, 45.0]])), 6)[0, :2].tolist()
        [60.0, 45.0]
        """
        px = np.atleast_2d(np.asarray(pixels, dtype=np.float64))
        if self.is_pinhole:
            x1 = (px[:, 0] - self.principal_point[0]) * self.pixel_pitch
            x2 = (px[:, 1] - self.principal_point[1]) * self.pixel_pitch
            d = x1[:, None] * self.axes[0] + x2[:, None] * self.axes[1] + self.focal_length * self.axes[2]
            return d / np.linalg.norm(d, axis=1, keepdims=True)
        ab, ok = self.undistort(px)
        if not ok.all():
            bad = px[np.argmin(ok)]
            raise SpcwarpError(
                f"camera distortion cannot be inverted at pixel ({bad[0]:.3f}, {bad[1]:.3f}): Newton did not converge"
            )
        d = ab[:, :1] * self.axes[0] + ab[:, 1:] * self.axes[1] + self.axes[2]
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def pixel_centers(self) -> np.ndarray:
        """(height, width, 2) float64 continuous coordinates (sample, line) of every pixel centre.

        Examples
        --------
        >>> from spcwarp.core.camera import Camera
        >>> cam = Camera.look_at([1000.0, 0.0, 0.0], [0.0, 0.0, 0.0], focal_length=0.1,
        ...                      pixel_pitch=1e-5, width=4, height=3)
        >>> c = cam.pixel_centers()
        >>> c.shape, c[0, 0].tolist(), c[2, 3].tolist()  # [row, col] -> (col + 0.5, row + 0.5)
        ((3, 4, 2), [0.5, 0.5], [3.5, 2.5])
        """
        s, l = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        return np.stack([s, l], axis=-1)

    # -- Warp view ----------------------------------------------------------------------------
    def view_fields(self, origin: np.ndarray | None = None) -> dict[str, Any]:
        """Values of the kernel :class:`~spcwarp.kernels.core.camera.CameraView` fields, by name.

        Vectors are float32 numpy arrays, scalars Python numbers; ``position`` is relative to
        ``origin`` (metres, default 0). ``model`` is 0 for the plain pinhole (:attr:`is_pinhole`:
        the kernels then take the original formula), 1 for the general chain.
        """
        origin = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)
        dist = self.distortion or Distortion()
        k = self.k_matrix.astype(np.float32)
        return {
            "position": (self.position - origin).astype(np.float32),
            "c1": self.axes[0].astype(np.float32),
            "c2": self.axes[1].astype(np.float32),
            "c3": self.axes[2].astype(np.float32),
            "focal_length": float(self.focal_length),
            "pixel_pitch": float(self.pixel_pitch),
            "s0": float(self.principal_point[0]),
            "l0": float(self.principal_point[1]),
            "width": int(self.width),
            "height": int(self.height),
            "model": 0 if self.is_pinhole else 1,
            "k1": k[0],
            "k2": k[1],
            "spc": np.array(dist.spc, dtype=np.float32),
            "radial": np.array(dist.radial, dtype=np.float32),
            "tangential": np.array(dist.tangential, dtype=np.float32),
        }

    def to_warp(self, origin: np.ndarray | None = None) -> kcam.CameraView:
        """The kernel view: float32 with positions relative to ``origin`` (metres, default 0)."""
        init()
        v = kcam.CameraView()
        vec = {2: wp.vec2, 3: wp.vec3, 4: wp.vec4}
        for name, value in self.view_fields(origin).items():
            setattr(v, name, vec[len(value)](*value) if isinstance(value, np.ndarray) else value)
        return v

    # -- serialisation -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-ready dict (lossless: floats are written with full precision by ``json``).

        ``kmatrix_px_per_m`` and ``distortion`` are written only when set, so a pinhole's dict is
        the same as before the camera models existed.
        """
        out = {
            "position_m": [float(v) for v in self.position],
            "axes": [[float(v) for v in row] for row in self.axes],
            "focal_length_m": self.focal_length,
            "pixel_pitch_m": self.pixel_pitch,
            "width": self.width,
            "height": self.height,
            "principal_point": list(self.principal_point),
        }
        if self.kmatrix is not None:
            out["kmatrix_px_per_m"] = [[float(v) for v in row] for row in self.kmatrix]
        if self.distortion is not None:
            out["distortion"] = self.distortion.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: dict) -> Camera:
        """Inverse of :meth:`to_dict`; raises ``FieldError`` naming a missing or bad field.

        Dicts written before the camera models (no ``kmatrix_px_per_m``, no ``distortion``) read
        as the plain pinhole.

        Examples
        --------
        >>> import json
        >>> import numpy as np
        >>> from spcwarp.core.camera import Camera
        >>> cam = Camera.look_at([1000.0, 0.0, 0.0], [0.0, 0.0, 0.0], focal_length=0.1,
        ...                      pixel_pitch=1e-5, width=100, height=100)
        >>> back = Camera.from_dict(json.loads(json.dumps(cam.to_dict())))
        >>> bool(np.array_equal(back.axes, cam.axes)), back.principal_point
        (True, (50.0, 50.0))
        """
        for key in ("position_m", "axes", "focal_length_m", "pixel_pitch_m", "width", "height"):
            if key not in d:
                raise FieldError(f"camera field {key!r} missing")
        kmatrix = None
        if d.get("kmatrix_px_per_m") is not None:
            try:
                kmatrix = np.array(d["kmatrix_px_per_m"], dtype=np.float64).reshape(2, 3)
            except (TypeError, ValueError):
                raise FieldError("camera field 'kmatrix_px_per_m' must be 2 rows of 3 numbers") from None
        distortion = None if d.get("distortion") is None else Distortion.from_dict(d["distortion"])
        return cls(
            np.array(d["position_m"], dtype=np.float64),
            np.array(d["axes"], dtype=np.float64),
            float(d["focal_length_m"]),
            float(d["pixel_pitch_m"]),
            int(d["width"]),
            int(d["height"]),
            tuple(d.get("principal_point", (math.nan, math.nan))),
            kmatrix=kmatrix,
            distortion=distortion,
        )


def camera_view_records(cameras: Any, origins: np.ndarray) -> np.ndarray:
    """Structured (n,) numpy records of kernel ``CameraView`` structs, one per camera and origin.

    Parameters
    ----------
    cameras : sequence of n Camera
    origins : (n, 3) float, metres; camera i's position is stored relative to ``origins[i]``

    Returns
    -------
    (n,) structured array of ``CameraView.numpy_dtype()`` (as :meth:`Camera.to_warp`, field by field)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera, camera_view_records
    >>> cam = Camera.look_at([1000.0, 0.0, 0.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                      pixel_pitch=1e-5, width=100, height=100)
    >>> r = camera_view_records([cam], np.array([[10.0, 0.0, 0.0]]))
    >>> r["position"][0].tolist(), int(r["model"][0])
    ([990.0, 0.0, 0.0], 0)
    """
    init()
    cameras = list(cameras)
    origins = np.asarray(origins, dtype=np.float64).reshape(len(cameras), 3)
    v = np.zeros(len(cameras), dtype=kcam.CameraView.numpy_dtype())
    # one view_fields() per distinct camera, its rows filled by slices (thousands of pairs share a camera)
    groups: dict[int, list[int]] = {}
    first: dict[int, Camera] = {}
    for i, cam in enumerate(cameras):
        groups.setdefault(id(cam), []).append(i)
        first.setdefault(id(cam), cam)
    for key, rows in groups.items():
        cam = first[key]
        idx = np.asarray(rows, dtype=np.intp)
        for name, value in cam.view_fields().items():
            if name != "position":
                v[name][idx] = value
        # the same float64 subtraction then float32 rounding as view_fields(origin), row by row
        v["position"][idx] = (cam.position[None, :] - origins[idx]).astype(np.float32)
    return v


def project_points(camera: Camera, points: wp.array, *, origin: np.ndarray | None = None) -> wp.array:
    """Project points with the Warp kernel (float32) on the device of ``points``.

    Parameters
    ----------
    camera : Camera
    points : wp.array of vec3, (n,), metres relative to ``origin``
    origin : (3,) float, metres; the origin the points are relative to (default 0)

    Returns
    -------
    wp.array of vec3, (n,): (sample, line, depth)

    References
    ----------
    Gaskell et al. (2008), Eq. 1.

    Examples
    --------
    >>> import numpy as np
    >>> import warp as wp
    >>> from spcwarp.core.camera import Camera, project_points
    >>> from spcwarp.core.runtime import init
    >>> init()
    >>> cam = Camera.look_at([1000.0, 0.0, 0.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                      pixel_pitch=1e-5, width=100, height=100)
    >>> points = wp.array(np.array([[0.0, 1.0, 0.5]], np.float32), dtype=wp.vec3, device="cpu")
    >>> np.round(project_points(cam, points).numpy(), 3).tolist()  # float32 on the device
    [[60.0, 45.0, 1000.0]]
    """
    out = wp.empty(points.shape[0], dtype=wp.vec3, device=points.device)
    wp.launch(
        kcam.project_points_kernel,
        dim=points.shape[0],
        inputs=[camera.to_warp(origin), points, out],
        device=points.device,
    )
    return out


def pixel_rays(camera: Camera, pixels: wp.array) -> wp.array:
    """Ray directions through pixels with the Warp kernel, on the device of ``pixels``.

    Parameters
    ----------
    pixels : wp.array of vec2, (n,), continuous (sample, line) pixel coordinates

    Returns
    -------
    wp.array of vec3, (n,), unit directions in the body frame

    Examples
    --------
    >>> import numpy as np
    >>> import warp as wp
    >>> from spcwarp.core.camera import Camera, pixel_rays
    >>> from spcwarp.core.runtime import init
    >>> init()
    >>> cam = Camera.look_at([1000.0, 0.0, 0.0], [0.0, 0.0, 0.0], focal_length=0.1,
    ...                      pixel_pitch=1e-5, width=100, height=100)
    >>> pixels = wp.array(np.array([[50.0, 50.0]], np.float32), dtype=wp.vec2, device="cpu")
    >>> np.round(pixel_rays(cam, pixels).numpy(), 6).tolist()
    [[-1.0, 0.0, 0.0]]
    """
    out = wp.empty(pixels.shape[0], dtype=wp.vec3, device=pixels.device)
    wp.launch(
        kcam.pixel_rays_kernel,
        dim=pixels.shape[0],
        inputs=[camera.to_warp(), pixels, out],
        device=pixels.device,
    )
    return out
