"""Corrupt records files: reported, never a traceback, never passed, never written to."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from spg.cli import main
from spg.errors import InputError
from spg.store import RecordStore

from .conftest import TickingClock, copy_store, record_treatment

PAGE = 4096


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("template") / "records.sqlite"
    with RecordStore.open(path, clock=TickingClock()) as store:
        record_treatment(store, n_frames=40)
    return path


def _corrupt(path: Path, seed: int) -> str:
    """One of four kinds of damage, at places drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    data = bytearray(path.read_bytes())
    pages = len(data) // PAGE
    kind = ("truncate", "garbage page", "zero page", "flipped bytes")[seed % 4]
    if kind == "truncate":
        del data[int(rng.integers(100, len(data) - 1)) :]
    elif kind == "garbage page":
        page = int(rng.integers(1, pages))
        data[page * PAGE : (page + 1) * PAGE] = rng.bytes(PAGE)
    elif kind == "zero page":
        page = int(rng.integers(1, pages))
        data[page * PAGE : (page + 1) * PAGE] = bytes(PAGE)
    else:
        for at in rng.integers(100, len(data), size=16):
            data[int(at)] ^= 0xFF
    path.write_bytes(bytes(data))
    return kind


def _sqlite_says_ok(path: Path) -> bool:
    try:
        raw = sqlite3.connect(path)
        try:
            return [r[0] for r in raw.execute("PRAGMA integrity_check")] == ["ok"]
        finally:
            raw.close()
    except sqlite3.DatabaseError:
        return False


@pytest.mark.parametrize("seed", range(20))
def test_verify_reports_a_corrupt_file_and_never_passes_it(
    template: Path, tmp_path: Path, seed: int, capsys: pytest.CaptureFixture[str]
) -> None:
    path = copy_store(template, tmp_path / "records.sqlite")
    kind = _corrupt(path, seed)
    status = main(["audit", "verify", "--db", str(path)])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.out + captured.err
    assert status in (0, 1, 2)
    if status == 0:  # only a file SQLite itself finds sound, whose every row still verifies
        assert _sqlite_says_ok(path), kind
    else:
        assert "BROKEN" in captured.out or captured.err.startswith("spg: error: ")


def test_a_stage_never_writes_to_a_file_with_a_corrupt_page(template: Path, tmp_path: Path) -> None:
    path = copy_store(template, tmp_path / "records.sqlite")
    with path.open("r+b") as handle:  # one b-tree page of the file
        handle.seek(PAGE * 3 + 8)
        handle.write(np.random.default_rng(1).bytes(1500))
    before = path.read_bytes()
    with pytest.raises(InputError, match="corrupt"):
        RecordStore.open(path)
    assert path.read_bytes() == before
