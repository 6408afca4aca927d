"""ParticleTemplate: everything the solver needs about one particle shape.

A template lives in the particle's principal frame with the centroid at the
origin (DESIGN.md §3): mesh, level-set grid, surface nodes with their area
shares and outward normals, mass properties per unit density, and the source
shape it came from. The map from the body frame to the frame the shape was
defined in is ``x_shape = rotation @ x_body + centroid``.

Templates are immutable, carry a content hash over every array and scalar,
and round-trip through HDF5 losslessly (``save`` / ``load``).
"""

import hashlib
import json
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from . import harmonics, levelset, massprops, mesh as meshes, nodes as surface
from .atomic import replacing
from .errors import ShapeError, ShapeFileError
from .shape import Ellipsoid, SHShape

FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class ParticleTemplate:
    """One particle shape, body frame, SI units (arrays read-only).

    name, source : labels (source describes where the shape came from).
    shape : the SHShape or Ellipsoid it was built from (its own frame).
    centroid (3,), rotation (3, 3) : body -> shape frame, x_s = R x_b + c.
    volume (m^3), surface_area (m^2), principal_moments (3,) m^5 per unit
        density, ascending; the inertia in the body frame is diag(principal_moments).
    bounding_radius (m) : largest distance from the centroid to the surface.
    vertices (V, 3), faces (F, 3) : closed surface mesh.
    grid : LevelSetGrid (phi < 0 inside).
    nodes (K, 3), node_areas (K,), node_normals (K, 3) : surface nodes,
        their area shares (summing to surface_area) and outward unit normals.
    """

    name: str
    source: str
    shape: object
    centroid: np.ndarray
    rotation: np.ndarray
    volume: float
    surface_area: float
    principal_moments: np.ndarray
    bounding_radius: float
    vertices: np.ndarray
    faces: np.ndarray
    grid: levelset.LevelSetGrid
    nodes: np.ndarray
    node_areas: np.ndarray
    node_normals: np.ndarray
    build: dict = field(default_factory=dict)

    def __post_init__(self):
        for item in fields(self):
            value = getattr(self, item.name)
            if isinstance(value, np.ndarray):
                value = np.ascontiguousarray(value)
                value.setflags(write=False)
                object.__setattr__(self, item.name, value)

    @property
    def equivalent_diameter(self):
        return float((6.0 * self.volume / np.pi) ** (1.0 / 3.0))

    @property
    def equivalent_radius(self):
        return 0.5 * self.equivalent_diameter

    @property
    def sphericity(self):
        return float(np.pi ** (1.0 / 3.0) * (6.0 * self.volume) ** (2.0 / 3.0) / self.surface_area)

    @property
    def degree(self):
        return self.shape.degree

    @property
    def is_sphere(self):
        """True for an exact sphere (degree 0), which the solver treats analytically."""
        return isinstance(self.shape, SHShape) and self.shape.degree == 0

    @property
    def content_hash(self):
        """sha256 over every array and scalar that defines the template."""
        digest = hashlib.sha256()
        for key, value in _hashed_items(self):
            digest.update(key.encode())
            if isinstance(value, np.ndarray):
                digest.update(str(value.dtype).encode() + str(value.shape).encode())
                digest.update(np.ascontiguousarray(value).tobytes())
            else:
                digest.update(repr(value).encode())
        return digest.hexdigest()

    def mesh(self):
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def summary(self):
        """Plain-data description (SI units), e.g. for JSON output."""
        return {
            "name": self.name,
            "source": self.source,
            "degree": self.degree,
            "volume": self.volume,
            "surface_area": self.surface_area,
            "sphericity": self.sphericity,
            "equivalent_diameter": self.equivalent_diameter,
            "principal_moments": self.principal_moments.tolist(),
            "bounding_radius": self.bounding_radius,
            "grid_shape": list(self.grid.shape),
            "grid_spacing": self.grid.spacing,
            "nodes": len(self.nodes),
            "mesh_vertices": len(self.vertices),
            "content_hash": self.content_hash,
        }


def _hashed_items(template):
    yield "name", template.name
    yield "source", template.source
    yield "shape", _shape_record(template.shape)[0]
    for key, value in _shape_record(template.shape)[1].items():
        yield "shape." + key, value
    for key in ("centroid", "rotation", "volume", "surface_area", "principal_moments", "bounding_radius",
                "vertices", "faces", "nodes", "node_areas", "node_normals"):
        yield key, getattr(template, key)
    yield "grid.origin", template.grid.origin
    yield "grid.spacing", template.grid.spacing
    yield "grid.values", template.grid.values


