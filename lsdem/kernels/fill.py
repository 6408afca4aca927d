"""The shape-checked fill's per-body work (``lsdem.fill.shape_fill``): sites, orientations, level sets.

Bodies are placed in turn, highest site first. For body k at a candidate site (its jittered
centre and ``tries`` random orientations, drawn by the caller in numpy so that the placements
do not depend on this module), each orientation is tried until one has all of k's surface nodes
inside the drum (by ``margin``), clear of every near neighbour's level set by ``margin``, and
every near neighbour's nodes clear of k's level set by ``margin``; a site no orientation fits is
skipped. The decisions are those of the numpy reference (``lsdem.fill._shape_fill_numpy``): the
same near set (centre distance minus the neighbour's bounding radius below k's bounding radius
plus the margin) and the same test of every node, with three shortcuts that cannot change an
answer:

* the near bodies come from a cell grid of the placed centres (a linked list per cell, cells at
  least as wide as two bounding radii and the margin): a site looks at its 27 cells, not at every
  body placed before it;
* the tests stop at the first failing node, and the neighbour that stopped one orientation is
  tried first with the next (the answer is the same in any order);
* nodes go by direction bins (a centre and a radius rho holding the bin's nodes): a bin whose
  sphere lies inside the drum, or beyond the other body's grid, or whose centre has phi >=
  margin + L rho (L: a Lipschitz bound of the trilinear phi) needs no node's test. Each holds
  with a slack (CULL_SLACK of the margin) far above round-off, so every node it skips passes.

Arguments travel in namedtuples built by ``lsdem.fill`` (numba passes their fields as arrays):

shapes : grid_offset (T,) into grid_values (flat, C order within each grid), grid_dims (T, 3),
    grid_origin (T, 3) m, grid_spacing (T,) m, grid_values (G,) m, lipschitz (T,) the bound L;
    node_offset (T + 1,) into nodes (K, 3) m body frame (grouped by bin), reach (T,) m the
    largest node distance from the centroid, bound (T,) m the bounding radii; bins (T + 1,) into
    the bins, bin_nodes (B + 1,) into the nodes, bin_centre (B, 3) m and bin_radius (B,) m.
bed : template (N,) per body, centre (N, 3) m and orientation (N, 4) of the placed bodies
    (written here), bound (N,) m their bounding radii; head (cells,) the first placed body of
    each cell (-1: none), link (N,) the next one of a body's cell (-1: none), low (3,) m the
    corner of cell (0, 0, 0), size m the cell width, dims (3,) the cells along x, y, z.
candidates : centre (S, 3) m the jittered sites, turn (S, tries, 4) their unit quaternions.
"""

import math

from ._jit import kernel
from .levelset import sample_phi
from .quaternion import matrix

CULL_SLACK = 1e-6
"""A bin of nodes is skipped only when it clears by this fraction of the margin more than needed:
far above the round-off of its bound (~1e-12 of the margin), far below the distances that matter."""


@kernel
def cell_of(bed, x, y, z):
    """The cell (i, j, k) of world point (x, y, z), clamped into the grid."""
    i = int(math.floor((x - bed.low[0]) / bed.size))
    j = int(math.floor((y - bed.low[1]) / bed.size))
    k = int(math.floor((z - bed.low[2]) / bed.size))
    return (min(max(i, 0), bed.dims[0] - 1), min(max(j, 0), bed.dims[1] - 1), min(max(k, 0), bed.dims[2] - 1))


@kernel
def insert(bed, body):
    """Put placed body ``body`` (its centre written) into its cell's list."""
    i, j, k = cell_of(bed, bed.centre[body, 0], bed.centre[body, 1], bed.centre[body, 2])
    cell = (i * bed.dims[1] + j) * bed.dims[2] + k
    bed.link[body] = bed.head[cell]
    bed.head[cell] = body


