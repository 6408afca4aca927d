"""YADE 2023.02a script for a case: the same drum, particles, material, fill and protocol.

Files written into DIR (besides deck.json, case.toml, particles.npz; see reference.deck):

    script.py       the commented script for ``yade -n -x script.py`` (YADE's own python, the
                    system python3, not the project's venv); every mapped value is a constant
                    at its top, with the mapping table in its header
    particles.txt   lsdem's initial packing: x y z r vx vy vz wx wy wz qw qx qy qz per particle
    drum.stl        the drum (cylinder + end discs in rings, reference.geometry) as facets,
                    turned by a RotationEngine once settled (end plates included: a spinning
                    ``Wall`` does not drag spheres, ENGINES.md)

Models: ``sphere`` (Hertz-Mindlin spheres). Plane walls of the case (axis-aligned) are
``Wall`` bodies with the ``Wall`` material of the mapping.

The script writes DIR/dumps/frames.txt (every frame_every steps) and
DIR/dumps/start.txt (the frame at which the drum starts turning) in the format
reference.dumps.read_yade reads, and prints its progress (flushed).
"""

import json
import math
from pathlib import Path

import numpy as np

from .. import geometry, mapping as maps
from ..deck import axis_plane, drum_record, schedule, write_deck_json, write_particles
from ..dumps import YADE_MAGIC
from ..errors import ReferenceError

FILES = {"input": "script.py", "data": "particles.txt", "mesh": "drum.stl", "frames": "dumps/frames.txt",
         "start": "dumps/start.txt", "log": "stdout.log"}


def write(case, out, model, packing, records, command_line=""):
    """Write the YADE deck for ``case`` into ``out`` (a prepared folder). Returns deck.json's dict."""
    if model == "multisphere":
        raise ReferenceError("--model multisphere: not available for YADE in this build of the harness "
                             "(use --engine liggghts, or --model sphere/levelset)")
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
    drum = None
    if case.drum is not None:
        segments = geometry.segments_for(case.drum.radius, r_min)
        vertices, faces = geometry.drum_mesh(case.drum.radius, case.drum.length, segments)
        geometry.write_stl(out / FILES["mesh"], vertices, faces)
        drum = drum_record(case, segments, geometry.polygon_radius(case.drum.radius, segments))
        drum["triangles"] = int(len(faces))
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
    }
    lines = [f"# YADE 2023.02a script written by `lsdem reference deck` (reference/yade/deck.py)",
             f"# run: yade -n -x script.py   (in this folder; -jN for N OpenMP threads)",
             f"# case: {case.source} (resolved copy: case.toml), seed {case.seed}, model {model}",
             f"# command: {command_line}" if command_line else "#",
             f"# {packing.count} spheres (volume-equivalent radius), lsdem's seeded initial packing in particles.txt",
             f"# time step {dt:.6g} s = {dt / packing.t_rayleigh:.3f} Rayleigh time, 1/{packing.t_hertz / dt:.1f} "
             "Hertz time (lsdem's choice for the case)",
             f"# protocol: settle {steps['settle_steps']} steps ({case.time.settle_mode} mode), then turn "
             f"{steps['rotation_steps']} steps; a frame every {steps['frame_every']} steps", "#"]
    lines += mapping.header("#")
    if drum:
        lines += [f"# drum: {drum['triangles']} facets, {drum['segments']} segments around, vertex radius "
                  f"{drum['polygon_radius']:.6g} m (area-equal polygon of R = {drum['radius']} m)"]
    lines += ["# Normal law: Hertz with viscous damping, clipped at zero (Law2_ScGeom_MindlinPhys_Mindlin) = lsdem's.",
              "# Tangential: Mindlin no-slip stiffness, linear up to mu F_n (Table 1 softens on the way).",
              "", "# ---- the mapped values (reference/mapping.py) ----"]
    for key, value in constants.items():
        lines.append(f"{key} = {value!r}")
    lines += ["", SCRIPT]
    geometry.atomic_write(out / FILES["input"], "\n".join(lines) + "\n")
    record = {"engine": "yade", "model": model, "case": "case.toml", "case_source": str(case.source),
              "n_particles": packing.count, "dt": dt, **steps, "settle_mode": case.time.settle_mode,
              "settle_energy": case.time.settle_energy, "drum": drum, "planes": planes, "files": FILES,
              "mapping": mapping.to_dict(), "command_line": command_line}
    write_particles(out / "particles.npz", packing, records)
    write_deck_json(out, record)
    return record


def _write_particles_txt(path, packing):
    data = np.column_stack([packing.position, packing.radius, packing.velocity, packing.angular_velocity,
                            packing.quaternion])
    rows = ["# x y z r vx vy vz wx wy wz qw qx qy qz (SI; lsdem's initial packing, lsdem's particle order)"]
    rows += [" ".join(f"{value:.17g}" for value in row) for row in data]
    geometry.atomic_write(path, "\n".join(rows) + "\n")


