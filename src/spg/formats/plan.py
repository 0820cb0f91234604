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

``patient`` (once), ``reference`` (at least three; the similarity transform needs three
non-collinear points, four or more give redundancy), ``tumour`` (exactly one), ``second-tumour``
(at most one; needed for the collimator angle, §8.4.5) and ``entry`` (at least one).  Any other
keyword, a duplicate id, a missing item or a bad number is an :class:`~spg.errors.InputError`
naming the file and line.

A plan imported from DICOM RT (``spg plan import``) keeps where it came from in ``dicom KEY
VALUE`` lines (each key at most once): ``sop-class-uid``, ``plan-uid`` (the RT Plan's SOP Instance
UID), ``frame-of-reference-uid``, ``structure-set-uid``, ``beam-number``, ``patient-position``.
They travel into the records with the plan.  The :class:`~spg.room.plan.Plan` itself is domain
data of :mod:`spg.room`; this module reads and writes it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spg.errors import InputError
from spg.formats.text import data_lines, expect_fields, new_id, parse_numbers, read_text
from spg.geometry.validate import FloatArray
from spg.outputs import write_private_text
from spg.room.plan import Plan

__all__ = ["DICOM_KEYS", "format_plan", "parse_plan", "read_plan", "write_plan"]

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
        expect_fields(fields, 5, f"'{keyword} ID X Y Z'", source=source, line=number)
        point_id = fields[1]
        new_id(seen, point_id, source=source, line=number)
        values = parse_numbers(fields[2:], first_position=3, source=source, line=number)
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
    write_private_text(path, format_plan(plan))
