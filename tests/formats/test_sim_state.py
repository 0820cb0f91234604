"""The simulated room's state file: a round trip, and a damaged file named as such."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError
from spg.formats.sim_state import SimRoomState, read_sim_state, write_sim_state
from spg.room.chair import ChairAxes

finite = st.floats(-500, 500, allow_nan=False)


@settings(max_examples=25, deadline=None)
@given(
    axes=st.tuples(finite, finite, finite, finite, finite, finite),
    seq=st.none() | st.integers(0, 10**9),
)
def test_round_trip(tmp_path_factory: pytest.TempPathFactory, axes, seq) -> None:
    path = tmp_path_factory.mktemp("state") / "spg-sim-room.json"
    repeat = np.eye(4)
    repeat[:3, 3] = [0.001, -0.002, 0.003]
    state = SimRoomState(3, "room", seq, ChairAxes(*axes), repeat)
    back = read_sim_state(path) if write_sim_state(path, state) is None else None
    assert back is not None
    assert (back.seed, back.room, back.audit_seq, back.chair_axes) == (
        3,
        "room",
        seq,
        state.chair_axes,
    )
    np.testing.assert_array_equal(back.repeat, repeat)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        ({"format": "x"}, "not an spg-sim-room file"),
        ({"version": 2}, "version 2"),
        ({"seed": "0"}, "seed: must be an integer"),
        ({"chair_axes": {"x_mm": 1}}, "chair_axes: must hold"),
        ({"repeat": [[1, 0, 0, 0]]}, "repeat: must be a 4×4"),
    ],
)
def test_a_damaged_file_is_named(tmp_path: Path, edit: dict, match: str) -> None:
    path = tmp_path / "s.json"
    write_sim_state(path, SimRoomState(0, "r", 1, ChairAxes(), np.eye(4)))
    data = json.loads(path.read_text())
    data.update(edit)
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=match):
        read_sim_state(path)
