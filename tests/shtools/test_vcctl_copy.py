"""The shipped copy of Garboczi's VCCTL files (cases/shapes/vcctl/) is the published data, unchanged."""

import hashlib
from pathlib import Path

# not imported from conftest: with several conftest.py files in the tree, the name "conftest"
# resolves to whichever was loaded first (tests/reference/conftest.py in a full run)
REPO_ROOT = Path(__file__).resolve().parents[2]
VCCTL_DIR = REPO_ROOT / "cases" / "shapes" / "vcctl"
SUMS = VCCTL_DIR / "SHA256SUMS"
UPSTREAM = REPO_ROOT.parent / "shared" / "data" / "vcctl"  # the project's shared data, where present


def test_every_shipped_file_matches_its_recorded_sha256():
    listed = {}
    for line in SUMS.read_text().splitlines():
        digest, name = line.split(maxsplit=1)
        listed[name] = digest
    shipped = {p.name for p in VCCTL_DIR.iterdir() if p.name not in ("SHA256SUMS", "README.md")}
    assert shipped == set(listed), "every data file is listed, and every listed file is shipped"
    for name, digest in listed.items():
        assert hashlib.sha256((VCCTL_DIR / name).read_bytes()).hexdigest() == digest, name


def test_the_copy_equals_the_shared_data_where_that_is_beside_the_clone():
    # CI and the developers' machines hold the project's shared folder beside the clone; a user's
    # clone has none, and the checksums above are then the whole check (the READMEs differ: the
    # shipped one is written for users)
    names = [p.name for p in UPSTREAM.glob("*") if p.name != "README.md"] if UPSTREAM.is_dir() else []
    for name in names:
        assert (VCCTL_DIR / name).read_bytes() == (UPSTREAM / name).read_bytes(), name
