"""Warp device code of spcwarp, one module per stage (installed as ``spcwarp.kernels``).

Kernel modules import only warp, numpy and each other: never host code from ``spcwarp``.
"""
