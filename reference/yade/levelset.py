"""YADE 2023.02a level-set deck (``--engine yade --model levelset``): every particle a YADE level-set body.

Written for cases with axis-aligned plane walls or a drum, and any star-shaped template:

* **Sphere templates** (``shape = "sphere"``, or a shape whose surface is a sphere, e.g. an
  ellipsoid spec with equal semi-axes, which lsdem runs on its level-set path) become
  ``levelSetBody("sphere", center, radius, spacing, nSurfNodes, nodesPath=2)``: YADE's own grid
  and nodes, the same surface-node count as the case's ``[levelset] nodes`` (YADE's spiral path
  takes any count) and a grid spacing of d / ``[levelset] cells_per_diameter``, d the equivalent
  diameter (YADE's mass and inertia from its grid differ from lsdem's by ~0.03 %).
* **Any other template** (ellipsoids, SH particles) becomes a ``LevelSet`` built from lsdem's own
  template data, written to levelset_templates.npz: its signed-distance grid as YADE's
  ``distField`` on a ``RegularGrid`` (``min`` = the grid origin, ``spacing``, ``nGP`` = (nx, ny, nz);
  lsdem's C-order ``values[i, j, k]`` is YADE's ``distField[i][j][k]`` at ``gridPoint(i, j, k)``, the
  same trilinear interpolant) and its surface nodes as ``surfNodes`` (given before YADE's
  ``init()``, so YADE ray-traces none of its own: same count, same body-frame positions). lsdem's
  body frame (principal frame, centroid at the origin, metres) is YADE's local frame, so the
  body's ``state.ori`` is lsdem's quaternion (body -> world) and ``aspherical`` is set (YADE
  integrates the rotation with the principal moments; the initial spin enters as ``angMom``).
  YADE's voxel volume and inertia of that grid differ from lsdem's by ~0.1-0.2 %; they are
  written to dumps/shapes.json (below) and then replaced by lsdem's.

Every body gets lsdem's mass and principal inertia. Contacts (ENGINES.md):
``Ig2_LevelSet_LevelSet_ScGeom`` (YADE tests the smaller body's nodes, by YADE's voxel volume,
against the larger's grid -- one direction, as lsdem does by bounding radius -- and makes one
contact point, the deepest node, where lsdem fits the overlap of the surfaces over the patch,
lsdem.kernels.narrowphase) and
``Ig2_Wall_LevelSet_ScGeom`` against ``Wall`` bodies; under Table 1's law (the default) with the
Hertz-Mindlin law and the sphere decks' material mapping (reference.mapping.yade_mapping). A level-set body at a ``Wall`` has
refR1 = refR2 = rho, rho the distance from its centre to the contact node (R* = rho/2; for a
sphere rho = r, measured), so the ``Wall`` material of the mapping restores lsdem's wall stiffness
for spheres; for other shapes YADE's R* follows rho where lsdem's is the equivalent radius
(e.g. an ellipsoid 2.5 x 2.5 x 5 mm lying flat: YADE's wall stiffness is sqrt(2.5 / 3.15) = 0.89
of lsdem's). Between two bodies YADE's R* likewise comes from the two centre-to-contact distances,
lsdem's from the equivalent radii. The collider needs ``verletDist = 0``.

**The drum** (YADE has no facet-level-set contact, ENGINES.md) is one non-dynamic ``LevelSet`` body
whose distance field is a hollow cylinder: phi = max(R - r, r - (R + wall)) on a grid of spacing
R / DRUM_CELLS_PER_RADIUS (the trilinear error of a cylinder's distance is ~h^2 / (8 R), 1.6 um
for R = 45 mm) that spans the drum's length and two spacings beyond, with the drum's centre as its
origin; its end plates are two ``Wall`` bodies at z = -+L/2. A ``RotationEngine`` turns the three
about +z through the origin from the start of rotation. YADE tests the particles' nodes (the smaller
bodies') against the drum's grid and every particle is a potential contact of the drum each step:
that costs ~0.4 us per node per step, so keep such decks to a few hundred nodes per particle.
YADE's R* at the drum is rho rho_d / (rho + rho_d), rho_d ~ R the distance from the drum's centre to
the contact; the drum's material (reference.mapping.yade_wall_material with R* / r = R / (R + r),
r the mean equivalent radius) restores lsdem's drum stiffness (R* = r) for spheres.

**The contact law** follows the case's ``[material] law`` (reference.yade.pieces.LAW_FUNCTORS):

* ``"hertz-mindlin"`` (Table 1, the default): ``FrictMat`` with ``Ip2_FrictMat_FrictMat_MindlinPhys``
  and ``Law2_ScGeom_MindlinPhys_Mindlin``, as above; these decks are what they were before the
  law became a choice, byte for byte.
* ``"linear"``: ``ViscElMat`` with ``Ip2_ViscElMat_ViscElMat_ViscElPhys`` and
  ``Law2_ScGeom_ViscElPhys_Basic`` (reference.mapping.yade_linear_mapping). ViscElPhys, not
  ``FrictPhys`` + ``Law2_ScGeom_FrictPhys_CundallStrack``, because lsdem's linear law has a
  viscous dashpot (damping_ratio) in each direction and CundallStrack has none (YADE damps
  CundallStrack only through NewtonIntegrator's non-viscous damping of every body's motion, which
  is not a contact law); at zeta = zeta_t = 0 the two are the same law. The stiffness and the
  dashpots are given per material (kn, ks, cn, cs, N/m and N s/m), so that YADE derives nothing:
  its own k_n from young would use its refR radii (for level-set bodies the distance from the
  centre to the contact node, at a Wall that length twice) where lsdem uses the volume-equivalent
  radii, and its en mode takes a Wall's mass as the particle's (m* = m/2 where lsdem has m). A
  contact's value is the series sum of its two materials', so the particles carry twice lsdem's
  pair values and the walls (and the drum) the value that puts lsdem's wall contact in series
  with them. That needs one particle mass (c = 2 zeta sqrt(k m*)): the deck refuses a linear-law
  case of several sizes. Left different: ViscElPhys's Coulomb cap is tan(phi) times the total
  (damped) normal force, lsdem's mu k_n d; YADE has no constant rolling torque for this law
  (mR = 0, a warning when rolling_friction > 0).

Not written: walls that are not axis-aligned planes.

Files: script.py; particles.txt (x y z r vx vy vz wx wy wz qw qx qy qz mass Ixx Iyy Izz, r the
volume-equivalent radius); levelset_templates.npz (``template`` (N,) each particle's template
index; for each grid template k: ``t<k>_values`` (nx, ny, nz) m, ``t<k>_origin`` (3,) m,
``t<k>_spacing`` m, ``t<k>_nodes`` (K, 3) m, ``t<k>_probe`` (P, 3) m, points where the script samples
YADE's ``distance``). The script writes dumps/frames.txt and dumps/start.txt like the sphere
deck (reference.dumps.read_yade) and dumps/shapes.json: for the first body of each grid
template what YADE built (voxel volume, centre, geometric inertia, mass, inertia, aspherical,
orientation, its surfNodes and ``distance`` at the probe points), for the tests to compare with
lsdem's template. After the level-set set-up the script is the text reference.yade.pieces
shares with the sphere deck (engines, frame writer, run protocol).
"""

