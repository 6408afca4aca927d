"""Numba kernels of the multisphere (clump) fits.

This module imports only numpy and numba (the project rule for every
``@njit`` function); the validating wrappers live in ``shtools.multisphere``.
Lengths are metres throughout; voxel grids are cell-centred,
``x = origin + spacing * (i, j, k)`` at voxel (i, j, k).
"""

import numpy as np
from numba import njit

# Explicit flags instead of fastmath=True: sums must not be reassociated, so a
# kernel gives its naive numpy twin's answer to round-off.
_JIT = dict(cache=True, nogil=True, error_model="numpy")


# --------------------------------------------------------------------------
# union of spheres: signed distance, masks, moments
# --------------------------------------------------------------------------

@njit(**_JIT)
def union_sdf_point(x, y, z, centers, radii):
    """min_i (|x - c_i| - r_i): the exact distance to the union outside it, < 0 inside."""
    best = np.inf
    for i in range(centers.shape[0]):
        dx = x - centers[i, 0]
        dy = y - centers[i, 1]
        dz = z - centers[i, 2]
        d = np.sqrt(dx * dx + dy * dy + dz * dz) - radii[i]
        if d < best:
            best = d
    return best


@njit(**_JIT)
def union_mask_grid(centers, radii, origin, spacing, shape, out):
    """out[i, j, k] = True where the voxel centre lies strictly inside a sphere."""
    for i in range(shape[0]):
        x = origin[0] + spacing * i
        for j in range(shape[1]):
            y = origin[1] + spacing * j
            for k in range(shape[2]):
                z = origin[2] + spacing * k
                inside = False
                for s in range(centers.shape[0]):
                    dx = x - centers[s, 0]
                    dy = y - centers[s, 1]
                    dz = z - centers[s, 2]
                    if dx * dx + dy * dy + dz * dz < radii[s] * radii[s]:
                        inside = True
                        break
                out[i, j, k] = inside


@njit(**_JIT)
def union_fraction_grid(centers, radii, origin, spacing, shape, out):
    """out[i, j, k] = clip(1/2 - phi / h, 0, 1): the union's partial-volume fraction per voxel."""
    for i in range(shape[0]):
        x = origin[0] + spacing * i
        for j in range(shape[1]):
            y = origin[1] + spacing * j
            for k in range(shape[2]):
                z = origin[2] + spacing * k
                w = 0.5 - union_sdf_point(x, y, z, centers, radii) / spacing
                out[i, j, k] = min(max(w, 0.0), 1.0)


@njit(**_JIT)
def union_moments_grid(centers, radii, origin, spacing, shape):
    """Volume (m^3), first moments (3,) m^4 and second moments (3, 3) m^5 of a union of spheres.

    Each voxel counts with the partial-volume weight w = clip(1/2 - phi / h, 0, 1)
    of the union's distance phi at its centre: the ramp is odd about phi = 0, so
    a straight boundary loses nothing to first order, and the error is O(h^2)
    instead of the O(h) of a 0/1 voxel count.
    """
    volume = 0.0
    first = np.zeros(3)
    second = np.zeros((3, 3))
    cell = spacing * spacing * spacing
    for i in range(shape[0]):
        x = origin[0] + spacing * i
        for j in range(shape[1]):
            y = origin[1] + spacing * j
            for k in range(shape[2]):
                z = origin[2] + spacing * k
                phi = union_sdf_point(x, y, z, centers, radii)
                w = 0.5 - phi / spacing
                if w <= 0.0:
                    continue
                if w > 1.0:
                    w = 1.0
                w *= cell
                volume += w
                first[0] += w * x
                first[1] += w * y
                first[2] += w * z
                second[0, 0] += w * x * x
                second[0, 1] += w * x * y
                second[0, 2] += w * x * z
                second[1, 1] += w * y * y
                second[1, 2] += w * y * z
                second[2, 2] += w * z * z
    second[1, 0] = second[0, 1]
    second[2, 0] = second[0, 2]
    second[2, 1] = second[1, 2]
    return volume, first, second


@njit(**_JIT)
def _covered_by_other(qx, qy, qz, centers, radii, skip_a, skip_b):
    """True when the point is strictly inside a sphere other than skip_a and skip_b."""
    for j in range(centers.shape[0]):
        if j == skip_a or j == skip_b:
            continue
        ex = qx - centers[j, 0]
        ey = qy - centers[j, 1]
        ez = qz - centers[j, 2]
        if ex * ex + ey * ey + ez * ez < radii[j] * radii[j]:
            return True
    return False


