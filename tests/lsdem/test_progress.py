"""Live progress: the rate-limited line, the study's aggregate line read from run folders and logs,
a real study's start/end lines, the engine runs' progress, and a fill that progress does not change."""

import io
import re
from pathlib import Path

import numpy as np
import pytest

from lsdem import fill
from lsdem.progress import LiveLine, seconds_text
from lsdem.study import CaseSpec, StudyProgress, run_study
from reference.engines import EngineProgress
from tinycases import STUDY_DRUM

BASE = STUDY_DRUM


class Clock:
    def __init__(self, now=0.0):
        self.now = now

    def __call__(self):
        return self.now


def test_plain_lines_come_at_most_once_an_interval_and_only_when_changed():
    clock, written = Clock(1000.0), []
    line = LiveLine(io.StringIO(), interval=30.0, tty=False, write=written.append, clock=clock)
    line.update("a")  # the first plain line comes one interval in
    clock.now = 1029.9
    line.update("b")
    assert written == []
    clock.now = 1030.0
    line.update("c")
    clock.now = 1045.0
    line.update("d")
    line.print("a permanent line")  # not rate limited
    assert written == ["c", "a permanent line"]
    clock.now = 1061.0
    line.update("c")  # the same text as the last plain line: not repeated
    assert written == ["c", "a permanent line"]
    line.update("e")
    clock.now = 1062.0
    line.update("f")
    line.close("the end")
    assert written == ["c", "a permanent line", "e", "the end"]


def test_on_a_terminal_the_line_is_redrawn_and_permanent_lines_stay():
    stream = io.StringIO()
    with LiveLine(stream, tty=True, refresh=0.0) as line:
        line.update("fill: 1/3")
        line.print("a permanent line")
        line.update("fill: 2/3")
    text = stream.getvalue()
    assert "fill: 1/3" in text and "fill: 2/3" in text and "a permanent line" in text
    assert "\x1b[" in text  # drawn in place by rich's control codes
    assert seconds_text(42.4) == "42 s" and seconds_text(600) == "10 min" and seconds_text(9000) == "2.5 h"
    assert seconds_text(float("nan")) == "?"


def _spec(out, case_id, settle_mode="time"):
    case_file = out / "cases" / f"{case_id}.toml"
    case_file.parent.mkdir(parents=True, exist_ok=True)
    case_file.write_text(BASE.replace("settle = 0.1", f'settle = 0.1\nsettle_mode = "{settle_mode}"'))
    (out / "logs").mkdir(exist_ok=True)
    return CaseSpec(case_id, {}, (), str(case_file), str(out / "runs" / case_id), str(out / "logs" / f"{case_id}.log"),
                    1, None, False)


def _append(path, text):
    with open(path, "a") as handle:
        handle.write(text)


def _progress_line(time, step, total, phase):
    # the form lsdem.run.Run._progress writes into a log
    return (f"t = {time:8.4f} s  step {step}/{total}  {phase}       600 steps/s    2.4e+04 particle-steps/s  "
            "ETA     20 s\n")


