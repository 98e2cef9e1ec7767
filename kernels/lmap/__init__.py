"""Warp kernels of :mod:`spcwarp.lmap`."""
