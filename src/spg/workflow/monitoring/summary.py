"""The frozen result of one monitoring run, from the loop's log and state."""

from __future__ import annotations

from typing import Any

import numpy as np

from spg.workflow.monitoring.types import MonitoringSummary

__all__ = ["summary_of"]


def summary_of(loop: Any) -> MonitoringSummary:
    """The run's :class:`MonitoringSummary` from a finished monitoring loop.

    ``loop`` is a :class:`~spg.workflow.monitoring.loop.MonitoringLoop` after its ``shutdown``
    (typed loosely: the loop imports this module).
    """
    log = loop.log
    n = log.n
    p50, p99, pmax = log.processing_percentiles()
    measured = np.fmax(np.fmax(log.max_mm[:n], log.tumour_mm[:n]), log.entry_mm[:n])
    finite = np.isfinite(measured)
    truth = log.truth_mm[:n]
    # Measured against true only where the frame was evaluated in full (a hold frame stops
    # at the first failing target, so its figures cover only the points before it).
    complete = np.isfinite(log.tumour_mm[:n]) & np.isfinite(log.entry_mm[:n])
    both = complete & np.isfinite(truth)
    assert loop.end is not None
    return MonitoringSummary(
        end=loop.end,
        reason=loop.reason,
        fault=loop.fault,
        frames=n,
        beam_on_frames=loop.beam_on_frames,
        processing_ms_p50=p50,
        processing_ms_p99=p99,
        processing_ms_max=pmax,
        movement_frame=loop.movement_frame,
        beam_off_frame=loop.beam_off_frame,
        false_holds=loop.false_holds(),
        max_displacement_mm=float(measured[finite].max()) if finite.any() else None,
        max_true_error_mm=(
            float(np.abs(measured[both] - truth[both]).max()) if both.any() else None
        ),
        monitored=loop.prepared.monitored_ids,
        excluded=loop.prepared.excluded,
        windows_px=loop.prepared.windows_px(),
        events=tuple(loop.events),
        permit_changes=loop.recorder.permit_changes(loop.beam_off_frame),
        monitoring_id=loop.recorder.monitoring_id,
        trace=log.trace(),
        realtime=loop.realtime,
    )
