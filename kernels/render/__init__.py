"""Warp kernels of :mod:`spcwarp.render`."""
