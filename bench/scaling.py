"""Cost per particle-step and memory per particle against the number of bodies (issue 21, goal 4).

Usage: python bench/scaling.py [--counts 1000,3000,10000] [--nodes 1000] [--threads 1,2]
                               [--settle 0.1] [--steps 200] [--repeats 2] [--json bench/scaling.json]
                               [--states DIR] [--settle-threads T] [--drop] [--drum section|similar]

For each N of --counts, bench/solver.py's ``bed`` builds a drum sized for a ~35 % fill with N
S_r = 0.80, N = 10 SH bodies of --nodes nodes, on a lattice that hangs from the top of the
drum (highest sites first). With --drum section (the default) every N has the smallest N's
cross-section and a length in proportion to N, so the beds have the same depth, fill and
contacts per particle and differ only in N; --drum similar keeps bed()'s drum of 10 diameters'
length, its radius growing with N (a deeper bed, which compacts for longer). Released there, nothing touches for the first ~0.07 s (N = 1000)
to ~0.16 s (N = 10,000) and the top layer lands only after t_land = sqrt(2 h / g), h its
height over the surface of a 35 % fill (0.12 s, 0.21 s): a 0.05 s settle would time a falling
lattice with no contacts. So by default the lattice is mirrored (y -> -y: the same sites, inside
the drum, standing on its floor) and settles --settle seconds from there (0.1 s: the loose
lattice, a solid fraction of ~0.15, is still compacting then, at ~4, 3.5 and 1.7 contacts per
particle for N = 1000, 3000, 10,000; a larger bed compacts for longer, so the per-N costs are
also fitted as a + b * contacts per particle, a and b the same for every N); --drop releases it
from the top instead and settles t_land + --settle. The settle runs on the largest thread
count (or --settle-threads), with progress (simulated time, contacts per particle, kinetic energy, wall time) printed
as it goes. The drum then turns at --rpm (30) for --turn (250) steps and --steps steps are timed
per thread count, the best of --repeats, each from the same saved state (as bench/solver.py does).

Per N it prints seconds per particle-step (and particle-steps/s) per thread count, the ratio
to the smallest N's, contacts per particle (pairs count twice, once for each body; walls once)
and the Verlet rebuilds of the timed steps, the stage shares of a step on one thread (solver's
``stage_shares``: pair contacts, walls, broad phase at the measured rebuild rate, integration),
and memory per particle: (a) the bytes of the simulation's arrays (state, omega, particle table,
the contact store with its pair list, slots, node caches and incidence, the per-thread scratch;
the template table is shared and listed apart) over N, and (b) the growth of the process's
peak RSS (ru_maxrss) per body between consecutive sizes. The figures go to --json.
"""

import argparse
import gc
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(ROOT / "bench"))

from solver import STATE, bed, stage_shares  # noqa: E402

FILL = 0.35  # the fill bench/solver.py's bed is sized for


def cpu_model():
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    for line in out.splitlines():
        if line.lower().startswith("model name"):
            return line.split(":", 1)[1].strip()
    return None


