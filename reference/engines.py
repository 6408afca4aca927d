"""Writing decks and running the engines.

:func:`write_deck` reads a case (``lsdem.case.load_case``), builds lsdem's initial
packing and hands it to the engine's deck writer. :func:`run_deck` runs the engine
on a deck folder, streaming its output to the terminal and into DIR/stdout.log;
:class:`EngineProgress` reads the simulated time out of that output.
"""

import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

from .deck import CLUMP_DEFAULTS, ENGINES, MODELS, prepare_folder, read_deck
from .errors import ReferenceError

INSTALL = "apt-get install -y liggghts yade"
BINARIES = {"liggghts": "liggghts", "yade": "yade"}


def write_deck(case_path, engine, model, out, overrides=(), command_line="", spheres=CLUMP_DEFAULTS["spheres"],
               clump_method=CLUMP_DEFAULTS["method"]):
    """Write the deck for the case file ``case_path``; returns deck.json's dict.

    spheres, clump_method : the clump fit of ``model = "multisphere"`` decks.
    """
    from lsdem.case import CaseError, case_to_toml, load_case
    from lsdem.write.trajectory import template_record

    from .geometry import atomic_write
    from .packing import initial_packing

    if engine not in ENGINES:
        raise ReferenceError(f"--engine {engine!r}: expected one of {', '.join(ENGINES)}")
    if model not in MODELS:
        raise ReferenceError(f"--model {model!r}: expected one of {', '.join(MODELS)}")
    try:
        case = load_case(case_path, overrides=overrides)
    except CaseError as error:
        raise ReferenceError(str(error)) from None
    if case.material.law != "hertz-mindlin" and not (engine == "yade" and model == "levelset"):
        # the other decks write Table 1's law only: a deck of another law would run a different case
        raise ReferenceError(f"{case_path}: [material] law = {case.material.law!r} has a deck for "
                             f"--engine yade --model levelset only, not --engine {engine} --model {model}")
    out = prepare_folder(out)
    packing = initial_packing(case)
    records = [template_record(t, file="") for t in packing.templates]
    atomic_write(out / "case.toml", case_to_toml(case))
    if engine == "liggghts":
        from .liggghts import deck
    else:
        from .yade import deck
    return deck.write(case, out, model, packing, records, command_line=command_line, spheres=spheres,
                      clump_method=clump_method)


def find_engine(engine):
    """The engine's executable path, or a ReferenceError with the install command."""
    exe = shutil.which(BINARIES[engine])
    if exe is None:
        raise ReferenceError(f"{BINARIES[engine]}: not found on PATH; install the reference engines with "
                             f"`{INSTALL}`")
    return exe


def engine_command(record, deck_dir, threads=1):
    """The argument list that runs the deck (in ``deck_dir``)."""
    engine = record["engine"]
    exe = find_engine(engine)
    files = record["files"]
    if engine == "liggghts":
        command = [exe, "-in", files["input"], "-log", files["log"]]
        stdbuf = shutil.which("stdbuf")
        if stdbuf:  # LIGGGHTS block-buffers its screen output into a pipe: line-buffer it to stream progress
            command = [stdbuf, "-oL"] + command
        if threads > 1:
            mpirun = shutil.which("mpirun")
            if mpirun is None:
                raise ReferenceError("mpirun: not found on PATH (needed for --threads > 1 with LIGGGHTS); "
                                     "install it with `apt-get install -y openmpi-bin`")
            command = [mpirun, "--allow-run-as-root", "--oversubscribe", "-np", str(threads)] + command
        return command
    return [exe, f"-j{max(1, threads)}", "-n", "-x", files["input"]]


# YADE's decks print "yade: step S/END  t = ..." about every 2 s (END moves to the rotation start plus
# the rotation steps once the drum turns); LIGGGHTS prints a thermo row (step first) every frame
_YADE_PROGRESS = re.compile(r"^yade: step (\d+)/(\d+)\s")


