"""Throughput of lsdem beside LIGGGHTS and YADE on identical small cases, measured here.

    .venv/bin/python bench/reference.py [--suites spheres,multisphere,levelset]
        [--particles 1000] [--seconds 0.2] [--threads 1,2]
        [--ms-particles 100] [--ms-seconds 0.01] [--spheres 20]
        [--ls-particles 100] [--ls-steps 1000] [--nodes 1000]

Suites, each an identical case for every engine, started from the same packing (the
decks use lsdem's fill or the case's explicit positions):
- spheres: cases/reference/drum_spheres.toml cut down (``--particles`` spheres of 4 mm,
  dt 2e-5 s, settling only, ``--seconds`` of simulated time): lsdem's sphere fast path,
  LIGGGHTS and YADE spheres.
- multisphere: cases/reference/drum_ellipsoids.toml cut down (``--ms-particles``
  ellipsoids 2.5/2.5/5 mm in the drum, dt 5.85e-6 s, ``--ms-seconds`` of settling):
  lsdem's level-set ellipsoids (the case's 1000 nodes) against LIGGGHTS and YADE clumps
  of ``--spheres`` spheres.
- levelset: ``--ls-particles`` SH particles (S_r 0.80, N 10, d = 4 mm, ``--nodes`` nodes,
  30 grid cells per diameter) dropped from a lattice into a box of five axis-aligned
  planes (YADE's level-set bodies have no drum), ``--ls-steps`` steps: lsdem against
  YADE's own level-set DEM on bodies built from lsdem's grid and nodes.
Each run is timed by its own time-loop clock, so start-up (numba compilation, STL
reading, Python imports, YADE's body construction) is left out: lsdem's provenance
"time loop" phase, LIGGGHTS' "Loop time", the YADE script's run time. Prints
particle-steps per second per engine and thread count (threads: numba threads for
lsdem, MPI ranks for LIGGGHTS, OpenMP threads for YADE), and the ratio to lsdem on the
same suite.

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
ELLIPSOIDS = REPO / "cases" / "reference" / "drum_ellipsoids.toml"
SH_SHAPE = REPO / "cases" / "shapes" / "sphericity" / "S0.80_N10.anm"


def overrides(particles, seconds):
    return [f"particles.0.count={particles}", f"time.settle={seconds}", "time.duration=0.0",
            f"output.frame_interval={seconds / 2}", "output.contacts=false"]


def levelset_box_case(path, particles, nodes, steps, seed=1):
    """Write the level-set suite's case: SH particles on a jittered lattice with seeded random
    orientations over the floor of a box of five planes; returns the path."""
    import numpy as np

    from lsdem import fill
    from shtools import template as templates
    from shtools.io import read_anm

    bound = templates.build_template(read_anm(SH_SHAPE), diameter=4e-3, node_count=nodes,
                                     cells_per_diameter=30).bounding_radius
    rng = np.random.default_rng(seed)
    side = 2.1 * bound * int(np.ceil(np.sqrt(particles / 3.0)))  # about three layers
    height = 2.1 * bound * (int(np.ceil(particles / (side / (2.1 * bound)) ** 2)) + 1)
    centres = fill.box_fill(particles, bound, [0.0, 0.0, 0.0], [side, height, side], rng)
    turns = fill.random_orientations(particles, rng)
    dt = 2e-5
    rows = ",\n".join(f"    [{x:.7g}, {y:.7g}, {z:.7g}]" for x, y, z in centres)
    quats = ",\n".join(f"    [{a:.9g}, {b:.9g}, {c:.9g}, {d:.9g}]" for a, b, c, d in turns)
    walls = "".join(f"""[[walls]]
type = "plane"
point = {point}
normal = {normal}
""" for point, normal in (([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]), ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
                          ([side, 0.0, 0.0], [-1.0, 0.0, 0.0]), ([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
                          ([0.0, 0.0, side], [0.0, 0.0, -1.0])))
    Path(path).write_text(f"""# bench/reference.py level-set suite: {particles} SH S0.80 N10 particles of 4 mm, {nodes} nodes,
