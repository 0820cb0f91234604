"""The simulated room's state between commands: ``spg-sim-room.json`` beside the records.

A real chair stays where the last command left it; the simulated chair lives in each command's
process, so the command line keeps its resting place in this file (docs/WORKFLOW.md, "The
simulated room between commands").  The patient sits on the chair at the seed's seating, so the
chair's axes carry the patient's pose too.  The file is JSON::

    {"format": "spg-sim-room", "version": 1, "seed": 0, "room": "simulated room",
     "audit_seq": 41, "chair_axes": {"x_mm": …, …, "roll_deg": …},
     "repeat": [[…4 numbers…], …4 rows…]}

``audit_seq`` is the records' last audit entry when it was written: a database with fewer
entries (a new one) starts the simulated room afresh.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spg.errors import InputError
from spg.formats.text import read_json
from spg.geometry.validate import FloatArray
from spg.room.chair import ChairAxes

__all__ = ["SIM_STATE_FILE", "SimRoomState", "read_sim_state", "write_sim_state"]

#: The file's name, beside the SQLite records file (or in the current directory for a server).
SIM_STATE_FILE = "spg-sim-room.json"

_FORMAT = "spg-sim-room"
_VERSION = 1
_AXES = tuple(f.name for f in dataclasses.fields(ChairAxes))


@dataclass(frozen=True)
class SimRoomState:
    """The simulated room where the last command left it.

    Attributes
    ----------
    seed : int
        The simulated room's seed (another seed is another room: not restored).
    room : str
        The room's name (``room.toml`` ``[room] name``).
    audit_seq : int or None
        The records' last audit entry when written.
    chair_axes : ChairAxes
        The idle chair's axes, mm and degrees.
    repeat : (4, 4) ndarray
        The last move's repeatability error (a small rigid transform, mm).
    """

    seed: int
    room: str
    audit_seq: int | None
    chair_axes: ChairAxes
    repeat: FloatArray


def write_sim_state(path: str | Path, state: SimRoomState) -> None:
    """Write ``state`` atomically (a temporary file renamed over ``path``)."""
    path = Path(path)
    data = {
        "format": _FORMAT,
        "version": _VERSION,
        "seed": state.seed,
        "room": state.room,
        "audit_seq": state.audit_seq,
        "chair_axes": {a: float(getattr(state.chair_axes, a)) for a in _AXES},
        "repeat": np.asarray(state.repeat, dtype=float).tolist(),
    }
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _number(value: Any, source: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"must be a finite number, got {value!r}", source=source, field=key)
    return float(value)


def read_sim_state(path: str | Path) -> SimRoomState:
    """Read a state file written by :func:`write_sim_state`.

    Raises
    ------
    InputError
        Unreadable, another format or version, or a bad value (naming the key).
    """
    source = str(path)
    data = read_json(path)
    if not isinstance(data, dict) or data.get("format") != _FORMAT:
        raise InputError(f"not an {_FORMAT} file", source=source)
    if data.get("version") != _VERSION:
        raise InputError(f"version {data.get('version')!r}, expected {_VERSION}", source=source)
    seed = data.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise InputError(f"must be an integer, got {seed!r}", source=source, field="seed")
    room = data.get("room")
    if not isinstance(room, str):
        raise InputError(f"must be a string, got {room!r}", source=source, field="room")
    seq = data.get("audit_seq")
    if seq is not None and (isinstance(seq, bool) or not isinstance(seq, int)):
        raise InputError(f"must be an integer, got {seq!r}", source=source, field="audit_seq")
    axes = data.get("chair_axes")
    if not isinstance(axes, dict) or set(axes) != set(_AXES):
        raise InputError(f"must hold {', '.join(_AXES)}", source=source, field="chair_axes")
    chair = ChairAxes(**{a: _number(axes[a], source, f"chair_axes.{a}") for a in _AXES})
    rows = data.get("repeat")
    if not (
        isinstance(rows, list)
        and len(rows) == 4
        and all(isinstance(r, list) and len(r) == 4 for r in rows)
    ):
        raise InputError("must be a 4×4 list of numbers", source=source, field="repeat")
    repeat = np.array(
        [[_number(v, source, "repeat") for v in row] for row in rows], dtype=np.float64
    )
    return SimRoomState(seed, room, seq, chair, repeat)
