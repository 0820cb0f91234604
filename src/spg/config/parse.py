"""The ``room.toml`` parser: TOML into the typed :mod:`spg.config.model` (docs/CONFIG.md).

The file is parsed once into frozen dataclasses; an unknown key, a wrong type or a value out of
range is an :class:`~spg.errors.InputError` naming the file and the key (``chair.baud``).
"""

from __future__ import annotations

import enum
import math
from pathlib import Path
from typing import Any, TypeVar

from spg import inputs
from spg.config.model import (
    CameraConfig,
    CameraKind,
    CameraPreset,
    ChairConfig,
    ChairKind,
    IGTLConfig,
    InterlockConfig,
    InterlockKind,
    ModbusInterlockConfig,
    RoomConfig,
    SerialChairConfig,
    SerialInterlockConfig,
    SimChairConfig,
    SimInterlockConfig,
    StationConfig,
    Tolerances,
    default_cameras,
    default_config,
)
from spg.config.monitoring import parse_monitoring
from spg.config.qa import parse_qa
from spg.errors import InputError
from spg.room.chair import ChairAxes
from spg.room.presets import LayoutName, layout

__all__ = ["load_config", "parse_config"]
# ---------------------------------------------------------------------------------------------
# Parsing

_T = TypeVar("_T")
_E = TypeVar("_E", bound=enum.Enum)


