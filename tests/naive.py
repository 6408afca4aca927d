"""Slow, obviously correct reference implementations for the tests.

Nothing here imports the code under test. Each function follows a formula of
the paper (Wang, Liang & Ji, Eqs. 1-4) or a textbook closed form as literally
as possible; speed is no concern.
"""

import math

import numpy as np
from numpy.polynomial import legendre as npleg


# --------------------------------------------------------------------------
# Spherical harmonics, Eqs. (2)-(4)
# --------------------------------------------------------------------------

def associated_legendre(n, m, theta):
    """P_n^m(cos theta) by Eq. (3) (m >= 0) and Eq. (4) (m < 0).

    Eq. (3), P_n^m(x) = (-1)^m / (2^n n!) (1-x^2)^(m/2) d^(n+m)/dx^(n+m) (x^2-1)^n,
    is Rodrigues' formula for P_n differentiated m more times:
    P_n^m(x) = (-1)^m (1-x^2)^(m/2) d^m P_n / dx^m. The m-th derivative of the
    Legendre polynomial P_n is taken in the Legendre basis (numpy.polynomial)
    and (1-x^2)^(1/2) is sin(theta) for theta in [0, pi].
    """
    if abs(m) > n:
        return np.zeros_like(np.asarray(theta, dtype=float))
    if m < 0:
        k = -m
        # Eq. (4): P_n^m = (-1)^(-m) (n+m)!/(n-m)! P_n^(-m)
        return (-1.0) ** k * math.factorial(n - k) / math.factorial(n + k) * associated_legendre(n, k, theta)
    theta = np.asarray(theta, dtype=float)
    x = np.cos(theta)
    s = np.sin(theta)
    basis = np.zeros(n + 1)
    basis[n] = 1.0                      # P_n in the Legendre basis
    derivative = npleg.legder(basis, m) if m > 0 else basis
    return (-1.0) ** m * s**m * npleg.legval(x, derivative)


def sph_harm(n, m, theta, phi):
    """Y_n^m(theta, phi) of Eq. (2), for any integer m with |m| <= n."""
    norm = math.sqrt((2 * n + 1) * math.factorial(n - m) / (4.0 * math.pi * math.factorial(n + m)))
    return norm * associated_legendre(n, m, theta) * np.exp(1j * m * np.asarray(phi, dtype=float))


def full_coefficient(coeffs, n, m):
    """A_nm for any m from the m >= 0 storage, by A_n,-m = (-1)^m conj(A_nm)."""
    if m >= 0:
        return complex(coeffs[n, m])
    return (-1) ** (-m) * complex(np.conj(coeffs[n, -m]))


def radius(coeffs, theta, phi):
    """Eq. (1), summed over every (n, m) with m from -n to n.

    Returns the complex sum; for coefficients obeying the reality condition
    its imaginary part is round-off (the tests check that).
    """
    theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
    total = np.zeros(theta.shape, dtype=complex)
    degree = coeffs.shape[0] - 1
    for n in range(degree + 1):
        for m in range(-n, n + 1):
            a = full_coefficient(coeffs, n, m)
            if a != 0:
                total += a * sph_harm(n, m, theta, phi)
    return total


def radius_derivatives(coeffs, theta, phi, h=1e-4):
    """dr/dtheta and dr/dphi of ``radius`` by 5-point central differences.

    Truncation error h^4/30 |r^(5)|, round-off ~ eps |r| / h: about 1e-12
    relative for the degrees used in the tests.
    """
    def d(f):
        return (-f(2 * h) + 8 * f(h) - 8 * f(-h) + f(-2 * h)) / (12 * h)

    dt = d(lambda e: radius(coeffs, theta + e, phi).real)
    dp = d(lambda e: radius(coeffs, theta, phi + e).real)
    return dt, dp


# --------------------------------------------------------------------------
# Quadrature over the unit sphere with a plain tensor rule
# --------------------------------------------------------------------------

