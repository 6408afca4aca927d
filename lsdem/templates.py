"""TemplateTable: the particle templates of a run as flat arrays for the kernels.

One grid and one node set per template, shared by every particle of that
shape (DESIGN.md §4b): a few hundred kB that stay in cache.
"""

from dataclasses import dataclass

import numpy as np

from .kernels import narrowphase


DIRECTION_BINS = 40
"""Fewest direction bins per template: a pair tests only the nodes of bins near the partner."""

NODES_PER_BIN = 3
"""Nodes per direction bin beyond DIRECTION_BINS bins: small bins make the per-pair bin
cache (``narrowphase.select_bins``) tight, at one phi sample per bin when it is chosen again."""


def bin_count(node_count):
    return max(DIRECTION_BINS, node_count // NODES_PER_BIN)


def lipschitz_bound(values, spacing):
    """A bound L on |grad phi| of the trilinear interpolant of a grid (m/m).

    In a cell, d phi/dx is a convex combination of the cell's four x-edge
    differences over the spacing, and likewise for y and z, so |grad phi| is at
    most the norm of the three largest edge slopes; L is its largest value over
    the cells. Then |phi(a) - phi(b)| <= L |a - b| for a and b in the grid, the
    bound ``narrowphase.select_bins`` relies on. For a signed-distance grid L is
    about 1 away from kinks and up to sqrt(3) at the medial axis.
    """
    v = np.asarray(values, dtype=float)
    slopes = []
    for axis in range(3):
        d = np.abs(np.diff(v, axis=axis)) / spacing
        others = [a for a in range(3) if a != axis]
        for a in others:  # the largest of each cell's four parallel edges
            lo = [slice(None)] * 3
            hi = [slice(None)] * 3
            lo[a], hi[a] = slice(None, -1), slice(1, None)
            d = np.maximum(d[tuple(lo)], d[tuple(hi)])
        slopes.append(d)
    # hypot: a diverged grid's huge slopes give a huge bound, not an overflow to inf
    return float(np.hypot(np.hypot(slopes[0], slopes[1]), slopes[2]).max())


def direction_bins(nodes, count=DIRECTION_BINS):
    """Group body-frame nodes (K, 3) by direction about the centroid.

    Axes are a Fibonacci set of `count` directions; each node joins the
    nearest axis. Returns (order (K,) the node permutation grouping bins,
    axis (b, 3) the non-empty bins' axes, angle (b, 3) each bin's largest
    node angle from its axis (rad) with its cosine and sine, counts (b,)).
    """
    k = np.arange(count) + 0.5
    z = 1.0 - 2.0 * k / count
    r = np.sqrt(1.0 - z * z)
    turn = np.pi * (3.0 - np.sqrt(5.0)) * k
    axes = np.stack([r * np.cos(turn), r * np.sin(turn), z], axis=1)
    directions = nodes / np.linalg.norm(nodes, axis=1, keepdims=True)
    owner = np.argmax(directions @ axes.T, axis=1)
    order = np.argsort(owner, kind="stable")
    used, counts = np.unique(owner, return_counts=True)
    counts = counts.astype(np.int64)
    # each bin's rows in index order (a stable sort), as directions[owner == b] picks them, without
    # a pass over every node per bin (K x B: seconds at 34,000 nodes)
    members = np.split(directions[order], np.cumsum(counts)[:-1])
    alpha = np.array([np.arccos(np.clip(rows @ axes[b], -1.0, 1.0)).max() for rows, b in zip(members, used)])
    alpha = np.minimum(alpha + 1e-9, np.pi)  # a hair wider: the test in the kernel must never drop a node
    return order, axes[used], np.stack([alpha, np.cos(alpha), np.sin(alpha)], axis=1), counts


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
    node_normals: np.ndarray    # (K, 3) outward unit normal at each node, body frame
    link: np.ndarray            # (T,) patch grouping distance, m
    bins: np.ndarray            # (T+1,) int64: template t's direction bins are bins[t] .. bins[t+1]-1
    bin_axis: np.ndarray        # (B, 3) unit axis of each bin, body frame
    bin_angle: np.ndarray       # (B, 3) alpha (largest node angle from the axis, rad), cos, sin
    bin_nodes: np.ndarray       # (B+1,) int64: bin b holds nodes bin_nodes[b] .. bin_nodes[b+1]-1
    node_source: np.ndarray     # (K,) int64: each node's index in its template's own node list
    bin_centre: np.ndarray      # (B, 3) mean of each bin's nodes, body frame, m
    bin_radius: np.ndarray      # (B,) largest distance of a bin's node from its centre, m
    lipschitz: np.ndarray       # (T,) bound on |grad phi| of the template's level set (1: exact sphere)

    @classmethod
    def from_templates(cls, templates):
        """Flatten a list of shtools ParticleTemplate objects."""
        grid_offset, dims, origins, spacing, values = [], [], [], [], []
        node_offset, nodes, areas, normals, links = [0], [], [], [], []
        bins, axes, angles, bin_nodes, sources = [0], [], [], [0], []
        centres, radii, lipschitz = [], [], []
        total = 0
        for template in templates:
            grid = template.grid
            grid_offset.append(total)
            dims.append(grid.shape)
            origins.append(grid.origin)
            spacing.append(grid.spacing)
            values.append(grid.values.ravel(order="C"))
            total += grid.values.size
            order, axis, angle, counts = direction_bins(template.nodes, bin_count(len(template.nodes)))
            grouped = template.nodes[order]
            nodes.append(grouped)  # grouped by bin so that each bin is one range
            for members in np.split(grouped, np.cumsum(counts)[:-1]):
                centre = members.mean(axis=0)
                centres.append(centre)
                # a hair wider, like the bin angles: the cull must never drop a node
                radii.append(np.linalg.norm(members - centre, axis=1).max() * (1.0 + 1e-9) + 1e-15)
            lipschitz.append(1.0 if template.is_sphere else lipschitz_bound(grid.values, grid.spacing))
            sources.append(order)
            areas.append(template.node_areas[order])
            normals.append(template.node_normals[order])
            axes.append(axis)
            angles.append(angle)
            bins.append(bins[-1] + len(axis))
            bin_nodes.extend(node_offset[-1] + np.cumsum(counts))
            node_offset.append(node_offset[-1] + len(template.nodes))
            # nodes are spread evenly: typical spacing h from the area per node;
            # 1.5 h joins neighbours but not patches a node row apart
            h = np.sqrt(2.0 * template.surface_area / (np.sqrt(3.0) * len(template.nodes)))
            links.append(narrowphase.LINK_SPACINGS * h)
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
            node_normals=np.ascontiguousarray(np.concatenate(normals)),
            link=np.array(links),
            bins=np.array(bins, dtype=np.int64),
            bin_axis=np.ascontiguousarray(np.concatenate(axes)),
            bin_angle=np.ascontiguousarray(np.concatenate(angles)),
            bin_nodes=np.array(bin_nodes, dtype=np.int64),
            node_source=np.concatenate(sources).astype(np.int64),
            bin_centre=np.ascontiguousarray(np.array(centres, dtype=float).reshape(-1, 3)),
            bin_radius=np.array(radii, dtype=float),
            lipschitz=np.array(lipschitz, dtype=float),
        )

    def kernel_arguments(self):
        return (self.is_sphere, self.radius, self.grid_offset, self.grid_dims, self.grid_origin,
                self.grid_spacing, self.grid_values, self.node_offset, self.nodes, self.node_normals, self.link,
                self.bins, self.bin_axis, self.bin_angle, self.bin_nodes, self.bin_centre, self.bin_radius,
                self.lipschitz)
