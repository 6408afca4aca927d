"""Narrow phase: which surface nodes of one body are inside another, grouped into contacts.

Node-to-level-set contact (Section 2.3): the nodes of the *node holder* are
mapped into the body frame of the *grid holder* and phi, grad(phi) are
interpolated there (Eqs. 5-9). Penetrating nodes (phi < 0) are grouped into
patches: two penetrating nodes belong to the same patch when they are within
``link`` of each other on the node holder (union-find over the few
penetrating nodes). Each patch is one contact.

The elastic force of a patch is distributed over its nodes: node k, with
depth d_k = -phi_k and area share a_k, carries

    f_k = C sqrt(d_k) a_k grad(phi_k),   C = E* / (pi sqrt(R*)).

For two spheres the depth over the overlap cap is d(r) = delta - r^2 / (2 R*)
to first order, and the integral of C sqrt(d) over the cap is Table 1's
4/3 E* sqrt(R*) delta^1.5 (exactly for a sphere on a plane; for two spheres
to first order in delta/R: measured Hertz x (1 - 0.30 delta/R), 2 % low at
the largest overlap of a 1 m/s impact of 4 mm spheres), so the patch follows
the Hertz law for any orientation and, because the area shares sum to the
surface area, without growing with the node count. The force is the gradient of the potential
sum_k a_k (2/3) C d_k^1.5 (the trilinear gradient is the exact derivative of
the trilinear phi), so undamped contacts conserve energy, and its torque is
the sum over the nodes, so a node sitting off the line of centres adds no
spurious spin. A single deepest node, by contrast, jumps from node to node.
Damping and friction (Table 1) then act at the patch's centroid with the
equivalent overlap delta = (|F_e| / (4/3 E* sqrt(R*)))^(2/3) and the normal
F_e / |F_e|.

Which body holds the grid: a sphere's level set is exact (|x - c| - R), so a
sphere is the grid holder whenever one body is a sphere; otherwise the body
with the larger bounding radius holds the grid and the smaller one gives its
nodes (YADE's choice; ties go to the lower index as node holder). The paper
maps particle i's nodes into j's grid without saying which is which.

Which nodes are tested (all exact: the contacts are bit for bit those of testing
every node, see the tests):
1. one relative transform per pair maps the node holder's nodes into the grid
   holder's frame, and phi is sampled before its gradient;
2. nodes are grouped in direction bins (``lsdem.templates.direction_bins``);
   ``levelset_pair_binned`` skips bins facing away from the grid holder's
   bounding sphere;
3. the solver's ``levelset_pair_cached`` keeps, per pair, the few candidate
   nodes (``select_nodes``) that can reach phi < 0 while no node moves more
   than a margin relative to the partner, using a Lipschitz bound of the
   interpolated phi; in a settled bed a pair then tests ~10 of 1000 nodes a
   step and chooses its candidates again every few hundred steps.
"""

import numpy as np

from . import levelset, quaternion
from ._jit import inline_kernel, kernel

MAX_PATCHES = 4


