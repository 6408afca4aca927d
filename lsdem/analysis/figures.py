"""PNG figures of a drum run (paper Figs. 9-17 styles).

Each function draws on its own ``matplotlib.figure.Figure`` rendered by the Agg
canvas, so nothing here touches pyplot's global state or needs a display, and
figures can be made from worker threads.  Every PNG is written atomically: saved
under a temporary name in the target folder, then moved into place with
``os.replace``, so a reader never sees a half-written file and a failed save
leaves no debris.

Units: lengths m, speeds m/s, time s; the caller chooses axis labels of series.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from matplotlib.ticker import MaxNLocator
from shtools import atomic

from .measures import VelocityField, mixing_curve, positive_scalar

__all__ = [
    "plot_snapshot",
    "plot_velocity_field",
    "plot_lacey",
    "plot_series",
    "plot_force_pdf",
    "plot_curves",
]

BLUE = (0.12, 0.30, 0.85)
RED = (0.85, 0.12, 0.12)
_DPI = 120
SPEED_COLORMAP = "viridis"
"""Perceptually uniform: equal steps in speed look like equal steps in colour, also in grey."""


def _new_figure(size=(6.0, 4.5)):
    # Constrained layout keeps axis labels and colour bars inside the canvas.
    fig = Figure(figsize=size, dpi=_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path):
    """Write ``fig`` to ``path`` (PNG) atomically; return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic.replacing(path, prefix=f".{path.stem}.", suffix=".png.tmp") as tmp:
        fig.savefig(tmp, format="png", dpi=_DPI)
    return path


def _drum_outline(ax, drum_radius):
    ax.add_patch(Circle((0.0, 0.0), drum_radius, fill=False, edgecolor="k", linewidth=1.2))
    pad = 1.05 * drum_radius
    ax.set_xlim(-pad, pad)
    ax.set_ylim(-pad, pad)
    ax.set_aspect("equal")
    # Default ticks of a 0.1 m drum crowd into each other on a square axis.
    ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
    ax.yaxis.set_major_locator(MaxNLocator(nbins=5))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _vector(name, value, n=None):
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array, got shape {arr.shape}")
    if n is not None and arr.size != n:
        raise ValueError(f"{name} must have length {n}, got {arr.size}")
    return arr