class EngineProgress:
    """An engine run's simulated time against its target, read from the engine's output lines.

    record : the deck's deck.json dict (engine, dt, settle_steps, rotation_steps, files).
    clock : the wall clock (s) the rate is measured on.
    The target is settle + rotation steps; LIGGGHTS' deck writes the step the drum
    starts at into the rotation file (settle_mode = "energy" may start it early), and
    YADE prints its own end step.
    """

    def __init__(self, record, deck_dir, clock=time.monotonic):
        self.engine = record["engine"]
        self.dt = float(record["dt"])
        self.rotation_steps = int(record["rotation_steps"])
        self.total = int(record["settle_steps"]) + self.rotation_steps
        rotation = record["files"].get("rotation")
        self._rotation_file = Path(deck_dir) / rotation if rotation else None
        self._rotation_known = False
        self._columns = 0  # the number of columns of the thermo rows being printed (0: not in a thermo table)
        self.clock = clock
        self.step = None
        self.first = self.latest = None  # (wall, step) of the first and latest progress read

    def feed(self, line):
        """Read one line of the engine's output."""
        step = None
        if self.engine == "yade":
            match = _YADE_PROGRESS.match(line)
            if match:
                step, self.total = int(match.group(1)), int(match.group(2))
        else:
            fields = line.split()
            if fields and fields[0] == "Step":
                self._columns = len(fields)
            elif self._columns and len(fields) == self._columns and fields[0].isdigit():
                step = int(fields[0])
                self._read_rotation_start()
            else:
                self._columns = 0
        if step is not None:
            self.step = step
            self.latest = (self.clock(), step)
            if self.first is None:
                self.first = self.latest

    def _read_rotation_start(self):
        if self._rotation_known or self._rotation_file is None:
            return
        try:
            start = int(self._rotation_file.read_text().split()[0])
        except (OSError, ValueError, IndexError):  # not written yet (still settling), or half written
            return
        self.total = start + self.rotation_steps
        self._rotation_known = True

    def text(self):
        """The progress line: simulated time and step against the target, the rate and an ETA."""
        from lsdem.progress import seconds_text

        if self.step is None:
            return f"{self.engine}: setting up ({self.total * self.dt:.4f} s, {self.total} steps to run)"
        rate = None
        if self.latest[0] > self.first[0] and self.latest[1] > self.first[1]:
            rate = (self.latest[1] - self.first[1]) / (self.latest[0] - self.first[0])
        eta = seconds_text(max(0, self.total - self.step) / rate) if rate else "?"
        speed = f"{rate:.0f} steps/s" if rate else "? steps/s"
        return (f"{self.engine}: t = {self.step * self.dt:.4f}/{self.total * self.dt:.4f} s "
                f"(step {self.step}/{self.total}), {speed}, ETA {eta}")


def run_deck(deck_dir, threads=1, quiet=False, timeout=None, progress=None):
    """Run the engine on a deck folder. Streams output (unless ``quiet``) and stores it in
    DIR/stdout.log; returns (exit status, wall seconds). A non-zero status raises
    ReferenceError quoting the last error line of the engine's output.

    progress : a lsdem.progress.LiveLine that shows :class:`EngineProgress`'s line; the
    engine's own lines then go through it (above the live line on a terminal).
    """
    deck_dir = Path(deck_dir)
    record = read_deck(deck_dir)
    if threads < 1:
        raise ReferenceError(f"--threads {threads}: expected an integer >= 1")
    command = engine_command(record, deck_dir, threads)
    for name in ("particles", "contacts", "walls", "start", "frames", "rotation"):
        path = record["files"].get(name)
        if path and (deck_dir / path).exists():
            (deck_dir / path).unlink()
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = str(threads)
    env.setdefault("PYTHONUNBUFFERED", "1")
    log_path = deck_dir / "stdout.log"
    watch = EngineProgress(record, deck_dir)
    start = time.perf_counter()
    tail = []
    with open(log_path, "w") as log:
        log.write("# " + " ".join(shlex.quote(c) for c in command) + "\n")
        log.flush()
        try:
            process = subprocess.Popen(command, cwd=deck_dir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                       env=env, text=True, errors="replace", bufsize=1)
        except OSError as error:
            raise ReferenceError(f"{command[0]}: cannot start ({error.strerror or error}); install the engines with "
                                 f"`{INSTALL}`") from None
        try:
            for line in process.stdout:
                log.write(line)
                log.flush()
                tail.append(line.rstrip("\n"))
                del tail[:-40]
                if not quiet:
                    if progress is not None:
                        progress.print(line.rstrip("\n"))
                    else:
                        print(line, end="", file=sys.stderr, flush=True)
                if progress is not None:
                    watch.feed(line)
                    if progress.due():
                        progress.update(watch.text())
                if timeout is not None and time.perf_counter() - start > timeout:
                    process.kill()
                    raise ReferenceError(f"{deck_dir}: {record['engine']} ran past {timeout} s; killed "
                                         f"(log: {log_path})")
            status = process.wait()
        except KeyboardInterrupt:
            process.terminate()
            process.wait()
            raise
    wall = time.perf_counter() - start
    with open(log_path, "a") as log:
        log.write(f"# exit status {status}, {wall:.3f} s\n")
    if status != 0 or _failed(record["engine"], tail):
        message = _error_line(tail) or f"exit status {status}"
        raise ReferenceError(f"{deck_dir}: {record['engine']} failed: {message} (log: {log_path})")
    return status, wall


def _failed(engine, tail):
    # LIGGGHTS exits 0 after some errors (e.g. a bad command in a `run` loop prints ERROR and stops)
    return any(line.startswith("ERROR") for line in tail)


def _error_line(tail):
    for line in reversed(tail):
        text = line.strip()
        if text.startswith("ERROR") or "Error" in text or "error" in text.split(":")[0]:
            return text[:300]
    return tail[-1].strip()[:300] if tail else ""
