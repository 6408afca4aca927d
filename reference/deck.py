"""What every deck folder holds besides the engine's own input, and how it is read back.

A deck folder (``lsdem reference deck CASE --engine E --model M --out DIR``)::

    DIR/deck.json        engine, model, schedule (dt, steps, frame interval), drum, the
                         parameter mapping, the file names; read by `run` and `parse`
    DIR/case.toml        the resolved case (every default and the seed filled in)
    DIR/particles.npz    lsdem's initial packing and per-particle constants: position0 (N, 3),
                         quaternion0 (N, 4), radius, mass (N,), inertia (N, 3), template (N,),
                         and a drawing mesh per template (template_<k>_vertices/_faces)
    DIR/in.liggghts | DIR/script.py, data files, drum.stl   the engine's input
    DIR/clump_<k>.txt    --model multisphere: the clump fitted to template k (shtools.multisphere,
                         K spheres in its principal frame; the fit figures are in deck.json's
                         "clumps" and in the engine input's header)
    DIR/dumps/           what the engine writes (parse reads it)
    DIR/*.log            what `run` stores

The schedule is lsdem's (lsdem.triggers.Schedule): settle_steps = round(settle / dt),
rotation_steps = round(duration / dt), a frame every round(frame_interval / dt) steps.
"""

import json
import math
from pathlib import Path

import numpy as np
from shtools import atomic

from . import geometry
from .errors import ReferenceError
from .geometry import atomic_write

FORMAT = "lsdem-reference-deck"
VERSION = 1
ENGINES = ("liggghts", "yade")
MODELS = ("sphere", "multisphere", "levelset")
DECK_FILE = "deck.json"


def schedule(case, dt):
    """lsdem's step counts for ``case`` at ``dt``: dict settle_steps, rotation_steps, frame_every."""
    from lsdem.triggers import Schedule

    s = Schedule(case, dt)
    return {"settle_steps": s.settle_steps, "rotation_steps": s.rotation_steps, "frame_every": s.frame_every}