# dropped into a {side * 1e3:.1f} mm box; {steps} steps of {dt} s
seed = {seed}
[[particles]]
shape = "{SH_SHAPE}"
equivalent_diameter = 0.004
positions = [
{rows}]
orientations = [
{quats}]
{walls}[levelset]
nodes = {nodes}
cells_per_diameter = 30
[time]
dt = {dt}
gravity = [0.0, -9.81, 0.0]
settle = 0.0
duration = {steps * dt}
[output]
frame_interval = {steps * dt / 2}
checkpoint_interval = 0.0
contacts = false
""")
    return Path(path)


def bench_lsdem(particles, seconds, threads, tmp, case=CASE, case_overrides=None):
    import numba

    from lsdem.case import load_case
    from lsdem.provenance import read
    from lsdem.run import Run

    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    out = tmp / f"lsdem_{Path(case).stem}_{threads}"
    case = load_case(case, overrides=overrides(particles, seconds) if case_overrides is None else case_overrides)
    if out.exists():
        shutil.rmtree(out)
    run = Run.start(case, out, threads=threads, quiet=True)
    run.execute()
    loop = read(out)["phases"]["time loop"]
    return run.clock.step, loop


def bench_engine(engine, model, particles, seconds, threads, tmp, case=CASE, case_overrides=None, **deck_options):
    from reference.engines import run_deck, write_deck

    deck = tmp / f"{engine}_{model}_{threads}"
    if deck.exists():
        shutil.rmtree(deck)
    record = write_deck(case, engine, model, deck,
                        overrides=overrides(particles, seconds) if case_overrides is None else case_overrides,
                        **deck_options)
    run_deck(deck, threads=threads, quiet=True)
    text = (deck / "stdout.log").read_text()
    steps = record["settle_steps"] + record["rotation_steps"]
    if engine == "liggghts":
        loops = [float(x) for x in re.findall(r"Loop time of ([0-9.eE+-]+) on", text)]
        return steps, sum(loops)
    match = re.search(r"yade: done, (\d+) steps in ([0-9.eE+-]+) s", text)
    return int(match.group(1)), float(match.group(2))


def suites(args, tmp):
    """(suite, label, particles, runner) for every measurement asked for."""
    out = []
    if "spheres" in args.suites:
        for n in args.thread_list:
            out += [("spheres", "lsdem spheres", args.particles, n,
                     lambda n=n: bench_lsdem(args.particles, args.seconds, n, tmp)),
                    ("spheres", "LIGGGHTS spheres", args.particles, n,
                     lambda n=n: bench_engine("liggghts", "sphere", args.particles, args.seconds, n, tmp)),
                    ("spheres", "YADE spheres", args.particles, n,
                     lambda n=n: bench_engine("yade", "sphere", args.particles, args.seconds, n, tmp))]
    if "multisphere" in args.suites:
        ms = overrides(args.ms_particles, args.ms_seconds)
        for n in args.thread_list:
            out += [("multisphere", "lsdem level-set ellipsoids", args.ms_particles, n,
                     lambda n=n: bench_lsdem(args.ms_particles, args.ms_seconds, n, tmp, ELLIPSOIDS, ms)),
                    ("multisphere", f"LIGGGHTS clumps ({args.spheres} spheres)", args.ms_particles, n,
                     lambda n=n: bench_engine("liggghts", "multisphere", args.ms_particles, args.ms_seconds, n, tmp,
                                              ELLIPSOIDS, ms, spheres=args.spheres)),
                    ("multisphere", f"YADE clumps ({args.spheres} spheres)", args.ms_particles, n,
                     lambda n=n: bench_engine("yade", "multisphere", args.ms_particles, args.ms_seconds, n, tmp,
                                              ELLIPSOIDS, ms, spheres=args.spheres))]
    if "levelset" in args.suites:
        box = levelset_box_case(tmp / "levelset_box.toml", args.ls_particles, args.nodes, args.ls_steps)
        for n in args.thread_list:
            out += [("levelset", f"lsdem SH S0.80, {args.nodes} nodes", args.ls_particles, n,
                     lambda n=n: bench_lsdem(args.ls_particles, 0.0, n, tmp, box, [])),
                    ("levelset", f"YADE level-set SH S0.80, {args.nodes} nodes", args.ls_particles, n,
                     lambda n=n: bench_engine("yade", "levelset", args.ls_particles, 0.0, n, tmp, box, []))]
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suites", default="spheres,multisphere,levelset")
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--seconds", type=float, default=0.2, help="simulated seconds (settling)")
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--ms-particles", type=int, default=100)
    parser.add_argument("--ms-seconds", type=float, default=0.01)
    parser.add_argument("--spheres", type=int, default=20, help="spheres per clump")
    parser.add_argument("--ls-particles", type=int, default=100)
    parser.add_argument("--ls-steps", type=int, default=1000)
    parser.add_argument("--nodes", type=int, default=1000)
    parser.add_argument("--json", help="also write the table here")
    args = parser.parse_args(argv)
    args.suites = [s.strip() for s in args.suites.split(",")]
    unknown = set(args.suites) - {"spheres", "multisphere", "levelset"}
    if unknown:
        parser.error(f"--suites: unknown {', '.join(sorted(unknown))} (spheres, multisphere, levelset)")
    args.thread_list = [int(t) for t in args.threads.split(",")]
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_reference_") as tmp:
        tmp = Path(tmp)
        # warm numba's cache once so compilation is not timed (it is outside the loop clock anyway)
        bench_lsdem(min(args.particles, 50), 0.002, 1, tmp / "warm")
        for suite, label, particles, n, runner in suites(args, tmp):
            began = time.perf_counter()
            steps, loop = runner()
            rows.append({"suite": suite, "engine": label, "threads": n, "particles": particles, "steps": steps,
                         "loop_seconds": loop, "wall_seconds": time.perf_counter() - began,
                         "particle_steps_per_second": particles * steps / loop})
            print(f"{label:34s} threads {n}: {steps} steps in {loop:.2f} s  "
                  f"{rows[-1]['particle_steps_per_second']:.3g} particle-steps/s", flush=True)
    print(f"\nmachine: {platform.node()} {platform.processor() or platform.machine()}, "
          f"{__import__('os').cpu_count()} cores")
    print("| suite | engine | particles | threads | particle-steps/s | us per particle-step | vs lsdem |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        base = next(r for r in rows if r["suite"] == row["suite"] and r["engine"].startswith("lsdem")
                    and r["threads"] == row["threads"])
        print(f"| {row['suite']} | {row['engine']} | {row['particles']} | {row['threads']} | "
              f"{row['particle_steps_per_second']:.3g} | {1e6 / row['particle_steps_per_second']:.2f} | "
              f"{row['particle_steps_per_second'] / base['particle_steps_per_second']:.2f} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
