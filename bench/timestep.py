"""A time-step study (issue 21, goal 5): the largest dt, as a fraction f of the Rayleigh time t_R,
at which lsdem still gives (1) the head-on restitution of the Table 1 ODE within 1 % and (2) a drum
case's repose angle, coordination number and Lacey curve within the scatter of twin runs at
today's dt = 0.1 t_R (lsdem.drum.RAYLEIGH_FRACTION).

Usage: python bench/timestep.py [--fractions 0.025,0.05,0.1,0.15,0.2,0.25,0.3,0.4] [--speeds 0.5,1.5]
                                [--poses 6] [--phases 8] [--nodes 1000] [--skip-impacts]
                                [--drum-fractions 0.15,0.2,0.3] [--twins 0.099,0.101]
                                [--duration 1.5] [--count 160] [--drum-nodes 500] [--jobs 2]
                                [--work /tmp/dt] [--record bench/timestep] [--skip-drum]

Impacts. Level-set spheres (shtools Ellipsoid(R, R, R), R = 2 mm, --nodes nodes, 30 cells per
diameter; Table 1 material: rho = 2500, E = 1e7, nu = 0.3, C_n = 0.3, no friction, no gravity) as in
tests/lsdem/test_impact.py: a pair head-on along x (relative speed v) and a sphere on the plane
y = 0 (speed v), in the test's six poses (aligned and five random turns) and at --phases phases of
the first touch within a step (the initial gap lengthened by k / phases of one step's approach:
an impact's error in e depends on where in a step it starts), at dt = f t_R for each
f of --fractions and at dt = 1e-6 s (the test's step: the level set's own error), against
reference.mapping.impact_ode (pair: R* = R/2, m* = m/2; wall: R* = R, m* = m). The restitution is
the ratio of the normal velocities after and before; the contact duration is taken from the
steps that hold a contact, each end moved by the reported overlap over the normal speed at that
end (the contact starts and ends between steps: whole steps alone are off by up to one dt, 6 % of
t_c at f = 0.1), and, as the test counts it, in whole steps.

Drum. cases/demo/drum.toml with the S_r = 0.80, N = 10 shape (cases/shapes/sphericity/
S0.80_N10.anm), --count bodies at --drum-nodes nodes, --duration s of rotation after the energy
settle, run by ``lsdem run --threads 1`` (--jobs at once) at dt = 0.1 t_R (the baseline), at the
twins' fractions (0.099 t_R: a step 1 % shorter; their spread from the baseline is the bed's
chaotic scatter, reference/compare.py --twin) and at --drum-fractions, then ``lsdem analyze``
(default window: the second half of the rotation). Each run is compared with the baseline by
reference.compare.compare_metrics: the repose angle (deg), the coordination number (relative, window
mean), the Lacey curve (RMS over the common times). A larger dt is within the scatter where its
difference from the baseline is no larger than the largest twin's (and, as a second view, where
reference.compare.systematic_difference of its difference against the twins' is within the
compare tolerances). The dt of ``dt = "auto"`` (Rayleigh and Hertz 1/20 bounds) is printed for
this case and for cases/paper/drum.toml with the S0.80 shape (``lsdem run --dry-run``).

Run folders go under --work (not the repository); the tables go to --record as impacts.csv,
drum.csv and timestep.json (no trajectories).
"""

import argparse
import csv
import itertools
import json
import os
import platform
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lsdem.physics import effective_modulus  # noqa: E402  (after the path)

DEMO = ROOT / "cases" / "demo" / "drum.toml"
PAPER = ROOT / "cases" / "paper" / "drum.toml"
SHAPE = ROOT / "cases" / "shapes" / "sphericity" / "S0.80_N10.anm"

R = 2e-3
RHO = 2500.0
E = 1e7
NU = 0.3
C_N = 0.3
E_STAR = effective_modulus(E, NU)
FINE_DT = 1e-6
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
SEEDS = (101, 202, 303, 404, 505)  # test_impact.py's turned poses


