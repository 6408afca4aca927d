"""Garboczi's VCCTL geometry table (cases/shapes/vcctl/Ottawa-sand-geom-head.txt), read once for
the tests that compare shtools' mass properties with it (tests/shtools/test_cli.py and
test_massprops.py, through the ``geometry_table`` fixture of tests/shtools/conftest.py)."""

TABLE_NAME = "Ottawa-sand-geom-head.txt"


def read_geometry_table(path):
    """{file name: {column: printed text}}: the header split on spaces, the rows on tabs (blank
    lines skipped; a row with another column count fails the test)."""
    lines = path.read_text().splitlines()
    header = lines[0].split()
    rows = {}
    for line in lines[1:]:
        if not line.strip():
            continue
        fields = line.split("\t")
        assert len(fields) == len(header), f"geometry table row with {len(fields)} columns: {line!r}"
        rows[fields[0]] = dict(zip(header, fields))
    return rows


def assert_printed(value, printed, what):
    """``value`` rounds to the table's ``printed`` text at its printed precision (half a unit of
    its last decimal)."""
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    half = 0.5 * 10.0 ** -decimals
    assert abs(value - float(printed)) <= half * (1 + 1e-9), f"{what}: computed {value:.7f}, the table prints {printed}"
