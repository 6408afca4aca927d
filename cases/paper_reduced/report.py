"""The trend table of the reduced paper study, from its results.csv and each case's metrics.json.

Usage: python cases/paper_reduced/report.py [--out docs/reproduction]

For every trend the paper states (Figs. 11-17, listed in TRENDS) it measures the
effect in the study's cases, reads its sign against the paper's and its size
against the scatter of the twin runs (the same case with dt 1 % shorter: a drum
bed is chaotic, so two runs that differ in the last bit differ by this much).
It writes OUT/trends.csv and the table between the markers of OUT/README.md
(the rest of that file is written by hand). A trend whose cases have not all
finished is "pending".

Verdicts: "agrees" (the paper's sign, larger than the twin scatter), "agrees
within scatter" (the paper's sign, not larger), "disagrees within scatter",
"disagrees" (the other sign, larger than the scatter). The scatter of a measure
is the larger of its two twin differences (sphere and S_r 0.77 at the middle
speed). For "little effect" / "flat" trends the effect is the range of the
measure, and the trend agrees when that range is within twice the scatter.
"""

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[2]
BEGIN, END = "<!-- trends:begin (cases/paper_reduced/report.py) -->", "<!-- trends:end -->"
SLOW, MID, FAST = 20.0, 60.0, 120.0
PAPER_RPM = {SLOW: 10, MID: 30, FAST: 60}
SPHERICITY = ["S0.95_N10", "S0.90_N10", "S0.85_N10", "S0.80_N10", "S0.77_N10"]  # S_r falling
DEGREE = ["N02", "N03", "N05", "N10", "N20", "N30"]
WINDOW_START = 1.5  # s of rotation: the study's window start (start-up transient before it)
TAIL = 3.0  # F_n / <F_n> beyond which the PDF's tail is integrated


def tail_probability(pdf, beyond=TAIL):
    """P(F_n / <F_n> > beyond) from a log-binned PDF {bin_centres, density}; NaN without contacts."""
    centres = np.asarray(pdf.get("bin_centres", []), float)
    density = np.asarray(pdf.get("density", []), float)
    if len(centres) < 2 or not np.isfinite(density).any():
        return math.nan
    ratio = centres[1] / centres[0]  # log bins: the edges lie at the geometric means of the centres
    edges = np.concatenate([[centres[0] / math.sqrt(ratio)], np.sqrt(centres[1:] * centres[:-1]),
                            [centres[-1] * math.sqrt(ratio)]])
    mass = np.nan_to_num(density) * np.diff(edges)
    return float(mass[centres > beyond].sum() / mass.sum()) if mass.sum() > 0 else math.nan


def case_measures(out, table):
    """One row per finished case: series, shape, rpm and the measures the trends read."""
    rows = []
    for _, row in table[table["status"].isin(["completed", "done"])].iterrows():
        try:
            metrics = json.loads((out / "runs" / row["case"] / "analysis" / "metrics.json").read_text())
        except (OSError, ValueError):
            continue
        energy = metrics["kinetic_energy"]
        t = np.asarray(energy["time"], float)
        total = np.asarray(energy["translational"], float) + np.asarray(energy["rotational"], float)
        window = (t >= metrics["window"][0]) & (t <= metrics["window"][1])
        start_up = t < WINDOW_START
        mean_total = float(total[window].mean()) if window.any() else math.nan
        rows.append({
            "case": row["case"], "series": str(row.get("series", "")), "shape": row["shape"],
            "rpm": float(row["rpm"]), "sphericity": float(row["sphericity"]), "degree": int(row["degree"]),
            "mixing_rate": row["mixing_rate"], "final_lacey": row["final_lacey"],
            "repose": row["repose_angle_deg"], "coordination": row["mean_coordination_number"],
            "coordination_start": metrics["coordination_number"]["value"][0],
            "coordination_end": metrics["coordination_number"]["value"][-1],
            "translational": row["mean_translational_energy"], "rotational": row["mean_rotational_energy"],
            "kinetic": mean_total,
            "startup_peak": float(total[start_up].max() / mean_total) if start_up.any() and mean_total > 0 else math.nan,
            "kinetic_cv": float(total[window].std() / mean_total) if window.any() and mean_total > 0 else math.nan,
            "force_tail": tail_probability(metrics.get("normal_force_pdf") or {}),
        })
    return pd.DataFrame(rows)


