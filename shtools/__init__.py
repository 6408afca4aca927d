"""shtools: spherical-harmonic particle shapes for level-set DEM.

A_nm files and analytic specs -> ``Shape`` -> geometry and mass properties,
watertight meshes, signed-distance level-set grids, surface nodes -> an
immutable ``ParticleTemplate`` saved to HDF5. See ``shtools --help``.
"""

from .errors import ShapeError, ShapeFileError
from .io import load_shape, read_anm, read_spec, write_anm
from .massprops import MassProperties, mesh_properties, quadrature_properties
from .shape import Ellipsoid, SHShape, Shape, sphere
from .template import ParticleTemplate, build_template, load as load_template, save as save_template

__version__ = "0.1.0"

__all__ = [
    "Ellipsoid", "MassProperties", "ParticleTemplate", "SHShape", "Shape", "ShapeError", "ShapeFileError",
    "build_template", "load_shape", "load_template", "mesh_properties", "quadrature_properties", "read_anm",
    "read_spec", "save_template", "sphere", "write_anm",
]
