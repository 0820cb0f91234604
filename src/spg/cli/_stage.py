"""What the stage commands share: opening the room and the records, and figures (their options
are :mod:`spg.cli._options`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from spg.assembly.rooms import open_stage
from spg.cli._render import err_console
from spg.config import load_config
from spg.store import RecordStore
from spg.workflow.context import WorkflowContext
from spg.workflow.qa_gate import qa_notice

__all__ = ["num", "stage_context", "warn_failed_daily_qa"]


@contextmanager
def stage_context(
    config: Path | None, db: Path | None, calibrations: Path | None, seed: int
) -> Iterator[WorkflowContext]:
    """Open the configured room and the records, and continue the recorded session."""
    with open_stage(load_config(config), db=db, calibrations=calibrations, seed=seed) as stage:
        warn_failed_daily_qa(stage.context.store)
        yield stage.context


def warn_failed_daily_qa(store: RecordStore) -> None:
    """Show an unacknowledged failed daily QA first, on standard error (docs/QA.md)."""
    notice = qa_notice(store)
    if notice is not None:
        err_console.print(f"[yellow]warning:[/yellow] {notice}", soft_wrap=True)


def num(value: float | None, digits: int = 3) -> str:
    """A figure with ``digits`` decimals, or ``-`` when missing or not finite."""
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}f}"
