"""Narrow phase: which surface nodes of one body are inside another, grouped into contacts.

Node-to-level-set contact (Section 2.3): the nodes of the *node holder* are
mapped into the body frame of the *grid holder* and phi, grad(phi) are
interpolated there (Eqs. 5-9). Nodes with phi < band (a little outside the
partner too, ``fit_band``) are grouped into patches (``group_patches``): a
patch grows from a local maximum of the depth through nodes within ``link``
(1.5 node spacings h) of each other, and two patches merge only through a node
inside the partner, so the two touching lobes of a concave pair stay two
contacts. Each patch is one contact.

The overlap of a patch is that of the surfaces, not of the nearest node (the
paper's delta_n = D_Pi of the deepest node jumps from node to node and misses
up to (h / sqrt(3))^2 / (2 R*) of the overlap between them):

* depths d = -phi and gradients from the grid holder's tricubic (Catmull-Rom)
  phi, C1 and without the trilinear bias (``levelset.sample_cubic``); the
  cheap trilinear phi only decides which nodes are recorded (phi < band);
* the window: the patch's nodes less than WINDOW band shallower than its
  deepest (band = (1.24 link)^2 / (2 R*), ``fit_band``), weighted w = y^3,
  y = WINDOW band - (phi - phi_min): about the 13 nodes within ~2 h of the
  contact axis, each entering with zero weight and slope;
* a weighted least-squares fit of the depths over the tangent plane (normal
  to the weighted mean of the node holder's normals, coordinates u, v in
  units of h about the weighted centre): d = c0 + c1 u + c2 v - c3 (u^2 + v^2) / 2;
* delta = the fit's largest value within one h of the weighted centre (its
  apex, or the circle's best point when the apex lies beyond or c3 <= 0),
  held between the deepest node's depth d_max and d_max + h^2 / (2 R*); the
  fit takes over from d_max as the sixth heaviest weight grows (FIT_MIN_NODES,
  FIT_FULL_WEIGHT), so delta is continuous in the pose.

The elastic force is minus the gradient of the Hertz potential 8/15 E*
sqrt(R*) delta^2.5 (Table 1): delta depends on the pose only through the node
depths (the nodes and their normals are fixed in the node holder's frame), so
node k carries f_k = 4/3 E* sqrt(R*) delta^1.5 (d delta / d d_k) grad(phi_k).
d delta / d d_k holds every path: the fit (envelope theorem), the weights, the
tangent plane's tilt and its centre, and the blend; tests/naive.py
differentiates the whole naive fit by central differences, and kernel force
and torque equal -dU/dx and -dU/dtheta to 1e-9, so undamped contacts conserve
energy. Force and torque are sums over the nodes, and they do not grow with
the node count. Damping and friction (Table 1) act at the apex, in the middle
of the overlap, along F_e / |F_e|, with delta as the overlap.

Measured on level-set spheres (tests/lsdem/test_impact.py): restitution within
0.1 % and contact duration within 0.25 % of the Table 1 ODE at 500, 1000 and
2000 nodes in every pose, pairs and walls; a sphere's force tilts by at most
0.14 deg from the line of centres; rolling decelerates at the rolling-friction
rate (no rolling resistance from the node polytope). The price: ~15-25 nodes
of a contact are sampled tricubically and fitted each step, about half of a
pair's narrow phase at 1000 nodes (bench/RESULTS.md).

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
   nodes (``select_nodes``) that can reach phi < band while no node moves more
   than a margin relative to the partner, using a Lipschitz bound of the
   interpolated phi; in the bench's turning bed (1000 nodes) a pair in reach then
   tests ~15 of its 1000 nodes a step and chooses them again every ~40 steps.
"""

import numpy as np

from . import laws, levelset, quaternion
from ._jit import allocating_kernel, inline_kernel, kernel
from .bundles import NodeSet

MAX_PATCHES = 4
LINK_SPACINGS = 1.5
"""A patch joins nodes closer than 1.5 node spacings (``lsdem.templates``)."""


