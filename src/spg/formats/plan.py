"""The patient plan: scan (CT) coordinates of the reference targets, the tumour point, the second
tumour point and the entry points (thesis §8.2).

File format (plain text, ``#`` comments, whitespace- or comma-separated, mm in the scan frame)::

    patient  P-0001
    reference  R1  -61.20   40.10  12.00
    reference  R2   58.70   42.30  10.50
    reference  R3    0.40   95.20  30.10
    tumour     T     3.10   10.20 -20.00
    second-tumour T2 3.10   30.20 -20.00
    entry      E1   80.00   15.00 -10.00
    dicom      plan-uid  1.2.826.0.1.3680043.8.498.1

``patient`` (once), ``reference`` (at least three; the similarity transform needs three
non-collinear points, four or more give redundancy), ``tumour`` (exactly one), ``second-tumour``
(at most one; needed for the collimator angle, §8.4.5) and ``entry`` (at least one).  Any other
keyword, a duplicate id, a missing item or a bad number is an :class:`~spg.errors.InputError`
naming the file and line.

A plan imported from DICOM RT (``spg plan import``) keeps where it came from in ``dicom KEY
VALUE`` lines (each key at most once): ``sop-class-uid``, ``plan-uid`` (the RT Plan's SOP Instance
UID), ``frame-of-reference-uid``, ``structure-set-uid``, ``beam-number``, ``patient-position``.
They travel into the records with the plan.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from spg.errors import InputError
from spg.formats.points import data_lines, parse_numbers, read_text
from spg.geometry.validate import FloatArray

__all__ = ["DICOM_KEYS", "Plan", "format_plan", "parse_plan", "read_plan", "write_plan"]

_KINDS = ("reference", "tumour", "second-tumour", "entry")
#: Keys of the ``dicom KEY VALUE`` provenance lines.
DICOM_KEYS = (
    "sop-class-uid",
    "plan-uid",
    "frame-of-reference-uid",
    "structure-set-uid",
    "beam-number",
    "patient-position",
)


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
        DICOM provenance (keys of :data:`DICOM_KEYS`); empty for a hand-written plan.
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


def parse_plan(text: str, source: str = "<plan>") -> Plan:
    """Parse plan text; see the module docstring for the format."""
    patient: str | None = None
    seen: dict[str, int] = {}
    refs: list[tuple[str, list[float]]] = []
    tumour: tuple[str, list[float]] | None = None
    second: tuple[str, list[float]] | None = None
    entries: dict[str, FloatArray] = {}
    dicom: dict[str, str] = {}
    for number, fields in data_lines(text):
        keyword = fields[0].lower()
        if keyword == "dicom":
            if len(fields) != 3 or fields[1] not in DICOM_KEYS:
                raise InputError(
                    f"expected 'dicom KEY VALUE' with KEY one of {', '.join(DICOM_KEYS)}",
                    source=source,
                    line=number,
                )
            if fields[1] in dicom:
                raise InputError(f"dicom {fields[1]} is given twice", source=source, line=number)
            dicom[fields[1]] = fields[2]
            continue
        if keyword == "patient":
            if len(fields) != 2:
                raise InputError("expected 'patient ID'", source=source, line=number)
            if patient is not None:
                raise InputError("the patient is given twice", source=source, line=number)
            patient = fields[1]
            continue
        if keyword not in _KINDS:
            raise InputError(
                f"unknown item {fields[0]!r} (expected patient, {', '.join(_KINDS)}, dicom)",
                source=source,
                line=number,
            )
        if len(fields) != 5:
            raise InputError(
                f"expected '{keyword} ID X Y Z', found {len(fields)} field(s)",
                source=source,
                line=number,
            )
        point_id = fields[1]
        if point_id in seen:
            raise InputError(
                f"duplicate id {point_id!r} (first on line {seen[point_id]})",
                source=source,
                line=number,
            )
        values = parse_numbers(fields[2:], first_position=3, source=source, line=number)
        seen[point_id] = number
        if keyword == "reference":
            refs.append((point_id, values))
        elif keyword == "tumour":
            if tumour is not None:
                raise InputError("a second 'tumour' item", source=source, line=number)
            tumour = (point_id, values)
        elif keyword == "second-tumour":
            if second is not None:
                raise InputError("a second 'second-tumour' item", source=source, line=number)
            second = (point_id, values)
        else:
            entries[point_id] = np.array(values)
    if patient is None:
        raise InputError("the plan names no patient ('patient ID' line)", source=source)
    if tumour is None:
        raise InputError("the plan has no 'tumour' item", source=source)
    return Plan(
        patient=patient,
        reference_ids=tuple(i for i, _ in refs),
        references_scan=np.array([v for _, v in refs], dtype=float).reshape(-1, 3),
        tumour_id=tumour[0],
        tumour_scan=np.array(tumour[1]),
        second_tumour_id=None if second is None else second[0],
        second_tumour_scan=None if second is None else np.array(second[1]),
        entries_scan=entries,
        source=source,
        dicom=dicom,
    )


def read_plan(path: str | Path) -> Plan:
    """Read and validate a plan file."""
    return parse_plan(read_text(path), source=str(path))


def format_plan(plan: Plan) -> str:
    """The plan as text in the format :func:`parse_plan` reads."""

    def row(kind: str, pid: str, xyz: FloatArray) -> str:
        return f"{kind} {pid} {xyz[0]:.3f} {xyz[1]:.3f} {xyz[2]:.3f}\n"

    out = ["# SPG patient plan: scan (CT) coordinates in mm\n", f"patient {plan.patient}\n"]
    out += [
        row("reference", i, p)
        for i, p in zip(plan.reference_ids, plan.references_scan, strict=True)
    ]
    out.append(row("tumour", plan.tumour_id, plan.tumour_scan))
    if plan.second_tumour_id is not None and plan.second_tumour_scan is not None:
        out.append(row("second-tumour", plan.second_tumour_id, plan.second_tumour_scan))
    out += [row("entry", i, p) for i, p in plan.entries_scan.items()]
    out += [f"dicom {k} {v}\n" for k, v in plan.dicom.items()]
    return "".join(out)


def write_plan(path: str | Path, plan: Plan) -> None:
    """Write ``plan`` to ``path``."""
    Path(path).write_text(format_plan(plan), encoding="utf-8")
