"""A full disk or a read-only output folder: a clear error, the last checkpoint intact, the run resumable
(issue 6, point 7).

* Before the run starts: ``--out`` naming a file, or a folder below a file,
  or a folder that cannot be written (permission bits where they bite, i.e.
  not as root; a read-only tmpfs mount where the machine allows mounting)
  fails in one line and writes nothing.
* During the run, ENOSPC at a chosen write (the LSDEM_FAULT hook, which
  always works) and a real tiny tmpfs that fills up (where mounting is
  allowed): the run stops in one line saying how to resume, every
  checkpoint left is whole, and once there is room ``lsdem run --resume``
  finishes the run bit-identically to an uninterrupted one.
"""

import os
import shutil
import subprocess
import uuid
from pathlib import Path

import pytest

import faultkit
from faultkit import run_cli
from lsdem.write import faults
from lsdem.write.checkpoint import list_checkpoints, load_checkpoint
from lsdem.write.trajectory import read_trajectory

pytestmark = pytest.mark.usefixtures("one_thread")


def final_error(status, err):
    assert status == 2, err
    assert "Traceback" not in err and "HDF5-DIAG" not in err, err
    errors = [line for line in err.splitlines() if "error" in line.lower()]
    assert len(errors) == 1, err
    assert err.strip().splitlines()[-1] == errors[0] and errors[0].startswith("lsdem run: error: "), err
    return errors[0]


# ----------------------------------------------------------------------------- mounts
def _mount(*args):
    return subprocess.run(["mount", *args], capture_output=True, text=True)


@pytest.fixture
def tmpfs(tmp_path):
    """mount(options) -> a fresh tmpfs mount point under tmp_path; skips where mounting is not allowed."""
    mounted = []

    def mount(options):
        point = tmp_path / f"mnt_{uuid.uuid4().hex[:8]}"
        point.mkdir()
        if shutil.which("mount") is None:
            pytest.skip("no mount command on this machine")
        done = _mount("-t", "tmpfs", "-o", options, "lsdem-test", str(point))
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip() or done.returncode}); "
                        "the injected-ENOSPC tests cover the same paths")
        mounted.append(point)
        return point

    yield mount
    for point in reversed(mounted):
        subprocess.run(["umount", "-l", str(point)], capture_output=True)


def remount(point, options):
    done = _mount("-o", f"remount,{options}", str(point))
    assert done.returncode == 0, done.stderr


# ----------------------------------------------------------------------------- before the run
def test_out_naming_a_file_fails_before_anything(tmp_path, capfd):
    case_path = faultkit.write_case(tmp_path)
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a folder")
    for out, needle in ((blocker, "exists and is not a folder"), (blocker / "run", "is a file, not a folder")):
        before = faultkit.folder_listing(tmp_path)
        status, err = run_cli(capfd, "run", case_path, "--out", out)
        line = final_error(status, err)
        assert needle in line and str(out) in line, line
        assert faultkit.folder_listing(tmp_path) == before
    assert blocker.read_text() == "a file, not a folder"


def test_out_without_write_permission_fails_before_anything(tmp_path, capfd):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        probe = locked / "probe"
        try:
            probe.write_text("x")
        except PermissionError:
            pass
        else:
            probe.unlink()
            pytest.skip("running as root: permission bits do not stop writes here (the read-only mount "
                        "test covers an unwritable folder)")
        case_path = faultkit.write_case(tmp_path)
        status, err = run_cli(capfd, "run", case_path, "--out", locked / "run")
        line = final_error(status, err)
        assert "cannot write in" in line and "Permission denied" in line, line
        assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o755)


def test_read_only_folder_fails_before_anything(tmp_path, tmpfs, capfd):
    point = tmpfs("ro,size=64k")
    case_path = faultkit.write_case(tmp_path)
    for out in (point / "run", point):
        status, err = run_cli(capfd, "run", case_path, "--out", out)
        line = final_error(status, err)
        assert "cannot write in" in line and "Read-only file system" in line, line
    assert list(point.iterdir()) == []


def test_resuming_in_a_read_only_folder_fails_cleanly(tmp_path, tmpfs, tiny_reference, capfd):
    _, reference_dir = tiny_reference
    point = tmpfs("size=8m")
    shutil.copytree(reference_dir, point / "run")
    before = faultkit.folder_listing(point / "run")
    remount(point, "ro")
    status, err = run_cli(capfd, "run", "--resume", point / "run")
    line = final_error(status, err)
    assert "cannot write in the run folder" in line and "Read-only file system" in line, line
    assert faultkit.folder_listing(point / "run") == before


