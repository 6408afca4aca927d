"""Where a level-set contact's time goes, and how far that is from the work's own limit.

Usage: python bench/roofline.py [--particles 300] [--nodes 1000] [--settle 0.15] [--repeats 20]

On the bench's settled, turning bed (bench/solver.py: S_r 0.80 N10 bodies, 30 rpm), one thread:

1. The real kernel's cost per level-set pair in reach, cut into cumulative stages
   (bench/roofline_kernels.STAGES: transform, trilinear band test of the cached candidates,
   tricubic phi and gradient of the nodes in the band, their world rows, patches, fit), each
   stage timed as the narrow phase run up to it over every pair in reach; the choice of
   candidates (select_nodes) times its measured rate; the walls as the force pass with walls less
   without and the integration as bench/solver.py's shares time them; the law, slots, reduction,
   pair loop and rebuilds as what is left of a step of ``Simulation.advance``.
2. The same contact's essential work on data in cache: the tricubic samples of one contact's
   band nodes and its patches and fit, repeated on the same few grid bricks (L1), and the
   machine's multiply-add rate on the tricubic sum's arithmetic (4 x 64 multiply-adds a point).
   The ratio of the achieved cost to these is what memory, branches and calls add.
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STATE = ("position", "velocity", "quaternion", "angular_momentum", "force", "torque")
LOOP_STEPS = 100
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(ROOT / "bench"))


def best_time(function, repeats):
    function()
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=300)
    parser.add_argument("--nodes", type=int, default=1000)
    parser.add_argument("--settle", type=float, default=0.15)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args(argv)
    import numba

    numba.set_num_threads(1)
    import roofline_kernels as rk
    from solver import bed, stage_shares

    from lsdem.drum import omega_from_rpm
    from lsdem.kernels.step import CACHE_MARGIN
    from lsdem.simulation import _scratch
    from shtools import template as templates
    from shtools.io import read_anm

    shape = read_anm(ROOT / "cases" / "shapes" / "sphericity" / "S0.80_N10.anm")
    template = templates.build_template(shape, node_count=args.nodes)
    sim, _ = bed(template, args.particles, np.random.default_rng(1))
    sim.advance(int(args.settle / sim.dt))
    sim.omega_drum = omega_from_rpm(30.0)
    sim.advance(250)
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, {platform.processor() or '?'}, numba "
          f"{numba.__version__}, 1 thread; {args.particles} SH S0.80 N10 bodies at {len(template.nodes)} nodes, "
          f"grid {'x'.join(map(str, template.grid.shape))}")

    # the rate at which pairs choose their candidates again, over 200 steps
    pose_before = sim.contact_store.pair_cache[0].copy()
    pairs_before = sim.contact_store.pairs.copy()
    steps = 200
    sim.advance(steps)
    store = sim.contact_store
    same_list = len(pairs_before) == len(store.pairs) and np.array_equal(pairs_before, store.pairs)

    world, bodies, particles, shapes = sim._bundles()
    x, q, bound, radius, tmpl = bodies.x, bodies.q, particles.bound, particles.radius, particles.template
    pairs = store.pairs
    d = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    reach = np.flatnonzero(d < bound[pairs[:, 0]] + bound[pairs[:, 1]]).astype(np.int64)
    pose, cache_nodes, cache_count = (np.array(a) for a in store.pair_cache)
    if same_list:
        changed = np.any(pose[reach] != pose_before[reach], axis=1).sum()
        print(f"candidate choices: {changed} of {len(reach)} pairs in reach chose again within {steps} steps")
    e_star = float(world.material[0])
    work_all = _scratch(1, 4096)
    from lsdem.kernels.bundles import Work

    work = Work(*(getattr(work_all, field)[0] for field in Work._fields))  # thread 0's block
    select = best_time(lambda: rk.select_all(reach, pairs, x, q, bound, radius, tmpl, shapes, CACHE_MARGIN,
                                             pose, cache_nodes, cache_count), max(3, args.repeats // 4))
    timings = []
    for stage in range(len(rk.STAGES)):
        seconds = best_time(lambda: rk.narrow_stage(stage, reach, pairs, x, q, bound, radius, tmpl, shapes, e_star,
                                                    cache_nodes, cache_count, work), args.repeats)
        counts = rk.narrow_stage(stage, reach, pairs, x, q, bound, radius, tmpl, shapes, e_star, cache_nodes,
                                 cache_count, work)
        timings.append((rk.STAGES[stage], seconds, counts))
    tested, in_band, contacts, _ = timings[-1][2]
    # a whole step, timed by the loop itself (no Python between steps) from this state; the walls
    # and the integration as bench/solver.py's shares time them (the walls as the difference of
    # two force passes, so the Python around a pass cancels)
    saved = {f: getattr(sim.state, f).copy() for f in STATE}
    saved_contacts = {f: a.copy() for f, a in sim.contact_arrays().items()}
    angle = sim.drum_angle

    def loop():
        for f in STATE:
            getattr(sim.state, f)[:] = saved[f]
        sim.restore_contacts(saved_contacts)
        sim.drum_angle = angle
        sim.advance(LOOP_STEPS)

    step_total = best_time(loop, max(3, args.repeats // 4)) / LOOP_STEPS
    loop()
    sim_shares = stage_shares(sim, 1000, 0.0, repeats=args.repeats)
    pairs_pass = step_total - sim_shares["walls"] - sim_shares["integration"]
    n_reach = len(reach)
    print(f"pairs in reach {n_reach}, candidate nodes tested {tested} ({tested / n_reach:.1f} a pair), in the band "
          f"{in_band} ({in_band / n_reach:.1f}), contacts {contacts}")
    print(f"{'stage':<44} {'us a pair in reach':>18} {'us a contact':>12} {'share':>6}")
    previous = 0.0
    rows = []
    for name, seconds, _ in timings:
        rows.append((name, seconds - previous))
        previous = seconds
    narrow = previous
    changed_share = (changed / steps / n_reach) if same_list else 1 / 40
    rows.append(("choice of candidates (select_nodes x its rate)", select * changed_share))
    rows.append(("law, slots, reduction, pair loop, rebuilds (rest)", pairs_pass - narrow - select * changed_share))
    rows.append(("walls (pass with walls - without)", sim_shares["walls"]))
    rows.append(("integration", sim_shares["integration"]))
    for name, seconds in rows:
        print(f"{name:<44} {1e6 * seconds / n_reach:18.3f} {1e6 * seconds / max(contacts, 1):12.3f} "
              f"{100 * seconds / step_total:5.0f}%")
    label = f"a step (advance, {LOOP_STEPS} steps)"
    print(f"{label:<44} {1e6 * step_total / n_reach:18.3f} "
          f"{1e6 * step_total / max(contacts, 1):12.3f}")

    # 2. one contact's work on data in cache: the pair with the most nodes in the band
    best_pair, best_m = -1, -1
    for r in range(len(reach)):
        sub = reach[r:r + 1]
        _, m, c, _ = rk.narrow_stage(3, sub, pairs, x, q, bound, radius, tmpl, shapes, e_star, cache_nodes,
                                     cache_count, work)
        if c == 0 and m > best_m and m < 40:
            one = rk.narrow_stage(5, sub, pairs, x, q, bound, radius, tmpl, shapes, e_star, cache_nodes,
                                  cache_count, work)
            if one[2] > 0:
                best_pair, best_m = r, m
    sub = reach[best_pair:best_pair + 1]
    rk.narrow_stage(3, sub, pairs, x, q, bound, radius, tmpl, shapes, e_star, cache_nodes, cache_count, work)
    m = best_m
    depth, gradient, point = (np.array(work.hit_depth[:m]), np.array(work.hit_gradient[:m]),
                              np.array(work.hit_point[:m]))
    i, j = pairs[reach[best_pair]]
    n, g = (i, j) if bound[i] <= bound[j] else (j, i)
    rg = _matrix(q[g])
    body_points = (point - x[g]) @ rg  # world -> the grid holder's frame
    tg = tmpl[g]
    reps = 20000
    values = shapes.grid_values
    sample = best_time(lambda: rk.sample_in_cache(reps, body_points, values, shapes.grid_offset[tg],
                                                  *shapes.grid_dims[tg], shapes.grid_origin[tg],
                                                  shapes.grid_spacing[tg]), 5) / reps
    r_star = radius[n] * radius[g] / (radius[n] + radius[g])
    from lsdem.kernels import narrowphase

    band = narrowphase.pair_band(shapes.link[tmpl[n]], r_star, False, shapes.grid_spacing[tg])
    fit = best_time(lambda: rk.fit_in_cache(reps, m, shapes.link[tmpl[n]], x[n], e_star, r_star, band, depth,
                                            gradient, point, work), 5) / reps
    a = np.random.default_rng(0).random(64)
    flops_reps = 200000
    mac = best_time(lambda: rk.flops_floor(flops_reps, a), 5) / (flops_reps * 256)
    print(f"\none contact on data in cache ({m} nodes in the band):")
    print(f"  tricubic phi + gradient: {1e9 * sample / m:.1f} ns a node, {1e6 * sample:.3f} us the contact; "
          f"arithmetic floor {1e9 * mac * 256:.1f} ns a node (256 multiply-adds at {1e9 * mac:.3f} ns)")
    print(f"  patches + fit: {1e6 * fit:.3f} us")
    achieved = (timings[2][1] - timings[1][1]) / max(in_band, 1)
    print(f"  real kernel's tricubic stage: {1e9 * achieved:.1f} ns a node in the band "
          f"({achieved / (sample / m):.2f}x the in-cache cost)")
    fit_real = (timings[5][1] - timings[3][1]) / max(contacts, 1)
    print(f"  real kernel's patches + fit: {1e6 * fit_real:.3f} us a contact")


def _matrix(quat):
    from lsdem.state import rotation_matrices

    return rotation_matrices(np.asarray(quat)[None])[0]


if __name__ == "__main__":
    main()