def test_the_aggregate_line_reads_counts_times_targets_and_an_eta_from_the_run_folders(tmp_path):
    out = tmp_path / "out"
    a, b, c, d, e = (_spec(out, name, "energy" if name == "a" else "time") for name in "abcde")
    _append(d.log_file, "\n=== 2026-01-01 00:00:00 case d\n$ lsdem run ...\n")  # an earlier session of the study
    clock = Clock(100.0)
    progress = StudyProgress([a, b, c, d, e], slots=2, name="s", clock=clock)
    assert progress.poll() == []
    assert progress.line() == "study s: 0 done, 0 running, 0 failed, 5 waiting; ETA ?"
    for spec in (a, b, c):
        _append(spec.log_file, f"\n=== 2026-01-02 10:00:00 case {spec.case_id}\n$ python -m lsdem.cli run x\n")
    # a settles (energy mode: the total is the settle + duration bound) ...
    _append(a.log_file, "lsdem: 40 particles\n" + _progress_line(0.06, 2000, 13333, "settling"))
    Path(a.run_dir).mkdir(parents=True)
    (Path(a.run_dir) / "thermo.csv").write_text("step,time,kinetic_translational\n0,0.0,0.0\n667,0.02001,1e-05\n")
    _append(b.log_file, "$ python -m lsdem.cli analyze out/runs/b --plots\n")
    assert progress.poll() == ["a", "b", "c"]
    assert progress.line() == ("study s: 0 done, 3 running, 0 failed, 2 waiting; ETA ?; a 0.060/0.400 s, "
                               "b analysing, c setting up")
    clock.now = 105.0
    progress.finish("c", "failed")
    # ... and 10 s later turns: the total drops to its rotation start plus the duration; half a line so far
    clock.now = 110.0
    _append(a.log_file, _progress_line(0.12, 4000, 10000, "turning")[:20])
    progress.poll()
    assert progress.watches["a"].time == pytest.approx(0.06)
    _append(a.log_file, _progress_line(0.12, 4000, 10000, "turning")[20:])
    assert progress.poll() == []
    assert progress.counts() == (0, 2, 1, 2)
    # a runs 0.06 s in 10 s: 0.006 s/s, 0.18 s to go (30 s); b is analysing (0 s); d and e (0.4 s each,
    # 66.7 s at the same rate) go to the first free slot: d after b at 66.7 s, e after a at 96.7 s
    assert progress.eta() == pytest.approx(30.0 + 0.4 / 0.006, rel=1e-9)
    assert progress.line() == ("study s: 0 done, 2 running, 1 failed, 2 waiting; ETA 97 s; a 0.120/0.300 s, "
                               "b analysing")
    # a completes 90 s after its start line: the waiting cases now go at its whole-case rate (0.3 s in 90 s)
    clock.now = 190.0
    progress.finish("a", "completed")
    progress.finish("b", "done")
    assert progress.counts() == (2, 0, 1, 2)
    assert progress.eta() == pytest.approx(0.4 / (0.3 / 90.0), rel=1e-6)
    # d starts: its old header is not counted, the new one is
    _append(d.log_file, "\n=== 2026-01-02 10:05:00 case d\n")
    assert progress.poll() == ["d"] and progress.watches["d"].starts == 1


def test_a_real_study_prints_each_case_start_and_end_and_the_runs_progress(tmp_path):
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "study.toml").write_text('name = "tiny"\ncase = "base.toml"\nthreads = 1\n[set]\n'
                                         '"time.duration" = 5.0\n[sweep]\n"drum.rpm" = [30.0, 60.0]\n'
                                         "[analysis]\nplots = false\n")
    lines = []
    rows, failed = run_study(tmp_path / "study.toml", out=tmp_path / "out", workers=2, progress_interval=0.0,
                             echo=lambda text, flush=False: lines.append(text))
    assert not failed and len(rows) == 2
    for case in ("rpm=30", "rpm=60"):
        started = [k for k, line in enumerate(lines) if re.search(rf"\] {case}: started$", line)]
        ended = [k for k, line in enumerate(lines) if re.search(rf"\] {case}: completed: M_r = ", line)]
        assert len(started) == 1 and len(ended) == 1 and started[0] < ended[0], lines
    aggregate = [line for line in lines if line.startswith("study tiny: ") and " running, " in line]
    # the runs' own progress lines, read from their logs: simulated time against settle + duration
    running = [line for line in aggregate if re.search(r"rpm=(30|60) \d\.\d{3}/5\.100 s", line)]
    assert running, aggregate
    assert any(re.search(r"; ETA \d+ s; ", line) for line in running), running
    assert lines[-1].startswith("study tiny: 2 of 2 cases done")