@kernel
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@kernel
def group_patches(m, node_index, depth, body_nodes, link, parent, label, patch_deepest, deepest):
    """Group m penetrating nodes into patches; return the number kept (<= MAX_PATCHES).

    node_index (>= m,) global node indices; depth (>= m,) phi values (< 0);
    body_nodes (K, 3) node positions in the node holder's body frame; link (m)
    the grouping distance; parent, label, patch_deepest (>= m,) int scratch.
    On return label[a] in 0..count-1 is the patch of node a (-1: dropped) and
    deepest[p] the position of patch p's deepest node. Patches are numbered in
    the order of their first node, so the result is deterministic; beyond
    MAX_PATCHES only the deepest patches are kept.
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
                if ra != rb:  # the smaller index stays the root, so roots come first
                    if ra < rb:
                        parent[rb] = ra
                    else:
                        parent[ra] = rb
    patches = 0
    for a in range(m):
        root = _find(parent, a)
        if root == a:
            label[a] = patches
            patch_deepest[patches] = a
            patches += 1
        else:
            label[a] = label[root]
            if depth[a] < depth[patch_deepest[label[a]]]:
                patch_deepest[label[a]] = a
    if patches <= MAX_PATCHES:
        for p in range(patches):
            deepest[p] = patch_deepest[p]
        return patches
    # keep the MAX_PATCHES deepest patches, in their original order
    for p in range(patches):
        parent[p] = 0  # rank: how many patches are deeper
        for q in range(patches):
            dq = depth[patch_deepest[q]]
            dp = depth[patch_deepest[p]]
            if dq < dp or (dq == dp and q < p):
                parent[p] += 1
    kept = 0
    for p in range(patches):
        if parent[p] < MAX_PATCHES:
            deepest[kept] = patch_deepest[p]
            parent[p] = kept
            kept += 1
        else:
            parent[p] = -1
    for a in range(m):
        label[a] = parent[label[a]]
    return kept


@kernel
def patch_contacts(m, count, label, node_index, depth, gradients, points, node_areas, x_n, e_star, r_star,
                   out_delta, out_normal, out_point, out_force, out_torque):
    """One contact per patch from its penetrating nodes (the distributed law of the module docstring)."""
    stiffness = e_star / (np.pi * np.sqrt(r_star))
    hertz = 4.0 / 3.0 * e_star * np.sqrt(r_star)
    for c in range(count):
        weight = f0 = f1 = f2 = t0 = t1 = t2 = p0 = p1 = p2 = 0.0
        for a in range(m):
            if label[a] != c:
                continue
            w = np.sqrt(-depth[a]) * node_areas[node_index[a]]
            k0 = stiffness * w * gradients[a, 0]
            k1 = stiffness * w * gradients[a, 1]
            k2 = stiffness * w * gradients[a, 2]
            r0 = points[a, 0] - x_n[0]
            r1 = points[a, 1] - x_n[1]
            r2 = points[a, 2] - x_n[2]
            f0 += k0
            f1 += k1
            f2 += k2
            t0 += r1 * k2 - r2 * k1
            t1 += r2 * k0 - r0 * k2
            t2 += r0 * k1 - r1 * k0
            weight += w
            p0 += w * points[a, 0]
            p1 += w * points[a, 1]
            p2 += w * points[a, 2]
        magnitude = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        delta = (magnitude / hertz) ** (2.0 / 3.0)
        n0, n1, n2 = f0 / magnitude, f1 / magnitude, f2 / magnitude
        out_delta[c] = delta
        out_normal[c, 0] = n0
        out_normal[c, 1] = n1
        out_normal[c, 2] = n2
        out_point[c, 0] = p0 / weight + 0.5 * delta * n0
        out_point[c, 1] = p1 / weight + 0.5 * delta * n1
        out_point[c, 2] = p2 / weight + 0.5 * delta * n2
        out_force[c, 0] = f0
        out_force[c, 1] = f1
        out_force[c, 2] = f2
        out_torque[c, 0] = t0
        out_torque[c, 1] = t1
        out_torque[c, 2] = t2


@kernel
def record_hit(m, k, phi, g0, g1, g2, p0, p1, p2, scratch_index, scratch_depth, scratch_normal, scratch_point):
    """Store penetrating node k (depth phi < 0, gradient g, world position p) in scratch row m."""
    scratch_index[m] = k
    scratch_depth[m] = phi
    scratch_normal[m, 0] = g0
    scratch_normal[m, 1] = g1
    scratch_normal[m, 2] = g2
    scratch_point[m, 0] = p0
    scratch_point[m, 1] = p1
    scratch_point[m, 2] = p2


@inline_kernel
def relative_transform(x_n, q_n, x_g, q_g):
    """Node holder body frame -> grid holder body frame: b = M p + t, with M = R_g^T R_n and
    t = R_g^T (x_n - x_g). Returns (M (9-tuple, row-major) + t (3), R_n (9), R_g (9))."""
    n00, n01, n02, n10, n11, n12, n20, n21, n22 = quaternion.matrix(q_n)
    g00, g01, g02, g10, g11, g12, g20, g21, g22 = quaternion.matrix(q_g)
    e0 = x_n[0] - x_g[0]
    e1 = x_n[1] - x_g[1]
    e2 = x_n[2] - x_g[2]
    transform = (g00 * n00 + g10 * n10 + g20 * n20, g00 * n01 + g10 * n11 + g20 * n21,
                 g00 * n02 + g10 * n12 + g20 * n22,
                 g01 * n00 + g11 * n10 + g21 * n20, g01 * n01 + g11 * n11 + g21 * n21,
                 g01 * n02 + g11 * n12 + g21 * n22,
                 g02 * n00 + g12 * n10 + g22 * n20, g02 * n01 + g12 * n11 + g22 * n21,
                 g02 * n02 + g12 * n12 + g22 * n22,
                 g00 * e0 + g10 * e1 + g20 * e2, g01 * e0 + g11 * e1 + g21 * e2, g02 * e0 + g12 * e1 + g22 * e2)
    return (transform, (n00, n01, n02, n10, n11, n12, n20, n21, n22),
            (g00, g01, g02, g10, g11, g12, g20, g21, g22))


@inline_kernel
def _node_hit(k, m, overflow, nodes, transform, rn, rg, x_n, grid_is_sphere, sphere_radius,
              grid_values, grid_offset, nx, ny, nz, origin, spacing, bound2,
              scratch_index, scratch_depth, scratch_normal, scratch_point):
    """Test node k of the node holder; if it penetrates, store it in scratch row m.
    Returns the new (m, overflow)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22, t0, t1, t2 = transform
    v0 = nodes[k, 0]
    v1 = nodes[k, 1]
    v2 = nodes[k, 2]
    b0 = m00 * v0 + m01 * v1 + m02 * v2 + t0
    b1 = m10 * v0 + m11 * v1 + m12 * v2 + t1
    b2 = m20 * v0 + m21 * v1 + m22 * v2 + t2
    r2 = b0 * b0 + b1 * b1 + b2 * b2
    if r2 >= bound2:
        return m, overflow  # outside the grid holder's bounding sphere
    if grid_is_sphere:
        r = np.sqrt(r2)
        phi = r - sphere_radius
        if phi >= 0.0 or r == 0.0:
            return m, overflow
        h0, h1, h2 = b0 / r, b1 / r, b2 / r
    else:
        ok, phi = levelset.sample_phi(grid_values, grid_offset, nx, ny, nz,
                                      origin[0], origin[1], origin[2], spacing, b0, b1, b2)
        if not ok or phi >= 0.0:
            return m, overflow
        ok, phi, h0, h1, h2 = levelset.sample(grid_values, grid_offset, nx, ny, nz,
                                              origin[0], origin[1], origin[2], spacing, b0, b1, b2)
    if m == scratch_index.shape[0]:
        return m, overflow + 1
    # to the world: gradient by R_g (|grad phi| ~ 1, kept unnormalised), node by R_n
    g0 = rg[0] * h0 + rg[1] * h1 + rg[2] * h2
    g1 = rg[3] * h0 + rg[4] * h1 + rg[5] * h2
    g2 = rg[6] * h0 + rg[7] * h1 + rg[8] * h2
    p0 = x_n[0] + rn[0] * v0 + rn[1] * v1 + rn[2] * v2
    p1 = x_n[1] + rn[3] * v0 + rn[4] * v1 + rn[5] * v2
    p2 = x_n[2] + rn[6] * v0 + rn[7] * v1 + rn[8] * v2
    record_hit(m, k, phi, g0, g1, g2, p0, p1, p2, scratch_index, scratch_depth, scratch_normal, scratch_point)
    return m + 1, overflow


