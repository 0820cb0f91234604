"""Keeping every monitored frame's figures and every permit change — off the timed path (§8.5).

The loop writes each frame's figures as scalars into preallocated columns (:class:`FrameLog`)
after its decision; nothing there touches the disk.  Between frames, every ``batch_frames``
frames, :class:`MonitoringRecorder` writes the pending rows to the record store in one
transaction, and it writes every permit change as soon as the loop has acted on it (the permit
is dropped *before* its reason is written: a write waits on the disk).  On every way out of the
loop the recorder flushes what is left, so no frame is lost.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from spg.devices.protocols import Interlock, PermitChange
from spg.devices.protocols import PermitState as DevicePermit
from spg.store import FrameFigures, RecordStore
from spg.store.db import MonitoringEnd
from spg.workflow.monitoring.types import FAULTS_BY_CODE, MonitoringTrace

__all__ = ["FrameLog", "MonitoringRecorder", "MonitoringRecords"]

_INITIAL = 4096


class FrameLog:
    """Growable per-frame columns (see :class:`~spg.workflow.monitoring.types.MonitoringTrace`).

    Parameters
    ----------
    capacity : int, optional
        Frames to preallocate (grown by doubling, between frames, when exceeded).
    """

    def __init__(self, capacity: int | None = None) -> None:
        n = max(int(capacity) if capacity else _INITIAL, 16)
        self.n = 0
        self.frame = np.zeros(n, dtype=np.int64)
        self.camera_frame = np.zeros(n, dtype=np.int64)
        self.timestamp_s = np.zeros(n)
        self.processing_ms = np.zeros(n)
        self.max_mm = np.full(n, np.nan)
        self.tumour_mm = np.full(n, np.nan)
        self.entry_mm = np.full(n, np.nan)
        self.permit_on = np.zeros(n, dtype=bool)
        self.fault = np.full(n, -1, dtype=np.int8)
        self.truth_mm = np.full(n, np.nan)

    _COLUMNS = (
        "frame",
        "camera_frame",
        "timestamp_s",
        "processing_ms",
        "max_mm",
        "tumour_mm",
        "entry_mm",
        "permit_on",
        "fault",
        "truth_mm",
    )
    _FILL: Mapping[str, Any] = {
        "max_mm": np.nan,
        "tumour_mm": np.nan,
        "entry_mm": np.nan,
        "fault": -1,
        "truth_mm": np.nan,
    }

    def reserve(self) -> int:
        """Make room for one more frame and return its row."""
        i = self.n
        if i == self.frame.shape[0]:
            for name in self._COLUMNS:
                old = getattr(self, name)
                new = np.full(2 * old.shape[0], self._FILL.get(name, 0), dtype=old.dtype)
                new[:i] = old
                setattr(self, name, new)
        self.n = i + 1
        return i

    def processing_percentiles(self) -> tuple[float | None, float | None, float | None]:
        """p50, p99 and max of the processing time, ms (None without frames)."""
        if self.n == 0:
            return None, None, None
        ms = self.processing_ms[: self.n]
        p50, p99 = np.percentile(ms, [50.0, 99.0])
        return float(p50), float(p99), float(ms.max())

    def figures(self, start: int, stop: int) -> list[FrameFigures]:
        """Rows ``start:stop`` as records."""
        out = []
        for i in range(start, stop):
            code = int(self.fault[i])
            out.append(
                FrameFigures(
                    frame=int(self.frame[i]),
                    timestamp_s=float(self.timestamp_s[i]),
                    processing_ms=float(self.processing_ms[i]),
                    permit=DevicePermit.ON if self.permit_on[i] else DevicePermit.OFF,
                    max_displacement_mm=_optional(self.max_mm[i]),
                    tumour_displacement_mm=_optional(self.tumour_mm[i]),
                    entry_displacement_mm=_optional(self.entry_mm[i]),
                    fault=None if code < 0 else FAULTS_BY_CODE[code].value,
                )
            )
        return out

    def trace(self) -> MonitoringTrace:
        """The frames so far as read-only arrays."""
        n = self.n
        cols = [getattr(self, name)[:n].copy() for name in self._COLUMNS]
        for c in cols:
            c.setflags(write=False)
        return MonitoringTrace(*cols)


def _optional(value: float) -> float | None:
    v = float(value)
    return v if math.isfinite(v) else None


@dataclass(frozen=True)
class MonitoringRecords:
    """Where a monitoring run is recorded.

    Parameters
    ----------
    store : RecordStore
    calibration_ids : sequence of int
        The calibrations in use.
    positioning_run_id : int, optional
        The positioning run that ended aligned.
    """

    store: RecordStore
    calibration_ids: Sequence[int]
    positioning_run_id: int | None = None


def stored_permit(state: DevicePermit) -> DevicePermit:
    """The record's permit state (FAULT is no permit: OFF)."""
    return DevicePermit.ON if state is DevicePermit.ON else DevicePermit.OFF


