"""Progress of the long stage commands: one line per step when standard error is no terminal."""

from __future__ import annotations

import pytest

from spg.cli._progress import steps


def test_one_line_per_step_off_a_terminal(capsys: pytest.CaptureFixture[str]) -> None:
    with steps("calibrate-room") as step:
        step("calibrating cam1", 0, 4)
        step("cam1 accepted", 1, 4)
    out, err = capsys.readouterr()
    assert out == ""  # standard output keeps the report or the JSON
    assert err.splitlines() == [
        "calibrate-room: calibrating cam1 (0/4)",
        "calibrate-room: cam1 accepted (1/4)",
    ]