@kernel
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@kernel
def group_patches(m, points, depth, link, parent, label, patch_deepest, deepest):
    """Group m recorded nodes into patches; return the number kept (<= MAX_PATCHES).

    points (>= m, 3) the nodes' positions (any one frame of the node holder: the world's, so
    that they are the contiguous scratch rows); depth (>= m,) phi values (< band); link (m)
    the grouping distance; parent, label, patch_deepest (>= m,) int scratch.

    A patch grows from a local maximum of the depth: nodes are taken deepest
    first and each joins the patch of its deepest neighbour within ``link``;
    a node that links two patches merges them only if it is itself inside the
    partner (phi < 0), so two touching regions of a concave pair stay two
    contacts while the nearly touching band between them does not join them.
    On return label[a] in 0..count-1 is the patch of node a (-1: dropped) and
    deepest[p] the position of patch p's deepest node. Patches are numbered in
    the order of their deepest node's position, so the result is deterministic;
    beyond MAX_PATCHES only the deepest patches are kept.
    """
    link2 = link * link
    for a in range(m):
        parent[a] = a
        label[a] = a
    for i in range(1, m):  # label: the nodes by depth, deepest first (stable)
        x = label[i]
        j = i - 1
        while j >= 0 and depth[label[j]] > depth[x]:
            label[j + 1] = label[j]
            j -= 1
        label[j + 1] = x
    for i in range(m):
        patch_deepest[label[i]] = i  # rank by depth
    for i in range(1, m):
        a = label[i]
        x0, x1, x2 = points[a, 0], points[a, 1], points[a, 2]
        inside = depth[a] < 0.0
        joined = False
        for j in range(i):
            b = label[j]
            d0 = x0 - points[b, 0]
            d1 = x1 - points[b, 1]
            d2 = x2 - points[b, 2]
            if d0 * d0 + d1 * d1 + d2 * d2 >= link2:
                continue
            rb = _find(parent, b)
            if not joined:
                parent[a] = rb
                joined = True
                if not inside:
                    break  # only a node inside the partner merges patches: its first link is all
                continue
            ra = _find(parent, a)
            if ra != rb:  # (a is inside) the deeper root (lower rank) stays the root
                if patch_deepest[ra] < patch_deepest[rb]:
                    parent[rb] = ra
                else:
                    parent[ra] = rb
    # a root is its patch's deepest node; number the roots first, then label the others
    patches = 0
    for a in range(m):
        if _find(parent, a) == a:
            label[a] = patches
            patch_deepest[patches] = a
            patches += 1
    for a in range(m):
        root = _find(parent, a)
        if root != a:
            label[a] = label[root]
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


FIT_REACH = 1.24
"""The band: nodes up to (FIT_REACH link)^2 / (2 R*) outside the partner take part in a fit, about
those within 2 node spacings of the contact axis."""


WINDOW = 0.9
"""The fit's window reaches WINDOW band above the deepest node: nodes are recorded by trilinear
phi < band but weighed by tricubic phi, which differ by ~h^2 / (8 R) (a few um), far less than
the 0.1 band margin, so no node enters the window with a weight."""
FIT_MIN_NODES = 6
"""A patch's overlap is fitted once it has this many nodes in its window (4 unknowns, 2 spare)."""
FIT_FULL_WEIGHT = 0.011
"""The fit takes over from the deepest node as the FIT_MIN_NODES-th heaviest weight grows from 0
to this share of the deepest node's ((WINDOW band)^3): a node 0.22 of the window inside its edge.
The share is the smoothstep of that ratio, so the force has no kink where the fit takes over.
The share linear in the ratio roughened delta where few nodes are in the window: 300-node
ellipsoids in deep (~70 um) collisions, 8 nodes in the band, gave energy steps of 1.8e-3 of the
kinetic energy in one collision and 5.1e-3 over the run (tests/lsdem/test_energy.py); the
smoothstep 6e-4 and 3.7e-3. A slower ramp (0.05) smooths more (2.5e-3) but holds shallow
contacts to the deepest node longer: a pair's contact time fell 1.3 % short of the ODE."""


FIT_WORK = 36 + FIT_MIN_NODES
"""Floats of scratch ``fitted_contacts`` needs besides its rows: the 4 x 4 Gram matrix, a 4 x 5
system, the heaviest weights."""
FIT_ROWS = 4
"""Floats a hit row adds to that scratch (``fit_scratch``): d delta / d d_a, and the window's y,
q . e and q . f."""


def fit_scratch(rows):
    """Length of the fit's scratch (bundles.Work.fit) for ``rows`` hit rows."""
    return FIT_WORK + FIT_ROWS * rows


@kernel
def fit_band(link, r_star, cap):
    """How far outside the partner (phi, m) a node still takes part in its patch's fit."""
    return min((FIT_REACH * link) ** 2 / (2.0 * r_star), cap)


@kernel
def _solve4(a):
    """Solve the 4 x 4 system a[:, :4] x = a[:, 4] in place by Gaussian elimination with
    partial pivoting (the solution in a[:, 4]); returns False when a pivot is below 1e-12 of
    the largest diagonal."""
    scale = 0.0
    for r in range(4):
        scale = max(scale, abs(a[r, r]))
    if scale == 0.0:
        return False
    for col in range(4):
        pivot = col
        for r in range(col + 1, 4):
            if abs(a[r, col]) > abs(a[pivot, col]):
                pivot = r
        if abs(a[pivot, col]) < 1e-12 * scale:
            return False
        if pivot != col:
            for e in range(5):
                a[col, e], a[pivot, e] = a[pivot, e], a[col, e]
        for r in range(col + 1, 4):
            f = a[r, col] / a[col, col]
            for e in range(col, 5):
                a[r, e] -= f * a[col, e]
    for col in range(3, -1, -1):
        s = a[col, 4]
        for e in range(col + 1, 4):
            s -= a[col, e] * a[e, 4]
        a[col, 4] = s / a[col, col]
    return True


@kernel
def _basis(u, v):
    return 1.0, u, v, -0.5 * (u * u + v * v)


