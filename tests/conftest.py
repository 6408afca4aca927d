"""Shared fixtures for the whole test tree.

Garboczi's VCCTL particle files are read from the copy the project ships
(``cases/shapes/vcctl/``, MIT), so a fresh clone runs every test; a test that
needs them fails with a clear message when they are missing, nothing is skipped.
tests/shtools/test_vcctl_copy.py holds the copy to its checksums.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

TESTS_DIR = Path(__file__).resolve().parent
REPO_ROOT = TESTS_DIR.parent
VCCTL_DIR = REPO_ROOT / "cases" / "shapes" / "vcctl"

# Make the packages and tests/naive.py importable whatever the import mode
# or the directory pytest was started from.
for _path in (str(REPO_ROOT), str(TESTS_DIR)):
    if _path not in sys.path:
        sys.path.insert(0, _path)


def _require_dir(path, what):
    if not path.is_dir():
        pytest.fail(f"{what} not found at {path}; these tests need it and are not skipped", pytrace=False)
    return path


@pytest.fixture(scope="session")
def vcctl_dir():
    """Garboczi's VCCTL aggregate shapes (A_nm files and the geometry table)."""
    return _require_dir(VCCTL_DIR, "VCCTL data folder")


@pytest.fixture(scope="session")
def vcctl_file(vcctl_dir):
    """A function name -> path of a file in the VCCTL folder; fails clearly if absent."""

    def get(name):
        path = vcctl_dir / name
        if not path.is_file():
            pytest.fail(f"VCCTL data file {path} is missing", pytrace=False)
        return path

    return get


@pytest.fixture
def rng(request):
    """A generator seeded from the test's node id: reproducible, distinct per test."""
    seed = np.frombuffer(request.node.nodeid.encode(), dtype=np.uint8).astype(np.uint64)
    return np.random.default_rng(np.random.SeedSequence(seed.tolist()))


@pytest.fixture(scope="session")
def random_coefficients():
    """The function ``_random_coefficients(rng, degree, decay=1, mean_radius=None)``."""
    return _random_coefficients


def _random_coefficients(rng, degree, decay=1.0, mean_radius=None):
    """Random complex A_nm (m >= 0 storage) obeying the reality condition.

    Entries are standard normal divided by (1 + n)^decay; A_n0 is real. With
    ``mean_radius`` A_00 is set to sqrt(4 pi) * mean_radius so that, for a
    small enough perturbation, the surface is star-shaped.
    """
    a = rng.normal(size=(degree + 1, degree + 1)) + 1j * rng.normal(size=(degree + 1, degree + 1))
    a /= (1.0 + np.arange(degree + 1))[:, None] ** decay
    a = np.tril(a)
    a[:, 0] = a[:, 0].real
    if mean_radius is not None:
        a[0, 0] = np.sqrt(4 * np.pi) * mean_radius
    return a
