"""Multisphere (clump) fits: K spheres whose union stands in for a particle.

Two published approaches, written from their papers (no code taken from the
GPL packages CLUMP or ``multisphere``):

* ``"edt"`` - medial balls of a voxelised body. The body is voxelised by its
  exact inside test and ``scipy.ndimage.distance_transform_edt`` gives every
  inside voxel the radius of its inscribed ball. Candidates are the voxels on
  the ridge of that map (no neighbour's distance climbs faster than
  ``RIDGE_SLOPE`` per unit step: a discrete medial set, as in the medial-axis
  clump generators reviewed by Angelidakis et al., 2021). Each candidate
  centre is then moved uphill on the exact distance to the surface mesh,
  within its own voxel, and given that exact distance as radius, so the balls
  are inscribed and not half a voxel off. Spheres are picked by lazy greedy
  coverage: each adds the most body volume not yet covered, counted with
  partial-volume voxel fractions so that gaps thinner than a voxel still
  count; a candidate whose centre lies within ``overlap`` times the radius of
  a chosen sphere is set aside (near-duplicates) until nothing else is left.
* ``"surface"`` - Ferellec & McDowell (2010): from a surface point x with
  outward normal n, grow the sphere with centre x - r n until it touches the
  surface elsewhere. With surface samples y the largest such r is closed-form:
  y is strictly inside exactly when r > |y - x|^2 / (-2 n.(y - x)), so r is
  the smallest of these bounds (no iteration). Seeds are spread over the mesh
  vertices by farthest-point sampling; spheres are picked greedily to cover
  the most surface area, a vertex counting as covered when it lies within
  ``tolerance`` equivalent diameters of a chosen sphere. Once everything is
  covered with spheres still to place, the tolerance is halved and the greedy
  goes on (down to ``MIN_TOLERANCE``), so extra spheres keep tightening the fit.

Frames and units: everything is in metres in the body's principal frame about
its centroid (the frame of a ``ParticleTemplate``), with the principal moments
ascending along x, y, z.

The union's mass properties are integrated on a voxel grid (partial-volume
weights from the union's distance function), not by adding sphere volumes, so
overlaps count once. Its mass is then made equal to the particle's, either by
a density scale (``mass_correction="density"``: the clump material is
``density_scale`` times denser, geometry unchanged) or by scaling every
radius about its centre (``"radii"``: same density, ``radius_scale`` applied).

A clump file (``write_clump`` / ``read_clump``) is text: ``#`` header lines
``# key: value`` (format, shape, method, spheres, mass_correction,
density_scale, radius_scale, units) and one sphere per line ``x y z r`` in
metres, written with repr precision.
"""

import heapq
import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import levelset, massprops
from . import multisphere_kernels as kernels
from .atomic import read_or_raise, replacing, write_text
from .errors import ShapeError, ShapeFileError
from .massprops import MassProperties, principal_frame
from .shape import Shape

METHODS = ("edt", "surface")
MASS_CORRECTIONS = ("density", "radii")
FORMAT = "shtools-clump-xyzr"
DEFAULT_RESOLUTION = 64        # voxels along the longest side of the body's box
DEFAULT_EVAL_RESOLUTION = 96   # the same for the Dice grid of the report
DEFAULT_OVERLAP = 0.1          # "edt": no centre within a tenth of the radius of a chosen sphere
DEFAULT_TOLERANCE = 0.05       # "surface": starting coverage slack, in equivalent diameters
MIN_TOLERANCE = 1e-4           # "surface": the slack is halved down to this once all is covered
DEFAULT_CANDIDATES = 2000      # "surface": seed points grown into spheres
RIM_SAMPLES = 96               # samples per crossing circle of two spheres (surface distance)
MIN_INTEGRATION_RESOLUTION = 128
RIDGE_SLOPE = 0.6              # "edt": candidates where no neighbour's EDT climbs faster than this
REFINE_STEPS = 10              # "edt": uphill steps putting candidate centres on the medial surface


# --------------------------------------------------------------------------
# analytic test bodies (star-shaped about the origin, axis z)
# --------------------------------------------------------------------------

def _cap_radius(a, radius, theta, derivatives):
    """Distance along direction theta from the origin to the far sphere of radius ``radius``
    centred at z = +-a (the one on the ray's side): a|cos| + sqrt(R^2 - a^2 sin^2)."""
    st, ct = np.sin(theta), np.cos(theta)
    root = np.sqrt(np.maximum(radius**2 - a**2 * st**2, 0.0))
    r = a * np.abs(ct) + root
    if not derivatives:
        return r, None
    dr = -a * st * np.sign(ct) - a**2 * st * ct / np.maximum(root, 1e-300)
    return r, dr


def _axisymmetric_properties(pieces, surface_area, bounding_radius):
    """MassProperties (per unit density) of a body of revolution about z, centroid at 0.

    pieces : [(z0, z1, rho2)] with rho2(z) a polynomial (numpy.polynomial
    Polynomial) giving the squared cross-section radius on [z0, z1]. Six-point
    Gauss-Legendre rules integrate these degree-4 integrands exactly.
    """
    nodes, weights = np.polynomial.legendre.leggauss(6)
    volume = izz = ixx = 0.0
    for z0, z1, rho2 in pieces:
        z = 0.5 * (z1 - z0) * nodes + 0.5 * (z1 + z0)
        w = 0.5 * (z1 - z0) * weights
        r2 = rho2(z)
        volume += np.pi * np.sum(w * r2)
        izz += 0.5 * np.pi * np.sum(w * r2**2)                  # disc: m rho^2 / 2
        ixx += np.sum(w * (0.25 * np.pi * r2**2 + np.pi * r2 * z**2))  # disc: m rho^2/4 + m z^2
    inertia = np.diag([ixx, ixx, izz])
    moments, axes = principal_frame(inertia)
    return MassProperties(float(volume), float(surface_area), np.zeros(3), inertia, moments, axes,
                          float(bounding_radius))