@kernel
def fitted_contacts(m, count, band, spacing, x_n, e_star, r_star, work):
    """One contact per patch whose fitted overlap is positive (the law of the module docstring),
    written into work's contact_* rows (work: bundles.Work).

    m recorded nodes in work's hit rows (phi = hit_depth[a] < band) in ``count`` patches
    (label[a]); hit_gradient (m, 6): world grad(phi) of the partner at each node (0:3: the force
    directions, d d_a / dx = -grad phi_a) and the node's contact direction (3:6: minus the node
    holder's world normal, a wall's normal; they set the tangent plane); hit_point (m, 3) world
    node positions; spacing (m) the node spacing h. Scratch (no allocation per call): fit
    (``fit_scratch``) the fit's work space, d delta / d d_a and the window's rows; patch (>= FIT_MIN_NODES,)
    int; parent the window's nodes. deepest[c] is patch c's deepest node (``group_patches``).
    Returns the number of contacts written.
    """
    label, depth, gradients, points = work.label, work.hit_depth, work.hit_gradient, work.hit_point
    rows = work.hit_index.shape[0]
    sensitivity = work.fit[FIT_WORK:FIT_WORK + rows]
    # per node of the window, computed once for the fit's three passes: y and the offset from the
    # centre along the tangent frame (q . e, q . f); window lists the window's nodes in order
    along_e = work.fit[FIT_WORK + rows:FIT_WORK + 2 * rows]
    along_f = work.fit[FIT_WORK + 2 * rows:FIT_WORK + 3 * rows]
    lift_y = work.fit[FIT_WORK + 3 * rows:FIT_WORK + 4 * rows]
    window = work.parent  # free once the patches are grouped
    holder = work.patch
    out_delta, out_normal, out_point = work.contact_delta, work.contact_normal, work.contact_point
    out_force, out_torque = work.contact_force, work.contact_torque
    hertz = 4.0 / 3.0 * e_star * np.sqrt(r_star)
    between_nodes = spacing * spacing / (2.0 * r_star)  # the most the surface dips between nodes h apart
    gram = work.fit[:16].reshape((4, 4))
    system = work.fit[16:36].reshape((4, 5))
    heaviest = work.fit[36:36 + FIT_MIN_NODES]
    kept = 0
    for c in range(count):
        deepest = work.deepest[c]  # group_patches': the first of the patch's deepest nodes
        if depth[deepest] >= between_nodes:
            continue  # delta is at most -d_max + h^2 / (2 R*) (the ceiling below): no contact
        # the window: nodes less than WINDOW band shallower than the deepest (or than phi = 0
        # before any node is inside: every node of the window is then recorded), weight y^3 with
        # y = WINDOW band - (phi - top) (WINDOW band at the deepest node, 0 at the window's edge)
        touching = depth[deepest] < 0.0
        top = depth[deepest] if touching else 0.0
        weight = n0 = n1 = n2 = r0 = r1 = r2 = lift = 0.0
        for r in range(FIT_MIN_NODES):
            heaviest[r] = 0.0
            holder[r] = -1
        inside = 0
        for a in range(m):
            y = WINDOW * band - (depth[a] - top)
            if label[a] != c or y <= 0.0:
                continue
            window[inside] = a
            lift_y[inside] = y
            inside += 1
            w = y * y * y
            weight += w
            n0 += w * gradients[a, 3]
            n1 += w * gradients[a, 4]
            n2 += w * gradients[a, 5]
            r0 += w * points[a, 0]
            r1 += w * points[a, 1]
            r2 += w * points[a, 2]
            lift -= w * depth[a]
            r = FIT_MIN_NODES - 1  # keep the FIT_MIN_NODES largest weights, descending
            if w > heaviest[r]:
                while r > 0 and heaviest[r - 1] < w:
                    heaviest[r] = heaviest[r - 1]
                    holder[r] = holder[r - 1]
                    r -= 1
                heaviest[r] = w
                holder[r] = a
        norm = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if norm == 0.0:
            continue
        n0, n1, n2 = n0 / norm, n1 / norm, n2 / norm
        r0, r1, r2 = r0 / weight, r1 / weight, r2 / weight
        lift /= weight
        # tangent frame (e, f) at the weighted centre, from the axis least aligned with n
        if abs(n0) <= abs(n1) and abs(n0) <= abs(n2):
            e0, e1, e2 = 0.0, n2, -n1
        elif abs(n1) <= abs(n2):
            e0, e1, e2 = -n2, 0.0, n0
        else:
            e0, e1, e2 = n1, -n0, 0.0
        size = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        e0, e1, e2 = e0 / size, e1 / size, e2 / size
        f0, f1, f2 = n1 * e2 - n2 * e1, n2 * e0 - n0 * e2, n0 * e1 - n1 * e0
        # the deepest node (the paper's overlap) and its place in the plane, in units of h
        q0 = points[deepest, 0] - r0
        q1 = points[deepest, 1] - r1
        q2 = points[deepest, 2] - r2
        su = (q0 * e0 + q1 * e1 + q2 * e2) / spacing
        sv = (q0 * f0 + q1 * f1 + q2 * f2) / spacing
        delta = -depth[deepest]
        for a in range(m):
            sensitivity[a] = 0.0
        sensitivity[deepest] = 1.0
        # the fit takes over from the deepest node as the FIT_MIN_NODES-th heaviest node's
        # weight grows to FIT_FULL_WEIGHT of the deepest one's, so delta stays continuous
        ramp = min(1.0, heaviest[FIT_MIN_NODES - 1] / (FIT_FULL_WEIGHT * (WINDOW * band) ** 3))
        share = ramp * ramp * (3.0 - 2.0 * ramp)  # smoothstep: no kink where the fit takes over fully
        if share > 0.0:
            # weighted least squares of the depth d = c0 + c1 u + c2 v - c3 (u^2 + v^2) / 2
            for r in range(4):
                for e in range(4):
                    gram[r, e] = 0.0
                system[r, 4] = 0.0
            for row in range(inside):
                a = window[row]
                y = lift_y[row]
                q0, q1, q2 = points[a, 0] - r0, points[a, 1] - r1, points[a, 2] - r2
                along_e[row] = q0 * e0 + q1 * e1 + q2 * e2
                along_f[row] = q0 * f0 + q1 * f1 + q2 * f2
                w = y * y * y
                x = _basis(along_e[row] / spacing, along_f[row] / spacing)
                for r in range(4):
                    for e in range(4):
                        gram[r, e] += w * x[r] * x[e]
                    system[r, 4] -= w * x[r] * depth[a]
            for r in range(4):
                for e in range(4):
                    system[r, e] = gram[r, e]
            if _solve4(system):
                c0, c1, c2, c3 = system[0, 4], system[1, 4], system[2, 4], system[3, 4]
                slope = np.sqrt(c1 * c1 + c2 * c2)
                # the fitted depth's largest value within one h of the centre: its apex when that
                # lies inside, else on the circle (also for c3 <= 0, a conforming contact); the
                # two branches agree where they meet
                if slope < c3:
                    au, av = c1 / c3, c2 / c3
                else:
                    au, av = (c1 / slope, c2 / slope) if slope > 0.0 else (1.0, 0.0)
                xs = _basis(au, av)
                fitted = c0 + c1 * au + c2 * av + c3 * xs[3]
                # the surface's deepest point is no shallower than its deepest node and, between
                # nodes h apart, no deeper than h^2 / (2 R*) below it (1.5 x a sphere's worst case)
                ceiling = delta + between_nodes
                free = delta < fitted < ceiling
                fitted = min(max(fitted, delta), ceiling)
                # d fitted / d d_a by the envelope theorem: z = G^-1 x(apex), then
                # z . x_a (w_a + 2 y_a residual_a) and, through phi_min, the y-terms on the deepest
                for r in range(4):
                    for e in range(4):
                        system[r, e] = gram[r, e]
                    system[r, 4] = xs[r]
                if free and _solve4(system):
                    through_top = 0.0
                    # the plane's dependence on the weights: delta moves with a node's plane coordinates
                    # by beta = w (residual z - (z . x) c) . dx/d(u, v) (envelope of the fit); the centre
                    # shifts them all (sum of beta, 0 for an inner apex), the tilt by -height / h
                    b0 = b1 = s0 = s1 = 0.0
                    for row in range(inside):
                        a = window[row]
                        y = lift_y[row]
                        u = along_e[row] / spacing
                        v = along_f[row] / spacing
                        x = _basis(u, v)
                        zx = system[0, 4] * x[0] + system[1, 4] * x[1] + system[2, 4] * x[2] + system[3, 4] * x[3]
                        residual = -depth[a] - (c0 * x[0] + c1 * x[1] + c2 * x[2] + c3 * x[3])
                        sensitivity[a] = share * zx * (y * y * y + 3.0 * y * y * residual)
                        through_top -= zx * 3.0 * y * y * residual
                        w = y * y * y
                        g1 = w * (residual * system[1, 4] - zx * c1)
                        g2 = w * (residual * system[2, 4] - zx * c2)
                        g3 = w * (residual * system[3, 4] - zx * c3)
                        beta_u = g1 - g3 * u
                        beta_v = g2 - g3 * v
                        height = ((points[a, 0] - r0) * n0 + (points[a, 1] - r1) * n1
                                  + (points[a, 2] - r2) * n2)
                        b0 += height * beta_u
                        b1 += height * beta_v
                        s0 += beta_u
                        s1 += beta_v
                    for row in range(inside):
                        a = window[row]
                        y = lift_y[row]
                        ae = gradients[a, 3] * e0 + gradients[a, 4] * e1 + gradients[a, 5] * e2
                        af = gradients[a, 3] * f0 + gradients[a, 4] * f1 + gradients[a, 5] * f2
                        # d delta / d w_a through the plane's tilt and centre
                        dw = (-(b0 * ae + b1 * af) / (spacing * norm)
                              - (s0 * along_e[row] + s1 * along_f[row]) / (spacing * weight))
                        sensitivity[a] += share * 3.0 * y * y * dw
                        through_top -= 3.0 * y * y * dw
                    sensitivity[deepest] += 1.0 - share + (share * through_top if touching else 0.0)
                # else: held at a bound that moves with the deepest node (sensitivity there 1)
                # the blend's own dependence on the sixth node's weight
                if share < 1.0:
                    a6 = holder[FIT_MIN_NODES - 1]
                    y6 = WINDOW * band - (depth[a6] - top)
                    ds = (6.0 * ramp * (1.0 - ramp) * 3.0 * y6 * y6 / (FIT_FULL_WEIGHT * (WINDOW * band) ** 3)
                          * (fitted - delta))
                    sensitivity[a6] += ds
                    if touching:
                        sensitivity[deepest] -= ds
                delta += share * (fitted - delta)
                su += share * (au - su)
                sv += share * (av - sv)
        if delta <= 0.0:
            continue
        # the elastic force: minus the gradient of the Hertz potential of delta, node by node
        # (d d_a / dx = -grad phi_a): f_a = Hertz(delta) (d delta / d d_a) grad phi_a
        force = hertz * (delta * np.sqrt(delta))
        g0 = g1 = g2 = t0 = t1 = t2 = 0.0
        for a in range(m):
            if label[a] != c or sensitivity[a] == 0.0:
                continue
            k = force * sensitivity[a]
            k0, k1, k2 = k * gradients[a, 0], k * gradients[a, 1], k * gradients[a, 2]
            a0, a1, a2 = points[a, 0] - x_n[0], points[a, 1] - x_n[1], points[a, 2] - x_n[2]
            g0 += k0
            g1 += k1
            g2 += k2
            t0 += a1 * k2 - a2 * k1
            t1 += a2 * k0 - a0 * k2
            t2 += a0 * k1 - a1 * k0
        size = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        if size == 0.0:
            continue
        n0, n1, n2 = g0 / size, g1 / size, g2 / size
        # the middle of the overlap at the apex: the partner's surface over the nodes (lifted
        # by their mean depth), moved to the apex and half the overlap into the node holder
        back = lift - 0.5 * delta
        out_delta[kept] = delta
        out_normal[kept, 0] = n0
        out_normal[kept, 1] = n1
        out_normal[kept, 2] = n2
        out_point[kept, 0] = r0 + spacing * (su * e0 + sv * f0) + back * n0
        out_point[kept, 1] = r1 + spacing * (su * e1 + sv * f1) + back * n1
        out_point[kept, 2] = r2 + spacing * (su * e2 + sv * f2) + back * n2
        out_force[kept, 0] = g0
        out_force[kept, 1] = g1
        out_force[kept, 2] = g2
        out_torque[kept, 0] = t0
        out_torque[kept, 1] = t1
        out_torque[kept, 2] = t2
        kept += 1
    return kept


