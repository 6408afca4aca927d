"""Writing decks and running the engines.

:func:`write_deck` reads a case (``lsdem.case.load_case``), builds lsdem's initial
packing and hands it to the engine's deck writer. :func:`run_deck` runs the engine
on a deck folder, streaming its output to the terminal and into DIR/stdout.log.
"""

import os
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


def run_deck(deck_dir, threads=1, quiet=False, timeout=None):
    """Run the engine on a deck folder. Streams output (unless ``quiet``) and stores it in
    DIR/stdout.log; returns (exit status, wall seconds). A non-zero status raises
    ReferenceError quoting the last error line of the engine's output."""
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
                    print(line, end="", file=sys.stderr, flush=True)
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
