"""A failed daily QA: shown at the start of every stage, refused for patients until acknowledged.

The latest daily QA run of the records decides.  If it failed and no physicist has acknowledged
it (``spg qa acknowledge RUN --reason …``), :func:`qa_notice` gives the line every stage command
shows first, and :func:`require_daily_qa` refuses the patient stages (positioning, monitoring)
in a configured room; in the simulated room the notice is shown but nothing is refused (its
defects are there to be found).  An acknowledgement is recorded and audited with the
physicist's name and reason.
"""

from __future__ import annotations

from spg.errors import StageRefused
from spg.store import RecordStore
from spg.workflow.context import WorkflowContext

__all__ = ["qa_notice", "require_daily_qa"]


def qa_notice(store: RecordStore) -> str | None:
    """The warning about an unacknowledged failed daily QA, or ``None``."""
    run = store.latest_qa_run("daily")
    if run is None or run.passed or store.qa_acknowledgements(run.id):
        return None
    failed = ", ".join(r.name for r in run.results if not r.passed)
    return (
        f"daily QA run {run.id} of {run.created_at:%Y-%m-%d %H:%M} UTC FAILED ({failed}) and is "
        f"not acknowledged: a physicist must review it (spg qa acknowledge {run.id} --reason …)"
    )


def require_daily_qa(ctx: WorkflowContext, stage: str) -> None:
    """Refuse a patient stage in a configured room while a failed daily QA is unacknowledged.

    Raises
    ------
    StageRefused
        Naming the run and the command that acknowledges it.
    """
    if not ctx.qa_required:
        return
    notice = qa_notice(ctx.store)
    if notice is not None:
        raise StageRefused(f"{stage} refused: {notice}")
