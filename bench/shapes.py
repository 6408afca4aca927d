"""Time to build one particle template, and what the time goes into.

Usage: python bench/shapes.py [--repeats 3] [--cores 1]

Builds a template (default mesh level 5, distance mesh level 6, a ~40^3 grid,
1000 surface nodes) for an Ottawa-sand grain truncated at degree 10 and 30,
pinned to the given number of cores, and prints the best of the repeats with
a breakdown by stage. No reference engine builds templates from A_nm files,
so there is no engine figure beside these.
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def best_of(repeats, function):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return min(times), result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cores", type=int, default=1)
    parser.add_argument("--data", default=str(ROOT / "cases" / "shapes" / "vcctl"))
    args = parser.parse_args()
    os.sched_setaffinity(0, set(range(args.cores)))

    from shtools import levelset, massprops, mesh as meshes, nodes, template as templates
    from shtools.io import read_anm

    source = read_anm(Path(args.data) / "Ottawa-sand-anm-20001.dat", unit=1e-5)
    print(f"machine: {platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores visible, "
          f"pinned to {args.cores}; python {platform.python_version()}, numpy {np.__version__}")
    templates.build_template(source.truncated(4), diameter=4e-3)  # compile the kernels once
    for degree in (10, 30):
        shape = source.truncated(degree)
        props = massprops.quadrature_properties(shape)
        shape = shape.scaled(4e-3 / props.equivalent_diameter)
        extent = np.ptp(meshes.radial_mesh(shape, 5).vertices, axis=0).max()
        spacing = extent / (40 - 1 - 2 * levelset.MIN_PADDING)  # ~40 nodes along the longest axis
        total, template = best_of(args.repeats, lambda: templates.build_template(
            shape, spacing=spacing, node_count=1000))
        stages = {}
        stages["star check"], _ = best_of(args.repeats, shape.check_star_shaped)
        stages["quadrature properties"], props = best_of(args.repeats, lambda: massprops.quadrature_properties(shape))
        stages["meshes (levels 5 and 6)"], fine = best_of(
            args.repeats, lambda: (meshes.radial_mesh(shape, 5), meshes.radial_mesh(shape, 6))[1])
        body = templates._to_body(fine.vertices, props.centroid, props.principal_axes)
        axes = levelset.grid_axes(body.min(axis=0), body.max(axis=0), spacing)
        points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        stages["grid distance (libigl)"], _ = best_of(
            args.repeats, lambda: levelset.mesh_distance(points, body, np.asarray(fine.faces)))
        stages["grid sign (star test)"], _ = best_of(args.repeats, lambda: levelset.star_inside(
            shape, templates._to_shape_frame(points, props.centroid, props.principal_axes),
            shape.check_star_shaped()))
        project = templates._radial_projector(shape, props.centroid, props.principal_axes)
        stages["surface nodes"], _ = best_of(args.repeats, lambda: nodes.surface_nodes(
            body, np.asarray(fine.faces), 1000, project, props.surface_area))
        print(f"\ndegree {degree}: template in {total:.3f} s  (grid {'x'.join(map(str, template.grid.shape))} "
              f"= {template.grid.values.size} nodes, 1000 surface nodes, mesh {len(template.vertices)} vertices, "
              f"distance mesh {len(fine.vertices)} vertices)")
        for name, seconds in sorted(stages.items(), key=lambda kv: -kv[1]):
            print(f"  {name:<26} {seconds:.3f} s")


if __name__ == "__main__":
    main()
