"""Numba kernels of the shape pipeline.

This module imports only numpy and numba (the project rule for every
``@njit`` function): the validating wrappers live in ``harmonics`` and
``levelset``. Each kernel has a slow, obviously correct twin in the tests.
"""

import numpy as np
from numba import njit

# Explicit flags instead of fastmath=True: the kernels must give the same
# answer as their naive twins to round-off, so no reassociation.
_JIT = dict(cache=True, nogil=True, error_model="numpy")


@njit(**_JIT)
def legendre_recurrence_coefficients(degree):
    """Coefficients of the fully normalised associated-Legendre recurrence.

    Returns ``a, b`` of shape (degree+1, degree+1) such that for n >= m+2
    ``P[n, m] = a[n, m] * (x * P[n-1, m] - b[n, m] * P[n-2, m])``.
    """
    a = np.zeros((degree + 1, degree + 1))
    b = np.zeros((degree + 1, degree + 1))
    for m in range(degree + 1):
        for n in range(m + 2, degree + 1):
            a[n, m] = np.sqrt((4.0 * n * n - 1.0) / (n * n - m * m))
            b[n, m] = np.sqrt(((n - 1.0) ** 2 - m * m) / (4.0 * (n - 1.0) ** 2 - 1.0))
    return a, b


@njit(**_JIT)
def _normalised_legendre(x, s, degree, a, b, p):
    """Fill ``p[n, m]`` (m >= 0) with sqrt((2n+1)(n-m)!/(4pi(n+m)!)) P_n^m(x).

    P_n^m carries the Condon-Shortley phase (-1)^m of Eq. (3); x = cos(theta),
    s = sin(theta) >= 0.
    """
    p[0, 0] = 0.28209479177387814  # 1/sqrt(4 pi)
    for m in range(1, degree + 1):
        p[m, m] = -np.sqrt((2.0 * m + 1.0) / (2.0 * m)) * s * p[m - 1, m - 1]
    for m in range(degree):
        p[m + 1, m] = np.sqrt(2.0 * m + 3.0) * x * p[m, m]
    for m in range(degree + 1):
        for n in range(m + 2, degree + 1):
            p[n, m] = a[n, m] * (x * p[n - 1, m] - b[n, m] * p[n - 2, m])


@njit(**_JIT)
def _legendre_at(theta, degree, a, b, p):
    """``_normalised_legendre`` at any polar angle (odd m flip sign where sin theta < 0)."""
    s = np.sin(theta)
    _normalised_legendre(np.cos(theta), abs(s), degree, a, b, p)
    if s < 0.0:
        for n in range(degree + 1):
            for m in range(1, n + 1, 2):
                p[n, m] = -p[n, m]


@njit(**_JIT)
def _derivative_factors(degree):
    """sqrt factors of dP[n, m]/dtheta = (up[n, m] P[n, m+1] - down[n, m] P[n, m-1]) / 2."""
    up = np.zeros((degree + 1, degree + 1))
    down = np.zeros((degree + 1, degree + 1))
    for n in range(degree + 1):
        for m in range(n + 1):
            up[n, m] = np.sqrt((n - m) * (n + m + 1.0))
            down[n, m] = np.sqrt((n + m) * (n - m + 1.0))
    return up, down


@njit(**_JIT)
def _column_sums(coef_re, coef_im, p, up, down, want_derivative, s_re, s_im, ds_re, ds_im):
    """S_m = sum_n A_nm P[n, m] and dS_m/dtheta for one polar angle (m >= 0)."""
    degree = coef_re.shape[0] - 1
    for m in range(degree + 1):
        a_re = 0.0
        a_im = 0.0
        d_re = 0.0
        d_im = 0.0
        for n in range(m, degree + 1):
            re = coef_re[n, m]
            im = coef_im[n, m]
            a_re += re * p[n, m]
            a_im += im * p[n, m]
            if want_derivative:
                below = p[n, m - 1] if m > 0 else (-p[n, 1] if n >= 1 else 0.0)
                dp = 0.5 * (up[n, m] * p[n, m + 1] - down[n, m] * below)
                d_re += re * dp
                d_im += im * dp
        s_re[m] = a_re
        s_im[m] = a_im
        ds_re[m] = d_re
        ds_im[m] = d_im


