"""Throughput of lsdem beside LIGGGHTS and YADE on identical small cases, measured here.

    .venv/bin/python bench/reference.py [--suites spheres,multisphere,levelset[,levelset-settled]]
        [--particles 1000] [--seconds 0.2] [--threads 1,2]
        [--ms-particles 100] [--ms-seconds 0.01] [--spheres 20]
        [--ls-particles 100] [--ls-steps 1000] [--nodes 1000]
        [--settle-seconds 0.3] [--settled-steps 200]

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
  YADE's own level-set DEM on bodies built from lsdem's grid and nodes. Its rows are labelled
  "falling start (few contacts)": the particles are in flight, so it measures next to no
  contact cost.
- levelset-settled: the same bodies, node count, grid and dt (2e-5 s) in a settled, contacting
  bed. The bed is settled once, untimed, by lsdem (YADE does ~1e4 particle-steps/s here, far
  too slow to settle in): the falling start's lattice in a narrower box of the same five planes
  (SETTLED_LAYERS lattice layers, a deeper bed), ``--settle-seconds`` of simulated time; its
  coordination, wall contacts and kinetic energy per particle are printed. Its positions and
  orientations, at rest (zero velocities, no contact history), are written as one case with
  explicit positions; both engines time ``--settled-steps`` steps from that one file (YADE's
  deck from lsdem's packing of it, reference/yade/levelset.py). YADE starts from the settled
  overlaps without a settle of its own: the fastest particle at the end of the timed steps is
  printed beside each engine's coordination (2 x particle pairs in contact / N) and wall
  contacts per particle at that end (lsdem: its contact listing, each pair once however many
  contact points; YADE: interactions with real geometry and penetrationDepth > 0, counted
  by code appended to the deck's script after its timed run), and lsdem / YADE per thread count.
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
SETTLED_LAYERS = 8.0  # levelset-settled: lattice layers (a narrower box than the falling start's 3, a deeper bed)


def overrides(particles, seconds):
    return [f"particles.0.count={particles}", f"time.settle={seconds}", "time.duration=0.0",
            f"output.frame_interval={seconds / 2}", "output.contacts=false"]


LS_DT = 2e-5  # s, the level-set suites' time step (both engines)


def levelset_box_side(particles, nodes, layers=3.0):
    """(side m, bounding radius m) of the level-set suites' box: a lattice of spacing 2.1 bounding
    radii, ``layers`` lattice layers of the particles over its floor."""
    import numpy as np

    from shtools import template as templates
    from shtools.io import read_anm

    bound = templates.build_template(read_anm(SH_SHAPE), diameter=4e-3, node_count=nodes,
                                     cells_per_diameter=30).bounding_radius
    return 2.1 * bound * int(np.ceil(np.sqrt(particles / layers))), bound


def levelset_box_case(path, particles, nodes, steps, seed=1, layers=3.0, start=None, note=None):
    """Write the level-set suite's case: SH particles on a jittered lattice with seeded random
    orientations over the floor of a box of five planes; returns the path.

    layers : lattice layers over the floor (sets the box's side, levelset_box_side).
    start : (positions (N, 3), orientations (N, 4)) to start from instead of the lattice (the
        settled bed of the levelset-settled suite), at rest; written with full precision.
    note : the case's first comment line instead of the falling start's."""
    import numpy as np

    from lsdem import fill

    side, bound = levelset_box_side(particles, nodes, layers)
    dt = LS_DT
    if start is None:
        rng = np.random.default_rng(seed)
        height = 2.1 * bound * (int(np.ceil(particles / (side / (2.1 * bound)) ** 2)) + 1)
        centres = fill.box_fill(particles, bound, [0.0, 0.0, 0.0], [side, height, side], rng)
        turns = fill.random_orientations(particles, rng)
        rows = ",\n".join(f"    [{x:.7g}, {y:.7g}, {z:.7g}]" for x, y, z in centres)
        quats = ",\n".join(f"    [{a:.9g}, {b:.9g}, {c:.9g}, {d:.9g}]" for a, b, c, d in turns)
    else:
        centres, turns = (np.asarray(a, float) for a in start)
        if centres.shape != (particles, 3) or turns.shape != (particles, 4):
            raise ValueError(f"start: positions {centres.shape} and orientations {turns.shape}, expected "
                             f"({particles}, 3) and ({particles}, 4)")
        rows = ",\n".join("    [" + ", ".join(repr(float(v)) for v in row) + "]" for row in centres)
        quats = ",\n".join("    [" + ", ".join(repr(float(v)) for v in row) + "]" for row in turns)
    if note is None:
        note = f"dropped into a {side * 1e3:.1f} mm box"
    walls = "".join(f"""[[walls]]
type = "plane"
point = {point}
normal = {normal}
""" for point, normal in (([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]), ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
                          ([side, 0.0, 0.0], [-1.0, 0.0, 0.0]), ([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
                          ([0.0, 0.0, side], [0.0, 0.0, -1.0])))
    Path(path).write_text(f"""# bench/reference.py level-set suite: {particles} SH S0.80 N10 particles of 4 mm, {nodes} nodes,
# {note}; {steps} steps of {dt} s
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


def contact_counts(i, j, particles):
    """(coordination, wall contacts per particle) of contact rows (i, j), j < 0 or j >= particles a
    wall: each particle pair (each particle-wall pair) counted once, however many contact points."""
    import numpy as np

    i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
    wall = (j < 0) | (j >= particles)
    a, b = np.minimum(i[~wall], j[~wall]), np.maximum(i[~wall], j[~wall])
    pairs = len(set(zip(a.tolist(), b.tolist())))
    walls = len(set(zip(i[wall].tolist(), j[wall].tolist())))
    return 2.0 * pairs / particles, walls / particles


def settle_levelset_bed(tmp, particles, nodes, seconds, threads, layers=SETTLED_LAYERS):
    """Settle the levelset-settled suite's bed with lsdem: the falling start's lattice (in a box
    of ``layers`` lattice layers) run for ``seconds`` of simulated time under gravity. Returns
    a dict: positions (N, 3), orientations (N, 4), kinetic (J per particle at the end),
    coordination, wall (contacts per particle), max_speed (m/s), steps, wall_seconds."""
    import numpy as np

    from lsdem.case import load_case
    from lsdem.run import Run

    steps = int(round(seconds / LS_DT))
    path = levelset_box_case(tmp / "levelset_settle.toml", particles, nodes, steps, layers=layers,
                             note="the levelset-settled suite's settle (lsdem): dropped from a lattice")
    out = tmp / "lsdem_settle"
    if out.exists():
        shutil.rmtree(out)
    began = time.perf_counter()
    run = Run.start(load_case(path), out, threads=threads, quiet=True)
    run.execute()
    state, sim = run.state, run.sim
    contacts = sim.contacts()
    coordination, wall = contact_counts(contacts["i"], contacts["j"], particles)
    return {"positions": np.array(state.position), "orientations": np.array(state.quaternion),
            "kinetic": sum(sim.kinetic_energy()) / particles, "coordination": coordination, "wall": wall,
            "max_speed": float(np.max(np.linalg.norm(state.velocity, axis=1))), "steps": steps,
            "wall_seconds": time.perf_counter() - began}


def settled_case(tmp, particles, nodes, steps, bed, layers=SETTLED_LAYERS):
    """The levelset-settled suite's timed case: the settled bed (settle_levelset_bed) at rest,
    ``steps`` steps; both engines run this one file (YADE's deck from lsdem's packing of it)."""
    return levelset_box_case(tmp / "levelset_settled.toml", particles, nodes, steps, layers=layers,
                             start=(bed["positions"], bed["orientations"]),
                             note=f"the settled bed of bench/reference.py's levelset-settled suite (lsdem's settle, "
                                  f"{bed['steps']} steps), at rest")


def bench_lsdem_contacts(particles, threads, tmp, case):
    """bench_lsdem on ``case`` (its own steps); returns (steps, loop seconds, {"coordination",
    "wall", "max_speed"} at the end of the timed steps)."""
    import numpy as np

    runs = []
    steps, loop = bench_lsdem(particles, 0.0, threads, tmp, case, [], runs=runs)
    contacts = runs[0].sim.contacts()
    coordination, wall = contact_counts(contacts["i"], contacts["j"], particles)
    speed = float(np.max(np.linalg.norm(runs[0].state.velocity, axis=1)))
    return steps, loop, {"coordination": coordination, "wall": wall, "max_speed": speed}


# appended to the YADE level-set script of the levelset-settled suite: after the timed run (and
# its "yade: done" line), the interactions with real geometry (penetrationDepth > 0) at the end
YADE_CONTACT_COUNT = r'''

_pairs = _walls = 0
for _i in O.interactions:
    if not _i.isReal or _i.geom is None or _i.geom.penetrationDepth <= 0:
        continue
    if _i.id1 < N and _i.id2 < N:
        _pairs += 1
    elif _i.id1 < N or _i.id2 < N:
        _walls += 1
_speed = max(O.bodies[k].state.vel.norm() for k in range(N))
print("yade: contacts %d pairs %d walls %.6g max_speed" % (_pairs, _walls, _speed), flush=True)
'''


def bench_yade_contacts(particles, threads, tmp, case):
    """YADE's level-set deck of ``case`` (its own steps), the contact count appended; returns
    (steps, loop seconds, {"coordination", "wall", "max_speed"} at the end of the timed steps)."""
    from reference.engines import run_deck, write_deck

    deck = tmp / f"yade_levelset_settled_{threads}"
    if deck.exists():
        shutil.rmtree(deck)
    write_deck(case, "yade", "levelset", deck, overrides=[])
    with open(deck / "script.py", "a") as script:
        script.write(YADE_CONTACT_COUNT)
    run_deck(deck, threads=threads, quiet=True)
    text = (deck / "stdout.log").read_text()
    done = re.search(r"yade: done, (\d+) steps in ([0-9.eE+-]+) s", text)
    count = re.search(r"yade: contacts (\d+) pairs (\d+) walls ([0-9.eE+-]+) max_speed", text)
    return int(done.group(1)), float(done.group(2)), {"coordination": 2.0 * int(count.group(1)) / particles,
                                                      "wall": int(count.group(2)) / particles,
                                                      "max_speed": float(count.group(3))}


def bench_lsdem(particles, seconds, threads, tmp, case=CASE, case_overrides=None, runs=None):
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
    if runs is not None:  # the caller reads the run's end state
        runs.append(run)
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
    if "levelset-settled" in args.suites:
        bed = settle_levelset_bed(tmp, args.ls_particles, args.nodes, args.settle_seconds, max(args.thread_list))
        print(f"levelset-settled: lsdem settled {args.ls_particles} particles ({args.nodes} nodes) for "
              f"{args.settle_seconds} s ({bed['steps']} steps, {bed['wall_seconds']:.0f} s wall): coordination "
              f"{bed['coordination']:.2f}, wall contacts {bed['wall']:.2f} per particle, kinetic energy "
              f"{bed['kinetic']:.3g} J per particle, fastest {bed['max_speed']:.3g} m/s", flush=True)
        args.settle_record = {key: bed[key] for key in ("steps", "kinetic", "coordination", "wall", "max_speed",
                                                        "wall_seconds")}
        settled = settled_case(tmp, args.ls_particles, args.nodes, args.settled_steps, bed)
        for n in args.thread_list:
            out += [("levelset-settled", f"lsdem SH S0.80, {args.nodes} nodes", args.ls_particles, n,
                     lambda n=n: bench_lsdem_contacts(args.ls_particles, n, tmp, settled)),
                    ("levelset-settled", f"YADE level-set SH S0.80, {args.nodes} nodes", args.ls_particles, n,
                     lambda n=n: bench_yade_contacts(args.ls_particles, n, tmp, settled))]
    return out


SUITE_LABELS = {"levelset": "levelset: falling start (few contacts)",
                "levelset-settled": "levelset-settled: settled bed"}
SUITES = ("spheres", "multisphere", "levelset", "levelset-settled")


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
    parser.add_argument("--settle-seconds", type=float, default=0.3,
                        help="levelset-settled: simulated seconds of lsdem's untimed settle")
    parser.add_argument("--settled-steps", type=int, default=200, help="levelset-settled: timed steps")
    parser.add_argument("--json", help="also write the table here")
    args = parser.parse_args(argv)
    args.suites = [s.strip() for s in args.suites.split(",")]
    unknown = set(args.suites) - set(SUITES)
    if unknown:
        parser.error(f"--suites: unknown {', '.join(sorted(unknown))} ({', '.join(SUITES)})")
    args.thread_list = [int(t) for t in args.threads.split(",")]
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_reference_") as tmp:
        tmp = Path(tmp)
        # warm numba's cache once so compilation is not timed (it is outside the loop clock anyway)
        bench_lsdem(min(args.particles, 50), 0.002, 1, tmp / "warm")
        shown = None
        for suite, label, particles, n, runner in suites(args, tmp):
            if suite != shown and suite in SUITE_LABELS:
                print(f"-- {SUITE_LABELS[suite]}", flush=True)
            shown = suite
            began = time.perf_counter()
            steps, loop, *more = runner()
            rows.append({"suite": suite, "engine": label, "threads": n, "particles": particles, "steps": steps,
                         "loop_seconds": loop, "wall_seconds": time.perf_counter() - began,
                         "particle_steps_per_second": particles * steps / loop})
            contacts = ""
            if more:  # the levelset-settled suite's contacts at the end of the timed steps
                rows[-1]["contacts_at_end"] = more[0]
                rows[-1]["settle"] = args.settle_record  # lsdem's untimed settle of the bed both engines start from
                contacts = (f"  coordination {more[0]['coordination']:.2f}, wall contacts {more[0]['wall']:.2f} per "
                            f"particle, fastest {more[0]['max_speed']:.3g} m/s at the end")
            print(f"{label:34s} threads {n}: {steps} steps in {loop:.2f} s  "
                  f"{rows[-1]['particle_steps_per_second']:.3g} particle-steps/s" + contacts, flush=True)
    print(f"\nmachine: {platform.node()} {platform.processor() or platform.machine()}, "
          f"{__import__('os').cpu_count()} cores")
    print("| suite | engine | particles | threads | particle-steps/s | us per particle-step | vs lsdem |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        base = next(r for r in rows if r["suite"] == row["suite"] and r["engine"].startswith("lsdem")
                    and r["threads"] == row["threads"])
        row["vs_lsdem"] = row["particle_steps_per_second"] / base["particle_steps_per_second"]
        print(f"| {SUITE_LABELS.get(row['suite'], row['suite'])} | {row['engine']} | {row['particles']} | "
              f"{row['threads']} | {row['particle_steps_per_second']:.3g} | "
              f"{1e6 / row['particle_steps_per_second']:.2f} | {row['vs_lsdem']:.2f} |")
    for row in rows:
        if row["suite"] == "levelset-settled" and not row["engine"].startswith("lsdem"):
            print(f"levelset-settled, threads {row['threads']}: lsdem / {row['engine']} = {1 / row['vs_lsdem']:.3g}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
