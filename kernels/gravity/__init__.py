"""Warp kernels of :mod:`spcwarp.gravity`."""
