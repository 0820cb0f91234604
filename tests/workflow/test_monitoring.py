"""The §8.5 monitoring loop on the synthetic scene: every fault drops the permit, the permit is
raised only by the explicit request, every frame and permit change is recorded."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from spg.devices.frame_guard import GuardSettings
from spg.devices.interlock import HeartbeatInterlock
from spg.devices.protocols import PermitState
from spg.errors import DeviceFault, InputError, StageRefused
from spg.geometry import monitoring as monitoring_geometry
from spg.imaging import window_centring as monitoring_centring
from spg.sim.relay import RelayModule, SimulatedRelay
from spg.store import RecordStore
from spg.store.db import MonitoringEnd
from spg.workflow.monitoring.run import (
    Fault,
    MonitoringRecords,
    MonitoringSettings,
    monitor_session,
    run_monitoring,
)
from spg.workflow.session import Session
from tests.workflow.test_monitoring_scene import (
    ENTRY,
    INTERVAL_S,
    THRESHOLDS,
    TUMOUR,
    Script,
    SpyInterlock,
    make_cameras,
    reference,
    rig,
    rotation_about,
    shift,
    still,
    sway,
)

CAMERAS = make_cameras()


def run(motion=still, script=None, *, interlock=None, settings=None, guard=None, **kw):
    r, source = rig(motion, script, cameras=CAMERAS, guard=guard)
    il = interlock if interlock is not None else SpyInterlock()
    cfg = settings or MonitoringSettings(max_frames=30, frame_interval_s=INTERVAL_S)
    summary = run_monitoring(
        r,
        il,
        CAMERAS,
        reference(),
        THRESHOLDS,
        permit_reason="test: operator confirmed",
        settings=cfg,
        truth=source.truth,
        **kw,
    )
    return summary, il, source


def assert_dropped(summary, il, fault, frame):
    """The permit is off, was dropped in ``frame`` for ``fault``, and only requested once."""
    assert il.state is not PermitState.ON
    assert summary.fault is fault
    assert summary.beam_off_frame == frame
    assert il.calls.count("request") <= 1
    assert summary.end is (MonitoringEnd.MOVEMENT if fault.is_movement else MonitoringEnd.FAULT)
    assert summary.events[-1].kind == fault.value
    assert summary.permit_changes[-1].state is not PermitState.ON


# ------------------------------------------------------------------------------ healthy runs


def test_still_patient_runs_to_dose_complete():
    summary, il, _ = run()
    assert summary.end is MonitoringEnd.DOSE_COMPLETE
    assert summary.frames == 30 and summary.beam_on_frames == 30
    assert summary.fault is None and summary.beam_off_frame is None
    assert summary.false_holds == 0 and summary.movement_frame is None
    assert summary.monitored == tuple(f"R{k}" for k in range(1, 9))
    assert il.state is PermitState.OFF
    assert [c.state for c in summary.permit_changes] == [PermitState.ON, PermitState.OFF]
    assert summary.max_displacement_mm is not None and summary.max_displacement_mm < 0.3
    assert summary.max_true_error_mm is not None and summary.max_true_error_mm < 0.3
    assert 0 < summary.processing_ms_p50 <= summary.processing_ms_p99 <= summary.processing_ms_max
    assert np.all(summary.trace.permit_on)
    assert summary.figures()["frames"] == 30


def test_dose_by_beam_on_time():
    cfg = MonitoringSettings(beam_on_s=0.4, frame_interval_s=INTERVAL_S)
    summary, _, _ = run(settings=cfg)
    assert summary.end is MonitoringEnd.DOSE_COMPLETE
    assert summary.frames == 11  # permit on at frame 0, 0.4 s later is frame 10


def test_no_false_holds_under_sway():
    cfg = MonitoringSettings(max_frames=120, frame_interval_s=INTERVAL_S)
    summary, _, _ = run(sway(0.3, 50), settings=cfg)
    assert summary.end is MonitoringEnd.DOSE_COMPLETE
    assert summary.false_holds == 0


def test_operator_stop_from_another_thread():
    stop = threading.Event()
    calls = {"n": 0}

    def stopper() -> bool:
        calls["n"] += 1
        if calls["n"] == 6:
            threading.Thread(target=stop.set).start()
            stop.wait(1.0)
        return stop.is_set()

    summary, il, _ = run(stop=stopper, settings=MonitoringSettings())
    assert summary.end is MonitoringEnd.OPERATOR_STOP
    assert summary.frames == 5 and summary.beam_off_frame is None
    assert il.state is PermitState.OFF


# ------------------------------------------------------------------------------ movement holds


def test_moved_target_drops_the_permit_in_that_frame():
    summary, il, _ = run(shift(np.array([2.5, 0.0, 0.0]), start=10))
    assert_dropped(summary, il, Fault.TARGET_MOVED, 10)
    assert summary.movement_frame == 10
    assert "target R1 moved" in summary.reason and "tolerance 2 mm" in summary.reason
    assert summary.false_holds == 0


def test_movement_detected_within_one_frame_of_the_truth():
    # A 4 mm movement over 8 frames: the true displacement crosses 2 mm mid-ramp.
    summary, _, _ = run(shift(np.array([0.0, 3.0, 2.6]), start=5, ramp=8))
    assert summary.movement_frame is not None
    assert summary.reaction_frames <= 1
    assert summary.false_holds == 0  # never held before tolerance − noise


def test_one_target_moving_alone_is_named():
    # R5's image slides in camera 2 only (a target coming loose): 1.9 rows (≈ 1.7 mm along one
    # ray) spread over three rays stays within 2 mm; 5 rows does not.
    summary, _, _ = run(script=Script(offset_px={7: (1, 4, 0.0, 1.9)}))
    assert summary.end is MonitoringEnd.DOSE_COMPLETE
    summary, il, _ = run(script=Script(offset_px={7: (1, 4, 0.0, 5.0)}))
    assert_dropped(summary, il, Fault.TARGET_MOVED, 7)
    assert "target R5 moved" in summary.reason


def test_absent_target_drops_and_the_first_failure_in_processing_order_is_named():
    # All targets are evaluated in one vectorised pass; the decision is the one a loop over the
    # targets in processing order would take: R1 (first) vanishes from cam3 while R5 (later)
    # slides far beyond the tolerance in cam2 in the same frame, and R1 is named.
    summary, il, _ = run(script=Script(hide={4: (2, 0)}))  # R1 vanishes from cam3 at frame 4
    assert_dropped(summary, il, Fault.TARGET_ABSENT, 4)
    assert "target R1 in camera cam3" in summary.reason
    assert np.isnan(summary.trace.tumour_displacement_mm[-1])
    summary, il, _ = run(script=Script(hide={4: (2, 0)}, offset_px={4: (1, 4, 0.0, 9.0)}))
    assert_dropped(summary, il, Fault.TARGET_ABSENT, 4)
    assert "target R1 in camera cam3" in summary.reason
    assert np.isnan(summary.trace.max_displacement_mm[-1])  # nothing before R1


def test_target_leaving_its_window_is_held_at_the_edge():
    ray = (0, 3)
    script = Script(offset_px={3: (*ray, 6.0, 0.0)})
    summary, il, _ = run(script=script)
    assert_dropped(summary, il, Fault.TARGET_AT_EDGE, 3)
    assert "R4 in camera cam1" in summary.reason


def test_tumour_moved_while_targets_stay_within_tolerance():
    # 1.7° about the x axis through the targets' centroid: targets ≤ 1.5 mm, tumour 2.4 mm.
    centroid = np.mean(reference().targets_beam_mm, axis=0)
    summary, il, source = run(rotation_about(centroid, np.array([1.7, 0.0, 0.0]), start=6))
    assert_dropped(summary, il, Fault.TUMOUR_MOVED, 6)
    true = source.truth(6)
    assert true[:8].max() < 2.0 < true[8]
    assert "tumour point moved" in summary.reason


def test_entry_moved_while_targets_and_tumour_stay():
    # About the axis through the tumour and the targets' centroid: the tumour stays put.
    centroid = np.mean(reference().targets_beam_mm, axis=0)
    axis = (centroid - TUMOUR) / np.linalg.norm(centroid - TUMOUR)
    summary, il, source = run(rotation_about(TUMOUR, 1.2 * axis, start=6))
    assert_dropped(summary, il, Fault.ENTRY_MOVED, 6)
    true = source.truth(6)
    assert true[:9].max() < 2.0 < true[9]
    assert np.linalg.norm(ENTRY - TUMOUR) > 100


# ------------------------------------------------------------------------------ frame faults


@pytest.mark.parametrize(
    ("script", "kind"),
    [
        (Script(drop=frozenset({5})), "dropped"),
        (Script(freeze=frozenset({6})), "repeats the image"),
        (Script(duplicate=frozenset({6})), "delivered twice"),
        (Script(desync=frozenset({6})), "out of sync"),
    ],
    ids=["drop", "freeze", "duplicate", "desync"],
)
def test_frame_faults_from_the_guard_drop_the_permit(script, kind):
    summary, il, _ = run(script=script)
    assert_dropped(summary, il, Fault.FRAME_FAULT, 6)
    assert kind in summary.reason
    assert summary.frames == 6  # the faulty grab never became a frame


def test_late_frame_drops_the_permit():
    # Two frame intervals of silence between frames 8 and 9 (the guard without an interval).
    summary, il, _ = run(script=Script(gap_s={9: 2 * INTERVAL_S}))
    assert_dropped(summary, il, Fault.LATE_FRAME, 9)
    assert "after the previous one" in summary.reason


def test_old_frame_on_the_frame_clock_is_late():
    clock = {"now": 0.0}

    def frame_clock() -> float:
        clock["now"] += INTERVAL_S
        return clock["now"] + (0.5 if clock["now"] > 0.3 else 0.0)

    cfg = MonitoringSettings(max_frames=30, max_frame_age_s=0.1)
    summary, il, _ = run(settings=cfg, frame_clock=frame_clock)
    assert summary.fault is Fault.LATE_FRAME and "ms old" in summary.reason
    assert il.state is not PermitState.ON


def test_rig_exception_of_any_kind_drops_the_permit():
    class Broken:
        cameras = ("cam1", "cam2", "cam3")

        def __init__(self) -> None:
            self.inner, _ = rig(cameras=CAMERAS)
            self.n = 0

        def grab(self):
            self.n += 1
            if self.n == 4:
                raise ZeroDivisionError("driver bug")
            return self.inner.grab()

        def close(self) -> None:
            pass

    il = SpyInterlock()
    summary = run_monitoring(
        Broken(),
        il,
        CAMERAS,
        reference(),
        THRESHOLDS,
        permit_reason="test",
        settings=MonitoringSettings(max_frames=30),
    )
    assert_dropped(summary, il, Fault.EXCEPTION, 3)
    assert "ZeroDivisionError: driver bug" in summary.reason


# ------------------------------------------------------------------------------ exceptions


@pytest.mark.parametrize(
    ("owner", "name"),
    [
        (monitoring_centring.WindowCentring, "compute"),
        (monitoring_geometry.LinearisedIntersections, "solve"),
        (monitoring_geometry.PointTransfer, "update"),
    ],
    ids=["centring", "intersection", "transform"],
)
def test_exception_inside_processing_drops_the_permit(monkeypatch, owner, name):
    original = getattr(owner, name)
    count = {"n": 0}

    def flaky(self, *args):
        count["n"] += 1
        if count["n"] == 25:  # once a frame
            raise FloatingPointError("injected")
        return original(self, *args)

    monkeypatch.setattr(owner, name, flaky)
    summary, il, _ = run()
    assert il.state is not PermitState.ON
    assert summary.fault is Fault.EXCEPTION and summary.end is MonitoringEnd.FAULT
    assert "FloatingPointError: injected" in summary.reason
    assert summary.beam_off_frame is not None


def test_interrupt_drops_the_permit_and_propagates():
    class Interrupting:
        cameras = ("cam1", "cam2", "cam3")

        def __init__(self) -> None:
            self.inner, _ = rig(cameras=CAMERAS)
            self.n = 0

        def grab(self):
            self.n += 1
            if self.n == 5:
                raise KeyboardInterrupt
            return self.inner.grab()

        def close(self) -> None:
            pass

    il = SpyInterlock()
    with pytest.raises(KeyboardInterrupt):
        run_monitoring(
            Interrupting(),
            il,
            CAMERAS,
            reference(),
            THRESHOLDS,
            permit_reason="test",
            settings=MonitoringSettings(max_frames=30),
        )
    assert il.state is PermitState.OFF
    assert il.calls[-1] == "drop"


# ------------------------------------------------------------------------------ the permit


def test_permit_lost_in_the_interlock_ends_the_run():
    il = SpyInterlock(fail_heartbeat_at=12)
    summary, _, _ = run(interlock=il)
    assert_dropped(summary, il, Fault.INTERLOCK, 12)
    assert il.state is PermitState.FAULT


def test_permit_refused_means_no_beam():
    il = SpyInterlock(refuse=True)
    summary, _, _ = run(interlock=il)
    assert_dropped(summary, il, Fault.INTERLOCK, 0)
    assert summary.beam_on_frames == 0
    assert "refused" in summary.reason


def test_permit_is_requested_once_and_only_after_a_healthy_frame():
    il = SpyInterlock()
    summary, _, _ = run(shift(np.array([3.0, 0, 0]), start=8), interlock=il)
    # heartbeat, request (frame 0), heartbeats …, then the drop: never a second request.
    assert il.calls[:2] == ["heartbeat", "request"]
    assert il.calls.count("request") == 1
    assert il.calls[-1] == "drop"
    assert il.calls.count("heartbeat") == 8
    states = [c.state for c in il.changes]
    assert states == [PermitState.ON, PermitState.OFF]
    assert summary.beam_off_frame == 8


def test_no_permit_when_the_first_frame_is_bad():
    il = SpyInterlock()
    summary, _, _ = run(script=Script(hide={0: (1, 2)}), interlock=il)
    assert summary.fault is Fault.TARGET_ABSENT and summary.beam_off_frame == 0
    assert "request" not in il.calls and summary.beam_on_frames == 0
    assert all(c.state is not PermitState.ON for c in il.changes)


def test_permit_already_on_is_dropped_and_refused():
    il = SpyInterlock()
    il.request_permit("someone else")
    r, _ = rig(cameras=CAMERAS)
    with pytest.raises(StageRefused, match="only the monitoring loop may raise it"):
        run_monitoring(r, il, CAMERAS, reference(), THRESHOLDS, permit_reason="test")
    assert il.state is PermitState.OFF


def test_with_the_real_heartbeat_interlock():
    il = HeartbeatInterlock(SimulatedRelay(RelayModule(0.5)), heartbeat_timeout_s=0.5)
    try:
        summary, _, _ = run(shift(np.array([0, 0, 3.0]), start=12), interlock=il)
        assert summary.fault is Fault.TARGET_MOVED
        assert il.state is PermitState.OFF
        assert not il.relay.read()
        assert [c.state for c in summary.permit_changes] == [PermitState.ON, PermitState.OFF]
    finally:
        il.close()


# ------------------------------------------------------------------------------ set-up refusals


def test_setup_refusals_name_the_problem():
    r, _ = rig(cameras=CAMERAS)
    il = SpyInterlock()
    with pytest.raises(InputError, match="reason"):
        run_monitoring(r, il, CAMERAS, reference(), THRESHOLDS, permit_reason=" ")
    with pytest.raises(InputError, match="thresholds"):
        run_monitoring(r, il, CAMERAS, reference(), (60, 60), permit_reason="x")
    with pytest.raises(InputError, match="at least 2 cameras"):
        run_monitoring(
            r, il, CAMERAS[:1], reference(), (60,), permit_reason="x", camera_names=("cam1",)
        )
    seen = np.ones((3, 8), dtype=bool)
    seen[1:, 2:] = False  # only camera 1 saw R3-R8: two targets left
    with pytest.raises(InputError, match="at least 3 reference targets"):
        run_monitoring(r, il, CAMERAS, reference(seen=seen), THRESHOLDS, permit_reason="x")
    with pytest.raises(InputError, match="max_frame_age_s needs a frame_clock"):
        run_monitoring(
            r,
            il,
            CAMERAS,
            reference(),
            THRESHOLDS,
            permit_reason="x",
            settings=MonitoringSettings(max_frame_age_s=0.1),
        )
    assert il.calls == []


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("tolerance_mm", 0.0),
        ("late_factor", 1.0),
        ("max_frames", 0),
        ("beam_on_s", -1.0),
        ("batch_frames", 0),
        ("noise_allowance_mm", -0.1),
    ],
)
def test_settings_refuse_bad_values(field, value):
    with pytest.raises(InputError) as err:
        MonitoringSettings(**{field: value})
    assert err.value.field == field


# ------------------------------------------------------------------------------ records


@pytest.fixture
def store(tmp_path):
    with RecordStore.open(tmp_path / "records.sqlite") as s:
        yield s


def _calibrations(store):
    return [
        store.record_calibration(
            camera=name,
            station=str(k + 1),
            point_ids=["1", "2", "3", "4", "5", "6"],
            image_mm=np.zeros((6, 2)),
            residuals_mm=np.zeros((6, 2)),
            parameters={"b11": 1.0},
            std_devs={"b11": 0.0},
            sigma0_mm=0.001,
            dof=1,
            iterations=1,
            accepted=True,
        )
        for k, name in enumerate(("cam1", "cam2", "cam3"))
    ]


def test_every_frame_event_and_permit_change_is_recorded(store):
    cfg = MonitoringSettings(max_frames=200, frame_interval_s=INTERVAL_S, batch_frames=16)
    records = MonitoringRecords(store, _calibrations(store))
    summary, _, _ = run(shift(np.array([0, 2.5, 0]), start=37), settings=cfg, records=records)
    mid = summary.monitoring_id
    assert mid is not None
    stored = store.monitoring(mid)
    frames = store.frames(mid)
    assert len(frames.frame) == summary.frames == 38
    assert stored.summary.end is MonitoringEnd.MOVEMENT
    assert stored.summary.beam_off_frame == 37
    kinds = [e.kind for e in stored.events]
    assert kinds == ["permit_on", "target_moved"]
    permits = store.permit_changes(monitoring_id=mid)
    assert [p.state.value for p in permits] == ["on", "off"]
    assert "target_moved" in permits[-1].reason
    assert store.verify().ok


def test_records_are_complete_after_an_exception(store, monkeypatch):
    original = monitoring_centring.WindowCentring.compute
    count = {"n": 0}

    def flaky(self, images):
        count["n"] += 1
        if count["n"] == 20:
            raise RuntimeError("boom")
        return original(self, images)

    monkeypatch.setattr(monitoring_centring.WindowCentring, "compute", flaky)
    cfg = MonitoringSettings(max_frames=100, batch_frames=50)
    summary, _, _ = run(settings=cfg, records=MonitoringRecords(store, _calibrations(store)))
    frames = store.frames(summary.monitoring_id)
    assert len(frames.frame) == 20  # 19 healthy frames and the failing one
    assert store.monitoring(summary.monitoring_id).summary.end is MonitoringEnd.FAULT


# ------------------------------------------------------------------------------ the session


def test_session_refuses_monitoring_before_positioning():
    s = Session(("cam1", "cam2", "cam3"))
    for k, cam in enumerate(s.cameras):
        s = s.calibrated(cam, k + 1)
    s = s.calibration_checked(s.current, True).system_checked(s.current, True)
    r, _ = rig(cameras=CAMERAS)
    il = SpyInterlock()
    with pytest.raises(StageRefused, match="monitoring needs a positioning within tolerance"):
        monitor_session(s, r, il, CAMERAS, reference(), THRESHOLDS, permit_reason="x")
    assert il.calls == []
    positioned = s.positioned("P1", within_tolerance=True)
    summary, after = monitor_session(
        positioned,
        rig(shift(np.array([3.0, 0, 0]), 4), cameras=CAMERAS)[0],
        il,
        CAMERAS,
        reference(),
        THRESHOLDS,
        permit_reason="x",
    )
    assert summary.held and after.positioned_plan is None
    summary, after = monitor_session(
        positioned,
        rig(cameras=CAMERAS)[0],
        SpyInterlock(),
        CAMERAS,
        reference(),
        THRESHOLDS,
        permit_reason="x",
        settings=MonitoringSettings(max_frames=3),
    )
    assert not summary.held and after.positioned_plan == "P1"


def test_device_fault_is_a_frame_fault():
    class Dead:
        cameras = ("cam1", "cam2", "cam3")

        def grab(self):
            raise DeviceFault("camera cam2: no frame")

        def close(self) -> None:
            pass

    il = SpyInterlock()
    summary = run_monitoring(Dead(), il, CAMERAS, reference(), THRESHOLDS, permit_reason="x")
    assert_dropped(summary, il, Fault.FRAME_FAULT, 0)
    assert summary.frames == 0 and summary.processing_ms_p50 is None
    assert "cam2: no frame" in summary.reason


def test_guard_with_frame_interval_sees_a_time_gap_as_dropped():
    guard = GuardSettings(frame_interval_s=INTERVAL_S)
    summary, il, _ = run(script=Script(gap_s={9: 2 * INTERVAL_S}), guard=guard)
    assert_dropped(summary, il, Fault.FRAME_FAULT, 9)


@pytest.mark.parametrize("enabled", [True, False])
def test_garbage_collector_state_is_restored(monkeypatch, enabled):
    import gc

    seen: list[bool] = []
    original = monitoring_centring.WindowCentring.compute

    def spy(self, images):
        seen.append(gc.isenabled())
        if len(seen) == 5:
            raise RuntimeError("boom")
        return original(self, images)

    monkeypatch.setattr(monitoring_centring.WindowCentring, "compute", spy)
    (gc.enable if enabled else gc.disable)()
    try:
        summary, _, _ = run()
        assert gc.isenabled() is enabled
    finally:
        gc.enable()
    assert summary.fault is Fault.EXCEPTION
    assert not any(seen)  # never collecting automatically inside the loop


@pytest.mark.parametrize(
    ("value", "tolerance", "text"),
    [
        (2.5, 2.0, "2.50"),
        (2.004, 2.0, "2.004"),
        (2.0004, 2.0, "2.0004"),
        (2.0000001, 2.0, "2.000000+"),
        (1.999, 2.0, "2.00"),  # within: plain two decimals
        (0.5, 2.0, "0.50"),
    ],
)
def test_a_hold_message_shows_the_excess(value: float, tolerance: float, text: str) -> None:
    from spg.workflow.monitoring.loop import beyond

    assert beyond(value, tolerance) == text


# ------------------------------------------------------------------------------ the publish hook


def test_every_decided_frame_is_published_after_its_permit_action():
    published = []

    def publish(frame):
        published.append((frame, il_state()))

    il = SpyInterlock()

    def il_state():
        return il.state

    summary, _, _ = run(shift(np.array([2.5, 0.0, 0.0]), start=10), interlock=il, publish=publish)
    assert [f.frame for f, _ in published] == list(range(summary.frames))
    healthy, hold = published[-2][0], published[-1]
    assert healthy.permit_on and healthy.fault is None
    assert healthy.target_ids == summary.monitored
    assert healthy.displacements_mm.shape == (len(summary.monitored),)
    assert np.all(healthy.displacements_mm < 0.3)
    assert hold[0].fault is Fault.TARGET_MOVED and not hold[0].permit_on
    assert hold[1] is not PermitState.ON  # the permit was already off when the hold was published
    assert hold[0].max_mm > 2.0


def test_a_failing_publisher_drops_the_permit():
    il = SpyInterlock()

    def publish(frame):
        if frame.frame == 3:
            raise RuntimeError("observer broke")

    with pytest.raises(RuntimeError, match="observer broke"):
        run(interlock=il, publish=publish)
    assert il.state is not PermitState.ON