class MonitoringRecorder:
    """Writes a run's records (start, frame batches, events, permit changes, summary).

    Without a store every method does nothing but keep the permit-change bookkeeping, so the
    loop has one code path.

    Parameters
    ----------
    records : MonitoringRecords or None
    interlock : Interlock
        Whose ``changes`` are recorded from now on.
    """

    def __init__(self, records: MonitoringRecords | None, interlock: Interlock) -> None:
        self._records = records
        self._interlock = interlock
        self._first_change = len(interlock.changes)
        self._changes_recorded = 0
        self.monitoring_id: int | None = None
        self._flushed = 0
        self._finished = False

    def start(
        self, targets: Sequence[str], tolerance_mm: float, settings: Mapping[str, Any]
    ) -> None:
        """Record the start of monitoring."""
        if self._records is None:
            return
        self.monitoring_id = self._records.store.start_monitoring(
            calibration_ids=list(self._records.calibration_ids),
            targets=list(targets),
            tolerance_mm=tolerance_mm,
            positioning_run_id=self._records.positioning_run_id,
            settings=settings,
        )

    def pending(self, log: FrameLog) -> int:
        """Frames not yet written."""
        return log.n - self._flushed

    def flush(self, log: FrameLog) -> None:
        """Write the frames not yet written, in one transaction."""
        if self._records is None or self.monitoring_id is None:
            self._flushed = log.n
            return
        if log.n > self._flushed:
            self._records.store.record_frames(self.monitoring_id, log.figures(self._flushed, log.n))
            self._flushed = log.n

    def permit_changes(self, frame: int | None) -> tuple[PermitChange, ...]:
        """Record the interlock's changes since the last call; returns this run's changes."""
        changes = self._interlock.changes[self._first_change :]
        new = changes[self._changes_recorded :]
        if self._records is not None:
            for change in new:
                reason = change.reason
                if change.state is DevicePermit.FAULT:
                    reason = f"fault: {reason}"
                self._records.store.record_permit_change(
                    state=stored_permit(change.state),
                    reason=reason,
                    monitoring_id=self.monitoring_id,
                    frame=frame,
                )
                self._changes_recorded += 1
        else:
            self._changes_recorded += len(new)
        return tuple(changes)

    def event(self, frame: int | None, kind: str, detail: Mapping[str, Any]) -> None:
        """Record an event of the run."""
        if self._records is None or self.monitoring_id is None:
            return
        self._records.store.record_monitoring_event(
            monitoring_id=self.monitoring_id, kind=kind, frame=frame, detail=dict(detail)
        )

    def finish(
        self,
        end: MonitoringEnd,
        reason: str,
        beam_off_frame: int | None,
        details: Mapping[str, Any],
    ) -> None:
        """Record the summary (once)."""
        if self._records is None or self.monitoring_id is None or self._finished:
            return
        self._records.store.finish_monitoring(
            monitoring_id=self.monitoring_id,
            end=end,
            reason=reason,
            beam_off_frame=beam_off_frame,
            details=dict(details),
        )
        self._finished = True
