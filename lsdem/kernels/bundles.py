"""The named bundles of arrays that the time loop's kernels share, and the layout of a contact slot.

Each bundle is a namedtuple of arrays (and a few scalars), built once per call of the loop by
``lsdem.simulation.Simulation`` and passed whole: numba passes a namedtuple as its fields
(the same machine words as passing the arrays one by one), so a bundle costs no more than the
arrays it holds, and its fields read in nopython code like attributes (``bodies.x[p, 0]``).
A loop that rebuilds the pair list builds a new ``PairContacts`` with the new arrays.

Field reads of a bundle inside a ``prange`` body are reference-counted (the parallel kernels
keep NRT), so the parallel kernels hand their bundles to ``kernel``s (compiled without NRT)
that do a lane's whole block of work, or unpack the arrays before the loop.

Shapes: N particles, T templates, P pairs of the Verlet list, W walls, H threads (scratch
blocks), MAX = narrowphase.MAX_PATCHES contact slots per pair (or particle and wall).
"""

from collections import namedtuple

# The layout of a contact slot (kernels.contacts): GEOMETRY floats in these columns, and its
# tangential spring (SPRING floats) apart. Here, with the bundles, so that lsdem.contacts and the
# checkpoints read it without importing numba.
OVERLAP = 0
"""Column of a slot's equivalent overlap delta (m)."""
NORMAL_FORCE = 1
"""Column of a slot's normal force F_n (N, >= 0)."""
NORMAL = 2
"""First of the 3 columns of a slot's unit normal (world frame): out of the grid holder for pairs,
out of the wall for walls."""
ANCHOR = 5
"""First of the 3 columns of a slot's anchor (m): the contact point in the anchoring body's frame."""
HOLDER = 8
"""Column of which member of a pair holds the nodes: 0.0 the first (i), 1.0 the second (j)."""
GEOMETRY = 9
"""Floats per slot: overlap, normal force, normal (3), anchor (3), holder."""
SPRING = 3
"""Floats of a slot's tangential spring (m, world frame)."""
POSE = 12
"""Floats of a node cache's pose: a rotation matrix (9, row-major) and a translation (3)."""

Bodies = namedtuple("Bodies", "x v q L F T omega")
Bodies.__doc__ = """What the integrator advances, world frame unless noted: x (N, 3) m the centroids,
v (N, 3) m/s, q (N, 4) unit quaternions (w, x, y, z) body -> world, L (N, 3) kg m^2/s the angular
momentum in the body frame, F (N, 3) N and T (N, 3) N m the last forces and torques, omega (N, 3)
rad/s the world angular velocity (from q and L)."""

ParticleTable = namedtuple("ParticleTable", "template mass inertia radius bound")
ParticleTable.__doc__ = """Per-particle constants: template (N,) int64 index into the templates,
mass (N,) kg, inertia (N, 3) kg m^2 principal moments, radius (N,) m volume-equivalent,
bound (N,) m bounding radius."""

Templates = namedtuple("Templates", "is_sphere radius grid_offset grid_dims grid_origin grid_spacing grid_values "
                                    "node_offset nodes node_normals link bins bin_axis bin_angle bin_nodes "
                                    "bin_centre bin_radius lipschitz")
Templates.__doc__ = """The template table (``lsdem.templates.TemplateTable``): is_sphere (T,) bool,
radius (T,) m of an exact sphere; level sets: grid_offset (T,) into grid_values (flat), grid_dims
(T, 3), grid_origin (T, 3) m, grid_spacing (T,) m, lipschitz (T,) bound of the interpolated phi;
surface nodes: node_offset (T + 1,) into nodes (., 3) m and node_normals (., 3), link (T,) m the
patch grouping distance; direction bins: bins (T + 1,) into the bins, bin_axis (., 3),
bin_angle (., 3), bin_nodes (. + 1,) into the nodes, bin_centre (., 3) m, bin_radius (.,) m."""

World = namedtuple("World", "dt gravity omega_drum material walls")
World.__doc__ = """What one loop call holds fixed: dt (s), gravity (3,) m/s^2, omega_drum (rad/s)
about z, material (6,) the law's parameters (forces.E_STAR ...), walls (W, 8) rows (kernels.walls)."""

PairContacts = namedtuple("PairContacts", "pairs count geometry spring cache_pose cache_nodes cache_count "
                                          "incidence_offset incidence_index incidence_side force torque reference")
