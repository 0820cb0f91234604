"""The console's records screen prints the same positioning and monitoring reports as the CLI:
headed by the run's provenance and ending with the verified audit status."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from spg.cli import main
from spg.console import records
from spg.errors import InputError
from spg.store import RecordStore
from tests.cli import test_records as cli

# The one line that differs between two reports of the same records: when each verified them.
CHECKED = re.compile(r"verified at \d{4}-\d\d-\d\d \d\d:\d\d:\d\d UTC")


#: The recorded fraction the CLI's records tests read (a module fixture of its own here).
treated = cli.treated


def _same(text: str) -> str:
    return CHECKED.sub("verified at <time>", text)


@pytest.mark.parametrize("kind", ["positioning", "monitoring"])
def test_the_console_report_has_the_provenance_header_and_equals_the_cli_report(
    treated: Path, kind: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with RecordStore.open(treated, create=False, migrate=False) as store:
        console = records.report(store, kind, 1)
    header = console.split("\n\n")[1]  # the block under the title
    for line in ("patient  : P-0001", "plan     : 1", "field    : E", "operator : ana"):
        assert line in header, (kind, header)
    assert "fraction : 1 (session 1, room G1)" in header
    assert "audit : verified at " in " ".join(console.split())
    for command in (["report", kind, "1"], ["records", "show", f"{kind}:1"]):
        assert main([*command, "--db", str(treated)]) == 0
        assert _same(capsys.readouterr().out) == _same(console), command


def test_the_console_refuses_another_kind_of_report(treated: Path) -> None:
    with RecordStore.open(treated, create=False, migrate=False) as store:
        with pytest.raises(InputError, match="no report of kind 'plan'"):
            records.report(store, "plan", 1)
