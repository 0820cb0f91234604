"""QA in a configured room: the physicist is asked, through the operator interface (issue 14).

The configured room's path — :class:`~spg.workflow.context.NoSetup` (nobody but the operator
changes the room), the placed phantom, the real-time chair clock, no simulator truth — runs here
on the simulated devices, with a scripted physicist whose answers are recorded and whose "yes"
does what was asked in the simulated room.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import pytest

from spg.config import SimInterlockConfig
from spg.geometry.frames import RigidTransform
from spg.sim.camera_faults import (
    CameraFault,
    CameraFaultKind,
    FaultyCameras,
    TargetFault,
    TargetFaultKind,
)
from spg.sim.qa import SLOW_RELAY_S
from spg.workflow.context import NoSetup, SceneKind
from spg.workflow.operator import Ask, Entry, Unattended
from spg.workflow.qa import room_faults
from spg.workflow.qa.environment import PlacedPhantom, QAEnvironment, QANotRun, RealTimeClock
from spg.workflow.qa.types import Frequency, QAContext

from .conftest import FAST, not_judged, watch_host


@dataclass
class ScriptedPhysicist:
    """Answers as scripted (yes unless refused) and, on yes, does the step in the room."""

    sim: object
    refuse: frozenset[Ask] = frozenset()
    asked: list[Ask] = field(default_factory=list)
    hands: dict[Ask, Callable[[str], None]] = field(default_factory=dict)
    """What the physicist does in the room on a yes to a physical fault (or the restore)."""
    measurement_error_mm: tuple[float, float, float] | None = (0.0, 0.0, 0.0)
    """What the independent measurement (film, CBCT) adds to the truth; None: enters nothing."""

    def ask(self, question: Ask, detail: str) -> bool:
        self.asked.append(question)
        if question in self.refuse:
            return False
        scene = {Ask.MOUNT_CONTROL_FRAME: SceneKind.CALIBRATION,
                 Ask.PLACE_QA_PHANTOM: SceneKind.TREATMENT}.get(question)  # fmt: skip
        if scene is not None:
            self.sim.prepare(scene)  # type: ignore[attr-defined]
        act = self.hands.get(question)
        if act is not None and question is Ask.QA_RESTORE_ROOM:
            act(detail)
        elif act is not None:  # a moment after the permit came on
            threading.Timer(0.4, act, (detail,)).start()
        return True

    def enter(self, entry: Entry, detail: str) -> tuple[float, ...] | None:
        """The hidden target's offset from the isocentre as an independent measurement gives
        it (here: the simulator's truth, plus the scripted measurement error)."""
        assert entry is Entry.HIDDEN_TARGET_OFFSET
        if self.measurement_error_mm is None:
            return None
        sim = self.sim
        tumour = sim.true_beam_from_scan().apply(sim.plan.tumour_scan[None])[0]  # type: ignore[attr-defined]
        return tuple(float(v) for v in tumour + np.asarray(self.measurement_error_mm))


def _configured(bench, refuse=(), offset_mm=(0.0, 0.0, 0.0)):
    """The bench's room as a configured room sees it, with the physicist scripted."""
    sim = bench.sim
    pose = sim.true_beam_from_scan()  # where the physicist places it: the lasers' pose
    shifted = pose.matrix.copy()
    shifted[:3, 3] += np.asarray(offset_mm)
    placement = RigidTransform(source="scan", target="beam", matrix=shifted)
    physicist = ScriptedPhysicist(sim, frozenset(refuse))
    bench.ctx.setup = NoSetup()
    bench.ctx.asks = physicist
    sim.prepare(SceneKind.SYSTEM_CHECK)  # an empty room until the physicist acts
    bench.env = QAEnvironment(
        interlock=bench.env.interlock,
        placed_phantom=PlacedPhantom(sim.plan, bench.env.phantom.target_diameter_mm, placement),
        chair_clock=RealTimeClock(),
        chair=bench.env.chair,
        frame_interval_s=bench.env.frame_interval_s,
        monitoring_tolerance_mm=bench.env.monitoring_tolerance_mm,
        simulated=False,
        room_name="configured",
    )
    return physicist


def _asked(bench) -> list[tuple[str, str]]:
    return [
        (a.action, a.detail["answer"])
        for a in bench.store.operator_actions()
        if a.action.startswith("asked: ")
    ]


def test_daily_qa_asks_the_physicist_and_measures_with_the_rooms_devices(qa_bench):
    bench = qa_bench()
    physicist = _configured(bench)
    run = bench.run(Frequency.DAILY)
    assert run.passed, [r.to_json() for r in run.results]
    assert physicist.asked == [Ask.MOUNT_CONTROL_FRAME, Ask.PLACE_QA_PHANTOM]
    assert _asked(bench) == [
        ("asked: mount the control frame on the chair", "yes"),
        ("asked: place the QA phantom at the isocentre", "yes"),
    ]


def test_a_refusal_ends_the_test_as_not_run_never_passed(qa_bench):
    bench = qa_bench()
    _configured(bench, refuse={Ask.PLACE_QA_PHANTOM})
    run = bench.run(Frequency.DAILY, "calibration-rmse", "static-position", "static-rotation")
    status = {r.name: r.status for r in run.results}
    assert status == {
        "calibration-rmse": "passed",
        "static-position": "not run",
        "static-rotation": "not run",
    }
    assert not run.passed
    stored = {r.name: r for r in bench.store.qa_run(run.run_id).results}
    assert not stored["static-position"].passed and stored["static-position"].value is None
    assert stored["static-position"].detail.startswith("not run: the operator declined to place")
    assert _asked(bench)[-1] == ("asked: place the QA phantom at the isocentre", "no")


def test_a_phantom_placed_off_the_isocentre_fails_static_localisation(qa_bench):
    bench = qa_bench()
    _configured(bench, offset_mm=(3.0, 0.0, 0.0))
    run = bench.run(Frequency.DAILY, "static-position")
    (result,) = run.results
    assert result.status == "failed" and result.value == pytest.approx(3.0, abs=0.5)


def test_monthly_in_a_configured_room(qa_bench):
    bench = qa_bench(time_scale=1.0)  # a real chair moves in real time
    bench.sim.interlock_config = SimInterlockConfig(500.0, 500.0)  # room for a loaded host
    physicist = _configured(bench, refuse={Ask.CONFIRM_QA_TRAJECTORY})
    before = bench.ctx.chair.position()
    host = watch_host(bench)
    run = bench.run(Frequency.MONTHLY, "dynamic-localisation", "beam-hold-latency")
    dynamic, latency = run.results
    assert dynamic.status == "not run" and "chair moves along the QA trajectory" in dynamic.detail
    assert Ask.CONFIRM_QA_TRAJECTORY in physicist.asked
    # The latency test asks for its own moves: the chair crosses the tolerance, timed by the
    # chair's and the relay's read-backs.
    assert Ask.CONFIRM_QA_CROSSINGS in physicist.asked
    assert bench.ctx.chair.position() == before  # the chair brought the phantom back
    if not_judged(latency, host) and latency.value is None:
        return  # the simulated cameras could not keep up with real time on this host
    assert "crossing from the chair's read-back → relay read-back open" in latency.detail
    speed = re.search(r"by the chair at ([0-9.]+) mm/s", latency.detail)
    assert speed and float(speed[1]) == pytest.approx(20.0, rel=0.05)  # from the read-back
    # Measured, and judged on it (the figure itself depends on the host's load: the simulated
    # cameras render on the same cores).
    assert latency.value is not None and latency.value > 0.0, latency.detail
    if latency.status != "not run":
        assert latency.passed is (latency.value <= 100.0)


def test_a_slow_relay_fails_the_latency_in_a_configured_room(qa_bench):
    bench = qa_bench(["slow-relay"], time_scale=1.0)
    bench.sim.interlock_config = SimInterlockConfig(500.0, 500.0)
    _configured(bench)
    host = watch_host(bench)
    (latency,) = bench.run(Frequency.MONTHLY, "beam-hold-latency").results
    if not not_judged(latency, host):
        assert latency.status == "failed" and latency.value is not None, latency.detail
        assert latency.value > 1000 * SLOW_RELAY_S, latency.detail


def test_end_to_end_in_a_configured_room_takes_the_physicists_measurement(qa_bench):
    bench = qa_bench()
    physicist = _configured(bench)
    (e2e,) = bench.run(Frequency.ANNUAL, "end-to-end").results
    assert e2e.passed and e2e.value is not None and e2e.value < 1.0, e2e.detail
    assert "entered by qa tester" in e2e.detail and "aligned" in e2e.detail
    assert Ask.PLACE_QA_PHANTOM in physicist.asked
    (entered,) = [a for a in bench.store.operator_actions() if a.action.startswith("entered: ")]
    assert entered.detail["entered_by"] == "qa tester"
    assert np.linalg.norm(entered.detail["values"]) == pytest.approx(e2e.value)
    # …and a measured 1.5 mm fails it (MPPG 9.a: 1 mm), whatever SPG believes.
    physicist.measurement_error_mm = (1.5, 0.0, 0.0)
    bench.ctx.chair.move_to_zero()  # the room as the next run finds it: chair home, phantom out
    bench.sim.prepare(SceneKind.SYSTEM_CHECK)
    (again,) = bench.run(Frequency.ANNUAL, "end-to-end").results
    assert again.status == "failed" and again.value == pytest.approx(1.5, abs=0.3), again.detail


def test_end_to_end_without_a_measurement_is_not_run(qa_bench):
    bench = qa_bench()
    qa = QAContext(bench.ctx, bench.env, FAST)
    bench.ctx.asks = Unattended()  # --yes: nobody to enter a measurement
    with pytest.raises(QANotRun, match="cannot enter the hidden target's measured offset"):
        qa.enter(Entry.HIDDEN_TARGET_OFFSET, "")
    physicist = ScriptedPhysicist(bench.sim, measurement_error_mm=None)
    bench.ctx.asks = physicist
    with pytest.raises(QANotRun, match="nothing was entered"):
        qa.enter(Entry.HIDDEN_TARGET_OFFSET, "")
    assert bench.store.operator_actions()[-1].detail["answer"] is None


def _hands(sim) -> dict[Ask, Callable[[str], None]]:
    """The physical faults, made in the simulated room as a physicist makes them in a real one."""
    cameras, rig = sim.cameras, sim.rig
    source = rig.source

    def lights(on: bool) -> None:
        cameras.set_contents(replace(cameras.contents, ring_lights=on))

    def cover(detail: str) -> None:  # a hand over the target named: no camera sees it
        match = re.search(r"target (\w+)", detail)
        assert match, detail
        kind = TargetFaultKind.OCCLUDED
        cameras.disturb(*(TargetFault(kind, c, match[1]) for c in cameras.cameras))

    def unplug(_: str) -> None:
        stop = CameraFault(CameraFaultKind.STOP, source.cameras[0], at_grab=0, grabs=10**6)
        rig.source = FaultyCameras(source, [stop])

    def restore(_: str) -> None:
        rig.source = source
        cameras.disturb()
        lights(True)

    lights(False)  # the simulator renders its lights-off backgrounds ahead
    cameras.read()
    lights(True)
    return {
        Ask.QA_LIGHTS_OFF: lambda _: lights(False),
        Ask.QA_COVER_TARGET: cover,
        Ask.QA_UNPLUG_CAMERA: unplug,
        Ask.QA_RESTORE_ROOM: restore,
    }


def test_interlock_faults_in_a_configured_room(qa_bench, monkeypatch):
    bench = qa_bench()
    bench.sim.interlock_config = SimInterlockConfig(500.0, 500.0)  # room for a loaded host
    physicist = _configured(bench)
    physicist.hands = _hands(bench.sim)
    monkeypatch.setattr(room_faults, "PHYSICAL_WINDOW_S", 5.0)  # the scripted hand acts at once
    # SIGTERM and SIGSTOP need the room's relay on a link another process opens: they run on
    # real transports in test_configured_process.py.
    monkeypatch.setattr(room_faults, "ROOM_PROCESS_FAULTS", room_faults.RECORD_FAULTS)
    (faults,) = bench.run(Frequency.ANNUAL, "interlock-faults").results
    total = sum(map(len, (room_faults.SOFTWARE_FAULTS, room_faults.PHYSICAL_FAULTS,
                          room_faults.RECORD_FAULTS)))  # fmt: skip
    assert faults.passed, faults.detail
    assert f"{total} of {total} faults ended with the beam off" in faults.detail
    for fault in (*room_faults.SOFTWARE_FAULTS, *room_faults.PHYSICAL_FAULTS):
        assert f"{fault} pass (frame " in faults.detail
    for fault in room_faults.RECORD_FAULTS:
        assert f"{fault} pass" in faults.detail
    asked = [a for a in physicist.asked if a.name.startswith("QA_")]
    assert asked == [Ask.QA_LIGHTS_OFF, Ask.QA_RESTORE_ROOM, Ask.QA_COVER_TARGET,
                     Ask.QA_RESTORE_ROOM, Ask.QA_UNPLUG_CAMERA, Ask.QA_RESTORE_ROOM]  # fmt: skip
    assert ("asked: unplug one camera once the beam permit is on", "yes") in _asked(bench)


def test_a_fault_the_loop_does_not_catch_fails_the_configured_check(qa_bench, monkeypatch):
    bench = qa_bench()
    bench.sim.interlock_config = SimInterlockConfig(500.0, 500.0)
    physicist = _configured(bench, refuse={Ask.QA_COVER_TARGET})
    physicist.hands = {Ask.QA_UNPLUG_CAMERA: lambda _: None}  # said yes, never unplugged it
    monkeypatch.setattr(room_faults, "SOFTWARE_FAULTS", ("frozen-frame",))
    monkeypatch.setattr(room_faults, "ROOM_PROCESS_FAULTS", ())
    monkeypatch.setattr(room_faults, "PHYSICAL_WINDOW_S", 1.0)
    monkeypatch.setattr(  # lights off: only the one fault
        room_faults, "PHYSICAL_FAULTS",
        {k: v for k, v in room_faults.PHYSICAL_FAULTS.items() if k != "lights-off"},
    )  # fmt: skip
    (faults,) = bench.run(Frequency.ANNUAL, "interlock-faults").results
    assert faults.status == "failed" and faults.value == 2.0, faults.detail
    assert "target-covered-by-hand: not run (the operator declined" in faults.detail
    assert "camera-unplugged: not detected within 1 s" in faults.detail
    assert "frozen-frame pass (frame 3" in faults.detail
