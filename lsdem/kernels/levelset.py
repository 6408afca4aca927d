"""Trilinear level-set sampling, Eqs. (5)-(9), on a template grid stored flat."""

import numpy as np

from ._jit import inline_kernel, kernel


@kernel
def _cell(values, offset, nx, ny, nz, ox, oy, oz, spacing, x, y, z):
    """The cell of body-frame point (x, y, z): (inside_grid, fx, fy, fz, c000 ... c111), the
    fractional position in the cell (Eq. 5) and its 8 corner values, x-major bits."""
    fx = (x - ox) / spacing  # Eq. (5)
    fy = (y - oy) / spacing
    fz = (z - oz) / spacing
    if fx < 0.0 or fy < 0.0 or fz < 0.0 or fx > nx - 1 or fy > ny - 1 or fz > nz - 1:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    i = min(int(fx), nx - 2)
    j = min(int(fy), ny - 2)
    k = min(int(fz), nz - 2)
    base = offset + (i * ny + j) * nz + k
    return (True, fx - i, fy - j, fz - k, values[base], values[base + 1], values[base + nz], values[base + nz + 1],
            values[base + ny * nz], values[base + ny * nz + 1], values[base + ny * nz + nz],
            values[base + ny * nz + nz + 1])


@kernel
def sample_phi(values, offset, nx, ny, nz, ox, oy, oz, spacing, x, y, z):
    """phi alone at body-frame point (x, y, z): (inside_grid, phi), the same value as ``sample``.

    Most nodes tested in a pair are outside the partner; the gradient is then
    not needed, and skipping it halves the cost of those samples.
    """
    ok, fx, fy, fz, c000, c001, c010, c011, c100, c101, c110, c111 = _cell(
        values, offset, nx, ny, nz, ox, oy, oz, spacing, x, y, z)
    if not ok:
        return False, 0.0
    c00 = c000 + (c001 - c000) * fz
    c01 = c010 + (c011 - c010) * fz
    c10 = c100 + (c101 - c100) * fz
    c11 = c110 + (c111 - c110) * fz
    c0 = c00 + (c01 - c00) * fy
    c1 = c10 + (c11 - c10) * fy
    return True, c0 + (c1 - c0) * fx


@kernel
def sample(values, offset, nx, ny, nz, ox, oy, oz, spacing, x, y, z):
    """phi and grad(phi) at body-frame point (x, y, z) of one template grid.

    values[offset + (i * ny + j) * nz + k] is phi at origin + spacing (i, j, k).
    Returns (inside_grid, phi, (gx, gy, gz)); outside the grid inside_grid is False.
    """
    ok, fx, fy, fz, c000, c001, c010, c011, c100, c101, c110, c111 = _cell(
        values, offset, nx, ny, nz, ox, oy, oz, spacing, x, y, z)
    if not ok:
        return False, 0.0, (0.0, 0.0, 0.0)
    # Eq. (6) factored: interpolate along z, then y, then x
    c00 = c000 + (c001 - c000) * fz
    c01 = c010 + (c011 - c010) * fz
    c10 = c100 + (c101 - c100) * fz
    c11 = c110 + (c111 - c110) * fz
    c0 = c00 + (c01 - c00) * fy
    c1 = c10 + (c11 - c10) * fy
    phi = c0 + (c1 - c0) * fx
    # Eqs. (7)-(9), divided by the spacing to give a physical gradient
    gx = (c1 - c0) / spacing
    gy = ((1.0 - fx) * (c01 - c00) + fx * (c11 - c10)) / spacing
    d00 = c001 - c000
    d01 = c011 - c010
    d10 = c101 - c100
    d11 = c111 - c110
    gz = ((1.0 - fx) * ((1.0 - fy) * d00 + fy * d01) + fx * ((1.0 - fy) * d10 + fy * d11)) / spacing
    return True, phi, (gx, gy, gz)


@kernel
def _corner_laplacian(values, offset, nx, ny, nz, i, j, k):
    """7-point Laplacian (times spacing^2) at grid point (i, j, k), moved inside by one point at the border."""
    i = min(max(i, 1), nx - 2)
    j = min(max(j, 1), ny - 2)
    k = min(max(k, 1), nz - 2)
    base = offset + (i * ny + j) * nz + k
    return (values[base + ny * nz] + values[base - ny * nz] + values[base + nz] + values[base - nz]
            + values[base + 1] + values[base - 1] - 6.0 * values[base])


@kernel
def interpolation_bias(values, offset, nx, ny, nz, ox, oy, oz, spacing, x, y, z):
    """Mean error of the trilinear phi near body-frame point (x, y, z), m: h^2 / 12 lap(phi).

    Over the positions in a cell, trilinear interpolation of a smooth phi errs by
    sum_i t_i (1 - t_i) h^2 / 2 d2phi/dx_i^2, whose mean is h^2 / 12 lap(phi): for a
    convex body the interpolated phi lies above the true one (a sphere of 30 cells per
    diameter: 1.5 um at R = 2 mm). The Laplacian is the 7-point one of the 8 corners of
    the cell, blended trilinearly so that the bias is continuous in the point. Outside
    the grid: 0.
    """
    fx = (x - ox) / spacing
    fy = (y - oy) / spacing
    fz = (z - oz) / spacing
    if nx < 3 or ny < 3 or nz < 3 or fx < 0.0 or fy < 0.0 or fz < 0.0 or fx > nx - 1 or fy > ny - 1 or fz > nz - 1:
        return 0.0
    i = min(int(fx), nx - 2)
    j = min(int(fy), ny - 2)
    k = min(int(fz), nz - 2)
    tx, ty, tz = fx - i, fy - j, fz - k
    total = 0.0
    for a in range(2):
        wa = tx if a else 1.0 - tx
        for b in range(2):
            wb = ty if b else 1.0 - ty
            for c in range(2):
                wc = tz if c else 1.0 - tz
                total += wa * wb * wc * _corner_laplacian(values, offset, nx, ny, nz, i + a, j + b, k + c)
    return total / 12.0


