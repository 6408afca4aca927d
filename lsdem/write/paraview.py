"""RUN/trajectory.pvd and RUN/paraview/frame_XXXXXX.vtp: the run as ParaView sees it.

Each frame is one binary VTP file drawing every particle with its shape: the
coarse body-frame mesh of its template, rotated by the particle's quaternion
and moved to its position. Points run particle by particle (particle p owns a
contiguous block of its template's vertex count), and so do cells. Points
are float32 (ample for drawing); cell data: ``species`` (int32), ``speed``
(m/s, float32) and ``particle`` (int32, the index p).

The PVD collection lists the frames with their times; it is rewritten
atomically after each frame's VTP file is in place, so ParaView never sees a
frame that is not fully written.
"""

import errno
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from shtools import atomic

from ..state import rotation_matrices
from . import faults
from .trajectory import mesh_arrays

FRAME_DIR = "paraview"
FRAME_NAME = "frame_{:06d}.vtp"
PVD_NAME = "trajectory.pvd"
_FRAME_PATTERN = re.compile(r"^frame_(\d{6,})\.vtp$")


def _mesh_fields(item):
    """(vertices, faces) from a pair, a trajectory template record, a dict or an object."""
    if isinstance(item, dict):
        return item["vertices"], item["faces"]
    if isinstance(item, (tuple, list)):
        if len(item) == 2:
            return item
        if len(item) in (4, 5):
            return item[2], item[3]
        raise ValueError(f"a template mesh is (vertices, faces), got {len(item)} items")
    return item.vertices, item.faces


class ParaviewWriter:
    """Write ParaView frames of a run into ``run_dir``.

    templates_meshes : per template index, its drawing mesh in the body frame:
        (vertices, faces), a trajectory template record (name, hash, vertices,
        faces[, file]), a dict with vertices/faces, or an object with
        ``.vertices``/``.faces``. Keep them coarse (icosphere level 1-2).
    resume : False starts afresh (earlier frame files and the PVD are
        removed); True keeps the frames the existing PVD lists and appends
        after them (call :meth:`truncate` to cut back to a checkpoint).
    """

    def __init__(self, run_dir, templates_meshes, resume=False, compression_level=1):
        self.run_dir = Path(run_dir)
        self.compression_level = compression_level
        self.frame_dir = self.run_dir / FRAME_DIR
        self.pvd_path = self.run_dir / PVD_NAME
        self.meshes = []
        for k, item in enumerate(templates_meshes):
            self.meshes.append(mesh_arrays(*_mesh_fields(item), f"template mesh {k}"))
        self.frame_dir.mkdir(parents=True, exist_ok=True)
        self.entries = []  # (frame index, time, relative file name)
        if resume:
            self.entries = read_pvd(self.pvd_path) if self.pvd_path.exists() else []
            self.next_frame = self.entries[-1][0] + 1 if self.entries else 0
        else:
            self._remove_frames(0)
            self.next_frame = 0
            self._write_pvd()

    @classmethod
    def open_existing(cls, run_dir, templates_meshes, keep_frames):
        """Reopen for a resumed run: keep frames 0 .. keep_frames-1, delete the rest."""
        writer = cls(run_dir, templates_meshes, resume=True)
        writer.truncate(keep_frames)
        return writer

    @property
    def frames(self):
        return len(self.entries)

    def polydata(self, state_or_position, quaternion=None, velocity=None, template=None, species=None):
        """The pyvista PolyData of one frame (see :meth:`append` for the arguments)."""
        return frame_polydata(self.meshes, state_or_position, quaternion, velocity, template, species)

    def append(self, time, state_or_position, quaternion=None, velocity=None, *, template, species):
        """Write the next frame and list it in the PVD.

        Pass either a ``State`` or the arrays position (N, 3), quaternion (N, 4)
        and velocity (N, 3); template (N,) and species (N,) are the particles'.
        Returns the frame's path.
        """
        mesh = self.polydata(state_or_position, quaternion, velocity, template, species)
        frame = self.next_frame
        name = FRAME_NAME.format(frame)
        path = self.frame_dir / name
        with atomic.replacing(path, self.frame_dir / f".{Path(name).stem}.tmp.vtp") as tmp:
            _write_vtp(mesh, tmp, self.compression_level)
            atomic.fsync_file(tmp)  # on disk before the PVD (fsynced) lists it
            faults.point("paraview.frame", tmp)
        faults.point("paraview.pvd", self.pvd_path)
        self.entries.append((frame, float(time), f"{FRAME_DIR}/{name}"))
        self.next_frame = frame + 1
        self._write_pvd()
        return path

    def truncate(self, keep_frames):
        """Keep frames 0 .. keep_frames-1: later VTP files are deleted and the PVD rewritten."""
        keep = int(keep_frames)
        if keep < 0:
            raise ValueError(f"keep_frames must be >= 0, got {keep_frames}")
        self.entries = [e for e in self.entries if e[0] < keep]
        self._write_pvd()  # first stop listing them, then delete them
        self._remove_frames(keep)
        self.next_frame = keep

    def _remove_frames(self, first):
        if not self.frame_dir.is_dir():
            return
        for item in self.frame_dir.iterdir():
            found = _FRAME_PATTERN.match(item.name)
            if (found and int(found.group(1)) >= first) or (item.name.startswith(".frame_") and item.name.endswith(".tmp.vtp")):
                item.unlink()

    def _write_pvd(self):
        atomic.write_text(self.pvd_path, format_pvd(self.entries))

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def frame_polydata(meshes, state_or_position, quaternion=None, velocity=None, template=None, species=None):
    """The pyvista PolyData of one frame: every particle's body-frame mesh at its pose.

    meshes : per template index, (vertices (V, 3), faces (T, 3)) in the body frame;
    the other arguments as :meth:`ParaviewWriter.append` takes them.
    """
    import pyvista as pv

    if quaternion is None:  # a State
        state = state_or_position
        position, quaternion, velocity = state.position, state.quaternion, state.velocity
    else:
        position = state_or_position
    position = np.asarray(position, dtype=np.float64)
    quaternion = np.asarray(quaternion, dtype=np.float64)
    velocity = np.asarray(velocity, dtype=np.float64)
    template = np.asarray(template, dtype=np.int64)
    species = np.asarray(species)
    n = len(position)
    for key, value, shape in (("position", position, (n, 3)), ("quaternion", quaternion, (n, 4)),
                              ("velocity", velocity, (n, 3)), ("template", template, (n,)),
                              ("species", species, (n,))):
        if value.shape != shape:
            raise ValueError(f"{key} has shape {value.shape}, expected {shape}")
    if n and (template.min() < 0 or template.max() >= len(meshes)):
        raise ValueError(f"template indices must lie in [0, {len(meshes)})")
    nv = np.array([len(v) for v, _ in meshes], dtype=np.int64)[template]
    nf = np.array([len(f) for _, f in meshes], dtype=np.int64)[template]
    point_start = np.concatenate([[0], np.cumsum(nv)])
    cell_start = np.concatenate([[0], np.cumsum(nf)])
    points = np.empty((point_start[-1], 3), dtype=np.float32)
    cells = np.empty((cell_start[-1], 4), dtype=np.int64)
    cells[:, 0] = 3
    matrices = rotation_matrices(quaternion)
    if n and np.all(template == template[0]):
        groups = [(int(template[0]), None)]  # one shape: every particle, blocks in order
    else:
        groups = [(k, np.flatnonzero(template == k)) for k in range(len(meshes))]
    for k, members in groups:
        vertices, faces = meshes[k]
        chosen = slice(None) if members is None else members
        world = np.matmul(vertices[None, :, :], matrices[chosen].transpose(0, 2, 1)) + position[chosen, None, :]
        corners = faces[None, :, :] + point_start[:-1][chosen, None, None]
        if members is None:
            points[:] = world.reshape(-1, 3)
            cells[:, 1:] = corners.reshape(-1, 3)
        elif len(members):
            rows = (point_start[members, None] + np.arange(len(vertices))).ravel()
            points[rows] = world.reshape(-1, 3)
            crow = (cell_start[members, None] + np.arange(len(faces))).ravel()
            cells[crow, 1:] = corners.reshape(-1, 3)
    mesh = pv.PolyData(points, cells.ravel())
    mesh.cell_data["species"] = np.repeat(species.astype(np.int32), nf)
    mesh.cell_data["speed"] = np.repeat(np.linalg.norm(velocity, axis=1).astype(np.float32), nf)
    mesh.cell_data["particle"] = np.repeat(np.arange(n, dtype=np.int32), nf)
    return mesh