class Capsule(Shape):
    """A cylinder of radius ``radius`` and length ``length`` (m) capped by hemispheres; axis z.

    Its total length is length + 2 radius. The body is convex, hence
    star-shaped about its centre, so it works wherever a Shape does (meshes,
    the exact inside test), and ``mass_properties`` gives its exact volume and
    inertia.
    """

    def __init__(self, radius, length, name="capsule"):
        radius, length = float(radius), float(length)
        if not (math.isfinite(radius) and radius > 0):
            raise ShapeError(f"capsule radius must be positive, got {radius}")
        if not (math.isfinite(length) and length >= 0):
            raise ShapeError(f"capsule length must be >= 0, got {length}")
        self.cap_radius, self.length, self.name = radius, length, name

    def radius(self, theta, phi, derivatives=False):
        theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
        a, big_r = 0.5 * self.length, self.cap_radius
        s = np.sin(theta)
        st, ct = np.abs(s), np.cos(theta)
        r_cap, dr_cap = _cap_radius(a, big_r, theta, derivatives)
        # the ray meets the side wall when its height there (R cot theta) is within +-a
        side = big_r * np.abs(ct) <= a * st
        safe = np.maximum(st, 1e-150)  # only used where side is False anyway; squares stay > 0
        r = np.where(side, big_r / safe, r_cap)
        if not derivatives:
            return r
        dr_side = -big_r * ct * np.sign(s) / safe**2
        return r, np.where(side, dr_side, dr_cap), np.zeros_like(r)

    def scaled(self, factor):
        return Capsule(self.cap_radius * factor, self.length * factor, self.name)

    def describe(self):
        return f"{self.name} (radius {self.cap_radius:g} m, length {self.length:g} m)"

    def mass_properties(self):
        """Exact MassProperties per unit density (centroid at the origin)."""
        a, big_r = 0.5 * self.length, self.cap_radius
        poly = np.polynomial.Polynomial
        pieces = [(-a - big_r, -a, poly([big_r**2 - a**2, -2 * a, -1])),  # R^2 - (z + a)^2
                  (-a, a, poly([big_r**2])),
                  (a, a + big_r, poly([big_r**2 - a**2, 2 * a, -1]))]     # R^2 - (z - a)^2
        area = 2 * np.pi * big_r * self.length + 4 * np.pi * big_r**2
        return _axisymmetric_properties(pieces, area, a + big_r)


class Dumbbell(Shape):
    """Two overlapping spheres of radius ``radius`` with centres ``separation`` apart on z (m).

    0 < separation < 2 radius. Each sphere is convex and contains the origin,
    so the union is star-shaped about it; the surface has a concave crease
    where the spheres cross. A two-sphere clump reproduces it exactly.
    """

    def __init__(self, radius, separation, name="dumbbell"):
        radius, separation = float(radius), float(separation)
        if not (math.isfinite(radius) and radius > 0):
            raise ShapeError(f"dumbbell radius must be positive, got {radius}")
        if not (math.isfinite(separation) and 0 < separation < 2 * radius):
            raise ShapeError(f"dumbbell separation must be between 0 and twice the radius, got {separation}")
        self.sphere_radius, self.separation, self.name = radius, separation, name

    def radius(self, theta, phi, derivatives=False):
        theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
        r, dr = _cap_radius(0.5 * self.separation, self.sphere_radius, theta, derivatives)
        return (r, dr, np.zeros_like(r)) if derivatives else r

    def scaled(self, factor):
        return Dumbbell(self.sphere_radius * factor, self.separation * factor, self.name)

    def describe(self):
        return f"{self.name} (radius {self.sphere_radius:g} m, separation {self.separation:g} m)"

    def sphere_centers(self):
        """The two sphere centres (2, 3) in the shape's own frame."""
        c = 0.5 * self.separation
        return np.array([[0.0, 0.0, -c], [0.0, 0.0, c]])

    def mass_properties(self):
        """Exact MassProperties per unit density (centroid at the origin)."""
        c, big_r = 0.5 * self.separation, self.sphere_radius
        poly = np.polynomial.Polynomial
        pieces = [(-c - big_r, 0.0, poly([big_r**2 - c**2, -2 * c, -1])),
                  (0.0, c + big_r, poly([big_r**2 - c**2, 2 * c, -1]))]
        area = 2 * (4 * np.pi * big_r**2 - 2 * np.pi * big_r * (big_r - c))  # less the two inner caps
        return _axisymmetric_properties(pieces, area, c + big_r)


def lens_volume(r1, r2, d):
    """Volume (m^3) of the intersection of two balls of radii r1, r2 with centres d apart."""
    if d >= r1 + r2:
        return 0.0
    if d <= abs(r1 - r2):
        return 4.0 / 3.0 * np.pi * min(r1, r2) ** 3
    return float(np.pi * (r1 + r2 - d) ** 2 * (d**2 + 2 * d * (r1 + r2) - 3 * (r1 - r2) ** 2) / (12 * d))


