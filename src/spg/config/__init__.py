"""The room configuration, ``room.toml``: which devices SPG talks to (docs/CONFIG.md).

The file is parsed once (:mod:`spg.config.parse`) into frozen dataclasses
(:mod:`spg.config.model`); an unknown key, a wrong type or a value out of range is an
:class:`~spg.errors.InputError` naming the file and the key (``chair.baud``).  Everything is
optional: the default is the fully simulated room (simulated chair, simulated relay, three
simulated cameras), so ``spg`` runs on one computer without hardware.
:func:`~spg.config.room_model.room_for_config` gives the room model a configuration describes.
"""

from spg.config.model import (
    CameraConfig,
    CameraKind,
    CameraPreset,
    ChairConfig,
    ChairKind,
    IGTLConfig,
    InterlockConfig,
    InterlockKind,
    LensConfig,
    ModbusInterlockConfig,
    RoomConfig,
    SensorConfig,
    SerialChairConfig,
    SerialInterlockConfig,
    SimChairConfig,
    SimInterlockConfig,
    StationConfig,
    SurveyConfig,
    Tolerances,
    default_config,
)
from spg.config.parse import load_config, parse_config

__all__ = [
    "CameraConfig",
    "CameraKind",
    "CameraPreset",
    "ChairConfig",
    "ChairKind",
    "IGTLConfig",
    "InterlockConfig",
    "InterlockKind",
    "LensConfig",
    "ModbusInterlockConfig",
    "RoomConfig",
    "SensorConfig",
    "SerialChairConfig",
    "SerialInterlockConfig",
    "SimChairConfig",
    "SimInterlockConfig",
    "StationConfig",
    "SurveyConfig",
    "Tolerances",
    "default_config",
    "load_config",
    "parse_config",
]
