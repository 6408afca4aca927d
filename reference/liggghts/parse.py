"""LIGGGHTS dumps -> run folder.

Reads DIR/dumps/particles.dump (``dump custom``), contacts.dump and walls.dump (``dump
local`` of ``compute pair/gran/local`` and ``compute wall/gran/local``, ``force_normal``
is the force on the first particle) and start.dump (the snapshot at the start of
rotation), checks them against deck.json (columns, particle count and ids, frame
steps; every error names the file and line), and yields :class:`reference.runfolder.Frame`
objects in lsdem's particle order (atom id k+1 is lsdem's particle k).
Multisphere decks dump member spheres (id mol x y z ...): each clump's pose is recovered by
a Kabsch fit of its members to the clump's body-frame centres (:class:`_Clumps`), contacts
are mapped from member atoms to their clumps.
Frames written twice at a run boundary (same timestep) are kept once.
"""

from pathlib import Path

import numpy as np

from ..deck import kabsch_pose, matrix_to_quaternion, quaternion_to_matrix, read_deck, read_particles
from ..dumps import DumpError, read_lammps
from ..errors import ReferenceError
from ..runfolder import Frame, engine_outputs, first_frame, parse_deck, species_from


def _particle_frames(path, columns, n):
    for step, rows, line in read_lammps(path, columns, "ATOMS"):
        if len(rows) != n:
            raise DumpError(path, line, f"the frame of timestep {step} has {len(rows)} atoms, the deck {n}")
        ids = rows[:, 0].astype(np.int64)
        if not np.array_equal(ids, np.arange(1, n + 1)):
            bad = int(np.flatnonzero(ids != np.arange(1, n + 1))[0])
            raise DumpError(path, line, f"the frame of timestep {step} lacks atom id {bad + 1} (ids must be 1..{n}, "
                            "sorted: dump_modify sort id)")
        yield step, rows, line


def _local_frames(path, columns):
    if path is None or not Path(path).exists():
        return None
    return read_lammps(path, columns, "ENTRIES")


def _contacts_at(stream, step, path, state):
    """Rows of the local dump ``stream`` at ``step`` (frames it lacks are an error)."""
    if stream is None:
        return None
    while True:
        if state.get("pending") is None:
            try:
                state["pending"] = next(stream)
            except StopIteration:
                raise DumpError(path, 0, f"truncated: no frame for timestep {step} (the particle dump has one)") \
                    from None
        s, rows, line = state["pending"]
        if s < step or s == state.get("last"):
            state["pending"] = None
            if s == state.get("last"):
                continue
            raise DumpError(path, line, f"timestep {s} has no matching frame in the particle dump")
        if s > step:
            raise DumpError(path, line, f"timestep {s} where the particle dump's next frame is {step}: frames missing")
        state["pending"] = None
        state["last"] = s
        return rows


def frames(deck_dir, record=None):
    """(species, rotation start time s or None, iterator of Frame) from a LIGGGHTS deck folder."""
    deck_dir = Path(deck_dir)
    record = record or read_deck(deck_dir)
    if record.get("model") == "multisphere":
        return _clump_frames(deck_dir, record)
    columns = record["columns"]
    n, dt = int(record["n_particles"]), float(record["dt"])
    omega = record["drum"]["omega"] if record.get("drum") else 0.0
    particles_path, start_path = engine_outputs(deck_dir, record, "particles")
    start_step, start_rows, _ = first_frame(start_path, _particle_frames(start_path, columns["particles"], n))
    species = species_from(start_rows[:, 1:4])
    start_time = start_step * dt

    contacts_path, walls_path, wall_ids = _contact_dumps(deck_dir, record)

    def generate():
        pair_stream = _local_frames(contacts_path, columns["contacts"])
        wall_stream = _local_frames(walls_path, columns["walls"]) if walls_path is not None else None
        pair_state, wall_state = {}, {}
        last = None
        identity = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        for step, rows, line in _particle_frames(particles_path, columns["particles"], n):
            if step == last:
                continue  # written again at a run boundary
            last = step
            pairs = _contacts_at(pair_stream, step, contacts_path, pair_state)
            walls = _contacts_at(wall_stream, step, walls_path, wall_state) if wall_stream is not None else None
            contacts = _contacts(pairs, walls, n, contacts_path, walls_path, step, wall_ids)
            angle = omega * max(0, step - start_step) * dt
            yield Frame(step, step * dt, rows[:, 1:4].copy(), identity, rows[:, 4:7].copy(), rows[:, 7:10].copy(),
                        angle, contacts)

    return species, start_time, generate()