def _shape_record(shape):
    if isinstance(shape, SHShape):
        return "sh", {"coefficients": shape.coeffs}
    if isinstance(shape, Ellipsoid):
        return "ellipsoid", {"semi_axes": np.array([shape.a, shape.b, shape.c])}
    raise TypeError(f"cannot store shape of type {type(shape).__name__}")


def _to_body(points, centroid, rotation):
    return (np.asarray(points) - centroid) @ rotation


def _to_shape_frame(points, centroid, rotation):
    return np.asarray(points) @ rotation.T + centroid


def _radial_projector(shape, centroid, rotation):
    """Map body-frame points onto the exact surface along rays from the shape's origin."""

    def project(points):
        q = _to_shape_frame(points, centroid, rotation)
        theta, phi = harmonics.angles(q)
        on_surface = shape.radius(theta, phi)[..., None] * harmonics.directions(theta, phi)
        return _to_body(on_surface, centroid, rotation)

    return project


def outward_normals(shape, body_points, centroid, rotation):
    """Unit outward normals (K, 3) of the exact surface of ``shape`` at body-frame surface points
    (K, 3) m, the body frame being x_shape = rotation @ x_body + centroid (m). Used for the
    template nodes and for shtools.multisphere's star bodies."""
    q = _to_shape_frame(body_points, centroid, rotation)
    theta, phi = harmonics.angles(q)
    r, r_t, r_p = shape.radius(theta, phi, derivatives=True)
    st, ct, sp, cp = np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi)
    u = np.stack([st * cp, st * sp, ct], axis=-1)
    e_theta = np.stack([ct * cp, ct * sp, -st], axis=-1)
    e_phi = np.stack([-sp, cp, np.zeros_like(sp)], axis=-1)
    # x_theta x x_phi is parallel to r u - r_theta e_theta - (r_phi / sin theta) e_phi
    n = r[:, None] * u - r_t[:, None] * e_theta - (r_p / np.maximum(st, 1e-300))[:, None] * e_phi
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n @ rotation  # shape frame -> body frame (R^T n, row vectors)


def build_template(shape, name=None, source=None, diameter=None, mesh_level=meshes.DEFAULT_LEVEL,
                   spacing=None, cells_per_diameter=levelset.DEFAULT_CELLS_PER_DIAMETER,
                   node_count=surface.DEFAULT_NODE_COUNT, distance_mesh_level=levelset.DISTANCE_MESH_LEVEL,
                   sign="star", padding=levelset.MIN_PADDING):
    """Build a ParticleTemplate from a star-shaped Shape.

    diameter : scale the shape to this volume-equivalent diameter (m) first.
    spacing : grid spacing d0 (m); default equivalent diameter / cells_per_diameter.
    sign : "star" (exact |q| < r test) or "ray" (odd-even ray test on the mesh).
    """
    radius_range = np.array(shape.check_star_shaped())
    props = massprops.quadrature_properties(shape)
    if diameter is not None:
        factor = diameter / props.equivalent_diameter
        shape, props, radius_range = shape.scaled(factor), props.scaled(factor), radius_range * factor
    if spacing is None:
        if not cells_per_diameter > 0:
            raise ShapeError(f"cells_per_diameter must be positive, got {cells_per_diameter}")
        spacing = props.equivalent_diameter / cells_per_diameter
    if not spacing > 0:
        raise ShapeError(f"grid spacing must be positive, got {spacing}")
    if sign not in ("star", "ray"):
        raise ShapeError(f"sign method must be 'star' or 'ray', got {sign!r}")
    centroid, rotation = props.centroid, props.principal_axes

    display = meshes.radial_mesh(shape, mesh_level)
    fine = meshes.radial_mesh(shape, distance_mesh_level) if distance_mesh_level != mesh_level else display
    fine_body = _to_body(fine.vertices, centroid, rotation)
    inside = None
    if sign == "star":
        def inside(points):
            return levelset.star_inside(shape, _to_shape_frame(points, centroid, rotation), radius_range)
    grid = levelset.build_levelset(fine_body, np.asarray(fine.faces), spacing, inside, padding)

    project = _radial_projector(shape, centroid, rotation)
    node_xyz, node_areas = surface.surface_nodes(fine_body, np.asarray(fine.faces), node_count, project,
                                                 total_area=props.surface_area)
    normals = outward_normals(shape, node_xyz, centroid, rotation)
    return ParticleTemplate(
        name=name or getattr(shape, "name", "particle"),
        source=source or shape.describe(),
        shape=shape,
        centroid=centroid,
        rotation=rotation,
        volume=props.volume,
        surface_area=props.surface_area,
        principal_moments=props.principal_moments,
        bounding_radius=props.bounding_radius,
        vertices=_to_body(display.vertices, centroid, rotation),
        faces=np.asarray(display.faces, dtype=np.int64),
        grid=grid,
        nodes=node_xyz,
        node_areas=node_areas,
        node_normals=normals,
        build={"mesh_level": mesh_level, "distance_mesh_level": distance_mesh_level,
               "cells_per_diameter": props.equivalent_diameter / spacing, "sign": sign, "padding": padding},
    )