def plot_snapshot(position, species, radius, drum_radius, path, title="", quaternion=None, template=None,
                  meshes=None, plane_z=0.0):
    """Mixing pattern in the cross-section z = plane_z (Fig. 9 style).

    Each body the plane cuts is drawn as its section, blue for species 0 and red
    for species 1, inside the drum outline, with equal aspect: an exact sphere as
    the circle of radius √(r² − (z − plane_z)²), a meshed body as the outline of
    its mesh at its pose (:func:`lsdem.analysis.bodies.section_by_plane`).

    Parameters
    ----------
    position : (N, 3) float, m.
    species : (N,) int, 0 or 1.
    radius : (N,) float, m (the exact spheres' radii).
    drum_radius : float, m.
    path : str or Path of the PNG.
    title : str.
    quaternion : (N, 4) float (w, x, y, z) body -> world; identity when left out.
    template : (N,) int index into ``meshes``; all 0 when left out.
    meshes : list of :class:`lsdem.analysis.bodies.BodyMesh`; left out, every body
        is an exact sphere of its ``radius``.
    plane_z : float, m, the section plane (the drum's mid-plane is 0).

    Returns
    -------
    Path of the PNG.
    """
    from matplotlib.collections import PathCollection
    from matplotlib.path import Path as MplPath

    from .bodies import BodyMesh, section_by_plane

    pos = np.asarray(position, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] == 0:
        raise ValueError(f"position must have shape (N, 3) with N > 0, got {pos.shape}")
    n = pos.shape[0]
    sp = np.asarray(species)
    if sp.shape != (n,):
        raise ValueError(f"species must have shape ({n},), got {sp.shape}")
    if not np.all((sp == 0) | (sp == 1)):
        raise ValueError("species must be 0 (blue) or 1 (red)")
    r = _vector("radius", radius, n)
    R = positive_scalar("drum_radius", drum_radius)
    if meshes is None:  # exact spheres: a one-vertex stand-in mesh marks them
        meshes = [BodyMesh(np.zeros((1, 3)), np.zeros((1, 3), np.int64), True, 0.0)]
    quaternion = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)) if quaternion is None else quaternion
    template = np.zeros(n, np.int64) if template is None else template
    section = section_by_plane(pos, quaternion, template, r, meshes, plane_z)

    fig = _new_figure((5.5, 5.5))
    ax = fig.add_subplot()
    palette = np.array([BLUE, RED])
    circles = section.circles
    if len(circles):
        body = circles[:, 0].astype(np.int64)
        ax.add_collection(PatchCollection([Circle((x, y), rc) for x, y, rc in circles[:, 1:]],
                                          facecolors=palette[sp[body]], edgecolors="none", match_original=False))
    if section.loops:
        # One compound path per body: its loops are drawn together, so a hole stays open.
        by_body = {}
        for k, loop in section.loops:
            by_body.setdefault(k, []).append(loop)
        paths = []
        for loops in by_body.values():
            vertices = np.concatenate([np.vstack([loop, loop[:1]]) for loop in loops])
            codes = np.concatenate([[MplPath.MOVETO] + [MplPath.LINETO] * (len(loop) - 1) + [MplPath.CLOSEPOLY]
                                    for loop in loops])
            paths.append(MplPath(vertices, codes))
        colours = palette[sp[np.fromiter(by_body, dtype=np.int64)]]
        ax.add_collection(PathCollection(paths, facecolors=colours, edgecolors="none"))
    _drum_outline(ax, R)
    if title:
        ax.set_title(title)
    return _save(fig, path)


def plot_velocity_field(field: VelocityField, drum_radius, path, title=""):
    """Colour map of the binned mean speed (Fig. 10 style) with a colour bar in m/s.

    Empty bins (NaN) are left blank.

    Parameters
    ----------
    field : VelocityField from :func:`lsdem.analysis.measures.velocity_field`.
    drum_radius : float, m.
    path : str or Path of the PNG.
    title : str.

    Returns
    -------
    Path of the PNG.
    """
    speed = np.asarray(field.mean_speed, dtype=np.float64)
    xe = np.asarray(field.x_edges, dtype=np.float64)
    ye = np.asarray(field.y_edges, dtype=np.float64)
    if speed.shape != (xe.size - 1, ye.size - 1):
        raise ValueError(
            f"mean_speed shape {speed.shape} does not match the edges "
            f"({xe.size - 1}, {ye.size - 1})"
        )
    R = positive_scalar("drum_radius", drum_radius)
    fig = _new_figure((6.2, 5.2))
    ax = fig.add_subplot()
    # pcolormesh wants (ny, nx): rows follow y.
    mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(speed.T), cmap=SPEED_COLORMAP, shading="flat")
    fig.colorbar(mesh, ax=ax, label="mean speed (m/s)")
    _drum_outline(ax, R)
    # Square bins overlapping the wall would show speeds outside the drum.
    mesh.set_clip_path(Circle((0.0, 0.0), R, transform=ax.transData))
    if title:
        ax.set_title(title)
    return _save(fig, path)


