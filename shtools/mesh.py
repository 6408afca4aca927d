"""Watertight triangle meshes of star-shaped bodies and their export.

The mesh is a geodesic (icosahedral) sphere whose vertices are moved radially
onto r(theta, phi); since the body is star-shaped the map is a bijection of
the sphere, so the mesh stays closed, manifold and consistently oriented.
"""

from pathlib import Path

import numpy as np
import trimesh

from . import harmonics
from .atomic import replacing

DEFAULT_LEVEL = 5  # 10242 vertices, 20480 faces
EXPORT_FORMATS = ("stl", "ply", "obj", "vtp")


def radial_mesh(shape, level=DEFAULT_LEVEL):
    """Closed mesh of ``shape`` in its own frame; level = icosphere subdivisions."""
    if not 0 <= level <= 9:
        raise ValueError(f"mesh level must be between 0 and 9, got {level}")
    sphere = trimesh.creation.icosphere(subdivisions=level, radius=1.0)
    unit = np.asarray(sphere.vertices, dtype=float)
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    theta, phi = harmonics.angles(unit)
    r = shape.radius(theta, phi)
    return trimesh.Trimesh(vertices=unit * r[:, None], faces=np.asarray(sphere.faces), process=False)


def to_pyvista(mesh):
    import pyvista as pv

    faces = np.hstack([np.full((len(mesh.faces), 1), 3), mesh.faces]).ravel()
    return pv.PolyData(np.asarray(mesh.vertices), faces)


def export(mesh, path):
    """Write ``mesh`` to ``path``; the format follows the suffix (stl, ply, obj, vtp).

    Written to a temporary name in the same folder and renamed, so a failed
    export never leaves a truncated file under the final name.
    """
    path = Path(path)
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in EXPORT_FORMATS:
        raise ValueError(f"unsupported mesh format {suffix!r} (choose from {', '.join(EXPORT_FORMATS)})")
    with replacing(path, path.with_name(f".{path.stem}.tmp.{suffix}")) as tmp:
        if suffix == "vtp":
            to_pyvista(mesh).save(tmp, binary=True)
        else:
            mesh.export(tmp, file_type=suffix)
