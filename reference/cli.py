"""``lsdem reference ...``: decks, runs, parsing and comparisons with LIGGGHTS and YADE.

    lsdem reference deck CASE --engine liggghts|yade --model sphere|multisphere|levelset --out DIR
                         [--set section.key=value ...] [--spheres K] [--clump-method edt|surface]
    lsdem reference run DIR [--threads N]
    lsdem reference parse DIR --out RUN
    lsdem reference compare RUN_A RUN_B [...] --out DIR [--labels A,B,...]

``lsdem reference ARGS...`` hands ARGS to :func:`lsdem_command`, the entry point
``reference`` of the group ``lsdem.commands`` (pyproject.toml), so lsdem imports
nothing of this package. The script ``lsdem-reference ARGS...`` (and
``python -m reference.cli ARGS...``) runs the same commands under its own name.
Every handler takes the parsed args and returns an exit status; user errors
raise :class:`reference.errors.ReferenceError` (one line, exit status 2, as
lsdem's own errors are).
"""

import shlex
import sys

from lsdem.cli import integer_at_least, run_handler

from .errors import ReferenceError

HELP = "LIGGGHTS/YADE decks, runs, parsing and comparisons"

_at_least_one = integer_at_least(1)


def _command_line():
    return " ".join(shlex.quote(a) for a in sys.argv)


def cmd_deck(args):
    from .engines import write_deck

    if args.spheres < 1:
        raise ReferenceError(f"--spheres {args.spheres}: expected an integer >= 1")
    record = write_deck(args.case, args.engine, args.model, args.out, overrides=args.set or (),
                        command_line=_command_line(), spheres=args.spheres, clump_method=args.clump_method)
    print(f"{args.out}: {record['engine']} deck ({record['model']}), {record['n_particles']} particles, dt "
          f"{record['dt']:.4g} s, {record['settle_steps']} + {record['rotation_steps']} steps, a frame every "
          f"{record['frame_every']}; run it with `lsdem reference run {args.out}`")
    return 0


def cmd_run(args):
    from lsdem.progress import LiveLine

    from .engines import run_deck

    # the engine's simulated time against the target: redrawn on a terminal, a plain line every 30 s otherwise
    with LiveLine(sys.stderr) as progress:
        status, wall = run_deck(args.dir, threads=args.threads, quiet=args.quiet, progress=progress)
    print(f"{args.dir}: finished in {wall:.1f} s; parse it with `lsdem reference parse {args.dir} --out RUN`")
    return status


def cmd_parse(args):
    from .deck import read_deck

    record = read_deck(args.dir)
    if record["engine"] == "liggghts":
        from .liggghts.parse import parse
    else:
        from .yade.parse import parse
    count = parse(args.dir, args.out, command_line=_command_line())
    print(f"{args.out}: {count} frames from {record['engine']} ({args.dir})")
    return 0


def cmd_compare(args):
    from .compare import compare_runs

    labels = args.labels.split(",") if args.labels else None
    result = compare_runs(args.runs, args.out, labels=labels, plots=not args.no_plots, twin=args.twin)
    print(result["summary"])
    return 0 if result["passed"] or not args.strict else 1


def register(subparsers):
    """Add the ``reference`` command (with deck/run/parse/compare) to a parser's subparsers."""
    return add_commands(subparsers.add_parser("reference", help=HELP, description=__doc__.split("\n\n")[0]))


def build_parser(prog):
    """The parser of ``PROG deck|run|parse|compare ...``."""
    from shtools.cli import OneLineParser

    return add_commands(OneLineParser(prog=prog, description=__doc__.split("\n\n")[0]))


def add_commands(parser):
    """Add deck/run/parse/compare (dest ``reference_command``) to ``parser``; returns it."""
    from shtools.cli import OneLineParser

    sub = parser.add_subparsers(dest="reference_command", metavar="{deck,run,parse,compare}",
                                parser_class=OneLineParser)
    sub.required = True

    deck = sub.add_parser("deck", help="write an engine deck for a case")
    deck.add_argument("case", help="the case file (TOML)")
    deck.add_argument("--engine", required=True, choices=("liggghts", "yade"))
    deck.add_argument("--model", default="sphere", choices=("sphere", "multisphere", "levelset"))
    deck.add_argument("--out", required=True, help="the deck folder to write")
    deck.add_argument("--set", action="append", metavar="section.key=value", help="override a case value")
    deck.add_argument("--spheres", type=_at_least_one, default=10,
                      help="--model multisphere: spheres per clump (default 10)")
    deck.add_argument("--clump-method", default="edt", choices=("edt", "surface"),
                      help="--model multisphere: the clump fit (shtools.multisphere.fit_clump; default edt)")
    deck.set_defaults(handler=cmd_deck)

    run = sub.add_parser("run", help="run the engine on a deck folder")
    run.add_argument("dir", help="the deck folder")
    run.add_argument("--threads", type=_at_least_one, default=1,
                     help="LIGGGHTS: MPI ranks (mpirun -np N); YADE: OpenMP threads (-jN)")
    run.add_argument("--quiet", action="store_true",
                     help="do not echo the engine's output (the progress line stays)")
    run.set_defaults(handler=cmd_run)

    parse = sub.add_parser("parse", help="convert an engine's dumps into a run folder")
    parse.add_argument("dir", help="the deck folder (after `run`)")
    parse.add_argument("--out", required=True, help="the run folder to write")
    parse.set_defaults(handler=cmd_parse)

    compare = sub.add_parser("compare", help="measures of two or more runs side by side")
    compare.add_argument("runs", nargs="+", help="run folders (the first is the reference)")
    compare.add_argument("--out", required=True, help="folder for comparison.json, report.md and plots")
    compare.add_argument("--labels", help="comma-separated names of the runs (default: folder names)")
    compare.add_argument("--no-plots", action="store_true", help="skip the overlay plots")
    compare.add_argument("--strict", action="store_true", help="exit 1 when a measure is out of tolerance")
    compare.add_argument("--twin", metavar="RUN",
                         help="a perturbed second run of the reference (another time step or seed): each row "
                              "also shows the reference's own scatter and whether the difference is within it")
    compare.set_defaults(handler=cmd_compare)
    return parser


def lsdem_command(argv, prog="lsdem reference"):
    """``PROG deck|run|parse|compare ...``: parse ``argv``, run the command, return its exit status;
    errors are said as lsdem says its own ("lsdem reference deck: error: ...", status 2)."""
    args = build_parser(prog).parse_args(argv)
    return run_handler(args.handler, args, prog, args.reference_command, errors=(ReferenceError,))


lsdem_command.help = HELP


def main(argv=None):
    """The script ``lsdem-reference deck|run|parse|compare ...`` (and ``python -m reference.cli``)."""
    return lsdem_command(list(sys.argv[1:] if argv is None else argv), prog="lsdem-reference")


if __name__ == "__main__":
    sys.exit(main())
