"""Walls: the drum (a cylinder and two end plates turning about z) and static planes.

A wall is a row of ``walls`` (W, 8): kind, point (3), normal (3), radius.
kind 0: the drum cylinder of inner ``radius`` about the z axis; kind 1: a
plane that turns with the drum (an end plate); kind 2: a static plane.
Normals point into the domain; phi_wall(p) > 0 inside the domain. A wall has
infinite radius and mass in the contact law.
"""

import numpy as np

from . import narrowphase, quaternion
from ._jit import inline_kernel, kernel

CYLINDER = 0
TURNING_PLANE = 1
STATIC_PLANE = 2


@kernel
def wall_phi(wall, p0, p1, p2):
    """Signed distance of a point from a wall (> 0 inside the domain) and the wall normal there."""
    return wall_row_phi(wall[0], wall[1], wall[2], wall[3], wall[4], wall[5], wall[6], wall[7], p0, p1, p2)


@inline_kernel
def wall_row_phi(kind, c0, c1, c2, n0, n1, n2, radius, p0, p1, p2):
    """``wall_phi`` of a wall given by the values of its row (for callers that must not take
    a view of the row: in a parallel region each view counts a reference)."""
    if int(kind) == CYLINDER:
        r = np.sqrt(p0 * p0 + p1 * p1)
        if r == 0.0:
            return radius, 1.0, 0.0, 0.0
        return radius - r, -p0 / r, -p1 / r, 0.0
    return (p0 - c0) * n0 + (p1 - c1) * n1 + (p2 - c2) * n2, n0, n1, n2


@kernel
def wall_turns(wall):
    return int(wall[0]) != STATIC_PLANE


@kernel
def wall_contacts(wall, is_sphere, radius, bound, x, q, nodes, node_normals, node_range, link, e_star, work):
    """Contacts of one particle (its nodes node_range = (start, stop) of nodes and node_normals)
    with one wall; same outputs as ``narrowphase.levelset_pair``, in work (bundles.Work; a wall
    has infinite radius: R* = the particle's radius).

    The normal points out of the wall into the particle. Returns (count, overflow).
    """
    centre, c0, c1, c2 = wall_phi(wall, x[0], x[1], x[2])
    band = narrowphase.fit_band(link, radius, np.inf)
    if centre >= bound + (0.0 if is_sphere else band):
        return 0, 0
    if is_sphere:
        return _sphere_contact(centre, c0, c1, c2, radius, x, e_star, work.contact_delta, work.contact_normal,
                               work.contact_point, work.contact_force, work.contact_torque), 0
    m = 0
    overflow = 0
    rotation = quaternion.matrix(q)  # once per particle, not per node
    for k in range(node_range[0], node_range[1]):
        m, overflow = _wall_node_hit(k, m, overflow, wall, x, rotation, nodes, band, work)
    if m == 0:
        return 0, overflow
    return narrowphase.contacts_of_hits(m, overflow, link, x, e_star, radius, band, work)


@inline_kernel
def _sphere_contact(centre, c0, c1, c2, radius, x, e_star, out_delta, out_normal, out_point, out_force, out_torque):
    """The analytic contact of an exact sphere whose centre is ``centre`` (m) from the wall,
    the wall normal there (c0, c1, c2). Returns 0 or 1."""
    delta = radius - centre
    if delta <= 0.0:
        return 0
    out_delta[0] = delta
    out_normal[0, 0] = c0
    out_normal[0, 1] = c1
    out_normal[0, 2] = c2
    reach = radius - 0.5 * delta
    out_point[0, 0] = x[0] - reach * c0
    out_point[0, 1] = x[1] - reach * c1
    out_point[0, 2] = x[2] - reach * c2
    narrowphase.hertz_point_contact(delta, e_star, radius, 0, x, out_normal, out_point, out_force, out_torque)
    return 1


