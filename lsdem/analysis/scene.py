"""A 3-D snapshot of one frame: every body's mesh at its pose, blue/red, rendered off screen.

VTK (through pyvista) renders without a display when the machine has a
headless OpenGL: EGL (Debian: ``libegl1 libegl-mesa0 libgl1-mesa-dri``) or
OSMesa (``libosmesa6``); the vtk wheel finds either at run time.  Without
one, VTK crashes the process that asks for a window, so the render runs in a
child process (``python -m lsdem.analysis.scene FRAME.npz OUT.png``); the
analysis reads its exit status and, when it failed, skips the figure with a
one-line message instead of failing.  The PNG is written under a temporary
name in the target folder and renamed into place.

Units: m.  The view looks at the drum from its +z end, tilted a little to show
depth; gravity (-y) points down the picture.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["OPENGL_HINT", "RENDER_TIMEOUT", "snapshot_3d"]

OPENGL_HINT = "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri, or libosmesa6"
"""How to give VTK a headless OpenGL on Debian/Ubuntu (EGL with Mesa's software driver, or OSMesa)."""
RENDER_TIMEOUT = 300.0
"""s a render may take (10,000 bodies of 320 triangles render in well under a minute in software)."""

_SIZE = (900, 900)


def snapshot_3d(path, position, quaternion, species, template, meshes, drum_radius, drum_length, title="",
                timeout=RENDER_TIMEOUT):
    """Render one frame's bodies in 3-D to the PNG ``path``.

    position (N, 3) m; quaternion (N, 4) (w, x, y, z) body -> world; species (N,)
    0/1; template (N,) index into ``meshes`` (per template, an object with body-
    frame ``vertices`` (V, 3) and ``faces`` (T, 3)); drum_radius, drum_length m.

    Returns (path, None) when written, or (None, message): one line saying why the
    figure was skipped (no pyvista, no headless OpenGL, a render that failed or
    took longer than ``timeout`` s).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, frame_file = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".npz", dir=path.parent)
    os.close(fd)
    fd, image = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp.png", dir=path.parent)  # VTK wants .png
    os.close(fd)
    arrays = {"position": np.asarray(position, np.float64), "quaternion": np.asarray(quaternion, np.float64),
              "species": np.asarray(species, np.int64), "template": np.asarray(template, np.int64),
              "drum": np.array([drum_radius, drum_length], np.float64), "title": np.array(title),
              "meshes": np.array(len(meshes))}
    for k, mesh in enumerate(meshes):
        arrays[f"vertices_{k}"] = np.asarray(mesh.vertices, np.float64)
        arrays[f"faces_{k}"] = np.asarray(mesh.faces, np.int64)
    try:
        np.savez(frame_file, **arrays)
        env = dict(os.environ, PYVISTA_OFF_SCREEN="true")
        try:
            done = subprocess.run([sys.executable, "-m", "lsdem.analysis.scene", frame_file, image],
                                  capture_output=True, text=True, timeout=timeout, env=env)
        except subprocess.TimeoutExpired:
            return None, f"3-D snapshot skipped: the render took longer than {timeout:g} s"
        if done.returncode == 0 and os.path.getsize(image) > 0:
            os.replace(image, path)
            return path, None
        return None, f"3-D snapshot skipped: {_reason(done)}"
    finally:
        for leftover in (frame_file, image):
            try:
                os.unlink(leftover)
            except FileNotFoundError:
                pass


def _reason(done):
    """One line on why the child failed."""
    said = [line.strip() for line in (done.stderr or "").splitlines() if line.strip()]
    ours = [line for line in said if line.startswith("scene: ")]
    if ours:
        return ours[-1][len("scene: "):]
    if done.returncode < 0:
        import signal

        try:
            name = signal.Signals(-done.returncode).name
        except ValueError:
            name = f"signal {-done.returncode}"
        return f"the renderer died ({name}): no headless OpenGL here ({OPENGL_HINT})"
    return f"the renderer exited {done.returncode}" + (f" ({said[-1][:200]})" if said else "")


def _render(frame_file, image):
    from matplotlib.colors import to_hex

    from ..write.paraview import frame_polydata
    from .figures import BLUE, RED

    with np.load(frame_file) as data:
        meshes = [(data[f"vertices_{k}"], data[f"faces_{k}"]) for k in range(int(data["meshes"]))]
        position, quaternion = data["position"], data["quaternion"]
        species, template = data["species"], data["template"]
        drum_radius, drum_length = (float(v) for v in data["drum"])
        title = str(data["title"])
    try:
        import pyvista as pv
    except ImportError:
        raise RuntimeError("pyvista is not installed (pip install pyvista)") from None

    bodies = frame_polydata(meshes, position, quaternion, np.zeros_like(position), template, species)
    plotter = pv.Plotter(off_screen=True, window_size=_SIZE)
    plotter.set_background("white")
    plotter.add_mesh(bodies, scalars="species", cmap=[to_hex(BLUE), to_hex(RED)], clim=(0, 1), show_scalar_bar=False,
                     categories=True)
    for z in (-0.5 * drum_length, 0.5 * drum_length):  # the drum's two rims
        plotter.add_mesh(pv.Polygon(center=(0.0, 0.0, z), radius=drum_radius, normal=(0, 0, 1), n_sides=180,
                                    fill=False), color="black", line_width=2)
    plotter.view_vector((0.3, 0.3, 1.0), viewup=(0.0, 1.0, 0.0))
    plotter.reset_camera()  # frames every actor: the bodies and both rims
    if title:
        plotter.add_text(title, font_size=10, color="black")
    plotter.screenshot(image)
    plotter.close()


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("scene: usage: python -m lsdem.analysis.scene FRAME.npz OUT.png", file=sys.stderr)
        return 2
    try:
        _render(*argv)
    except Exception as error:  # one line for the parent to quote
        print(f"scene: {type(error).__name__}: {error}".splitlines()[0], file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
