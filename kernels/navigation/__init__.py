"""Warp kernels of spcwarp.navigation (mirrors spcwarp/navigation/)."""
