"""Output helpers shared by the command modules: one JSON object, or a rich report.

Nothing here loads rich or NumPy on import: :data:`console` and :data:`err_console` make their
rich ``Console`` when a command first prints, so that ``spg CMD --help`` never loads rich.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import enum
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rich.console import Console

__all__ = ["LazyConsole", "console", "emit_json", "err_console", "to_jsonable"]


class LazyConsole:
    """A rich ``Console`` made on first use (rich takes longer to import than a --help runs).

    Parameters
    ----------
    stderr : bool
        Print on standard error instead of standard output.
    """

    def __init__(self, *, stderr: bool = False) -> None:
        self._stderr = stderr
        self._console: Console | None = None

    @property
    def rich(self) -> Console:
        """The rich console itself (for rich objects that take one, e.g. ``Progress``)."""
        if self._console is None:
            from rich.console import Console

            self._console = Console(stderr=self._stderr, highlight=False)
        return self._console

    @property
    def is_terminal(self) -> bool:
        """Whether the console writes to a terminal."""
        return self.rich.is_terminal

    def print(self, *objects: Any, **kwargs: Any) -> None:
        """Print as ``rich.console.Console.print`` does."""
        self.rich.print(*objects, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.rich, name)


console = LazyConsole()
err_console = LazyConsole(stderr=True)


def to_jsonable(value: Any) -> Any:
    """Convert numpy arrays, dataclasses, enums, paths and times into JSON-ready values.

    Non-finite floats become ``None`` (JSON has no NaN).
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    np = sys.modules.get("numpy")  # no NumPy loaded: no value is one of its arrays
    if np is not None and isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if np is not None and isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, dt.datetime):
        return value.isoformat()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def emit_json(obj: Any) -> None:
    """Print ``obj`` as one JSON object on standard output."""
    sys.stdout.write(json.dumps(to_jsonable(obj), indent=2, sort_keys=False) + "\n")
    sys.stdout.flush()
