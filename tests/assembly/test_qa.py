"""A configured room's QA capabilities from ``room.toml``'s ``[qa]`` (docs/QA.md)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from spg.assembly.qa import configured_qa_environment
from spg.config import load_config
from spg.errors import InputError
from spg.workflow.qa.environment import PlacedPhantom, QAUnavailable, RealTimeClock

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_the_phantom_plan_and_chair_speeds_make_the_placed_phantom_and_real_time_chair(
    tmp_path: Path,
) -> None:
    shutil.copy(EXAMPLES / "plan.txt", tmp_path / "phantom.txt")
    (tmp_path / "room.toml").write_text(
        '[qa]\nphantom_plan = "phantom.txt"\nphantom_target_diameter_mm = 8\n'
        "chair_speed_mm_s = 15\nchair_speed_deg_s = 2\n",
        encoding="utf-8",
    )
    env = configured_qa_environment(load_config(tmp_path / "room.toml"), 0.05)
    phantom = env.placed_phantom_for("static localisation")
    assert isinstance(phantom, PlacedPhantom) and phantom.target_diameter_mm == 8.0
    # Placed with its hidden target at the isocentre, its CT axes along the beam axes.
    at = phantom.true_beam_from_scan().apply(phantom.plan.tumour_scan[None])[0]
    np.testing.assert_allclose(at, 0.0, atol=1e-12)
    assert isinstance(env.chair_clock, RealTimeClock) and env.chair is not None
    assert (env.chair.speed_mm_s, env.chair.speed_deg_s) == (15.0, 2.0)
    assert not env.simulated and env.frame_interval_s == 0.05
    with pytest.raises(QAUnavailable, match="relay's own record"):
        env.witness_for("beam-hold-latency")


def test_without_the_keys_the_tests_name_what_is_missing(tmp_path: Path) -> None:
    (tmp_path / "room.toml").write_text("", encoding="utf-8")
    env = configured_qa_environment(load_config(tmp_path / "room.toml"), None)
    with pytest.raises(QAUnavailable, match=r"\[qa\] phantom_plan"):
        env.placed_phantom_for("static localisation")
    with pytest.raises(QAUnavailable, match="chair_speed_mm_s"):
        env.chair_for("dynamic-localisation")


def test_a_missing_phantom_plan_names_the_file(tmp_path: Path) -> None:
    (tmp_path / "room.toml").write_text('[qa]\nphantom_plan = "nope.txt"\n', encoding="utf-8")
    with pytest.raises(InputError, match=r"nope\.txt"):
        configured_qa_environment(load_config(tmp_path / "room.toml"), None)


def test_a_real_time_clock_waits_out_each_step() -> None:
    clock = RealTimeClock()
    t0 = clock.hold()
    t1 = clock.step(0.02)
    assert t1 - t0 >= 0.02


def test_the_qa_loop_runs_as_the_rooms_monitoring_table_asks(tmp_path: Path) -> None:
    # The beam-hold latency and the fault checks run the monitoring loop as a treatment does:
    # with the room's scheduling, not an unscheduled loop that CPU load stretches (the demo's
    # false hold at frame 1, docs/MONITORING.md "Real time").
    (tmp_path / "room.toml").write_text(
        '[monitoring]\nscheduling = "rr"\npriority = 7\n', encoding="utf-8"
    )
    env = configured_qa_environment(load_config(tmp_path / "room.toml"), None)
    request = env.realtime.scheduling
    assert request is not None and (request.policy, request.priority) == ("rr", 7)
