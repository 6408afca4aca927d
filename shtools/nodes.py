"""Surface nodes: the zero level set as K points with their shares of the area.

Nodes are spread evenly by farthest-point sampling over the face centroids of
a fine mesh, then relaxed by a few Lloyd steps (each node moves to the area
centroid of the mesh patch nearest to it and is projected back onto the exact
surface). A node's area is the total area of the mesh faces nearest to it,
rescaled so that the shares sum to the exact (quadrature) surface area; the
solver divides contact quantities by these shares so forces do not grow with K.
"""

import numpy as np
from scipy.spatial import cKDTree

from . import kernels

DEFAULT_NODE_COUNT = 1000
LLOYD_STEPS = 3


def surface_nodes(vertices, faces, count, project, total_area=None, lloyd_steps=LLOYD_STEPS):
    """Evenly spread surface nodes of a closed mesh.

    vertices (V, 3), faces (F, 3): a fine mesh of the surface (body frame).
    count : number of nodes K (<= F).
    project : callable mapping points (M, 3) near the surface to the exact
        surface (e.g. radially onto r(theta, phi)).
    total_area : the exact area the shares must sum to; None keeps the mesh area.

    Returns positions (K, 3) and areas (K,), the areas summing to total_area.
    """
    triangles = vertices[faces]
    centres = triangles.mean(axis=1)
    face_areas = 0.5 * np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0],
                                               triangles[:, 2] - triangles[:, 0]), axis=1)
    if not 1 <= count <= len(faces):
        raise ValueError(f"node count must be between 1 and the {len(faces)} faces of the node mesh, got {count}")
    start = int(np.argmax(centres[:, 0]))
    chosen = kernels.farthest_point_sampling(np.ascontiguousarray(centres), count, start)
    nodes = project(centres[chosen])
    for _ in range(lloyd_steps):
        owner = cKDTree(nodes).query(centres)[1]
        weight = np.bincount(owner, weights=face_areas, minlength=count)
        moved = np.stack([np.bincount(owner, weights=face_areas * centres[:, a], minlength=count)
                          for a in range(3)], axis=1)
        keep = weight > 0
        nodes[keep] = project(moved[keep] / weight[keep, None])
    owner = cKDTree(nodes).query(centres)[1]
    areas = np.bincount(owner, weights=face_areas, minlength=count)
    if total_area is not None:
        areas *= total_area / areas.sum()
    return nodes, areas
