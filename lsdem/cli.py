"""The ``lsdem`` command: run a case, resume a run, describe a run folder.

    lsdem run CASE --out DIR [--set section.key=value ...] [--threads N] [--dry-run]
    lsdem run --resume DIR [--threads N]
    lsdem info DIR
    lsdem analyze RUN [--window T0 T1] [--plots] [--fit-m0]
    lsdem study STUDY.toml [--out DIR] [--workers N | --scheduler ADDRESS] [--dry-run]
    lsdem reference deck|run|parse|compare ...   (LIGGGHTS/YADE cross-checks: reference/cli.py)

Other packages add commands through the entry-point group ``lsdem.commands``
(pyproject.toml, ``[project.entry-points."lsdem.commands"]``): ``lsdem NAME ARGS...``
hands ARGS to the entry point NAME, a callable ``command(argv, prog)`` that
parses them and returns the exit status; its ``help`` attribute is its line in
``lsdem --help``. So lsdem imports none of those packages: ``reference``
registers ``reference`` (reference.cli.lsdem_command), and has its own
script, ``lsdem-reference``, too.

Errors exit with status 2 and one line; Ctrl-C (or SIGTERM) writes a
checkpoint and exits with status 130, saying how to resume.
"""

import argparse
import json
import sys
from pathlib import Path

from shtools.cli import OneLineParser

from . import __version__

COMMAND_GROUP = "lsdem.commands"
"""The entry-point group of the commands other packages add to ``lsdem``."""


def integer_at_least(lowest, note=""):
    """An argparse type: an integer >= ``lowest``; ``note`` follows the bound in its error message."""

    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < lowest:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lowest}{note}, got {text!r}")
        return value

    return parse


_threads = integer_at_least(0, " (0 = all cores)")


def cmd_run(args):
    from .case import load_case
    from .run import Run
    from .setup import RunError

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
    """Print what the run would do: sizes, time step, step counts and a time estimate from the benchmark."""
    import os

    from .estimate import estimate_loaded_case

    print(json.dumps(estimate_loaded_case(case, threads or os.cpu_count() or 1), indent=2))
    return 0


def cmd_analyze(args):
    from .analysis.analyze import analyze_run

    metrics = analyze_run(args.run, window=args.window, plots=args.plots, by=args.by,
                          cube_factor=args.cube_factor, fit_m0=args.fit_m0, quiet=False)
    summary = {
        "run": str(args.run), "engine": metrics["engine"], "frames": metrics["frames"], "window": metrics["window"],
        "mixing_rate": metrics["mixing_rate"], "mixing_rate_stderr": metrics["mixing_rate_stderr"],
        "mixing_rate_residual": metrics["mixing_rate_residual"], "mixing_model": metrics["mixing_model"],
        "mixing_m0": metrics["mixing_m0"], "final_lacey": metrics["lacey"]["M"][-1],
        "repose_angle_deg": metrics["repose_angle_deg"], "coordination_number": metrics["mean_coordination_number"],
        "mean_kinetic_energy": metrics["mean_kinetic_energy"],
        "written": str(Path(args.run) / "analysis" / "metrics.json"),
    }
    print(json.dumps(summary, indent=2))
    return 0


def cmd_study(args):
    from .study import StudyError, run_study

    if args.workers is not None and args.scheduler:
        raise StudyError("give --workers N (a local process pool) or --scheduler ADDRESS (Dask), not both")
    rows, failed = run_study(args.study, out=args.out, workers=args.workers, scheduler=args.scheduler,
                             dry_run=args.dry_run)
    if args.dry_run:
        total = sum(r["estimated_seconds"] for r in rows)
        print(json.dumps({"cases": rows, "estimated_seconds_total": total,
                          "estimated_hours_total": total / 3600.0}, indent=2))
        return 0
    if failed:
        print(f"lsdem study: {len(failed)} case(s) failed: " + "; ".join(f"{r['case']}: {r.get('error', '')}"
                                                                      for r in failed), file=sys.stderr)
        return 1
    return 0


