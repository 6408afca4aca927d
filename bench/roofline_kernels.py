"""Kernels of bench/roofline.py: the level-set narrow phase cut into cumulative stages, and one
contact's essential work repeated on data in cache. They call lsdem's kernels (numpy and numba
only) and time nothing themselves: the caller times each call."""

import numpy as np
from numba import njit

from lsdem.kernels import levelset, narrowphase
from lsdem.kernels.bundles import Grid, NodeSet

STAGES = ("transform", "trilinear", "tricubic", "record", "patches", "fit")
"""Cumulative stages of ``narrow_stage``: 0 the pair's relative transform; 1 + the trilinear phi of
every cached candidate node (the band test); 2 + the tricubic phi and gradient of the nodes in the
band; 3 + their world gradient, normal and position written to the hit rows; 4 + the patches;
5 + the fit (``narrowphase.contacts_of_hits``, the whole narrow phase)."""


@njit(cache=False, error_model="numpy")
def _pair(k, pairs, radius, template, shapes, bound):
    """Pair k's node holder n, grid holder g (kernels/step.py's choice), their templates, R* and
    the grid holder's bundles.Grid."""
    i, j = pairs[k, 0], pairs[k, 1]
    t_sphere = shapes.is_sphere
    if t_sphere[template[j]] or (not t_sphere[template[i]] and bound[i] <= bound[j]):
        n, g = i, j
    else:
        n, g = j, i
    tn, tg = template[n], template[g]
    r_star = radius[n] * radius[g] / (radius[n] + radius[g])
    grid = Grid(t_sphere[tg], shapes.radius[tg], shapes.lipschitz[tg], shapes.grid_values, shapes.grid_offset[tg],
                shapes.grid_dims[tg, 0], shapes.grid_dims[tg, 1], shapes.grid_dims[tg, 2], shapes.grid_origin[tg],
                shapes.grid_spacing[tg], bound[g])
    return (n, g), (tn, tg), r_star, grid


@njit(cache=False, error_model="numpy")
def narrow_stage(stage, reach, pairs, x, q, bound, radius, template, shapes, e_star, cache_nodes, cache_count,
                 work):
    """Run stages 0..stage of the narrow phase on the pairs ``reach`` (indices into pairs, each
    with a fresh node cache). Returns (nodes tested, nodes in the band, contacts) summed."""
    tested = in_band = contacts = 0
    checksum = 0.0
    for r in range(reach.shape[0]):
        k = reach[r]
        (n, g), (tn, tg), r_star, grid = _pair(k, pairs, radius, template, shapes, bound)
        frames = narrowphase.relative_transform(x[n], q[n], x[g], q[g])
        transform, rn, rg = frames
        checksum += transform[9]
        if stage == 0:
            continue
        band = narrowphase.pair_band(shapes.link[tn], r_star, grid.is_sphere, grid.spacing)
        bound2 = (grid.bound + band) * (grid.bound + band)
        m00, m01, m02, m10, m11, m12, m20, m21, m22, t0, t1, t2 = transform
        first = shapes.bin_nodes[shapes.bins[tn]]
        origin = grid.origin
        m = 0
        for a in range(cache_count[k]):
            kk = first + cache_nodes[k, a]
            v0, v1, v2 = shapes.nodes[kk, 0], shapes.nodes[kk, 1], shapes.nodes[kk, 2]
            b0 = m00 * v0 + m01 * v1 + m02 * v2 + t0
            b1 = m10 * v0 + m11 * v1 + m12 * v2 + t1
            b2 = m20 * v0 + m21 * v1 + m22 * v2 + t2
            tested += 1
            if b0 * b0 + b1 * b1 + b2 * b2 >= bound2:
                continue
            ok, phi = levelset.sample_phi(grid.values, grid.offset, grid.nx, grid.ny, grid.nz, origin[0], origin[1],
                                          origin[2], grid.spacing, b0, b1, b2)
            if not ok or phi >= band:
                continue
            in_band += 1
            if stage == 1:
                checksum += phi
                continue
            ok, phi, slope = levelset.sample_cubic(grid.values, grid.offset, grid.nx, grid.ny, grid.nz, origin[0],
                                                   origin[1], origin[2], grid.spacing, b0, b1, b2)
            if stage == 2:
                checksum += phi + slope[0] + slope[1] + slope[2]
                continue
            h0, h1, h2 = slope
            g0 = rg[0] * h0 + rg[1] * h1 + rg[2] * h2
            g1 = rg[3] * h0 + rg[4] * h1 + rg[5] * h2
            g2 = rg[6] * h0 + rg[7] * h1 + rg[8] * h2
            c0, c1, c2 = shapes.node_normals[kk, 0], shapes.node_normals[kk, 1], shapes.node_normals[kk, 2]
            a0 = -(rn[0] * c0 + rn[1] * c1 + rn[2] * c2)
            a1 = -(rn[3] * c0 + rn[4] * c1 + rn[5] * c2)
            a2 = -(rn[6] * c0 + rn[7] * c1 + rn[8] * c2)
            p0 = x[n, 0] + rn[0] * v0 + rn[1] * v1 + rn[2] * v2
            p1 = x[n, 1] + rn[3] * v0 + rn[4] * v1 + rn[5] * v2
            p2 = x[n, 2] + rn[6] * v0 + rn[7] * v1 + rn[8] * v2
            narrowphase.record_hit(m, kk, phi, (g0, g1, g2), (a0, a1, a2), (p0, p1, p2), work)
            m += 1
        if stage <= 3 or m == 0:
            continue
        if stage == 4:
            contacts += narrowphase.group_patches(m, work.hit_point, work.hit_depth, shapes.link[tn], work.parent,
                                                  work.label, work.patch, work.deepest)
            continue
        count, _ = narrowphase.contacts_of_hits(m, 0, shapes.link[tn], x[n], e_star, r_star, band, work)
        contacts += count
    return tested, in_band, contacts, checksum


