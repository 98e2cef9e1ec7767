"""Procedural bodies and observation campaigns: seeded, deterministic synthetic SPC scenes.

Bodies (all in metres, body frame, outward-facing triangles, per-vertex albedo with mean 1):

- :func:`rubble_pile`: Itokawa-like: a smooth union of two ellipsoidal lobes (body and head), boulders
  (half-buried caps with a power-law size distribution) and fractal roughness; ~535 m long by default.
- :func:`elongated`: Eros-like: an elongated ellipsoid with a large saddle depression and a power-law
  population of craters with raised rims; 2 km long by default.
- :func:`terrain`: a lunar-style square patch (height field, z up, seen from +z): craters with raised
  rims and ejecta, boulders, FFT fractal roughness. Defaults (256 m at 0.5 m spacing) suit the L-map
  tests: 99 x 99 maps at ~1 m/pixel resolve craters of 4-80 m and boulders of 1-6 m.

Closed bodies are icospheres displaced radially by a star-shaped radius function, so they stay closed
and outward (checked in the tests with trimesh); the body frame origin is the volume centroid.
Vertices are rounded to float32 values, so writing them to USD (``point3f[]``) and reading back is exact.

Every random draw comes from ``numpy.random.default_rng([seed, component])`` with a fixed component id
per ingredient (shape, craters, boulders, roughness, albedo, campaign), so the same seed gives
identical arrays and changing e.g. the boulder count leaves the craters alone.

Campaigns (:class:`Campaign`, :func:`design_views`) are designed in the body frame, the way SPC wants
illumination: each image has a target point whose incidence, emission and local Sun azimuth are set
(azimuth measured in the target's local horizon from local east towards local north; for the terrain
patch east = +x and north = +y). The stage frame follows from the body's spin; the result is a
consistent set of images, not an orbit simulation. Two designs: the ``survey`` (a fixed number of
images over stratified geometry) and, for closed bodies, ``mapping``: views added greedily until
every surface point is seen by a required number of images that an L-map there could use, counted by
:mod:`spcwarp.scene.coverage` and recorded in the scene's metadata (docs/cli.md, ``scene make``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from spcwarp.core.camera import Camera
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.mesh import TriangleMesh
from spcwarp.core.photometry import model_id
from spcwarp.core.validate import bounded, check_bounds, check_value
from spcwarp.io.images import SensorModel
from spcwarp.io.usd import Scene, Spin, View

KINDS = ("rubble-pile", "elongated", "terrain")
"""Scene kinds :func:`make_scene` knows."""

MAX_IMAGE_SIDE = 16384
"""Largest image width or height a campaign may ask for (pixels)."""

MAX_IMAGE_PIXELS = 2**26
"""Largest image a campaign may ask for (pixels; 8192 x 8192). Rendering one frame holds ~200 bytes per
pixel (device buffers, truth layers and their host copies), so this keeps a frame within ~13 GiB, inside
a 24 GiB machine."""

SEED_RANGE = dict(lo=0, hi=2**53, integer=True)
"""Valid generator seeds (``--seed``): non-negative integers that a float represents exactly."""

SIZE_RANGE = {"body": dict(lo=0.01, hi=1e6), "terrain": dict(lo=0.01, hi=1e4)}
"""Valid ``size`` (``--size``), metres: body length, or terrain patch side (its boulder count grows as
the area, so the side is kept to 10 km)."""

RESOLUTION_RANGE = {
    "body": dict(lo=0, hi=8, integer=True),
    "terrain": dict(lo=1e-3, hi=1e4),
}
"""Valid ``resolution`` (``--resolution``): icosphere subdivisions for bodies (8: 655362 vertices), or
vertex spacing in metres for terrain (the grid is further limited to 3 .. 4097 vertices per side)."""


ROUGHNESS_RANGE = dict(lo=0.0, hi=1e4)
"""Valid terrain ``roughness_rms`` (``--roughness``), metres: the RMS of the fractal height component."""

CRATERS_RANGE = dict(lo=0, hi=100_000, integer=True)
"""Valid crater counts (``--craters``) of the terrain patch and of the elongated body."""

DESIGNS = ("survey", "mapping")
"""Campaign designs (``--campaign``): ``survey`` (a fixed number of images over stratified geometry) and
``mapping`` (views added until every surface point is covered; closed bodies)."""


def check_seed(seed, option: str = "--seed") -> int:
    """``seed`` as an int, or :class:`~spcwarp.core.errors.SpcwarpError` naming ``option`` (see :data:`SEED_RANGE`).

    Examples
    --------
    >>> from spcwarp.scene.generate import check_seed
    >>> check_seed(7.0)
    7
    >>> check_seed(-1)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --seed: must be an integer in [0, ...], got -1
    """
    check_value(seed, SEED_RANGE, option)
    return int(seed)


def check_body_options(kind: str, size=None, resolution=None, *, roughness=None, craters=None) -> None:
    """Check the body options of a scene kind; the message names the option at fault.

    ``size`` and ``resolution`` against :data:`SIZE_RANGE` and :data:`RESOLUTION_RANGE`, ``roughness``
    (terrain only, metres) against :data:`ROUGHNESS_RANGE`, ``craters`` (terrain and elongated) against
    :data:`CRATERS_RANGE`; None skips a check.

    Examples
    --------
    >>> from spcwarp.scene.generate import check_body_options
    >>> check_body_options("terrain", 100.0, 1.0, roughness=3.0, craters=0)
    >>> check_body_options("terrain", roughness=-1)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --roughness: must be a number in [0, 10000], got -1
    >>> check_body_options("rubble-pile", craters=5)
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --craters: a rubble-pile has no craters; terrain and elongated do
    """
    group = "terrain" if kind == "terrain" else "body"
    if roughness is not None:
        if group != "terrain":
            raise SpcwarpError(
                f"--roughness: metres of fractal relief apply to the terrain patch, not to a {kind}"
            )
        check_value(roughness, ROUGHNESS_RANGE, "--roughness")
    if craters is not None:
        if kind not in ("terrain", "elongated"):
            raise SpcwarpError(f"--craters: a {kind} has no craters; terrain and elongated do")
        check_value(craters, CRATERS_RANGE, "--craters")
    if size is not None:
        check_value(size, {**SIZE_RANGE[group], "unit": "m"}, "--size")
    if resolution is not None:
        check_value(resolution, RESOLUTION_RANGE[group], "--resolution")
        if group == "terrain":
            n = int(round(float(size if size is not None else 256.0) / float(resolution))) + 1
            if not 3 <= n <= 4097:
                raise SpcwarpError(
                    f"--size/--resolution: a terrain of side {size if size is not None else 256.0:g} m at "
                    f"{float(resolution):g} m spacing has {n} vertices per side; need 3 .. 4097"
                )


_SHAPE, _CRATERS, _BOULDERS, _ROUGH, _ALBEDO, _CAMPAIGN, _MAPPING = range(7)


def _rng(seed: int, component: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), component])


# ---------------------------------------------------------------------------------------------------
# Building blocks
# ---------------------------------------------------------------------------------------------------
def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: ``(vertices (n, 3) float64, triangles (m, 3) int64)``, outward, closed.

    n = 10 * 4**subdivisions + 2 vertices, m = 20 * 4**subdivisions triangles.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene.generate import icosphere
    >>> v, t = icosphere(1)
    >>> v.shape, t.shape, bool(np.allclose(np.linalg.norm(v, axis=1), 1.0))
    ((42, 3), (80, 3), True)
    """
    import trimesh

    if not 0 <= int(subdivisions) <= 8:
        raise SpcwarpError(f"--resolution: subdivisions must be 0..8, got {subdivisions}")
    ico = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=1.0)
    v = np.asarray(ico.vertices, dtype=np.float64)
    return v / np.linalg.norm(v, axis=1, keepdims=True), np.asarray(ico.faces, dtype=np.int64)


def power_law_sizes(rng: np.random.Generator, n: int, lo: float, hi: float, slope: float) -> np.ndarray:
    """``n`` sizes in [lo, hi] with cumulative distribution N(>D) proportional to D**-slope.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene.generate import power_law_sizes
    >>> d = power_law_sizes(np.random.default_rng(0), 1000, 1.0, 10.0, 2.0)
    >>> bool(d.min() >= 1.0 and d.max() <= 10.0), bool(np.median(d) < 1.5)  # mostly small ones
    (True, True)
    """
    if not 0 < lo < hi:
        raise SpcwarpError(f"size range must satisfy 0 < lo < hi, got ({lo}, {hi})")
    u = rng.random(int(n))
    a, c = lo**-slope, hi**-slope
    return (a - u * (a - c)) ** (-1.0 / slope)


