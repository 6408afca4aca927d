"""``lsdem reference compare RUN_A RUN_B [...] --out DIR``: the measures of runs side by side.

Each run's measures come from ``RUN/analysis/metrics.json`` (the contract of
lsdem.analysis.analyze: ``lacey`` {time, M}, ``mixing_rate``, ``mixing_rate_stderr``,
``repose_angle_deg``, ``coordination_number`` {time, value}, ``kinetic_energy`` {time,
translational, rotational}, ``mean_kinetic_energy``, ``normal_force_pdf`` {bin_centres,
density}); where it is missing, ``lsdem.analysis.analyze.analyze_run(run, window=None,
plots=False)`` writes it first. The first run is the reference; every other is compared
with it, measure by measure, with a verdict against the tolerances of
:data:`TOLERANCES`:

    repose angle            |difference| <= 2 deg
    Lacey curve             RMS difference over the common rotation times <= 0.05
    coordination number     window mean, relative difference <= 10 %
    mean kinetic energy     window mean of translational + rotational, relative <= 10 %

The mixing rate M_r and the normal-force PDF are shown with their differences but
have no verdict (M_r's fit is ill-conditioned on short runs; the PDF is compared by
eye on the overlay). Writes DIR/comparison.json, DIR/report.md and, unless asked not
to, overlay plots DIR/lacey.png, kinetic_energy.png, coordination.png, force_pdf.png.

``--twin RUN`` names a second run of the reference's own model, perturbed (a time step 1 %
shorter, say): a drum bed is chaotic, so how far the reference lies from its twin is how far
any run can be expected to lie from it by chance. Each row then shows that scatter and whether
the other run's difference is within it. The verdicts do not change: a difference inside the
scatter says the case cannot resolve the tolerance (measured: 200 ellipsoids, Lacey curves
0.059 RMS from their twin; 1500 spheres, 0.041), not that the runs agree.

:func:`judge_systematic` gives a verdict that chance does not flip: from the differences
between runs of the two models and between twins of one model, the part of the difference
the beds' own scatter does not explain, against the same tolerances (the reference tests'
verdict on the chaotic drum measures).
"""

import json
import math
from pathlib import Path

import numpy as np
from shtools import atomic

from .errors import ReferenceError
from .geometry import atomic_write

TOLERANCES = {"repose_angle_deg": 2.0, "lacey_rms": 0.05, "coordination_number": 0.10, "mean_kinetic_energy": 0.10}


def load_metrics(run_dir):
    """metrics.json of a run folder (computed by lsdem's analysis when missing)."""
    run_dir = Path(run_dir)
    path = run_dir / "analysis" / "metrics.json"
    if not run_dir.is_dir():
        raise ReferenceError(f"{run_dir}: no such run folder")
    if not path.exists():
        try:
            from lsdem.analysis.analyze import AnalysisError, analyze_run
        except ImportError as error:
            raise ReferenceError(f"{path}: missing, and lsdem's analysis is not available ({error})") from None
        try:
            return analyze_run(run_dir, window=None, plots=False)
        except AnalysisError as error:
            raise ReferenceError(str(error)) from None
    try:
        metrics = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        line = getattr(error, "lineno", None)
        raise ReferenceError(f"{path}{f':{line}' if line else ''}: not readable JSON ({error})") from None
    if not isinstance(metrics, dict):
        raise ReferenceError(f"{path}: expected a JSON object of measures")
    return metrics


def _series(metrics, key, fields, source):
    value = metrics.get(key)
    if value is None:
        return None
    if not isinstance(value, dict) or any(f not in value for f in fields):
        raise ReferenceError(f"{source}: key {key!r} must hold {', '.join(fields)}")
    arrays = [np.asarray(value[f], dtype=float) for f in fields]
    if len({a.shape for a in arrays}) != 1:
        raise ReferenceError(f"{source}: {key}.{fields[0]} and {key}.{fields[1]} differ in length")
    return arrays


def _coordination_mean(metrics, source):
    if metrics.get("mean_coordination_number") is not None:
        return float(metrics["mean_coordination_number"])
    series = _series(metrics, "coordination_number", ("time", "value"), source)
    if series is None or not len(series[0]):
        return None
    t, v = series
    return float(np.mean(v[t >= 0.5 * t[-1]]))  # the second half, as lsdem's default window