def rayleigh_time():
    from lsdem.physics import rayleigh_time as t_r

    return float(t_r(R, RHO, E, NU))


def poses(count):
    from scipy.spatial.transform import Rotation

    out = {"aligned": np.tile(IDENTITY, (2, 1))}
    for c, seed in zip("abcde", SEEDS):
        out[f"turned-{c}"] = Rotation.random(2, random_state=seed).as_quat(scalar_first=True)
    return dict(list(out.items())[:count])


def _particles(template, n):
    from lsdem.state import Particles

    return Particles(template=np.zeros(n, np.int64), species=np.arange(n) % 2,
                     mass=np.full(n, RHO * template.volume),
                     inertia=np.tile(RHO * template.principal_moments, (n, 1)),
                     radius=np.full(n, template.equivalent_radius),
                     bounding_radius=np.full(n, template.bounding_radius))


def _watch(sim, normal_speed, limit=200000):
    """Step until the contact that starts has ended. Returns (duration from the overlaps at the
    ends, duration in whole steps). ``normal_speed()``: the approach (> 0) or separation (< 0)
    speed along the line of impact now."""
    first = last = None
    before = normal_speed()
    start_overlap = end_overlap = 0.0
    for k in range(1, limit):
        sim.advance(1)
        c = sim.contacts()
        if len(c["i"]):
            if first is None:
                first, start_overlap = k, float(c["overlap"].max())
            last, end_overlap = k, float(c["overlap"].max())
        elif first is not None:
            after = -normal_speed()
            dt = sim.dt
            interpolated = (last - first) * dt + start_overlap / before + end_overlap / after
            return interpolated, (last - first + 1) * dt
    raise RuntimeError("the collision did not end")


def collide(template, kind, speed, quaternions, dt, phase=0.0):
    """One impact; ``phase`` in [0, 1): the initial gap grows by that share of one step's approach,
    which moves the first touch within a step. Returns (e, duration, duration in whole steps)."""
    from lsdem.simulation import MaterialLaw, Simulation, Walls
    from lsdem.state import State

    gap = 1e-5 + phase * speed * dt * (0.5 if kind == "pair" else 1.0)
    law = MaterialLaw(E, NU, 0.0, 0.0, C_N, 0.0)
    if kind == "pair":
        x = np.array([[-R - gap, 0, 0], [R + gap, 0, 0]])
        v = np.array([[0.5 * speed, 0, 0], [-0.5 * speed, 0, 0]])
        state = State(x, v, quaternions.copy(), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
        sim = Simulation([template], _particles(template, 2), state, law, gravity=(0, 0, 0), dt=dt)
        normal = lambda: state.velocity[0, 0] - state.velocity[1, 0]  # noqa: E731
    else:
        state = State(np.array([[0.0, R + gap, 0.0]]), np.array([[0.0, -speed, 0.0]]), quaternions[:1].copy(),
                      np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)))
        sim = Simulation([template], _particles(template, 1), state, law,
                         walls=Walls().with_plane((0, 0, 0), (0, 1, 0), -10), gravity=(0, 0, 0), dt=dt)
        normal = lambda: -state.velocity[0, 1]  # noqa: E731
    duration, stepped = _watch(sim, normal)
    return -normal() / speed, duration, stepped


