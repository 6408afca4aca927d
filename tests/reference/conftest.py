"""Make tests/reference/refharness.py importable (the helpers of these tests)."""

import sys
from pathlib import Path

import pytest

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

from refharness import engines_installed, liggghts_installed, yade_installed  # noqa: E402,F401  (session fixtures)