@kernel
def record_hit(m, k, phi, gradient, direction, point, work):
    """Store node k (phi < band, world gradient (3-tuple) of the partner's phi, the node's
    contact direction (3-tuple: minus the node holder's world normal; a wall's normal), world
    position (3-tuple)) in row m of work's hits (bundles.Work)."""
    g0, g1, g2 = gradient
    a0, a1, a2 = direction
    p0, p1, p2 = point
    work.hit_index[m] = k
    work.hit_depth[m] = phi
    work.hit_gradient[m, 0] = g0
    work.hit_gradient[m, 1] = g1
    work.hit_gradient[m, 2] = g2
    work.hit_gradient[m, 3] = a0
    work.hit_gradient[m, 4] = a1
    work.hit_gradient[m, 5] = a2
    work.hit_point[m, 0] = p0
    work.hit_point[m, 1] = p1
    work.hit_point[m, 2] = p2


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
def _node_hit(k, m, overflow, nodes, node_normals, frames, x_n, grid, bound2, band, work):
    """Test node k of the node holder against the grid holder (bundles.Grid); if phi < band
    there, store it in row m of work's hits. frames: ``relative_transform``'s; bound2 is
    (bounding radius + band)^2 of the grid holder. Returns the new (m, overflow)."""
    transform, rn, rg = frames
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
    if grid.is_sphere:
        r = np.sqrt(r2)
        phi = r - grid.sphere_radius
        if phi >= band or r == 0.0:
            return m, overflow
        h0, h1, h2 = b0 / r, b1 / r, b2 / r
    else:
        origin = grid.origin
        ok, phi = levelset.sample_phi(grid.values, grid.offset, grid.nx, grid.ny, grid.nz,
                                      origin[0], origin[1], origin[2], grid.spacing, b0, b1, b2)
        if not ok or phi >= band:
            return m, overflow
        # the node's depth and force direction from the tricubic phi (smooth, no interpolation
        # bias); trilinear phi only chose it, and the window stays WINDOW band clear of that choice
        ok, phi, slope = levelset.sample_cubic(grid.values, grid.offset, grid.nx, grid.ny, grid.nz,
                                               origin[0], origin[1], origin[2], grid.spacing, b0, b1, b2)
        h0, h1, h2 = slope
    if m == work.hit_index.shape[0]:
        return m, overflow + 1
    # to the world: the gradient by R_g (|grad phi| ~ 1, unnormalised); the node and minus its
    # normal (the contact direction at the apex) by R_n
    g0 = rg[0] * h0 + rg[1] * h1 + rg[2] * h2
    g1 = rg[3] * h0 + rg[4] * h1 + rg[5] * h2
    g2 = rg[6] * h0 + rg[7] * h1 + rg[8] * h2
    c0, c1, c2 = node_normals[k, 0], node_normals[k, 1], node_normals[k, 2]
    a0 = -(rn[0] * c0 + rn[1] * c1 + rn[2] * c2)
    a1 = -(rn[3] * c0 + rn[4] * c1 + rn[5] * c2)
    a2 = -(rn[6] * c0 + rn[7] * c1 + rn[8] * c2)
    p0 = x_n[0] + rn[0] * v0 + rn[1] * v1 + rn[2] * v2
    p1 = x_n[1] + rn[3] * v0 + rn[4] * v1 + rn[5] * v2
    p2 = x_n[2] + rn[6] * v0 + rn[7] * v1 + rn[8] * v2
    record_hit(m, k, phi, (g0, g1, g2), (a0, a1, a2), (p0, p1, p2), work)
    return m + 1, overflow


