"""Warp kernels of :mod:`spcwarp.core`."""
