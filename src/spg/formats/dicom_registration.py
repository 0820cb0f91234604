"""The positioning result of a fraction as a DICOM Spatial Registration object, and back.

:func:`write_spatial_registration` writes a Spatial Registration Storage object (PS3.3 C.20.2)
with two registrations:

* the room's frame of reference (SPG's beam frame, :mod:`spg.geometry.iec61217`), identity: the
  object's own frame of reference is the room's;
* the plan's frame of reference (the CT, DICOM patient coordinates) with the matrix that maps
  plan coordinates into the room's — ``beam_from_scan`` of the last determination (Eq. 8.1):
  RIGID when the scale was 1, else RIGID_SCALE.

The couch corrections (the chair moves of the fraction, composed, in IEC 61217 table-top terms)
have no standard attribute in this object; they travel in a private block (creator ``SPG IEC
61217``, group 0x0011: lateral, longitudinal, vertical mm, pitch, roll, rotation deg; the beam
line's gantry angle) and, readable by anyone, in Content Description.

:func:`read_spatial_registration` reads such an object back (any Spatial Registration with a
rigid matrix for a frame of reference, for that matter) and checks what it reads.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spg.errors import InputError
from spg.geometry.iec61217 import TableTopCorrection
from spg.geometry.validate import FloatArray, as_array
from spg.outputs import private_file

__all__ = [
    "SPATIAL_REGISTRATION",
    "SpatialRegistration",
    "read_spatial_registration",
    "room_frame_of_reference_uid",
    "write_spatial_registration",
]

SPATIAL_REGISTRATION = "1.2.840.10008.5.1.4.1.1.66.1"
_PRIVATE_CREATOR = "SPG IEC 61217"
_PRIVATE_GROUP = 0x0011
#: Private elements (offsets in the block): the composed couch correction, and the beam line.
_COUCH = 0x01  # DS, 6 values: lateral, longitudinal, vertical mm; pitch, roll, rotation deg
_GANTRY = 0x02  # DS: the beam line's gantry angle, deg
_RIGID_TOL = 1e-6


@dataclass(frozen=True)
class SpatialRegistration:
    """A Spatial Registration read back.

    Attributes
    ----------
    sop_instance_uid, patient_id : str
    room_frame_of_reference_uid : str
        The object's frame of reference (the room's).
    plan_frame_of_reference_uid : str
    room_from_plan : (4, 4) ndarray
        Maps plan (DICOM patient, mm) coordinates to the room's, column vectors.
    matrix_type : str
        RIGID or RIGID_SCALE.
    couch_correction_deg : dict of str to float or None
        lateral_mm, longitudinal_mm, vertical_mm, pitch_deg, roll_deg, rotation_deg.
    beam_line_gantry_deg : float or None
    """

    sop_instance_uid: str
    patient_id: str
    room_frame_of_reference_uid: str
    plan_frame_of_reference_uid: str
    room_from_plan: FloatArray
    matrix_type: str
    couch_correction_deg: dict[str, float] | None
    beam_line_gantry_deg: float | None

    def apply(self, points_plan_mm: FloatArray) -> FloatArray:
        """Map ``(N, 3)`` plan points (mm) into the room's frame (mm)."""
        p = as_array(points_plan_mm, (None, 3), "points_plan_mm")
        M = self.room_from_plan
        return p @ M[:3, :3].T + M[:3, 3]


def room_frame_of_reference_uid(room: str = "default") -> str:
    """A stable frame-of-reference UID for a treatment room's beam frame (from its name)."""
    from pydicom.uid import generate_uid

    return str(generate_uid(entropy_srcs=["SPG beam frame", room]))


def _ds(values: FloatArray) -> list[str]:
    """Decimal strings of at most 16 characters (DICOM DS)."""
    return [f"{float(v):.10g}"[:16] for v in values]


