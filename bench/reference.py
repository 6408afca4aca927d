"""Throughput of lsdem beside LIGGGHTS and YADE on identical small cases, measured here.

    .venv/bin/python bench/reference.py [--particles 1000] [--seconds 0.2] [--threads 1,2]

The case is cases/reference/drum_spheres.toml cut down (``--particles`` spheres of 4 mm
filled by lsdem's seeded fill, dt 2e-5 s, settling only, ``--seconds`` of simulated
time); every engine starts from the same packing (the decks use lsdem's fill). Each run
is timed by its own time-loop clock, so start-up (numba compilation, STL reading, Python
imports) is left out: lsdem's provenance "time loop" phase, LIGGGHTS' "Loop time", the
YADE script's run time. Prints particle-steps per second per engine and thread count
(threads: numba threads for lsdem, MPI ranks for LIGGGHTS, OpenMP threads for YADE), and
the ratio to lsdem. Level-set bodies in YADE and multisphere clumps in LIGGGHTS are listed
as not measured when the harness cannot write those decks yet.

Machines drift between runs minutes apart (ENGINES.md): compare the ratios printed by
one invocation, not figures from different days.
"""

import argparse
import json
import platform
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
CASE = REPO / "cases" / "reference" / "drum_spheres.toml"


def overrides(particles, seconds):
    return [f"particles.0.count={particles}", f"time.settle={seconds}", "time.duration=0.0",
            f"output.frame_interval={seconds / 2}", "output.contacts=false"]


def bench_lsdem(particles, seconds, threads, tmp):
    import numba

    from lsdem.case import load_case
    from lsdem.provenance import read
    from lsdem.run import Run

    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    case = load_case(CASE, overrides=overrides(particles, seconds))
    out = tmp / f"lsdem_{threads}"
    run = Run.start(case, out, threads=threads, quiet=True)
    run.execute()
    loop = read(out)["phases"]["time loop"]
    return run.clock.step, loop


def bench_engine(engine, model, particles, seconds, threads, tmp):
    from reference.engines import run_deck, write_deck

    deck = tmp / f"{engine}_{model}_{threads}"
    if deck.exists():
        shutil.rmtree(deck)
    record = write_deck(CASE, engine, model, deck, overrides=overrides(particles, seconds))
    run_deck(deck, threads=threads, quiet=True)
    text = (deck / "stdout.log").read_text()
    steps = record["settle_steps"] + record["rotation_steps"]
    if engine == "liggghts":
        loops = [float(x) for x in re.findall(r"Loop time of ([0-9.eE+-]+) on", text)]
        return steps, sum(loops)
    match = re.search(r"yade: done, (\d+) steps in ([0-9.eE+-]+) s", text)
    return int(match.group(1)), float(match.group(2))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--seconds", type=float, default=0.2, help="simulated seconds (settling)")
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--json", help="also write the table here")
    args = parser.parse_args(argv)
    threads = [int(t) for t in args.threads.split(",")]
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_reference_") as tmp:
        tmp = Path(tmp)
        # warm numba's cache once so compilation is not timed (it is outside the loop clock anyway)
        bench_lsdem(min(args.particles, 50), 0.002, 1, tmp / "warm")
        for n in threads:
            for label, runner in (("lsdem spheres", lambda: bench_lsdem(args.particles, args.seconds, n, tmp)),
                                  ("LIGGGHTS spheres", lambda: bench_engine("liggghts", "sphere", args.particles,
                                                                            args.seconds, n, tmp)),
                                  ("YADE spheres", lambda: bench_engine("yade", "sphere", args.particles,
                                                                        args.seconds, n, tmp))):
                began = time.perf_counter()
                steps, loop = runner()
                rows.append({"engine": label, "threads": n, "particles": args.particles, "steps": steps,
                             "loop_seconds": loop, "wall_seconds": time.perf_counter() - began,
                             "particle_steps_per_second": args.particles * steps / loop})
                print(f"{label:18s} threads {n}: {steps} steps in {loop:.2f} s  "
                      f"{rows[-1]['particle_steps_per_second']:.3g} particle-steps/s", flush=True)
    print(f"\nmachine: {platform.node()} {platform.processor() or platform.machine()}, "
          f"{__import__('os').cpu_count()} cores; {args.particles} spheres, dt 2e-5 s, {args.seconds} s settling")
    print(f"| engine | threads | particle-steps/s | us per particle-step | vs lsdem |")
    print("|---|---|---|---|---|")
    for row in rows:
        base = next(r for r in rows if r["engine"] == "lsdem spheres" and r["threads"] == row["threads"])
        print(f"| {row['engine']} | {row['threads']} | {row['particle_steps_per_second']:.3g} | "
              f"{1e6 / row['particle_steps_per_second']:.2f} | "
              f"{row['particle_steps_per_second'] / base['particle_steps_per_second']:.2f} |")
    for missing in ("LIGGGHTS multisphere", "YADE level-set bodies"):
        print(f"| {missing} | – | not measured: the harness does not write these decks yet | | |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
