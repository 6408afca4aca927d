"""Case texts and tiny set-ups shared by several test modules (importable as ``tinycases``: tests/
is on sys.path)."""

STUDY_DRUM = """seed = 3
[run]
deterministic = true
[drum]
radius = 0.015
length = 0.012
rpm = 60.0
[[particles]]
shape = "sphere"
count = 40
equivalent_diameter = 0.004
[time]
dt = 3e-5
settle = 0.1
duration = 0.3
[output]
frame_interval = 0.02
checkpoint_interval = 0.1
"""
"""The tiny drum of the study tests: 40 spheres of 4 mm in a 30 x 12 mm drum at 60 rpm, 0.4 s in all."""


def particles_of(template, n, density):
    """lsdem.state.Particles of n bodies of one template (index 0) and density (kg/m^3),
    species alternating 0, 1: the impact tests' pairs and single bodies."""
    import numpy as np

    from lsdem.state import Particles

    return Particles(template=np.zeros(n, np.int64), species=np.arange(n) % 2,
                     mass=np.full(n, density * template.volume),
                     inertia=np.tile(density * template.principal_moments, (n, 1)),
                     radius=np.full(n, template.equivalent_radius),
                     bounding_radius=np.full(n, template.bounding_radius))
