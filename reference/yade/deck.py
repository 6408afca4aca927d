"""YADE 2023.02a script for a case: the same drum, particles, material, fill and protocol.

Files written into DIR (besides deck.json, case.toml, particles.npz; see reference.deck):

    script.py       the commented script for ``yade -n -x script.py`` (YADE's own python, the
                    system python3, not the project's venv); every mapped value is a constant
                    at its top, with the mapping table in its header
    particles.txt   lsdem's initial packing: x y z r vx vy vz wx wy wz qw qx qy qz per particle
    drum.stl        the drum (cylinder + end discs in rings, reference.geometry) as facets,
                    turned by a RotationEngine once settled (end plates included: a spinning
                    ``Wall`` does not drag spheres, ENGINES.md)

Models: ``sphere`` (Hertz-Mindlin spheres), ``multisphere`` (one YADE clump per particle,
fitted by shtools.multisphere and written as clump_<k>.txt; members are placed at lsdem's
position and orientation; frames give the pose of lsdem's body frame, recovered from the
clump's state and the constant offset of YADE's principal frame found at creation). Plane walls of the case (axis-aligned) are
``Wall`` bodies with the ``Wall`` material of the mapping.

The script writes DIR/dumps/frames.txt (every frame_every steps) and
DIR/dumps/start.txt (the frame at which the drum starts turning) in the format
reference.dumps.read_yade reads, and prints its progress (flushed). The script's engines, frame
writer and run protocol are the text reference.yade.pieces shares with the level-set deck; this
module writes the set-up of spheres, clumps and the facet drum before them.
"""

import json
import math
from pathlib import Path

import numpy as np

from .. import geometry, mapping as maps
from ..deck import (CLUMP_DEFAULTS, axis_plane, clump_header, clump_record, fit_clumps, schedule, write_deck_json,
                    write_drum_mesh, write_particles)
from ..dumps import YADE_MAGIC
from ..errors import ReferenceError
from . import pieces

CLUMP_DISCRETIZATION = 30
FILES = {"input": "script.py", "data": "particles.txt", "mesh": "drum.stl", "frames": "dumps/frames.txt",
         "start": "dumps/start.txt", "log": "stdout.log"}


def write(case, out, model, packing, records, command_line="", spheres=CLUMP_DEFAULTS["spheres"],
          clump_method=CLUMP_DEFAULTS["method"]):
    """Write the YADE deck for ``case`` into ``out`` (a prepared folder). Returns deck.json's dict."""
    if model == "levelset":
        from .levelset import write as write_levelset

        return write_levelset(case, out, packing, records, command_line=command_line)
    out = Path(out)
    dt = packing.dt
    steps = schedule(case, dt)
    inertia = float(packing.inertia.min())
    mapping = maps.yade_mapping(case, dt, wall_kind="facet" if case.drum is not None else "wall", inertia=inertia)
    v = mapping.values
    r_min = float(packing.radius.min())
    fits = fit_clumps(packing, out, spheres, clump_method) if model == "multisphere" else None
    if fits is not None:
        r_min = min(float(np.min(f["radii"])) for f in fits)
    drum = write_drum_mesh(case, out / FILES["mesh"], r_min)
    planes = [axis_plane(w, k) for k, w in enumerate(case.walls)]
    _write_particles_txt(out / FILES["data"], packing)
    constants = {
        "N": packing.count, "DT": dt, "SETTLE_STEPS": steps["settle_steps"],
        "ROTATION_STEPS": steps["rotation_steps"], "FRAME_EVERY": steps["frame_every"],
        "SETTLE_MODE": case.time.settle_mode, "SETTLE_ENERGY": case.time.settle_energy,
        "OMEGA": drum["omega"] if drum else 0.0, "GRAVITY": list(case.time.gravity),
        "DRUM_STL": FILES["mesh"] if drum else None, "PLANES": planes,
        "PARTICLE_MATERIAL": {"young": v["youngs_modulus"], "poisson": v["poisson_ratio"], "density": v["density"],
                              "frictionAngle": v["friction_angle"]},
        "FACET_MATERIAL": {"young": v["facet_young"], "poisson": v["facet_poisson"], "density": v["density"],
                           "frictionAngle": v["friction_angle"]},
        "WALL_MATERIAL": {"young": v["wall_young"], "poisson": v["wall_poisson"], "density": v["density"],
                          "frictionAngle": v["friction_angle"]},
        "BETAN": v["betan"], "BETAS": v["betas"], "ETA": v["eta"], "KROT": v.get("krot", 0.0),
        "FRAMES": FILES["frames"], "START": FILES["start"], "MAGIC": YADE_MAGIC,
        "MODEL": model,
    }
    if fits is not None:
        constants.update({
            "CLUMPS": [np.column_stack([f["centers"], f["radii"]]).tolist() for f in fits],
            "DENSITY_SCALE": [f["density_scale"] for f in fits],
            "TEMPLATE": [int(t) for t in packing.template], "MASS": [float(m) for m in packing.mass],
            "DISCRETIZATION": CLUMP_DISCRETIZATION})
    lines = [f"# YADE 2023.02a script written by `lsdem reference deck` (reference/yade/deck.py)",
             f"# run: yade -n -x script.py   (in this folder; -jN for N OpenMP threads)",
             f"# case: {case.source} (resolved copy: case.toml), seed {case.seed}, model {model}",
             f"# command: {command_line}" if command_line else "#",
             f"# {packing.count} spheres (volume-equivalent radius), lsdem's seeded initial packing in particles.txt"
             if fits is None else
             f"# {packing.count} clumps (one per particle: clump_<k>.txt fitted to its template), at lsdem's seeded "
             "positions and orientations (particles.txt)",
             f"# time step {dt:.6g} s = {dt / packing.t_rayleigh:.3f} Rayleigh time, 1/{packing.t_hertz / dt:.1f} "
             "Hertz time (lsdem's choice for the case)",
             f"# protocol: settle {steps['settle_steps']} steps ({case.time.settle_mode} mode), then turn "
             f"{steps['rotation_steps']} steps; a frame every {steps['frame_every']} steps", "#"]
    if fits is not None:
        lines += clump_header(fits)
        lines += [f"# clumps: O.bodies.appendClumped(members, discretization={CLUMP_DISCRETIZATION}) (YADE integrates "
                  "the union on a grid), member density = density x density_scale; the clump's mass is then set to "
                  "the particle's and its inertia scaled by the same factor (YADE's principal frame kept)", "#"]
    lines += mapping.header("#")
    if drum:
        lines += [f"# drum: {drum['triangles']} facets, {drum['segments']} segments around, vertex radius "
                  f"{drum['polygon_radius']:.6g} m (area-equal polygon of R = {drum['radius']} m)"]
    lines += ["# Normal law: Hertz with viscous damping, clipped at zero (Law2_ScGeom_MindlinPhys_Mindlin) = lsdem's.",
              "# Tangential: Mindlin no-slip stiffness, linear up to mu F_n (Table 1 softens on the way)."]
    geometry.atomic_write(out / FILES["input"], pieces.script_text(lines, constants, SCRIPT))
    record = {"engine": "yade", "model": model, "case": "case.toml", "case_source": str(case.source),
              "n_particles": packing.count, "dt": dt, **steps, "settle_mode": case.time.settle_mode,
              "settle_energy": case.time.settle_energy, "drum": drum, "planes": planes, "files": FILES,
              "mapping": mapping.to_dict(), "command_line": command_line}
    if fits is not None:
        record["clumps"] = clump_record(fits)
    write_particles(out / "particles.npz", packing, records)
    write_deck_json(out, record)
    return record