@njit(**_JIT)
def union_surface_distance(points, centers, radii, rim_centers, rim_axes, rim_radii, rim_pairs, rim_points):
    """Unsigned distance (P,) from points (P, 3) to the boundary of a union of spheres.

    Outside the union the distance is min_i (|p - c_i| - r_i), exact. Inside,
    the nearest boundary point is either the radial projection of p onto some
    sphere (when no other sphere covers it), or the nearest point of a rim
    where two spheres cross (rim_centers (R, 3), unit rim_axes (R, 3),
    rim_radii (R,), the two spheres rim_pairs (R, 2)) when no third sphere
    covers it, or a point of a rim arc ending where three spheres meet;
    rim_points (S, 3), samples of the uncovered parts of the rims, stand in
    for that last case, which is therefore exact only to the rim sampling.
    """
    n = points.shape[0]
    k = centers.shape[0]
    out = np.empty(n)
    for p in range(n):
        x = points[p, 0]
        y = points[p, 1]
        z = points[p, 2]
        phi = union_sdf_point(x, y, z, centers, radii)
        if phi >= 0.0:
            out[p] = phi
            continue
        best = np.inf
        for i in range(k):
            dx = x - centers[i, 0]
            dy = y - centers[i, 1]
            dz = z - centers[i, 2]
            length = np.sqrt(dx * dx + dy * dy + dz * dz)
            gap = abs(length - radii[i])
            if gap >= best or length == 0.0:
                continue
            qx = centers[i, 0] + radii[i] * dx / length
            qy = centers[i, 1] + radii[i] * dy / length
            qz = centers[i, 2] + radii[i] * dz / length
            if not _covered_by_other(qx, qy, qz, centers, radii, i, i):
                best = gap
        for r in range(rim_centers.shape[0]):
            vx = x - rim_centers[r, 0]
            vy = y - rim_centers[r, 1]
            vz = z - rim_centers[r, 2]
            along = vx * rim_axes[r, 0] + vy * rim_axes[r, 1] + vz * rim_axes[r, 2]
            wx = vx - along * rim_axes[r, 0]
            wy = vy - along * rim_axes[r, 1]
            wz = vz - along * rim_axes[r, 2]
            w = np.sqrt(wx * wx + wy * wy + wz * wz)
            if w == 0.0:
                continue  # p on the rim's axis: every rim point is as near; the samples cover it
            d = np.sqrt(along * along + (w - rim_radii[r]) ** 2)
            if d >= best:
                continue
            qx = rim_centers[r, 0] + rim_radii[r] * wx / w
            qy = rim_centers[r, 1] + rim_radii[r] * wy / w
            qz = rim_centers[r, 2] + rim_radii[r] * wz / w
            if not _covered_by_other(qx, qy, qz, centers, radii, rim_pairs[r, 0], rim_pairs[r, 1]):
                best = d
        for r in range(rim_points.shape[0]):
            dx = x - rim_points[r, 0]
            dy = y - rim_points[r, 1]
            dz = z - rim_points[r, 2]
            d = dx * dx + dy * dy + dz * dz
            if d < best * best:
                best = np.sqrt(d)
        out[p] = best
    return out


# --------------------------------------------------------------------------
# "edt": candidate balls on a voxel grid and their coverage
# --------------------------------------------------------------------------

@njit(**_JIT)
def maximal_ball_candidates(distance, spacing, min_distance, slope):
    """Voxels near the ridge of the distance map: a discrete medial set.

    distance (nx, ny, nz): Euclidean distance transform in metres (0 outside).
    Off the medial axis the distance grows at unit rate away from the nearest
    surface point, so some 26-neighbour u has d_u - d_v close to |u - v| (the
    ball at v nearly fits inside the ball at u); on the axis every direction
    climbs slowly. A voxel is kept when no neighbour climbs at ``slope`` (< 1,
    to allow for the grid directions and the EDT's voxel-centre noise) or more.
    Returns a (M, 3) int64 array of voxel indices with distance >= min_distance.
    """
    nx, ny, nz = distance.shape
    keep = np.zeros(distance.shape, dtype=np.bool_)
    count = 0
    for i in range(1, nx - 1):
        for j in range(1, ny - 1):
            for k in range(1, nz - 1):
                d = distance[i, j, k]
                if d < min_distance:
                    continue
                maximal = True
                for a in range(-1, 2):
                    for b in range(-1, 2):
                        for c in range(-1, 2):
                            if a == 0 and b == 0 and c == 0:
                                continue
                            step = spacing * np.sqrt(a * a + b * b + c * c)
                            if distance[i + a, j + b, k + c] >= d + slope * step:
                                maximal = False
                                break
                        if not maximal:
                            break
                    if not maximal:
                        break
                if maximal:
                    keep[i, j, k] = True
                    count += 1
    out = np.empty((count, 3), dtype=np.int64)
    n = 0
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if keep[i, j, k]:
                    out[n, 0] = i
                    out[n, 1] = j
                    out[n, 2] = k
                    n += 1
    return out


@njit(**_JIT)
def _ball_box(shape, center, radius, origin, spacing):
    """Index bounds (lo (3,), hi (3,), inclusive) of the voxels within radius + h/2 of center."""
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    reach = radius + 0.5 * spacing
    for a in range(3):
        lo[a] = max(0, int(np.floor((center[a] - reach - origin[a]) / spacing)))
        hi[a] = min(shape[a] - 1, int(np.ceil((center[a] + reach - origin[a]) / spacing)))
    return lo, hi


