"""Write the shape families of one real, scanned particle (Figs. 4 and 5 of the paper).

    python cases/shapes/make_real_families.py           # files, table, README and pictures
    python cases/shapes/make_real_families.py --no-pictures

The paper (Wang, Liang & Ji) takes the A_nm of one particle of Garboczi's
database and varies its sphericity by changing the coefficients (Fig. 4) and
its degree N (Fig. 5). This script does both to one of the four real A_nm
files in ``vcctl/``, through the library (``shtools.families``):

* ``<PARTICLE>/sphericity/S{S:.2f}_N10.anm``: ``scaled_to_sphericity``: the
  particle cut at N = 10, its n >= 1 terms times one factor k, so that
  S_r = 0.95, 0.90, 0.85, 0.80, 0.77; ``S1.00_N10.anm`` is the exact sphere
  (degree 0, k = 0);
* ``<PARTICLE>/degree/N{N:02d}.anm``: ``truncated``: the particle cut at
  N = 2, 3, 5, 10, 20, 30, coefficients as scanned (no refit);
* ``<PARTICLE>/families.csv`` (one row per file, measured from the written
  file), ``<PARTICLE>/README.md`` (the choice of the particle with the
  figures of every candidate, and the table) and one PNG of each series
  (``sphericity.png``, ``degree.png``: one row per member, drawn by
  ``shtools.render.render_template``).

Every member is scaled to a volume-equivalent diameter of 4 mm (the paper's).
The .anm, .csv and README files are the same, byte for byte, on every run
(the PNGs depend on the VTK build). .anm files in the two folders that this
script does not write are removed. Takes about a minute (the pictures most).
"""

import argparse
import csv
import io
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT))

from shtools import families  # noqa: E402
from shtools.atomic import replacing, write_text  # noqa: E402
from shtools.io import read_anm, write_anm  # noqa: E402
from shtools.massprops import quadrature_properties  # noqa: E402
from shtools.shape import SHShape  # noqa: E402

VCCTL = HERE / "vcctl"
VOXEL = 1e-5  # m per file unit: the Ottawa-sand scans have 0.01 mm voxels
CANDIDATES = ["Ottawa-sand-anm-20001.dat", "Ottawa-sand-anm-20002.dat", "Ottawa-sand-anm-20097.dat",
              "Cubic-anm-000006.dat"]
PARENT = "Ottawa-sand-anm-20002.dat"  # the choice; the reason is in README (see _readme)
FOLDER = "ottawa-20002"
DIAMETER = 0.004  # m, the paper's volume-equivalent diameter
SPHERICITIES = [1.0, 0.95, 0.9, 0.85, 0.8, 0.77]
SPHERICITY_DEGREE = 10
DEGREES = [2, 3, 5, 10, 20, 30]
SURVEY_DEGREES = [2, 3, 5, 10, 20, 30]
# pictures: smaller than the convert defaults, enough to show the form
PICTURE = {"node_count": 1000, "cells_per_diameter": 30.0, "window_size": (1200, 400)}

COLUMNS = ["file", "series", "member", "degree", "target_sphericity", "sphericity", "factor", "volume_m3",
           "surface_area_m2", "equivalent_diameter_m", "min_radius_ratio", "convexity"]


def parent_shape(name=PARENT):
    """The parent particle in metres (the Ottawa-sand files are in 0.01 mm voxels; the cubic one's
    unit is not stated, which does not matter here: every member is rescaled to DIAMETER)."""
    return read_anm(VCCTL / name, unit=VOXEL)


def axis_ratios(shape):
    """(b/a, c/a) of the ellipsoid with the same volume and principal moments: the body's basic form."""
    props = quadrature_properties(shape)
    i1, i2, i3 = props.principal_moments
    # a solid ellipsoid has I_1 = V (b^2 + c^2) / 5 etc.; solve for the squared semi-axes
    squares = 5.0 / props.volume * np.array([i2 + i3 - i1, i1 + i3 - i2, i1 + i2 - i3]) / 2.0
    a, b, c = np.sqrt(np.sort(squares)[::-1])
    return float(b / a), float(c / a)


