"""Atomic file writes, and reads that name the file, for the whole project.

A file is written under a temporary name in its own folder and renamed over its target with
``os.replace`` (atomic within one file system): a reader finds the old file or the new one,
never half of one, and a failed write leaves no temporary behind. The temporary names are
fixed by each caller's history, since the clean-up code of run folders (lsdem.run) and the
ParaView writer recognise them: ``.<name>.<random>.tmp`` by default (``tempfile.mkstemp``).

Durability: ``fsync=True`` (the default of the text and JSON writers) flushes the file's data
to disk before the rename, so that after a power cut the target holds either the old or the
new text; ``fsync=False`` leaves that to the OS (the reference decks, rewritten from scratch
whenever lost). Permissions: a mkstemp file is 0600; ``mode=None`` gives the written file the
usual 0666 less the umask, an explicit ``mode`` is set with chmod before the rename.

This module lives in shtools, the package lsdem and reference build on (shtools imports
neither), so that all three write through the same code.
"""

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

__all__ = ["write_text", "write_bytes", "write_json", "replacing", "fsync_file", "fsync_folder", "read_or_raise"]


def _usual_mode():
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _write(path, data, binary, fsync, mode):
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    if mode is None:
        os.fchmod(fd, _usual_mode())  # mkstemp makes 0600; give the file the usual permissions
    try:
        with os.fdopen(fd, "wb" if binary else "w") as handle:
            handle.write(data)
            if fsync:
                handle.flush()
                os.fsync(handle.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text(path, text, *, fsync=True, mode=None):
    """Write ``text`` (str) to ``path`` atomically; ``fsync`` and ``mode`` as in the module notes."""
    _write(path, text, False, fsync, mode)


def write_bytes(path, data, *, fsync=True, mode=None):
    """Write ``data`` (bytes) to ``path`` atomically; ``fsync`` and ``mode`` as in the module notes."""
    _write(path, data, True, fsync, mode)


def write_json(path, record, *, indent=2, default=None, fsync=True, mode=None, **dumps_options):
    """Write ``record`` as JSON text (``json.dumps(record, indent=indent, default=default,
    **dumps_options)`` and a final newline) to ``path`` atomically."""
    write_text(path, json.dumps(record, indent=indent, default=default, **dumps_options) + "\n", fsync=fsync,
               mode=mode)


@contextmanager
def replacing(path, temporary=None, *, prefix=None, suffix=".tmp", mode=None, sync_folder=False):
    """A temporary file to write ``path`` through, for writers that want a file name (HDF5,
    numpy, VTK, matplotlib): yields its name; when the block ends without an exception the
    temporary is renamed over ``path``, and otherwise (or if the rename fails) it is removed.

    ``temporary``: the name to use (in ``path``'s folder); by default a fresh, empty, closed
    ``tempfile.mkstemp`` file ``<prefix><random><suffix>`` beside ``path``, ``prefix``
    defaulting to ``.<name>.``. ``mode``: chmod before the rename (None keeps what the writer
    made). The file itself is not fsynced here: call :func:`fsync_file` in the block where it
    matters; ``sync_folder`` fsyncs the folder after the rename (:func:`fsync_folder`), so that
    the new name survives a power cut too.
    """
    path = Path(path)
    if temporary is None:
        fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}." if prefix is None else prefix,
                                         suffix=suffix)
        os.close(fd)
    try:
        yield temporary
        if mode is not None:
            os.chmod(temporary, mode)
        os.replace(temporary, path)
        if sync_folder:
            fsync_folder(path.parent)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)


def fsync_file(path):
    """Flush the data of the file at ``path`` to disk (reopened for writing, as fsync needs on
    some systems; its contents are untouched)."""
    with open(path, "rb+") as handle:
        os.fsync(handle.fileno())


def fsync_folder(folder):
    """Flush a folder's entries (a rename just made in it) to disk, where the system allows it;
    a folder that cannot be opened or synced is passed over (some file systems refuse)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def read_or_raise(path, error, *, what="", encoding=None, not_text="not a text file"):
    """The contents of ``path``: bytes, or text when ``encoding`` is given ("locale" for the
    platform's, as ``Path.read_text()`` reads).

    A file that cannot be read raises ``error(message)``, without the OSError chained to it:
    ``"cannot read <what>: <the OS's reason>"`` (``"cannot read: <reason>"`` without ``what``);
    text that does not decode raises ``error(not_text)``. ``error`` builds the caller's
    exception from the message, e.g. ``lambda message: ShapeFileError(path, message)``, which
    names the file.
    """
    path = Path(path)
    try:
        return path.read_bytes() if encoding is None else path.read_text(encoding=encoding)
    except UnicodeDecodeError:
        raise error(not_text) from None
    except OSError as failure:
        raise error(f"cannot read {what}: {failure.strerror or failure}" if what
                    else f"cannot read: {failure.strerror or failure}") from None
