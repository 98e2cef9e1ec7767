"""spcwarp: stereophotoclinometry with NVIDIA Warp kernels on CPU and CUDA.

Host code lives in ``spcwarp``, one subpackage per domain (``core`` types, ``io`` file formats,
``shape``, ``scene``, ``render``, ``lmap``, ``gravity``, ``viz`` figures, ``bench``, ``cli``); Warp
device code lives in ``spcwarp.kernels`` (the top-level ``kernels/`` folder of the source tree), which
mirrors it: the kernels of ``spcwarp/X/y.py`` are in ``kernels/X/y.py``. ``docs/architecture.md``
describes the layers.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

__version__ = "0.1.0"


def _source_kernels() -> None:
    """In a source checkout, make ``spcwarp.kernels`` the checkout's ``kernels/`` folder.

    An installed spcwarp has ``spcwarp/kernels`` inside the package and needs nothing; from a source
    tree (``pytest`` from the repository root, ``python -c "import spcwarp.kernels"``, an editable
    install) the sibling ``kernels/`` folder is registered as that package.
    """
    here = Path(__file__).resolve().parent
    src = here.parent / "kernels"
    if "spcwarp.kernels" in sys.modules or (here / "kernels").is_dir():
        return
    if not ((src / "__init__.py").is_file() and (here.parent / "pyproject.toml").is_file()):
        return
    spec = importlib.util.spec_from_file_location(
        "spcwarp.kernels", src / "__init__.py", submodule_search_locations=[str(src)]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["spcwarp.kernels"] = module
    spec.loader.exec_module(module)
    globals()["kernels"] = module


_source_kernels()
