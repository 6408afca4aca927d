"""RUN/trajectory.h5: particles, templates, frames and per-frame contacts.

The layout (DESIGN.md §5) is a contract: the LIGGGHTS and YADE parsers write
the same file through :meth:`TrajectoryWriter.append_frame`, and the analysis
reads only it (through :func:`read_trajectory`)::

    attrs                 format="lsdem-trajectory", version=1, engine="lsdem"
    /particles/species    (N,) int64    0 blue, 1 red
    /particles/template   (N,) int64    index k of /templates/<k>
    /particles/radius     (N,) float64  volume-equivalent radius (m)
    /particles/mass       (N,) float64  kg
    /particles/inertia    (N, 3)        principal moments (kg m^2), body frame -- optional,
                                        written when known; readers must not require it
    /templates/<k>        attrs name, content_hash, file (the full template file name, "" if
                          none); datasets vertices (V, 3) float64, faces (T, 3) int64: a
                          coarse body-frame mesh for drawing
    /frames               attrs complete = number of complete frames (readers trust only it)
    /frames/time          (F,) s
    /frames/position      (F, N, 3) m
    /frames/quaternion    (F, N, 4) (w, x, y, z) body -> world
    /frames/velocity      (F, N, 3) m/s
    /frames/angular_velocity (F, N, 3) rad/s, world frame
    /frames/drum_angle    (F,) rad
    /contacts/frame_offset (F+1,) int64 CSR offsets: frame f owns rows
                           frame_offset[f]:frame_offset[f+1] of the arrays below
    /contacts/i           (M,) int64 particle
    /contacts/j           (M,) int64 partner particle, -1 for the drum (any drum part),
                          other walls keep their negative id (flat walls -10, -11, ...)
    /contacts/normal_force (M,) float64 N (magnitude)
    /contacts/normal      (M, 3) float64 world unit normal

A frame is written in full and flushed before ``/frames.attrs["complete"]`` is
raised and flushed again, so a killed run leaves a file whose counted frames
are all whole; datasets may hold one extra, partial frame beyond the count.

No byte of a counted frame is ever rewritten elsewhere: HDF5 moves a
compressed chunk it rewrites and hands the old space to the next chunk it
writes, so a run killed between those writes and the metadata flush (or a
reader holding the old metadata) would find another chunk's bytes where a
counted frame was. So compressed frame chunks hold one frame each (written
once); frames of small runs share uncompressed chunks, and so do the contact
arrays, whose chunks fill over several frames (a partly filled uncompressed
chunk is rewritten in place, with the same bytes for the rows already there). :meth:`TrajectoryWriter.open_existing` also checks that every
chunk of the frames it keeps is in the file.
"""

import os
import time
from pathlib import Path

import numpy as np
from shtools import atomic

from . import faults

FORMAT = "lsdem-trajectory"
VERSION = 1
FRAME_FIELDS = ("time", "position", "quaternion", "velocity", "angular_velocity", "drum_angle")
PARTICLE_FIELDS = ("species", "template", "radius", "mass")
CONTACT_FIELDS = ("i", "j", "normal_force", "normal")
DRUM_PARTS = (-1, -2, -3)  # lsdem.state.DRUM_CYLINDER, DRUM_PLATE_LOW, DRUM_PLATE_HIGH
_COMPRESSION = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
_CONTACT_CHUNK = 1024  # rows: uncompressed chunks are allocated whole, keep the first one small
_READ_ATTEMPTS = 3


class TrajectoryError(ValueError):
    """A file that is not a (readable) trajectory; the message names the file.

    ``transient`` marks a failure that a live run's writer can cause for a moment
    (the file caught in the middle of a flush); read_trajectory retries those.
    """

    def __init__(self, path, message, transient=False):
        self.path = str(path)
        self.transient = transient
        super().__init__(f"{self.path}: {message}")


def template_record(template, file="", level=2):
    """(name, content_hash, vertices, faces, file) for a ``ParticleTemplate``.

    The drawing mesh is the template's shape meshed at icosphere ``level``
    (2: 162 vertices) and moved into the body frame, not the template's own
    fine mesh (thousands of vertices per particle would swamp ParaView).
    """
    from shtools.mesh import radial_mesh

    mesh = radial_mesh(template.shape, level)
    vertices = (np.asarray(mesh.vertices) - template.centroid) @ template.rotation
    return (template.name, template.content_hash, vertices, np.asarray(mesh.faces, dtype=np.int64), str(file))


