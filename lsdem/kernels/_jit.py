"""Compilation flags shared by every kernel.

No fastmath: results must match the naive twins to round-off and be
reproducible bit for bit. ``error_model="numpy"`` avoids Python-style
division checks in the inner loops (a zero division gives inf/nan, which the
divergence checks catch).
"""

import hashlib
import os
from pathlib import Path

import numba
from numba import njit


def _drop_stale_cache():
    """Delete numba's cache of these kernels when any kernel source changed.

    numba keys a cached function on its own file only: step.py's compiled
    ``advance`` keeps the old narrow phase inlined after narrowphase.py
    changes (a stale cache would silently run the previous contact code).
    A hash of every kernel source is kept beside the cache; a mismatch
    clears the cache so everything recompiles together.
    """
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for source in sorted(here.glob("*.py")):
        digest.update(source.name.encode() + b"\0" + source.read_bytes())
    cache = here / "__pycache__"
    stamp = cache / "kernel-sources.sha256"
    try:
        if stamp.read_text() == digest.hexdigest():
            return
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for stale in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
            stale.unlink(missing_ok=True)
        tmp = stamp.with_name(f"{stamp.name}.{os.getpid()}.tmp")
        tmp.write_text(digest.hexdigest())
        os.replace(tmp, stamp)
    except OSError:  # a read-only install: numba then caches elsewhere or not at all
        pass


_drop_stale_cache()

# OpenMP unless the user chose a layer (see lsdem/__init__.py for why not TBB)
if numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER = "omp"

FLAGS = dict(cache=True, nogil=True, error_model="numpy")
PARALLEL_FLAGS = dict(FLAGS, parallel=True)


def kernel(function):
    """A kernel that allocates nothing: compiled without numba's reference counting (NRT).

    With NRT every array argument of a call, and every view such as ``x[i]``, is an atomic
    increment and decrement of the array's reference count: ~12 ns per array, so a pair's
    chain of calls with ~150 array arguments would cost ~1 us, and two threads that count
    references to the same arrays would fight over those cache lines. Such a kernel cannot
    create arrays (numba says "Only accept returning of array passed into the
    function as argument"): scratch comes from the caller, and kernels that allocate are
    ``allocating_kernel``s.
    """
    return njit(_nrt=False, **FLAGS)(function)


def allocating_kernel(function):
    """A kernel that creates arrays (pair lists, caches, results for Python): with NRT.
    Callees inherit their caller's NRT flag unless they set their own, so this sets it."""
    return njit(_nrt=True, **FLAGS)(function)


def inline_kernel(function):
    """A kernel inlined into its callers at numba's IR level (it then shares its caller's
    NRT flag): for small helpers called per bin or per node, where the call itself would
    cost as much as the helper's work."""
    return njit(inline="always", **FLAGS)(function)


def parallel_kernel(function):
    """A kernel with prange loops. It keeps NRT (the loops' reductions allocate); the work
    inside its loops is done by ``kernel``s."""
    return njit(**PARALLEL_FLAGS)(function)
