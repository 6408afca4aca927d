"""shtools.atomic: atomic writes leave the old file or the new one, and no temporary; reads name the file."""

import json
import os
import stat

import pytest

from shtools import atomic


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


def _usual():
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def test_write_text_bytes_and_json_replace_the_file(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("old")
    atomic.write_text(path, "new\n")
    assert path.read_text() == "new\n"
    assert _mode(path) == _usual()
    atomic.write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    atomic.write_json(tmp_path / "c.json", {"x": 1.5}, indent=1, fsync=False, mode=0o640)
    assert (tmp_path / "c.json").read_text() == json.dumps({"x": 1.5}, indent=1) + "\n"
    assert _mode(tmp_path / "c.json") == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.bin", "c.json"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.json"
    path.write_text("old")
    with pytest.raises(TypeError):
        atomic.write_json(path, {"x": object()})
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_replacing_renames_on_success_and_removes_on_failure(tmp_path):
    path = tmp_path / "frame.vtp"
    with atomic.replacing(path, tmp_path / ".frame.tmp.vtp", mode=0o644, sync_folder=True) as tmp:
        assert str(tmp).endswith(".frame.tmp.vtp")
        with open(tmp, "w") as handle:
            handle.write("one")
        atomic.fsync_file(tmp)
    assert path.read_text() == "one" and _mode(path) == 0o644
    atomic.fsync_folder(tmp_path)
    atomic.fsync_folder(tmp_path / "no such folder")  # passed over
    with pytest.raises(RuntimeError):
        with atomic.replacing(path) as tmp:
            assert os.path.basename(tmp).startswith(".frame.vtp.") and tmp.endswith(".tmp")
            with open(tmp, "w") as handle:
                handle.write("two")
            raise RuntimeError("the writer failed")
    assert path.read_text() == "one"
    assert [p.name for p in tmp_path.iterdir()] == ["frame.vtp"]


class NamedError(Exception):
    def __init__(self, path, message):
        super().__init__(f"{path}: {message}")


def test_read_or_raise_names_the_file_and_the_reason(tmp_path):
    path = tmp_path / "shape.anm"
    path.write_bytes(b"1 2\n")
    assert atomic.read_or_raise(path, lambda m: NamedError(path, m)) == b"1 2\n"
    assert atomic.read_or_raise(path, lambda m: NamedError(path, m), encoding="utf-8") == "1 2\n"
    missing = tmp_path / "missing.toml"
    with pytest.raises(NamedError, match=r"missing\.toml: cannot read: No such file or directory") as caught:
        atomic.read_or_raise(missing, lambda m: NamedError(missing, m))
    assert caught.value.__cause__ is None and caught.value.__suppress_context__
    with pytest.raises(NamedError, match="cannot read the case file: No such file or directory"):
        atomic.read_or_raise(missing, lambda m: NamedError(missing, m), what="the case file")
    (tmp_path / "binary").write_bytes(b"\xff\xfe\xfa")
    with pytest.raises(NamedError, match="binary: not UTF-8 text"):
        atomic.read_or_raise(tmp_path / "binary", lambda m: NamedError(tmp_path / "binary", m), encoding="utf-8",
                             not_text="not UTF-8 text")
