"""Narrow phase: which surface nodes of one body are inside another, grouped into contacts.

Node-to-level-set contact (Section 2.3): the nodes of the *node holder* are
mapped into the body frame of the *grid holder* and phi, grad(phi) are
interpolated there (Eqs. 5-9). Penetrating nodes (phi < 0) are grouped into
patches: two penetrating nodes belong to the same patch when they are within
``link`` of each other on the node holder (union-find over the few
penetrating nodes). Each patch is one contact, described by its deepest node:
overlap delta = -phi, normal = grad(phi) / |grad(phi)| (out of the grid
holder), contact point half-way through the overlap. The force then depends
on the deepest point, not on how many nodes touch, so it does not grow with
the node count.

Which body holds the grid: a sphere's level set is exact (|x - c| - R), so a
sphere is the grid holder whenever one body is a sphere; otherwise the body
with the larger bounding radius holds the grid and the smaller one gives its
nodes (YADE's choice; ties go to the lower index as node holder). The paper
maps particle i's nodes into j's grid without saying which is which.
"""

import numpy as np

from . import levelset, quaternion
from ._jit import kernel

MAX_PATCHES = 4


@kernel
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@kernel
def group_patches(m, node_index, depth, body_nodes, link, parent, out_deepest):
    """Group m penetrating nodes into patches; return the number of patches (<= MAX_PATCHES).

    node_index (>= m,) global node indices; depth (>= m,) phi values (< 0);
    body_nodes (K, 3) node positions in the node holder's body frame; link (m)
    the grouping distance; parent (>= m,) scratch. out_deepest (MAX_PATCHES,)
    receives, per patch, the position in 0..m-1 of its deepest node. Patches
    are ordered by their first node, so the order is deterministic; beyond
    MAX_PATCHES the shallowest patches are dropped.
    """
    link2 = link * link
    for a in range(m):
        parent[a] = a
    for a in range(m):
        pa = body_nodes[node_index[a]]
        for b in range(a + 1, m):
            pb = body_nodes[node_index[b]]
            d0 = pa[0] - pb[0]
            d1 = pa[1] - pb[1]
            d2 = pa[2] - pb[2]
            if d0 * d0 + d1 * d1 + d2 * d2 < link2:
                ra = _find(parent, a)
                rb = _find(parent, b)
                if ra != rb:
                    if ra < rb:
                        parent[rb] = ra
                    else:
                        parent[ra] = rb
    count = 0
    # roots in order of first appearance; deepest member per root
    for a in range(m):
        if _find(parent, a) != a:
            continue
        deepest = a
        for b in range(a + 1, m):
            if _find(parent, b) == a and depth[b] < depth[deepest]:
                deepest = b
        if count < MAX_PATCHES:
            out_deepest[count] = deepest
            count += 1
        else:
            # keep the deepest MAX_PATCHES patches
            shallowest = 0
            for c in range(1, MAX_PATCHES):
                if depth[out_deepest[c]] > depth[out_deepest[shallowest]]:
                    shallowest = c
            if depth[deepest] < depth[out_deepest[shallowest]]:
                out_deepest[shallowest] = deepest
    return count


@kernel
def levelset_pair(nodes, node_start, node_stop, link, x_n, q_n,
                  grid_is_sphere, sphere_radius, grid_values, grid_offset, nx, ny, nz, origin, spacing,
                  bound_g, x_g, q_g, scratch_index, scratch_depth, scratch_normal, scratch_point,
                  scratch_parent, deepest, out_delta, out_normal, out_point):
    """Contacts between a node holder (nodes, pose x_n, q_n) and a grid holder (pose x_g, q_g).

    The grid holder is an exact sphere (grid_is_sphere, sphere_radius) or a
    template grid. Outputs per contact c < returned count: out_delta[c] (m),
    out_normal[c] (3,) world unit normal out of the grid holder, out_point[c]
    (3,) world contact point. Scratch arrays have room for len(scratch_index)
    penetrating nodes; extra ones are ignored (and counted in the return).
    Returns (count, overflow).
    """
    capacity = scratch_index.shape[0]
    m = 0
    overflow = 0
    bound2 = bound_g * bound_g
    for k in range(node_start, node_stop):
        a0, a1, a2 = quaternion.rotate(q_n, nodes[k, 0], nodes[k, 1], nodes[k, 2])
        p0 = x_n[0] + a0
        p1 = x_n[1] + a1
        p2 = x_n[2] + a2
        d0 = p0 - x_g[0]
        d1 = p1 - x_g[1]
        d2 = p2 - x_g[2]
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        if r2 >= bound2:
            continue  # outside the grid holder's bounding sphere
        if grid_is_sphere:
            r = np.sqrt(r2)
            phi = r - sphere_radius
            if phi >= 0.0 or r == 0.0:
                continue
            g0, g1, g2 = d0 / r, d1 / r, d2 / r
        else:
            b0, b1, b2 = quaternion.rotate_inverse(q_g, d0, d1, d2)
            ok, phi, h0, h1, h2 = levelset.sample(grid_values, grid_offset, nx, ny, nz,
                                                  origin[0], origin[1], origin[2], spacing, b0, b1, b2)
            if not ok or phi >= 0.0:
                continue
            g0, g1, g2 = quaternion.rotate(q_g, h0, h1, h2)
            norm = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            if norm == 0.0:
                continue
            g0 /= norm
            g1 /= norm
            g2 /= norm
        if m == capacity:
            overflow += 1
            continue
        scratch_index[m] = k
        scratch_depth[m] = phi
        scratch_normal[m, 0] = g0
        scratch_normal[m, 1] = g1
        scratch_normal[m, 2] = g2
        scratch_point[m, 0] = p0
        scratch_point[m, 1] = p1
        scratch_point[m, 2] = p2
        m += 1
    if m == 0:
        return 0, overflow
    count = group_patches(m, scratch_index, scratch_depth, nodes, link, scratch_parent, deepest)
    for c in range(count):
        a = deepest[c]
        delta = -scratch_depth[a]
        out_delta[c] = delta
        for e in range(3):
            out_normal[c, e] = scratch_normal[a, e]
            out_point[c, e] = scratch_point[a, e] + 0.5 * delta * scratch_normal[a, e]
    return count, overflow


@kernel
def sphere_sphere(x_n, r_n, x_g, r_g, out_delta, out_normal, out_point):
    """Analytic contact of two exact spheres; the normal points from g to n. Returns 0 or 1."""
    d0 = x_n[0] - x_g[0]
    d1 = x_n[1] - x_g[1]
    d2 = x_n[2] - x_g[2]
    dist = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    delta = r_n + r_g - dist
    if delta <= 0.0 or dist == 0.0:
        return 0
    out_delta[0] = delta
    out_normal[0, 0] = d0 / dist
    out_normal[0, 1] = d1 / dist
    out_normal[0, 2] = d2 / dist
    reach = r_g - 0.5 * delta
    for e in range(3):
        out_point[0, e] = x_g[e] + reach * out_normal[0, e]
    return 1
