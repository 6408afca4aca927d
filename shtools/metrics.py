"""Scalar shape measures from volume and area (SI units)."""

import numpy as np


def equivalent_diameter(volume):
    """Diameter (m) of the sphere with the same volume (m^3): (6V/pi)^(1/3)."""
    return (6.0 * np.asarray(volume) / np.pi) ** (1.0 / 3.0)


def sphericity(volume, surface_area):
    """Wadell sphericity, Eq. (12): pi^(1/3) (6V)^(2/3) / S (1 for a sphere)."""
    return np.pi ** (1.0 / 3.0) * (6.0 * volume) ** (2.0 / 3.0) / surface_area


def scale_to_diameter(shape, diameter, volume=None):
    """``shape`` scaled so that its volume-equivalent diameter is ``diameter`` (m).

    volume : the current volume of ``shape`` (m^3) if already known; computed
        by quadrature when left out.
    """
    if not diameter > 0:
        raise ValueError(f"equivalent diameter must be positive, got {diameter}")
    if volume is None:
        from .massprops import quadrature_properties

        volume = quadrature_properties(shape).volume
    return shape.scaled(diameter / float(equivalent_diameter(volume)))
