"""What the monitoring loop tells a live stream (OpenIGTLink to 3D Slicer, the console).

A :class:`FramePublisher` is injected into :func:`~spg.workflow.monitoring.run.run_monitoring`;
the loop calls :meth:`FramePublisher.publish` once per frame, after its decision and after any
beam-off.  An implementation must return at once and never raise: it copies what it needs and
does its work elsewhere (:class:`spg.devices.igtl.MonitoringStream` queues the frame for its own
thread and drops the oldest when the queue is full).  The loop still guards the call, so that a
broken publisher can only cost its own messages, never the loop's timing or the permit.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from spg.geometry.validate import FloatArray

__all__ = ["FramePublisher"]


class FramePublisher(Protocol):
    """Receives one message per monitoring frame."""

    def start(self, target_ids: Sequence[str], targets_beam_mm: FloatArray) -> None:
        """The monitored targets and their desired positions (beam mm), before the first frame."""

    def publish(
        self, timestamp_s: float, displacements_mm: FloatArray | None, permit_on: bool
    ) -> None:
        """One frame: displacements ``(T, 3)`` mm from the desired positions (None after a fault)
        and whether the permit is on.
        """
