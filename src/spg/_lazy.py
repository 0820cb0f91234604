"""Package attributes imported on first use (PEP 562).

A package whose ``__init__`` re-exports names from submodules that load heavy libraries
(SQLAlchemy, matplotlib, Jinja) lists them in a table and installs the two module hooks made here,
so that importing one submodule does not load the others (docs/BENCHMARKS.md, "Start-up").
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any

__all__ = ["lazy_attributes"]


def lazy_attributes(
    package: str, namespace: dict[str, Any], table: Mapping[str, str], names: Sequence[str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package``.

    Parameters
    ----------
    package : str
        The package's ``__name__`` (for the error message).
    namespace : dict
        The package's ``globals()``: a name, once imported, is kept there.
    table : mapping
        Attribute name → the submodule that defines it.
    names : sequence of str
        The package's ``__all__``.
    """

    def attribute(name: str) -> Any:
        module = table.get(name)
        if module is None:
            msg = f"module {package!r} has no attribute {name!r}"
            raise AttributeError(msg)
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def listing() -> list[str]:
        return sorted(names)

    return attribute, listing