# --------------------------------------------------------------------------
# the body a clump is fitted to
# --------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Body:
    """What a fit needs of a particle, in its principal frame about the centroid (metres).

    name : label for files and reports.
    volume (m^3); principal_moments (3,) m^5 per unit density, ascending (the
        inertia is diag(principal_moments) in this frame).
    vertices (V, 3), faces (F, 3) : a closed surface mesh with vertices on the
        exact surface; normals (V, 3) exact outward unit normals there;
        areas (V,) each vertex's share of the mesh area (a third of its faces).
    inside : callable, points (M, 3) -> (M,) bool, the exact inside test.
    """

    name: str
    volume: float
    principal_moments: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    inside: object
    source: str = ""

    def __post_init__(self):
        for key in ("principal_moments", "vertices", "faces", "normals", "areas"):
            value = np.ascontiguousarray(getattr(self, key))
            value.setflags(write=False)
            object.__setattr__(self, key, value)

    @property
    def equivalent_diameter(self):
        return float((6.0 * self.volume / np.pi) ** (1.0 / 3.0))

    @property
    def inertia(self):
        """(3, 3) m^5 per unit density about the centroid."""
        return np.diag(self.principal_moments)

    @property
    def lower(self):
        return self.vertices.min(axis=0)

    @property
    def upper(self):
        return self.vertices.max(axis=0)


def _shape_mass_properties(shape):
    exact = getattr(shape, "mass_properties", None)
    return exact() if callable(exact) else massprops.quadrature_properties(shape)


def _vertex_areas(vertices, faces):
    tri = vertices[faces]
    face_area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return np.bincount(faces.ravel(), weights=np.repeat(face_area / 3.0, 3), minlength=len(vertices))


def _star_body(shape, centroid, rotation, volume, moments, vertices, faces, name, source):
    """Body of a star shape whose body frame is x_shape = rotation @ x_body + centroid."""
    from .template import outward_normals

    radius_range = shape.check_star_shaped()

    def inside(points):
        # einsum, not @: a threaded BLAS call on (M, 3) x (3, 3) is slower here
        q = np.einsum("ij,kj->ik", np.asarray(points, dtype=float), rotation) + centroid
        return levelset.star_inside(shape, q, radius_range)

    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    normals = outward_normals(shape, vertices, centroid, rotation)
    return Body(name=name, volume=float(volume), principal_moments=np.asarray(moments, float),
                vertices=vertices, faces=faces, normals=normals, areas=_vertex_areas(vertices, faces),
                inside=inside, source=source)


def load_body_file(path):
    """A ParticleTemplate (``.h5``/``.hdf5``) or a Shape (A_nm file or spec) from ``path``,
    as ``shtools`` commands read their inputs."""
    from .io import load_shape
    from .template import load as load_template

    path = Path(path)
    if path.suffix.lower() in (".h5", ".hdf5"):
        return load_template(path)
    return load_shape(path)


def as_body(item, diameter=None, mesh_level=5, name=None):
    """A Body from a ParticleTemplate, a Shape, a Body, or a file path.

    diameter : scale to this volume-equivalent diameter (m) first.
    mesh_level : icosphere level of the surface mesh made for a Shape (a
        template brings its own mesh).
    """
    from .mesh import radial_mesh
    from .template import ParticleTemplate

    if isinstance(item, (str, Path)):
        name = name or Path(item).stem
        item = load_body_file(item)
    if diameter is not None and not (np.isfinite(diameter) and diameter > 0):
        raise ShapeError(f"equivalent diameter must be positive, got {diameter}")
    if isinstance(item, Body):
        if diameter is None:
            return item if name is None else replace(item, name=name)
        f = diameter / item.equivalent_diameter
        scaled_inside = item.inside
        return Body(name=name or item.name, volume=item.volume * f**3,
                    principal_moments=item.principal_moments * f**5, vertices=item.vertices * f,
                    faces=item.faces, normals=item.normals, areas=item.areas * f**2,
                    inside=lambda p: scaled_inside(np.asarray(p, float) / f), source=item.source)
    if isinstance(item, ParticleTemplate):
        f = 1.0 if diameter is None else diameter / item.equivalent_diameter
        return _star_body(item.shape.scaled(f) if f != 1.0 else item.shape, item.centroid * f, item.rotation,
                          item.volume * f**3, item.principal_moments * f**5, item.vertices * f, item.faces,
                          name or item.name, item.source)
    if isinstance(item, Shape):
        shape = item
        props = _shape_mass_properties(shape)
        if diameter is not None:
            f = diameter / props.equivalent_diameter
            shape, props = shape.scaled(f), props.scaled(f)
        mesh = radial_mesh(shape, mesh_level)
        centroid, rotation = props.centroid, props.principal_axes
        vertices = (np.asarray(mesh.vertices) - centroid) @ rotation
        return _star_body(shape, centroid, rotation, props.volume, props.principal_moments, vertices,
                          np.asarray(mesh.faces), name or getattr(shape, "name", "particle"), shape.describe())
    raise TypeError(f"cannot fit a clump to {type(item).__name__}: give a ParticleTemplate, a Shape or a path")