from pathlib import Path
from string import Template

import numpy as np
from shtools import atomic

from .. import geometry, mapping as maps
from . import pieces
from ..deck import axis_plane, schedule, write_deck_json, write_particles
from ..dumps import YADE_MAGIC
from ..errors import ReferenceError

FILES = {"input": "script.py", "data": "particles.txt", "templates": "levelset_templates.npz",
         "frames": "dumps/frames.txt", "start": "dumps/start.txt", "shapes": "dumps/shapes.json", "log": "stdout.log"}
SPHERE_TOLERANCE = 1e-6  # relative spread of the drawing mesh's vertex radii of a sphere template
NODES_PATH = 2  # YADE's spiral node path (sphere bodies; recorded on grid bodies, whose nodes are lsdem's)
PROBE_POINTS = 24  # points per grid template where the script samples YADE's distance (dumps/shapes.json)
DRUM_CELLS_PER_RADIUS = 60  # drum grid spacing R / 60
DRUM_WALL_CELLS = 3  # the hollow cylinder's wall thickness, in grid spacings
DRUM_NODE_COUNT = 64  # nodes on each of the drum's two rims (YADE never tests them: the drum is the larger body)


def sphere_radius(template):
    """The radius of a template whose surface is a sphere about its origin, else None."""
    if template.is_sphere:
        return float(template.equivalent_radius)
    radii = np.linalg.norm(np.asarray(template.vertices, float), axis=1)
    r = float(template.equivalent_radius)
    if len(radii) and float(np.max(np.abs(radii - r))) <= SPHERE_TOLERANCE * r:
        return r
    return None


