"""Photometric models by name, the float64 numpy reference, and the Warp launch (SPEC.md section 3).

The Warp implementation in :mod:`spcwarp.kernels.core.photometry` is the one the renderer and the solver
both call; :func:`reflectance_reference` is the same formula in float64 numpy, used as the oracle.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from spcwarp.core.errors import SpcwarpError
from spcwarp.core.runtime import init
from spcwarp.kernels.core import photometry as kphot

MODELS: dict[str, int] = {
    "gaskell": 0,
    "lambert": 1,
    "lommel-seeliger": 2,
    "lunar-lambert": 3,
}
"""Photometric model names (as written in scenes, sidecars and the CLI) to kernel model ids."""


def model_id(name: str) -> int:
    """Kernel id of a photometric model name; raises ``ValueError`` listing the known names."""
    key = str(name).strip().lower().replace("_", "-")
    if key not in MODELS:
        raise SpcwarpError(f"unknown photometric model {name!r}; known: {', '.join(MODELS)}")
    return MODELS[key]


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


def reflectance(model: int | str, mu0: wp.array, mu: wp.array, alpha: wp.array) -> wp.array:
    """R and its partials with the Warp kernel, on the device of ``mu0``.

    Parameters
    ----------
    model : int or str
    mu0, mu : wp.array of float32, (n,), cos i and cos e
    alpha : wp.array of float32, (n,), phase angle, radians

    Returns
    -------
    wp.array of vec3, (n,): (R, dR/dmu0, dR/dmu)
    """
    init()
    mid = model_id(model) if isinstance(model, str) else int(model)
    out = wp.empty(mu0.shape[0], dtype=wp.vec3, device=mu0.device)
    wp.launch(
        kphot.reflectance_kernel, dim=mu0.shape[0], inputs=[mid, mu0, mu, alpha, out], device=mu0.device
    )
    return out