@inline_kernel
def _cone(rn, e0, e1, e2, bound):
    """The grid holder's centre in the node holder's frame, c = -R_n^T e with e = x_n - x_g, its distance
    and the half-angle (sin, cos, angle) under which a sphere of radius ``bound`` about it is
    seen from the node holder's centroid. Returns (cull, c (3-tuple), distance, (sin, cos, beta));
    cull is False when the centroid is inside that sphere (no direction can be ruled out)."""
    c0 = -(rn[0] * e0 + rn[3] * e1 + rn[6] * e2)
    c1 = -(rn[1] * e0 + rn[4] * e1 + rn[7] * e2)
    c2 = -(rn[2] * e0 + rn[5] * e1 + rn[8] * e2)
    distance = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    cull = distance > bound
    sin_beta = bound / distance if cull else 1.0
    cos_beta = np.sqrt(max(0.0, 1.0 - sin_beta * sin_beta))
    beta = np.arcsin(min(sin_beta, 1.0))
    return cull, (c0, c1, c2), distance, (sin_beta, cos_beta, beta)


@inline_kernel
def _facing(bb, bin_axis, bin_angle, cone):
    """Whether bin bb may face the sphere of ``_cone`` (a bin whose nodes are within alpha of
    its axis u cannot when angle(u, c) > alpha + beta)."""
    cull, centre, distance, angle = cone
    c0, c1, c2 = centre
    sin_beta, cos_beta, beta = angle
    if cull and bin_angle[bb, 0] + beta < np.pi:
        cos_limit = bin_angle[bb, 1] * cos_beta - bin_angle[bb, 2] * sin_beta
        facing = bin_axis[bb, 0] * c0 + bin_axis[bb, 1] * c1 + bin_axis[bb, 2] * c2
        if facing < (cos_limit - 1e-9) * distance:
            return False
    return True