def cmd_info(args):
    from .setup import RunError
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


def added_commands():
    """{name: entry point} of the commands other packages add to lsdem (group COMMAND_GROUP)."""
    from importlib.metadata import entry_points

    return {point.name: point for point in entry_points(group=COMMAND_GROUP)}


def build_parser(added=None):
    """lsdem's parser; ``added`` (default: added_commands()) are listed as commands of their own."""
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
    analyze = sub.add_parser("analyze", help="compute the paper's measures of a run folder")
    analyze.add_argument("run", help="run folder (lsdem's, or parsed from LIGGGHTS/YADE)")
    analyze.add_argument("--window", nargs=2, type=float, metavar=("T0", "T1"),
                         help="rotation-time window (s) of the steady-flow averages (default: second half)")
    analyze.add_argument("--plots", action="store_true", help="also write the PNG figures")
    analyze.add_argument("--by", choices=("volume", "number"), default="volume",
                         help="Lacey species share by volume (the paper) or by number")
    analyze.add_argument("--cube-factor", type=float, default=3.0,
                         help="Lacey cube side in equivalent diameters (the paper: 3)")
    analyze.add_argument("--fit-m0", action="store_true",
                         help="fit M = M0 + (1 - M0) erf(M_r t) with M0 the first frame's Lacey index "
                              "(default: Eq. 15 with M0 = 0, the paper's)")
    analyze.set_defaults(handler=cmd_analyze)
    study = sub.add_parser("study", help="run a parameter study (a sweep of cases) and its figures")
    study.add_argument("study", help="study file (TOML)")
    study.add_argument("--out", help="study folder (default: out/<name> beside the study file)")
    study.add_argument("--workers", type=_threads, default=None, help="local worker processes")
    study.add_argument("--scheduler", metavar="ADDRESS", help="a Dask distributed scheduler, e.g. tcp://host:8786")
    study.add_argument("--dry-run", action="store_true", help="print every case's step counts and time estimate")
    study.set_defaults(handler=cmd_study)
    for name, point in (added_commands() if added is None else added).items():
        # listed only: main hands `lsdem NAME ...` to the entry point before this parser sees it
        sub.add_parser(name, help=getattr(point.load(), "help", None), add_help=False)
    return parser


def user_errors():
    """The exception types whose message is a one-line user error (exit status 2)."""
    from .analysis.analyze import AnalysisError
    from .case import CaseError
    from .setup import RunError
    from .study import StudyError
    from .write.trajectory import TrajectoryError

    return (CaseError, RunError, AnalysisError, StudyError, TrajectoryError)


def run_handler(handler, args, command, subcommand=None, errors=()):
    """``handler(args)``'s exit status, with a user error (``user_errors()`` or ``errors``) or an
    OSError said in one line, "COMMAND[ SUBCOMMAND]: error: ..." (status 2), and Ctrl-C as
    "COMMAND: interrupted" (status 130). command: "lsdem run", say; subcommand names the
    command's own subcommand in the user-error line ("lsdem reference deck")."""
    caught = user_errors() + tuple(errors)
    try:
        return handler(args)
    except KeyboardInterrupt:  # Ctrl-C before a run installs its own handler (while importing, say)
        print(f"{command}: interrupted", file=sys.stderr)
        return 130
    except caught as error:
        print(f"{command if subcommand is None else f'{command} {subcommand}'}: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        where = f"{error.filename}: " if error.filename else ""
        print(f"{command}: error: {where}{error.strerror or error}", file=sys.stderr)
        return 2


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    added = added_commands()
    if argv and argv[0] in added:  # `lsdem reference ...`: the package that adds the command parses the rest
        return added[argv[0]].load()(argv[1:], prog=f"lsdem {argv[0]}")
    args = build_parser(added).parse_args(argv)
    return run_handler(args.handler, args, f"lsdem {args.command}")


if __name__ == "__main__":
    sys.exit(main())
