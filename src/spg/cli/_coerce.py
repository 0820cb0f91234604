"""Option values converted without pydantic where the conversion is plain (start-up, issue 15).

Typer 0.29 converts every command-line value through a pydantic ``TypeAdapter`` built for its
parameter on first use, so any command that parses one option imports pydantic (about as long
as NumPy takes to import) and builds an adapter per option. The values SPG's commands take are
plain: text, whole numbers and decimals, paths, enum choices, and lists or fixed-size tuples of
them. :func:`install` makes each Typer parameter convert such a value directly, with the same
result as the adapter, and hand anything else to the adapter unchanged: a value that does not
look like a plain number, a conversion that fails (so a wrong value gets Typer's very message),
a type SPG does not use (dates, files, ``Literal``), and a parameter with ``min``, ``max``,
``clamp`` or a custom parser. ``tests/cli/test_coerce.py`` checks every parameter of every
command against the adapter on the same values.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any, get_args, get_origin

from typer import _click
from typer._coercion import RuntimeParam, TypeDescriptor, build_runtime_param
from typer._param_types import coerce_cli_choice, coerce_cli_path, routes_to_path
from typer.core import _TyperParameter

if TYPE_CHECKING:
    from typer.models import ParameterInfo

__all__ = ["LightRuntimeParam", "install", "light_runtime_param"]

_SLOW = object()
"""A leaf conversion's answer when the value is not plain: ask the adapter instead."""

# Only the spellings whose value pydantic and Python agree on beyond doubt; any other (spaces,
# "+1", "1_000", "0x10", "1.", "inf", leading zeros) goes to the adapter.
_INT = re.compile(r"-?(?:0|[1-9][0-9]*)")
_FLOAT = re.compile(r"-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?")


def _leaf_convert(annotation: Any, info: ParameterInfo) -> Any:
    """A converter ``(value, ctx, param) -> result or _SLOW`` for a leaf type, or None."""
    if info.parser is not None:
        return None
    if annotation is str:
        return lambda value, ctx, param: value if isinstance(value, str) else _SLOW
    if annotation is bool:
        return lambda value, ctx, param: value if isinstance(value, bool) else _SLOW
    if annotation is int or annotation is float:
        if info.min is not None or info.max is not None or info.clamp:
            return None
        return _int if annotation is int else _float
    if isinstance(annotation, type) and issubclass(annotation, Enum):
        choices = list(annotation)

        def choice(value: Any, ctx: Any, param: Any) -> Any:
            return coerce_cli_choice(
                value, choices=choices, case_sensitive=info.case_sensitive, ctx=ctx
            )

        return choice
    if annotation is Path and routes_to_path(annotation, info) and info.path_type is None:

        def path(value: Any, ctx: Any, param: Any) -> Any:
            if isinstance(value, str) and value:
                value = Path(value)
            if not isinstance(value, Path):
                return _SLOW
            return coerce_cli_path(value, info, path_type=Path, param=param, ctx=ctx)

        return path
    return None


def _int(value: Any, ctx: Any, param: Any) -> Any:
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(value, str) and _INT.fullmatch(value) and len(value) < 19:
        return int(value)
    return _SLOW


def _float(value: Any, ctx: Any, param: Any) -> Any:
    if isinstance(value, float):
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        return float(value)  # a default written as a whole number, as pydantic's lax mode does
    if isinstance(value, str) and _FLOAT.fullmatch(value) and len(value) < 40:
        number = float(value)
        # Beyond float range pydantic refuses ("inf" is its own spelling); keep its message.
        return number if abs(number) < 1e300 else _SLOW
    return _SLOW


@dataclass(frozen=True)
class LightRuntimeParam(RuntimeParam):
    """Typer's conversion of one parameter, done directly where the value is plain.

    Attributes
    ----------
    descriptor : TypeDescriptor
        The parameter's resolved type (Typer's).
    convert : callable
        ``(value, ctx, param) -> result`` or ``_SLOW``: the direct conversion.
    adapter : list
        Typer's own conversion once it was needed (built on first use, at most one).
    """

    descriptor: TypeDescriptor
    convert: Callable[[Any, Any, Any], Any]
    adapter: list[RuntimeParam] = field(default_factory=list)

    def _coerce_value(self, value: Any, param: Any, ctx: Any) -> Any:
        try:
            result = self.convert(value, ctx, param)
        except (ValueError, _click.exceptions.BadParameter):
            result = _SLOW  # the adapter raises the error, in Typer's words
        if result is _SLOW:
            if not self.adapter:
                self.adapter.append(build_runtime_param(self.descriptor))
            return self.adapter[0]._coerce_value(value, param=param, ctx=ctx)
        return result


def _light(descriptor: TypeDescriptor, convert: Callable[[Any, Any, Any], Any]) -> RuntimeParam:
    return LightRuntimeParam(
        parameter_info=descriptor.parameter_info,
        annotation=descriptor.annotation,
        descriptor=descriptor,
        convert=convert,
    )


def light_runtime_param(descriptor: TypeDescriptor) -> RuntimeParam:
    """The conversion of a parameter of type ``descriptor``: direct where it can be, else Typer's.

    Parameters
    ----------
    descriptor : TypeDescriptor
        The parameter's resolved type.

    Returns
    -------
    RuntimeParam
        A :class:`LightRuntimeParam`, or Typer's own (pydantic) conversion for a type that has no
        direct one.
    """
    annotation, info = descriptor.annotation, descriptor.parameter_info
    if descriptor.file_annotation is not None:
        return build_runtime_param(descriptor)
    origin = get_origin(annotation)
    if origin is list:
        (item,) = get_args(annotation)
        leaf = _leaf_convert(item, info)
        if leaf is None:
            return build_runtime_param(descriptor)

        def many(value: Any, ctx: Any, param: Any) -> Any:
            items = value if isinstance(value, list | tuple) else [value]
            out = [leaf(v, ctx, param) for v in items]
            return _SLOW if any(v is _SLOW for v in out) else out

        return _light(descriptor, many)
    if origin is tuple:
        leaves = [_leaf_convert(item, info) for item in get_args(annotation)]
        if not leaves or any(leaf is None for leaf in leaves) or ... in get_args(annotation):
            return build_runtime_param(descriptor)

        def fixed(value: Any, ctx: Any, param: Any) -> Any:
            if not isinstance(value, list | tuple) or len(value) != len(leaves):
                return _SLOW
            out = tuple(leaf(v, ctx, param) for leaf, v in zip(leaves, value, strict=True))
            return _SLOW if any(v is _SLOW for v in out) else out

        return _light(descriptor, fixed)
    if origin is not None:
        return build_runtime_param(descriptor)
    leaf = _leaf_convert(annotation, info)
    if leaf is None:
        return build_runtime_param(descriptor)
    return _light(descriptor, leaf)


def _get_runtime_param(self: _TyperParameter) -> RuntimeParam:
    if self._runtime_param is None:
        self._runtime_param = light_runtime_param(self.type_descriptor)
    return self._runtime_param


def install() -> None:
    """Make every Typer parameter convert its values through :func:`light_runtime_param`."""
    _TyperParameter.get_runtime_param = _get_runtime_param  # type: ignore[method-assign]
