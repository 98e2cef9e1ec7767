"""The descent campaign: a ballistic approach to a closed body, imaged at set times, with LIDAR ranges.

The body is :func:`spcwarp.scene.generate.make_body` of the same kind, seed, size and resolution as the
mapping campaign, so a project mapped from that campaign knows its landmarks. The spacecraft coasts
in the body's gravity (a caller-supplied field: ``spcwarp scene make`` passes the cell model of the
gravity stage for a homogeneous density, Gaskell et al. 2008 Eq. 15) while the body spins; the arc
is integrated in the inertial (stage) frame with :func:`scipy.integrate.solve_ivp` (DOP853, tight
tolerances), ``x'' = R(t) g(R(t)^T x)`` with ``R(t)`` the body-to-stage rotation of the spin.

Design (:class:`DescentSettings`): the arc starts ``range_m[1]`` above the surface along a seeded
direction and ends, ``duration_s`` later, ``range_m[0]`` above the surface along a direction turned
by ``arc_deg`` in the stage frame; the initial velocity that joins them is found by shooting (Newton
steps on a point mass of the body's GM, then quasi-Newton corrections with the full field). Images
are taken at equal time steps from start to end, each camera aimed at the body centre, the Sun fixed
in the stage frame at ``phase_deg`` from the mean spacecraft direction. Each image gets a LIDAR-like
range: the distance along the boresight to the body (:meth:`spcwarp.core.mesh.MeshBVH.ray_distances`)
plus Gaussian noise of ``lidar_noise_m``. The scene's ``metadata["descent"]`` records the density, the
GM, the initial state and both ranges.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.spin import Spin
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.io.usd import Scene, View
from spcwarp.scene.generate import Campaign, check_seed, make_body

__all__ = [
    "DescentSettings",
    "Acceleration",
    "integrate_arc",
    "design_descent",
    "make_descent_scene",
]

Acceleration = Callable[[np.ndarray], np.ndarray]
"""A body-frame gravity field: ``(n, 3)`` points, metres -> ``(n, 3)`` accelerations, m/s^2."""

_DESCENT = 101
"""Random-stream component of the descent design (see :mod:`spcwarp.scene.generate`)."""


@dataclass(frozen=True)
class DescentSettings:
    """Design of a descent campaign (``spcwarp scene make KIND --campaign descent``).

    Attributes
    ----------
    n_images : int in [2, 10000]; default 12 (``--images``), images at equal time steps
    range_m : (min, max) metres, 0 < min < max; default (50, 800) (``--range``): the height above
        the surface (along the line to the body centre, the boresight) at the last and first image
    density_kg_m3 : float in (0, 1e5]; default 1900 (``--density``), homogeneous body density
    lidar_noise_m : float in [0, 1e6]; default 1 (``--lidar-noise``), standard deviation of the
        Gaussian noise added to each LIDAR range
    duration_s : float in (0, 1e9]; default 21600 (6 h), time from the first to the last image
    arc_deg : float in [0, 120]; default 40, angle in the stage frame between the start and end
        directions from the body centre (gives the trajectory its curvature)
    phase_deg : float in [0, 90); default 30, Sun phase angle at the mean spacecraft direction
    rtol : float in [1e-14, 1e-6]; default 1e-11, relative tolerance of the integration
    atol_m : float in (0, 1]; default 1e-7, absolute tolerance, metres (m/s for the velocity)

    Examples
    --------
    >>> from spcwarp.scene.descent import DescentSettings
    >>> DescentSettings().range_m, DescentSettings().density_kg_m3
    ((50.0, 800.0), 1900.0)
    >>> DescentSettings(range_m=(800, 50))
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --range: must satisfy 0 < MIN < MAX metres, got (800, 50)
    """

    n_images: int = bounded(12, lo=2, hi=10_000, integer=True, doc="number of images", option="--images")
    range_m: tuple[float, float] = bounded(
        (50.0, 800.0), lo=0.0, lo_open=True, hi=1e9, option="--range", unit="m"
    )
    density_kg_m3: float = bounded(
        1900.0, lo=0.0, lo_open=True, hi=1e5, doc="body density", option="--density", unit="kg/m^3"
    )
    lidar_noise_m: float = bounded(
        1.0, lo=0.0, hi=1e6, doc="LIDAR range noise (standard deviation)", option="--lidar-noise", unit="m"
    )
    duration_s: float = bounded(
        21600.0, lo=0.0, lo_open=True, hi=1e9, doc="time from first to last image", option="--duration"
    )
    arc_deg: float = bounded(40.0, lo=0.0, hi=120.0, option="DescentSettings.arc_deg", unit="degrees")
    phase_deg: float = bounded(
        30.0, lo=0.0, hi=90.0, hi_open=True, option="DescentSettings.phase_deg", unit="degrees"
    )
    rtol: float = bounded(1e-11, lo=1e-14, hi=1e-6, option="DescentSettings.rtol")
    atol_m: float = bounded(1e-7, lo=0.0, lo_open=True, hi=1.0, option="DescentSettings.atol_m")

    def __post_init__(self) -> None:
        r = self.range_m
        if isinstance(r, str) or not hasattr(r, "__len__") or len(r) != 2:
            raise SpcwarpError(f"--range: expected MIN,MAX metres, got {r!r}")
        lo, hi = (float(v) for v in r)
        if not 0.0 < lo < hi:
            raise SpcwarpError(f"--range: must satisfy 0 < MIN < MAX metres, got ({r[0]:g}, {r[1]:g})")
        object.__setattr__(self, "range_m", (lo, hi))
        check_bounds(self)
        object.__setattr__(self, "n_images", int(self.n_images))

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        d = asdict(self)
        d["range_m"] = list(self.range_m)
        return d


def integrate_arc(
    state0: np.ndarray,
    times_s: np.ndarray,
    acceleration: Acceleration,
    spin: Spin | None,
    *,
    gm_scale: float = 1.0,
    rtol: float = 1e-11,
    atol: float = 1e-7,
) -> np.ndarray:
    """Integrate a ballistic arc in the stage frame of a spinning body; states at ``times_s``.

    ``x'' = s R(t) g(R(t)^T x)`` (``s = gm_scale``), ``R(t)`` the body-to-stage rotation of ``spin``
    (identity without one), integrated from ``times_s[0]`` with DOP853.

    Parameters
    ----------
    state0 : (6,) float64, stage-frame position (m) and velocity (m/s) at ``times_s[0]``
    times_s : (n,) float64, seconds, increasing
    acceleration : body-frame field, ``(k, 3)`` m -> ``(k, 3)`` m/s^2
    spin : Spin or None
    gm_scale : float, keyword-only; multiplies the field (a GM relative to the field's)
    rtol, atol : float, keyword-only; the integrator's tolerances (atol in m and m/s)

    Returns
    -------
    (n, 6) float64, stage-frame states at ``times_s``

    Examples
    --------
    A circular orbit about a point mass of GM 1 m^3/s^2 at 1000 m closes after one period:

    >>> import numpy as np
    >>> from spcwarp.scene.descent import integrate_arc
    >>> field = lambda p: -p / np.linalg.norm(p, axis=1, keepdims=True) ** 3
    >>> v = 1.0 / np.sqrt(1000.0)
    >>> period = 2 * np.pi * 1000.0 / v
    >>> out = integrate_arc([1000.0, 0, 0, 0, v, 0], [0.0, period], field, None)
    >>> bool(np.abs(out[-1, :3] - [1000.0, 0, 0]).max() < 1e-4)
    True
    """
    from scipy.integrate import solve_ivp

    t = np.asarray(times_s, dtype=np.float64).reshape(-1)
    y0 = np.asarray(state0, dtype=np.float64).reshape(6)
    if len(t) == 0:
        return np.zeros((0, 6))
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        raise SpcwarpError("integrate_arc: times must be strictly increasing")

    def rhs(tt: float, y: np.ndarray) -> np.ndarray:
        x = y[:3]
        if spin is not None:
            r = spin.rotation(tt)
            a = r @ acceleration((r.T @ x)[None])[0]
        else:
            a = acceleration(x[None])[0]
        return np.concatenate([y[3:], gm_scale * a])

    if len(t) == 1:
        return y0[None].copy()
    sol = solve_ivp(rhs, (t[0], t[-1]), y0, method="DOP853", t_eval=t, rtol=rtol, atol=atol)
    if not sol.success:
        raise SpcwarpError(f"the trajectory integration failed: {sol.message}")
    out = sol.y.T
    if not np.all(np.isfinite(out)):
        raise SpcwarpError("the trajectory integration produced non-finite states")
    return out


def _outer_radius(bvh, direction: np.ndarray, far: float) -> float:
    """Distance from the origin to the outermost surface crossing along ``direction``."""
    d = direction / np.linalg.norm(direction)
    hit = float(bvh.ray_distances((far * d)[None], (-d)[None])[0])
    if not math.isfinite(hit):
        raise SpcwarpError("the descent direction misses the body")
    return far - hit


def _point_mass_gm(acceleration: Acceleration, radius: float) -> float:
    """GM of the field, from its magnitude far away (``|g| r^2`` at 1000 bounding radii)."""
    far = 1000.0 * radius
    dirs = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
    g = np.linalg.norm(np.asarray(acceleration(far * dirs), dtype=np.float64), axis=1)
    return float(np.mean(g) * far**2)


def _shoot(
    x0: np.ndarray,
    x1: np.ndarray,
    duration: float,
    acceleration: Acceleration,
    spin: Spin | None,
    gm: float,
    settings: DescentSettings,
) -> np.ndarray:
    """Initial velocity joining stage-frame ``x0`` (t = 0) to ``x1`` (t = duration)."""

    def point_mass(p: np.ndarray) -> np.ndarray:
        return -gm * p / np.linalg.norm(p, axis=1, keepdims=True) ** 3

    def end(v: np.ndarray, field: Acceleration, frame: Spin | None, rtol: float) -> np.ndarray:
        y = integrate_arc(np.concatenate([x0, v]), [0.0, duration], field, frame, rtol=rtol, atol=1e-9)
        return y[-1, :3]

    v = (x1 - x0) / duration
    jac = np.eye(3) * duration
    for _ in range(20):  # Newton on the point mass (cheap; numerical Jacobian)
        e = end(v, point_mass, None, 1e-10)
        h = 1e-6 * max(1e-3, float(np.linalg.norm(v)))
        jac = np.stack(
            [(end(v + h * np.eye(3)[k], point_mass, None, 1e-10) - e) / h for k in range(3)], axis=1
        )
        step = np.linalg.solve(jac, x1 - e)
        v = v + step
        if np.linalg.norm(step) * duration < 1e-6:
            break
    for _ in range(12):  # quasi-Newton with the full field (Jacobian of the point mass)
        e = end(v, acceleration, spin, settings.rtol)
        miss = x1 - e
        if np.linalg.norm(miss) < 1e-4:
            break
        v = v + np.linalg.solve(jac, miss)
    else:
        raise SpcwarpError(
            "--duration: the descent arc could not be joined (shooting did not converge); "
            "try a shorter duration or a smaller arc"
        )
    return v


def design_descent(
    body: TriangleMesh,
    campaign: Campaign,
    settings: DescentSettings,
    acceleration: Acceleration,
    *,
    seed: int = 0,
) -> tuple[list[View], Spin, dict]:
    """Views (body frame), the spin and the descent record of a descent over a closed ``body``.

    Parameters
    ----------
    body : TriangleMesh, closed, metres, body frame (origin at the volume centroid)
    campaign : Campaign; its camera (``image_size``, ``focal_length``, ``pixel_pitch``), sensor,
        photometric model, exposure, Sun distance and spin (``spin_period_s``, ``pole_ra_dec_deg``)
    settings : DescentSettings
    acceleration : the body-frame gravity field of ``body`` at ``settings.density_kg_m3``
    seed : int, keyword-only; seeds the start direction, the arc's turn and the LIDAR noise

    Returns
    -------
    (views in time order, spin, record): the record (``metadata["descent"]`` of the scene) holds
    ``settings``, ``density_kg_m3``, ``gm_m3_s2`` (of the field), ``state0_stage`` (position m,
    velocity m/s at t = 0 in the stage frame), ``times_s``, ``true_range_m`` and ``lidar_range_m``
    (per image, metres) and ``lidar_noise_m``.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene.descent import DescentSettings, design_descent
    >>> from spcwarp.scene.generate import Campaign, rubble_pile
    >>> body = rubble_pile(seed=0, subdivisions=3, length=100.0)
    >>> field = lambda p: -0.01 * p / np.linalg.norm(p, axis=1, keepdims=True) ** 3  # GM 0.01 m^3/s^2
    >>> views, spin, rec = design_descent(body, Campaign(image_size=(16, 16)),
    ...                                   DescentSettings(n_images=3, duration_s=3600.0), field)
    >>> [round(r, 3) for r in rec["true_range_m"]][::2]  # the first and last heights
    [800.0, 50.0]
    >>> round(rec["gm_m3_s2"], 6)
    0.01
    """
    if not isinstance(settings, DescentSettings):
        raise SpcwarpError("settings must be a spcwarp.scene.descent.DescentSettings")
    c = campaign
    spin = Spin.from_ra_dec(*c.pole_ra_dec_deg, c.spin_period_s)
    rng = np.random.default_rng([int(seed), _DESCENT])
    bvh = body.bvh("cpu")
    rmax = float(np.linalg.norm(body.vertices, axis=1).max())
    far = 4.0 * rmax + 10.0
    gm = _point_mass_gm(acceleration, rmax)
    if not (gm > 0 and math.isfinite(gm)):
        raise SpcwarpError("the gravity field given for the descent is not attractive (GM <= 0)")
    lo, hi = settings.range_m
    T = float(settings.duration_s)
    # start direction (body frame = stage frame rotated by R(0)); the end direction turned in the stage frame
    d0 = rng.normal(size=3)
    d0 /= np.linalg.norm(d0)
    r0 = spin.rotation(0.0)
    s0 = r0 @ d0
    perp = np.cross(s0, rng.normal(size=3))
    perp /= np.linalg.norm(perp)
    arc = math.radians(settings.arc_deg)
    s1 = math.cos(arc) * s0 + math.sin(arc) * perp
    r1 = spin.rotation(T)
    d1 = r1.T @ s1
    x0 = (_outer_radius(bvh, d0, far) + hi) * s0
    x1 = (_outer_radius(bvh, d1, far) + lo) * s1
    v0 = _shoot(x0, x1, T, acceleration, spin, gm, settings)
    times = np.linspace(0.0, T, settings.n_images)
    states = integrate_arc(
        np.concatenate([x0, v0]), times, acceleration, spin, rtol=settings.rtol, atol=settings.atol_m
    )
    mid = (s0 + s1) / np.linalg.norm(s0 + s1)
    sperp = np.cross(mid, perp)
    phase = math.radians(settings.phase_deg)
    sun_stage = math.cos(phase) * mid + math.sin(phase) * sperp / np.linalg.norm(sperp)
    w, h = c.image_size
    views: list[View] = []
    pos = np.array([spin.rotation(t).T @ s[:3] for t, s in zip(times, states, strict=True)])
    cams = []
    for p in pos:
        up = np.array([0.0, 0.0, 1.0])
        if np.linalg.norm(np.cross(up, p)) < 1e-6 * np.linalg.norm(p):
            up = np.array([0.0, 1.0, 0.0])
        cams.append(
            Camera.look_at(
                p,
                np.zeros(3),
                up=up,
                focal_length=c.focal_length,
                pixel_pitch=c.pixel_pitch,
                width=w,
                height=h,
            )
        )
    true_range = bvh.ray_distances(pos, np.array([cam.axes[2] for cam in cams]))
    if not np.all(np.isfinite(true_range)):
        raise SpcwarpError("a descent boresight misses the body")
    noise = rng.normal(size=len(times)) * settings.lidar_noise_m
    lidar = true_range + noise
    for k, (t, cam) in enumerate(zip(times, cams, strict=True)):
        sun = spin.rotation(t).T @ sun_stage
        views.append(
            View(
                name=f"Camera_{k:04d}",
                time_s=float(t),
                camera=cam,
                sun_direction=sun / np.linalg.norm(sun),
                sensor=c.sensor,
                photometric_model=c.photometric_model,
                exposure_s=c.exposure_s,
                time_code=float(t),
                sun_distance_au=c.sun_distance_au,
                camera_name="Camera",
            )
        )
    record = {
        "settings": settings.to_dict(),
        "density_kg_m3": float(settings.density_kg_m3),
        "gm_m3_s2": gm,
        "state0_stage": [float(v) for v in np.concatenate([x0, v0])],
        "times_s": [float(t) for t in times],
        "true_range_m": [float(r) for r in true_range],
        "lidar_range_m": [float(r) for r in lidar],
        "lidar_noise_m": float(settings.lidar_noise_m),
    }
    return views, spin, record


def make_descent_scene(
    kind: str,
    *,
    seed: int = 0,
    campaign: Campaign | None = None,
    settings: DescentSettings | None = None,
    field_of: Callable[[TriangleMesh, float], Acceleration],
    size: float | None = None,
    resolution=None,
    **body_kwargs,
) -> Scene:
    """A descent scene: the body of the mapping campaign of ``kind`` and ``seed``, and a descent over it.

    Parameters
    ----------
    kind : ``"rubble-pile"`` or ``"elongated"`` (closed bodies)
    seed : int, keyword-only; seeds the body (as :func:`~spcwarp.scene.generate.make_scene`) and the descent
    campaign : Campaign, keyword-only; the camera, sensor and spin (its design fields are ignored)
    settings : DescentSettings, keyword-only
    field_of : callable ``(body, density kg/m^3) -> acceleration``, keyword-only; the gravity model
        (``spcwarp scene make`` passes the ICQ cell model of :mod:`spcwarp.gravity.cells`)
    size, resolution, body_kwargs : see :func:`spcwarp.scene.generate.make_body`

    Returns
    -------
    Scene; ``metadata["campaign"]["design"] == "descent"`` and ``metadata["descent"]`` (see
    :func:`design_descent`)
    """
    kind = kind.strip().lower().replace("_", "-")
    if kind == "terrain":
        raise SpcwarpError("--campaign: the descent design needs a closed body (rubble-pile, elongated)")
    seed = check_seed(seed)
    campaign = campaign or Campaign()
    settings = settings or DescentSettings()
    body = make_body(kind, seed=seed, size=size, resolution=resolution, **body_kwargs)
    field = field_of(body, settings.density_kg_m3)
    views, spin, record = design_descent(body, campaign, settings, field, seed=seed)
    camp = campaign.to_dict()
    camp["design"] = "descent"
    camp["n_images"] = settings.n_images
    meta = {
        "kind": kind,
        "seed": int(seed),
        "generator": "spcwarp.scene.descent",
        "size": size,
        "resolution": resolution,
        "body_options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in body_kwargs.items()},
        "campaign": camp,
        "n_vertices": body.n_vertices,
        "n_triangles": body.n_triangles,
        "descent": record,
    }
    return Scene(body=body, views=views, metadata=meta, spin=spin, meters_per_unit=1.0, up_axis="Z")