def body_kind(template):
    """How a template is written: "sphere" (YADE's own levelSetBody sphere) or "grid" (lsdem's grid and nodes)."""
    return "sphere" if sphere_radius(template) is not None else "grid"


def check(case, packing):
    """ReferenceError (one line) for what this deck cannot write."""
    for k, template in enumerate(packing.templates):
        if body_kind(template) == "grid":
            _check_grid(k, template)


def _check_grid(k, template):
    """What YADE's LevelSet needs of lsdem's grid and nodes (one-line errors naming the template)."""
    name = f"--engine yade --model levelset: template {k} ({template.name})"
    values = np.asarray(template.grid.values)
    if values.ndim != 3 or min(values.shape) < 2:
        raise ReferenceError(f"{name}: grid.values has shape {values.shape}; YADE's distField needs (nx, ny, nz), "
                             "each >= 2")
    if not np.all(np.isfinite(values)):
        raise ReferenceError(f"{name}: grid.values holds non-finite values; YADE's distField needs finite distances")
    nodes = np.asarray(template.nodes, float)
    if nodes.ndim != 2 or nodes.shape[1] != 3 or len(nodes) < 4:
        raise ReferenceError(f"{name}: {len(nodes)} surface nodes; YADE's surfNodes needs at least 4")
    low = np.asarray(template.grid.origin, float)
    high = low + template.grid.spacing * (np.array(values.shape) - 1)
    if np.any(nodes <= low) or np.any(nodes >= high):
        raise ReferenceError(f"{name}: surface nodes reach outside the grid [{low.tolist()}, {high.tolist()}] m; "
                             "YADE samples the partner's grid at them")
    phi = template.grid.interpolate(np.zeros((1, 3)))[0][0]
    if not phi < 0:
        raise ReferenceError(f"{name}: phi at the body origin is {phi:.3g} m, not inside; YADE's local frame is "
                             "centred on the body")


def linear_particle(packing):
    """(mass kg, radius m) of the particles of a linear-law deck, which must all have one of each:
    ViscElMat's kn, ks, cn, cs are per material, and c = 2 zeta sqrt(k m*) needs one m* per
    contact type (reference.mapping.yade_linear_mapping). ReferenceError (one line) otherwise."""
    mass, radius = np.asarray(packing.mass, float), np.asarray(packing.radius, float)
    for name, values in (("mass", mass), ("volume-equivalent radius", radius)):
        if float(np.ptp(values)) > 1e-12 * float(np.max(values)):
            raise ReferenceError(f'--engine yade --model levelset with [material] law = "linear": the particles\' '
                                 f"{name} ranges over {values.min():.6g}..{values.max():.6g}; the deck's ViscElMat "
                                 "stiffness and dashpots are per material, so it needs one particle size")
    return float(mass[0]), float(radius[0])


def _linear_materials(mapping):
    """The particles' and the walls' ViscElMat keywords of a linear-law mapping."""
    v = mapping.values
    common = {"density": v["density"], "frictionAngle": v["friction_angle"]}
    return {**v["particle_material"], **common}, {**v["wall_material"], **common}