def plot_lacey(time, M, path, M_r=None, t0=0.0, label=None, M0=0.0, residual=None):
    """Lacey index against time (Fig. 11 style), with the Eq. (15) fit when M_r is given.

    Parameters
    ----------
    time : (F,) float, s.
    M : (F,) float.
    path : str or Path of the PNG.
    M_r : float, 1/s, optional. Draws M = M0 + (1 − M0) erf(M_r (t − t0)) for t ≥ t0.
    t0 : float, s.
    label : str, optional legend label of the points.
    M0 : float, the fitted model's unmixed index (0: the paper's Eq. 15).
    residual : float, optional RMS of M − model, shown in the legend.

    Returns
    -------
    Path of the PNG.
    """
    t = _vector("time", time)
    m = _vector("M", M, t.size)
    fig = _new_figure()
    ax = fig.add_subplot()
    ax.plot(t, m, "o", markersize=3.5, label=label or "M(t)")
    if M_r is not None:
        rate, m0 = float(M_r), float(M0)
        tt = np.linspace(max(float(t0), float(np.nanmin(t))), float(np.nanmax(t)), 400)
        text = f"$M_r$ = {rate:.3g} 1/s" + ("" if residual is None else f", RMS {float(residual):.2g}")
        if m0 == 0.0:
            text = f"erf fit, {text}"
        else:
            text = f"$M_0$ + (1 − $M_0$) erf fit, $M_0$ = {m0:.2f}, {text}"
        ax.plot(tt, mixing_curve(tt, rate, m0, t0), "-", label=text)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("Lacey index M")
    ax.set_ylim(min(-0.05, float(np.nanmin(m)) - 0.05), max(1.1, float(np.nanmax(m)) + 0.05))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    return _save(fig, path)


def _save_labelled(fig, ax, path, xlabel, ylabel, title):
    """Axis labels, the title (if any), a light grid and the legend on ``ax``, then :func:`_save`."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


def _curve_dict(name, curves):
    if not isinstance(curves, dict) or not curves:
        raise ValueError(f"{name} must be a non-empty dict of label -> data")
    return curves


def plot_series(time, series, path, ylabel, title=""):
    """Line plot of several time series sharing one time axis.

    Parameters
    ----------
    time : (F,) float, s.
    series : dict label -> (F,) float (NaN gaps are left blank).
    path : str or Path of the PNG.
    ylabel : str, including the unit.
    title : str.

    Returns
    -------
    Path of the PNG.
    """
    t = _vector("time", time)
    _curve_dict("series", series)
    fig = _new_figure()
    ax = fig.add_subplot()
    for label, values in series.items():
        ax.plot(t, _vector(f"series[{label!r}]", values, t.size), "-", label=str(label))
    return _save_labelled(fig, ax, path, "time (s)", ylabel, title)


def plot_force_pdf(curves, path):
    """Log-log PDF of f/<f> (Fig. 17 style); one labelled curve per entry.

    Parameters
    ----------
    curves : dict label -> (centres (B,), density (B,)) from
        :func:`lsdem.analysis.measures.normal_force_pdf`; empty bins (density 0)
        are not drawn, a log axis cannot show them.
    path : str or Path of the PNG.

    Returns
    -------
    Path of the PNG.
    """
    _curve_dict("curves", curves)
    fig = _new_figure()
    ax = fig.add_subplot()
    for label, (centres, density) in curves.items():
        c = _vector(f"centres of {label!r}", centres)
        d = _vector(f"density of {label!r}", density, c.size)
        keep = (c > 0) & (d > 0)
        ax.loglog(c[keep], d[keep], "o-", markersize=3, label=str(label))
    ax.set_xlabel(r"$f_n / \langle f_n \rangle$")
    ax.set_ylabel("probability density")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return _save(fig, path)


def plot_curves(curves, path, xlabel, ylabel, title="", kind="line"):
    """Summary plot of several labelled (x, y) curves (e.g. M_r against sphericity).

    Parameters
    ----------
    curves : dict label -> (x (K,), y (K,)).
    path : str or Path of the PNG.
    xlabel, ylabel : str, including units.
    title : str.
    kind : "line" (lines with markers) or "marker" (markers only).

    Returns
    -------
    Path of the PNG.
    """
    if kind not in ("line", "marker"):
        raise ValueError(f'kind must be "line" or "marker", got {kind!r}')
    _curve_dict("curves", curves)
    fig = _new_figure()
    ax = fig.add_subplot()
    style = "o-" if kind == "line" else "o"
    for label, (x, y) in curves.items():
        xv = _vector(f"x of {label!r}", x)
        ax.plot(xv, _vector(f"y of {label!r}", y, xv.size), style, label=str(label))
    return _save_labelled(fig, ax, path, xlabel, ylabel, title)