@inline_kernel
def _cone(rn, e0, e1, e2, bound):
    """The grid holder's centre in the node holder's frame, c = -R_n^T e with e = x_n - x_g, its distance
    and the half-angle (sin, cos, angle) under which a sphere of radius ``bound`` about it is
    seen from the node holder's centroid. Returns (cull, c0, c1, c2, distance, sin, cos, beta);
    cull is False when the centroid is inside that sphere (no direction can be ruled out)."""
    c0 = -(rn[0] * e0 + rn[3] * e1 + rn[6] * e2)
    c1 = -(rn[1] * e0 + rn[4] * e1 + rn[7] * e2)
    c2 = -(rn[2] * e0 + rn[5] * e1 + rn[8] * e2)
    distance = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    cull = distance > bound
    sin_beta = bound / distance if cull else 1.0
    cos_beta = np.sqrt(max(0.0, 1.0 - sin_beta * sin_beta))
    beta = np.arcsin(min(sin_beta, 1.0))
    return cull, c0, c1, c2, distance, sin_beta, cos_beta, beta


@inline_kernel
def _facing(bb, bin_axis, bin_angle, cone):
    """Whether bin bb may face the sphere of ``_cone`` (a bin whose nodes are within alpha of
    its axis u cannot when angle(u, c) > alpha + beta)."""
    cull, c0, c1, c2, distance, sin_beta, cos_beta, beta = cone
    if cull and bin_angle[bb, 0] + beta < np.pi:
        cos_limit = bin_angle[bb, 1] * cos_beta - bin_angle[bb, 2] * sin_beta
        facing = bin_axis[bb, 0] * c0 + bin_axis[bb, 1] * c1 + bin_axis[bb, 2] * c2
        if facing < (cos_limit - 1e-9) * distance:
            return False
    return True