class Cases:
    """Look-ups into the case table: value(measure, shape, rpm, series)."""

    def __init__(self, frame):
        self.frame = frame

    def value(self, measure, shape, rpm=MID, series="sphericity"):
        if self.frame.empty:
            return math.nan
        f = self.frame
        hit = f[(f["shape"] == shape) & np.isclose(f["rpm"], rpm) & f["series"].str.split("+").apply(
            lambda names: series in names)]
        return float(hit[measure].iloc[0]) if len(hit) else math.nan

    def scatter(self, measure):
        """The larger twin difference of ``measure`` (NaN until both twins and their originals exist)."""
        diffs = [abs(self.value(measure, shape, MID, "sphericity") - self.value(measure, shape, MID, "twin"))
                 for shape in ("sphere", "S0.77_N10")]
        return max(diffs) if all(np.isfinite(diffs)) else math.nan


def verdict(effect, scatter, flat=False):
    """The verdict of a signed effect (positive: the paper's sign) against the twin scatter."""
    if not np.isfinite(effect):
        return "pending"
    if flat:  # effect is a range (>= 0): flat when within twice the scatter
        if not np.isfinite(scatter):
            return "pending"
        return "agrees" if effect <= 2 * scatter else "disagrees"
    beyond = np.isfinite(scatter) and abs(effect) > scatter
    if effect > 0:
        return "agrees" if beyond else "agrees within scatter"
    return "disagrees" if beyond else "disagrees within scatter"


def _min_step(values):
    """The smallest step of a sequence that should rise (negative: a fall somewhere); NaN if incomplete."""
    values = np.asarray(values, float)
    return float(np.diff(values).min()) if len(values) > 1 and np.isfinite(values).all() else math.nan


def _range(values):
    values = np.asarray(values, float)
    return float(values.max() - values.min()) if np.isfinite(values).all() else math.nan


def _fmt(value, digits=3):
    return "–" if not np.isfinite(value) else f"{value:.{digits}g}"


