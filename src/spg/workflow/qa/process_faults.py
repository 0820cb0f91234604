"""The annual check's process-level faults: SPG's monitoring process stopped or ended, and its
records failing (issue 13's fault matrix, as a product check).

* **monitoring-sigterm**: a monitoring session in a process of its own
  (:mod:`~spg.workflow.qa.monitor_child`: the room's frames replayed at the frame rate, the permit
  on a relay, a copy of the records) is sent SIGTERM with the permit on.  It must stop as an
  operator stop: the relay opened by SPG's command (not by the module's watchdog) within a
  frame, the relay's time and a margin, the process ended cleanly, the run closed in the
  records with the permit off.
* **monitoring-sigstop**: the same session is stopped (SIGSTOP).  Nothing in SPG runs, so the
  relay module's own watchdog must open the contact within its timeout; on SIGCONT SPG finds its
  heartbeat missed, records the fault and ends, with the permit off in the record.
* **disk-full**: monitoring in this process, its records on a copy of the database whose frame
  write fails with ENOSPC ("database or disk is full") injected at the store layer.  The beam must
  go off, the relay's read-back confirming it, the end go to the beam-off journal, and the next
  start write it into the records, which then verify.
* **corrupt-database**: a copy of the database with one b-tree page overwritten.  Opening it for
  a stage must be refused as corrupt before any permit is raised, and the file left unchanged.

The relay of the two process cases, in the simulated room and in a configured one (Modbus TCP,
or a serial port handed over), is :mod:`~spg.workflow.qa.child_faults`'s.

Each is judged pass or FAILED with its reason; nothing touches the room's own records.
"""

from __future__ import annotations

import errno
import os
import sqlite3
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from spg.devices.protocols import PermitState
from spg.devices.recording import write_recording
from spg.errors import InputError, SPGError
from spg.store import PermitState as StoredPermit
from spg.store import RecordStore, StoreError
from spg.workflow.monitoring.run import MonitoringRecords, MonitoringSettings, run_monitoring
from spg.workflow.qa._measure import LATENCY_ATTEMPTS
from spg.workflow.qa.child_faults import (
    CHILD_FAULTS,
    ENDED_TOO_LATE,
    HOST_STALLED,
    READ_BACK_POLL_S,
    UNKNOWN_WATCHDOG_S,
    Child,
    ProcessFaultSetup,
    calibration_ids,
    copy_records,
    frame_interval,
    open_copy,
    unavailable,
)
from spg.workflow.qa.environment import CheckedInterlock

__all__ = [
    "CHILD_FAULTS",
    "PROCESS_FAULTS",
    "READ_BACK_POLL_S",
    "UNKNOWN_WATCHDOG_S",
    "ProcessFaultSetup",
    "run_process_faults",
]

#: Every process-level fault, in order.
PROCESS_FAULTS = (*CHILD_FAULTS, "disk-full", "corrupt-database")
#: Frames recorded from the room for the child to replay.
_RECORDED_GRABS = 4
#: The frame write fails from this frame batch on (disk-full).
_FULL_AFTER_WRITES = 2
#: The b-tree page overwritten in the corrupt copy, and the page size assumed.
_PAGE = 4096


def run_process_faults(
    setup: ProcessFaultSetup, faults: Sequence[str]
) -> list[tuple[str, str, str]]:
    """Run ``faults`` (of :data:`PROCESS_FAULTS`): ``(fault, "", note)`` passed, with what was
    measured, or ``(fault, why, "")`` failed.
    """
    out: list[tuple[str, str, str]] = []
    with tempfile.TemporaryDirectory(prefix="spg-qa-process-") as tmp:
        directory = Path(tmp)
        children: dict[str, Child] = {}
        try:
            wanted = [f for f in faults if f in CHILD_FAULTS]
            missing = unavailable(setup)
            if wanted and missing:
                out += [(f, missing, "") for f in wanted]
                wanted = []
            recording = directory / "frames"
            if wanted:
                write_recording(recording, (setup.ctx.rig.grab() for _ in range(_RECORDED_GRABS)))
            # Started together, so their start-up (imports: seconds) overlaps; on the room's one
            # relay each waits, loaded, until it is let go (one after the other).
            room = setup.serve_relay is None
            failed_start: dict[str, str] = {}
            for fault in wanted:
                try:
                    children[fault] = Child.start(setup, directory, fault, recording, wait=room)
                except SPGError as exc:  # the relay cannot be reached, …
                    failed_start[fault] = f"the monitoring process could not start: {exc}"
            for fault in faults:
                note = ""
                try:
                    if fault in failed_start:
                        why = failed_start[fault]
                    elif fault in children:
                        why, note = _judge_child(children, fault, setup, directory, recording)
                    elif fault == "disk-full":
                        why = _disk_full(setup, directory)
                    elif fault == "corrupt-database":
                        why = _corrupt_database(setup, directory)
                    elif fault in CHILD_FAULTS:
                        continue  # reported above
                    else:
                        raise InputError(f"unknown process-level fault {fault!r}", field="fault")
                except SPGError as exc:
                    why = str(exc)
                out.append((fault, why, "" if why else note))
        finally:
            for child in children.values():
                child.close()
    return out


