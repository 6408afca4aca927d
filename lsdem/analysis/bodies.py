"""The bodies of a run as drawn shapes: their template meshes and their sections by a plane.

A body k is template ``template[k]``'s body-frame mesh moved to its pose,
x_world = R(q_k) x_body + position_k, with q_k = (w, x, y, z) body -> world
(the trajectory's convention, DESIGN.md §3).  Exact spheres keep no mesh: their
section by the plane z = z_p is the circle of radius √(r² − (z_k − z_p)²).

The section of a meshed body is found in its own frame: the plane becomes
n·x = d with n = Rᵀ e_z and d = z_p − z_k, every template vertex gets its signed
distance, and each face whose corners lie on both sides yields one segment
between the points where two of its edges cross.  The segments are oriented
(from the edge the face's boundary crosses downwards to the one it crosses
upwards, so on a closed, consistently oriented mesh the next segment starts
where this one ends) and chained into closed loops.  Only bodies whose
bounding sphere meets the plane are cut.  Lengths m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BodyMesh", "load_body_meshes", "Section", "section_by_plane"]

DRAWING_LEVEL = 4
"""Icosphere level of the meshes drawn from a run's template files (2562 vertices, 5120 faces):
fine enough for the bumps of a degree-10 shape, coarse enough to cut thousands of bodies a frame."""

SPHERE_TOLERANCE = 1e-9
"""A mesh whose vertex distances from the centre agree to this fraction is an exact sphere."""

_CHUNK_BODIES = 256  # bodies cut at once: (bodies x vertices) distances stay a few MB


@dataclass(frozen=True)
class BodyMesh:
    """One template as drawn: a closed body-frame mesh, or an exact sphere.

    vertices (V, 3) float m, faces (T, 3) int (outward, consistently oriented);
    sphere : True for an exact sphere (the particle's radius then gives its size);
    bounding_radius : m, the largest vertex distance from the body origin.
    """

    vertices: np.ndarray
    faces: np.ndarray
    sphere: bool
    bounding_radius: float

    @classmethod
    def from_mesh(cls, vertices, faces):
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3 or not len(faces):
            raise ValueError(f"a body mesh is vertices (V, 3) and faces (T, 3), got {vertices.shape} and {faces.shape}")
        distance = np.linalg.norm(vertices, axis=1)
        bound = float(distance.max())
        sphere = bool(distance.max() - distance.min() <= SPHERE_TOLERANCE * bound)
        return cls(vertices, faces, sphere, bound)


def load_body_meshes(run_dir, records, level=DRAWING_LEVEL):
    """The drawn mesh of each trajectory template record, and notes on any fallback.

    A record whose ``file`` is in the run folder (lsdem's ``template_K.h5``) is
    re-meshed from its shape at icosphere ``level``; one without (runs parsed from
    LIGGGHTS or YADE), or whose file cannot be read or no longer matches the
    record's content hash, keeps the trajectory's own coarse drawing mesh.

    run_dir : the run folder; records : ``read_trajectory(...)["templates"]``.
    Returns (list of BodyMesh, list of str notes).
    """
    from pathlib import Path

    from shtools import template as templates
    from shtools.errors import ShapeError

    from ..write.trajectory import template_record

    meshes, notes = [], []
    for k, record in enumerate(records):
        vertices, faces = record["vertices"], record["faces"]
        name = record.get("file") or ""
        path = Path(run_dir) / name if name else None
        if path is not None and path.is_file():
            try:
                template = templates.load(path)
            except (ShapeError, OSError) as error:
                notes.append(f"template {k}: {path.name} unreadable ({error}); drawn with the trajectory's mesh")
            else:
                if template.content_hash != record.get("content_hash"):
                    notes.append(f"template {k}: {path.name} does not match the trajectory's content hash; "
                                 "drawn with the trajectory's mesh")
                elif not template.is_sphere:
                    _, _, vertices, faces, _ = template_record(template, level=level)
        meshes.append(BodyMesh.from_mesh(vertices, faces))
    return meshes, notes


def _edge_tables(faces):
    """(E, 2) unique undirected edges and (T, 3) the edge of each face side k -> k+1."""
    sides = np.stack([faces, np.roll(faces, -1, axis=1)], axis=-1).reshape(-1, 2)
    edges, side_edge = np.unique(np.sort(sides, axis=1), axis=0, return_inverse=True)
    return edges, side_edge.reshape(faces.shape)


@dataclass(frozen=True)
class Section:
    """The bodies' outlines in the plane z = z_p (world x-y, m).

    circles : (C, 4) rows (body, x, y, radius) of the exact spheres cut;
    loops : list of (body, (L, 2) closed polygon) of the meshed bodies cut, the
        outer loops counter-clockwise seen from +z (holes, if any, clockwise).
    """

    circles: np.ndarray
    loops: list

    @property
    def bodies(self):
        """Sorted indices of the bodies the plane cuts."""
        return np.unique(np.concatenate([self.circles[:, 0].astype(np.int64),
                                         np.array([k for k, _ in self.loops], dtype=np.int64)]))


def _chain(start_key, end_key):
    """Order segments into loops: segment i is followed by the one whose start key is i's end key.

    Returns (loop, rank): each segment's loop label (its smallest member) and its
    place along the loop from there, found by pointer doubling over all loops at
    once (log2 of the longest loop passes of array operations).
    """
    count = len(start_key)
    order = np.argsort(start_key, kind="stable")
    where = np.minimum(np.searchsorted(start_key[order], end_key), count - 1)
    following = order[where]
    if not np.array_equal(start_key[following], end_key):
        raise ValueError("a body mesh is not closed: its section does not close into loops")
    index = np.arange(count)
    # Each loop's label: the smallest index on it, spread along the loop by doubling.
    loop, jump, reach = index.copy(), following.copy(), 1
    while reach < count:  # after a pass, loop[i] is the smallest of the 2 reach segments from i on
        loop, jump, reach = np.minimum(loop, loop[jump]), jump[jump], 2 * reach
    # Cut each loop before its label and rank the segments by their distance to the cut.
    jump = np.where(following == loop, index, following)
    to_end = (jump != index).astype(np.int64)
    while True:
        ahead = jump[jump]
        if np.array_equal(ahead, jump):
            break
        to_end = to_end + to_end[jump]
        jump = ahead
    return loop, -to_end


def _cut_meshed(mesh, bodies, position, matrices, plane_z):
    """Loops (body, (L, 2)) of the meshed ``bodies`` (indices) cut by z = plane_z."""
    vertices, faces = mesh.vertices, mesh.faces
    edges, side_edge = _edge_tables(faces)
    centre = vertices[faces].mean(axis=1)                                     # (T, 3)
    reach = np.linalg.norm(vertices[faces] - centre[:, None, :], axis=2).max(axis=1)
    points, keys = [], []
    for lo in range(0, len(bodies), _CHUNK_BODIES):
        chunk = bodies[lo:lo + _CHUNK_BODIES]
        rot = matrices[chunk]                                                 # (B, 3, 3) body -> world
        normal = rot[:, 2, :]                                                 # Rᵀ e_z in the body frame
        level = plane_z - position[chunk, 2]                                  # the plane is normal·x = level
        # Only faces whose circumscribed ball meets the plane can cross it.
        near = np.abs(normal @ centre.T - level[:, None]) <= reach[None, :]   # (B, T)
        b, f = np.nonzero(near)
        if not len(b):
            continue
        corner_distance = np.einsum("kcj,kj->kc", vertices[faces[f]], normal[b]) - level[b, None]
        side_from = corner_distance > 0.0                                     # side k runs corner k -> k+1
        crossing = side_from.any(axis=1) & ~side_from.all(axis=1)
        b, f, side_from, corner_distance = b[crossing], f[crossing], side_from[crossing], corner_distance[crossing]
        side_to = np.roll(side_from, -1, axis=1)
        down = np.argmax(side_from & ~side_to, axis=1)
        up = np.argmax(~side_from & side_to, axis=1)
        e_down, e_up = side_edge[f, down], side_edge[f, up]
        # The polygon's corners are the down-crossings, in the order of the chained segments.
        rows = np.arange(len(f))
        si, sj = corner_distance[rows, down], corner_distance[rows, (down + 1) % 3]
        vi, vj = vertices[faces[f, down]], vertices[faces[f, (down + 1) % 3]]
        body_point = vi + (si / (si - sj))[:, None] * (vj - vi)
        points.append(np.einsum("kab,kb->ka", rot[b, :2, :], body_point) + position[chunk[b], :2])
        body = chunk[b].astype(np.int64)
        keys.append(np.column_stack([body * len(edges) + e_down, body * len(edges) + e_up]))
    if not points:
        return []
    points, keys = np.concatenate(points), np.concatenate(keys)
    loop, rank = _chain(keys[:, 0], keys[:, 1])
    order = np.lexsort((rank, loop))
    loop, points, body = loop[order], points[order], keys[order, 0] // len(edges)
    starts = np.flatnonzero(np.r_[True, loop[1:] != loop[:-1]])
    return [(int(body[a]), points[a:z]) for a, z in zip(starts, np.r_[starts[1:], len(loop)])]


def section_by_plane(position, quaternion, template, radius, meshes, plane_z=0.0):
    """The outlines of the bodies cut by the plane z = plane_z.

    position (N, 3) m; quaternion (N, 4) (w, x, y, z) body -> world; template (N,)
    int index into ``meshes`` (list of BodyMesh); radius (N,) m, the exact
    spheres' radii; plane_z m.  Returns a :class:`Section`.
    """
    from ..state import rotation_matrices

    pos = np.asarray(position, dtype=np.float64)
    n = len(pos)
    quat = np.asarray(quaternion, dtype=np.float64)
    tmpl = np.asarray(template, dtype=np.int64)
    rad = np.asarray(radius, dtype=np.float64)
    if pos.shape != (n, 3) or quat.shape != (n, 4) or tmpl.shape != (n,) or rad.shape != (n,):
        raise ValueError(f"position (N, 3), quaternion (N, 4), template (N,) and radius (N,) must agree, got "
                         f"{pos.shape}, {quat.shape}, {tmpl.shape}, {rad.shape}")
    if n and (tmpl.min() < 0 or tmpl.max() >= len(meshes)):
        raise ValueError(f"template indices must lie in [0, {len(meshes)})")
    offset = pos[:, 2] - float(plane_z)
    circles, loops = [], []
    matrices = None
    for k, mesh in enumerate(meshes):
        members = np.flatnonzero(tmpl == k)
        if mesh.sphere:
            cut = members[np.abs(offset[members]) < rad[members]]
            r = np.sqrt(rad[cut] ** 2 - offset[cut] ** 2)
            circles.append(np.column_stack([cut, pos[cut, 0], pos[cut, 1], r]))
            continue
        cut = members[np.abs(offset[members]) < mesh.bounding_radius]
        if len(cut):
            if matrices is None:
                matrices = rotation_matrices(quat)
            loops.extend(_cut_meshed(mesh, cut, pos, matrices, plane_z))
    circles = np.concatenate(circles) if circles else np.zeros((0, 4))
    return Section(circles, loops)
