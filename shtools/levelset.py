"""Signed-distance level-set grids of particles (Section 2.2) and their interpolation.

The grid is regular with spacing d0 in the particle's principal (body) frame,
phi < 0 inside, phi = 0 on the surface, phi > 0 outside, and at least two
cells of padding beyond the surface on every side.

phi = sign * distance, where
* the sign comes from an exact inside test: for a star shape |q| < r(theta, phi)
  with q the point in the frame of the expansion (method "star"); the paper's
  odd-even ray test against a closed mesh is the general path ("ray");
* the distance is the exact point-to-triangle distance to a fine radial mesh,
  computed by libigl's AABB tree (``igl.point_mesh_squared_distance``), which
  does tens of thousands of points per second where trimesh's
  ``proximity.signed_distance`` does hundreds (and returns the opposite sign).
"""

from dataclasses import dataclass

import numpy as np

from . import harmonics, kernels

DEFAULT_CELLS_PER_DIAMETER = 30
DISTANCE_MESH_LEVEL = 6  # 40962 vertices: the mesh sag is ~1e-3 d0 at 30 cells per diameter
MIN_PADDING = 2


@dataclass(frozen=True, eq=False)
class LevelSetGrid:
    """phi sampled at ``origin + spacing * (i, j, k)``, body frame, metres.

    origin (3,), spacing d0 (scalar), values (nx, ny, nz) float64.
    """

    origin: np.ndarray
    spacing: float
    values: np.ndarray

    def __post_init__(self):
        values = np.ascontiguousarray(self.values, dtype=np.float64)
        if values.ndim != 3 or min(values.shape) < 2:
            raise ValueError(f"level-set values must be a 3-D array with >= 2 nodes per axis, got {values.shape}")
        if not self.spacing > 0:
            raise ValueError("grid spacing must be positive")
        values.setflags(write=False)
        origin = np.array(self.origin, dtype=float).reshape(3)
        origin.setflags(write=False)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "spacing", float(self.spacing))

    @property
    def shape(self):
        return self.values.shape

    @property
    def upper(self):
        """Position of the last grid node (3,)."""
        return self.origin + self.spacing * (np.array(self.shape) - 1)

    def axes(self):
        """Node coordinates along x, y and z."""
        return tuple(self.origin[a] + self.spacing * np.arange(self.shape[a]) for a in range(3))

    def points(self):
        """All node positions, (nx, ny, nz, 3)."""
        return np.stack(np.meshgrid(*self.axes(), indexing="ij"), axis=-1)

    def interpolate(self, points):
        """Trilinear phi and grad(phi) at points (..., 3), Eqs. (5)-(9).

        Returns (phi (...,), gradient (..., 3)) in m and m/m; points outside
        the grid get phi = nan and gradient = nan.
        """
        points = np.asarray(points, dtype=float)
        flat = points.reshape(-1, 3)
        local = (flat - self.origin) / self.spacing  # Eq. (5)
        n = np.array(self.shape)
        outside = np.any((local < 0) | (local > n - 1), axis=1)
        cell = np.clip(np.floor(local).astype(np.int64), 0, n - 2)
        f = local - cell
        phi = np.zeros(len(flat))
        grad = np.zeros((len(flat), 3))
        for a in (0, 1):
            wx = (1 - a) * (1 - f[:, 0]) + a * f[:, 0]
            for b in (0, 1):
                wy = (1 - b) * (1 - f[:, 1]) + b * f[:, 1]
                for c in (0, 1):
                    wz = (1 - c) * (1 - f[:, 2]) + c * f[:, 2]
                    corner = self.values[cell[:, 0] + a, cell[:, 1] + b, cell[:, 2] + c]
                    phi += corner * wx * wy * wz                      # Eq. (6)
                    grad[:, 0] += corner * (2 * a - 1) * wy * wz      # Eq. (7)
                    grad[:, 1] += corner * wx * (2 * b - 1) * wz      # Eq. (8)
                    grad[:, 2] += corner * wx * wy * (2 * c - 1)      # Eq. (9)
        grad /= self.spacing  # Eqs. (7)-(9) differentiate in cell units
        phi[outside] = np.nan
        grad[outside] = np.nan
        return phi.reshape(points.shape[:-1]), grad.reshape(points.shape)

    def gradient_magnitude(self):
        """|grad phi| by central differences at interior nodes, (nx-2, ny-2, nz-2)."""
        v = self.values
        h = 2 * self.spacing
        gx = (v[2:, 1:-1, 1:-1] - v[:-2, 1:-1, 1:-1]) / h
        gy = (v[1:-1, 2:, 1:-1] - v[1:-1, :-2, 1:-1]) / h
        gz = (v[1:-1, 1:-1, 2:] - v[1:-1, 1:-1, :-2]) / h
        return np.sqrt(gx**2 + gy**2 + gz**2)


