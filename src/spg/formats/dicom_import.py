"""From a DICOM RT plan (and its structure set) to an SPG plan: ``spg plan import``.

:func:`import_plan` reads and checks the RT (Ion) Plan and, optionally, its RT Structure Set,
checks that both belong to one patient and one frame of reference, finds each beam's entry point
and, for the chosen beam, builds the SPG :class:`~spg.formats.plan.Plan`:

* tumour ``T`` = the beam's isocentre;
* entry ``E<beam number>`` = where the central axis, from the isocentre towards the source,
  crosses the EXTERNAL (body) contour (:func:`spg.geometry.contours.ray_exit`), or the point
  ``--entry-distance`` mm from the isocentre towards the source — one of the two is required,
  SPG never guesses a distance;
* references = the structure set's MARKER points (ISOCENTER and REGISTRATION points are reported,
  not used as targets);
* the DICOM UIDs in the plan's ``dicom`` lines, so that the records name the plan they treated.

Nothing is written unless everything checked out.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spg.errors import InputError
from spg.formats.dicom_rt import (
    RT_ION_PLAN,
    RT_PLAN,
    RTBeam,
    RTPlan,
    StructureSet,
    read_rt_plan,
    read_structure_set,
)
from spg.formats.plan import Plan, format_plan
from spg.geometry.contours import ray_exit
from spg.geometry.validate import FloatArray
from spg.outputs import write_private_text

__all__ = ["ImportedPlan", "import_plan", "write_plan_atomically"]

#: The fewest MARKER points an SPG plan needs (the similarity transform, Eq. 8.1).
_MIN_MARKERS = 3


@dataclass(frozen=True)
class ImportedPlan:
    """What ``spg plan import`` found.

    Attributes
    ----------
    plan : RTPlan
    structures : StructureSet or None
    entries_mm : dict of int to (3,) ndarray or None
        Per beam number, the entry point in DICOM patient coordinates (None: not found).
    beam : RTBeam
        The chosen beam (``--beam``, else the first).
    spg_plan : Plan or None
        The SPG plan for the chosen beam; None when it was not asked for.
    """

    plan: RTPlan
    structures: StructureSet | None
    entries_mm: dict[int, FloatArray | None]
    beam: RTBeam
    spg_plan: Plan | None


def _check_pair(plan: RTPlan, ss: StructureSet) -> None:
    if plan.patient_id != ss.patient_id:
        raise InputError(
            f"the plan is for patient {plan.patient_id!r}, the structure set for {ss.patient_id!r}",
            source=ss.file,
            field="PatientID",
        )
    if plan.frame_of_reference_uid is not None:
        if plan.frame_of_reference_uid != ss.frame_of_reference_uid:
            raise InputError(
                f"the structure set's frame of reference {ss.frame_of_reference_uid} is not the "
                f"plan's ({plan.frame_of_reference_uid})",
                source=ss.file,
                field="FrameOfReferenceUID",
            )
    elif plan.structure_set_uid is not None and plan.structure_set_uid != ss.sop_instance_uid:
        raise InputError(
            f"the plan refers to structure set {plan.structure_set_uid}, not to this one "
            f"({ss.sop_instance_uid})",
            source=ss.file,
            field="SOPInstanceUID",
        )


def _entry(beam: RTBeam, ss: StructureSet | None, distance_mm: float | None) -> FloatArray | None:
    if distance_mm is not None:
        return beam.isocentre_mm + distance_mm * beam.source_direction
    if ss is None or not ss.external:
        return None
    s = ray_exit(beam.isocentre_mm, beam.source_direction, ss.external)
    if s is None or s <= 0.0:
        return None
    return beam.isocentre_mm + s * beam.source_direction


def _plan_id(text: str) -> str:
    return re.sub(r"\s+", "_", text.strip()) or "unknown"


def import_plan(
    plan_path: str | Path,
    structures_path: str | Path | None = None,
    *,
    beam_number: int | None = None,
    entry_distance_mm: float | None = None,
    build_plan: bool = False,
) -> ImportedPlan:
    """Read a DICOM RT plan (and structure set) and derive what SPG needs.

    Parameters
    ----------
    plan_path : path
        RT Plan or RT Ion Plan.
    structures_path : path, optional
        Its RT Structure Set.
    beam_number : int, optional
        The beam to build the SPG plan for (default: the first).
    entry_distance_mm : float, optional
        Entry point this far from the isocentre towards the source, mm (> 0); required without a
        structure set holding an EXTERNAL contour.
    build_plan : bool
        Build the SPG plan (it needs at least three MARKER points and an entry point).

    Raises
    ------
    InputError
        Bad or mismatched files, a beam that does not exist, no entry point where one is needed,
        too few MARKER points for a plan.
    """
    if entry_distance_mm is not None and not (
        math.isfinite(entry_distance_mm) and entry_distance_mm > 0
    ):
        raise InputError(
            f"must be a positive distance in mm, got {entry_distance_mm:g}",
            field="--entry-distance",
        )
    plan = read_rt_plan(plan_path)
    beam = plan.beam(beam_number)
    ss = None if structures_path is None else read_structure_set(structures_path)
    if ss is not None:
        _check_pair(plan, ss)
    if entry_distance_mm is None and (ss is None or not ss.external):
        why = "without a structure set" if ss is None else "the structure set has no EXTERNAL ROI"
        raise InputError(
            f"{why}: give --entry-distance MM (the entry point's distance from the isocentre "
            "towards the source); SPG does not guess it",
            field="--entry-distance",
        )
    entries = {b.number: _entry(b, ss, entry_distance_mm) for b in plan.beams}
    spg_plan = None
    if build_plan:
        entry = entries[beam.number]
        if entry is None:
            raise InputError(
                f"the central axis of beam {beam.number} does not cross the EXTERNAL contour "
                f"{ss.external_name if ss else ''!r}; give --entry-distance",
                source=None if ss is None else ss.file,
            )
        markers = () if ss is None else ss.markers()
        if len(markers) < _MIN_MARKERS:
            where = "no structure set was given" if ss is None else f"{ss.file} has {len(markers)}"
            raise InputError(
                f"the SPG plan needs at least {_MIN_MARKERS} reference targets (point ROIs of "
                f"interpreted type MARKER); {where}",
                field="--structures",
            )
        dicom = {
            "sop-class-uid": RT_ION_PLAN if plan.sop_class == "RT Ion Plan Storage" else RT_PLAN,
            "plan-uid": plan.sop_instance_uid,
            "frame-of-reference-uid": (
                plan.frame_of_reference_uid or (ss.frame_of_reference_uid if ss else "")
            ),
            "beam-number": str(beam.number),
            "patient-position": beam.patient_position.value,
        }
        if ss is not None:
            dicom["structure-set-uid"] = ss.sop_instance_uid
        spg_plan = Plan(
            patient=_plan_id(plan.patient_id),
            reference_ids=tuple(m.id for m in markers),
            references_scan=np.array([m.xyz_mm for m in markers]),
            tumour_id="T",
            tumour_scan=beam.isocentre_mm.copy(),
            second_tumour_id=None,
            second_tumour_scan=None,
            entries_scan={f"E{beam.number}": entry},
            source=str(plan_path),
            dicom={k: v for k, v in dicom.items() if v},
        )
    return ImportedPlan(plan=plan, structures=ss, entries_mm=entries, beam=beam, spg_plan=spg_plan)


def write_plan_atomically(path: str | Path, plan: Plan) -> None:
    """Write ``plan`` to ``path`` through a temporary file: a failed write leaves nothing."""
    target = Path(path)
    text = format_plan(plan)
    try:
        write_private_text(target, text)
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror}", source=str(target)) from None