class _Clumps:
    """Member atoms -> clump poses. Atoms are grouped by ``mol`` (LIGGGHTS' body id); body b is
    matched to lsdem's particle by its centre at the first frame (nearest initial position).
    The pose is a Kabsch fit of the member positions (atom id order = the clump file's order)
    to the clump's body-frame centres, pulled (1e-8) towards the last pose so that collinear
    centres (a spin about their line is invisible) keep their last orientation about that line.
    Angular velocity: the members' mean omega (fix multisphere gives each member the body's);
    velocity: the members' v - omega x (x - centre), averaged."""

    def __init__(self, record, arrays, path):
        self.path = path
        self.template = np.asarray(arrays["template"], np.int64)
        self.n = len(self.template)
        self.centers = [np.asarray(c["centers"], float) for c in record["clumps"]]
        self.d = 2.0 * float(np.max(arrays["radius"]))
        self.position0 = np.asarray(arrays["position0"], float)
        self.rotation = quaternion_to_matrix(np.asarray(arrays["quaternion0"], float))
        self.mol_to_k = None  # LIGGGHTS body (mol) id -> lsdem's particle index
        self.members = None   # per particle: row indices into the frame (sorted by id)
        self.atom_owner = None

    def _match(self, rows, step, line):
        """mol id -> lsdem's particle, from a frame at lsdem's initial positions (the first one)."""
        mol = rows[:, 1].astype(np.int64)
        bodies = np.unique(mol)
        if len(bodies) != self.n:
            raise DumpError(self.path, line, f"timestep {step}: {len(bodies)} clumps (mol ids), the deck {self.n}")
        self.mol_to_k = {}
        for b in bodies:
            centre = rows[mol == b, 2:5].mean(axis=0)
            k = int(np.argmin(np.linalg.norm(self.position0 - centre, axis=1)))
            if k in self.mol_to_k.values():
                raise DumpError(self.path, line, f"timestep {step}: two clumps nearest lsdem's particle {k}")
            self.mol_to_k[int(b)] = k

    def _members(self, rows, step, line):
        mol = rows[:, 1].astype(np.int64)
        members, owner = [None] * self.n, np.full(len(rows), -1, np.int64)
        for b, k in self.mol_to_k.items():
            index = np.flatnonzero(mol == b)
            if len(index) != len(self.centers[self.template[k]]):
                raise DumpError(self.path, line, f"timestep {step}: clump mol {b} has {len(index)} spheres, "
                                f"particle {k}'s clump {len(self.centers[self.template[k]])}")
            members[k] = index
            owner[index] = k
        self.members, self.atom_owner = members, owner

    def pose(self, rows, step, line):
        if self.mol_to_k is None:
            self._match(rows, step, line)
        self._members(rows, step, line)
        n = self.n
        position, velocity, omega = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        quaternion = np.zeros((n, 4))
        for k, index in enumerate(self.members):
            body = self.centers[self.template[k]]
            world = rows[index, 2:5]
            origin, r = kabsch_pose(body, world, self.rotation[k])
            residual = float(np.max(np.linalg.norm(world - (origin + body @ r.T), axis=1)))
            if residual > 1e-3 * self.d:
                raise DumpError(self.path, line, f"timestep {step}: particle {k}'s spheres are {residual:.3g} m off "
                                "a rigid copy of its clump (member order or clump file mismatch)")
            self.rotation[k] = r
            w = rows[index, 8:11].mean(axis=0)
            v = rows[index, 5:8] - np.cross(w, world - origin)
            position[k], velocity[k], omega[k] = origin, v.mean(axis=0), w
            quaternion[k] = matrix_to_quaternion(r)
        return position, quaternion, velocity, omega


def _contact_dumps(deck_dir, record):
    """(pair contact dump, wall contact dump or None when the deck has no mesh walls, the walls'
    LIGGGHTS ids (W,) int64); ReferenceError when the pair dump is missing."""
    contacts_path = deck_dir / record["files"]["contacts"]
    wall_ids = np.asarray(record.get("wall_ids", []), np.int64)
    walls_path = deck_dir / record["files"]["walls"] if len(wall_ids) else None
    if not contacts_path.exists():
        raise ReferenceError(f"{contacts_path}: missing; the run wrote no contact dump")
    return contacts_path, walls_path, wall_ids


