"""LIGGGHTS 3.8 input deck for a case: the same drum, particles, material, fill and protocol.

Files written into DIR (besides deck.json, case.toml, particles.npz; see reference.deck):

    in.liggghts      the commented input script (mapping table in its header)
    particles.data   read_data file: lsdem's initial packing (atom type 1), velocities
    drum.stl         the drum: cylinder + end discs in rings (reference.geometry), type 2,
                     turned by ``fix move/mesh ... rotate`` after settling (end plates included)

Dumps (every frame_every steps, in DIR/dumps): particles.dump (``dump custom``: id x y z
vx vy vz omegax omegay omegaz, sorted by id), contacts.dump (``compute pair/gran/local id
force_normal``), walls.dump (``compute wall/gran/local id force_normal``) and start.dump
(one snapshot when the drum starts turning: species are assigned from it).

Model ``multisphere``: no particles.data; each template's clump (shtools.multisphere.fit_clump,
``--spheres``/``--clump-method``) is written as clump_<k>.txt (shtools' clump file) and
clump_<k>.liggghts (plain x y z r for ``fix particletemplate/multisphere``, density x
density_scale, mass and inertia_tensor the particle's). Each particle is inserted by its own
``fix insert/pack`` (``insert_every once``, ``orientation constant`` lsdem's quaternion, lsdem's
velocities) into a 2e-7 m box about lsdem's position; ``fix multisphere`` integrates. The
insertions act during a first step, after which the step counter is reset to 0 (the clumps
start one step, dt, ahead of lsdem's packing). particles.dump/start.dump then hold the member
spheres (id mol x y z ...); reference.liggghts.parse recovers each clump's pose.

Plane walls of the case (axis-aligned only) become meshed rectangles (planeK.stl) spanning the box:
``compute wall/gran/local`` works with mesh walls only. The wall dump's mesh index m is the m-th
entry of deck.json's ``wall_ids`` (-1 the drum, -10-k the case's plane k, as in lsdem's trajectories).
"""

import math
from pathlib import Path

import numpy as np

from .. import geometry, mapping as maps
from ..deck import (CLUMP_DEFAULTS, axis_plane, clump_header, clump_record, fit_clumps, particle_extent, schedule,
                    write_deck_json, write_drum_mesh, write_particles)
from ..errors import ReferenceError