def peak_rss_bytes():
    """The process's peak resident set so far (ru_maxrss: KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak if sys.platform == "darwin" else 1024 * peak


def fill_surface(radius, fill=FILL):
    """Height (m, drum axis at 0, gravity along -y) of the free surface of a flat bed filling
    ``fill`` of the drum's cross-section: the segment of central angle t has area fraction
    (t - sin t) / (2 pi)."""
    low, high = 0.0, 2 * np.pi
    for _ in range(60):
        t = 0.5 * (low + high)
        low, high = (t, high) if (t - np.sin(t)) / (2 * np.pi) < fill else (low, t)
    return -radius * np.cos(0.5 * t)


def landing_time(sim, radius):
    """Seconds until the top layer of the released lattice falls to the surface of the bed."""
    g = float(np.linalg.norm(sim.gravity))
    drop = float(sim.state.position[:, 1].max()) - fill_surface(radius)
    return float(np.sqrt(2 * max(drop, 0.0) / g))


def contact_counts(sim):
    """(contacts per particle, pair contacts, wall contacts): a pair counts for both its bodies."""
    j = sim.contacts()["j"]
    pairs, walls = int(np.sum(j >= 0)), int(np.sum(j < 0))
    return (2 * pairs + walls) / sim.particles.count, pairs, walls


def array_bytes(sim):
    """{group: bytes} of the arrays a simulation holds (each buffer counted once), and the shared template table's."""
    seen = set()

    def total(arrays):
        n = 0
        for a in arrays:
            if isinstance(a, np.ndarray):
                key = (a.__array_interface__["data"][0], a.nbytes)
                if key not in seen:
                    seen.add(key)
                    n += a.nbytes
        return n

    s, p, store = sim.state, sim.particles, sim.contact_store
    groups = {
        "state": total([getattr(s, f) for f in STATE] + [sim.omega]),
        "particle table": total([p.template, p.species, p.mass, p.inertia, p.radius, p.bounding_radius]),
        "pair list and slots": total([store.pairs, store.pair_count, store.pair_geometry, store.pair_spring,
                                      store.pair_force, store.pair_torque, store.reference]),
        "pair incidence": total(store.incidence),
        "wall slots": total([store.wall_count, store.wall_geometry, store.wall_spring]),
        "pair node caches": total(store.pair_cache),
        "wall node caches": total(store.wall_cache),
        "scratch (per thread)": total(list(sim._scratch)),
    }
    shared = total([getattr(sim.table, f) for f in vars(sim.table) if isinstance(getattr(sim.table, f), np.ndarray)])
    return groups, shared


