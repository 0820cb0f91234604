"""``spg records list …`` and ``spg records show ID``: the clinic's records, read only.

``spg records list patients|plans|sessions|monitoring [--patient ID] [--json]`` lists patients,
their plans (with fields), their sessions (fractions, with the fields positioned and by whom)
and their monitoring runs.  ``spg records show KIND:N`` prints one record: ``plan:3``,
``session:2`` (a fraction), ``positioning:5``, ``monitoring:4`` or ``patient:P-0001``.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING, Annotated, Any

import typer

from spg.cli._render import emit_json, to_jsonable
from spg.cli.app import app
from spg.errors import InputError

if TYPE_CHECKING:  # the records load SQLAlchemy: only when a command reads them
    from spg.store import RecordStore

records_app = typer.Typer(
    name="records",
    help="List and show the recorded patients, plans, sessions (fractions) and monitoring.",
    no_args_is_help=True,
)
app.add_typer(records_app, name="records")


class Listing(enum.Enum):
    """What ``spg records list`` lists."""

    PATIENTS = "patients"
    PLANS = "plans"
    SESSIONS = "sessions"
    MONITORING = "monitoring"


DbOption = Annotated[
    str | None,
    typer.Option(
        "--db",
        help="Records database: an SQLite file or postgresql://USER@HOST:PORT/DB "
        "(default: $SPG_DB, else ./spg-records.sqlite).",
    ),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print one JSON object.")]


def _store(db: str | None) -> RecordStore:
    from spg.store import RecordStore, default_database

    return RecordStore.open(
        db if db is not None else default_database(), create=False, migrate=False
    )


def _when(value: Any) -> str:
    return value.strftime("%Y-%m-%d %H:%M:%S") if value is not None else "-"


def _rows(store: RecordStore, what: Listing, patient: str | None) -> list[dict[str, Any]]:
    """The listing as plain rows (the JSON form; the table prints the same)."""
    if what is Listing.PATIENTS:
        return [
            {"id": f"patient:{p.identifier}", "patient": p.identifier, "since": p.created_at}
            | {"plans": [f"plan:{i}" for i in p.plan_ids]}
            for p in store.patients()
            if patient is None or p.identifier == patient
        ]
    if what is Listing.PLANS:
        return [
            {"id": f"plan:{p.id}", "created_at": p.created_at, "patient": p.patient}
            | {"fields": list(p.fields), "sessions": p.fractions, "source": p.source}
            for p in store.plans(patient=patient)
        ]
    if what is Listing.SESSIONS:
        return [
            {
                "id": f"session:{f.id}",
                "created_at": f.created_at,
                "patient": f.patient,
                "plan": f"plan:{f.plan_id}",
                "fraction": f.number,
                "room": f.room,
                "operator": f.operator,
                "fields": [
                    {
                        "field": d.field,
                        "positioning": f"positioning:{d.positioning_run_id}",
                        "outcome": d.outcome,
                        "operator": d.operator,
                        "monitoring": [f"monitoring:{m}" for m in d.monitoring_ids],
                    }
                    for d in f.deliveries
                ],
            }
            for f in store.fractions(patient=patient)
        ]
    return [
        {
            "id": f"monitoring:{m.id}",
            "created_at": m.created_at,
            "patient": m.patient,
            "field": m.field,
            "session": None if m.fraction_id is None else f"session:{m.fraction_id}",
            "positioning": None
            if m.positioning_run_id is None
            else f"positioning:{m.positioning_run_id}",
            "end": m.end,
            "frames": m.frames,
            "beam_off_frame": m.beam_off_frame,
        }
        for m in store.monitoring_runs(patient=patient)
    ]


def _cell(value: Any) -> str:
    """One value of a listing as table text."""
    if value is None:
        return "-"
    if isinstance(value, list):
        return "; ".join(_cell(v) for v in value) or "-"
    if isinstance(value, dict) and "field" in value:  # a field delivered in a session
        outcome = _cell(value["outcome"]) if value["outcome"] is not None else "unfinished"
        extra = ", ".join([value["positioning"], *value["monitoring"]])
        return f"{value['field']}: {outcome} by {value['operator']} ({extra})"
    if isinstance(value, enum.Enum):
        return str(value.value)
    if hasattr(value, "strftime"):
        return _when(value)
    return str(value)


@records_app.command("list")
def list_command(
    what: Annotated[Listing, typer.Argument(help="patients, plans, sessions or monitoring.")],
    patient: Annotated[
        str | None, typer.Option("--patient", help="Only this patient's records.")
    ] = None,
    db: DbOption = None,
    json_output: JsonOption = False,
) -> None:
    """List patients, plans, sessions (fractions) or monitoring runs, oldest first."""
    with _store(db) as store:
        rows = _rows(store, what, patient)
    if json_output:
        emit_json({what.value: rows})
        return
    if not rows:
        typer.echo(f"no {what.value}" + (f" of patient {patient}" if patient else ""))
        return
    typer.echo(_table(rows), nl=False)


def _table(rows: list[dict[str, Any]]) -> str:
    """Rows as plain fixed-width columns (one line per record, however wide: grep-friendly)."""
    header = [key.replace("_", " ") for key in rows[0]]
    cells = [header, *[[_cell(v) for v in row.values()] for row in rows]]
    widths = [max(len(line[i]) for line in cells) for i in range(len(header))]
    lines = [
        "  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)).rstrip() for line in cells
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines) + "\n"


def _parse_id(text: str) -> tuple[str, str]:
    kind, sep, rest = text.partition(":")
    kinds = ("patient", "plan", "session", "positioning", "monitoring")
    if not sep or kind not in kinds or not rest:
        raise InputError(
            f"expected KIND:ID with KIND one of {', '.join(kinds)} (e.g. session:3), got {text!r}",
            field="ID",
        )
    if kind != "patient" and not rest.isdigit():
        raise InputError(f"{kind} ids are whole numbers, got {rest!r}", field="ID")
    return kind, rest


def show_record(store: RecordStore, record_id: str) -> dict[str, Any]:
    """One record as a JSON-ready object, with the patient, plan, field, session and operator."""
    kind, rest = _parse_id(record_id)
    if kind == "patient":
        rows = _rows(store, Listing.PATIENTS, rest)
        if not rows:
            raise InputError(f"no patient {rest!r} in the records", field="ID")
        return rows[0] | {"sessions": _rows(store, Listing.SESSIONS, rest)}
    number = int(rest)
    if kind == "plan":
        plan = store.plan(number)
        return {"id": record_id, "patient": plan.patient_id} | to_jsonable(plan)
    if kind == "session":
        f = store.fraction(number)
        rows = [r for r in _rows(store, Listing.SESSIONS, f.patient) if r["id"] == record_id]
        return rows[0]
    if kind == "positioning":
        run = store.positioning(number)
        where = store.provenance(run.id)
        return {"id": record_id} | to_jsonable(where) | {"run": to_jsonable(run)}
    record = store.monitoring(number)
    where = store.provenance(record.positioning_run_id)
    return {"id": record_id} | to_jsonable(where) | {"run": to_jsonable(record)}


@records_app.command("show")
def show_command(
    record_id: Annotated[
        str,
        typer.Argument(
            metavar="ID",
            help="KIND:N — patient:P-0001, plan:3, session:2, positioning:5, monitoring:4.",
        ),
    ],
    db: DbOption = None,
    json_output: JsonOption = False,
) -> None:
    """Show one record with the patient, plan, field, session (fraction) and operator.

    Positioning and monitoring runs print their thesis-style report under that header.
    """
    with _store(db) as store:
        shown = show_record(store, record_id)
        report = None if json_output else _report(store, record_id)
    if json_output:
        emit_json(shown)
        return
    if report is not None:
        typer.echo(report, nl=False)
        return
    sessions = shown.pop("sessions", None)
    for key, value in shown.items():
        typer.echo(f"{key}: {_cell(value)}")
    if sessions:
        typer.echo("")
        typer.echo(_table(sessions), nl=False)


def _report(store: RecordStore, record_id: str) -> str | None:
    """The thesis-style report of a positioning or monitoring record, headed by its provenance."""
    from spg.report.runs import RUN_KINDS, run_report

    kind, rest = _parse_id(record_id)
    return run_report(store, kind, int(rest)) if kind in RUN_KINDS else None
