"""room.toml: validation, defaults and every rejection names the file and the key."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from spg.config import (
    CameraKind,
    CameraPreset,
    ChairKind,
    InterlockKind,
    ModbusInterlockConfig,
    SerialChairConfig,
    SerialInterlockConfig,
    SimChairConfig,
    SimInterlockConfig,
    default_config,
    load_config,
    parse_config,
)
from spg.errors import InputError
from spg.room.chair import ChairAxes
from spg.room.presets import LayoutName

DOCS = Path(__file__).resolve().parents[2] / "docs" / "CONFIG.md"

FULL = """
[room]
name = "NAC vault"
layout = "nac"

[chair]
kind = "serial"
port = "/dev/ttyUSB0"
baud = 19200
ack_timeout_s = 0.3

[interlock]
kind = "modbus"
host = "10.0.0.5"
coil = 2
unit = 3
heartbeat_timeout_ms = 80

[[stations]]
number = 9
distance_mm = 2600
azimuth_deg = 90
elevation_deg = 10

[[cameras]]
name = "left"
station = 2
channel = 0
kind = "opencv"
index = 1

[[cameras]]
name = "right"
station = 9
channel = 1
kind = "files"
paths = ["rec/right/*.png"]

[[cameras]]
name = "top"
station = 1
channel = 2
kind = "sim"
model = "thesis"
seed = 4

[tolerances]
monitoring_mm = 1.5
max_positioning_moves = 3
"""


def test_default_is_the_fully_simulated_room() -> None:
    """REQ-CONFIG-DEFAULT"""
    config = load_config(None)
    assert config == default_config()
    assert config.simulated
    assert config.chair.kind is ChairKind.SIM and config.interlock.kind is InterlockKind.SIM
    assert [c.station for c in config.cameras] == [1, 2, 3]  # the NAC treatment triple
    assert config.tolerances.monitoring_mm == 2.0  # §8.5
    assert parse_config({}) == default_config().__class__(source="<string>")


def test_full_file(tmp_path: Path) -> None:
    path = tmp_path / "room.toml"
    path.write_text(FULL)
    config = load_config(path)
    assert config.source == str(path) and config.name == "NAC vault"
    assert config.layout is LayoutName.NAC
    assert config.chair == SerialChairConfig(port="/dev/ttyUSB0", baud=19200, ack_timeout_s=0.3)
    assert config.interlock == ModbusInterlockConfig(
        host="10.0.0.5", coil=2, unit=3, heartbeat_timeout_ms=80.0
    )
    left, right, top = config.cameras
    assert left.kind is CameraKind.OPENCV and left.index == 1 and left.url is None
    assert right.kind is CameraKind.FILES
    assert right.paths == (tmp_path.resolve() / "rec/right/*.png",)
    assert top.model is CameraPreset.THESIS and top.seed == 4
    assert config.stations[0].number == 9
    assert config.tolerances.monitoring_mm == 1.5
    assert config.tolerances.max_positioning_moves == 3
    assert not config.simulated


def test_sim_chair_and_serial_interlock() -> None:
    config = parse_config(
        tomllib.loads(
            """
            [chair]
            load_kg = 0
            roll_axis = true
            [chair.zero]
            y_mm = -100
            [interlock]
            kind = "serial"
            port = "/dev/ttyS1"
            address = 4
            channel = 2
            """
        )
    )
    assert config.chair == SimChairConfig(load_kg=0.0, roll_axis=True, zero=ChairAxes(y_mm=-100.0))
    assert config.interlock == SerialInterlockConfig(port="/dev/ttyS1", address=4, channel=2)
    assert parse_config({"interlock": {"watchdog_ms": 50}}).interlock == SimInterlockConfig(
        watchdog_ms=50.0
    )


@pytest.mark.parametrize(
    ("text", "key", "message"),
    [
        ("colour = 'red'", "colour", "unknown key"),
        ("[room]\nnmae = 'x'", "room.nmae", "unknown key for \\[room\\]"),
        ("[chair]\nport = '/dev/x'", "chair.port", 'unknown key for kind = "sim"'),
        ("[chair]\nkind = 'usb'", "chair.kind", "must be one of 'sim', 'serial'"),
        ("[chair]\nkind = 'serial'", "chair.port", "is required"),
        ("[chair]\nkind = 'serial'\nport = '/x'\nbaud = 'fast'", "chair.baud", "integer"),
        ("[chair]\nkind = 'serial'\nport = '/x'\nbaud = 1", "chair.baud", "300..4000000"),
        ("[chair]\nload_kg = true", "chair.load_kg", "must be a number"),
        ("[chair.zero]\nq_mm = 1", "chair.zero.q_mm", "zero position"),
        ("[chair]\nroll_axis = 1", "chair.roll_axis", "true or false"),
        ("[interlock]\nkind = 'modbus'\nhost = 'h'\ncoil = -1", "interlock.coil", "0..65535"),
        ("[interlock]\nkind = 'modbus'\nhost = ''", "interlock.host", "non-empty"),
        ("[interlock]\nheartbeat_timeout_ms = nan", "interlock.heartbeat_timeout_ms", "within"),
        ("[tolerances]\nmonitoring_cm = 2", "tolerances.monitoring_cm", "unknown key"),
        ("chair = 3", "chair", "must be a table"),
        ("cameras = 3", "cameras", "array of tables"),
        ("cameras = []", "cameras", "at least one camera"),
        (
            "[[cameras]]\nname='a'\nstation=1\nchannel=0\nkind='opencv'",
            "cameras[0].index",
            "exactly one of index",
        ),
        (
            "[[cameras]]\nname='a'\nstation=1\nchannel=0\nkind='opencv'\nindex=0\nurl='x'",
            "cameras[0].index",
            "exactly one of index",
        ),
        (
            "[[cameras]]\nname='a'\nstation=1\nchannel=0\nkind='files'",
            "cameras[0].paths",
            "at least one",
        ),
        ("[[cameras]]\nname='a'\nstation=1\nchannel=0\nfps=30", "cameras[0].fps", 'kind = "sim"'),
        (
            "[[cameras]]\nname='a'\nstation=12\nchannel=0",
            "cameras[0].station",
            "no station 12 in layout 'nac'",
        ),
        (
            "[[cameras]]\nname='a'\nstation=1\nchannel=0\n[[cameras]]\nname='a'\nstation=2\n"
            "channel=1",
            "cameras[1].name",
            "defined twice",
        ),
        (
            "[[cameras]]\nname='a'\nstation=1\nchannel=0\n[[cameras]]\nname='b'\nstation=2\n"
            "channel=0",
            "cameras[1].channel",
            "already used by camera 'a'",
        ),
        ("[[stations]]\nnumber=2\n[[stations]]\nnumber=2", "stations[1].number", "twice"),
        ("[room]\nlayout = 'moon'", "room.layout", "must be one of"),
        ("[[cameras]]\nname='a'\nstation=3\nchannel=0\n[room]\nlayout='lab1'", None, None),
    ],
)
def test_rejections_name_file_and_key(
    tmp_path: Path, text: str, key: str | None, message: str | None
) -> None:
    """REQ-CONFIG-VALIDATE: unknown keys and bad values are errors naming key and file."""
    path = tmp_path / "room.toml"
    path.write_text(text)
    if key is None:
        assert load_config(path).cameras[0].station == 3
        return
    with pytest.raises(InputError) as info:
        load_config(path)
    text_of = str(info.value)
    assert text_of.startswith(f"{path}: {key}: "), text_of
    assert re.search(message, text_of), text_of
    assert info.value.field == key and info.value.source == str(path)


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="cannot read the room configuration"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[chair\nkind = 'sim'\n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_config(bad)


def test_the_documented_example_is_valid(tmp_path: Path) -> None:
    """docs/CONFIG.md's example must stay a valid room.toml."""
    if not DOCS.exists():
        pytest.skip("docs/CONFIG.md not present")
    blocks = re.findall(r"```toml\n(.*?)```", DOCS.read_text(), flags=re.S)
    assert blocks, "docs/CONFIG.md has no toml example"
    for block in blocks:
        parse_config(tomllib.loads(block), source="docs/CONFIG.md", base=tmp_path)


