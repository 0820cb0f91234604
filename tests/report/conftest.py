"""Records for the report tests: a calibration of a known camera, its checks, a positioning run
and a monitoring run on the synthetic scene, all written through the real record store."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from spg.geometry.dlt import B_NAMES
from spg.geometry.iec61217 import table_top_correction
from spg.geometry.motion import PatientMotion
from spg.store import PlanItemKind, PlanPoint, PositioningOutcome, RecordStore
from spg.workflow.monitoring.run import MonitoringRecords, MonitoringSettings, run_monitoring
from tests.workflow.test_monitoring_scene import (
    INTERVAL_S,
    THRESHOLDS,
    SpyInterlock,
    make_cameras,
    reference,
    rig,
    shift,
)


@dataclass
class Records:
    path: Path
    store: RecordStore
    calibrations: list[int]
    check: int
    system_check: int
    plan: int
    positioning: int
    monitoring: int


def _calibrations(store: RecordStore, rng: np.random.Generator) -> list[int]:
    ids = []
    for k, cam in enumerate(make_cameras()):
        xy = rng.uniform(-2.5, 2.5, (10, 2))
        v = rng.normal(0.0, 0.002, (10, 2))
        v[3] = (0.012, -0.009)  # one conspicuous residual
        parameters = dict(zip(B_NAMES, (float(b) for b in cam.b), strict=True))
        ids.append(
            store.record_calibration(
                camera=f"cam{k + 1}",
                station=str(k + 1),
                channel=k,
                threshold=60,
                point_ids=[f"F{i}" for i in range(10)],
                image_mm=xy,
                residuals_mm=v,
                parameters=parameters,
                std_devs={n: 1e-6 for n in parameters},
                sigma0_mm=0.0021,
                dof=9,
                iterations=3,
                accepted=True,
            )
        )
    return ids


@pytest.fixture(scope="module")
def records(tmp_path_factory) -> Records:
    path = tmp_path_factory.mktemp("report") / "records.sqlite"
    rng = np.random.default_rng(3)
    with RecordStore.open(path) as store:
        cal = _calibrations(store, rng)
        check = store.record_calibration_check(
            calibration_ids=cal,
            targets=["F1", "F2", "F3"],
            discrepancies_mm=[[0.1, -0.2, 0.05], [0.0, 0.1, -0.1], [-0.3, 0.2, 0.1]],
            rmse_mm=0.26,
            max_mm=0.37,
            limit_mm=1.0,
            passed=True,
        )
        system = store.record_system_check(
            calibration_ids=cal,
            targets=["C1", "C2", "C3"],
            discrepancies_mm=[[0.2, 0.1, 0.0], [0.1, -0.1, 0.2], [0.0, 0.3, -0.1]],
            max_mm=0.32,
            limit_mm=1.0,
            passed=True,
        )
        plan = store.record_plan(
            patient_id="patient-7",
            points=[
                PlanPoint("R1", PlanItemKind.REFERENCE, (1.0, 2.0, 3.0)),
                PlanPoint("R2", PlanItemKind.REFERENCE, (41.0, 2.0, 3.0)),
                PlanPoint("R3", PlanItemKind.REFERENCE, (1.0, 42.0, 3.0)),
                PlanPoint("T", PlanItemKind.TUMOUR, (10.0, 10.0, -60.0)),
                PlanPoint("E1", PlanItemKind.ENTRY, (60.0, 10.0, -40.0)),
            ],
            source="plan.txt",
        )
        run = store.start_positioning(
            plan_id=plan,
            system_check_id=system,
            entry_point="E1",
            tolerance_mm=0.5,
            tolerance_deg=0.5,
            max_iterations=5,
        )
        for number, (err, ok) in enumerate([(12.0, False), (0.3, True)], start=1):
            store.record_iteration(
                run_id=run,
                number=number,
                transform_sigma0_mm=0.11,
                scale=1.0002,
                tumour_beam_mm=[err, 0.0, 0.0],
                entry_beam_mm=[err, 0.0, 80.0],
                tumour_error_mm=err,
                entry_axis_error_deg=0.2,
                within_tolerance=ok,
                reference_residuals_mm={
                    "R1": [0.1, 0.0, -0.1],
                    "R2": [-0.1, 0.1, 0.0],
                    "R3": [0.0, -0.1, 0.1],
                },
                move_translation_mm=None if ok else [-err, 0.0, 0.0],
                move_alpha_deg=None if ok else 1.5,
                move_beta_deg=None if ok else -0.5,
                move_iec61217=None
                if ok
                else {
                    **table_top_correction(
                        PatientMotion(np.array([-err, 0.0, 0.0]), np.radians(1.5), np.radians(-0.5))
                    ).degrees(),
                    "beam_line_gantry_deg": 90.0,
                },
            )
        store.finish_positioning(
            run_id=run, outcome=PositioningOutcome.ALIGNED, collimator_deg=-1.7
        )
        cameras = make_cameras()
        r, source = rig(shift(np.array([0.0, 2.6, 0.0]), start=40), cameras=cameras)
        summary = run_monitoring(
            r,
            SpyInterlock(),
            cameras,
            reference(),
            THRESHOLDS,
            permit_reason="report test",
            settings=MonitoringSettings(max_frames=200, frame_interval_s=INTERVAL_S),
            truth=source.truth,
            records=MonitoringRecords(store, cal, run),
        )
        assert summary.monitoring_id is not None
        yield Records(path, store, cal, check, system, plan, run, summary.monitoring_id)
