"""The spherical-harmonic gravity field type (docs/method.md section 8): :class:`HarmonicField`, pure data.

It is what the SHADR reader returns (:func:`spcwarp.io.shadr.read_shadr`), so it sits in
``spcwarp.core`` below the readers; the computations on it (coefficients of a shape, evaluation, the
Bouguer map) are in :mod:`spcwarp.gravity.harmonics`, whose module docstring states the conventions:
geodesy "fully normalised" (4 pi) coefficients without the Condon-Shortley phase, SI units.

Examples
--------
>>> import numpy as np
>>> from spcwarp.core.harmonicfield import HarmonicField
>>> f = HarmonicField(gm=4.0e5, ref_radius=300.0, C=np.eye(3), S=np.zeros((3, 3)))
>>> f.degree, f.truncated(1).C.shape
(2, (2, 2))
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from spcwarp.core.errors import SpcwarpError

MGAL = 1e-5
"""One milligal in m/s^2."""


def normalisation(n: int, m: int) -> float:
    """N_nm = sqrt((2 - delta_m0)(2n + 1)(n - m)! / (n + m)!): unnormalised = normalised * N_nm.

    Examples
    --------
    >>> from spcwarp.core.harmonicfield import normalisation
    >>> round(normalisation(2, 0), 12), round(normalisation(2, 2), 12)  # sqrt(5), sqrt(5 / 12)
    (2.2360679775, 0.645497224368)
    """
    lg = math.lgamma(n - m + 1) - math.lgamma(n + m + 1)
    return math.sqrt((2.0 - (m == 0)) * (2 * n + 1) * math.exp(lg))


@dataclass(frozen=True)
class HarmonicField:
    """A gravity field as fully normalised spherical-harmonic coefficients (SI units).

    Attributes
    ----------
    gm : float, GM in m^3/s^2
    ref_radius : float, reference radius R in metres
    C, S : (N + 1, N + 1) float64, fully normalised coefficients ``[n, m]`` (zero for m > n)
    sigma_gm : float, uncertainty of GM, m^3/s^2 (0 when unknown)
    sigma_C, sigma_S : (N + 1, N + 1) float64 or None, coefficient uncertainties
    ref_lon, ref_lat : float, reference longitude and latitude of the table, degrees (SHADR header)

    Raises
    ------
    SpcwarpError
        For C and S of different or non-square shapes, non-finite coefficients or GM, a reference
        radius that is not positive, or uncertainties of another shape than C.
    """

    gm: float
    ref_radius: float
    C: np.ndarray
    S: np.ndarray
    sigma_gm: float = 0.0
    sigma_C: np.ndarray | None = field(default=None)
    sigma_S: np.ndarray | None = field(default=None)
    ref_lon: float = 0.0
    ref_lat: float = 0.0

    def __post_init__(self) -> None:
        c = np.array(self.C, dtype=np.float64)
        s = np.array(self.S, dtype=np.float64)
        if c.ndim != 2 or c.shape[0] != c.shape[1] or s.shape != c.shape:
            raise SpcwarpError(f"C and S must both be (N + 1, N + 1), got {c.shape} and {s.shape}")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(s))):
            raise SpcwarpError("harmonic coefficients must be finite")
        if not (np.isfinite(self.ref_radius) and self.ref_radius > 0):
            raise SpcwarpError(f"reference radius must be positive, got {self.ref_radius}")
        if not np.isfinite(self.gm):
            raise SpcwarpError(f"GM must be finite, got {self.gm}")
        c = np.tril(c)
        s = np.tril(s)
        s[:, 0] = 0.0
        object.__setattr__(self, "C", c)
        object.__setattr__(self, "S", s)
        for name in ("sigma_C", "sigma_S"):
            val = getattr(self, name)
            if val is not None:
                val = np.tril(np.array(val, dtype=np.float64))
                if val.shape != c.shape:
                    raise SpcwarpError(f"{name} must have the shape of C, {c.shape}")
                object.__setattr__(self, name, val)

    @property
    def degree(self) -> int:
        """Highest degree N."""
        return self.C.shape[0] - 1

    def truncated(self, degree: int) -> HarmonicField:
        """The same field up to ``degree`` (<= N) only.

        Examples
        --------
        >>> import numpy as np
        >>> from spcwarp.core.harmonicfield import HarmonicField
        >>> f = HarmonicField(gm=2.4, ref_radius=300.0, C=np.eye(4), S=np.zeros((4, 4)))
        >>> f.truncated(2).degree, f.truncated(2).C.shape
        (2, (3, 3))
        """
        if not 0 <= degree <= self.degree:
            raise SpcwarpError(f"cannot truncate a degree-{self.degree} field to degree {degree}")
        k = degree + 1

        def cut(a):
            return None if a is None else a[:k, :k]

        return replace(
            self, C=cut(self.C), S=cut(self.S), sigma_C=cut(self.sigma_C), sigma_S=cut(self.sigma_S)
        )
