"""Particle-steps per second of the lsdem time loop on a settled, turning drum bed.

Usage: python bench/solver.py [--particles 300] [--nodes 500,1000] [--threads 1,2] [--settle 0.15]
                              [--steps 1000] [--repeats 3] [--reference]

For each body (exact spheres on the analytic fast path; the S_r = 0.80, N = 10
SH particle of cases/shapes on the level-set path at each node count) the
bed is filled, settled for --settle seconds, the drum (sized for a ~35 %
fill) starts at 30 rpm, and the throughput of --steps steps is measured per
thread count, the best of --repeats runs, each from the same state (the bed keeps
developing as the drum turns, so every thread count and repeat starts from the state
of the first; on a shared VM the same run varies by +-15 %, and the best is the least
disturbed). Prints one table row per configuration with the machine.

``--reference`` then measures, in the same invocation and on the same machine,
the engines of the reference harness (bench/reference.py): LIGGGHTS and YADE on
the same number of plain spheres (and lsdem's fast path beside them), and YADE's
own level-set DEM on the same SH bodies with the same node count and grid (built
from lsdem's), in a box of five planes since YADE's level-set bodies have no drum
(and lsdem on that box beside it): once from the falling start (few contacts: no measure
of contact cost) and once on the bed lsdem settled in that box (the contacting bed both
engines time from the same start; bench/reference.py's ``levelset-settled`` suite).
Where the level-set time goes, stage by stage: bench/roofline.py.
"""

import argparse
import dataclasses
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(ROOT / "bench"))
STATE = ("position", "velocity", "quaternion", "angular_momentum", "force", "torque")


def bed(template, count, rng, density=2500.0, length=None):
    """A drum of ``count`` bodies on a lattice hanging from its top, sized for a ~35 % fill.

    ``length`` (m) defaults to 10 equivalent diameters; the radius follows from the count and
    the length, so a length in proportion to the count keeps the radius (and the bed's depth).
    """
    from lsdem import drum, fill
    from lsdem.setup import body_moments
    from lsdem.simulation import MaterialLaw, Simulation, Walls
    from lsdem.state import Particles, State

    length = 10 * template.equivalent_diameter if length is None else float(length)
    # room for the lattice fill (one site per (2.1 bounding radii)^3), then some
    site = (2.1 * template.bounding_radius) ** 3
    radius = float(np.sqrt(1.6 * count * site / (np.pi * length))) + template.bounding_radius
    x = fill.lattice_fill(count, template.bounding_radius, radius, length, rng)
    q = fill.random_orientations(count, rng)
    mass = density * template.volume
    inertia = density * body_moments(template)
    particles = Particles(np.zeros(count, np.int64), np.zeros(count, np.int64), np.full(count, mass),
                          np.tile(inertia, (count, 1)), np.full(count, template.equivalent_radius),
                          np.full(count, template.bounding_radius))
    state = State(x, np.zeros((count, 3)), q, np.zeros((count, 3)), np.zeros((count, 3)), np.zeros((count, 3)))
    dt, _, _ = drum.auto_time_step(template.equivalent_radius, density, 1e7, 0.3,
                                   drum.expected_impact_speed(radius, np.pi))
    sim = Simulation([template], particles, state, MaterialLaw(1e7, 0.3, 0.3, 0.002, 0.3, 0.3),
                     Walls.drum(radius, length), gravity=(0.0, -9.81, 0.0), dt=dt)
    return sim, radius