def _kinetic_mean(metrics, source):
    value = metrics.get("mean_kinetic_energy")
    if isinstance(value, dict):
        return float(value.get("translational", 0.0)) + float(value.get("rotational", 0.0))
    if isinstance(value, (int, float)):
        return float(value)
    series = _series(metrics, "kinetic_energy", ("time", "translational", "rotational"), source)
    if series is None or not len(series[0]):
        return None
    t, a, b = series
    keep = t >= 0.5 * t[-1]
    return float(np.mean(a[keep] + b[keep]))


def lacey_rms(reference, other):
    """RMS difference of two Lacey curves ((time, M) pairs) over their common times:
    the other curve is interpolated linearly at the reference's times in the overlap."""
    (t0, m0), (t1, m1) = reference, other
    if len(t0) < 2 or len(t1) < 2:
        return None
    keep = (t0 >= max(t0[0], t1[0])) & (t0 <= min(t0[-1], t1[-1]))
    if keep.sum() < 2:
        return None
    return float(np.sqrt(np.mean((np.interp(t0[keep], t1, m1) - m0[keep]) ** 2)))


def _relative(a, b):
    if a is None or b is None:
        return None
    scale = abs(a)
    return (b - a) / scale if scale > 0 else (0.0 if b == a else math.inf)


def compare_metrics(reference, other, sources=("A", "B")):
    """Measure-by-measure comparison of two metrics dicts; returns a list of rows
    {measure, reference, other, difference, relative, tolerance, passed}."""
    rows = []

    def row(measure, a, b, difference, relative, tolerance, passed, unit="", judged="difference"):
        # judged: the column the tolerance (or, without one, the reading) applies to
        rows.append({"measure": measure, "reference": a, "other": b, "difference": difference,
                     "relative": relative, "tolerance": tolerance, "passed": passed, "unit": unit,
                     "judged": judged})

    a, b = reference.get("repose_angle_deg"), other.get("repose_angle_deg")
    diff = None if a is None or b is None else float(b) - float(a)
    row("angle of repose", a, b, diff, _relative(a, b), TOLERANCES["repose_angle_deg"],
        None if diff is None else abs(diff) <= TOLERANCES["repose_angle_deg"], "deg")
    la = _series(reference, "lacey", ("time", "M"), sources[0])
    lb = _series(other, "lacey", ("time", "M"), sources[1])
    rms = lacey_rms(la, lb) if la is not None and lb is not None else None
    final = (None, None) if la is None or lb is None or not len(la[1]) or not len(lb[1]) else (float(la[1][-1]),
                                                                                               float(lb[1][-1]))
    row("Lacey curve (RMS)", final[0], final[1], rms, None, TOLERANCES["lacey_rms"],
        None if rms is None else rms <= TOLERANCES["lacey_rms"], "final M shown")
    a, b = reference.get("mixing_rate"), other.get("mixing_rate")
    row("mixing rate M_r", a, b, None if a is None or b is None else float(b) - float(a), _relative(a, b), None,
        None, "1/s", judged="relative")
    a, b = _coordination_mean(reference, sources[0]), _coordination_mean(other, sources[1])
    rel = _relative(a, b)
    row("coordination number", a, b, None if rel is None else b - a, rel, TOLERANCES["coordination_number"],
        None if rel is None else abs(rel) <= TOLERANCES["coordination_number"], judged="relative")
    a, b = _kinetic_mean(reference, sources[0]), _kinetic_mean(other, sources[1])
    rel = _relative(a, b)
    row("mean kinetic energy", a, b, None if rel is None else b - a, rel, TOLERANCES["mean_kinetic_energy"],
        None if rel is None else abs(rel) <= TOLERANCES["mean_kinetic_energy"], "J", judged="relative")
    pa = _series(reference, "normal_force_pdf", ("bin_centres", "density"), sources[0])
    pb = _series(other, "normal_force_pdf", ("bin_centres", "density"), sources[1])
    distance = None
    if pa is not None and pb is not None and len(pa[0]) > 1 and len(pb[0]) > 1:
        grid = pa[0]
        width = np.gradient(grid)
        distance = float(0.5 * np.sum(np.abs(np.interp(grid, pb[0], pb[1], left=0, right=0) - pa[1]) * width))
    row("normal force PDF (total variation)", None, None, distance, None, None, None, "f/<f>")
    return rows


def add_scatter(rows, twin_rows):
    """Add to each comparison row the reference's own scatter (the same measure between the
    reference and its twin, in the row's ``judged`` column, as a magnitude) and whether the
    row's difference is within it (None where either is missing). Returns the rows."""
    twin = {r["measure"]: r for r in twin_rows}
    for r in rows:
        basis = r["judged"]
        own = twin.get(r["measure"], {}).get(basis)
        r["scatter"] = None if own is None else abs(own)
        r["within_scatter"] = None if own is None or r[basis] is None else abs(r[basis]) <= abs(own)
    return rows


