"""RUN/checkpoints/step_XXXXXXXXXX.h5: everything a run needs to continue bit for bit.

A checkpoint holds the ``State`` arrays, the contact store as a unit (the ``SAVED`` arrays of
``lsdem.contacts.ContactStore``: pair list, slots, springs, anchors, pair results, reference
positions), the ``Clock`` scalars including the RNG state, and an ``extra`` dict (JSON values
and/or numpy arrays at its top level). Arrays are stored as they are (dtype and shape),
everything else as JSON: exact for Python and numpy ints and floats, while tuples and nested
arrays come back as lists. A sha256 over all of it is stored and checked on load.

Format versions: 2 keeps the contact store in its own group (``contacts/``); 1 kept a never
filled ``ContactHistory`` and the real contact arrays among the extra arrays. A version 1 file
is refused with a CheckpointError that says so (it cannot be resumed by this build).

The file starts with a 512-byte HDF5 user block (which HDF5 readers skip)
holding a sha256 of every byte after it. It is checked before the HDF5 library
parses anything: a flipped byte in the superblock or an object header can
crash the library (a segmentation fault, seen with h5py 3), not just make it
raise. Files without the block (written before it existed) are parsed as they
are, with only the inner sha256 to check them.

Files are written under a temporary name in the same folder, fsynced and
renamed, so a checkpoint either exists whole or not at all; the oldest beyond
``keep`` are then deleted, and so are checkpoints of later steps than the one
written (they belong to a timeline the resumed run abandoned).
"""

import hashlib
import json
import os
import re
import tempfile
from dataclasses import fields
from pathlib import Path

import numpy as np

from shtools import atomic

from ..contacts import ContactStore
from ..state import Clock, State
from . import faults

FORMAT = "lsdem-checkpoint"
VERSION = 2
FOLDER = "checkpoints"
NAME = "step_{:010d}.h5"
_PATTERN = re.compile(r"^step_(\d{10,})\.h5$")
USER_BLOCK = 512  # bytes before the HDF5 superblock (HDF5's smallest user block)
_FILE_DIGEST = b"lsdem-checkpoint file sha256 "  # then 64 hex digits and a newline; zeros to USER_BLOCK
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
# Every field of the dataclasses is stored, so a field added to them later is checkpointed too.
STATE_FIELDS = tuple(f.name for f in fields(State))
CONTACT_FIELDS = ContactStore.SAVED
CLOCK_FIELDS = tuple(f.name for f in fields(Clock))


class CheckpointError(ValueError):
    """An unreadable, corrupt or foreign checkpoint file; the message names it."""

    def __init__(self, path, message):
        self.path = str(path)
        super().__init__(f"{self.path}: {' '.join(str(message).split())}")  # one line (HDF5 errors span several)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):  # e.g. the key of an MT19937 state; comes back as a list
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _dumps(value):
    return json.dumps(value, sort_keys=True, default=_json_default, allow_nan=True)


def _digest(arrays, clock_text, extra_text):
    digest = hashlib.sha256()
    for key in sorted(arrays):
        value = np.ascontiguousarray(arrays[key])
        digest.update(key.encode() + b"\0" + str(value.dtype).encode() + str(value.shape).encode())
        digest.update(value.tobytes())
    digest.update(b"clock\0" + clock_text.encode())
    digest.update(b"extra\0" + extra_text.encode())
    return digest.hexdigest()


def _file_sha256(handle):
    """sha256 (hex) of the bytes of an open binary file after its user block."""
    digest = hashlib.sha256()
    handle.seek(USER_BLOCK)
    for chunk in iter(lambda: handle.read(1 << 20), b""):
        digest.update(chunk)
    return digest.hexdigest()


def _file_header(hexdigest):
    text = _FILE_DIGEST + hexdigest.encode("ascii") + b"\n"
    return text + bytes(USER_BLOCK - len(text))


