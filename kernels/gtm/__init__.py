"""Warp kernels of spcwarp.gtm (mirrors spcwarp/gtm/)."""
