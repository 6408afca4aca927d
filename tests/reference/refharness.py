"""Helpers of the reference-engine tests: run a case through lsdem or a real engine.

The engines are the installed Debian builds (``liggghts``, ``yade``); no stand-ins. A test
that runs an engine fails (it is not skipped) when that engine is missing, with one line
naming the install script; a test that runs lsdem alone never asks for the engines.
"""

import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CASES = REPO / "cases" / "reference"


def run_lsdem(case_path, out):
    """Run ``case_path`` with lsdem on one thread into ``out``; returns the run folder."""
    import numba

    from lsdem.case import load_case
    from lsdem.run import Run

    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        Run.start(load_case(case_path), out, threads=1, quiet=True).execute()
    finally:
        numba.set_num_threads(previous)
    return Path(out)


SETUP_ENGINES = "scripts/setup-engines"


def require_engines(*engines):
    """Fail the calling test, in one line with the install hint, when one of ``engines``
    ("liggghts", "yade"; "lsdem" needs nothing) is not on PATH."""
    missing = [e for e in engines if e != "lsdem" and shutil.which(e) is None]
    if missing:
        pytest.fail(f"{' and '.join(missing)} not installed: run {SETUP_ENGINES} (installs the Debian packages "
                    "liggghts and yade); the reference tests use the real engines and are not skipped",
                    pytrace=False)


def run_engine(case_path, engine, out, model="sphere", threads=1, spheres=None):
    """deck + run + parse of ``case_path`` with ``engine``; returns (deck folder, run folder).
    spheres: the clump size of ``model = "multisphere"`` (default: write_deck's).
    Fails the test with the install hint when the engine is missing."""
    from reference.engines import run_deck, write_deck

    require_engines(engine)
    out = Path(out)
    deck, run = out / "deck", out / "run"
    write_deck(case_path, engine, model, deck, **({} if spheres is None else {"spheres": spheres}))
    run_deck(deck, threads=threads, quiet=True)
    if engine == "liggghts":
        from reference.liggghts.parse import parse
    else:
        from reference.yade.parse import parse
    parse(deck, run)
    return deck, run


# Fixtures for tests that run an engine (run_engine checks too; a fixture fails the test before
# any lsdem run it would do first). Engine-free tests ask for none of them.
@pytest.fixture(scope="session")
def engines_installed():
    """Both engines on PATH, else the test fails with the one-line install hint."""
    require_engines("liggghts", "yade")


@pytest.fixture(scope="session")
def liggghts_installed():
    require_engines("liggghts")


@pytest.fixture(scope="session")
def yade_installed():
    require_engines("yade")
