"""Step counts and a wall-time estimate of a case, from the recorded benchmark figures.

``lsdem/throughput.json`` holds seconds per particle-step measured by
``bench/solver.py --record`` (spheres on the fast path; level-set bodies by
node count; by thread count). A case's cost is the sum over its particles
of the per-particle-step cost (linear interpolation in the node count,
linear extrapolation outside the measured counts), times its steps. Thread
counts that were not measured are extrapolated with Amdahl's law fitted to
the two smallest measured counts. The estimate is as good as the benchmark
machine is like yours: the figures say where they come from.
"""

import json
from pathlib import Path

import numpy as np

THROUGHPUT_FILE = Path(__file__).with_name("throughput.json")


def load_throughput(path=THROUGHPUT_FILE):
    return json.loads(Path(path).read_text())


def _at_threads(table, threads):
    measured = sorted((int(k), float(v)) for k, v in table.items())
    for count, seconds in measured:
        if count == threads:
            return seconds
    if len(measured) == 1:
        return measured[0][1]
    (t1, s1), (t2, s2) = measured[:2]
    speedup = s1 / s2
    # Amdahl: s(t) = s1 * (f + (1 - f) * t1 / t) fitted to the two points
    serial = (1.0 / speedup - t1 / t2) / (1.0 - t1 / t2)
    serial = min(max(serial, 0.0), 1.0)
    return s1 * (serial + (1.0 - serial) * t1 / max(threads, 1))


def seconds_per_particle_step(is_sphere, nodes, threads, figures=None):
    """Benchmark cost of one particle-step (s) for a sphere or a level-set body of `nodes` nodes."""
    figures = figures or load_throughput()
    if is_sphere:
        return _at_threads(figures["sphere"], threads)
    counts = sorted(int(k) for k in figures["levelset"])
    costs = [_at_threads(figures["levelset"][str(k)], threads) for k in counts]
    if len(counts) == 1:
        return costs[0] * nodes / counts[0]
    if nodes <= counts[0]:
        k = 0
    elif nodes >= counts[-1]:
        k = len(counts) - 2
    else:
        k = int(np.searchsorted(counts, nodes)) - 1
    slope = (costs[k + 1] - costs[k]) / (counts[k + 1] - counts[k])
    return max(costs[k] + slope * (nodes - counts[k]), 0.1 * costs[0])


def estimate_loaded_case(case, threads, templates=None):
    """A dict: particles, nodes, dt, step counts, particle-steps and the estimated wall time (s, h)."""
    from .setup import build_templates, time_step
    from .triggers import Schedule

    if templates is None:
        templates, group_template = build_templates(case)
    else:
        templates, group_template = templates
    dt, t_r, t_c, _ = time_step(case, templates)
    schedule = Schedule(case, dt)
    steps = schedule.settle_steps + schedule.rotation_steps
    figures = load_throughput()
    per_step = 0.0
    for group, t in zip(case.particles, group_template):
        template = templates[t]
        per_step += group.count * seconds_per_particle_step(template.is_sphere, len(template.nodes), threads, figures)
    seconds = per_step * steps
    return {"particles": case.n_particles, "nodes": [len(t.nodes) for t in templates],
            "grids": [list(t.grid.shape) for t in templates], "dt": dt, "rayleigh_time": t_r, "hertz_time": t_c,
            "settle_steps": schedule.settle_steps, "rotation_steps": schedule.rotation_steps, "total_steps": steps,
            "particle_steps": steps * case.n_particles, "frames": steps // schedule.frame_every + 1,
            "threads": threads, "estimated_seconds": seconds, "estimated_hours": seconds / 3600.0,
            "estimate_from": f"{figures['source']}, {figures['machine']}, {figures['date']}"}
