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


def run_lsdem(case_path, out, overrides=()):
    """Run ``case_path`` with lsdem on one thread into ``out``; returns the run folder.
    overrides: ``section.key=value`` strings (the CLI's ``--set``), e.g. a twin's time step."""
    import numba

    from lsdem.case import load_case
    from lsdem.run import Run

    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        Run.start(load_case(case_path, overrides=overrides), out, threads=1, quiet=True).execute()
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


def run_engine(case_path, engine, out, model="sphere", threads=1, spheres=None, overrides=()):
    """deck + run + parse of ``case_path`` with ``engine``; returns (deck folder, run folder).
    spheres: the clump size of ``model = "multisphere"`` (default: write_deck's); overrides as
    run_lsdem's. Fails the test with the install hint when the engine is missing."""
    from reference.engines import run_deck, write_deck

    require_engines(engine)
    out = Path(out)
    deck, run = out / "deck", out / "run"
    write_deck(case_path, engine, model, deck, overrides=overrides, **({} if spheres is None else {"spheres": spheres}))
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


def in_background(function, *args, **kwargs):
    """Start ``function(*args, **kwargs)`` in a thread (an engine run: a subprocess, so it takes
    the second core while lsdem runs here); returns a future whose result() waits for it."""
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(max_workers=1)
    future = pool.submit(function, *args, **kwargs)
    pool.shutdown(wait=False)
    return future


def judge_drum(ours, theirs, out, labels=("lsdem", "engine")):
    """The chaotic drum measures judged beyond the runs' own scatter.

    ours, theirs : run folders of the two models, each a run and its twins (the same case,
    perturbed: a time step 1 % shorter). Writes ``reference compare``'s report of ours[0]
    against theirs[0] with ours[1] as the twin (out/report.md), prints each measure and
    returns reference.compare.judge_systematic over every cross pair and every pair of twins.
    """
    from itertools import combinations

    from reference.compare import compare_metrics, compare_runs, judge_systematic, load_metrics

    compare_runs([ours[0], theirs[0]], out, labels=list(labels), twin=ours[1] if len(ours) > 1 else None)
    mine, other = [load_metrics(r) for r in ours], [load_metrics(r) for r in theirs]
    cross = [compare_metrics(a, b, sources=(str(ra), str(rb)))
             for a, ra in zip(mine, ours) for b, rb in zip(other, theirs)]
    within = [compare_metrics(a, b) for group in (mine, other) for a, b in combinations(group, 2)]
    verdict = judge_systematic(cross, within)
    def listed(values):
        return "-" if values is None else ", ".join(f"{x:+.3g}" for x in values)

    for measure, v in verdict.items():
        beyond = "-" if v["systematic"] is None else f"{v['systematic']:.3g}"
        print(f"\n{measure}: {labels[1]} against {labels[0]} {listed(v['cross'])}; twins {listed(v['within'])}; "
              f"beyond the scatter {beyond} (tolerance {v['tolerance']}): {v['passed']}")
    return verdict


def assert_agreement(verdict, where):
    """Every measure with a tolerance was computed and agrees beyond the scatter; a measure no
    run could compute fails (it is not a pass)."""
    from reference.compare import TOLERANCES

    assert len(verdict) == len(TOLERANCES), f"judged {sorted(verdict)}, expected {len(TOLERANCES)} measures"
    unjudged = [m for m, v in verdict.items() if v["passed"] is None]
    assert not unjudged, f"{unjudged}: not computed in every run (see {where})"
    failed = [f"{m} {v['systematic']:.3g} > {v['tolerance']}" for m, v in verdict.items() if v["passed"] is False]
    assert not failed, f"beyond the runs' scatter: {failed} (see {where})"