def _grid_around(lower, upper, resolution, padding=2):
    """Cell-centred grid over the box [lower, upper]: (origin (3,), spacing, shape (3,))."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    spacing = float(np.max(upper - lower)) / resolution
    counts = np.ceil((upper - lower) / spacing).astype(np.int64) + 2 * padding
    centre = 0.5 * (lower + upper)
    origin = centre - 0.5 * (counts - 1) * spacing
    return origin, spacing, counts


def _grid_points(origin, spacing, counts):
    axes = [origin[a] + spacing * np.arange(counts[a]) for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _body_mask(body, origin, spacing, counts):
    return np.asarray(body.inside(_grid_points(origin, spacing, counts)), dtype=bool).reshape(tuple(counts))


# --------------------------------------------------------------------------
# the union of spheres: mass properties, mask, surface distance
# --------------------------------------------------------------------------

def _check_spheres(centers, radii):
    centers = np.ascontiguousarray(centers, dtype=float).reshape(-1, 3)
    radii = np.ascontiguousarray(radii, dtype=float).reshape(-1)
    if len(centers) != len(radii) or len(radii) == 0:
        raise ValueError(f"need K >= 1 centres (K, 3) and radii (K,), got {centers.shape} and {radii.shape}")
    if not (np.all(np.isfinite(centers)) and np.all(np.isfinite(radii)) and np.all(radii > 0)):
        raise ValueError("sphere centres must be finite and radii positive")
    return centers, radii


def union_properties(centers, radii, resolution=MIN_INTEGRATION_RESOLUTION):
    """Volume, centroid and inertia of the union of spheres, by voxel integration.

    centers (K, 3) m, radii (K,) m; resolution : voxels along the longest side
    of the union's box. Overlaps count once (the integrand is the union's
    indicator, smoothed over one voxel by its distance function so the error
    is O(h^2)). Returns a dict with volume (m^3), centroid (3,) m and inertia
    (3, 3) m^5 per unit density about the centroid.
    """
    centers, radii = _check_spheres(centers, radii)
    lower = (centers - radii[:, None]).min(axis=0)
    upper = (centers + radii[:, None]).max(axis=0)
    origin, spacing, counts = _grid_around(lower, upper, int(resolution))
    volume, first, second = kernels.union_moments_grid(centers, radii, origin, spacing, counts)
    centroid, inertia = massprops.inertia_from_moments(volume, first, second)
    return {"volume": float(volume), "centroid": centroid, "inertia": inertia, "spacing": spacing}


def union_mask(centers, radii, origin, spacing, counts):
    """(nx, ny, nz) bool: voxel centres of the grid strictly inside some sphere."""
    centers, radii = _check_spheres(centers, radii)
    out = np.zeros(tuple(int(c) for c in counts), dtype=np.bool_)
    kernels.union_mask_grid(centers, radii, np.asarray(origin, float), float(spacing),
                            np.asarray(counts, np.int64), out)
    return out


def union_fractions(centers, radii, origin, spacing, counts):
    """(nx, ny, nz) float: the union's partial-volume fraction clip(1/2 - phi / h, 0, 1) per voxel."""
    centers, radii = _check_spheres(centers, radii)
    out = np.zeros(tuple(int(c) for c in counts))
    kernels.union_fraction_grid(centers, radii, np.asarray(origin, float), float(spacing),
                                np.asarray(counts, np.int64), out)
    return out


def dice_coefficient(body, centers, radii, resolution=None):
    """Dice coefficient 2 |A n B| / (|A| + |B|) of body A and union of spheres B.

    Both are voxelised by partial-volume fractions (the body's from its signed
    distance near the surface, the union's from its distance function) on one
    grid of ``resolution`` voxels along the longest side of the box holding
    both, and |A n B| = sum min(a, b); this is far less grid-bound than a 0/1
    voxel count. Returns (dice, grid spacing (m), grid shape).
    """
    from scipy import ndimage

    body = as_body(body)
    centers, radii = _check_spheres(centers, radii)
    resolution = resolution or DEFAULT_EVAL_RESOLUTION
    lower = np.minimum(body.lower, (centers - radii[:, None]).min(axis=0))
    upper = np.maximum(body.upper, (centers + radii[:, None]).max(axis=0))
    origin, spacing, counts = _grid_around(lower, upper, int(resolution))
    mask = _body_mask(body, origin, spacing, counts)
    a = _body_fractions(body, mask, origin, spacing, ndimage.distance_transform_edt(mask, sampling=spacing))
    b = union_fractions(centers, radii, origin, spacing, counts)
    return float(2.0 * np.minimum(a, b).sum() / (a.sum() + b.sum())), spacing, [int(c) for c in counts]


def _rims(centers, radii, samples=RIM_SAMPLES):
    """The circles where two spheres cross, and samples of their parts no third sphere covers.

    Returns rim centres (R, 3), unit axes (R, 3), radii (R,), sphere pairs
    (R, 2) int64, and the uncovered samples (S, 3).
    """
    k = len(radii)
    rim_c, rim_e, rim_r, pairs, kept = [], [], [], [], []
    angles = 2 * np.pi * np.arange(samples) / samples
    for i in range(k):
        for j in range(i + 1, k):
            axis = centers[j] - centers[i]
            d = float(np.linalg.norm(axis))
            if not abs(radii[i] - radii[j]) < d < radii[i] + radii[j]:
                continue  # apart, or one inside the other: no rim
            axis = axis / d
            a = (d * d + radii[i] ** 2 - radii[j] ** 2) / (2 * d)  # from c_i to the rim's plane
            rho = math.sqrt(max(radii[i] ** 2 - a * a, 0.0))
            u = np.cross(axis, np.eye(3)[int(np.argmin(np.abs(axis)))])
            u /= np.linalg.norm(u)
            v = np.cross(axis, u)
            centre = centers[i] + a * axis
            ring = centre + rho * (np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v)
            others = np.delete(np.arange(k), [i, j])
            if len(others):
                gap = np.linalg.norm(ring[:, None, :] - centers[others][None], axis=2) - radii[others][None]
                ring = ring[np.all(gap >= 0, axis=1)]
            rim_c.append(centre)
            rim_e.append(axis)
            rim_r.append(rho)
            pairs.append((i, j))
            kept.append(ring)
    if not rim_c:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2), np.int64), np.zeros((0, 3))
    return (np.array(rim_c), np.array(rim_e), np.array(rim_r), np.array(pairs, dtype=np.int64),
            np.ascontiguousarray(np.concatenate(kept)))