def stage_shares(sim, steps, rebuild_rate, repeats=200):
    """Seconds per step in each stage, timed by calling the stage kernels alone on the current state.

    pair contacts (narrow phase + law + reduction, walls off), walls (the
    difference with walls on), broad phase (a Verlet rebuild times the
    measured rebuild rate), integration (kick, drift, rotation, kick).
    The contact history moves a little; run this after the throughput figures.
    """
    from lsdem.kernels import cells, step
    from lsdem.simulation import Walls

    def per_call(function):
        function()
        start = time.perf_counter()
        for _ in range(repeats):
            function()
        return (time.perf_counter() - start) / repeats

    with_walls = per_call(sim.evaluate_forces)
    walls, store = sim.walls, sim.contact_store
    sim.walls = Walls()  # and a store with no wall slots, as Simulation checks
    sim.contact_store = dataclasses.replace(
        store, wall_count=np.ascontiguousarray(store.wall_count[:, :0]),
        wall_geometry=np.ascontiguousarray(store.wall_geometry[:, :0]),
        wall_spring=np.ascontiguousarray(store.wall_spring[:, :0]),
        wall_cache=tuple(np.ascontiguousarray(c[:, :0]) for c in store.wall_cache))
    try:
        without_walls = per_call(sim.evaluate_forces)
    finally:
        sim.walls, sim.contact_store = walls, store
    x, p = sim.state.position, sim.particles
    lanes = sim.lanes
    broad = per_call(lambda: cells.pair_incidence(cells.build_pairs(x, p.bounding_radius + 0.5 * sim.skin, lanes),
                                                  len(x)))
    s = sim.state
    no_force, no_torque = np.zeros_like(s.force), np.zeros_like(s.torque)

    def integrate():  # the same kernels as a step, with no force and no time passing, so the state stays put
        step.kick(sim.dt, s.position, s.velocity, s.quaternion, s.angular_momentum, no_force, no_torque, p.mass)
        step.drift(0.0, s.position, s.velocity, s.quaternion, s.angular_momentum, p.inertia)
        step.update_angular_velocity(s.quaternion, s.angular_momentum, p.inertia, sim.omega)
        step.kick(sim.dt, s.position, s.velocity, s.quaternion, s.angular_momentum, no_force, no_torque, p.mass)

    integration = per_call(integrate)
    return {"pair contacts": without_walls, "walls": max(with_walls - without_walls, 0.0),
            "broad phase": broad * rebuild_rate, "integration": integration}