def write_spatial_registration(
    path: str | Path,
    *,
    patient_id: str,
    plan_frame_of_reference_uid: str,
    room_from_plan: FloatArray,
    couch_correction: TableTopCorrection | None = None,
    beam_line_gantry_deg: float = 90.0,
    room_frame_of_reference_uid_: str | None = None,
    referenced_plan_uid: str | None = None,
    referenced_plan_class_uid: str = "1.2.840.10008.5.1.4.1.1.481.5",
    label: str = "SPG POSITION",
    when: dt.datetime | None = None,
) -> str:
    """Write the fraction's positioning result; return the new object's SOP Instance UID.

    Parameters
    ----------
    path : path
    patient_id : str
    plan_frame_of_reference_uid : str
        The planning CT's frame of reference (``dicom frame-of-reference-uid`` of the plan).
    room_from_plan : (4, 4) array_like
        ``beam_from_scan``: a rotation (times a scale) and a translation in mm.
    couch_correction : TableTopCorrection, optional
        The fraction's couch correction, IEC 61217 table-top terms.
    referenced_plan_uid, referenced_plan_class_uid : str, optional
        The RT (Ion) Plan's SOP Instance and Class UIDs, referenced in the object.
    """
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.sequence import Sequence
    from pydicom.uid import UID, ExplicitVRLittleEndian, generate_uid

    M = as_array(room_from_plan, (4, 4), "room_from_plan")
    R = M[:3, :3]
    scale = float(np.cbrt(np.linalg.det(R)))
    if not np.allclose(R @ R.T, scale**2 * np.eye(3), atol=1e-9 * max(scale**2, 1.0)) or scale <= 0:
        raise InputError("is not a rotation times a scale", field="room_from_plan")
    kind = "RIGID" if abs(scale - 1.0) < _RIGID_TOL else "RIGID_SCALE"
    when = when or dt.datetime.now(dt.UTC)
    room_uid = room_frame_of_reference_uid_ or room_frame_of_reference_uid()
    sop_uid = generate_uid()

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = UID(SPATIAL_REGISTRATION)
    meta.MediaStorageSOPInstanceUID = sop_uid
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = SPATIAL_REGISTRATION
    ds.SOPInstanceUID = sop_uid
    ds.PatientID = patient_id
    ds.PatientName = ""
    ds.PatientBirthDate = ""
    ds.PatientSex = ""
    ds.StudyInstanceUID = generate_uid()
    ds.SeriesInstanceUID = generate_uid()
    ds.StudyDate = ds.ContentDate = ds.SeriesDate = when.strftime("%Y%m%d")
    ds.StudyTime = ds.ContentTime = ds.SeriesTime = when.strftime("%H%M%S")
    ds.StudyID = ""
    ds.AccessionNumber = ""
    ds.ReferringPhysicianName = ""
    ds.Modality = "REG"
    ds.SeriesNumber = 1
    ds.InstanceNumber = 1
    ds.Manufacturer = "SPG"
    ds.FrameOfReferenceUID = room_uid
    ds.PositionReferenceIndicator = ""
    ds.ContentLabel = label[:16].upper()
    ds.ContentCreatorName = ""
    ds.ContentDescription = "patient positioning result (SPG)"

    def registration(frame: str, matrix: FloatArray, matrix_type: str) -> Dataset:
        m = Dataset()
        m.FrameOfReferenceTransformationMatrixType = matrix_type
        m.FrameOfReferenceTransformationMatrix = _ds(matrix.reshape(-1))  # row-major
        mr = Dataset()
        mr.MatrixSequence = Sequence([m])
        reg = Dataset()
        reg.FrameOfReferenceUID = frame
        reg.MatrixRegistrationSequence = Sequence([mr])
        return reg

    ds.RegistrationSequence = Sequence(
        [
            registration(room_uid, np.eye(4), "RIGID"),
            registration(plan_frame_of_reference_uid, M, kind),
        ]
    )
    if referenced_plan_uid:
        ref = Dataset()
        ref.ReferencedSOPClassUID = referenced_plan_class_uid
        ref.ReferencedSOPInstanceUID = referenced_plan_uid
        ds.ReferencedInstanceSequence = Sequence([ref])
    if couch_correction is not None:
        c = couch_correction.degrees()
        values = [c[k] for k in _COUCH_KEYS]
        block = ds.private_block(_PRIVATE_GROUP, _PRIVATE_CREATOR, create=True)
        block.add_new(_COUCH, "DS", _ds(np.array(values)))
        block.add_new(_GANTRY, "DS", _ds(np.array([beam_line_gantry_deg]))[0])
        text = "couch {:.1f} {:.1f} {:.1f} mm {:.2f} {:.2f} {:.2f} deg (IEC 61217)".format(*values)
        ds.ContentDescription = text[:64]  # LO
    try:
        with private_file(path, "wb") as handle:
            ds.save_as(handle, enforce_file_format=True)
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror}", source=str(path)) from None
    return sop_uid