def union_distance(points, centers, radii):
    """Unsigned distance (P,) m from points (P, 3) to the surface of the union of spheres.

    Exact outside the union, and inside it wherever the nearest boundary point
    is a radial projection onto one sphere or the nearest point of a rim where
    two spheres cross; only when it lies on a rim arc cut short by a third
    sphere is it exact to the rim sampling (``RIM_SAMPLES`` points per rim).
    """
    centers, radii = _check_spheres(centers, radii)
    points = np.ascontiguousarray(points, dtype=float).reshape(-1, 3)
    return kernels.union_surface_distance(points, centers, radii, *_rims(centers, radii))


# --------------------------------------------------------------------------
# the fits
# --------------------------------------------------------------------------

def _nearest_on_surface(body, points):
    import igl

    squared, _, nearest = igl.point_mesh_squared_distance(
        np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(body.vertices, dtype=np.float64),
        np.ascontiguousarray(body.faces, dtype=np.int64))
    return np.sqrt(np.maximum(squared, 0.0)), nearest


def _refine_centres(body, centres, box, steps=REFINE_STEPS):
    """Inscribed balls at centres (M, 3) moved uphill on the distance to the surface.

    A voxel centre sits up to half a voxel off the medial surface, which costs
    its ball that much radius. Each step moves a centre away from its nearest
    surface point (the distance's gradient) and keeps the move only if the
    distance grows, halving the step otherwise; centres stay within ``box`` (m)
    of where they started along each axis, so neighbouring candidates stay
    distinct. Returns centres (M, 3) and their exact inscribed radii (M,),
    the distance to the surface mesh.
    """
    start = np.array(centres, dtype=float)
    centres = start.copy()
    radii, nearest = _nearest_on_surface(body, centres)
    step = np.full(len(centres), box)
    for _ in range(steps):
        away = (centres - nearest) / np.maximum(radii, 1e-300)[:, None]
        trial = np.clip(centres + step[:, None] * away, start - box, start + box)
        trial_radii, trial_nearest = _nearest_on_surface(body, trial)
        better = trial_radii > radii
        centres[better], radii[better], nearest[better] = trial[better], trial_radii[better], trial_nearest[better]
        step[~better] *= 0.5
    return centres, radii


def _body_fractions(body, mask, origin, spacing, inside_distance):
    """Partial-volume fraction of the body in each voxel, clip(1/2 - phi / h, 0, 1), (nx, ny, nz).

    phi is the signed distance to the surface mesh, computed only for voxels
    within two cells of the surface (found from the EDT of the inside and of
    the outside); the rest are 1 inside and 0 outside.
    """
    from scipy import ndimage

    outside_distance = ndimage.distance_transform_edt(~mask, sampling=spacing)
    band = np.where(mask, inside_distance, outside_distance) <= 2.0 * spacing
    target = mask.astype(float)
    cells = np.argwhere(band)
    distance = levelset.mesh_distance(origin + spacing * cells, body.vertices, body.faces)
    phi = np.where(mask[band], -distance, distance)
    target[band] = np.clip(0.5 - phi / spacing, 0.0, 1.0)
    return target


def _fit_edt(body, count, resolution, overlap):
    """K medial balls by lazy-greedy voxel coverage; returns centres (K, 3), radii (K,), info."""
    from scipy import ndimage

    origin, spacing, counts = _grid_around(body.lower, body.upper, resolution)
    mask = _body_mask(body, origin, spacing, counts)
    if not mask.any():
        raise ShapeError(f"{body.name}: no voxel centre inside the body at resolution {resolution}")
    # distance from each inside voxel centre to the nearest outside voxel centre (m)
    distance = ndimage.distance_transform_edt(mask, sampling=spacing)
    cells = kernels.maximal_ball_candidates(distance, spacing, spacing, RIDGE_SLOPE)
    if len(cells) < count:  # a body only a few voxels thick: fall back to every inside voxel
        cells = np.argwhere(mask).astype(np.int64)
    # exact inscribed radii, the centres moved onto the medial surface within their voxel
    centres, radii = _refine_centres(body, origin + spacing * cells, 0.5 * spacing)
    keep = radii > 0.5 * spacing
    if keep.sum() >= count:
        centres, radii = centres[keep], radii[keep]
    target = _body_fractions(body, mask, origin, spacing, distance)
    covered = np.zeros_like(target)
    gains = np.array([kernels.ball_gain(target, covered, c, r, origin, spacing) for c, r in zip(centres, radii)])
    # lazy greedy: a stored gain is an upper bound, since coverage only grows
    heap = [(-float(g), -float(r), i) for i, (g, r) in enumerate(zip(gains, radii))]
    heapq.heapify(heap)
    chosen, suppressed = [], []
    while len(chosen) < count:
        if not heap:  # every candidate left is too close to a chosen sphere: relax that rule
            heap, suppressed = suppressed, []
            heapq.heapify(heap)
            overlap = 0.0
            if not heap:
                raise ShapeError(f"{body.name}: only {len(chosen)} distinct candidate spheres "
                                 f"at resolution {resolution}; raise the resolution")
        entry = heapq.heappop(heap)
        _, neg_r, i = entry
        if overlap > 0 and chosen:
            gap = np.linalg.norm(centres[chosen] - centres[i], axis=1)
            if np.any(gap < overlap * radii[chosen]):
                suppressed.append(entry)
                continue
        gain = kernels.ball_gain(target, covered, centres[i], radii[i], origin, spacing)
        if heap and gain < -heap[0][0]:
            heapq.heappush(heap, (-gain, neg_r, i))
            continue
        chosen.append(i)
        kernels.close_ball(covered, centres[i], radii[i], origin, spacing)
    covered_fraction = float(np.minimum(target, covered).sum() / target.sum())
    info = {"grid_spacing": spacing, "grid_shape": [int(c) for c in counts], "candidates": int(len(centres)),
            "overlap": overlap, "volume_covered": covered_fraction}
    return centres[chosen], radii[chosen], info