@njit(cache=False, error_model="numpy")
def select_all(reach, pairs, x, q, bound, radius, template, shapes, margin_factor, cache_pose, cache_nodes,
               cache_count):
    """Choose every pair's cached candidates afresh (``narrowphase.select_nodes``), as a stale cache does."""
    total = 0
    for r in range(reach.shape[0]):
        k = reach[r]
        (n, g), (tn, tg), r_star, grid = _pair(k, pairs, radius, template, shapes, bound)
        node_set = NodeSet(shapes.nodes, shapes.node_normals, shapes.bins[tn], shapes.bins[tn + 1], shapes.bin_axis,
                           shapes.bin_angle, shapes.bin_nodes, shapes.bin_centre, shapes.bin_radius, shapes.link[tn])
        transform, rn, rg = narrowphase.relative_transform(x[n], q[n], x[g], q[g])
        band = narrowphase.pair_band(shapes.link[tn], r_star, grid.is_sphere, grid.spacing)
        cache_count[k] = narrowphase.select_nodes(transform, rn, (x[n, 0] - x[g, 0], x[n, 1] - x[g, 1],
                                                                  x[n, 2] - x[g, 2]),
                                                  node_set, margin_factor * radius[n], band, grid, cache_nodes[k])
        for e in range(12):
            cache_pose[k, e] = transform[e]
        total += cache_count[k]
    return total


@njit(cache=False, error_model="numpy")
def sample_in_cache(reps, points, values, offset, nx, ny, nz, origin, spacing):
    """``reps`` times the tricubic phi and gradient of the body-frame points (m, 3) of one contact's
    window (the same few grid bricks each time: data in L1). Returns a checksum."""
    total = 0.0
    for _ in range(reps):
        for a in range(points.shape[0]):
            ok, phi, slope = levelset.sample_cubic(values, offset, nx, ny, nz, origin[0], origin[1], origin[2],
                                                   spacing, points[a, 0], points[a, 1], points[a, 2])
            total += phi + slope[0]
    return total


@njit(cache=False, error_model="numpy")
def fit_in_cache(reps, m, link, x_n, e_star, r_star, band, depth, gradient, point, work):
    """``reps`` times the patches and fit of one contact's m recorded hits (``contacts_of_hits``),
    the hits copied back into the work rows first (the fit leaves them as they are; the copy is
    a few hundred bytes). Returns the contacts of the last call."""
    count = 0
    for _ in range(reps):
        for a in range(m):
            work.hit_depth[a] = depth[a]
            for e in range(6):
                work.hit_gradient[a, e] = gradient[a, e]
            for e in range(3):
                work.hit_point[a, e] = point[a, e]
        count, _ = narrowphase.contacts_of_hits(m, 0, link, x_n, e_star, r_star, band, work)
    return count


@njit(cache=False, error_model="numpy")
def flops_floor(reps, a):
    """``reps`` x 64 dependent-free multiply-adds on a (64,) array in registers and L1: the machine's
    rate of the tricubic sum's arithmetic (4 sums of 64 products a point), for the roofline."""
    s0 = s1 = s2 = s3 = 0.0
    for r in range(reps):
        w = 1.0 + 1e-9 * r
        for e in range(64):
            v = a[e]
            s0 += w * v
            s1 += (w + 1.0) * v
            s2 += (w + 2.0) * v
            s3 += (w + 3.0) * v
    return s0 + s1 + s2 + s3
