"""Float64 numpy references of the core kernels (photometric models), for tests and benchmarks."""

from __future__ import annotations

import numpy as np

from spcwarp.core.photometry import MODELS


def limb_weight_reference(model: int, alpha: np.ndarray) -> np.ndarray:
    """L(alpha) of the model, float64; ``alpha`` in radians (any shape).

    References
    ----------
    Gaskell et al. (2008), Eq. 4 (L(alpha) = exp(-alpha / 60 deg) for ``"gaskell"``).

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.photometry import MODELS
    >>> from spcwarp.core.reference import limb_weight_reference
    >>> np.round(limb_weight_reference(MODELS["gaskell"], np.radians([0.0, 60.0])), 6).tolist()
    [1.0, 0.367879]
    >>> limb_weight_reference(MODELS["lambert"], 0.5).tolist()
    0.0
    """
    alpha = np.asarray(alpha, dtype=np.float64)
    if model == MODELS["gaskell"]:
        return np.exp(-alpha / (np.pi / 3.0))
    if model == MODELS["lommel-seeliger"]:
        return np.ones_like(alpha)
    if model == MODELS["lunar-lambert"]:
        a = np.degrees(alpha)
        return np.clip(1.0 - 0.019 * a + 2.42e-4 * a**2 - 1.46e-6 * a**3, 0.0, 1.0)
    return np.zeros_like(alpha)


def reflectance_reference(model: int, mu0: np.ndarray, mu: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Reflectance R(cos i, cos e, alpha) in float64 numpy (broadcasting); 0 where unlit or unseen.

    References
    ----------
    Gaskell et al. (2008), Eq. 4.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.photometry import MODELS
    >>> from spcwarp.core.reference import reflectance_reference
    >>> mu0 = np.array([1.0, 0.5, -0.2])
    >>> np.round(reflectance_reference(MODELS["gaskell"], mu0, 1.0, 0.0), 6).tolist()
    [0.5, 0.333333, 0.0]
    >>> reflectance_reference(MODELS["lambert"], mu0, 1.0, 0.0).tolist()
    [1.0, 0.5, 0.0]
    """
    mu0, mu, alpha = np.broadcast_arrays(
        np.asarray(mu0, np.float64), np.asarray(mu, np.float64), np.asarray(alpha, np.float64)
    )
    L = limb_weight_reference(model, alpha)
    lam = np.zeros_like(L) if model == MODELS["lommel-seeliger"] else 1.0 - L
    k = 2.0 if model == MODELS["lunar-lambert"] else 1.0
    ok = (mu0 > 0) & (mu > 0)
    s = np.where(ok, mu0 + mu, 1.0)
    r = lam * mu0 + k * L * mu0 / s
    return np.where(ok, r, 0.0)