def verify_file(path):
    """Check a checkpoint's bytes against the sha256 of its user block before HDF5 reads them.

    Raises CheckpointError naming the file when the block or any byte after it is damaged.
    Returns False for a file without the block (one written before it existed, parsed unchecked).
    """
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            head = handle.read(USER_BLOCK)
            if head.startswith(_HDF5_SIGNATURE):
                return False
            if len(head) < USER_BLOCK:
                raise CheckpointError(path, f"truncated: {len(head)} bytes, not even the {USER_BLOCK}-byte header")
            if not head.startswith(_FILE_DIGEST):
                raise CheckpointError(path, "not a checkpoint, or its header is damaged (no file sha256 where "
                                            "it belongs)")
            stored = head[len(_FILE_DIGEST):len(_FILE_DIGEST) + 64]
            if not re.fullmatch(rb"[0-9a-f]{64}", stored) or head != _file_header(stored.decode("ascii")):
                raise CheckpointError(path, "its header is damaged (the file sha256 block is not well formed)")
            if _file_sha256(handle) != stored.decode("ascii"):
                raise CheckpointError(path, "sha256 mismatch over the file: the checkpoint is corrupted")
    except OSError as error:
        raise CheckpointError(path, f"cannot read it ({error.strerror or error})") from None
    return True


def checkpoint_dir(run_dir):
    return Path(run_dir) / FOLDER


def list_checkpoints(run_dir):
    """(step, path) of the checkpoint files in the run folder, oldest first (temp files ignored)."""
    folder = checkpoint_dir(run_dir)
    if not folder.is_dir():
        return []
    found = []
    for item in folder.iterdir():
        match = _PATTERN.match(item.name)
        if match and item.is_file():
            found.append((int(match.group(1)), item))
    return sorted(found)


def _split_extra(extra):
    arrays, plain = {}, {}
    for key, value in (extra or {}).items():
        if not isinstance(key, str) or "/" in key:
            raise ValueError(f"checkpoint extra keys must be strings without '/', got {key!r}")
        if isinstance(value, np.ndarray):
            arrays[key] = value
        else:
            plain[key] = value
    return arrays, plain


def save_checkpoint(run_dir, clock, state, contacts, extra=None, keep=3):
    """Write ``checkpoints/step_%010d.h5`` for ``clock.step`` atomically; returns its path.

    contacts: the ContactStore (or a mapping of its ``SAVED`` arrays), saved whole.
    Keeps the newest ``keep`` checkpoints and deletes any of a later step than this one.
    """
    import h5py

    if keep < 1:
        raise ValueError(f"keep must be at least 1, got {keep}")
    folder = checkpoint_dir(run_dir)
    folder.mkdir(parents=True, exist_ok=True)
    step = int(clock.step)
    if step < 0:
        raise ValueError(f"clock.step must be >= 0, got {step}")
    held = contacts.arrays() if isinstance(contacts, ContactStore) else contacts
    missing = [k for k in CONTACT_FIELDS if k not in held]
    if missing:
        raise ValueError(f"the contacts to checkpoint lack {', '.join(missing)}")
    arrays = {f"state/{k}": np.asarray(getattr(state, k)) for k in STATE_FIELDS}
    arrays.update({f"contacts/{k}": np.asarray(held[k]) for k in CONTACT_FIELDS})
    extra_arrays, extra_plain = _split_extra(extra)
    arrays.update({f"extra/{k}": v for k, v in extra_arrays.items()})
    clock_record = {k: getattr(clock, k) for k in CLOCK_FIELDS}
    clock_record["step"] = step
    clock_text, extra_text = _dumps(clock_record), _dumps(extra_plain)

    path = folder / NAME.format(step)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        faults.point("checkpoint.write", tmp)
        with h5py.File(tmp, "w", userblock_size=USER_BLOCK) as h5:
            h5.attrs["format"] = FORMAT
            h5.attrs["version"] = VERSION
            h5.attrs["clock"] = clock_text
            h5.attrs["extra"] = extra_text
            h5.attrs["sha256"] = _digest(arrays, clock_text, extra_text)
            for key, value in arrays.items():
                h5.create_dataset(key, data=value)
        with open(tmp, "r+b") as handle:
            header = _file_header(_file_sha256(handle))
            handle.seek(0)
            handle.write(header)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o644)
        faults.point("checkpoint.tmp", tmp)
        os.replace(tmp, path)
        atomic.fsync_folder(folder)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    faults.point("checkpoint.renamed", path)
    _prune(run_dir, step, keep)
    return path


