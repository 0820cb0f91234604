"""The positioning result of a fraction back to the clinic: a DICOM Spatial Registration.

:func:`export_registration` takes an aligned :class:`~spg.workflow.positioning.PositioningResult`
of a plan imported from DICOM (its ``dicom frame-of-reference-uid``) and writes
(:mod:`spg.formats.dicom_registration`):

* ``beam_from_scan`` of the last determination (Eq. 8.1) — the rigid transform from the plan's
  frame of reference to the room's;
* the couch correction of the fraction: every chair move commanded, composed in order
  (``M = M_k ··· M_1``), in IEC 61217 table-top terms.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spg.errors import InputError
from spg.formats.dicom_registration import write_spatial_registration
from spg.formats.plan import Plan
from spg.geometry.iec61217 import BEAM_LINE_GANTRY_DEG, TableTopCorrection, table_top_from_matrix
from spg.workflow.positioning import PositioningResult

__all__ = ["export_registration", "fraction_couch_correction", "require_dicom_frame"]


def require_dicom_frame(plan: Plan) -> str:
    """The plan's DICOM frame of reference; a clear error for a plan that has none."""
    frame = plan.dicom.get("frame-of-reference-uid")
    if not frame:
        raise InputError(
            "the plan has no DICOM frame of reference (import it with 'spg plan import'), so "
            "no Spatial Registration can name it",
            source=plan.source,
            field="dicom frame-of-reference-uid",
        )
    return frame


def fraction_couch_correction(result: PositioningResult) -> TableTopCorrection:
    """Every chair move of the run, composed in order, as one IEC 61217 table-top correction."""
    total = np.eye(4)
    for it in result.iterations:
        if it.move is not None:
            total = it.alignment.motion.as_matrix() @ total
    return table_top_from_matrix(total)


def export_registration(result: PositioningResult, path: str | Path) -> str:
    """Write the Spatial Registration of an aligned run; return its SOP Instance UID.

    Raises
    ------
    InputError
        A run that is not aligned, or a plan without a DICOM frame of reference.
    """
    frame = require_dicom_frame(result.plan)
    last = result.last
    if not result.aligned or last is None:
        raise InputError(
            f"positioning run {result.run_id} did not align the patient: no registration written",
            source=str(path),
        )
    return write_spatial_registration(
        path,
        patient_id=result.plan.patient,
        plan_frame_of_reference_uid=frame,
        room_from_plan=last.transform.transform.as_matrix(),
        couch_correction=fraction_couch_correction(result),
        beam_line_gantry_deg=BEAM_LINE_GANTRY_DEG,
        referenced_plan_uid=result.plan.dicom.get("plan-uid"),
        referenced_plan_class_uid=result.plan.dicom.get(
            "sop-class-uid", "1.2.840.10008.5.1.4.1.1.481.5"
        ),
    )
