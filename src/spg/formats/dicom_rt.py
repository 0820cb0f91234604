"""Reading DICOM RT Plans, RT Ion Plans and RT Structure Sets (pydicom), checked as they are read.

pydicom reads a truncated file without complaint and returns what it got (an isocentre with two
values, one of 26 control points), so every value SPG uses is checked here: the SOP class, value
multiplicities, numbers, control-point and beam counts, the patient setup each beam refers to.
Anything wrong is an :class:`~spg.errors.InputError` naming the file and the attribute.

* :func:`read_rt_plan` → :class:`RTPlan`: per beam the number, name, radiation type, isocentre
  (DICOM patient coordinates, mm), the IEC 61217 gantry, patient support, table-top pitch and roll
  angles of the first control point, the patient position and the unit vector from the isocentre
  towards the source (:func:`spg.geometry.iec61217.source_direction_patient`).
* :func:`read_structure_set` → :class:`StructureSet`: the point ROIs of interpreted type MARKER,
  ISOCENTER and REGISTRATION, and the EXTERNAL (body) contours.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spg.errors import InputError
from spg.geometry.iec61217 import PatientPosition, source_direction_patient
from spg.geometry.validate import FloatArray

__all__ = [
    "POINT_TYPES",
    "RTBeam",
    "RTPlan",
    "StructurePoint",
    "StructureSet",
    "read_rt_plan",
    "read_structure_set",
]

RT_PLAN = "1.2.840.10008.5.1.4.1.1.481.5"
RT_ION_PLAN = "1.2.840.10008.5.1.4.1.1.481.8"
RT_STRUCTURE_SET = "1.2.840.10008.5.1.4.1.1.481.3"
_SOP_NAMES = {RT_PLAN: "RT Plan Storage", RT_ION_PLAN: "RT Ion Plan Storage"}
#: Point ROIs reported, by RT ROI Interpreted Type.
POINT_TYPES = ("MARKER", "ISOCENTER", "REGISTRATION")


@dataclass(frozen=True)
class RTBeam:
    """One beam of a plan, at its first control point.

    Attributes
    ----------
    number : int
    name : str
    radiation_type : str
        PHOTON, PROTON, ION, …
    isocentre_mm : (3,) ndarray
        DICOM patient coordinates (LPS), mm.
    gantry_deg, patient_support_deg, table_top_pitch_deg, table_top_roll_deg : float
        IEC 61217 angles, degrees (pitch and roll 0 where the plan gives none).
    patient_position : PatientPosition
    source_direction : (3,) ndarray
        Unit vector from the isocentre towards the source, DICOM patient coordinates.
    """

    number: int
    name: str
    radiation_type: str
    isocentre_mm: FloatArray
    gantry_deg: float
    patient_support_deg: float
    table_top_pitch_deg: float
    table_top_roll_deg: float
    patient_position: PatientPosition
    source_direction: FloatArray


@dataclass(frozen=True)
class RTPlan:
    """A checked RT (Ion) Plan.

    Attributes
    ----------
    file : str
    sop_class : str
        "RT Plan Storage" or "RT Ion Plan Storage".
    sop_instance_uid : str
    plan_label : str
    patient_id : str
    frame_of_reference_uid : str or None
        The plan's own frame of reference (optional in an RT Plan).
    structure_set_uid : str or None
        The structure set the plan refers to, if any.
    beams : tuple of RTBeam
    """

    file: str
    sop_class: str
    sop_instance_uid: str
    plan_label: str
    patient_id: str
    frame_of_reference_uid: str | None
    structure_set_uid: str | None
    beams: tuple[RTBeam, ...]

    def beam(self, number: int | None) -> RTBeam:
        """The beam ``number`` (default: the first)."""
        if number is None:
            return self.beams[0]
        for b in self.beams:
            if b.number == number:
                return b
        have = ", ".join(str(b.number) for b in self.beams)
        raise InputError(f"the plan has no beam {number} (beams: {have})", field="--beam")


@dataclass(frozen=True)
class StructurePoint:
    """A point ROI: ``id`` (the ROI name), ``type`` (MARKER, ISOCENTER, REGISTRATION), mm."""

    id: str
    type: str
    xyz_mm: FloatArray


@dataclass(frozen=True)
class StructureSet:
    """A checked RT Structure Set: its point ROIs and the EXTERNAL contours.

    Attributes
    ----------
    file, sop_instance_uid, patient_id, frame_of_reference_uid : str
    points : tuple of StructurePoint
    external_name : str or None
        The EXTERNAL ROI's name; None when the set has none.
    external : tuple of (N, 3) ndarray
        Its closed planar contours, mm.
    """

    file: str
    sop_instance_uid: str
    patient_id: str
    frame_of_reference_uid: str
    points: tuple[StructurePoint, ...]
    external_name: str | None
    external: tuple[FloatArray, ...]

    def markers(self) -> tuple[StructurePoint, ...]:
        """The MARKER points: the reference targets."""
        return tuple(p for p in self.points if p.type == "MARKER")


# ---------------------------------------------------------------------------------------------
# checked access


class _Reader:
    """Checked attribute access on one dataset, errors naming the file and the attribute."""

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, message: str, where: str | None = None) -> InputError:
        return InputError(message, source=self.path, field=where)

    def get(self, ds: Any, keyword: str, where: str, *, required: bool = True) -> Any:
        value = ds.get(keyword) if ds is not None else None
        if _absent(value):
            if required:
                raise self.fail(f"{keyword} is missing", where)
            return None
        return value

    def text(self, ds: Any, keyword: str, where: str, *, required: bool = True) -> str | None:
        value = self.get(ds, keyword, where, required=required)
        return None if value is None else str(value).strip()

    def numbers(self, ds: Any, keyword: str, where: str, count: int) -> list[float]:
        value = self.get(ds, keyword, where)
        values = list(value) if _multi(value) else [value]
        if len(values) != count:
            raise self.fail(
                f"{keyword} has {len(values)} value(s), expected {count} (truncated file?)",
                where,
            )
        out = []
        for v in values:
            try:
                x = float(v)
            except (TypeError, ValueError):
                raise self.fail(f"{keyword} value {v!r} is not a number", where) from None
            if not math.isfinite(x):
                raise self.fail(f"{keyword} value {v!r} is not finite", where)
            out.append(x)
        return out

    def number(self, ds: Any, keyword: str, where: str, *, default: float | None = None) -> float:
        if default is not None and _absent(ds.get(keyword)):
            return default
        return self.numbers(ds, keyword, where, 1)[0]

    def integer(self, ds: Any, keyword: str, where: str) -> int:
        x = self.number(ds, keyword, where)
        if x != int(x):
            raise self.fail(f"{keyword} {x:g} is not a whole number", where)
        return int(x)

    def sequence(self, ds: Any, keyword: str, where: str, *, minimum: int = 1) -> list[Any]:
        seq = ds.get(keyword)
        if seq is None or len(seq) < minimum:
            found = 0 if seq is None else len(seq)
            raise self.fail(f"{keyword} has {found} item(s), expected at least {minimum}", where)
        return list(seq)


def _absent(value: Any) -> bool:
    """An attribute that is not there, or there with no value."""
    if value is None:
        return True
    if isinstance(value, str):
        return not value.strip()
    return _multi(value) and len(value) == 0


def _multi(value: Any) -> bool:
    return isinstance(value, list | tuple | np.ndarray) or type(value).__name__ == "MultiValue"


def _dcmread(path: str | Path) -> Any:
    """Read a DICOM file (a file without the 128-byte preamble too), every element parsed."""
    import pydicom
    from pydicom import config
    from pydicom.errors import InvalidDicomError

    name = str(path)
    numpy_ds = config.use_DS_numpy
    try:
        try:
            ds = pydicom.dcmread(name)
        except InvalidDicomError:
            ds = pydicom.dcmread(name, force=True)
        # pydicom parses lazily: touch every element now, so a broken file fails here.  Decimal
        # strings as numpy arrays: contours of thousands of points convert 20 times faster.
        config.use_DS_numpy = True
        ds.walk(lambda _ds, _elem: None)
    except FileNotFoundError:
        raise InputError("no such file", source=name) from None
    except IsADirectoryError:
        raise InputError("is a directory, not a DICOM file", source=name) from None
    except Exception as exc:  # pydicom raises many kinds on a damaged file
        raise InputError(f"cannot be read as DICOM: {exc}", source=name) from None
    finally:
        config.use_DS_numpy = numpy_ds
    if "SOPClassUID" not in ds:
        raise InputError("is not a DICOM object (no SOP Class UID)", source=name)
    return ds


def _sop_name(uid: Any) -> str:
    name = getattr(uid, "name", "")
    return str(name) if name and name != str(uid) else str(uid)


# ---------------------------------------------------------------------------------------------
# plans


def _patient_positions(r: _Reader, ds: Any) -> dict[int, PatientPosition]:
    out: dict[int, PatientPosition] = {}
    for k, setup in enumerate(r.sequence(ds, "PatientSetupSequence", "PatientSetupSequence")):
        where = f"PatientSetupSequence[{k}]"
        number = r.integer(setup, "PatientSetupNumber", where)
        position = r.text(setup, "PatientPosition", where, required=False)
        extra = (r.text(setup, "PatientAdditionalPosition", where, required=False) or "").upper()
        support = (r.text(setup, "PatientSupportType", where, required=False) or "").upper()
        if support == "CHAIR" or position == "SITTING" or (position is None and "SIT" in extra):
            if position not in (None, "SITTING"):
                raise r.fail(
                    f"patient support type CHAIR with patient position {position}: a seated "
                    "patient has no lying (HFS, HFP, FFS, FFP or decubitus) position",
                    where,
                )
            out[number] = PatientPosition.SITTING
            continue
        if position is None:
            raise r.fail("PatientPosition is missing (and no CHAIR support)", where)
        try:
            out[number] = PatientPosition(position)
        except ValueError:
            raise r.fail(
                f"patient position {position!r} is not supported (SPG handles HFS, HFP, FFS, FFP, "
                "HFDR, HFDL, FFDR, FFDL and SITTING on a CHAIR)",
                where,
            ) from None
    return out


def _beam(
    r: _Reader,
    beam: Any,
    where: str,
    ion: bool,
    positions: dict[int, PatientPosition] | InputError,
) -> RTBeam:
    number = r.integer(beam, "BeamNumber", where)
    cps_key = "IonControlPointSequence" if ion else "ControlPointSequence"
    stated = r.integer(beam, "NumberOfControlPoints", where)
    cps = r.sequence(beam, cps_key, where)
    if len(cps) != stated:
        raise r.fail(
            f"NumberOfControlPoints is {stated} but {cps_key} has {len(cps)} item(s) "
            "(truncated file?)",
            where,
        )
    cp = cps[0]
    cpw = f"{where}.{cps_key}[0]"
    if _absent(cp.get("IsocenterPosition")):
        raise r.fail(f"beam {number} has no isocentre (IsocenterPosition)", cpw)
    iso = np.array(r.numbers(cp, "IsocenterPosition", cpw, 3))
    gantry = r.number(cp, "GantryAngle", cpw)
    support = r.number(cp, "PatientSupportAngle", cpw)
    pitch = r.number(cp, "TableTopPitchAngle", cpw, default=0.0)
    roll = r.number(cp, "TableTopRollAngle", cpw, default=0.0)
    if isinstance(positions, InputError):  # checked after the beam's own counts and values
        raise positions
    setup = r.integer(beam, "ReferencedPatientSetupNumber", where) if len(positions) > 1 else None
    if setup is None:
        position = next(iter(positions.values()))
    elif setup in positions:
        position = positions[setup]
    else:
        raise r.fail(f"beam {number} refers to patient setup {setup}, which the plan lacks", where)
    u = source_direction_patient(
        math.radians(gantry),
        math.radians(support),
        math.radians(pitch),
        math.radians(roll),
        position,
    )
    return RTBeam(
        number=number,
        name=r.text(beam, "BeamName", where, required=False) or f"beam {number}",
        radiation_type=r.text(beam, "RadiationType", where, required=False) or "UNKNOWN",
        isocentre_mm=iso,
        gantry_deg=gantry,
        patient_support_deg=support,
        table_top_pitch_deg=pitch,
        table_top_roll_deg=roll,
        patient_position=position,
        source_direction=u,
    )


def read_rt_plan(path: str | Path) -> RTPlan:
    """Read and check an RT Plan or RT Ion Plan.

    Raises
    ------
    InputError
        An unreadable or truncated file, an object that is not a plan, a beam without an
        isocentre, inconsistent counts, an unsupported patient position; the message names the
        file and the attribute.
    """
    ds = _dcmread(path)
    r = _Reader(str(path))
    uid = str(ds.SOPClassUID)
    if uid not in _SOP_NAMES:
        raise r.fail(
            f"is a DICOM {_sop_name(ds.SOPClassUID)} object, not an RT Plan or RT Ion Plan"
        )
    ion = uid == RT_ION_PLAN
    positions: dict[int, PatientPosition] | InputError
    try:
        positions = _patient_positions(r, ds)
    except InputError as exc:
        positions = exc
    key = "IonBeamSequence" if ion else "BeamSequence"
    beams = tuple(
        _beam(r, b, f"{key}[{k}]", ion, positions) for k, b in enumerate(r.sequence(ds, key, key))
    )
    numbers = [b.number for b in beams]
    if len(set(numbers)) != len(numbers):
        raise r.fail(f"duplicate beam numbers {numbers}", key)
    for k, group in enumerate(ds.get("FractionGroupSequence") or []):
        where = f"FractionGroupSequence[{k}]"
        stated = r.integer(group, "NumberOfBeams", where)
        refs = list(group.get("ReferencedBeamSequence") or [])
        if len(refs) != stated:
            raise r.fail(
                f"NumberOfBeams is {stated} but ReferencedBeamSequence has {len(refs)} item(s)",
                where,
            )
        for j, ref in enumerate(refs):
            n = r.integer(ref, "ReferencedBeamNumber", f"{where}.ReferencedBeamSequence[{j}]")
            if n not in numbers:
                raise r.fail(f"refers to beam {n}, which the plan lacks", where)
    ss_refs = list(ds.get("ReferencedStructureSetSequence") or [])
    return RTPlan(
        file=str(path),
        sop_class=_SOP_NAMES[uid],
        sop_instance_uid=r.text(ds, "SOPInstanceUID", "SOPInstanceUID") or "",
        plan_label=r.text(ds, "RTPlanLabel", "RTPlanLabel", required=False) or "",
        patient_id=r.text(ds, "PatientID", "PatientID") or "",
        frame_of_reference_uid=r.text(ds, "FrameOfReferenceUID", "", required=False),
        structure_set_uid=(
            r.text(ss_refs[0], "ReferencedSOPInstanceUID", "ReferencedStructureSetSequence")
            if ss_refs
            else None
        ),
        beams=beams,
    )


# ---------------------------------------------------------------------------------------------
# structure sets


def _contour_points(r: _Reader, contour: Any, where: str) -> FloatArray:
    n = r.integer(contour, "NumberOfContourPoints", where)
    data = r.numbers(contour, "ContourData", where, 3 * n)
    return np.array(data).reshape(n, 3)


def _roi_id(name: str) -> str:
    """A ROI name as a plan id: whitespace becomes ``_``."""
    return re.sub(r"\s+", "_", name.strip()) or "ROI"


def read_structure_set(path: str | Path) -> StructureSet:
    """Read and check an RT Structure Set: its point ROIs and EXTERNAL contours.

    Raises
    ------
    InputError
        Not a structure set, inconsistent contour data, two EXTERNAL ROIs, a point ROI with other
        than one point, an EXTERNAL contour that is not axial and closed.
    """
    ds = _dcmread(path)
    r = _Reader(str(path))
    if str(ds.SOPClassUID) != RT_STRUCTURE_SET:
        raise r.fail(f"is a DICOM {_sop_name(ds.SOPClassUID)} object, not an RT Structure Set")
    refs = r.sequence(
        ds, "ReferencedFrameOfReferenceSequence", "ReferencedFrameOfReferenceSequence"
    )
    frame = r.text(refs[0], "FrameOfReferenceUID", "ReferencedFrameOfReferenceSequence[0]") or ""
    names: dict[int, str] = {}
    for k, roi in enumerate(r.sequence(ds, "StructureSetROISequence", "StructureSetROISequence")):
        where = f"StructureSetROISequence[{k}]"
        names[r.integer(roi, "ROINumber", where)] = r.text(roi, "ROIName", where) or ""
        roi_frame = r.text(roi, "ReferencedFrameOfReferenceUID", where, required=False)
        if roi_frame is not None and roi_frame != frame:
            raise r.fail(
                f"ROI {names[r.integer(roi, 'ROINumber', where)]!r} is in another frame "
                f"of reference ({roi_frame})",
                where,
            )
    types: dict[int, str] = {}
    for k, obs in enumerate(ds.get("RTROIObservationsSequence") or []):
        where = f"RTROIObservationsSequence[{k}]"
        kind = r.text(obs, "RTROIInterpretedType", where, required=False)
        types[r.integer(obs, "ReferencedROINumber", where)] = (kind or "").upper()
    contours: dict[int, list[Any]] = {}
    for k, rc in enumerate(ds.get("ROIContourSequence") or []):
        where = f"ROIContourSequence[{k}]"
        contours[r.integer(rc, "ReferencedROINumber", where)] = [
            (f"{where}.ContourSequence[{j}]", c)
            for j, c in enumerate(rc.get("ContourSequence") or [])
        ]
    points: list[StructurePoint] = []
    external_name: str | None = None
    external: list[FloatArray] = []
    seen: set[str] = set()
    for number, kind in types.items():
        name = names.get(number, f"ROI {number}")
        if kind in POINT_TYPES:
            items = contours.get(number, [])
            found = [_contour_points(r, c, w) for w, c in items]
            if len(found) != 1 or found[0].shape[0] != 1:
                raise r.fail(
                    f"{kind} ROI {name!r} must hold exactly one point", "ROIContourSequence"
                )
            pid = _roi_id(name)
            if pid in seen:
                raise r.fail(f"two point ROIs named {pid!r}", "StructureSetROISequence")
            seen.add(pid)
            points.append(StructurePoint(pid, kind, found[0][0]))
        elif kind == "EXTERNAL":
            if external_name is not None:
                raise r.fail(
                    f"two EXTERNAL ROIs ({external_name!r} and {name!r})",
                    "RTROIObservationsSequence",
                )
            external_name = name
            for w, c in contours.get(number, []):
                geometry = r.text(c, "ContourGeometricType", w)
                if geometry != "CLOSED_PLANAR":
                    raise r.fail(f"EXTERNAL contour of type {geometry}, expected CLOSED_PLANAR", w)
                xyz = _contour_points(r, c, w)
                if xyz.shape[0] < 3:
                    raise r.fail("an EXTERNAL contour needs at least 3 points", w)
                if np.ptp(xyz[:, 2]) > 1e-3:
                    raise r.fail("the EXTERNAL contour is not on an axial plane (z varies)", w)
                external.append(xyz)
            if not external:
                raise r.fail(f"the EXTERNAL ROI {name!r} has no contours", "ROIContourSequence")
    return StructureSet(
        file=str(path),
        sop_instance_uid=r.text(ds, "SOPInstanceUID", "SOPInstanceUID") or "",
        patient_id=r.text(ds, "PatientID", "PatientID") or "",
        frame_of_reference_uid=frame,
        points=tuple(points),
        external_name=external_name,
        external=tuple(external),
    )
