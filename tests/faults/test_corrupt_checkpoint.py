"""A flipped byte in the newest checkpoint: `lsdem run --resume` says so and goes back one checkpoint.

A run is killed right after a checkpoint is renamed into place, and one byte
of that newest checkpoint is flipped: in the stored data of a dataset, in the
HDF5 superblock, or in the file sha256 block that heads every checkpoint. The
resume must print one line on stderr naming the file and why it is rejected,
resume from the checkpoint before it, and give the uninterrupted run bit for
bit. When no good checkpoint is left it refuses with one line (exit status 2)
and leaves every file of the run folder as it was, a checkpoint's stale
temporary file included.
"""

import shutil

import h5py
import pytest

import faultkit
from lsdem.write.checkpoint import CheckpointError, USER_BLOCK, list_checkpoints, load_checkpoint

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def flip_byte(path, where):
    """Flip (XOR 0xFF) one byte of a checkpoint file; ``where`` picks which. Returns its offset."""
    if where == "dataset":  # a byte inside the stored velocities
        with h5py.File(path, "r") as h5:
            offset = h5["state/velocity"].id.get_offset() + 13
    elif where == "superblock":  # the superblock's size-of-offsets byte (8 in every file h5py writes)
        offset = path.read_bytes().index(HDF5_SIGNATURE) + 13
    else:  # a hex digit of the file sha256 in the user block
        offset = len(b"lsdem-checkpoint file sha256 ") + 7
    with open(path, "r+b") as handle:
        handle.seek(offset)
        byte = handle.read(1)
        handle.seek(offset)
        handle.write(bytes([byte[0] ^ 0xFF]))
    return offset


def snapshot(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def stderr_lines(text):
    return [line for line in text.splitlines() if line.strip()]


KILLS = {"after a checkpoint": "checkpoint.renamed@5=kill",
         # the second checkpoint complete in its temporary file: one checkpoint in place
         "in a checkpoint": "checkpoint.tmp@2=kill"}


@pytest.fixture(scope="module")
def killed_runs(tmp_path_factory, tiny_reference):
    """Run folders of the tiny case killed at each of KILLS (each test works on a copy)."""
    case_path, _ = tiny_reference
    folder = tmp_path_factory.mktemp("killed")
    for name, fault in KILLS.items():
        done = faultkit.run_lsdem("run", case_path, "--out", folder / name, "--threads", "1", fault=fault)
        assert done.returncode == -9, done.stderr
    return folder


def killed_run(tmp_path, killed_runs, name):
    run_dir = tmp_path / "run"
    shutil.copytree(killed_runs / name, run_dir)
    return run_dir


@pytest.mark.parametrize("where", ["dataset", "superblock", "user block"])
def test_a_corrupt_newest_checkpoint_is_named_and_the_run_resumes_from_the_one_before(tmp_path, tiny_reference,
                                                                                        killed_runs, where):
    case_path, reference_dir = tiny_reference
    run_dir = killed_run(tmp_path, killed_runs, "after a checkpoint")
    found = list_checkpoints(run_dir)
    assert len(found) >= 2
    (_, previous), (_, newest) = found[-2], found[-1]
    flip_byte(newest, where)
    done = faultkit.run_lsdem("run", "--resume", run_dir, "--threads", "1")
    assert done.returncode == 0, done.stderr
    warnings = [line for line in stderr_lines(done.stderr) if "warning" in line]
    assert len(warnings) == 1, done.stderr
    assert str(newest) in warnings[0] and previous.name in warnings[0], warnings[0]
    assert any(reason in warnings[0] for reason in ("sha256 mismatch", "damaged")), warnings[0]
    assert f"from {previous.name}" in done.stderr  # the resume line names the checkpoint it used
    assert "Traceback" not in done.stderr
    faultkit.assert_complete_run(run_dir, case_path)
    faultkit.assert_same_run(reference_dir, run_dir)


@pytest.mark.parametrize("where", ["dataset", "superblock"])
def test_no_good_checkpoint_left_refuses_with_one_line_and_changes_nothing(tmp_path, killed_runs, where):
    run_dir = killed_run(tmp_path, killed_runs, "in a checkpoint")
    found = list_checkpoints(run_dir)
    assert len(found) == 1
    assert [p.name for p in (run_dir / "checkpoints").iterdir() if p.name.endswith(".tmp")]
    flip_byte(found[0][1], where)
    before = snapshot(run_dir)
    done = faultkit.run_lsdem("run", "--resume", run_dir, "--threads", "1")
    assert done.returncode == 2, done.stderr
    lines = stderr_lines(done.stderr)
    assert len(lines) == 1, done.stderr
    assert str(found[0][1]) in lines[0] and "no good checkpoint" in lines[0], lines[0]
    assert any(reason in lines[0] for reason in ("sha256 mismatch", "damaged")), lines[0]
    after = snapshot(run_dir)
    assert sorted(after) == sorted(before)
    changed = [name for name in before if before[name] != after[name]]
    assert not changed, f"the refused resume changed {changed}"


def test_every_flipped_byte_of_a_checkpoint_is_caught_before_hdf5_parses_it(tmp_path, killed_runs):
    """Each byte of the user block, the superblock and the object headers (the first 4 KiB), and
    every 61st byte after them, flipped in turn: each copy must be rejected with a CheckpointError.
    Without the file sha256 checked first, some of these flips crash the HDF5 library (a
    segmentation fault reading an attribute), which no except clause can catch."""
    source = list_checkpoints(killed_runs / "after a checkpoint")[-1][1]
    original = source.read_bytes()
    assert original.index(HDF5_SIGNATURE) == USER_BLOCK
    load_checkpoint(source)
    copy = tmp_path / source.name
    offsets = list(range(min(4096, len(original)))) + list(range(4096, len(original), 61))
    reasons = set()
    for offset in offsets:
        damaged = bytearray(original)
        damaged[offset] ^= 0xFF
        copy.write_bytes(damaged)
        with pytest.raises(CheckpointError) as caught:
            load_checkpoint(copy)
        message = str(caught.value)
        assert message.startswith(f"{copy}: ") and "\n" not in message, message
        reasons.add(message[len(f"{copy}: "):])
    print(f"\n{len(offsets)} flips of {len(original)} bytes, all rejected:", *sorted(reasons), sep="\n  ")


def test_a_checkpoint_without_the_user_block_still_loads_and_its_data_is_still_checked(tmp_path, killed_runs):
    """Checkpoints written before the file sha256 existed have no user block: they load as they are
    (the same arrays), and a flipped data byte is still caught, by the sha256 over the arrays."""
    source = list_checkpoints(killed_runs / "after a checkpoint")[-1][1]
    legacy = tmp_path / source.name
    legacy.write_bytes(source.read_bytes()[USER_BLOCK:])  # HDF5 addresses count from the superblock
    assert legacy.read_bytes().startswith(HDF5_SIGNATURE)
    new, old = load_checkpoint(source), load_checkpoint(legacy)
    assert new[0] == old[0] and sorted(new[3]) == sorted(old[3])
    for name in ("position", "velocity", "quaternion", "angular_momentum"):
        assert (getattr(new[1], name) == getattr(old[1], name)).all(), name
    flip_byte(legacy, "dataset")
    with pytest.raises(CheckpointError, match="sha256 mismatch: the checkpoint is corrupted"):
        load_checkpoint(legacy)