def write(case, out, packing, records, command_line=""):
    """Write the YADE level-set deck for ``case`` into ``out`` (a prepared folder); returns deck.json's dict."""
    check(case, packing)
    out = Path(out)
    dt = packing.dt
    steps = schedule(case, dt)
    linear = case.material.law == "linear"
    pieces.law_functors(case.material.law)
    if linear:
        mass, radius = linear_particle(packing)
        mapping = maps.yade_linear_mapping(case, dt, mass, radius)
    else:
        mapping = maps.yade_mapping(case, dt, wall_kind="wall", inertia=float(packing.inertia.min()))
    v = mapping.values
    planes = [axis_plane(w, k) for k, w in enumerate(case.walls)]
    drum = drum_grid(case.drum) if case.drum is not None else None
    if linear:
        particle_material, wall_material = _linear_materials(mapping)
        drum_material = None if drum is None else wall_material
        law_constants = {}
        if drum is not None:
            mapping.add("drum material (level-set body)", "a wall: k_n, k_s, c_n, c_s of the wall row",
                        "drum ViscElMat kn, ks, cn, cs", [wall_material[k] for k in ("kn", "ks", "cn", "cs")],
                        "the Wall material: YADE reads no radius or mass for these contacts")
    elif drum is not None:
        r_mean = float(np.mean(packing.radius))
        drum_young, drum_poisson = maps.yade_wall_material(case.material.youngs_modulus, case.material.poisson_ratio,
                                                          case.drum.radius / (case.drum.radius + r_mean))
        mapping.add("drum material (level-set body)", f"E = {case.material.youngs_modulus:.4g}, "
                    f"nu = {case.material.poisson_ratio}", "drum FrictMat young, poisson", [drum_young, drum_poisson],
                    f"YADE's R* = R r / (R + r) at the drum (r = {r_mean:.4g} m, R = {case.drum.radius} m); "
                    "k_no and k_so match lsdem's R* = r")
    if not linear:
        particle_material = {"young": v["youngs_modulus"], "poisson": v["poisson_ratio"], "density": v["density"],
                             "frictionAngle": v["friction_angle"]}
        wall_material = {"young": v["wall_young"], "poisson": v["wall_poisson"], "density": v["density"],
                         "frictionAngle": v["friction_angle"]}
        drum_material = None if drum is None else {"young": drum_young, "poisson": drum_poisson,
                                                   "density": v["density"], "frictionAngle": v["friction_angle"]}
        law_constants = {"BETAN": v["betan"], "BETAS": v["betas"], "ETA": v["eta"], "KROT": v.get("krot", 0.0)}
    exact = [bool(t.is_sphere) for t in packing.templates]
    kinds = [body_kind(t) for t in packing.templates]
    used = sorted({int(t) for t in packing.template})
    diameters = sorted({round(2.0 * float(packing.templates[t].equivalent_radius), 15) for t in used
                        if kinds[t] == "sphere"})
    cells = int(case.levelset.cells_per_diameter)
    nodes = int(case.levelset.nodes)
    _write_particles_txt(out / FILES["data"], packing)
    described = _write_templates(out / FILES["templates"], packing, kinds, drum)
    constants = {
        "N": packing.count, "DT": dt, "SETTLE_STEPS": steps["settle_steps"],
        "ROTATION_STEPS": steps["rotation_steps"], "FRAME_EVERY": steps["frame_every"],
        "SETTLE_MODE": case.time.settle_mode, "SETTLE_ENERGY": case.time.settle_energy,
        "GRAVITY": list(case.time.gravity), "PLANES": planes,
        "DRUM": None if drum is None else {"radius": case.drum.radius, "length": case.drum.length,
                                           "omega": case.drum.omega},
        "DRUM_MATERIAL": drum_material,
        "NODES": nodes, "CELLS_PER_DIAMETER": cells, "NODES_PATH": NODES_PATH, "KINDS": kinds,
        "PARTICLE_MATERIAL": particle_material, "WALL_MATERIAL": wall_material, **law_constants,
        "TEMPLATES": FILES["templates"], "FRAMES": FILES["frames"], "START": FILES["start"],
        "SHAPES": FILES["shapes"], "MAGIC": YADE_MAGIC,
    }
    counts = np.bincount(packing.template, minlength=len(kinds))
    n_spheres = int(sum(counts[t] for t in range(len(kinds)) if kinds[t] == "sphere"))
    lines = ["# YADE 2023.02a level-set script written by `lsdem reference deck` (reference/yade/levelset.py)",
             "# run: yade -n -x script.py   (in this folder; -jN for N OpenMP threads)",
             f"# case: {case.source} (resolved copy: case.toml), seed {case.seed}, model levelset",
             f"# command: {command_line}" if command_line else "#"]
    if n_spheres:
        lines.append(f"# {n_spheres} level-set spheres (levelSetBody 'sphere', {nodes} surface nodes on the spiral "
                     f"path, grid spacing d/{cells}; d = {', '.join(f'{d:.6g}' for d in diameters)} m)")
    for item in described:
        lines.append(f"# {int(counts[item['index']])} level-set bodies of template {item['index']} ({item['name']}): "
                     f"lsdem's grid {'x'.join(str(s) for s in item['grid_shape'])} at spacing "
                     f"{item['spacing']:.6g} m as distField, its {item['nodes']} surface nodes as surfNodes")
    lines += ["# lsdem's initial packing in particles.txt (template of each particle in " + FILES["templates"]
              + "), lsdem's mass and inertia",
              "# lsdem runs these particles " + ("as exact spheres (shape = \"sphere\")" if all(exact) else
                                                 "on its level-set path" if not any(exact) else
                                                 "partly as exact spheres, partly on its level-set path"),
              f"# time step {dt:.6g} s = {dt / packing.t_rayleigh:.3f} Rayleigh time, "
              + (f"1/{_linear_contact_time(case, v) / dt:.1f} of the linear law's pair contact time"
                 if linear else f"1/{packing.t_hertz / dt:.1f} Hertz time") + " (lsdem's choice for the case)",
              f"# protocol: settle {steps['settle_steps']} steps ({case.time.settle_mode} mode), then "
              f"{steps['rotation_steps']} steps more; a frame every {steps['frame_every']} steps", "#"]
    if drum is not None:
        lines.append(f"# drum: a non-dynamic LevelSet body, the hollow cylinder R = {case.drum.radius} m "
                     f"(wall {drum['wall']:.4g} m) on a {'x'.join(str(n) for n in drum['values'].shape)} grid at "
                     f"spacing {drum['spacing']:.4g} m, and Wall end plates at z = -+{0.5 * case.drum.length:.6g} m, "
                     f"turned by a RotationEngine at {case.drum.omega:.6g} rad/s ({case.drum.rpm} rpm) about +z")
        lines.append(f"# cost: every particle's nodes are tested against the drum grid each step "
                     f"({packing.count} x {nodes} nodes)")
    lines += mapping.header("#")
    if linear:
        lines += ["# Walls: axis-aligned `Wall` bodies of the Wall material above: its kn, ks, cn, cs in series with "
                  "the particles' are lsdem's wall contact (YADE reads no radius or mass for these contacts).",
                  "# Normal law: linear spring-dashpot, clipped at zero; Coulomb friction on an incremental shear "
                  "spring (Law2_ScGeom_ViscElPhys_Basic)."]
    else:
        lines += ["# Walls: axis-aligned `Wall` bodies; a level-set body at a Wall has R* = rho/2, rho its centre-to-"
                  "contact-node distance (r for a sphere, as a sphere has), hence the Wall material above.",
                  "# Normal law: Hertz with viscous damping, clipped at zero (Law2_ScGeom_MindlinPhys_Mindlin)."]
    body = script_body(case.material.law) if linear else SCRIPT
    geometry.atomic_write(out / FILES["input"], pieces.script_text(lines, constants, body))
    record = {"engine": "yade", "model": "levelset", "case": "case.toml", "case_source": str(case.source),
              "n_particles": packing.count, "dt": dt, **steps, "settle_mode": case.time.settle_mode,
              "settle_energy": case.time.settle_energy, "planes": planes, "files": FILES,
              "drum": None if drum is None else {"radius": case.drum.radius, "length": case.drum.length,
                                                 "rpm": case.drum.rpm, "omega": case.drum.omega,
                                                 "body": "levelset", "grid_shape": list(drum["values"].shape),
                                                 "spacing": drum["spacing"], "wall": drum["wall"]},
              "levelset": {"nodes": nodes, "cells_per_diameter": cells, "nodes_path": NODES_PATH,
                           "lsdem_exact_spheres": all(exact)},
              "levelset_templates": [{"index": k, "name": t.name, "body": kinds[k], "count": int(counts[k])}
                                     | (next((d for d in described if d["index"] == k), {}))
                                     for k, t in enumerate(packing.templates)],
              "mapping": mapping.to_dict(), "command_line": command_line}
    write_particles(out / "particles.npz", packing, records)
    write_deck_json(out, record)
    return record


