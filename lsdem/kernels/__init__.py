"""Numba kernels of the solver. Every module here imports only numpy and numba."""
