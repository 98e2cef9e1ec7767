"""Landmark registration (docs/method.md section 6): where each L-map's centre lies in each image.

This is the measurement of the geometry solve (Gaskell et al. 2008, Eq. 6-7): for every
(L-map, image) pair, the observed image location ``Y`` of the landmark ``X = V + h(0) u3`` (the map's
centre surface point), its 2 x 2 uncertainty, and flags. All pairs of maps of one size run in one set
of Warp launches on the device; the host reads back only per-pair scalars.

Per pair
--------
1. **Extract** the image onto an *enlarged* map grid, half-size ``Q + R`` (``R`` =
   :attr:`RegistrationSettings.search_radius`), with the image's *current* camera (possibly wrong):
   the extraction of the L-map code (:func:`spcwarp.lmap.extract.extract_into`: footprint taps,
   visibility and shadow rays against the enlarged height field and the global shape). Heights (and
   albedo) outside the map are the map's edge values extended outwards (``numpy.pad(mode="edge")``).
2. **Predict** the map's appearance in the image: :func:`spcwarp.lmap.slopes.predict_brightness`
   with unit gain and zero background, i.e. the template ``T = a R(cos i, cos e, alpha)`` from the map's
   albedo and slopes (``lmap.slopes``, else finite differences of its heights) under the image's Sun,
   view vectors (taken from the extraction at the map pixels) and photometric model.
3. **Correlate** in map space: for every integer shift ``d = (a, b)``, ``|a|, |b| <= R`` (map pixels
   along u1 and u2), the normalised cross-correlation

       rho(d) = sum (T - mean T)(E - mean E) / sqrt(sum (T - mean T)^2 sum (E - mean E)^2)

   of the template ``T(p)`` and the extracted image ``E(p + d)`` over the map pixels ``p`` that are
   valid in the map, seen, not hidden and lit by the Sun (not unlit; cast shadows enter predicted
   dark by default, see :attr:`RegistrationSettings.shadows_dark`), and whose image sample at
   ``p + d`` was taken (in frame, not saturated). Means are over those pixels; sums are float64. A
   shift with fewer pixels than the pair's minimum gets ``rho = -1``; a constant template or image
   gives ``rho = 0`` (never NaN).
   ``rho`` is invariant to a gain and background; both are still fitted (least squares
   ``E = gain T + background`` at the integer peak) and reported.
4. **Sub-pixel peak**: a quadric ``f = c0 + c1 x + c2 y + c3 x^2 + c4 x y + c5 y^2`` fitted by least
   squares to the 3 x 3 correlations around the integer maximum; its vertex ``-H^-1 (c1, c2)``,
   ``H = [[2 c3, c4], [c4, 2 c5]]``, is the sub-pixel shift ``d`` (:func:`refine_peak`).
5. **First location**: the image content of the map centre was found at the enlarged-grid point
   ``G(d)`` at the sub-pixel shift; ``Y1 = camera.project(G(d))`` with the current camera (float64).
   ``G(d) = X + s (a u1 + b u2) + dh u3``; with ``landmark_surface="plane"`` (default) ``dh`` follows the
   least-squares plane of the map's heights (``dh = s (t1 a + t2 b)``, mean slopes ``t``), with
   ``"grid"`` the enlarged grid's heights bilinearly (``dh = h(d) - h(0)``): the correlation measures
   the mean shift of the map's pixels, and the relief at the centre would add its own parallax.
6. **Refinement** (``refine_iterations`` passes, default 3). The first pass is biased: a quadric on a
   sharp correlation peak pulls the vertex towards the integer shifts, and a uniform shift on the map
   is not a uniform shift in the image where the map has relief. Each refinement pass resamples the
   image onto the map pixels at an image-plane offset ``D`` (the same footprint taps as the
   extraction: map pixel ``p`` at ``project(P(p)) + D``), starting from ``D = Y1 - project(X)``. With
   ``refinement="gauss-newton"`` (default) a pass is a Gauss-Newton (Lucas-Kanade) step of the
   least-squares fit ``E(project(P(p)) + D) = gain T(p) + background``: linearised with the image
   gradient ``G`` at the samples (central differences of the bilinear image over +-1/2 pixel), the
   fit is linear in ``(dD, gain, background)`` and its 4 x 4 normal equations (float64 sums) give
   the step ``dD`` (clamped to one map pixel). With :attr:`RegistrationSettings.gradient`
   ``"symmetric"`` (default) ``G`` is the mean of the image's gradient and the template's
   (``gain dT/dD`` through each map pixel's local Jacobian, the gain of the previous pass): the
   image's gradient alone correlates with the image's own unmodelled texture, which moves oblique
   registrations of curved maps along the projection of u3. With ``"image"`` the fixed point is the
   maximum of the correlation over continuous image offsets; either has no pull towards the pixel
   grid. With ``"stencil"`` a pass
   correlates the 3 x 3 stencil ``D + J (u, v)``, ``u, v = -1, 0, 1`` (``J``: image pixels per map
   pixel, below), fits the quadric about its centre and moves ``D`` by ``J`` times its vertex; its
   fixed point is where the correlations one map pixel either side are equal, which differs from the
   maximum wherever the peak is skewed (sharp-edged facets, shadow edges): on a rendered descent over
   a faceted body, with the true maps and cameras, 0.43 pixels RMS per pair against 0.31 with
   Gauss-Newton. A pointing error of the camera is a uniform image shift, so the converged ``D`` is
   it: ``Y = project(X) + D``. The correlation, pixel count, gain, background and Hessian reported
   are those of the 3 x 3 stencil about the refined location (quadric about its centre, as
   ``"stencil"`` does); a last step above 0.25 map pixels flags :data:`FLAG_BAD_PEAK` (not
   converged). ``shift_map_px`` is ``d`` plus the refinement steps. ``refine_iterations=0`` keeps
   ``Y = Y1``.

``predicted_pixel = camera.project(X)``; with a correct camera ``Y = predicted_pixel``.

Uncertainty
-----------
Near its peak the correlation is ``rho(d) ~ rho0 + (d - d0)^T H (d - d0) / 2`` (``H`` in 1 / map
pixel^2, from the quadric of the last pass). For an image that is the template plus white noise,
``rho0^2`` is the signal fraction of the variance and the peak curvature is ``rho0`` times that of the
noise-free autocorrelation, so the Cramer-Rao covariance of the shift is, in map pixels^2,

    C_map = (1 - rho0^2) / (N_eff rho0) (-H)^-1,

with ``N_eff = kappa n_valid min(1, A)`` independent samples: ``n_valid`` correlated pixels, ``A`` the
image pixels per map pixel at the centre (image pixels coarser than the map pixels, ``A < 1``, repeat
the same information over ``1 / A`` map pixels), and ``kappa = 4/9`` where each map pixel is a single
bilinear tap (1 with footprint averaging): bilinear interpolation at a uniformly distributed position
keeps on average ``(2/3)^2`` of the pixel noise variance, so the correlation of interpolated samples
sees less noise than the image carries while neighbouring samples share pixels
(:data:`BILINEAR_NOISE_FACTOR`). It is mapped to image pixels with the Jacobian ``J = dY / dd``
(2 x 2, image pixels per map pixel: the projection's point Jacobian at ``X`` times ``s (u1 + t1 u3)``
and ``s (u2 + t2 u3)``, ``t`` the mean slopes) and floored:

    covariance = J C_map J^T + sigma_floor^2 I,      information = covariance^-1   (1 / pixel^2).

On rendered terrain with white noise of 0.15-1 times the image's contrast added, the predicted
variance was 1.0-1.7 times the scatter of the measured locations, about 1.3 on average (without
``kappa``, half of it): the map's own model error lowers ``rho0`` without scattering the measurements,
so the prediction errs on the safe side. Where it cannot be formed (no peak, ``rho0 <= 0``) the
covariance is ``inf`` on its diagonal; the information is 0 for every pair that is not accepted.

Limb and terminator (closed bodies)
-----------------------------------
A map on the lit limb (emission at the centre at least ``limb_emission_deg``, or at least
``limb_sky_rays`` of the camera rays through its outline, grown and lifted along u3 by
``limb_margin_px`` map pixels, miss the global shape: the body's limb crosses the map's footprint in
the image) is flagged :data:`FLAG_LIMB`. Its location along the limb is
not constrained; its information keeps only the component along ``n``, the image-plane direction of
the projected u3 (normal to the limb): ``information = n n^T / (n^T covariance n)`` (rank 1).
A map whose valid pixels have a local incidence above ``terminator_incidence_deg`` over at least
``terminator_fraction`` of the map is flagged :data:`FLAG_TERMINATOR` (informational: long, poorly
modelled shadows; its correlation still decides).

Flags
-----
Bits of :attr:`Registration.flags` (:data:`FLAG_NAMES`); a pair is accepted when none of
:data:`REJECT_FLAGS` is set (:data:`FLAG_LIMB` and :data:`FLAG_TERMINATOR` only inform):

======  ================  =============================================================================
bit     name              meaning
======  ================  =============================================================================
1       not visible       the landmark is behind the camera or faces away from it (``cos e <= 0``)
2       off image         the predicted or the measured location is outside the image
4       few valid         fewer correlated pixels at the peak than ``min_valid_fraction`` of the map's
                          valid pixels (or than ``min_valid_pixels``)
8       low correlation   peak correlation below ``min_correlation``
16      edge peak         the integer maximum is on the edge of the search window
32      bad peak          the 3 x 3 quadric is not a maximum, its vertex is more than 1 pixel away, or
                          the refinement did not converge
64      limb              on the lit limb: rank-1 information normal to the limb
128     terminator        on the terminator (informational)
======  ================  =============================================================================

Precision: extraction and prediction float32 on map-local positions (as in the L-map code);
correlation sums, the NCC and the quadric float64 on the device; landmark points, projections,
Jacobians and covariances float64 on the host.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.lmaptype import LMap
from spcwarp.core.runtime import init, resolve_device
from spcwarp.core.validate import bounded, check_bounds
from spcwarp.kernels.geometry import register as kreg
from spcwarp.lmap.extract import (
    ExtractionPlan,
    ExtractionSettings,
    ImageStack,
    SampleStack,
    SelectionSettings,
    extract_into,
    map_views,
    select_table,
)
from spcwarp.lmap.grid import MapSurfaceBatch, shape_bvh
from spcwarp.lmap.slopes import predict_brightness

FLAG_NOT_VISIBLE = 1
"""The landmark is behind the camera or faces away from it (cos e <= 0 against u3)."""
FLAG_OFF_IMAGE = 2
"""The predicted or the measured landmark location falls outside the image."""
FLAG_FEW_VALID = 4
"""Too few map pixels valid, lit in the prediction and sampled at the correlation peak."""
FLAG_LOW_CORRELATION = 8
"""Peak correlation below ``RegistrationSettings.min_correlation``."""
FLAG_EDGE_PEAK = 16
"""The integer correlation maximum lies on the edge of the search window."""
FLAG_BAD_PEAK = 32
"""The 3 x 3 quadric is not a maximum, its vertex lies more than one pixel from the integer peak, or the
refinement did not converge (last step above 0.25 map pixels)."""
FLAG_LIMB = 64
"""The map is on the lit limb: its information is rank 1, normal to the limb (informational)."""
FLAG_TERMINATOR = 128
"""The map is on the terminator: high local incidence over much of it (informational)."""

FLAG_NAMES = {
    FLAG_NOT_VISIBLE: "not visible",
    FLAG_OFF_IMAGE: "off image",
    FLAG_FEW_VALID: "few valid",
    FLAG_LOW_CORRELATION: "low correlation",
    FLAG_EDGE_PEAK: "edge peak",
    FLAG_BAD_PEAK: "bad peak",
    FLAG_LIMB: "limb",
    FLAG_TERMINATOR: "terminator",
}

REJECT_FLAGS = (
    FLAG_NOT_VISIBLE | FLAG_OFF_IMAGE | FLAG_FEW_VALID | FLAG_LOW_CORRELATION | FLAG_EDGE_PEAK | FLAG_BAD_PEAK
)
"""A pair with any of these bits set is not accepted (zero information)."""

BILINEAR_NOISE_FACTOR = 4.0 / 9.0
"""kappa of ``N_eff``: the mean noise variance of a bilinear tap at a uniformly distributed position
relative to the pixel noise, ``mean((1 - f)^2 + f^2) = 2/3`` per axis, squared (module docstring)."""

LANDMARK_SURFACES = ("plane", "grid")
"""Values of :attr:`RegistrationSettings.landmark_surface`."""

REFINEMENTS = ("gauss-newton", "stencil")
"""Values of :attr:`RegistrationSettings.refinement`."""

GRADIENTS = ("symmetric", "image")
"""Values of :attr:`RegistrationSettings.gradient`."""


@dataclass(frozen=True)
class RegistrationSettings:
    """How landmarks are registered in images (docs/method.md section 6).

    Numeric fields carry their valid ranges (:func:`spcwarp.core.validate.bounded`, checked on creation).

    Attributes
    ----------
    search_radius : int, map pixels, 1 .. 64; default 6
        R: integer shifts ``|a|, |b| <= R`` are correlated; the image is extracted over a grid of
        half-size Q + R. It must exceed the expected error of the camera (in map pixels) by at least 2.
    min_correlation : float, -1 .. 1; default 0.3
        Smallest accepted peak normalised cross-correlation.
    min_valid_fraction : float, (0, 1]; default 0.5
        Shifts (and so the peak) need at least this fraction of the map's valid pixels correlated.
    min_valid_pixels : int, 3 .. 1e9; default 16
        ... and at least this many.
    limb_emission_deg : float, degrees, (0, 90]; default 75
        Emission at the landmark (angle between u3 and the direction to the camera) from which the map
        counts as on the limb.
    limb_sky_rays : int, 1 .. 1e9; default 2
        Camera rays through the map's outline (grown and lifted by ``limb_margin_px``) that miss the
        global shape, from which the map counts as on the limb. Needs a global shape.
    limb_margin_px : float, map pixels, (0, 1000]; default 1
        How far out the limb test looks: its outline is the map's grid grown by ``ceil(margin)``
        pixels (at most the search radius) and lifted ``margin`` pixels along u3, so a map counts as on
        the limb when the body's silhouette passes within about that distance of its footprint in the
        image. Only there does the limb edge dominate the correlation; a map whose search window
        merely reaches the limb (``limb_margin_px`` = search radius, the test before this setting)
        keeps its full information. Measured on a 42 m rubble pile with 25 m maps (truth-cast maps,
        true cameras, about 4000 pairs): the search-window test flagged 69 % of the accepted pairs,
        48 % of those at emission below 30 degrees, and their errors along the limb (0.135 px RMS
        below 30 degrees, 0.26 px over all) were no larger than across it (0.125, 0.25 px): the
        rank-1 information threw good measurements away.
    terminator_incidence_deg : float, degrees, (0, 90]; default 80
        Local incidence (on the map's slopes) above which a pixel counts towards the terminator test.
    terminator_fraction : float, (0, 1]; default 0.5
        Fraction of the map's valid pixels above ``terminator_incidence_deg`` that flags the terminator.
    sigma_floor_px : float, image pixels, (0, 100]; default 0.1
        Added in quadrature to each axis of the covariance (model errors, interpolation).
    shadows_dark : bool; default True
        True: template pixels in cast shadow enter with predicted brightness 0 (shadows as features).
        False: they are left out of the correlation. Leaving them out biases the location away from
        the shadows, along the Sun's azimuth and so alike for every map of an image: the lit pixels
        next to a shadow (the mask is decided at each pixel's centre) are predicted bright while
        their footprint in the image is partly dark, and the correlation moves them off the shadow.
        With true cameras on rendered terrain (tests/test_register_accuracy.py), the per-image mean
        offset was 0.18-0.23 pixels left out and 0.03-0.08 pixels entered dark.
    landmark_surface : ``"plane"`` or ``"grid"``; default ``"plane"``
        Surface of the enlarged-grid point ``G(d)`` at the first pass's sub-pixel shift (see the module
        docstring).
    refine_iterations : int, 0 .. 20; default 3
        Image-plane refinement passes after the first (module docstring); 0: the first pass's
        location.
    refinement : ``"gauss-newton"`` or ``"stencil"``; default ``"gauss-newton"``
        How a refinement pass steps the image-plane offset: a Gauss-Newton step of the least-squares
        fit of the resampled image to ``gain T + background`` (converges to the correlation's
        maximum), or the vertex of a quadric on a 3 x 3 stencil one map pixel apart (converges where
        the correlations either side are equal; the earlier estimator).
    gradient : ``"symmetric"`` or ``"image"``; default ``"symmetric"``
        The gradient that linearises a Gauss-Newton pass. ``"image"``: the image's, ``dE/dD``; its
        fixed point is the correlation's maximum, where the image's own unmodelled texture (facets
        and relief finer than the map) correlates with its gradient wherever that texture's power
        varies across the map, as foreshortening makes it vary on a curved map seen obliquely: the
        location moves along the projection of u3, as though the landmark lay lower. ``"symmetric"``
        (efficient second-order minimisation, Benhimane and Malis 2004): the mean of the image's
        gradient and the template's, ``gain dT/dD`` through the local Jacobian of each map pixel.
        With the true maps and cameras of a rendered rubble pile (1 m maps, 1 m images, emission
        up to 60 deg) the mean error along the projection of u3 went from -0.041 to -0.002 pixels
        (-0.09 to -0.03 at emission 40-60 deg) and along the Sun from -0.078 to -0.052
        (docs/method.md section 6).
    max_batch_samples : int, 1e3 .. 2**31; default 2**26
        Maps of one size are processed in batches of at most about this many (map, image, enlarged
        pixel) samples (about 25 bytes each on the device).
    extraction : ExtractionSettings or None
        How the image is sampled onto the enlarged grid (default ``ExtractionSettings()``).
    """

    search_radius: int = bounded(6, lo=1, hi=64, integer=True, doc="search radius", unit="map pixels")
    min_correlation: float = bounded(0.3, lo=-1.0, hi=1.0, doc="smallest accepted peak correlation")
    min_valid_fraction: float = bounded(
        0.5, lo=0.0, hi=1.0, lo_open=True, doc="fraction of the map's valid pixels correlated"
    )
    min_valid_pixels: int = bounded(16, lo=3, hi=1e9, integer=True, doc="fewest correlated pixels")
    limb_emission_deg: float = bounded(
        75.0, lo=0.0, hi=90.0, lo_open=True, doc="emission from which a map is on the limb", unit="deg"
    )
    limb_sky_rays: int = bounded(2, lo=1, hi=1e9, integer=True, doc="outline rays missing the body")
    limb_margin_px: float = bounded(
        1.0, lo=0.0, lo_open=True, hi=1e3, doc="lift of the limb test's outline", unit="map pixels"
    )
    terminator_incidence_deg: float = bounded(
        80.0, lo=0.0, hi=90.0, lo_open=True, doc="local incidence of terminator pixels", unit="deg"
    )
    terminator_fraction: float = bounded(
        0.5, lo=0.0, hi=1.0, lo_open=True, doc="fraction of terminator pixels that flags a map"
    )
    sigma_floor_px: float = bounded(
        0.1, lo=0.0, hi=100.0, lo_open=True, doc="covariance floor", unit="image pixels"
    )
    shadows_dark: bool = True
    landmark_surface: str = "plane"
    refine_iterations: int = bounded(3, lo=0, hi=20, integer=True, doc="image-plane refinement passes")
    refinement: str = "gauss-newton"
    gradient: str = "symmetric"
    max_batch_samples: int = bounded(2**26, lo=1e3, hi=2**31, integer=True, doc="samples per batch")
    extraction: ExtractionSettings | None = None

    def __post_init__(self) -> None:
        check_bounds(self)
        if self.landmark_surface not in LANDMARK_SURFACES:
            raise SpcwarpError(
                f"landmark_surface must be one of {', '.join(LANDMARK_SURFACES)}, got {self.landmark_surface!r}"
            )
        if self.refinement not in REFINEMENTS:
            raise SpcwarpError(f"refinement must be one of {', '.join(REFINEMENTS)}, got {self.refinement!r}")
        if self.gradient not in GRADIENTS:
            raise SpcwarpError(f"gradient must be one of {', '.join(GRADIENTS)}, got {self.gradient!r}")
        if self.extraction is not None and not isinstance(self.extraction, ExtractionSettings):
            raise SpcwarpError("extraction must be an ExtractionSettings or None")


@dataclass
class Registration:
    """Landmark locations measured in images, one row per (map, image) pair (host numpy).

    Attributes
    ----------
    pairs : (n, 2) int64, (map index, image index)
    point : (n, 3) float64, metres, body frame: the landmark X = V + h(0) u3 of the pair's map
    pixel : (n, 2) float64, pixels: measured (sample, line) of X; where it could not be measured, the
        predicted pixel, or (0, 0) where that is undefined (behind the camera)
    predicted_pixel : (n, 2) float64, pixels: X projected with the current camera ((0, 0) behind it)
    shift_map_px : (n, 2) float64, map pixels: the sub-pixel correlation shift along (u1, u2) (the first
        pass's plus the refinement steps)
    correlation : (n,) float64, normalised cross-correlation at the measured location (the last pass's
        peak or stencil centre; -1 where no shift had enough pixels)
    information : (n, 2, 2) float64, 1 / pixel^2: inverse covariance (rank 1 on the limb; 0 where not
        accepted)
    covariance : (n, 2, 2) float64, pixel^2 (``inf`` on the diagonal where it could not be formed)
    flags : (n,) int64, ``FLAG_*`` bits
    accepted : (n,) bool, no bit of :data:`REJECT_FLAGS` set
    gain : (n,) float64, DN per unit albedo x reflectance (fit E = gain T + background at the measured
        location)
    background : (n,) float64, DN
    n_valid : (n,) int64, pixels correlated at the measured location
    emission_deg, incidence_deg : (n,) float64, at X against u3 (current camera, image Sun)
    """

    pairs: np.ndarray
    point: np.ndarray
    pixel: np.ndarray
    predicted_pixel: np.ndarray
    shift_map_px: np.ndarray
    correlation: np.ndarray
    information: np.ndarray
    covariance: np.ndarray
    flags: np.ndarray
    accepted: np.ndarray
    gain: np.ndarray
    background: np.ndarray
    n_valid: np.ndarray
    emission_deg: np.ndarray
    incidence_deg: np.ndarray
    settings: RegistrationSettings = field(default_factory=RegistrationSettings, repr=False)

    def __len__(self) -> int:
        return int(self.pairs.shape[0])

    @classmethod
    def concatenate(cls, pairs: Sequence[np.ndarray], parts: Sequence[Registration]) -> Registration:
        """One Registration from several, each with its ``pairs`` replaced by the given (n_i, 2) arrays.

        Used when groups of pairs were registered against different map sets (folds) whose map
        indices are local to each group.
        """
        names = [f.name for f in fields(cls) if f.name not in ("pairs", "settings")]
        values = {n: np.concatenate([getattr(p, n) for p in parts]) for n in names}
        return cls(
            pairs=np.concatenate([np.asarray(p, dtype=np.int64).reshape(-1, 2) for p in pairs]),
            settings=parts[0].settings,
            **values,
        )

    @property
    def residual(self) -> np.ndarray:
        """(n, 2) float64, pixels: measured minus predicted location, ``Y - X`` of Eq. 6-7."""
        return self.pixel - self.predicted_pixel

    def flag_counts(self) -> dict[str, int]:
        """How many pairs carry each flag bit (a pair may carry several)."""
        return {name: int(np.count_nonzero(self.flags & bit)) for bit, name in FLAG_NAMES.items()}

    def reasons(self, i: int) -> list[str]:
        """Names of the flag bits of pair ``i``."""
        f = int(self.flags[i])
        return [name for bit, name in FLAG_NAMES.items() if f & bit]


def _empty(settings: RegistrationSettings) -> Registration:
    z = np.zeros
    return Registration(
        pairs=z((0, 2), np.int64), point=z((0, 3)), pixel=z((0, 2)), predicted_pixel=z((0, 2)),
        shift_map_px=z((0, 2)), correlation=z(0), information=z((0, 2, 2)), covariance=z((0, 2, 2)),
        flags=z(0, np.int64), accepted=z(0, bool), gain=z(0), background=z(0), n_valid=z(0, np.int64),
        emission_deg=z(0), incidence_deg=z(0), settings=settings,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------------
# pairs
# ---------------------------------------------------------------------------------------------------
def pairs_for(
    lmaps: Sequence[LMap], metas: Sequence[Any], selection: SelectionSettings | None = None
) -> np.ndarray:
    """The (map, image) pairs whose image passes :func:`spcwarp.lmap.extract.select_images` for the map.

    Parameters
    ----------
    lmaps : sequence of M LMap
    metas : sequence of K ImageMeta (or ``(image, meta)`` pairs), with their current cameras
    selection : SelectionSettings, optional (default ``SelectionSettings()``)

    Returns
    -------
    (n, 2) int64, rows (map index, image index), by map then image

    References
    ----------
    Gaskell et al. (2008), Eq. 1 (the projection behind the selection) and Eq. 6-7 (the pairs
    they sum over).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.camera import Camera
    >>> from spcwarp.core.lmaptype import LMap
    >>> from spcwarp.io.images import ImageMeta
    >>> from spcwarp.geometry.register import pairs_for
    >>> lmap = LMap(center=np.zeros(3), axes=np.eye(3), scale=1.0, half_size=4)
    >>> cams = [Camera.look_at([0.0, 0.0, 1000.0], [x, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-4,
    ...                        width=64, height=64) for x in (0.0, 900.0)]
    >>> metas = [ImageMeta(name=f"i{k}", time_s=0.0, camera=c, sun_direction=[0.0, 0.6, 0.8])
    ...          for k, c in enumerate(cams)]
    >>> pairs_for([lmap], metas).tolist()  # the second camera points 42 deg away from the map
    [[0, 0]]
    """
    return select_table(list(lmaps), metas, selection or SelectionSettings()).pairs()


# ---------------------------------------------------------------------------------------------------
# correlation building blocks (public for tests and figures)
# ---------------------------------------------------------------------------------------------------
def ncc_surface(
    template: np.ndarray,
    image: np.ndarray,
    *,
    template_valid: np.ndarray | None = None,
    image_valid: np.ndarray | None = None,
    min_count: float | np.ndarray = 2,
    device: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Normalised cross-correlation of templates with larger images over every integer shift.

    The kernels :func:`register` uses (float64 sums on the device), on host arrays.

    Parameters
    ----------
    template : (n, N, N) float, the templates T (cast to float32)
    image : (n, N + 2R, N + 2R) float, the images E (cast to float32); R >= 1
    template_valid, image_valid : same shapes, bool, optional (default all valid)
    min_count : float or (n,) float; shifts with fewer valid pixels get rho = -1
    device : str, optional

    Returns
    -------
    rho : (n, 2R + 1, 2R + 1) float64, ``rho[:, b + R, a + R]`` correlates ``T[:, r, c]`` with
        ``E[:, r + b + R, c + a + R]`` over the pixels valid in both (shift ``a`` along columns / u1,
        ``b`` along rows / u2); -1 with too few pixels, 0 where either side is constant
    count : (n, 2R + 1, 2R + 1) int64, pixels used at each shift

    References
    ----------
    Gaskell et al. (2008), Eq. 6-7 (the landmark locations ``Y`` the correlation measures).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.geometry.register import ncc_surface
    >>> rng = np.random.default_rng(0)
    >>> big = rng.normal(size=(1, 13, 13))
    >>> template = 2.0 * big[:, 3:12, 1:10] + 5.0  # the image content at shift (a, b) = (-1, 1)
    >>> rho, count = ncc_surface(template, big, device="cpu")
    >>> [int(v) for v in np.unravel_index(np.argmax(rho[0]), rho[0].shape)]  # [b + R, a + R]
    [3, 1]
    >>> rho.shape, round(float(rho.max()), 6), int(count[0, 3, 1])
    ((1, 5, 5), 1.0, 81)
    """
    init()
    t = np.asarray(template, np.float32)
    e = np.asarray(image, np.float32)
    if t.ndim != 3 or e.ndim != 3 or t.shape[1] != t.shape[2] or e.shape[1] != e.shape[2]:
        raise SpcwarpError("ncc_surface: template (n, N, N) and image (n, N + 2R, N + 2R) expected")
    if t.shape[0] != e.shape[0] or (e.shape[1] - t.shape[1]) % 2 or e.shape[1] - t.shape[1] < 2:
        raise SpcwarpError(
            f"ncc_surface: image {e.shape} must be (n, N + 2R, N + 2R) with R >= 1 for template {t.shape}"
        )
    n, nn = t.shape[0], t.shape[1]
    r = (e.shape[1] - nn) // 2
    tv = np.ones(t.shape, bool) if template_valid is None else np.asarray(template_valid, bool)
    ev = np.ones(e.shape, bool) if image_valid is None else np.asarray(image_valid, bool)
    if tv.shape != t.shape or ev.shape != e.shape:
        raise SpcwarpError("ncc_surface: masks must have the shapes of the template and the image")
    dev = resolve_device(device)
    mc = np.broadcast_to(np.asarray(min_count, np.float32), (n,)).copy()
    d_t = wp.array(t.reshape(n, -1), dtype=wp.float32, device=dev)
    d_e = wp.array(e.reshape(n, -1), dtype=wp.float32, device=dev)
    d_tv = wp.array(tv.reshape(n, -1).astype(np.uint8), dtype=wp.uint8, device=dev)
    d_ev = wp.array(ev.reshape(n, -1).astype(np.uint8), dtype=wp.uint8, device=dev)
    rows = wp.array(np.arange(n, dtype=np.int32), dtype=wp.int32, device=dev)
    sums, corr = _correlate(
        d_t, d_tv, d_e, d_ev, rows, rows, nn, r, wp.array(mc, dtype=wp.float32, device=dev)
    )
    s = 2 * r + 1
    count = np.rint(sums.numpy()[:, :, 0]).astype(np.int64).reshape(n, s, s)
    return corr.numpy().reshape(n, s, s), count


def _correlate(
    t: wp.array, tv: wp.array, e: wp.array, ev: wp.array, trow: wp.array, erow: wp.array, n: int, r: int,
    min_count: wp.array,
) -> tuple[wp.array, wp.array]:  # fmt: skip
    """(sums (pairs, S*S, 6) float64, corr (pairs, S*S) float64) on the device of ``t``."""
    dev = t.device
    npairs = trow.shape[0]
    s2 = (2 * r + 1) ** 2
    sums = wp.zeros((npairs, s2, 6), dtype=wp.float64, device=dev)
    corr = wp.zeros((npairs, s2), dtype=wp.float64, device=dev)
    if npairs == 0:
        return sums, corr
    wp.launch(
        kreg.ncc_sums_kernel, dim=(npairs, s2, n), inputs=[t, tv, e, ev, trow, erow, int(n), int(r)],
        outputs=[sums], device=dev,
    )  # fmt: skip
    wp.launch(kreg.ncc_kernel, dim=(npairs, s2), inputs=[sums, min_count], outputs=[corr], device=dev)
    return sums, corr


def _peaks(corr: wp.array, sums: wp.array, r: int, *, centred: bool = False) -> dict[str, wp.array]:
    dev = corr.device
    npairs = corr.shape[0]
    out = {
        "shift": wp.zeros((npairs, 2), dtype=wp.float64, device=dev),
        "peak": wp.zeros(npairs, dtype=wp.float64, device=dev),
        "hessian": wp.zeros((npairs, 3), dtype=wp.float64, device=dev),
        "gain": wp.zeros(npairs, dtype=wp.float64, device=dev),
        "background": wp.zeros(npairs, dtype=wp.float64, device=dev),
        "count": wp.zeros(npairs, dtype=wp.float64, device=dev),
        "flags": wp.zeros(npairs, dtype=wp.int32, device=dev),
    }
    if npairs:
        wp.launch(
            kreg.peak_kernel, dim=npairs, inputs=[corr, sums, int(r), int(centred)],
            outputs=[out[k] for k in ("shift", "peak", "hessian", "gain", "background", "count", "flags")],
            device=dev,
        )  # fmt: skip
    return out


def refine_peak(
    surface: np.ndarray, *, device: str | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Integer maximum and 3 x 3 quadric sub-pixel refinement of correlation windows (the peak kernel).

    Parameters
    ----------
    surface : (n, 2R + 1, 2R + 1) float, ``surface[:, b + R, a + R]`` the value at shift (a, b)
    device : str, optional

    Returns
    -------
    shift : (n, 2) float64, (a, b) of the refined maximum (the integer maximum where refinement failed)
    peak : (n,) float64, the largest value in the window
    hessian : (n, 2, 2) float64, the fitted quadric's Hessian (zeros without a fit)
    flags : (n,) int64, :data:`FLAG_EDGE_PEAK` (maximum on the window edge) and :data:`FLAG_BAD_PEAK`
        (the quadric has no maximum, or its vertex is more than one pixel from the integer maximum)

    References
    ----------
    Gaskell et al. (2008), Eq. 6-7 (the sub-pixel landmark locations they use).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.geometry.register import refine_peak
    >>> b, a = np.mgrid[-3:4, -3:4].astype(float)
    >>> f = 0.9 - 0.05 * (a - 0.3) ** 2 - 0.02 * (a - 0.3) * (b + 0.2) - 0.04 * (b + 0.2) ** 2
    >>> shift, peak, hessian, flags = refine_peak(f[None], device="cpu")
    >>> np.round(shift, 12).tolist(), flags.tolist()
    ([[0.3, -0.2]], [0])
    """
    init()
    f = np.asarray(surface, np.float64)
    if f.ndim != 3 or f.shape[1] != f.shape[2] or f.shape[1] % 2 == 0 or f.shape[1] < 3:
        raise SpcwarpError(f"refine_peak: surface must be (n, 2R + 1, 2R + 1) with R >= 1, got {f.shape}")
    if not np.all(np.isfinite(f)):
        raise SpcwarpError("refine_peak: surface values must be finite")
    dev = resolve_device(device)
    n, s = f.shape[0], f.shape[1]
    corr = wp.array(f.reshape(n, s * s), dtype=wp.float64, device=dev)
    sums = wp.zeros((n, s * s, 6), dtype=wp.float64, device=dev)
    out = _peaks(corr, sums, (s - 1) // 2)
    hh = out["hessian"].numpy()
    hess = np.stack([hh[:, [0, 1]], hh[:, [1, 2]]], axis=1)
    return out["shift"].numpy(), out["peak"].numpy(), hess, _peak_flags(out["flags"].numpy())


def _peak_flags(pf: np.ndarray) -> np.ndarray:
    pf = np.asarray(pf, np.int64)
    return np.where(pf & 1, FLAG_EDGE_PEAK, 0) | np.where(pf & 2, FLAG_BAD_PEAK, 0)


# ---------------------------------------------------------------------------------------------------
# registration
# ---------------------------------------------------------------------------------------------------
def limb_outline(search_radius: int, margin_px: float) -> tuple[int, float]:
    """Where the limb test looks: (inset, lift) of the outline on the grid enlarged by ``search_radius``.

    The outline is the map's own grid grown by ``ceil(margin_px)`` pixels (at most ``search_radius``),
    its points lifted ``margin_px`` map pixels along u3; ``inset`` counts the enlarged grid's pixels
    outside it.

    Parameters
    ----------
    search_radius : int, map pixels (R)
    margin_px : float, map pixels, > 0

    Returns
    -------
    inset : int, pixels in from the enlarged grid's edge; lift : float, map pixels

    Examples
    --------
    >>> from spcwarp.geometry.register import limb_outline
    >>> limb_outline(6, 1.0), limb_outline(6, 6.0), limb_outline(2, 5.0)
    ((5, 1.0), (0, 6.0), (0, 5.0))
    """
    grow = min(int(math.ceil(float(margin_px) - 1e-9)), int(search_radius))
    return int(search_radius) - grow, float(margin_px)


def _enlarged(lm: LMap, r: int) -> LMap:
    """The map on a grid of half-size Q + R: heights and albedo extended from the edge, new pixels invalid."""
    return LMap(
        center=lm.center,
        axes=lm.axes,
        scale=lm.scale,
        half_size=lm.half_size + r,
        heights=np.pad(lm.heights, r, mode="edge"),
        albedo=np.pad(lm.albedo, r, mode="edge"),
        valid=np.pad(lm.valid, r, mode="constant", constant_values=False),
    )


def _map_slopes(lm: LMap) -> np.ndarray:
    """(N, N, 2) float64 (t1, t2): the stored slopes, else finite differences of the heights."""
    t = lm.slopes if lm.slopes is not None else lm.finite_difference_slopes()
    return np.moveaxis(t, 0, -1)


def _plane_slopes(lm: LMap) -> np.ndarray:
    """(2,) float64 (t1, t2) of the least-squares plane of the valid heights (zeros if under-determined)."""
    x1, x2 = lm.coordinates()
    ok = lm.valid if lm.valid.sum() >= 3 else np.ones_like(lm.valid)
    a = np.stack([np.ones(ok.sum()), x1[ok], x2[ok]], axis=1)
    coef, *_ = np.linalg.lstsq(a, lm.heights[ok], rcond=None)
    return coef[1:] if np.all(np.isfinite(coef)) else np.zeros(2)


def _bilinear(h: np.ndarray, c: float, r: float) -> float:
    """Bilinear value of an array at continuous (column c, row r), clamped to the grid."""
    n0, n1 = h.shape
    c = min(max(c, 0.0), n1 - 1.0)
    r = min(max(r, 0.0), n0 - 1.0)
    c0 = min(int(math.floor(c)), n1 - 2)
    r0 = min(int(math.floor(r)), n0 - 2)
    fc, fr = c - c0, r - r0
    return float(
        (1 - fr) * ((1 - fc) * h[r0, c0] + fc * h[r0, c0 + 1])
        + fr * ((1 - fc) * h[r0 + 1, c0] + fc * h[r0 + 1, c0 + 1])
    )


def _check_pairs(pairs: Any, m: int, k: int) -> np.ndarray:
    p = np.asarray(pairs)
    if p.size == 0:
        return np.zeros((0, 2), np.int64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise SpcwarpError(f"pairs must be an (n, 2) array of (map index, image index), got shape {p.shape}")
    if not np.issubdtype(p.dtype, np.integer):
        if not np.all(np.isfinite(p)) or np.any(p != np.round(p)):
            raise SpcwarpError("pairs must hold integer (map index, image index)")
    p = p.astype(np.int64)
    bad = (p[:, 0] < 0) | (p[:, 0] >= m) | (p[:, 1] < 0) | (p[:, 1] >= k)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise SpcwarpError(f"pair {i} = {p[i].tolist()} is out of range ({m} maps, {k} images)")
    return p


def _batches(map_ids: list[int], slots: dict[int, list[int]], pe: int, budget: int) -> list[list[int]]:
    """Maps of one size split into batches of at most about ``budget`` (map, image slot, pixel) samples."""
    out: list[list[int]] = []
    cur: list[int] = []
    kmax = 0
    for m in map_ids:
        k = len(slots[m])
        if cur and (len(cur) + 1) * max(kmax, k) * pe > budget:
            out.append(cur)
            cur, kmax = [], 0
        cur.append(m)
        kmax = max(kmax, k)
    if cur:
        out.append(cur)
    return out


@dataclass
class _Geometry:
    """Host float64 geometry of every pair (before any correlation)."""

    point: np.ndarray  # (n, 3) X
    predicted: np.ndarray  # (n, 2) project(X), zeros where undefined
    visible: np.ndarray  # (n,) bool: in front of the camera and cos e > 0
    in_frame: np.ndarray  # (n,) bool
    emission: np.ndarray  # (n,) deg
    incidence: np.ndarray  # (n,) deg
    jac: np.ndarray  # (n, 2, 2) image pixels per map pixel along (u1, u2) on the map's mean plane
    limb_dir: np.ndarray  # (n, 2) image direction of the projected u3 (not normalised)
    plane: dict[int, np.ndarray]  # map -> (t1, t2) mean slopes


def _clamp_unit(c: np.ndarray) -> np.ndarray:
    """``min(1.0, max(-1.0, c))`` element by element, with Python's NaN behaviour (NaN -> -1)."""
    v = np.where(c > -1.0, c, -1.0)
    return np.where(v < 1.0, v, 1.0)


def _point_jacobians(cam: Any, points: np.ndarray) -> np.ndarray:
    """(n, 2, 3) ``cam.jacobians(points[i][None])[0][0]`` for every row, bit for bit (stacked products)."""
    d = np.atleast_2d(np.asarray(points, dtype=np.float64)) - cam.position
    x = np.matmul(d[:, None, :], cam.axes.T)[:, 0, :]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return cam._dsl_dx(x) @ cam.axes  # noqa: SLF001 (the same chain as Camera.jacobians)


def _by_image(pairs: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """(image index, row indices of ``pairs`` with that image) for every image the pairs use."""
    k = pairs[:, 1]
    order = np.argsort(k, kind="stable")
    ks, starts = np.unique(k[order], return_index=True)
    ends = np.append(starts[1:], len(order))
    return [(int(kk), order[a:b]) for kk, a, b in zip(ks, starts, ends, strict=True)]


def _geometry(lmaps: list[LMap], stack: ImageStack, pairs: np.ndarray) -> _Geometry:
    """Host float64 geometry of every pair, numpy over the pairs (one pass per image).

    The same numbers, bit for bit, as the per-pair formula kept in
    :func:`spcwarp.geometry.reference.pair_geometry_reference`.
    """
    n = pairs.shape[0]
    g = _Geometry(
        np.zeros((n, 3)), np.zeros((n, 2)), np.zeros(n, bool), np.zeros(n, bool), np.zeros(n), np.zeros(n),
        np.tile(np.eye(2), (n, 1, 1)), np.zeros((n, 2)), {m: _plane_slopes(lmaps[m]) for m in set(pairs[:, 0].tolist())},
    )  # fmt: skip
    if n == 0:
        return g
    pm = pairs[:, 0]
    used = np.unique(pm)
    nm = len(lmaps)
    centers, axes = np.zeros((nm, 3)), np.tile(np.eye(3), (nm, 1, 1))
    hq, scale, plane = np.zeros(nm), np.ones(nm), np.zeros((nm, 2))
    for m in used.tolist():  # per map
        lm = lmaps[m]
        q = lm.half_size
        centers[m], axes[m], hq[m], scale[m], plane[m] = (
            lm.center,
            lm.axes,
            float(lm.heights[q, q]),
            lm.scale,
            g.plane[m],
        )
    u1, u2, u3 = axes[pm, 0], axes[pm, 1], axes[pm, 2]
    x = centers[pm] + hq[pm, None] * u3
    g.point[:] = x
    s = scale[pm]
    t = plane[pm]
    from spcwarp.lmap.extract import _degrees_acos, _dots

    for k, rows in _by_image(pairs):
        meta = stack.metas[k]
        cam = meta.camera
        xr, u3r = x[rows], u3[rows]
        to_cam = cam.position - xr
        nrm = np.sqrt(_dots(to_cam, to_cam))
        cos_e = _dots(u3r, to_cam) / np.where(1e-300 > nrm, 1e-300, nrm)
        sun = np.asarray(meta.sun_direction, np.float64)
        sun = sun / np.linalg.norm(sun)
        g.emission[rows] = _degrees_acos(_clamp_unit(cos_e))
        g.incidence[rows] = _degrees_acos(_clamp_unit(_dots(np.broadcast_to(sun, u3r.shape), u3r)))
        pr = (
            cam.project(xr[:, None, :])[:, 0, :]
            if cam.is_pinhole
            else np.stack([cam.project(p[None])[0] for p in xr])
        )
        front = (pr[:, 2] > 0) & np.isfinite(pr[:, 0]) & np.isfinite(pr[:, 1])
        g.visible[rows] = front & (cos_e > 0)
        fr = rows[front]
        if not len(fr):
            continue
        pf = pr[front]
        g.predicted[fr] = pf[:, :2]
        g.in_frame[fr] = (0 <= pf[:, 0]) & (pf[:, 0] < cam.width) & (0 <= pf[:, 1]) & (pf[:, 1] < cam.height)
        jp = np.ascontiguousarray(_point_jacobians(cam, x[fr]))
        sf, tf = s[fr, None], t[fr]
        a1 = np.ascontiguousarray(sf * (u1[fr] + tf[:, :1] * u3[fr]))
        a2 = np.ascontiguousarray(sf * (u2[fr] + tf[:, 1:] * u3[fr]))
        j = np.stack([np.matmul(jp, a1[:, :, None])[:, :, 0], np.matmul(jp, a2[:, :, None])[:, :, 0]], axis=2)
        ok = np.all(np.isfinite(j), axis=(1, 2))
        g.jac[fr[ok]] = j[ok]
        g.limb_dir[fr[ok]] = np.matmul(jp[ok], np.ascontiguousarray(u3[fr[ok]])[:, :, None])[:, :, 0]
    return g


def _first_offset(
    lmaps: list[LMap],
    stack: ImageStack,
    pairs: np.ndarray,
    geo: _Geometry,
    i: int,
    shift: np.ndarray,
    surface: str,
    r: int,
) -> np.ndarray:
    """Image-plane offset (pixels) of the first-pass location: project(G(d)) - project(X) (zeros if undefined)."""
    if not geo.visible[i]:
        return np.zeros(2)
    m, k = int(pairs[i, 0]), int(pairs[i, 1])
    lm = lmaps[m]
    q, s = lm.half_size, lm.scale
    a, b = float(shift[0]), float(shift[1])
    x = geo.point[i]
    if surface == "grid":
        dh = _bilinear(np.pad(lm.heights, r, mode="edge"), q + r + a, q + r + b) - float(lm.heights[q, q])
    else:
        t = geo.plane[m]
        dh = s * (t[0] * a + t[1] * b)
    pg = stack.metas[k].camera.project((x + s * a * lm.u1 + s * b * lm.u2 + dh * lm.u3)[None])[0]
    if not (pg[2] > 0 and np.all(np.isfinite(pg[:2]))):
        return np.zeros(2)
    return pg[:2] - geo.predicted[i]


def _first_offsets(
    lmaps: list[LMap],
    stack: ImageStack,
    pairs: np.ndarray,
    geo: _Geometry,
    ids: np.ndarray,
    shift: np.ndarray,
    surface: str,
    r: int,
) -> np.ndarray:
    """(len(ids), 2) :func:`_first_offset` of the pairs ``ids`` at their shifts, numpy over the pairs.

    The same numbers, bit for bit, as the per-pair formula (kept in
    :func:`spcwarp.geometry.reference.first_offset_reference`).
    """
    ids = np.asarray(ids, np.int64)
    out = np.zeros((len(ids), 2))
    shift = np.asarray(shift, np.float64).reshape(len(ids), 2)
    if not len(ids):
        return out
    if surface == "grid":  # the grid surface is not the default: pair by pair
        for j, i in enumerate(ids.tolist()):
            out[j] = _first_offset(lmaps, stack, pairs, geo, i, shift[j], surface, r)
        return out
    vis = geo.visible[ids]
    sel = np.flatnonzero(vis)
    if not len(sel):
        return out
    pid = ids[sel]
    pm = pairs[pid, 0]
    ax = np.array([lmaps[m].axes for m in pm.tolist()], np.float64).reshape(-1, 3, 3)
    s = np.array([lmaps[m].scale for m in pm.tolist()], np.float64)
    t = np.array([geo.plane[m] for m in pm.tolist()], np.float64).reshape(-1, 2)
    a, b = shift[sel, 0], shift[sel, 1]
    dh = s * (t[:, 0] * a + t[:, 1] * b)
    x = geo.point[pid]
    p = x + (s * a)[:, None] * ax[:, 0] + (s * b)[:, None] * ax[:, 1] + dh[:, None] * ax[:, 2]
    sub = np.stack([pid, pairs[pid, 1]], axis=1)
    for k, rows in _by_image(sub):
        cam = stack.metas[k].camera
        pr = p[rows]
        pg = (
            cam.project(pr[:, None, :])[:, 0, :]
            if cam.is_pinhole
            else np.stack([cam.project(v[None])[0] for v in pr])
        )
        ok = (pg[:, 2] > 0) & np.isfinite(pg[:, 0]) & np.isfinite(pg[:, 1])
        dst = sel[rows[ok]]
        out[dst] = pg[ok, :2] - geo.predicted[pid[rows[ok]]]
    return out


def _run_batch(
    lmaps: list[LMap],
    batch: list[int],
    slots: dict[int, list[int]],
    pairs: np.ndarray,
    geo: _Geometry,
    stack: ImageStack,
    bvh: Any,
    cfg: RegistrationSettings,
    ext_cfg: ExtractionSettings,
    dev: str,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The device work of one batch of same-size maps; returns (pair ids, per-pair results)."""
    r = cfg.search_radius
    group = [lmaps[m] for m in batch]
    q = group[0].half_size
    n = 2 * q + 1
    ne = n + 2 * r
    p, pe = n * n, ne * ne
    big = [_enlarged(lm, r) for lm in group]
    indices = [pairs[slots[m], 1].tolist() for m in batch]
    plan = ExtractionPlan(big, stack, indices, ext_cfg, device=dev)
    mm, kmax = len(batch), plan.kmax
    plan.update_footprints(np.array([lm.heights[q, q] for lm in group]))
    heights = wp.array(
        np.concatenate([b.heights.astype(np.float32).ravel() for b in big]), dtype=wp.float32, device=dev
    )
    surfaces = MapSurfaceBatch(big, heights, device=dev)
    origin = bvh.origin if bvh is not None else np.zeros(3)
    views = map_views(big, [s.id for s in surfaces.surfaces], origin, device=dev)
    samples = SampleStack(mm, kmax, pe, device=dev)
    samples.set_images(plan)
    active = wp.ones(mm, dtype=wp.uint8, device=dev)
    extract_into(samples, plan, stack, heights, views, bvh, ext_cfg, active=active)

    # the template: the map under each image's Sun and view, unit gain, zero background
    view_in = wp.empty((mm, kmax, p), dtype=wp.vec3, device=dev)
    wp.launch(
        kreg.gather_view_kernel, dim=(mm, kmax, p), inputs=[plan.d_image, samples.view, q, r],
        outputs=[view_in], device=dev,
    )  # fmt: skip
    slopes = wp.array(
        np.stack([_map_slopes(lm).reshape(p, 2) for lm in group]).astype(np.float32),
        dtype=wp.vec2,
        device=dev,
    )
    albedo = wp.array(
        np.stack([lm.albedo.ravel() for lm in group]).astype(np.float32), dtype=wp.float32, device=dev
    )
    ones = wp.ones((mm, kmax), dtype=wp.float32, device=dev)
    zeros = wp.zeros((mm, kmax), dtype=wp.float32, device=dev)
    template = wp.empty((mm, kmax, p), dtype=wp.float32, device=dev)
    predict_brightness(plan.d_sun, view_in, slopes, albedo, ones, zeros, model=plan.d_models, out=template)
    map_valid = wp.array(
        np.stack([lm.valid.ravel() for lm in group]).astype(np.uint8), dtype=wp.uint8, device=dev
    )
    template_valid = wp.empty((mm, kmax, p), dtype=wp.uint8, device=dev)
    counts = wp.zeros((mm * kmax, 2), dtype=wp.int32, device=dev)
    wp.launch(
        kreg.template_kernel, dim=(mm, kmax, p),
        inputs=[plan.d_image, samples.flags, map_valid, plan.d_sun, slopes, q, r, int(cfg.shadows_dark),
                math.cos(math.radians(cfg.terminator_incidence_deg))],
        outputs=[template, template_valid, counts], device=dev,
    )  # fmt: skip
    image_valid = wp.empty((mm, kmax, pe), dtype=wp.uint8, device=dev)
    wp.launch(
        kreg.image_valid_kernel, dim=(mm, kmax, pe), inputs=[plan.d_image, samples.flags],
        outputs=[image_valid], device=dev,
    )  # fmt: skip

    # the pairs of this batch: map slot and image slot
    lens = [len(slots[m]) for m in batch]
    ids_a = np.concatenate([np.asarray(slots[m], np.int64) for m in batch])
    pm = np.repeat(np.arange(len(batch)), lens).tolist()
    ps = np.concatenate([np.arange(n_, dtype=np.int64) for n_ in lens]).tolist()
    npb = len(ids_a)
    rows = np.array(pm, np.int32) * kmax + np.array(ps, np.int32)
    d_rows = wp.array(rows, dtype=wp.int32, device=dev)
    d_pm = wp.array(np.array(pm, np.int32), dtype=wp.int32, device=dev)
    d_ps = wp.array(np.array(ps, np.int32), dtype=wp.int32, device=dev)
    nvalid_map = np.array([lm.valid.sum() for lm in group], np.float64)[pm]
    min_count = np.maximum(float(cfg.min_valid_pixels), cfg.min_valid_fraction * nvalid_map)
    d_min_count = wp.array(min_count.astype(np.float32), dtype=wp.float32, device=dev)
    t2 = template.reshape((mm * kmax, p))
    tv2 = template_valid.reshape((mm * kmax, p))

    # pass 1: integer shifts over the enlarged grid, quadric peak
    sums, corr = _correlate(
        t2, tv2, samples.brightness.reshape((mm * kmax, pe)), image_valid.reshape((mm * kmax, pe)),
        d_rows, d_rows, n, r, d_min_count,
    )  # fmt: skip
    first = {k: v.numpy() for k, v in _peaks(corr, sums, r).items()}
    sky = wp.zeros(npb, dtype=wp.int32, device=dev)
    if bvh is not None:
        inset, lift = limb_outline(r, cfg.limb_margin_px)
        wp.launch(
            kreg.limb_kernel, dim=(npb, 4 * (ne - 1 - 2 * inset)),
            inputs=[views, plan.cams, heights, d_pm, d_ps, kmax, inset, lift, wp.uint64(bvh.id)], outputs=[sky],
            device=dev,
        )  # fmt: skip
    offset = _first_offsets(lmaps, stack, pairs, geo, ids_a, first["shift"], cfg.landmark_surface, r)
    res = dict(first)
    res["offset"] = offset
    res["first_flags"] = first["flags"]
    res["step"] = np.zeros(npb)

    # refinement: the image resampled at image-plane offsets around the estimate
    if cfg.refine_iterations > 0:
        d_off = wp.array(offset, dtype=wp.vec2d, device=dev)
        d_tot = wp.array(first["shift"], dtype=wp.vec2d, device=dev)
        d_jac = wp.array(geo.jac[ids_a], dtype=wp.mat22d, device=dev)
        d_gain = wp.array(np.asarray(first["gain"], np.float64), dtype=wp.float64, device=dev)
        gauss_newton = cfg.refinement == "gauss-newton"

        def stencil() -> dict[str, wp.array]:
            # the 3 x 3 stencil of correlations at D + J (u, v) and its quadric about the centre
            rs = wp.zeros((npb, 9, 6), dtype=wp.float64, device=dev)
            wp.launch(
                kreg.refine_sums_kernel, dim=(npb, 9, n),
                inputs=[views, stack.views, plan.cams, stack.pixels, heights, plan.d_image, plan.d_subsamples,
                        d_pm, d_ps, t2, tv2, d_rows, r, d_off, d_jac],
                outputs=[rs], device=dev,
            )  # fmt: skip
            rc = wp.zeros((npb, 9), dtype=wp.float64, device=dev)
            wp.launch(kreg.ncc_kernel, dim=(npb, 9), inputs=[rs, d_min_count], outputs=[rc], device=dev)
            return _peaks(rc, rs, 1, centred=True)

        for _ in range(int(cfg.refine_iterations)):
            if gauss_newton:
                gs = wp.zeros((npb, 15), dtype=wp.float64, device=dev)
                wp.launch(
                    kreg.gn_sums_kernel, dim=(npb, n),
                    inputs=[views, stack.views, plan.cams, stack.pixels, heights, plan.d_image, plan.d_subsamples,
                            d_pm, d_ps, t2, tv2, d_rows, r, d_off, int(cfg.gradient == "symmetric"), d_gain],
                    outputs=[gs], device=dev,
                )  # fmt: skip
                d_step = wp.zeros((npb, 2), dtype=wp.float64, device=dev)
                wp.launch(
                    kreg.gn_step_kernel, dim=npb, inputs=[gs, d_jac, d_min_count], outputs=[d_step, d_gain],
                    device=dev,
                )  # fmt: skip
            else:
                d_step = stencil()["shift"]
            wp.launch(
                kreg.update_offset_kernel, dim=npb, inputs=[d_step, d_jac], outputs=[d_off, d_tot], device=dev
            )  # fmt: skip
        last = d_step.numpy()
        step = stencil()  # correlation, Hessian, gain and background at the refined location
        res.update({k: v.numpy() for k, v in step.items()})
        res["step"] = np.abs(last).max(axis=1)  # the last step, map pixels
        res["shift"] = d_tot.numpy()
        res["offset"] = d_off.numpy()
        res["flags"] = res["flags"] | (res["first_flags"] & 1)  # the first pass's edge peak
    cnt = counts.numpy()[rows]
    res["map_valid"] = cnt[:, 0].astype(np.float64)
    res["terminator"] = cnt[:, 1].astype(np.float64)
    res["sky"] = sky.numpy().astype(np.int64)
    res["min_count"] = min_count
    res["nsub"] = plan.subsamples[np.array(pm, np.int64), np.array(ps, np.int64)].astype(np.float64)
    return ids_a, res


def register(
    lmaps: Sequence[LMap],
    images: ImageStack | Sequence[tuple[np.ndarray, Any]],
    pairs: np.ndarray | Sequence[Sequence[int]],
    shape: Any,
    *,
    settings: RegistrationSettings | None = None,
    device: str | None = None,
) -> Registration:
    """Measure where each L-map's landmark lies in each image by correlating the map's prediction with
    the image (see the module docstring for the method, the uncertainty and the flags).

    Parameters
    ----------
    lmaps : sequence of M LMap (solved: heights, albedo, slopes, valid); maps of one size share launches
    images : ImageStack, or ``(image, meta)`` pairs ((H, W) DN arrays, ImageMeta) packed on ``device``;
        the metas' cameras are the *current* ones (possibly wrong: what is measured is where the map is
        found relative to them)
    pairs : (n, 2) int, (map index, image index) rows, e.g. :func:`pairs_for`
    shape : the occluding global shape (TriangleMesh, MeshBVH or any shape
        :func:`spcwarp.lmap.grid.shape_bvh` accepts), as in :func:`spcwarp.lmap.mapping.build_lmaps`;
        also used for the limb test; None: only the maps' own height fields occlude, no sky test
    settings : RegistrationSettings, optional
    device : str, optional; defaults to the stack's device (or Warp's default)

    Returns
    -------
    Registration, one row per pair in the order given

    Raises
    ------
    SpcwarpError
        For pairs that are not (n, 2) integers in range.

    References
    ----------
    Gaskell et al. (2008), Eq. 6-7 (the landmark image locations ``Y`` and their weights ``M``), Eq. 1
    (the projection) and Eq. 2-4 (the predicted brightness).

    Examples
    --------
    A map made on the true surface (albedo 1: shading only), registered in noisy images with their
    true cameras, is found where it is predicted, to a fraction of a pixel:

    >>> import numpy as np
    >>> from spcwarp.scene import Campaign, make_scene
    >>> from spcwarp.render import render_scene
    >>> from spcwarp.lmap.grid import create_lmap
    >>> from spcwarp.geometry.register import pairs_for, register
    >>> scene = make_scene("terrain", seed=0, size=40, resolution=1.0, campaign=Campaign(n_images=4, image_size=(48, 48), gsd_m=1.0))
    >>> images = [(r.image, r.meta) for r in render_scene(scene, device="cpu", progress=False)]
    >>> lmap = create_lmap(scene.body, [0, 0, 0], scale=1.0, half_size=8, device="cpu")
    >>> pairs = pairs_for([lmap], [m for _, m in images])
    >>> reg = register([lmap], images, pairs, scene.body, device="cpu")
    >>> len(reg), bool(reg.accepted.all()), bool(np.abs(reg.residual).max() < 0.5)
    (4, True, True)
    """
    init()
    cfg = settings or RegistrationSettings()
    ext_cfg = cfg.extraction or ExtractionSettings()
    lmaps = list(lmaps)
    if isinstance(images, ImageStack):
        stack = images
        if device is not None and str(wp.get_device(device)) != stack.device:
            raise SpcwarpError(f"the image stack is on {stack.device!r}, not on {device!r}")
    else:
        stack = ImageStack(list(images), device=resolve_device(device))
    dev = stack.device
    pairs = _check_pairs(pairs, len(lmaps), len(stack))
    npairs = pairs.shape[0]
    if npairs == 0:
        return _empty(cfg)
    r = cfg.search_radius
    used = sorted(set(pairs[:, 0].tolist()))
    bvh = None
    if shape is not None:
        bvh = shape_bvh(shape, origin=np.mean([lmaps[m].center for m in used], axis=0), device=dev)
        if str(wp.get_device(bvh.device)) != str(wp.get_device(dev)):
            raise SpcwarpError(f"the shape BVH is on {bvh.device!r} but the images are on {dev!r}")
    geo = _geometry(lmaps, stack, pairs)

    # device work, by map size and batch
    slots: dict[int, list[int]] = {}
    for i, m in enumerate(pairs[:, 0].tolist()):
        slots.setdefault(m, []).append(i)
    by_size: dict[int, list[int]] = {}
    for m in used:
        by_size.setdefault(lmaps[m].size, []).append(m)
    res = {
        "shift": np.zeros((npairs, 2)), "peak": np.full(npairs, -1.0), "hessian": np.zeros((npairs, 3)),
        "gain": np.zeros(npairs), "background": np.zeros(npairs), "count": np.zeros(npairs),
        "flags": np.zeros(npairs, np.int32), "map_valid": np.zeros(npairs), "terminator": np.zeros(npairs),
        "sky": np.zeros(npairs, np.int64), "min_count": np.zeros(npairs), "offset": np.zeros((npairs, 2)),
        "step": np.zeros(npairs), "nsub": np.ones(npairs),
    }  # fmt: skip
    for size, maps_of_size in by_size.items():
        pe = (size + 2 * r) ** 2
        for batch in _batches(maps_of_size, slots, pe, int(cfg.max_batch_samples)):
            ids, out = _run_batch(lmaps, batch, slots, pairs, geo, stack, bvh, cfg, ext_cfg, dev)
            for key in res:
                res[key][ids] = out[key]
    return _finish(lmaps, stack, pairs, geo, res, cfg)


def _finish(
    lmaps: list[LMap],
    stack: ImageStack,
    pairs: np.ndarray,
    geo: _Geometry,
    res: dict[str, np.ndarray],
    cfg: RegistrationSettings,
) -> Registration:
    """Host float64: measured locations, flags, covariances and information of every pair.

    Numpy over the pairs; the same numbers, bit for bit, as the per-pair formula kept in
    :func:`spcwarp.geometry.reference.finish_reference`.
    """
    npairs = pairs.shape[0]
    flags = _peak_flags(res["flags"])
    flags |= np.where(geo.visible, 0, FLAG_NOT_VISIBLE)
    pixel = geo.predicted + res["offset"]
    width = np.array([m.camera.width for m in stack.metas], np.int64)[pairs[:, 1]]
    height = np.array([m.camera.height for m in stack.metas], np.int64)[pairs[:, 1]]
    inside = (
        geo.in_frame
        & (0 <= pixel[:, 0])
        & (pixel[:, 0] < width)
        & (0 <= pixel[:, 1])
        & (pixel[:, 1] < height)
    )
    flags |= np.where(inside, 0, FLAG_OFF_IMAGE)
    pixel = np.where(geo.visible[:, None], pixel, geo.predicted)
    rho, count = res["peak"], res["count"]
    flags |= np.where((count < res["min_count"]) | (rho <= -1.0), FLAG_FEW_VALID, 0)
    flags |= np.where(rho < cfg.min_correlation, FLAG_LOW_CORRELATION, 0)
    flags |= np.where(res["step"] > 0.25, FLAG_BAD_PEAK, 0)
    term = (res["map_valid"] > 0) & (res["terminator"] >= cfg.terminator_fraction * res["map_valid"])
    flags |= np.where(term, FLAG_TERMINATOR, 0)
    limb = (geo.emission >= cfg.limb_emission_deg) | (res["sky"] >= cfg.limb_sky_rays)
    flags |= np.where(limb, FLAG_LIMB, 0)

    # covariance: (1 - rho^2) / (N_eff rho) (-H)^-1 in map pixels, mapped by J, floored
    cov = np.tile(np.diag([np.inf, np.inf]), (npairs, 1, 1))
    info = np.zeros((npairs, 2, 2))
    floor2 = cfg.sigma_floor_px**2
    hh = res["hessian"]
    if npairs:
        neg_h = -np.stack([np.stack([hh[:, 0], hh[:, 1]], -1), np.stack([hh[:, 1], hh[:, 2]], -1)], 1)
        jac = np.ascontiguousarray(geo.jac)
        kappa = np.where(res["nsub"] <= 1, BILINEAR_NOISE_FACTOR, 1.0)
        dj = np.abs(np.linalg.det(jac))
        n_eff = kappa * count * np.where(dj < 1.0, dj, 1.0)
        with np.errstate(invalid="ignore"):
            good = geo.visible & (rho > 0) & (n_eff > 0) & (neg_h[:, 0, 0] > 0) & (np.linalg.det(neg_h) > 0)
        gi = np.flatnonzero(good)
        if len(gi):
            rg = rho[gi]
            r2 = np.array([v**2 for v in rg], np.float64)  # numpy scalar powers, as pair by pair
            c_map = ((1.0 - r2) / (n_eff[gi] * rg))[:, None, None] * np.linalg.inv(neg_h[gi])
            jg = jac[gi]
            c = np.matmul(np.matmul(jg, c_map), jg.transpose(0, 2, 1)) + floor2 * np.eye(2)
            cov[gi] = 0.5 * (c + c.transpose(0, 2, 1))
        flags = np.where(~good & ((flags & REJECT_FLAGS) == 0), flags | FLAG_BAD_PEAK, flags)
        acc = np.flatnonzero((flags & REJECT_FLAGS) == 0)
        if len(acc):
            from spcwarp.lmap.extract import _dots

            nl = np.ascontiguousarray(geo.limb_dir[acc])
            nrm = np.sqrt(_dots(nl, nl))
            rank1 = ((flags[acc] & FLAG_LIMB) != 0) & (nrm > 1e-12)
            li, fi = acc[rank1], acc[~rank1]
            if len(li):
                nn = nl[rank1] / nrm[rank1][:, None]
                q = np.matmul(np.matmul(nn[:, None, :], cov[li])[:, 0, :][:, None, :], nn[:, :, None])[
                    :, 0, 0
                ]
                info[li] = (nn[:, :, None] * nn[:, None, :]) / q[:, None, None]
            if len(fi):
                info[fi] = np.linalg.inv(cov[fi])
    accepted = (flags & REJECT_FLAGS) == 0
    return Registration(
        pairs=pairs.copy(), point=geo.point, pixel=pixel, predicted_pixel=geo.predicted,
        shift_map_px=res["shift"].copy(), correlation=rho.copy(), information=info, covariance=cov,
        flags=flags.astype(np.int64), accepted=accepted, gain=res["gain"].copy(),
        background=res["background"].copy(), n_valid=np.rint(count).astype(np.int64),
        emission_deg=geo.emission, incidence_deg=geo.incidence, settings=cfg,
    )  # fmt: skip