def _template_fields(item):
    """Normalise a template given as a tuple, a dict or an object with attributes."""
    if isinstance(item, dict):
        return (item["name"], item["content_hash"], item["vertices"], item["faces"], item.get("file", ""))
    if isinstance(item, (tuple, list)):
        if len(item) == 4:
            return (*item, "")
        if len(item) == 5:
            return tuple(item)
        raise ValueError(f"a template record is (name, content_hash, vertices, faces[, file]), got {len(item)} items")
    return (item.name, item.content_hash, item.vertices, item.faces, getattr(item, "file", ""))


def _particle_field(particles, name, required=True):
    value = particles.get(name) if isinstance(particles, dict) else getattr(particles, name, None)
    if value is None and required:
        raise ValueError(f"particles lack the field {name!r}")
    return value


_SMALL_FRAME_BYTES = 1 << 14  # a (particles, width) row below this is stored uncompressed, frames chunked together
_SMALL_CHUNK_BYTES = 1 << 16


def _frame_layout(n, width):
    """(chunks, filter options) of a per-frame dataset; neither ever moves a counted frame (module notes).

    Large rows: one frame a chunk, compressed (each chunk is written once).
    Small rows: several frames a chunk, uncompressed (a partly filled chunk is
    rewritten in place), which spares tiny runs a chunk index entry a frame.
    """
    row = n * width * 8
    if row >= _SMALL_FRAME_BYTES:
        return (1, n, width), _COMPRESSION
    return (max(1, min(16, _SMALL_CHUNK_BYTES // row)), n, width), {}


def _frame_chunk(n, width, frames_expected=None):
    return _frame_layout(n, width)[0]


def wall_to_output(j):
    """Partner ids as written to files: every drum part becomes -1."""
    j = np.asarray(j, dtype=np.int64)
    return np.where(np.isin(j, DRUM_PARTS), -1, j)


class TrajectoryWriter:
    """Create RUN/trajectory.h5 and append frames to it.

    path : the file (created, replacing any old one).
    particles : ``lsdem.state.Particles`` (or a dict / object with species,
        template, radius, mass and optionally inertia).
    templates : one entry per template index: (name, content_hash, vertices,
        faces) or (..., file), a dict with those keys, or a ParticleTemplate
        (its own mesh is used then; see :func:`template_record` for a coarse one).
    frames_expected : accepted for compatibility; chunks hold one frame whatever it says.
    engine : the attribute "engine" ("lsdem", or the reference engine a parser reads).
    """

    def __init__(self, path, particles, templates, frames_expected=None, engine="lsdem"):
        import h5py

        self.path = Path(path)
        species = np.asarray(_particle_field(particles, "species"), dtype=np.int64)
        n = len(species)
        if n == 0:
            raise ValueError("a trajectory needs at least one particle")
        arrays = {"species": species,
                  "template": np.asarray(_particle_field(particles, "template"), dtype=np.int64),
                  "radius": np.asarray(_particle_field(particles, "radius"), dtype=np.float64),
                  "mass": np.asarray(_particle_field(particles, "mass"), dtype=np.float64)}
        inertia = _particle_field(particles, "inertia", required=False)
        if inertia is not None:
            arrays["inertia"] = np.asarray(inertia, dtype=np.float64)
        for key, value in arrays.items():
            if value.shape[:1] != (n,) or (key == "inertia" and value.shape != (n, 3)):
                raise ValueError(f"particles.{key} has shape {value.shape}, expected ({n},{' 3' if key == 'inertia' else ''})")
        records = [_template_fields(t) for t in templates]
        if n and (arrays["template"].min() < 0 or arrays["template"].max() >= len(records)):
            raise ValueError(f"particle template indices must lie in [0, {len(records)}), "
                             f"got {arrays['template'].min()}..{arrays['template'].max()}")

        # built under a temporary name and renamed: a reader never finds a half-made file
        with atomic.replacing(self.path, mode=0o644) as tmp, h5py.File(tmp, "w") as h5:
            h5.attrs["format"] = FORMAT
            h5.attrs["version"] = VERSION
            h5.attrs["engine"] = str(engine)
            group = h5.create_group("particles")
            for key, value in arrays.items():
                group.create_dataset(key, data=value)
            group = h5.create_group("templates")
            for k, (name, content_hash, vertices, faces, file) in enumerate(records):
                vertices, faces = mesh_arrays(vertices, faces, f"template {k} ({name})")
                sub = group.create_group(str(k))
                sub.attrs["name"] = str(name)
                sub.attrs["content_hash"] = str(content_hash)
                sub.attrs["file"] = str(file or "")
                sub.create_dataset("vertices", data=vertices)
                sub.create_dataset("faces", data=faces)
            frames = h5.create_group("frames")
            for key in ("time", "drum_angle"):
                frames.create_dataset(key, shape=(0,), maxshape=(None,), dtype=np.float64, chunks=(1024,))
            for key, width in (("position", 3), ("quaternion", 4), ("velocity", 3), ("angular_velocity", 3)):
                frames.create_dataset(key, shape=(0, n, width), maxshape=(None, n, width), dtype=np.float64,
                                      chunks=_frame_layout(n, width)[0], **_frame_layout(n, width)[1])
            frames.attrs["complete"] = 0
            contacts = h5.create_group("contacts")
            contacts.create_dataset("frame_offset", data=np.zeros(1, np.int64), maxshape=(None,), chunks=(1024,))
            # uncompressed: a partly filled chunk is rewritten in place, never moved (module notes)
            for key, dtype in (("i", np.int64), ("j", np.int64), ("normal_force", np.float64)):
                contacts.create_dataset(key, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(_CONTACT_CHUNK,))
            contacts.create_dataset("normal", shape=(0, 3), maxshape=(None, 3), dtype=np.float64,
                                    chunks=(_CONTACT_CHUNK, 3))
        self._h5 = h5py.File(self.path, "r+")
        self.count = n
        self.frames = 0

    @classmethod
    def open_existing(cls, path, keep_frames):
        """Reopen a trajectory for a resumed run, keeping its first ``keep_frames`` complete frames.

        Everything after them (later frames, a partial frame a killed run left
        behind, their contacts) is cut off. Raises TrajectoryError when the
        file holds fewer complete frames than ``keep_frames``.
        """
        import h5py

        path = Path(path)
        _check_file(path)
        self = cls.__new__(cls)
        self.path = path
        self._h5 = h5py.File(path, "r+")
        try:
            _check_layout(path, self._h5)
            frames = self._h5["frames"]
            complete = int(frames.attrs["complete"])
            keep = int(keep_frames)
            if not 0 <= keep <= complete:
                raise TrajectoryError(path, f"cannot keep {keep_frames} frames: the file holds {complete} complete frames")
            offsets = self._h5["contacts/frame_offset"]
            rows = int(offsets[keep])
            _check_chunks(path, self._h5, keep, rows)
            # Lower the counter first: a crash during the cut leaves a consistent file.
            frames.attrs["complete"] = keep
            self._h5.flush()
            faults.point("trajectory.truncate", path)
            for key in FRAME_FIELDS:
                frames[key].resize(keep, axis=0)
            offsets.resize(keep + 1, axis=0)
            for key in CONTACT_FIELDS:
                self._h5["contacts"][key].resize(rows, axis=0)
            self._h5.flush()
            self.count = frames["position"].shape[1]
            self.frames = keep
        except BaseException:
            self._h5.close()
            raise
        return self

    def append(self, time, state, inertia, drum_angle, contacts=None):
        """Append one frame from a ``State``; angular velocity from ``State.angular_velocity(inertia)``.

        contacts : dict of arrays i, j, normal_force, normal (drum parts are
            written as j = -1), or None for no contacts.
        """
        self.append_frame(time, state.position, state.quaternion, state.velocity,
                          state.angular_velocity(inertia), drum_angle, contacts)

    def append_frame(self, time, position, quaternion, velocity, angular_velocity, drum_angle, contacts=None):
        """Append one frame from plain arrays (what the reference-engine parsers call)."""
        n = self.count
        data = {}
        for key, value, width in (("position", position, 3), ("quaternion", quaternion, 4),
                                  ("velocity", velocity, 3), ("angular_velocity", angular_velocity, 3)):
            value = np.asarray(value, dtype=np.float64)
            if value.shape != (n, width):
                raise ValueError(f"{key} has shape {value.shape}, expected ({n}, {width})")
            data[key] = value
        contacts = _contact_arrays(contacts)
        self._write_frame(float(time), float(drum_angle), data, contacts)
        self._commit()

    def _write_frame(self, time, drum_angle, data, contacts):
        """Write frame number ``self.frames`` in full and flush it, without counting it yet."""
        h5, f = self._h5, self.frames
        frames = h5["frames"]
        for key, value in (("time", time), ("drum_angle", drum_angle)):
            frames[key].resize(f + 1, axis=0)
            frames[key][f] = value
        for key, value in data.items():
            frames[key].resize(f + 1, axis=0)
            frames[key][f] = value
            if key == "position":
                faults.point("trajectory.frame", self.path)
        group = h5["contacts"]
        offsets = group["frame_offset"]
        start = int(offsets[f])
        stop = start + len(contacts["i"])
        for key in CONTACT_FIELDS:
            group[key].resize(stop, axis=0)
            if stop > start:
                group[key][start:stop] = contacts[key]
        offsets.resize(f + 2, axis=0)
        offsets[f + 1] = stop
        h5.flush()
        faults.point("trajectory.flushed", self.path)

    def _commit(self):
        self.frames += 1
        self._h5["frames"].attrs["complete"] = self.frames
        self._h5.flush()
        faults.point("trajectory.committed", self.path)

    def sync(self):
        """Flush and fsync the file, so that its counted frames survive a power cut too."""
        self._h5.flush()
        fd = os.open(self.path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def set_species(self, species, rotation_start_time=None):
        """Overwrite /particles/species (assigned when the drum starts turning) and record
        the simulated time (s) at which the rotation began as the root attribute
        ``rotation_start_time``; analysis measures mixing time from it."""
        species = np.asarray(species, dtype=np.int64)
        if species.shape != (self.count,):
            raise ValueError(f"species must have shape ({self.count},)")
        self._h5["particles/species"][...] = species
        if rotation_start_time is not None:
            self._h5.attrs["rotation_start_time"] = float(rotation_start_time)
        self._h5.flush()

    def close(self):
        if self._h5 is not None and self._h5.id.valid:
            self._h5.close()
        self._h5 = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _contact_arrays(contacts):
    if contacts is None:
        return {"i": np.zeros(0, np.int64), "j": np.zeros(0, np.int64),
                "normal_force": np.zeros(0), "normal": np.zeros((0, 3))}
    missing = [key for key in CONTACT_FIELDS if key not in contacts]
    if missing:
        raise ValueError(f"contacts lack {', '.join(missing)} (need {', '.join(CONTACT_FIELDS)})")
    out = {"i": np.asarray(contacts["i"], dtype=np.int64).reshape(-1),
           "j": wall_to_output(np.asarray(contacts["j"]).reshape(-1)),
           "normal_force": np.asarray(contacts["normal_force"], dtype=np.float64).reshape(-1),
           "normal": np.asarray(contacts["normal"], dtype=np.float64).reshape(-1, 3)}
    m = len(out["i"])
    for key in CONTACT_FIELDS:
        if len(out[key]) != m:
            raise ValueError(f"contacts[{key!r}] has {len(out[key])} rows, contacts['i'] has {m}")
    return out


def _allocated_chunks(dataset):
    """The origins (along axis 0) of the chunks of ``dataset`` present in the file."""
    dsid = dataset.id
    found = set()
    if hasattr(dsid, "chunk_iter"):
        dsid.chunk_iter(lambda info: found.add(info.chunk_offset[0]))
    else:  # pragma: no cover - h5py without chunk_iter
        for k in range(dsid.get_num_chunks()):
            found.add(dsid.get_chunk_info(k).chunk_offset[0])
    return found


def _check_chunks(path, h5, frames, rows):
    """Raise TrajectoryError unless every chunk holding frames [0, frames) and contact rows [0, rows) exists.

    A chunk the metadata does not list reads back as zeros without any error;
    this is what a crash in the middle of an HDF5 metadata flush could leave.
    """
    needs = [(h5["frames"][key], frames) for key in FRAME_FIELDS]
    needs.append((h5["contacts/frame_offset"], frames + 1))
    needs += [(h5["contacts"][key], rows) for key in CONTACT_FIELDS]
    for dataset, length in needs:
        if length == 0 or dataset.chunks is None:
            continue
        step = dataset.chunks[0]
        missing = sorted(set(range(0, length, step)) - _allocated_chunks(dataset))
        if missing:
            what = "frame" if dataset.name.startswith("/frames") or dataset.name.endswith("frame_offset") else "row"
            raise TrajectoryError(path, f"damaged trajectory: {dataset.name} lost its chunk at {what} {missing[0]} "
                                        f"({len(missing)} chunk(s) missing below {length})")


def mesh_arrays(vertices, faces, label):
    """A triangle mesh as (vertices (V, 3) float64 m, faces (T, 3) int64); ValueError starting with
    ``label`` when the shapes are wrong or a face index is out of range. The check of the template
    meshes a trajectory stores and the ParaView writer draws."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"{label}: vertices must be (V, 3) and faces (T, 3)")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(f"{label}: face indices out of range")
    return vertices, faces


def _check_file(path):
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such trajectory file")


def open_read(path):
    """The trajectory at ``path`` as an open read-only h5py.File, without HDF5's file lock (a
    live run holds the write lock; its counted frames are still safe to read). Raises
    FileNotFoundError when there is no file and a transient TrajectoryError when HDF5 cannot
    open it. The reader of read_trajectory, and of the analysis's own look at the times."""
    import h5py

    _check_file(path)
    try:
        try:  # a live run holds the write lock; reading its counted frames is still safe
            return h5py.File(path, "r", locking=False)
        except TypeError:  # h5py without the locking option
            return h5py.File(path, "r")
    except OSError as error:
        raise TrajectoryError(path, f"not a readable HDF5 trajectory ({error})", transient=True) from None


def _check_layout(path, h5):
    fmt = h5.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != FORMAT:
        raise TrajectoryError(path, f"not a trajectory (format attribute {fmt!r}, expected {FORMAT!r})")
    version = int(h5.attrs.get("version", -1))
    if version != VERSION:
        raise TrajectoryError(path, f"trajectory version {version}, this build reads {VERSION}")
    needed = ([f"particles/{k}" for k in PARTICLE_FIELDS] + [f"frames/{k}" for k in FRAME_FIELDS]
              + ["contacts/frame_offset"] + [f"contacts/{k}" for k in CONTACT_FIELDS] + ["templates"])
    missing = [k for k in needed if k not in h5]
    if missing:
        raise TrajectoryError(path, f"incomplete trajectory: missing /{missing[0]}")
    if "complete" not in h5["frames"].attrs:
        raise TrajectoryError(path, "incomplete trajectory: /frames has no 'complete' attribute")


def _text(value):
    return value.decode() if isinstance(value, bytes) else str(value)


def read_trajectory(path, frames=None, contacts=True):
    """Read a trajectory into a dict of numpy arrays, complete frames only.

    Keys mirror the layout: ``"particles/species"``, ..., ``"frames/time"``,
    ``"frames/position"``, ..., ``"contacts/frame_offset"``, ``"contacts/i"``,
    ...; plus ``"templates"`` (a list of dicts name, content_hash, file,
    vertices, faces), ``"attrs"`` (format, version, engine) and
    ``"frames_complete"`` (the count of complete frames in the file).

    frames : None (all complete frames), a slice, or a sequence of frame
        indices (negative counts from the end); contacts are then re-packed
        so that ``contacts/frame_offset`` indexes the selected frames.
    contacts : False skips the contact arrays.
    Raises TrajectoryError (a ValueError naming the file) for anything that
    is not a trajectory. A file a live run is writing can be read (HDF5 file
    locking is bypassed; reads that collide with a write are retried).
    """
    path = Path(path)
    for attempt in range(_READ_ATTEMPTS):
        try:
            return _read(path, frames, contacts)
        except FileNotFoundError:
            raise
        except TrajectoryError as error:
            if not error.transient or attempt + 1 == _READ_ATTEMPTS:
                raise
        except OSError as error:  # a live run's writer moved things under our feet: try again
            if attempt + 1 == _READ_ATTEMPTS:
                raise TrajectoryError(path, f"cannot read the trajectory ({error}); if a run is writing it, "
                                            "try again") from None
        time.sleep(0.2)


def _read(path, frames, contacts):
    with open_read(path) as h5:
        _check_layout(path, h5)
        complete = int(h5["frames"].attrs["complete"])
        lengths = {k: h5["frames"][k].shape[0] for k in FRAME_FIELDS}
        lengths["frame_offset"] = h5["contacts/frame_offset"].shape[0] - 1
        short = [k for k, v in lengths.items() if v < complete]
        if short:
            raise TrajectoryError(path, f"corrupt trajectory: {complete} frames counted but /{short[0]} holds fewer")
        if frames is None:
            selection = slice(0, complete, 1)
        elif isinstance(frames, slice):
            start, stop, step = frames.indices(complete)
            selection = slice(start, max(start, stop), 1) if step == 1 else np.arange(start, stop, step)
        else:
            selection = np.asarray(frames, dtype=np.int64).reshape(-1)
            if selection.size and (selection.min() < -complete or selection.max() >= complete):
                raise IndexError(f"{path}: frame index out of range for {complete} complete frames")
            selection = np.where(selection < 0, selection + complete, selection)
        index = np.arange(complete)[selection]
        out = {"attrs": {k: (_text(v) if isinstance(v, (str, bytes)) else v.item() if hasattr(v, "item") else v)
                         for k, v in h5.attrs.items()},
               "frames_complete": complete}
        for key in h5["particles"]:
            out[f"particles/{key}"] = h5["particles"][key][()]
        templates = []
        for k in sorted(h5["templates"], key=int):
            group = h5["templates"][k]
            templates.append({"name": _text(group.attrs["name"]), "content_hash": _text(group.attrs["content_hash"]),
                              "file": _text(group.attrs.get("file", "")),
                              "vertices": group["vertices"][()], "faces": group["faces"][()]})
        out["templates"] = templates
        contiguous = isinstance(selection, slice)
        for key in FRAME_FIELDS:
            dataset = h5["frames"][key]
            if contiguous:
                out[f"frames/{key}"] = dataset[selection.start:selection.stop]
            else:
                out[f"frames/{key}"] = (np.stack([dataset[f] for f in index]) if len(index)
                                        else np.zeros((0,) + dataset.shape[1:], dataset.dtype))
        if contacts:
            group = h5["contacts"]
            offsets = group["frame_offset"][: complete + 1].astype(np.int64)
            if contiguous:
                lo, hi = int(offsets[selection.start]), int(offsets[selection.start + len(index)])
                for key in CONTACT_FIELDS:
                    out[f"contacts/{key}"] = group[key][lo:hi]
                out["contacts/frame_offset"] = offsets[selection.start: selection.start + len(index) + 1] - lo
            else:
                counts = offsets[index + 1] - offsets[index]
                out["contacts/frame_offset"] = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
                for key in CONTACT_FIELDS:
                    dataset = group[key]
                    parts = [dataset[offsets[f]:offsets[f + 1]] for f in index]
                    out[f"contacts/{key}"] = (np.concatenate(parts) if parts
                                              else np.zeros((0,) + dataset.shape[1:], dataset.dtype))
            if int(out["contacts/frame_offset"][-1]) != len(out["contacts/i"]):
                raise TrajectoryError(path, "corrupt trajectory: contact offsets do not match the contact arrays")
    return out


def frame_contacts(data, frame):
    """The contacts of one frame of a :func:`read_trajectory` result, as a dict of arrays."""
    offsets = data["contacts/frame_offset"]
    lo, hi = int(offsets[frame]), int(offsets[frame + 1])
    return {key: data[f"contacts/{key}"][lo:hi] for key in CONTACT_FIELDS}
