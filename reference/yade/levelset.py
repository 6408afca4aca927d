"""YADE 2023.02a level-set deck (``--engine yade --model levelset``): spheres as level-set bodies.

Written for cases whose particles are spheres (``shape = "sphere"``, or a shape whose
surface is a sphere, e.g. an ellipsoid spec with equal semi-axes, which lsdem runs on its
level-set path) and whose walls are axis-aligned planes. Each particle is
``levelSetBody("sphere", center, radius, spacing, nSurfNodes, nodesPath=2)``: the same
surface-node count as the case's ``[levelset] nodes`` (YADE's spiral path takes any count)
and a grid spacing of d / ``[levelset] cells_per_diameter``, d the equivalent diameter.
Its mass and inertia are set to lsdem's (YADE's own, from its grid, differ by ~0.03 %).

Contacts (ENGINES.md): ``Ig2_LevelSet_LevelSet_ScGeom`` (YADE tests the smaller body's
nodes against the larger's grid; one contact point, the deepest node) and
``Ig2_Wall_LevelSet_ScGeom`` against ``Wall`` bodies, with the Hertz-Mindlin law
and the sphere decks' material mapping (reference.mapping.yade_mapping). A level-set
body at a ``Wall`` has refR1 = refR2 = r, i.e. R* = r/2, as a sphere at a ``Wall``
(measured), so the ``Wall`` material of the mapping restores lsdem's wall stiffness.
The collider needs ``verletDist = 0``. Drums are not written (YADE has no facet-level-set
contact; a hollow-cylinder level-set drum body is not implemented here), nor non-sphere
shapes (that needs lsdem's own grid passed as ``distField``).

Files: script.py, particles.txt (x y z r vx vy vz wx wy wz qw qx qy qz mass Ixx Iyy Izz);
the script writes dumps/frames.txt and dumps/start.txt like the sphere deck
(reference.dumps.read_yade).
"""

from pathlib import Path

import numpy as np

from .. import geometry, mapping as maps
from ..deck import axis_plane, schedule, write_deck_json, write_particles
from ..dumps import YADE_MAGIC
from ..errors import ReferenceError

FILES = {"input": "script.py", "data": "particles.txt", "frames": "dumps/frames.txt", "start": "dumps/start.txt",
         "log": "stdout.log"}
SPHERE_TOLERANCE = 1e-6  # relative spread of the drawing mesh's vertex radii of a sphere template


def sphere_radius(template):
    """The radius of a template whose surface is a sphere about its origin, else None."""
    if template.is_sphere:
        return float(template.equivalent_radius)
    radii = np.linalg.norm(np.asarray(template.vertices, float), axis=1)
    r = float(template.equivalent_radius)
    if len(radii) and float(np.max(np.abs(radii - r))) <= SPHERE_TOLERANCE * r:
        return r
    return None


def check(case, packing):
    """ReferenceError (one line) for what this deck cannot write."""
    if case.drum is not None:
        raise ReferenceError("--engine yade --model levelset: drums are not written yet (YADE has no facet-level-set "
                             "contact; a level-set drum body is missing); use a case with plane walls")
    for k, template in enumerate(packing.templates):
        if sphere_radius(template) is None:
            raise ReferenceError(f"--engine yade --model levelset: template {k} ({template.name}) is not a sphere; "
                                 "only level-set spheres are written (passing lsdem's grid as YADE's distField is "
                                 "missing)")