LIGGGHTS_OUTPUT = """LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0)
Setting up run at Fri Dec 18 11:40:33 2026
    Step    Atoms            ket            ker            CPU 
       0       40              0              0              0 
     667       40  6.4562567e-05              0    0.015445091 
    1334       40  0.00018661617   7.605307e-06    0.092832714 
Loop time of 0.362781 on 1 procs for 1334 steps with 40 atoms, finish time Fri Dec 18 11:40:34 2026
1334
    Step    Atoms            ket            ker            CPU 
    1334       40  1.2165493e-05   6.897655e-06              0 
    2001       40  1.2584576e-05  3.7179516e-06     0.52214517 
"""


def test_engine_progress_reads_liggghts_thermo_rows_and_yade_lines(tmp_path):
    clock = Clock(0.0)
    record = {"engine": "liggghts", "dt": 3e-5, "settle_steps": 3333, "rotation_steps": 3333,
              "files": {"rotation": "dumps/rotation_start.txt"}}
    watch = EngineProgress(record, tmp_path, clock=clock)
    assert watch.text() == "liggghts: setting up (0.2000 s, 6666 steps to run)"
    lines = LIGGGHTS_OUTPUT.splitlines(keepends=True)
    for line in lines[:5]:
        watch.feed(line)
    assert watch.step == 667
    clock.now = 2.0
    (tmp_path / "dumps").mkdir()
    (tmp_path / "dumps" / "rotation_start.txt").write_text("1334\n")  # energy mode: the drum started early
    for line in lines[5:8]:  # the bare "1334" the deck's print echoes is not a thermo row
        watch.feed(line)
    assert watch.step == 1334 and watch.total == 1334 + 3333
    for line in lines[8:]:
        watch.feed(line)
    assert watch.step == 2001
    assert watch.text() == "liggghts: t = 0.0600/0.1400 s (step 2001/4667), 1000 steps/s, ETA 3 s"
    yade = EngineProgress({"engine": "yade", "dt": 2e-5, "settle_steps": 100, "rotation_steps": 900, "files": {}},
                          tmp_path, clock=clock)
    yade.feed("yade: 40 particles, dt = 2e-05 s, 100 + 900 steps\n")
    yade.feed("yade: step 200/950  t = 0.0040 s  turning  300 steps/s  1.2e+04 particle-steps/s\n")
    clock.now = 3.0
    yade.feed("yade: step 500/950  t = 0.0100 s  turning  300 steps/s  1.2e+04 particle-steps/s\n")
    assert yade.text() == "yade: t = 0.0100/0.0190 s (step 500/950), 300 steps/s, ETA 2 s"


@pytest.fixture(scope="module")
def sh_template():
    from shtools import template as templates
    from shtools.io import read_anm

    path = Path(__file__).resolve().parents[2] / "cases" / "shapes" / "sphericity" / "S0.80_N10.anm"
    return templates.build_template(read_anm(path), diameter=0.004, node_count=300, cells_per_diameter=20)


def test_the_fill_places_the_same_bodies_with_and_without_progress(sh_template):
    count, radius, length = 70, 0.02, 0.012
    quiet_rng, shown_rng = np.random.default_rng(5), np.random.default_rng(5)
    x0, q0 = fill.shape_fill([sh_template], np.zeros(count, np.int64), radius, length, quiet_rng)
    written = []
    line = LiveLine(io.StringIO(), interval=0.0, tty=False, write=written.append)
    x1, q1 = fill.shape_fill([sh_template], np.zeros(count, np.int64), radius, length, shown_rng, progress=line)
    assert np.array_equal(x0, x1) and np.array_equal(q0, q1)
    assert quiet_rng.bit_generator.state == shown_rng.bit_generator.state
    counts = [int(m.group(1)) for m in map(re.compile(r"^lsdem: fill: (\d+)/70 bodies placed \(").match, written) if m]
    assert len(counts) > 10 and counts == sorted(counts) and counts[-1] < count
    assert re.match(r"lsdem: fill: 70 bodies placed in [0-9.]+ s \(\d+ of \d+ sites tried\)$", written[-1])
