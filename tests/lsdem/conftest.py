"""Shared fixtures of the solver tests."""

import numba
import pytest


@pytest.fixture(scope="module")
def single_thread():
    """Run a module on one numba thread: tiny systems pay ~20 us per parallel launch on
    two threads (four launches a step), which dominates systems of a few bodies."""
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(previous)
