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

import math
import time
from collections import namedtuple

import numpy as np

from .progress import seconds_text
from .state import rotation_matrices


class FillError(ValueError):
    """The particles do not fit in the region asked for."""


def _drum_sites(inner, half, pitch):
    """Cubic lattice sites (m, 3) of spacing `pitch`, centred, with r <= inner and |z| <= half."""
    ticks = np.arange(-inner, inner + 1e-12, pitch)
    zs = np.arange(-half, half + 1e-12, pitch) if half > 0 else np.zeros(1)
    gx, gy, gz = np.meshgrid(ticks - ticks.mean(), ticks - ticks.mean(), zs - zs.mean(), indexing="ij")
    sites = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    return sites[np.hypot(sites[:, 0], sites[:, 1]) <= inner]


RETRY_TRIES = 30
"""Orientations tried at a site in the shape fill's second pass, as a multiple of ``tries``."""


def _ordered_sites(templates, template_of, drum_radius, drum_length, gap, rng):
    """The shape fill's lattice: (largest equivalent radius r_eq m, pitch m, clearance margin m, sites
    (S, 3) m highest first, ties in a random order drawn from ``rng``)."""
    r_eq = max(templates[t].equivalent_radius for t in set(template_of.tolist()))
    pitch = 2.0 * r_eq * (1.0 + gap)
    inner = drum_radius - r_eq
    half = 0.5 * drum_length - r_eq
    if inner <= 0 or half < 0:
        raise FillError(f"particles of equivalent radius {r_eq:.3g} m do not fit in the drum")
    sites = _drum_sites(inner, half, pitch)
    return r_eq, pitch, gap * r_eq, sites[np.lexsort((rng.random(len(sites)), -sites[:, 1]))]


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
    sites = _drum_sites(inner, half, pitch)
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


def _clear_of(grid, nodes_world, centre, rotation, margin):
    """True when no node (k, 3) (world) lies within `margin` of the body (level set `grid`) at centre/rotation."""
    local = (nodes_world - centre) @ rotation  # world -> body: R^T x, written row-wise
    phi, _ = grid.interpolate(local)
    inside_grid = np.isfinite(phi)
    return not np.any(phi[inside_grid] < margin)


def _shape_fill_numpy(templates, template_of, drum_radius, drum_length, rng, gap=0.05, tries=30, progress=None):
    """The numpy reference of :func:`shape_fill` (a Python loop per body, per site and per
    orientation, every placed body scanned for neighbours): the same arguments, random draws,
    placements and errors, some hundred times slower (58 s for 1,000 of the paper's S_r = 0.80
    bodies). Kept for the tests that check the kernel's placements against it."""
    template_of = np.asarray(template_of, dtype=np.int64)
    count = len(template_of)
    r_eq, pitch, margin, sites = _ordered_sites(templates, template_of, drum_radius, drum_length, gap, rng)
    centres = np.zeros((count, 3))
    orientations = np.zeros((count, 4))
    world_nodes = [None] * count
    bound = np.array([templates[t].bounding_radius for t in template_of])
    site, passes, first_sites = 0, 1, sites
    began = time.perf_counter()
    for k in range(count):
        if progress is not None and progress.due():
            elapsed = time.perf_counter() - began
            eta = seconds_text(elapsed * (count - k) / k if k else math.nan)
            progress.update(f"lsdem: fill: {k}/{count} bodies placed ({site} of {len(sites)} sites tried), "
                            f"{elapsed:.0f} s, ETA {eta}")
        template = templates[template_of[k]]
        placed = False
        while not placed:
            if site >= len(sites) and passes == 1:  # the second pass: the same sites, more orientations
                sites, passes, tries = np.concatenate([sites, first_sites]), 2, RETRY_TRIES * tries
            if site >= len(sites):
                raise FillError(f"only {k} of {count} particles fit in the drum (R = {drum_radius} m, "
                                f"L = {drum_length} m) without touching; use a larger drum or fewer particles")
            centre = sites[site] + rng.uniform(-0.5, 0.5, 3) * (pitch - 2.0 * r_eq)
            site += 1
            gap_to = np.sqrt(np.sum((centres[:k] - centre) ** 2, axis=1)) - bound[:k]
            near = np.flatnonzero(gap_to < bound[k] + margin)
            for q in random_orientations(tries, rng):
                rotation = rotation_matrices(q[None])[0]
                nodes = template.nodes @ rotation.T + centre
                if (np.any(np.hypot(nodes[:, 0], nodes[:, 1]) > drum_radius - margin)
                        or np.any(np.abs(nodes[:, 2]) > 0.5 * drum_length - margin)):
                    continue
                ok = True
                for j in near:
                    rj = rotation_matrices(orientations[j][None])[0]
                    if not (_clear_of(templates[template_of[j]].grid, nodes, centres[j], rj, margin)
                            and _clear_of(template.grid, world_nodes[j], centre, rotation, margin)):
                        ok = False
                        break
                if ok:
                    centres[k], orientations[k], world_nodes[k] = centre, q, nodes
                    placed = True
                    break
    if progress is not None:
        progress.close(f"lsdem: fill: {count} bodies placed in {time.perf_counter() - began:.1f} s "
                       f"({site} of {len(sites)} sites tried)")
    return centres, orientations


