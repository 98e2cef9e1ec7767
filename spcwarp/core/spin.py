"""The body's rotation model: a uniform spin about a fixed pole (docs/method.md section 6).

One type for the rotation state that scenes render with, that campaigns record as the nominal
(starting) model, and that the geometry solve estimates (pole right ascension and declination, spin
rate and phase; Gaskell et al. 2008, Eq. 8-11).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from spcwarp.core.errors import SpcwarpError


@dataclass(frozen=True)
class Spin:
    """Uniform rotation of the body frame in the stage (inertial) frame.

    ``x_world = R(t) x_body`` with ``R(t) = R_pole Rz(phase + rate t)``; ``R_pole`` takes body +z to
    ``pole`` and body +x (at angle 0) to the node ``z_world x pole`` (or world +x if the pole is +-z).

    Attributes
    ----------
    pole : (3,) float64, unit vector in the stage frame (the spin axis, right-handed)
    rate : float, rad/s (2 pi / period)
    phase : float, radians, the spin angle at t = 0

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.spin import Spin
    >>> spin = Spin.from_ra_dec(90.0, -67.0, period_s=12.132 * 3600.0)
    >>> round(2 * np.pi / spin.rate / 3600.0, 6), np.round(spin.pole, 4).tolist()  # period in hours
    (12.132, [0.0, 0.3907, -0.9205])
    >>> R = spin.rotation(3600.0)  # body to stage after one hour
    >>> bool(np.allclose(R @ [0.0, 0.0, 1.0], spin.pole)), round(float(np.linalg.det(R)), 12)
    (True, 1.0)
    """

    pole: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    rate: float = 0.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        p = np.asarray(self.pole, dtype=np.float64).reshape(3)
        n = np.linalg.norm(p)
        if not np.isfinite(n) or n == 0:
            raise SpcwarpError("spin pole must be a non-zero finite vector")
        object.__setattr__(self, "pole", p / n)
        object.__setattr__(self, "rate", float(self.rate))
        object.__setattr__(self, "phase", float(self.phase))

    @classmethod
    def from_ra_dec(cls, ra_deg: float, dec_deg: float, period_s: float, phase_deg: float = 0.0) -> Spin:
        """Spin from pole right ascension / declination (degrees) and a period (s; inf = no spin)."""
        ra, dec = math.radians(ra_deg), math.radians(dec_deg)
        pole = np.array([math.cos(dec) * math.cos(ra), math.cos(dec) * math.sin(ra), math.sin(dec)])
        rate = 0.0 if not math.isfinite(period_s) else 2.0 * math.pi / float(period_s)
        return cls(pole, rate, math.radians(phase_deg))

    def pole_matrix(self) -> np.ndarray:
        """(3, 3) ``R_pole`` (columns: body x, y, z at spin angle 0, in the stage frame)."""
        z = self.pole
        x = np.cross([0.0, 0.0, 1.0], z)
        if np.linalg.norm(x) < 1e-12:
            x = np.array([1.0, 0.0, 0.0]) if z[2] > 0 else np.array([-1.0, 0.0, 0.0])
        x = x / np.linalg.norm(x)
        y = np.cross(z, x)
        return np.stack([x, y, z], axis=1)

    def angle(self, t: float) -> float:
        """Spin angle (radians) at time ``t`` seconds."""
        return self.phase + self.rate * float(t)

    def rotation(self, t: float) -> np.ndarray:
        """(3, 3) body-to-stage rotation R(t) (column vectors: ``x_world = R @ x_body``)."""
        w = self.angle(t)
        c, s = math.cos(w), math.sin(w)
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return self.pole_matrix() @ rz

    def to_dict(self) -> dict:
        return {"pole": [float(v) for v in self.pole], "rate": self.rate, "phase": self.phase}

    @property
    def ra_dec_deg(self) -> tuple[float, float]:
        """Pole right ascension and declination, degrees (RA in [0, 360))."""
        ra = math.degrees(math.atan2(self.pole[1], self.pole[0])) % 360.0
        dec = math.degrees(math.asin(max(-1.0, min(1.0, float(self.pole[2])))))
        return ra, dec

    @property
    def period_s(self) -> float:
        """Rotation period, seconds (``inf`` without spin)."""
        return math.inf if self.rate == 0.0 else 2.0 * math.pi / abs(self.rate)

    @classmethod
    def from_dict(cls, d: dict) -> Spin:
        """Inverse of :meth:`to_dict`."""
        return cls(np.array(d["pole"], dtype=np.float64), float(d["rate"]), float(d["phase"]))