def trends(c):
    """(figure, statement, measure, effect, scatter, verdict, measured values) for every trend."""
    rpms = [SLOW, MID, FAST]
    shapes = ["sphere"] + SPHERICITY
    out = []

    def add(figure, statement, measure, effect, measured, flat=False):
        scatter = c.scatter(measure)
        out.append({"figure": figure, "trend": statement, "measure": measure, "effect": effect,
                    "twin_scatter": scatter, "verdict": verdict(effect, scatter, flat), "measured": measured})

    def series_text(measure, shape_list, rpm=MID, series="sphericity", digits=3):
        return ", ".join(f"{s}: {_fmt(c.value(measure, s, rpm, series), digits)}" for s in shape_list)

    def speed_text(measure, shape_list, digits=3):
        return "; ".join(f"{s} " + "/".join(_fmt(c.value(measure, s, r), digits) for r in rpms)
                         for s in shape_list)

    lacey = [c.value("final_lacey", s, r) for s in shapes for r in rpms]
    lacey += [c.value("final_lacey", s, MID, "degree") for s in DEGREE]
    finite = [v for v in lacey if np.isfinite(v)]
    add("11", "M(t) rises to a plateau near 1 (final M >= 0.9)", "final_lacey",
        (min(lacey) - 0.9) if len(finite) == len(lacey) else math.nan,
        f"final M from {_fmt(min(finite) if finite else math.nan)} to {_fmt(max(finite) if finite else math.nan)}; "
        f"{sum(v >= 0.9 for v in finite)} of {len(finite)} finished cases >= 0.9")

    def per_shape_rise(measure, sign=1.0):
        steps = [sign * _min_step([c.value(measure, s, r) for r in rpms]) for s in shapes]
        return min(steps) if np.isfinite(steps).all() else math.nan

    def sphere_gap(measure, sign=1.0):  # sign * (SH - sphere), the smallest over SH members and speeds
        gaps = [sign * (c.value(measure, s, r) - c.value(measure, "sphere", r)) for s in SPHERICITY for r in rpms]
        return min(gaps) if np.isfinite(gaps).all() else math.nan

    def sphericity_trend(measure, sign=1.0):  # sign * (value at S_r 0.77 - value at S_r 0.95), the smallest over speeds
        diffs = [sign * (c.value(measure, SPHERICITY[-1], r) - c.value(measure, SPHERICITY[0], r)) for r in rpms]
        return min(diffs) if np.isfinite(diffs).all() else math.nan

    def degree_low(measure, sign=1.0):  # rises from N = 2 to 5
        return sign * _min_step([c.value(measure, s, MID, "degree") for s in DEGREE[:3]])

    def degree_flat(measure):
        return _range([c.value(measure, s, MID, "degree") for s in DEGREE[2:]])

    degree_text = lambda m, d=3: series_text(m, DEGREE, MID, "degree", d)  # noqa: E731

    add("12", "M_r rises with rpm (every shape)", "mixing_rate", per_shape_rise("mixing_rate"),
        "M_r (1/s) at 20/60/120 rpm: " + speed_text("mixing_rate", shapes))
    add("12", "M_r: spheres > SH", "mixing_rate", sphere_gap("mixing_rate", -1.0),
        "smallest sphere - SH gap over members and speeds")
    add("12", "M_r falls as S_r falls", "mixing_rate", sphericity_trend("mixing_rate", -1.0),
        "M_r(S_r 0.95) - M_r(0.77), smallest over speeds; at 60 rpm: " + series_text("mixing_rate", SPHERICITY))
    add("12", "M_r: N has little effect (range over N)", "mixing_rate",
        _range([c.value("mixing_rate", s, MID, "degree") for s in DEGREE]), degree_text("mixing_rate"), flat=True)

    add("13", "repose rises with rpm", "repose", per_shape_rise("repose"),
        "repose (deg) at 20/60/120 rpm: " + speed_text("repose", shapes, 3))
    add("13", "repose: spheres < SH", "repose", sphere_gap("repose"), "smallest SH - sphere gap")
    sh_range = [_range([c.value("repose", s, r) for s in SPHERICITY]) for r in rpms]
    gap = [np.mean([c.value("repose", s, r) for s in SPHERICITY]) - c.value("repose", "sphere", r) for r in rpms]
    add("13", "repose: the S_r effect among SH is small (range among SH < sphere-SH gap)", "repose",
        min(g - s for g, s in zip(gap, sh_range)),
        "range among SH / mean SH - sphere gap per speed: " + "; ".join(
            f"{_fmt(s)}/{_fmt(g)}" for s, g in zip(sh_range, gap)))
    add("13", "repose rises with N for N < 5", "repose", degree_low("repose"), degree_text("repose"))
    add("13", "repose flat in N above 5 (range N 5-30)", "repose", degree_flat("repose"), "", flat=True)

    starts = [c.value("coordination_start", s, r) - c.value("coordination_end", s, r) for s in shapes for r in rpms]
    add("14", "coordination higher at the start than at the end", "coordination_end",
        min(starts) if np.isfinite(starts).all() else math.nan,
        "start/end at 60 rpm: " + "; ".join(
            f"{s} {_fmt(c.value('coordination_start', s))}/{_fmt(c.value('coordination_end', s))}" for s in shapes))
    add("14", "coordination falls with rpm", "coordination", per_shape_rise("coordination", -1.0),
        "window mean at 20/60/120 rpm: " + speed_text("coordination", shapes))
    add("14", "coordination: spheres < SH", "coordination", sphere_gap("coordination"), "smallest SH - sphere gap")
    add("14", "coordination rises as S_r falls", "coordination", sphericity_trend("coordination"),
        series_text("coordination", SPHERICITY))
    add("14", "coordination rises with N for N < 5", "coordination", degree_low("coordination"),
        degree_text("coordination"))
    add("14", "coordination flat in N above 5", "coordination", degree_flat("coordination"), "", flat=True)

    add("15", "SH need more energy to start moving (start-up peak / window mean above the sphere's)",
        "startup_peak", sphere_gap("startup_peak"), "peak/mean at 60 rpm: " + series_text("startup_peak", shapes))
    cv = [c.value("kinetic_cv", s, r) for s in shapes for r in rpms]
    add("15", "kinetic energy steady after the start-up (CV in the window < 0.2)", "kinetic_cv",
        0.2 - max(cv) if np.isfinite(cv).all() else math.nan,
        f"largest CV {_fmt(max(cv) if np.isfinite(cv).all() else math.nan)}")
    add("15", "kinetic energy rises with rpm", "kinetic", per_shape_rise("kinetic"),
        "window mean (J) at 20/60/120 rpm: " + speed_text("kinetic", shapes))

    add("16", "higher S_r: lower translational energy (SH)", "translational",
        sphericity_trend("translational"), series_text("translational", SPHERICITY))
    add("16", "higher S_r: higher rotational energy (SH)", "rotational",
        sphericity_trend("rotational", -1.0), series_text("rotational", SPHERICITY))
    grow = [c.value("rotational", SPHERICITY[0], r) - c.value("rotational", SPHERICITY[-1], r) for r in rpms]
    add("16", "the S_r effect on rotational energy grows with rpm", "rotational", _min_step(grow),
        "E_r(0.95) - E_r(0.77) at 20/60/120 rpm: " + "/".join(_fmt(g) for g in grow))
    add("16", "N < 5: higher N, higher translational energy", "translational", degree_low("translational"),
        degree_text("translational"))
    add("16", "N < 5: higher N, lower rotational energy", "rotational", degree_low("rotational", -1.0),
        degree_text("rotational"))
    add("16", "energies flat in N above 5 (translational)", "translational", degree_flat("translational"), "",
        flat=True)

    add("17", f"force-PDF tail (P(F/<F> > {TAIL:g})) grows with rpm", "force_tail", per_shape_rise("force_tail"),
        "at 20/60/120 rpm: " + speed_text("force_tail", shapes))
    add("17", "force-PDF tail grows as S_r falls", "force_tail", sphericity_trend("force_tail"),
        series_text("force_tail", SPHERICITY))
    add("17", "force-PDF tail grows with N", "force_tail",
        _min_step([c.value("force_tail", s, MID, "degree") for s in DEGREE]), degree_text("force_tail"))
    return out


