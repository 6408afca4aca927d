"""Initial packing: random, non-overlapping positions and random orientations.

The paper generates the particles "with random positions and spatial
orientations above the horizontal drum" and lets them fall. Here the
candidate sites are a cubic lattice of spacing (1 + gap) times the largest
bounding diameter inside the drum (clear of the walls); the particles take
the highest sites, so they start in the upper part of the drum, each
shifted by a random jitter inside its lattice cell. Bounding spheres never
overlap, whatever the shapes or orientations. All randomness comes from the
generator passed in (seeded by the case).
"""

import numpy as np


class FillError(ValueError):
    """The particles do not fit in the region asked for."""


def lattice_fill(count, bounding_radius, drum_radius, drum_length, rng, gap=0.05, clearance=None):
    """Centres (count, 3) in the drum z in [-L/2, L/2], r < R, highest sites first.

    bounding_radius : the largest bounding radius of the particles (m).
    clearance : distance kept from the walls (default: the bounding radius).
    """
    clearance = bounding_radius * (1.0 + gap) if clearance is None else clearance
    pitch = 2.0 * bounding_radius * (1.0 + gap)
    inner = drum_radius - clearance
    half = 0.5 * drum_length - clearance
    if inner <= 0 or half < 0:
        raise FillError(f"particles of bounding radius {bounding_radius:.3g} m do not fit in the drum")
    ticks = np.arange(-inner, inner + 1e-12, pitch)
    zs = np.arange(-half, half + 1e-12, pitch) if half > 0 else np.zeros(1)
    zs = zs - zs.mean()
    gx, gy, gz = np.meshgrid(ticks - ticks.mean(), ticks - ticks.mean(), zs, indexing="ij")
    sites = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    sites = sites[np.hypot(sites[:, 0], sites[:, 1]) <= inner]
    if len(sites) < count:
        raise FillError(f"only {len(sites)} particles of bounding radius {bounding_radius:.3g} m fit in the drum "
                        f"(R = {drum_radius} m, L = {drum_length} m); {count} asked for")
    # highest first; random order among sites of equal height
    order = np.lexsort((rng.random(len(sites)), -sites[:, 1]))
    chosen = sites[order[:count]]
    jitter = 0.5 * (pitch - 2.0 * bounding_radius)
    return chosen + rng.uniform(-jitter, jitter, chosen.shape)


def box_fill(count, bounding_radius, low, high, rng, gap=0.05):
    """Centres (count, 3) on a jittered lattice inside the box [low, high] (m), random sites."""
    low = np.asarray(low, float) + bounding_radius * (1 + gap)
    high = np.asarray(high, float) - bounding_radius * (1 + gap)
    pitch = 2.0 * bounding_radius * (1.0 + gap)
    axes = [np.arange(lo, hi + 1e-12, pitch) for lo, hi in zip(low, high)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if len(grid) < count:
        raise FillError(f"only {len(grid)} particles fit in the box; {count} asked for")
    chosen = grid[rng.permutation(len(grid))[:count]]
    jitter = 0.5 * (pitch - 2.0 * bounding_radius)
    return chosen + rng.uniform(-jitter, jitter, chosen.shape)


def random_orientations(count, rng):
    """Uniformly random unit quaternions (count, 4), (w, x, y, z), w >= 0."""
    q = rng.normal(size=(count, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q