def _fit_surface(body, count, tolerance, candidates, seed):
    """K tangent spheres (Ferellec-McDowell) by greedy area coverage; centres, radii, info."""
    from .kernels import farthest_point_sampling

    points = np.ascontiguousarray(body.vertices, dtype=float)
    normals = np.ascontiguousarray(body.normals, dtype=float)
    n_seeds = min(int(candidates), len(points))
    if n_seeds < count:
        raise ShapeError(f"{body.name}: {count} spheres need at least as many surface points, "
                         f"the mesh has {len(points)}")
    # seeds spread evenly over the surface; the seed only picks the first one
    start = int(np.random.default_rng(seed).integers(len(points)))
    seeds = farthest_point_sampling(points, n_seeds, start) if n_seeds < len(points) else np.arange(len(points))
    r_max = 2.0 * float(np.linalg.norm(points, axis=1).max())
    radii = kernels.tangent_radii(points[seeds], normals[seeds], points, r_max)
    centres = points[seeds] - radii[:, None] * normals[seeds]
    weights = np.ascontiguousarray(body.areas, dtype=float)
    used = np.zeros(len(seeds), dtype=np.bool_)
    open_points = np.ones(len(points), dtype=np.bool_)
    chosen = np.zeros(count, dtype=np.int64)
    picked, slack, slacks = 0, tolerance * body.equivalent_diameter, []
    floor = MIN_TOLERANCE * body.equivalent_diameter
    while True:
        cover = kernels.coverage_matrix(np.ascontiguousarray(centres), radii, points, slack)
        if picked:  # what the spheres already chosen cover at this tolerance is not open
            open_points[:] = ~cover[chosen[:picked]].any(axis=0)
        picked_before = picked
        picked = kernels.greedy_cover(cover, weights, count, used, open_points, chosen, picked)
        slacks.append([picked_before, picked, slack / body.equivalent_diameter])
        if picked == count:
            break
        # the whole surface is covered with spheres to spare: demand a closer fit
        if slack <= floor:
            # nothing more to cover even at the floor: add the largest spheres left
            rest = np.flatnonzero(~used)
            extra = rest[np.argsort(-radii[rest], kind="stable")][: count - picked]
            chosen[picked:picked + len(extra)] = extra
            picked += len(extra)
            break
        slack = max(0.5 * slack, floor)
    cover = kernels.coverage_matrix(np.ascontiguousarray(centres), radii, points, tolerance * body.equivalent_diameter)
    covered_area = body.areas[cover[chosen].any(axis=0)].sum() / body.areas.sum()
    info = {"candidates": int(n_seeds), "surface_points": int(len(points)), "tolerance": tolerance,
            "area_covered": float(covered_area), "tolerance_steps": slacks}
    return centres[chosen], radii[chosen], info


def _scale_radii_to_volume(centers, radii, volume, resolution):
    """Factor s such that the union with radii s r has ``volume`` (bisection-free: brentq)."""
    from scipy.optimize import brentq

    def excess(s):
        return union_properties(centers, radii * s, resolution)["volume"] - volume

    lo, hi = 0.5, 2.0
    while excess(lo) > 0:
        lo *= 0.5
    while excess(hi) < 0:
        hi *= 2.0
    return float(brentq(excess, lo, hi, xtol=1e-7, rtol=1e-9))


@dataclass(frozen=True, eq=False)
class Clump:
    """K spheres standing in for a particle, its principal frame about the centroid.

    centers (K, 3) m; radii (K,) m (already multiplied by radius_scale).
    density_scale : clump material density / particle density, so that the
        union's mass equals the particle's (1 when the radii were scaled).
    radius_scale : factor applied to the fitted radii (1 for a density correction).
    mass_correction : "density" or "radii", which of the two was applied.
    report : plain-data fit figures (see ``evaluate_clump``).
    """

    centers: np.ndarray
    radii: np.ndarray
    density_scale: float = 1.0
    radius_scale: float = 1.0
    mass_correction: str = "density"
    method: str = ""
    name: str = "clump"
    report: dict = field(default_factory=dict)

    def __post_init__(self):
        centers, radii = _check_spheres(self.centers, self.radii)
        for key, value in (("centers", centers.copy()), ("radii", radii.copy())):
            value.setflags(write=False)
            object.__setattr__(self, key, value)
        if self.mass_correction not in MASS_CORRECTIONS:
            raise ValueError(f"mass_correction must be one of {MASS_CORRECTIONS}, got {self.mass_correction!r}")

    @property
    def count(self):
        return len(self.radii)


