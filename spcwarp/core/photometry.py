"""Photometric models by name, the float64 numpy reference, and the Warp launch (docs/method.md section 3).

The Warp implementation in :mod:`spcwarp.kernels.core.photometry` is the one the renderer and the solver
both call; :func:`reflectance_reference` is the same formula in float64 numpy, used as the oracle.
"""

from __future__ import annotations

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
    """Kernel id of a photometric model name; raises ``ValueError`` listing the known names.

    Examples
    --------
    >>> from spcwarp.core.photometry import model_id
    >>> model_id("gaskell"), model_id("Lunar_Lambert")
    (0, 3)
    >>> model_id("hapke")
    Traceback (most recent call last):
    ...
    spcwarp.core.errors.SpcwarpError: unknown photometric model 'hapke'; known: gaskell, lambert, ...
    """
    key = str(name).strip().lower().replace("_", "-")
    if key not in MODELS:
        raise SpcwarpError(f"unknown photometric model {name!r}; known: {', '.join(MODELS)}")
    return MODELS[key]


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

    References
    ----------
    Gaskell et al. (2008), Eq. 4 (``"gaskell"``: R = (1 - L) mu0 + L mu0 / (mu0 + mu),
    L = exp(-alpha / 60 deg)).

    Examples
    --------
    >>> import numpy as np
    >>> import warp as wp
    >>> from spcwarp.core.photometry import reflectance
    >>> from spcwarp.core.runtime import init
    >>> init()
    >>> def f32(*values):
    ...     return wp.array(np.array(values, np.float32), dtype=float, device="cpu")
    >>> out = reflectance("gaskell", f32(1.0, 0.5, -0.2), f32(1.0, 1.0, 1.0), f32(0.0, 0.0, 0.0))
    >>> np.round(out.numpy().astype(float), 4).tolist()  # (R, dR/dmu0, dR/dmu); 0 where unlit
    [[0.5, 0.25, -0.25], [0.3333, 0.4444, -0.2222], [0.0, 0.0, 0.0]]
    """
    init()
    mid = model_id(model) if isinstance(model, str) else int(model)
    out = wp.empty(mu0.shape[0], dtype=wp.vec3, device=mu0.device)
    wp.launch(
        kphot.reflectance_kernel, dim=mu0.shape[0], inputs=[mid, mu0, mu, alpha, out], device=mu0.device
    )
    return out