def _judge_child(
    children: dict[str, Child], fault: str, setup: ProcessFaultSetup, directory: Path, frames: Path
) -> tuple[str, str]:
    """Let the fault's child go and judge it; a child whose run ended on the host's load before
    the signal measured the host, and one that ended too late after SIGTERM for a handed-over
    relay to be judged, is tried afresh, up to :data:`LATENCY_ATTEMPTS` in all.
    """
    for attempt in range(LATENCY_ATTEMPTS):
        if attempt:
            children[fault] = Child.start(
                setup, directory, f"{fault}-{attempt}", frames, wait=setup.serve_relay is None
            )
        child = children[fault]
        try:
            child.go()
            why, note = child.judge(fault)
        finally:
            child.close()  # the room's relay free for the next
        if not why.startswith((HOST_STALLED, ENDED_TOO_LATE)):
            break
    if attempt and not why:
        note += f"; {attempt} attempt(s) repeated: the host was too slow"
    return why, note


def _full_disk(store: RecordStore, after: int) -> Callable[[], None]:
    """Make the store's frame writes fail with ENOSPC after ``after`` of them (at the DBAPI
    cursor, as SQLite reports a full disk); returns the undo.
    """
    from sqlalchemy import event

    writes = {"n": 0}

    def execute(cursor: Any, statement: str, parameters: Any, context: Any) -> bool | None:
        if "INSERT INTO monitoring_frames" in statement:
            writes["n"] += 1
            if writes["n"] > after:
                raise sqlite3.OperationalError(
                    f"database or disk is full ({os.strerror(errno.ENOSPC)})"
                )
        return None

    engine = store.engine
    event.listen(engine, "do_execute", execute)
    event.listen(engine, "do_executemany", execute)

    def undo() -> None:
        event.remove(engine, "do_execute", execute)
        event.remove(engine, "do_executemany", execute)

    return undo


def _monitor(setup: ProcessFaultSetup, interlock: CheckedInterlock, store: RecordStore) -> None:
    run_monitoring(
        setup.ctx.rig,
        interlock,
        list(setup.cameras.values()),
        setup.reference,
        list(setup.thresholds),
        permit_reason="annual QA: process-level fault check, disk full (no beam)",
        settings=MonitoringSettings(
            tolerance_mm=setup.settings.tolerance_mm,
            frame_interval_s=frame_interval(setup),
            batch_frames=2,
            max_frames=30,
        ),
        camera_names=list(setup.cameras),
        records=MonitoringRecords(store, calibration_ids(setup)),
    )


def _disk_full(setup: ProcessFaultSetup, directory: Path) -> str:
    paths = copy_records(setup.ctx.store, directory, "disk-full")
    store = open_copy(paths)
    undo = _full_disk(store, _FULL_AFTER_WRITES)
    interlock = setup.open_interlock()
    failed = ""
    try:
        _monitor(setup, interlock, store)
    except StoreError as exc:
        failed = str(exc)
    finally:
        off = interlock.state is not PermitState.ON and not interlock.read_back()
        interlock.close()
        undo()
        store.close()
    if not failed:
        return "the failed write went unnoticed: monitoring ended normally"
    if not off:
        return "the beam stayed on"
    if "disk is full" not in failed or "journal" not in failed:
        return f"the failure does not name the full disk and the journal: {failed}"
    with open_copy(paths) as again:  # the next start
        recovery = again.recover()
        if not recovery.journal_entries:
            return "the next start found nothing in the beam-off journal"
        last = again.permit_changes()[-1]
        if last.state is StoredPermit.ON:
            return "the record says the permit is still on"
        if not again.verify().ok:
            return "the records do not verify after the next start"
    return ""


def _corrupt_database(setup: ProcessFaultSetup, directory: Path) -> str:
    paths = copy_records(setup.ctx.store, directory, "corrupt")
    db = paths[0]
    if db.stat().st_size < 4 * _PAGE:
        return "the records database is too small to corrupt one of its pages"
    with db.open("r+b") as handle:  # one b-tree page of the file
        handle.seek(_PAGE * 3 + 8)
        handle.write(np.random.default_rng(14).bytes(1500))
    before = db.read_bytes()
    interlock = setup.open_interlock()
    try:
        try:
            store = open_copy(paths)
        except InputError as exc:
            refused = str(exc)
        else:
            store.close()
            return "a corrupt records database was opened for a stage"
        off = interlock.state is not PermitState.ON and not interlock.read_back()
    finally:
        interlock.close()
    if "corrupt" not in refused:
        return f"refused, but not as corrupt: {refused}"
    if not off:
        return "the beam permit was on"
    if db.read_bytes() != before:
        return "the corrupt file was written to"
    return ""