def evaluate_clump(body, centers, radii, density_scale=1.0, resolution=None,
                   integration_resolution=None):
    """Fit figures of a clump against its body (a plain, JSON-ready dict).

    volume_error : (V_union - V_body) / V_body, the union integrated on a voxel grid.
    dice : 2 |A n B| / (|A| + |B|) of body and union on a partial-volume voxel
        grid (``dice_coefficient``; ``resolution`` voxels along the longest side).
    surface_deviation_mean / _max : distance from the body's surface mesh
        vertices to the union's surface, over the equivalent diameter.
    mass_ratio, inertia : the union's mass and inertia tensor (about its own
        centroid, m^5 per unit particle density, times density_scale) against
        the body's; centroid_offset is |union centroid| / D.
    """
    body = as_body(body)
    centers, radii = _check_spheres(centers, radii)
    d_eq = body.equivalent_diameter
    resolution = resolution or DEFAULT_EVAL_RESOLUTION
    integration_resolution = integration_resolution or max(2 * resolution, MIN_INTEGRATION_RESOLUTION)
    union = union_properties(centers, radii, integration_resolution)
    dice, spacing, counts = dice_coefficient(body, centers, radii, resolution)
    deviation = union_distance(body.vertices, centers, radii) / d_eq
    inertia_body = body.inertia
    inertia_clump = density_scale * union["inertia"]
    moments_clump = np.linalg.eigvalsh(inertia_clump)
    return {
        "volume_body": body.volume,
        "volume_union": union["volume"],
        "volume_error": union["volume"] / body.volume - 1.0,
        "dice": float(dice),
        "surface_deviation_mean": float(deviation.mean()),
        "surface_deviation_max": float(deviation.max()),
        "mass_ratio": density_scale * union["volume"] / body.volume,
        "centroid_offset": float(np.linalg.norm(union["centroid"]) / d_eq),
        "centroid_union": union["centroid"].tolist(),
        "inertia_body": inertia_body.tolist(),
        "inertia_clump": inertia_clump.tolist(),
        "inertia_error": float(np.linalg.norm(inertia_clump - inertia_body) / np.linalg.norm(inertia_body)),
        "principal_moment_errors": (moments_clump / body.principal_moments - 1.0).tolist(),
        "evaluation": {"dice_grid_spacing": spacing, "dice_grid_shape": counts,
                       "integration_grid_spacing": union["spacing"], "surface_samples": int(len(body.vertices)),
                       "inertia_units": "m^5 per unit particle density, about each body's own centroid"},
    }


def fit_clump(body, spheres, method="edt", resolution=DEFAULT_RESOLUTION, seed=0, *, diameter=None,
              mass_correction="density", overlap=DEFAULT_OVERLAP, tolerance=DEFAULT_TOLERANCE,
              candidates=DEFAULT_CANDIDATES, eval_resolution=None, name=None):
    """Fit a clump of ``spheres`` spheres to ``body``; returns a Clump with its report.

    body : ParticleTemplate, Shape (SHShape, Ellipsoid, Capsule, Dumbbell, ...),
        Body, or a path to a template (.h5) / A_nm file / shape spec.
    method : "edt" (medial balls of the voxelised body) or "surface"
        (Ferellec-McDowell tangent spheres); see the module docstring.
    resolution : voxels along the longest side of the body's box, for the
        "edt" voxelisation and for the Dice grid of the report.
    seed : picks the first surface seed of "surface" ("edt" is deterministic).
    diameter : scale the body to this equivalent diameter (m) first.
    mass_correction : "density" (scale the density, keep the spheres) or
        "radii" (scale every radius about its centre until the union's volume
        is the body's).
    overlap ("edt"), tolerance and candidates ("surface") : see the module docstring.
    eval_resolution : Dice grid resolution (default: the larger of resolution and
        DEFAULT_EVAL_RESOLUTION).
    """
    if isinstance(spheres, bool) or not isinstance(spheres, (int, np.integer)) or spheres < 1:
        raise ValueError(f"the number of spheres must be an integer >= 1, got {spheres!r}")
    if method not in METHODS:
        raise ValueError(f"unknown clump method {method!r} (choose from {', '.join(METHODS)})")
    if mass_correction not in MASS_CORRECTIONS:
        raise ValueError(f"unknown mass correction {mass_correction!r} (choose from {', '.join(MASS_CORRECTIONS)})")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution < 8:
        raise ValueError(f"resolution must be an integer >= 8 voxels, got {resolution!r}")
    if not 0 <= overlap < 1:
        raise ValueError(f"overlap must be in [0, 1), got {overlap}")
    if not tolerance >= 0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance}")
    body = as_body(body, diameter=diameter, name=name)
    spheres, resolution = int(spheres), int(resolution)
    start = time.perf_counter()
    if method == "edt":
        centers, radii, info = _fit_edt(body, spheres, resolution, overlap)
    else:
        centers, radii, info = _fit_surface(body, spheres, tolerance, candidates, seed)
    fit_seconds = time.perf_counter() - start
    integration_resolution = max(2 * resolution, MIN_INTEGRATION_RESOLUTION)
    fitted_volume = union_properties(centers, radii, integration_resolution)["volume"]
    if mass_correction == "density":
        density_scale, radius_scale = body.volume / fitted_volume, 1.0
    else:
        density_scale = 1.0
        radius_scale = _scale_radii_to_volume(centers, radii, body.volume, integration_resolution)
        radii = radii * radius_scale
    start = time.perf_counter()
    figures = evaluate_clump(body, centers, radii, density_scale,
                             eval_resolution or max(resolution, DEFAULT_EVAL_RESOLUTION), integration_resolution)
    report = {
        "shape": body.name,
        "source": body.source,
        "method": method,
        "spheres": spheres,
        "resolution": resolution,
        "seed": int(seed),
        "equivalent_diameter": body.equivalent_diameter,
        "mass_correction": {"mode": mass_correction, "density_scale": density_scale,
                            "radius_scale": radius_scale,
                            "volume_error_before_correction": fitted_volume / body.volume - 1.0,
                            "meaning": ("clump density = density_scale x particle density, radii as fitted"
                                        if mass_correction == "density" else
                                        "fitted radii x radius_scale, particle density")},
        **figures,
        "fit": info,
        "fit_seconds": fit_seconds,
        "evaluation_seconds": time.perf_counter() - start,
        "frame": "body principal frame about the centroid, metres",
    }
    return Clump(centers=centers, radii=radii, density_scale=density_scale, radius_scale=radius_scale,
                 mass_correction=mass_correction, method=method, name=body.name,
                 report=json.loads(json.dumps(report)))


