"""lsdem: native numba level-set DEM for rotating drums.

Importing the package (and its kernels) pins numba's threading layer to
OpenMP (unless the user chose a layer through NUMBA_THREADING_LAYER): with Debian's libtbb, numba's
default TBB layer leaks ~7 kB and slows every later parallel call, so a run
gets slower by the step (13 us to 565 us per call within 12,000 calls).

OpenMP threads spin briefly between the parallel regions of a step and then
sleep (GOMP_SPINCOUNT = 30000, unless OMP_WAIT_POLICY or GOMP_SPINCOUNT are
set): with passive waiting 2 threads are slower than one, and pure spinning
starves other work on a loaded 2-core machine (bench/RESULTS.md).
"""

import os

if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
    os.environ["GOMP_SPINCOUNT"] = "30000"

# read by numba when it is first imported; lsdem.kernels._jit also sets it on an
# already imported numba (the package itself must not import numba: lsdem.case does not)
os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

__version__ = "0.1.0"
