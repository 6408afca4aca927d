"""The drum of a case as a closed triangle mesh (cylinder + two end discs), and STL output.

lsdem's drum is analytic: a cylinder r = R about z and two plates z = +-L/2
(lsdem.simulation.Walls.drum). The engines need triangles. The cylinder is cut
into ``segments`` facets around and rows along z of about the same edge length;
each end disc is triangulated in concentric rings (ring k has ~k/K of the
segments), never as a fan of slivers meeting at the centre (ENGINES.md: such a
fan is 5x slower in YADE and makes several contacts at the centre).

The polygon's vertices lie on the radius R_v = R sqrt((2 pi / n) / sin(2 pi / n))
so that the polygon's cross-section area equals pi R^2; the flats then sit
R_v cos(pi/n) from the axis, within R (1 - cos(pi/n)) / 2 of R. The default
segment count keeps that below 1 % of the smallest particle radius.
"""

import math
from pathlib import Path

import numpy as np
from shtools import atomic


def segments_for(radius, particle_radius, tolerance=0.01, least=48, most=720):
    """Segments around a drum of ``radius`` (m) keeping the flat-to-circle gap below
    ``tolerance`` particle radii."""
    # gap ~ R (pi/n)^2 / 4 for the area-equal polygon
    n = math.ceil(math.pi * math.sqrt(radius / (4.0 * tolerance * particle_radius)))
    return int(min(max(n, least), most))


def polygon_radius(radius, segments):
    """Vertex radius of the n-gon with the area of the circle of ``radius``."""
    a = 2.0 * math.pi / segments
    return radius * math.sqrt(a / math.sin(a))


def drum_mesh(radius, length, segments, ends=True):
    """(vertices (V, 3) m, faces (T, 3) int64) of the closed drum, normals pointing inwards.

    radius, length : the drum (axis z, centred at the origin, plates at z = +-L/2).
    segments : facets around the cylinder.
    ends : include the two end discs.
    """
    rv = polygon_radius(radius, segments)
    edge = 2.0 * math.pi * rv / segments
    rows = max(1, int(round(length / edge)))
    theta = 2.0 * math.pi * np.arange(segments) / segments
    zs = np.linspace(-0.5 * length, 0.5 * length, rows + 1)
    vertices = [np.stack([rv * np.cos(theta), rv * np.sin(theta), np.full(segments, z)], axis=1) for z in zs]
    vertices = np.concatenate(vertices)
    faces = []
    for k in range(rows):
        a = k * segments + np.arange(segments)
        b = k * segments + (np.arange(segments) + 1) % segments
        c, d = a + segments, b + segments
        # inward normals: (b - a) x (c - a) must point to -r
        faces.append(np.stack([a, c, b], axis=1))
        faces.append(np.stack([b, c, d], axis=1))
    faces = [np.concatenate(faces)]
    verts = [vertices]
    count = len(vertices)
    if ends:
        for side, z in ((-1, -0.5 * length), (1, 0.5 * length)):
            outer = (0 if side < 0 else rows * segments) + np.arange(segments)
            v, f = _disc(rv, z, segments, outer, count, inward=-side)
            verts.append(v)
            faces.append(f)
            count += len(v)
    vertices = np.concatenate(verts)
    faces = np.concatenate(faces).astype(np.int64)
    return vertices, faces


def _disc(rv, z, segments, outer_ids, offset, inward):
    """Rings of a disc at height z whose outer ring is the cylinder's vertices ``outer_ids``.
    Returns (new vertices, faces) with new vertex ids starting at ``offset``; the face
    normals point along ``inward`` * z (into the drum)."""
    edge = 2.0 * math.pi * rv / segments
    rings = max(1, int(round(rv / edge)))
    ring_ids = [np.array([offset])]
    points = [np.array([[0.0, 0.0, z]])]
    next_id = offset + 1
    for k in range(1, rings):
        n = max(6, int(round(segments * k / rings)))
        r = rv * k / rings
        phase = math.pi / n * (k % 2)
        t = phase + 2.0 * math.pi * np.arange(n) / n
        points.append(np.stack([r * np.cos(t), r * np.sin(t), np.full(n, z)], axis=1))
        ring_ids.append(next_id + np.arange(n))
        next_id += n
    ring_ids.append(np.asarray(outer_ids))
    vertices = np.concatenate(points)
    everything = {}
    for ids, pts in zip(ring_ids[:-1], points):
        for i, p in zip(ids, pts):
            everything[int(i)] = p
    # angles of each ring's vertices
    angles = []
    for k, ids in enumerate(ring_ids):
        if k == 0:
            angles.append(np.zeros(1))
        elif k == len(ring_ids) - 1:
            angles.append(2.0 * math.pi * np.arange(segments) / segments)
        else:
            pts = points[k]
            angles.append(np.mod(np.arctan2(pts[:, 1], pts[:, 0]), 2.0 * math.pi))
    faces = []
    for k in range(len(ring_ids) - 1):
        inner, outer = ring_ids[k], ring_ids[k + 1]
        if len(inner) == 1:
            for j in range(len(outer)):
                faces.append((inner[0], outer[j], outer[(j + 1) % len(outer)]))
            continue
        faces.extend(_zip_rings(inner, angles[k], outer, angles[k + 1]))
    faces = np.array(faces, dtype=np.int64)
    # orient: counter-clockwise about +z gives a +z normal
    if inward < 0:
        faces = faces[:, [0, 2, 1]]
    return vertices, faces


