"""Real DICOM RT test files (pydicom's, and those in ../shared) and variants made from them.

The shared files are read where they lie (``../shared/data/external/dicom`` relative to the
repository root) and never copied into the project; tests that need them skip only when
``../shared`` is absent.  Variants (MARKER points added, a seated patient, a deleted isocentre)
are written to the test's temporary directory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydicom import dcmread
from pydicom.data import get_testdata_file
from pydicom.dataset import Dataset
from pydicom.sequence import Sequence

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "external" / "dicom"
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason="../shared DICOM data not available")

PHOTON_PLAN = SHARED / "dicompyler_rtplan.dcm"
PHOTON_SS = SHARED / "dicompyler_rtss.dcm"
ION_PLAN = SHARED / "aptg_plan02_mono_rtionplan.dcm"

#: MARKER points added to the photon structure set (LPS mm, on the patient's chest surface).
MARKERS = {
    "M1": (40.0, -340.0, -30.0),
    "M2": (110.0, -330.0, -25.0),
    "M3": (75.0, -345.0, 20.0),
    "M4": (60.0, -335.0, 45.0),
}


def pydicom_file(name: str) -> Path:
    """A test file that ships with pydicom (found offline)."""
    path = get_testdata_file(name)
    assert path is not None, name
    return Path(str(path))


def with_markers(tmp: Path, markers: dict[str, tuple[float, float, float]] = MARKERS) -> Path:
    """The photon structure set with point ROIs of type MARKER (and one REGISTRATION)."""
    ds = dcmread(PHOTON_SS)
    frame = ds.ReferencedFrameOfReferenceSequence[0].FrameOfReferenceUID
    number = max(int(r.ROINumber) for r in ds.StructureSetROISequence)
    items = [*((k, "MARKER", v) for k, v in markers.items()), ("REG 1", "REGISTRATION", (0, 0, 0))]
    for name, kind, xyz in items:
        number += 1
        roi = Dataset()
        roi.ROINumber = number
        roi.ROIName = name
        roi.ReferencedFrameOfReferenceUID = frame
        ds.StructureSetROISequence.append(roi)
        obs = Dataset()
        obs.ObservationNumber = number
        obs.ReferencedROINumber = number
        obs.RTROIInterpretedType = kind
        ds.RTROIObservationsSequence.append(obs)
        contour = Dataset()
        contour.ContourGeometricType = "POINT"
        contour.NumberOfContourPoints = 1
        contour.ContourData = [float(v) for v in xyz]
        rc = Dataset()
        rc.ReferencedROINumber = number
        rc.ContourSequence = Sequence([contour])
        ds.ROIContourSequence.append(rc)
    out = tmp / "rtss_markers.dcm"
    ds.save_as(out)
    return out


def edited(source: Path, tmp: Path, name: str, edit) -> Path:  # type: ignore[no-untyped-def]
    """A copy of ``source`` changed by ``edit(dataset)``."""
    ds = dcmread(source, force=True)
    edit(ds)
    out = tmp / name
    ds.save_as(out)
    return out


def sitting_ion_plan(tmp: Path, gantry: float = 90.0, support: float = 0.0) -> Path:
    """The proton plan for a patient seated on a CHAIR at a horizontal fixed beam."""

    def edit(ds: Dataset) -> None:
        setup = ds.PatientSetupSequence[0]
        del setup.PatientPosition
        setup.PatientSupportType = "CHAIR"
        setup.PatientAdditionalPosition = "SITTING"
        for cp in ds.IonBeamSequence[0].IonControlPointSequence[:1]:
            cp.GantryAngle = gantry
            cp.PatientSupportAngle = support

    return edited(ION_PLAN, tmp, "sitting.dcm", edit)


def on_contour(point: np.ndarray, contours) -> float:  # type: ignore[no-untyped-def]
    """x-y distance (mm) from ``point`` to the nearest contour edge on the nearest plane."""
    plane = min((float(c[0, 2]) for c in contours), key=lambda z: abs(z - point[2]))
    best = np.inf
    for c in contours:
        if abs(c[0, 2] - plane) > 1e-6:
            continue
        a, b = c[:, :2], np.roll(c[:, :2], -1, axis=0)
        e = b - a
        t = np.clip(np.einsum("ij,ij->i", point[:2] - a, e) / np.einsum("ij,ij->i", e, e), 0, 1)
        d = np.linalg.norm(a + t[:, None] * e - point[:2], axis=1)
        best = min(best, float(d.min()))
    return best