@kernel
def levelset_pair_binned(nodes, node_areas, bin_lo, bin_hi, bin_axis, bin_angle, bin_nodes, link, x_n, q_n,
                         e_star, r_star, grid_is_sphere, sphere_radius, grid_values, grid_offset, nx, ny, nz, origin,
                         spacing, bound_g, x_g, q_g, scratch_index, scratch_depth, scratch_normal, scratch_point,
                         scratch_parent, scratch_label, scratch_patch, deepest, out_delta, out_normal, out_point,
                         out_force, out_torque):
    """``levelset_pair`` over the node holder's direction bins bin_lo .. bin_hi-1
    (``lsdem.templates.direction_bins``): bins facing away from the grid holder
    are skipped whole, most of the nodes of a pair at contact distance.
    """
    # One transform per pair, node holder's body frame -> grid holder's body frame;
    # world positions and normals are computed for penetrating nodes only.
    transform, rn, rg = relative_transform(x_n, q_n, x_g, q_g)
    # Direction cull, in the node holder's frame: the grid holder's bounding sphere
    # (centre c, radius rho) is seen from the centroid within a cone of half-angle
    # beta = asin(rho / |c|); a node p can lie in it only if angle(p, c) <= beta, so
    # a bin whose nodes are within alpha of its axis u is skipped when
    # angle(u, c) > alpha + beta.
    cone = _cone(rn, x_n[0] - x_g[0], x_n[1] - x_g[1], x_n[2] - x_g[2], bound_g)
    m = 0
    overflow = 0
    for bb in range(bin_lo, bin_hi):
        if not _facing(bb, bin_axis, bin_angle, cone):
            continue
        for k in range(bin_nodes[bb], bin_nodes[bb + 1]):
            m, overflow = _node_hit(k, m, overflow, nodes, transform, rn, rg, x_n, grid_is_sphere, sphere_radius,
                                    grid_values, grid_offset, nx, ny, nz, origin, spacing, bound_g * bound_g,
                                    scratch_index, scratch_depth, scratch_normal, scratch_point)
    return contacts_of_hits(m, overflow, nodes, node_areas, link, x_n, e_star, r_star, scratch_index, scratch_depth,
                   scratch_normal, scratch_point, scratch_parent, scratch_label, scratch_patch, deepest, out_delta,
                   out_normal, out_point, out_force, out_torque)