def write_report(out):
    out = Path(out)
    table = pd.read_csv(out / "results.csv")
    cases = Cases(case_measures(out, table))
    rows = trends(cases)
    frame = pd.DataFrame(rows)
    from shtools import atomic

    atomic.write_text(out / "trends.csv", frame.to_csv(index=False, float_format="%.6g"))
    from lsdem.study import combinations, load_study

    total = len(combinations(load_study(ROOT / "cases" / "paper_reduced" / "study.toml")))
    lines = [BEGIN, "", f"{len(cases.frame)} of the study's {total} cases finished.", "",
             "| Fig. | trend (the paper's) | verdict | effect | twin scatter | measured |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['figure']} | {r['trend']} | {r['verdict']} | {_fmt(r['effect'])} | "
                     f"{_fmt(r['twin_scatter'])} | {r['measured']} |")
    lines += ["", END]
    readme = out / "README.md"
    text = readme.read_text() if readme.exists() else f"# The reduced paper study\n\n{BEGIN}\n{END}\n"
    if BEGIN in text and END in text:
        text = text[:text.index(BEGIN)] + "\n".join(lines) + text[text.index(END) + len(END):]
    else:
        text += "\n" + "\n".join(lines) + "\n"
    atomic.write_text(readme, text)
    return frame


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "reproduction"), help="the study folder")
    args = parser.parse_args(argv)
    frame = write_report(args.out)
    counts = frame["verdict"].value_counts().to_dict()
    print(f"{len(frame)} trends: " + ", ".join(f"{v} {k}" for k, v in counts.items()))


if __name__ == "__main__":
    main()