PairContacts.__doc__ = """The Verlet pair list and what is kept per pair: pairs (P, 2) int64 (i < j,
sorted); contact slots count (P,), geometry (P, MAX, contacts.GEOMETRY), spring (P, MAX, 3) m;
node caches (narrowphase.levelset_pair_cached) cache_pose (P, 12), cache_nodes (P, CACHE_NODES)
int16, cache_count (P,) (0 rows with exact spheres alone); incidence (cells.pair_incidence):
incidence_offset (N + 1,), incidence_index and incidence_side (2 P,); the pair results force
(P, 3) N on i and torque (P, 2, 3) N m on i and j; reference (N, 3) m the positions at the list's
build (a particle that moved skin/2 from it triggers a rebuild)."""

WallContacts = namedtuple("WallContacts", "count geometry spring cache_pose cache_nodes cache_count")
WallContacts.__doc__ = """Contact slots per particle and wall: count (N, W), geometry (N, W, MAX,
contacts.GEOMETRY), spring (N, W, MAX, 3) m; node caches (walls.wall_contacts_cached)
cache_pose (N, W, 12), cache_nodes (N, W, CACHE_NODES) int16, cache_count (N, W)."""

Scratch = namedtuple("Scratch", "hit_index hit_depth hit_gradient hit_point parent label patch deepest fit "
                                "contact_delta contact_normal contact_point contact_force contact_torque "
                                "old_anchor old_spring used accumulate wall_axis")
Scratch.__doc__ = """Per-thread contact scratch, a block of R rows (the contact capacity) per thread
along the first axis (H, ...): the recorded nodes of one contact search hit_index (H, R) int64,
hit_depth (H, R) phi, hit_gradient (H, R, 6) the partner's grad(phi) and minus the node's normal,
hit_point (H, R, 3); patch grouping parent, label, patch (H, R) int64, deepest (H, MAX) int64;
fit (H, narrowphase.fit_scratch(R)) the fit's work space, d delta / d d_a and the window's rows; the contacts found
contact_delta (H, MAX), contact_normal, contact_point, contact_force, contact_torque (H, MAX, 3);
the law's copies of the old slots old_anchor, old_spring (H, MAX, 3), used (H, MAX) bool;
accumulate (H, 3, 3) a contact's force on n and torques on n and g; wall_axis (H, 3) a wall's
angular velocity."""

Work = namedtuple("Work", "hit_index hit_depth hit_gradient hit_point parent label patch deepest fit "
                          "contact_delta contact_normal contact_point contact_force contact_torque")
Work.__doc__ = """One thread's block of the contact scratch that a contact search uses (the first fields
of Scratch, one row of each: R rows of recorded nodes hit_index (R,) ... hit_point (R, 3); the
grouping's parent, label, patch (R,), deepest (MAX,); fit (narrowphase.fit_scratch(R),); the contacts found
contact_delta (MAX,), contact_normal ... contact_torque (MAX, 3))."""

Grid = namedtuple("Grid", "is_sphere sphere_radius lipschitz values offset nx ny nz origin spacing bound")
Grid.__doc__ = """The grid holder of a contact search: is_sphere (an exact sphere of sphere_radius, m:
phi analytic) or its level set, values (flat) from offset, nx * ny * nz points from origin (3,) m
spacing (m) apart, lipschitz the bound of its interpolated phi; bound (m) its bounding radius."""

NodeSet = namedtuple("NodeSet", "nodes normals bin_lo bin_hi bin_axis bin_angle bin_nodes bin_centre bin_radius link")
NodeSet.__doc__ = """The node holder's surface nodes: nodes (., 3) m and normals (., 3) of every template,
of which its direction bins bin_lo to bin_hi - 1 (bin_nodes (. + 1,) into the nodes; bin_axis,
bin_angle, bin_centre (., 3), bin_radius (.,)); link (m) its patch grouping distance."""

NodeCache = namedtuple("NodeCache", "pose nodes count")
NodeCache.__doc__ = """One pair's (or particle and wall's) node cache: pose (POSE,), the candidate nodes
(CACHE_NODES,) int16 from the template's first node and their count (1,) (-1: too many)."""

Lanes = namedtuple("Lanes", "pairs particles")
Lanes.__doc__ = """The force pass's blocks (step.lane_splits): lane l does pairs pairs[l] to
pairs[l + 1] and particles particles[l] to particles[l + 1], each (lanes + 1,) int64."""