@kernel
def near_bodies(bed, near, x, y, z, reach):
    """Placed bodies j with |c_j - (x, y, z)| - bound_j < reach (bound_j: ``bed.bound``), into
    ``near``; returns their count. ``reach`` plus the largest bound is at most the cell width."""
    ci, cj, ck = cell_of(bed, x, y, z)
    count = 0
    for i in range(max(ci - 1, 0), min(ci + 2, bed.dims[0])):
        for j in range(max(cj - 1, 0), min(cj + 2, bed.dims[1])):
            for k in range(max(ck - 1, 0), min(ck + 2, bed.dims[2])):
                body = bed.head[(i * bed.dims[1] + j) * bed.dims[2] + k]
                while body >= 0:
                    dx = bed.centre[body, 0] - x
                    dy = bed.centre[body, 1] - y
                    dz = bed.centre[body, 2] - z
                    if math.sqrt(dx * dx + dy * dy + dz * dz) - bed.bound[body] < reach:
                        near[count] = body
                        count += 1
                    body = bed.link[body]
    return count


@kernel
def _drum_clear(shapes, t, pose, radius, half, margin):
    """Whether every node of template t at ``pose`` lies within ``radius`` of the axis and ``half``
    of z = 0 (stops at the first that does not). A bin whose sphere lies within both, with a slack
    far above round-off (CULL_SLACK of the margin), needs no node's test."""
    slack = CULL_SLACK * margin
    for b in range(shapes.bins[t], shapes.bins[t + 1]):
        x, y, z = _to_world(pose, shapes.bin_centre[b, 0], shapes.bin_centre[b, 1], shapes.bin_centre[b, 2])
        rho = shapes.bin_radius[b] + slack
        if math.hypot(x, y) + rho <= radius and abs(z) + rho <= half:
            continue
        for n in range(shapes.bin_nodes[b], shapes.bin_nodes[b + 1]):
            x, y, z = _to_world(pose, shapes.nodes[n, 0], shapes.nodes[n, 1], shapes.nodes[n, 2])
            if math.hypot(x, y) > radius or abs(z) > half:
                return False
    return True


@kernel
def _pose(q, x, y, z):
    """A body's pose: (its rotation matrix as 9 scalars, body -> world, row-major; its centre)."""
    return matrix(q), (x, y, z)


@kernel
def _to_world(pose, a, b, c):
    """Body-frame point (a, b, c) in the world: R p + centre."""
    (r00, r01, r02, r10, r11, r12, r20, r21, r22), (x, y, z) = pose
    return r00 * a + r01 * b + r02 * c + x, r10 * a + r11 * b + r12 * c + y, r20 * a + r21 * b + r22 * c + z


@kernel
def _to_body(pose, x, y, z):
    """World point (x, y, z) in the body frame: R^T (p - centre)."""
    (r00, r01, r02, r10, r11, r12, r20, r21, r22), (cx, cy, cz) = pose
    dx = x - cx
    dy = y - cy
    dz = z - cz
    return dx * r00 + dy * r10 + dz * r20, dx * r01 + dy * r11 + dz * r21, dx * r02 + dy * r12 + dz * r22


@kernel
def _phi(shapes, t, x, y, z):
    """(inside_grid, phi) of template t at body-frame point (x, y, z), trilinear."""
    return sample_phi(shapes.grid_values, shapes.grid_offset[t], shapes.grid_dims[t, 0], shapes.grid_dims[t, 1],
                      shapes.grid_dims[t, 2], shapes.grid_origin[t, 0], shapes.grid_origin[t, 1],
                      shapes.grid_origin[t, 2], shapes.grid_spacing[t], x, y, z)


@kernel
def _beyond_grid(shapes, t, x, y, z, reach):
    """Whether every point within ``reach`` of body-frame point (x, y, z) is outside template t's grid."""
    h = shapes.grid_spacing[t]
    for axis, v in ((0, x), (1, y), (2, z)):
        low = shapes.grid_origin[t, axis]
        if v < low - reach or v > low + h * (shapes.grid_dims[t, axis] - 1) + reach:
            return True
    return False


