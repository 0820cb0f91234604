"""The typed model of the room configuration (``room.toml``, docs/CONFIG.md): frozen dataclasses.

Everything is optional: the default (:func:`default_config`) is the fully simulated room
(simulated chair, simulated relay, three simulated cameras), so ``spg`` runs on one computer
without hardware.  :mod:`spg.config.parse` reads the file into this model.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path

from spg.config.monitoring import MonitoringConfig
from spg.config.qa import QATolerances
from spg.room.chair import ChairAxes
from spg.room.presets import LayoutName

__all__ = [
    "CameraConfig",
    "CameraKind",
    "CameraPreset",
    "ChairConfig",
    "ChairKind",
    "IGTLConfig",
    "InterlockConfig",
    "InterlockKind",
    "ModbusInterlockConfig",
    "RoomConfig",
    "SerialChairConfig",
    "SerialInterlockConfig",
    "SimChairConfig",
    "SimInterlockConfig",
    "StationConfig",
    "Tolerances",
    "default_cameras",
    "default_config",
]


class ChairKind(enum.Enum):
    """How the chair is reached."""

    SIM = "sim"
    SERIAL = "serial"


class InterlockKind(enum.Enum):
    """How the permit relay is reached."""

    SIM = "sim"
    MODBUS = "modbus"
    SERIAL = "serial"


class CameraKind(enum.Enum):
    """Where a camera's images come from."""

    SIM = "sim"  #: rendered from the simulated room
    FILES = "files"  #: recorded image files replayed in order
    OPENCV = "opencv"  #: a live camera or stream through OpenCV VideoCapture


class CameraPreset(enum.Enum):
    """Camera body of a simulated camera (:mod:`spg.room.elements`)."""

    THESIS = "thesis"  #: 6.0 × 4.5 mm chip digitised to 512 × 512, 12.5-75 mm zoom, 25 fps
    MACHINE_VISION = "machine-vision"  #: a modern 2048 × 1536 camera, 60-120 fps


@dataclass(frozen=True)
class SimChairConfig:
    """The simulated chair (``[chair] kind = "sim"``)."""

    load_kg: float = 70.0
    seed: int = 0
    speed_mm_s: float = 20.0
    speed_deg_s: float = 3.0
    roll_axis: bool = False
    zero: ChairAxes = field(default_factory=ChairAxes)

    @property
    def kind(self) -> ChairKind:
        """Always :attr:`ChairKind.SIM`."""
        return ChairKind.SIM


@dataclass(frozen=True)
class SerialChairConfig:
    """A chair controller on a serial port (``[chair] kind = "serial"``)."""

    port: str
    baud: int = 9600
    ack_timeout_s: float = 0.5
    move_timeout_s: float = 120.0

    @property
    def kind(self) -> ChairKind:
        """Always :attr:`ChairKind.SERIAL`."""
        return ChairKind.SERIAL


@dataclass(frozen=True)
class SimInterlockConfig:
    """The in-process simulated permit relay (``[interlock] kind = "sim"``)."""

    heartbeat_timeout_ms: float = 100.0
    watchdog_ms: float = 100.0

    @property
    def kind(self) -> InterlockKind:
        """Always :attr:`InterlockKind.SIM`."""
        return InterlockKind.SIM


@dataclass(frozen=True)
class ModbusInterlockConfig:
    """A Modbus TCP relay module (``[interlock] kind = "modbus"``)."""

    host: str
    port: int = 502
    coil: int = 0
    unit: int = 1
    timeout_ms: float = 200.0
    heartbeat_timeout_ms: float = 100.0

    @property
    def kind(self) -> InterlockKind:
        """Always :attr:`InterlockKind.MODBUS`."""
        return InterlockKind.MODBUS


@dataclass(frozen=True)
class SerialInterlockConfig:
    """A DCON serial relay module (``[interlock] kind = "serial"``)."""

    port: str
    baud: int = 9600
    address: int = 1
    channel: int = 0
    timeout_ms: float = 200.0
    heartbeat_timeout_ms: float = 100.0

    @property
    def kind(self) -> InterlockKind:
        """Always :attr:`InterlockKind.SERIAL`."""
        return InterlockKind.SERIAL


