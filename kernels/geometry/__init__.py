"""Warp kernels of :mod:`spcwarp.geometry`."""