def _write_particles_txt(path, packing):
    data = np.column_stack([packing.position, packing.radius, packing.velocity, packing.angular_velocity,
                            packing.quaternion])
    rows = ["# x y z r vx vy vz wx wy wz qw qx qy qz (SI; lsdem's initial packing, lsdem's particle order)"]
    rows += [" ".join(f"{value:.17g}" for value in row) for row in data]
    geometry.atomic_write(path, "\n".join(rows) + "\n")


_SETUP = r'''# ---- the simulation ----
import math
import time

import numpy as np
from yade import O, utils, ymport
from yade.wrapper import (FrictMat, ForceResetter, InsertionSortCollider, Bo1_Sphere_Aabb, Bo1_Facet_Aabb,
                          Bo1_Wall_Aabb, InteractionLoop, Ig2_Sphere_Sphere_ScGeom, Ig2_Facet_Sphere_ScGeom,
                          Ig2_Wall_Sphere_ScGeom, Ip2_FrictMat_FrictMat_MindlinPhys,
                          Law2_ScGeom_MindlinPhys_Mindlin, NewtonIntegrator, PyRunner, RotationEngine)

data = np.loadtxt("particles.txt", ndmin=2)
assert data.shape == (N, 14), f"particles.txt holds {data.shape}, expected ({N}, 14)"
particle_mat = O.materials.append(FrictMat(label="particles", **PARTICLE_MATERIAL))
facet_mat = O.materials.append(FrictMat(label="facets", **FACET_MATERIAL))
wall_mat = O.materials.append(FrictMat(label="walls", **WALL_MATERIAL))


def qmul(a, b):
    return (a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3], a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1], a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


def qconj(a):
    return (a[0], -a[1], -a[2], -a[3])


def qrot(a, v):
    r = qmul(qmul(a, (0.0, v[0], v[1], v[2])), qconj(a))
    return (r[1], r[2], r[3])


def qtuple(ori):
    axis, angle = ori.toAxisAngle()
    s = math.sin(0.5 * angle)
    return (math.cos(0.5 * angle), axis[0] * s, axis[1] * s, axis[2] * s)


PARTICLE_IDS = []  # YADE body id of lsdem's particle k (the sphere, or the clump)
OWNER = {}  # YADE body id (sphere or clump member) -> lsdem's particle index
OFFSET = []  # clumps: (lsdem's centre in YADE's clump frame, lsdem's body frame in YADE's clump frame)
if MODEL == "multisphere":
    clump_mats = [O.materials.append(FrictMat(label="clump%d" % t, **dict(PARTICLE_MATERIAL, density=PARTICLE_MATERIAL["density"] * s)))
                  for t, s in enumerate(DENSITY_SCALE)]
for k, row in enumerate(data):
    if MODEL != "multisphere":
        body = utils.sphere(tuple(row[0:3]), float(row[3]), material=particle_mat)
        body.state.vel = tuple(row[4:7])
        body.state.angVel = tuple(row[7:10])
        assert O.bodies.append(body) == k  # YADE id k is lsdem's particle k
        PARTICLE_IDS.append(k)
        OWNER[k] = k
        OFFSET.append(None)
        continue
    t = TEMPLATE[k]
    q0 = tuple(float(x) for x in row[10:14])
    norm = math.sqrt(sum(x * x for x in q0))
    q0 = tuple(x / norm for x in q0)
    members = []
    for x, y, z, r in CLUMPS[t]:
        c = qrot(q0, (x, y, z))
        members.append(utils.sphere((row[0] + c[0], row[1] + c[1], row[2] + c[2]), r, material=clump_mats[t]))
    cid, mids = O.bodies.appendClumped(members, discretization=DISCRETIZATION)
    st = O.bodies[cid].state
    yade_mass = st.mass
    factor = MASS[k] / yade_mass
    st.mass = MASS[k]
    st.inertia = st.inertia * factor
    qy = qtuple(st.ori)
    d = (row[0] - st.pos[0], row[1] - st.pos[1], row[2] - st.pos[2])
    OFFSET.append((qrot(qconj(qy), d), qmul(qconj(qy), q0)))
    st.vel = tuple(row[4:7])
    st.angVel = tuple(row[7:10])
    PARTICLE_IDS.append(cid)
    OWNER[cid] = k
    OWNER.update({m: k for m in mids})
    print("yade: clump %d: %d spheres, mass of the union (discretization %d, density x %.6g) %.10e kg, set to the "
          "particle's %.10e kg (ratio %.6f)" % (k, len(mids), DISCRETIZATION, DENSITY_SCALE[t], yade_mass, MASS[k],
                                                yade_mass / MASS[k]), flush=True)
WALL_ID = {}  # YADE body id -> lsdem wall id (-1 drum, -10-k plane k)
drum_ids = []
if DRUM_STL:
    drum_ids = O.bodies.append(ymport.stl(DRUM_STL, material=facet_mat))
    WALL_ID.update({i: -1 for i in drum_ids})
'''