@njit(**_JIT)
def _azimuthal_sum(s_re, s_im, ds_re, ds_im, phi, want_derivative):
    """r, dr/dtheta, dr/dphi = sum_m w_m Re((S_m, dS_m, i m S_m) e^{i m phi})."""
    c1 = np.cos(phi)
    s1 = np.sin(phi)
    cm = 1.0
    sm = 0.0
    r = s_re[0]
    dt = ds_re[0]
    dp = 0.0
    for m in range(1, s_re.shape[0]):
        # e^{i m phi} by rotation: cheaper than 2 trig calls per order, and
        # accurate to ~m ulp for the degrees used here
        cm, sm = cm * c1 - sm * s1, sm * c1 + cm * s1
        r += 2.0 * (s_re[m] * cm - s_im[m] * sm)
        if want_derivative:
            dt += 2.0 * (ds_re[m] * cm - ds_im[m] * sm)
            dp -= 2.0 * m * (s_re[m] * sm + s_im[m] * cm)
    return r, dt, dp


@njit(**_JIT)
def evaluate_radius(coef_re, coef_im, theta, phi, want_derivative, r, dr_dtheta, dr_dphi):
    """r(theta, phi) of Eq. (1) and its two angular derivatives at scattered points.

    coef_re, coef_im : (N+1, N+1) real and imaginary parts of A_nm for m >= 0
        (index [n, m]); the m < 0 terms follow from A_{n,-m} = (-1)^m conj(A_nm).
    theta, phi : (P,) polar and azimuthal angles, radians.
    r, dr_dtheta, dr_dphi : (P,) outputs, in the coefficients' length unit
        (the derivatives are left untouched unless want_derivative).
    """
    degree = coef_re.shape[0] - 1
    a, b = legendre_recurrence_coefficients(degree)
    up, down = _derivative_factors(degree)
    # serial on purpose: numba 0.68's parfor lowering of this loop nest
    # corrupted the heap for degree >= 20; one core meets the speed target
    p = np.zeros((degree + 2, degree + 2))
    sums = np.zeros((4, degree + 1))
    for i in range(theta.shape[0]):
        _radius_at(coef_re, coef_im, theta[i], phi[i], want_derivative, a, b, up, down,
                   p, sums[0], sums[1], sums[2], sums[3], r, dr_dtheta, dr_dphi, i)


@njit(**_JIT)
def _radius_at(coef_re, coef_im, theta, phi, want_derivative, a, b, up, down,
               p, s_re, s_im, ds_re, ds_im, r, dr_dtheta, dr_dphi, i):
    """One point of ``evaluate_radius``: writes r[i] (and the derivatives)."""
    degree = coef_re.shape[0] - 1
    _legendre_at(theta, degree, a, b, p)
    _column_sums(coef_re, coef_im, p, up, down, want_derivative, s_re, s_im, ds_re, ds_im)
    value, d_theta, d_phi = _azimuthal_sum(s_re, s_im, ds_re, ds_im, phi, want_derivative)
    r[i] = value
    if want_derivative:
        dr_dtheta[i] = d_theta
        dr_dphi[i] = d_phi


@njit(**_JIT)
def evaluate_radius_grid(coef_re, coef_im, theta, phi, want_derivative, r, dr_dtheta, dr_dphi):
    """Like ``evaluate_radius`` on the product grid theta (T,) x phi (F,).

    Separable: the Legendre sums are done once per polar angle, so the cost is
    O(T N^2 + T F N) instead of O(T F N^2). Outputs are (T, F).
    """
    degree = coef_re.shape[0] - 1
    a, b = legendre_recurrence_coefficients(degree)
    up, down = _derivative_factors(degree)
    p = np.zeros((degree + 2, degree + 2))
    s_re = np.empty(degree + 1)
    s_im = np.empty(degree + 1)
    ds_re = np.empty(degree + 1)
    ds_im = np.empty(degree + 1)
    for j in range(theta.shape[0]):
        _legendre_at(theta[j], degree, a, b, p)
        _column_sums(coef_re, coef_im, p, up, down, want_derivative, s_re, s_im, ds_re, ds_im)
        for k in range(phi.shape[0]):
            value, d_theta, d_phi = _azimuthal_sum(s_re, s_im, ds_re, ds_im, phi[k], want_derivative)
            r[j, k] = value
            if want_derivative:
                dr_dtheta[j, k] = d_theta
                dr_dphi[j, k] = d_phi


