"""TemplateTable: the particle templates of a run as flat arrays for the kernels.

One grid and one node set per template, shared by every particle of that
shape (DESIGN.md §4b): a few hundred kB that stay in cache.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TemplateTable:
    """Flat arrays over T templates (see the field comments for shapes and units)."""

    is_sphere: np.ndarray       # (T,) bool: exact spheres use analytic contacts
    radius: np.ndarray          # (T,) volume-equivalent radius, m
    bounding_radius: np.ndarray  # (T,) m
    volume: np.ndarray          # (T,) m^3
    principal_moments: np.ndarray  # (T, 3) m^5 per unit density
    grid_offset: np.ndarray     # (T,) int64 into grid_values
    grid_dims: np.ndarray       # (T, 3) int64
    grid_origin: np.ndarray     # (T, 3) m, body frame
    grid_spacing: np.ndarray    # (T,) m
    grid_values: np.ndarray     # (G,) phi in m, C order within each grid
    node_offset: np.ndarray     # (T+1,) int64 into nodes
    nodes: np.ndarray           # (K, 3) body-frame surface nodes, m
    node_areas: np.ndarray      # (K,) area share of each node, m^2
    link: np.ndarray            # (T,) patch grouping distance, m

    @classmethod
    def from_templates(cls, templates):
        """Flatten a list of shtools ParticleTemplate objects."""
        grid_offset, dims, origins, spacing, values = [], [], [], [], []
        node_offset, nodes, areas, links = [0], [], [], []
        total = 0
        for template in templates:
            grid = template.grid
            grid_offset.append(total)
            dims.append(grid.shape)
            origins.append(grid.origin)
            spacing.append(grid.spacing)
            values.append(grid.values.ravel(order="C"))
            total += grid.values.size
            nodes.append(template.nodes)
            areas.append(template.node_areas)
            node_offset.append(node_offset[-1] + len(template.nodes))
            # nodes are spread evenly: typical spacing h from the area per node;
            # 1.5 h joins neighbours but not patches a node row apart
            h = np.sqrt(2.0 * template.surface_area / (np.sqrt(3.0) * len(template.nodes)))
            links.append(1.5 * h)
        return cls(
            is_sphere=np.array([t.is_sphere for t in templates], dtype=np.bool_),
            radius=np.array([t.equivalent_radius for t in templates]),
            bounding_radius=np.array([t.bounding_radius for t in templates]),
            volume=np.array([t.volume for t in templates]),
            principal_moments=np.array([t.principal_moments for t in templates]),
            grid_offset=np.array(grid_offset, dtype=np.int64),
            grid_dims=np.array(dims, dtype=np.int64),
            grid_origin=np.array(origins, dtype=float),
            grid_spacing=np.array(spacing, dtype=float),
            grid_values=np.ascontiguousarray(np.concatenate(values)),
            node_offset=np.array(node_offset, dtype=np.int64),
            nodes=np.ascontiguousarray(np.concatenate(nodes)),
            node_areas=np.ascontiguousarray(np.concatenate(areas)),
            link=np.array(links),
        )

    def kernel_arguments(self):
        return (self.is_sphere, self.radius, self.grid_offset, self.grid_dims, self.grid_origin,
                self.grid_spacing, self.grid_values, self.node_offset, self.nodes, self.node_areas, self.link)