@kernel
def contacts_of_hits(m, overflow, nodes, node_areas, link, x_n, e_star, r_star, scratch_index, scratch_depth,
                     scratch_normal, scratch_point, scratch_parent, scratch_label, scratch_patch, deepest, out_delta,
                     out_normal, out_point, out_force, out_torque):
    """Patches and contacts of the m penetrating nodes in the scratch rows (pairs and walls);
    returns (count, overflow)."""
    if m == 0:
        return 0, overflow
    count = group_patches(m, scratch_index, scratch_depth, nodes, link, scratch_parent, scratch_label,
                          scratch_patch, deepest)
    patch_contacts(m, count, scratch_label, scratch_index, scratch_depth, scratch_normal, scratch_point,
                   node_areas, x_n, e_star, r_star, out_delta, out_normal, out_point, out_force, out_torque)
    return count, overflow


@inline_kernel
def cache_is_stale(pose, cache_pose, bound, margin):
    """Whether a body's nodes (all within ``bound``, m, of its origin) may have moved by more
    than ``margin`` (m) since ``cache_pose``: pose and cache_pose are a rotation matrix
    (9, row-major) and a translation (3); the test is |dR|_F bound + |dt| > margin, which
    a NaN cache_pose (nothing cached yet) always passes."""
    rotation = 0.0
    for e in range(9):
        d = pose[e] - cache_pose[e]
        rotation += d * d
    shift = 0.0
    for e in range(9, 12):
        d = pose[e] - cache_pose[e]
        shift += d * d
    return not (np.sqrt(rotation) * bound + np.sqrt(shift) <= margin)


CACHE_NODES = 128
"""Room for candidate nodes in a pair's cache; a pair with more tests every facing bin each step."""


@kernel
def select_nodes(transform, rn, e0, e1, e2, bin_lo, bin_hi, bin_axis, bin_angle, bin_nodes, bin_centre, bin_radius,
                 nodes, margin, grid_is_sphere, sphere_radius, lipschitz, grid_values, grid_offset, nx, ny, nz,
                 origin, spacing, bound_g, candidates):
    """The node holder's nodes (indices from its first node, into ``candidates``) that may be
    inside the grid holder at this relative pose or at any pose that moves no node by more
    than ``margin`` (m) in the grid holder's frame, in the order the full test visits them.
    Returns their count, or -1 when more than len(candidates).

    With L the grid's Lipschitz bound (``lsdem.templates.lipschitz_bound``; 1 for an exact
    sphere), a point at which phi > L margin keeps phi > 0 within the margin. Whole bins
    (centre c, every node within rho of c) are ruled out first, by one sample each:
    - bins facing away from the grid holder's bounding sphere widened by the margin (``_facing``);
    - c farther than rho + margin outside that sphere or outside the grid's box;
    - phi(c) > L (rho + margin).
    The nodes of the remaining bins are kept unless, in the same way, they are farther than
    the margin outside the bounding sphere or the grid, or phi > L margin.
    """
    m00, m01, m02, m10, m11, m12, m20, m21, m22, t0, t1, t2 = transform
    slack = 1.0 + 1e-9  # round-off: the cull must never drop a node the full test would keep
    cone = _cone(rn, e0, e1, e2, bound_g + margin)
    hi0 = origin[0] + spacing * (nx - 1)
    hi1 = origin[1] + spacing * (ny - 1)
    hi2 = origin[2] + spacing * (nz - 1)
    first = bin_nodes[bin_lo]
    count = 0
    for bb in range(bin_lo, bin_hi):
        if not _facing(bb, bin_axis, bin_angle, cone):
            continue
        if not _may_reach(bin_centre[bb, 0], bin_centre[bb, 1], bin_centre[bb, 2], (bin_radius[bb] + margin) * slack,
                          transform, grid_is_sphere, sphere_radius, lipschitz, grid_values, grid_offset, nx, ny, nz,
                          origin, spacing, hi0, hi1, hi2, bound_g):
            continue
        for k in range(bin_nodes[bb], bin_nodes[bb + 1]):
            if not _may_reach(nodes[k, 0], nodes[k, 1], nodes[k, 2], margin * slack, transform, grid_is_sphere,
                              sphere_radius, lipschitz, grid_values, grid_offset, nx, ny, nz, origin, spacing,
                              hi0, hi1, hi2, bound_g):
                continue
            if count == candidates.shape[0]:
                return -1
            candidates[count] = k - first
            count += 1
    return count