@kernel
def levelset_pair_binned(node_set, x_n, q_n, e_star, r_star, grid, x_g, q_g, work):
    """``levelset_pair`` over the node holder's direction bins (bundles.NodeSet: bin_lo ..
    bin_hi - 1, ``lsdem.templates.direction_bins``): bins facing away from the grid holder
    are skipped whole, most of the nodes of a pair at contact distance.
    """
    # One transform per pair, node holder's body frame -> grid holder's body frame;
    # world positions and normals are computed for penetrating nodes only.
    frames = relative_transform(x_n, q_n, x_g, q_g)
    transform, rn, rg = frames
    # Direction cull, in the node holder's frame: the grid holder's bounding sphere
    # (centre c, radius rho) is seen from the centroid within a cone of half-angle
    # beta = asin(rho / |c|); a node p can lie in it only if angle(p, c) <= beta, so
    # a bin whose nodes are within alpha of its axis u is skipped when
    # angle(u, c) > alpha + beta.
    band = pair_band(node_set.link, r_star, grid.is_sphere, grid.spacing)
    bound2 = (grid.bound + band) * (grid.bound + band)
    cone = _cone(rn, x_n[0] - x_g[0], x_n[1] - x_g[1], x_n[2] - x_g[2], grid.bound + band)
    m = 0
    overflow = 0
    for bb in range(node_set.bin_lo, node_set.bin_hi):
        if not _facing(bb, node_set.bin_axis, node_set.bin_angle, cone):
            continue
        for k in range(node_set.bin_nodes[bb], node_set.bin_nodes[bb + 1]):
            m, overflow = _node_hit(k, m, overflow, node_set.nodes, node_set.normals, frames, x_n, grid, bound2,
                                    band, work)
    return contacts_of_hits(m, overflow, node_set.link, x_n, e_star, r_star, band, work)