@njit(**_JIT)
def ball_gain(target, covered, center, radius, origin, spacing):
    """Volume (in voxels) a ball adds to a partial-volume coverage of a target.

    target, covered (nx, ny, nz) in [0, 1]: the body's and the clump's
    partial-volume fractions per voxel. The ball's own fraction at a voxel is
    w = clip(1/2 - (|x - c| - r) / h, 0, 1); it adds
    min(target, max(covered, w)) - min(target, covered). Fractions rather than
    0/1 voxels let gaps thinner than a voxel still count, so more spheres keep
    helping after every voxel centre is covered. The gain only shrinks as
    ``covered`` grows, which is what lazy greedy needs.
    """
    lo, hi = _ball_box(np.array(target.shape), center, radius, origin, spacing)
    gain = 0.0
    for i in range(lo[0], hi[0] + 1):
        dx = origin[0] + spacing * i - center[0]
        for j in range(lo[1], hi[1] + 1):
            dy = origin[1] + spacing * j - center[1]
            for k in range(lo[2], hi[2] + 1):
                t = target[i, j, k]
                u = covered[i, j, k]
                if t <= u:
                    continue
                dz = origin[2] + spacing * k - center[2]
                w = 0.5 - (np.sqrt(dx * dx + dy * dy + dz * dz) - radius) / spacing
                if w <= u:
                    continue
                gain += min(t, w) - u
    return gain


@njit(**_JIT)
def close_ball(covered, center, radius, origin, spacing):
    """covered = max(covered, the ball's partial-volume fraction), in place."""
    lo, hi = _ball_box(np.array(covered.shape), center, radius, origin, spacing)
    for i in range(lo[0], hi[0] + 1):
        dx = origin[0] + spacing * i - center[0]
        for j in range(lo[1], hi[1] + 1):
            dy = origin[1] + spacing * j - center[1]
            for k in range(lo[2], hi[2] + 1):
                dz = origin[2] + spacing * k - center[2]
                w = 0.5 - (np.sqrt(dx * dx + dy * dy + dz * dz) - radius) / spacing
                if w > 1.0:
                    w = 1.0
                if w > covered[i, j, k]:
                    covered[i, j, k] = w


# --------------------------------------------------------------------------
# "surface": tangent spheres grown inward from surface points
# --------------------------------------------------------------------------

@njit(**_JIT)
def tangent_radii(seeds, normals, points, r_max):
    """Largest r such that the sphere centred at x - r n has no point of ``points`` strictly inside.

    seeds (C, 3), normals (C, 3) outward unit normals at the seeds, points (P, 3).
    A point y is inside the sphere through x with centre x - r n exactly when
    |y - x|^2 + 2 r n.(y - x) < 0, i.e. (for n.(y - x) < 0) when
    r > |y - x|^2 / (-2 n.(y - x)); the tangent radius is the smallest such
    bound (capped at r_max). Returns (C,) radii in metres.
    """
    c = seeds.shape[0]
    out = np.empty(c)
    for s in range(c):
        best = r_max
        for p in range(points.shape[0]):
            dx = points[p, 0] - seeds[s, 0]
            dy = points[p, 1] - seeds[s, 1]
            dz = points[p, 2] - seeds[s, 2]
            along = dx * normals[s, 0] + dy * normals[s, 1] + dz * normals[s, 2]
            if along >= 0.0:
                continue
            bound = (dx * dx + dy * dy + dz * dz) / (-2.0 * along)
            if bound < best:
                best = bound
        out[s] = best
    return out


@njit(**_JIT)
def coverage_matrix(centers, radii, points, slack):
    """cover[s, p] = True where point p lies within radii[s] + slack of centers[s]."""
    c = centers.shape[0]
    n = points.shape[0]
    cover = np.zeros((c, n), dtype=np.bool_)
    for s in range(c):
        reach = radii[s] + slack
        reach2 = reach * reach
        for p in range(n):
            dx = points[p, 0] - centers[s, 0]
            dy = points[p, 1] - centers[s, 1]
            dz = points[p, 2] - centers[s, 2]
            if dx * dx + dy * dy + dz * dz <= reach2:
                cover[s, p] = True
    return cover


@njit(**_JIT)
def greedy_cover(cover, weights, count, used, open_points, chosen, picked):
    """Extend a greedy cover: add rows of cover, each adding the most open weight.

    cover (C, P) bool, weights (P,); used (C,) bool and open_points (P,) bool
    are updated in place; chosen (count,) int64 holds the picks, the first
    ``picked`` already made. Stops at ``count`` picks or when no row adds any
    weight; ties go to the lowest index. Returns the number of picks made so far.
    """
    c, n = cover.shape
    while picked < count:
        best = 0.0
        best_index = -1
        for s in range(c):
            if used[s]:
                continue
            gain = 0.0
            for p in range(n):
                if cover[s, p] and open_points[p]:
                    gain += weights[p]
            if gain > best:
                best = gain
                best_index = s
        if best_index < 0:
            break
        chosen[picked] = best_index
        picked += 1
        used[best_index] = True
        for p in range(n):
            if cover[best_index, p]:
                open_points[p] = False
    return picked