_COUCH_KEYS = (
    "lateral_mm",
    "longitudinal_mm",
    "vertical_mm",
    "pitch_deg",
    "roll_deg",
    "rotation_deg",
)


def _matrix(item: Any, where: str, source: str) -> tuple[FloatArray, str]:
    mrs = item.get("MatrixRegistrationSequence") or []
    if len(mrs) != 1 or len(mrs[0].get("MatrixSequence") or []) != 1:
        raise InputError(
            "expected one matrix registration with one matrix", source=source, field=where
        )
    m = mrs[0].MatrixSequence[0]
    kind = str(m.get("FrameOfReferenceTransformationMatrixType", "")).strip()
    values = m.get("FrameOfReferenceTransformationMatrix")
    if values is None or len(values) != 16:
        n = 0 if values is None else len(values)
        raise InputError(f"the matrix has {n} values, expected 16", source=source, field=where)
    M = np.array([float(v) for v in values]).reshape(4, 4)
    if kind not in ("RIGID", "RIGID_SCALE") or not np.allclose(M[3], [0, 0, 0, 1]):
        raise InputError(
            f"a {kind or 'untyped'} matrix is not a rigid registration", source=source, field=where
        )
    return M, kind


def read_spatial_registration(path: str | Path) -> SpatialRegistration:
    """Read a Spatial Registration object written by :func:`write_spatial_registration`.

    Raises
    ------
    InputError
        Not a Spatial Registration, no registration of a second frame of reference, a matrix
        that is not rigid.
    """
    from spg.formats.dicom_rt import _dcmread

    ds = _dcmread(path)
    src = str(path)
    if str(ds.SOPClassUID) != SPATIAL_REGISTRATION:
        raise InputError(f"is not a Spatial Registration object ({ds.SOPClassUID})", source=src)
    room = str(ds.get("FrameOfReferenceUID", ""))
    regs = list(ds.get("RegistrationSequence") or [])
    others = [(k, r) for k, r in enumerate(regs) if str(r.get("FrameOfReferenceUID", "")) != room]
    if len(others) != 1:
        raise InputError(
            f"expected one registration of another frame of reference, found {len(others)}",
            source=src,
            field="RegistrationSequence",
        )
    k, item = others[0]
    M, kind = _matrix(item, f"RegistrationSequence[{k}]", src)
    couch = gantry = None
    try:
        block = ds.private_block(_PRIVATE_GROUP, _PRIVATE_CREATOR)
    except KeyError:
        block = None
    if block is not None and _COUCH in block:
        values = [float(v) for v in block[_COUCH].value]
        if len(values) != len(_COUCH_KEYS):
            raise InputError("the couch correction needs 6 values", source=src, field="SPG couch")
        couch = dict(zip(_COUCH_KEYS, values, strict=True))
        gantry = float(block[_GANTRY].value) if _GANTRY in block else None
    return SpatialRegistration(
        sop_instance_uid=str(ds.SOPInstanceUID),
        patient_id=str(ds.get("PatientID", "")),
        room_frame_of_reference_uid=room,
        plan_frame_of_reference_uid=str(item.FrameOfReferenceUID),
        room_from_plan=M,
        matrix_type=kind,
        couch_correction_deg=couch,
        beam_line_gantry_deg=gantry,
    )
