"""The paper-style figures of a study, from OUT/results.csv and each case's metrics.json.

Fig. 11 (Lacey curves per rpm, one panel per shape), Fig. 12 (M_r against
sphericity / degree, one line per rpm), Fig. 13 (angle of repose), Fig. 14
(coordination number), Fig. 16 (mean translational and rotational kinetic
energy) and Fig. 17 (normal-force PDFs). A figure whose x variable does not
vary in the study is skipped (a sweep over rpm only gives the against-rpm
versions).
"""

import json
from pathlib import Path

import numpy as np

from .analysis.measures import mixing_curve

MEASURE_LABELS = {
    "mixing_rate": ("mixing_rate", "mixing rate $M_r$ (1/s)"),
    "repose_angle_deg": ("repose_angle", "dynamic angle of repose (deg)"),
    "mean_coordination_number": ("coordination_number", "average coordination number"),
    "start_coordination_number": ("coordination_number_start", "coordination number, start of rotation"),
    "end_coordination_number": ("coordination_number_end", "coordination number, end of rotation"),
    "mean_translational_energy": ("translational_energy", "mean translational kinetic energy (J)"),
    "mean_rotational_energy": ("rotational_energy", "mean rotational kinetic energy (J)"),
}
X_LABELS = {"sphericity": "sphericity $S_r$", "degree": "degree $N$", "rpm": "drum speed (rpm)"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path):
    """Write ``fig`` to ``path`` (PNG) atomically (shtools.atomic), close it, return the path."""
    from shtools import atomic  # here: the study reads its tables without the shape package's import

    path = Path(path)
    with atomic.replacing(path, prefix=f".{path.stem}.", suffix=".png") as tmp:
        fig.savefig(tmp, dpi=120, bbox_inches="tight", format="png")
    _pyplot().close(fig)
    return path


def _metrics(out, case_id):
    try:
        return json.loads((Path(out) / "runs" / case_id / "analysis" / "metrics.json").read_text())
    except (OSError, ValueError):
        return None


def study_figures(out, table, sweep_keys, subfolder=None):
    """Write OUT/figures/*.png (OUT/figures/SUBFOLDER/*.png: one series of the study); returns the paths."""
    plt = _pyplot()
    out = Path(out)
    figures = out / "figures" if subfolder is None else out / "figures" / subfolder
    figures.mkdir(parents=True, exist_ok=True)
    written = []
    if "status" not in table or table.empty:
        return written
    done = table[table["status"].isin(["completed", "done"])].copy()
    if done.empty:
        return written
    shapes = list(dict.fromkeys(done["shape"]))
    rpms = sorted(set(done["rpm"]))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    # Fig. 11: M(t) per rpm, one panel per shape, with the fitted Eq. (15) (M0 = 0, or the measured M0)
    fig, axes = plt.subplots(1, len(shapes), figsize=(4.2 * len(shapes), 3.4), squeeze=False, sharey=True)
    for ax, shape in zip(axes[0], shapes):
        for k, (_, row) in enumerate(done[done["shape"] == shape].sort_values("rpm").iterrows()):
            metrics = _metrics(out, row["case"])
            if metrics is None:
                continue
            t, m = np.array(metrics["lacey"]["time"]), np.array(metrics["lacey"]["M"], dtype=float)
            colour = colours[k % len(colours)]
            ax.plot(t, m, "o", ms=2.5, color=colour, label=f"{row['rpm']:g} rpm")
            rate, m0 = metrics.get("mixing_rate"), metrics.get("mixing_m0") or 0.0
            if rate:
                ts = np.linspace(0, t.max(), 200)
                ax.plot(ts, mixing_curve(ts, rate, m0), "-", color=colour, lw=1)
        ax.set_title(shape)
        ax.set_xlabel("rotation time (s)")
        ax.set_ylim(-0.1, 1.1)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("Lacey index M")
    written.append(_save(fig, figures / "lacey_curves.png"))

    for measure, (stem, ylabel) in MEASURE_LABELS.items():
        if measure not in done or done[measure].isna().all():
            continue
        for x in ("sphericity", "degree"):
            # against N only the SH particles (Fig. 12b): an exact sphere has no degree to compare
            rows = done[done["degree"] > 0] if x == "degree" else done
            if rows[x].nunique() < 2:
                continue
            fig, ax = plt.subplots(figsize=(4.6, 3.4))
            for k, rpm in enumerate(rpms):
                sub = rows[rows["rpm"] == rpm].sort_values(x)
                ax.plot(sub[x], sub[measure], "o-", color=colours[k % len(colours)], label=f"{rpm:g} rpm")
            ax.set_xlabel(X_LABELS[x])
            ax.set_ylabel(ylabel)
            ax.legend(fontsize=8)
            written.append(_save(fig, figures / f"{stem}_vs_{x}.png"))
        if len(rpms) >= 2:
            fig, ax = plt.subplots(figsize=(4.6, 3.4))
            for k, shape in enumerate(shapes):
                sub = done[done["shape"] == shape].sort_values("rpm")
                ax.plot(sub["rpm"], sub[measure], "o-", color=colours[k % len(colours)], label=shape)
            ax.set_xlabel(X_LABELS["rpm"])
            ax.set_ylabel(ylabel)
            ax.legend(fontsize=8)
            written.append(_save(fig, figures / f"{stem}_vs_rpm.png"))

    # Fig. 17: force PDFs
    fig, ax = plt.subplots(figsize=(4.8, 3.6))
    drawn = 0
    for k, (_, row) in enumerate(done.iterrows()):
        metrics = _metrics(out, row["case"])
        pdf = (metrics or {}).get("normal_force_pdf") or {}
        centres, density = np.array(pdf.get("bin_centres", [])), np.array(pdf.get("density", []))
        keep = density > 0
        if keep.any():
            ax.loglog(centres[keep], density[keep], "o-", ms=3, lw=1, color=colours[k % len(colours)],
                      label=f"{row['shape']}, {row['rpm']:g} rpm")
            drawn += 1
    if drawn:
        ax.set_xlabel(r"$F_n / \langle F_n \rangle$")
        ax.set_ylabel("PDF")
        ax.legend(fontsize=7)
        written.append(_save(fig, figures / "force_pdf.png"))
    else:
        plt.close(fig)
    return written
