"""Compilation flags shared by every kernel.

No fastmath: results must match the naive twins to round-off and be
reproducible bit for bit. ``error_model="numpy"`` avoids Python-style
division checks in the inner loops (a zero division gives inf/nan, which the
divergence checks catch).
"""

import numba
from numba import njit

# OpenMP unless the user chose a layer (see lsdem/__init__.py for why not TBB)
if numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER = "omp"

FLAGS = dict(cache=True, nogil=True, error_model="numpy")
PARALLEL_FLAGS = dict(FLAGS, parallel=True)


def kernel(function):
    return njit(**FLAGS)(function)


def parallel_kernel(function):
    return njit(**PARALLEL_FLAGS)(function)