FillShapes = namedtuple("FillShapes", "grid_offset grid_dims grid_origin grid_spacing grid_values lipschitz "
                                      "node_offset nodes reach bound bins bin_nodes bin_centre bin_radius")
FillShapes.__doc__ = """The templates' level sets and nodes as flat arrays for ``kernels.fill`` (its docstring)."""

FillBed = namedtuple("FillBed", "template centre orientation bound head link low size dims")
FillBed.__doc__ = """The bodies of a fill and the cell grid of those placed, for ``kernels.fill``."""

FillCandidates = namedtuple("FillCandidates", "centre turn")

FILL_CHUNK = 256
"""Most bodies per kernel call of the fill: the progress line is updated between calls."""

FILL_UPDATES = 64
"""Fewest kernel calls of a fill of many bodies (a call per body below FILL_UPDATES bodies), so
that the progress line moves on a small bed too."""


FILL_NODES_PER_BIN = 12
"""Nodes per direction bin of the fill's templates (at least 8 bins): a bin far from the other body
is cleared by one sample at its centre."""


def _fill_shapes(templates):
    """FillShapes of a template list (every template, used or not: the kernel indexes by template).
    Each template's nodes are grouped by direction bin (``lsdem.templates.direction_bins``), and
    each bin has its centre and the radius that holds its nodes, a hair wider."""
    from .templates import direction_bins, lipschitz_bound

    grids = [t.grid for t in templates]
    sizes = [g.values.size for g in grids]
    nodes, bins, bin_nodes, centres, radii = [], [0], [0], [], []
    for template in templates:
        points = np.asarray(template.nodes, dtype=float)
        order, _, _, counts = direction_bins(points, max(8, len(points) // FILL_NODES_PER_BIN))
        grouped = points[order]
        for members in np.split(grouped, np.cumsum(counts)[:-1]):
            centre = members.mean(axis=0)
            centres.append(centre)
            radii.append(np.linalg.norm(members - centre, axis=1).max() * (1.0 + 1e-9) + 1e-15)
        nodes.append(grouped)
        bins.append(bins[-1] + len(counts))
        bin_nodes.extend(bin_nodes[-1] + np.cumsum(counts))
    return FillShapes(
        grid_offset=np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64),
        grid_dims=np.array([g.shape for g in grids], dtype=np.int64),
        grid_origin=np.array([g.origin for g in grids], dtype=float),
        grid_spacing=np.array([g.spacing for g in grids], dtype=float),
        grid_values=np.ascontiguousarray(np.concatenate([g.values.ravel(order="C") for g in grids])),
        # a hair above the bound: a bin is skipped only when its nodes surely clear
        lipschitz=np.array([lipschitz_bound(g.values, g.spacing) * (1.0 + 1e-9) for g in grids]),
        node_offset=np.concatenate([[0], np.cumsum([len(t.nodes) for t in templates])]).astype(np.int64),
        nodes=np.ascontiguousarray(np.concatenate(nodes)),
        reach=np.array([np.linalg.norm(t.nodes, axis=1).max() * (1.0 + 1e-9) for t in templates]),
        bound=np.array([t.bounding_radius for t in templates], dtype=float),
        bins=np.array(bins, dtype=np.int64),
        bin_nodes=np.array(bin_nodes, dtype=np.int64),
        bin_centre=np.ascontiguousarray(np.array(centres, dtype=float).reshape(-1, 3)),
        bin_radius=np.array(radii, dtype=float))


def _candidates(rng, sites, first, count, step, tries):
    """The next `count` candidate sites from `first` on: each its jittered centre and its `tries`
    orientations, drawn from `rng` site by site in the order of the numpy reference (a jitter,
    then random_orientations(tries)); the orientations are normalised together, as
    random_orientations does row by row."""
    jitter = np.empty((count, 3))
    turn = np.empty((count, tries, 4))
    uniform, normal = rng.uniform, rng.normal
    for s in range(count):
        jitter[s] = uniform(-0.5, 0.5, 3)
        turn[s] = normal(size=(tries, 4))
    turn /= np.linalg.norm(turn, axis=2, keepdims=True)
    turn[turn[:, :, 0] < 0] *= -1.0
    return FillCandidates(sites[first:first + count] + jitter * step, turn)


def shape_fill(templates, template_of, drum_radius, drum_length, rng, gap=0.05, tries=30, progress=None):
    """Random positions and orientations of non-spherical bodies, checked shape against shape.

    A bounding-sphere lattice wastes most of the drum on bodies whose bounding
    radius is well above their equivalent radius (1.46 for the S_r = 0.8
    particle: the paper's 10,000-particle bed would not fit). Here the
    lattice pitch is set by the largest *equivalent* radius; each particle,
    in turn, takes the highest free site and draws random orientations
    (up to `tries`) until its surface nodes are clear of every neighbour's
    level set and every neighbour's nodes clear of its own (by gap times the
    equivalent radius), and all its nodes are inside the drum. A site no
    orientation fits is skipped. When the lattice is used up, a second pass
    tries its sites again in the same order with RETRY_TRIES times as many
    orientations: elongated bodies at a dense fill leave sites that 30 random
    orientations miss and a few hundred find. A fill that the first pass
    completes is the same with or without the second.

    The per-body work is the numba kernel ``lsdem.kernels.fill.place`` (a cell grid of the
    placed bodies finds the neighbours), called for up to FILL_CHUNK bodies at a time; the random
    numbers are drawn here, from `rng`, site by site in the order of the numpy reference
    ``_shape_fill_numpy`` and only for sites it would visit, so the placements, the errors and
    the state `rng` is left in are the reference's.

    templates : the ParticleTemplate objects; template_of : (n,) template index per particle.
    progress : a lsdem.progress.LiveLine that shows the bodies placed so far and an ETA, updated
        between kernel calls (it only reads the counts and the wall clock: the result is the same
        without it).
    Returns centres (n, 3) m and orientations (n, 4) (w, x, y, z), in particle order.
    """
    from .kernels import fill as kernels

    template_of = np.asarray(template_of, dtype=np.int64)
    count = len(template_of)
    used = sorted(set(template_of.tolist()))
    r_eq, pitch, margin, sites = _ordered_sites(templates, template_of, drum_radius, drum_length, gap, rng)
    shapes = _fill_shapes(templates)
    # cells as wide as the farthest reach of a near pair (two bounding radii and the margin), a hair wider
    size = (2.0 * max(templates[t].bounding_radius for t in used) + margin) * (1.0 + 1e-6)
    low = np.array([-drum_radius, -drum_radius, -0.5 * drum_length])
    dims = (np.ceil(-2.0 * low / size).astype(np.int64) + 1)
    bed = FillBed(template=template_of, centre=np.zeros((count, 3)), orientation=np.zeros((count, 4)),
                  bound=shapes.bound[template_of], head=np.full(int(np.prod(dims)), -1, dtype=np.int64),
                  link=np.full(count, -1, dtype=np.int64), low=low, size=float(size), dims=dims)
    near = np.zeros(max(count, 1), dtype=np.int64)  # the kernel's list of a site's near bodies
    chunk = max(1, min(FILL_CHUNK, count // FILL_UPDATES))
    step = pitch - 2.0 * r_eq
    site, passes, first_sites = 0, 1, sites
    k = 0
    began = time.perf_counter()
    while k < count:
        if progress is not None and progress.due():
            elapsed = time.perf_counter() - began
            eta = seconds_text(elapsed * (count - k) / k if k else math.nan)
            progress.update(f"lsdem: fill: {k}/{count} bodies placed ({site} of {len(sites)} sites tried), "
                            f"{elapsed:.0f} s, ETA {eta}")
        last = min(count, k + chunk)
        while k < last:
            # each body takes at least one site: drawing one site per body left never draws a
            # site the reference would not visit, so rng ends where the reference leaves it
            want = min(last - k, len(sites) - site)
            if want <= 0 and passes == 1:  # the second pass: the same sites, more orientations
                sites, passes, tries = np.concatenate([sites, first_sites]), 2, RETRY_TRIES * tries
                continue
            if want <= 0:
                raise FillError(f"only {k} of {count} particles fit in the drum (R = {drum_radius} m, "
                                f"L = {drum_length} m) without touching; use a larger drum or fewer particles")
            candidates = _candidates(rng, sites, site, want, step, tries)
            k, taken = kernels.place(shapes, bed, candidates, near, k, last, margin, drum_radius,
                                     0.5 * drum_length)
            site += taken
    if progress is not None:
        progress.close(f"lsdem: fill: {count} bodies placed in {time.perf_counter() - began:.1f} s "
                       f"({site} of {len(sites)} sites tried)")
    return bed.centre, bed.orientation
