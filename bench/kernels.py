"""Numba kernels of the benchmarks alone (imports only numpy and numba, as lsdem's kernels do)."""

import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=True, nogil=True, error_model="numpy")
def independent_chains(seeds, links):
    """(len(seeds),) one chain of ``links`` dependent square roots and divisions per seed, the seeds
    shared out among the threads: work that needs no memory and no communication, so its speed-up
    on more threads is what the machine itself allows."""
    out = np.empty(seeds.shape[0])
    for i in prange(seeds.shape[0]):
        s = seeds[i]
        for _ in range(links):
            s = np.sqrt(s + 1.0) / (1.0 + 1e-9 * s)
        out[i] = s
    return out