def _prune(run_dir, step, keep):
    existing = list_checkpoints(run_dir)
    for other, item in existing:
        if other > step:
            item.unlink()
    older = [item for other, item in existing if other <= step]
    for item in older[:-keep]:
        item.unlink()
    for item in checkpoint_dir(run_dir).iterdir():  # temp files of an interrupted save
        if item.name.startswith(".step_") and item.name.endswith(".tmp"):
            item.unlink()


def load_checkpoint(path):
    """(clock, state, contacts, extra) from a checkpoint, after checking its sha256; contacts is
    {name: array} of the contact store's ``SAVED`` arrays (``Simulation.restore_contacts``)."""
    import h5py

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such checkpoint")
    verify_file(path)
    try:
        h5 = h5py.File(path, "r")
    except OSError as error:
        raise CheckpointError(path, f"not a readable HDF5 checkpoint ({error})") from None
    try:
        with h5:
            if h5.attrs.get("format") != FORMAT:
                raise CheckpointError(path, "not a checkpoint (missing format attribute)")
            version = int(h5.attrs.get("version", -1))
            if 0 <= version < VERSION:
                raise CheckpointError(path, f"checkpoint format version {version} is older than this build's "
                                            f"{VERSION} (which saves the contact store as a unit): this build "
                                            "cannot resume it; start the run again, or resume it with the lsdem "
                                            "version that wrote it")
            if version != VERSION:
                raise CheckpointError(path, f"checkpoint version {version}, this build reads {VERSION}")
            clock_text = str(h5.attrs["clock"])
            extra_text = str(h5.attrs["extra"])
            stored = str(h5.attrs["sha256"])
            arrays = {}

            def collect(name, item):
                if isinstance(item, h5py.Dataset):
                    arrays[name] = np.asarray(item[()])

            h5.visititems(collect)
    except CheckpointError:
        raise
    except (KeyError, OSError, ValueError, RuntimeError) as error:
        raise CheckpointError(path, f"corrupt checkpoint ({error})") from None
    if _digest(arrays, clock_text, extra_text) != stored:
        raise CheckpointError(path, "sha256 mismatch: the checkpoint is corrupted")
    missing = [k for k in [f"state/{f}" for f in STATE_FIELDS] + [f"contacts/{f}" for f in CONTACT_FIELDS]
               if k not in arrays]  # (an older file lacking a newer field cannot resume bit for bit)
    if missing:
        raise CheckpointError(path, f"incomplete checkpoint: missing /{missing[0]}")
    record = json.loads(clock_text)
    clock = Clock(**{k: record[k] for k in CLOCK_FIELDS if k in record})  # older files: defaults
    state = State(**{k: arrays[f"state/{k}"] for k in STATE_FIELDS})
    contacts = {k: arrays[f"contacts/{k}"] for k in CONTACT_FIELDS}
    extra = json.loads(extra_text)
    extra.update({k[len("extra/"):]: v for k, v in arrays.items() if k.startswith("extra/")})
    return clock, state, contacts, extra


def latest_checkpoint(run_dir):
    """Path of the newest checkpoint that loads and verifies, or None.

    Temp files are ignored; an unreadable or corrupt newest file is skipped
    in favour of the one before it.
    """
    for _, path in reversed(list_checkpoints(run_dir)):
        try:
            load_checkpoint(path)
        except (CheckpointError, OSError):
            continue
        return path
    return None


def load_latest(run_dir, on_skip=None):
    """(path, clock, state, contacts, extra) of the newest good checkpoint, or None (reads it once).

    on_skip : called with the CheckpointError of each newer file passed over as unreadable or
        corrupt, before the good one is returned (a caller reports them; nothing is changed on disk).
    """
    for _, path in reversed(list_checkpoints(run_dir)):
        try:
            return (path, *load_checkpoint(path))
        except OSError as error:
            error = CheckpointError(path, f"cannot read it ({error.strerror or error})")
        except CheckpointError as error_:
            error = error_
        if on_skip is not None:
            on_skip(error)
    return None
