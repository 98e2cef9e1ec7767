"""Benchmark cases run by ``spcwarp bench``, one module per stage."""