def impact_study(fractions, speeds, pose_count, nodes, phases):
    """Rows {kind, speed, fraction, dt, pose, phase, e, e_ode, e_error, t_c, t_c_ode, t_c_error,
    t_c_steps_error, steps_per_contact}: every pose at every phase k / phases of the first touch
    within a step (one phase at the fine dt)."""
    import numba

    from reference.mapping import impact_ode
    from shtools import shape as S
    from shtools import template as T

    numba.set_num_threads(1)
    t_r = rayleigh_time()
    template = T.build_template(S.Ellipsoid(R, R, R), node_count=nodes)
    m = RHO * 4.0 / 3.0 * np.pi * R ** 3
    rows = []
    steps = [(None, FINE_DT)] + [(f, f * t_r) for f in fractions]
    for kind in ("pair", "wall"):
        for speed in speeds:
            e_ode, t_ode, _ = (impact_ode(E_STAR, R / 2, m / 2, C_N, speed) if kind == "pair" else
                               impact_ode(E_STAR, R, m, C_N, speed))
            for fraction, dt in steps:
                shifts = np.arange(phases) / phases if fraction else [0.0]
                for (pose, q), phase in itertools.product(poses(pose_count).items(), shifts):
                    e, t_c, stepped = collide(template, kind, speed, q, dt, phase)
                    rows.append(dict(kind=kind, speed=speed, fraction=fraction if fraction else dt / t_r, dt=dt,
                                     pose=pose, phase=float(phase), e=e, e_ode=e_ode, e_error=e / e_ode - 1,
                                     t_c=t_c, t_c_ode=t_ode, t_c_error=t_c / t_ode - 1,
                                     t_c_steps_error=stepped / t_ode - 1, steps_per_contact=t_ode / dt))
    return rows


def impact_summary(rows):
    """One row per (kind, speed, dt): the worst pose's errors and the mean."""
    out = []
    keys = sorted({(r["kind"], r["speed"], r["dt"]) for r in rows}, key=lambda k: (k[0] != "pair", k[1], k[2]))
    for kind, speed, dt in keys:
        group = [r for r in rows if (r["kind"], r["speed"], r["dt"]) == (kind, speed, dt)]

        def worst(key):
            values = np.array([r[key] for r in group])
            return float(values[np.argmax(np.abs(values))])

        out.append(dict(kind=kind, speed=speed, fraction=group[0]["fraction"], dt=dt, impacts=len(group),
                        steps_per_contact=group[0]["steps_per_contact"],
                        e_ode=group[0]["e_ode"], e_mean=float(np.mean([r["e"] for r in group])),
                        e_error_mean=float(np.mean([r["e_error"] for r in group])), e_error_worst=worst("e_error"),
                        e_error_min=float(min(r["e_error"] for r in group)),
                        e_error_max=float(max(r["e_error"] for r in group)),
                        t_c_error_mean=float(np.mean([r["t_c_error"] for r in group])),
                        t_c_error_worst=worst("t_c_error"), t_c_steps_error_worst=worst("t_c_steps_error")))
    return out


def print_impacts(summary):
    print("\nHead-on impacts, level-set spheres vs the Table 1 ODE (worst and mean over poses x phases):")
    print(f"{'kind':5s} {'v m/s':>5s} {'f=dt/t_R':>9s} {'dt s':>9s} {'t_c/dt':>7s} {'e_ODE':>7s} "
          f"{'e err range':>16s} {'e err mean':>10s} {'t_c err worst':>13s} {'t_c err mean':>12s} "
          f"{'t_c(steps) worst':>16s}")
    for s in summary:
        span = f"{s['e_error_min']:+.2%}..{s['e_error_max']:+.2%}"
        print(f"{s['kind']:5s} {s['speed']:5.2f} {s['fraction']:9.4f} {s['dt']:9.3e} {s['steps_per_contact']:7.1f} "
              f"{s['e_ode']:7.4f} {span:>16s} {s['e_error_mean']:+10.2%} "
              f"{s['t_c_error_worst']:+13.2%} {s['t_c_error_mean']:+12.2%} {s['t_c_steps_error_worst']:+16.2%}")


def largest_passing(summary, fractions, key="e_error_worst", bound=0.01):
    """The largest f such that every f' <= f passes |key| <= bound in every (kind, speed)."""
    best = None
    for f in sorted(fractions):
        group = [s for s in summary if s["dt"] != FINE_DT and abs(s["fraction"] - f) < 1e-12]
        if group and all(abs(s[key]) <= bound for s in group):
            best = f
        else:
            break
    return best


# ---------------------------------------------------------------------------------------------
# the drum
# ---------------------------------------------------------------------------------------------