def write(case, out, packing, records, command_line=""):
    """Write the YADE level-set deck for ``case`` into ``out`` (a prepared folder); returns deck.json's dict."""
    check(case, packing)
    out = Path(out)
    dt = packing.dt
    steps = schedule(case, dt)
    mapping = maps.yade_mapping(case, dt, wall_kind="wall", inertia=float(packing.inertia.min()))
    v = mapping.values
    planes = [axis_plane(w, k) for k, w in enumerate(case.walls)]
    exact = [bool(t.is_sphere) for t in packing.templates]
    diameters = sorted({round(2.0 * float(t.equivalent_radius), 15) for t in packing.templates})
    cells = int(case.levelset.cells_per_diameter)
    nodes = int(case.levelset.nodes)
    _write_particles_txt(out / FILES["data"], packing)
    constants = {
        "N": packing.count, "DT": dt, "SETTLE_STEPS": steps["settle_steps"],
        "ROTATION_STEPS": steps["rotation_steps"], "FRAME_EVERY": steps["frame_every"],
        "SETTLE_MODE": case.time.settle_mode, "SETTLE_ENERGY": case.time.settle_energy,
        "GRAVITY": list(case.time.gravity), "PLANES": planes,
        "NODES": nodes, "CELLS_PER_DIAMETER": cells,
        "PARTICLE_MATERIAL": {"young": v["youngs_modulus"], "poisson": v["poisson_ratio"], "density": v["density"],
                              "frictionAngle": v["friction_angle"]},
        "WALL_MATERIAL": {"young": v["wall_young"], "poisson": v["wall_poisson"], "density": v["density"],
                          "frictionAngle": v["friction_angle"]},
        "BETAN": v["betan"], "BETAS": v["betas"], "ETA": v["eta"], "KROT": v.get("krot", 0.0),
        "FRAMES": FILES["frames"], "START": FILES["start"], "MAGIC": YADE_MAGIC,
    }
    lines = ["# YADE 2023.02a level-set script written by `lsdem reference deck` (reference/yade/levelset.py)",
             "# run: yade -n -x script.py   (in this folder; -jN for N OpenMP threads)",
             f"# case: {case.source} (resolved copy: case.toml), seed {case.seed}, model levelset",
             f"# command: {command_line}" if command_line else "#",
             f"# {packing.count} level-set spheres (levelSetBody 'sphere', {nodes} surface nodes on the spiral path, "
             f"grid spacing d/{cells}; d = {', '.join(f'{d:.6g}' for d in diameters)} m); lsdem's initial packing "
             "in particles.txt, lsdem's mass and inertia",
             "# lsdem runs these particles " + ("as exact spheres (shape = \"sphere\")" if all(exact) else
                                                "on its level-set path" if not any(exact) else
                                                "partly as exact spheres, partly on its level-set path"),
             f"# time step {dt:.6g} s = {dt / packing.t_rayleigh:.3f} Rayleigh time, 1/{packing.t_hertz / dt:.1f} "
             "Hertz time (lsdem's choice for the case)",
             f"# protocol: settle {steps['settle_steps']} steps ({case.time.settle_mode} mode), then "
             f"{steps['rotation_steps']} steps more; a frame every {steps['frame_every']} steps", "#"]
    lines += mapping.header("#")
    lines += ["# Walls: axis-aligned `Wall` bodies; a level-set body at a Wall has R* = r/2 as a sphere has, "
              "hence the Wall material above.",
              "# Normal law: Hertz with viscous damping, clipped at zero (Law2_ScGeom_MindlinPhys_Mindlin).",
              "", "# ---- the mapped values (reference/mapping.py) ----"]
    for key, value in constants.items():
        lines.append(f"{key} = {value!r}")
    lines += ["", SCRIPT]
    geometry.atomic_write(out / FILES["input"], "\n".join(lines) + "\n")
    record = {"engine": "yade", "model": "levelset", "case": "case.toml", "case_source": str(case.source),
              "n_particles": packing.count, "dt": dt, **steps, "settle_mode": case.time.settle_mode,
              "settle_energy": case.time.settle_energy, "drum": None, "planes": planes, "files": FILES,
              "levelset": {"nodes": nodes, "cells_per_diameter": cells, "nodes_path": 2,
                           "lsdem_exact_spheres": all(exact)},
              "mapping": mapping.to_dict(), "command_line": command_line}
    write_particles(out / "particles.npz", packing, records)
    write_deck_json(out, record)
    return record


def _write_particles_txt(path, packing):
    data = np.column_stack([packing.position, packing.radius, packing.velocity, packing.angular_velocity,
                            packing.quaternion, packing.mass, packing.inertia])
    rows = ["# x y z r vx vy vz wx wy wz qw qx qy qz mass Ixx Iyy Izz (SI; lsdem's initial packing and constants, "
            "lsdem's particle order)"]
    rows += [" ".join(f"{value:.17g}" for value in row) for row in data]
    geometry.atomic_write(path, "\n".join(rows) + "\n")


