"""The beam-off journal: what could not be written to the database, kept until the next start.

When the records database cannot be written (disk full, I/O error, locked for too long) the beam
is off already — the loop drops the permit before it records why — but the record would still say
the permit is on.  So the monitoring recorder then appends the permit changes and the end of the
run to a small local journal beside the database (``<database>.journal``), one JSON line each,
flushed to disk (``fsync``) before it goes on.  The next start reconciles the journal into the
records (:meth:`spg.store.recordstore.RecordStore.recover`) and renames it to
``<database>.journal.reconciled``.

A line is small (a few hundred bytes): even a nearly full disk usually takes it, since the file
system keeps blocks in reserve; if even that fails the relay is open anyway and the next start
closes the run as ended abnormally.
"""

from __future__ import annotations

import datetime as dt
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from spg.store.keys import create_private

__all__ = ["JOURNAL_LIMIT_BYTES", "append_journal", "journal_path_for", "read_journal"]

#: Largest journal read back; a journal is a few lines, anything bigger is not ours.
JOURNAL_LIMIT_BYTES = 1 << 20


def journal_path_for(database: str | os.PathLike[str]) -> Path:
    """``<database>.journal``, beside the database."""
    path = Path(database)
    return path.with_name(path.name + ".journal")


def append_journal(path: Path, entry: Mapping[str, Any]) -> None:
    """Append one entry (JSON-ready; ``at`` added when missing) and flush it to disk.

    Raises
    ------
    OSError
        The journal cannot be written either.
    """
    body = dict(entry)
    body.setdefault("at", dt.datetime.now(dt.UTC).isoformat(timespec="microseconds"))
    line = json.dumps(body, sort_keys=True, allow_nan=False, default=str) + "\n"
    try:
        fd = create_private(path)
    except FileExistsError:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CLOEXEC)
    try:
        os.write(fd, line.encode("utf-8"))
        os.fsync(fd)
    finally:
        os.close(fd)


def read_journal(path: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """The journal's entries, and one note per line that could not be read.

    A last line cut short by a crash is reported as a note, not an error.
    """
    if not path.is_file():
        return [], ([f"{path} is not a regular file: not read"] if path.exists() else [])
    with path.open("rb") as handle:
        data = handle.read(JOURNAL_LIMIT_BYTES + 1)
    notes = []
    if len(data) > JOURNAL_LIMIT_BYTES:
        notes.append(f"{path}: larger than {JOURNAL_LIMIT_BYTES} bytes; only the start was read")
        data = data[:JOURNAL_LIMIT_BYTES]
    entries = []
    for number, raw in enumerate(data.splitlines(), start=1):
        try:
            body = json.loads(raw)
            if not isinstance(body, dict):
                raise TypeError
        except (ValueError, TypeError):
            notes.append(f"{path}, line {number}: not a journal entry (cut short?); skipped")
            continue
        entries.append(body)
    return entries, notes
