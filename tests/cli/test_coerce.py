"""The direct conversion of option values gives Typer's (pydantic's) result and error on every
parameter of every command."""

from __future__ import annotations

import enum
import importlib
from pathlib import Path
from typing import Any, get_args, get_origin

import pytest
import typer.main
from hypothesis import given, settings
from hypothesis import strategies as st
from typer import _click
from typer._coercion import build_runtime_param

from spg.cli import app
from spg.cli._coerce import LightRuntimeParam, light_runtime_param
from spg.cli.app import COMMANDS

_LEAF_SAMPLES: dict[Any, list[Any]] = {
    str: ["abc", "", " x ", "-", "ü"],
    int: ["0", "7", "-3", "007", "+5", " 4", "1.0", "1e3", "x", "", 5, "-0", "9" * 25],
    float: ["0", "1.5", "-2.25e-3", "1.", ".5", "inf", "nan", "x", "1_0", " 1", 0.5, 3, "1e400"],
    bool: [True, False],
}


def _parameters() -> list[tuple[str, Any]]:
    for module, _ in COMMANDS.values():
        importlib.import_module(module)
    found: list[tuple[str, Any]] = []

    def walk(command: Any, path: str) -> None:
        for param in getattr(command, "params", ()):
            if hasattr(param, "type_descriptor"):
                found.append((f"{path} {param.name}", param))
        for name, sub in getattr(command, "commands", {}).items():
            walk(sub, f"{path} {name}".strip())

    walk(typer.main.get_command(app), "")
    return found


def _kind(param: Any) -> tuple[Any, ...]:
    """What the conversion of ``param`` depends on: parameters alike are tested once."""
    info = param.type_descriptor.parameter_info
    flags = ("file_okay", "dir_okay", "readable", "writable", "resolve_path", "case_sensitive")
    return (repr(param.type_descriptor.annotation), *(getattr(info, f) for f in flags))


ALL_PARAMETERS = _parameters()
PARAMETERS = list({_kind(p): (w, p) for w, p in reversed(ALL_PARAMETERS)}.values())


def _samples(annotation: Any, tmp_path: Path) -> list[Any]:
    if annotation is Path:
        (tmp_path / "file.txt").write_text("x")
        (tmp_path / "dir").mkdir(exist_ok=True)
        return ["a.txt", str(tmp_path / "file.txt"), str(tmp_path / "dir"), "", Path("b"), 3]
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        values = [str(m.value) for m in annotation]
        return [*values, *(v.upper() for v in values), next(iter(annotation)), "nope", ""]
    if get_origin(annotation) is list:
        leaf = _samples(get_args(annotation)[0], tmp_path)
        return [leaf[:2], leaf[0], [], leaf]
    if get_origin(annotation) is tuple:
        leaves = [_samples(a, tmp_path) for a in get_args(annotation)]
        n = len(leaves)
        rows = [[s[k % len(s)] for s in leaves] for k in range(6)]
        return [*rows, rows[0][: n - 1], [*rows[0], rows[0][0]], "1"]
    return _LEAF_SAMPLES[annotation]


def _outcome(runtime: Any, value: Any, param: Any) -> tuple[str, Any]:
    try:
        result = runtime._coerce_value(value, param=param, ctx=None)
    except _click.exceptions.BadParameter as error:
        return ("error", error.format_message())
    if isinstance(result, float) and result != result:
        return ("nan", type(result))
    return ("value", (type(result), result))


@pytest.mark.parametrize(("where", "param"), PARAMETERS, ids=[w for w, _ in PARAMETERS])
def test_every_parameter_converts_as_typer_does(where: str, param: Any, tmp_path: Path) -> None:
    descriptor = param.type_descriptor
    light = light_runtime_param(descriptor)
    assert isinstance(light, LightRuntimeParam), f"{where} would need pydantic"
    typer_own = build_runtime_param(descriptor)
    for value in _samples(descriptor.annotation, tmp_path):
        assert _outcome(light, value, param) == _outcome(typer_own, value, param), (where, value)


_NUMBERS = [(w, p) for w, p in PARAMETERS if p.type_descriptor.annotation in (int, float)]


@settings(max_examples=150, deadline=None)
@given(
    text=st.one_of(
        st.text(alphabet="0123456789+-.eE_ x", max_size=12),
        st.floats(allow_nan=False).map(repr),
        st.integers().map(str),
    ),
    which=st.integers(min_value=0),
)
def test_numbers_convert_as_pydantic_does(text: str, which: int) -> None:
    where, param = _NUMBERS[which % len(_NUMBERS)]
    light = light_runtime_param(param.type_descriptor)
    typer_own = build_runtime_param(param.type_descriptor)
    assert _outcome(light, text, param) == _outcome(typer_own, text, param), (where, text)


def test_every_parameter_has_a_direct_conversion() -> None:
    slow = [
        w
        for w, p in ALL_PARAMETERS
        if not isinstance(light_runtime_param(p.type_descriptor), LightRuntimeParam)
    ]
    assert slow == []


def test_a_type_without_a_direct_conversion_is_left_to_typer() -> None:
    from typer._coercion import resolve_type_descriptor
    from typer.models import OptionInfo

    descriptor = resolve_type_descriptor(int, OptionInfo(min=0))
    assert not isinstance(light_runtime_param(descriptor), LightRuntimeParam)
