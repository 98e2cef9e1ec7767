"""Warp kernels of :mod:`spcwarp.shape`."""