def simpson_weights(count, a, b):
    """Composite Simpson weights for ``count`` (odd) equally spaced nodes on [a, b]."""
    if count % 2 == 0 or count < 3:
        raise ValueError("Simpson's rule needs an odd number of nodes >= 3")
    h = (b - a) / (count - 1)
    w = np.ones(count)
    w[1:-1:2] = 4.0
    w[2:-1:2] = 2.0
    return np.linspace(a, b, count), w * h / 3.0


def sphere_grid(n_theta=801, n_phi=96):
    """Simpson in theta (with the sin theta Jacobian) x trapezoid in phi.

    Returns theta, phi (2-D, 'ij') and the solid-angle weights, so that
    sum(w * f) approximates the integral of f over the unit sphere. The
    trapezoid rule in phi is exact for trigonometric polynomials of degree
    < n_phi; Simpson converges as h^4.
    """
    theta, wt = simpson_weights(n_theta, 0.0, math.pi)
    phi = 2.0 * math.pi * np.arange(n_phi) / n_phi
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    w = (wt * np.sin(theta))[:, None] * np.full(n_phi, 2.0 * math.pi / n_phi)[None, :]
    return tt, pp, w


def unit_vectors(theta, phi):
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def star_body_moments(r, theta, phi, w):
    """Volume, first moments (3,) and second moments (3, 3) of a star body
    from samples r on a sphere grid: V = int r^3/3, M1 = int r^4/4 u,
    M2 = int r^5/5 u u^T (integrals over solid angle)."""
    u = unit_vectors(theta, phi)
    volume = float(np.sum(w * r**3) / 3.0)
    first = np.einsum("ij,ij,ijk->k", w, r**4, u) / 4.0
    second = np.einsum("ij,ij,ijk,ijl->kl", w, r**5, u, u) / 5.0
    return volume, first, second


def inertia_about(point, volume, first, second):
    """Inertia tensor per unit density about ``point`` from origin moments."""
    point = np.asarray(point, dtype=float)
    # second moments about ``point``: int (x-p)(x-p)^T dV
    s = second - np.outer(first, point) - np.outer(point, first) + volume * np.outer(point, point)
    return np.trace(s) * np.eye(3) - s


# --------------------------------------------------------------------------
# Closed forms
# --------------------------------------------------------------------------

def shifted_sphere_radius(centre, big_r):
    """r(theta, phi) of a sphere of radius big_r centred at ``centre`` (|centre| < big_r),
    seen from the origin: the positive root of |r u - c| = R."""
    c = np.asarray(centre, dtype=float)

    def f(theta, phi):
        uc = unit_vectors(theta, phi) @ c
        return uc + np.sqrt(uc**2 - c @ c + big_r**2)

    return f


def prolate_spheroid_area(a, c):
    """Surface area of the spheroid with equatorial semi-axis a < polar semi-axis c:
    2 pi a^2 (1 + c / (a e) arcsin e), e = sqrt(1 - a^2/c^2)."""
    e = math.sqrt(1.0 - a * a / (c * c))
    return 2.0 * math.pi * a * a * (1.0 + c / (a * e) * math.asin(e))


def oblate_spheroid_area(a, c):
    """Surface area of the spheroid with equatorial semi-axis a > polar semi-axis c:
    2 pi a^2 (1 + (1 - e^2)/e artanh e), e = sqrt(1 - c^2/a^2)."""
    e = math.sqrt(1.0 - c * c / (a * a))
    return 2.0 * math.pi * a * a * (1.0 + (1.0 - e * e) / e * math.atanh(e))


def ellipsoid_area_dblquad(a, b, c):
    """Ellipsoid area by adaptive 2-D quadrature of |x_theta x x_phi| for
    x = (a sin t cos p, b sin t sin p, c cos t)."""
    from scipy.integrate import dblquad

    def integrand(t, p):
        st, ct = math.sin(t), math.cos(t)
        sp, cp = math.sin(p), math.cos(p)
        return st * math.sqrt((b * c * st * cp) ** 2 + (a * c * st * sp) ** 2 + (a * b * ct) ** 2)

    # one octant by symmetry, times 8
    value, _ = dblquad(integrand, 0.0, math.pi / 2, 0.0, math.pi / 2, epsabs=0.0, epsrel=1e-12)
    return 8.0 * value


