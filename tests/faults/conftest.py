"""Fixtures of the fault-injection tests; the helpers live in faultkit.py beside this file."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import faultkit  # noqa: E402


@pytest.fixture(scope="session")
def tiny_reference(tmp_path_factory):
    """(case path, run folder) of an uninterrupted run of the default tiny case."""
    return faultkit.reference_run(tmp_path_factory.mktemp("reference"))


@pytest.fixture(scope="module")
def one_thread():
    """In-process runs on one numba thread (the subprocess runs get --threads 1 themselves)."""
    import numba

    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(previous)
