"""Particle state: plain structure-of-arrays (JAX-MD style).

Everything is SI and float64. ``State`` holds what the integrator advances;
``Particles`` what does not change during a run; the contacts that persist between
steps (slots, tangential springs, anchors) are ``lsdem.contacts.ContactStore``'s. A
checkpoint is exactly the State, the contact store and the scalars of ``Clock``, so a
resumed run continues bit for bit.
"""

from dataclasses import dataclass, field

import numpy as np

# Wall identifiers used as the partner index j of a particle-wall contact.
DRUM_CYLINDER = -1
DRUM_PLATE_LOW = -2   # end plate at z = -L/2
DRUM_PLATE_HIGH = -3  # end plate at z = +L/2
PLANE_BASE = -10      # flat walls: -10, -11, ... in the order of the case file
# In output files every drum part is written as j = -1 ("the drum").


@dataclass
class Particles:
    """Per-particle constants, (N,) or (N, 3).

    template : index into the run's template list; species : 0 (blue) or 1 (red);
    mass (kg); inertia (N, 3): principal moments (kg m^2) in the body frame;
    radius : volume-equivalent radius (m); bounding_radius (m).
    """

    template: np.ndarray
    species: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    radius: np.ndarray
    bounding_radius: np.ndarray

    @property
    def count(self):
        return len(self.mass)


@dataclass
class State:
    """What the integrator advances, world frame unless noted.

    position (N, 3) m: centroid; velocity (N, 3) m/s;
    quaternion (N, 4) (w, x, y, z), body -> world, unit;
    angular_momentum (N, 3) kg m^2/s in the BODY (principal) frame;
    force (N, 3) N and torque (N, 3) N m: the last computed totals (world frame),
    needed to start the next velocity-Verlet step.
    """

    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    angular_momentum: np.ndarray
    force: np.ndarray
    torque: np.ndarray

    def angular_velocity(self, inertia):
        """World-frame angular velocity (N, 3) rad/s from the body angular momentum."""
        omega_body = self.angular_momentum / inertia
        return rotate(self.quaternion, omega_body)

    def copy(self):
        return State(*(np.array(getattr(self, f)) for f in self.__dataclass_fields__))


@dataclass
class Clock:
    """Scalars of a run: step count, simulated time (s), drum angle (rad), frames written."""

    step: int = 0
    time: float = 0.0
    drum_angle: float = 0.0
    frames: int = 0
    rotating: bool = False
    rng_state: dict = field(default_factory=dict)


def rotate(quaternion, vectors):
    """Rotate body-frame vectors (N, 3) to the world frame by unit quaternions (N, 4)."""
    w = quaternion[..., :1]
    u = quaternion[..., 1:]
    t = 2.0 * np.cross(u, vectors)
    return vectors + w * t + np.cross(u, t)


def rotate_inverse(quaternion, vectors):
    """World-frame vectors to the body frame: the rotation by the conjugate quaternion."""
    conjugate = np.concatenate([quaternion[..., :1], -quaternion[..., 1:]], axis=-1)
    return rotate(conjugate, vectors)


def rotation_matrices(quaternion):
    """(..., 3, 3) body -> world rotation matrices of unit quaternions (..., 4) (w, x, y, z): the
    matrix form of :func:`rotate`, for applying one rotation to many points (meshes)."""
    w, x, y, z = np.moveaxis(np.asarray(quaternion, dtype=np.float64), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)