@inline_kernel
def _wall_node_hit(k, m, overflow, wall, x, rotation, nodes, band, work):
    """Test node k against the wall; if phi < band there, store it in row m of work's hits
    (bundles.Work). Returns (m, overflow)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
    v0 = nodes[k, 0]
    v1 = nodes[k, 1]
    v2 = nodes[k, 2]
    p0 = x[0] + r00 * v0 + r01 * v1 + r02 * v2
    p1 = x[1] + r10 * v0 + r11 * v1 + r12 * v2
    p2 = x[2] + r20 * v0 + r21 * v1 + r22 * v2
    phi, g0, g1, g2 = wall_phi(wall, p0, p1, p2)
    if phi >= band:
        return m, overflow
    if m == work.hit_index.shape[0]:
        return m, overflow + 1
    narrowphase.record_hit(m, k, phi, (g0, g1, g2), (g0, g1, g2), (p0, p1, p2), work)
    return m + 1, overflow


@kernel
def select_wall_nodes(wall, x, rotation, node_set, margin, band, candidates):
    """The particle's nodes (bundles.NodeSet; indices from its first node, into ``candidates``, in node order)
    that may come within ``band`` of the wall at this pose or at any pose that moves no node
    by more than ``margin`` (m). A wall's phi is a distance (1-Lipschitz), so a point with
    phi > margin + band stays out; whole bins go first, by their centre (phi > radius + margin + band).
    Returns the count, or -1 when more than len(candidates) or one past narrowphase.CACHE_INDEX_LIMIT."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
    slack = 1.0 + 1e-9  # round-off: the cull must never drop a node the full test would keep
    nodes, bin_nodes, bin_centre, bin_radius = (node_set.nodes, node_set.bin_nodes, node_set.bin_centre,
                                                node_set.bin_radius)
    first = bin_nodes[node_set.bin_lo]
    count = 0
    for bb in range(node_set.bin_lo, node_set.bin_hi):
        v0, v1, v2 = bin_centre[bb, 0], bin_centre[bb, 1], bin_centre[bb, 2]
        phi, _, _, _ = wall_phi(wall, x[0] + r00 * v0 + r01 * v1 + r02 * v2, x[1] + r10 * v0 + r11 * v1 + r12 * v2,
                                x[2] + r20 * v0 + r21 * v1 + r22 * v2)
        if phi > (bin_radius[bb] + margin) * slack + band:
            continue
        for k in range(bin_nodes[bb], bin_nodes[bb + 1]):
            v0, v1, v2 = nodes[k, 0], nodes[k, 1], nodes[k, 2]
            phi, _, _, _ = wall_phi(wall, x[0] + r00 * v0 + r01 * v1 + r02 * v2,
                                    x[1] + r10 * v0 + r11 * v1 + r12 * v2, x[2] + r20 * v0 + r21 * v1 + r22 * v2)
            if phi > margin * slack + band:
                continue
            if count == candidates.shape[0] or k - first > narrowphase.CACHE_INDEX_LIMIT:
                return -1
            candidates[count] = k - first
            count += 1
    return count


@kernel
def wall_contacts_cached(wall, is_sphere, radius, bound, x, q, node_set, e_star, margin, cache, work):
    """``wall_contacts`` with a per particle-wall cache of the nodes worth testing (the particle's
    nodes: bundles.NodeSet).

    cache (bundles.NodeCache): pose (12,) holds the particle's rotation matrix (row-major) and
    centroid at which nodes (CACHE_NODES,) int16 and count (1,) were chosen by
    ``select_wall_nodes`` (NaN: none yet); they stand while |dR| bound + |dx| <= margin
    (|dR| the Frobenius norm), so the result is bit for bit that of ``wall_contacts``.
    Wall geometry is fixed in the world (the drum turns about its own axis, which moves
    neither the cylinder nor the end plates), so only the particle's motion counts.
    """
    centre, _, _, _ = wall_phi(wall, x[0], x[1], x[2])
    link, nodes, bin_nodes = node_set.link, node_set.nodes, node_set.bin_nodes
    band = narrowphase.fit_band(link, radius, np.inf)
    if centre >= bound + band or is_sphere:
        return wall_contacts(wall, is_sphere, radius, bound, x, q, nodes, node_set.normals,
                             (bin_nodes[node_set.bin_lo], bin_nodes[node_set.bin_hi]), link, e_star, work)
    rotation = quaternion.matrix(q)
    pose = rotation + (x[0], x[1], x[2])
    if narrowphase.cache_is_stale(pose, cache.pose, bound, margin):
        cache.count[0] = select_wall_nodes(wall, x, rotation, node_set, margin, band, cache.nodes)
        for e in range(12):
            cache.pose[e] = pose[e]
    m = 0
    overflow = 0
    if cache.count[0] < 0:
        for k in range(bin_nodes[node_set.bin_lo], bin_nodes[node_set.bin_hi]):
            m, overflow = _wall_node_hit(k, m, overflow, wall, x, rotation, nodes, band, work)
    else:
        first = bin_nodes[node_set.bin_lo]
        for a in range(cache.count[0]):
            m, overflow = _wall_node_hit(first + cache.nodes[a], m, overflow, wall, x, rotation, nodes, band, work)
    if m == 0:
        return 0, overflow
    return narrowphase.contacts_of_hits(m, overflow, link, x, e_star, radius, band, work)