def prepare_folder(out):
    """Create DIR and DIR/dumps; refuse a folder that already holds another deck's dumps."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ReferenceError(f"--out {out}: exists and is not a folder")
    try:
        (out / "dumps").mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ReferenceError(f"--out {out}: cannot create the folder ({error.strerror or error})") from None
    stale = [p for p in (out / "dumps").iterdir() if p.is_file()]
    if stale:
        raise ReferenceError(f"--out {out}: dumps/ already holds engine output ({stale[0].name}); "
                             "choose another folder or remove it")
    return out


def write_particles(path, packing, records):
    """particles.npz: the packing and the template drawing meshes (atomically)."""
    arrays = {"position0": packing.position, "quaternion0": packing.quaternion, "velocity0": packing.velocity,
              "angular_velocity0": packing.angular_velocity, "radius": packing.radius,
              "bounding_radius": packing.bounding_radius, "mass": packing.mass, "inertia": packing.inertia,
              "template": packing.template}
    names = []
    for k, (name, content_hash, vertices, faces, file) in enumerate(records):
        arrays[f"template_{k}_vertices"] = np.asarray(vertices, float)
        arrays[f"template_{k}_faces"] = np.asarray(faces, np.int64)
        names.append([name, content_hash, file])
    arrays["template_names"] = np.array(json.dumps(names))
    path = Path(path)
    with atomic.replacing(path, path.with_name(f".{path.name}.tmp.npz")) as tmp:
        np.savez(tmp, **arrays)


def read_particles(deck_dir):
    """(arrays dict, template records) from DIR/particles.npz."""
    path = Path(deck_dir) / "particles.npz"
    try:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as error:
        raise ReferenceError(f"{path}: cannot read the deck's particle file ({error})") from None
    names = json.loads(str(arrays.pop("template_names")))
    records = []
    for k, (name, content_hash, file) in enumerate(names):
        records.append((name, content_hash, arrays.pop(f"template_{k}_vertices"),
                        arrays.pop(f"template_{k}_faces"), file))
    return arrays, records


def write_deck_json(out, record):
    record = {"format": FORMAT, "version": VERSION, **record}
    atomic_write(Path(out) / DECK_FILE, json.dumps(record, indent=2, default=_plain) + "\n")


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def read_deck(deck_dir):
    """deck.json of a deck folder, checked; raises ReferenceError naming the file."""
    deck_dir = Path(deck_dir)
    path = deck_dir / DECK_FILE
    if not deck_dir.is_dir():
        raise ReferenceError(f"{deck_dir}: no such deck folder")
    if not path.is_file():
        raise ReferenceError(f"{path}: missing; {deck_dir} is not a deck folder (write one with `lsdem reference deck`)")
    try:
        record = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        line = getattr(error, "lineno", None)
        raise ReferenceError(f"{path}{f':{line}' if line else ''}: not a readable deck file ({error})") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise ReferenceError(f"{path}: format is {record.get('format') if isinstance(record, dict) else None!r}, "
                             f"expected {FORMAT!r}")
    if record.get("version") != VERSION:
        raise ReferenceError(f"{path}: deck version {record.get('version')!r}, this build reads {VERSION}")
    for key in ("engine", "model", "dt", "settle_steps", "rotation_steps", "frame_every", "n_particles", "files"):
        if key not in record:
            raise ReferenceError(f"{path}: key {key!r} missing")
    if record["engine"] not in ENGINES:
        raise ReferenceError(f"{path}: engine {record['engine']!r} is not one of {', '.join(ENGINES)}")
    return record


def drum_record(case, segments, polygon_radius):
    if case.drum is None:
        return None
    return {"radius": case.drum.radius, "length": case.drum.length, "rpm": case.drum.rpm,
            "omega": case.drum.omega, "segments": segments, "polygon_radius": polygon_radius}


def write_drum_mesh(case, path, r_min):
    """The case's drum as facets (reference.geometry.drum_mesh, segments fine enough for spheres
    of radius ``r_min`` m) written to the STL ``path``; returns its deck.json record
    (:func:`drum_record` and the triangle count), or None when the case has no drum."""
    if case.drum is None:
        return None
    segments = geometry.segments_for(case.drum.radius, r_min)
    vertices, faces = geometry.drum_mesh(case.drum.radius, case.drum.length, segments)
    geometry.write_stl(path, vertices, faces)
    drum = drum_record(case, segments, geometry.polygon_radius(case.drum.radius, segments))
    drum["triangles"] = int(len(faces))
    return drum


def axis_plane(wall, index):
    """(axis 0/1/2, offset m, sign +1/-1) of an axis-aligned plane wall; ReferenceError otherwise
    (both engines' cheap plane walls are axis-aligned)."""
    normal = np.asarray(wall.normal, float)
    axis = int(np.argmax(np.abs(normal)))
    if not math.isclose(abs(normal[axis]), 1.0, abs_tol=1e-12):
        raise ReferenceError(f"walls[{index}].normal = {list(wall.normal)}: only axis-aligned plane walls can be "
                             "written for the reference engines")
    return axis, float(wall.point[axis]), int(np.sign(normal[axis]))


def particle_extent(packing, case, margin_factor=4.0):
    """(low (3,), high (3,)) m of a simulation box around the particles and the drum."""
    r = float(packing.bounding_radius.max())
    if case.drum is not None:
        half = case.drum.radius * 1.05 + 2 * r
        low = np.array([-half, -half, -0.5 * case.drum.length - 2 * r])
        high = -low
    else:
        low = packing.position.min(axis=0) - margin_factor * r
        high = packing.position.max(axis=0) + margin_factor * r
        # leave room to move: the case's duration at the largest speed or the fall under gravity,
        # at least 10 and at most 200 bounding radii (the engines bin the whole box)
        speed = float(np.max(np.linalg.norm(packing.velocity, axis=1), initial=0.0))
        total = case.time.settle + case.time.duration
        g = float(np.linalg.norm(np.asarray(case.time.gravity, float)))
        reach = min(max(10 * r, 1.5 * speed * total, 0.5 * g * total ** 2), 200 * r)
        low -= reach
        high += reach
    for k, wall in enumerate(case.walls):
        axis, offset, sign = axis_plane(wall, k)
        if sign > 0:
            low[axis] = offset - 2 * r
        else:
            high[axis] = offset + 2 * r
    return low, high


# --------------------------------------------------------------------------
# multisphere (clump) decks
# --------------------------------------------------------------------------

CLUMP_DEFAULTS = {"spheres": 10, "method": "edt"}
CLUMP_METHODS = ("edt", "surface")
def fit_clumps(packing, out, spheres=CLUMP_DEFAULTS["spheres"], method=CLUMP_DEFAULTS["method"]):
    """Fit a clump of ``spheres`` spheres by ``method`` ("edt" or "surface") to every template
    of ``packing`` (its principal frame about the centroid); write DIR/clump_<k>.txt (shtools'
    clump file). Returns a list of dicts: file, clump (shtools Clump), centers, radii,
    density_scale, report (the fit figures)."""
    from shtools.multisphere import fit_clump, write_clump

    spheres = int(spheres)
    if spheres < 1:
        raise ReferenceError(f"--spheres {spheres}: expected an integer >= 1")
    if method not in CLUMP_METHODS:
        raise ReferenceError(f"--clump-method {method!r}: expected one of {', '.join(CLUMP_METHODS)}")
    fits = []
    for k, template in enumerate(packing.templates):
        try:
            clump = fit_clump(template, spheres, method=method)
        except ValueError as error:
            raise ReferenceError(f"template {k} ({getattr(template, 'name', '')}): clump fit failed ({error})") \
                from None
        name = f"clump_{k}.txt"
        write_clump(Path(out) / name, clump)
        report = {key: value for key, value in clump.report.items() if not isinstance(value, dict)}
        fits.append({"file": name, "clump": clump, "centers": np.asarray(clump.centers, float),
                     "radii": np.asarray(clump.radii, float), "density_scale": float(clump.density_scale),
                     "report": report})
    return fits


def clump_header(fits, comment="#"):
    """Deck header lines with each clump fit's figures."""
    lines = []
    for k, fit in enumerate(fits):
        r = fit["report"]
        lines.append(f"{comment} clump {k} ({fit['file']}): {len(fit['radii'])} spheres by {r.get('method')}, "
                     f"union volume error {r.get('volume_error', float('nan')):+.4f}, Dice "
                     f"{r.get('dice', float('nan')):.4f}, surface deviation mean/max "
                     f"{r.get('surface_deviation_mean', float('nan')):.4f}/{r.get('surface_deviation_max', float('nan')):.4f} D, "
                     f"inertia error {r.get('inertia_error', float('nan')):.4f}")
        lines.append(f"{comment}   density_scale {fit['density_scale']:.10g}: the clump material is that much denser "
                     "so that its mass is the particle's")
    return lines


def clump_record(fits):
    """The JSON-ready clump part of deck.json."""
    return [{"file": f["file"], "spheres": int(len(f["radii"])), "density_scale": f["density_scale"],
             "centers": f["centers"].tolist(), "radii": f["radii"].tolist(), "report": f["report"]} for f in fits]


def quaternion_to_matrix(q):
    """(N, 3, 3) rotation matrices (body -> world) of quaternions (N, 4) w x y z, normalised
    first (lsdem.state.rotation_matrices)."""
    from lsdem.state import rotation_matrices

    q = np.asarray(q, float)
    return rotation_matrices(q / np.linalg.norm(q, axis=-1, keepdims=True))


def matrix_to_quaternion(m):
    """Unit quaternion w x y z (w >= 0) of a rotation matrix (3, 3)."""
    m = np.asarray(m, float)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def kabsch_pose(body, world, previous, weight=1e-8):
    """(origin (3,), rotation (3, 3)) with world ~ origin + R @ body for member centres
    ``body`` (K, 3) and ``world`` (K, 3). ``previous`` (3, 3): the last pose, which picks the
    rotation a degenerate set (collinear centres: a spin about their line is not seen) leaves
    free; its pull is ``weight`` of the members' spread (no bias otherwise)."""
    cb, cw = body.mean(axis=0), world.mean(axis=0)
    a, b = body - cb, world - cw
    m = b.T @ a
    m = m + weight * max(float(np.sum(a * a)), 1e-300) * previous
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    r = u @ np.diag([1.0, 1.0, d]) @ vt
    return cw - r @ cb, r
