"""Off-screen pictures of a particle: surface, surface nodes, level-set slice (Figs. 2, 4, 5)."""

from pathlib import Path

import numpy as np

from .atomic import replacing
from .mesh import to_pyvista


def levelset_image(grid):
    """The level-set grid as a pyvista ImageData with point data 'phi' (m)."""
    import pyvista as pv

    image = pv.ImageData(dimensions=grid.shape, spacing=(grid.spacing,) * 3, origin=tuple(grid.origin))
    image.point_data["phi"] = grid.values.ravel(order="F")
    return image


def node_cloud(template):
    import pyvista as pv

    cloud = pv.PolyData(np.asarray(template.nodes))
    cloud.point_data["area"] = np.asarray(template.node_areas)
    cloud.point_data["normal"] = np.asarray(template.node_normals)
    return cloud


def render_template(template, path, window_size=(1500, 520)):
    """Write a PNG with three panels: the particle, its surface nodes (zero level
    set) and the |phi| of its level set on the mid-plane z = 0, as in Fig. 2."""
    import pyvista as pv
    import vtk

    vtk.vtkObject.GlobalWarningDisplayOff()  # no X server here: VTK falls back to off-screen GL and says so
    plotter = pv.Plotter(shape=(1, 3), off_screen=True, window_size=window_size, border=False)
    surface = to_pyvista(template.mesh())
    plotter.subplot(0, 0)
    plotter.add_text("spherical-harmonic particle", font_size=10)
    plotter.add_mesh(surface, color="#c8a26e", smooth_shading=True, specular=0.3)
    plotter.subplot(0, 1)
    plotter.add_text(f"zero level set: {len(template.nodes)} nodes", font_size=10)
    plotter.add_mesh(node_cloud(template), color="#1f4e9c", point_size=5, render_points_as_spheres=True)
    plotter.subplot(0, 2)
    plotter.add_text(f"level-set distance, grid {'x'.join(map(str, template.grid.shape))}", font_size=10)
    image = levelset_image(template.grid)
    image.point_data["distance (mm)"] = np.abs(image.point_data["phi"]) * 1e3
    plane = image.slice(normal="z", origin=(0.0, 0.0, 0.0))
    plotter.add_mesh(plane, scalars="distance (mm)", cmap="viridis", show_scalar_bar=True)
    contour = plane.contour([0.0], scalars="phi")
    if contour.n_points:
        plotter.add_mesh(contour, color="white", line_width=3)
    plotter.view_xy()
    for column in (0, 1):
        plotter.subplot(0, column)
        plotter.view_isometric()
    path = Path(path)
    try:
        with replacing(path, path.with_name(f".{path.stem}.tmp.png")) as tmp:
            plotter.screenshot(str(tmp))
    finally:
        plotter.close()
        if tmp.exists():
            tmp.unlink()
