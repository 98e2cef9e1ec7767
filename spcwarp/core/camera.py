"""The camera model (docs/method.md section 1, Eq. 1): one :class:`Camera` type for every stage.

The pixel convention is pinned in :mod:`spcwarp.kernels.core.camera`: ``sample = s0 + X1 / p``,
``line = l0 + X2 / p``, pixel ``[row, col]`` centred at ``(col + 0.5, row + 0.5)``, ``c1`` along
increasing sample, ``c2`` along increasing line, ``c3`` the boresight (``c1 x c2 = c3``).
The float64 numpy methods here are the reference; the Warp functions are what kernels use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from spcwarp.core.errors import FieldError, SpcwarpError
from spcwarp.core.runtime import init
from spcwarp.kernels.core import camera as kcam


@dataclass(frozen=True)
class Camera:
    """A pinhole camera on a spacecraft, in the body-fixed frame.

    Attributes
    ----------
    position : (3,) float64, metres
        Spacecraft position W in the body frame.
    axes : (3, 3) float64
        Rows c1, c2, c3: the body-to-camera rotation; c3 is the boresight.
    focal_length : float, metres
    pixel_pitch : float, metres per pixel (square pixels)
    width, height : int, pixels
    principal_point : (2,) float, pixels
        (s0, l0) in continuous pixel coordinates; defaults to the image centre.

    References
    ----------
    Gaskell et al. (2008), Eq. 1.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> cam = Camera([0.0, 0.0, 1000.0], np.diag([1.0, -1.0, -1.0]), 0.1, 1e-5, 64, 48)
    >>> cam.principal_point, cam.ifov
    ((32.0, 24.0), 0.0001)
    >>> Camera([0.0, 0.0, 1000.0], 2 * np.eye(3), 0.1, 1e-5, 64, 48)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: camera axes must be a proper rotation (orthonormal rows, det +1)
    """

    position: np.ndarray
    axes: np.ndarray
    focal_length: float
    pixel_pitch: float
    width: int
    height: int
    principal_point: tuple[float, float] = field(default=(math.nan, math.nan))

    def __post_init__(self) -> None:
        pos = np.asarray(self.position, dtype=np.float64).reshape(3)
        axes = np.asarray(self.axes, dtype=np.float64).reshape(3, 3)
        if not np.all(np.isfinite(pos)) or not np.all(np.isfinite(axes)):
            raise SpcwarpError("camera position and axes must be finite")
        if abs(np.linalg.det(axes) - 1.0) > 1e-6 or np.abs(axes @ axes.T - np.eye(3)).max() > 1e-6:
            raise SpcwarpError("camera axes must be a proper rotation (orthonormal rows, det +1)")
        if not (self.focal_length > 0 and self.pixel_pitch > 0):
            raise SpcwarpError("focal_length and pixel_pitch must be positive")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise SpcwarpError("image width and height must be positive")
        pp = tuple(float(v) for v in self.principal_point)
        if math.isnan(pp[0]) or math.isnan(pp[1]):
            pp = (0.5 * int(self.width), 0.5 * int(self.height))
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "axes", axes)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "focal_length", float(self.focal_length))
        object.__setattr__(self, "pixel_pitch", float(self.pixel_pitch))
        object.__setattr__(self, "principal_point", pp)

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
        )

    # -- properties ---------------------------------------------------------------------------
    @property
    def ifov(self) -> float:
        """Instantaneous field of view of one pixel, radians."""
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

    # -- float64 reference --------------------------------------------------------------------
    def project(self, points: np.ndarray) -> np.ndarray:
        """Project body-frame points (Eq. 1).

        Parameters
        ----------
        points : (n, 3) float, metres

        Returns
        -------
        (n, 3) float64
            (sample, line, depth); depth is (P - W) . c3 in metres, sample/line are NaN where
            depth <= 0 (behind the camera).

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
        with np.errstate(divide="ignore", invalid="ignore"):
            x1 = self.focal_length * (d @ self.axes[0]) / z
            x2 = self.focal_length * (d @ self.axes[1]) / z
        s = self.principal_point[0] + x1 / self.pixel_pitch
        l = self.principal_point[1] + x2 / self.pixel_pitch
        s[z <= 0] = np.nan
        l[z <= 0] = np.nan
        return np.stack([s, l, z], axis=-1)

    def jacobians(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Partial derivatives of the projection (Eq. 1) for the geometry solves, float64.

        The attitude perturbation is a small rotation ``theta`` (radians, body frame) of the camera
        axes, ``c_i -> c_i + theta x c_i``, so ``dX_i/dtheta = c_i x (P - W)``.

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
        d = np.atleast_2d(np.asarray(points, dtype=np.float64)) - self.position
        x = d @ self.axes.T  # (n, 3) camera-frame coordinates X1, X2, X3
        k = self.focal_length / (self.pixel_pitch * x[:, 2])
        dsl_dx = np.zeros((len(d), 2, 3))
        dsl_dx[:, 0, 0] = k
        dsl_dx[:, 0, 2] = -k * x[:, 0] / x[:, 2]
        dsl_dx[:, 1, 1] = k
        dsl_dx[:, 1, 2] = -k * x[:, 1] / x[:, 2]
        d_point = dsl_dx @ self.axes
        dx_dtheta = np.cross(self.axes[None, :, :], d[:, None, :])  # (n, 3, 3): row i = c_i x d
        d_attitude = dsl_dx @ dx_dtheta
        return d_point, -d_point, d_attitude

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """Unit ray directions (body frame) through continuous pixel coordinates.

        Parameters
        ----------
        pixels : (n, 2) float, (sample, line) pixels

        Returns
        -------
        (n, 3) float64 unit vectors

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
        x1 = (px[:, 0] - self.principal_point[0]) * self.pixel_pitch
        x2 = (px[:, 1] - self.principal_point[1]) * self.pixel_pitch
        d = x1[:, None] * self.axes[0] + x2[:, None] * self.axes[1] + self.focal_length * self.axes[2]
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
    def to_warp(self, origin: np.ndarray | None = None) -> kcam.CameraView:
        """The kernel view: float32 with positions relative to ``origin`` (metres, default 0)."""
        init()
        origin = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)
        v = kcam.CameraView()
        v.position = wp.vec3(*(self.position - origin).astype(np.float32))
        v.c1 = wp.vec3(*self.axes[0].astype(np.float32))
        v.c2 = wp.vec3(*self.axes[1].astype(np.float32))
        v.c3 = wp.vec3(*self.axes[2].astype(np.float32))
        v.focal_length = float(self.focal_length)
        v.pixel_pitch = float(self.pixel_pitch)
        v.s0 = float(self.principal_point[0])
        v.l0 = float(self.principal_point[1])
        v.width = int(self.width)
        v.height = int(self.height)
        return v

    # -- serialisation -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-ready dict (lossless: floats are written with full precision by ``json``)."""
        return {
            "position_m": [float(v) for v in self.position],
            "axes": [[float(v) for v in row] for row in self.axes],
            "focal_length_m": self.focal_length,
            "pixel_pitch_m": self.pixel_pitch,
            "width": self.width,
            "height": self.height,
            "principal_point": list(self.principal_point),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Camera:
        """Inverse of :meth:`to_dict`; raises ``KeyError``/``ValueError`` naming a bad field.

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
        return cls(
            np.array(d["position_m"], dtype=np.float64),
            np.array(d["axes"], dtype=np.float64),
            float(d["focal_length_m"]),
            float(d["pixel_pitch_m"]),
            int(d["width"]),
            int(d["height"]),
            tuple(d.get("principal_point", (math.nan, math.nan))),
        )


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