def systematic_difference(cross, within):
    """The part of a measure's difference between two models that the runs' scatter does not
    explain: sqrt(max(0, mean(cross^2) - mean(within^2))).

    cross : the measure's differences between runs of the two models (each in the row's
    ``judged`` column); within : its differences between twins, perturbed runs of one case.
    A drum bed is chaotic: a run is its model's behaviour plus noise of variance s^2, so
    E[cross^2] = D^2 + 2 s^2 and E[within^2] = 2 s^2 when the beds of both models scatter alike
    (measured for the ellipsoid drum: twins 0.059 RMS apart in lsdem, 0.051 in LIGGGHTS), and
    the estimate of D does not swing with the noise as a single difference does.
    """
    cross = np.abs(np.asarray(list(cross), dtype=float))
    within = np.abs(np.asarray(list(within), dtype=float))
    if not len(cross) or not len(within):
        raise ReferenceError("a systematic difference needs at least one cross and one twin difference")
    return float(np.sqrt(max(0.0, np.mean(cross ** 2) - np.mean(within ** 2))))


def judge_systematic(cross_rows, within_rows):
    """Per measure with a tolerance, its :func:`systematic_difference` against the tolerance.

    cross_rows : rows of :func:`compare_metrics` between runs of the two models (one list per
    pair); within_rows : the same between twins of one model. Returns {measure: {"cross",
    "within" (the judged differences), "systematic", "tolerance", "passed"}}; "systematic" and
    "passed" are None where some run gave no value for the measure (not judged, which is not a pass).
    """
    cross_rows, within_rows = list(cross_rows), list(within_rows)
    if not cross_rows or not within_rows:
        raise ReferenceError("judge_systematic needs at least one cross and one twin comparison")
    out = {}
    for row in cross_rows[0]:
        if row["tolerance"] is None:
            continue
        measure, basis = row["measure"], row["judged"]

        def values(tables):
            found = [next((r for r in rows if r["measure"] == measure), {}).get(basis) for rows in tables]
            return None if any(v is None for v in found) else found

        cross, within = values(cross_rows), values(within_rows)
        systematic = None if cross is None or within is None else systematic_difference(cross, within)
        out[measure] = {"cross": cross, "within": within, "systematic": systematic, "tolerance": row["tolerance"],
                        "passed": None if systematic is None else systematic <= row["tolerance"]}
    return out


def compare_runs(runs, out, labels=None, plots=True, twin=None):
    """Compare run folders (the first is the reference); write comparison.json, report.md and
    plots into ``out``. ``twin``: a perturbed second run of the reference (module docstring).
    Returns {"rows": {label: rows}, "passed": bool, "summary": str}."""
    runs = [Path(r) for r in runs]
    if len(runs) < 2:
        raise ReferenceError("compare needs at least two run folders")
    labels = list(labels) if labels else [_label(r) for r in runs]
    if len(labels) != len(runs):
        raise ReferenceError(f"--labels: {len(labels)} names for {len(runs)} runs")
    metrics = [load_metrics(r) for r in runs]
    twin_rows = None
    if twin is not None:
        twin = Path(twin)
        twin_rows = compare_metrics(metrics[0], load_metrics(twin), sources=(str(runs[0]), str(twin)))
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ReferenceError(f"--out {out}: cannot create the folder ({error.strerror or error})") from None
    table = {}
    for label, run, m in zip(labels[1:], runs[1:], metrics[1:]):
        table[label] = compare_metrics(metrics[0], m, sources=(str(runs[0]), str(run)))
        if twin_rows is not None:
            add_scatter(table[label], twin_rows)
    verdicts = [r["passed"] for rows in table.values() for r in rows if r["passed"] is not None]
    passed = bool(verdicts) and all(verdicts)
    record = {"reference": labels[0], "runs": {label: str(r) for label, r in zip(labels, runs)},
              "tolerances": TOLERANCES, "comparisons": table, "passed": passed}
    if twin is not None:
        record["twin"] = {"run": str(twin), "rows": twin_rows}
    atomic_write(out / "comparison.json", json.dumps(record, indent=2, default=_plain) + "\n")
    report = _report(labels, runs, table, passed, twin)
    atomic_write(out / "report.md", report)
    if plots:
        _plots(out, labels, metrics)
    failed = [f"{label}: {r['measure']}" for label, rows in table.items() for r in rows if r["passed"] is False]
    summary = (f"{out / 'report.md'}: " + ("all measures within tolerance" if passed else
                                          f"{len(failed)} out of tolerance ({'; '.join(failed)})" if failed else
                                          "no measure could be judged"))
    if twin is not None and failed:
        inside = sum(r["within_scatter"] is True for rows in table.values() for r in rows if r["passed"] is False)
        summary += f"; {inside} of them within the reference's own scatter (--twin {twin})"

    return {"rows": table, "passed": passed, "summary": summary}