SCRIPT = r'''# ---- the simulation ----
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
for k, row in enumerate(data):
    body = utils.sphere(tuple(row[0:3]), float(row[3]), material=particle_mat)
    body.state.vel = tuple(row[4:7])
    body.state.angVel = tuple(row[7:10])
    assert O.bodies.append(body) == k  # YADE id k is lsdem's particle k
WALL_ID = {}  # YADE body id -> lsdem wall id (-1 drum, -10-k plane k)
drum_ids = []
if DRUM_STL:
    drum_ids = O.bodies.append(ymport.stl(DRUM_STL, material=facet_mat))
    WALL_ID.update({i: -1 for i in drum_ids})
for k, (axis, offset, sense) in enumerate(PLANES):
    WALL_ID[O.bodies.append(utils.wall(offset, axis, sense=sense, material=wall_mat))] = -10 - k

O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Facet_Aabb(), Bo1_Wall_Aabb()]),
    InteractionLoop(
        [Ig2_Sphere_Sphere_ScGeom(), Ig2_Facet_Sphere_ScGeom(), Ig2_Wall_Sphere_ScGeom()],
        [Ip2_FrictMat_FrictMat_MindlinPhys(betan=BETAN, betas=BETAS, eta=ETA, krot=KROT)],
        [Law2_ScGeom_MindlinPhys_Mindlin(includeMoment=ETA > 0)],
    ),
    NewtonIntegrator(damping=0.0, gravity=tuple(GRAVITY)),
]
TURN = None
if drum_ids:  # the drum's facets turn about +z (the sign of OMEGA gives the sense), from the start of rotation
    TURN = RotationEngine(ids=drum_ids, rotationAxis=(0, 0, 1), rotateAroundZero=True, zeroPoint=(0, 0, 0),
                          angularVelocity=0.0)
    O.engines = O.engines[:-1] + [TURN] + O.engines[-1:]
O.dt = DT


def quaternion(body):
    axis, angle = body.state.ori.toAxisAngle()
    s = math.sin(0.5 * angle)
    return (math.cos(0.5 * angle), axis[0] * s, axis[1] * s, axis[2] * s)


def write_frame(handle, step):
    rows = []
    for k in range(N):
        st = O.bodies[k].state
        p, v, w = st.pos, st.vel, st.angVel
        q = quaternion(O.bodies[k])
        rows.append("P %d %.12e %.12e %.12e %.15e %.15e %.15e %.15e %.12e %.12e %.12e %.12e %.12e %.12e"
                    % (k, p[0], p[1], p[2], q[0], q[1], q[2], q[3], v[0], v[1], v[2], w[0], w[1], w[2]))
    contacts = []
    for inter in O.interactions:
        if not inter.isReal:
            continue
        a, b = inter.id1, inter.id2
        force = inter.phys.normalForce  # F_n times the normal from a to b; the force on a is -normalForce
        n = inter.geom.normal
        magnitude = force.norm()
        if a < N and b < N:
            contacts.append((a, b, magnitude, -n[0], -n[1], -n[2]))
        elif a < N:
            contacts.append((a, WALL_ID.get(b, -1), magnitude, -n[0], -n[1], -n[2]))
        elif b < N:
            contacts.append((b, WALL_ID.get(a, -1), magnitude, n[0], n[1], n[2]))
    handle.write("FRAME %d %.12e %d %d\n" % (step, step * DT, N, len(contacts)))
    handle.write("\n".join(rows) + "\n")
    if contacts:
        handle.write("\n".join("C %d %d %.10e %.10e %.10e %.10e" % c for c in contacts) + "\n")
    handle.write("END %d\n" % step)
    handle.flush()


def kinetic_energy_spheres():
    total = 0.0
    for k in range(N):
        st = O.bodies[k].state
        w = st.angVel
        total += 0.5 * st.mass * st.vel.squaredNorm() + 0.5 * (st.inertia[0] * w[0] ** 2 + st.inertia[1] * w[1] ** 2
                                                               + st.inertia[2] * w[2] ** 2)
    return total / N


frames = open(FRAMES, "w")
frames.write(MAGIC + "\n")
total = SETTLE_STEPS + ROTATION_STEPS
RUN = {"rotating": False, "start": None, "end": total, "clock": time.time(), "began": time.time()}


def start_rotation(step):
    with open(START, "w") as start:
        start.write(MAGIC + "\n")
        write_frame(start, step)
    if TURN is not None:
        TURN.angularVelocity = OMEGA
    RUN.update(rotating=True, start=step, end=step + ROTATION_STEPS)


def hook():
    """After every step (the last engine): frames, the start of rotation, the end of the run.
    The state seen here is that after O.iter + 1 steps."""
    step = O.iter + 1
    frame = step % FRAME_EVERY == 0
    if frame:
        write_frame(frames, step)
        now = time.time()
        if now - RUN["clock"] > 2.0:
            RUN["clock"] = now
            rate = step / max(now - RUN["began"], 1e-9)
            print("yade: step %d/%d  t = %.4f s  %s  %.0f steps/s  %.3g particle-steps/s"
                  % (step, RUN["end"], step * DT, "turning" if RUN["rotating"] else "settling", rate, rate * N),
                  flush=True)
    if not RUN["rotating"]:
        if SETTLE_MODE == "energy":
            # lsdem: the first frame with kinetic energy per particle below SETTLE_ENERGY, or past SETTLE_STEPS
            if frame and (step >= SETTLE_STEPS or kinetic_energy_spheres() < SETTLE_ENERGY):
                start_rotation(step)
        elif step >= SETTLE_STEPS:
            start_rotation(step)
    if step >= RUN["end"] and RUN["rotating"]:
        O.pause()


O.engines = O.engines + [PyRunner(iterPeriod=1, initRun=True, command="hook()")]
print("yade: %d particles, dt = %.4g s, %d + %d steps" % (N, DT, SETTLE_STEPS, ROTATION_STEPS), flush=True)
write_frame(frames, 0)
if SETTLE_STEPS == 0 and SETTLE_MODE == "time":
    start_rotation(0)
if not (RUN["rotating"] and ROTATION_STEPS == 0):
    O.run()
    O.wait()
frames.close()
began = RUN["began"]
elapsed = time.time() - began
print("yade: done, %d steps in %.3f s (%.3g particle-steps/s)" % (RUN["end"], elapsed, RUN["end"] * N / max(elapsed, 1e-9)),
      flush=True)
'''
