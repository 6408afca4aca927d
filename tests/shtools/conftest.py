"""Fixtures of the shtools tests."""

import pytest

import vcctl_table


@pytest.fixture(scope="session")
def geometry_table(vcctl_dir):
    """Garboczi's geometry table, {file name: {column: printed text}} (tests/vcctl_table.py)."""
    path = vcctl_dir / vcctl_table.TABLE_NAME
    if not path.is_file():
        pytest.fail(f"geometry table {path} is missing", pytrace=False)
    return vcctl_table.read_geometry_table(path)
