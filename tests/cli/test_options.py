"""Options that take a fixed count of numbers say how many they need and got (issue 11)."""

from __future__ import annotations

import importlib
from typing import Any

import pytest
import typer.main
from typer.core import TyperOption

from spg.cli import main
from spg.cli._options import NUMBER_MEANINGS
from spg.cli.app import COMMANDS, app


def _error(capsys: pytest.CaptureFixture[str], args: list[str]) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("spg: error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err.removeprefix("spg: error: ").strip()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["align", "--tumour", "0", "0", "--entry", "1", "2", "3"],
            "--tumour needs 3 numbers (x y z in mm), got 2",
        ),
        (
            ["align", "--entry", "1", "2", "3", "--tumour", "0", "0"],
            "--tumour needs 3 numbers (x y z in mm), got 2",
        ),
        (
            ["align", "--tumour", "-1", "-2", "-3", "--entry", "1"],
            "--entry needs 3 numbers (x y z in mm), got 1",
        ),
        (
            ["align", "--tumour", "0", "0", "0", "--entry", "1", "2", "3",
             "--second-tumour-point", "0", "nan?", "1"],
            "--second-tumour-point needs 3 numbers (x y z in mm), got 1 and 'nan?', which is "
            "not a number",
        ),
        (
            ["calibrate", "--pixel-scale", "0.01", "--pixel-origin", "256", "256",
             "--control", "c.txt", "--observations", "o.txt", "--out", "x.json"],
            "--pixel-scale needs 2 numbers (SH SV in mm), got 1",
        ),
        (
            ["detect", "image.png", "--min-size", "3", "3.5"],
            "--min-size needs 2 whole numbers (W H in pixels), got 1 and '3.5', which is not a "
            "whole number",
        ),
        (["detect", "image.png", "--max-size", "30"], "--max-size needs 2 whole numbers (W H in "
         "pixels), got 1"),
    ],
)  # fmt: skip
def test_a_short_count_of_numbers_is_named(
    capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    assert _error(capsys, args) == message


def test_other_usage_errors_are_left_to_the_parser(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["align", "--tumour", "1", "2", "3", "--entry", "1", "2", "3", "--bogus"]) == 2
    assert "No such option: --bogus" in capsys.readouterr().err


def _leaf_options(command: Any) -> list[TyperOption]:
    found = [p for p in getattr(command, "params", ()) if isinstance(p, TyperOption)]
    for sub in getattr(command, "commands", {}).values():
        found += _leaf_options(sub)
    return found


def test_every_option_with_a_fixed_count_of_numbers_says_what_they_are() -> None:
    for module in {module for module, _ in COMMANDS.values()}:
        importlib.import_module(module)
    fixed = {
        max(option.opts, key=len)
        for option in _leaf_options(typer.main.get_command(app))
        if option.nargs > 1
    }
    assert fixed >= {"--tumour", "--pixel-scale", "--min-size"}
    assert fixed <= set(NUMBER_MEANINGS), fixed - set(NUMBER_MEANINGS)
