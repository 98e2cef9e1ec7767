"""spcwarp: stereophotoclinometry with NVIDIA Warp kernels on CPU and CUDA.

Host code lives in ``spcwarp`` (data types, file I/O, stages, CLI); Warp device code lives in
``spcwarp.kernels`` (the top-level ``kernels/`` folder of the source tree). Every stage has one host
module here and its kernels in the module of the same name under ``spcwarp.kernels``.
"""

__version__ = "0.1.0"