def test_too_little_space_to_start_fails_before_anything(tmp_path, tmpfs, capfd):
    point = tmpfs("size=256k")  # the template alone needs more
    case_path = faultkit.write_case(tmp_path)
    status, err = run_cli(capfd, "run", case_path, "--out", point / "run")
    line = final_error(status, err)
    assert "free on its disk" in line and "needs about" in line, line
    assert list(point.iterdir()) == []


# ----------------------------------------------------------------------------- during the run
def assert_stopped_resumably(run_dir, line):
    assert "resume with `lsdem run --resume" in line, line
    found = list_checkpoints(run_dir)
    assert found, "no checkpoint left"
    for _, path in found:  # whole, sha256-checked
        load_checkpoint(path)
    assert not [p for p in (run_dir / "checkpoints").iterdir() if p.name.startswith(".")], "a temporary left"
    assert f"the last good checkpoint (step {found[-1][0]}) is kept" in line, line
    clock = load_checkpoint(found[-1][1])[0]
    assert read_trajectory(run_dir / "trajectory.h5", contacts=False)["frames_complete"] >= clock.frames


@pytest.mark.parametrize("where", ["checkpoint.write@3", "checkpoint.tmp@3", "trajectory.frame@9",
                                   "thermo.row@9", "paraview.frame@9"])
def test_enospc_at_a_write_keeps_the_last_checkpoint(where, tmp_path, tiny_reference, capfd, monkeypatch):
    case_path, reference_dir = tiny_reference
    run_dir = tmp_path / "run"
    monkeypatch.setenv(faults.ENV, f"{where}=enospc")
    faults._hits.clear()
    status, err = run_cli(capfd, "run", case_path, "--out", run_dir)
    line = final_error(status, err)
    with capfd.disabled():
        print(line)
    assert "No space left on device" in line and f"injected by LSDEM_FAULT at {where.split('@')[0]}" in line, line
    assert_stopped_resumably(run_dir, line)
    monkeypatch.delenv(faults.ENV)
    status, err = run_cli(capfd, "run", "--resume", run_dir)
    assert status == 0, err
    faultkit.assert_complete_run(run_dir, case_path)
    faultkit.assert_same_run(reference_dir, run_dir)


def test_a_real_full_disk_keeps_the_last_checkpoint(tmp_path, tmpfs, tiny_reference, capfd):
    """A tmpfs that holds the start of the run but not all of it; then made larger, and resumed."""
    case_path, reference_dir = tiny_reference
    total = sum(p.stat().st_size for p in reference_dir.rglob("*") if p.is_file())
    template = (reference_dir / "template_0.h5").stat().st_size
    size = (template + (total - template) // 3) // 4096 * 4096
    point = tmpfs(f"size={size}")
    run_dir = point / "run"
    status, err = run_cli(capfd, "run", case_path, "--out", run_dir)
    line = final_error(status, err)
    with capfd.disabled():
        print(line)
    assert "No space left on device" in line, line
    assert_stopped_resumably(run_dir, line)
    remount(point, f"size={4 * total}")
    status, err = run_cli(capfd, "run", "--resume", run_dir)
    assert status == 0, err
    faultkit.assert_complete_run(run_dir, case_path)
    faultkit.assert_same_run(reference_dir, run_dir)


# ----------------------------------------------------------------------------- shtools convert
def _convert_into_full_disk(tmpfs, capsys):
    from shtools import cli

    point = tmpfs("size=200k")  # room for the template and a mesh or two, not for every format
    out = point / "out"
    anm = faultkit.REPO / "cases" / "shapes" / "degree" / "N03_S0.85.anm"
    capsys.readouterr()
    status = cli.main(["convert", str(anm), "--out", str(out), "--mesh-level", "3", "--nodes", "50",
                       "--cells-per-diameter", "6"])
    captured = capsys.readouterr()
    return status, captured, out


def test_convert_into_a_full_disk_leaves_only_whole_files(tmpfs, capsys):
    import trimesh

    from shtools import template as templates

    status, captured, out = _convert_into_full_disk(tmpfs, capsys)
    assert status == 2 and "Traceback" not in captured.err, captured.err
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1 and "No space left on device" in lines[0], lines
    left = sorted(out.iterdir()) if out.exists() else []
    assert not [p.name for p in left if p.name.startswith(".")], "a temporary file was left"
    for path in left:  # whatever was written is whole
        if path.suffix == ".h5":
            templates.load(path)
        elif path.suffix in (".stl", ".ply", ".obj"):
            assert len(trimesh.load(path, force="mesh").faces) > 0


def test_convert_into_a_full_disk_leaves_nothing_and_names_the_file(tmpfs, capsys):
    status, captured, out = _convert_into_full_disk(tmpfs, capsys)
    assert status == 2
    assert str(out) in captured.err, captured.err
    assert not out.exists() or not list(out.iterdir()), sorted(p.name for p in out.iterdir())
