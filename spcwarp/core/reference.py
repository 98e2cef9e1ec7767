"""Float64 numpy references of the core kernels (photometric models), for tests and benchmarks."""

from __future__ import annotations

import numpy as np

from spcwarp.core.photometry import MODELS


def limb_weight_reference(model: int, alpha: np.ndarray) -> np.ndarray:
    """L(alpha) of the model, float64; ``alpha`` in radians (any shape)."""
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
    """Reflectance R(cos i, cos e, alpha) in float64 numpy (broadcasting); 0 where unlit or unseen."""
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