@inline_kernel
def _may_reach(v0, v1, v2, reach, transform, grid_is_sphere, sphere_radius, lipschitz, grid_values, grid_offset,
               nx, ny, nz, origin, spacing, hi0, hi1, hi2, bound_g):
    """Whether a point within ``reach`` of node-frame point v (after the transform to the grid
    holder's frame) can be inside the grid holder's bounding sphere, grid box and surface."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22, t0, t1, t2 = transform
    b0 = m00 * v0 + m01 * v1 + m02 * v2 + t0
    b1 = m10 * v0 + m11 * v1 + m12 * v2 + t1
    b2 = m20 * v0 + m21 * v1 + m22 * v2 + t2
    r = np.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    if r - bound_g > reach:
        return False
    if grid_is_sphere:
        return r - sphere_radius <= reach
    ok, phi = levelset.sample_phi(grid_values, grid_offset, nx, ny, nz, origin[0], origin[1], origin[2], spacing,
                                  b0, b1, b2)
    if ok:
        return phi <= lipschitz * reach
    d0 = max(0.0, origin[0] - b0, b0 - hi0)
    d1 = max(0.0, origin[1] - b1, b1 - hi1)
    d2 = max(0.0, origin[2] - b2, b2 - hi2)
    return d0 * d0 + d1 * d1 + d2 * d2 <= reach * reach


@kernel
def levelset_pair_cached(nodes, node_areas, bin_lo, bin_hi, bin_axis, bin_angle, bin_nodes, bin_centre, bin_radius,
                         link, x_n, q_n, bound_n, margin, e_star, r_star, grid_is_sphere, sphere_radius, lipschitz,
                         grid_values, grid_offset, nx, ny, nz, origin, spacing, bound_g, x_g, q_g,
                         cache_pose, cache_nodes, cache_count, scratch_index, scratch_depth, scratch_normal,
                         scratch_point, scratch_parent, scratch_label, scratch_patch, deepest, out_delta, out_normal,
                         out_point, out_force, out_torque):
    """``levelset_pair_binned`` with a per-pair cache of the nodes worth testing.

    cache_pose (12,) is the relative transform (M row-major, t; see ``relative_transform``)
    at which cache_nodes (CACHE_NODES,) int16 and cache_count (1,) were chosen by
    ``select_nodes`` (NaN: none yet). While no node of the node holder (all within
    bound_n, m, of its centroid) has moved by more than ``margin`` (m) in the grid
    holder's frame since then, |dM| bound_n + |dt| <= margin with |dM| the Frobenius norm,
    the cached nodes are the only ones that can penetrate, so the result is bit for bit
    that of ``levelset_pair_binned``; otherwise the cache is chosen again.
    """
    transform, rn, rg = relative_transform(x_n, q_n, x_g, q_g)
    e0, e1, e2 = x_n[0] - x_g[0], x_n[1] - x_g[1], x_n[2] - x_g[2]
    if cache_is_stale(transform, cache_pose, bound_n, margin):
        cache_count[0] = select_nodes(transform, rn, e0, e1, e2, bin_lo, bin_hi, bin_axis, bin_angle, bin_nodes,
                                      bin_centre, bin_radius, nodes, margin, grid_is_sphere, sphere_radius, lipschitz,
                                      grid_values, grid_offset, nx, ny, nz, origin, spacing, bound_g, cache_nodes)
        for e in range(12):
            cache_pose[e] = transform[e]
    m = 0
    overflow = 0
    bound2 = bound_g * bound_g
    if cache_count[0] < 0:  # too many candidates to cache: the per-step direction cull
        cone = _cone(rn, e0, e1, e2, bound_g)
        for bb in range(bin_lo, bin_hi):
            if _facing(bb, bin_axis, bin_angle, cone):
                for k in range(bin_nodes[bb], bin_nodes[bb + 1]):
                    m, overflow = _node_hit(k, m, overflow, nodes, transform, rn, rg, x_n, grid_is_sphere,
                                            sphere_radius, grid_values, grid_offset, nx, ny, nz, origin, spacing,
                                            bound2, scratch_index, scratch_depth, scratch_normal, scratch_point)
    else:
        first = bin_nodes[bin_lo]
        for a in range(cache_count[0]):
            m, overflow = _node_hit(first + cache_nodes[a], m, overflow, nodes, transform, rn, rg, x_n,
                                    grid_is_sphere, sphere_radius, grid_values, grid_offset, nx, ny, nz, origin,
                                    spacing, bound2, scratch_index, scratch_depth, scratch_normal, scratch_point)
    return contacts_of_hits(m, overflow, nodes, node_areas, link, x_n, e_star, r_star, scratch_index, scratch_depth,
                   scratch_normal, scratch_point, scratch_parent, scratch_label, scratch_patch, deepest, out_delta,
                   out_normal, out_point, out_force, out_torque)


@kernel
def levelset_pair(nodes, node_areas, node_start, node_stop, link, x_n, q_n, e_star, r_star,
                  grid_is_sphere, sphere_radius, grid_values, grid_offset, nx, ny, nz, origin, spacing,
                  bound_g, x_g, q_g, scratch_index, scratch_depth, scratch_normal, scratch_point,
                  scratch_parent, scratch_label, scratch_patch, deepest, out_delta, out_normal, out_point,
                  out_force, out_torque):
    """Contacts between a node holder (nodes, pose x_n, q_n) and a grid holder (pose x_g, q_g).

    The grid holder is an exact sphere (grid_is_sphere, sphere_radius) or a
    template grid. Outputs per contact c < returned count: out_delta[c] the
    equivalent overlap (m), out_normal[c] (3,) world unit normal out of the
    grid holder, out_point[c] (3,) world contact point, out_force[c] (3,) the
    elastic force on the node holder (N) and out_torque[c] (3,) its torque
    about x_n (N m). Scratch arrays have room for len(scratch_index)
    penetrating nodes; extra ones are ignored (and counted in the return).
    Returns (count, overflow).
    """
    axis = np.zeros((1, 3))
    angle = np.array([[np.pi, -1.0, 0.0]])  # one bin of every node, never culled
    bin_nodes = np.array([node_start, node_stop], dtype=np.int64)
    return levelset_pair_binned(nodes, node_areas, 0, 1, axis, angle, bin_nodes, link, x_n, q_n, e_star, r_star,
                                grid_is_sphere, sphere_radius, grid_values, grid_offset, nx, ny, nz, origin, spacing,
                                bound_g, x_g, q_g, scratch_index, scratch_depth, scratch_normal, scratch_point,
                                scratch_parent, scratch_label, scratch_patch, deepest, out_delta, out_normal,
                                out_point, out_force, out_torque)


@kernel
def hertz_point_contact(delta, e_star, r_star, c, x_n, out_normal, out_point, out_force, out_torque):
    """Elastic force and torque of an analytic contact c (Table 1 normal law at one point)."""
    f = 4.0 / 3.0 * e_star * np.sqrt(r_star) * delta ** 1.5
    for e in range(3):
        out_force[c, e] = f * out_normal[c, e]
    r0 = out_point[c, 0] - x_n[0]
    r1 = out_point[c, 1] - x_n[1]
    r2 = out_point[c, 2] - x_n[2]
    out_torque[c, 0] = r1 * out_force[c, 2] - r2 * out_force[c, 1]
    out_torque[c, 1] = r2 * out_force[c, 0] - r0 * out_force[c, 2]
    out_torque[c, 2] = r0 * out_force[c, 1] - r1 * out_force[c, 0]


@kernel
def sphere_sphere(x_n, r_n, x_g, r_g, e_star, r_star, out_delta, out_normal, out_point, out_force, out_torque):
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
    hertz_point_contact(delta, e_star, r_star, 0, x_n, out_normal, out_point, out_force, out_torque)
    return 1