# --------------------------------------------------------------------------
# clump files
# --------------------------------------------------------------------------

_HEADER_KEYS = ("format", "shape", "method", "spheres", "mass_correction", "density_scale", "radius_scale",
                "units")


def format_clump(clump):
    """Text of a clump file (see the module docstring)."""
    lines = [
        f"# format: {FORMAT}",
        f"# shape: {clump.name}",
        f"# method: {clump.method or 'unknown'}",
        f"# spheres: {clump.count}",
        f"# mass_correction: {clump.mass_correction}",
        f"# density_scale: {float(clump.density_scale)!r}",
        f"# radius_scale: {float(clump.radius_scale)!r}",
        "# units: metres; x y z r per line, body principal frame about the centroid",
    ]
    for (x, y, z), r in zip(clump.centers, clump.radii):
        lines.append(f"{float(x) + 0.0!r} {float(y) + 0.0!r} {float(z) + 0.0!r} {float(r)!r}")
    return "\n".join(lines) + "\n"


def write_clump(path, clump):
    """Write ``clump`` to ``path`` atomically (temporary file in the same folder, then os.replace)."""
    write_text(path, format_clump(clump))


def read_clump(path):
    """Read a clump file; raises ShapeFileError naming the file and line of the first problem."""
    path = Path(path)
    text = read_or_raise(path, lambda message: ShapeFileError(path, message), encoding="locale")
    header, header_lines, rows = {}, {}, []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            key, sep, value = line[1:].partition(":")
            key = key.strip()
            if sep and key in _HEADER_KEYS:
                header[key], header_lines[key] = value.strip(), number
            continue
        fields = line.split("#", 1)[0].split()
        if len(fields) != 4:
            raise ShapeFileError(path, f"expected 4 columns (x y z r), found {len(fields)}", number)
        try:
            values = [float(v) for v in fields]
        except ValueError:
            raise ShapeFileError(path, f"bad number in {line!r}", number) from None
        if not all(math.isfinite(v) for v in values):
            raise ShapeFileError(path, "non-finite value", number)
        if values[3] <= 0:
            raise ShapeFileError(path, f"radius must be positive, got {fields[3]}", number)
        rows.append(values)
    if not rows:
        raise ShapeFileError(path, "no spheres found")

    def number(key, default, kind=float):
        if key not in header:
            return default
        try:
            value = kind(header[key])
        except ValueError:
            raise ShapeFileError(path, f"header {key!r}: bad value {header[key]!r}", header_lines[key]) from None
        if not (math.isfinite(value) and value > 0):
            raise ShapeFileError(path, f"header {key!r} must be positive, got {header[key]!r}", header_lines[key])
        return value

    if "format" in header and header["format"] != FORMAT:
        raise ShapeFileError(path, f"unknown format {header['format']!r} (expected {FORMAT})", header_lines["format"])
    declared = number("spheres", len(rows), int)
    if declared != len(rows):
        raise ShapeFileError(path, f"header says {declared} spheres, the file lists {len(rows)}",
                             header_lines["spheres"])
    correction = header.get("mass_correction", "density")
    if correction not in MASS_CORRECTIONS:
        raise ShapeFileError(path, f"header 'mass_correction': unknown {correction!r}",
                             header_lines["mass_correction"])
    data = np.array(rows)
    return Clump(centers=data[:, :3], radii=data[:, 3], density_scale=number("density_scale", 1.0),
                 radius_scale=number("radius_scale", 1.0), mass_correction=correction,
                 method=header.get("method", ""), name=header.get("shape", path.stem),
                 report={})


# --------------------------------------------------------------------------
# picture
# --------------------------------------------------------------------------

def render_clump(body, clump, path):
    """PNG of the clump's spheres over the body: three orthogonal projections (matplotlib).

    The body is drawn as its projected surface triangles, each sphere as its
    projected disc; cheap (no OpenGL) and enough to see where spheres sit.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection
    from matplotlib.patches import Circle

    body = as_body(body)
    scale = 1e3  # draw in mm
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.3))
    colours = plt.cm.tab20(np.arange(clump.count) % 20)
    for ax, (a, b) in zip(axes, ((0, 1), (0, 2), (1, 2))):
        tri = body.vertices[body.faces][:, :, [a, b]] * scale
        ax.add_collection(PolyCollection(tri, facecolors="#d9d9d9", edgecolors="none"))
        order = np.argsort(clump.centers[:, 3 - a - b])  # far spheres first
        for i in order:
            ax.add_patch(Circle(clump.centers[i, [a, b]] * scale, clump.radii[i] * scale, facecolor=colours[i],
                                edgecolor="k", linewidth=0.5, alpha=0.45))
        lo = np.minimum(body.lower, (clump.centers - clump.radii[:, None]).min(axis=0))[[a, b]] * scale
        hi = np.maximum(body.upper, (clump.centers + clump.radii[:, None]).max(axis=0))[[a, b]] * scale
        pad = 0.05 * float(np.max(hi - lo))
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.set_xlabel(f"{'xyz'[a]} (mm)")
        ax.set_ylabel(f"{'xyz'[b]} (mm)")
    report = clump.report or {}
    title = f"{clump.name}: {clump.count} spheres ({clump.method or 'clump'})"
    if "dice" in report:
        title += f", Dice {report['dice']:.3f}, volume error {report['volume_error']:+.3f}"
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    try:
        with replacing(path, path.with_name(f".{path.stem}.tmp.png")) as tmp:
            fig.savefig(tmp, dpi=90)
    finally:
        plt.close(fig)