def survey():
    """{file name: {N: (S_r, convexity, min r / mean r, b/a, c/a)}} of every candidate's truncations."""
    table = {}
    for name in CANDIDATES:
        shape = parent_shape(name)
        rows = {}
        for degree in SURVEY_DEGREES:
            degree = min(degree, shape.degree)  # the cubic particle stops at N = 26
            cut = shape.truncated(degree)
            rows[degree] = (quadrature_properties(cut).sphericity, families.convexity(cut),
                            families.min_radius_ratio(cut), *axis_ratios(cut))
        table[name] = rows
    return table


def build(parent):
    """[(series, relative path, member label, SHShape, target or None, factor)] of every member."""
    members = []
    for target in SPHERICITIES:
        coeffs, factor = families.scaled_to_sphericity(parent, target, SPHERICITY_DEGREE, diameter=DIAMETER)
        name = f"S{target:.2f}_N{SPHERICITY_DEGREE:02d}"
        members.append(("sphericity", f"sphericity/{name}.anm", f"S={target!r}", SHShape(coeffs, name),
                        target, factor))
    for degree in DEGREES:
        name = f"N{degree:02d}"
        members.append(("degree", f"degree/{name}.anm", f"N={degree}",
                        SHShape(families.truncated(parent, degree, diameter=DIAMETER), name), None, 1.0))
    return members


def _comment(series, label, target, factor, degree):
    source = f"cases/shapes/vcctl/{PARENT}"
    if series == "sphericity":
        call = (f"shtools.families.scaled_to_sphericity(read_anm({source!r}, unit={VOXEL!r}), {target!r}, "
                f"degree={SPHERICITY_DEGREE}, diameter={DIAMETER!r})")
        how = (f"member {label}: {PARENT} cut at N = {SPHERICITY_DEGREE}, its n >= 1 terms times k = {factor!r}"
               if target < 1.0 else f"member {label}: the exact sphere (k = 0, degree 0)")
    else:
        call = f"shtools.families.truncated(read_anm({source!r}, unit={VOXEL!r}), {degree}, diameter={DIAMETER!r})"
        how = f"member {label}: {PARENT} cut at N = {degree}, coefficients as scanned (no refit)"
    return "\n".join([call, how, f"volume-equivalent diameter {DIAMETER!r} m",
                      "units: metres (SI); written by cases/shapes/make_real_families.py"])


def _fmt_survey(table):
    lines = ["| particle | measure | " + " | ".join(f"N={d}" for d in SURVEY_DEGREES) + " |",
             "| --- | --- |" + " ---: |" * len(SURVEY_DEGREES)]
    for name, rows in table.items():
        degrees = list(rows)
        labels = [f"N={d}" for d in degrees]
        for index, measure in enumerate(("S_r", "convexity", "min r / mean r", "b/a", "c/a")):
            cells = [f"{rows[d][index]:.3f}" + ("" if labels[i] == f"N={SURVEY_DEGREES[i]}" else f" ({labels[i]})")
                     for i, d in enumerate(degrees)]
            lines.append(f"| `{name}` | {measure} | " + " | ".join(cells) + " |")
    return lines


def _spread(rows, lowest):
    """Largest change of b/a or c/a over the degrees above ``lowest``, from their values at ``lowest``."""
    return max(abs(rows[d][k] - rows[lowest][k]) for d in rows if d > lowest for k in (3, 4))