@kernel
def contacts_of_hits(m, overflow, link, x_n, e_star, r_star, band, work):
    """Patches and contacts of the m nodes within the band in work's hit rows (bundles.Work;
    pairs and walls), the contacts in its contact_* rows. Returns (count, overflow)."""
    if m == 0:
        return 0, overflow
    count = group_patches(m, work.hit_point, work.hit_depth, link, work.parent, work.label, work.patch,
                          work.deepest)
    # work.patch is free once the patches are grouped (their deepest nodes are in work.deepest)
    count = fitted_contacts(m, count, band, link / LINK_SPACINGS, x_n, e_star, r_star, work)
    return count, overflow


@kernel
def pair_band(link, r_star, grid_is_sphere, spacing):
    """``fit_band`` of a pair; a grid holder's band stays within its grid's padding
    (2 spacings) so that every node in it is inside the grid."""
    return fit_band(link, r_star, np.inf if grid_is_sphere else 1.5 * spacing)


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
CACHE_INDEX_LIMIT = 32767
"""The largest node index (from its template's first node) a cache's int16 holds: a pair whose
candidates reach past it (templates of more nodes) tests every facing bin each step, as with
more than CACHE_NODES."""


@kernel
def select_nodes(transform, rn, offset, node_set, margin, band, grid, candidates):
    """The node holder's nodes (bundles.NodeSet; indices from its first node, into
    ``candidates``) that may be
    inside the grid holder at this relative pose or at any pose that moves no node by more
    than ``margin`` (m) in the grid holder's frame, in the order the full test visits them.
    Returns their count, or -1 when more than len(candidates) or one past CACHE_INDEX_LIMIT.

    With L the grid's Lipschitz bound (``lsdem.templates.lipschitz_bound``; 1 for an exact
    sphere), a point at which phi > L margin keeps phi > 0 within the margin. Whole bins
    (centre c, every node within rho of c) are ruled out first, by one sample each:
    - bins facing away from the grid holder's bounding sphere widened by the margin (``_facing``);
    - c farther than rho + margin outside that sphere or outside the grid's box;
    - phi(c) > L (rho + margin).
    The nodes of the remaining bins are kept unless, in the same way, they are farther than
    the margin outside the bounding sphere or the grid, or phi > L margin. offset: the
    3-tuple x_n - x_g (m); transform, rn: ``relative_transform``'s; grid: bundles.Grid.
    """
    e0, e1, e2 = offset
    slack = 1.0 + 1e-9  # round-off: the cull must never drop a node the full test would keep
    cone = _cone(rn, e0, e1, e2, grid.bound + band + margin)
    origin, spacing = grid.origin, grid.spacing
    hi = (origin[0] + spacing * (grid.nx - 1), origin[1] + spacing * (grid.ny - 1), origin[2] + spacing * (grid.nz - 1))
    nodes, bin_nodes, bin_centre, bin_radius = (node_set.nodes, node_set.bin_nodes, node_set.bin_centre,
                                                node_set.bin_radius)
    first = bin_nodes[node_set.bin_lo]
    count = 0
    for bb in range(node_set.bin_lo, node_set.bin_hi):
        if not _facing(bb, node_set.bin_axis, node_set.bin_angle, cone):
            continue
        if not _may_reach(bin_centre[bb, 0], bin_centre[bb, 1], bin_centre[bb, 2], (bin_radius[bb] + margin) * slack,
                          band, transform, grid, hi):
            continue
        for k in range(bin_nodes[bb], bin_nodes[bb + 1]):
            if not _may_reach(nodes[k, 0], nodes[k, 1], nodes[k, 2], margin * slack, band, transform, grid, hi):
                continue
            if count == candidates.shape[0] or k - first > CACHE_INDEX_LIMIT:
                return -1
            candidates[count] = k - first
            count += 1
    return count


@inline_kernel
def _may_reach(v0, v1, v2, reach, band, transform, grid, hi):
    """Whether a point within ``reach`` of node-frame point v (after the transform to the grid
    holder's frame) can come within ``band`` of the grid holder's (bundles.Grid) bounding sphere
    and surface, inside its grid box (whose far corner is the 3-tuple hi)."""
    hi0, hi1, hi2 = hi
    origin, spacing, bound_g = grid.origin, grid.spacing, grid.bound
    m00, m01, m02, m10, m11, m12, m20, m21, m22, t0, t1, t2 = transform
    b0 = m00 * v0 + m01 * v1 + m02 * v2 + t0
    b1 = m10 * v0 + m11 * v1 + m12 * v2 + t1
    b2 = m20 * v0 + m21 * v1 + m22 * v2 + t2
    r = np.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    if r - bound_g > reach + band:
        return False
    if grid.is_sphere:
        return r - grid.sphere_radius <= reach + band
    ok, phi = levelset.sample_phi(grid.values, grid.offset, grid.nx, grid.ny, grid.nz, origin[0], origin[1], origin[2],
                                  spacing, b0, b1, b2)
    if ok:
        return phi <= grid.lipschitz * reach + band
    d0 = max(0.0, origin[0] - b0, b0 - hi0)
    d1 = max(0.0, origin[1] - b1, b1 - hi1)
    d2 = max(0.0, origin[2] - b2, b2 - hi2)
    return d0 * d0 + d1 * d1 + d2 * d2 <= reach * reach


