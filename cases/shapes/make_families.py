"""Write the shipped particle families of cases/shapes/ (Figs. 4 and 5 of the paper).

    python cases/shapes/make_families.py

Deterministic (same files, byte for byte, on every run) and takes a few
seconds. It writes

* ``sphericity/S{S:.2f}_N10.anm``: one random draw at N = 10 fitted to
  S = 1.0, 0.95, 0.9, 0.85, 0.8, 0.77 (``family_over_sphericity``);
* ``degree/N{N:02d}_S0.85.anm``: one random draw at S = 0.85 truncated at
  N = 2, 3, 5, 10, 20, 30 (``family_over_degree``);
* ``families.csv`` (one row per file, measured by ``quadrature_properties``)
  and ``README.md`` (which shows that table).

Both families use SEED, so the N = 10, S = 0.85 member is the same body in
both. .anm files in the two folders that this script does not write are
removed, so the folders hold exactly the listed families.
"""

import csv
import io
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from shtools import families  # noqa: E402
from shtools.io import atomic_write_text, write_anm  # noqa: E402
from shtools.massprops import quadrature_properties  # noqa: E402

SEED = 7
DIAMETER = 0.004  # m, the paper's volume-equivalent diameter
SPHERICITIES = [1.0, 0.95, 0.9, 0.85, 0.8, 0.77]
SPHERICITY_DEGREE = 10
DEGREES = [2, 3, 5, 10, 20, 30]
DEGREE_SPHERICITY = 0.85

COLUMNS = ["file", "family", "degree", "target_sphericity", "sphericity", "volume_m3",
           "equivalent_diameter_m", "surface_area_m2", "seed"]


def _comment(info, member):
    return "\n".join([
        f"{info['call']}",
        f"member {member}: target sphericity {info['target_sphericity']!r}, degree N = {info['nominal_degree']}, "
        f"seed {info['seed']}, volume-equivalent diameter {info['diameter']!r} m",
        (f"accepted draw {info['draw']}, amplitude alpha = {info['alpha']!r} (limit {info['alpha_max']!r}), "
         f"spectral slope {info['slope']!r}, min radius / mean radius = {info['min_radius_ratio']:.3f}")
        if info["degree"] > 0 else "the exact sphere (degree 0): sphericity 1 needs no random terms",
        f"measured by quadrature_properties: sphericity {info['sphericity']!r}, volume {info['volume']!r} m^3, "
        f"surface area {info['surface_area']!r} m^2",
        "units: metres (SI); written by cases/shapes/make_families.py",
    ])


def build():
    """(family, folder, file name, shape, info) for every shipped member."""
    rows = []
    for shape, info in families.family_over_sphericity(SPHERICITIES, SPHERICITY_DEGREE, SEED, diameter=DIAMETER):
        name = f"S{info['target_sphericity']:.2f}_N{SPHERICITY_DEGREE:02d}.anm"
        rows.append(("sphericity", "sphericity", name, shape, info))
    for shape, info in families.family_over_degree(DEGREE_SPHERICITY, DEGREES, SEED, diameter=DIAMETER):
        name = f"N{info['nominal_degree']:02d}_S{DEGREE_SPHERICITY:.2f}.anm"
        rows.append(("degree", "degree", name, shape, info))
    return rows


def _readme(table_rows):
    lines = [
        "# Shipped particle families",
        "",
        "Random star-shaped spherical-harmonic particles like those of Figs. 4 and 5 of",
        "Wang, Liang & Ji (concave particles in a rotating drum). Every particle has a",
        "volume-equivalent diameter of 4 mm (the paper's). Made by `shtools.families`",
        f"with seed {SEED} (the only one of seeds 0-7 whose first draw serves all twelve members",
        "with the smallest radius above 30 % of the mean). Regenerate with",
        "`python cases/shapes/make_families.py`; the",
        "design (random draw, spectrum, amplitude fit, redraws) is in the docstring of",
        "`shtools/families.py`.",
        "",
        f"- `sphericity/S*_N{SPHERICITY_DEGREE:02d}.anm`: one random draw at degree N = {SPHERICITY_DEGREE}, its amplitude fitted",
        "  to each sphericity (Fig. 4). The members differ only by one amplitude factor.",
        "  `S1.00_N10.anm` is the exact sphere, so its file has degree 0.",
        f"- `degree/N*_S{DEGREE_SPHERICITY:.2f}.anm`: one random draw at sphericity {DEGREE_SPHERICITY}, truncated",
        "  at each degree N and its amplitude refitted (Fig. 5). The members share their",
        "  coefficients up to one factor each and differ only by their degree.",
        "- `families.csv`: one row per file, with the sphericity (Eq. 12), volume, area",
        "  and equivalent diameter measured by `shtools.massprops.quadrature_properties`.",
        "",
        f"Both families come from the same draw, so `sphericity/S0.85_N10.anm` and",
        f"`degree/N10_S0.85.anm` are the same body (the comment headers differ). At N = 2,",
        "S = 0.85 needs a strongly deformed, two-lobed body: a degree-2 surface whose",
        "smallest radius stays above 10 % of the mean cannot go much below S = 0.80 to 0.84.",
        "The last column gives the smallest radius as a fraction of the mean radius.",
        "",
        "The synthetic `degree/` family is one reading of Fig. 5, with S_r held at 0.85 at every N. The other",
        "reading, one real scanned particle truncated at each N with its coefficients as scanned (S_r then",
        "falls with N), is `ottawa-20002/degree/`, beside a sphericity series of the same grain",
        "(`ottawa-20002/sphericity/`, its n >= 1 coefficients scaled by one factor): see",
        "`ottawa-20002/README.md` and `make_real_families.py`.",
        "",
        "The files are Garboczi A_nm files (`n m Re Im`, all +-m listed) in metres. Read",
        "them with `shtools.io.read_anm(path)` (unit 1.0). The comment header of each file",
        "gives the generator call, the seed, the target, the degree and the diameter.",
        "",
        "| file | N | target S | S | volume (m^3) | d_eq (mm) | area (m^2) | min r / mean r |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for path, info in table_rows:
        lines.append(
            f"| `{path}` | {info['degree']} | {info['target_sphericity']:.2f} | {info['sphericity']:.6f} | "
            f"{info['volume']:.6e} | {info['equivalent_diameter'] * 1e3:.6f} | {info['surface_area']:.6e} | "
            f"{info['min_radius_ratio']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main():
    rows = build()
    written = {}
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS)
    table = []
    for family, folder, name, shape, info in rows:
        directory = HERE / folder
        directory.mkdir(exist_ok=True)
        member = f"S={info['target_sphericity']!r}" if family == "sphericity" else f"N={info['nominal_degree']}"
        write_anm(directory / name, shape, _comment(info, member))
        written.setdefault(directory, set()).add(name)
        props = quadrature_properties(shape)
        relative = f"{folder}/{name}"
        writer.writerow([relative, family, shape.degree, repr(info["target_sphericity"]), repr(props.sphericity),
                         repr(props.volume), repr(props.equivalent_diameter), repr(props.surface_area),
                         info["seed"]])
        table.append((relative, info))
    for directory, names in written.items():
        for stale in directory.glob("*.anm"):
            if stale.name not in names:
                stale.unlink()
    atomic_write_text(HERE / "families.csv", buffer.getvalue())
    atomic_write_text(HERE / "README.md", _readme(table))
    for relative, info in table:
        print(f"{relative:28s} N={info['degree']:2d} S={info['sphericity']:.6f} "
              f"V={info['volume']:.6e} m^3 draw={info['draw']}")


if __name__ == "__main__":
    main()