def crater_profile(x: np.ndarray, depth: float | np.ndarray, rim: float | np.ndarray) -> np.ndarray:
    """Height of a simple crater at radial distance ``x`` = r / R (crater radius R).

    Parabolic bowl inside (``rim - depth (1 - x^2)``, floor at ``rim - depth``), ejecta blanket outside
    falling as ``x^-3`` and tapered to exactly 0 at x = 3. Continuous at the rim (x = 1, height ``rim``).

    Examples
    --------
    >>> from spcwarp.scene.generate import crater_profile
    >>> crater_profile([0.0, 1.0, 3.0], depth=2.0, rim=0.4).tolist()  # floor, rim, end of the ejecta
    [-1.6, 0.4, 0.0]
    """
    x = np.asarray(x, dtype=np.float64)
    inside = rim - depth * (1.0 - x**2)
    c3 = 3.0**-3
    outside = rim * np.clip((np.maximum(x, 1.0) ** -3 - c3) / (1.0 - c3), 0.0, None)
    return np.where(x < 1.0, inside, outside)


def sphere_noise(
    directions: np.ndarray,
    rng: np.random.Generator,
    *,
    base_frequency: float = 2.0,
    octaves: int = 5,
    hurst: float = 0.8,
    waves_per_octave: int = 24,
) -> np.ndarray:
    """Smooth fractal noise on the unit sphere (sum of random plane waves), zero mean, unit std.

    Parameters
    ----------
    directions : (n, 3) float, unit vectors
    base_frequency : waves per unit-sphere radius of the first octave (doubles per octave)
    hurst : amplitude falls as 2**(-hurst * octave)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene.generate import icosphere, sphere_noise
    >>> noise = sphere_noise(icosphere(2)[0], np.random.default_rng(0))
    >>> noise.shape, abs(round(float(noise.mean()), 12)), round(float(noise.std()), 12)
    ((162,), 0.0, 1.0)
    """
    d = np.asarray(directions, dtype=np.float64)
    total = np.zeros(len(d))
    for o in range(int(octaves)):
        k = base_frequency * 2.0**o
        dirs = rng.normal(size=(waves_per_octave, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        phase = rng.uniform(0.0, 2.0 * math.pi, waves_per_octave)
        total += 2.0 ** (-hurst * o) * np.cos(k * (d @ dirs.T) + phase).sum(axis=1)
    total -= total.mean()
    sd = total.std()
    return total / sd if sd > 0 else total


def grid_noise(
    n: int, spacing: float, rng: np.random.Generator, *, beta: float, wavelength_range
) -> np.ndarray:
    """Periodic fractal noise on an n x n grid by FFT: power spectrum ~ k**-beta between wavelengths.

    Returns a (n, n) float64 field with zero mean and unit standard deviation.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene.generate import grid_noise
    >>> f = grid_noise(16, 1.0, np.random.default_rng(0), beta=3.6, wavelength_range=(2.0, 16.0))
    >>> f.shape, abs(round(float(f.mean()), 12)), round(float(f.std()), 12)
    ((16, 16), 0.0, 1.0)
    """
    kx = np.fft.fftfreq(n, d=spacing)
    k = np.sqrt(kx[:, None] ** 2 + kx[None, :] ** 2)
    lmin, lmax = wavelength_range
    with np.errstate(divide="ignore"):
        amp = np.where((k >= 1.0 / lmax) & (k <= 1.0 / lmin), k ** (-beta / 2.0), 0.0)
    amp[0, 0] = 0.0
    white = rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))
    f = np.fft.ifft2(white * amp).real
    f -= f.mean()
    sd = f.std()
    return f / sd if sd > 0 else f


def _albedo_from_noise(noise: np.ndarray, variation: float) -> np.ndarray:
    """Albedo with mean exactly 1 and max deviation ``variation`` (relative) from smooth noise."""
    if not 0 <= variation < 1:
        raise SpcwarpError(f"albedo_variation must be in [0, 1), got {variation}")
    m = np.abs(noise).max()
    a = 1.0 + variation * (noise / m if m > 0 else noise)
    return a / a.mean()


def _finish_closed(dirs: np.ndarray, radius: np.ndarray, faces: np.ndarray, center: np.ndarray, albedo):
    """Radially displaced sphere -> TriangleMesh with origin at the volume centroid, float32-exact vertices."""
    import trimesh

    v = dirs * radius[:, None] + center
    tm = trimesh.Trimesh(v, faces, process=False)
    v = v - tm.center_mass
    v = v.astype(np.float32).astype(np.float64)
    return TriangleMesh(v, faces, albedo)


def _ellipsoid_exit(origin: np.ndarray, dirs: np.ndarray, center, semi) -> np.ndarray:
    """Distance from ``origin`` (inside the ellipsoid) along unit ``dirs`` to the ellipsoid surface."""
    semi = np.asarray(semi, dtype=np.float64)
    q = (origin - np.asarray(center, dtype=np.float64)) / semi
    v = dirs / semi
    a = (v * v).sum(axis=1)
    b = 2.0 * (v @ q)
    c = float(q @ q) - 1.0
    if c >= 0:
        raise SpcwarpError("ellipsoid does not contain the star centre")
    return (-b + np.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)


def _add_caps(radius, dirs, centers, heights, ang_radius):
    """Add ellipsoidal caps (boulders) of height h and angular radius th around unit ``centers``."""
    for c, h, th in zip(centers, heights, ang_radius, strict=True):
        cosang = dirs @ c
        near = cosang > math.cos(th)
        if not near.any():
            continue
        ang = np.arccos(np.clip(cosang[near], -1.0, 1.0))
        radius[near] += h * np.sqrt(np.clip(1.0 - (ang / th) ** 2, 0.0, None))
    return radius


def _add_craters(radius, dirs, centers, ang_radius, depth, rim):
    for c, th, d, r in zip(centers, ang_radius, depth, rim, strict=True):
        cosang = dirs @ c
        near = cosang > math.cos(min(3.0 * th, math.pi))
        if not near.any():
            continue
        ang = np.arccos(np.clip(cosang[near], -1.0, 1.0))
        radius[near] += crater_profile(ang / th, d, r)
    return radius