def _zip_rings(inner, a_in, outer, a_out):
    """Triangles between two closed rings (vertex ids sorted by angle), counter-clockwise."""
    oi = np.argsort(a_in)
    oo = np.argsort(a_out)
    inner, a_in = inner[oi], a_in[oi]
    outer, a_out = outer[oo], a_out[oo]
    # unwrap both rings from the same start angle
    start = a_out[0]
    a_in = np.mod(a_in - start, 2.0 * math.pi)
    shift = int(np.argmin(a_in))
    inner = np.roll(inner, -shift)
    a_in = np.roll(a_in, -shift)
    a_out = a_out - start
    i = j = 0
    n_in, n_out = len(inner), len(outer)
    faces = []
    while i < n_in or j < n_out:
        ai_next = a_in[i + 1] if i + 1 < n_in else 2.0 * math.pi + a_in[0]
        ao_next = a_out[j + 1] if j + 1 < n_out else 2.0 * math.pi
        if j < n_out and (i >= n_in or ao_next <= ai_next):
            faces.append((inner[i % n_in], outer[j % n_out], outer[(j + 1) % n_out]))
            j += 1
        else:
            faces.append((inner[i % n_in], outer[j % n_out], inner[(i + 1) % n_in]))
            i += 1
    return faces


def plane_mesh(axis, offset, sign, low, high, cell):
    """A rectangle of the plane x[axis] = offset spanning the box [low, high] (m) in the other two
    axes, cut into squares of about ``cell`` (m) as two triangles each, normals along ``sign``."""
    others = [a for a in range(3) if a != axis]
    counts = [max(1, min(50, int(math.ceil((high[a] - low[a]) / cell)))) for a in others]
    u = np.linspace(low[others[0]], high[others[0]], counts[0] + 1)
    w = np.linspace(low[others[1]], high[others[1]], counts[1] + 1)
    gu, gw = np.meshgrid(u, w, indexing="ij")
    vertices = np.zeros((gu.size, 3))
    vertices[:, others[0]] = gu.ravel()
    vertices[:, others[1]] = gw.ravel()
    vertices[:, axis] = offset
    faces = []
    stride = counts[1] + 1
    for a in range(counts[0]):
        for b in range(counts[1]):
            p, q, r, t = a * stride + b, (a + 1) * stride + b, (a + 1) * stride + b + 1, a * stride + b + 1
            faces += [(p, q, r), (p, r, t)]
    faces = np.array(faces, dtype=np.int64)
    normals = face_normals(vertices, faces)
    if normals[0, axis] * sign < 0:
        faces = faces[:, [0, 2, 1]]
    return vertices, faces


def face_normals(vertices, faces):
    """Unit normals (T, 3) of the faces (right-hand rule)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def write_stl(path, vertices, faces, name="drum"):
    """ASCII STL, written atomically (temp file + rename). Units as given (m)."""
    path = Path(path)
    normals = face_normals(vertices, faces)
    lines = [f"solid {name}"]
    for n, f in zip(normals, faces):
        lines.append(f"  facet normal {n[0]:.9e} {n[1]:.9e} {n[2]:.9e}")
        lines.append("    outer loop")
        for k in f:
            v = vertices[k]
            lines.append(f"      vertex {v[0]:.12e} {v[1]:.12e} {v[2]:.12e}")
        lines.append("    endloop")
        lines.append("  endfacet")
    lines.append(f"endsolid {name}")
    atomic_write(path, "\n".join(lines) + "\n")


def atomic_write(path, text):
    """Write a deck file's ``text`` atomically (shtools.atomic.write_text) as the decks are
    written: mode 0644 and no fsync (a deck lost to a power cut is written again)."""
    atomic.write_text(path, text, fsync=False, mode=0o644)
