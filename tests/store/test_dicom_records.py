"""Records of issue 12: an imported plan's DICOM UIDs and the moves in IEC 61217 terms."""

from __future__ import annotations

import pytest

from spg.errors import InputError
from spg.store import PlanItemKind, PlanPoint, RecordStore

POINTS = [
    PlanPoint("M1", PlanItemKind.REFERENCE, (0.0, 0.0, 0.0)),
    PlanPoint("T", PlanItemKind.TUMOUR, (1.0, 2.0, 3.0)),
    PlanPoint("E1", PlanItemKind.ENTRY, (1.0, 2.0, 90.0)),
]
DICOM = {"plan-uid": "1.2.826.0.1.3680043.8.498.5", "beam-number": "1"}


def test_plan_dicom_is_kept_and_audited(store: RecordStore) -> None:
    plan = store.record_plan(patient_id="P", points=POINTS, source="plan.txt", dicom=DICOM)
    assert dict(store.plan(plan).dicom) == DICOM
    hand_written = [*POINTS[:2], PlanPoint("E2", PlanItemKind.ENTRY, (5.0, 2.0, 90.0))]
    other = store.record_plan(patient_id="P", points=hand_written)
    assert other != plan and dict(store.plan(other).dicom) == {}
    assert store.verify().ok


def test_iec_terms_need_their_move_and_every_key(store: RecordStore) -> None:
    with pytest.raises(InputError, match="need the move"):
        store.record_iteration(
            run_id=1,
            number=1,
            transform_sigma0_mm=0.1,
            scale=1.0,
            tumour_beam_mm=[0, 0, 0],
            entry_beam_mm=[0, 0, 80],
            tumour_error_mm=0.0,
            entry_axis_error_deg=0.0,
            within_tolerance=True,
            move_iec61217={"lateral_mm": 1.0},
        )
