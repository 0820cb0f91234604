"""The control-frame file: one target a line, ``id X Y Z`` in the frame's local mm (§6.2).

The format is the point-file format of :mod:`spg.formats.points`; the ids must be 1-40 (the id
gives the face and so the normal, see :mod:`spg.room.control_frame`).
"""

from __future__ import annotations

from pathlib import Path

from spg.formats.points import read_points
from spg.geometry.frames import RigidTransform
from spg.room.control_frame import (
    CONTROL_TARGET_DIAMETER_MM,
    ControlFrame,
    control_frame_from_points,
    thesis_control_frame,
)

__all__ = ["read_control_frame"]


def read_control_frame(
    path: str | Path | None = None,
    *,
    beam_from_frame: RigidTransform | None = None,
    diameter_mm: float = CONTROL_TARGET_DIAMETER_MM,
) -> ControlFrame:
    """Read a control-frame file (the packaged 40-target frame by default) and place it.

    Parameters
    ----------
    path : str or Path, optional
        A point file ``id X Y Z`` (local mm); default the packaged 40-target frame.
    beam_from_frame : RigidTransform, optional
        Placement; default :func:`~spg.room.control_frame.nominal_mount`.
    diameter_mm : float
        Target diameter.

    Raises
    ------
    InputError
        For an unreadable file (naming the file and line) or a target id outside 1-40.
    """
    if path is None:
        return thesis_control_frame(beam_from_frame=beam_from_frame, diameter_mm=diameter_mm)
    table = read_points(path, 3)
    return control_frame_from_points(
        table.ids, table.values, beam_from_frame=beam_from_frame, diameter_mm=diameter_mm
    )