@kernel
def levelset_pair_cached(node_set, x_n, q_n, bound_n, margin, e_star, r_star, grid, x_g, q_g, cache, work):
    """``levelset_pair_binned`` with a per-pair cache of the nodes worth testing.

    cache (bundles.NodeCache): pose (12,) is the relative transform (M row-major, t; see
    ``relative_transform``) at which nodes (CACHE_NODES,) int16 and count (1,) were chosen by
    ``select_nodes`` (NaN: none yet). While no node of the node holder (all within
    bound_n, m, of its centroid) has moved by more than ``margin`` (m) in the grid
    holder's frame since then, |dM| bound_n + |dt| <= margin with |dM| the Frobenius norm,
    the cached nodes are the only ones that can penetrate, so the result is bit for bit
    that of ``levelset_pair_binned``; otherwise the cache is chosen again.
    """
    frames = relative_transform(x_n, q_n, x_g, q_g)
    transform, rn, rg = frames
    e0, e1, e2 = x_n[0] - x_g[0], x_n[1] - x_g[1], x_n[2] - x_g[2]
    band = pair_band(node_set.link, r_star, grid.is_sphere, grid.spacing)
    if cache_is_stale(transform, cache.pose, bound_n, margin):
        cache.count[0] = select_nodes(transform, rn, (e0, e1, e2), node_set, margin, band, grid, cache.nodes)
        for e in range(12):
            cache.pose[e] = transform[e]
    m = 0
    overflow = 0
    bound2 = (grid.bound + band) * (grid.bound + band)
    nodes, normals, bin_nodes = node_set.nodes, node_set.normals, node_set.bin_nodes
    if cache.count[0] < 0:  # too many candidates to cache: the per-step direction cull
        cone = _cone(rn, e0, e1, e2, grid.bound + band)
        for bb in range(node_set.bin_lo, node_set.bin_hi):
            if _facing(bb, node_set.bin_axis, node_set.bin_angle, cone):
                for k in range(bin_nodes[bb], bin_nodes[bb + 1]):
                    m, overflow = _node_hit(k, m, overflow, nodes, normals, frames, x_n, grid, bound2, band, work)
    else:
        first = bin_nodes[node_set.bin_lo]
        for a in range(cache.count[0]):
            m, overflow = _node_hit(first + cache.nodes[a], m, overflow, nodes, normals, frames, x_n, grid, bound2,
                                    band, work)
    if m == 0:  # most pairs in reach: no call (see step's module notes on what a call costs)
        return 0, overflow
    return contacts_of_hits(m, overflow, node_set.link, x_n, e_star, r_star, band, work)


@allocating_kernel
def levelset_pair(nodes, node_normals, node_range, link, x_n, q_n, e_star, r_star, grid, x_g, q_g, work):
    """Contacts between a node holder (nodes node_range = (start, stop) of nodes and
    node_normals, pose x_n, q_n) and a grid holder (bundles.Grid, pose x_g, q_g).

    The grid holder is an exact sphere (grid.is_sphere, grid.sphere_radius) or a
    template grid. Outputs, in work (bundles.Work), per contact c < returned count:
    contact_delta[c] the equivalent overlap (m), contact_normal[c] (3,) world unit normal
    out of the grid holder, contact_point[c] (3,) world contact point, contact_force[c] (3,)
    the elastic force on the node holder (N) and contact_torque[c] (3,) its torque about x_n
    (N m). work's hit rows have room for len(work.hit_index) penetrating nodes; extra ones
    are ignored (and counted in the return). Returns (count, overflow).
    """
    axis = np.zeros((1, 3))
    angle = np.array([[np.pi, -1.0, 0.0]])  # one bin of every node, never culled
    bin_nodes = np.array([node_range[0], node_range[1]], dtype=np.int64)
    node_set = NodeSet(nodes, node_normals, 0, 1, axis, angle, bin_nodes, np.zeros((1, 3)), np.zeros(1), link)
    return levelset_pair_binned(node_set, x_n, q_n, e_star, r_star, grid, x_g, q_g, work)


@kernel
def hertz_point_contact(delta, e_star, r_star, c, x_n, out_normal, out_point, out_force, out_torque):
    """Elastic force and torque of an analytic contact c (Table 1 normal law at one point)."""
    f = laws.hertz_elastic(delta, e_star, r_star)
    for e in range(3):
        out_force[c, e] = f * out_normal[c, e]
    r0 = out_point[c, 0] - x_n[0]
    r1 = out_point[c, 1] - x_n[1]
    r2 = out_point[c, 2] - x_n[2]
    out_torque[c, 0] = r1 * out_force[c, 2] - r2 * out_force[c, 1]
    out_torque[c, 1] = r2 * out_force[c, 0] - r0 * out_force[c, 2]
    out_torque[c, 2] = r0 * out_force[c, 1] - r1 * out_force[c, 0]
