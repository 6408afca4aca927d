"""The ``lsdem`` command. The solver commands (run, analyze, study, reference)
arrive with their issues; until then only the version is served."""

import argparse
import sys

from . import __version__


def main(argv=None):
    parser = argparse.ArgumentParser(prog="lsdem", description="level-set DEM for rotating drums")
    parser.add_argument("--version", action="version", version=f"lsdem {__version__}")
    parser.parse_args(argv)
    parser.print_help()
    print("\nno solver commands yet: shapes are built with `shtools`", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