def _write_vtp(mesh, path, level):
    """Binary VTP, raw appended data, zlib at ``level`` (1 is fast and nearly as small as 9)."""
    from vtkmodules.vtkIOCore import vtkZLibDataCompressor
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    writer = vtkXMLPolyDataWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(mesh)
    writer.SetDataModeToAppended()
    writer.EncodeAppendedDataOff()
    compressor = vtkZLibDataCompressor()
    compressor.SetCompressionLevel(int(level))
    writer.SetCompressor(compressor)
    from vtkmodules.vtkCommonCore import vtkObject
    from vtkmodules.vtkCommonMisc import vtkErrorCode

    shown = vtkObject.GetGlobalWarningDisplay()
    vtkObject.GlobalWarningDisplayOff()  # VTK's own multi-line report; the OSError below says it in one
    try:
        written = writer.Write()
    finally:
        vtkObject.SetGlobalWarningDisplay(shown)
    if written != 1 or writer.GetErrorCode():
        code = writer.GetErrorCode()
        if code == vtkErrorCode.OutOfDiskSpaceError:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        reason = vtkErrorCode.GetStringFromErrorCode(code) if code else "unknown error"
        raise OSError(errno.EIO, f"VTK could not write the frame ({reason})", str(path))


def format_pvd(entries):
    """The XML text of a PVD collection of (frame, time, relative file) entries."""
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for _, time, file in entries:
        lines.append(f'    <DataSet timestep="{float(time)!r}" group="" part="0" file="{file}"/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    return "\n".join(lines)


def read_pvd(path):
    """(frame, time, file) entries of a PVD written by :class:`ParaviewWriter`."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as error:
        raise ValueError(f"{path}: not a valid PVD file ({error})") from None
    if root.tag != "VTKFile" or root.get("type") != "Collection":
        raise ValueError(f"{path}: not a PVD collection")
    entries = []
    for item in root.iter("DataSet"):
        file = item.get("file", "")
        found = _FRAME_PATTERN.match(Path(file).name)
        if not found:
            raise ValueError(f"{path}: unexpected data set file {file!r}")
        entries.append((int(found.group(1)), float(item.get("timestep")), file))
    return entries