def machine_speedup(threads, repeats=5):
    """{threads: speed-up over one thread} of bench/kernels.independent_chains (2000 chains of 2000
    links, the best of ``repeats``): the ceiling this machine puts on any kernel's thread scaling
    (on a shared VM two vCPUs may share a core or its caches)."""
    import numba

    from kernels import independent_chains

    seeds = np.random.default_rng(0).random(2000)
    independent_chains(seeds, 10)
    best = {}
    previous = numba.get_num_threads()
    try:
        for t in threads:
            numba.set_num_threads(min(t, numba.config.NUMBA_NUM_THREADS))
            times = []
            for _ in range(repeats):
                start = time.perf_counter()
                independent_chains(seeds, 2000)
                times.append(time.perf_counter() - start)
            best[t] = min(times)
    finally:
        numba.set_num_threads(previous)
    return {t: best[threads[0]] / best[t] for t in threads}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=300)
    parser.add_argument("--nodes", default="500,1000", help="node counts of the SH bodies, comma-separated (\"\": none)")
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--settle", type=float, default=0.15)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3, help="time --steps steps this many times, keep the best")
    parser.add_argument("--shares", action="store_true",
                        help="also time the stages (pair contacts, walls, broad phase, integration) alone")
    parser.add_argument("--reference", action="store_true",
                        help="also time LIGGGHTS and YADE spheres and YADE level-set bodies (bench/reference.py)")
    parser.add_argument("--record", metavar="JSON",
                        help="also write the figures where `lsdem run --dry-run` reads its time estimates "
                             "(lsdem/throughput.json)")
    args = parser.parse_args()
    import numba

    import lsdem.kernels.step  # noqa: F401  (sets the threading layer)
    from lsdem.drum import omega_from_rpm
    from shtools import template as templates
    from shtools.io import read_anm
    from shtools.shape import sphere

    print(f"machine: {platform.machine()} {os.cpu_count()} cores, numba {numba.__version__} "
          f"({numba.config.THREADING_LAYER}), {args.particles} particles, settle {args.settle} s")
    bodies = [("sphere (fast path)", templates.build_template(sphere(2e-3)))]
    shape = read_anm(ROOT / "cases" / "shapes" / "sphericity" / "S0.80_N10.anm")
    for nodes in (int(v) for v in args.nodes.split(",") if v.strip()):  # --nodes "": spheres only
        bodies.append((f"SH S0.80 N10, {nodes} nodes", templates.build_template(shape, node_count=nodes)))
    record = {"machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.node()}",
              "date": time.strftime("%Y-%m-%d"), "source": "bench/solver.py", "particles": args.particles,
              "sphere": {}, "levelset": {}}
    thread_counts = [int(t) for t in args.threads.split(",")]
    ceiling = machine_speedup(thread_counts)
    print("machine ceiling (independent register-only chains, bench/kernels.py): "
          + ", ".join(f"{t} threads {ceiling[t]:.2f}x" for t in thread_counts))
    record["machine_speedup"] = {str(t): round(ceiling[t], 3) for t in thread_counts}
    print(f"{'body':<28} {'grid':>12} {'threads':>7} {'particle-steps/s':>17} {'contacts':>8}")
    for name, template in bodies:
        sim, radius = bed(template, args.particles, np.random.default_rng(1))
        sim.advance(int(args.settle / sim.dt))
        sim.omega_drum = omega_from_rpm(30.0)
        sim.advance(250)
        start_state = {field: getattr(sim.state, field).copy() for field in STATE}
        start_contacts = {field: array.copy() for field, array in sim.contact_arrays().items()}
        start_angle = sim.drum_angle
        for threads in thread_counts:
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
            best = np.inf
            for _ in range(max(args.repeats, 1)):
                for field in STATE:
                    getattr(sim.state, field)[:] = start_state[field]
                sim.restore_contacts(start_contacts)
                sim.drum_angle = start_angle
                start = time.perf_counter()
                sim.advance(args.steps)
                best = min(best, time.perf_counter() - start)
            rate = args.steps * args.particles / best
            grid = "analytic" if template.is_sphere else "x".join(map(str, template.grid.shape))
            print(f"{name:<28} {grid:>12} {threads:>7} {rate:17.4g} {len(sim.contacts()['i']):>8}", flush=True)
            entry = record["sphere"] if template.is_sphere else record["levelset"].setdefault(str(len(template.nodes)), {})
            entry[str(threads)] = 1.0 / rate
            if args.shares:
                rebuilds = sim.rebuilds
                sim.advance(args.steps)
                rate_rebuild = (sim.rebuilds - rebuilds) / args.steps
                per_step = args.particles / rate
                shares = stage_shares(sim, args.steps, rate_rebuild)
                print("    shares of a step (%.3g ms): " % (1e3 * per_step) + ", ".join(
                    f"{k} {100 * v / per_step:.0f} %" for k, v in shares.items())
                    + f"; Verlet rebuild every {1 / max(rate_rebuild, 1e-9):.0f} steps", flush=True)
    if args.reference:
        import importlib.util

        # by path: the name `reference` is the project's package
        spec = importlib.util.spec_from_file_location("bench_reference", ROOT / "bench" / "reference.py")
        engines = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(engines)

        print("\nreference engines on the same machine (bench/reference.py):", flush=True)
        engines.main(["--suites", "spheres", "--particles", str(args.particles), "--threads", args.threads])
        for nodes in (v.strip() for v in args.nodes.split(",") if v.strip()):
            # the falling start (few contacts) and the settled bed (lsdem's settle, both engines timed on it)
            engines.main(["--suites", "levelset,levelset-settled", "--ls-particles", str(args.particles),
                          "--nodes", nodes, "--threads", args.threads])
    if args.record:
        import json

        from shtools import atomic

        record["note"] = "seconds per particle-step by node count (level set) and thread count"
        atomic.write_text(args.record, json.dumps(record, indent=1) + "\n")
        print(f"recorded in {args.record}")


if __name__ == "__main__":
    main()
