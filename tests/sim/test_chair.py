"""The simulated chair controller and its in-process driver (§7.4, §8.4.4-8.4.5)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from spg.devices.chair_protocol import (
    Ack,
    ChairErrorCode,
    ChairRejected,
    ChairState,
    Done,
    Fail,
    Move,
    Nak,
    PositionQuery,
    PositionReport,
    Reset,
    StatusQuery,
    StatusReport,
    Stop,
    Zero,
)
from spg.devices.protocols import Chair
from spg.errors import DeviceFault, InputError
from spg.geometry.motion import PatientMotion
from spg.room.chair import ChairAxes, ChairGeometry, beam_from_patient, pose_error
from spg.sim.chair import ChairFault, ChairModel, SimulatedChair
from tests.conftest import FakeClock
from tests.room.test_chair import motion_between


def model(clock: FakeClock, **kwargs) -> ChairModel:
    kwargs.setdefault("speed_mm_s", 10.0)
    kwargs.setdefault("speed_deg_s", 2.0)
    return ChairModel(rng=np.random.default_rng(5), clock=clock, **kwargs)


def test_move_is_acknowledged_then_done_after_the_move_time(clock: FakeClock) -> None:
    """REQ-CHAIR-TIMING: all axes arrive together at the configured speed."""
    m = model(clock)
    assert m.handle(Move(1, (20.0, 0.0, 0.0), 0.0, 0.0)) == [Ack(1)]
    assert m.state is ChairState.MOVING
    clock.advance(1.0)
    assert m.poll() == []
    position = m.handle(PositionQuery(2))[0]
    assert isinstance(position, PositionReport)
    assert position.state is ChairState.MOVING
    assert position.axes.x_mm == pytest.approx(10.0)  # half-way
    clock.advance(1.0)
    (done,) = m.poll()
    assert isinstance(done, Done) and done.seq == 1
    assert done.axes == ChairAxes(x_mm=20.0)
    assert m.poll() == []  # reported once
    assert m.handle(StatusQuery(3)) == [StatusReport(3, ChairState.IDLE, 1)]


def test_rotation_time_uses_the_angular_speed(clock: FakeClock) -> None:
    m = model(clock)
    m.handle(Move(1, (0.0, 0.0, 0.0), 4.0, 0.0))
    clock.advance(1.99)
    assert m.poll() == []
    clock.advance(0.02)
    assert isinstance(m.poll()[0], Done)


def test_a_duplicate_move_is_never_executed_twice(clock: FakeClock) -> None:
    """REQ-CHAIR-SEQ: the chair refuses a sequence number it has already accepted."""
    m = model(clock, speed_mm_s=1e6)
    m.handle(Move(4, (1.0, 0.0, 0.0), 0.0, 0.0))
    clock.advance(0.1)
    m.poll()
    (nak,) = m.handle(Move(4, (1.0, 0.0, 0.0), 0.0, 0.0))
    assert isinstance(nak, Nak) and nak.code is ChairErrorCode.SEQ
    (nak,) = m.handle(Move(3, (1.0, 0.0, 0.0), 0.0, 0.0))
    assert nak.code is ChairErrorCode.SEQ
    assert m.axes == ChairAxes(x_mm=1.0)
    # Queries and STOP are never refused for their sequence number.
    assert isinstance(m.handle(PositionQuery(0))[0], PositionReport)


def test_busy_stop_and_reset(clock: FakeClock) -> None:
    """REQ-CHAIR-STOP: STOP halts at once and latches until RESET."""
    m = model(clock)
    m.handle(Move(1, (10.0, 0.0, 0.0), 0.0, 0.0))
    (busy,) = m.handle(Move(2, (1.0, 0.0, 0.0), 0.0, 0.0))
    assert isinstance(busy, Nak) and busy.code is ChairErrorCode.BUSY
    clock.advance(0.5)
    replies = m.handle(Stop(0))
    assert replies == [Ack(0), Fail(1, ChairErrorCode.STOPPED, "emergency stop")]
    assert m.state is ChairState.STOPPED
    assert m.axes.x_mm == pytest.approx(5.0)
    clock.advance(10.0)
    assert m.poll() == []
    assert m.axes.x_mm == pytest.approx(5.0)  # halted where it was
    (refused,) = m.handle(Move(3, (1.0, 0.0, 0.0), 0.0, 0.0))
    assert isinstance(refused, Nak) and refused.code is ChairErrorCode.STOPPED
    assert m.handle(Reset(4)) == [Ack(4)]
    assert m.state is ChairState.IDLE
    assert m.handle(Move(5, (1.0, 0.0, 0.0), 0.0, 0.0)) == [Ack(5)]


@pytest.mark.parametrize(
    ("message", "code", "text"),
    [
        (Move(1, (0.0, 900.0, 0.0), 0.0, 0.0), ChairErrorCode.LIMIT, "y_mm"),
        (Move(1, (0.0, 0.0, 0.0), 0.0, 0.0, 1.0), ChairErrorCode.NO_GAMMA, "beam axis"),
        (Move(1, (2500.0, 0.0, 0.0), 0.0, 0.0), ChairErrorCode.RANGE, "2000 mm"),
        (Move(1, (0.0, 0.0, 0.0), 400.0, 0.0), ChairErrorCode.RANGE, "360 deg"),
    ],
)
def test_rejected_moves_leave_the_chair_where_it_is(
    clock: FakeClock, message: Move, code: ChairErrorCode, text: str
) -> None:
    """REQ-CHAIR-REJECT"""
    m = model(clock)
    (nak,) = m.handle(message)
    assert isinstance(nak, Nak) and nak.code is code and text in nak.detail
    assert m.axes == ChairAxes() and m.state is ChairState.IDLE
    assert m.handle(StatusQuery(2)) == [StatusReport(2, ChairState.IDLE, 0)]


def test_gamma_is_executed_by_a_couch_with_a_roll_axis(clock: FakeClock) -> None:
    m = model(clock, geometry=ChairGeometry(has_roll_axis=True), speed_deg_s=1e6)
    assert m.handle(Move(1, (0.0, 0.0, 0.0), 0.0, 0.0, 2.0)) == [Ack(1)]
    clock.advance(0.01)
    (done,) = m.poll()
    assert isinstance(done, Done) and done.axes.roll_deg == pytest.approx(2.0)
    assert done.dropped_roll_deg == 0.0


def test_zero_drives_to_the_configured_zero(clock: FakeClock) -> None:
    """REQ-CHAIR-ZERO: the "zero" position is configurable (§8.3)."""
    zero = ChairAxes(x_mm=5.0, y_mm=-100.0, rotation_deg=10.0)
    m = model(clock, zero=zero, start=ChairAxes(z_mm=40.0), speed_mm_s=1e6, speed_deg_s=1e6)
    assert m.axes == ChairAxes(z_mm=40.0)
    m.handle(Zero(1))
    clock.advance(0.01)
    (done,) = m.poll()
    assert done.axes == zero


def test_zero_outside_the_limits_is_refused(clock: FakeClock) -> None:
    with pytest.raises(InputError, match="zero"):
        model(clock, zero=ChairAxes(x_mm=900.0))
    with pytest.raises(InputError, match="speed"):
        model(clock, speed_mm_s=0.0)


def test_drive_fault_aborts_half_way(clock: FakeClock) -> None:
    m = model(clock)
    m.inject(ChairFault.DRIVE)
    m.handle(Move(1, (10.0, 0.0, 0.0), 0.0, 0.0))
    clock.advance(0.6)
    (fail,) = m.poll()
    assert isinstance(fail, Fail) and fail.code is ChairErrorCode.DRIVE
    assert m.state is ChairState.STOPPED
    assert 0.0 < m.axes.x_mm < 10.0


def test_true_pose_differs_from_the_encoders_by_the_load_deformation(clock: FakeClock) -> None:
    """REQ-CHAIR-TRUTH: the simulator exposes where the patient really is."""
    m = model(clock)
    distance, angle = pose_error(m.beam_from_patient, m.nominal_beam_from_patient)
    assert 0.0 < distance <= 0.9 and angle <= 0.5
    points = np.array([[0.0, 0.0, 0.0], [30.0, 40.0, -50.0]])
    M = m.beam_from_patient
    np.testing.assert_allclose(m.true_patient_points(points), points @ M[:3, :3].T + M[:3, 3])
    unloaded = ChairModel(load_kg=0.0, clock=clock)
    np.testing.assert_allclose(unloaded.beam_from_patient, np.eye(4), atol=1e-15)
    with pytest.raises(InputError):
        m.true_patient_points(np.zeros((2, 2)))


def test_same_seed_same_truth(clock: FakeClock) -> None:
    poses = []
    for _ in range(2):
        m = model(clock, speed_mm_s=1e6, speed_deg_s=1e6)
        m.handle(Move(1, (3.0, -2.0, 1.0), 2.0, -1.0))
        clock.advance(0.01)
        m.poll()
        poses.append(m.beam_from_patient)
    np.testing.assert_array_equal(poses[0], poses[1])


def test_simulated_chair_is_a_chair(clock: FakeClock) -> None:
    chair = SimulatedChair(model(clock), sleep=clock.advance)
    assert isinstance(chair, Chair)
    result = chair.move(PatientMotion(np.array([4.0, 0.0, 0.0]), math.radians(1.0)))
    assert result.seq == 1
    assert chair.position() == result.axes
    assert chair.status().state is ChairState.IDLE
    assert chair.move_to_zero().axes == ChairAxes()
    with pytest.raises(ChairRejected, match="E_LIMIT") as info:
        chair.move(PatientMotion(np.array([0.0, 0.0, 600.0])))
    assert info.value.code is ChairErrorCode.LIMIT
    chair.stop()
    assert chair.status().state is ChairState.STOPPED
    with pytest.raises(ChairRejected, match="E_STOPPED"):
        chair.move(PatientMotion(np.array([1.0, 0.0, 0.0])))
    chair.reset()
    chair.move(PatientMotion(np.array([1.0, 0.0, 0.0])))
    chair.close()
    with pytest.raises(DeviceFault, match="closed"):
        chair.position()


def test_simulated_chair_reports_a_drive_fault(clock: FakeClock) -> None:
    chair = SimulatedChair(model(clock), sleep=clock.advance)
    chair.model.inject(ChairFault.DRIVE)
    with pytest.raises(ChairRejected, match=r"E_DRIVE.*RESET") as info:
        chair.move(PatientMotion(np.array([10.0, 0.0, 0.0])))
    assert info.value.code is ChairErrorCode.DRIVE


def test_simulated_chair_stops_a_move_that_takes_too_long(clock: FakeClock) -> None:
    chair = SimulatedChair(model(clock, speed_mm_s=0.1), sleep=clock.advance, move_timeout_s=5.0)
    with pytest.raises(DeviceFault, match="emergency stop sent"):
        chair.move(PatientMotion(np.array([10.0, 0.0, 0.0])))
    assert chair.model.state is ChairState.STOPPED


def test_positioning_through_the_simulated_chair_converges(clock: FakeClock) -> None:
    """REQ-CHAIR-ITERATE: measure, move, measure again — the second move lands much closer."""
    geometry = ChairGeometry(has_roll_axis=True)
    chair = SimulatedChair(
        model(clock, geometry=geometry, speed_mm_s=1e4, speed_deg_s=1e4), sleep=clock.advance
    )
    target = beam_from_patient(ChairAxes(12.0, -25.0, 8.0, 6.0, -8.0, 1.5), geometry)
    errors = []
    for _ in range(3):
        chair.move(motion_between(chair.beam_from_patient, target))
        errors.append(pose_error(chair.beam_from_patient, target)[0])
    assert errors[0] < 0.9
    assert errors[1] < errors[0] and errors[1] < 0.12