def drum_case(work, count, nodes):
    """The demo drum with the S0.80 shape (absolute path), written into ``work``."""
    text = DEMO.read_text()
    text = text.replace('shape = "sphere"', f'shape = "{SHAPE}"')
    text = re.sub(r"(?m)^count = \d+", f"count = {count}", text)
    text = re.sub(r"(?m)^nodes = \d+", f"nodes = {nodes}", text)
    path = Path(work) / "drum_S0.80.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def paper_case(work):
    text = PAPER.read_text().replace('shape = "../shapes/sphericity/S1.00_N10.anm"', f'shape = "{SHAPE}"')
    path = Path(work) / "paper_S0.80.toml"
    path.write_text(text)
    return path


def dry_run(case, work, name, extra=()):
    out = Path(work) / f"dry_{name}"
    cmd = [sys.executable, "-m", "lsdem.cli", "run", str(case), "--out", str(out), "--dry-run", "--threads", "1",
           *extra]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if done.returncode:
        raise RuntimeError(f"{' '.join(cmd)}: {done.stderr}")
    text = done.stdout
    return json.loads(text[text.index("{"):])


def auto_dt(case, work, name):
    from lsdem import drum as drums

    info = dry_run(case, work, name, ["--set", "time.dt=auto"])
    t_r, t_c, dt = info["rayleigh_time"], info["hertz_time"], info["dt"]
    rayleigh, hertz = drums.RAYLEIGH_FRACTION * t_r, drums.HERTZ_FRACTION * t_c
    return dict(case=name, dt=dt, rayleigh_time=t_r, hertz_time=t_c, rayleigh_bound=rayleigh, hertz_bound=hertz,
                binding="hertz" if hertz < rayleigh else "rayleigh", dt_over_t_r=dt / t_r,
                hertz_bound_over_t_r=hertz / t_r, estimated_seconds=info.get("estimated_seconds"))


def run_drum(case, work, label, dt, duration):
    out = Path(work) / f"run_{label}"
    log = Path(work) / f"run_{label}.log"
    if (out / "analysis" / "metrics.json").exists():
        return out, None
    if out.exists():
        subprocess.run(["rm", "-rf", str(out)], check=True)
    start = time.perf_counter()
    cmd = [sys.executable, "-m", "lsdem.cli", "run", str(case), "--out", str(out), "--threads", "1",
           "--set", f"time.dt={dt!r}", "--set", f"time.duration={duration!r}"]
    with open(log, "w") as handle:
        done = subprocess.run(cmd, stdout=handle, stderr=subprocess.STDOUT, cwd=ROOT)
    seconds = time.perf_counter() - start
    if done.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed (rc {done.returncode}); see {log}")
    with open(log, "a") as handle:
        subprocess.run([sys.executable, "-m", "lsdem.cli", "analyze", str(out)], stdout=handle,
                       stderr=subprocess.STDOUT, cwd=ROOT, check=True)
    (out / "bench_wall_seconds.txt").write_text(f"{seconds:.1f}\n")
    return out, seconds


def _num(value):
    return float("nan") if value is None else float(value)


