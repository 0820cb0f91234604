"""Chair commands of the workflow, each recorded with its reply (§8.3 (i), §8.4.4).

The :class:`~spg.devices.protocols.Chair` driver speaks the line protocol of
:mod:`spg.devices.chair_protocol`; the record keeps each command and its reply as the lines of
that protocol (:func:`~spg.devices.chair_protocol.encode` is deterministic, so a completed move's
``MOVE`` and ``DONE`` lines are exactly what went over the wire).  A command the chair refused or
aborted is recorded with the driver's report instead of a reply.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable

from spg.devices.chair_protocol import (
    ChairMessage,
    ChairRejected,
    Done,
    HostMessage,
    Zero,
    encode,
    move_from_motion,
)
from spg.devices.protocols import ChairMoveResult
from spg.errors import DeviceFault
from spg.geometry.motion import PatientMotion
from spg.workflow.context import WorkflowContext

__all__ = ["move_chair", "zero_chair"]


def _line(message: HostMessage | ChairMessage) -> str:
    return encode(message).decode("ascii").rstrip("\r\n")


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def _run(
    ctx: WorkflowContext,
    command: str,
    action: Callable[[], ChairMoveResult],
    sent_for: Callable[[int], HostMessage],
    run_id: int | None,
) -> ChairMoveResult:
    sent_at = _now()
    try:
        result = action()
    except DeviceFault as exc:
        status = f"refused {exc.code.value}" if isinstance(exc, ChairRejected) else "fault"
        ctx.store.record_chair_exchange(
            sequence=0,
            sent=f"{command} (sequence not acknowledged)",
            received=str(exc),
            status=status,
            sent_at=sent_at,
            received_at=_now(),
            positioning_run_id=run_id,
        )
        raise
    sent = sent_for(result.seq)
    ctx.store.record_chair_exchange(
        sequence=result.seq,
        sent=_line(sent),
        received=_line(Done(result.seq, result.axes, result.dropped_roll_deg)),
        status="ok",
        sent_at=sent_at,
        received_at=_now(),
        positioning_run_id=run_id,
    )
    return result


def move_chair(
    ctx: WorkflowContext, motion: PatientMotion, *, run_id: int | None = None
) -> ChairMoveResult:
    """Send ``motion`` to the chair, wait until it is done and record the exchange (§8.4.4).

    Raises
    ------
    DeviceFault
        The chair refused or aborted the move, or the link failed (recorded first).
    """
    return _run(
        ctx,
        "MOVE",
        lambda: ctx.chair.move(motion),
        lambda seq: move_from_motion(seq, motion),
        run_id,
    )


def zero_chair(ctx: WorkflowContext) -> ChairMoveResult:
    """Drive the chair to its zero position and record the exchange (§8.3 (i))."""
    return _run(ctx, "ZERO", ctx.chair.move_to_zero, Zero, None)