@njit(**_JIT)
def ray_parity_inside(vertices, faces, xs, ys, zs, inside):
    """Inside test of a closed triangle mesh by the odd-even rule (paper ref. [61]).

    For every grid column (xs[i], ys[j]) a ray is cast along +z; a grid point
    is inside when an odd number of triangles cross the column below it.
    vertices (V, 3), faces (F, 3) int, xs (nx,), ys (ny,), zs (nz,) ascending;
    inside (nx, ny, nz) bool output. The caller shifts xs, ys by a tiny
    irrational offset so that no column passes exactly through an edge.
    """
    nx = xs.shape[0]
    ny = ys.shape[0]
    nz = zs.shape[0]
    x0 = xs[0]
    y0 = ys[0]
    hx = (xs[nx - 1] - xs[0]) / max(nx - 1, 1)
    hy = (ys[ny - 1] - ys[0]) / max(ny - 1, 1)
    counts = np.zeros(nx * ny, dtype=np.int64)
    # two passes: count crossings per column, then store their heights
    for sweep in range(2):
        if sweep == 1:
            starts = np.zeros(nx * ny + 1, dtype=np.int64)
            for c in range(nx * ny):
                starts[c + 1] = starts[c] + counts[c]
            heights = np.empty(starts[nx * ny])
            fill = starts[:-1].copy()
        for f in range(faces.shape[0]):
            ax, ay, az = vertices[faces[f, 0], 0], vertices[faces[f, 0], 1], vertices[faces[f, 0], 2]
            bx, by, bz = vertices[faces[f, 1], 0], vertices[faces[f, 1], 1], vertices[faces[f, 1], 2]
            cx, cy, cz = vertices[faces[f, 2], 0], vertices[faces[f, 2], 1], vertices[faces[f, 2], 2]
            det = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
            if det == 0.0:
                continue  # triangle seen edge-on from the ray direction
            i_lo = max(int(np.ceil((min(ax, bx, cx) - x0) / hx)), 0)
            i_hi = min(int(np.floor((max(ax, bx, cx) - x0) / hx)), nx - 1)
            j_lo = max(int(np.ceil((min(ay, by, cy) - y0) / hy)), 0)
            j_hi = min(int(np.floor((max(ay, by, cy) - y0) / hy)), ny - 1)
            for i in range(i_lo, i_hi + 1):
                px = xs[i]
                for j in range(j_lo, j_hi + 1):
                    py = ys[j]
                    u = ((px - ax) * (cy - ay) - (cx - ax) * (py - ay)) / det
                    v = ((bx - ax) * (py - ay) - (px - ax) * (by - ay)) / det
                    if u < 0.0 or v < 0.0 or u + v > 1.0:
                        continue
                    c = i * ny + j
                    if sweep == 0:
                        counts[c] += 1
                    else:
                        heights[fill[c]] = az + u * (bz - az) + v * (cz - az)
                        fill[c] += 1
    for i in range(nx):
        for j in range(ny):
            c = i * ny + j
            column = np.sort(heights[starts[c]:starts[c + 1]])
            below = 0
            for k in range(nz):
                while below < column.shape[0] and column[below] < zs[k]:
                    below += 1
                inside[i, j, k] = (below % 2) == 1


@njit(**_JIT)
def legendre_table(x, degree):
    """Normalised associated Legendre functions at many points.

    x : (P,) values of cos(theta) in [-1, 1].
    Returns (P, degree+1, degree+1) with [i, n, m] as in ``_normalised_legendre``.
    """
    a, b = legendre_recurrence_coefficients(degree)
    out = np.zeros((x.shape[0], degree + 1, degree + 1))
    for i in range(x.shape[0]):
        s = np.sqrt(max(0.0, 1.0 - x[i] * x[i]))
        _normalised_legendre(x[i], s, degree, a, b, out[i])
    return out


@njit(**_JIT)
def farthest_point_sampling(points, count, start):
    """Indices of ``count`` points chosen greedily, each farthest from those before.

    points (P, 3); start: index of the first pick. Deterministic (ties go to the
    lowest index). O(P * count).
    """
    n = points.shape[0]
    chosen = np.empty(count, dtype=np.int64)
    nearest = np.full(n, np.inf)
    current = start
    for k in range(count):
        chosen[k] = current
        best = -1.0
        best_index = 0
        cx, cy, cz = points[current, 0], points[current, 1], points[current, 2]
        for i in range(n):
            dx = points[i, 0] - cx
            dy = points[i, 1] - cy
            dz = points[i, 2] - cz
            d = dx * dx + dy * dy + dz * dz
            if d < nearest[i]:
                nearest[i] = d
            if nearest[i] > best:
                best = nearest[i]
                best_index = i
        current = best_index
    return chosen
