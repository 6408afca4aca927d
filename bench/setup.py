"""Seconds of each stage of a run's set-up, up to its first step, for the paper's drum with an SH shape.

Usage: python bench/setup.py [--shape S0.80_N10] [--count 10000] [--nodes 1000] [--cells 30]
                             [--old-fill 1000,2000] [--repeats 1]

The case is cases/paper/drum.toml (10,000 bodies of 4 mm in a drum of R = 0.1 m, L = 0.05 m, 1000
nodes and 30 cells per diameter) with its shape replaced by cases/shapes/sphericity/<shape>.anm
and its count by --count. The stages are those of ``lsdem run`` (lsdem.run.Run.start, less the
writing of the run folder), in its order:

    case         load the case (TOML, checks)
    templates    the shape's template: level set and surface nodes (shtools.template.build_template)
    scalars      time step, overlap limit, schedule, walls, health bounds
    fill         the shape-checked fill (lsdem.fill.shape_fill) with the case's seeded generator
    bodies       the rest of initial_conditions: particle table, inertia, state arrays
    table        TemplateTable.from_templates (the kernels' flat template arrays)
    simulation   the rest of Simulation(...): scratch, the Verlet list and the first forces
    health       the initial health check (overlaps, escapes)

The numba kernels are compiled or loaded from the cache inside the stage that first calls them
(run it twice for warm-cache figures). --old-fill also times the numpy reference fill
(lsdem.fill._shape_fill_numpy) on the case at those counts (it scans every placed body for
neighbours: ~7 min at 10,000 on one core), and checks that it places the same bodies.
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
PAPER = ROOT / "cases" / "paper" / "drum.toml"


def paper_case(shape, count, nodes, cells):
    from lsdem.case import loads_case

    text = PAPER.read_text()
    text = text.replace('shape = "../shapes/sphericity/S1.00_N10.anm"', f'shape = "../shapes/sphericity/{shape}.anm"')
    text = text.replace("count = 10000", f"count = {count}")
    text = text.replace("cells_per_diameter = 30", f"cells_per_diameter = {cells}")
    text = text.replace("nodes = 1000", f"nodes = {nodes}")
    return loads_case(text, source=str(PAPER), base_dir=PAPER.parent)


def set_up(shape, count, nodes, cells):
    """{stage: seconds} of one set-up, and the fill's (centres, orientations)."""
    from lsdem import fill
    from lsdem import setup
    from lsdem.health import Health, overlap_limit
    from lsdem.simulation import Simulation
    from lsdem.state import Clock
    from lsdem.templates import TemplateTable
    from lsdem.triggers import Schedule

    times = {}
    clock = [time.perf_counter()]

    def lap(name):
        now = time.perf_counter()
        times[name] = times.get(name, 0.0) + now - clock[0]
        clock[0] = now

    case = paper_case(shape, count, nodes, cells)
    lap("case")
    templates, group_template = setup.build_templates(case)
    lap("templates")
    dt, t_rayleigh, t_hertz, _ = setup.time_step(case, templates)
    limit, _ = overlap_limit(case)
    Schedule(case, dt)
    walls = setup.walls_of(case)
    health = Health(case, templates, dt, t_rayleigh, t_hertz, limit, case.drum.omega)
    lap("scalars")
    filled = {}
    shape_fill = fill.shape_fill

    def timed_fill(*args, **kwargs):
        lap("bodies")
        result = filled["result"] = shape_fill(*args, **kwargs)
        lap("fill")
        return result

    fill.shape_fill = timed_fill
    try:
        rng = np.random.default_rng(case.seed_sequence())
        particles, state = setup.initial_conditions(case, templates, group_template, rng)
    finally:
        fill.shape_fill = shape_fill
    lap("bodies")
    TemplateTable.from_templates(templates)
    lap("table")
    sim = Simulation(templates, particles, state, setup.material_law(case), walls, gravity=case.time.gravity, dt=dt)
    now = time.perf_counter()
    times["simulation"] = now - clock[0] - times["table"]  # Simulation builds its own table
    clock[0] = now
    health.check(sim, state, particles, Clock(rng_state=rng.bit_generator.state), None, True)
    lap("health")
    return times, filled["result"], case, templates, group_template


def old_fill(case, templates, group_template, count):
    """Seconds of the numpy reference fill of the case's first `count` bodies, and its result."""
    from lsdem import fill

    rng = np.random.default_rng(case.seed_sequence())
    owner = rng.permutation(np.zeros(count, dtype=np.int64))  # one group: what initial_conditions draws
    template_of = np.full(count, group_template[0], dtype=np.int64)[owner]
    began = time.perf_counter()
    result = fill._shape_fill_numpy(templates, template_of, case.drum.radius, case.drum.length, rng)
    seconds = time.perf_counter() - began
    rng = np.random.default_rng(case.seed_sequence())
    rng.permutation(np.zeros(count, dtype=np.int64))
    began = time.perf_counter()
    new = fill.shape_fill(templates, template_of, case.drum.radius, case.drum.length, rng)
    new_seconds = time.perf_counter() - began
    same = np.array_equal(result[0], new[0]) and np.array_equal(result[1], new[1])
    return seconds, new_seconds, same


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", default="S0.80_N10")
    parser.add_argument("--count", type=int, default=10000)
    parser.add_argument("--nodes", type=int, default=1000)
    parser.add_argument("--cells", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=1, help="set-ups in a row (the first compiles or loads kernels)")
    parser.add_argument("--old-fill", default="", help="counts at which to time the numpy reference fill too")
    args = parser.parse_args()

    print(f"# bench/setup.py: paper drum, {args.count} x {args.shape}, {args.nodes} nodes, {args.cells} cells per "
          f"diameter; {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"numba threads {os.environ.get('NUMBA_NUM_THREADS', 'default')}")
    runs = []
    for _ in range(args.repeats):
        times, result, case, templates, group_template = set_up(args.shape, args.count, args.nodes, args.cells)
        runs.append(times)
    stages = list(runs[0])
    print(f"{'stage':<12}" + "".join(f"{f'run {k + 1} (s)':>12}" for k in range(len(runs))))
    for stage in stages:
        print(f"{stage:<12}" + "".join(f"{run[stage]:12.2f}" for run in runs))
    print(f"{'total':<12}" + "".join(f"{sum(run.values()):12.2f}" for run in runs))
    if args.old_fill:
        print(f"{'bodies':>8}{'numpy fill (s)':>16}{'kernel fill (s)':>17}  same placements")
        for count in (int(c) for c in args.old_fill.split(",")):
            seconds, new_seconds, same = old_fill(case, templates, group_template, count)
            print(f"{count:>8}{seconds:16.2f}{new_seconds:17.2f}  {same}")


if __name__ == "__main__":
    main()