def save(template, path):
    """Write ``template`` to an HDF5 file, atomically (temporary name, then rename)."""
    import h5py

    path = Path(path)
    kind, record = _shape_record(template.shape)
    with replacing(path, path.with_name(f".{path.name}.tmp")) as tmp, h5py.File(tmp, "w") as h5:
        h5.attrs["format"] = "lsdem-particle-template"
        h5.attrs["format_version"] = FORMAT_VERSION
        h5.attrs["name"] = template.name
        h5.attrs["source"] = template.source
        h5.attrs["content_hash"] = template.content_hash
        h5.attrs["build"] = json.dumps(template.build)
        group = h5.create_group("shape")
        group.attrs["kind"] = kind
        group.attrs["name"] = template.shape.name
        for key, value in record.items():
            group.create_dataset(key, data=value)
        for key in ("centroid", "rotation", "principal_moments", "vertices", "faces", "nodes",
                    "node_areas", "node_normals"):
            h5.create_dataset(key, data=getattr(template, key))
        for key in ("volume", "surface_area", "bounding_radius"):
            h5.attrs[key] = getattr(template, key)
        grid = h5.create_group("grid")
        grid.create_dataset("values", data=template.grid.values, compression="gzip", shuffle=True)
        grid.create_dataset("origin", data=template.grid.origin)
        grid.attrs["spacing"] = template.grid.spacing


def _one_line(error):
    return " ".join(str(error).split())


def load(path):
    """Read a template written by ``save``; checks the format and the content hash."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise ShapeFileError(path, "no such file" if not path.exists() else "not a file")
    try:
        h5 = h5py.File(path, "r")
    except (OSError, ValueError) as error:
        raise ShapeFileError(path, f"not a readable HDF5 template ({_one_line(error)})") from None
    try:
        with h5:
            if h5.attrs.get("format") != "lsdem-particle-template":
                raise ShapeFileError(path, "not a particle template (missing format attribute)")
            version = int(h5.attrs.get("format_version", -1))
            if version != FORMAT_VERSION:
                raise ShapeFileError(path, f"template format version {version}, this build reads {FORMAT_VERSION}")
            group = h5["shape"]
            kind = group.attrs["kind"]
            if kind == "sh":
                shape = SHShape(group["coefficients"][()], str(group.attrs["name"]))
            elif kind == "ellipsoid":
                a, b, c = group["semi_axes"][()]
                shape = Ellipsoid(float(a), float(b), float(c), str(group.attrs["name"]))
            else:
                raise ShapeFileError(path, f"unknown shape kind {kind!r}")
            grid = levelset.LevelSetGrid(h5["grid/origin"][()], float(h5["grid"].attrs["spacing"]),
                                         h5["grid/values"][()])
            template = ParticleTemplate(
                name=str(h5.attrs["name"]),
                source=str(h5.attrs["source"]),
                shape=shape,
                centroid=h5["centroid"][()],
                rotation=h5["rotation"][()],
                volume=float(h5.attrs["volume"]),
                surface_area=float(h5.attrs["surface_area"]),
                principal_moments=h5["principal_moments"][()],
                bounding_radius=float(h5.attrs["bounding_radius"]),
                vertices=h5["vertices"][()],
                faces=h5["faces"][()],
                grid=grid,
                nodes=h5["nodes"][()],
                node_areas=h5["node_areas"][()],
                node_normals=h5["node_normals"][()],
                build=json.loads(h5.attrs["build"]),
            )
            stored = str(h5.attrs["content_hash"])
    except ShapeFileError:
        raise
    except KeyError as error:
        raise ShapeFileError(path, f"incomplete template: missing {_one_line(error)}") from None
    except (OSError, ValueError, TypeError, RuntimeError, AttributeError, IndexError) as error:
        # a damaged file: unreadable chunks, wrong shapes or types where arrays should be
        raise ShapeFileError(path, f"corrupt template ({type(error).__name__}: {_one_line(error)})") from None
    if template.content_hash != stored:
        raise ShapeFileError(path, "content hash mismatch: the template file is corrupted")
    return template
