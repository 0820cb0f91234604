"""The simulated room keeps its chair, and so the seated patient, between commands (issue 11).

docs/WORKFLOW.md: the command line writes ``spg-sim-room.json`` beside the records; the next
stage on the same records puts the simulated chair back; a new database, another seed or
another room start afresh.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from spg.assembly.rooms import open_stage
from spg.config import load_config
from spg.formats.sim_state import SIM_STATE_FILE
from spg.geometry.motion import PatientMotion
from spg.room.chair import ChairAxes
from spg.sim.room import SimulatedRoom

ROOM = """
[room]
name = "state room"
[[cameras]]
name = "cam1"
station = 1
channel = 0
model = "thesis"
"""


@pytest.fixture
def config(tmp_path: Path):
    path = tmp_path / "room.toml"
    path.write_text(ROOM, encoding="utf-8")
    return load_config(path)


def _moved(config, db: Path, seed: int = 0) -> tuple[ChairAxes, tuple[float, float]]:
    with open_stage(config, db=db, seed=seed) as stage:
        assert not stage.notes
        stage.context.chair.move(PatientMotion(np.array([12.0, -30.0, 25.0]), alpha=0.05))
        stage.context.record_action("test: moved the chair")
        room = stage.room
        assert isinstance(room, SimulatedRoom)
        return room.chair_model.axes, room.true_alignment_error(room.plan.entry()[0])


def test_the_next_stage_finds_the_chair_and_patient_where_they_were(config, tmp_path) -> None:
    db = tmp_path / "records.sqlite"
    axes, error = _moved(config, db)
    assert axes != ChairAxes()
    assert (tmp_path / SIM_STATE_FILE).is_file()
    with open_stage(config, db=db) as stage:
        room = stage.room
        assert isinstance(room, SimulatedRoom)
        assert room.chair_model.axes == axes
        assert room.true_alignment_error(room.plan.entry()[0]) == pytest.approx(error, abs=1e-9)
        assert any("resumes where the last command left it" in n for n in stage.notes)


def test_a_new_database_another_seed_or_room_start_afresh(config, tmp_path) -> None:
    db = tmp_path / "records.sqlite"
    _moved(config, db)
    with open_stage(config, db=db, seed=1) as stage:  # another seed: another simulated room
        assert isinstance(stage.room, SimulatedRoom)
        assert stage.room.chair_model.axes == ChairAxes() and not stage.notes
    _moved(config, db)
    db.unlink()  # a fresh database: a new session of a new room
    with open_stage(config, db=db) as stage:
        assert isinstance(stage.room, SimulatedRoom)
        assert stage.room.chair_model.axes == ChairAxes() and not stage.notes


def test_a_damaged_state_file_is_a_note_and_a_fresh_start(config, tmp_path) -> None:
    db = tmp_path / "records.sqlite"
    _moved(config, db)
    (tmp_path / SIM_STATE_FILE).write_text("{not json")
    with open_stage(config, db=db) as stage:
        assert isinstance(stage.room, SimulatedRoom)
        assert stage.room.chair_model.axes == ChairAxes()
        assert any("starts afresh" in n and SIM_STATE_FILE in n for n in stage.notes)
