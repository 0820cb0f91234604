"""The simulated room's QA defects and capabilities, unit by unit (fake clocks, no rendering)."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import InputError
from spg.geometry.motion import PatientMotion
from spg.sim.chair import ChairModel
from spg.sim.qa import SimDefect, parse_defects
from spg.sim.relay import RelayModule
from spg.sim.room import _ScaledClock


def test_a_slow_relay_opens_late_and_records_when(clock):
    module = RelayModule(0.1, clock=clock, open_delay_s=0.15)
    module.command(True)
    clock.advance(0.05)
    module.command(False)
    assert module.read()  # still closed: the contact is slow
    clock.advance(0.149)
    assert module.contact()
    clock.advance(0.002)
    assert not module.read()
    assert module.opened_at() == [pytest.approx(1000.05 + 0.15)]


def test_a_healthy_relay_records_commanded_and_watchdog_openings(clock):
    module = RelayModule(0.1, clock=clock)
    module.command(True)
    module.command(False)
    module.command(True)
    clock.advance(0.2)  # no refresh: the watchdog opens it at its deadline
    assert module.opened_at() == [pytest.approx(1000.0), pytest.approx(1000.1)]
    with pytest.raises(InputError, match="open_delay_s"):
        RelayModule(0.1, open_delay_s=-1.0)


def test_an_overshooting_chair_runs_past_its_target_and_returns(clock):
    healthy = ChairModel(clock=clock, speed_mm_s=10.0)
    faulty = ChairModel(clock=clock, speed_mm_s=10.0, overshoot=0.3)
    move = PatientMotion(np.array([10.0, 0.0, 0.0]))
    from spg.devices.chair_protocol import Move, move_from_motion

    for model in (healthy, faulty):
        message = move_from_motion(1, move)
        assert isinstance(message, Move)
        model.handle(message)
    clock.advance(1.0)  # the nominal move time
    x0 = healthy.axes.x_mm
    assert faulty.axes.x_mm == pytest.approx(x0 + 3.0, abs=0.05)  # 30 % past the target
    clock.advance(0.6)
    assert faulty.axes.x_mm == pytest.approx(x0, abs=0.05)  # settled on the target
    with pytest.raises(InputError, match="overshoot"):
        ChairModel(overshoot=2.0)


def test_the_chair_clock_holds_steps_and_never_runs_back():
    c = _ScaledClock(50.0)
    held = c.hold()
    assert c() == held and c.step(0.04) == pytest.approx(held + 0.04)
    with pytest.raises(InputError, match="dt_s"):
        c.step(-1.0)
    c.release()
    assert c() >= held + 0.04
    with pytest.raises(InputError, match="not held"):
        c.step(0.1)


def test_defects_are_named_as_on_the_command_line():
    assert parse_defects(["camera-bump", "frame-latency"]) == (
        SimDefect.CAMERA_BUMP,
        SimDefect.FRAME_LATENCY,
    )
    with pytest.raises(InputError, match="unknown defect 'x' \\(known: camera-bump"):
        parse_defects(["x"])
