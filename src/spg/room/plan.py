"""The patient plan: scan (CT) coordinates of the reference targets, the tumour point, the second
tumour point and the entry points (thesis §8.2).

The plan is domain data shared by the room model and the workflow stages; its file format is
read and written by :mod:`spg.formats.plan`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from spg.errors import InputError
from spg.geometry.validate import FloatArray

__all__ = ["Plan"]


@dataclass(frozen=True)
class Plan:
    """A validated patient plan (scan frame, mm).

    Attributes
    ----------
    patient : str
    reference_ids : tuple of str
    references_scan : (N, 3) ndarray, mm
    tumour_id : str
    tumour_scan : (3,) ndarray, mm
    second_tumour_id : str or None
    second_tumour_scan : (3,) ndarray or None, mm
    entries_scan : dict of str to (3,) ndarray, mm
    source : str
    dicom : dict of str to str
        DICOM provenance of a plan imported from DICOM RT (UIDs, beam number; the keys of
        :data:`spg.formats.plan.DICOM_KEYS`); empty for a hand-written plan.
    """

    patient: str
    reference_ids: tuple[str, ...]
    references_scan: FloatArray
    tumour_id: str
    tumour_scan: FloatArray
    second_tumour_id: str | None
    second_tumour_scan: FloatArray | None
    entries_scan: dict[str, FloatArray]
    source: str = "<plan>"
    dicom: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.reference_ids) < 3:
            raise InputError(
                f"a plan needs at least 3 reference targets, found {len(self.reference_ids)}",
                source=self.source,
            )
        if not self.entries_scan:
            raise InputError("a plan needs at least one entry point", source=self.source)
        refs = np.asarray(self.references_scan, dtype=float)
        centred = refs - refs.mean(axis=0)
        if np.linalg.matrix_rank(centred, tol=1.0) < 2:
            raise InputError(
                "the reference targets are (nearly) collinear: they cannot define a transform",
                source=self.source,
            )

    def entry(self, entry_id: str | None = None) -> tuple[str, FloatArray]:
        """The entry point ``entry_id`` (default: the first in the file)."""
        if entry_id is None:
            entry_id = next(iter(self.entries_scan))
        if entry_id not in self.entries_scan:
            raise InputError(
                f"no entry point {entry_id!r}; the plan has {', '.join(self.entries_scan)}",
                source=self.source,
            )
        return entry_id, self.entries_scan[entry_id]