_CLUMP_POSE = r'''        if OFFSET[k] is not None:  # a clump: lsdem's centre and body frame from YADE's clump frame
            d = qrot(q, OFFSET[k][0])
            p = (p[0] + d[0], p[1] + d[1], p[2] + d[2])
            v = (v[0] + w[1] * d[2] - w[2] * d[1], v[1] + w[2] * d[0] - w[0] * d[2], v[2] + w[0] * d[1] - w[1] * d[0])
            q = qmul(q, OFFSET[k][1])
'''  # write_frame: lsdem's centre and body frame of a clump from YADE's clump frame

_KINETIC_ENERGY = r'''def kinetic_energy():
    total = 0.0
    for k in range(N):
        st = O.bodies[PARTICLE_IDS[k]].state
        w = qrot(qconj(qtuple(st.ori)), st.angVel)  # body frame (clumps: YADE's principal frame)
        total += 0.5 * st.mass * st.vel.squaredNorm() + 0.5 * (st.inertia[0] * w[0] ** 2 + st.inertia[1] * w[1] ** 2
                                                               + st.inertia[2] * w[2] ** 2)
    return total / N
'''  # per particle, in the body frame (clumps: YADE's principal frame)

SCRIPT = (_SETUP
          + pieces.ENGINES.substitute(
              bounds="Bo1_Sphere_Aabb(), Bo1_Facet_Aabb(), Bo1_Wall_Aabb()", collider_options="",
              geometries="Ig2_Sphere_Sphere_ScGeom(), Ig2_Facet_Sphere_ScGeom(), Ig2_Wall_Sphere_ScGeom()",
              turned="drum_ids",
              turned_note="the drum's facets turn about +z (the sign of OMEGA gives the sense), from the start of rotation")
          + "\n\n" + pieces.FRAME_WRITER.substitute(body="PARTICLE_IDS[k]", pose=_CLUMP_POSE)
          + "\n\n" + _KINETIC_ENERGY
          + "\n\n" + pieces.PROTOCOL.substitute(
              banner='print("yade: %d particles, dt = %.4g s, %d + %d steps" % (N, DT, SETTLE_STEPS, ROTATION_STEPS), '
                     'flush=True)'))