@kernel
def _nodes_clear(shapes, ta, pose_a, tb, pose_b, margin):
    """Whether every node of body a (template ta at pose_a) is clear of body b's level set (template
    tb at pose_b): outside b's grid or phi >= margin there.

    The nodes go by direction bins: a bin whose sphere (centre, radius rho) lies beyond b's grid
    needs no sample, nor one whose centre has phi >= margin + L rho (L: the Lipschitz bound of b's
    interpolated phi), with a slack far above round-off, so the answer is that of every node's own
    sample."""
    slack = CULL_SLACK * margin
    bound = shapes.lipschitz[tb]
    for b in range(shapes.bins[ta], shapes.bins[ta + 1]):
        x, y, z = _to_world(pose_a, shapes.bin_centre[b, 0], shapes.bin_centre[b, 1], shapes.bin_centre[b, 2])
        cx, cy, cz = _to_body(pose_b, x, y, z)
        rho = shapes.bin_radius[b]
        if _beyond_grid(shapes, tb, cx, cy, cz, rho + slack):
            continue
        inside, phi = _phi(shapes, tb, cx, cy, cz)
        if inside and phi - bound * rho >= margin + slack:
            continue
        for n in range(shapes.bin_nodes[b], shapes.bin_nodes[b + 1]):
            x, y, z = _to_world(pose_a, shapes.nodes[n, 0], shapes.nodes[n, 1], shapes.nodes[n, 2])
            x, y, z = _to_body(pose_b, x, y, z)
            inside, phi = _phi(shapes, tb, x, y, z)
            if inside and phi < margin:
                return False
    return True


@kernel
def _apart(shapes, bed, t, pose, j, margin):
    """Whether body k (template t at pose) and placed body j are clear of each other both ways:
    k's nodes of j's level set and j's nodes of k's."""
    tj = bed.template[j]
    pose_j = _pose(bed.orientation[j], bed.centre[j, 0], bed.centre[j, 1], bed.centre[j, 2])
    return _nodes_clear(shapes, t, pose, tj, pose_j, margin) and _nodes_clear(shapes, tj, pose_j, t, pose, margin)


@kernel
def place(shapes, bed, candidates, near, first, last, margin, radius, half):
    """Place bodies first, first + 1, ... (< last) at the candidate sites in turn.

    near : (N,) int64 scratch for the near bodies. margin : the clearance kept between bodies and
    from the walls, m; radius, half : the drum's radius and half length, m. Returns (the next body
    to place, the candidate sites used): it stops when every body up to ``last`` is placed or the
    candidates run out (the body it was placing then goes on at the caller's next candidates).
    """
    body = first
    site = 0
    sites = candidates.centre.shape[0]
    tries = candidates.turn.shape[1]
    while body < last and site < sites:
        t = bed.template[body]
        cx, cy, cz = candidates.centre[site, 0], candidates.centre[site, 1], candidates.centre[site, 2]
        count = near_bodies(bed, near, cx, cy, cz, shapes.bound[t] + margin)
        # every orientation inside the drum when the sphere of the nodes is (with a slack)
        reach = shapes.reach[t] + CULL_SLACK * margin
        inside_drum = math.hypot(cx, cy) + reach <= radius - margin and abs(cz) + reach <= half - margin
        lead = 0  # the neighbour that stopped the last orientation is tried first with the next
        for attempt in range(tries):
            q = candidates.turn[site, attempt]
            pose = _pose(q, cx, cy, cz)
            if not (inside_drum or _drum_clear(shapes, t, pose, radius - margin, half - margin, margin)):
                continue
            ok = True
            for m in range(count):
                index = (lead + m) % count
                if not _apart(shapes, bed, t, pose, near[index], margin):
                    lead = index
                    ok = False
                    break
            if ok:
                bed.centre[body, 0] = cx
                bed.centre[body, 1] = cy
                bed.centre[body, 2] = cz
                for c in range(4):
                    bed.orientation[body, c] = q[c]
                insert(bed, body)
                body += 1
                break
        site += 1
    return body, site
