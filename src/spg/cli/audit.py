"""``spg audit verify``: check the hash chain of the records database.

Exit status 0 when the chain and the records it covers are intact, 1 when they are not, 2 when
the database cannot be read (missing, not an SPG record store, another schema revision).
"""

from __future__ import annotations

import typer

from spg.cli._options import DbOption, JsonOption
from spg.cli._render import console, emit_json
from spg.cli.app import app
from spg.store import default_database, verify_file

audit_app = typer.Typer(
    name="audit",
    help="The append-only, hash-chained audit log of the records database.",
    no_args_is_help=True,
)
app.add_typer(audit_app, name="audit")


@audit_app.command("verify")
def verify_command(
    db: DbOption = None,
    json_output: JsonOption = False,
) -> None:
    """Verify every audit entry and the record rows it covers; exit 1 if anything was altered."""
    path = db if db is not None else default_database()
    report = verify_file(path)
    if json_output:
        emit_json(
            {
                "ok": report.ok,
                "entries": report.entries,
                "first_bad_index": report.first_bad_index,
                "reason": report.reason,
                "head_hash": report.head_hash,
                "database": str(path),
            }
        )
    elif report.ok:
        console.print(
            f"{path}: audit log ok, {report.entries} entries, head {report.head_hash}",
            soft_wrap=True,
        )
    else:
        where = "" if report.first_bad_index is None else f" at entry {report.first_bad_index}"
        console.print(f"{path}: audit log BROKEN{where}: {report.reason}", soft_wrap=True)
    raise typer.Exit(0 if report.ok else 1)
