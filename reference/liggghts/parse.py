"""LIGGGHTS dumps -> run folder.

Reads DIR/dumps/particles.dump (``dump custom``), contacts.dump and walls.dump (``dump
local`` of ``compute pair/gran/local`` and ``compute wall/gran/local``, ``force_normal``
is the force on the first particle) and start.dump (the snapshot at the start of
rotation), checks them against deck.json (columns, particle count and ids, frame
steps; every error names the file and line), and yields :class:`reference.runfolder.Frame`
objects in lsdem's particle order (atom id k+1 is lsdem's particle k).
Frames written twice at a run boundary (same timestep) are kept once.
"""

from pathlib import Path

import numpy as np

from ..deck import read_deck, read_particles
from ..dumps import DumpError, read_lammps
from ..errors import ReferenceError
from ..runfolder import Frame, species_from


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
    files, columns = record["files"], record["columns"]
    n, dt = int(record["n_particles"]), float(record["dt"])
    omega = record["drum"]["omega"] if record.get("drum") else 0.0
    particles_path = deck_dir / files["particles"]
    if not particles_path.exists():
        raise ReferenceError(f"{particles_path}: missing; run the deck first (`lsdem reference run {deck_dir}`)")
    start_path = deck_dir / files["start"]
    if not start_path.exists():
        raise ReferenceError(f"{start_path}: missing: the run did not reach the start of rotation "
                             f"(see {deck_dir / 'stdout.log'})")
    snapshots = list(_particle_frames(start_path, columns["particles"], n))
    if not snapshots:
        raise DumpError(start_path, 0, "holds no frame")
    start_step, start_rows, _ = snapshots[0]
    species = species_from(start_rows[:, 1:4])
    start_time = start_step * dt

    contacts_path = deck_dir / files["contacts"]
    wall_ids = np.asarray(record.get("wall_ids", []), np.int64)
    walls_path = deck_dir / files["walls"] if len(wall_ids) else None
    if not contacts_path.exists():
        raise ReferenceError(f"{contacts_path}: missing; the run wrote no contact dump")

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
    from ..runfolder import prepare_run, write_run

    record = read_deck(deck_dir)
    if record["engine"] != "liggghts":
        raise ReferenceError(f"{deck_dir}: a {record['engine']} deck, not a LIGGGHTS one")
    arrays, records = read_particles(deck_dir)
    species, start_time, stream = frames(deck_dir, record)
    run_dir = prepare_run(run_dir)
    return write_run(run_dir, deck_dir, record, arrays, records, species, start_time, stream, command_line)
