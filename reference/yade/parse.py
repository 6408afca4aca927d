"""YADE frame files -> run folder.

Reads DIR/dumps/frames.txt and DIR/dumps/start.txt (written by the deck's script.py;
format in reference.dumps), checks them against deck.json (particle count, ids 0..N-1
in lsdem's order, contact partners; every error names the file and line) and yields
:class:`reference.runfolder.Frame` objects. YADE's angular velocities are world-frame
(as the trajectory's); orientations are YADE's (body -> world, w x y z).
"""

from pathlib import Path

import numpy as np

from ..deck import read_deck
from ..dumps import DumpError, read_yade
from ..runfolder import Frame, engine_outputs, first_frame, parse_deck, species_from


def _frames(path, n):
    for step, t, particles, contacts, line in read_yade(path):
        if len(particles) != n:
            raise DumpError(path, line, f"the frame of step {step} has {len(particles)} particles, the deck {n}")
        ids = particles[:, 0].astype(np.int64)
        if not np.array_equal(ids, np.arange(n)):
            bad = int(np.flatnonzero(ids != np.arange(n))[0])
            raise DumpError(path, line, f"the frame of step {step} has particle id {ids[bad]} in row {bad + 1} "
                            f"(ids must be 0..{n - 1} in order)")
        if len(contacts):
            i = contacts[:, 0].astype(np.int64)
            j = contacts[:, 1].astype(np.int64)
            if i.min() < 0 or i.max() >= n or j.max() >= n or np.any((j < 0) & (j != -1) & (j > -10)):
                raise DumpError(path, line, f"the frame of step {step} has a contact between unknown bodies")
        yield step, particles, contacts, line


def frames(deck_dir, record=None):
    """(species, rotation start time s, iterator of Frame) from a YADE deck folder."""
    deck_dir = Path(deck_dir)
    record = record or read_deck(deck_dir)
    n, dt = int(record["n_particles"]), float(record["dt"])
    omega = record["drum"]["omega"] if record.get("drum") else 0.0
    frames_path, start_path = engine_outputs(deck_dir, record, "frames")
    start_step, start_rows, _, _ = first_frame(start_path, _frames(start_path, n))
    species = species_from(start_rows[:, 1:4])

    def generate():
        last = None
        for step, p, c, line in _frames(frames_path, n):
            if step == last:
                continue
            last = step
            q = p[:, 4:8]
            q = q / np.linalg.norm(q, axis=1, keepdims=True)
            contacts = {"i": c[:, 0].astype(np.int64), "j": c[:, 1].astype(np.int64), "normal_force": c[:, 2],
                        "normal": c[:, 3:6]}
            angle = omega * max(0, step - start_step) * dt
            yield Frame(step, step * dt, p[:, 1:4].copy(), q, p[:, 8:11].copy(), p[:, 11:14].copy(), angle, contacts)

    return species, start_step * dt, generate()


def parse(deck_dir, run_dir, command_line=""):
    """Write the run folder ``run_dir`` from a YADE deck folder; returns the frame count."""
    return parse_deck(deck_dir, run_dir, "yade", frames, command_line)