def grid_axes(lower, upper, spacing, padding=MIN_PADDING):
    """Node coordinates covering [lower, upper] with ``padding`` cells beyond it, centred."""
    if padding < MIN_PADDING:
        raise ValueError(f"padding must be at least {MIN_PADDING} cells")
    axes = []
    for lo, hi in zip(lower, upper):
        cells = int(np.ceil((hi - lo) / spacing)) + 2 * padding
        centre = 0.5 * (lo + hi)
        start = centre - 0.5 * cells * spacing
        axes.append(start + spacing * np.arange(cells + 1))
    return axes


def star_inside(shape, points_in_shape_frame, radius_range=None):
    """Exact inside test of a star shape: |q| < r(theta(q), phi(q)); (...,) bool.

    radius_range : optional (r_min, r_max) bounds of r over the sphere; points
        nearer than r_min or farther than r_max are decided without evaluating r.
    """
    q = np.asarray(points_in_shape_frame, dtype=float)
    distance = np.linalg.norm(q, axis=-1)
    if radius_range is None:
        theta, phi = harmonics.angles(q)
        return distance < shape.radius(theta, phi)
    r_min, r_max = radius_range
    inside = distance < r_min
    undecided = (distance >= r_min) & (distance <= r_max)
    theta, phi = harmonics.angles(q[undecided])
    inside[undecided] = distance[undecided] < shape.radius(theta, phi)
    return inside


def ray_inside(vertices, faces, axes):
    """Odd-even ray test of every node of a grid against a closed mesh, (nx, ny, nz) bool.

    The rays run along +z through each (x, y) column; the columns are shifted by
    an irrational 1e-7 of a cell so that no ray meets a mesh edge or vertex
    exactly (the answer can only change for points within that distance of
    the surface, where phi is ~0 anyway).
    """
    xs, ys, zs = (np.ascontiguousarray(a, dtype=float) for a in axes)
    h = xs[1] - xs[0]
    inside = np.zeros((len(xs), len(ys), len(zs)), dtype=np.bool_)
    kernels.ray_parity_inside(np.ascontiguousarray(vertices, dtype=float),
                              np.ascontiguousarray(faces, dtype=np.int64),
                              xs + 1e-7 * h * 0.6180339887498949, ys + 1e-7 * h * 0.41421356237309503,
                              zs, inside)
    return inside


def mesh_distance(points, vertices, faces):
    """Unsigned distance (m) from points (P, 3) to a triangle mesh, exact per triangle (libigl)."""
    import igl

    squared, _, _ = igl.point_mesh_squared_distance(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(faces, dtype=np.int64),
    )
    return np.sqrt(np.maximum(squared, 0.0))


def build_levelset(body_vertices, faces, spacing, inside=None, padding=MIN_PADDING):
    """Signed-distance grid around a closed mesh given in the body frame.

    body_vertices (V, 3), faces (F, 3): the fine mesh used for distances.
    inside : callable taking node positions (M, 3) in the body frame and
        returning (M,) bool, the exact inside test; None uses the ray test on
        the mesh itself.
    """
    lower = body_vertices.min(axis=0)
    upper = body_vertices.max(axis=0)
    axes = grid_axes(lower, upper, spacing, padding)
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    distance = mesh_distance(points, body_vertices, faces)
    if inside is None:
        is_inside = ray_inside(body_vertices, faces, axes).reshape(-1)
    else:
        is_inside = np.asarray(inside(points), dtype=bool).reshape(-1)
    values = np.where(is_inside, -distance, distance).reshape(tuple(len(a) for a in axes))
    return LevelSetGrid(np.array([a[0] for a in axes]), spacing, values)