def _plain(value):
    if isinstance(value, (np.generic,)):
        return value.item()
    raise TypeError(type(value).__name__)


def _label(run):
    try:
        prov = json.loads((run / "provenance.json").read_text())
        engine = prov.get("reference", {}).get("engine") or "lsdem"
    except (OSError, json.JSONDecodeError, AttributeError):
        engine = None
    return f"{engine}:{run.name}" if engine else run.name


def _fmt(value, unit=""):
    if value is None:
        return "–"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float) and math.isinf(value):
        return "inf"
    return f"{value:.4g}"


def _report(labels, runs, table, passed, twin=None):
    lines = [f"# Comparison against {labels[0]}", "",
             "Runs: " + ", ".join(f"**{label}** (`{run}`)" for label, run in zip(labels, runs)), "",
             f"Tolerances: repose {TOLERANCES['repose_angle_deg']} deg, Lacey RMS {TOLERANCES['lacey_rms']}, "
             f"coordination number and mean kinetic energy {TOLERANCES['coordination_number']:.0%} (relative).", ""]
    if twin is not None:
        lines += [f"Own scatter: the same measure between {labels[0]} and its perturbed twin `{twin}` (relative "
                  "where the tolerance is); a difference within it cannot be told from chance at this size. "
                  "The verdicts do not use it.", ""]
    extra = " own scatter | within it |" if twin is not None else ""
    for label, rows in table.items():
        lines += [f"## {label} vs {labels[0]}", "",
                  f"| measure | {labels[0]} | {label} | difference | relative | tolerance | verdict |{extra}",
                  "|---|---|---|---|---|---|---|" + ("---|---|" if twin is not None else "")]
        for r in rows:
            rel = "–" if r["relative"] is None else f"{r['relative']:+.1%}"
            verdict = {True: "pass", False: "**FAIL**", None: "–"}[r["passed"]]
            line = (f"| {r['measure']} ({r['unit']}) | {_fmt(r['reference'])} | {_fmt(r['other'])} | "
                    f"{_fmt(r['difference'])} | {rel} | {_fmt(r['tolerance'])} | {verdict} |").replace(" ()", "")
            if twin is not None:
                own = r["scatter"]
                if own is not None:
                    own = f"{own:.1%}" if r["judged"] == "relative" else _fmt(own)
                line += f" {own or '–'} | {({True: 'yes', False: 'no', None: '–'})[r['within_scatter']]} |"
            lines.append(line)
        lines.append("")
    lines += [f"Overall: {'all judged measures within tolerance' if passed else 'NOT all within tolerance'}.", "",
              "Plots: lacey.png, kinetic_energy.png, coordination.png, force_pdf.png (when written).", ""]
    return "\n".join(lines)


def _plots(out, labels, metrics):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def figure(name, draw, xlabel, ylabel):
        fig, ax = plt.subplots(figsize=(6, 4))
        for label, m in zip(labels, metrics):
            draw(ax, label, m)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.legend()
        fig.tight_layout()
        with atomic.replacing(out / name, out / f".{name}.tmp.png") as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)

    def lacey(ax, label, m):
        if m.get("lacey"):
            ax.plot(m["lacey"]["time"], m["lacey"]["M"], label=label)

    def energy(ax, label, m):
        ke = m.get("kinetic_energy")
        if ke:
            ax.plot(ke["time"], np.add(ke["translational"], ke["rotational"]), label=label)

    def coordination(ax, label, m):
        cn = m.get("coordination_number")
        if cn:
            ax.plot(cn["time"], cn["value"], label=label)

    def pdf(ax, label, m):
        p = m.get("normal_force_pdf")
        if p and len(p.get("bin_centres", [])):
            ax.semilogy(p["bin_centres"], np.maximum(p["density"], 1e-6), label=label)

    figure("lacey.png", lacey, "rotation time (s)", "Lacey index M")
    figure("kinetic_energy.png", energy, "rotation time (s)", "kinetic energy (J)")
    figure("coordination.png", coordination, "rotation time (s)", "coordination number")
    figure("force_pdf.png", pdf, "f / <f>", "PDF")
