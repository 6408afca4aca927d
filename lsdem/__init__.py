"""lsdem: native numba level-set DEM for rotating drums.

Importing the package pins numba's threading layer to OpenMP with passive
waiting (unless the user chose otherwise through the environment): with
Debian's libtbb, numba's default TBB layer leaked ~7 kB and slowed every
later parallel call, so a run got slower by the step (measured: 13 us to
565 us per call within 12,000 calls). Busy-waiting OpenMP threads are as bad
on a loaded 2-core machine.
"""

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba  # noqa: E402

if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "omp"

__version__ = "0.1.0"