def _linear_contact_time(case, values):
    """Duration (s) of a head-on pair impact under the case's linear law (lsdem.laws' clipped closed form)."""
    from lsdem.laws import linear_contact_time_clipped

    pair = values["pair"]
    return linear_contact_time_clipped(pair["k_n"], pair["m_star"], case.material.contact_law().damping_ratio)


def probe_points(template, count=PROBE_POINTS, seed=0):
    """(count, 3) body-frame points where YADE's distance is compared with lsdem's phi: the
    origin, nodes pulled in to 0.5 and 0.97 and pushed out to 1.03 of their radius, and
    seeded points inside the grid (one spacing clear of its faces)."""
    nodes = np.asarray(template.nodes, float)
    pick = nodes[np.linspace(0, len(nodes) - 1, max(1, (count - 1) // 4), dtype=np.int64)]
    rng = np.random.default_rng(seed)
    low = np.asarray(template.grid.origin, float) + template.grid.spacing
    high = np.asarray(template.grid.origin, float) + template.grid.spacing * (np.array(template.grid.shape) - 2)
    inside = low + (high - low) * rng.random((count - 1 - 3 * len(pick), 3))
    return np.concatenate([np.zeros((1, 3)), 0.5 * pick, 0.97 * pick, 1.03 * pick, inside])


def drum_grid(drum):
    """The drum as a level-set body: a dict of values (nx, ny, nz) m, origin (3,) m, spacing m,
    wall (thickness, m), nodes (2 DRUM_NODE_COUNT, 3) m on its rims and probe points (P, 3) m.

    phi = max(R - r, r - (R + wall)), r the distance from the z axis: negative in the cylinder's
    wall, R - r inside the drum. The grid is centred on the drum and reaches two spacings past
    the wall and past the end plates."""
    radius, length = float(drum.radius), float(drum.length)
    spacing = radius / DRUM_CELLS_PER_RADIUS
    wall = DRUM_WALL_CELLS * spacing
    half_xy = radius + wall + 2.0 * spacing
    half_z = 0.5 * length + 2.0 * spacing
    nxy = int(np.ceil(2.0 * half_xy / spacing)) + 1
    nz = int(np.ceil(2.0 * half_z / spacing)) + 1
    origin = -0.5 * spacing * np.array([nxy - 1, nxy - 1, nz - 1], float)
    x = origin[0] + spacing * np.arange(nxy)
    z = origin[2] + spacing * np.arange(nz)
    r = np.hypot(x[:, None], x[None, :])[:, :, None] * np.ones(nz)
    values = np.maximum(radius - r, r - (radius + wall))
    angle = np.linspace(0.0, 2.0 * np.pi, DRUM_NODE_COUNT, endpoint=False)
    rim = np.column_stack([radius * np.cos(angle), radius * np.sin(angle), np.zeros(DRUM_NODE_COUNT)])
    nodes = np.concatenate([rim + [0.0, 0.0, -0.5 * length], rim + [0.0, 0.0, 0.5 * length]])
    rng = np.random.default_rng(0)
    probe_r = radius * rng.uniform(0.5, 1.0 + 0.5 * wall / radius, PROBE_POINTS)
    probe_a = rng.uniform(0.0, 2.0 * np.pi, PROBE_POINTS)
    probe = np.column_stack([probe_r * np.cos(probe_a), probe_r * np.sin(probe_a),
                             rng.uniform(-0.5 * length, 0.5 * length, PROBE_POINTS)])
    return {"values": values, "origin": origin, "spacing": spacing, "wall": wall, "nodes": nodes, "probe": probe}


def _write_templates(path, packing, kinds, drum=None):
    """levelset_templates.npz (atomically, with the drum's ``drum_*`` arrays when there is one);
    returns a description of each grid template."""
    arrays = {"template": np.asarray(packing.template, np.int64)}
    if drum is not None:
        for key in ("values", "origin", "spacing", "nodes", "probe"):
            arrays[f"drum_{key}"] = np.asarray(drum[key], float)
    described = []
    for k, template in enumerate(packing.templates):
        if kinds[k] != "grid":
            continue
        grid = template.grid
        arrays[f"t{k}_values"] = np.ascontiguousarray(grid.values, float)
        arrays[f"t{k}_origin"] = np.asarray(grid.origin, float)
        arrays[f"t{k}_spacing"] = np.array(float(grid.spacing))
        arrays[f"t{k}_nodes"] = np.asarray(template.nodes, float)
        arrays[f"t{k}_probe"] = probe_points(template)
        described.append({"index": k, "name": template.name, "grid_shape": list(grid.shape),
                          "grid_origin": np.asarray(grid.origin, float).tolist(), "spacing": float(grid.spacing),
                          "nodes": len(template.nodes), "volume": float(template.volume),
                          "principal_moments": np.asarray(template.principal_moments, float).tolist()})
    path = Path(path)
    with atomic.replacing(path, path.with_name(f".{path.name}.tmp.npz")) as tmp:
        np.savez(tmp, **arrays)
    return described


def _write_particles_txt(path, packing):
    data = np.column_stack([packing.position, packing.radius, packing.velocity, packing.angular_velocity,
                            packing.quaternion, packing.mass, packing.inertia])
    rows = ["# x y z r vx vy vz wx wy wz qw qx qy qz mass Ixx Iyy Izz (SI; lsdem's initial packing and constants, "
            "lsdem's particle order)"]
    rows += [" ".join(f"{value:.17g}" for value in row) for row in data]
    geometry.atomic_write(path, "\n".join(rows) + "\n")


_SETUP = Template(r'''# ---- the simulation ----
import json
import math
import time

import numpy as np
from yade import O, utils
from yade.minieigenHP import Quaternion, Vector3, Vector3i
from yade.wrapper import (Body, $material, ForceResetter, InsertionSortCollider, Bo1_LevelSet_Aabb, Bo1_Wall_Aabb,
                          InteractionLoop, Ig2_LevelSet_LevelSet_ScGeom, Ig2_Wall_LevelSet_ScGeom, LevelSet,
                          $physics_class, $law_class, NewtonIntegrator,
                          PyRunner, RegularGrid, RotationEngine)

data = np.loadtxt("particles.txt", ndmin=2)
assert data.shape == (N, 18), f"particles.txt holds {data.shape}, expected ({N}, 18)"
tables = np.load(TEMPLATES)
template_of = tables["template"]
assert template_of.shape == (N,), f"{TEMPLATES} holds {template_of.shape} template indices, expected {N}"
particle_mat = O.materials.append($material(label="particles", **PARTICLE_MATERIAL))
wall_mat = O.materials.append($material(label="walls", **WALL_MATERIAL))
GRIDS = {}  # template -> (distField as nested lists, RegularGrid arguments, surfNodes), built once


def grid_body(t, center):
    """A level-set body from lsdem's grid and surface nodes of template t (body frame = lsdem's principal frame)."""
    if t not in GRIDS:
        values = tables["t%d_values" % t]
        grid = dict(min=Vector3(*tables["t%d_origin" % t]), spacing=float(tables["t%d_spacing" % t]),
                    nGP=Vector3i(*values.shape))
        GRIDS[t] = (values.tolist(), grid, [Vector3(*p) for p in tables["t%d_nodes" % t]])
    field, grid, nodes = GRIDS[t]
    # surfNodes given here, before LevelSet.init() (called by volume()), so YADE ray-traces no nodes of its own
    shape = LevelSet(lsGrid=RegularGrid(**grid), distField=field, surfNodes=nodes, nSurfNodes=len(nodes),
                     nodesPath=NODES_PATH)
    body = Body()
    body.shape = shape
    utils._commonBodySetup(body, shape.volume(), shape.inertia(), particle_mat, pos=center)
    body.aspherical = True
    return body


for k, row in enumerate(data):
    r = float(row[3])
    t = int(template_of[k])
    if KINDS[t] == "sphere":
        body = utils.levelSetBody("sphere", center=Vector3(*row[0:3]), radius=r, spacing=2.0 * r / CELLS_PER_DIAMETER,
                                  nSurfNodes=NODES, nodesPath=NODES_PATH, material=particle_mat)
        body.state.ori = Quaternion(*row[10:14])
    else:
        body = grid_body(t, Vector3(*row[0:3]))
        body.state.ori = body.state.refOri = Quaternion(*row[10:14])  # lsdem's body -> world (w, x, y, z)
    body.state.vel = Vector3(*row[4:7])
    body.state.angVel = Vector3(*row[7:10])
    body.state.mass = float(row[14])
    body.state.inertia = Vector3(*row[15:18])
    if body.aspherical:  # YADE integrates the angular momentum (world frame) of aspherical bodies
        q, w = body.state.ori, body.state.angVel
        wb = q.conjugate() * w
        body.state.angMom = q * Vector3(row[15] * wb[0], row[16] * wb[1], row[17] * wb[2])
    assert O.bodies.append(body) == k  # YADE id k is lsdem's particle k


WALL_ID = {}  # YADE body id -> lsdem wall id (-1 the drum, -10-k plane k)
TURN_IDS = []
if DRUM is not None:
    drum_mat = O.materials.append($material(label="drum", **DRUM_MATERIAL))
    field = tables["drum_values"]
    shape = LevelSet(lsGrid=RegularGrid(min=Vector3(*tables["drum_origin"]), spacing=float(tables["drum_spacing"]),
                                        nGP=Vector3i(*field.shape)),
                     distField=field.tolist(), surfNodes=[Vector3(*p) for p in tables["drum_nodes"]],
                     nSurfNodes=len(tables["drum_nodes"]), nodesPath=NODES_PATH)
    body = Body()
    body.shape = shape
    utils._commonBodySetup(body, shape.volume(), shape.inertia(), drum_mat, pos=Vector3(0, 0, 0))
    body.dynamic = False
    DRUM_ID = O.bodies.append(body)
    WALL_ID[DRUM_ID] = -1
    TURN_IDS.append(DRUM_ID)
    for z, sense in ((-0.5 * DRUM["length"], 1), (0.5 * DRUM["length"], -1)):  # the end plates
        plate = O.bodies.append(utils.wall(z, 2, sense=sense, material=wall_mat))
        WALL_ID[plate] = -1
        TURN_IDS.append(plate)


def write_shapes():
    """dumps/shapes.json: what YADE built for the first body of each grid template (and the drum)."""
    shapes = {}
    if DRUM is not None:
        probe = tables["drum_probe"]
        drum = O.bodies[DRUM_ID].shape
        shapes["drum"] = {"body": DRUM_ID, "volume": drum.volume(), "grid_min": list(drum.lsGrid.min),
                          "grid_spacing": drum.lsGrid.spacing, "grid_nGP": list(drum.lsGrid.nGP),
                          "probe": probe.tolist(), "probe_distance": [drum.distance(Vector3(*p)) for p in probe]}
    for k in range(N):
        t = int(template_of[k])
        if KINDS[t] != "grid" or str(t) in shapes:
            continue
        b = O.bodies[k]
        s, st = b.shape, b.state
        q = st.ori
        probe = tables["t%d_probe" % t]
        shapes[str(t)] = {
            "body": k, "volume": s.volume(), "center": list(s.center()), "geometric_inertia": list(s.inertia()),
            "mass": st.mass, "inertia": list(st.inertia), "aspherical": bool(b.aspherical),
            "orientation": [q[3], q[0], q[1], q[2]], "grid_min": list(s.lsGrid.min), "grid_spacing": s.lsGrid.spacing,
            "grid_nGP": list(s.lsGrid.nGP), "surf_nodes": [list(p) for p in s.surfNodes],
            "probe": probe.tolist(), "probe_distance": [s.distance(Vector3(*p)) for p in probe]}
    with open(SHAPES, "w") as handle:
        json.dump(shapes, handle)


write_shapes()
OWNER = {k: k for k in range(N)}  # YADE body id -> lsdem's particle index (YADE id k is lsdem's particle k)
OMEGA = DRUM["omega"] if DRUM is not None else 0.0  # rad/s about +z, from the start of rotation
''')

_KINETIC_ENERGY = r'''def kinetic_energy():
    total = 0.0
    for k in range(N):
        st = O.bodies[k].state
        w = st.ori.conjugate() * st.angVel  # body frame, where st.inertia is diagonal
        total += 0.5 * st.mass * st.vel.squaredNorm() + 0.5 * (st.inertia[0] * w[0] ** 2 + st.inertia[1] * w[1] ** 2
                                                               + st.inertia[2] * w[2] ** 2)
    return total / N
'''  # per particle

_BANNER = r'''print("yade: %d level-set bodies (%d from lsdem's grids), dt = %.4g s, %d + %d steps"
      % (N, sum(KINDS[int(t)] == "grid" for t in template_of), DT, SETTLE_STEPS, ROTATION_STEPS), flush=True)'''



def script_body(law):
    """The script after its constants, with the material and functors of lsdem's ``law``
    (reference.yade.pieces.LAW_FUNCTORS)."""
    functors = pieces.law_functors(law)
    return (_SETUP.substitute(material=functors["material"], physics_class=functors["physics_class"],
                              law_class=functors["law_class"])
            + pieces.engines(law).substitute(
                bounds="Bo1_LevelSet_Aabb(), Bo1_Wall_Aabb()", collider_options=", verletDist=0",
                geometries="Ig2_LevelSet_LevelSet_ScGeom(), Ig2_Wall_LevelSet_ScGeom()", turned="TURN_IDS",
                turned_note="the drum and its end plates turn about +z (the sign of OMEGA gives the sense) from the "
                            "start of rotation")
            + "\n\n" + pieces.FRAME_WRITER.substitute(body="k", pose="")
            + "\n\n" + _KINETIC_ENERGY
            + "\n\n" + pieces.PROTOCOL.substitute(banner=_BANNER))


SCRIPT = script_body("hertz-mindlin")  # the default law's
