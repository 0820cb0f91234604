"""What the stage commands share: opening the room and the records, and figures (their options
are :mod:`spg.cli._options`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from spg.assembly.rooms import open_stage
from spg.config import load_config
from spg.workflow.context import WorkflowContext

__all__ = ["num", "stage_context"]


@contextmanager
def stage_context(
    config: Path | None, db: Path | None, calibrations: Path | None, seed: int
) -> Iterator[WorkflowContext]:
    """Open the configured room and the records, and continue the recorded session."""
    with open_stage(load_config(config), db=db, calibrations=calibrations, seed=seed) as stage:
        yield stage.context


def num(value: float | None, digits: int = 3) -> str:
    """A figure with ``digits`` decimals, or ``-`` when missing or not finite."""
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}f}"
