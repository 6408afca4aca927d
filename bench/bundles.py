"""The cost of handing a kernel its arrays: loose, in a namedtuple, or in a structref.

The loop's kernels take named bundles (lsdem/kernels/bundles.py). This times a call of a small
non-inlined kernel that reads one element of each of 24 arrays, called 10^6 times from a
compiled loop, with the arrays passed (a) one by one, (b) as one namedtuple, (c) as one
numba structref (a pointer to a reference-counted struct). Prints ns per call::

    python bench/bundles.py
"""

import time
from collections import namedtuple

import numba
import numpy as np
from numba.core import types
from numba.experimental import structref

COUNT = 24
CALLS = 1_000_000
NAMES = [f"a{k}" for k in range(COUNT)]
Bundle = namedtuple("Bundle", NAMES)


@structref.register
class _BundleType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(kind)) for name, kind in fields)


class StructBundle(structref.StructRefProxy):
    pass


structref.define_proxy(StructBundle, _BundleType, NAMES)

_args = ", ".join(NAMES)
_sum = " + ".join(f"{n}[k]" for n in NAMES)
_sum_of = " + ".join(f"b.{n}[k]" for n in NAMES)
namespace = {"numba": numba}
exec(f"""
@numba.njit(inline="never")
def loose({_args}, k):
    return {_sum}

@numba.njit(inline="never")
def bundled(b, k):
    return {_sum_of}

@numba.njit
def drive_loose({_args}, calls):
    total = 0.0
    for c in range(calls):
        total += loose({_args}, c % 8)
    return total

@numba.njit
def drive_bundled(b, calls):
    total = 0.0
    for c in range(calls):
        total += bundled(b, c % 8)
    return total
""", namespace)


def best(function, *args, repeats=5):
    function(*args[:-1], 10)  # compile
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function(*args)
        times.append(time.perf_counter() - start)
    return min(times) / args[-1] * 1e9


def main():
    arrays = [np.arange(8, dtype=np.float64) + k for k in range(COUNT)]
    loose_ns = best(namespace["drive_loose"], *arrays, CALLS)
    tuple_ns = best(namespace["drive_bundled"], Bundle(*arrays), CALLS)
    struct_ns = best(namespace["drive_bundled"], StructBundle(*arrays), CALLS)
    print(f"a call reading one element of each of {COUNT} arrays (best of 5, {CALLS:.0e} calls), ns per call:")
    print(f"  loose arrays  {loose_ns:7.1f}")
    print(f"  namedtuple    {tuple_ns:7.1f}")
    print(f"  structref     {struct_ns:7.1f}")


if __name__ == "__main__":
    main()