SCRIPT = r'''# ---- the simulation ----
import math
import time

import numpy as np
from yade import O, utils
from yade.minieigenHP import Quaternion, Vector3
from yade.wrapper import (FrictMat, ForceResetter, InsertionSortCollider, Bo1_LevelSet_Aabb, Bo1_Wall_Aabb,
                          InteractionLoop, Ig2_LevelSet_LevelSet_ScGeom, Ig2_Wall_LevelSet_ScGeom,
                          Ip2_FrictMat_FrictMat_MindlinPhys, Law2_ScGeom_MindlinPhys_Mindlin, NewtonIntegrator,
                          PyRunner)

data = np.loadtxt("particles.txt", ndmin=2)
assert data.shape == (N, 18), f"particles.txt holds {data.shape}, expected ({N}, 18)"
particle_mat = O.materials.append(FrictMat(label="particles", **PARTICLE_MATERIAL))
wall_mat = O.materials.append(FrictMat(label="walls", **WALL_MATERIAL))
for k, row in enumerate(data):
    r = float(row[3])
    body = utils.levelSetBody("sphere", center=Vector3(*row[0:3]), radius=r, spacing=2.0 * r / CELLS_PER_DIAMETER,
                              nSurfNodes=NODES, nodesPath=2, material=particle_mat)
    body.state.ori = Quaternion(*row[10:14])
    body.state.vel = Vector3(*row[4:7])
    body.state.angVel = Vector3(*row[7:10])
    body.state.mass = float(row[14])
    body.state.inertia = Vector3(*row[15:18])
    assert O.bodies.append(body) == k  # YADE id k is lsdem's particle k
WALL_ID = {}  # YADE body id -> lsdem wall id (-10-k plane k)
for k, (axis, offset, sense) in enumerate(PLANES):
    WALL_ID[O.bodies.append(utils.wall(offset, axis, sense=sense, material=wall_mat))] = -10 - k

O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_LevelSet_Aabb(), Bo1_Wall_Aabb()], verletDist=0),
    InteractionLoop(
        [Ig2_LevelSet_LevelSet_ScGeom(), Ig2_Wall_LevelSet_ScGeom()],
        [Ip2_FrictMat_FrictMat_MindlinPhys(betan=BETAN, betas=BETAS, eta=ETA, krot=KROT)],
        [Law2_ScGeom_MindlinPhys_Mindlin(includeMoment=ETA > 0)],
    ),
    NewtonIntegrator(damping=0.0, gravity=tuple(GRAVITY)),
]
O.dt = DT


def quaternion(body):
    q = body.state.ori
    axis, angle = q.toAxisAngle()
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
        magnitude = inter.phys.normalForce.norm()
        n = inter.geom.normal  # from id1 to id2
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


def kinetic_energy():
    total = 0.0
    for k in range(N):
        st = O.bodies[k].state
        w = st.angVel
        total += 0.5 * st.mass * st.vel.squaredNorm() + 0.5 * (st.inertia[0] * w[0] ** 2 + st.inertia[1] * w[1] ** 2
                                                               + st.inertia[2] * w[2] ** 2)
    return total / N


frames = open(FRAMES, "w")
frames.write(MAGIC + "\n")
RUN = {"settled": False, "end": SETTLE_STEPS + ROTATION_STEPS, "clock": time.time(), "began": time.time()}


def end_settling(step):
    with open(START, "w") as start:
        start.write(MAGIC + "\n")
        write_frame(start, step)
    RUN.update(settled=True, end=step + ROTATION_STEPS)


def hook():
    """After every step (the last engine); the state seen here is that after O.iter + 1 steps."""
    step = O.iter + 1
    frame = step % FRAME_EVERY == 0
    if frame:
        write_frame(frames, step)
        now = time.time()
        if now - RUN["clock"] > 2.0:
            RUN["clock"] = now
            rate = step / max(now - RUN["began"], 1e-9)
            print("yade: step %d/%d  t = %.4f s  %.0f steps/s" % (step, RUN["end"], step * DT, rate), flush=True)
    if not RUN["settled"]:
        if SETTLE_MODE == "energy":
            if frame and (step >= SETTLE_STEPS or kinetic_energy() < SETTLE_ENERGY):
                end_settling(step)
        elif step >= SETTLE_STEPS:
            end_settling(step)
    if step >= RUN["end"] and RUN["settled"]:
        O.pause()


O.engines = O.engines + [PyRunner(iterPeriod=1, initRun=True, command="hook()")]
print("yade: %d level-set spheres (%d nodes), dt = %.4g s, %d + %d steps" % (N, NODES, DT, SETTLE_STEPS, ROTATION_STEPS),
      flush=True)
write_frame(frames, 0)
if SETTLE_STEPS == 0 and SETTLE_MODE == "time":
    end_settling(0)
if not (RUN["settled"] and ROTATION_STEPS == 0):
    O.run()
    O.wait()
frames.close()
elapsed = time.time() - RUN["began"]
print("yade: done, %d steps in %.3f s" % (RUN["end"], elapsed), flush=True)
'''
