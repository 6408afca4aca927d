"""The ``lsdem`` command: run a case, resume a run, describe a run folder.

    lsdem run CASE --out DIR [--set section.key=value ...] [--threads N] [--dry-run]
    lsdem run --resume DIR [--threads N]
    lsdem info DIR

Errors exit with status 2 and one line; Ctrl-C (or SIGTERM) writes a
checkpoint and exits with status 130, saying how to resume.
"""

import argparse
import json
import sys
from pathlib import Path

from shtools.cli import OneLineParser

from . import __version__


def _threads(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0 (0 = all cores), got {text!r}")
    return value


def cmd_run(args):
    from .case import load_case
    from .run import Run, RunError

    if args.resume:
        if args.case or args.out or args.set:
            raise RunError("--resume takes only the run folder (and --threads)")
        run = Run.resume(args.resume, threads=args.threads)
    else:
        if not args.case or not args.out:
            raise RunError("give a case file and --out DIR, or --resume DIR")
        case = load_case(args.case, overrides=args.set)
        threads = args.threads if args.threads is not None else case.run.threads
        if args.dry_run:
            return dry_run(case, threads)
        run = Run.start(case, args.out, threads=threads)
    status = run.execute()
    return 130 if status == "interrupted" else 0


def dry_run(case, threads):
    """Print what the run would do: sizes, time step, step counts."""
    from .run import Schedule, build_templates, time_step

    templates, _ = build_templates(case)
    dt, t_r, t_c, speed = time_step(case, templates)
    schedule = Schedule(case, dt)
    steps = schedule.settle_steps + schedule.rotation_steps
    nodes = [len(t.nodes) for t in templates]
    print(json.dumps({
        "particles": case.n_particles, "templates": len(templates), "nodes": nodes,
        "grids": [list(t.grid.shape) for t in templates], "dt": dt, "rayleigh_time": t_r, "hertz_time": t_c,
        "settle_steps": schedule.settle_steps, "rotation_steps": schedule.rotation_steps, "total_steps": steps,
        "particle_steps": steps * case.n_particles, "frames": steps // schedule.frame_every + 1,
    }, indent=2))
    return 0


def cmd_info(args):
    from .run import RunError
    from .write.trajectory import read_trajectory

    run = Path(args.dir)
    if not (run / "case.toml").exists():
        raise RunError(f"{run} is not a run folder (no case.toml)")
    record = {"run": str(run)}
    path = run / "trajectory.h5"
    if path.exists():
        data = read_trajectory(path, contacts=False)
        times = data["frames/time"]
        record.update(frames=int(data["frames_complete"]), particles=int(len(data["particles/mass"])),
                      time_first=float(times[0]) if len(times) else None,
                      time_last=float(times[-1]) if len(times) else None,
                      rotation_start_time=data["attrs"].get("rotation_start_time"))
    from .write.checkpoint import list_checkpoints

    record["checkpoints"] = [path.name for _, path in list_checkpoints(run)]
    provenance = run / "provenance.json"
    if provenance.exists():
        meta = json.loads(provenance.read_text())
        record["status"] = meta.get("status")
        record["wall_seconds"] = meta.get("wall_seconds")
    print(json.dumps(record, indent=2, default=str))
    return 0


def build_parser():
    parser = OneLineParser(prog="lsdem", description="level-set DEM for rotating drums")
    parser.add_argument("--version", action="version", version=f"lsdem {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    run = sub.add_parser("run", help="run a case (or resume a run)")
    run.add_argument("case", nargs="?", help="case file (TOML)")
    run.add_argument("--out", help="run folder to create")
    run.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                     help="override a case value (repeatable), e.g. --set drum.rpm=40")
    run.add_argument("--threads", type=_threads, default=None, help="numba threads (0 = all cores)")
    run.add_argument("--dry-run", action="store_true", help="print sizes and step counts, run nothing")
    run.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint")
    run.set_defaults(handler=cmd_run)
    info = sub.add_parser("info", help="describe a run folder")
    info.add_argument("dir")
    info.set_defaults(handler=cmd_info)
    return parser


def main(argv=None):
    from .case import CaseError
    from .run import RunError

    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except (CaseError, RunError) as error:
        print(f"lsdem {args.command}: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        where = f"{error.filename}: " if error.filename else ""
        print(f"lsdem {args.command}: error: {where}{error.strerror or error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