def _random_dirs(rng: np.random.Generator, n: int) -> np.ndarray:
    d = rng.normal(size=(int(n), 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


# ---------------------------------------------------------------------------------------------------
# Bodies
# ---------------------------------------------------------------------------------------------------
def rubble_pile(
    *,
    seed: int = 0,
    length: float = 535.0,
    subdivisions: int = 5,
    n_boulders: int = 150,
    boulder_diameter: tuple[float, float] = (6.0, 40.0),
    roughness: float = 0.02,
    albedo_variation: float = 0.15,
) -> TriangleMesh:
    """Itokawa-like rubble pile: two lobes, boulders, rough surface.

    Parameters
    ----------
    seed : int
    length : float, metres, the long (x) extent of the body
    subdivisions : int, icosphere level (n vertices = 10 * 4**s + 2; 5 -> 10242, edge ~ length / 120)
    n_boulders : int, number of boulders
    boulder_diameter : (min, max) metres, power-law (N(>D) ~ D^-2.5) diameters
    roughness : float, rms relative radial roughness (fraction of the local radius)
    albedo_variation : float, maximum relative albedo deviation (mean 1)

    Returns
    -------
    TriangleMesh, origin at the volume centroid, long axis along x.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene.generate import rubble_pile
    >>> body = rubble_pile(seed=0, subdivisions=2, n_boulders=10)
    >>> body, round(float(np.ptp(body.vertices[:, 0])), 1), round(float(body.albedo.mean()), 6)
    (TriangleMesh(320 triangles, 162 vertices), 535.0, 1.0)
    """
    check_body_options("rubble-pile", length, subdivisions)
    dirs, faces = icosphere(subdivisions)
    rs = _rng(seed, _SHAPE)
    # Lobes in units of 535 m total length: body lobe and head; the star centre lies in both.
    j = 1.0 + 0.06 * rs.uniform(-1, 1, 6)
    body_c, body_s = np.array([-80.0, 0.0, 0.0]), np.array([185.0, 145.0, 105.0]) * j[:3]
    head_c, head_s = np.array([150.0, 0.0, 0.0]), np.array([120.0, 105.0, 90.0]) * j[3:]
    star = np.array([60.0, 0.0, 0.0])
    r1 = _ellipsoid_exit(star, dirs, body_c, body_s)
    r2 = _ellipsoid_exit(star, dirs, head_c, head_s)
    p = 10.0
    radius = (r1**p + r2**p) ** (1.0 / p)
    radius *= 1.0 + roughness * sphere_noise(dirs, _rng(seed, _ROUGH), base_frequency=3.0, octaves=5)
    # boulders: in model units (535 m long), rescaled below with the whole body
    scale0 = 535.0 / float(length)
    rb = _rng(seed, _BOULDERS)
    centers = _random_dirs(rb, n_boulders)
    diam = power_law_sizes(rb, n_boulders, *boulder_diameter, 2.5) * scale0
    heights = 0.5 * diam * rb.uniform(0.5, 1.0, n_boulders)
    local_r = radius[np.argmax(dirs @ centers.T, axis=0)]
    radius = _add_caps(radius, dirs, centers, heights, 0.5 * diam / local_r)
    albedo = _albedo_from_noise(
        sphere_noise(dirs, _rng(seed, _ALBEDO), base_frequency=2.0, octaves=4, hurst=0.6), albedo_variation
    )
    mesh = _finish_closed(dirs, radius, faces, star, albedo)
    ext = np.ptp(mesh.vertices[:, 0])
    v = (mesh.vertices * (float(length) / ext)).astype(np.float32).astype(np.float64)
    return TriangleMesh(v, mesh.triangles, mesh.albedo)


def elongated(
    *,
    seed: int = 0,
    length: float = 2000.0,
    subdivisions: int = 5,
    axes_ratio: tuple[float, float] = (0.36, 0.33),
    n_craters: int = 150,
    crater_diameter: tuple[float, float] | None = None,
    roughness: float = 0.004,
    albedo_variation: float = 0.12,
) -> TriangleMesh:
    """Eros-like elongated, cratered body.

    Parameters
    ----------
    seed : int
    length : float, metres, the long (x) extent
    subdivisions : int, icosphere level (5 -> 10242 vertices)
    axes_ratio : (b/a, c/a) of the base ellipsoid
    n_craters : int
    crater_diameter : (min, max) metres; default (3 mesh edges, 0.25 length)
    roughness : float, rms relative radial roughness
    albedo_variation : float, maximum relative albedo deviation (mean 1)

    Returns
    -------
    TriangleMesh, origin at the volume centroid, long axis along x.

    Examples
    --------
    >>> from spcwarp.scene.generate import elongated
    >>> body = elongated(seed=0, subdivisions=2, n_craters=10)
    >>> body.n_vertices, body.volume() > 0
    (162, True)
    """
    check_body_options("elongated", length, subdivisions, craters=n_craters)
    dirs, faces = icosphere(subdivisions)
    a = 0.5 * float(length)
    semi = np.array([a, a * axes_ratio[0], a * axes_ratio[1]])
    rs = _rng(seed, _SHAPE)
    radius = _ellipsoid_exit(np.zeros(3), dirs, np.zeros(3), semi)
    # a banana bend: pull the +y side in around the middle (Himeros-like saddle)
    saddle_dir = np.array([rs.uniform(-0.15, 0.15), 1.0, rs.uniform(-0.2, 0.2)])
    saddle_dir /= np.linalg.norm(saddle_dir)
    ang = np.arccos(np.clip(dirs @ saddle_dir, -1, 1))
    radius -= 0.12 * semi[1] * np.exp(-((ang / 0.55) ** 2))
    radius *= 1.0 + roughness * sphere_noise(dirs, _rng(seed, _ROUGH), base_frequency=4.0, octaves=5)
    edge = float(np.prod(semi)) ** (1.0 / 3.0) * 1.1 / 2**subdivisions  # mean icosphere edge, metres
    dmax_default = 0.25 * float(length)
    dmin, dmax = crater_diameter or (min(3.0 * edge, 0.2 * dmax_default), dmax_default)
    rc = _rng(seed, _CRATERS)
    centers = _random_dirs(rc, n_craters)
    diam = power_law_sizes(rc, n_craters, dmin, dmax, 2.0)
    fresh = rc.uniform(0.3, 1.0, n_craters)
    local_r = radius[np.argmax(dirs @ centers.T, axis=0)]
    radius = _add_craters(
        radius, dirs, centers, 0.5 * diam / local_r, 0.2 * diam * fresh, 0.04 * diam * fresh
    )
    albedo = _albedo_from_noise(
        sphere_noise(dirs, _rng(seed, _ALBEDO), base_frequency=2.0, octaves=4, hurst=0.6), albedo_variation
    )
    return _finish_closed(dirs, radius, faces, np.zeros(3), albedo)


def terrain(
    *,
    seed: int = 0,
    size: float = 256.0,
    spacing: float = 0.5,
    crater_density: float = 0.05,
    crater_diameter: tuple[float, float] | None = None,
    n_craters: int | None = None,
    boulder_density: float = 2e-3,
    boulder_diameter: tuple[float, float] = (1.0, 6.0),
    roughness_rms: float = 0.25,
    hurst: float = 0.8,
    albedo_variation: float = 0.15,
    albedo_wavelength: tuple[float, float] = (5.0, 80.0),
) -> TriangleMesh:
    """Lunar-style square terrain patch: a height field z(x, y) seen from +z.

    Parameters
    ----------
    seed : int
    size : float, metres, side of the square patch, centred on the origin (x, y in [-size/2, size/2])
    spacing : float, metres between grid vertices (n = round(size / spacing) + 1 per side)
    crater_density : float, the number of craters is ``crater_density * area / D_min^2`` (about half
        of the empirical saturation density N(>D) = 0.1 D^-2 per m^2)
    crater_diameter : (min, max) metres, power law N(>D) ~ D^-2; default (max(4 spacing, 3), size / 3)
    n_craters : int, optional; the number of craters (``--craters``), instead of ``crater_density``
        (see :func:`terrain_craters`)
    boulder_density : float, boulders of D > D_min per m^2, power law N(>D) ~ D^-3
    boulder_diameter : (min, max) metres
    roughness_rms : float, metres, rms of the fractal roughness (FFT, spectrum ~ k^-(2 hurst + 2),
        wavelengths from 2 spacings to the patch side), over the whole patch (``--roughness``). The long
        wavelengths carry most of it: inside a window of side ``W`` much smaller than the patch the
        relief is less (about 0.75 of it for a 99 m window of the default 256 m patch).
    hurst : float, Hurst exponent of the roughness
    albedo_variation : float, maximum relative albedo deviation (mean 1)
    albedo_wavelength : (min, max) metres, the wavelengths of the albedo noise

    Returns
    -------
    TriangleMesh: vertices row-major over (y, x) (vertex ``iy * n + ix``), triangles counter-clockwise
    seen from +z (outward normal up), mean height 0.

    Examples
    --------
    >>> from spcwarp.scene.generate import terrain
    >>> patch = terrain(seed=0, size=20.0, spacing=1.0)  # 21 x 21 vertices
    >>> patch, float(patch.vertices[:, 0].min()), float(patch.vertices[:, 0].max())
    (TriangleMesh(800 triangles, 441 vertices), -10.0, 10.0)
    >>> abs(round(float(patch.vertices[:, 2].mean()), 6))
    0.0
    """
    check_body_options("terrain", size, spacing, roughness=roughness_rms, craters=n_craters)
    n = int(round(float(size) / float(spacing))) + 1
    spacing = float(size) / (n - 1)
    xs = np.linspace(-0.5 * size, 0.5 * size, n)
    X, Y = np.meshgrid(xs, xs)  # [iy, ix]
    beta = 2.0 * hurst + 2.0
    z = float(roughness_rms) * grid_noise(
        n, spacing, _rng(seed, _ROUGH), beta=beta, wavelength_range=(2 * spacing, size)
    )
    area = float(size) ** 2
    cr = terrain_craters(
        seed=seed,
        size=size,
        spacing=spacing,
        crater_density=crater_density,
        crater_diameter=crater_diameter,
        n_craters=n_craters,
    )
    diam, cx, cy, fresh = cr["diameter"], cr["x"], cr["y"], cr["fresh"]
    order = np.argsort(-diam)  # big (old) craters first, small ones on top
    for k in order:
        R = 0.5 * diam[k]
        _stamp(
            z,
            xs,
            cx[k],
            cy[k],
            3.0 * R,
            lambda r, R=R, k=k: crater_profile(r / R, 0.2 * diam[k] * fresh[k], 0.04 * diam[k] * fresh[k]),
        )
    rb = _rng(seed, _BOULDERS)
    n_b = int(round(boulder_density * area))
    bd = power_law_sizes(rb, n_b, *boulder_diameter, 3.0)
    bx = rb.uniform(-0.5 * size, 0.5 * size, n_b)
    by = rb.uniform(-0.5 * size, 0.5 * size, n_b)
    bh = 0.5 * bd * rb.uniform(0.5, 1.0, n_b)
    for k in range(n_b):
        R = 0.5 * bd[k]
        _stamp(
            z,
            xs,
            bx[k],
            by[k],
            R,
            lambda r, R=R, k=k: bh[k] * np.sqrt(np.clip(1.0 - (r / R) ** 2, 0.0, None)),
        )
    z -= z.mean()
    noise = grid_noise(n, spacing, _rng(seed, _ALBEDO), beta=2.0, wavelength_range=albedo_wavelength)
    albedo = _albedo_from_noise(noise, albedo_variation).reshape(-1)
    verts = np.stack([X.reshape(-1), Y.reshape(-1), z.reshape(-1)], axis=1)
    verts = verts.astype(np.float32).astype(np.float64)
    return TriangleMesh(verts, grid_triangles(n), albedo)


def terrain_craters(
    *,
    seed: int = 0,
    size: float = 256.0,
    spacing: float = 0.5,
    crater_density: float = 0.05,
    crater_diameter: tuple[float, float] | None = None,
    n_craters: int | None = None,
) -> dict[str, np.ndarray]:
    """The craters :func:`terrain` stamps onto a patch (same arguments, same draws).

    Parameters
    ----------
    seed, size, spacing, crater_density, crater_diameter : as :func:`terrain` (metres)
    n_craters : int, optional
        The number of craters; default ``round(crater_density * size^2 / D_min^2)``, or none when the
        default diameter range is empty (a patch smaller than its smallest crater).

    Returns
    -------
    dict of (k,) float64 arrays: ``x``, ``y`` (centre, metres), ``diameter`` (metres), ``depth`` and
    ``rim`` (metres, of :func:`crater_profile`: ``0.2 D fresh`` and ``0.04 D fresh``), ``fresh`` (in [0.3, 1])

    Raises
    ------
    SpcwarpError
        ``--craters`` given for a patch too small for its default crater sizes.

    Examples
    --------
    >>> from spcwarp.scene.generate import terrain_craters
    >>> len(terrain_craters(seed=0, size=100.0, spacing=1.0)["x"])  # 0.05 * 100^2 / 4^2
    31
    >>> c = terrain_craters(seed=0, size=100.0, spacing=1.0, n_craters=3)
    >>> len(c["x"]), bool(c["diameter"].min() >= 4.0 and c["diameter"].max() <= 100 / 3)
    (3, True)
    """
    if n_craters is not None:
        check_value(n_craters, CRATERS_RANGE, "--craters")
    n = int(round(float(size) / float(spacing))) + 1
    spacing = float(size) / (n - 1)
    dmin, dmax = crater_diameter or (max(4.0 * spacing, 3.0), float(size) / 3.0)
    rc = _rng(seed, _CRATERS)
    # a patch too small for the smallest crater (default sizes) has none
    craters_fit = dmin < dmax or crater_diameter is not None
    if n_craters is None:
        n_cr = int(round(crater_density * float(size) ** 2 / dmin**2)) if craters_fit else 0
    else:
        n_cr = int(n_craters)
        if n_cr and not craters_fit:
            raise SpcwarpError(
                f"--craters: a {float(size):g} m patch is smaller than its smallest crater "
                f"({dmin:g} m across); use --craters 0 or a larger --size"
            )
    diam = power_law_sizes(rc, n_cr, dmin, dmax, 2.0) if craters_fit else np.zeros(0)
    cx = rc.uniform(-0.5 * size, 0.5 * size, n_cr)
    cy = rc.uniform(-0.5 * size, 0.5 * size, n_cr)
    fresh = rc.uniform(0.3, 1.0, n_cr)
    return {
        "x": cx,
        "y": cy,
        "diameter": diam,
        "depth": 0.2 * diam * fresh,
        "rim": 0.04 * diam * fresh,
        "fresh": fresh,
    }


def grid_triangles(n: int) -> np.ndarray:
    """Triangles of an n x n vertex grid (vertex ``iy * n + ix``), counter-clockwise seen from +z.

    Examples
    --------
    >>> from spcwarp.scene.generate import grid_triangles
    >>> grid_triangles(3).shape, grid_triangles(3)[0].tolist()
    ((8, 3), [0, 1, 4])
    """
    iy, ix = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    v00 = (iy * n + ix).reshape(-1)
    v10 = v00 + 1
    v01 = v00 + n
    v11 = v01 + 1
    t1 = np.stack([v00, v10, v11], axis=1)
    t2 = np.stack([v00, v11, v01], axis=1)
    return np.concatenate([t1, t2]).astype(np.int64)


def _stamp(z: np.ndarray, xs: np.ndarray, cx: float, cy: float, reach: float, profile) -> None:
    """Add ``profile(r)`` (r = distance to (cx, cy), metres) to the grid ``z`` within ``reach``."""
    i0 = max(int(np.searchsorted(xs, cx - reach)), 0)
    i1 = min(int(np.searchsorted(xs, cx + reach)) + 1, len(xs))
    j0 = max(int(np.searchsorted(xs, cy - reach)), 0)
    j1 = min(int(np.searchsorted(xs, cy + reach)) + 1, len(xs))
    if i0 >= i1 or j0 >= j1:
        return
    dx = xs[i0:i1][None, :] - cx
    dy = xs[j0:j1][:, None] - cy
    r = np.sqrt(dx * dx + dy * dy)
    z[j0:j1, i0:i1] += np.where(r < reach, profile(r), 0.0)


# ---------------------------------------------------------------------------------------------------
# Campaigns
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Campaign:
    """An observation campaign: how many images, and the illumination and viewing geometry.

    Every image has a target point on the body; its Sun incidence, local Sun azimuth and emission
    are drawn (stratified over the images) from the ranges below.

    Valid ranges are declared on the fields (:func:`spcwarp.core.validate.bounded`, shown below) and checked
    on construction, before any generation; messages name the ``spcwarp scene make`` option. The upper
    bounds keep a render within a 24 GiB machine (see :data:`MAX_IMAGE_PIXELS`).

    Attributes
    ----------
    n_images : int in [1, 100000]; default 12
    image_size : (width, height) pixels, each in [1, 16384], at most :data:`MAX_IMAGE_PIXELS` in all;
        default (256, 256)
    focal_length : float, metres, in (0, 10]; default 0.12 (Hayabusa AMICA-like)
    pixel_pitch : float, metres, in (0, 0.01]; default 12e-6
    sun_azimuths_deg : tuple of float, degrees, each in [-360, 360]; default (30, 90, 150, 210, 270, 330)
        Local Sun azimuths at the target (from local east towards local north), cycled over the images
        so each region is lit from several directions. The default has three illumination AXES
        (30/210, 90/270, 150/330 deg), not two: shading mostly measures the slope along the Sun's
        azimuth, so with two axes each group of images alone determines one slope component of an
        L-map, and a relative shift of the two groups is only weakly observable (albedo and
        integrability); a third axis ties the two components together. On the CI terrain from
        1 mrad / 0.5 % nominal errors the loop stalled at 0.83 px camera error with
        (45, 135, 225, 315) and reached 0.22 px with this default, in the same 16 rounds
        (docs/method.md section 6).
    azimuth_jitter_deg : float, degrees, in [0, 180]; default 10, uniform jitter added to each azimuth
    incidence_deg : (min, max) degrees, 0 <= min <= max < 90; default (30, 70), incidence at the target
    emission_deg : (min, max) degrees, 0 <= min <= max < 90; default (0, 40), emission at the target
    look_at : ``"center"`` or ``"target"``; default ``"center"``
        Closed bodies: aim at the body centre (global views) or at the target point (close-ups).
        The terrain patch always aims at the target.
    range_m : (min, max) metres, 0 < min <= max <= 1e12, or None
        Camera distance (to the centre for ``"center"``, to the target otherwise). None: from
        ``gsd_m`` if given, else from ``fill_fraction``. Cameras must end up outside the body: with
        ``"center"`` the minimum must exceed the body's bounding radius (checked by
        :func:`make_scene` once the body exists).
    gsd_m : float in (0, 1e6] or None, metres per pixel at the target (sets the range: gsd * f / p)
    fill_fraction : float in (0, 10]; default 0.8
        With neither range nor GSD: closed bodies fill this fraction of the smaller image side; the
        terrain image footprint is ``0.6 * patch size`` at nadir.
    target_spread : float in [0, 1]; default 0.15
        Terrain: targets lie within +- target_spread * size / 2 of the patch centre.
    interval_s : float, seconds between images, in (0, 1e9]; default 3600
    spin_period_s : float, seconds, in [1, inf]; default 12.132 h (Itokawa); ``inf`` = no spin. Ignored
        for terrain.
    pole_ra_dec_deg : (RA in [-360, 360], Dec in [-90, 90]) degrees of the spin pole in the stage frame;
        default (90, -67)
    photometric_model : str; default ``"gaskell"``
    sensor : SensorModel; default ``SensorModel()``
    exposure_s : float, seconds, in (0, 1e6]; default 0.1 (informational)
    sun_distance_au : float in (0, 1e6] or None; default 1.0
    design : ``"survey"`` or ``"mapping"``; default ``"survey"`` (``--campaign``)
        ``survey``: ``n_images`` images over the stratified geometry above. ``mapping`` (closed bodies):
        views are added, aimed at the least-covered surface points, until every sample point is seen
        by ``coverage`` images that an L-map there could use (see :mod:`spcwarp.scene.coverage`), or
        ``max_images`` are placed. It aims at its targets whatever ``look_at`` says, sets the range
        from ``gsd_m`` (the map scale; default: the body's bounding diameter over ``fill_fraction`` of
        the smaller image side), ignores ``n_images`` and refuses ``range_m``.
    coverage : int in [1, 1000]; default 6. Mapping: the images each surface point needs.
    max_images : int in [1, 100000]; default 500. Mapping: the most images it places.
    map_half_size : int in [0, 4096]; default 0. Mapping: the half-size ``Q`` of the ``(2Q + 1)``-pixel
        maps (at scale ``gsd_m``) whose corners must be in frame too; 0: the point alone.
    resolution_factor : float in [1, 100]; default 3. Mapping: the image GSD at a point must lie within
        this factor of the map scale.

    The mapping criteria at each point: incidence <= ``incidence_deg[1]``, emission <=
    ``emission_deg[1]``, GSD within ``resolution_factor`` of ``gsd_m``, in frame (with ``map_half_size``),
    neither hidden nor in a cast shadow. Each mapping view has incidence in ``incidence_deg`` and
    emission in ``emission_deg`` at its target, GSD ``gsd_m`` there, and a local Sun azimuth from
    ``sun_azimuths_deg`` (the one its target has been seen under least); times follow the view order.

    Examples
    --------
    >>> from spcwarp.scene.generate import Campaign
    >>> c = Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0)
    >>> c.n_images, c.image_size, c.incidence_deg, c.sun_azimuths_deg
    (3, (32, 32), (30.0, 70.0), (30.0, 90.0, 150.0, 210.0, 270.0, 330.0))
    >>> c.to_dict()["sensor"]["bit_depth"]
    12
    >>> Campaign(incidence_deg=(70, 30))
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: --incidence: must satisfy 0 <= min <= max < 90 degrees, got (70, 30)
    """

    n_images: int = bounded(12, lo=1, hi=100_000, integer=True, doc="number of images", option="--images")
    image_size: tuple[int, int] = bounded(
        (256, 256),
        lo=1,
        hi=MAX_IMAGE_SIDE,
        integer=True,
        doc="image width and height",
        option="--image-size",
        unit="pixels",
    )
    focal_length: float = bounded(0.12, lo=0.0, lo_open=True, hi=10.0, doc="focal length", unit="m")
    pixel_pitch: float = bounded(12e-6, lo=0.0, lo_open=True, hi=0.01, doc="pixel pitch", unit="m")
    sun_azimuths_deg: tuple[float, ...] = bounded(
        (30.0, 90.0, 150.0, 210.0, 270.0, 330.0), lo=-360.0, hi=360.0, option="--sun-azimuths", unit="degrees"
    )
    azimuth_jitter_deg: float = bounded(10.0, lo=0.0, hi=180.0, option="Campaign.azimuth_jitter_deg")
    incidence_deg: tuple[float, float] = bounded(
        (30.0, 70.0), lo=0.0, hi=90.0, hi_open=True, option="--incidence", unit="degrees"
    )
    emission_deg: tuple[float, float] = bounded(
        (0.0, 40.0), lo=0.0, hi=90.0, hi_open=True, option="--emission", unit="degrees"
    )
    look_at: str = "center"
    range_m: tuple[float, float] | None = bounded(None, lo=0.0, lo_open=True, hi=1e12, option="--range")
    gsd_m: float | None = bounded(
        None,
        lo=0.0,
        lo_open=True,
        hi=1e6,
        doc="metres per pixel at the target (sets the camera range)",
        option="--gsd",
        unit="m",
    )
    fill_fraction: float = bounded(
        0.8, lo=0.0, lo_open=True, hi=10.0, doc="image fill fraction of the body", option="--fill"
    )
    target_spread: float = bounded(0.15, lo=0.0, hi=1.0, option="Campaign.target_spread")
    interval_s: float = bounded(
        3600.0, lo=0.0, lo_open=True, hi=1e9, doc="time between images", option="--interval", unit="s"
    )
    spin_period_s: float = 12.132 * 3600.0
    pole_ra_dec_deg: tuple[float, float] = bounded((90.0, -67.0), lo=-360.0, hi=360.0, option="--pole")
    photometric_model: str = "gaskell"
    sensor: SensorModel = field(default_factory=SensorModel)
    exposure_s: float = bounded(0.1, lo=0.0, lo_open=True, hi=1e6, option="Campaign.exposure_s")
    sun_distance_au: float | None = bounded(
        1.0, lo=0.0, lo_open=True, hi=1e6, option="Campaign.sun_distance_au"
    )
    design: str = "survey"
    coverage: int = bounded(
        6, lo=1, hi=1000, integer=True, doc="mapping: images each surface point needs", option="--coverage"
    )
    max_images: int = bounded(
        500, lo=1, hi=100_000, integer=True, doc="mapping: the most images to place", option="--max-images"
    )
    map_half_size: int = bounded(
        0,
        lo=0,
        hi=4096,
        integer=True,
        doc="mapping: half-size Q of the (2Q+1)-pixel maps whose corners must be in frame "
        "(0: the point only)",
        option="--map-half-size",
    )
    resolution_factor: float = bounded(
        3.0,
        lo=1.0,
        hi=100.0,
        doc="mapping: image GSD within this factor of the map scale --gsd",
        option="--resolution-factor",
    )

    def __post_init__(self) -> None:
        pairs = {
            "image_size": "--image-size",
            "incidence_deg": "--incidence",
            "emission_deg": "--emission",
            "pole_ra_dec_deg": "--pole",
            "range_m": "--range",
        }
        for name, opt in pairs.items():
            v = getattr(self, name)
            if v is not None and (isinstance(v, str) or not hasattr(v, "__len__") or len(v) != 2):
                raise SpcwarpError(f"{opt}: expected 2 numbers, got {v!r}")
        if isinstance(self.sun_azimuths_deg, str) or not len(self.sun_azimuths_deg):
            raise SpcwarpError("--sun-azimuths: expected at least one number")
        for name in ("range_m", "incidence_deg", "emission_deg", "sun_azimuths_deg", "pole_ra_dec_deg"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, tuple(v))
        check_bounds(self)
        object.__setattr__(self, "n_images", int(self.n_images))
        w, h = (int(v) for v in self.image_size)
        if w * h > MAX_IMAGE_PIXELS:
            raise SpcwarpError(
                f"--image-size: {w} x {h} = {w * h} pixels is too large to render; at most "
                f"{MAX_IMAGE_PIXELS} (e.g. 8192x8192)"
            )
        object.__setattr__(self, "image_size", (w, h))
        object.__setattr__(self, "sun_azimuths_deg", tuple(float(a) for a in self.sun_azimuths_deg))
        for name, opt in (("incidence_deg", "--incidence"), ("emission_deg", "--emission")):
            lo, hi = (float(v) for v in getattr(self, name))
            if not lo <= hi:
                raise SpcwarpError(f"{opt}: must satisfy 0 <= min <= max < 90 degrees, got ({lo:g}, {hi:g})")
            object.__setattr__(self, name, (lo, hi))
        if self.design not in DESIGNS:
            raise SpcwarpError(f"--campaign: must be one of {', '.join(DESIGNS)}, got {self.design!r}")
        if self.design == "mapping" and self.range_m is not None:
            raise SpcwarpError("--range: the mapping campaign sets its range from --gsd; give --gsd instead")
        for name in ("coverage", "max_images", "map_half_size"):
            object.__setattr__(self, name, int(getattr(self, name)))
        q, side = self.map_half_size, min(self.image_size)
        if self.design == "mapping" and q + 1 >= 0.5 * side:  # the map's corners 1 pixel inside the frame
            raise SpcwarpError(
                f"--map-half-size: a {2 * q + 1}-pixel map at the image GSD does not fit a {side}-pixel "
                f"image side; use a half-size below {0.5 * side - 1:g} or larger images"
            )
        object.__setattr__(self, "resolution_factor", float(self.resolution_factor))
        if self.look_at not in ("center", "target"):
            raise SpcwarpError(f"--look-at must be 'center' or 'target', got {self.look_at!r}")
        if self.range_m is not None:
            lo, hi = (float(v) for v in self.range_m)
            if not lo <= hi:
                raise SpcwarpError(f"--range: must satisfy 0 < min <= max metres, got ({lo:g}, {hi:g})")
            object.__setattr__(self, "range_m", (lo, hi))
        sp = self.spin_period_s
        try:
            ok = not isinstance(sp, (bool, str)) and 1.0 <= float(sp) <= math.inf
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise SpcwarpError(
                f"--spin-period: must be a number of seconds in [1, inf] (inf = no spin), got {sp!r}"
            )
        dec = float(self.pole_ra_dec_deg[1])
        if not -90.0 <= dec <= 90.0:
            raise SpcwarpError(f"--pole: declination must lie in [-90, 90] degrees, got {dec:g}")
        try:
            model_id(self.photometric_model)
        except SpcwarpError as exc:
            raise SpcwarpError(f"--photometry: {exc}") from None

    def to_dict(self) -> dict:
        """JSON-ready dict (the sensor as a dict)."""
        d = asdict(self)
        d["sensor"] = self.sensor.to_dict()
        d["spin_period_s"] = self.spin_period_s if math.isfinite(self.spin_period_s) else None
        if self.design == "survey":  # a survey records what it always did
            for name in _MAPPING_FIELDS:
                d.pop(name)
        return d


_MAPPING_FIELDS = ("design", "coverage", "max_images", "map_half_size", "resolution_factor")
"""Campaign fields of the mapping design (left out of a survey's :meth:`Campaign.to_dict`)."""


def _stratified(rng: np.random.Generator, n: int, lo: float, hi: float) -> np.ndarray:
    """n values in [lo, hi], one per stratum, in random order."""
    return lo + (hi - lo) * (rng.permutation(n) + rng.random(n)) / n


def _local_frame(normal: np.ndarray, north_hint=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """(east, north) unit vectors of the horizon at ``normal``: east = hint x n, north = n x east."""
    n = normal / np.linalg.norm(normal)
    east = np.cross(north_hint, n)
    if np.linalg.norm(east) < 1e-9:
        east = np.cross([0.0, 1.0, 0.0], n)
    east /= np.linalg.norm(east)
    return east, np.cross(n, east)


def _tilt(normal: np.ndarray, angle: float, azimuth: float, north_hint=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Unit vector at ``angle`` (rad) from ``normal`` towards local azimuth ``azimuth`` (rad, from east to north)."""
    east, north = _local_frame(normal, north_hint)
    n = normal / np.linalg.norm(normal)
    h = math.cos(azimuth) * east + math.sin(azimuth) * north
    return math.cos(angle) * n + math.sin(angle) * h


def _surface_points(body: TriangleMesh, directions: np.ndarray) -> np.ndarray:
    """Farthest intersections of the rays from the origin along ``directions`` (n, 3) with the body."""
    tm = body.to_trimesh()
    d = np.asarray(directions, dtype=np.float64)
    locs, ray, _ = tm.ray.intersects_location(np.zeros_like(d), d, multiple_hits=True)
    rmax = float(np.linalg.norm(body.vertices, axis=1).max())
    out = d * rmax  # fallback for a ray that misses (cannot happen for a closed body around the origin)
    dist = np.einsum("ij,ij->i", locs, d[ray]) if len(ray) else np.zeros(0)
    for k in np.argsort(dist):  # increasing distance: the last write per ray is the farthest
        out[ray[k]] = locs[k]
    return out


def design_views(
    body: TriangleMesh, campaign: Campaign, *, kind: str, seed: int = 0
) -> tuple[list[View], Spin | None]:
    """Views (body frame) and the spin for a campaign over ``body``.

    Parameters
    ----------
    body : TriangleMesh
    campaign : Campaign
    kind : ``"terrain"`` (a patch seen from +z, no spin) or any closed-body kind
    seed : int

    Returns
    -------
    (views sorted by time, spin or None for terrain); ``campaign.design`` picks the survey or the
    mapping design (see :class:`Campaign`)

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.scene.generate import Campaign, design_views, terrain
    >>> patch = terrain(seed=0, size=20.0, spacing=1.0)
    >>> c = Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0)
    >>> views, spin = design_views(patch, c, kind="terrain", seed=0)
    >>> [v.name for v in views], spin is None
    (['Camera_0000', 'Camera_0001', 'Camera_0002'], True)
    >>> [round(v.camera.gsd(float(np.linalg.norm(v.camera.position))), 2) for v in views]  # m/pixel
    [1.0, 1.0, 1.0]
    >>> incidence = [np.degrees(np.arccos(v.sun_direction[2])) for v in views]  # the patch faces +z
    >>> all(30.0 <= i <= 70.0 for i in incidence)
    True
    """
    c = campaign
    if c.design == "mapping":
        if kind == "terrain":
            raise SpcwarpError(
                "--campaign: the mapping design covers closed bodies (rubble-pile, elongated); "
                "the terrain patch takes the survey"
            )
        views = _design_mapping(body, c, seed=seed)
        _check_cameras_outside(body, views, c, False)
        return views, Spin.from_ra_dec(*c.pole_ra_dec_deg, c.spin_period_s)
    n = int(c.n_images)
    rng = _rng(seed, _CAMPAIGN)
    inc = np.radians(_stratified(rng, n, *c.incidence_deg))
    emi = np.radians(_stratified(rng, n, *c.emission_deg))
    az = np.radians(
        np.array([c.sun_azimuths_deg[k % len(c.sun_azimuths_deg)] for k in range(n)])
        + rng.uniform(-1.0, 1.0, n) * c.azimuth_jitter_deg
    )
    cam_az = rng.uniform(0.0, 2.0 * math.pi, n)
    ranges_u = rng.random(n)
    w, h = c.image_size
    ifov = c.pixel_pitch / c.focal_length
    views: list[View] = []
    terrain_kind = kind == "terrain"
    if terrain_kind:
        half = 0.5 * np.ptp(body.vertices[:, 0])
        tx = rng.uniform(-1, 1, n) * c.target_spread * half
        ty = rng.uniform(-1, 1, n) * c.target_spread * half
        spin = None
    else:
        # targets spread over the sphere: a randomly rotated Fibonacci lattice, in random order
        k = np.arange(n) + 0.5
        zc = 1.0 - 2.0 * k / n
        phi = math.pi * (1.0 + 5**0.5) * k + rng.uniform(0, 2 * math.pi)
        tdirs = np.stack([np.sqrt(1 - zc**2) * np.cos(phi), np.sqrt(1 - zc**2) * np.sin(phi), zc], axis=1)
        tdirs = tdirs[rng.permutation(n)]
        rmax = float(np.linalg.norm(body.vertices, axis=1).max())
        if c.look_at == "center" and c.range_m is not None and c.range_m[0] <= rmax:
            raise SpcwarpError(
                f"--range: a camera {c.range_m[0]:g} m from the body centre would be inside the body "
                f"(bounding radius {rmax:.6g} m); use a range above {rmax:.6g} m"
            )
        targets = _surface_points(body, tdirs)
        spin = Spin.from_ra_dec(*c.pole_ra_dec_deg, c.spin_period_s)
    for i in range(n):
        if terrain_kind:
            # target on the surface: nearest vertex height at (tx, ty)
            d2 = (body.vertices[:, 0] - tx[i]) ** 2 + (body.vertices[:, 1] - ty[i]) ** 2
            target = np.array([tx[i], ty[i], body.vertices[np.argmin(d2), 2]])
            normal = np.array([0.0, 0.0, 1.0])
            east, north = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
            sun = math.cos(inc[i]) * normal + math.sin(inc[i]) * (
                math.cos(az[i]) * east + math.sin(az[i]) * north
            )
            view_dir = math.cos(emi[i]) * normal + math.sin(emi[i]) * (
                math.cos(cam_az[i]) * east + math.sin(cam_az[i]) * north
            )
            if c.range_m is not None:
                rng_m = c.range_m[0] + ranges_u[i] * (c.range_m[1] - c.range_m[0])
            else:
                gsd = c.gsd_m if c.gsd_m is not None else 0.6 * 2 * half / min(w, h)
                rng_m = gsd / ifov
            pos = target + rng_m * view_dir
            aim = target
            up = np.array([0.0, 1.0, 0.0])
        else:
            u = tdirs[i]
            target = targets[i]
            sun = _tilt(u, inc[i], az[i])
            view_dir = _tilt(u, emi[i], cam_az[i])
            if c.look_at == "center":
                if c.range_m is not None:  # checked above: outside the bounding sphere
                    rng_m = c.range_m[0] + ranges_u[i] * (c.range_m[1] - c.range_m[0])
                else:
                    if c.gsd_m is not None:
                        rng_m = c.gsd_m / ifov + float(np.linalg.norm(target))
                    else:
                        rng_m = 2.0 * rmax / (c.fill_fraction * min(w, h) * ifov)
                    rng_m = max(rng_m, 1.2 * rmax)
                pos = rng_m * view_dir
                aim = np.zeros(3)
            else:
                if c.range_m is not None:
                    rng_m = c.range_m[0] + ranges_u[i] * (c.range_m[1] - c.range_m[0])
                elif c.gsd_m is not None:
                    rng_m = c.gsd_m / ifov
                else:
                    rng_m = 2.0 * rmax / (c.fill_fraction * min(w, h) * ifov)
                pos = target + rng_m * view_dir
                aim = target
            up = np.array([0.0, 0.0, 1.0])
        cam = Camera.look_at(
            pos, aim, up=up, focal_length=c.focal_length, pixel_pitch=c.pixel_pitch, width=w, height=h
        )
        t = i * float(c.interval_s)
        views.append(
            View(
                name=f"Camera_{i:04d}",
                time_s=t,
                camera=cam,
                sun_direction=sun / np.linalg.norm(sun),
                sensor=c.sensor,
                photometric_model=c.photometric_model,
                exposure_s=c.exposure_s,
                time_code=t,
                sun_distance_au=c.sun_distance_au,
                camera_name="Camera",
            )
        )
    _check_cameras_outside(body, views, c, terrain_kind)
    return views, spin


def mapping_criteria(campaign: Campaign, body: TriangleMesh) -> dict:
    """The :func:`spcwarp.scene.coverage.campaign_coverage` keywords a mapping campaign is designed for.

    Parameters
    ----------
    campaign : Campaign
    body : TriangleMesh (metres; its bounding radius sets the default map scale)

    Returns
    -------
    dict: ``max_incidence_deg``, ``max_emission_deg`` (the upper ends of the campaign's ranges),
    ``gsd_m`` (``campaign.gsd_m``, default ``2 r_max / (fill_fraction min(w, h))``), ``resolution_factor``,
    ``map_half_size``, ``required`` (``campaign.coverage``)

    Examples
    --------
    >>> from spcwarp.scene.generate import Campaign, mapping_criteria, rubble_pile
    >>> body = rubble_pile(seed=0, subdivisions=2, length=100.0)
    >>> c = Campaign(design="mapping", coverage=4, gsd_m=0.5, emission_deg=(0, 45))
    >>> sorted(mapping_criteria(c, body).items())  # doctest: +NORMALIZE_WHITESPACE
    [('gsd_m', 0.5), ('map_half_size', 0), ('max_emission_deg', 45.0), ('max_incidence_deg', 70.0),
     ('required', 4), ('resolution_factor', 3.0)]
    """
    c = campaign
    for opt, (_, hi) in (("--incidence", c.incidence_deg), ("--emission", c.emission_deg)):
        if not hi > 0:
            raise SpcwarpError(f"{opt}: the mapping campaign needs a maximum above 0 degrees, got {hi:g}")
    if c.gsd_m is not None:
        gsd = float(c.gsd_m)
    else:
        rmax = float(np.linalg.norm(body.vertices, axis=1).max())
        gsd = 2.0 * rmax / (c.fill_fraction * min(c.image_size))
    return {
        "max_incidence_deg": float(c.incidence_deg[1]),
        "max_emission_deg": float(c.emission_deg[1]),
        "gsd_m": gsd,
        "resolution_factor": float(c.resolution_factor),
        "map_half_size": int(c.map_half_size),
        "required": int(c.coverage),
    }


_CANDIDATES = 8
"""Candidate views the mapping design tries per target (times one plus its failed tries, at most 8 times)."""

_TARGET_TRIES = 8
"""A target that none of its candidates counts for this many times in a row is given up (the report tells)."""

_FAILED_STEPS = 256
"""The mapping design stops after this many steps in a row that add no view (the report tells)."""


def _design_mapping(body: TriangleMesh, c: Campaign, *, seed: int) -> list[View]:
    """Greedy mapping design (see :class:`Campaign`): body-frame views, in time order.

    Each step takes a least-covered sample point as the target (a random one among the ties), draws
    candidate views of it (:data:`_CANDIDATES`, more after failed tries; incidence and emission
    uniform in the campaign's ranges, a random camera azimuth, the Sun azimuth the target has been
    seen under least, jittered; every azimuth after a failed try), keeps those that count for the
    target itself and adds the one that lowers the total shortfall ``sum(max(0, N - count))`` most.
    Runs on the CPU so a seed gives the same views on every machine.
    """
    from spcwarp.scene.coverage import CoverageEvaluator

    crit = mapping_criteria(c, body)
    need = crit.pop("required")
    w, h = c.image_size
    ev = CoverageEvaluator(body, margin_px=1.0, device="cpu", **crit)
    ifov = c.pixel_pitch / c.focal_length
    rng_m = crit["gsd_m"] / ifov
    azimuths = np.radians(np.asarray(c.sun_azimuths_deg, dtype=np.float64))
    n_az = len(azimuths)
    inc_lo, inc_hi = np.radians(c.incidence_deg)
    emi_lo, emi_hi = np.radians(c.emission_deg)
    jitter = math.radians(c.azimuth_jitter_deg)
    rng = _rng(seed, _MAPPING)
    counts = np.zeros(ev.n_points, dtype=np.int64)
    seen_az = np.zeros((ev.n_points, n_az), dtype=np.int64)
    tries = np.zeros(ev.n_points, dtype=np.int64)
    views: list[View] = []
    failed = 0
    while len(views) < c.max_images and failed < _FAILED_STEPS:
        short = np.maximum(need - counts, 0)
        open_ = (short > 0) & (tries < _TARGET_TRIES)
        if not open_.any():
            break
        least = np.flatnonzero(open_ & (counts == counts[open_].min()))
        ti = int(least[rng.integers(len(least))])
        t, n, east, north = ev.points[ti], ev.normals[ti], ev.u1[ti], ev.u2[ti]
        order = (np.arange(n_az) + len(views)) % n_az
        ranked = order[np.argsort(seen_az[ti, order], kind="stable")]  # least-seen azimuth first
        k = _CANDIDATES * min(1 + int(tries[ti]), 8)
        # the least-seen azimuth; after failed tries (it may always be in shadow) the others too
        cls = np.full(k, ranked[0]) if tries[ti] == 0 else ranked[np.arange(k) % n_az]
        az = azimuths[cls] + rng.uniform(-1.0, 1.0, k) * jitter
        inc = rng.uniform(inc_lo, inc_hi, k)
        emi = rng.uniform(emi_lo, emi_hi, k)
        cam_az = rng.uniform(0.0, 2.0 * math.pi, k)
        suns = np.cos(inc)[:, None] * n + np.sin(inc)[:, None] * (
            np.cos(az)[:, None] * east + np.sin(az)[:, None] * north
        )
        dirs = np.cos(emi)[:, None] * n + np.sin(emi)[:, None] * (
            np.cos(cam_az)[:, None] * east + np.sin(cam_az)[:, None] * north
        )
        cams = [
            Camera.look_at(
                t + rng_m * d,
                t,
                up=north,
                focal_length=c.focal_length,
                pixel_pitch=c.pixel_pitch,
                width=w,
                height=h,
            )
            for d in dirs
        ]
        ok = ev.passes(cams, suns)
        gain = ok.astype(np.int64) @ short
        gain[~ok[:, ti]] = -1
        best = int(np.argmax(gain))
        if gain[best] < 0:
            tries[ti] += 1
            failed += 1
            continue
        tries[ti] = failed = 0
        counts += ok[best]
        seen_az[ok[best], cls[best]] += 1
        k = len(views)
        tk = k * float(c.interval_s)
        views.append(
            View(
                name=f"Camera_{k:04d}",
                time_s=tk,
                camera=cams[best],
                sun_direction=suns[best] / np.linalg.norm(suns[best]),
                sensor=c.sensor,
                photometric_model=c.photometric_model,
                exposure_s=c.exposure_s,
                time_code=tk,
                sun_distance_au=c.sun_distance_au,
                camera_name="Camera",
            )
        )
    if not views:
        raise SpcwarpError(
            "--campaign: the mapping design found no view that sees its targets; check --gsd, "
            "--image-size, --incidence and --emission"
        )
    return views


def _check_cameras_outside(body: TriangleMesh, views: list[View], c: Campaign, terrain_kind: bool) -> None:
    """Raise :class:`~spcwarp.core.errors.SpcwarpError` naming the option that set the range when a camera
    is inside the closed body or below the terrain surface (it would see nothing, or the inside)."""
    pos = np.array([v.camera.position for v in views], dtype=np.float64)
    v = body.vertices
    if terrain_kind:  # at or below the highest corner of the grid cell the camera is over
        n = int(round(math.sqrt(len(v))))
        if n * n != len(v) or n < 2:
            inside = pos[:, 2] <= v[:, 2].max()
        else:
            xs, ys, z = v[:n, 0], v[::n, 1], v[:, 2].reshape(n, n)
            over = (pos[:, 0] >= xs[0]) & (pos[:, 0] <= xs[-1]) & (pos[:, 1] >= ys[0]) & (pos[:, 1] <= ys[-1])
            ix = np.clip(np.searchsorted(xs, pos[:, 0]), 1, n - 1)
            iy = np.clip(np.searchsorted(ys, pos[:, 1]), 1, n - 1)
            top = np.maximum.reduce([z[iy - 1, ix - 1], z[iy - 1, ix], z[iy, ix - 1], z[iy, ix]])
            inside = over & (pos[:, 2] <= top)
    else:  # only cameras within the bounding sphere can be inside; ray-test those
        rmax = float(np.linalg.norm(v, axis=1).max())
        near = np.linalg.norm(pos, axis=1) <= rmax
        inside = np.zeros(len(pos), dtype=bool)
        if near.any():
            inside[near] = body.to_trimesh().contains(pos[near])
    if inside.any():
        k = int(np.argmax(inside))
        opt = "--range" if c.range_m is not None else "--gsd" if c.gsd_m is not None else "--fill"
        where = "below the terrain surface" if terrain_kind else "inside the body"
        raise SpcwarpError(
            f"{opt}: the camera of image {k} ({views[k].name}) would be {where}; "
            f"choose a larger camera distance"
        )


# ---------------------------------------------------------------------------------------------------
# Scenes
# ---------------------------------------------------------------------------------------------------
def make_body(
    kind: str, *, seed: int = 0, size: float | None = None, resolution=None, **kwargs
) -> TriangleMesh:
    """The body of a scene kind.

    Parameters
    ----------
    kind : ``"rubble-pile"``, ``"elongated"`` or ``"terrain"``
    size : metres: body length (closed bodies) or patch side (terrain); None = the generator default
    resolution : icosphere subdivisions (int, closed bodies) or vertex spacing in metres (terrain)
    kwargs : passed to the generator (:func:`rubble_pile`, :func:`elongated`, :func:`terrain`)

    Examples
    --------
    >>> from spcwarp.scene.generate import make_body
    >>> make_body("terrain", seed=0, size=20, resolution=1.0)
    TriangleMesh(800 triangles, 441 vertices)
    >>> make_body("elongated", seed=0, size=1000.0, resolution=2, n_craters=10).n_vertices
    162
    >>> make_body("comet")
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: unknown scene kind 'comet'; use one of rubble-pile, elongated, terrain
    """
    kind = kind.strip().lower().replace("_", "-")
    if kind in KINDS:
        check_body_options(kind, size, resolution)
    if kind == "terrain":
        if size is not None:
            kwargs["size"] = float(size)
        if resolution is not None:
            kwargs["spacing"] = float(resolution)
        return terrain(seed=seed, **kwargs)
    if kind in ("rubble-pile", "elongated"):
        if size is not None:
            kwargs["length"] = float(size)
        if resolution is not None:
            if int(resolution) != float(resolution):
                raise SpcwarpError(
                    f"{kind}: resolution is an icosphere subdivision level (integer), got {resolution}"
                )
            kwargs["subdivisions"] = int(resolution)
        gen = rubble_pile if kind == "rubble-pile" else elongated
        return gen(seed=seed, **kwargs)
    raise SpcwarpError(f"unknown scene kind {kind!r}; use one of {', '.join(KINDS)}")


def make_scene(
    kind: str,
    *,
    seed: int = 0,
    campaign: Campaign | None = None,
    size: float | None = None,
    resolution=None,
    **body_kwargs,
) -> Scene:
    """A complete synthetic scene: body + campaign views (+ spin for closed bodies).

    Parameters
    ----------
    kind : ``"rubble-pile"``, ``"elongated"`` or ``"terrain"``
    seed : int, seeds the body and the campaign
    campaign : Campaign, default ``Campaign()``
    size, resolution, body_kwargs : see :func:`make_body`

    Returns
    -------
    Scene (write it with :func:`spcwarp.io.usd.write_scene`); a mapping campaign adds
    ``metadata["coverage"]``, the :meth:`spcwarp.scene.coverage.CoverageReport.to_dict` of its views
    (counted afresh on the CPU with :func:`mapping_criteria`)

    Examples
    --------
    >>> from spcwarp.scene.generate import Campaign, make_scene
    >>> scene = make_scene("terrain", seed=0, size=20, resolution=1.0,
    ...                    campaign=Campaign(n_images=3, image_size=(32, 32), gsd_m=1.0))
    >>> scene.body, len(scene.views), scene.spin is None, scene.metadata["kind"]
    (TriangleMesh(800 triangles, 441 vertices), 3, True, 'terrain')
    >>> body = make_scene("rubble-pile", seed=1, resolution=2,
    ...                   campaign=Campaign(n_images=2, image_size=(16, 16)))
    >>> body.body.n_vertices, len(body.views), body.spin is not None  # a closed body spins
    (162, 2, True)
    """
    kind = kind.strip().lower().replace("_", "-")
    seed = check_seed(seed)
    campaign = campaign or Campaign()
    body = make_body(kind, seed=seed, size=size, resolution=resolution, **body_kwargs)
    views, spin = design_views(body, campaign, kind=kind, seed=seed)
    coverage = None
    if campaign.design == "mapping":
        from spcwarp.scene.coverage import campaign_coverage

        coverage = campaign_coverage(body, views, device="cpu", **mapping_criteria(campaign, body))
    meta = {
        "kind": kind,
        "seed": int(seed),
        "generator": "spcwarp.scene.generate",
        "size": size,
        "resolution": resolution,
        "body_options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in body_kwargs.items()},
        "campaign": campaign.to_dict(),
        "n_vertices": body.n_vertices,
        "n_triangles": body.n_triangles,
    }
    if coverage is not None:
        meta["coverage"] = coverage.to_dict()
    return Scene(body=body, views=views, metadata=meta, spin=spin, meters_per_unit=1.0, up_axis="Z")