def _readme(table, rows):
    chosen = table[PARENT]
    s2, c2, r2 = chosen[2][:3]
    s5 = chosen[5][0]
    s30 = chosen[30][0]
    cubic = table["Cubic-anm-000006.dat"]
    lines = [
        f"# Shape families of one real particle: Ottawa sand grain {PARENT}",
        "",
        "The paper (Wang, Liang & Ji) takes the A_nm coefficients of one real scanned particle from",
        "Garboczi's database, varies its sphericity by changing the coefficients (Fig. 4) and varies the",
        "degree N (Fig. 5): for N < 5 \"convex particles with smooth surfaces are gradually transformed",
        "into concave particles\", for N > 5 \"the basic morphology does not change significantly\".",
        f"These two series do the same to the Ottawa-sand grain `../vcctl/{PARENT}` (CT scan, 0.01 mm",
        "voxels, degree 30). Every member has a volume-equivalent diameter of 4 mm (the paper's).",
        "Regenerate everything here with `python cases/shapes/make_real_families.py` (deterministic",
        "except for the PNGs' bytes).",
        "",
        "## Why this particle",
        "",
        "Each of the four real files, truncated at N, measured by `shtools info` (sphericity S_r, Eq. 12,",
        "by surface quadrature), its convexity (volume of the level-6 radial mesh / volume of that mesh's",
        "convex hull; 1 = convex), its smallest radius / mean radius (`shtools.families.min_radius_ratio`)",
        "and the axis ratios b/a, c/a (a >= b >= c) of the ellipsoid with its volume and principal moments:",
        "",
        *_fmt_survey(table),
        "",
        f"`{PARENT}` is the one whose series looks like Fig. 5: at N = 2 it is a smooth, nearly",
        f"convex body (convexity {c2:.3f}, smallest radius {r2:.2f} of the mean, S_r = {s2:.3f}); up to",
        f"N = 5 it turns concave (convexity {chosen[5][1]:.3f}, S_r = {s5:.3f}) and above N = 5 it keeps",
        f"its basic form: the axis ratios b/a, c/a of its inertia-equivalent ellipsoid stay within",
        f"{_spread(chosen, 5):.3f} of their N = 5 values, and S_r falls only to {s30:.3f} at N = 30, inside",
        "(or, at N = 2, at the top of) the paper's range, 0.77 to 0.95. The other two Ottawa grains keep losing",
        "sphericity and convexity at high degree, where the scan's noise floor adds roughness, and leave",
        "the paper's range: " + "; ".join(
            f"{name.split('-')[-1].split('.')[0]}: S_r {rows[2][0]:.3f} at N = 2, {rows[30][0]:.3f} at N = 30, "
            f"below 0.77 from N = {min(d for d in rows if rows[d][0] < 0.77)} on, smallest radius "
            f"{min(r[2] for r in rows.values()):.2f} of the mean"
            for name, rows in table.items() if name.startswith("Ottawa") and name != PARENT) + ".",
        f"The cubic aggregate stays near-spherical (S_r >= {min(r[0] for r in cubic.values()):.3f}, "
        f"convexity >= {min(r[1] for r in cubic.values()):.3f}) at every N,",
        "so it cannot show the passage from convex to concave.",
        "",
        "## The series",
        "",
        f"- `sphericity/S*_N{SPHERICITY_DEGREE:02d}.anm` (Fig. 4): the grain cut at N = {SPHERICITY_DEGREE}, "
        "its n >= 1 coefficients",
        "  multiplied by one factor k (k = 0 the sphere, k = 1 as scanned, k > 1 exaggerated) found by",
        "  root finding so that the measured S_r meets the target (to 1e-4; in practice ~1e-10):",
        "  `shtools.families.scaled_to_sphericity`. `S1.00_N10.anm` is the exact sphere (degree 0), the same",
        "  body as `../sphericity/S1.00_N10.anm`.",
        "- `degree/N*.anm` (Fig. 5): the grain cut at N, coefficients as scanned, only rescaled to the",
        "  diameter (`shtools.families.truncated`). S_r is then what the grain has at that degree (column",
        "  `sphericity`), not held fixed; the synthetic `../degree/` family is the other reading of Fig. 5,",
        "  with S_r held at 0.85.",
        "- `families.csv`: one row per file, measured from the written file: sphericity, volume, area and",
        "  equivalent diameter (`quadrature_properties`), the factor k, the smallest radius / mean radius",
        "  (`families.min_radius_ratio`) and the convexity (`families.convexity`, level-6 mesh).",
        "- `sphericity.png`, `degree.png`: one row per member (the particle, its surface nodes, its level",
        "  set on the mid-plane), drawn by `shtools.render.render_template` (1000 nodes, 30 cells across).",
        "",
        "Same command line: `shtools generate --from cases/shapes/vcctl/" + PARENT + " --unit 1e-5",
        "--sphericity 0.85 -o S0.85_N10.anm` (default `--degree 10`, `--diameter 0.004`) or `--truncate 5`.",
        "",
        "The files are Garboczi A_nm files (`n m Re Im`, all +-m listed) in metres: read them with",
        "`shtools.io.read_anm(path)` (unit 1.0). Their comment header gives the library call.",
        "",
        "| file | N | target S_r | S_r | factor k | volume (m^3) | area (m^2) | min r / mean r | convexity |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for row in rows:
        target = "-" if row["target_sphericity"] == "" else f"{float(row['target_sphericity']):.2f}"
        lines.append(
            f"| `{row['file']}` | {row['degree']} | {target} | {float(row['sphericity']):.6f} | "
            f"{float(row['factor']):.4f} | {float(row['volume_m3']):.6e} | {float(row['surface_area_m2']):.6e} | "
            f"{float(row['min_radius_ratio']):.3f} | {float(row['convexity']):.4f} |")
    return "\n".join(lines) + "\n"


def _label(member):
    series, _, _, shape, target, factor = member
    measured = quadrature_properties(shape).sphericity
    if series == "sphericity":
        return f"target S_r {target:.2f}: k = {factor:.3f}, S_r {measured:.3f}"
    return f"N = {shape.degree}: S_r {measured:.3f}"


def _picture(members, path):
    """One PNG: a row per member, each the three panels of render_template, labelled on the left."""
    from PIL import Image, ImageDraw, ImageFont

    from shtools.render import render_template
    from shtools.template import build_template

    strips = []
    with tempfile.TemporaryDirectory() as scratch:
        for index, (label, shape) in enumerate(members):
            template = build_template(shape, name=shape.name, node_count=PICTURE["node_count"],
                                      cells_per_diameter=PICTURE["cells_per_diameter"])
            png = Path(scratch) / f"{index}.png"
            render_template(template, png, window_size=PICTURE["window_size"])
            with Image.open(png) as image:
                strip = image.convert("RGB")
            ImageDraw.Draw(strip).text((10, strip.height - 36), label, fill=(0, 0, 0),
                                       font=ImageFont.load_default(size=26))
            strips.append(strip)
    width = max(s.width for s in strips)
    sheet = Image.new("RGB", (width, sum(s.height for s in strips)), "white")
    top = 0
    for strip in strips:
        sheet.paste(strip, (0, top))
        top += strip.height
    # 256 colours are plenty for flat shading and a colour map, and make the file ~4x smaller
    sheet = sheet.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    with replacing(path, suffix=".png", mode=0o644) as tmp:
        sheet.save(tmp, format="PNG", optimize=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-pictures", action="store_true", help="skip the two PNGs")
    args = parser.parse_args(argv)

    out = HERE / FOLDER
    parent = parent_shape()
    members = build(parent)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, COLUMNS, lineterminator="\n")
    writer.writeheader()
    rows, written = [], {}
    for series, relative, label, shape, target, factor in members:
        path = out / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        write_anm(path, shape, _comment(series, label, target, factor, shape.degree))
        written.setdefault(path.parent, set()).add(path.name)
        shape = read_anm(path)  # measure what was written
        props = quadrature_properties(shape)
        row = {"file": relative, "series": series, "member": label, "degree": shape.degree,
               "target_sphericity": "" if target is None else repr(target), "sphericity": repr(props.sphericity),
               "factor": repr(factor), "volume_m3": repr(props.volume), "surface_area_m2": repr(props.surface_area),
               "equivalent_diameter_m": repr(props.equivalent_diameter),
               "min_radius_ratio": repr(families.min_radius_ratio(shape)),
               "convexity": repr(families.convexity(shape))}
        writer.writerow(row)
        rows.append(row)
        print(f"{relative:26s} N={shape.degree:2d} S={props.sphericity:.6f} k={factor:.4f} "
              f"min r/mean {float(row['min_radius_ratio']):.3f} convexity {float(row['convexity']):.4f}")
    for folder, names in written.items():
        for stale in folder.glob("*.anm"):
            if stale.name not in names:
                stale.unlink()
    write_text(out / "families.csv", buffer.getvalue())
    write_text(out / "README.md", _readme(survey(), rows))
    if not args.no_pictures:
        for series in ("sphericity", "degree"):
            chosen = [(_label(m), m[3]) for m in members if m[0] == series]
            _picture(chosen, out / f"{series}.png")
            print(f"wrote {FOLDER}/{series}.png")


if __name__ == "__main__":
    main()
