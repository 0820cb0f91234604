"""``spg plan import``: a DICOM RT (Ion) Plan and its structure set as an SPG plan.

The command parses its options, calls :func:`spg.formats.dicom_import.import_plan` and prints a
report or, with ``--json``, one object (keys of issue 12).  Bad input is one ``spg: error:`` line,
exit status 2, and nothing written.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from spg.cli._render import console, emit_json
from spg.cli.app import app

if TYPE_CHECKING:
    from spg.formats.dicom_import import ImportedPlan
    from spg.formats.plan import Plan

plan_app = typer.Typer(
    name="plan",
    help="Patient plans: import from the treatment planning system (DICOM RT).",
    no_args_is_help=True,
)
app.add_typer(plan_app, name="plan")


def _xyz(p: Any) -> list[float] | None:
    return None if p is None else [float(v) for v in p]


def _triple(p: Any, digits: int) -> str:
    return "(" + ", ".join(f"{float(v):.{digits}f}" for v in p) + ")"


def _plan_json(plan: Plan | None, out: Path | None) -> dict[str, Any] | None:
    if plan is None:
        return None
    entry_id, entry = plan.entry()
    return {
        "file": None if out is None else str(out),
        "patient": plan.patient,
        "tumour": {
            "id": plan.tumour_id,
            "X": plan.tumour_scan[0],
            "Y": plan.tumour_scan[1],
            "Z": plan.tumour_scan[2],
        },
        "entry": {"id": entry_id, "X": entry[0], "Y": entry[1], "Z": entry[2]},
        "references": list(plan.reference_ids),
        "dicom": dict(plan.dicom),
    }


def import_json(result: ImportedPlan, out: Path | None) -> dict[str, Any]:
    """The ``--json`` object of ``spg plan import``."""
    plan, ss = result.plan, result.structures
    return {
        "source": {
            "file": plan.file,
            "sop_class": plan.sop_class,
            "plan_label": plan.plan_label,
            "patient_id": plan.patient_id,
            "frame_of_reference_uid": plan.frame_of_reference_uid
            or (None if ss is None else ss.frame_of_reference_uid),
        },
        "patient_position": result.beam.patient_position.value,
        "beams": [
            {
                "number": b.number,
                "name": b.name,
                "radiation_type": b.radiation_type,
                "isocentre_mm": _xyz(b.isocentre_mm),
                "gantry_deg": b.gantry_deg,
                "patient_support_deg": b.patient_support_deg,
                "table_top_pitch_deg": b.table_top_pitch_deg,
                "table_top_roll_deg": b.table_top_roll_deg,
                "source_direction": _xyz(b.source_direction),
                "entry_mm": _xyz(result.entries_mm[b.number]),
            }
            for b in plan.beams
        ],
        "references": []
        if ss is None
        else [
            {"id": p.id, "type": p.type, "X": p.xyz_mm[0], "Y": p.xyz_mm[1], "Z": p.xyz_mm[2]}
            for p in ss.points
        ],
        "plan": _plan_json(result.spg_plan, out),
    }


def _report(result: ImportedPlan, out: Path | None) -> None:
    plan, ss = result.plan, result.structures
    console.print(
        f"{plan.sop_class} {plan.plan_label!r} of patient {plan.patient_id} ({plan.file})",
        soft_wrap=True,
    )
    for b in plan.beams:
        e = result.entries_mm[b.number]
        chosen = " (chosen)" if b.number == result.beam.number else ""
        console.print(
            f"beam {b.number}{chosen} {b.name!r} {b.radiation_type} {b.patient_position.value}: "
            f"isocentre {_triple(b.isocentre_mm, 1)} mm, gantry {b.gantry_deg:.1f}°, "
            f"support {b.patient_support_deg:.1f}°, pitch {b.table_top_pitch_deg:.1f}°, "
            f"roll {b.table_top_roll_deg:.1f}°, source direction {_triple(b.source_direction, 3)}, "
            f"entry {'-' if e is None else _triple(e, 1) + ' mm'}",
            soft_wrap=True,
        )
    if ss is not None:
        points = ", ".join(f"{p.id} ({p.type})" for p in ss.points) or "none"
        console.print(f"structure set {ss.file}: point ROIs {points}", soft_wrap=True)
    if out is not None and result.spg_plan is not None:
        console.print(
            f"SPG plan for beam {result.beam.number} written to {out} "
            f"({len(result.spg_plan.reference_ids)} reference targets)",
            soft_wrap=True,
        )


@plan_app.command("import")
def import_command(
    plan_file: Annotated[Path, typer.Argument(help="RT Plan or RT Ion Plan (DICOM).")],
    structures: Annotated[
        Path | None, typer.Option("--structures", help="The plan's RT Structure Set (DICOM).")
    ] = None,
    beam: Annotated[
        int | None, typer.Option("--beam", help="Beam number for the SPG plan (default first).")
    ] = None,
    entry_distance: Annotated[
        float | None,
        typer.Option(
            "--entry-distance",
            help="Entry point this far (mm) from the isocentre towards the source; required "
            "without a structure set's EXTERNAL contour, overrides it when given.",
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Write the SPG plan for the beam here.")
    ] = None,
    json_output: Annotated[
        bool, typer.Option("--json", help="Print one JSON object instead of a report.")
    ] = False,
) -> None:
    """Import a DICOM RT (Ion) Plan: beams, isocentre, source direction, entry, references."""
    from spg.formats.dicom_import import import_plan, write_plan_atomically

    result = import_plan(
        plan_file,
        structures,
        beam_number=beam,
        entry_distance_mm=entry_distance,
        build_plan=out is not None,
    )
    if out is not None and result.spg_plan is not None:
        write_plan_atomically(out, result.spg_plan)
    if json_output:
        emit_json(import_json(result, out))
    else:
        _report(result, out)
