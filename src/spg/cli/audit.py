"""``spg audit verify``: check the records database, its keyed hash chain and its anchor.

Exit status 0 when the file, the chain (authenticated by the records key), the records it covers,
the anchored heads and the triggers are intact; 1 when anything is not (or the key or the anchor
file is missing); 2 when the database cannot be read (missing, corrupt, not an SPG record store,
another schema revision).  With ``--head INDEX:HASH`` (from a printed report) it also checks that
the chain still holds that entry.
"""

from __future__ import annotations

from typing import Annotated

import typer

from spg.cli._options import DbOption, JsonOption
from spg.cli._render import console, emit_json
from spg.cli.app import app
from spg.errors import InputError

audit_app = typer.Typer(
    name="audit",
    help="The append-only, hash-chained audit log of the records database.",
    no_args_is_help=True,
)
app.add_typer(audit_app, name="audit")


def _parse_head(text: str) -> tuple[int, str]:
    index, _, digest = text.partition(":")
    digest = digest.strip().lower()
    if not index.strip().isdigit() or len(digest) != 64 or set(digest) - set("0123456789abcdef"):
        raise InputError("expected INDEX:HASH (an entry number and 64 hex digits)", field="--head")
    return int(index), digest


@audit_app.command("verify")
def verify_command(
    db: DbOption = None,
    head: Annotated[
        str | None,
        typer.Option(
            "--head",
            help="INDEX:HASH of the audit head printed on a report: must still be in the chain.",
        ),
    ] = None,
    json_output: JsonOption = False,
) -> None:
    """Verify every audit entry and the record rows it covers; exit 1 if anything was altered."""
    from spg.store import default_database, verify_file  # SQLAlchemy: only when it runs

    path = db if db is not None else default_database()
    expected = _parse_head(head) if head is not None else None
    report = verify_file(path, expect_head=expected)
    if json_output:
        emit_json(
            {
                "ok": report.ok,
                "entries": report.entries,
                "first_bad_index": report.first_bad_index,
                "reason": report.reason,
                "head_hash": report.head_hash,
                "head_index": report.head_index,
                "anchored_index": report.anchored_index,
                "notes": list(report.notes),
                "database": str(path),
            }
        )
    elif report.ok:
        console.print(
            f"{path}: audit log ok, {report.entries} entries, head {report.head_hash}, "
            f"anchored up to entry {report.anchored_index}",
            soft_wrap=True,
        )
        for note in report.notes:
            console.print(f"{path}: {note}", soft_wrap=True)
    else:
        where = "" if report.first_bad_index is None else f" at entry {report.first_bad_index}"
        console.print(f"{path}: audit log BROKEN{where}: {report.reason}", soft_wrap=True)
    raise typer.Exit(0 if report.ok else 1)
