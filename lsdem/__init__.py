"""lsdem: native numba level-set DEM for rotating drums (solver to come; see the open issues)."""

__version__ = "0.1.0"