@dataclass(frozen=True)
class StationConfig:
    """A camera station converging on the isocentre (``[[stations]]``), beam frame.

    It replaces the layout's station with the same number, or adds one.
    """

    number: int
    distance_mm: float
    azimuth_deg: float
    elevation_deg: float


@dataclass(frozen=True)
class CameraConfig:
    """One camera (``[[cameras]]``).

    ``paths`` (files: file names or glob patterns, resolved against the config file's folder),
    ``index`` or ``url`` (opencv) and ``model``/``seed`` (sim) apply to one kind each.
    """

    name: str
    station: int
    channel: int
    kind: CameraKind = CameraKind.SIM
    model: CameraPreset = CameraPreset.MACHINE_VISION
    seed: int = 0
    paths: tuple[Path, ...] = ()
    index: int | None = None
    url: str | None = None


@dataclass(frozen=True)
class Tolerances:
    """Acceptance limits used by the workflow (``[tolerances]``), mm and degrees."""

    monitoring_mm: float = 2.0  # §8.5: the largest tolerated movement during treatment
    positioning_mm: float = 0.5  # §8.4.5: tumour point within this of the isocentre
    positioning_deg: float = 0.5  # §8.4.5: entry direction within this of the beam line
    system_check_mm: float = 1.0  # §8.3: chair targets within this of their surveyed position
    max_positioning_moves: int = 5  # §8.4.5: iterations before positioning gives up


@dataclass(frozen=True)
class IGTLConfig:
    """OpenIGTLink while monitoring (``[igtl]``; off when the table is absent, docs/INTEROP.md).

    ``port`` (default 18944) and ``host``, the interface to listen on (default the loopback).
    """

    port: int = 18944
    host: str = "127.0.0.1"


ChairConfig = SimChairConfig | SerialChairConfig
InterlockConfig = SimInterlockConfig | ModbusInterlockConfig | SerialInterlockConfig


def default_cameras() -> tuple[CameraConfig, ...]:
    """The default cameras: three simulated cameras on stations 1-3 (channels 0-2, seeds 1-3)."""
    return tuple(CameraConfig(name=f"cam{i}", station=i, channel=i - 1, seed=i) for i in (1, 2, 3))


@dataclass(frozen=True)
class RoomConfig:
    """The whole room: devices, stations and tolerances.

    Attributes
    ----------
    source : str
        Where it came from (a file path, or ``"<default>"``).
    name : str
        A label for reports.
    layout : LayoutName
        The station layout (:func:`spg.room.presets.layout`): the NAC room or a laboratory.
    chair, interlock : dataclass
        One of the ``*ChairConfig`` / ``*InterlockConfig`` classes; ``.kind`` says which.
    cameras : tuple of CameraConfig
        In grab order.
    stations : tuple of StationConfig
        Stations defined in the file, replacing or adding to the layout's.
    tolerances : Tolerances
    igtl : IGTLConfig or None
        OpenIGTLink while monitoring; None (no ``[igtl]`` table) is off.
    qa : QATolerances
        The QA programme's tolerances (``[qa]``, :mod:`spg.config.qa`).
    monitoring : MonitoringConfig
        How the monitoring loop runs (``[monitoring]``, :mod:`spg.config.monitoring`).
    """

    source: str = "<default>"
    name: str = "simulated room"
    layout: LayoutName = LayoutName.NAC
    chair: ChairConfig = field(default_factory=SimChairConfig)
    interlock: InterlockConfig = field(default_factory=SimInterlockConfig)
    cameras: tuple[CameraConfig, ...] = field(default_factory=default_cameras)
    stations: tuple[StationConfig, ...] = ()
    tolerances: Tolerances = field(default_factory=Tolerances)
    igtl: IGTLConfig | None = None
    qa: QATolerances = field(default_factory=QATolerances)
    monitoring: MonitoringConfig = field(default_factory=MonitoringConfig)

    @property
    def simulated(self) -> bool:
        """True when no real device is configured."""
        return (
            self.chair.kind is ChairKind.SIM
            and self.interlock.kind is InterlockKind.SIM
            and all(c.kind is CameraKind.SIM for c in self.cameras)
        )


def default_config() -> RoomConfig:
    """The fully simulated room."""
    return RoomConfig()
