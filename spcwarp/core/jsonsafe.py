"""JSON output that is always valid JSON: non-finite numbers become ``null`` and are listed.

``json.dumps`` writes ``NaN`` and ``Infinity``, which are not JSON. :func:`dumps` replaces every
non-finite float (also inside numpy arrays) by ``null`` and, when any was found, adds the top-level key
``"nonfinite"``: the list of their paths (``"records[3].potential"``), so that nothing is lost silently.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def sanitize(obj: Any, path: str = "", found: list[str] | None = None) -> Any:
    """A copy of ``obj`` with numpy types made plain and non-finite floats replaced by None.

    Parameters
    ----------
    obj : JSON-like object (dict, list, tuple, numbers, str, None, numpy arrays and scalars)
    path : str
        Path of ``obj`` within the document (for the report).
    found : list of str, optional
        Receives the paths of the replaced values.

    Examples
    --------
    >>> import numpy as np
    >>> from spcwarp.core.jsonsafe import sanitize
    >>> found = []
    >>> sanitize({"g": np.array([9.8, np.inf]), "n": np.int64(3)}, found=found), found
    ({'g': [9.8, None], 'n': 3}, ['g[1]'])
    """
    if found is None:
        found = []
    if isinstance(obj, dict):
        return {str(k): sanitize(v, f"{path}.{k}" if path else str(k), found) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    if isinstance(obj, (list, tuple)):
        return [sanitize(v, f"{path}[{i}]", found) for i, v in enumerate(obj)]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        found.append(path or "$")
        return None
    return obj


def dumps(obj: Any, **kw: Any) -> str:
    """``json.dumps`` that never writes NaN or Infinity (see the module docstring).

    Examples
    --------
    >>> dumps({"a": [1.0, float("nan")]})
    '{"a": [1.0, null], "nonfinite": ["a[1]"]}'
    """
    found: list[str] = []
    clean = sanitize(obj, "", found)
    if found and isinstance(clean, dict):
        clean["nonfinite"] = found
    return json.dumps(clean, allow_nan=False, **kw)