@kernel
def _catmull_rom(t):
    """Catmull-Rom weights of the 4 grid points i-1 .. i+2 at fraction t of cell i, and their derivatives."""
    t2 = t * t
    t3 = t2 * t
    return ((-t3 + 2.0 * t2 - t) * 0.5, (3.0 * t3 - 5.0 * t2 + 2.0) * 0.5, (-3.0 * t3 + 4.0 * t2 + t) * 0.5,
            (t3 - t2) * 0.5, (-3.0 * t2 + 4.0 * t - 1.0) * 0.5, (9.0 * t2 - 10.0 * t) * 0.5,
            (-9.0 * t2 + 8.0 * t + 1.0) * 0.5, (3.0 * t2 - 2.0 * t) * 0.5)


@inline_kernel
def _cubic_line(values, row, wz):
    """Four consecutive values from ``row``: their Catmull-Rom value and z-derivative (wz: the
    weights and derivative weights of ``_catmull_rom``)."""
    wz0, wz1, wz2, wz3, dz0, dz1, dz2, dz3 = wz
    v0 = values[row]
    v1 = values[row + 1]
    v2 = values[row + 2]
    v3 = values[row + 3]
    return wz0 * v0 + wz1 * v1 + wz2 * v2 + wz3 * v3, dz0 * v0 + dz1 * v1 + dz2 * v2 + dz3 * v3


@inline_kernel
def _cubic_plane(values, row, nz, wy, wz):
    """Four lines of four values (a plane of constant x): (value, y-derivative, z-derivative);
    wy, wz: ``_catmull_rom``'s weights along y and z."""
    wy0, wy1, wy2, wy3, dy0, dy1, dy2, dy3 = wy
    p0, q0 = _cubic_line(values, row, wz)
    p1, q1 = _cubic_line(values, row + nz, wz)
    p2, q2 = _cubic_line(values, row + 2 * nz, wz)
    p3, q3 = _cubic_line(values, row + 3 * nz, wz)
    return (wy0 * p0 + wy1 * p1 + wy2 * p2 + wy3 * p3, dy0 * p0 + dy1 * p1 + dy2 * p2 + dy3 * p3,
            wy0 * q0 + wy1 * q1 + wy2 * q2 + wy3 * q3)


@kernel
def sample_cubic(values, offset, nx, ny, nz, ox, oy, oz, spacing, x, y, z):
    """phi and grad(phi) by tricubic (Catmull-Rom) interpolation: C1, with the exact value at the
    grid points and third-order accuracy, where trilinear phi is only C0 with a gradient off by
    O(h) curvature. Grid points beyond the border repeat the border. Returns (inside_grid, phi,
    (gx, gy, gz)) like ``sample``."""
    fx = (x - ox) / spacing
    fy = (y - oy) / spacing
    fz = (z - oz) / spacing
    if fx < 0.0 or fy < 0.0 or fz < 0.0 or fx > nx - 1 or fy > ny - 1 or fz > nz - 1:
        return False, 0.0, (0.0, 0.0, 0.0)
    i = min(int(fx), nx - 2)
    j = min(int(fy), ny - 2)
    k = min(int(fz), nz - 2)
    wx = _catmull_rom(fx - i)
    wy = _catmull_rom(fy - j)
    wz = _catmull_rom(fz - k)
    if i >= 1 and j >= 1 and k >= 1 and i + 2 < nx and j + 2 < ny and k + 2 < nz:
        # the 4 x 4 x 4 points all inside the grid (any point near a body's surface): unrolled,
        # with no clamping and no tuple indexing (~4 x faster than the general loop below)
        wx0, wx1, wx2, wx3, dx0, dx1, dx2, dx3 = wx
        plane = ny * nz
        row = offset + ((i - 1) * ny + j - 1) * nz + k - 1
        p0, y0, z0 = _cubic_plane(values, row, nz, wy, wz)
        p1, y1, z1 = _cubic_plane(values, row + plane, nz, wy, wz)
        p2, y2, z2 = _cubic_plane(values, row + 2 * plane, nz, wy, wz)
        p3, y3, z3 = _cubic_plane(values, row + 3 * plane, nz, wy, wz)
        return (True, wx0 * p0 + wx1 * p1 + wx2 * p2 + wx3 * p3,
                ((dx0 * p0 + dx1 * p1 + dx2 * p2 + dx3 * p3) / spacing,
                 (wx0 * y0 + wx1 * y1 + wx2 * y2 + wx3 * y3) / spacing,
                 (wx0 * z0 + wx1 * z1 + wx2 * z2 + wx3 * z3) / spacing))
    phi = gx = gy = gz = 0.0
    for a in range(4):
        ia = min(max(i - 1 + a, 0), nx - 1)
        for b in range(4):
            jb = min(max(j - 1 + b, 0), ny - 1)
            row = offset + (ia * ny + jb) * nz
            pz = dz = 0.0
            for c in range(4):
                v = values[row + min(max(k - 1 + c, 0), nz - 1)]
                pz += wz[c] * v
                dz += wz[4 + c] * v
            phi += wx[a] * wy[b] * pz
            gx += wx[4 + a] * wy[b] * pz
            gy += wx[a] * wy[4 + b] * pz
            gz += wx[a] * wy[b] * dz
    return True, phi, (gx / spacing, gy / spacing, gz / spacing)
