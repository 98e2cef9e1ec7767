"""Warp kernels of :mod:`spcwarp.scene`."""