def drum_study(work, fractions, twins, duration, count, nodes, jobs):
    from reference.compare import compare_metrics, load_metrics, systematic_difference

    t_r = None
    case = drum_case(work, count, nodes)
    info = dry_run(case, work, "drum", ["--set", "time.dt=auto"])
    t_r = info["rayleigh_time"]
    labels = {"base": 0.1, **{f"twin{f:g}": f for f in twins}, **{f"f{f:g}": f for f in fractions}}
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {label: pool.submit(run_drum, case, work, label, f * t_r, duration) for label, f in labels.items()}
        results = {label: fut.result() for label, fut in futures.items()}
    metrics = {label: load_metrics(out) for label, (out, _) in results.items()}
    walls = {}
    for label, (out, seconds) in results.items():
        stored = out / "bench_wall_seconds.txt"
        walls[label] = seconds if seconds is not None else (float(stored.read_text()) if stored.exists() else None)

    def measures(label):
        rows = {r["measure"]: r for r in compare_metrics(metrics["base"], metrics[label])}
        return dict(repose=_num(rows["angle of repose"]["difference"]),
                    coordination=_num(rows["coordination number"]["relative"]),
                    lacey=_num(rows["Lacey curve (RMS)"]["difference"]))

    def own(label):
        m = metrics[label]
        t, v = np.asarray(m["coordination_number"]["time"]), np.asarray(m["coordination_number"]["value"])
        coord = m.get("mean_coordination_number")
        if coord is None:
            coord = float(np.mean(v[t >= 0.5 * t[-1]]))
        lacey = m.get("lacey") or {}
        return dict(repose_deg=_num(m.get("repose_angle_deg")), coordination=_num(coord),
                    lacey_final=_num((lacey.get("M") or [None])[-1]), mixing_rate=_num(m.get("mixing_rate")))

    twin_labels = [lab for lab in labels if lab.startswith("twin")]
    scatter = {k: max(abs(measures(lab)[k]) for lab in twin_labels) for k in ("repose", "coordination", "lacey")}
    tolerance = {"repose": 2.0, "coordination": 0.10, "lacey": 0.05}
    rows = []
    for label, f in labels.items():
        d = measures(label) if label != "base" else dict(repose=0.0, coordination=0.0, lacey=0.0)
        row = dict(label=label, fraction=f, dt=f * t_r, wall_seconds=walls[label], **own(label),
                   repose_diff_deg=d["repose"], coordination_rel_diff=d["coordination"], lacey_rms=d["lacey"])
        if label.startswith("f"):
            within = {k: abs(d[k]) <= scatter[k] for k in scatter}
            systematic = {k: systematic_difference([d[k]], [measures(t)[k] for t in twin_labels]) for k in scatter}
            row.update({f"{k}_within_scatter": within[k] for k in scatter})
            row.update({f"{k}_systematic": systematic[k] for k in scatter})
            row["within_scatter"] = all(within.values())
            row["systematic_within_tolerance"] = all(systematic[k] <= tolerance[k] for k in scatter)
        rows.append(row)
    return dict(case=str(case), t_r=t_r, duration=duration, count=count, nodes=nodes, rows=rows,
                twin_scatter=scatter, tolerance=tolerance)


def print_drum(drum):
    print(f"\nDrum: {drum['count']} S0.80 N10 bodies, {drum['nodes']} nodes, {drum['duration']} s of rotation "
          f"(t_R = {drum['t_R'] if 't_R' in drum else drum['t_r']:.4g} s); differences from the baseline 0.1 t_R")
    print(f"{'run':9s} {'f':>6s} {'dt s':>9s} {'wall s':>7s} {'repose':>7s} {'dRepose':>8s} {'CN':>6s} "
          f"{'dCN rel':>8s} {'M final':>7s} {'Lacey RMS':>9s} {'M_r 1/s':>8s} within")
    for r in drum["rows"]:
        wall = f"{r['wall_seconds']:7.0f}" if r["wall_seconds"] is not None else f"{'-':>7s}"
        within = "" if "within_scatter" not in r else (
            "yes" if r["within_scatter"] else "no (" + ", ".join(k for k in ("repose", "coordination", "lacey")
                                                          if not r[f"{k}_within_scatter"]) + ")")
        print(f"{r['label']:9s} {r['fraction']:6.3f} {r['dt']:9.3e} {wall} {r['repose_deg']:7.2f} "
              f"{r['repose_diff_deg']:+8.2f} {r['coordination']:6.3f} {r['coordination_rel_diff']:+8.2%} "
              f"{r['lacey_final']:7.3f} {r['lacey_rms']:9.4f} {r['mixing_rate']:8.3f} {within}")
    s = drum["twin_scatter"]
    print(f"twin scatter (largest |twin - baseline|): repose {s['repose']:.2f} deg, coordination {s['coordination']:.2%},"
          f" Lacey RMS {s['lacey']:.4f}")


