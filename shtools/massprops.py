"""Volume, area, centroid and inertia of star-shaped bodies.

Two independent routes:

* ``quadrature_properties`` integrates over the surface r(theta, phi) itself
  (Garboczi's integrals): V = 1/3 \\oint r^3 dOmega, first moments
  1/4 \\oint r^4 u dOmega, second moments 1/5 \\oint r^5 u u^T dOmega, and the
  exact area element |x_theta x x_phi| = r sqrt(r^2 + r_theta^2 + r_phi^2/sin^2 theta) sin theta.
  A Gauss-Legendre x uniform product rule makes the polynomial integrals exact
  for an expansion of degree N once n_theta > 5N/2; the area converges
  spectrally. This is what ``shtools info`` reports.
* ``mesh_properties`` uses the closed triangle mesh (trimesh), to show how a
  mesh of given refinement converges to the quadrature values.

Inertia is per unit density (m^5), about the centroid.
"""

from dataclasses import dataclass, asdict

import numpy as np

from . import harmonics
from .metrics import equivalent_diameter, sphericity


@dataclass(frozen=True)
class MassProperties:
    """Geometry of a body, SI units; inertia per unit density about the centroid.

    centroid (3,) m, in the frame the shape was defined in; inertia (3, 3) m^5;
    principal_moments (3,) ascending; principal_axes (3, 3) with the axes as
    columns, right-handed; bounding_radius: largest distance from the centroid
    to the surface.
    """

    volume: float
    surface_area: float
    centroid: np.ndarray
    inertia: np.ndarray
    principal_moments: np.ndarray
    principal_axes: np.ndarray
    bounding_radius: float

    @property
    def equivalent_diameter(self):
        return float(equivalent_diameter(self.volume))

    @property
    def sphericity(self):
        return float(sphericity(self.volume, self.surface_area))

    def scaled(self, factor):
        """Properties of the body scaled by ``factor`` about the origin of its frame."""
        f = float(factor)
        return MassProperties(self.volume * f**3, self.surface_area * f**2, self.centroid * f,
                              self.inertia * f**5, self.principal_moments * f**5,
                              self.principal_axes.copy(), self.bounding_radius * f)

    def as_dict(self):
        out = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self).items()}
        out["equivalent_diameter"] = self.equivalent_diameter
        out["sphericity"] = self.sphericity
        return out


def default_n_theta(degree):
    """Gauss-Legendre points in cos(theta): exact moments and a converged area."""
    if degree is None:
        return 192
    return max(64, 3 * degree + 48)


def principal_frame(inertia):
    """Ascending principal moments and right-handed axes (columns) of a tensor."""
    moments, axes = np.linalg.eigh(inertia)
    # a deterministic sign: the largest component of each axis positive
    for k in range(3):
        if axes[np.argmax(np.abs(axes[:, k])), k] < 0:
            axes[:, k] = -axes[:, k]
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return moments, axes


def inertia_from_moments(volume, first, second):
    """(centroid (3,), inertia (3, 3) about it) from the volume V, the first moments (3,) and the
    second moments (3, 3) of a body about the origin (per unit density: m^3, m^4, m^5; the
    inertia in m^5). Shared by the surface quadrature here and shtools.multisphere's grid sums."""
    centroid = first / volume
    second_c = second - volume * np.outer(centroid, centroid)
    inertia = np.trace(second_c) * np.eye(3) - second_c
    return centroid, 0.5 * (inertia + inertia.T)


def quadrature_properties(shape, n_theta=None):
    """MassProperties of ``shape`` by surface quadrature (see module docstring)."""
    n_theta = default_n_theta(shape.degree) if n_theta is None else n_theta
    theta, phi, weights = harmonics.gauss_grid(n_theta)
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    r, r_t, r_p = shape.radius_grid(theta, phi, derivatives=True)
    w = np.broadcast_to(weights[:, None], r.shape)  # integrates d(cos theta) dphi
    u = harmonics.directions(tt, pp)
    st = np.sin(tt)
    volume = np.sum(w * r**3) / 3.0
    area = np.sum(w * r * np.sqrt(r**2 + r_t**2 + (r_p / st) ** 2))
    first = np.einsum("ij,ij,ijk->k", w, r**4, u) / 4.0
    second = np.einsum("ij,ij,ijk,ijl->kl", w, r**5, u, u) / 5.0
    centroid, inertia = inertia_from_moments(volume, first, second)
    moments, axes = principal_frame(inertia)
    points = r[..., None] * u
    bound = bounding_radius(shape, centroid, points)
    return MassProperties(float(volume), float(area), centroid, inertia, moments, axes, bound)


def bounding_radius(shape, centre, samples, spacing=None):
    """Largest distance from ``centre`` to the surface, refined from dense samples.

    samples : (n_theta, n_phi, 3) surface points on an angular grid; around the
    best few, two rounds of finer local grids (each 10x finer) are evaluated so
    the radius is not a sampled underestimate (to ~1e-6 relative).
    """
    flat = samples.reshape(-1, 3)
    dist = np.linalg.norm(flat - centre, axis=1)
    best = float(dist.max())
    step = np.pi / samples.shape[0] if spacing is None else spacing
    offsets = np.linspace(-1.0, 1.0, 21)
    for index in np.argsort(dist)[-3:]:
        theta0, phi0 = (float(a) for a in harmonics.angles(flat[index]))
        h = step
        for _ in range(3):
            tt, pp = np.meshgrid(theta0 + h * offsets, phi0 + h * offsets, indexing="ij")
            points = shape.radius(tt, pp)[..., None] * harmonics.directions(tt, pp)
            d = np.linalg.norm(points - centre, axis=-1)
            k = np.unravel_index(np.argmax(d), d.shape)
            theta0, phi0 = float(tt[k]), float(pp[k])
            best = max(best, float(d[k]))
            h /= 10.0
    return best


def mesh_properties(mesh):
    """MassProperties of a closed triangle mesh (trimesh.Trimesh), per unit density."""
    mesh = mesh.copy()
    mesh.density = 1.0
    volume = float(mesh.volume)
    centroid = np.asarray(mesh.center_mass, dtype=float)
    inertia = np.asarray(mesh.moment_inertia, dtype=float)  # about the centre of mass
    inertia = 0.5 * (inertia + inertia.T)
    moments, axes = principal_frame(inertia)
    bound = float(np.linalg.norm(mesh.vertices - centroid, axis=1).max())
    return MassProperties(volume, float(mesh.area), centroid, inertia, moments, axes, bound)


def mesh_convergence(shape, levels=(2, 3, 4, 5, 6), reference=None):
    """Relative error of mesh volume, area and principal moments against quadrature.

    Returns a list of dicts, one per icosphere subdivision level, with the
    vertex count and the relative errors (positive: mesh value larger).
    """
    from .mesh import radial_mesh

    reference = quadrature_properties(shape) if reference is None else reference
    rows = []
    for level in levels:
        mesh = radial_mesh(shape, level)
        props = mesh_properties(mesh)
        rows.append({
            "level": level,
            "vertices": len(mesh.vertices),
            "volume_error": props.volume / reference.volume - 1.0,
            "area_error": props.surface_area / reference.surface_area - 1.0,
            "inertia_error": float(np.max(np.abs(props.principal_moments / reference.principal_moments - 1.0))),
        })
    return rows
