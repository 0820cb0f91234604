"""The per-target ray-consistency hold (issue 13) on the synthetic scene with known truth: a
disturbance in one camera only, below the 3-D tolerance, is held and named; a still, breathing
patient at nominal noise is not; a whole-patient movement still gives the movement reason."""

from __future__ import annotations

import numpy as np

from spg.devices.protocols import PermitState
from spg.devices.rig import GuardedRig
from spg.store import RecordStore
from spg.store.db import MonitoringEnd
from spg.workflow.monitoring.run import (
    Fault,
    MonitoringRecords,
    MonitoringSettings,
    run_monitoring,
)
from tests.workflow.test_monitoring import _calibrations
from tests.workflow.test_monitoring_scene import (
    INTERVAL_S,
    THRESHOLDS,
    Script,
    SpyInterlock,
    SyntheticSource,
    make_cameras,
    reference,
    rig,
    shift,
    still,
    sway,
)

CAMERAS = make_cameras()


class NoisySource(SyntheticSource):
    """The synthetic scene with a bank of 61 noise images per camera (not 3), so that the
    centring noise of a long run does not repeat with a short period."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        rng = np.random.default_rng(17)
        self._banks = [
            [
                np.clip(20.0 + rng.normal(0.0, 2.0, (512, 512)), 0, 255).astype(np.uint8)
                for _ in range(61)
            ]
            for _ in CAMERAS
        ]

    def _render(self, c, cam, targets, i):
        bank = self._banks[c]
        self._banks[c] = [bank[i % len(bank)]] * 3  # the parent picks i % 3 of this list
        try:
            return super()._render(c, cam, targets, i)
        finally:
            self._banks[c] = bank


def run(source_motion=still, script=None, frames=80, source=None, **kw):
    r, src = rig(source_motion, script, cameras=CAMERAS)
    if source is not None:
        src = source
        r = GuardedRig(src)
    il = SpyInterlock()
    summary = run_monitoring(
        r,
        il,
        CAMERAS,
        reference(),
        THRESHOLDS,
        permit_reason="test: operator confirmed",
        settings=MonitoringSettings(max_frames=frames, frame_interval_s=INTERVAL_S, **kw),
        truth=src.truth,
    )
    return summary, il


def test_one_camera_disturbance_below_the_tolerance_is_held_and_named():
    # R5's image slides 1.0 row in cam2 only at frame 40 (after the 30-frame baseline): about
    # 0.9 mm along one ray, spread over three rays — within the 2 mm tolerance, so the 3-D
    # checks alone keep the beam on (test_monitoring: 1.9 rows still completes the dose).
    summary, il = run(script=Script(offset_px={40: (1, 4, 0.0, 1.0)}))
    assert summary.fault is Fault.RAY_INCONSISTENT
    assert summary.end is MonitoringEnd.FAULT and summary.beam_off_frame == 40
    assert il.state is not PermitState.ON
    assert summary.max_displacement_mm is not None and summary.max_displacement_mm < 2.0
    assert "target R5 in camera cam2" in summary.reason
    assert "px from the baseline" in summary.reason and "gate" in summary.reason
    assert summary.events[-1].kind == "ray_inconsistent"
    # Without the disturbance the same run completes.
    clean, _ = run()
    assert clean.end is MonitoringEnd.DOSE_COMPLETE


def test_a_disturbance_during_the_baseline_is_still_caught_by_the_3d_checks():
    summary, _ = run(script=Script(offset_px={5: (1, 4, 0.0, 5.0)}))
    assert summary.fault is Fault.TARGET_MOVED and summary.beam_off_frame == 5


def test_whole_patient_movement_gives_the_movement_reason():
    # A 3 mm translation over 10 frames after the baseline: every ray moves consistently.
    summary, _ = run(source_motion=shift(np.array([2.4, 1.2, 1.2]), start=45, ramp=10))
    assert summary.end is MonitoringEnd.MOVEMENT
    assert summary.fault in (Fault.TARGET_MOVED, Fault.TUMOUR_MOVED, Fault.ENTRY_MOVED)
    assert summary.false_holds == 0


def test_still_breathing_patient_at_nominal_noise_is_not_held():
    # 800 frames, eight breathing cycles; the long seeded run is benchmarks/bench_realtime.py
    # (and issue 13's soak).
    source = NoisySource(CAMERAS, sway(0.3, 100))
    summary, _ = run(source=source, frames=800)
    assert summary.end is MonitoringEnd.DOSE_COMPLETE, summary.reason
    assert summary.false_holds == 0 and summary.frames == 800


def test_the_hold_is_recorded_like_the_other_reasons(tmp_path):
    with RecordStore.open(tmp_path / "records.sqlite") as store:
        _recorded(store)


def _recorded(store):
    r, src = rig(still, Script(offset_px={40: (1, 4, 0.0, 1.0)}), cameras=CAMERAS)
    summary = run_monitoring(
        r,
        SpyInterlock(),
        CAMERAS,
        reference(),
        THRESHOLDS,
        permit_reason="test: operator confirmed",
        settings=MonitoringSettings(max_frames=80, frame_interval_s=INTERVAL_S),
        truth=src.truth,
        records=MonitoringRecords(store, _calibrations(store)),
    )
    assert summary.fault is Fault.RAY_INCONSISTENT
    frames = store.frames(summary.monitoring_id)
    assert frames.fault[-1] == Fault.RAY_INCONSISTENT.value and not frames.permit_on[-1]
