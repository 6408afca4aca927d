"""Run-folder writers (DESIGN.md §5): the layout every engine writes and the analysis reads.

trajectory : RUN/trajectory.h5 (TrajectoryWriter, read_trajectory)
paraview   : RUN/trajectory.pvd + RUN/paraview/frame_XXXXXX.vtp (ParaviewWriter)
table      : RUN/thermo.csv (ThermoWriter)
checkpoint : RUN/checkpoints/step_XXXXXXXXXX.h5 (save_checkpoint, latest_checkpoint, load_checkpoint, load_latest)
faults     : the LSDEM_FAULT hook the fault-injection tests use to kill, stall or fail a write at a
             named point (inert unless the variable is set)
"""

from .checkpoint import (CheckpointError, latest_checkpoint, list_checkpoints, load_checkpoint, load_latest,
                         save_checkpoint)
from .paraview import ParaviewWriter, read_pvd
from .table import COLUMNS as THERMO_COLUMNS, ThermoWriter
from .trajectory import TrajectoryError, TrajectoryWriter, frame_contacts, read_trajectory, template_record

__all__ = [
    "CheckpointError", "latest_checkpoint", "list_checkpoints", "load_checkpoint", "load_latest", "save_checkpoint",
    "ParaviewWriter", "read_pvd", "THERMO_COLUMNS", "ThermoWriter",
    "TrajectoryError", "TrajectoryWriter", "frame_contacts", "read_trajectory", "template_record",
]