def _clump_frames(deck_dir, record):
    columns = record["columns"]
    n, dt = int(record["n_particles"]), float(record["dt"])
    atoms = int(record["n_atoms"])
    omega = record["drum"]["omega"] if record.get("drum") else 0.0
    arrays, _ = read_particles(deck_dir)
    particles_path, start_path = engine_outputs(deck_dir, record, "particles")
    start_step, start_rows, start_line = first_frame(start_path, _particle_frames(start_path, columns["particles"],
                                                                                  atoms))
    first = next(iter(_particle_frames(particles_path, columns["particles"], atoms)), None)
    if first is None:
        raise DumpError(particles_path, 0, "holds no frame")
    matcher = _Clumps(record, arrays, particles_path)
    matcher._match(first[1], first[0], first[2])
    start_clumps = _Clumps(record, arrays, start_path)
    start_clumps.mol_to_k = matcher.mol_to_k
    species = species_from(start_clumps.pose(start_rows, start_step, start_line)[0])
    contacts_path, walls_path, wall_ids = _contact_dumps(deck_dir, record)

    def generate():
        clumps = _Clumps(record, arrays, particles_path)
        clumps.mol_to_k = matcher.mol_to_k
        pair_stream = _local_frames(contacts_path, columns["contacts"])
        wall_stream = _local_frames(walls_path, columns["walls"]) if walls_path is not None else None
        pair_state, wall_state = {}, {}
        last = None
        for step, rows, line in _particle_frames(particles_path, columns["particles"], atoms):
            if step == last:
                continue
            last = step
            pairs = _contacts_at(pair_stream, step, contacts_path, pair_state)
            walls = _contacts_at(wall_stream, step, walls_path, wall_state) if wall_stream is not None else None
            position, quaternion, velocity, spin = clumps.pose(rows, step, line)
            contacts = _contacts(pairs, walls, atoms, contacts_path, walls_path, step, wall_ids)
            owner = clumps.atom_owner
            contacts["i"] = owner[contacts["i"]]
            j = contacts["j"]
            contacts["j"] = np.where(j >= 0, owner[np.maximum(j, 0)], j)
            angle = omega * max(0, step - start_step) * dt
            yield Frame(step, step * dt, position, quaternion, velocity, spin, angle, contacts)

    return species, start_step * dt, generate()


def _contacts(pairs, walls, n, pairs_path, walls_path, step, wall_ids):
    parts_i, parts_j, parts_f = [], [], []
    if pairs is not None and len(pairs):
        i = pairs[:, 0].astype(np.int64) - 1
        j = pairs[:, 1].astype(np.int64) - 1
        _check_ids(i, n, pairs_path, step)
        _check_ids(j, n, pairs_path, step)
        parts_i.append(i)
        parts_j.append(j)
        parts_f.append(pairs[:, 2:5])
    if walls is not None and len(walls):
        i = walls[:, 2].astype(np.int64) - 1
        _check_ids(i, n, walls_path, step)
        parts_i.append(i)
        mesh = walls[:, 0].astype(np.int64)
        if mesh.min() < 0 or mesh.max() >= len(wall_ids):
            raise DumpError(walls_path, 0, f"timestep {step}: wall contact with mesh index {int(mesh.max())}, the deck "
                            f"has {len(wall_ids)} wall meshes")
        parts_j.append(wall_ids[mesh])
        parts_f.append(walls[:, 3:6])
    if not parts_i:
        return {"i": np.zeros(0, np.int64), "j": np.zeros(0, np.int64), "normal_force": np.zeros(0),
                "normal": np.zeros((0, 3))}
    force = np.concatenate(parts_f)
    magnitude = np.linalg.norm(force, axis=1)
    normal = np.divide(force, magnitude[:, None], out=np.zeros_like(force), where=magnitude[:, None] > 0)
    return {"i": np.concatenate(parts_i), "j": np.concatenate(parts_j), "normal_force": magnitude,
            "normal": normal}


def _check_ids(ids, n, path, step):
    if len(ids) and (ids.min() < 0 or ids.max() >= n):
        raise DumpError(path, 0, f"timestep {step}: contact with atom id {int(ids.max()) + 1 if ids.max() >= n else int(ids.min()) + 1} "
                        f"outside 1..{n}")


def parse(deck_dir, run_dir, command_line=""):
    """Write the run folder ``run_dir`` from a LIGGGHTS deck folder; returns the frame count."""
    return parse_deck(deck_dir, run_dir, "liggghts", frames, command_line)