def test_igtl_table_turns_the_stream_on(tmp_path: Path) -> None:
    """REQ-CONFIG-VALIDATE: [igtl] is optional; absent means off."""
    assert load_config(None).igtl is None
    path = tmp_path / "room.toml"
    path.write_text("[igtl]\nport = 18945\n")
    config = load_config(path)
    assert config.igtl is not None and config.igtl.port == 18945
    assert config.igtl.host == "127.0.0.1"
    path.write_text("[igtl]\nport = 0\n")
    with pytest.raises(InputError, match=r"igtl\.port"):
        load_config(path)
    path.write_text("[igtl]\ncolour = 1\n")
    with pytest.raises(InputError, match="colour"):
        load_config(path)


EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_the_example_room_files_load() -> None:
    """examples/room.toml is the simulated room; room-real.toml names real devices, all valid."""
    from spg.config import default_config, load_config

    simulated = load_config(EXAMPLES / "room.toml")
    assert simulated.simulated
    assert simulated.tolerances == default_config().tolerances
    assert [c.name for c in simulated.cameras] == ["cam1", "cam2", "cam3"]
    real = load_config(EXAMPLES / "room-real.toml")
    assert not real.simulated
    assert real.name == "Gantry 1"
    assert [c.kind.value for c in real.cameras] == ["opencv", "opencv", "files"]
    assert real.chair.kind.value == "serial" and real.interlock.kind.value == "modbus"