class _Table:
    """Take typed values out of one TOML table; leftover keys are errors."""

    def __init__(self, data: Any, path: str, source: str) -> None:
        if not isinstance(data, dict):
            raise InputError("must be a table", source=source, field=path or "<root>")
        self._data = dict(data)
        self._path = path
        self.source = source

    def key(self, name: str) -> str:
        return f"{self._path}.{name}" if self._path else name

    def error(self, name: str, message: str) -> InputError:
        return InputError(message, source=self.source, field=self.key(name))

    def has(self, name: str) -> bool:
        return name in self._data

    def _take(self, name: str, default: Any) -> Any:
        return self._data.pop(name, default)

    def string(self, name: str, default: str | None = None) -> str:
        value = self._take(name, default)
        if value is None:
            raise self.error(name, "is required")
        if not isinstance(value, str) or not value.strip():
            raise self.error(name, f"must be a non-empty string, got {value!r}")
        return value

    def integer(self, name: str, default: int, lo: int, hi: int) -> int:
        value = self._take(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"must be an integer, got {value!r}")
        if not lo <= value <= hi:
            raise self.error(name, f"must be within {lo}..{hi}, got {value}")
        return value

    def number(self, name: str, default: float, lo: float, hi: float) -> float:
        value = self._take(name, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(name, f"must be a number, got {value!r}")
        value = float(value)
        if not (math.isfinite(value) and lo <= value <= hi):
            raise self.error(name, f"must be within {lo:g}..{hi:g}, got {value:g}")
        return value

    def boolean(self, name: str, default: bool) -> bool:
        value = self._take(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"must be true or false, got {value!r}")
        return value

    def choice(self, name: str, enum_type: type[_E], default: _E) -> _E:
        value = self._take(name, default.value)
        allowed = ", ".join(repr(e.value) for e in enum_type)
        try:
            return enum_type(value)
        except ValueError:
            raise self.error(name, f"must be one of {allowed}, got {value!r}") from None

    def table(self, name: str) -> _Table:
        return _Table(self._take(name, {}), self.key(name), self.source)

    def tables(self, name: str) -> list[_Table]:
        value = self._take(name, [])
        if not isinstance(value, list):
            raise self.error(name, "must be an array of tables ([[...]])")
        return [_Table(v, f"{self.key(name)}[{i}]", self.source) for i, v in enumerate(value)]

    def strings(self, name: str) -> list[str]:
        value = self._take(name, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.error(name, "must be a list of strings")
        return list(value)

    def numbers(self, name: str, default: tuple[float, ...], lo: float, hi: float) -> list[float]:
        value = self._take(name, list(default))
        if (
            not isinstance(value, list)
            or not value
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        ):
            raise self.error(name, f"must be a non-empty list of numbers, got {value!r}")
        if not all(math.isfinite(v) and lo <= v <= hi for v in value):
            raise self.error(name, f"every value must be within {lo:g}..{hi:g}, got {value}")
        return [float(v) for v in value]

    def done(self, context: str = "") -> None:
        """Raise on the first key nobody took."""
        for name in self._data:
            where = f" for {context}" if context else ""
            raise self.error(name, f"unknown key{where}")


def _parse_zero(table: _Table) -> ChairAxes:
    axes = ChairAxes(
        x_mm=table.number("x_mm", 0.0, -1000.0, 1000.0),
        y_mm=table.number("y_mm", 0.0, -2000.0, 2000.0),
        z_mm=table.number("z_mm", 0.0, -1000.0, 1000.0),
        rotation_deg=table.number("rotation_deg", 0.0, -360.0, 360.0),
        backrest_deg=table.number("backrest_deg", 0.0, -180.0, 180.0),
        roll_deg=table.number("roll_deg", 0.0, -180.0, 180.0),
    )
    table.done("the chair's zero position")
    return axes


def _parse_chair(t: _Table) -> ChairConfig:
    kind = t.choice("kind", ChairKind, ChairKind.SIM)
    config: ChairConfig
    if kind is ChairKind.SIM:
        config = SimChairConfig(
            load_kg=t.number("load_kg", 70.0, 0.0, 250.0),
            seed=t.integer("seed", 0, 0, 2**32 - 1),
            speed_mm_s=t.number("speed_mm_s", 20.0, 0.1, 1e6),
            speed_deg_s=t.number("speed_deg_s", 3.0, 0.01, 1e6),
            roll_axis=t.boolean("roll_axis", False),
            zero=_parse_zero(t.table("zero")),
        )
    else:
        config = SerialChairConfig(
            port=t.string("port"),
            baud=t.integer("baud", 9600, 300, 4_000_000),
            ack_timeout_s=t.number("ack_timeout_s", 0.5, 0.01, 60.0),
            move_timeout_s=t.number("move_timeout_s", 120.0, 0.1, 3600.0),
        )
    t.done(f'kind = "{kind.value}"')
    return config


def _parse_interlock(t: _Table) -> InterlockConfig:
    kind = t.choice("kind", InterlockKind, InterlockKind.SIM)
    heartbeat = t.number("heartbeat_timeout_ms", 100.0, 10.0, 10_000.0)
    config: InterlockConfig
    if kind is InterlockKind.SIM:
        config = SimInterlockConfig(
            heartbeat_timeout_ms=heartbeat,
            watchdog_ms=t.number("watchdog_ms", 100.0, 10.0, 60_000.0),
        )
    elif kind is InterlockKind.MODBUS:
        config = ModbusInterlockConfig(
            host=t.string("host"),
            port=t.integer("port", 502, 1, 65535),
            coil=t.integer("coil", 0, 0, 65535),
            unit=t.integer("unit", 1, 1, 247),
            timeout_ms=t.number("timeout_ms", 200.0, 1.0, 10_000.0),
            heartbeat_timeout_ms=heartbeat,
        )
    else:
        config = SerialInterlockConfig(
            port=t.string("port"),
            baud=t.integer("baud", 9600, 300, 4_000_000),
            address=t.integer("address", 1, 0, 255),
            channel=t.integer("channel", 0, 0, 7),
            timeout_ms=t.number("timeout_ms", 200.0, 1.0, 10_000.0),
            heartbeat_timeout_ms=heartbeat,
        )
    t.done(f'kind = "{kind.value}"')
    return config


def _parse_station(t: _Table) -> StationConfig:
    station = StationConfig(
        number=t.integer("number", 0, 1, 99),
        distance_mm=t.number("distance_mm", 2750.0, 300.0, 20_000.0),
        azimuth_deg=t.number("azimuth_deg", 0.0, -360.0, 360.0),
        elevation_deg=t.number("elevation_deg", 0.0, -90.0, 90.0),
    )
    t.done("a station")
    return station


def _parse_camera(t: _Table, base: Path) -> CameraConfig:
    name = t.string("name")
    station = t.integer("station", 0, 1, 99)
    channel = t.integer("channel", 0, 0, 255)
    kind = t.choice("kind", CameraKind, CameraKind.SIM)
    if kind is CameraKind.SIM:
        camera = CameraConfig(
            name=name,
            station=station,
            channel=channel,
            kind=kind,
            model=t.choice("model", CameraPreset, CameraPreset.MACHINE_VISION),
            seed=t.integer("seed", 0, 0, 2**32 - 1),
        )
    elif kind is CameraKind.FILES:
        patterns = t.strings("paths")
        if not patterns:
            raise t.error("paths", "must list at least one file or glob pattern")
        camera = CameraConfig(
            name=name,
            station=station,
            channel=channel,
            kind=kind,
            paths=tuple(p if p.is_absolute() else base / p for p in map(Path, patterns)),
        )
    else:
        has_index, has_url = t.has("index"), t.has("url")
        if has_index == has_url:
            raise t.error("index", "give exactly one of index (device number) or url")
        camera = CameraConfig(
            name=name,
            station=station,
            channel=channel,
            kind=kind,
            index=t.integer("index", 0, 0, 255) if has_index else None,
            url=t.string("url") if has_url else None,
        )
    t.done(f'a camera of kind = "{kind.value}"')
    return camera


def _parse_tolerances(t: _Table) -> Tolerances:
    tolerances = Tolerances(
        monitoring_mm=t.number("monitoring_mm", 2.0, 0.01, 50.0),
        positioning_mm=t.number("positioning_mm", 0.5, 0.01, 50.0),
        positioning_deg=t.number("positioning_deg", 0.5, 0.01, 45.0),
        system_check_mm=t.number("system_check_mm", 1.0, 0.01, 50.0),
        max_positioning_moves=t.integer("max_positioning_moves", 5, 1, 100),
    )
    t.done("tolerances")
    return tolerances


def _unique(names: list[_T], what: str, source: str, key: str) -> None:
    seen: set[_T] = set()
    for i, name in enumerate(names):
        if name in seen:
            raise InputError(f"{what} {name!r} is defined twice", source=source, field=key % i)
        seen.add(name)


def parse_config(
    data: dict[str, Any], source: str = "<string>", base: Path | None = None
) -> RoomConfig:
    """Validate parsed TOML into a :class:`RoomConfig`.

    Parameters
    ----------
    data : dict
        The result of :func:`tomllib.loads`.
    source : str
        Named in error messages.
    base : Path, optional
        Folder that relative file paths are resolved against (the config file's folder).

    Raises
    ------
    InputError
        An unknown key, a wrong type, a missing required key or a value out of range; the
        message names ``source`` and the dotted key.
    """
    root = _Table(data, "", source)
    base = base or Path.cwd()
    room = root.table("room")
    name = room.string("name", "simulated room")
    layout_name = room.choice("layout", LayoutName, LayoutName.NAC)
    room.done("[room]")
    chair = _parse_chair(root.table("chair")) if root.has("chair") else SimChairConfig()
    interlock = (
        _parse_interlock(root.table("interlock")) if root.has("interlock") else SimInterlockConfig()
    )
    stations = tuple(_parse_station(t) for t in root.tables("stations"))
    _unique([s.number for s in stations], "station", source, "stations[%d].number")
    cameras = (
        tuple(_parse_camera(t, base) for t in root.tables("cameras"))
        if root.has("cameras")
        else default_cameras()
    )
    if not cameras:
        raise InputError("at least one camera is needed", source=source, field="cameras")
    _unique([c.name for c in cameras], "camera", source, "cameras[%d].name")
    known = {s.number for s in layout(layout_name).stations} | {s.number for s in stations}
    for i, camera in enumerate(cameras):
        if camera.station not in known:
            stations_text = ", ".join(str(n) for n in sorted(known))
            raise InputError(
                f"no station {camera.station} in layout {layout_name.value!r} "
                f"(stations: {stations_text})",
                source=source,
                field=f"cameras[{i}].station",
            )
    seen_channels: dict[int, str] = {}
    for i, camera in enumerate(cameras):
        if camera.channel in seen_channels:
            raise InputError(
                f"channel {camera.channel} is already used by camera "
                f"{seen_channels[camera.channel]!r}",
                source=source,
                field=f"cameras[{i}].channel",
            )
        seen_channels[camera.channel] = camera.name
    tolerances = _parse_tolerances(root.table("tolerances"))
    igtl = None
    if root.has("igtl"):
        t = root.table("igtl")
        igtl = IGTLConfig(
            port=t.integer("port", 18944, 1, 65535), host=t.string("host", "127.0.0.1")
        )
        t.done("[igtl]")
    qa = parse_qa(root.table("qa"))
    monitoring = parse_monitoring(root.table("monitoring"))
    root.done()
    return RoomConfig(
        source=source,
        name=name,
        layout=layout_name,
        chair=chair,
        interlock=interlock,
        cameras=cameras,
        stations=stations,
        tolerances=tolerances,
        igtl=igtl,
        qa=qa,
        monitoring=monitoring,
    )


def load_config(path: Path | str | None = None) -> RoomConfig:
    """Read and validate ``room.toml``; ``None`` gives the fully simulated room.

    Raises
    ------
    InputError
        The file cannot be read, is not TOML, or fails validation.
    """
    if path is None:
        return default_config()
    path = Path(path)
    try:
        text = inputs.read_text(path, max_bytes=inputs.MAX_CONFIG_BYTES)
    except InputError as exc:
        if exc.detail.startswith("not a UTF-8"):
            raise
        raise InputError(
            f"cannot read the room configuration: {exc.detail}", source=str(path)
        ) from None
    data = inputs.parse_toml(text, str(path))
    return parse_config(data, source=str(path), base=path.resolve().parent)
