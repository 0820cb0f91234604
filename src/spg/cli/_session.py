"""What every stage command does around its stage: the room's locks and the recovery at start.

:func:`stage_session` takes the room's and its devices' locks (:mod:`spg.workflow.locks`) for the
length of the stage, before any device is opened; :func:`recover` then closes what an abnormal
end of an earlier session left open (:meth:`spg.store.RecordStore.recover`) and tells the
operator, one ``spg: note:`` line each.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from spg.cli._render import err_console
from spg.config import RoomConfig
from spg.store import RecordStore
from spg.workflow.locks import stage_locks, stale_note

__all__ = ["recover", "stage_session"]


@contextmanager
def stage_session(config: RoomConfig, database: Path) -> Iterator[None]:
    """Hold the room's locks for the stage; say so when a dead session's lock was taken over."""
    with stage_locks(config, database) as locks:
        for line in stale_note(locks):
            err_console.print(f"spg: note: {line}", soft_wrap=True)
        yield


def recover(store: RecordStore) -> None:
    """Reconcile the journal and close unfinished runs (the caller holds the room's lock)."""
    for note in store.recover().notes:
        err_console.print(f"spg: note: {note}", soft_wrap=True)
