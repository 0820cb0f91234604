"""Progress of the long stage commands: rich bars on a terminal, one line per step otherwise.

``calibrate-room`` (a few seconds a camera), ``position`` (one determination and chair move after
another) and ``system-check`` report each step on standard error, so that standard output keeps
the report or the one JSON object.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from spg.cli._render import err_console

__all__ = ["Steps", "steps"]

#: ``report(step, done, total)``: the step just started or finished, and how far the stage is.
Steps = Callable[[str, int, int], None]


@contextmanager
def steps(stage: str) -> Iterator[Steps]:
    """A progress reporter for ``stage`` (e.g. ``"calibrate-room"``) for the block's duration."""
    from rich.progress import BarColumn, Progress, TextColumn

    if err_console.is_terminal:
        with Progress(
            TextColumn(f"{stage}: " + "{task.description:<40}"),
            BarColumn(),
            TextColumn("{task.completed:>3.0f}/{task.total:<3.0f}"),
            console=err_console.rich,
            transient=True,
        ) as bars:
            task = bars.add_task("starting", total=1)

            def bar(step: str, done: int, total: int) -> None:
                bars.update(task, description=step, completed=done, total=total)

            yield bar
        return

    def line(step: str, done: int, total: int) -> None:
        err_console.print(f"{stage}: {step} ({done}/{total})", soft_wrap=True)

    yield line
