"""The stage commands' shared options: the operator's name (--operator / SPG_OPERATOR)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from spg.cli import main
from spg.cli._stage import SIMULATED_OPERATOR, operator_name
from spg.config import RoomConfig, default_config
from spg.config.model import SerialChairConfig
from spg.errors import InputError


def real_chair_config() -> RoomConfig:
    return dataclasses.replace(default_config(), chair=SerialChairConfig(port="/dev/ttyS9"))


def test_operator_name() -> None:
    assert operator_name(default_config(), None) == SIMULATED_OPERATOR
    assert operator_name(default_config(), "  Ana Ruiz ") == "Ana Ruiz"
    assert operator_name(real_chair_config(), "ana") == "ana"
    with pytest.raises(InputError, match=r"--operator: .*has real devices: name the operator"):
        operator_name(real_chair_config(), None)
    with pytest.raises(InputError, match="--operator: the operator's name is blank"):
        operator_name(default_config(), "  ")
    with pytest.raises(InputError, match="longer than 128"):
        operator_name(default_config(), "x" * 129)


@pytest.mark.parametrize("command", ["calibrate-room", "system-check", "monitor"])
def test_a_room_with_real_devices_refuses_a_stage_without_an_operator(
    command: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("SPG_OPERATOR", raising=False)
    config = tmp_path / "room.toml"
    config.write_text(f'[chair]\nkind = "serial"\nport = "{tmp_path / "tty"}"\n')
    db = tmp_path / "records.sqlite"
    assert main([command, "--config", str(config), "--db", str(db)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("spg: error: --operator: ") and "name the operator" in err
    assert not db.exists()  # refused before anything was opened or recorded
