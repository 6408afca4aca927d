"""Unit quaternions (w, x, y, z), body -> world, and the free-rotor step.

The rotation of an asymmetric rigid body uses the symmetric splitting of
Dullweber, Leimkuhler & McLachlan (J. Chem. Phys. 107, 5840, 1997): the free
rotor's kinetic energy L1^2/2I1 + L2^2/2I2 + L3^2/2I3 is split into its three
terms, each of which is a rotation about one principal axis that can be done
exactly; the composition x(h/2) y(h/2) z(h) y(h/2) x(h/2) is symplectic and
time-reversible, keeps |L| exactly, and keeps the energy bounded.
"""

import numpy as np

from ._jit import allocating_kernel, kernel


@allocating_kernel
def multiply(a, b):
    """Hamilton product a (x) b of two quaternions (4,)."""
    return np.array([
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ])


@kernel
def rotate_components(w, x, y, z, v0, v1, v2):
    """The vector (v0, v1, v2) rotated by the unit quaternion (w, x, y, z), as scalars: the one
    rotation every kernel uses (rotate, rotate_inverse with the vector part negated, and the
    sphere fast path, which holds a quaternion's components in registers)."""
    # t = 2 u x v; v' = v + w t + u x t
    t0 = 2.0 * (y * v2 - z * v1)
    t1 = 2.0 * (z * v0 - x * v2)
    t2 = 2.0 * (x * v1 - y * v0)
    return (v0 + w * t0 + (y * t2 - z * t1),
            v1 + w * t1 + (z * t0 - x * t2),
            v2 + w * t2 + (x * t1 - y * t0))


@kernel
def rotate(q, v0, v1, v2):
    """Rotate the body-frame vector (v0, v1, v2) to the world frame; returns a tuple."""
    return rotate_components(q[0], q[1], q[2], q[3], v0, v1, v2)


@kernel
def matrix(q):
    """The body -> world rotation matrix of q as 9 scalars, row-major (no allocation)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


@kernel
def rotate_inverse(q, v0, v1, v2):
    """Rotate the world-frame vector (v0, v1, v2) into the body frame (by the conjugate)."""
    return rotate_components(q[0], -q[1], -q[2], -q[3], v0, v1, v2)


@kernel
def _rotate_about_body_axis(q, L, axis, angle):
    """The body turns by ``angle`` about its own principal axis ``axis``.

    q (4,) and the body angular momentum L (3,) are updated in place: the
    orientation gains the rotation, and L (fixed in space) is seen turned by
    -angle in the body frame.
    """
    c = np.cos(0.5 * angle)
    s = np.sin(0.5 * angle)
    # the whole angle's by the double-angle formulas: one sin and cos per turn instead of two,
    # agreeing with them to round-off
    ca = c * c - s * s
    sa = 2.0 * s * c
    w, x, y, z = q[0], q[1], q[2], q[3]
    if axis == 0:
        q[0], q[1], q[2], q[3] = w * c - x * s, x * c + w * s, y * c + z * s, z * c - y * s
        l1, l2 = L[1], L[2]
        L[1] = ca * l1 + sa * l2
        L[2] = -sa * l1 + ca * l2
    elif axis == 1:
        q[0], q[1], q[2], q[3] = w * c - y * s, x * c - z * s, y * c + w * s, z * c + x * s
        l0, l2 = L[0], L[2]
        L[0] = ca * l0 - sa * l2
        L[2] = sa * l0 + ca * l2
    else:
        q[0], q[1], q[2], q[3] = w * c - z * s, x * c + y * s, y * c - x * s, z * c + w * s
        l0, l1 = L[0], L[1]
        L[0] = ca * l0 + sa * l1
        L[1] = -sa * l0 + ca * l1


@kernel
def _turn_isotropic(q, L, moment, h):
    """q <- q (x) (cos a/2, sin a/2 L/|L|) with a = h |L| / moment: the exact free rotation of
    a body with three equal moments (omega = L / moment is constant in both frames)."""
    magnitude = np.sqrt(L[0] * L[0] + L[1] * L[1] + L[2] * L[2])
    if magnitude == 0.0:
        return
    half = 0.5 * h * magnitude / moment
    c = np.cos(half)
    s = np.sin(half) / magnitude
    a0, a1, a2 = s * L[0], s * L[1], s * L[2]
    w, x, y, z = q[0], q[1], q[2], q[3]
    q[0] = w * c - x * a0 - y * a1 - z * a2
    q[1] = w * a0 + x * c + y * a2 - z * a1
    q[2] = w * a1 - x * a2 + y * c + z * a0
    q[3] = w * a2 + x * a1 - y * a0 + z * c


@kernel
def free_rotation(q, L, inertia, h):
    """Advance orientation q (4,) and body angular momentum L (3,) of a free rotor by h (s).

    inertia (3,): principal moments. Symmetric DLM splitting (module docstring);
    q is renormalised afterwards. An isotropic body (three equal moments: an exact sphere)
    turns exactly instead, by h |L| / I about L, which that leaves fixed in the body: one
    sine and cosine instead of the splitting's five.
    """
    if inertia[0] == inertia[1] and inertia[1] == inertia[2]:
        _turn_isotropic(q, L, inertia[0], h)
    else:
        _rotate_about_body_axis(q, L, 0, 0.5 * h * L[0] / inertia[0])
        _rotate_about_body_axis(q, L, 1, 0.5 * h * L[1] / inertia[1])
        _rotate_about_body_axis(q, L, 2, h * L[2] / inertia[2])
        _rotate_about_body_axis(q, L, 1, 0.5 * h * L[1] / inertia[1])
        _rotate_about_body_axis(q, L, 0, 0.5 * h * L[0] / inertia[0])
    norm = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    q[0] /= norm
    q[1] /= norm
    q[2] /= norm
    q[3] /= norm
