"""Reading a run that is still being written sees only complete frames (issue 6, point 8).

While a subprocess ``lsdem run`` writes a few hundred frames, this process
reads the run over and over with ``read_trajectory``, ``lsdem info`` and (when
the analysis package is present) ``analyze_run``. Every read must be
self-consistent: as many times as positions as counted frames, times on the
schedule's grid, unit quaternions (a frame not yet written reads back as
zeros), contact offsets that match the contact arrays, and, once the run has
finished, bit for bit the first frames of the final file.
"""

import json
import time

import numpy as np
import pytest

import faultkit
from lsdem.cli import main as lsdem_main
from lsdem.write.trajectory import TrajectoryError, read_trajectory

FIELDS = ("frames/time", "frames/position", "frames/quaternion", "frames/velocity", "frames/angular_velocity",
          "frames/drum_angle")


def check_read(data, times):
    k = data["frames_complete"]
    for key in FIELDS:
        assert len(data[key]) == k, key
    np.testing.assert_array_equal(data["frames/time"], times[:k])
    if k:
        np.testing.assert_allclose(np.linalg.norm(data["frames/quaternion"], axis=2), 1.0, atol=1e-12)
        assert np.all(np.isfinite(data["frames/position"]))
    offsets = data["contacts/frame_offset"]
    assert len(offsets) == k + 1 and offsets[0] == 0 and np.all(np.diff(offsets) >= 0)
    assert offsets[-1] == len(data["contacts/i"]) == len(data["contacts/normal"])
    return k


def test_live_reads_see_only_complete_frames(tmp_path, capsys):
    case_path = faultkit.write_case(tmp_path, count=16, settle=0.03, duration=0.15, frame=0.001, checkpoint=0.01)
    times, _ = faultkit.expected_times(case_path)
    run_dir = tmp_path / "run"
    process = faultkit.popen(faultkit.start_command(case_path, run_dir))
    try:
        analyze = None
        try:
            from lsdem.analysis.analyze import analyze_run as analyze
        except ImportError:  # the analysis package is written by another task
            pass
        reads, infos, analyses, retries, seen = [], 0, [], 0, 0
        species_seen = []
        deadline = time.monotonic() + 300
        last_analysis = 0.0
        while process.poll() is None:
            assert time.monotonic() < deadline, "the run did not finish"
            if not (run_dir / "trajectory.h5").exists():
                time.sleep(0.01)
                continue
            try:
                data = read_trajectory(run_dir / "trajectory.h5")
            except TrajectoryError as error:  # a clean, retryable refusal is allowed; a wrong answer is not
                assert "try again" in str(error) or "no such" in str(error).lower(), error
                retries += 1
                continue
            k = check_read(data, times)
            assert k >= seen, "the count of complete frames went down"
            seen = k
            reads.append({key: data[key] for key in FIELDS + ("contacts/frame_offset", "contacts/i")})
            species_seen.append((data["particles/species"].copy(), data["attrs"].get("rotation_start_time")))
            capsys.readouterr()
            assert lsdem_main(["info", str(run_dir)]) == 0
            info = json.loads(capsys.readouterr().out)
            infos += 1
            assert info["frames"] >= k and info["particles"] == 16
            if info["frames"]:
                assert info["time_first"] == times[0] and info["time_last"] == times[info["frames"] - 1]
            if analyze is not None and time.monotonic() - last_analysis > 1.5:
                last_analysis = time.monotonic()
                try:
                    metrics = analyze(run_dir, window=None, plots=False)
                except Exception as error:  # noqa: BLE001 - only its own clean refusal is acceptable
                    assert type(error).__name__ == "AnalysisError", repr(error)
                    analyses.append(None)
                else:
                    assert 2 <= metrics["frames"] <= len(times)  # whatever was complete when it looked
                    analyses.append(metrics["frames"])
        _, err = process.communicate(timeout=60)
        assert process.returncode == 0, err
    finally:
        if process.poll() is None:
            process.kill()
    final = read_trajectory(run_dir / "trajectory.h5")
    assert final["frames_complete"] == len(times)
    for data in reads:  # every live read is the beginning of the finished trajectory, bit for bit
        k = len(data["frames/time"])
        for key in FIELDS:
            assert np.array_equal(data[key], final[key][:k]), key
        offsets = data["contacts/frame_offset"]
        assert np.array_equal(offsets, final["contacts/frame_offset"][:k + 1])
        assert np.array_equal(data["contacts/i"], final["contacts/i"][:offsets[-1]])
    initial = (final["frames/position"][0, :, 0] >= 0).astype(np.int64)
    for species, start in species_seen:  # before the drum turns, or after: never half of each
        assert (np.array_equal(species, initial) and start is None) or (
            np.array_equal(species, final["particles/species"]) and start == final["attrs"]["rotation_start_time"]) or (
            np.array_equal(species, final["particles/species"]) and start is None), "a torn species read"
    distinct = len({len(d["frames/time"]) for d in reads})
    print(f"{len(reads)} live reads ({distinct} distinct frame counts), {infos} lsdem info, "
          f"{len(analyses)} analyze_run ({sum(a is None for a in analyses)} refused cleanly), {retries} retried")
    assert len(reads) >= 20 and distinct >= 10, "the reads did not overlap the writing"