PARTICLE_COLUMNS = ("id", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz")
MS_PARTICLE_COLUMNS = ("id", "mol", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz")
CONTACT_COLUMNS = ("c_pairs[1]", "c_pairs[2]", "c_pairs[4]", "c_pairs[5]", "c_pairs[6]")
WALL_COLUMNS = tuple(f"c_wallforces[{k}]" for k in range(1, 7))
FILES = {"input": "in.liggghts", "data": "particles.data", "mesh": "drum.stl",
         "particles": "dumps/particles.dump", "contacts": "dumps/contacts.dump", "walls": "dumps/walls.dump",
         "start": "dumps/start.dump", "rotation": "dumps/rotation_start.txt", "log": "log.liggghts"}


def write(case, out, model, packing, records, command_line="", spheres=CLUMP_DEFAULTS["spheres"],
          clump_method=CLUMP_DEFAULTS["method"]):
    """Write the LIGGGHTS deck for ``case`` into ``out`` (a prepared folder). Returns deck.json's dict."""
    if model == "levelset":
        raise ReferenceError("--model levelset: LIGGGHTS has no level-set bodies (superquadrics are not compiled "
                             "into Debian's LIGGGHTS 3.8 either); use --engine yade, or --model sphere/multisphere")
    if model not in ("sphere", "multisphere"):
        raise ReferenceError(f"--model {model}: not available for LIGGGHTS in this build of the harness")
    out = Path(out)
    dt = packing.dt
    steps = schedule(case, dt)
    mapping = maps.liggghts_mapping(case, dt)
    v = mapping.values
    r_min = float(packing.radius.min())
    fits = None
    if model == "multisphere":
        fits = fit_clumps(packing, out, spheres, clump_method)
        for k, fit in enumerate(fits):
            name = f"clump_{k}.liggghts"
            geometry.atomic_write(out / name, "\n".join(" ".join(f"{x:.17g}" for x in row) for row in np.column_stack(
                [fit["centers"], fit["radii"]])) + "\n")
            fit["liggghts_file"] = name
        r_min = min(float(np.min(f["radii"])) for f in fits)
    low, high = particle_extent(packing, case)

    drum = write_drum_mesh(case, out / FILES["mesh"], r_min)

    files = dict(FILES)
    if fits is None:
        _write_data(out / FILES["data"], packing, low, high, case)
    else:
        del files["data"]

    lines = _header(case, model, packing, mapping, steps, command_line)
    if fits is not None:
        lines[3] = (f"# {packing.count} clumps (one per particle, fitted to its template: clump_<k>.txt), inserted "
                    "one by one at lsdem's seeded positions and orientations")
        lines[4:4] = clump_header(fits)
    lines += _script(case, packing, v, steps, low, high, drum, r_min, out, fits)
    wall_ids = ([-1] if drum is not None else []) + [-10 - k for k in range(len(case.walls))]
    geometry.atomic_write(out / FILES["input"], "\n".join(lines) + "\n")

    record = {"engine": "liggghts", "model": model, "case": "case.toml", "case_source": str(case.source),
              "n_particles": packing.count, "dt": dt, **steps, "settle_mode": case.time.settle_mode,
              "settle_energy": case.time.settle_energy, "drum": drum, "wall_ids": wall_ids, "files": files,
              "columns": {"particles": PARTICLE_COLUMNS if fits is None else MS_PARTICLE_COLUMNS,
                          "contacts": CONTACT_COLUMNS, "walls": WALL_COLUMNS},
              "mapping": mapping.to_dict(), "command_line": command_line}
    if fits is not None:
        record["clumps"] = clump_record(fits)
        record["n_atoms"] = int(sum(len(fits[t]["radii"]) for t in packing.template))
    write_particles(out / "particles.npz", packing, records)
    write_deck_json(out, record)
    return record


def _header(case, model, packing, mapping, steps, command_line):
    lines = ["# LIGGGHTS 3.8 input written by `lsdem reference deck` (reference/liggghts/deck.py)",
             f"# case: {case.source} (resolved copy: case.toml), seed {case.seed}, model {model}",
             f"# command: {command_line}" if command_line else "#",
             f"# {packing.count} spheres (volume-equivalent radius of each particle), lsdem's seeded initial packing "
             "in particles.data",
             f"# time step {packing.dt:.6g} s = {packing.dt / packing.t_rayleigh:.3f} Rayleigh time, 1/"
             f"{packing.t_hertz / packing.dt:.1f} Hertz time (lsdem's choice for the case)",
             f"# protocol: settle {steps['settle_steps']} steps ({case.time.settle_mode} mode), then turn "
             f"{steps['rotation_steps']} steps; a frame every {steps['frame_every']} steps",
             "#"]
    lines += mapping.header("#")
    lines += ["#", "# Normal law: hertz with limitForce on, i.e. Table 1's normal force clipped at zero (as lsdem).",
              "# Tangential: Mindlin no-slip stiffness 8 G* sqrt(R* d), linear in the tangential displacement up to",
              "# mu F_n (Table 1 softens as (1 - d_t/d_t,max)^1.5 on the way: a known model difference).", ""]
    return lines


def _script(case, packing, v, steps, low, high, drum, r_min, out, fits=None):
    g = np.asarray(case.time.gravity, float)
    e = v["restitution"]
    lines = [
        "atom_style granular",
        "atom_modify map array",
        "boundary f f f",
        "newton off",
        "communicate single vel yes",
        "units si",
        "processors * 1 1  # MPI ranks split along x",
        "",
        f"read_data {FILES['data']}" if fits is None else
        f"region domain block {low[0]:.12g} {high[0]:.12g} {low[1]:.12g} {high[1]:.12g} {low[2]:.12g} {high[2]:.12g} "
        "units box\ncreate_box 2 domain",
        # 0.1 of the particle's (not a clump member's) equivalent diameter: a member-sized skin
        # makes LIGGGHTS rebuild its particle and mesh neighbour lists every few steps (37 steps/s
        # for 200 ellipsoid clumps of 20 spheres in a turning drum; ~85 on a shared core and ~190
        # on a free one with this skin)
        f"neighbor {0.2 * float(packing.radius.min()):.6g} bin  # skin 0.1 d",
        "neigh_modify delay 0",
        "",
        "# materials: type 1 = particles, type 2 = walls (same material; see the mapping above)",
        f"fix m1 all property/global youngsModulus peratomtype {v['youngs_modulus']:.10g} {v['youngs_modulus']:.10g}",
        f"fix m2 all property/global poissonsRatio peratomtype {v['poisson_ratio']:.10g} {v['poisson_ratio']:.10g}",
        f"fix m3 all property/global coefficientRestitution peratomtypepair 2 {e:.10g} {e:.10g} {e:.10g} {e:.10g}",
        "fix m4 all property/global coefficientFriction peratomtypepair 2 "
        + " ".join([f"{v['friction']:.10g}"] * 4),
        "fix m5 all property/global coefficientRollingFriction peratomtypepair 2 "
        f"{v['rolling_pair']:.10g} {v['rolling_wall']:.10g} {v['rolling_wall']:.10g} {v['rolling_pair']:.10g}",
        "",
        "pair_style gran model hertz tangential history rolling_friction cdt limitForce on",
        "pair_coeff * *",
        f"timestep {packing.dt:.10g}",
    ]
    if np.linalg.norm(g) > 0:
        unit = g / np.linalg.norm(g)
        lines.append(f"fix gravi all gravity {np.linalg.norm(g):.10g} vector {unit[0]:.10g} {unit[1]:.10g} {unit[2]:.10g}")
    lines.append("")
    wall_model = "model hertz tangential history rolling_friction cdt"
    meshes = []
    if drum is not None:
        lines += [f"# the drum: {drum['triangles']} triangles, {drum['segments']} segments around, vertex radius "
                  f"{drum['polygon_radius']:.6g} m (area-equal polygon of R = {drum['radius']} m), end plates included",
                  f"fix drum all mesh/surface file {FILES['mesh']} type 2 curvature_tolerant yes"]
        meshes.append("drum")
    for k, wall in enumerate(case.walls):
        # compute wall/gran/local needs mesh walls: each plane is a meshed rectangle spanning the box
        axis, offset, sign = axis_plane(wall, k)
        vertices, faces = geometry.plane_mesh(axis, offset, sign, low, high, 20.0 * r_min)
        geometry.write_stl(out / f"plane{k}.stl", vertices, faces, name=f"plane{k}")
        lines.append(f"fix plane{k} all mesh/surface file plane{k}.stl type 2  # walls[{k}]: "
                     f"{'xyz'[axis]} = {offset:g}, particles on the {'+' if sign > 0 else '-'} side")
        meshes.append(f"plane{k}")
    if meshes:
        lines.append(f"fix walls all wall/gran {wall_model} mesh n_meshes {len(meshes)} meshes {' '.join(meshes)} "
                     "limitForce on")
    columns = PARTICLE_COLUMNS
    if fits is None:
        lines += ["", "fix integr all nve/sphere"]
    else:
        lines += [""] + _clump_lines(case, packing, fits)
        columns = MS_PARTICLE_COLUMNS
    lines += [
        "compute ket all ke",
        "compute ker all erotate/sphere",
        "variable kpp equal (c_ket+c_ker)/atoms",
        "variable st equal step",
        "thermo_style custom step atoms c_ket c_ker cpu",
        f"thermo {steps['frame_every']}",
        "thermo_modify lost error norm no",
        "",
        "# frames (same steps as lsdem's): particles, particle-particle and particle-wall normal forces",
        "compute pairs all pair/gran/local id force_normal",
    ]
    has_walls = bool(meshes)
    if has_walls:
        lines.append("compute wallforces all wall/gran/local id force_normal")
    fe = steps["frame_every"]
    integer = "%d %d" if fits is not None else "%d"
    lines += [f"dump dp all custom {fe} {FILES['particles']} {' '.join(columns)}",
              f"dump_modify dp sort id format \"{integer}" + " %.12e" * (len(columns) - len(integer.split())) + "\"",
              f"dump dc all local {fe} {FILES['contacts']} {' '.join(CONTACT_COLUMNS)}",
              "dump_modify dc format \"%.0f %.0f %.10e %.10e %.10e\""]
    if has_walls:
        lines += [f"dump dw all local {fe} {FILES['walls']} {' '.join(WALL_COLUMNS)}",
                  "dump_modify dw format \"%.0f %.0f %.0f %.10e %.10e %.10e\""]
    lines.append("")
    settle = steps["settle_steps"]
    if case.time.settle_mode == "energy":
        lines += [f"# settle until the kinetic energy per particle is below {case.time.settle_energy:g} J "
                  f"(checked every frame, as lsdem), at most {settle} steps",
                  "label settle",
                  f"run {fe}",
                  f"if \"${{kpp}} < {case.time.settle_energy:.10g} || ${{st}} >= {settle}\" then \"jump SELF settled\"",
                  "jump SELF settle",
                  "label settled"]
    elif settle > 0:
        lines += [f"# settle {case.time.settle} s", f"run {settle}"]
    lines += ["",
              "# the drum starts: a snapshot for the species (x < 0 blue), then turn",
              f"print \"${{st}}\" file {FILES['rotation']}",
              f"dump ds all custom 1 {FILES['start']} {' '.join(columns)}",
              f"dump_modify ds sort id format \"{integer}" + " %.12e" * (len(columns) - len(integer.split())) + "\"",
              "run 0",
              "undump ds"]
    if drum is not None and drum["rpm"] != 0:
        axis = 1 if drum["rpm"] > 0 else -1
        lines.append(f"fix turn all move/mesh mesh drum rotate origin 0. 0. 0. axis 0. 0. {axis}. "
                     f"period {60.0 / abs(drum['rpm']):.12g}  # {drum['rpm']} rpm about {'+' if axis > 0 else '-'}z")
    rotation = steps["rotation_steps"]
    if rotation > 0:
        lines.append(f"run {rotation}")
    return lines


def _primes(count, start=10007):
    """``count`` primes above ``start`` (LIGGGHTS' seeds must be primes > 10000)."""
    found, n = [], start
    while len(found) < count:
        if all(n % d for d in range(2, int(n ** 0.5) + 1)):
            found.append(n)
        n += 2
    return found


def _clump_lines(case, packing, fits):
    """Templates, distributions and one insertion per particle (at lsdem's pose), then fix multisphere."""
    density = case.material.density
    seeds = _primes(2 * len(fits) + 1)
    lines = ["# clumps: one particletemplate/multisphere per lsdem template; the material is density_scale times",
             "# denser (the union's mass is the particle's); mass and inertia_tensor are given as the particle's",
             "# (principal frame: the clump file's frame), so LIGGGHTS' Monte Carlo only places the centre of mass"]
    for k, fit in enumerate(fits):
        n_k = int(np.count_nonzero(packing.template == k))
        if n_k == 0:
            continue
        first = int(np.flatnonzero(packing.template == k)[0])
        mass, inertia = float(packing.mass[first]), packing.inertia[first]
        lines += [f"fix pts{k} all particletemplate/multisphere {seeds[2 * k]} atom_type 1 density constant "
                  f"{density * fit['density_scale']:.12g} nspheres {len(fit['radii'])} ntry 1000000 spheres file "
                  f"{fit['liggghts_file']} scale 1.0 type 1 mass {mass:.12g} inertia_tensor {inertia[0]:.12g} 0 0 "
                  f"{inertia[1]:.12g} 0 {inertia[2]:.12g} use_density",
                  f"fix pdd{k} all particledistribution/discrete {seeds[2 * k + 1]} 1 pts{k} 1.0"]
    half = 1e-7
    lines.append(f"# particle k is inserted alone into a {2 * half:g} m box about lsdem's position, with lsdem's "
                 "orientation (orientation constant) and velocities")
    for i in range(packing.count):
        x, q = packing.position[i], packing.quaternion[i]
        u, w = packing.velocity[i], packing.angular_velocity[i]
        lines.append(f"region r{i} block {x[0] - half:.12g} {x[0] + half:.12g} {x[1] - half:.12g} {x[1] + half:.12g} "
                     f"{x[2] - half:.12g} {x[2] + half:.12g} units box volume_limit 1e-30")
        extra = ""
        if np.any(u != 0):
            extra += f" vel constant {u[0]:.12g} {u[1]:.12g} {u[2]:.12g}"
        if np.any(w != 0):
            extra += f" omega constant {w[0]:.12g} {w[1]:.12g} {w[2]:.12g}"
        lines.append(f"fix ins{i} all insert/pack seed {seeds[-1]} distributiontemplate pdd{packing.template[i]} "
                     f"insert_every once overlapcheck no orientation constant {q[0]:.12g} {q[1]:.12g} {q[2]:.12g} "
                     f"{q[3]:.12g}{extra} all_in no particles_in_region 1 region r{i}")
    lines += ["fix integr all multisphere",
              "# the insertions act on the first step: take it, then count lsdem's steps from the clumps' start",
              "run 1",
              "reset_timestep 0"]
    lines += [f"unfix ins{i}" for i in range(packing.count)]
    return lines


def _write_data(path, packing, low, high, case):
    n = packing.count
    lines = ["LIGGGHTS data file written by lsdem reference deck (lsdem's initial packing)", "",
             f"{n} atoms", "2 atom types", "",
             f"{low[0]:.12g} {high[0]:.12g} xlo xhi", f"{low[1]:.12g} {high[1]:.12g} ylo yhi",
             f"{low[2]:.12g} {high[2]:.12g} zlo zhi", "", "Atoms", ""]
    density = case.material.density
    for k in range(n):
        x = packing.position[k]
        lines.append(f"{k + 1} 1 {2.0 * packing.radius[k]:.15g} {density:.15g} {x[0]:.15g} {x[1]:.15g} {x[2]:.15g}")
    if np.any(packing.velocity != 0) or np.any(packing.angular_velocity != 0):
        lines += ["", "Velocities", ""]
        for k in range(n):
            u, w = packing.velocity[k], packing.angular_velocity[k]
            lines.append(f"{k + 1} {u[0]:.15g} {u[1]:.15g} {u[2]:.15g} {w[0]:.15g} {w[1]:.15g} {w[2]:.15g}")
    geometry.atomic_write(path, "\n".join(lines) + "\n")