def write_csv(path, rows):
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    floats = lambda text: [float(x) for x in text.split(",") if x]  # noqa: E731
    parser.add_argument("--fractions", type=floats, default=[0.025, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4],
                        help="impacts: dt / t_R")
    parser.add_argument("--speeds", type=floats, default=[0.5, 1.5], help="impacts: speeds (m/s)")
    parser.add_argument("--poses", type=int, default=6, help="impacts: poses of test_impact.py (1-6)")
    parser.add_argument("--phases", type=int, default=8, help="impacts: first-touch phases within a step")
    parser.add_argument("--nodes", type=int, default=1000, help="impacts: nodes of the level-set sphere")
    parser.add_argument("--drum-fractions", type=floats, default=[0.15, 0.2, 0.3], help="drum: dt / t_R beyond 0.1")
    parser.add_argument("--twins", type=floats, default=[0.099], help="drum: the twins' dt / t_R")
    parser.add_argument("--duration", type=float, default=1.5, help="drum: s of rotation")
    parser.add_argument("--count", type=int, default=160, help="drum: bodies")
    parser.add_argument("--drum-nodes", type=int, default=500, help="drum: nodes per body")
    parser.add_argument("--jobs", type=int, default=2, help="drum runs at once (each on one thread)")
    parser.add_argument("--work", default="/tmp/dt", help="run folders (kept: a second call reuses analysed runs)")
    parser.add_argument("--record", default=str(ROOT / "bench" / "timestep"), help="folder of the CSV/JSON ('' none)")
    parser.add_argument("--skip-impacts", action="store_true")
    parser.add_argument("--skip-drum", action="store_true")
    args = parser.parse_args()

    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    record = {"machine": f"{platform.machine()} {os.cpu_count()} cores", "date": time.strftime("%Y-%m-%d"),
              "rayleigh_time": rayleigh_time(), "args": {k: v for k, v in vars(args).items()}}
    start = time.perf_counter()
    if not args.skip_impacts:
        t0 = time.perf_counter()
        rows = impact_study(args.fractions, args.speeds, args.poses, args.nodes, args.phases)
        summary = impact_summary(rows)
        print_impacts(summary)
        best = largest_passing(summary, args.fractions)
        best_mean = largest_passing(summary, args.fractions, "e_error_mean")
        print(f"largest f (of every smaller f too) with every impact's restitution within 1 % of the ODE: {best}; "
              f"with the mean over poses and phases within 1 %: {best_mean}")
        record["impacts"] = dict(seconds=time.perf_counter() - t0, summary=summary, largest_fraction_e_1pc_worst=best,
                                 largest_fraction_e_1pc_mean=best_mean)
    auto = [auto_dt(drum_case(work, args.count, args.drum_nodes), work, "demo_S0.80"),
            auto_dt(paper_case(work), work, "paper_S0.80")]
    print('\ndt = "auto":')
    for a in auto:
        print(f"  {a['case']:12s} dt = {a['dt']:.4g} s = {a['dt_over_t_r']:.3f} t_R (t_R = {a['rayleigh_time']:.4g} s, "
              f"Hertz t_c = {a['hertz_time']:.4g} s at the expected impact speed; 1/20 t_c = "
              f"{a['hertz_bound_over_t_r']:.3f} t_R): the {a['binding']} bound binds")
    record["auto"] = auto
    if not args.skip_drum:
        t0 = time.perf_counter()
        drum = drum_study(work, args.drum_fractions, args.twins, args.duration, args.count, args.drum_nodes, args.jobs)
        drum["seconds"] = time.perf_counter() - t0
        print_drum(drum)
        record["drum"] = drum
    record["seconds"] = time.perf_counter() - start
    print(f"\nwall time {record['seconds']:.0f} s")
    if args.record:
        out = Path(args.record)
        out.mkdir(parents=True, exist_ok=True)
        if "impacts" in record:
            write_csv(out / "impacts.csv", record["impacts"]["summary"])
        if "drum" in record:
            write_csv(out / "drum.csv", record["drum"]["rows"])
        (out / "timestep.json").write_text(json.dumps(record, indent=1, default=float) + "\n")
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