# --------------------------------------------------------------------------
# LS-DEM twins: quaternions, pair search, node-to-grid contacts, Table 1 law
# --------------------------------------------------------------------------

def quaternion_matrix(q):
    """Rotation matrix (3, 3) of the unit quaternion q = (w, x, y, z), body -> world
    (the textbook formula, e.g. Shoemake 1985)."""
    w, x, y, z = (float(c) for c in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def pairs_within(position, reach):
    """Every pair i < j with |x_i - x_j| < reach_i + reach_j, in lexicographic order, (P, 2)."""
    position = np.asarray(position, dtype=float)
    out = []
    for i in range(len(position)):
        for j in range(i + 1, len(position)):
            d = position[i] - position[j]
            limit = reach[i] + reach[j]
            if float(d @ d) < limit * limit:
                out.append((i, j))
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def incidence_lists(pairs, n):
    """For each particle, the list of (pair index, side) it belongs to, in pair order."""
    lists = [[] for _ in range(n)]
    for k, (i, j) in enumerate(np.asarray(pairs)):
        lists[i].append((k, 0))
        lists[j].append((k, 1))
    return lists


def trilinear(values, origin, spacing, point):
    """phi and grad phi at one point by Eqs. (5)-(9) written out over the eight corners.

    values (nx, ny, nz) at origin + spacing (i, j, k). Outside the grid returns
    (None, None). The cell is the one whose lower corner is floor of the local
    coordinate (the last cell for a point on the upper face).
    """
    local = (np.asarray(point, dtype=float) - np.asarray(origin, dtype=float)) / spacing
    shape = values.shape
    if np.any(local < 0) or np.any(local > np.array(shape) - 1):
        return None, None
    cell = [min(int(math.floor(local[a])), shape[a] - 2) for a in range(3)]
    x, y, z = (local[a] - cell[a] for a in range(3))
    phi = 0.0
    grad = np.zeros(3)
    for a in (0, 1):
        for b in (0, 1):
            for c in (0, 1):
                v = values[cell[0] + a, cell[1] + b, cell[2] + c]
                wa = (1 - a) * (1 - x) + a * x
                wb = (1 - b) * (1 - y) + b * y
                wc = (1 - c) * (1 - z) + c * z
                phi += v * wa * wb * wc
                grad[0] += v * (2 * a - 1) * wb * wc
                grad[1] += v * wa * (2 * b - 1) * wc
                grad[2] += v * wa * wb * (2 * c - 1)
    return phi, grad / spacing


def tricubic(values, origin, spacing, point):
    """phi and grad phi at one point by Catmull-Rom interpolation over the 4 x 4 x 4 grid points
    around its cell (indices beyond the border repeat the border). (None, None) outside."""
    local = (np.asarray(point, dtype=float) - np.asarray(origin, dtype=float)) / spacing
    shape = values.shape
    if np.any(local < 0) or np.any(local > np.array(shape) - 1):
        return None, None
    cell = [min(int(math.floor(local[a])), shape[a] - 2) for a in range(3)]

    def weights(t):  # Catmull-Rom: (w, dw/dt) for offsets -1, 0, 1, 2
        return ([0.5 * (-t ** 3 + 2 * t ** 2 - t), 0.5 * (3 * t ** 3 - 5 * t ** 2 + 2), 0.5 * (-3 * t ** 3 + 4 * t ** 2 + t),
                 0.5 * (t ** 3 - t ** 2)],
                [0.5 * (-3 * t ** 2 + 4 * t - 1), 0.5 * (9 * t ** 2 - 10 * t), 0.5 * (-9 * t ** 2 + 8 * t + 1),
                 0.5 * (3 * t ** 2 - 2 * t)])

    w = [weights(local[a] - cell[a]) for a in range(3)]
    phi = 0.0
    grad = np.zeros(3)
    for a in range(4):
        for b in range(4):
            for c in range(4):
                idx = [min(max(cell[d] - 1 + o, 0), shape[d] - 1) for d, o in enumerate((a, b, c))]
                v = values[idx[0], idx[1], idx[2]]
                phi += v * w[0][0][a] * w[1][0][b] * w[2][0][c]
                grad[0] += v * w[0][1][a] * w[1][0][b] * w[2][0][c]
                grad[1] += v * w[0][0][a] * w[1][1][b] * w[2][0][c]
                grad[2] += v * w[0][0][a] * w[1][0][b] * w[2][1][c]
    return phi, grad / spacing


def grid_phi(values, origin, spacing, x_g, q_g, interpolate=None):
    """phi(world point) -> (phi, world grad phi) of a template grid (values (nx, ny, nz)) held
    by a body at x_g, q_g: the point is mapped into the body frame, sampled by ``trilinear``
    and the gradient turned back to the world frame (not normalised). (None, None) outside."""
    rg = quaternion_matrix(q_g)
    x_g = np.asarray(x_g, float)
    interpolate = trilinear if interpolate is None else interpolate

    def phi(world):
        value, grad = interpolate(values, origin, spacing, rg.T @ (world - x_g))
        return (None, None) if value is None else (value, rg @ grad)

    return phi


def sphere_phi(x_g, radius):
    """The exact level set of a sphere, |p - c| - R, and its gradient (p - c) / |p - c|."""
    x_g = np.asarray(x_g, float)

    def phi(world):
        d = world - x_g
        r = math.sqrt(float(d @ d))
        return r - radius, d / r

    return phi


def plane_phi(point, normal):
    """A plane wall: phi = (p - point) . n, gradient n (n points into the domain)."""
    point, normal = np.asarray(point, float), np.asarray(normal, float)
    return lambda world: (float((world - point) @ normal), normal.copy())


def cylinder_phi(radius):
    """The inside of the drum cylinder about z: phi = R - sqrt(x^2 + y^2), gradient -(x, y, 0) / r."""
    def phi(world):
        r = math.hypot(world[0], world[1])
        return radius - r, np.array([-world[0] / r, -world[1] / r, 0.0])

    return phi


def connected_patches(points, link):
    """Connected components of points (M, 3) joined when closer than ``link``; lists of
    indices into points, each sorted, ordered by their smallest member."""
    points = np.asarray(points, dtype=float)
    unseen = set(range(len(points)))
    patches = []
    while unseen:
        seed = min(unseen)
        unseen.remove(seed)
        patch, frontier = [seed], [seed]
        while frontier:
            a = frontier.pop()
            for b in sorted(unseen):
                if np.linalg.norm(points[a] - points[b]) < link:
                    unseen.remove(b)
                    patch.append(b)
                    frontier.append(b)
        patches.append(sorted(patch))
    return sorted(patches)


def peak_patches(points, phi, link):
    """Patches grown from the depth's local maxima: points (M, 3) taken by increasing phi (M,)
    join the patch of their deepest neighbour closer than ``link``; a point that links two
    patches merges them only when phi < 0 there. Returns lists of indices into points, each
    sorted, ordered by their smallest member."""
    points, phi = np.asarray(points, dtype=float), np.asarray(phi, dtype=float)
    order = sorted(range(len(phi)), key=lambda a: (phi[a], a))
    patch_of = {}
    members = {}
    for position, a in enumerate(order):
        near = [b for b in order[:position] if np.linalg.norm(points[a] - points[b]) < link]
        if not near:
            patch_of[a] = a
            members[a] = [a]
            continue
        home = patch_of[near[0]]  # the deepest neighbour's patch
        patch_of[a] = home
        members[home].append(a)
        if phi[a] < 0:
            for b in near[1:]:
                other = patch_of[b]
                if other != home:
                    keep, gone = (home, other) if phi[home] <= phi[other] else (other, home)
                    for c in members[gone]:
                        patch_of[c] = keep
                    members[keep] += members.pop(gone)
                    home = keep
    return sorted(sorted(group) for group in members.values())


MAX_PATCHES = 4  # contacts kept per pair, the deepest patches (lsdem.kernels.narrowphase.MAX_PATCHES)


def banded_nodes(nodes, x_n, q_n, phi, band, normals=None, value=None):
    """The nodes of a node holder (body frame ``nodes``, pose x_n, q_n) at which the other body's
    level set ``phi`` (one of the ``*_phi`` functions above) is below ``band``.

    Returns a list of (node index, phi, world grad phi (3,), contact direction (3,), world node
    position (3,)); the contact direction is minus the node holder's own world normal when
    ``normals`` (K, 3) are given (a pair), else the level set's gradient (a wall). ``value``:
    another level set that gives the recorded phi and gradient (a grid's tricubic phi, while
    ``phi`` (trilinear) chooses the nodes)."""
    rn = quaternion_matrix(q_n)
    x_n = np.asarray(x_n, float)
    out = []
    for k, node in enumerate(np.asarray(nodes, dtype=float)):
        world = x_n + rn @ node
        chosen, grad = phi(world)
        if chosen is None or not chosen < band:
            continue
        depth = chosen
        if value is not None:
            depth, grad = value(world)
        out.append((k, depth, grad, grad if normals is None else -(rn @ np.asarray(normals[k], float)), world))
    return out


def fit_band(link, r_star, cap=math.inf, reach=1.24):
    """The band of the fitted law: min((reach link)^2 / (2 R*), cap)."""
    return min((reach * link) ** 2 / (2.0 * r_star), cap)


def interpolation_bias(values, origin, spacing, point):
    """h^2 / 12 lap(phi) at a body-frame point: the 7-point Laplacian of every grid point (the
    border's taken from the point one inside), interpolated trilinearly."""
    values = np.asarray(values, dtype=float)
    inner = (values[2:, 1:-1, 1:-1] + values[:-2, 1:-1, 1:-1] + values[1:-1, 2:, 1:-1] + values[1:-1, :-2, 1:-1]
             + values[1:-1, 1:-1, 2:] + values[1:-1, 1:-1, :-2] - 6.0 * values[1:-1, 1:-1, 1:-1])
    lap = np.pad(inner, 1, mode="edge")
    value, _ = trilinear(lap, origin, spacing, point)
    return 0.0 if value is None else value / 12.0


def fitted_overlap(depth, normals, points, band, h, r_star, min_nodes=6, full_weight=0.011, frame=None, window=0.9):
    """The fitted overlap of one patch and its apex, from plain arrays: depth (M,) d_k = -phi_k,
    normals (M, 3) contact directions (they set the plane), points (M, 3) world positions; ``band`` (m), node
    spacing h (m). Returns (delta, centre, plane (3, 2), normal of the plane, apex (2,) in
    units of h, mean depth of the window).

    The window holds the nodes less than ``band`` shallower than the deepest (than d = 0
    before any node is inside), weights w = y^2, y = window band - (top - d_k),
    top = max(d_max, 0):
    - a tangent plane at the weighted centre c, normal to the weighted mean direction (any
      in-plane axes: the fit is isotropic);
    - the weighted least-squares fit d = c0 + c1 u + c2 v - c3 (u^2 + v^2) / 2 over the plane
      coordinates in units of h, and its largest value within one h of c, held between the
      deepest node's depth d_max and d_max + h^2 / (2 R*);
    - delta = d_max + s (fit - d_max), the apex likewise between the deepest node's place and
      the fit's, s = smoothstep(min(1, w_6 / (full_weight (window band)^3))), w_6 the sixth
      largest weight (0 below 6 nodes).

    ``frame`` = (centre, plane) holds the tangent plane instead of taking it from the weights
    (the kernel's derivatives leave out the plane's dependence on them)."""
    depth, normals, points = (np.asarray(a, dtype=float) for a in (depth, normals, points))
    deepest = int(np.argmax(depth))
    top = max(depth[deepest], 0.0)
    y = window * band - (top - depth)
    inside = y > 0
    w = np.where(inside, y, 0.0) ** 3
    if not w.any():  # no node within the window: no contact
        return -math.inf, None, None, None, None, None
    mean_normal = (w[:, None] * normals).sum(axis=0)
    mean_normal /= np.linalg.norm(mean_normal)
    centre = (w[:, None] * points).sum(axis=0) / w.sum()
    lift = float(w @ depth / w.sum())
    basis = np.linalg.qr(np.column_stack([mean_normal, np.eye(3)]))[0]  # first column +- the normal
    plane = basis[:, 1:3]
    if frame is not None:
        centre, plane = frame
    uv = (points - centre) @ plane / h
    delta, apex = depth[deepest], uv[deepest]
    heavy = np.sort(w)[::-1]
    ramp = min(1.0, heavy[min_nodes - 1] / (full_weight * (window * band) ** 3)) if len(w) >= min_nodes else 0.0
    share = ramp * ramp * (3.0 - 2.0 * ramp)
    design = np.column_stack([np.ones(len(w)), uv, -0.5 * (uv ** 2).sum(axis=1)])
    root = np.sqrt(w)
    if share > 0 and np.linalg.matrix_rank(design * root[:, None]) == 4:
        c0, c1, c2, c3 = np.linalg.lstsq(design * root[:, None], depth * root, rcond=None)[0]
        slope = math.hypot(c1, c2)
        if slope < c3:
            top_uv = np.array([c1, c2]) / c3
        else:
            top_uv = np.array([c1, c2]) / slope if slope > 0 else np.array([1.0, 0.0])
        fitted = c0 + c1 * top_uv[0] + c2 * top_uv[1] - 0.5 * c3 * (top_uv @ top_uv)
        fitted = float(np.clip(fitted, delta, delta + h * h / (2.0 * r_star)))
        delta, apex = delta + share * (fitted - delta), apex + share * (top_uv - apex)
    return delta, centre, plane, mean_normal, apex, lift


def fitted_contacts(hits, body_nodes, link, x_n, e_star, r_star, band, max_patches=MAX_PATCHES):
    """The fitted Hertz law of one node holder against one level set, in plain Python.

    hits: the list from ``banded_nodes``; body_nodes (K, 3) of the node holder. Nodes are grouped
    into patches (``peak_patches`` of their body-frame positions, ``link``); beyond
    ``max_patches`` only the patches with the deepest nodes are kept. Per patch the overlap is
    ``fitted_overlap`` (no contact if <= 0). The elastic force is minus the gradient
    of the Hertz potential 8/15 E* sqrt(R*) delta^2.5, node by node: with s_k = d delta / d d_k
    (here by central differences of ``fitted_overlap``, the plane moving with the weights) and
    g_k the level set's gradient there,
    f_k = 4/3 E* sqrt(R*) delta^1.5 s_k g_k, F = sum f_k, T = sum (p_k - x_n) x f_k, normal
    F / |F|, point = c + h apex + (mean depth - delta / 2) normal.

    Returns a list of dicts (delta, normal, point, force, torque, nodes: the node indices).
    """
    if not hits:
        return []
    index = np.array([h[0] for h in hits], dtype=np.int64)
    depth = -np.array([h[1] for h in hits])
    grad = np.array([h[2] for h in hits])
    direction = np.array([h[3] for h in hits])
    point = np.array([h[4] for h in hits])
    patches = peak_patches(np.asarray(body_nodes)[index], -depth, link)
    if len(patches) > max_patches:
        rank = sorted(range(len(patches)), key=lambda p: (-max(depth[patches[p]]), p))
        patches = [patches[p] for p in sorted(rank[:max_patches])]
    hertz = 4.0 / 3.0 * e_star * math.sqrt(r_star)
    h = link / 1.5
    x_n = np.asarray(x_n, float)
    out = []
    for patch in patches:
        d, g, a, p = depth[patch], grad[patch], direction[patch], point[patch]
        delta, centre, plane, _, apex, lift = fitted_overlap(d, a, p, band, h, r_star)
        if delta <= 0:
            continue
        step = 1e-12
        sensitivity = np.zeros(len(patch))
        for k in range(len(patch)):
            up, down = d.copy(), d.copy()
            up[k] += step
            down[k] -= step
            sensitivity[k] = (fitted_overlap(up, a, p, band, h, r_star)[0]
                              - fitted_overlap(down, a, p, band, h, r_star)[0]) / (2 * step)
        f_k = hertz * delta ** 1.5 * sensitivity[:, None] * g
        force = f_k.sum(axis=0)
        normal = force / np.linalg.norm(force)
        where = centre + h * (plane @ apex) + (lift - 0.5 * delta) * normal
        out.append(dict(delta=delta, normal=normal, point=where, force=force,
                        torque=np.cross(p - x_n, f_k).sum(axis=0), nodes=index[patch], sensitivity=sensitivity))
    return out


def table1_normal(delta, v_n, e_star, r_star, m_star, c_n):
    """Table 1 normal force as DESIGN.md reads it: (elastic, total), the total clipped at 0.
    v_n > 0 when separating."""
    if delta <= 0:
        return 0.0, 0.0
    elastic = 4.0 / 3.0 * e_star * math.sqrt(r_star) * delta ** 1.5
    damping = -c_n * math.sqrt(8.0 * m_star * e_star * math.sqrt(r_star * delta)) * v_n
    return elastic, max(elastic + damping, 0.0)


def table1_tangential(f_n_elastic, delta, spring, v_rel, normal, dt, nu, m_star, mu_s, c_t):
    """Table 1 tangential force and the updated spring (DESIGN.md §4), plain Python.

    The old spring is turned onto the plane normal to ``normal`` keeping its
    length, then grows by v_t dt. Returns (force (3,), spring (3,), sliding).
    """
    n = np.asarray(normal, float)
    s = np.asarray(spring, float)
    v = np.asarray(v_rel, float)
    length = np.linalg.norm(s)
    s = s - (s @ n) * n
    if np.linalg.norm(s) > 0:
        s = s * (length / np.linalg.norm(s))
    v_t = v - (v @ n) * n
    s = s + v_t * dt
    if f_n_elastic <= 0 or mu_s <= 0 or delta <= 0:
        return np.zeros(3), np.zeros(3), False
    dt_max = mu_s * (2.0 - nu) / (2.0 * (1.0 - nu)) * delta
    size = np.linalg.norm(s)
    if size == 0:
        return np.zeros(3), s, False
    t_bar = s / size
    coulomb = mu_s * f_n_elastic
    if size >= dt_max:
        return -coulomb * t_bar, dt_max * t_bar, True
    ratio = 1.0 - min(size, dt_max) / dt_max
    elastic = mu_s * f_n_elastic * (1.0 - ratio ** 1.5)
    damping = c_t * math.sqrt(6.0 * mu_s * m_star * f_n_elastic * math.sqrt(ratio) / dt_max)
    force = -elastic * t_bar - damping * v_t
    if np.linalg.norm(force) > coulomb:
        return force * (coulomb / np.linalg.norm(force)), s, True
    return force, s, False


def free_top_flip_period(inertia, l_body):
    """Period of the body-frame angular momentum of a torque-free asymmetric top
    (Landau & Lifshitz §37): T = 4 K(k) / lambda. inertia (3,) ascending, l_body (3,).
    The middle component changes sign twice per period."""
    from scipy.special import ellipk

    i1, i2, i3 = (float(v) for v in inertia)
    l = np.asarray(l_body, float)
    m2 = float(l @ l)
    e2 = float(np.sum(l * l / np.asarray(inertia, float)))  # 2E
    if m2 > e2 * i2:
        lam = math.sqrt((i3 - i2) * (m2 - e2 * i1) / (i1 * i2 * i3))
        k2 = (i2 - i1) * (e2 * i3 - m2) / ((i3 - i2) * (m2 - e2 * i1))
    else:
        lam = math.sqrt((i2 - i1) * (e2 * i3 - m2) / (i1 * i2 * i3))
        k2 = (i3 - i2) * (m2 - e2 * i1) / ((i2 - i1) * (e2 * i3 - m2))
    return 4.0 * float(ellipk(k2)) / lam
