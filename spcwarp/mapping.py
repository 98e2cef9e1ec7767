"""L-map construction (SPEC.md sections 2-5): the outer SPC iteration that turns images into an L-map.

One outer iteration is: extract (ortho-rectify every selected image onto the map grid at the current
heights) -> alternate the per-image gain/background (Lambda_k, Phi_k) estimate with the per-pixel
slope/albedo solve -> integrate the slopes into heights (Eq. 5, with constraining heights h_c of
weight w_c) -> refit the map's BVH with the new heights -> re-extract. It stops when the largest
height change of an iteration falls below ``MappingSettings.height_tolerance`` (in map pixels s), or
after ``max_iterations``; every iteration is recorded in a :class:`History`.

This module is host code only: the kernels live in the stage modules it calls
(:mod:`spcwarp.extract`, :mod:`spcwarp.slopes`, :mod:`spcwarp.integrate`, :mod:`spcwarp.lmap`).
It never imports the renderer.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

# ---------------------------------------------------------------------------------------------------
# settings and history
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MappingSettings:
    """Settings of the outer L-map iteration.

    Attributes
    ----------
    max_iterations : int
        Upper bound on outer iterations (extract -> solve -> integrate).
    height_tolerance : float, map pixels
        Stop once the largest height change of an iteration, max |dh| / s over valid pixels, is below this.
    integration : str
        ``"multigrid"`` (default: V-cycles with the red-black smoother) or ``"jacobi"`` (red-black Jacobi,
        the reference solver).
    integration_tolerance : float, map pixels
        Convergence tolerance handed to the height integrator (largest update per sweep/cycle, / s).
    integration_max_sweeps : int
        Cap on sweeps (Jacobi) or V-cycles (multigrid) per integration.
    constraint_weight : float
        w_c of Eq. 5, dimensionless: the weight of h_c relative to one neighbour term. Used where
        ``constraint_sigma`` is None.
    constraint_sigma : float or None, metres
        Uncertainty of the constraining heights; when set, w_c = (slope_sigma * s / constraint_sigma)^2,
        i.e. the neighbour terms of Eq. 5 (height differences s * t of uncertainty slope_sigma * s)
        and the constraint are weighted by their inverse variances.
    slope_sigma : float, dimensionless
        Nominal uncertainty of one solved slope, used only to turn ``constraint_sigma`` into w_c.
    gain_rounds : int
        Alternations of the Lambda/Phi estimate and the per-pixel solve in each outer iteration.
    solve_iterations : int
        Gauss-Newton steps of the per-pixel slope/albedo solve per round.
    fit_background : bool
        Estimate Phi_k (else Phi_k = 0 and only Lambda_k is fitted).
    selection : object or None
        Image-selection settings handed to :func:`spcwarp.extract.select_images` (None: its defaults).
    extraction : object or None
        Extraction settings handed to :func:`spcwarp.extract.extract` (None: its defaults).
    """

    max_iterations: int = 8
    height_tolerance: float = 0.02
    integration: str = "multigrid"
    integration_tolerance: float = 1e-4
    integration_max_sweeps: int = 20000
    constraint_weight: float = 0.01
    constraint_sigma: float | None = None
    slope_sigma: float = 0.02
    gain_rounds: int = 3
    solve_iterations: int = 3
    fit_background: bool = True
    selection: object | None = None
    extraction: object | None = None

    def __post_init__(self) -> None:
        if int(self.max_iterations) < 1:
            raise ValueError(f"max_iterations must be >= 1 (got {self.max_iterations})")
        if not self.height_tolerance > 0:
            raise ValueError(f"height_tolerance must be positive (got {self.height_tolerance})")
        if self.integration not in ("multigrid", "jacobi"):
            raise ValueError(f"integration must be 'multigrid' or 'jacobi' (got {self.integration!r})")
        if not self.constraint_weight >= 0:
            raise ValueError(f"constraint_weight must be >= 0 (got {self.constraint_weight})")
        if self.constraint_sigma is not None and not self.constraint_sigma > 0:
            raise ValueError(f"constraint_sigma must be positive metres (got {self.constraint_sigma})")
        if int(self.gain_rounds) < 1 or int(self.solve_iterations) < 1:
            raise ValueError("gain_rounds and solve_iterations must be >= 1")

    def w_c(self, scale: float) -> float:
        """The constraint weight w_c of Eq. 5 for a map of ``scale`` metres per pixel."""
        if self.constraint_sigma is None:
            return float(self.constraint_weight)
        return float((self.slope_sigma * scale / self.constraint_sigma) ** 2)


@dataclass(frozen=True)
class IterationRecord:
    """One outer iteration of :func:`build_lmap`.

    Attributes
    ----------
    iteration : int, 1-based
    images : int, images used (selected and with valid samples)
    residual_rms : float
        RMS of (E - I) / sigma over valid samples after the solve (1 means residuals at the noise level).
    residual_rms_dn : float, image units
        RMS of E - I over valid samples.
    height_change_rms_gsd, height_change_max_gsd : float, map pixels
        RMS and largest |h_new - h_old| / s over the map.
    integration_sweeps : int
        Red-black sweeps (Jacobi) or V-cycles (multigrid) the height integration used.
    solved_fraction : float
        Fraction of map pixels whose slope/albedo solve succeeded (the rest keep nominal values).
    seconds : float, wall time of the iteration
    """

    iteration: int
    images: int
    residual_rms: float
    residual_rms_dn: float
    height_change_rms_gsd: float
    height_change_max_gsd: float
    integration_sweeps: int
    solved_fraction: float
    seconds: float


@dataclass
class History:
    """The residual history of one L-map's outer iteration.

    Attributes
    ----------
    iterations : list of IterationRecord
    converged : bool, True when the height change fell below the tolerance
    selected : list of int, indices (into the ``images`` argument) of the images used
    rejected : dict int -> str, the images dropped by selection and why
    gain : (K,) float, final Lambda_k of the selected images
    background : (K,) float, final Phi_k
    """

    iterations: list[IterationRecord] = field(default_factory=list)
    converged: bool = False
    selected: list[int] = field(default_factory=list)
    rejected: dict[int, str] = field(default_factory=dict)
    gain: np.ndarray = field(default_factory=lambda: np.zeros(0))
    background: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {
            "converged": bool(self.converged),
            "iterations": [asdict(r) for r in self.iterations],
            "selected": [int(k) for k in self.selected],
            "rejected": {str(k): v for k, v in self.rejected.items()},
            "gain": [float(v) for v in np.asarray(self.gain).ravel()],
            "background": [float(v) for v in np.asarray(self.background).ravel()],
        }


# ---------------------------------------------------------------------------------------------------
# constraining shape
# ---------------------------------------------------------------------------------------------------


def smooth_mesh(
    vertices: np.ndarray, triangles: np.ndarray, *, resolution: float, steps: int = 4
) -> np.ndarray:
    """Low-pass a triangle mesh to a stated resolution: implicit Laplacian (heat-equation) smoothing.

    Each of ``steps`` implicit steps solves (D + tau (D - A)) v' = D v with A the vertex adjacency and
    D its degree matrix, tau = 4 t / e^2 (e the mean edge length, so that D^-1 (A - D) ~ e^2/4 times
    the surface Laplacian on a regular mesh), and total diffusion time t = resolution^2 / 2: a
    Gaussian-like low-pass in which features of wavelength ~ 2 pi resolution and shorter are damped by
    more than a factor e. The system is symmetric positive definite and solved by conjugate gradients
    in float64.

    Parameters
    ----------
    vertices : (n, 3) float, metres
    triangles : (m, 3) int
    resolution : float, metres; the smoothing length (Gaussian sigma of the equivalent filter)
    steps : int, implicit steps the diffusion time is split into

    Returns
    -------
    (n, 3) float64, smoothed vertices (same topology)
    """
    import scipy.sparse as sp
    from scipy.sparse.linalg import cg

    v = np.asarray(vertices, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or tri.ndim != 2 or tri.shape[1] != 3:
        raise ValueError("smooth_mesh: vertices must be (n, 3) and triangles (m, 3)")
    if not resolution > 0:
        return v.copy()
    n = v.shape[0]
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    edge_len = float(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean())
    a = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), (n, n))
    a = a.tocsr()
    deg = np.asarray(a.sum(axis=1)).ravel()
    d = sp.diags(deg)
    t = 0.5 * resolution**2
    tau = 4.0 * (t / max(1, steps)) / edge_len**2
    m = (d + tau * (d - a)).tocsr()
    precond = sp.diags(1.0 / m.diagonal())
    out = v.copy()
    for _ in range(max(1, steps)):
        rhs = deg[:, None] * out
        new = np.empty_like(out)
        for c in range(3):
            sol, info = cg(m, rhs[:, c], x0=out[:, c], rtol=1e-10, maxiter=2000, M=precond)
            if info < 0:
                raise RuntimeError("smooth_mesh: conjugate gradients failed")
            new[:, c] = sol
        out = new
    return out


def constraint_weight_map(
    h_c: np.ndarray | None, valid_c: np.ndarray | None, w_c: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel h_c and w_c arrays for the integrator: w_c where a constraining height exists, else 0.

    Parameters
    ----------
    h_c : (N, N) float or None, metres along u3
    valid_c : (N, N) bool or None, where h_c exists (default: where it is finite)
    w_c : float

    Returns
    -------
    h_c : (N, N) float64, zeros where missing (never NaN)
    w : (N, N) float64
    """
    if h_c is None:
        raise ValueError("constraint_weight_map: no constraining heights")
    h = np.asarray(h_c, dtype=np.float64)
    ok = np.isfinite(h) if valid_c is None else (np.asarray(valid_c, bool) & np.isfinite(h))
    return np.where(ok, h, 0.0), np.where(ok, float(w_c), 0.0)


def _isfinite_or(a: float, default: float) -> float:
    return float(a) if math.isfinite(a) else default
