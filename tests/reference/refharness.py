"""Helpers of the reference-engine tests: run a case through lsdem or a real engine.

The engines are the installed Debian builds (``liggghts``, ``yade``); no stand-ins.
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


def run_engine(case_path, engine, out, model="sphere", threads=1, spheres=None):
    """deck + run + parse of ``case_path`` with ``engine``; returns (deck folder, run folder).
    spheres: the clump size of ``model = "multisphere"`` (default: write_deck's)."""
    from reference.engines import run_deck, write_deck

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


@pytest.fixture(scope="session")
def engines_installed():
    missing = [e for e in ("liggghts", "yade") if shutil.which(e) is None]
    if missing:
        pytest.fail(f"{', '.join(missing)} not installed: `apt-get install -y liggghts yade` (these tests use "
                    "the real engines and are not skipped)")