def settle(sim, seconds, chunk, label):
    steps = int(seconds / sim.dt)
    done, start = 0, time.perf_counter()
    while done < steps:
        k = min(chunk, steps - done)
        sim.advance(k)
        done += k
        wall = time.perf_counter() - start
        cpp, _, _ = contact_counts(sim)
        kinetic = sum(sim.kinetic_energy()) / sim.particles.count
        eta = wall / done * (steps - done)
        print(f"  [{label}] settle {done * sim.dt:.4f}/{steps * sim.dt:.4f} s  contacts/particle {cpp:5.2f}  "
              f"KE/particle {kinetic:.3g} J  wall {wall:6.0f} s  (eta {eta:.0f} s)", flush=True)
    return steps, time.perf_counter() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", default="1000,3000,10000")
    parser.add_argument("--nodes", type=int, default=1000)
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--settle", type=float, default=0.1,
                        help="simulated seconds of settling (with --drop: after the lattice's top layer lands)")
    parser.add_argument("--settle-threads", type=int,
                        help="threads of the settle (default: the most of --threads; on a loaded machine one "
                             "thread can be the faster)")
    parser.add_argument("--drum", choices=("section", "similar"), default="section",
                        help="section (default): every N in a drum of the smallest N's cross-section, its length "
                             "in proportion to N, so the bed has the same depth, fill and settling; similar: "
                             "bench/solver.py's drum of 10 diameters' length, its radius growing with N")
    parser.add_argument("--drop", action="store_true",
                        help="release the lattice where bed() puts it, hanging from the top of the drum (as "
                             "bench/solver.py does), instead of mirrored onto the floor")
    parser.add_argument("--rpm", type=float, default=30.0)
    parser.add_argument("--turn", type=int, default=250, help="steps turning before the timed steps")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--chunk", type=int, default=1000, help="settle steps between progress lines")
    parser.add_argument("--share-repeats", type=int, default=20,
                        help="calls per stage in the stage shares (0: skip them)")
    parser.add_argument("--json", default=str(ROOT / "bench" / "scaling.json"))
    parser.add_argument("--states", metavar="DIR",
                        help="keep each settled, turning bed here (npz) and, when one is there, time it instead of "
                             "settling again (a re-timing on a quieter machine)")
    args = parser.parse_args(argv)
    import numba

    import lsdem.kernels.step  # noqa: F401  (sets the threading layer)
    from lsdem.drum import omega_from_rpm
    from shtools import atomic
    from shtools import template as templates
    from shtools.io import read_anm

    wall_start = time.perf_counter()
    counts = [int(v) for v in args.counts.split(",") if v.strip()]
    thread_counts = [int(t) for t in args.threads.split(",")]
    most = max(thread_counts) if args.settle_threads is None else args.settle_threads
    machine = {"platform": platform.platform(), "machine": platform.machine(), "cpu_count": os.cpu_count(),
               "cpu_model": cpu_model(), "numba": numba.__version__, "threading_layer": numba.config.THREADING_LAYER,
               "numba_num_threads": numba.config.NUMBA_NUM_THREADS, "python": platform.python_version()}
    print(f"machine: {machine['platform']}, {machine['cpu_count']} cpus ({machine['cpu_model']}), "
          f"numba {machine['numba']} ({machine['threading_layer']}, NUMBA_NUM_THREADS {machine['numba_num_threads']}); "
          f"threads timed {thread_counts}, settle on {most}", flush=True)
    shape = read_anm(ROOT / "cases" / "shapes" / "sphericity" / "S0.80_N10.anm")
    template = templates.build_template(shape, node_count=args.nodes)
    record = {"source": "bench/scaling.py", "date": time.strftime("%Y-%m-%d"), "machine": machine,
              "body": f"SH S0.80 N10, {len(template.nodes)} nodes", "threads": thread_counts,
              "settle_s": args.settle, "drum": args.drum, "start": "drop from the top" if args.drop else "lattice mirrored onto the floor", "settle_threads": most, "rpm": args.rpm, "turn_steps": args.turn,
              "timed_steps": args.steps, "repeats": args.repeats, "sizes": []}
    rss_before = peak_rss_bytes()
    previous_peak, previous_n = None, None
    rows = []
    for n in counts:
        t0 = time.perf_counter()
        numba.set_num_threads(min(most, numba.config.NUMBA_NUM_THREADS))
        length = None if args.drum == "similar" else 10 * template.equivalent_diameter * n / counts[0]
        sim, radius = bed(template, n, np.random.default_rng(1), length=length)
        drum_length = 10 * template.equivalent_diameter if length is None else length
        built = time.perf_counter() - t0
        if not args.drop:  # the hanging lattice mirrored to stand on the drum's floor (the same sites, y -> -y)
            sim.state.position[:, 1] *= -1.0
            sim._build_pairs()
            sim.evaluate_forces()
        t_land = landing_time(sim, radius) if args.drop else 0.0
        print(f"N {n}: drum R {radius:.4f} m, length {drum_length:.3f} m, dt {sim.dt:.3g} s, built in {built:.1f} s; top layer lands "
              f"after ~{t_land:.3f} s; settling {t_land + args.settle:.3f} s on {most} threads", flush=True)
        saved = Path(args.states) / f"bed_{n}_{args.drum}_nodes{args.nodes}_settle{args.settle:g}{'_drop' if args.drop else ''}_turn{args.turn}.npz" \
            if args.states else None
        sim.omega_drum = omega_from_rpm(args.rpm)
        if saved is not None and saved.exists():  # the settled, turning bed of an earlier run: time it again
            with np.load(saved) as held:
                for warm in (True, False):  # one step first, so that the timed steps load no compiled code
                    for field in STATE:
                        getattr(sim.state, field)[:] = held["state_" + field]
                    sim.restore_contacts({k[len("contact_"):]: held[k] for k in held.files if k.startswith("contact_")})
                    sim.drum_angle = float(held["drum_angle"])
                    if warm:
                        sim.advance(1)
                settle_steps, settle_wall = int(held["settle_steps"]), float(held["settle_wall"])
            print(f"  [N {n}] settled bed loaded from {saved}", flush=True)
        else:
            sim.omega_drum = 0.0
            settle_steps, settle_wall = settle(sim, t_land + args.settle, args.chunk, f"N {n}")
            sim.omega_drum = omega_from_rpm(args.rpm)
            sim.advance(args.turn)
            if saved is not None:
                saved.parent.mkdir(parents=True, exist_ok=True)
                np.savez(saved, drum_angle=sim.drum_angle, settle_steps=settle_steps, settle_wall=settle_wall,
                         **{"state_" + f: getattr(sim.state, f) for f in STATE},
                         **{"contact_" + k: v for k, v in sim.contact_arrays().items()})
        cpp, pair_contacts, wall_contacts = contact_counts(sim)
        start_state = {field: getattr(sim.state, field).copy() for field in STATE}
        start_contacts = {field: array.copy() for field, array in sim.contact_arrays().items()}
        start_angle = sim.drum_angle
        entry = {"N": n, "drum_radius_m": radius, "drum_length_m": drum_length, "dt_s": sim.dt, "landing_s": t_land, "settle_total_s": settle_steps * sim.dt, "settle_steps": settle_steps,
                 "settle_wall_s": settle_wall, "contacts_per_particle": cpp, "pair_contacts": pair_contacts,
                 "wall_contacts": wall_contacts, "pairs_in_list": int(len(sim.contact_store.pairs)),
                 "seconds_per_particle_step": {}, "rebuilds_per_step": {}, "repeat_seconds": {},
                 "load_average_before_timing": list(os.getloadavg())}
        for threads in thread_counts:
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
            best, rebuilds, times = np.inf, [], []
            for _ in range(max(args.repeats, 1)):
                for field in STATE:
                    getattr(sim.state, field)[:] = start_state[field]
                sim.restore_contacts(start_contacts)
                sim.drum_angle = start_angle
                before = sim.rebuilds
                start = time.perf_counter()
                sim.advance(args.steps)
                times.append(time.perf_counter() - start)
                best = min(best, times[-1])
                rebuilds.append(sim.rebuilds - before)
            entry["seconds_per_particle_step"][str(threads)] = best / (args.steps * n)
            entry.setdefault("seconds_per_contact_step", {})[str(threads)] = best / (args.steps * n * max(cpp, 1e-9))
            entry["rebuilds_per_step"][str(threads)] = float(np.mean(rebuilds)) / args.steps
            entry["repeat_seconds"][str(threads)] = times
            print(f"  N {n} threads {threads}: {best / (args.steps * n):.4g} s per particle-step "
                  f"({args.steps * n / best:.4g} particle-steps/s), {np.mean(rebuilds):.1f} rebuilds "
                  f"in {args.steps} steps (repeats {', '.join(f'{t:.2f}' for t in times)} s; "
                  f"load average {os.getloadavg()[0]:.2f})", flush=True)
        groups, shared = array_bytes(sim)
        entry["array_bytes"] = groups
        entry["array_bytes_per_particle"] = sum(groups.values()) / n
        entry["template_table_bytes"] = shared
        entry["pairs_per_particle"] = len(sim.contact_store.pairs) / n
        if args.share_repeats > 0:
            numba.set_num_threads(1)
            rate = max(entry["rebuilds_per_step"][str(thread_counts[0])], 0.0)
            shares = stage_shares(sim, args.steps, rate, repeats=args.share_repeats)
            entry["stage_seconds_per_particle_step_1_thread"] = {k: v / n for k, v in shares.items()}
            print(f"  N {n} stages on 1 thread, s per particle-step: "
                  + ", ".join(f"{k} {v / n:.3g}" for k, v in shares.items()), flush=True)
        del sim, start_state, start_contacts
        gc.collect()
        peak = peak_rss_bytes()
        entry["peak_rss_bytes"] = peak
        if previous_peak is not None:
            entry["peak_rss_growth_per_body_bytes"] = (peak - previous_peak) / (n - previous_n)
        previous_peak, previous_n = peak, n
        entry["wall_s"] = time.perf_counter() - t0
        print(f"  N {n}: arrays {entry['array_bytes_per_particle'] / 1024:.1f} KiB per particle ("
              + ", ".join(f"{k} {v / n / 1024:.2f}" for k, v in groups.items())
              + f"; template table {shared / 2**20:.1f} MiB shared), peak RSS {peak / 2**20:.0f} MiB; "
              f"{entry['wall_s']:.0f} s", flush=True)
        record["sizes"].append(entry)
        rows.append(entry)
        record["wall_s"] = time.perf_counter() - wall_start
        atomic.write_text(args.json, json.dumps(record, indent=1) + "\n")  # a partial record survives a kill

    base = rows[0]
    print(f"\n{'N':>6} {'threads':>7} {'s/particle-step':>16} {'p-steps/s':>10} {'ratio':>6} {'contacts/p':>10} "
          f"{'s/contact-step':>14} {'ratio':>6} {'pairs/p':>7} {'rebuild/step':>12} {'arrays KiB/p':>12} {'RSS KiB/body':>12}")
    for entry in rows:
        for threads in thread_counts:
            cost = entry["seconds_per_particle_step"][str(threads)]
            ratio = cost / base["seconds_per_particle_step"][str(threads)]
            growth = entry.get("peak_rss_growth_per_body_bytes")
            print(f"{entry['N']:>6} {threads:>7} {cost:16.4g} {1 / cost:10.4g} {ratio:6.3f} "
                  f"{entry['contacts_per_particle']:10.2f} {entry['seconds_per_contact_step'][str(threads)]:14.4g} "
                  f"{entry['seconds_per_contact_step'][str(threads)] / base['seconds_per_contact_step'][str(threads)]:6.3f} "
                  f"{entry['pairs_per_particle']:7.2f} "
                  f"{entry['rebuilds_per_step'][str(threads)]:12.4f} {entry['array_bytes_per_particle'] / 1024:12.1f} "
                  f"{'-' if growth is None else f'{growth / 1024:.1f}':>12}")
    spread = {}
    for threads in thread_counts:
        costs = [e["seconds_per_particle_step"][str(threads)] for e in rows]
        spread[str(threads)] = max(costs) / min(costs)
        print(f"threads {threads}: max/min cost per particle-step over N {spread[str(threads)]:.3f} "
              f"({'within' if spread[str(threads)] <= 1.1 else 'NOT within'} 1.1x)")
    record["cost_spread"] = spread
    if len(rows) >= 2:
        # the beds of different N need not reach the same contacts per particle (a larger bed compacts
        # for longer); a cost a + b * (contacts per particle), a and b the same for every N, is linear
        # in N at any one contact density: fit it and show each N's deviation from it
        record["fit_a_plus_b_contacts"] = {}
        c = np.array([e["contacts_per_particle"] for e in rows])
        for threads in thread_counts:
            y = np.array([e["seconds_per_particle_step"][str(threads)] for e in rows])
            (b, a), *_ = np.linalg.lstsq(np.stack([c, np.ones_like(c)], axis=1), y, rcond=None)
            deviation = y / (a + b * c)
            record["fit_a_plus_b_contacts"][str(threads)] = {"a": a, "b": b, "measured_over_fit": deviation.tolist()}
            print(f"threads {threads}: cost = {a:.3g} + {b:.3g} x contacts per particle s per particle-step; "
                  "measured/fit " + ", ".join(f"N {e['N']} {d:.3f}" for e, d in zip(rows, deviation)))
    record["peak_rss_before_bytes"] = rss_before
    record["wall_s"] = time.perf_counter() - wall_start
    atomic.write_text(args.json, json.dumps(record, indent=1) + "\n")
    print(f"wall {record['wall_s']:.0f} s; written {args.json}")


if __name__ == "__main__":
    main()
