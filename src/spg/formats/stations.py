"""The stations' parameter files: one calibration file per camera station in a directory (§8.1.5).

``station-N.json`` is the calibration file (:mod:`spg.formats.calibration`) of the camera last
calibrated at station *N*; the calibration stage predicts from it (§8.1.2) and overwrites it
with each accepted calibration.
"""

from __future__ import annotations

from pathlib import Path

from spg.errors import InputError
from spg.formats.calibration import CalibrationFile, read_calibration, save_calibration
from spg.geometry.dlt import DLTCamera
from spg.geometry.dlt_calibration import DLTCalibration

__all__ = ["read_station_calibration", "save_station_calibration", "station_file"]


def station_file(directory: Path, station: int) -> Path:
    """The parameter file of ``station`` in the calibration directory (§8.1.5)."""
    return Path(directory) / f"station-{station}.json"


def read_station_calibration(directory: Path, station: int) -> CalibrationFile | None:
    """The station's parameter file, or None when it has none yet.

    Raises
    ------
    InputError
        For a parameter file that cannot be read or is not a valid calibration file.
    """
    path = station_file(directory, station)
    if not path.is_file():
        return None
    return read_calibration(path)


def save_station_calibration(
    directory: Path, station: int, calibration: DLTCalibration | DLTCamera
) -> Path:
    """Write ``calibration`` as the station's parameter file (creating the directory).

    Returns
    -------
    Path
        The parameter file.

    Raises
    ------
    CalibrationRejected
        For a calibration that was not accepted (the file is left untouched).
    InputError
        When the directory or the file cannot be written.
    """
    try:
        Path(directory).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(
            f"cannot create the calibration directory: {exc}", source=str(directory)
        ) from None
    path = station_file(directory, station)
    save_calibration(path, calibration)
    return path
